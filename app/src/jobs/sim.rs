//! `sim`: run a scene with a simple controller and report the final metrics; optionally
//! render the last (or, with 0 steps, the start) state to a PNG.

use super::Progress;
use crate::record::{DenoiseTrace, RolloutRecorder, StepRecord};
use dexdiff_core::PlanTuple;
use dexdiff_policy::{Controller, Policy};
use dexdiff_sim::expert::{self, Expert, NoiseConfig};
use dexdiff_sim::render::{Renderer, View};
use dexdiff_sim::{scenarios, Env, EnvConfig, EpisodeInfo, RobotSource, StepResult};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SimPolicy {
    /// Zero actions: the arm holds its start pose.
    Zero,
    /// Uniform random actions in [-1, 1] (seeded).
    Random,
    /// The scripted expert for the scene's optimal plan.
    Expert,
    /// A trained policy (needs a checkpoint).
    Policy,
}

/// Who acts in a rollout: the one piece of code the `sim` job and the studio's Rollout panel share.
pub enum Actor {
    Zero,
    Random(ChaCha8Rng),
    Expert(Box<dyn Expert + Send>),
    Policy(Box<Controller>),
}

impl Actor {
    /// An actor for an env that was just reset to `plan`; a policy is asked for `target` return
    /// (None: its checkpoint's target) and keeps denoising traces when `trace` is set.
    pub fn new(kind: SimPolicy, env: &Env, plan: &PlanTuple, seed: u64, policy: Option<Arc<Policy>>, target: Option<f64>, trace: bool) -> anyhow::Result<Self> {
        Ok(match kind {
            SimPolicy::Zero => Actor::Zero,
            SimPolicy::Random => Actor::Random(ChaCha8Rng::seed_from_u64(seed ^ 0x5EED)),
            SimPolicy::Expert => Actor::Expert(expert::for_plan(env, plan, NoiseConfig::NONE, seed)),
            SimPolicy::Policy => {
                let policy = policy.ok_or_else(|| anyhow::anyhow!("a policy rollout needs a checkpoint"))?;
                let mut c = Controller::new(policy, seed);
                c.trace = trace;
                c.reset(target);
                Actor::Policy(Box::new(c))
            }
        })
    }

    /// A policy's current return-to-go (right after `new`: the target it was given).
    pub fn return_to_go(&self) -> Option<f64> {
        match self {
            Actor::Policy(c) => Some(c.rtg),
            _ => None,
        }
    }

    /// The next action and, for a policy, the return-to-go it was conditioned on; with a new
    /// chunk sampled (and tracing on), its denoising trace.
    pub fn act(&mut self, env: &Env, obs: &[f64], prev_reward: Option<f64>) -> anyhow::Result<(Vec<f64>, Option<f64>, Option<DenoiseTrace>)> {
        Ok(match self {
            Actor::Zero => (vec![0.0; 6], None, None),
            Actor::Random(rng) => ((0..6).map(|_| rng.gen_range(-1.0..1.0)).collect(), None, None),
            Actor::Expert(e) => (e.act(env).to_vec(), None, None),
            Actor::Policy(c) => {
                let before = c.samples_drawn();
                let a = c.act(obs, prev_reward)?;
                let trace = (c.samples_drawn() != before).then(|| c.last_sample.as_ref()).flatten().filter(|s| !s.trace.is_empty()).map(|s| {
                    let tcp = env.tcp_pose().pos;
                    DenoiseTrace {
                        step: env.step_count,
                        tcp_pos: [tcp.x, tcp.y, tcp.z],
                        max_translation: env.spec().controller.max_translation,
                        iterations: s.trace.clone(),
                        first_executed: c.policy.cfg.obs_horizon - 1,
                        executed: c.policy.cfg.action_horizon,
                    }
                });
                (a, Some(c.rtg), trace)
            }
        })
    }
}

/// The recorder's view of a step just taken.
pub fn step_record(env: &Env, r: &StepResult, return_so_far: f64, rtg: Option<f64>) -> StepRecord {
    let h = env.object_params().half_extents();
    StepRecord {
        step: env.step_count,
        tcp: env.tcp_pose(),
        object: env.object_pose(),
        goal: env.goal_pose_world(),
        object_half_extents: [h.x, h.y, h.z],
        reward: r.reward,
        return_so_far,
        rtg,
        distance: r.distance_error,
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SimConfig {
    pub scenario: String,
    pub seed: u64,
    pub policy: SimPolicy,
    /// Actions to run; None = the scene's horizon (the episode ends with close-and-lift).
    pub steps: Option<usize>,
    pub render: Option<PathBuf>,
    pub camera: String,
    pub width: usize,
    pub height: usize,
    pub robot: Option<PathBuf>,
    /// The policy checkpoint for `policy = policy`.
    #[serde(default)]
    pub checkpoint: Option<PathBuf>,
    /// Record the rollout to this rerun `.rrd`.
    #[serde(default)]
    pub rrd: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SimReport {
    pub scenario: String,
    pub seed: u64,
    pub policy: SimPolicy,
    pub robot: String,
    pub steps: usize,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub distance_error: f64,
    pub pos_error_m: f64,
    pub rot_error_rad: f64,
    pub episode_return: f64,
    /// Set when the run reached the horizon (and so ran the close-and-lift routine).
    pub episode: Option<EpisodeInfo>,
    pub render: Option<PathBuf>,
    pub rrd: Option<PathBuf>,
    pub plan: String,
}

impl SimReport {
    pub fn summary(&self) -> String {
        let outcome = match &self.episode {
            Some(e) => format!("success={} lift={:.3} m", e.success, e.lift_height),
            None => "episode not finished".to_string(),
        };
        format!(
            "sim {} seed {} ({:?}, {} steps, plan {}): D={:.3} (ΔT={:.3} m, ΔR={:.3} rad), {}, return {:.3}{}",
            self.scenario,
            self.seed,
            self.policy,
            self.steps,
            self.plan,
            self.distance_error,
            self.pos_error_m,
            self.rot_error_rad,
            outcome,
            self.episode_return,
            self.render.as_ref().map(|p| format!(", rendered {}", p.display())).unwrap_or_default()
                + &self.rrd.as_ref().map(|p| format!(", recorded {}", p.display())).unwrap_or_default()
        )
    }
}

pub fn run(cfg: &SimConfig, progress: &dyn Progress) -> anyhow::Result<SimReport> {
    let spec = scenarios::load(&cfg.scenario)?;
    let robot = cfg.robot.clone().map(RobotSource::External).unwrap_or(RobotSource::Builtin);
    let robot_name = robot.describe();
    let mut env = Env::new(EnvConfig { spec, robot })?;
    let t0 = std::time::Instant::now();
    env.reset(cfg.seed)?;
    let steps = cfg.steps.unwrap_or(env.spec().horizon).min(env.spec().horizon);
    let mut ret = 0.0;
    let mut episode = None;
    let plan = env.plan.clone();
    let policy = match (cfg.policy, &cfg.checkpoint) {
        (SimPolicy::Policy, Some(dir)) => Some(Arc::new(Policy::load(&super::eval::checkpoint_dir(dir.clone()), None)?)),
        (SimPolicy::Policy, None) => anyhow::bail!("--policy policy needs --checkpoint RUN"),
        _ => None,
    };
    let mut recorder: Option<Box<dyn RolloutRecorder>> = cfg.rrd.as_deref().map(crate::record::open_rrd).transpose()?;
    let mut actor = Actor::new(cfg.policy, &env, &plan, cfg.seed, policy, None, recorder.is_some())?;
    if let Some(r) = &mut recorder {
        r.begin(&env.spec().name, cfg.seed, &plan.to_string(), &format!("{:?}", cfg.policy).to_lowercase());
    }
    let mut obs = env.observation();
    let mut prev = None;
    progress.start("sim", steps as u64);
    for _ in 0..steps {
        if progress.cancelled() {
            anyhow::bail!("cancelled after {} steps", env.step_count);
        }
        let (a, rtg, trace) = actor.act(&env, &obs, prev)?;
        if let (Some(r), Some(t)) = (&mut recorder, &trace) {
            r.denoise(t);
        }
        let r = env.step(&a)?;
        ret += r.reward;
        prev = Some(r.reward);
        if let Some(rec) = &mut recorder {
            rec.step(&step_record(&env, &r, ret, rtg));
            if let Some(info) = &r.episode {
                rec.end(info);
            }
        }
        obs = r.obs;
        if r.episode.is_some() {
            episode = r.episode;
        }
        progress.advance(1);
    }
    progress.finish();
    let wall = t0.elapsed().as_secs_f64();
    let (dt, dr, d) = match &episode {
        Some(e) => (e.pos_error, e.rot_error, e.distance_error),
        None => env.current_errors(),
    };
    if let Some(path) = &cfg.render {
        let cam = env.world.idx.camera(&cfg.camera).ok_or_else(|| {
            anyhow::anyhow!("no camera '{}' in {} (cameras: {:?})", cfg.camera, env.spec().name, env.world.idx.cameras.iter().map(|c| &c.0).collect::<Vec<_>>())
        })?;
        let mut r = Renderer::new(env.world.model(), cfg.width, cfg.height)?;
        r.set_view(env.world.model(), View::Fixed(cam));
        let img = r.render(&mut env.world.data)?;
        img.save_png(path)?;
        std::fs::write(path.with_extension("config.json"), serde_json::to_string_pretty(cfg)?)?;
    }
    Ok(SimReport {
        scenario: env.spec().name.clone(),
        seed: cfg.seed,
        policy: cfg.policy,
        robot: robot_name,
        steps: env.step_count,
        sim_time_s: env.sim_time(),
        wall_time_s: wall,
        distance_error: d,
        pos_error_m: dt,
        rot_error_rad: dr,
        episode_return: ret,
        episode,
        render: cfg.render.clone(),
        rrd: cfg.rrd.clone(),
        plan: env.plan.to_string(),
    })
}
