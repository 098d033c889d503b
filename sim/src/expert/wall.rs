//! Push-to-wall, "lift to standing, then grasp": with the gripper pitched 60° towards the
//! wall, push the object flush against the wall with the lower fingertip, lift its near face
//! by friction along an arc about the far-bottom edge until it stands against the wall
//! (≥ 78°; past tan θ = L/h it tips onto the wall by itself), let go, and grasp the former
//! near edge from above: the goal grasp pose in the object frame, which stands up with it.
//!
//! Needs hard friction (noslip iterations, or an elliptic cone with a high impratio): with
//! MuJoCo's default soft contacts the fingertip creeps up the face and the lift stalls.

use super::noise::{Mistake, NoiseConfig};
use super::{action_towards, footprint, nearest_symmetric, rot_error, towards_goal, Expert};
use crate::env::Env;
use nalgebra::{Matrix3, Vector3};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    High,
    Place,
    Push,
    Lift,
    Release,
    PreGrasp,
    Descend,
    Hold,
}

pub struct WallExpert {
    u: Vector3<f64>,
    phase: Phase,
    phase_steps: usize,
    /// Object-frame axis (index, sign) pointing at the wall, fixed at the first action.
    axis: Option<(usize, f64)>,
    release_tilt: f64,
    skip_push: bool,
}

pub const PITCH: f64 = std::f64::consts::FRAC_PI_3;
/// The lower fingertip's contact corner in the TCP frame.
pub const TIP: Vector3<f64> = Vector3::new(0.0, -0.05, 0.009);
const CONTACT_HEIGHT: f64 = 0.013;
const PUSH_DEPTH: f64 = 0.01;
const ARC_STEP: f64 = 0.02;
pub const RELEASE_TILT_DEG: f64 = 82.0;

impl WallExpert {
    pub fn new(u: Vector3<f64>, noise: NoiseConfig) -> Self {
        let release_tilt = match noise.mistake {
            Mistake::HighLift => 40.0f64.to_radians(),
            _ => RELEASE_TILT_DEG.to_radians(),
        };
        Self { u, phase: Phase::High, phase_steps: 0, axis: None, release_tilt, skip_push: noise.mistake == Mistake::EarlyLift }
    }

    fn next(&mut self, p: Phase) {
        self.phase = p;
        self.phase_steps = 0;
    }

    /// Box axes in the world: bx towards the wall (tilts with the box), by, bz.
    fn box_axes(&mut self, env: &Env) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>, f64, f64) {
        let obj = env.object_pose();
        let h = env.object_params().half_extents();
        let (k, s) = *self.axis.get_or_insert_with(|| {
            let c = [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)];
            *c.iter().max_by(|a, b| (obj.axis(a.0) * a.1).dot(&self.u).total_cmp(&(obj.axis(b.0) * b.1).dot(&self.u))).unwrap()
        });
        let bx = obj.axis(k) * s;
        let bz = obj.axis(2);
        let by = bz.cross(&bx);
        let ext = if env.spec().object.shape == dexdiff_core::scenario::Shape::Box { h[k] } else { h.x };
        (bx, by, bz, ext, h.z)
    }

    /// Gripper orientation pitched `PITCH` down towards the wall, yawed with the object.
    fn pitched(&self, bx: &Vector3<f64>) -> Matrix3<f64> {
        let uh = Vector3::new(bx.x, bx.y, 0.0);
        let uh = if uh.norm() > 1e-3 { uh.normalize() } else { self.u };
        let a = uh * PITCH.cos() - Vector3::z() * PITCH.sin();
        let o = uh * PITCH.sin() + Vector3::z() * PITCH.cos();
        Matrix3::from_columns(&[o.cross(&a), o, a])
    }

    /// The TCP position that puts the lower fingertip at `tip` with orientation `r`.
    fn tcp_for_tip(tip: &Vector3<f64>, r: &Matrix3<f64>) -> Vector3<f64> {
        tip - r * TIP
    }

    /// Gap between the object's far face and the wall (the smaller of its two corners' gaps
    /// is what "flush" asks for; we return the larger).
    fn wall_gap(&self, env: &Env) -> f64 {
        let spec = env.spec();
        let c = env.object_pose().pos;
        // Nearest wall face along u from the object's centre.
        let mut s_wall = f64::INFINITY;
        for w in &spec.walls {
            let yaw = w.yaw_deg.to_radians();
            let (ax, ay) = (Vector3::new(yaw.cos(), yaw.sin(), 0.0), Vector3::new(-yaw.sin(), yaw.cos(), 0.0));
            let wc = Vector3::new(w.center[0], w.center[1], c.z);
            // Slab intersection of the ray c + s·u with the wall footprint.
            let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
            let mut hit = true;
            for (axis, half) in [(ax, w.size[0] / 2.0), (ay, w.size[1] / 2.0)] {
                let o = (c - wc).dot(&axis);
                let d = self.u.dot(&axis);
                if d.abs() < 1e-9 {
                    if o.abs() > half {
                        hit = false;
                    }
                } else {
                    let (t1, t2) = ((-half - o) / d, (half - o) / d);
                    lo = lo.max(t1.min(t2));
                    hi = hi.min(t1.max(t2));
                }
            }
            if hit && lo <= hi && lo > 0.0 {
                s_wall = s_wall.min(lo);
            }
        }
        let mut proj: Vec<f64> = footprint(env).iter().map(|p| (p - c).dot(&self.u)).collect();
        proj.sort_by(|a, b| b.total_cmp(a));
        s_wall - proj[1]
    }

    fn plan(&mut self, env: &Env) -> [f64; 6] {
        let (bx, by, bz, ext, hz) = self.box_axes(env);
        let obj = env.object_pose().pos;
        let tcp = env.tcp_pose().pos;
        let box_point = |x: f64, y: f64, z: f64| obj + bx * x + by * y + bz * z;
        let rp = self.pitched(&bx);
        let contact_z = -hz + CONTACT_HEIGHT;
        loop {
            match self.phase {
                Phase::High => {
                    let tip = box_point(-ext - 0.03, 0.0, contact_z) + Vector3::z() * 0.08;
                    let t = Self::tcp_for_tip(&tip, &rp);
                    if (t - tcp).norm() < 0.015 && rot_error(env, &rp) < 0.15 || self.phase_steps > 12 {
                        self.next(Phase::Place);
                        continue;
                    }
                    return action_towards(env, &t, &rp);
                }
                Phase::Place => {
                    let t = Self::tcp_for_tip(&box_point(-ext - 0.025, 0.0, contact_z), &rp);
                    if (t - tcp).norm() < 0.006 || self.phase_steps > 6 {
                        self.next(if self.skip_push { Phase::Lift } else { Phase::Push });
                        continue;
                    }
                    return action_towards(env, &t, &rp);
                }
                Phase::Push => {
                    if self.wall_gap(env) < 0.003 || self.phase_steps > 8 {
                        self.next(Phase::Lift);
                        continue;
                    }
                    let t = Self::tcp_for_tip(&box_point(-ext + 0.03, 0.0, contact_z), &rp);
                    return action_towards(env, &t, &rp);
                }
                Phase::Lift => {
                    if env.object_tilt() >= self.release_tilt || self.phase_steps > 22 {
                        self.next(Phase::Release);
                        continue;
                    }
                    let c = box_point(-ext, 0.0, contact_z);
                    let pivot = box_point(ext, 0.0, -hz);
                    let mut t = by.cross(&(c - pivot)).normalize();
                    if t.z < 0.0 {
                        t = -t;
                    }
                    let tip = c + bx * PUSH_DEPTH + t * ARC_STEP;
                    return action_towards(env, &Self::tcp_for_tip(&tip, &rp), &rp);
                }
                Phase::Release => {
                    if self.phase_steps >= 1 {
                        self.next(Phase::PreGrasp);
                        continue;
                    }
                    let uh = Vector3::new(bx.x, bx.y, 0.0).try_normalize(1e-6).unwrap_or(self.u);
                    let t = tcp - uh * 0.03 + Vector3::z() * 0.01;
                    let r = *env.tcp_pose().rot.to_rotation_matrix().matrix();
                    return action_towards(env, &t, &r);
                }
                Phase::PreGrasp => {
                    let goal = env.goal_pose_world();
                    let r = nearest_symmetric(env, goal.rot.to_rotation_matrix().matrix());
                    let inset = env.grasp.map(|g| g.inset).unwrap_or(0.02);
                    let t = goal.pos - bx * (inset + 0.05);
                    if (t - tcp).norm() < 0.01 && rot_error(env, &r) < 6f64.to_radians() || self.phase_steps > 6 {
                        self.next(Phase::Descend);
                        continue;
                    }
                    return action_towards(env, &t, &r);
                }
                Phase::Descend | Phase::Hold => {
                    let (a, dp, dr) = towards_goal(env);
                    if self.phase == Phase::Descend && dp < 0.006 && dr < 5f64.to_radians() {
                        self.next(Phase::Hold);
                    }
                    return a;
                }
            }
        }
    }
}

impl Expert for WallExpert {
    fn act(&mut self, env: &Env) -> [f64; 6] {
        let a = self.plan(env);
        self.phase_steps += 1;
        a
    }

    fn phase(&self) -> &'static str {
        match self.phase {
            Phase::High | Phase::Place | Phase::Push => "push",
            Phase::Lift | Phase::Release => "lift",
            Phase::PreGrasp | Phase::Descend | Phase::Hold => "approach",
        }
    }
}
