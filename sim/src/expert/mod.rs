//! Scripted extrinsic-dexterity experts. They read privileged state (object and TCP poses,
//! the scene geometry) but act only through the 6-D delta actions a policy uses.
//!
//! Both are direction-generic: the plan's push direction becomes a world axis through the
//! front camera (`directions::world_axis`), and every target is recomputed each action from
//! the measured object pose.

pub mod edge;
pub mod noise;
pub mod wall;

use crate::directions::world_axis;
use crate::env::Env;
use dexdiff_core::{PlanTuple, Pose, Structure};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

pub use noise::{Mistake, NoiseConfig};

/// An expert's one decision per step.
pub trait Expert {
    fn act(&mut self, env: &Env) -> [f64; 6];
    /// The phase it is in, for logs and failure analysis.
    fn phase(&self) -> &'static str;
}

/// The expert that executes `plan` (edge → push-to-edge, wall → push-to-wall).
pub fn for_plan(env: &Env, plan: &PlanTuple, noise: NoiseConfig, seed: u64) -> Box<dyn Expert + Send> {
    let u = push_axis(env, plan);
    let mut inner: Box<dyn Expert + Send> = match plan.structure {
        Structure::Edge => Box::new(edge::EdgeExpert::new(u, noise)),
        Structure::Wall => Box::new(wall::WallExpert::new(u, noise)),
    };
    if noise.action_std > 0.0 {
        inner = Box::new(Noisy { inner, noise: noise::ActionNoise::new(noise.action_std, seed) });
    }
    if noise.mistake == Mistake::Stall {
        // Somewhere in the push or the lift: actions 3..=12.
        Box::new(Stalling { inner, stall_at: 3 + (seed % 10) as usize, steps: 0 })
    } else {
        inner
    }
}

/// An expert whose actions get Gaussian noise (deterministic per episode seed).
struct Noisy {
    inner: Box<dyn Expert + Send>,
    noise: noise::ActionNoise,
}

impl Expert for Noisy {
    fn act(&mut self, env: &Env) -> [f64; 6] {
        let a = self.inner.act(env);
        self.noise.apply(a)
    }

    fn phase(&self) -> &'static str {
        self.inner.phase()
    }
}

/// An expert that stops acting after `stall_at` actions (the `Stall` mistake).
struct Stalling {
    inner: Box<dyn Expert + Send>,
    stall_at: usize,
    steps: usize,
}

impl Expert for Stalling {
    fn act(&mut self, env: &Env) -> [f64; 6] {
        self.steps += 1;
        if self.steps > self.stall_at {
            [0.0; 6]
        } else {
            self.inner.act(env)
        }
    }

    fn phase(&self) -> &'static str {
        self.inner.phase()
    }
}

/// The world push direction of a plan (horizontal unit vector).
pub fn push_axis(env: &Env, plan: &PlanTuple) -> Vector3<f64> {
    world_axis(env.spec().camera("front").expect("front camera"), plan.push)
}

/// The proportional action that moves the TCP towards `target` (clipped to one action).
pub fn action_towards(env: &Env, target_pos: &Vector3<f64>, target_rot: &Matrix3<f64>) -> [f64; 6] {
    let c = &env.spec().controller;
    let tcp = env.tcp_pose();
    let dp = (target_pos - tcp.pos) / c.max_translation;
    let r = tcp.rot.to_rotation_matrix();
    let err = Rotation3::from_matrix_unchecked(*target_rot) * r.inverse();
    let w = err.scaled_axis() / c.max_rotation;
    let mut a = [dp.x, dp.y, dp.z, w.x, w.y, w.z];
    for v in &mut a {
        *v = v.clamp(-1.0, 1.0);
    }
    a
}

/// Rotation error (rad) between the TCP and a target orientation.
pub fn rot_error(env: &Env, target_rot: &Matrix3<f64>) -> f64 {
    env.tcp_pose().rot.angle_to(&UnitQuaternion::from_matrix(target_rot))
}

/// Of a goal orientation and the same turned by π about its approach axis (the gripper is
/// symmetric), the one closer to the current TCP orientation.
pub fn nearest_symmetric(env: &Env, rot: &Matrix3<f64>) -> Matrix3<f64> {
    let flip = rot * Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI).matrix();
    if rot_error(env, rot) <= rot_error(env, &flip) {
        *rot
    } else {
        flip
    }
}

/// The action towards the goal grasp pose (whichever of its two symmetric orientations is
/// nearer), with the position (m) and rotation (rad) errors left.
pub fn towards_goal(env: &Env) -> ([f64; 6], f64, f64) {
    let goal = env.goal_pose_world();
    let r = nearest_symmetric(env, goal.rot.to_rotation_matrix().matrix());
    (action_towards(env, &goal.pos, &r), (goal.pos - env.tcp_pose().pos).norm(), rot_error(env, &r))
}

/// The object's horizontal axis closest to `u`, as a world unit vector (follows the yaw).
pub fn object_axis_along(obj: &Pose, u: &Vector3<f64>) -> Vector3<f64> {
    let cands = [obj.axis(0), -obj.axis(0), obj.axis(1), -obj.axis(1)];
    let best = cands.iter().max_by(|a, b| a.dot(u).total_cmp(&b.dot(u))).unwrap();
    let h = Vector3::new(best.x, best.y, 0.0);
    if h.norm() < 1e-6 {
        *u
    } else {
        h.normalize()
    }
}

/// Footprint corners of the object in the world (box: 4 corners; cylinder: 16 rim points).
pub fn footprint(env: &Env) -> Vec<Vector3<f64>> {
    let obj = env.object_pose();
    let h = env.object_params().half_extents();
    match env.spec().object.shape {
        dexdiff_core::scenario::Shape::Box => {
            [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)].iter().map(|(sx, sy)| obj.transform_point(&Vector3::new(sx * h.x, sy * h.y, 0.0))).collect()
        }
        dexdiff_core::scenario::Shape::Cylinder => (0..16)
            .map(|k| {
                let t = k as f64 / 16.0 * std::f64::consts::TAU;
                obj.transform_point(&Vector3::new(h.x * t.cos(), h.x * t.sin(), 0.0))
            })
            .collect(),
    }
}

/// One recorded step of an episode.
#[derive(Debug, Clone)]
pub struct Transition {
    pub obs: Vec<f64>,
    pub action: [f64; 6],
    pub reward: f64,
    pub done: bool,
    pub phase: &'static str,
}

/// A finished episode.
#[derive(Debug, Clone)]
pub struct Rollout {
    pub info: crate::env::EpisodeInfo,
    pub transitions: Vec<Transition>,
    /// Actions until the expert reached its last phase (the rest hold the goal).
    pub active_actions: usize,
    /// The phase the expert was in at the end.
    pub final_phase: &'static str,
}

/// Runs the expert for `plan` through a whole episode of `seed`.
pub fn rollout(env: &mut Env, plan: &PlanTuple, noise: NoiseConfig, seed: u64) -> Result<Rollout, crate::SimError> {
    rollout_with(env, plan, noise, seed, |_| Ok(()))
}

/// As [`rollout`], calling `before_step` on the state each action is chosen from (to render it).
pub fn rollout_with(
    env: &mut Env,
    plan: &PlanTuple,
    noise: NoiseConfig,
    seed: u64,
    mut before_step: impl FnMut(&mut Env) -> Result<(), crate::SimError>,
) -> Result<Rollout, crate::SimError> {
    let mut obs = env.reset_with_plan(seed, plan.clone())?;
    let mut expert = for_plan(env, plan, noise, seed);
    let mut transitions = Vec::with_capacity(env.spec().horizon);
    let mut active = 0;
    loop {
        before_step(env)?;
        let phase = expert.phase();
        let a = expert.act(env);
        if expert.phase() != "approach" || phase != "approach" {
            active = transitions.len() + 1;
        }
        let r = env.step(&a)?;
        transitions.push(Transition { obs, action: a, reward: r.reward, done: r.done, phase });
        obs = r.obs;
        if let Some(info) = r.episode {
            return Ok(Rollout { info, transitions, active_actions: active, final_phase: expert.phase() });
        }
    }
}
