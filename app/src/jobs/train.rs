//! `train`: one method on one dataset, into a run directory (config, loss log, checkpoint).

use super::Progress;
use dexdiff_core::dataset::Dataset;
use dexdiff_policy::data::Trajectories;
use dexdiff_policy::train::{train, TrainReport};
use dexdiff_policy::{Method, PolicyConfig};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainJob {
    pub method: Method,
    pub data: PathBuf,
    pub out: PathBuf,
    pub preset: String,
    pub steps: Option<usize>,
    pub batch_size: Option<usize>,
    pub lr: Option<f64>,
    pub checkpoint_every: Option<usize>,
    pub seed: u64,
    pub strategy: Option<String>,
    pub resume: bool,
    /// Data-parallel training threads (each takes a part of every batch).
    #[serde(default = "one")]
    pub threads: usize,
}

fn one() -> usize {
    1
}

pub fn config_for(job: &TrainJob) -> anyhow::Result<PolicyConfig> {
    let mut cfg = PolicyConfig::preset(job.method, &job.preset, dexdiff_core::ObservationLayout::DIM, dexdiff_core::obs::ActionLayout::DIM)
        .map_err(anyhow::Error::msg)?;
    if let Some(s) = job.steps {
        cfg.train.steps = s;
        cfg.train.warmup_steps = cfg.train.warmup_steps.min(s / 10 + 1);
    }
    if let Some(b) = job.batch_size {
        cfg.train.batch_size = b;
    }
    if let Some(lr) = job.lr {
        cfg.train.lr = lr;
    }
    if let Some(n) = job.checkpoint_every {
        cfg.train.checkpoint_every = n;
    }
    cfg.seed = job.seed;
    cfg.strategy = job.strategy.clone();
    Ok(cfg)
}

pub fn run(job: &TrainJob, progress: &dyn Progress) -> anyhow::Result<TrainReport> {
    // At these model sizes candle's threads cost more than they give (measured: 1 thread
    // trains GCAD 1.6x faster than 2); `threads` splits each batch across threads instead.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let ds = Dataset::open(&job.data)?;
    let data = Trajectories::from_dataset(&ds, job.strategy.as_deref());
    if data.episodes.is_empty() {
        anyhow::bail!(
            "{}: no episodes{}",
            job.data.display(),
            job.strategy.as_ref().map(|s| format!(" with strategy {s} (it has: {})", ds.tasks.join(", "))).unwrap_or_default()
        );
    }
    let cfg = config_for(job)?;
    std::fs::create_dir_all(&job.out)?;
    std::fs::write(job.out.join("job.json"), serde_json::to_string_pretty(job)?)?;
    let resume = job.out.join("checkpoint");
    let resume = (job.resume && resume.exists()).then_some(resume);
    progress.start(&format!("train {}", job.method.as_str()), cfg.train.steps as u64);
    let start = resume.as_ref().and_then(|r| dexdiff_policy::checkpoint::load_meta(r).ok()).map(|m| m.1.step).unwrap_or(0);
    progress.advance(start as u64);
    let report = train(&cfg, &data, &job.out, resume.as_deref(), job.threads, |_, loss| {
        progress.advance(1);
        progress.set_message(&format!("loss {loss:.4}"));
        !progress.cancelled()
    })?;
    progress.finish();
    Ok(report)
}

pub fn summary(r: &TrainReport) -> String {
    format!(
        "trained {} for {} steps (from {}) on {} episodes / {} frames: final loss {:.4}, {:.0} samples/s on {} threads, {} parameters, {:.0} s; target return {:.3}; checkpoint {}",
        r.method.as_str(),
        r.steps,
        r.start_step,
        r.episodes,
        r.frames,
        r.final_loss,
        r.samples_per_s,
        r.threads,
        r.parameters,
        r.wall_time_s,
        r.target_return,
        r.checkpoint
    )
}
