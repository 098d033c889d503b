//! Robot links behind one trait. `SimRobot` is MuJoCo with the policy (or the scripted expert)
//! running closed loop: the default, so the whole flow works on a machine without a robot.

use super::flow::PlanRequest;
use crate::jobs::sim::{Actor, SimPolicy};
use dexdiff_core::Pose;
use dexdiff_policy::Policy;
use dexdiff_sim::{scenarios, Env, EnvConfig, RobotSource};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The state a plan starts from: checked against the preview's right before motion.
/// Positions in metres, orientations as unit quaternions (w, x, y, z), world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartState {
    pub object_pos: [f64; 3],
    pub object_quat: [f64; 4],
    pub tcp_pos: [f64; 3],
    pub tcp_quat: [f64; 4],
}

fn parts(p: &Pose) -> ([f64; 3], [f64; 4]) {
    let q = p.rot.quaternion();
    ([p.pos.x, p.pos.y, p.pos.z], [q.w, q.i, q.j, q.k])
}

impl StartState {
    pub fn of(object: &Pose, tcp: &Pose) -> Self {
        let (object_pos, object_quat) = parts(object);
        let (tcp_pos, tcp_quat) = parts(tcp);
        Self { object_pos, object_quat, tcp_pos, tcp_quat }
    }

    /// How far `self` drifted from `other`: (metres, radians), the worse of object and gripper.
    pub fn drift(&self, other: &StartState) -> (f64, f64) {
        let dp = |a: &[f64; 3], b: &[f64; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        // The angle between two unit quaternions (q and −q are the same rotation).
        let dr = |a: &[f64; 4], b: &[f64; 4]| 2.0 * (a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]).abs().min(1.0).acos();
        (dp(&self.object_pos, &other.object_pos).max(dp(&self.tcp_pos, &other.tcp_pos)), dr(&self.object_quat, &other.object_quat).max(dr(&self.tcp_quat, &other.tcp_quat)))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExecutionReport {
    pub steps: usize,
    /// None when the episode did not reach its end (stopped or failed mid-way).
    pub success: Option<bool>,
    pub distance_error: f64,
    pub episode_return: f64,
    pub stopped: bool,
    /// What the robot said along the way (for the audit log).
    pub responses: Vec<String>,
}

pub trait RobotLink {
    fn name(&self) -> String;
    /// Reads the robot's current start state.
    fn start_state(&mut self) -> anyhow::Result<StartState>;
    /// Executes the plan until it ends, fails or `stop` is set; `on_step(step, distance)` after each action.
    fn execute(&mut self, plan: &PlanRequest, stop: &AtomicBool, on_step: &mut dyn FnMut(usize, f64)) -> anyhow::Result<ExecutionReport>;
    /// Whether the robot is stopped (not moving, nothing queued).
    fn is_stopped(&self) -> bool;
}

/// The simulated robot: a MuJoCo env at the request's scene and seed.
pub struct SimRobot {
    pub env: Env,
    seed: u64,
    moving: bool,
}

impl SimRobot {
    /// The robot's world: `scenario` reset to `seed` (what a real cell would hold in place).
    pub fn new(scenario: &str, seed: u64) -> anyhow::Result<Self> {
        let spec = scenarios::load(scenario)?;
        let mut env = Env::new(EnvConfig { spec, robot: RobotSource::Builtin })?;
        env.reset(seed)?;
        Ok(Self { env, seed, moving: false })
    }
}

/// Loads the policy a request names (None for the scripted expert).
pub fn load_policy(req: &PlanRequest) -> anyhow::Result<Option<Arc<Policy>>> {
    match (&req.controller, &req.checkpoint) {
        (SimPolicy::Policy, Some(c)) => Ok(Some(Arc::new(Policy::load(&crate::jobs::eval::checkpoint_dir(c.clone()), None)?))),
        (SimPolicy::Policy, None) => anyhow::bail!("a policy plan needs a checkpoint"),
        _ => Ok(None),
    }
}

/// Runs `req` closed loop in `env` (already at its start state, the plan's goal set).
/// `on_step(env, distance, reward)` after each action.
pub fn run_closed_loop(env: &mut Env, req: &PlanRequest, policy: Option<Arc<Policy>>, stop: &AtomicBool, on_step: &mut dyn FnMut(&Env, f64, f64)) -> anyhow::Result<ExecutionReport> {
    let mut actor = Actor::new(req.controller, env, &req.plan, req.seed, policy, req.target_return, false)?;
    let mut obs = env.observation();
    let (mut prev, mut ret) = (None, 0.0);
    loop {
        if stop.load(Ordering::SeqCst) {
            return Ok(ExecutionReport { steps: env.step_count, success: None, distance_error: env.current_errors().2, episode_return: ret, stopped: true, responses: vec![format!("stopped after {} actions", env.step_count)] });
        }
        let (a, _, _) = actor.act(env, &obs, prev)?;
        let r = env.step(&a)?;
        ret += r.reward;
        prev = Some(r.reward);
        obs = r.obs;
        on_step(env, r.distance_error, r.reward);
        if let Some(info) = r.episode {
            return Ok(ExecutionReport {
                steps: info.steps,
                success: Some(info.success),
                distance_error: info.distance_error,
                episode_return: info.episode_return,
                stopped: false,
                responses: vec![format!("episode ended: success={} lift={:.3} m", info.success, info.lift_height)],
            });
        }
    }
}

impl RobotLink for SimRobot {
    fn name(&self) -> String {
        format!("SimRobot ({}, seed {})", self.env.spec().name, self.seed)
    }

    fn start_state(&mut self) -> anyhow::Result<StartState> {
        Ok(StartState::of(&self.env.object_pose(), &self.env.tcp_pose()))
    }

    fn execute(&mut self, plan: &PlanRequest, stop: &AtomicBool, on_step: &mut dyn FnMut(usize, f64)) -> anyhow::Result<ExecutionReport> {
        let policy = load_policy(plan)?;
        // Keep the world as it stands (the start state was just checked); set the plan's goal.
        let object = self.env.object_pose();
        self.env.reset_with_plan(self.seed, plan.plan.clone())?;
        self.env.set_object_pose(&object);
        self.moving = true;
        let r = run_closed_loop(&mut self.env, plan, policy, stop, &mut |e: &Env, d, _| on_step(e.step_count, d));
        self.moving = false;
        r
    }

    fn is_stopped(&self) -> bool {
        !self.moving
    }
}
