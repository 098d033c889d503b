//! A MuJoCo world built from a scenario spec: table, walls, the object, cameras and lights
//! from the spec, with the robot (built-in Panda or an external Panda MJCF) attached at the
//! origin through MuJoCo's model-editing API. Position-servo arm actuators of an external
//! model become torque motors at load time, so the same operational-space controller drives
//! either robot.

use crate::error::SimError;
use crate::raw::{view, view_mut};
use dexdiff_core::scenario::{Cone, Shape};
use dexdiff_core::ScenarioSpec;
use mujoco_rs::mujoco_c::{mjtBias, mjtGain, mjtTrn};
use mujoco_rs::prelude::*;
use nalgebra::Vector3;
use std::fmt::Write;
use std::path::PathBuf;

/// The built-in Panda, shipped in `assets/robots/panda.xml` and compiled into the binary.
pub const BUILTIN_PANDA: &str = include_str!("../../assets/robots/panda.xml");

/// Names of the attached robot's elements start with this.
pub const ROBOT_PREFIX: &str = "panda/";

/// Torque limits of the Panda's arm joints (N·m), used when an external model states none.
pub const PANDA_TORQUE_LIMITS: [f64; 7] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
/// Finger position servo stiffness: stiff enough to push with the fingers (N/m).
pub const GRIPPER_KP: f64 = 2000.0;
pub const GRIPPER_KD: f64 = 40.0;
/// Per-finger opening in metres: 0.04 is fully open (8 cm between the pads).
pub const GRIPPER_OPEN: f64 = 0.04;
pub const GRIPPER_CLOSED: f64 = 0.0;
/// Sliding friction of hand and finger geoms (Zhou & Held's gripper friction).
pub const GRIPPER_FRICTION: f64 = 3.0;

#[derive(Debug, Clone, PartialEq)]
pub enum RobotSource {
    Builtin,
    /// A Panda MJCF with the Menagerie names (joint1..7, finger_joint1/2, body hand).
    External(PathBuf),
}

impl RobotSource {
    pub fn describe(&self) -> String {
        match self {
            RobotSource::Builtin => "built-in Panda".to_string(),
            RobotSource::External(p) => format!("external Panda {}", p.display()),
        }
    }
}

/// Object parameters drawn for an episode (size, mass and friction can be randomized).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectParams {
    pub size: [f64; 3],
    pub mass: f64,
    pub friction: f64,
}

impl ObjectParams {
    pub fn nominal(spec: &ScenarioSpec) -> Self {
        Self { size: spec.object.size, mass: spec.object.mass, friction: spec.object.friction }
    }

    pub fn half_extents(&self) -> Vector3<f64> {
        Vector3::new(self.size[0] / 2.0, self.size[1] / 2.0, self.size[2] / 2.0)
    }
}

/// Ids of everything the controller, the task and the renderer touch.
#[derive(Debug, Clone)]
pub struct Indices {
    pub arm_qpos: [usize; 7],
    pub arm_dof: [usize; 7],
    pub arm_act: [usize; 7],
    pub torque_limits: [[f64; 2]; 7],
    pub gripper_act: usize,
    pub finger_qpos: [usize; 2],
    pub finger_bodies: [usize; 2],
    pub hand_body: usize,
    pub tcp_site: usize,
    pub object_body: usize,
    pub object_geom: usize,
    pub object_qpos: usize,
    pub object_dof: usize,
    pub table_geom: usize,
    pub wall_geoms: Vec<usize>,
    pub cameras: Vec<(String, usize)>,
}

impl Indices {
    pub fn camera(&self, name: &str) -> Option<usize> {
        self.cameras.iter().find(|(n, _)| n == name).map(|(_, i)| *i)
    }
}

fn fmt3(v: [f64; 3]) -> String {
    format!("{:.6} {:.6} {:.6}", v[0], v[1], v[2])
}

fn rgba(c: [f32; 4]) -> String {
    format!("{} {} {} {}", c[0], c[1], c[2], c[3])
}

pub use dexdiff_core::camera::look_at_axes as camera_axes;

/// The scene (everything but the robot) as MJCF.
pub fn scene_xml(spec: &ScenarioSpec, obj: &ObjectParams) -> String {
    let t = &spec.table;
    let mut x = String::new();
    let cone = match spec.physics.cone {
        Cone::Pyramidal => "pyramidal",
        Cone::Elliptic => "elliptic",
    };
    let _ = write!(
        x,
        r#"<mujoco model="dexdiff-{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{ts}" integrator="implicitfast" cone="{cone}" impratio="{imp}" noslip_iterations="{ns}"/>
  <visual>
    <global offwidth="1280" offheight="1280"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="{amb} {amb} {amb}" diffuse="{head} {head} {head}" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.78 0.84 0.92" rgb2="0.95 0.96 0.98" width="64" height="64"/>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.42 0.44 0.47" rgb2="0.36 0.38 0.41" width="64" height="64"/>
    <material name="floor" texture="floor" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0.5 0 3" dir="{dx} {dy} {dz}" castshadow="false" diffuse="{sun} {sun} {sun}"/>
"#,
        amb = spec.lighting.ambient,
        head = spec.lighting.headlight,
        sun = spec.lighting.sun,
        dx = spec.lighting.sun_dir[0],
        dy = spec.lighting.sun_dir[1],
        dz = spec.lighting.sun_dir[2],
        name = spec.name,
        ts = spec.timestep,
        imp = spec.physics.impratio,
        ns = spec.physics.noslip_iterations,
    );
    let floor_z = t.height - t.thickness - 0.70;
    let _ = writeln!(x, r#"    <geom name="floor" type="plane" size="4 4 0.1" pos="0 0 {floor_z:.4}" material="floor"/>"#);
    // Pedestal under the robot base (visual only).
    let _ = writeln!(
        x,
        r#"    <geom name="pedestal" type="cylinder" size="0.09 {h:.4}" pos="-0.03 0 {c:.4}" rgba="0.3 0.3 0.32 1" contype="0" conaffinity="0"/>"#,
        h = (0.0 - floor_z) / 2.0,
        c = floor_z / 2.0
    );
    // Table top: its coefficients win in contacts with the object (priority 1).
    let _ = writeln!(
        x,
        r#"    <geom name="table" type="box" size="{sx:.4} {sy:.4} {sz:.4}" pos="{cx:.4} {cy:.4} {cz:.4}" friction="{f} 0.005 0.0001" priority="1" rgba="{rgba}"/>"#,
        sx = t.size[0] / 2.0,
        sy = t.size[1] / 2.0,
        sz = t.thickness / 2.0,
        cx = t.center[0],
        cy = t.center[1],
        cz = t.height - t.thickness / 2.0,
        f = t.friction,
        rgba = rgba(t.rgba)
    );
    // Legs, visual only.
    let leg_h = (t.height - t.thickness - floor_z) / 2.0;
    for (sx, sy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        let lx = t.center[0] + sx * (t.size[0] / 2.0 - 0.05);
        let ly = t.center[1] + sy * (t.size[1] / 2.0 - 0.05);
        let _ = writeln!(
            x,
            r#"    <geom type="box" size="0.025 0.025 {leg_h:.4}" pos="{lx:.4} {ly:.4} {lz:.4}" rgba="0.45 0.38 0.3 1" contype="0" conaffinity="0"/>"#,
            lz = floor_z + leg_h
        );
    }
    for w in &spec.walls {
        let _ = writeln!(
            x,
            r#"    <geom name="wall_{n}" type="box" size="{a:.4} {b:.4} {c:.4}" pos="{px:.4} {py:.4} {pz:.4}" euler="0 0 {yaw:.6}" friction="{f} 0.005 0.0001" priority="1" rgba="{rgba}"/>"#,
            n = w.name,
            a = w.size[0] / 2.0,
            b = w.size[1] / 2.0,
            c = w.size[2] / 2.0,
            px = w.center[0],
            py = w.center[1],
            pz = t.height + w.size[2] / 2.0,
            yaw = w.yaw_deg.to_radians(),
            f = w.friction,
            rgba = rgba(w.rgba)
        );
    }
    let o = &spec.object;
    let half = obj.half_extents();
    let (gtype, gsize) = match o.shape {
        Shape::Box => ("box", format!("{:.5} {:.5} {:.5}", half.x, half.y, half.z)),
        Shape::Cylinder => ("cylinder", format!("{:.5} {:.5}", half.x, half.z)),
    };
    let _ = write!(
        x,
        r#"    <body name="object" pos="{px:.4} {py:.4} {pz:.5}">
      <freejoint name="object_joint"/>
      <geom name="object" type="{gtype}" size="{gsize}" mass="{mass}" friction="{f} 0.005 0.0001" rgba="{rgba}"/>
    </body>
"#,
        px = o.position[0],
        py = o.position[1],
        pz = t.height + half.z,
        mass = obj.mass,
        f = obj.friction,
        rgba = rgba(o.rgba)
    );
    for c in &spec.cameras {
        let (r, u) = camera_axes(c.pos, c.target);
        let _ = writeln!(
            x,
            r#"    <camera name="{n}" pos="{p}" xyaxes="{r} {u}" fovy="{fov}"/>"#,
            n = c.name,
            p = fmt3(c.pos),
            r = fmt3([r.x, r.y, r.z]),
            u = fmt3([u.x, u.y, u.z]),
            fov = c.fovy
        );
    }
    x.push_str("  </worldbody>\n</mujoco>\n");
    x
}

fn robot_spec(robot: &RobotSource) -> Result<MjSpec, SimError> {
    match robot {
        RobotSource::Builtin => {
            MjSpec::from_xml_string(BUILTIN_PANDA).map_err(|e| SimError::Robot { path: "built-in panda.xml".into(), message: e.to_string() })
        }
        RobotSource::External(p) => {
            if !p.is_file() {
                return Err(SimError::Robot { path: p.display().to_string(), message: "no such file".into() });
            }
            let mut s = MjSpec::from_xml(p).map_err(|e| SimError::Robot { path: p.display().to_string(), message: e.to_string() })?;
            // Menagerie's Panda has no TCP site: add one between the finger-tip pads.
            if s.site("tcp").is_none() {
                let hand = s.body_mut("hand").ok_or_else(|| SimError::Robot {
                    path: p.display().to_string(),
                    message: "no body named 'hand' (expected a Panda with Menagerie's names)".into(),
                })?;
                hand.add_site().with_name("tcp").with_pos([0.0, 0.0, 0.1034]);
            }
            Ok(s)
        }
    }
}

/// Compiles the scene with the robot and returns the model with its indices.
pub fn compile(spec: &ScenarioSpec, robot: &RobotSource, obj: &ObjectParams) -> Result<(MjModel, Indices), SimError> {
    let mut scene = MjSpec::from_xml_string(&scene_xml(spec, obj)).map_err(|e| SimError::Compile(e.to_string()))?;
    let mut robot_spec = robot_spec(robot)?;
    scene.world_body_mut().attach_by_deep_copy(&mut robot_spec, ROBOT_PREFIX, "").map_err(|e| SimError::Compile(format!("attaching the robot: {e}")))?;
    let mut model = scene.compile().map_err(|e| SimError::Compile(e.to_string()))?;
    let idx = index_and_convert(&mut model, spec, robot)?;
    Ok((model, idx))
}

fn id(model: &MjModel, kind: MjtObjBase, name: &str, robot: &RobotSource) -> Result<usize, SimError> {
    model
        .name_to_id(kind, name)
        .or_else(|| model.name_to_id(kind, &format!("{ROBOT_PREFIX}{name}")))
        .ok_or_else(|| SimError::Robot { path: robot.describe(), message: format!("no {kind:?} named '{name}' (expected a Panda with Menagerie's names)") })
}

/// Finds every id we use and converts the actuators: arm → torque motors, gripper → stiff
/// position servo on the finger opening (metres), hand and finger geoms → high friction.
fn index_and_convert(model: &mut MjModel, spec: &ScenarioSpec, robot: &RobotSource) -> Result<Indices, SimError> {
    use mujoco_rs::mujoco_c::_mjtObjBase::*;
    let mut arm_joint = [0usize; 7];
    for (i, j) in arm_joint.iter_mut().enumerate() {
        *j = id(model, mjOBJ_JOINT, &format!("joint{}", i + 1), robot)?;
    }
    let fingers = [id(model, mjOBJ_JOINT, "finger_joint1", robot)?, id(model, mjOBJ_JOINT, "finger_joint2", robot)?];
    let hand_body = id(model, mjOBJ_BODY, "hand", robot)?;
    let finger_bodies = [id(model, mjOBJ_BODY, "left_finger", robot)?, id(model, mjOBJ_BODY, "right_finger", robot)?];
    let tcp_site = id(model, mjOBJ_SITE, "tcp", robot)?;
    let object_body = id(model, mjOBJ_BODY, "object", robot)?;
    let object_geom = id(model, mjOBJ_GEOM, "object", robot)?;
    let object_joint = id(model, mjOBJ_JOINT, "object_joint", robot)?;
    let table_geom = id(model, mjOBJ_GEOM, "table", robot)?;
    let wall_geoms = spec.walls.iter().map(|w| id(model, mjOBJ_GEOM, &format!("wall_{}", w.name), robot)).collect::<Result<Vec<_>, _>>()?;
    let cameras = spec.cameras.iter().map(|c| id(model, mjOBJ_CAMERA, &c.name, robot).map(|i| (c.name.clone(), i))).collect::<Result<Vec<_>, _>>()?;

    let nu = model.ffi().nu as usize;
    let ngeom = model.ffi().ngeom as usize;
    let jnt_qposadr: Vec<usize> = model.jnt_qposadr().iter().map(|&a| a as usize).collect();
    let jnt_dofadr: Vec<usize> = model.jnt_dofadr().iter().map(|&a| a as usize).collect();
    let geom_body: Vec<usize> = model.geom_bodyid().iter().map(|&b| b as usize).collect();
    let tendon_split = model.name_to_id(mjOBJ_TENDON, &format!("{ROBOT_PREFIX}split"));

    // SAFETY: every view below covers exactly the arrays' documented sizes (nu·k, ngeom·3),
    // and no other reference into the model is alive while they are used.
    let m = unsafe { model.ffi_mut() };
    let trntype = unsafe { view(m.actuator_trntype, nu, 1) }.to_vec();
    let trnid = unsafe { view(m.actuator_trnid, nu, 2) }.to_vec();
    let forcelimited = unsafe { view(m.actuator_forcelimited, nu, 1) }.to_vec();
    let forcerange = unsafe { view(m.actuator_forcerange, nu, 2) }.to_vec();
    let gaintype = unsafe { view_mut(m.actuator_gaintype, nu, 1) };
    let biastype = unsafe { view_mut(m.actuator_biastype, nu, 1) };
    let gainprm = unsafe { view_mut(m.actuator_gainprm, nu, 10) };
    let biasprm = unsafe { view_mut(m.actuator_biasprm, nu, 10) };
    let ctrlrange = unsafe { view_mut(m.actuator_ctrlrange, nu, 2) };
    let ctrllimited = unsafe { view_mut(m.actuator_ctrllimited, nu, 1) };

    let mut arm_act = [usize::MAX; 7];
    let mut torque_limits = [[0.0; 2]; 7];
    let mut gripper_act = None;
    for a in 0..nu {
        let target = trnid[2 * a] as usize;
        let is_joint = trntype[a] == mjtTrn::mjTRN_JOINT as i32;
        let is_tendon = trntype[a] == mjtTrn::mjTRN_TENDON as i32;
        if is_joint {
            if let Some(k) = arm_joint.iter().position(|&j| j == target) {
                let lim = if forcelimited[a] { [forcerange[2 * a], forcerange[2 * a + 1]] } else { [-PANDA_TORQUE_LIMITS[k], PANDA_TORQUE_LIMITS[k]] };
                gaintype[a] = mjtGain::mjGAIN_FIXED as i32;
                biastype[a] = mjtBias::mjBIAS_NONE as i32;
                gainprm[10 * a..10 * a + 10].fill(0.0);
                gainprm[10 * a] = 1.0;
                biasprm[10 * a..10 * a + 10].fill(0.0);
                ctrlrange[2 * a] = lim[0];
                ctrlrange[2 * a + 1] = lim[1];
                ctrllimited[a] = true;
                arm_act[k] = a;
                torque_limits[k] = lim;
                continue;
            }
        }
        let drives_fingers = (is_tendon && Some(target) == tendon_split) || (is_joint && fingers.contains(&target));
        if drives_fingers && gripper_act.is_none() {
            gaintype[a] = mjtGain::mjGAIN_FIXED as i32;
            biastype[a] = mjtBias::mjBIAS_AFFINE as i32;
            gainprm[10 * a..10 * a + 10].fill(0.0);
            gainprm[10 * a] = GRIPPER_KP;
            biasprm[10 * a..10 * a + 10].fill(0.0);
            biasprm[10 * a + 1] = -GRIPPER_KP;
            biasprm[10 * a + 2] = -GRIPPER_KD;
            ctrlrange[2 * a] = GRIPPER_CLOSED;
            ctrlrange[2 * a + 1] = GRIPPER_OPEN;
            ctrllimited[a] = true;
            gripper_act = Some(a);
        }
    }
    if let Some(k) = arm_act.iter().position(|&a| a == usize::MAX) {
        return Err(SimError::Robot { path: robot.describe(), message: format!("no actuator drives joint{}", k + 1) });
    }
    let gripper_act = gripper_act
        .ok_or_else(|| SimError::Robot { path: robot.describe(), message: "no actuator drives the fingers (tendon 'split' or finger_joint1/2)".into() })?;
    let friction = unsafe { view_mut(m.geom_friction, ngeom, 3) };
    for g in 0..ngeom {
        let b = geom_body[g];
        if b == hand_body || finger_bodies.contains(&b) {
            friction[3 * g] = GRIPPER_FRICTION;
        }
    }
    Ok(Indices {
        arm_qpos: arm_joint.map(|j| jnt_qposadr[j]),
        arm_dof: arm_joint.map(|j| jnt_dofadr[j]),
        arm_act,
        torque_limits,
        gripper_act,
        finger_qpos: fingers.map(|j| jnt_qposadr[j]),
        finger_bodies,
        hand_body,
        tcp_site,
        object_body,
        object_geom,
        object_qpos: jnt_qposadr[object_joint],
        object_dof: jnt_dofadr[object_joint],
        table_geom,
        wall_geoms,
        cameras,
    })
}

/// A compiled world: model, data and indices, for one object parameter set.
pub struct World {
    pub spec: ScenarioSpec,
    pub robot: RobotSource,
    pub object: ObjectParams,
    pub idx: Indices,
    pub data: MjData<Box<MjModel>>,
}

impl World {
    pub fn new(spec: ScenarioSpec, robot: RobotSource, object: ObjectParams) -> Result<Self, SimError> {
        let (model, idx) = compile(&spec, &robot, &object)?;
        let data = MjData::new(Box::new(model));
        Ok(Self { spec, robot, object, idx, data })
    }

    /// Recompiles when the object's size changes; mass and friction are set in place.
    pub fn set_object(&mut self, object: ObjectParams) -> Result<(), SimError> {
        if object.size != self.object.size {
            *self = World::new(self.spec.clone(), self.robot.clone(), object)?;
            return Ok(());
        }
        if object != self.object {
            let (nbody, ngeom) = (self.model().ffi().nbody as usize, self.model().ffi().ngeom as usize);
            let (b, g) = (self.idx.object_body, self.idx.object_geom);
            let scale = object.mass / self.object.mass;
            // SAFETY: only values change (no sizes or addresses); the data stays compatible.
            let m = unsafe { self.data.model_mut().ffi_mut() };
            unsafe {
                view_mut(m.body_mass, nbody, 1)[b] = object.mass;
                for v in &mut view_mut(m.body_inertia, nbody, 3)[3 * b..3 * b + 3] {
                    *v *= scale;
                }
                view_mut(m.geom_friction, ngeom, 3)[3 * g] = object.friction;
            }
            self.object = object;
        }
        Ok(())
    }

    pub fn model(&self) -> &MjModel {
        self.data.model()
    }
}
