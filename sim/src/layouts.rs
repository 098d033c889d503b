//! Randomized scene layouts for the planner's corpus: the table's edges and walls on any side
//! of the object (the robot's corner of the table fixed), five object kinds with sizes and
//! colours from ranges, distractors, lighting and camera jitter; and the careful oracle plan for each, the
//! structure and direction a careful person would choose.
//!
//! The oracle's rules: a usable table edge within pushing reach beats a wall (push-to-edge is
//! the more reliable skill); a wall needs a straight side to pivot against, so a pan (round)
//! only goes to an edge; the structure must be the first thing met along the push (a wall in
//! front of an edge hides it); nothing is pushed back towards the robot; nothing usable in
//! reach → no plan.

use crate::directions::world_axis;
use dexdiff_core::scenario::{ObjectRandomization, OptimalPlan, Shape, Wall};
use dexdiff_core::{Direction, PlanTuple, ScenarioSpec, Structure};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// How far (m) the object's face may be from an edge for a push-to-edge, and from a wall.
pub const EDGE_REACH: f64 = 0.20;
pub const WALL_REACH: f64 = 0.12;

/// The look of the scenes: `Lab` as the built-in scenes (tan table, blue walls); `Shelf` the
/// unseen structures of the fine-tuning corpus (grey storage-box tops, wooden shelf sides).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LayoutStyle {
    Lab,
    Shelf,
}

impl std::str::FromStr for LayoutStyle {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "lab" => Ok(Self::Lab),
            "shelf" => Ok(Self::Shelf),
            _ => Err(format!("unknown layout style '{s}' (lab, shelf)")),
        }
    }
}

pub const OBJECT_KINDS: [&str; 5] = ["book", "box", "folder", "toolbox", "pan"];

/// What one direction offers the object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SideReading {
    pub direction: Direction,
    /// The structure met first along the push and the gap (m) from the object's face to it.
    pub structure: Structure,
    pub gap: f64,
    pub usable: bool,
}

fn uniform(rng: &mut impl Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.gen_range(r[0]..r[1])
    } else {
        r[0]
    }
}

fn jitter(rng: &mut impl Rng, c: [f32; 3], d: f32) -> [f32; 4] {
    let mut o = [0.0, 0.0, 0.0, 1.0];
    for i in 0..3 {
        o[i] = (c[i] + rng.gen_range(-d..d)).clamp(0.0, 1.0);
    }
    o
}

/// The object's footprint half-extent along a horizontal world direction.
fn half_extent(spec: &ScenarioSpec, axis: &nalgebra::Vector3<f64>) -> f64 {
    let o = &spec.object;
    let (hx, hy) = (o.size[0] / 2.0, o.size[1] / 2.0);
    if o.shape == Shape::Cylinder {
        return hx;
    }
    let (s, c) = o.yaw_deg.to_radians().sin_cos();
    let (ex, ey) = (nalgebra::Vector3::new(c, s, 0.0), nalgebra::Vector3::new(-s, c, 0.0));
    hx * ex.dot(axis).abs() + hy * ey.dot(axis).abs()
}

/// Where a horizontal ray from `p` along `a` enters the wall's footprint (a box of size
/// `size[0]` × `size[1]` turned by `yaw_deg`), by the slab method in the wall's frame.
fn ray_hits_box(p: &nalgebra::Vector3<f64>, a: &nalgebra::Vector3<f64>, w: &Wall) -> Option<f64> {
    let (s, c) = w.yaw_deg.to_radians().sin_cos();
    let rel = [p.x - w.center[0], p.y - w.center[1]];
    let pl = [c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]];
    let al = [c * a.x + s * a.y, -s * a.x + c * a.y];
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    for k in 0..2 {
        let h = w.size[k] / 2.0;
        if al[k].abs() < 1e-9 {
            if pl[k].abs() > h {
                return None;
            }
            continue;
        }
        let (ta, tb) = ((-h - pl[k]) / al[k], (h - pl[k]) / al[k]);
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    (t0 <= t1 && t0 > 0.0).then_some(t0)
}

/// What each direction offers the object in `spec` (front camera's directions), by the
/// oracle's rules.
pub fn readings(spec: &ScenarioSpec) -> Vec<SideReading> {
    let cam = spec.camera("front").cloned().unwrap_or_else(|| spec.cameras[0].clone());
    let p = nalgebra::Vector3::new(spec.object.position[0], spec.object.position[1], 0.0);
    let t = &spec.table;
    let mut out = vec![];
    for d in [Direction::Front, Direction::Left, Direction::Right] {
        let a = world_axis(&cam, d);
        let face = half_extent(spec, &a);
        // Table edge along a (axis-aligned table).
        let edge = [
            (t.center[0] + t.size[0] / 2.0 - p.x) / a.x,
            (t.center[0] - t.size[0] / 2.0 - p.x) / a.x,
            (t.center[1] + t.size[1] / 2.0 - p.y) / a.y,
            (t.center[1] - t.size[1] / 2.0 - p.y) / a.y,
        ]
        .into_iter()
        .filter(|s| s.is_finite() && *s > 0.0)
        .fold(f64::INFINITY, f64::min);
        // Walls (not distractors) crossed by the ray from the object's centre along a.
        let mut wall = f64::INFINITY;
        for w in spec.walls.iter().filter(|w| !w.name.starts_with("distractor")) {
            if let Some(t) = ray_hits_box(&p, &a, w) {
                wall = wall.min(t);
            }
        }
        let (structure, dist) = if wall < edge { (Structure::Wall, wall) } else { (Structure::Edge, edge) };
        let gap = dist - face;
        let usable = match structure {
            Structure::Edge => gap <= EDGE_REACH,
            Structure::Wall => gap <= WALL_REACH && spec.object.shape == Shape::Box,
        };
        out.push(SideReading { direction: d, structure, gap, usable });
    }
    out
}

/// The careful oracle's plan for the object in `spec` (None: nothing usable in reach).
pub fn careful_plan(spec: &ScenarioSpec) -> Option<PlanTuple> {
    let r = readings(spec);
    let best = |s: Structure| r.iter().filter(|x| x.usable && x.structure == s).min_by(|a, b| a.gap.total_cmp(&b.gap));
    best(Structure::Edge).or_else(|| best(Structure::Wall)).map(|x| PlanTuple::new(x.direction, spec.object.name.clone(), x.structure))
}

/// A random layout derived from `base` (its robot, gripper, physics and cameras), with its
/// careful oracle plan.
pub fn random_layout(base: &ScenarioSpec, style: LayoutStyle, rng: &mut impl Rng) -> (ScenarioSpec, Option<PlanTuple>) {
    let mut s = base.clone();
    let kind = OBJECT_KINDS[rng.gen_range(0..OBJECT_KINDS.len())];
    let o = &mut s.object;
    o.name = kind.into();
    let (shape, size) = match kind {
        "book" => (Shape::Box, [uniform(rng, [0.15, 0.21]), uniform(rng, [0.20, 0.26]), uniform(rng, [0.03, 0.05])]),
        "folder" => (Shape::Box, [uniform(rng, [0.22, 0.26]), uniform(rng, [0.28, 0.32]), uniform(rng, [0.015, 0.025])]),
        "box" => (Shape::Box, [uniform(rng, [0.20, 0.26]), uniform(rng, [0.20, 0.26]), uniform(rng, [0.06, 0.08])]),
        "toolbox" => (Shape::Box, [uniform(rng, [0.14, 0.18]), uniform(rng, [0.30, 0.36]), uniform(rng, [0.08, 0.10])]),
        _ => {
            let d = uniform(rng, [0.20, 0.26]);
            (Shape::Cylinder, [d, d, uniform(rng, [0.035, 0.05])])
        }
    };
    o.shape = shape;
    o.size = size;
    // Reds and oranges (the heuristic baseline finds the object by colour).
    let base_rgb = [[0.80, 0.15, 0.12], [0.85, 0.25, 0.10], [0.70, 0.10, 0.18]][rng.gen_range(0..3)];
    o.rgba = jitter(rng, base_rgb, 0.06);
    o.position = [0.47 + rng.gen_range(-0.05..0.05), rng.gen_range(-0.08..0.08)];
    o.yaw_deg = if rng.gen_bool(0.5) { 90.0 } else { 0.0 } + rng.gen_range(-12.0..12.0);
    o.randomize = ObjectRandomization { size_scale: [1.0, 1.0], mass_scale: [1.0, 1.0], friction_scale: [1.0, 1.0], ..Default::default() };
    let (px, py) = (o.position[0], o.position[1]);
    let hx = half_extent(&s, &nalgebra::Vector3::x());
    let hy = half_extent(&s, &nalgebra::Vector3::y());
    // Gaps from the object's faces to the table's edges: each side near (within reach) or far.
    let mut gaps = [0.0; 3];
    for g in gaps.iter_mut() {
        *g = if rng.gen_bool(0.4) { uniform(rng, [0.03, 0.18]) } else { uniform(rng, [0.25, 0.45]) };
    }
    let [g_front, g_left, g_right] = gaps;
    let x0 = 0.15;
    let x1 = px + hx + g_front;
    let (y0, y1) = (py - hy - g_left, py + hy + g_right);
    s.table.center = [(x0 + x1) / 2.0, (y0 + y1) / 2.0];
    s.table.size = [x1 - x0, y1 - y0];
    let (table_rgb, wall_rgb) = match style {
        LayoutStyle::Lab => ([0.62, 0.52, 0.40], [0.38, 0.46, 0.78]),
        LayoutStyle::Shelf => ([0.55, 0.56, 0.58], [0.55, 0.40, 0.26]),
    };
    s.table.rgba = jitter(rng, table_rgb, 0.04);
    s.walls.clear();
    // Walls on the table between the object and an edge, on up to three sides.
    let wall_h = match style {
        LayoutStyle::Lab => 0.107,
        LayoutStyle::Shelf => 0.14,
    };
    for (i, (side, edge_gap)) in [(Direction::Front, g_front), (Direction::Left, g_left), (Direction::Right, g_right)].into_iter().enumerate() {
        if !rng.gen_bool(0.4) {
            continue;
        }
        let g = if rng.gen_bool(0.6) { uniform(rng, [0.03, 0.11]) } else { uniform(rng, [0.14, 0.30]) };
        if g + 0.03 > edge_gap {
            continue;
        }
        let t = 0.02;
        let rgba = jitter(rng, wall_rgb, 0.05);
        let w = match side {
            // Size is the box's extent along x and y: a front wall is thin in x.
            Direction::Front => Wall {
                name: format!("wall-{i}"),
                center: [px + hx + g + t / 2.0, py],
                size: [t, uniform(rng, [0.45, 0.6]), wall_h],
                yaw_deg: 0.0,
                friction: 0.3,
                rgba,
            },
            Direction::Left => Wall {
                name: format!("wall-{i}"),
                center: [px, py - hy - g - t / 2.0],
                size: [uniform(rng, [0.45, 0.6]), t, wall_h],
                yaw_deg: 0.0,
                friction: 0.3,
                rgba,
            },
            _ => Wall {
                name: format!("wall-{i}"),
                center: [px, py + hy + g + t / 2.0],
                size: [uniform(rng, [0.45, 0.6]), t, wall_h],
                yaw_deg: 0.0,
                friction: 0.3,
                rgba,
            },
        };
        s.walls.push(w);
    }
    // Distractors: small low blocks between the robot and the object, out of every push's way.
    for i in 0..rng.gen_range(0..3) {
        let x = uniform(rng, [0.2, (px - hx - 0.06).max(0.21)]);
        let y = uniform(rng, [y0 + 0.05, y1 - 0.05]);
        let e = uniform(rng, [0.035, 0.055]);
        let colour = [[0.2, 0.65, 0.25], [0.9, 0.85, 0.2], [0.85, 0.85, 0.85]][rng.gen_range(0..3)];
        let rgba = jitter(rng, colour, 0.05);
        s.walls.push(Wall { name: format!("distractor-{i}"), center: [x, y], size: [e, e, e], yaw_deg: rng.gen_range(0.0..90.0), friction: 0.3, rgba });
    }
    // Lighting jitter: brighter and dimmer rooms, the sun from other directions.
    s.lighting.ambient = (s.lighting.ambient + rng.gen_range(-0.08..0.08)).clamp(0.0, 1.0);
    s.lighting.headlight = (s.lighting.headlight + rng.gen_range(-0.12..0.12)).clamp(0.0, 1.0);
    s.lighting.sun = (s.lighting.sun + rng.gen_range(-0.15..0.15)).clamp(0.0, 1.0);
    s.lighting.sun_dir = [rng.gen_range(-0.5..0.5), rng.gen_range(-0.5..0.5), -1.0];
    // Camera jitter.
    for c in s.cameras.iter_mut() {
        for k in 0..3 {
            c.pos[k] += rng.gen_range(-0.04..0.04);
            c.target[k] += rng.gen_range(-0.02..0.02);
        }
        c.fovy += rng.gen_range(-2.0..2.0);
    }
    s.name = format!(
        "layout-{}",
        match style {
            LayoutStyle::Lab => "lab",
            LayoutStyle::Shelf => "shelf",
        }
    );
    s.description = "randomized corpus layout".into();
    let plan = careful_plan(&s);
    if let Some(p) = &plan {
        s.optimal = OptimalPlan { push: p.push, structure: p.structure };
    }
    s.alternatives.clear();
    (s, plan)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_oracle_chooses_what_the_built_in_scenes_say_is_optimal() {
        for name in ["basic", "broad", "surround"] {
            let spec = crate::scenarios::load(name).unwrap();
            let plan = careful_plan(&spec).unwrap_or_else(|| panic!("{name}: {:?}", readings(&spec)));
            assert_eq!((plan.push, plan.structure), (spec.optimal.push, spec.optimal.structure), "{name}: {:?}", readings(&spec));
        }
    }

    #[test]
    fn the_oracle_prefers_an_edge_keeps_pans_off_walls_and_says_when_nothing_is_in_reach() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let base = crate::scenarios::load("basic").unwrap();
        let (mut edges, mut walls, mut none) = (0, 0, 0);
        for _ in 0..400 {
            let (spec, plan) = random_layout(&base, LayoutStyle::Lab, &mut rng);
            let r = readings(&spec);
            match &plan {
                Some(p) if p.structure == Structure::Edge => {
                    edges += 1;
                    let chosen = r.iter().find(|x| x.direction == p.push).unwrap();
                    assert!(chosen.usable && chosen.gap <= EDGE_REACH);
                    assert!(r.iter().filter(|x| x.usable && x.structure == Structure::Edge).all(|x| x.gap >= chosen.gap));
                }
                Some(p) => {
                    walls += 1;
                    assert_ne!(spec.object.shape, Shape::Cylinder, "a pan never goes to a wall");
                    assert!(!r.iter().any(|x| x.usable && x.structure == Structure::Edge), "an edge in reach beats a wall");
                    assert_eq!(r.iter().find(|x| x.direction == p.push).unwrap().structure, Structure::Wall);
                }
                None => {
                    none += 1;
                    assert!(!r.iter().any(|x| x.usable));
                }
            }
            assert!((spec.table.center[0] - spec.table.size[0] / 2.0 - 0.15).abs() < 1e-9, "the robot's corner stays");
        }
        // Every answer occurs often enough to learn from.
        assert!(edges > 80 && walls > 40 && none > 30, "edges {edges} walls {walls} none {none}");
    }
}
