//! Training the planner from scratch (tokenizer, then every weight) and fine-tuning only
//! LoRA adapters on a new corpus, both with next-token cross-entropy on (image, prompt,
//! answer), AdamW, warm-up plus cosine learning rate and gradient clipping.

use super::config::{LoraConfig, VlmConfig};
use super::model::VlmNet;
use super::text::{mask_object, PlanTokenizer};
use super::{device, image_batch, load_net, CheckpointMeta, Decoding, Sample, VlmPlanner};
use crate::language::parse;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use dexdiff_nn::optim::{clip_grad_norm, sorted_vars, warmup_cosine};
use dexdiff_nn::Ctx;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

#[derive(Debug, Clone, Serialize)]
pub struct TrainReport {
    pub steps: usize,
    pub final_loss: f64,
    pub wall_time_s: f64,
    pub samples_per_s: f64,
    /// Trained parameters (for a fine-tune: the adapters only) and all of them.
    pub trained_parameters: usize,
    pub parameters: usize,
    pub train_samples: usize,
    pub val_images: usize,
    pub val_tuple_accuracy: Option<f64>,
    pub checkpoint: String,
}

/// Fine-tuning settings: the adapter and the run (the architecture comes from the base).
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct FinetuneOptions {
    pub lora: LoraConfig,
    pub steps: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub seed: u64,
    pub val_images: usize,
}

impl Default for FinetuneOptions {
    fn default() -> Self {
        Self { lora: LoraConfig { rank: 8, alpha: 16.0 }, steps: 600, batch_size: 32, lr: 2e-3, seed: 0, val_images: 200 }
    }
}

/// GPT-style initialization from the seed: N(0, 0.02) for matrices, norms at 1, biases at 0,
/// LoRA's A uniform and B zero (so an adapter starts as the identity).
fn init(vars: &[(String, Var)], seed: u64) -> candle_core::Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7e11);
    for (name, var) in vars {
        let n = var.elem_count();
        let v: Vec<f32> = if name.ends_with("lora_b") || (var.rank() == 1 && !name.ends_with("weight")) {
            vec![0.0; n]
        } else if var.rank() == 1 {
            vec![1.0; n]
        } else if name.ends_with("lora_a") {
            let b = 1.0 / (var.dims()[1] as f64).sqrt();
            (0..n).map(|_| rng.gen_range(-b..b) as f32).collect()
        } else {
            randn(&mut rng, n).into_iter().map(|x| x * 0.02).collect()
        };
        var.set(&Tensor::from_vec(v, var.shape(), var.device())?)?;
    }
    Ok(())
}

pub(crate) fn randn(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| {
            // Box–Muller.
            let (u, v): (f64, f64) = (rng.gen_range(1e-12..1.0), rng.gen());
            ((-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()) as f32
        })
        .collect()
}

struct Encoded {
    tokens: Vec<Vec<u32>>,
    scored: Vec<Vec<f32>>,
}

fn encode_all(tk: &PlanTokenizer, samples: &[Sample], len: usize, size: usize) -> anyhow::Result<Encoded> {
    let mut e = Encoded { tokens: vec![], scored: vec![] };
    for (i, s) in samples.iter().enumerate() {
        if s.image.len() != 3 * size * size {
            anyhow::bail!("sample {i}: image has {} bytes, the planner takes {size}×{size} RGB ({} bytes)", s.image.len(), 3 * size * size);
        }
        let (t, m) = tk.sequence(&s.prompt, &s.answer, &s.object, len).map_err(|err| anyhow::anyhow!("sample {i}: {err}"))?;
        e.tokens.push(t);
        e.scored.push(m);
    }
    Ok(e)
}

/// A shifted (edges repeated) and brightness-scaled copy of an RGB image.
pub fn augment(img: &[u8], size: usize, shift: usize, brightness: f64, rng: &mut ChaCha8Rng) -> Vec<u8> {
    if shift == 0 && brightness <= 0.0 {
        return img.to_vec();
    }
    let s = shift as i64;
    let (dx, dy) = if s > 0 { (rng.gen_range(-s..=s), rng.gen_range(-s..=s)) } else { (0, 0) };
    let k = if brightness > 0.0 { 1.0 + rng.gen_range(-brightness..brightness) } else { 1.0 };
    let mut out = vec![0u8; img.len()];
    let n = size as i64;
    for y in 0..n {
        let sy = (y - dy).clamp(0, n - 1);
        for x in 0..n {
            let sx = (x - dx).clamp(0, n - 1);
            let (o, i) = (3 * (y * n + x) as usize, 3 * (sy * n + sx) as usize);
            for c in 0..3 {
                out[o + c] = (img[i + c] as f64 * k).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

/// The shared loop: trains `trainable` on `samples` and returns (steps, last loss, seconds).
#[allow(clippy::too_many_arguments)]
fn run_loop(
    net: &VlmNet,
    trainable: &[(String, Var)],
    samples: &[Sample],
    enc: &Encoded,
    cfg: &VlmConfig,
    out: &Path,
    dev: &Device,
    on_step: &mut dyn FnMut(usize, f64) -> bool,
) -> anyhow::Result<(usize, f64, f64)> {
    let t = &cfg.train;
    let (decay, plain): (Vec<_>, Vec<_>) = trainable.iter().partition(|(n, v)| v.rank() >= 2 && !n.ends_with("pos_embed") && !n.ends_with("queries"));
    let params = |wd: f64| ParamsAdamW { lr: t.lr, beta1: 0.9, beta2: 0.95, eps: 1e-8, weight_decay: wd };
    let mut opt_decay = AdamW::new(decay.iter().map(|(_, v)| v.clone()).collect(), params(t.weight_decay))?;
    let mut opt_plain = AdamW::new(plain.iter().map(|(_, v)| v.clone()).collect(), params(0.0))?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let ctx = Ctx::train(cfg.seed);
    let mut log = std::fs::File::create(out.join("loss.csv"))?;
    writeln!(log, "step,loss,lr")?;
    let size = cfg.vision.image_size;
    let len = cfg.decoder.max_text;
    let t0 = std::time::Instant::now();
    let (mut step, mut last) = (0, f64::NAN);
    while step < t.steps {
        let lr = warmup_cosine(t.lr, t.warmup_steps, t.steps, step);
        opt_decay.set_learning_rate(lr);
        opt_plain.set_learning_rate(lr);
        let idx: Vec<usize> = (0..t.batch_size).map(|_| rng.gen_range(0..samples.len())).collect();
        let augmented: Vec<Vec<u8>> = idx.iter().map(|&i| augment(&samples[i].image, size, t.augment_shift, t.augment_brightness, &mut rng)).collect();
        let images = image_batch(&augmented.iter().map(|v| v.as_slice()).collect::<Vec<_>>(), size, dev)?;
        let tokens = Tensor::from_vec(idx.iter().flat_map(|&i| enc.tokens[i].iter().copied()).collect::<Vec<_>>(), (idx.len(), len), dev)?;
        let scored = Tensor::from_vec(idx.iter().flat_map(|&i| enc.scored[i].iter().copied()).collect::<Vec<_>>(), (idx.len(), len), dev)?;
        let loss = net.loss(&images, &tokens, &scored, &ctx)?;
        let mut grads = loss.backward()?;
        clip_grad_norm(&mut grads, trainable, t.grad_clip)?;
        opt_decay.step(&grads)?;
        opt_plain.step(&grads)?;
        last = loss.to_scalar::<f32>()? as f64;
        step += 1;
        if step % 25 == 0 || step == t.steps {
            writeln!(log, "{step},{last:.6},{lr:.3e}")?;
        }
        if !on_step(step, last) {
            break;
        }
    }
    Ok((step, last, t0.elapsed().as_secs_f64()))
}

/// Greedy-decoded tuple accuracy: the parsed answer equals the parsed reference (a plan's
/// tuple, or both saying there is none).
pub fn tuple_accuracy(planner: &VlmPlanner, samples: &[Sample]) -> anyhow::Result<f64> {
    let mut ok = 0;
    for s in samples {
        let answer = planner.answer(&s.image, &s.prompt, &s.object, Decoding::Greedy)?;
        let same = match (parse(&answer), parse(&s.answer)) {
            (Ok(a), Ok(b)) => a.tuple() == b.tuple(),
            _ => false,
        };
        ok += same as usize;
    }
    Ok(ok as f64 / samples.len().max(1) as f64)
}

fn save_tensors(vars: &[(String, Var)], file: &Path) -> anyhow::Result<()> {
    let map: HashMap<String, Tensor> = vars.iter().map(|(n, v)| (n.clone(), v.as_tensor().clone())).collect();
    candle_core::safetensors::save(&map, file)?;
    Ok(())
}

/// Writes a checkpoint directory atomically (a sibling directory, then a rename).
fn write_checkpoint(dir: &Path, write: impl FnOnce(&Path) -> anyhow::Result<()>) -> anyhow::Result<()> {
    let tmp = dir.with_extension("tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp)?;
    write(&tmp)?;
    let _ = std::fs::remove_dir_all(dir);
    std::fs::rename(&tmp, dir)?;
    Ok(())
}

/// Trains a planner from scratch on `samples` into the run directory `out` (checkpoint in
/// `out/checkpoint`); `val` is decoded at the end for the tuple accuracy. `on_step(step, loss)`
/// returns false to stop early (what was trained is still saved).
pub fn train(cfg: &VlmConfig, samples: &[Sample], val: &[Sample], out: &Path, mut on_step: impl FnMut(usize, f64) -> bool) -> anyhow::Result<TrainReport> {
    cfg.validate().map_err(anyhow::Error::msg)?;
    if samples.is_empty() {
        anyhow::bail!("no training samples");
    }
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("config.json"), serde_json::to_string_pretty(cfg)?)?;
    let masked: Vec<String> = samples.iter().map(|s| mask_object(&s.answer, &s.object)).collect();
    let tk = PlanTokenizer::train(samples.iter().map(|s| s.prompt.as_str()).chain(masked.iter().map(|s| s.as_str())))?;
    let enc = encode_all(&tk, samples, cfg.decoder.max_text, cfg.vision.image_size)?;
    let dev = device();
    let vm = VarMap::new();
    let net = VlmNet::new(cfg, tk.vocab_size(), VarBuilder::from_varmap(&vm, DType::F32, &dev), None)?;
    let vars = sorted_vars(&vm);
    init(&vars, cfg.seed)?;
    let (steps, loss, wall) = run_loop(&net, &vars, samples, &enc, cfg, out, &dev, &mut on_step)?;
    let val = &val[..val.len().min(cfg.train.val_images)];
    let mut meta = CheckpointMeta { step: steps, loss, train_samples: samples.len(), val_tuple_accuracy: None, val_images: val.len(), base: None };
    let planner = VlmPlanner::from_parts(cfg.clone(), meta.clone(), tk, net, dev);
    if !val.is_empty() {
        meta.val_tuple_accuracy = Some(tuple_accuracy(&planner, val)?);
    }
    let ckpt = out.join("checkpoint");
    write_checkpoint(&ckpt, |d| {
        save_tensors(&vars, &d.join("model.safetensors"))?;
        planner.tokenizer.save(&d.join("tokenizer.json"))?;
        std::fs::write(d.join("config.json"), serde_json::to_string_pretty(cfg)?)?;
        std::fs::write(d.join("meta.json"), serde_json::to_string_pretty(&meta)?)?;
        Ok(())
    })?;
    let parameters = vars.iter().map(|(_, v)| v.elem_count()).sum();
    Ok(TrainReport {
        steps,
        final_loss: loss,
        wall_time_s: wall,
        samples_per_s: (steps * cfg.train.batch_size) as f64 / wall.max(1e-9),
        trained_parameters: parameters,
        parameters,
        train_samples: samples.len(),
        val_images: val.len(),
        val_tuple_accuracy: meta.val_tuple_accuracy,
        checkpoint: ckpt.display().to_string(),
    })
}

/// Fine-tunes only LoRA adapters on every attention projection of the planner at `base`
/// (its weights stay frozen, its tokenizer is kept) on `samples`, into `out/checkpoint`.
pub fn finetune(
    base: &Path,
    opts: &FinetuneOptions,
    samples: &[Sample],
    val: &[Sample],
    out: &Path,
    mut on_step: impl FnMut(usize, f64) -> bool,
) -> anyhow::Result<TrainReport> {
    let planner = VlmPlanner::load(base)?;
    if planner.cfg.lora.is_some() {
        anyhow::bail!("{} is already a fine-tuned planner; fine-tune its base instead", base.display());
    }
    if samples.is_empty() {
        anyhow::bail!("no fine-tuning samples");
    }
    let mut cfg = planner.cfg.clone();
    cfg.lora = Some(opts.lora.clone());
    cfg.seed = opts.seed;
    cfg.train.steps = opts.steps;
    cfg.train.batch_size = opts.batch_size;
    cfg.train.lr = opts.lr;
    cfg.train.warmup_steps = (opts.steps / 10).max(1);
    cfg.train.val_images = opts.val_images;
    cfg.validate().map_err(anyhow::Error::msg)?;
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("config.json"), serde_json::to_string_pretty(&cfg)?)?;
    std::fs::write(out.join("finetune.json"), serde_json::to_string_pretty(&serde_json::json!({"base": base, "options": opts}))?)?;
    let tk = planner.tokenizer;
    let enc = encode_all(&tk, samples, cfg.decoder.max_text, cfg.vision.image_size)?;
    let dev = device();
    // The base weights as plain tensors (no gradient is computed for them), checked first.
    let (base_vm, _, _) = load_net(base, &planner.cfg, tk.vocab_size(), &dev)?;
    let base_vars = sorted_vars(&base_vm);
    let frozen: HashMap<String, Tensor> = base_vars.iter().map(|(n, v)| (n.clone(), v.as_tensor().detach())).collect();
    let lora_vm = VarMap::new();
    let net =
        VlmNet::new(&cfg, tk.vocab_size(), VarBuilder::from_tensors(frozen, DType::F32, &dev), Some(VarBuilder::from_varmap(&lora_vm, DType::F32, &dev)))?;
    let adapters = sorted_vars(&lora_vm);
    init(&adapters, cfg.seed)?;
    let (steps, loss, wall) = run_loop(&net, &adapters, samples, &enc, &cfg, out, &dev, &mut on_step)?;
    let val = &val[..val.len().min(cfg.train.val_images)];
    let mut meta = CheckpointMeta {
        step: steps,
        loss,
        train_samples: samples.len(),
        val_tuple_accuracy: None,
        val_images: val.len(),
        base: Some(base.display().to_string()),
    };
    let tuned = VlmPlanner::from_parts(cfg.clone(), meta.clone(), tk, net, dev);
    if !val.is_empty() {
        meta.val_tuple_accuracy = Some(tuple_accuracy(&tuned, val)?);
    }
    let ckpt = out.join("checkpoint");
    write_checkpoint(&ckpt, |d| {
        std::fs::copy(base.join("model.safetensors"), d.join("model.safetensors"))?;
        save_tensors(&adapters, &d.join("adapter.safetensors"))?;
        tuned.tokenizer.save(&d.join("tokenizer.json"))?;
        std::fs::write(d.join("config.json"), serde_json::to_string_pretty(&cfg)?)?;
        std::fs::write(d.join("meta.json"), serde_json::to_string_pretty(&meta)?)?;
        Ok(())
    })?;
    Ok(TrainReport {
        steps,
        final_loss: loss,
        wall_time_s: wall,
        samples_per_s: (steps * cfg.train.batch_size) as f64 / wall.max(1e-9),
        trained_parameters: adapters.iter().map(|(_, v)| v.elem_count()).sum(),
        parameters: base_vars.iter().chain(&adapters).map(|(_, v)| v.elem_count()).sum(),
        train_samples: samples.len(),
        val_images: val.len(),
        val_tuple_accuracy: meta.val_tuple_accuracy,
        checkpoint: ckpt.display().to_string(),
    })
}
