//! Push-to-edge: push the object perpendicular to the table edge with a two-finger line
//! contact until it overhangs, rise, swing round to the overhanging side while turning the
//! hand sideways, descend to mid-thickness and approach the goal grasp pose.
//!
//! Geometry (from the prototype's measurements): fingers down with the opening axis parallel
//! to the pushed face square the object while pushing; the TCP rides 2 cm above the table;
//! the traverse happens at 17 cm because the sideways hand is 20.8 cm tall; an overhang of
//! 5.5 cm leaves room for the lower finger (3 cm insertion + 9 mm fingertip) without tipping.

use super::noise::{Mistake, NoiseConfig};
use super::{action_towards, footprint, nearest_symmetric, rot_error, towards_goal, Expert};
use crate::env::Env;
use nalgebra::{Matrix3, Vector3};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Above,
    Descend,
    Push,
    Rise,
    Traverse,
    Lower,
    Approach,
    Hold,
}

pub struct EdgeExpert {
    u: Vector3<f64>,
    phase: Phase,
    phase_steps: usize,
    overhang_target: f64,
}

/// Half the finger thickness along the push (the finger face is this far from the TCP).
const FINGER_HALF: f64 = 0.0105;
const PUSH_HEIGHT: f64 = 0.02;
const TRAVERSE_HEIGHT: f64 = 0.17;
const OUTSIDE: f64 = 0.05;
pub const OVERHANG: f64 = 0.055;

impl EdgeExpert {
    pub fn new(u: Vector3<f64>, noise: NoiseConfig) -> Self {
        let overhang_target = match noise.mistake {
            Mistake::ShortPush => 0.015,
            Mistake::OverPush => 0.115,
            _ => OVERHANG,
        };
        Self { u, phase: Phase::Above, phase_steps: 0, overhang_target }
    }

    fn push_rot(&self) -> Matrix3<f64> {
        let z = -Vector3::z();
        let y = Vector3::z().cross(&self.u).normalize();
        Matrix3::from_columns(&[y.cross(&z), y, z])
    }

    /// Distance along u from the object centre to the table edge.
    fn edge_distance(&self, env: &Env) -> f64 {
        let t = &env.spec().table;
        let p = env.object_pose().pos;
        let mut s = f64::INFINITY;
        for i in 0..2 {
            if self.u[i].abs() > 1e-9 {
                let bound = t.center[i] + self.u[i].signum() * t.size[i] / 2.0;
                s = s.min((bound - p[i]) / self.u[i]);
            }
        }
        s
    }

    /// How far the least-overhanging corner of the leading face is past the edge.
    pub fn overhang(&self, env: &Env) -> f64 {
        let c = env.object_pose().pos;
        let mut proj: Vec<f64> = footprint(env).iter().map(|p| (p - c).dot(&self.u)).collect();
        proj.sort_by(|a, b| b.total_cmp(a));
        let n = if env.spec().object.shape == dexdiff_core::scenario::Shape::Box { 2 } else { 1 };
        proj[n - 1] - self.edge_distance(env)
    }

    fn extents_along_u(&self, env: &Env) -> (f64, f64) {
        let c = env.object_pose().pos;
        let proj: Vec<f64> = footprint(env).iter().map(|p| (p - c).dot(&self.u)).collect();
        (proj.iter().cloned().fold(f64::INFINITY, f64::min), proj.iter().cloned().fold(f64::NEG_INFINITY, f64::max))
    }

    fn next(&mut self, p: Phase) {
        self.phase = p;
        self.phase_steps = 0;
    }

    fn plan(&mut self, env: &Env) -> [f64; 6] {
        let tcp = env.tcp_pose().pos;
        let obj = env.object_pose().pos;
        let z_table = env.spec().table.height;
        let half_z = env.object_params().half_extents().z;
        let (back, front) = self.extents_along_u(env);
        let u = self.u;
        let lateral = move |p: &Vector3<f64>| p - u * p.dot(&u);
        let rp = nearest_symmetric(env, &self.push_rot());
        loop {
            match self.phase {
                Phase::Above => {
                    let mut t = obj + self.u * (back - FINGER_HALF - 0.012);
                    t.z = z_table + 2.0 * half_z + 0.035;
                    if (t - tcp).norm() < 0.01 && rot_error(env, &rp) < 0.1 || self.phase_steps > 12 {
                        self.next(Phase::Descend);
                        continue;
                    }
                    return action_towards(env, &t, &rp);
                }
                Phase::Descend => {
                    let mut t = obj + self.u * (back - FINGER_HALF - 0.012);
                    t.z = z_table + PUSH_HEIGHT;
                    if (t - tcp).norm() < 0.005 || self.phase_steps > 6 {
                        self.next(Phase::Push);
                        continue;
                    }
                    return action_towards(env, &t, &rp);
                }
                Phase::Push => {
                    let remaining = self.overhang_target - self.overhang(env);
                    if remaining <= 0.0 || self.phase_steps > 20 {
                        self.next(Phase::Rise);
                        continue;
                    }
                    // Aim up to 3 cm past the contact, centred on the face.
                    let along = obj.dot(&self.u) + back - FINGER_HALF + remaining.min(0.03) + 0.004;
                    let mut t = lateral(&obj) + self.u * along;
                    t.z = z_table + PUSH_HEIGHT;
                    return action_towards(env, &t, &rp);
                }
                Phase::Rise => {
                    let mut t = tcp;
                    t.z = TRAVERSE_HEIGHT + z_table;
                    if tcp.z > z_table + 2.0 * half_z + 0.06 || self.phase_steps > 6 {
                        self.next(Phase::Traverse);
                        continue;
                    }
                    return action_towards(env, &t, &rp);
                }
                Phase::Traverse => {
                    let ra = nearest_symmetric(env, env.goal_pose_world().rot.to_rotation_matrix().matrix());
                    let mut t = obj + self.u * (front + OUTSIDE);
                    t.z = z_table + TRAVERSE_HEIGHT;
                    let err = rot_error(env, &ra);
                    if (t - tcp).norm() < 0.015 && err < 0.05 || self.phase_steps > 16 {
                        self.next(Phase::Lower);
                        continue;
                    }
                    let mut a = action_towards(env, &t, &ra);
                    if err > 0.6 {
                        // Turn first: the sideways hand must not sweep the object.
                        for v in &mut a[..3] {
                            *v *= 0.5;
                        }
                    }
                    return a;
                }
                Phase::Lower => {
                    let ra = nearest_symmetric(env, env.goal_pose_world().rot.to_rotation_matrix().matrix());
                    let mut t = obj + self.u * (front + OUTSIDE);
                    t.z = z_table + half_z;
                    if (t - tcp).norm() < 0.005 || self.phase_steps > 8 {
                        self.next(Phase::Approach);
                        continue;
                    }
                    return action_towards(env, &t, &ra);
                }
                Phase::Approach | Phase::Hold => {
                    let (a, dp, _) = towards_goal(env);
                    if self.phase == Phase::Approach && dp < 0.003 {
                        self.next(Phase::Hold);
                    }
                    return a;
                }
            }
        }
    }
}

impl Expert for EdgeExpert {
    fn act(&mut self, env: &Env) -> [f64; 6] {
        let a = self.plan(env);
        self.phase_steps += 1;
        a
    }

    fn phase(&self) -> &'static str {
        match self.phase {
            Phase::Above | Phase::Descend | Phase::Push => "push",
            Phase::Rise | Phase::Traverse | Phase::Lower => "move",
            Phase::Approach | Phase::Hold => "approach",
        }
    }
}
