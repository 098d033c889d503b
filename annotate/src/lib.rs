//! The annotation corpus: one SQLite database per corpus (images, labels, review states and
//! an append-only event log), import of image folders with corrupt files reported and
//! skipped, exports for the planner's training (JSONL, LLaVA, Hugging Face imagefolder) with
//! seeded, stable splits, and inter-annotator agreement.

pub mod agreement;
pub mod export;
pub mod import;
pub mod label;
pub mod store;

pub use label::{Label, ReviewState};
pub use store::{Corpus, CorpusError, ImageFilter, ImageRow};
