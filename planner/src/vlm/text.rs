//! The planner's tokenizer (a word-level `tokenizers` model trained on the corpus's prompts
//! and plans, saved as `tokenizer.json`) and the text layout of one training sequence:
//! `[BOS] prompt [SEP] answer [EOS] [PAD]…`. The object's name in the answer is replaced by
//! `<obj>` and put back from the prompt after decoding, so the planner answers for objects
//! whose names it never saw.

use tokenizers::models::wordlevel::{WordLevel, WordLevelTrainer};
use tokenizers::models::TrainerWrapper;
use tokenizers::normalizers::Lowercase;
use tokenizers::pre_tokenizers::whitespace::Whitespace;
use tokenizers::{AddedToken, Tokenizer};

pub const PAD: &str = "[PAD]";
pub const UNK: &str = "[UNK]";
pub const BOS: &str = "[BOS]";
pub const SEP: &str = "[SEP]";
pub const EOS: &str = "[EOS]";
pub const OBJ: &str = "<obj>";
const SPECIAL: [&str; 6] = [PAD, UNK, BOS, SEP, EOS, OBJ];

pub struct PlanTokenizer {
    pub inner: Tokenizer,
    pub pad: u32,
    pub bos: u32,
    pub sep: u32,
    pub eos: u32,
    pub obj: u32,
}

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("tokenizer: {e}")
}

/// The answer with the object's name replaced by the placeholder.
pub fn mask_object(answer: &str, object: &str) -> String {
    if object.is_empty() {
        return answer.to_string();
    }
    let lower = answer.to_lowercase();
    let o = object.to_lowercase();
    let mut out = String::new();
    let mut rest = 0;
    for (i, _) in lower.match_indices(&o) {
        if i < rest {
            continue;
        }
        out.push_str(&answer[rest..i]);
        out.push(' ');
        out.push_str(OBJ);
        out.push(' ');
        rest = i + o.len();
    }
    out.push_str(&answer[rest..]);
    out
}

impl PlanTokenizer {
    /// Trains the vocabulary on the given texts (prompts and masked answers).
    pub fn train<'a>(texts: impl Iterator<Item = &'a str> + Send) -> anyhow::Result<Self> {
        let model = WordLevel::builder().unk_token(UNK.into()).build().map_err(err)?;
        let mut tk = Tokenizer::new(model);
        tk.with_normalizer(Some(Lowercase)).map_err(err)?;
        tk.with_pre_tokenizer(Some(Whitespace {}));
        let trainer = WordLevelTrainer::builder()
            .min_frequency(1)
            .special_tokens(SPECIAL.iter().map(|s| AddedToken::from(s.to_string(), true)).collect())
            .build()
            .map_err(err)?;
        let mut trainer: TrainerWrapper = trainer.into();
        tk.train(&mut trainer, texts).map_err(err)?;
        Self::wrap(tk)
    }

    pub fn load(path: &std::path::Path) -> anyhow::Result<Self> {
        Self::wrap(Tokenizer::from_file(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?)
    }

    pub fn save(&self, path: &std::path::Path) -> anyhow::Result<()> {
        self.inner.save(path, true).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    fn wrap(inner: Tokenizer) -> anyhow::Result<Self> {
        let id = |t: &str| inner.token_to_id(t).ok_or_else(|| anyhow::anyhow!("tokenizer has no {t} token"));
        Ok(Self { pad: id(PAD)?, bos: id(BOS)?, sep: id(SEP)?, eos: id(EOS)?, obj: id(OBJ)?, inner })
    }

    pub fn vocab_size(&self) -> usize {
        self.inner.get_vocab_size(true)
    }

    pub fn encode(&self, text: &str) -> anyhow::Result<Vec<u32>> {
        Ok(self.inner.encode(text, false).map_err(err)?.get_ids().to_vec())
    }

    /// `[BOS] prompt [SEP]`: what decoding starts from.
    pub fn prompt_ids(&self, prompt: &str) -> anyhow::Result<Vec<u32>> {
        let mut ids = vec![self.bos];
        ids.extend(self.encode(prompt)?);
        ids.push(self.sep);
        Ok(ids)
    }

    /// One training sequence of `len` tokens and the mask of positions whose next token is
    /// scored (the answer and its EOS). Too long a sequence is an error, not truncated.
    pub fn sequence(&self, prompt: &str, answer: &str, object: &str, len: usize) -> anyhow::Result<(Vec<u32>, Vec<f32>)> {
        let mut ids = self.prompt_ids(prompt)?;
        let start = ids.len();
        ids.extend(self.encode(&mask_object(answer, object))?);
        ids.push(self.eos);
        if ids.len() > len {
            anyhow::bail!("'{prompt}' + '{answer}' is {} tokens, more than the decoder's max_text {len}", ids.len());
        }
        let mut scored = vec![0.0; len];
        // Position t predicts token t+1: score the positions from the SEP to the one before EOS.
        for s in scored.iter_mut().take(ids.len() - 1).skip(start - 1) {
            *s = 1.0;
        }
        ids.resize(len, self.pad);
        Ok((ids, scored))
    }

    /// Decoded answer tokens as a sentence: words spaced, punctuation attached, the first
    /// letter capitalized, the object's name put back.
    pub fn decode(&self, ids: &[u32], object: &str) -> String {
        let mut s = String::new();
        for &id in ids {
            if id == self.eos || id == self.pad {
                break;
            }
            let t = if id == self.obj { object.to_string() } else { self.inner.id_to_token(id).unwrap_or_else(|| UNK.into()) };
            let attach = matches!(t.as_str(), "," | "." | "?" | "!" | "'" | ";" | ":") || s.ends_with('\'');
            if !s.is_empty() && !attach {
                s.push(' ');
            }
            s.push_str(&t);
        }
        let mut c = s.chars();
        match c.next() {
            Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
            None => s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequences_round_trip_through_the_trained_tokenizer() {
        let answer = "Push the red book to the right to the edge of the table, and grasp it from the right.";
        let prompt = "How to grasp the red book?";
        let masked = mask_object(answer, "red book");
        let tk = PlanTokenizer::train([prompt, masked.as_str()].into_iter()).unwrap();
        let (ids, scored) = tk.sequence(prompt, answer, "red book", 32).unwrap();
        assert_eq!(ids.len(), 32);
        assert_eq!(ids[0], tk.bos);
        let sep = ids.iter().position(|&i| i == tk.sep).unwrap();
        let eos = ids.iter().position(|&i| i == tk.eos).unwrap();
        // Scored: from the SEP (predicting the first answer token) to the token before EOS.
        assert_eq!(scored.iter().position(|&s| s > 0.0), Some(sep));
        assert_eq!(scored.iter().rposition(|&s| s > 0.0), Some(eos - 1));
        assert!(ids[sep + 1..eos].contains(&tk.obj), "the object's name is masked");
        // Decoding puts the object back (even one the vocabulary lacks) and the punctuation in place.
        assert_eq!(tk.decode(&ids[sep + 1..], "green pan"), answer.replace("red book", "green pan"));
        let e = tk.sequence(prompt, answer, "red book", 12).unwrap_err().to_string();
        assert!(e.contains("max_text 12"), "{e}");
    }
}
