//! `eval`: closed-loop rollouts of a policy in a scene, scored by the env (success, D).
//! Evaluation seeds start at `EVAL_SEED_BASE`, so they never meet a collected one.

use super::{parallel_map, Progress};
use dexdiff_core::PlanTuple;
use dexdiff_policy::{Controller, Policy};
use dexdiff_sim::collect::EVAL_SEED_BASE;
use dexdiff_sim::{scenarios, Env, EnvConfig, EpisodeInfo, RobotSource};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalJob {
    pub scenario: String,
    pub checkpoint: PathBuf,
    pub episodes: usize,
    pub seed: u64,
    pub threads: usize,
    /// The plan the policy executes (default: the scene's optimal plan, i.e. the oracle planner).
    pub plan: Option<String>,
    /// Shard i of n: this process runs episodes i, i+n, i+2n, ...
    pub shard: (usize, usize),
    /// Override the checkpoint's sampler ("ddpm" or "ddim") and its number of steps.
    pub sampler: Option<(String, usize)>,
    /// Write the report (every episode's record) here as JSON, the job's config beside it.
    #[serde(default)]
    pub out: Option<PathBuf>,
    /// Who plans each episode from its start image when `plan` is None: "oracle" or "heuristic".
    #[serde(default = "oracle")]
    pub planner: String,
    /// The vision-language planner's checkpoint for `planner = "vlm"` (default: the one that ships).
    #[serde(default)]
    pub planner_checkpoint: Option<PathBuf>,
}

fn oracle() -> String {
    "oracle".into()
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalReport {
    pub scenario: String,
    pub method: String,
    pub checkpoint: PathBuf,
    pub plan: String,
    #[serde(default = "oracle")]
    pub planner: String,
    pub episodes: Vec<EpisodeInfo>,
    pub successes: usize,
    pub success_rate: f64,
    /// Wilson 95% interval of the success rate.
    pub ci95: (f64, f64),
    #[serde(deserialize_with = "dexdiff_core::f64_or_nan")]
    pub mean_distance_error: f64,
    pub wall_time_s: f64,
    pub episodes_per_s: f64,
}

/// "i/n" → (i, n) with i < n.
pub fn parse_shard(s: &str) -> anyhow::Result<(usize, usize)> {
    s.split_once('/')
        .and_then(|(i, n)| Some((i.trim().parse().ok()?, n.trim().parse().ok()?)))
        .filter(|(i, n): &(usize, usize)| *n > 0 && i < n)
        .ok_or_else(|| anyhow::anyhow!("--shard takes i/n with i < n, e.g. 0/4 (got '{s}')"))
}

/// A run directory or its checkpoint folder → the checkpoint folder.
pub fn checkpoint_dir(p: PathBuf) -> PathBuf {
    if p.join("checkpoint").is_dir() {
        p.join("checkpoint")
    } else {
        p
    }
}

/// The GCAD checkpoint that ships for a built-in scene (`assets/models/<scene>-gcad`), if any.
/// `scripts/train-default-models.sh` retrains them.
pub fn default_checkpoint(scene: &str) -> Option<PathBuf> {
    shipped_model(scene, dexdiff_policy::Method::Gcad)
}

/// The model of `method` that ships for a built-in scene (`assets/models/<scene>-<method>`):
/// GCAD and DT ship for all four.
pub fn shipped_model(scene: &str, method: dexdiff_policy::Method) -> Option<PathBuf> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/models").join(format!("{scene}-{}", method.as_str()));
    dir.join("config.json").is_file().then_some(dir)
}

/// Wilson score interval at 95% for k successes out of n.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959964f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * ((p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt()) / d;
    ((c - h).max(0.0), (c + h).min(1.0))
}

pub fn run(job: &EvalJob, progress: &dyn Progress) -> anyhow::Result<EvalReport> {
    // Batch-1 inference gains nothing from threads inside candle; the workers are the parallelism.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let spec = scenarios::load(&job.scenario)?;
    let plan: PlanTuple = match &job.plan {
        Some(p) => p.parse().map_err(anyhow::Error::msg)?,
        None => dexdiff_sim::env::default_plan(&spec),
    };
    let method = dexdiff_policy::checkpoint::load_config(&job.checkpoint)?.method.as_str().to_string();
    let (i, n) = job.shard;
    let indices: Vec<usize> = (0..job.episodes).filter(|e| e % n == i).collect();
    let image_planner = match (job.plan.is_none(), job.planner.as_str()) {
        (false, _) | (true, "oracle") => None,
        (true, name) => Some(super::planner::ImagePlanner::load(name, job.planner_checkpoint.as_deref())?),
    };
    let t0 = std::time::Instant::now();
    progress.start("eval", indices.len() as u64);
    let episodes = parallel_map(
        indices.len(),
        job.threads,
        progress,
        || -> anyhow::Result<(Env, Arc<Policy>, Option<dexdiff_sim::render::Renderer>)> {
            let mut policy = Policy::load(&job.checkpoint, None)?;
            if let Some((s, n)) = &job.sampler {
                policy.cfg.sampler = s.clone();
                policy.cfg.inference_steps = *n;
                policy.cfg.validate().map_err(anyhow::Error::msg)?;
            }
            let env = Env::new(EnvConfig { spec: spec.clone(), robot: RobotSource::Builtin })?;
            let renderer = image_planner.is_some().then(|| dexdiff_sim::render::Renderer::new(env.world.model(), 224, 224)).transpose()?;
            Ok((env, Arc::new(policy), renderer))
        },
        |(env, policy, renderer), k| -> anyhow::Result<EpisodeInfo> {
            let e = indices[k];
            let seed = EVAL_SEED_BASE + job.seed * dexdiff_sim::collect::SEEDS_PER_DATASET + e as u64;
            let plan = match renderer {
                Some(r) => match super::planner::plan_start_state(env, r, seed, image_planner.as_ref().expect("a renderer only with an image planner"))?.0.plan
                {
                    Some(p) => p,
                    // No plan: the episode fails as it stands (the policy is not run).
                    None => return Ok(no_plan_episode(env, seed)),
                },
                None => plan.clone(),
            };
            rollout(env, policy, &plan, seed)
        },
    )?;
    progress.finish();
    let report = EvalReport::of_episodes(
        EvalIdentity {
            scenario: spec.name.clone(),
            method,
            checkpoint: job.checkpoint.clone(),
            plan: if image_planner.is_some() { job.planner.clone() } else { plan.to_string() },
            planner: if job.plan.is_some() { "given".into() } else { job.planner.clone() },
        },
        episodes,
        t0.elapsed().as_secs_f64(),
    );
    if let Some(path) = &job.out {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(path, serde_json::to_string_pretty(&report)?)?;
        std::fs::write(path.with_extension("config.json"), serde_json::to_string_pretty(job)?)?;
    }
    Ok(report)
}

fn no_plan_episode(env: &Env, seed: u64) -> EpisodeInfo {
    EpisodeInfo {
        seed,
        plan: "none".into(),
        steps: 0,
        success: false,
        distance_error: f64::NAN,
        pos_error: f64::NAN,
        rot_error: f64::NAN,
        lift_height: 0.0,
        both_fingers: false,
        object_tilt: env.object_tilt(),
        episode_return: 0.0,
    }
}

/// Joins shard reports of one evaluation (same scene, method, checkpoint, planner and plan).
pub fn merge(paths: &[PathBuf]) -> anyhow::Result<EvalReport> {
    let mut reports = vec![];
    for p in paths {
        let r: EvalReport = serde_json::from_str(&std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?)
            .map_err(|e| anyhow::anyhow!("{}: not an eval report: {e}", p.display()))?;
        reports.push((p, r));
    }
    let (p0, first) = &reports[0];
    let key = |r: &EvalReport| (r.scenario.clone(), r.method.clone(), r.checkpoint.clone(), r.planner.clone(), r.plan.clone());
    let mut episodes: Vec<EpisodeInfo> = vec![];
    let mut wall = 0.0f64;
    for (p, r) in &reports {
        if key(r) != key(first) {
            anyhow::bail!("{} is another evaluation than {} ({:?} vs {:?})", p.display(), p0.display(), key(r), key(first));
        }
        for e in &r.episodes {
            if episodes.iter().any(|x| x.seed == e.seed) {
                anyhow::bail!("{}: episode seed {} is in two shards", p.display(), e.seed);
            }
            episodes.push(e.clone());
        }
        wall = wall.max(r.wall_time_s);
    }
    episodes.sort_by_key(|e| e.seed);
    let id = EvalIdentity {
        scenario: first.scenario.clone(),
        method: first.method.clone(),
        checkpoint: first.checkpoint.clone(),
        plan: first.plan.clone(),
        planner: first.planner.clone(),
    };
    Ok(EvalReport::of_episodes(id, episodes, wall))
}

/// What an evaluation is of: the fields shards must share.
pub struct EvalIdentity {
    pub scenario: String,
    pub method: String,
    pub checkpoint: PathBuf,
    pub plan: String,
    pub planner: String,
}

impl EvalReport {
    /// The report of `episodes`: success rate, its Wilson interval, mean D.
    pub fn of_episodes(id: EvalIdentity, episodes: Vec<EpisodeInfo>, wall_time_s: f64) -> Self {
        let successes = episodes.iter().filter(|e| e.success).count();
        // Episodes without a plan have no distance; the success rate counts them as failures.
        let scored: Vec<f64> = episodes.iter().map(|e| e.distance_error).filter(|d| d.is_finite()).collect();
        EvalReport {
            scenario: id.scenario,
            method: id.method,
            checkpoint: id.checkpoint,
            plan: id.plan,
            planner: id.planner,
            successes,
            success_rate: successes as f64 / episodes.len().max(1) as f64,
            ci95: wilson(successes, episodes.len()),
            mean_distance_error: scored.iter().sum::<f64>() / scored.len().max(1) as f64,
            wall_time_s,
            episodes_per_s: episodes.len() as f64 / wall_time_s.max(1e-9),
            episodes,
        }
    }
}

/// One closed-loop episode of `policy` executing `plan`.
pub fn rollout(env: &mut Env, policy: &Arc<Policy>, plan: &PlanTuple, seed: u64) -> anyhow::Result<EpisodeInfo> {
    let mut obs = env.reset_with_plan(seed, plan.clone())?;
    let mut ctl = Controller::new(policy.clone(), seed);
    ctl.reset(None);
    let mut prev = None;
    loop {
        let a = ctl.act(&obs, prev)?;
        let r = env.step(&a)?;
        prev = Some(r.reward);
        obs = r.obs;
        if let Some(info) = r.episode {
            return Ok(info);
        }
    }
}

pub fn summary(r: &EvalReport) -> String {
    format!(
        "eval {} on {} ({}): {}/{} succeeded ({:.0}%, 95% CI {:.0}–{:.0}%), mean D {:.3}, {:.2} episodes/s",
        r.method,
        r.scenario,
        r.plan,
        r.successes,
        r.episodes.len(),
        100.0 * r.success_rate,
        100.0 * r.ci95.0,
        100.0 * r.ci95.1,
        r.mean_distance_error,
        r.episodes_per_s
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn wilson_interval_matches_reference_values() {
        // 7/10: (0.3968, 0.8922); 35/35: (0.9011, 1.0) (standard tables).
        let (lo, hi) = super::wilson(7, 10);
        assert!((lo - 0.3968).abs() < 1e-3 && (hi - 0.8922).abs() < 1e-3, "{lo} {hi}");
        let (lo, hi) = super::wilson(35, 35);
        assert!((lo - 0.9011).abs() < 1e-3 && (hi - 1.0).abs() < 1e-9, "{lo} {hi}");
    }
}
