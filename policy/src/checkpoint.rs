//! Checkpoints: a directory with `model.safetensors` (EMA weights, used for evaluation),
//! `raw.safetensors` (the raw weights, for resuming), `config.json`, `normalizer.json` and
//! `meta.json` (step, loss, the target return). Loading into the wrong architecture or
//! shape is refused with what was expected and what was found.

use crate::config::PolicyConfig;
use crate::data::Normalizer;
use candle_core::{Device, Tensor, Var};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub step: usize,
    pub loss: f64,
    /// The return-to-go the policy is conditioned on at the start of an episode.
    pub target_return: f64,
    pub episodes: usize,
    pub frames: usize,
}

pub use dexdiff_nn::checkpoint::{invalid, CheckpointError};

pub fn save(dir: &Path, cfg: &PolicyConfig, norm: &Normalizer, meta: &CheckpointMeta, vars: &[(String, Var)], ema: &[Tensor]) -> anyhow::Result<()> {
    // Written into a sibling directory and renamed, so a crash never leaves half a checkpoint.
    let tmp = dir.with_extension("tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp)?;
    let ema_map: HashMap<String, Tensor> = vars.iter().zip(ema).map(|((n, _), t)| (n.clone(), t.clone())).collect();
    let raw_map: HashMap<String, Tensor> = vars.iter().map(|(n, v)| (n.clone(), v.as_tensor().clone())).collect();
    candle_core::safetensors::save(&ema_map, tmp.join("model.safetensors"))?;
    candle_core::safetensors::save(&raw_map, tmp.join("raw.safetensors"))?;
    std::fs::write(tmp.join("config.json"), serde_json::to_string_pretty(cfg)?)?;
    std::fs::write(tmp.join("normalizer.json"), serde_json::to_string_pretty(norm)?)?;
    std::fs::write(tmp.join("meta.json"), serde_json::to_string_pretty(meta)?)?;
    let _ = std::fs::remove_dir_all(dir);
    std::fs::rename(&tmp, dir)?;
    Ok(())
}

fn read_json<T: for<'de> Deserialize<'de>>(dir: &Path, file: &str) -> Result<T, CheckpointError> {
    let p = dir.join(file);
    let s = std::fs::read_to_string(&p).map_err(|e| invalid(dir, format!("{file}: {e}")))?;
    serde_json::from_str(&s).map_err(|e| invalid(dir, format!("{file}: {e}")))
}

pub fn load_config(dir: &Path) -> Result<PolicyConfig, CheckpointError> {
    read_json(dir, "config.json")
}

pub fn load_meta(dir: &Path) -> Result<(Normalizer, CheckpointMeta), CheckpointError> {
    Ok((read_json(dir, "normalizer.json")?, read_json(dir, "meta.json")?))
}

/// Loads `file` into `vars`, checking names and shapes against the network.
pub fn load_into(dir: &Path, file: &str, cfg: &PolicyConfig, vars: &[(String, Var)], dev: &Device) -> Result<Vec<Tensor>, CheckpointError> {
    dexdiff_nn::checkpoint::load_checked(dir, file, cfg.method.as_str(), vars, dev)
}

pub struct TrainingState {
    pub step: usize,
    pub ema: Vec<Tensor>,
}

/// For resuming: raw weights into `vars`, plus the EMA weights and the step.
pub fn load_training_state(dir: &Path, cfg: &PolicyConfig, vars: &[(String, Var)], dev: &Device) -> anyhow::Result<TrainingState> {
    let saved = load_config(dir)?;
    if saved.method != cfg.method {
        anyhow::bail!("cannot resume: {} holds a {} run, this is {}", dir.display(), saved.method.as_str(), cfg.method.as_str());
    }
    let raw = load_into(dir, "raw.safetensors", cfg, vars, dev)?;
    for ((_, v), t) in vars.iter().zip(&raw) {
        v.set(t)?;
    }
    let ema = load_into(dir, "model.safetensors", cfg, vars, dev)?;
    let (_, meta) = load_meta(dir)?;
    Ok(TrainingState { step: meta.step, ema })
}
