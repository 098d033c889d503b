//! The environment: `reset(seed)` / `step(action)` over a scenario spec, the goal grasp pose,
//! the fixed close-and-lift routine, success and the paper's distance error
//! D = 25·ΔT + 4·ΔR (metres, radians).

use crate::directions::world_axis;
use crate::error::SimError;
use crate::ik;
use crate::osc::{Osc, OscGains, OscState};
use crate::raw;
use crate::world::{ObjectParams, RobotSource, World, GRIPPER_CLOSED, GRIPPER_OPEN};
use dexdiff_core::scenario::Shape;
use dexdiff_core::{Direction, ObservationLayout, PlanTuple, Pose, ScenarioSpec, Structure};
use mujoco_rs::mujoco_c::{mjData, mjModel, mj_forward, mj_kinematics, mj_resetData, mj_step1, mj_step2};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Weights of the paper's distance error.
pub const D_WEIGHT_POS: f64 = 25.0;
pub const D_WEIGHT_ROT: f64 = 4.0;
/// The close-and-lift routine: actions closing in place, actions lifting, actions holding.
pub const LIFT_CLOSE_ACTIONS: usize = 2;
pub const LIFT_UP_ACTIONS: usize = 6;
pub const LIFT_HOLD_ACTIONS: usize = 1;
pub const LIFT_STEP: f64 = 0.025;
/// Success needs the object this much higher after the routine, held by both fingers.
pub const SUCCESS_LIFT: f64 = 0.10;

/// How deep inside the grasped face the TCP goes: an edge grasp reaches further in (the
/// overhang is 5-6 cm); a wall grasp stays shallow so the wall-side finger clears the wall.
pub fn grasp_inset(structure: Structure) -> f64 {
    match structure {
        Structure::Edge => 0.03,
        Structure::Wall => 0.02,
    }
}

#[derive(Debug, Clone)]
pub struct EnvConfig {
    pub spec: ScenarioSpec,
    pub robot: RobotSource,
}

/// The side grasp an episode aims for, in the object frame.
#[derive(Debug, Clone, Copy)]
pub struct GraspGoal {
    pub side: Direction,
    /// Unit vector in the object frame's xy plane from the centre towards the grasped face.
    pub dir_obj: Vector3<f64>,
    /// Distance from the object centre to that face along `dir_obj`.
    pub extent: f64,
    pub inset: f64,
    pub pose_in_object: Pose,
}

/// The side-grasp pose: TCP `inset` inside the face at mid-thickness, approaching along the
/// object's plane (hand z = −dir), fingers straddling the thickness (hand y = object z).
pub fn goal_grasp_pose(dir_obj: &Vector3<f64>, extent: f64, inset: f64) -> Pose {
    let approach = -dir_obj.normalize();
    let opening = Vector3::z();
    let x = opening.cross(&approach);
    Pose::from_axes(dir_obj.normalize() * (extent - inset), x, opening, approach)
}

/// Translation (m) and rotation (rad) error of a TCP pose against a goal pose, both in the
/// world. The gripper is symmetric, so the goal turned by π about its approach axis counts too.
pub fn pose_errors(tcp: &Pose, goal: &Pose) -> (f64, f64) {
    let dt = (tcp.pos - goal.pos).norm();
    let flip = goal.rot * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
    let dr = tcp.rot.angle_to(&goal.rot).min(tcp.rot.angle_to(&flip));
    (dt, dr)
}

pub fn distance_error(dt: f64, dr: f64) -> f64 {
    D_WEIGHT_POS * dt + D_WEIGHT_ROT * dr
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpisodeInfo {
    pub seed: u64,
    pub plan: String,
    pub steps: usize,
    pub success: bool,
    /// D at the end of the horizon, before the close-and-lift routine.
    #[serde(deserialize_with = "dexdiff_core::f64_or_nan")]
    pub distance_error: f64,
    #[serde(deserialize_with = "dexdiff_core::f64_or_nan")]
    pub pos_error: f64,
    #[serde(deserialize_with = "dexdiff_core::f64_or_nan")]
    pub rot_error: f64,
    /// How far the routine raised the object (m).
    #[serde(deserialize_with = "dexdiff_core::f64_or_nan")]
    pub lift_height: f64,
    pub both_fingers: bool,
    /// Object tilt (rad from flat) at the end of the horizon.
    #[serde(deserialize_with = "dexdiff_core::f64_or_nan")]
    pub object_tilt: f64,
    #[serde(deserialize_with = "dexdiff_core::f64_or_nan")]
    pub episode_return: f64,
}

#[derive(Debug, Clone)]
pub struct StepResult {
    pub obs: Vec<f64>,
    pub reward: f64,
    pub done: bool,
    pub distance_error: f64,
    pub osc: OscState,
    /// Set on the last step.
    pub episode: Option<EpisodeInfo>,
}

pub struct Env {
    pub world: World,
    osc: Osc,
    pub plan: PlanTuple,
    pub grasp: Option<GraspGoal>,
    pub seed: u64,
    pub step_count: usize,
    pub done: bool,
    episode_return: f64,
    pub q_start: [f64; 7],
    pub start_ik_error: f64,
}

impl Env {
    pub fn new(cfg: EnvConfig) -> Result<Self, SimError> {
        let object = ObjectParams::nominal(&cfg.spec);
        let plan = default_plan(&cfg.spec);
        let world = World::new(cfg.spec, cfg.robot, object)?;
        let nv = world.model().ffi().nv as usize;
        let osc = Osc::new(OscGains::from_spec(&world.spec.controller), nv);
        Ok(Self { world, osc, plan, grasp: None, seed: 0, step_count: 0, done: false, episode_return: 0.0, q_start: [0.0; 7], start_ik_error: 0.0 })
    }

    pub fn spec(&self) -> &ScenarioSpec {
        &self.world.spec
    }

    /// Starts the episode `seed` with the scene's optimal plan.
    pub fn reset(&mut self, seed: u64) -> Result<Vec<f64>, SimError> {
        let plan = default_plan(self.spec());
        self.reset_with_plan(seed, plan)
    }

    /// Starts the episode `seed` aiming for `plan`'s grasp. The same seed gives the same
    /// start state bit for bit, whatever the plan.
    pub fn reset_with_plan(&mut self, seed: u64, plan: PlanTuple) -> Result<Vec<f64>, SimError> {
        let spec = self.world.spec.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let r = &spec.object.randomize;
        let mut uni = |lo: f64, hi: f64| if hi > lo { rng.gen_range(lo..hi) } else { lo };
        // Fixed draw order: size, mass, friction, x, y, yaw, gripper x, y, z.
        let size_scale = uni(r.size_scale[0], r.size_scale[1]);
        let mass_scale = uni(r.mass_scale[0], r.mass_scale[1]);
        let friction_scale = uni(r.friction_scale[0], r.friction_scale[1]);
        let dx = uni(r.x[0], r.x[1]);
        let dy = uni(r.y[0], r.y[1]);
        let yaw = (spec.object.yaw_deg + uni(r.yaw_deg[0], r.yaw_deg[1])).to_radians();
        let g = &spec.gripper;
        let gdelta: [f64; 3] = [uni(-g.range[0], g.range[0]), uni(-g.range[1], g.range[1]), uni(-g.range[2], g.range[2])];

        let nominal = ObjectParams::nominal(&spec);
        // The footprint scales (box sides, cylinder diameter); the thickness stays.
        let mut size = nominal.size;
        size[0] *= size_scale;
        size[1] *= size_scale;
        let object = ObjectParams { size, mass: nominal.mass * mass_scale, friction: nominal.friction * friction_scale };
        self.world.set_object(object)?;
        let idx = self.world.idx.clone();
        let (m, d) = self.raw();
        // SAFETY: m/d are the world's valid model/data pair; views stay within nq/nu.
        unsafe {
            mj_resetData(m, d);
            let qpos = raw::view_mut((*d).qpos, (*m).nq as usize, 1);
            let oq = idx.object_qpos;
            qpos[oq] = spec.object.position[0] + dx;
            qpos[oq + 1] = spec.object.position[1] + dy;
            qpos[oq + 2] = spec.table.height + object.size[2] / 2.0;
            let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            qpos[oq + 3] = q.w;
            qpos[oq + 4] = q.i;
            qpos[oq + 5] = q.j;
            qpos[oq + 6] = q.k;
            for &f in &idx.finger_qpos {
                qpos[f] = GRIPPER_OPEN;
            }
        }
        let start_pos = Vector3::new(g.position[0] + gdelta[0], g.position[1] + gdelta[1], g.position[2] + gdelta[2]);
        let start_rot = hand_rotation(&Vector3::from(g.approach), &Vector3::from(g.opening));
        let sol = unsafe { ik::solve(&*m, &mut *d, &idx, &start_pos, &start_rot, &g.ik_seed) };
        self.q_start = sol.q;
        self.start_ik_error = sol.pos_error;
        unsafe {
            let ctrl = raw::view_mut((*d).ctrl, (*m).nu as usize, 1);
            ctrl[idx.gripper_act] = GRIPPER_OPEN;
            mj_forward(m, d);
        }
        self.osc.q0 = nalgebra::SVector::<f64, 7>::from_column_slice(&sol.q);
        let tcp = self.tcp_pose();
        self.osc.goal_pos = tcp.pos;
        self.osc.goal_rot = *tcp.rot.to_rotation_matrix().matrix();

        // The grasp goal: the object face whose outward normal is closest to the plan's side.
        let side = plan.grasp_side();
        let front = spec.camera("front").expect("validated spec has a front camera");
        let w_side = world_axis(front, side);
        let obj = self.object_pose();
        let half = object.half_extents();
        let local = obj.rot.inverse() * w_side;
        let (dir_obj, extent) = match spec.object.shape {
            Shape::Box => {
                let cands = [(Vector3::x(), half.x), (-Vector3::x(), half.x), (Vector3::y(), half.y), (-Vector3::y(), half.y)];
                *cands.iter().max_by(|a, b| a.0.dot(&local).total_cmp(&b.0.dot(&local))).unwrap()
            }
            Shape::Cylinder => (Vector3::new(local.x, local.y, 0.0).normalize(), half.x),
        };
        let inset = grasp_inset(plan.structure);
        self.grasp = Some(GraspGoal { side, dir_obj, extent, inset, pose_in_object: goal_grasp_pose(&dir_obj, extent, inset) });
        self.plan = plan;
        self.seed = seed;
        self.step_count = 0;
        self.done = false;
        self.episode_return = 0.0;
        Ok(self.observation())
    }

    fn raw(&mut self) -> (*const mjModel, *mut mjData) {
        let m = self.world.data.model().ffi() as *const mjModel;
        // SAFETY: the pointer is used only while `self` is borrowed mutably.
        let d = unsafe { self.world.data.ffi_mut() } as *mut mjData;
        (m, d)
    }

    pub fn tcp_pose(&self) -> Pose {
        let s = self.world.idx.tcp_site;
        Pose::from_mat(&self.world.data.site_xpos()[s], &self.world.data.site_xmat()[s])
    }

    pub fn object_pose(&self) -> Pose {
        let b = self.world.idx.object_body;
        Pose::from_mj(&self.world.data.xpos()[b], &self.world.data.xquat()[b])
    }

    pub fn object_params(&self) -> ObjectParams {
        self.world.object
    }

    /// The goal grasp pose in the world (it follows the object).
    pub fn goal_pose_world(&self) -> Pose {
        let g = self.grasp.expect("reset() first");
        self.object_pose().compose(&g.pose_in_object)
    }

    /// ΔT, ΔR and D of the TCP against the goal grasp pose now.
    pub fn current_errors(&self) -> (f64, f64, f64) {
        let (dt, dr) = pose_errors(&self.tcp_pose(), &self.goal_pose_world());
        (dt, dr, distance_error(dt, dr))
    }

    pub fn observation(&self) -> Vec<f64> {
        let tcp = self.tcp_pose();
        let obj = self.object_pose();
        let g = self.grasp.expect("reset() first");
        let mut o = Vec::with_capacity(ObservationLayout::DIM);
        o.extend_from_slice(&tcp.to_pos_rot6d());
        o.extend_from_slice(&obj.to_pos_rot6d());
        o.extend_from_slice(&tcp.relative_to(&obj).to_pos_rot6d());
        o.extend_from_slice(&g.pose_in_object.to_pos_rot6d());
        o
    }

    /// Tilt of the object from lying flat (angle between its z axis and the world z).
    pub fn object_tilt(&self) -> f64 {
        self.object_pose().axis(2).dot(&Vector3::z()).clamp(-1.0, 1.0).acos()
    }

    /// Runs one action's worth of substeps with the OSC; `goal` turns the TCP pose at the
    /// start of the action into the new controller goal.
    fn run_action(&mut self, gripper: f64, goal: impl FnOnce(&Pose, &mut Osc)) -> OscState {
        let n = self.world.spec.substeps();
        let idx = self.world.idx.clone();
        let (m, d) = self.raw();
        let mut goal = Some(goal);
        let mut state = OscState { pos_error: 0.0, ori_error: 0.0, saturated: false };
        for k in 0..n {
            // SAFETY: valid model/data pair; step1 computes kinematics, inertia and bias forces.
            unsafe { mj_step1(m, d) };
            if k == 0 {
                let tcp = self.tcp_pose();
                if let Some(f) = goal.take() {
                    f(&tcp, &mut self.osc);
                }
            }
            let s = unsafe { self.osc.apply(&*m, &mut *d, &idx) };
            state.saturated |= s.saturated;
            state.pos_error = s.pos_error;
            state.ori_error = s.ori_error;
            unsafe {
                raw::view_mut((*d).ctrl, (*m).nu as usize, 1)[idx.gripper_act] = gripper;
                mj_step2(m, d);
            }
        }
        // Bring positions (site and body poses) up to date with the integrated state.
        unsafe { mj_kinematics(m, d) };
        state
    }

    /// One policy step: a 6-D end-effector delta in [-1, 1] (non-finite entries count as 0).
    pub fn step(&mut self, action: &[f64]) -> Result<StepResult, SimError> {
        if self.grasp.is_none() {
            return Err(SimError::Other("step() before reset()".into()));
        }
        if self.done {
            return Err(SimError::Other("step() after the episode ended; call reset()".into()));
        }
        if action.len() != 6 {
            return Err(SimError::Other(format!("an action has 6 numbers, got {}", action.len())));
        }
        let a: [f64; 6] = std::array::from_fn(|i| if action[i].is_finite() { action[i].clamp(-1.0, 1.0) } else { 0.0 });
        let c = self.world.spec.controller.clone();
        let osc = self.run_action(GRIPPER_OPEN, |tcp, osc| {
            let mut p = tcp.pos + Vector3::new(a[0], a[1], a[2]) * c.max_translation;
            for i in 0..3 {
                p[i] = p[i].clamp(c.workspace_min[i], c.workspace_max[i]);
            }
            osc.goal_pos = p;
            let w = Vector3::new(a[3], a[4], a[5]) * c.max_rotation;
            // robosuite keeps the previous orientation goal when no rotation is asked for.
            if w.norm() > 0.0 {
                osc.goal_rot = Rotation3::from_scaled_axis(w).matrix() * tcp.rot.to_rotation_matrix().matrix();
            }
        });
        self.step_count += 1;
        let (dt, dr, dist) = self.current_errors();
        let mut reward = -dist / self.world.spec.reward.dense_scale;
        let mut episode = None;
        if self.step_count >= self.world.spec.horizon {
            self.done = true;
            let tilt = self.object_tilt();
            let (lift, both) = self.close_and_lift();
            let success = lift >= SUCCESS_LIFT && both;
            reward += if success { self.world.spec.reward.success } else { self.world.spec.reward.failure };
            episode = Some(EpisodeInfo {
                seed: self.seed,
                plan: self.plan.to_string(),
                steps: self.step_count,
                success,
                distance_error: dist,
                pos_error: dt,
                rot_error: dr,
                lift_height: lift,
                both_fingers: both,
                object_tilt: tilt,
                episode_return: self.episode_return + reward,
            });
        }
        self.episode_return += reward;
        Ok(StepResult { obs: self.observation(), reward, done: self.done, distance_error: dist, osc, episode })
    }

    /// The fixed routine at the end of an episode: close in place, lift straight up, hold.
    /// Returns how far the object rose and whether both fingers touch it at the end.
    pub fn close_and_lift(&mut self) -> (f64, bool) {
        let z0 = self.object_pose().pos.z;
        let hold_rot = *self.tcp_pose().rot.to_rotation_matrix().matrix();
        let mut target: Option<Vector3<f64>> = None;
        for i in 0..LIFT_CLOSE_ACTIONS + LIFT_UP_ACTIONS + LIFT_HOLD_ACTIONS {
            let up = i >= LIFT_CLOSE_ACTIONS && i < LIFT_CLOSE_ACTIONS + LIFT_UP_ACTIONS;
            self.run_action(GRIPPER_CLOSED, |tcp, osc| {
                let base = *target.get_or_insert(tcp.pos);
                let p = if up { base + Vector3::new(0.0, 0.0, LIFT_STEP) } else { base };
                target = Some(p);
                osc.goal_pos = p;
                osc.goal_rot = hold_rot;
            });
        }
        let lift = self.object_pose().pos.z - z0;
        (lift, self.fingers_touch_object())
    }

    /// Whether each finger body has a contact with the object.
    pub fn fingers_touch_object(&self) -> bool {
        let idx = &self.world.idx;
        let geom_body = self.world.model().geom_bodyid();
        let mut touch = [false; 2];
        for c in self.world.data.contact() {
            let (g1, g2) = (c.geom[0] as usize, c.geom[1] as usize);
            for (a, b) in [(g1, g2), (g2, g1)] {
                if b == idx.object_geom {
                    for (k, fb) in idx.finger_bodies.iter().enumerate() {
                        if geom_body[a] as usize == *fb {
                            touch[k] = true;
                        }
                    }
                }
            }
        }
        touch[0] && touch[1]
    }

    /// Puts the object at `pose` at rest (for tests and tools; the episode goes on from there).
    pub fn set_object_pose(&mut self, pose: &Pose) {
        let idx = self.world.idx.clone();
        let (m, d) = self.raw();
        // SAFETY: valid model/data pair; the free joint's 7 qpos and 6 qvel are in range.
        unsafe {
            let qpos = raw::view_mut((*d).qpos, (*m).nq as usize, 1);
            let a = pose.to_array();
            qpos[idx.object_qpos..idx.object_qpos + 7].copy_from_slice(&a);
            raw::view_mut((*d).qvel, (*m).nv as usize, 1)[idx.object_dof..idx.object_dof + 6].fill(0.0);
            mj_forward(m, d);
        }
    }

    /// Contacts that involve the robot (any geom on a body other than the world and the object).
    pub fn robot_contacts(&self) -> usize {
        let geom_body = self.world.model().geom_bodyid();
        let is_robot = |g: i32| {
            let b = geom_body[g as usize] as usize;
            b != 0 && b != self.world.idx.object_body
        };
        self.world.data.contact().iter().filter(|c| is_robot(c.geom[0]) || is_robot(c.geom[1])).count()
    }

    /// Sets the TCP goal directly (world pose) and runs one action's substeps: for tests and
    /// for controller checks that bypass the action scaling.
    pub fn drive_to(&mut self, pos: Vector3<f64>, rot: Matrix3<f64>, gripper: f64) -> OscState {
        self.run_action(gripper, |_, osc| {
            osc.goal_pos = pos;
            osc.goal_rot = rot;
        })
    }

    /// Arm joint torques currently commanded.
    pub fn arm_torques(&self) -> [f64; 7] {
        let ctrl = self.world.data.ctrl();
        std::array::from_fn(|i| ctrl[self.world.idx.arm_act[i]])
    }

    pub fn sim_time(&self) -> f64 {
        self.world.data.time()
    }
}

/// The scene's optimal plan for its object (`right<book, edge>` in basic).
pub fn default_plan(spec: &ScenarioSpec) -> PlanTuple {
    PlanTuple::new(spec.optimal.push, spec.object.name.clone(), spec.optimal.structure)
}

/// Hand rotation with z = approach and y = opening (made orthogonal to the approach).
pub fn hand_rotation(approach: &Vector3<f64>, opening: &Vector3<f64>) -> Matrix3<f64> {
    let z = approach.normalize();
    let y = (opening - z * z.dot(opening)).normalize();
    let x = y.cross(&z);
    Matrix3::from_columns(&[x, y, z])
}

/// Timing of the physics substep with and without the controller, from the same state.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SubstepTiming {
    pub substeps: usize,
    /// mj_step1 + OSC torques + mj_step2, seconds per substep.
    pub osc_step_s: f64,
    /// A bare mj_step with the torques held, seconds per substep.
    pub bare_step_s: f64,
}

impl Env {
    /// Measures `n` controlled substeps against `n` bare `mj_step`s from the same start state.
    pub fn time_substeps(&mut self, seed: u64, n: usize) -> Result<SubstepTiming, SimError> {
        let idx = self.world.idx.clone();
        self.reset(seed)?;
        let (m, d) = self.raw();
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            unsafe {
                mj_step1(m, d);
                self.osc.apply(&*m, &mut *d, &idx);
                mj_step2(m, d);
            }
        }
        let osc = t0.elapsed().as_secs_f64() / n as f64;
        self.reset(seed)?;
        let (m, d) = self.raw();
        unsafe {
            mj_forward(m, d);
            self.osc.apply(&*m, &mut *d, &idx);
        }
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            unsafe { mujoco_rs::mujoco_c::mj_step(m, d) };
        }
        let bare = t0.elapsed().as_secs_f64() / n as f64;
        Ok(SubstepTiming { substeps: n, osc_step_s: osc, bare_step_s: bare })
    }
}
