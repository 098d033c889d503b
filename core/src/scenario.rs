//! Scene specs: one TOML file per scene states everything the scene is. Unknown keys, wrong
//! types, missing keys and out-of-range values are errors naming the file, the key and the line.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// A spec problem: which file, which key (dotted path, `walls[1].size`), which line.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecError {
    pub file: String,
    pub key: String,
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{}: key `{}`: {}", self.file, l, self.key, self.message),
            None => write!(f, "{}: key `{}`: {}", self.file, self.key, self.message),
        }
    }
}

impl std::error::Error for SpecError {}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Cone {
    Pyramidal,
    Elliptic,
}

/// Solver settings. Hard friction (noslip, or an elliptic cone with a high impratio) is what
/// lets a fingertip lift a box against a wall; MuJoCo's default soft contacts creep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Physics {
    #[serde(default = "default_noslip")]
    pub noslip_iterations: u32,
    #[serde(default = "default_cone")]
    pub cone: Cone,
    #[serde(default = "one")]
    pub impratio: f64,
}

fn default_noslip() -> u32 {
    10
}
fn default_cone() -> Cone {
    Cone::Pyramidal
}
fn one() -> f64 {
    1.0
}

impl Default for Physics {
    fn default() -> Self {
        Self { noslip_iterations: default_noslip(), cone: default_cone(), impratio: 1.0 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table {
    /// Extent along world x and y, metres.
    pub size: [f64; 2],
    /// Centre of the top face in x, y.
    pub center: [f64; 2],
    /// Height of the top face (the robot base stands at z = 0).
    pub height: f64,
    pub thickness: f64,
    pub friction: f64,
    #[serde(default = "table_rgba")]
    pub rgba: [f32; 4],
}

fn table_rgba() -> [f32; 4] {
    [0.62, 0.52, 0.40, 1.0]
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    pub name: String,
    /// Centre of the wall's footprint in x, y (it stands on the table top).
    pub center: [f64; 2],
    /// Full size: length along its own x, thickness along its own y, height.
    pub size: [f64; 3],
    #[serde(default)]
    pub yaw_deg: f64,
    #[serde(default = "wall_friction")]
    pub friction: f64,
    #[serde(default = "wall_rgba")]
    pub rgba: [f32; 4],
}

fn wall_friction() -> f64 {
    0.3
}
fn wall_rgba() -> [f32; 4] {
    [0.35, 0.45, 0.75, 1.0]
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Shape {
    /// A flat box (book, folder, toolbox); size = full x, y, z.
    Box,
    /// A shallow cylinder (pan); size = diameter, diameter, thickness.
    Cylinder,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct ObjectRandomization {
    /// Offsets added to the nominal position, uniform in [lo, hi], metres.
    #[serde(default)]
    pub x: [f64; 2],
    #[serde(default)]
    pub y: [f64; 2],
    #[serde(default)]
    pub yaw_deg: [f64; 2],
    /// Multipliers, uniform in [lo, hi]; [1, 1] (the default) keeps the nominal value.
    #[serde(default = "unit_range")]
    pub size_scale: [f64; 2],
    #[serde(default = "unit_range")]
    pub mass_scale: [f64; 2],
    #[serde(default = "unit_range")]
    pub friction_scale: [f64; 2],
}

fn unit_range() -> [f64; 2] {
    [1.0, 1.0]
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// What the planner calls it: book, box, folder, toolbox, pan.
    pub name: String,
    pub shape: Shape,
    pub size: [f64; 3],
    pub mass: f64,
    pub friction: f64,
    #[serde(default = "object_rgba")]
    pub rgba: [f32; 4],
    /// Nominal centre in x, y (it lies flat on the table).
    pub position: [f64; 2],
    #[serde(default)]
    pub yaw_deg: f64,
    #[serde(default = "ObjectRandomization::nominal")]
    pub randomize: ObjectRandomization,
}

impl ObjectRandomization {
    pub fn nominal() -> Self {
        Self { size_scale: unit_range(), mass_scale: unit_range(), friction_scale: unit_range(), ..Default::default() }
    }
}

fn object_rgba() -> [f32; 4] {
    [0.80, 0.15, 0.12, 1.0]
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperStart {
    /// Nominal TCP position at reset.
    pub position: [f64; 3],
    /// Half-width of the uniform randomization per axis.
    #[serde(default)]
    pub range: [f64; 3],
    /// The hand's approach axis (from palm to fingertips) in the world.
    pub approach: [f64; 3],
    /// The hand's opening axis (finger to finger) in the world; made orthogonal to `approach`.
    pub opening: [f64; 3],
    /// Joint configuration the start-pose IK begins from.
    #[serde(default = "ik_seed")]
    pub ik_seed: [f64; 7],
}

fn ik_seed() -> [f64; 7] {
    [0.0, 0.3, 0.0, -2.3, 0.0, 2.6, 0.785]
}

/// robosuite's OSC_POSE settings; see `dexdiff_sim::osc`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    #[serde(default = "kp150")]
    pub kp_pos: f64,
    #[serde(default = "kp150")]
    pub kp_ori: f64,
    #[serde(default = "one")]
    pub damping_ratio: f64,
    #[serde(default = "kp_null")]
    pub nullspace_kp: f64,
    /// Metres per unit of action, per axis (Zhou & Held: 3 cm).
    #[serde(default = "max_translation")]
    pub max_translation: f64,
    /// Radians per unit of action, per axis (Zhou & Held: 0.2 rad).
    #[serde(default = "max_rotation")]
    pub max_rotation: f64,
    /// Goal positions are clipped to this box.
    #[serde(default = "ws_min")]
    pub workspace_min: [f64; 3],
    #[serde(default = "ws_max")]
    pub workspace_max: [f64; 3],
}

fn kp150() -> f64 {
    150.0
}
fn kp_null() -> f64 {
    10.0
}
fn max_translation() -> f64 {
    0.03
}
fn max_rotation() -> f64 {
    0.2
}
fn ws_min() -> [f64; 3] {
    [0.15, -0.6, -0.06]
}
fn ws_max() -> [f64; 3] {
    [0.85, 0.6, 0.5]
}

impl Default for ControllerSpec {
    fn default() -> Self {
        Self {
            kp_pos: 150.0,
            kp_ori: 150.0,
            damping_ratio: 1.0,
            nullspace_kp: 10.0,
            max_translation: max_translation(),
            max_rotation: max_rotation(),
            workspace_min: ws_min(),
            workspace_max: ws_max(),
        }
    }
}

/// Per step: -(25·ΔT + 4·ΔR) / dense_scale; at the end `success` or `failure`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardSpec {
    #[serde(default = "dense_scale")]
    pub dense_scale: f64,
    #[serde(default = "terminal_success")]
    pub success: f64,
    #[serde(default = "terminal_failure")]
    pub failure: f64,
}

fn dense_scale() -> f64 {
    100.0
}
fn terminal_success() -> f64 {
    10.0
}
fn terminal_failure() -> f64 {
    -10.0
}

impl Default for RewardSpec {
    fn default() -> Self {
        Self { dense_scale: dense_scale(), success: terminal_success(), failure: terminal_failure() }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    pub name: String,
    pub pos: [f64; 3],
    /// The point the camera looks at (its up vector is the world z).
    pub target: [f64; 3],
    #[serde(default = "fovy")]
    pub fovy: f64,
}

fn fovy() -> f64 {
    45.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Actions per episode (70 basic/empty, 40 broad/surround).
    pub horizon: usize,
    /// Actions per second; the physics runs `1 / (control_hz · timestep)` substeps per action.
    pub control_hz: f64,
    /// Physics timestep, seconds.
    pub timestep: f64,
    /// The strategy the paper finds optimal here, as `direction<structure>` parts of a tuple.
    pub optimal: OptimalPlan,
    /// Other strategies that work here (demonstrated too, so the data is multimodal).
    #[serde(default)]
    pub alternatives: Vec<OptimalPlan>,
    #[serde(default)]
    pub physics: Physics,
    pub table: Table,
    #[serde(default)]
    pub walls: Vec<Wall>,
    pub object: ObjectSpec,
    pub gripper: GripperStart,
    #[serde(default)]
    pub controller: ControllerSpec,
    #[serde(default)]
    pub reward: RewardSpec,
    pub cameras: Vec<CameraSpec>,
    #[serde(default)]
    pub lighting: Lighting,
}

/// The scene's light: the viewer's headlight and a directional sun (MuJoCo intensities 0..1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lighting {
    pub ambient: f64,
    pub headlight: f64,
    pub sun: f64,
    /// Direction the sun shines along (world frame).
    pub sun_dir: [f64; 3],
}

impl Default for Lighting {
    fn default() -> Self {
        Self { ambient: 0.35, headlight: 0.55, sun: 0.5, sun_dir: [-0.2, 0.1, -1.0] }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimalPlan {
    pub push: crate::plan::Direction,
    pub structure: crate::plan::Structure,
}

impl ScenarioSpec {
    /// Reads and checks a spec file.
    pub fn from_file(path: &Path) -> Result<Self, SpecError> {
        let file = path.display().to_string();
        let src = std::fs::read_to_string(path).map_err(|e| SpecError {
            file: file.clone(),
            key: String::new(),
            line: None,
            message: format!("cannot read: {e}"),
        })?;
        Self::from_toml(&src, &file)
    }

    /// Parses and checks spec text; `file` names it in errors.
    pub fn from_toml(src: &str, file: &str) -> Result<Self, SpecError> {
        let de = toml::Deserializer::new(src);
        let spec: ScenarioSpec = serde_path_to_error::deserialize(de).map_err(|e| {
            let mut key = path_string(e.path());
            let inner = e.into_inner();
            let message = inner.message().to_string();
            // Missing and unknown fields are reported at their table: name the key itself.
            for marker in ["missing field `", "unknown field `"] {
                if let Some(rest) = message.strip_prefix(marker) {
                    if let Some(end) = rest.find('`') {
                        let field = &rest[..end];
                        if !(key == field || key.ends_with(&format!(".{field}"))) {
                            key = if key.is_empty() { field.to_string() } else { format!("{key}.{field}") };
                        }
                    }
                }
            }
            let line = if message.starts_with("missing field") {
                // The key is absent: point at its table (or line 1 for the top level).
                let parent = key.rsplit_once('.').map(|(p, _)| p.to_string()).unwrap_or_default();
                if parent.is_empty() {
                    Some(1)
                } else {
                    line_of_key(src, &parent)
                }
            } else {
                inner.span().map(|s| line_at(src, s.start)).or_else(|| line_of_key(src, &key))
            };
            SpecError { file: file.to_string(), key, line, message }
        })?;
        spec.validate().map_err(|(key, message)| SpecError { file: file.to_string(), line: line_of_key(src, &key), key, message })?;
        Ok(spec)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a spec always serializes")
    }

    /// Physics substeps per action.
    pub fn substeps(&self) -> usize {
        (1.0 / (self.control_hz * self.timestep)).round() as usize
    }

    pub fn camera(&self, name: &str) -> Option<&CameraSpec> {
        self.cameras.iter().find(|c| c.name == name)
    }

    /// Range checks, returning (key, message) of the first problem.
    fn validate(&self) -> Result<(), (String, String)> {
        fn positive(key: &str, v: f64) -> Result<(), (String, String)> {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err((key.to_string(), format!("must be > 0, got {v}")))
            }
        }
        fn non_negative(key: &str, v: f64) -> Result<(), (String, String)> {
            if v >= 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err((key.to_string(), format!("must be >= 0, got {v}")))
            }
        }
        fn range(key: &str, r: [f64; 2]) -> Result<(), (String, String)> {
            if r[0] <= r[1] {
                Ok(())
            } else {
                Err((key.to_string(), format!("range [{}, {}] has lo > hi", r[0], r[1])))
            }
        }
        if self.name.trim().is_empty() {
            return Err(("name".into(), "must not be empty".into()));
        }
        if self.horizon == 0 || self.horizon > 10_000 {
            return Err(("horizon".into(), format!("must be in 1..=10000, got {}", self.horizon)));
        }
        positive("timestep", self.timestep)?;
        if self.timestep > 0.01 {
            return Err(("timestep".into(), format!("must be <= 0.01 s for stable contacts, got {}", self.timestep)));
        }
        positive("control_hz", self.control_hz)?;
        let sub = 1.0 / (self.control_hz * self.timestep);
        if sub < 1.0 || (sub - sub.round()).abs() > 1e-6 {
            return Err(("control_hz".into(), format!("1 / (control_hz · timestep) = {sub} must be a whole number >= 1")));
        }
        if self.physics.noslip_iterations > 1000 {
            return Err(("physics.noslip_iterations".into(), "must be <= 1000".into()));
        }
        if self.physics.impratio < 1.0 {
            return Err(("physics.impratio".into(), format!("must be >= 1, got {}", self.physics.impratio)));
        }
        positive("table.size[0]", self.table.size[0])?;
        positive("table.size[1]", self.table.size[1])?;
        positive("table.thickness", self.table.thickness)?;
        non_negative("table.friction", self.table.friction)?;
        for (i, w) in self.walls.iter().enumerate() {
            for (j, s) in w.size.iter().enumerate() {
                positive(&format!("walls[{i}].size[{j}]"), *s)?;
            }
            non_negative(&format!("walls[{i}].friction"), w.friction)?;
        }
        let o = &self.object;
        for (j, s) in o.size.iter().enumerate() {
            positive(&format!("object.size[{j}]"), *s)?;
        }
        if o.shape == Shape::Cylinder && (o.size[0] - o.size[1]).abs() > 1e-9 {
            return Err(("object.size".into(), "a cylinder's first two sizes are its diameter and must match".into()));
        }
        positive("object.mass", o.mass)?;
        non_negative("object.friction", o.friction)?;
        let r = &o.randomize;
        range("object.randomize.x", r.x)?;
        range("object.randomize.y", r.y)?;
        range("object.randomize.yaw_deg", r.yaw_deg)?;
        for (k, v) in [("size_scale", r.size_scale), ("mass_scale", r.mass_scale), ("friction_scale", r.friction_scale)] {
            range(&format!("object.randomize.{k}"), v)?;
            positive(&format!("object.randomize.{k}"), v[0])?;
        }
        for (j, v) in self.gripper.range.iter().enumerate() {
            non_negative(&format!("gripper.range[{j}]"), *v)?;
        }
        let a = nalgebra::Vector3::from(self.gripper.approach);
        let b = nalgebra::Vector3::from(self.gripper.opening);
        if a.norm() < 1e-6 {
            return Err(("gripper.approach".into(), "must not be the zero vector".into()));
        }
        if a.normalize().cross(&b).norm() < 1e-3 * b.norm().max(1e-9) || b.norm() < 1e-6 {
            return Err(("gripper.opening".into(), "must not be parallel to gripper.approach".into()));
        }
        let c = &self.controller;
        positive("controller.kp_pos", c.kp_pos)?;
        positive("controller.kp_ori", c.kp_ori)?;
        positive("controller.damping_ratio", c.damping_ratio)?;
        non_negative("controller.nullspace_kp", c.nullspace_kp)?;
        positive("controller.max_translation", c.max_translation)?;
        positive("controller.max_rotation", c.max_rotation)?;
        for j in 0..3 {
            if c.workspace_min[j] >= c.workspace_max[j] {
                return Err(("controller.workspace_min".into(), format!("axis {j}: min must be below workspace_max")));
            }
        }
        positive("reward.dense_scale", self.reward.dense_scale)?;
        if self.cameras.is_empty() {
            return Err(("cameras".into(), "at least one camera (named \"front\") is required".into()));
        }
        for (i, cam) in self.cameras.iter().enumerate() {
            if self.cameras[..i].iter().any(|c| c.name == cam.name) {
                return Err((format!("cameras[{i}].name"), format!("camera name '{}' is used twice", cam.name)));
            }
            if !(cam.fovy > 1.0 && cam.fovy < 170.0) {
                return Err((format!("cameras[{i}].fovy"), format!("must be in (1, 170) degrees, got {}", cam.fovy)));
            }
            let d = nalgebra::Vector3::from(cam.target) - nalgebra::Vector3::from(cam.pos);
            if d.norm() < 1e-6 || d.normalize().cross(&nalgebra::Vector3::z()).norm() < 1e-3 {
                return Err((format!("cameras[{i}].target"), "must differ from pos and not be straight above or below it".into()));
            }
        }
        if self.camera("front").is_none() {
            return Err(("cameras".into(), "a camera named \"front\" is required (plan directions are defined in its image)".into()));
        }
        Ok(())
    }
}

fn path_string(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut out = String::new();
    for seg in path.iter() {
        match seg {
            Segment::Seq { index } => out.push_str(&format!("[{index}]")),
            Segment::Map { key } => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(key);
            }
            Segment::Enum { variant } => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(variant);
            }
            Segment::Unknown => {}
        }
    }
    out
}

fn line_at(src: &str, byte: usize) -> usize {
    src[..byte.min(src.len())].bytes().filter(|b| *b == b'\n').count() + 1
}

/// The line where a dotted key path (`walls[1].size[0]`) is written, if it is.
pub fn line_of_key(src: &str, key: &str) -> Option<usize> {
    let doc = toml_edit::ImDocument::parse(src.to_string()).ok()?;
    // Split `walls[1].size[0]` into names and indices: [Name(walls), Index(1), Name(size), Index(0)].
    let mut steps: Vec<Result<String, usize>> = Vec::new();
    for part in key.split('.') {
        let mut pieces = part.split('[');
        steps.push(Ok(pieces.next().unwrap_or_default().to_string()));
        for p in pieces {
            steps.push(Err(p.trim_end_matches(']').parse().ok()?));
        }
    }
    let mut best = None;
    let mut item: &toml_edit::Item = doc.as_item();
    for step in &steps {
        match step {
            Ok(name) => {
                let table = item.as_table_like()?;
                if let Some(s) = table.key(name).and_then(|k| k.span()) {
                    best = Some(line_at(src, s.start));
                }
                item = match table.get(name) {
                    Some(i) => i,
                    None => return best,
                };
            }
            Err(i) => match item {
                toml_edit::Item::ArrayOfTables(a) => {
                    let t = a.get(*i)?;
                    if let Some(s) = t.span() {
                        best = Some(line_at(src, s.start));
                    }
                    // Continue the walk inside that table.
                    return line_in_table(src, t, &steps[steps.iter().position(|s| std::ptr::eq(s, step))? + 1..]).or(best);
                }
                other => {
                    let v = other.as_value()?.as_array()?.get(*i)?;
                    return v.span().map(|s| line_at(src, s.start)).or(best);
                }
            },
        }
    }
    best
}

fn line_in_table(src: &str, table: &toml_edit::Table, rest: &[Result<String, usize>]) -> Option<usize> {
    let Some((Ok(name), tail)) = rest.split_first() else { return table.span().map(|s| line_at(src, s.start)) };
    let line = table.key(name).and_then(|k| k.span()).map(|s| line_at(src, s.start));
    match (tail.first(), table.get(name)) {
        (Some(Err(i)), Some(item)) => {
            let v = item.as_value().and_then(|v| v.as_array()).and_then(|a| a.get(*i));
            v.and_then(|v| v.span()).map(|s| line_at(src, s.start)).or(line)
        }
        _ => line,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
name = "t"
horizon = 40
control_hz = 2.0
timestep = 0.002
optimal = { push = "front", structure = "wall" }

[table]
size = [0.8, 0.8]
center = [0.55, 0.0]
height = 0.0
thickness = 0.05
friction = 0.3

[[walls]]
name = "front"
center = [0.66, 0.0]
size = [0.8, 0.02, 0.107]

[object]
name = "book"
shape = "box"
size = [0.15, 0.2, 0.05]
mass = 0.129
friction = 1.0
position = [0.52, 0.0]

[gripper]
position = [0.42, 0.0, 0.1]
approach = [0.5, 0.0, -0.866]
opening = [0.866, 0.0, 0.5]

[[cameras]]
name = "front"
pos = [1.6, 0.0, 0.9]
target = [0.5, 0.0, 0.0]
"#;

    #[test]
    fn good_spec_parses() {
        let s = ScenarioSpec::from_toml(GOOD, "t.toml").unwrap();
        assert_eq!(s.substeps(), 250);
        assert_eq!(s.physics.noslip_iterations, 10);
        assert_eq!(s.walls.len(), 1);
    }

    #[test]
    fn missing_key_names_file_key_and_line() {
        let src = GOOD.replace("mass = 0.129\n", "");
        let e = ScenarioSpec::from_toml(&src, "t.toml").unwrap_err();
        assert_eq!(e.file, "t.toml");
        assert_eq!(e.key, "object.mass");
        assert_eq!(e.line, Some(20), "{e}");
        assert!(e.message.contains("missing field"), "{e}");
    }

    #[test]
    fn wrong_type_names_file_key_and_line() {
        let src = GOOD.replace("mass = 0.129", "mass = \"heavy\"");
        let e = ScenarioSpec::from_toml(&src, "t.toml").unwrap_err();
        assert_eq!(e.key, "object.mass");
        assert_eq!(e.line, Some(24), "{e}");
        assert!(e.message.contains("invalid type"), "{e}");
    }

    #[test]
    fn unknown_key_names_file_key_and_line() {
        let src = GOOD.replace("thickness = 0.05", "thickness = 0.05\ncolour = \"red\"");
        let e = ScenarioSpec::from_toml(&src, "t.toml").unwrap_err();
        assert_eq!(e.key, "table.colour", "{e}");
        assert_eq!(e.line, Some(13), "{e}");
        assert!(e.message.contains("unknown field"), "{e}");
        assert!(e.to_string().starts_with("t.toml:13: key `table.colour`"), "{e}");
    }

    #[test]
    fn out_of_range_value_names_its_line() {
        let src = GOOD.replace("size = [0.8, 0.02, 0.107]", "size = [0.8, -0.02, 0.107]");
        let e = ScenarioSpec::from_toml(&src, "t.toml").unwrap_err();
        assert_eq!(e.key, "walls[0].size[1]");
        assert_eq!(e.line, Some(18), "{e}");
        let src = GOOD.replace("control_hz = 2.0", "control_hz = 3.0");
        let e = ScenarioSpec::from_toml(&src, "t.toml").unwrap_err();
        assert_eq!((e.key.as_str(), e.line), ("control_hz", Some(4)), "{e}");
    }

    #[test]
    fn spec_round_trips_through_toml() {
        let s = ScenarioSpec::from_toml(GOOD, "t.toml").unwrap();
        let again = ScenarioSpec::from_toml(&s.to_toml(), "again.toml").unwrap();
        assert_eq!(s, again);
    }
}
