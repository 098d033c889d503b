//! The corpus store as annotators rely on it: a kill never loses a saved label, two
//! processes editing at once lose and corrupt nothing, bad files are reported and skipped
//! while the import goes on, the review workflow's rules hold, exports and splits are stable.

use dexdiff_annotate::export::{export, ExportFormat, ExportOptions};
use dexdiff_annotate::import::{import_files, import_rendered, RenderedImage};
use dexdiff_annotate::store::{split_of, NewImage, SCHEMA_VERSION};
use dexdiff_annotate::{Corpus, ImageFilter, Label, ReviewState};
use dexdiff_core::{Direction, PlanTuple, Structure};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dexdiff-corpus-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn png(path: &Path, w: u32, h: u32, seed: u8) {
    let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x as u8).wrapping_add(seed), (y as u8).wrapping_mul(3), seed]));
    img.save(path).unwrap();
}

fn label(push: Direction, s: Structure, sentence: &str) -> Label {
    Label::of_plan(&PlanTuple::new(push, "book", s), sentence)
}

fn add_plain(c: &mut Corpus, i: usize) -> i64 {
    let img = NewImage { hash: format!("{i:064x}"), path: format!("images/{i}.png"), width: 8, height: 8, bytes: 10, source: "imported", scene: None };
    c.add_image(&img, "test").unwrap().0
}

/// The child half of the process tests: edits a corpus as told by environment variables.
#[test]
#[ignore = "run by the process tests as a child"]
fn child_editor() {
    let Ok(root) = std::env::var("DEXDIFF_CHILD_CORPUS") else { return };
    let who = std::env::var("DEXDIFF_CHILD_WHO").unwrap();
    let edits: usize = std::env::var("DEXDIFF_CHILD_EDITS").unwrap().parse().unwrap();
    let images: i64 = std::env::var("DEXDIFF_CHILD_IMAGES").unwrap().parse().unwrap();
    let mut c = Corpus::open(Path::new(&root)).unwrap();
    let mut out = std::io::stdout();
    for n in 0..edits {
        let image = 1 + (n as i64 % images);
        c.save_label(image, &who, &label(Direction::Right, Structure::Edge, &format!("{who}-{n}")), false).unwrap();
        writeln!(out, "saved {n}").unwrap();
        out.flush().unwrap();
    }
    // Wait to be killed (the kill test) or end (the concurrency test).
    if std::env::var("DEXDIFF_CHILD_HANG").is_ok() {
        std::thread::sleep(std::time::Duration::from_secs(600));
    }
}

fn child(root: &Path, who: &str, edits: usize, images: i64, hang: bool) -> std::process::Child {
    let mut c = Command::new(std::env::current_exe().unwrap());
    c.args(["child_editor", "--exact", "--ignored", "--nocapture", "--test-threads=1", "-q"])
        .env("DEXDIFF_CHILD_CORPUS", root)
        .env("DEXDIFF_CHILD_WHO", who)
        .env("DEXDIFF_CHILD_EDITS", edits.to_string())
        .env("DEXDIFF_CHILD_IMAGES", images.to_string())
        .stdout(Stdio::piped());
    if hang {
        c.env("DEXDIFF_CHILD_HANG", "1");
    }
    c.spawn().unwrap()
}

#[test]
fn a_kill_right_after_an_edit_keeps_the_edit() {
    let root = tmp("kill");
    {
        let mut c = Corpus::open(&root).unwrap();
        add_plain(&mut c, 1);
    }
    let mut ch = child(&root, "ann", 40, 1, true);
    let mut lines = BufReader::new(ch.stdout.take().unwrap()).lines();
    // SIGKILL the moment the 25th edit is reported saved.
    let mut last = None;
    for l in lines.by_ref() {
        let l = l.unwrap();
        if let Some(n) = l.strip_prefix("saved ") {
            last = Some(n.parse::<usize>().unwrap());
            if last == Some(24) {
                ch.kill().unwrap();
                break;
            }
        }
    }
    ch.wait().unwrap();
    assert_eq!(last, Some(24));
    let c = Corpus::open(&root).unwrap();
    assert_eq!(c.integrity_check().unwrap(), "ok");
    let a = c.human_label(1).unwrap().expect("the label survived");
    let n: usize = a.label.sentence.strip_prefix("ann-").unwrap().parse().unwrap();
    assert!(n >= 24, "the last reported edit (24) is in the database; found {n}");
    let label_events = c.events(Some(1)).unwrap().iter().filter(|e| e.kind == "label").count();
    assert_eq!(label_events, n + 1, "every committed edit has its event, no more, no less");
}

#[test]
fn two_processes_editing_at_once_lose_nothing() {
    let root = tmp("two");
    {
        let mut c = Corpus::open(&root).unwrap();
        for i in 0..10 {
            add_plain(&mut c, i);
        }
    }
    let (edits, images) = (150, 10);
    let mut a = child(&root, "ann", edits, images, false);
    let mut b = child(&root, "bob", edits, images, false);
    assert!(a.wait().unwrap().success() && b.wait().unwrap().success());
    let c = Corpus::open(&root).unwrap();
    assert_eq!(c.integrity_check().unwrap(), "ok");
    let all = c.all_annotations().unwrap();
    assert_eq!(all.len(), 2 * images as usize, "one label per annotator per image");
    let events = c.events(None).unwrap();
    for who in ["ann", "bob"] {
        assert_eq!(events.iter().filter(|e| e.kind == "label" && e.actor == who).count(), edits, "{who}'s edits all logged");
        for img in 1..=images {
            // The last edit of each image by this annotator: n ≡ img-1 (mod images).
            let last = (0..edits).filter(|n| 1 + (*n as i64 % images) == img).max().unwrap();
            let got = all.iter().find(|x| x.image_id == img && x.annotator == who).unwrap();
            assert_eq!(got.label.sentence, format!("{who}-{last}"));
        }
    }
}

#[test]
fn import_skips_bad_files_by_name_and_keeps_the_good_ones() {
    let root = tmp("import-root");
    let src = tmp("import-src");
    for i in 0..5 {
        png(&src.join(format!("good{i}.png")), 32 + i, 24, i as u8 * 40);
    }
    image::RgbImage::from_pixel(20, 20, image::Rgb([10, 200, 30])).save(src.join("photo.jpg")).unwrap();
    std::fs::copy(src.join("good0.png"), src.join("copy-of-good0.png")).unwrap();
    std::fs::write(src.join("empty.png"), b"").unwrap();
    let full = std::fs::read(src.join("good1.png")).unwrap();
    std::fs::write(src.join("truncated.png"), &full[..full.len() / 2]).unwrap();
    std::fs::write(src.join("garbage.png"), b"this is not an image at all, just text").unwrap();
    std::fs::write(src.join("notes.txt"), b"hello").unwrap();
    std::fs::write(src.join("huge.png"), huge_png_header(100_000, 100_000)).unwrap();
    let mut c = Corpus::open(&root).unwrap();
    let files = dexdiff_annotate::import::list_images(&src).unwrap();
    let r = import_files(&mut c, &files, "ann", |_, _| true).unwrap();
    assert_eq!((r.added, r.duplicates), (6, 1), "{}", r.summary());
    let why = |name: &str| r.skipped.iter().find(|(p, _)| p.file_name().unwrap() == name).map(|(_, w)| w.clone()).unwrap_or_else(|| panic!("{name} not reported"));
    assert!(why("empty.png").contains("empty"));
    assert!(why("truncated.png").contains("corrupt or truncated"), "{}", why("truncated.png"));
    assert!(why("garbage.png").contains("not an image"));
    assert!(why("notes.txt").contains("unsupported"));
    assert!(why("huge.png").contains("dimensions"), "{}", why("huge.png"));
    assert_eq!(r.skipped.len(), 5);
    let rows = c.images(&ImageFilter::default()).unwrap();
    assert_eq!(rows.len(), 6);
    assert!(rows.iter().all(|r| c.image_path(r).exists() && r.state == ReviewState::Todo && r.source == "imported"));
    assert_eq!((rows[0].width, rows[0].height), (32, 24));
    // Importing the same folder again adds nothing.
    let again = import_files(&mut c, &files, "ann", |_, _| true).unwrap();
    assert_eq!((again.added, again.duplicates), (0, 7));
}

/// A PNG whose header claims `w`×`h` pixels (with a valid CRC) and a tiny body.
fn huge_png_header(w: u32, h: u32) -> Vec<u8> {
    fn crc(data: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in data {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    }
    let mut out = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    let mut chunk = |kind: &[u8], data: &[u8]| {
        out.extend((data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend(data);
        out.extend(&body);
        out.extend(crc(&body).to_be_bytes());
    };
    let mut ihdr = vec![];
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([8, 2, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", &[0x78, 0x9C, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]);
    chunk(b"IEND", &[]);
    out
}

#[test]
fn the_review_workflow_holds_its_rules() {
    let root = tmp("review");
    let src = tmp("review-src");
    png(&src.join("r.png"), 16, 16, 1);
    let mut c = Corpus::open(&root).unwrap();
    assert_eq!(c.schema_version().unwrap(), SCHEMA_VERSION);
    let oracle = label(Direction::Right, Structure::Edge, "Push the book to the right to the edge of the table, and grasp it from the right.");
    let r = import_rendered(&mut c, &[RenderedImage { file: src.join("r.png"), scene: serde_json::json!({"scene": "basic"}), oracle: oracle.clone() }], |_, _| true).unwrap();
    assert_eq!(r.added, 1);
    let img = c.images(&ImageFilter::default()).unwrap()[0].clone();
    assert_eq!((img.state, img.source.as_str()), (ReviewState::Draft, "rendered"), "a rendered image arrives as a pre-filled draft");
    let cur = c.current_label(img.id).unwrap().unwrap();
    assert!(cur.prefilled && cur.annotator == "oracle");
    // A pre-filled draft is never submitted (or accepted) without a person.
    assert!(c.set_state(img.id, ReviewState::Submitted, "ann", None).unwrap_err().to_string().contains("pre-filled"));
    assert!(c.set_state(img.id, ReviewState::Accepted, "rev", None).is_err());
    // An incomplete label cannot be submitted.
    let mut incomplete = oracle.clone();
    incomplete.structure = None;
    c.save_label(img.id, "ann", &incomplete, false).unwrap();
    assert!(c.set_state(img.id, ReviewState::Submitted, "ann", None).unwrap_err().to_string().contains("structure"));
    c.save_label(img.id, "ann", &oracle, false).unwrap();
    c.set_state(img.id, ReviewState::Submitted, "ann", None).unwrap();
    // The author cannot review their own label; a rejection needs a reason.
    assert!(c.set_state(img.id, ReviewState::Accepted, "ann", None).unwrap_err().to_string().contains("another person"));
    assert!(c.set_state(img.id, ReviewState::Rejected, "rev", Some(" ")).unwrap_err().to_string().contains("reason"));
    c.set_state(img.id, ReviewState::Rejected, "rev", Some("the wall is closer")).unwrap();
    let row = c.image(img.id).unwrap().unwrap();
    assert_eq!((row.state, row.reject_reason.as_deref(), row.reviewer.as_deref()), (ReviewState::Rejected, Some("the wall is closer"), Some("rev")));
    // Fixed and resubmitted, then accepted; an accepted label is not edited in place.
    c.save_label(img.id, "ann", &label(Direction::Left, Structure::Wall, "Push the book to the left against the wall, and grasp it from the right."), false).unwrap();
    c.set_state(img.id, ReviewState::Submitted, "ann", None).unwrap();
    c.set_state(img.id, ReviewState::Accepted, "rev", None).unwrap();
    assert!(c.save_label(img.id, "ann", &oracle, false).unwrap_err().to_string().contains("reopen"));
    assert!(c.set_state(img.id, ReviewState::Draft, "ann", None).is_err());
    let kinds: Vec<String> = c.events(Some(img.id)).unwrap().iter().map(|e| e.kind.clone()).collect();
    assert_eq!(kinds, ["import", "label", "label", "label", "state", "state", "label", "state", "state"]);
    assert_eq!(c.counts().unwrap().iter().find(|(s, _)| *s == ReviewState::Accepted).unwrap().1, 1);
}

#[test]
fn exports_hold_only_accepted_labels_in_stable_splits() {
    let root = tmp("export");
    let src = tmp("export-src");
    let mut c = Corpus::open(&root).unwrap();
    for i in 0..40u32 {
        png(&src.join(format!("{i:02}.png")), 16 + i, 16, i as u8);
    }
    let files = dexdiff_annotate::import::list_images(&src).unwrap();
    import_files(&mut c, &files, "ann", |_, _| true).unwrap();
    let rows = c.images(&ImageFilter::default()).unwrap();
    for (k, r) in rows.iter().enumerate() {
        let l = label(if k % 2 == 0 { Direction::Right } else { Direction::Front }, Structure::Edge, "Push the book to the right to the edge of the table, and grasp it from the right.");
        c.save_label(r.id, "ann", &l, false).unwrap();
        c.set_state(r.id, ReviewState::Submitted, "ann", None).unwrap();
        if k < 30 {
            c.set_state(r.id, ReviewState::Accepted, "rev", None).unwrap();
        }
    }
    let out = tmp("export-out");
    let rep = export(&c, &ExportOptions { format: ExportFormat::Jsonl, out: out.clone(), seed: 7, include_submitted: false }).unwrap();
    assert_eq!(rep.records, 30, "only accepted by default");
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(out.join("corpus.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 30);
    for l in &lines {
        assert_eq!(l["split"], split_of(l["hash"].as_str().unwrap(), 7));
        assert!(l["tuple"].as_str().unwrap().ends_with("<book, edge>"));
    }
    let with_sub = export(&c, &ExportOptions { format: ExportFormat::Jsonl, out: tmp("export-out2"), seed: 7, include_submitted: true }).unwrap();
    assert_eq!(with_sub.records, 40);
    // Splits are a function of the content and the seed only: roughly 80/10/10, and the same
    // image keeps its split when the corpus grows.
    let counts: Vec<usize> = ["train", "validation", "test"].iter().map(|s| (0..5000).filter(|i| split_of(&format!("{i:x}"), 7) == *s).count()).collect();
    assert!((3850..4150).contains(&counts[0]) && (400..600).contains(&counts[1]) && (400..600).contains(&counts[2]), "{counts:?}");
    // Hugging Face imagefolder: metadata.jsonl inside each split folder, beside its images.
    let hf = tmp("export-hf");
    export(&c, &ExportOptions { format: ExportFormat::Imagefolder, out: hf.clone(), seed: 7, include_submitted: false }).unwrap();
    let mut n = 0;
    for split in ["train", "validation", "test"] {
        for l in std::fs::read_to_string(hf.join(split).join("metadata.jsonl")).unwrap().lines() {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            assert!(hf.join(split).join(v["file_name"].as_str().unwrap()).exists());
            assert_eq!(v["split"], split);
            n += 1;
        }
    }
    assert_eq!(n, 30);
    // LLaVA: the image token in the human turn, the sentence as the answer.
    let ll = tmp("export-llava");
    export(&c, &ExportOptions { format: ExportFormat::Llava, out: ll.clone(), seed: 7, include_submitted: false }).unwrap();
    let train: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(ll.join("llava_train.json")).unwrap()).unwrap();
    let first = &train[0];
    assert!(first["conversations"][0]["value"].as_str().unwrap().starts_with("<image>\nHow to grasp the book?"));
    assert_eq!(first["conversations"][1]["from"], "gpt");
    assert!(Path::new(first["image"].as_str().unwrap()).exists());
}

#[test]
fn a_newer_schema_is_refused_with_what_to_do() {
    let root = tmp("schema");
    drop(Corpus::open(&root).unwrap());
    let conn = rusqlite::Connection::open(root.join("corpus.sqlite")).unwrap();
    conn.pragma_update(None, "user_version", SCHEMA_VERSION + 1).unwrap();
    drop(conn);
    let e = Corpus::open(&root).err().unwrap().to_string();
    assert!(e.contains("newer") && e.contains("corpus.sqlite"), "{e}");
}
