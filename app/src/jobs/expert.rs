//! `expert`: the scripted expert's success rate and distance error over many seeds.

use super::{parallel_map, Progress};
use dexdiff_core::PlanTuple;
use dexdiff_sim::expert::{rollout, NoiseConfig};
use dexdiff_sim::{scenarios, Env, EnvConfig, RobotSource};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Debug, Serialize)]
pub struct ExpertReport {
    pub scenario: String,
    pub plan: String,
    pub seeds: usize,
    pub first_seed: u64,
    pub successes: usize,
    pub success_rate: f64,
    pub mean_distance_error: f64,
    pub mean_active_actions: f64,
    pub max_active_actions: usize,
    pub horizon: usize,
    /// Failed seeds by the phase the expert ended in.
    pub failures: BTreeMap<String, Vec<u64>>,
    pub wall_time_s: f64,
}

impl ExpertReport {
    pub fn summary(&self) -> String {
        format!(
            "expert {} {}: {}/{} succeeded ({:.1}%), mean D {:.3}, actions {:.1} mean / {} max of {}, {:.1} s",
            self.scenario,
            self.plan,
            self.successes,
            self.seeds,
            100.0 * self.success_rate,
            self.mean_distance_error,
            self.mean_active_actions,
            self.max_active_actions,
            self.horizon,
            self.wall_time_s
        )
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExpertJob {
    pub scenario: String,
    /// A plan tuple such as "left<book, wall>" (default: the scene's optimal plan).
    pub plan: Option<String>,
    pub seeds: usize,
    pub first_seed: u64,
    pub threads: usize,
}

pub fn run(job: &ExpertJob, progress: &dyn Progress) -> anyhow::Result<ExpertReport> {
    let (seeds, first_seed) = (job.seeds, job.first_seed);
    let spec = scenarios::load(&job.scenario)?;
    let plan: PlanTuple = match &job.plan {
        Some(p) => p.parse().map_err(|e: String| anyhow::anyhow!(e))?,
        None => dexdiff_sim::env::default_plan(&spec),
    };
    let t0 = std::time::Instant::now();
    progress.start("expert", seeds as u64);
    let results = parallel_map(
        seeds,
        job.threads,
        progress,
        || Env::new(EnvConfig { spec: spec.clone(), robot: RobotSource::Builtin }),
        |env, i| rollout(env, &plan, NoiseConfig::NONE, first_seed + i as u64),
    )?;
    progress.finish();
    let successes = results.iter().filter(|r| r.info.success).count();
    let mut failures: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    for r in results.iter().filter(|r| !r.info.success) {
        failures.entry(r.final_phase.to_string()).or_default().push(r.info.seed);
    }
    Ok(ExpertReport {
        scenario: spec.name.clone(),
        plan: plan.to_string(),
        seeds,
        first_seed,
        successes,
        success_rate: successes as f64 / seeds.max(1) as f64,
        mean_distance_error: results.iter().map(|r| r.info.distance_error).sum::<f64>() / seeds.max(1) as f64,
        mean_active_actions: results.iter().map(|r| r.active_actions as f64).sum::<f64>() / seeds.max(1) as f64,
        max_active_actions: results.iter().map(|r| r.active_actions).max().unwrap_or(0),
        horizon: spec.horizon,
        failures,
        wall_time_s: t0.elapsed().as_secs_f64(),
    })
}
