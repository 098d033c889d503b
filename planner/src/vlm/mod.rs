//! The vision-language planner: an image encoder, a query transformer and a causal text
//! decoder in candle (see [`model`]), a word-level tokenizer trained on the corpus (see
//! [`text`]), training with next-token cross-entropy, LoRA fine-tuning of the attention
//! projections, and greedy or beam decoding into a plan sentence that the parser turns into a
//! tuple (or rejects, with the reason).
//!
//! A checkpoint is a directory: `config.json`, `tokenizer.json`, `model.safetensors`,
//! `meta.json`, and for a fine-tuned one `adapter.safetensors` (the LoRA weights; the base
//! weights are copied beside them so the directory stands alone).

pub mod config;
pub mod model;
pub mod text;
pub mod train;

pub use config::{LoraConfig, VlmConfig};
pub use train::{finetune, train, FinetuneOptions, TrainReport};

use crate::heuristic::Rgb;
use crate::language::{parse, ParseError, Parsed};
use candle_core::{DType, Device, Tensor, D};
use candle_nn::{VarBuilder, VarMap};
use dexdiff_nn::checkpoint::{invalid, load_checked, CheckpointError};
use dexdiff_nn::optim::sorted_vars;
use dexdiff_nn::Ctx;
use model::VlmNet;
use serde::{Deserialize, Serialize};
use std::path::Path;
use text::PlanTokenizer;

pub const NETWORK: &str = "vlm-planner";

/// One training example: an image, the question and the answer a careful person gives.
#[derive(Debug, Clone)]
pub struct Sample {
    /// RGB, already resized to the config's image size.
    pub image: Vec<u8>,
    pub prompt: String,
    pub answer: String,
    /// The object's name as the prompt says it (masked in the answer).
    pub object: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Decoding {
    Greedy,
    Beam(usize),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub step: usize,
    pub loss: f64,
    pub train_samples: usize,
    /// Greedy-decoded tuple accuracy on the held-out images (None: not measured).
    pub val_tuple_accuracy: Option<f64>,
    pub val_images: usize,
    /// For fine-tuned checkpoints: the base checkpoint it started from.
    pub base: Option<String>,
}

/// Resizes an RGB image to `size` × `size` (bilinear): the planner's input.
pub fn resize_rgb(img: &Rgb, size: usize) -> Vec<u8> {
    if img.width == size && img.height == size {
        return img.data.to_vec();
    }
    let buf = image::RgbImage::from_raw(img.width as u32, img.height as u32, img.data.to_vec()).expect("an RGB buffer of width·height·3 bytes");
    image::imageops::resize(&buf, size as u32, size as u32, image::imageops::FilterType::Triangle).into_raw()
}

/// (B, 3, S, S) in [-1, 1] from HWC bytes.
pub fn image_batch(images: &[&[u8]], size: usize, dev: &Device) -> candle_core::Result<Tensor> {
    let mut v = Vec::with_capacity(images.len() * 3 * size * size);
    for im in images {
        for c in 0..3 {
            for i in 0..size * size {
                v.push(im[3 * i + c] as f32 / 127.5 - 1.0);
            }
        }
    }
    Tensor::from_vec(v, (images.len(), 3, size, size), dev)
}

pub use dexdiff_nn::device;

/// What the planner answered.
#[derive(Debug, Clone)]
pub struct VlmAnswer {
    pub sentence: String,
    pub parsed: Result<Parsed, ParseError>,
    pub ms: f64,
}

/// A loaded planner, ready to answer.
pub struct VlmPlanner {
    pub cfg: VlmConfig,
    pub meta: CheckpointMeta,
    pub tokenizer: PlanTokenizer,
    net: VlmNet,
    dev: Device,
}

fn read_json<T: for<'de> Deserialize<'de>>(dir: &Path, file: &str) -> Result<T, CheckpointError> {
    let s = std::fs::read_to_string(dir.join(file)).map_err(|e| invalid(dir, format!("{file}: {e}")))?;
    serde_json::from_str(&s).map_err(|e| invalid(dir, format!("{file}: {e}")))
}

/// Builds the network of `cfg` and loads `dir`'s weights into it, checking every tensor's
/// name and shape; with a LoRA config, the adapter weights too. Returns the weights as
/// variables (base, adapter) so training can go on from them.
pub(crate) fn load_net(dir: &Path, cfg: &VlmConfig, vocab: usize, dev: &Device) -> anyhow::Result<(VarMap, Option<VarMap>, VlmNet)> {
    let base = VarMap::new();
    let lora = cfg.lora.as_ref().map(|_| VarMap::new());
    let net = VlmNet::new(cfg, vocab, VarBuilder::from_varmap(&base, DType::F32, dev), lora.as_ref().map(|l| VarBuilder::from_varmap(l, DType::F32, dev)))?;
    let fill = |vm: &VarMap, file: &str| -> anyhow::Result<()> {
        let vars = sorted_vars(vm);
        for ((_, v), t) in vars.iter().zip(load_checked(dir, file, NETWORK, &vars, dev)?) {
            v.set(&t)?;
        }
        Ok(())
    };
    fill(&base, "model.safetensors")?;
    if let Some(l) = &lora {
        fill(l, "adapter.safetensors")?;
    }
    Ok((base, lora, net))
}

impl VlmPlanner {
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        if !dir.join("config.json").exists() {
            anyhow::bail!("{} is not a planner checkpoint (no config.json)", dir.display());
        }
        let cfg: VlmConfig = read_json(dir, "config.json")?;
        cfg.validate().map_err(|e| invalid(dir, format!("config.json: {e}")))?;
        let meta: CheckpointMeta = read_json(dir, "meta.json")?;
        let tokenizer = PlanTokenizer::load(&dir.join("tokenizer.json"))?;
        let dev = device();
        let (_, _, net) = load_net(dir, &cfg, tokenizer.vocab_size(), &dev)?;
        Ok(Self { cfg, meta, tokenizer, net, dev })
    }

    pub(crate) fn from_parts(cfg: VlmConfig, meta: CheckpointMeta, tokenizer: PlanTokenizer, net: VlmNet, dev: Device) -> Self {
        Self { cfg, meta, tokenizer, net, dev }
    }

    /// Answers `prompt` about the image and parses the answer.
    pub fn plan(&self, img: &Rgb, prompt: &str, decoding: Decoding) -> anyhow::Result<VlmAnswer> {
        let t0 = std::time::Instant::now();
        let object = crate::heuristic::object_of_prompt(prompt).unwrap_or_default();
        let sentence = self.answer(&resize_rgb(img, self.cfg.vision.image_size), prompt, &object, decoding)?;
        let parsed = parse(&sentence);
        Ok(VlmAnswer { sentence, parsed, ms: t0.elapsed().as_secs_f64() * 1e3 })
    }

    /// The decoded answer for an image already at the input size.
    pub fn answer(&self, image: &[u8], prompt: &str, object: &str, decoding: Decoding) -> anyhow::Result<String> {
        let ctx = Ctx::eval();
        let prefix = self.net.encode_image(&image_batch(&[image], self.cfg.vision.image_size, &self.dev)?, &ctx)?;
        let start = self.tokenizer.prompt_ids(prompt)?;
        let max = self.cfg.decoder.max_text;
        if start.len() >= max {
            anyhow::bail!("the prompt '{prompt}' is {} tokens, the decoder holds {max}", start.len());
        }
        let ids = match decoding {
            Decoding::Greedy => self.beam(&prefix, &start, 1)?,
            Decoding::Beam(k) => self.beam(&prefix, &start, k.max(1))?,
        };
        Ok(self.tokenizer.decode(&ids[start.len()..], object))
    }

    /// Beam search (width 1 is greedy) over the answer; scores are summed log-probabilities
    /// normalized by length, so short answers are not favoured.
    fn beam(&self, prefix: &Tensor, start: &[u32], width: usize) -> anyhow::Result<Vec<u32>> {
        let ctx = Ctx::eval();
        let max = self.cfg.decoder.max_text;
        let eos = self.tokenizer.eos;
        let mut beams: Vec<(Vec<u32>, f64)> = vec![(start.to_vec(), 0.0)];
        let mut done: Vec<(Vec<u32>, f64)> = vec![];
        while !beams.is_empty() && beams[0].0.len() < max {
            let n = beams.len();
            let t = beams[0].0.len();
            let toks: Vec<u32> = beams.iter().flat_map(|b| b.0.iter().copied()).collect();
            let tokens = Tensor::from_vec(toks, (n, t), &self.dev)?;
            let p = prefix.repeat((n, 1, 1))?;
            let logits = self.net.logits(&p, &tokens, &ctx)?.narrow(1, t - 1, 1)?.squeeze(1)?;
            let logp: Vec<Vec<f32>> = candle_nn::ops::log_softmax(&logits, D::Minus1)?.to_vec2()?;
            let mut cand: Vec<(usize, u32, f64)> = vec![];
            for (bi, row) in logp.iter().enumerate() {
                let mut idx: Vec<usize> = (0..row.len()).collect();
                idx.sort_by(|&a, &b| row[b].total_cmp(&row[a]));
                for &i in idx.iter().take(width) {
                    cand.push((bi, i as u32, beams[bi].1 + row[i] as f64));
                }
            }
            cand.sort_by(|a, b| b.2.total_cmp(&a.2));
            // The best `width` continuations survive, finished (EOS) or not.
            let mut next = vec![];
            for (bi, tok, score) in cand.into_iter().take(width) {
                let mut seq = beams[bi].0.clone();
                seq.push(tok);
                if tok == eos {
                    done.push((seq, score));
                } else {
                    next.push((seq, score));
                }
            }
            beams = next;
        }
        done.extend(beams);
        let norm = |s: &(Vec<u32>, f64)| s.1 / (s.0.len() - start.len()).max(1) as f64;
        done.sort_by(|a, b| norm(b).total_cmp(&norm(a)));
        Ok(done.into_iter().next().map(|d| d.0).unwrap_or_else(|| start.to_vec()))
    }
}
