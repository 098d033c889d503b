//! Import: image files (PNG, JPEG) into a corpus, deduplicated by content hash. A corrupt,
//! truncated, empty, oversized or unsupported file is reported by name and skipped; the rest
//! of the import goes on. Rendered images arrive with their oracle plan as a pre-filled
//! draft (annotator `oracle`, marked pre-filled, never accepted by itself).

use crate::label::Label;
use crate::store::{Corpus, NewImage, Result, ORACLE};
use serde::{Deserialize, Serialize};
use sha2::Digest;
use std::path::{Path, PathBuf};

/// Largest image accepted (either side, in pixels) and largest file (bytes).
pub const MAX_SIDE: u32 = 8192;
pub const MAX_BYTES: u64 = 64 << 20;

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ImportReport {
    pub added: usize,
    pub duplicates: usize,
    /// (file, why it was skipped)
    pub skipped: Vec<(PathBuf, String)>,
}

impl ImportReport {
    pub fn summary(&self) -> String {
        let mut s = format!("imported {} images ({} duplicates, {} skipped)", self.added, self.duplicates, self.skipped.len());
        for (p, why) in &self.skipped {
            s += &format!("\n  skipped {}: {why}", p.display());
        }
        s
    }
}

/// A rendered image with what the generator knows about it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RenderedImage {
    pub file: PathBuf,
    pub scene: serde_json::Value,
    /// The oracle's label (prompt, plan, sentence).
    pub oracle: Label,
}

/// A file checked and ready to add: its bytes, content hash and size.
struct Checked {
    bytes: Vec<u8>,
    hash: String,
    ext: &'static str,
    width: u32,
    height: u32,
}

fn check(path: &Path) -> std::result::Result<Checked, String> {
    let ext = match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() {
        Some("png") => "png",
        Some("jpg") | Some("jpeg") => "jpg",
        Some(other) => return Err(format!("unsupported file type '.{other}' (PNG and JPEG are)")),
        None => return Err("no file extension (PNG and JPEG are supported)".into()),
    };
    let meta = std::fs::metadata(path).map_err(|e| format!("cannot read: {e}"))?;
    if meta.len() == 0 {
        return Err("empty file (0 bytes)".into());
    }
    if meta.len() > MAX_BYTES {
        return Err(format!("{} MB is over the {} MB limit", meta.len() >> 20, MAX_BYTES >> 20));
    }
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read: {e}"))?;
    let format = image::guess_format(&bytes).map_err(|_| "not an image (unknown content)".to_string())?;
    if !matches!(format, image::ImageFormat::Png | image::ImageFormat::Jpeg) {
        return Err(format!("the content is {format:?}, not PNG or JPEG"));
    }
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(&bytes), format);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(512 << 20);
    reader.limits(limits);
    // A full decode: a truncated or corrupt file fails here, not later in the grid.
    let img = reader.decode().map_err(|e| match e {
        image::ImageError::Limits(_) => format!("image dimensions over the {MAX_SIDE}×{MAX_SIDE} limit"),
        other => format!("corrupt or truncated {format:?}: {other}"),
    })?;
    let hash: String = sha2::Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
    Ok(Checked { bytes, hash, ext, width: img.width(), height: img.height() })
}

/// Image files in `dir` (recursively), sorted so that imports are reproducible.
pub fn list_images(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut out = vec![];
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d)? {
            let p = e?.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Stores a checked file under the corpus root (`images/<hash>.<ext>`) unless it already is
/// inside the root, and returns its path relative to the root.
fn place(corpus: &Corpus, src: &Path, c: &Checked) -> std::io::Result<String> {
    let root = corpus.root.canonicalize()?;
    if let Ok(abs) = src.canonicalize() {
        if let Ok(rel) = abs.strip_prefix(&root) {
            return Ok(rel.to_string_lossy().replace('\\', "/"));
        }
    }
    let rel = format!("images/{}.{}", &c.hash[..16], c.ext);
    let dst = corpus.root.join(&rel);
    if !dst.exists() {
        std::fs::create_dir_all(dst.parent().unwrap())?;
        // Write then rename: a killed import never leaves half a file under its final name.
        let tmp = dst.with_extension("partial");
        std::fs::write(&tmp, &c.bytes)?;
        std::fs::rename(&tmp, &dst)?;
    }
    Ok(rel)
}

/// Imports `files`; `progress(done, total)` after each. Errors only when the corpus itself
/// cannot be written; bad files go to the report.
pub fn import_files(corpus: &mut Corpus, files: &[PathBuf], actor: &str, mut progress: impl FnMut(usize, usize) -> bool) -> Result<ImportReport> {
    let mut report = ImportReport::default();
    for (i, f) in files.iter().enumerate() {
        match check(f) {
            Err(why) => report.skipped.push((f.clone(), why)),
            Ok(c) => {
                let path = place(corpus, f, &c)?;
                let new = NewImage { hash: c.hash.clone(), path, width: c.width, height: c.height, bytes: c.bytes.len() as u64, source: "imported", scene: None };
                let (_, added) = corpus.add_image(&new, actor)?;
                if added {
                    report.added += 1;
                } else {
                    report.duplicates += 1;
                }
            }
        }
        if !progress(i + 1, files.len()) {
            break;
        }
    }
    Ok(report)
}

/// Imports rendered images with their scene metadata and oracle plan (a pre-filled draft).
pub fn import_rendered(corpus: &mut Corpus, images: &[RenderedImage], mut progress: impl FnMut(usize, usize) -> bool) -> Result<ImportReport> {
    let mut report = ImportReport::default();
    for (i, r) in images.iter().enumerate() {
        match check(&r.file) {
            Err(why) => report.skipped.push((r.file.clone(), why)),
            Ok(c) => {
                let path = place(corpus, &r.file, &c)?;
                let new = NewImage { hash: c.hash.clone(), path, width: c.width, height: c.height, bytes: c.bytes.len() as u64, source: "rendered", scene: Some(r.scene.clone()) };
                let (id, added) = corpus.add_image(&new, ORACLE)?;
                if added {
                    corpus.save_label(id, ORACLE, &r.oracle, true)?;
                    report.added += 1;
                } else {
                    report.duplicates += 1;
                }
            }
        }
        if !progress(i + 1, images.len()) {
            break;
        }
    }
    Ok(report)
}
