//! Exports for the planner's training: JSONL, LLaVA-style conversations and a Hugging Face
//! `imagefolder` (`<split>/metadata.jsonl` beside the images). Splits come from a seeded hash
//! of each image's content, so an image never changes split. Only accepted labels by default.

use crate::label::{Label, ReviewState};
use crate::store::{split_of, Corpus, ImageFilter, ImageRow, Result};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExportFormat {
    Jsonl,
    Llava,
    Imagefolder,
}

impl std::str::FromStr for ExportFormat {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "jsonl" => Ok(Self::Jsonl),
            "llava" => Ok(Self::Llava),
            "imagefolder" => Ok(Self::Imagefolder),
            o => Err(format!("unknown export format '{o}' (jsonl, llava, imagefolder)")),
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExportOptions {
    pub format: ExportFormat,
    pub out: PathBuf,
    pub seed: u64,
    /// Also export submitted (not yet reviewed) labels.
    pub include_submitted: bool,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ExportReport {
    pub records: usize,
    pub per_split: Vec<(String, usize)>,
    pub files: Vec<PathBuf>,
}

/// One exported example.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Record {
    pub image: String,
    pub hash: String,
    pub split: String,
    pub prompt: String,
    pub sentence: String,
    pub tuple: Option<String>,
    #[serde(flatten)]
    pub label: Label,
    pub annotator: String,
    pub state: ReviewState,
}

fn records(corpus: &Corpus, opt: &ExportOptions) -> Result<Vec<(ImageRow, Record)>> {
    let mut out = vec![];
    let states: &[ReviewState] = if opt.include_submitted { &[ReviewState::Accepted, ReviewState::Submitted] } else { &[ReviewState::Accepted] };
    for s in states {
        for row in corpus.images(&ImageFilter { state: Some(*s), ..Default::default() })? {
            let Some(a) = corpus.human_label(row.id)? else { continue };
            let rec = Record {
                image: row.path.clone(),
                hash: row.hash.clone(),
                split: split_of(&row.hash, opt.seed).to_string(),
                prompt: a.label.prompt.clone(),
                sentence: a.label.sentence.clone(),
                tuple: a.label.tuple().map(|t| t.to_string()),
                label: a.label.clone(),
                annotator: a.annotator.clone(),
                state: row.state,
            };
            out.push((row, rec));
        }
    }
    out.sort_by_key(|(r, _)| r.id);
    Ok(out)
}

fn write_atomic(path: &Path, f: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>) -> std::io::Result<()> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d)?;
    }
    let tmp = path.with_extension("partial");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
    f(&mut w)?;
    w.flush()?;
    drop(w);
    std::fs::rename(tmp, path)
}

pub fn export(corpus: &Corpus, opt: &ExportOptions) -> Result<ExportReport> {
    let recs = records(corpus, opt)?;
    let mut report = ExportReport { records: recs.len(), ..Default::default() };
    for split in ["train", "validation", "test"] {
        report.per_split.push((split.to_string(), recs.iter().filter(|(_, r)| r.split == split).count()));
    }
    match opt.format {
        ExportFormat::Jsonl => {
            let path = opt.out.join("corpus.jsonl");
            write_atomic(&path, |w| {
                for (_, r) in &recs {
                    writeln!(w, "{}", serde_json::to_string(r).unwrap())?;
                }
                Ok(())
            })?;
            report.files.push(path);
        }
        ExportFormat::Llava => {
            for split in ["train", "validation", "test"] {
                let conv: Vec<serde_json::Value> = recs
                    .iter()
                    .filter(|(_, r)| r.split == split)
                    .map(|(row, r)| {
                        serde_json::json!({
                            "id": r.hash[..16].to_string(),
                            "image": corpus.image_path(row).display().to_string(),
                            "conversations": [
                                {"from": "human", "value": format!("<image>\n{}", r.prompt)},
                                {"from": "gpt", "value": r.sentence},
                            ]
                        })
                    })
                    .collect();
                let path = opt.out.join(format!("llava_{split}.json"));
                write_atomic(&path, |w| w.write_all(serde_json::to_string_pretty(&conv).unwrap().as_bytes()))?;
                report.files.push(path);
            }
        }
        ExportFormat::Imagefolder => {
            for split in ["train", "validation", "test"] {
                let dir = opt.out.join(split);
                std::fs::create_dir_all(&dir)?;
                let mut lines = vec![];
                for (row, r) in recs.iter().filter(|(_, r)| r.split == split) {
                    let name = format!("{}.{}", &r.hash[..16], Path::new(&row.path).extension().and_then(|e| e.to_str()).unwrap_or("png"));
                    let dst = dir.join(&name);
                    if !dst.exists() {
                        std::fs::copy(corpus.image_path(row), &dst)?;
                    }
                    let mut v = serde_json::to_value(r).unwrap();
                    v["file_name"] = serde_json::Value::String(name);
                    lines.push(v.to_string());
                }
                // The metadata lives inside the split folder (a root-level file is ignored by some `datasets` versions).
                let path = dir.join("metadata.jsonl");
                write_atomic(&path, |w| {
                    for l in &lines {
                        writeln!(w, "{l}")?;
                    }
                    Ok(())
                })?;
                report.files.push(path);
            }
        }
    }
    std::fs::write(opt.out.join("export.json"), serde_json::to_string_pretty(opt).unwrap())?;
    Ok(report)
}
