//! `sim`: run a scene with a simple controller and report the final metrics; optionally
//! render the last (or, with 0 steps, the start) state to a PNG.

use super::Progress;
use dexdiff_sim::render::{Renderer, View};
use dexdiff_sim::{scenarios, Env, EnvConfig, EpisodeInfo, RobotSource};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SimPolicy {
    /// Zero actions: the arm holds its start pose.
    Zero,
    /// Uniform random actions in [-1, 1] (seeded).
    Random,
    /// The scripted expert for the scene's optimal plan.
    Expert,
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
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5EED);
    let mut ret = 0.0;
    let mut episode = None;
    let plan = env.plan.clone();
    let mut expert = dexdiff_sim::expert::for_plan(&env, &plan, dexdiff_sim::expert::NoiseConfig::NONE, cfg.seed);
    progress.start("sim", steps as u64);
    for _ in 0..steps {
        if progress.cancelled() {
            anyhow::bail!("cancelled after {} steps", env.step_count);
        }
        let a: [f64; 6] = match cfg.policy {
            SimPolicy::Zero => [0.0; 6],
            SimPolicy::Random => std::array::from_fn(|_| rng.gen_range(-1.0..1.0)),
            SimPolicy::Expert => expert.act(&env),
        };
        let r = env.step(&a)?;
        ret += r.reward;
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
        plan: env.plan.to_string(),
    })
}
