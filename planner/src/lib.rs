//! The task planner's language: the plan vocabulary, the canonical sentence, the paraphrases
//! people write, and the semantic parser from a sentence to the plan tuple that conditions
//! the policy; the heuristic planner (the paper's baseline), from the image alone; and the
//! vision-language planner with its LoRA fine-tuning.

pub mod heuristic;
pub mod language;
pub mod vlm;

pub use language::{canonical_sentence, no_plan_sentence, paraphrase, parse, prompt, ParseError, Parsed, ParsedPlan};
