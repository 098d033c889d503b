//! The paper's baseline planner, from the image alone: find the object and the walls by
//! colour and connected components (standing in for the paper's YOLOX detector), find the
//! table by thresholding, measure with the camera model how far the object is from a wall or
//! the table's edge in each direction, and choose the closest structure.

use crate::language::canonical_sentence;
use dexdiff_core::camera::Pinhole;
use dexdiff_core::{Direction, PlanTuple, Structure};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// An RGB image, rows top to bottom, 3 bytes per pixel.
pub struct Rgb<'a> {
    pub width: usize,
    pub height: usize,
    pub data: &'a [u8],
}

impl Rgb<'_> {
    fn px(&self, u: usize, v: usize) -> [u8; 3] {
        let i = 3 * (v * self.width + u);
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

/// What a pixel shows, by colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelClass {
    Object,
    Wall,
    Table,
    /// The robot (white links, black joints) or the sky: occludes, says nothing.
    Occluder,
    /// Anything else (the floor): off the table.
    Other,
}

pub fn classify([r, g, b]: [u8; 3]) -> PixelClass {
    let (r, g, b) = (r as i32, g as i32, b as i32);
    if r > 150 && g < 110 && b < 110 && r - g > 70 {
        PixelClass::Object
    } else if b > 140 && b > r + 45 {
        PixelClass::Wall
    } else if r >= 60 && r > g + 8 && g > b && r >= b + 25 && r - g < 70 {
        // Tan wood, lit or in shadow (a shadow on the table is still the table).
        PixelClass::Table
    } else if (r > 190 && g > 190 && b > 190) || (r < 65 && g < 65 && b < 65) || ((r - g).abs() <= 4 && b > r && b - r <= 15) {
        // The arm: white and black links, and greys with the links' slightly cool tint (the
        // floor's greys are neutral).
        PixelClass::Occluder
    } else {
        PixelClass::Other
    }
}

/// The planner's reading of one direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DirectionReading {
    pub direction: Direction,
    /// The structure found first along this direction, if any within reach.
    pub structure: Option<Structure>,
    /// Distance (m) the object would travel to meet it: from the object's side to the structure.
    pub distance: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeuristicPlan {
    /// None: no object found, or no structure within reach.
    pub plan: Option<PlanTuple>,
    pub sentence: String,
    /// The object's centroid in the image and on the table (world).
    pub object_pixel: Option<(f64, f64)>,
    pub object_world: Option<[f64; 3]>,
    pub object_pixels: usize,
    pub readings: Vec<DirectionReading>,
}

/// Largest connected component (4-neighbour) of pixels where `mask` is set: its pixels' count
/// and centroid.
fn largest_component(mask: &[bool], w: usize, h: usize) -> Option<(usize, f64, f64)> {
    let mut seen = vec![false; mask.len()];
    let mut best: Option<(usize, f64, f64)> = None;
    let mut stack = vec![];
    for start in 0..mask.len() {
        if !mask[start] || seen[start] {
            continue;
        }
        let (mut n, mut su, mut sv) = (0usize, 0.0, 0.0);
        seen[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (u, v) = (i % w, i / w);
            n += 1;
            su += u as f64;
            sv += v as f64;
            let mut visit = |j: usize| {
                if mask[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if u > 0 {
                visit(i - 1);
            }
            if u + 1 < w {
                visit(i + 1);
            }
            if v > 0 {
                visit(i - w);
            }
            if v + 1 < h {
                visit(i + w);
            }
        }
        if best.is_none_or(|b| n > b.0) {
            best = Some((n, su / n as f64, sv / n as f64));
        }
    }
    best
}

/// World directions of the plan words as seen by `cam` (left/right of the image, front =
/// towards the camera), on the table plane.
pub fn direction_vectors(cam: &Pinhole) -> [(Direction, Vector3<f64>); 4] {
    let flat = |v: Vector3<f64>| Vector3::new(v.x, v.y, 0.0).normalize();
    let right = flat(cam.mat.column(0).into_owned());
    let towards_camera = flat(cam.mat.column(2).into_owned());
    [(Direction::Left, -right), (Direction::Right, right), (Direction::Front, towards_camera), (Direction::Back, -towards_camera)]
}

/// Settings: how far a push may go, and the heights used to read the table.
#[derive(Debug, Clone, Copy)]
pub struct HeuristicConfig {
    pub max_reach: f64,
    pub step: f64,
    /// The height of the object's visible centre above the table (flat objects: ~2 cm).
    pub object_height: f64,
    pub min_object_pixels: usize,
    /// Height of the table top in the world (the scene's camera model is in world frame).
    pub table_z: f64,
    /// Off-table ground needed past the table to call it an edge (m).
    pub edge_run: f64,
    /// The height walls are read at (the walls of the scenes are about 10 cm high).
    pub wall_height: f64,
}

impl Default for HeuristicConfig {
    fn default() -> Self {
        Self { max_reach: 0.45, step: 0.004, object_height: 0.02, min_object_pixels: 30, table_z: 0.0, edge_run: 0.08, wall_height: 0.09 }
    }
}

/// Plans from `img` seen through `cam` for the object named `object`.
pub fn plan(img: &Rgb, cam: &Pinhole, object: &str, cfg: &HeuristicConfig) -> HeuristicPlan {
    let (w, h) = (img.width, img.height);
    let classes: Vec<PixelClass> = (0..w * h).map(|i| classify(img.px(i % w, i / w))).collect();
    let mask: Vec<bool> = classes.iter().map(|c| *c == PixelClass::Object).collect();
    let none = |object_pixel, object_world, n, readings, why: &str| HeuristicPlan {
        plan: None,
        sentence: format!("The {object} cannot be grasped: {why}."),
        object_pixel,
        object_world,
        object_pixels: n,
        readings,
    };
    let Some((n, cu, cv)) = largest_component(&mask, w, h).filter(|c| c.0 >= cfg.min_object_pixels) else {
        return none(None, None, 0, vec![], "no object is visible");
    };
    let Some(p) = cam.unproject_to_height(w, h, cu, cv, cfg.table_z + cfg.object_height) else {
        return none(Some((cu, cv)), None, n, vec![], "the object is not on the table plane");
    };
    let class_at = |q: &Vector3<f64>| -> PixelClass {
        match cam.project(w, h, q) {
            Some((u, v)) if u >= 0.0 && v >= 0.0 && (u as usize) < w && (v as usize) < h => classes[v as usize * w + u as usize],
            _ => PixelClass::Other,
        }
    };
    let mut readings = vec![];
    let to_cam = direction_vectors(cam)[2].1;
    for (dir, d) in direction_vectors(cam) {
        let towards_camera = d.dot(&to_cam) > 0.5;
        // From the centre: first leave the object (its half extent this way), then walk the
        // table until a wall, or until the table ends (the edge). Occluded stretches (the
        // arm) are stepped over; a long one means the direction cannot be read.
        let mut s = 0.0;
        let mut half = None;
        let mut occluded = 0.0;
        // Where the table seemed to end, and how much off-table ground followed: the edge
        // needs a run of it, so that a shadow or a grey part of the arm is not taken for one.
        let mut candidate: Option<f64> = None;
        let mut off_table = 0.0;
        let mut found = None;
        while s < cfg.max_reach + 0.3 {
            s += cfg.step;
            let q = p + d * s;
            if half.is_none() {
                if class_at(&Vector3::new(q.x, q.y, cfg.table_z + cfg.object_height)) != PixelClass::Object {
                    half = Some(s);
                }
                continue;
            }
            // A wall between the camera and the object is read at its top: a point at that
            // height in front of the wall is seen over it, one in the wall is wall (at table
            // level the wall hides the table in front of it and reads too close). Any other
            // wall shows its foot on the table, read at table level.
            if class_at(&Vector3::new(q.x, q.y, cfg.table_z + if towards_camera { cfg.wall_height } else { 0.0 })) == PixelClass::Wall {
                found = Some((Structure::Wall, candidate.unwrap_or(s)));
                break;
            }
            match class_at(&Vector3::new(q.x, q.y, cfg.table_z)) {
                PixelClass::Wall => {
                    occluded += cfg.step;
                    if occluded > 0.1 {
                        break;
                    }
                }
                PixelClass::Table | PixelClass::Object => {
                    candidate = None;
                    off_table = 0.0;
                    occluded = 0.0;
                }
                PixelClass::Occluder => {
                    occluded += cfg.step;
                    if occluded > 0.1 {
                        break;
                    }
                }
                PixelClass::Other => {
                    candidate.get_or_insert(s);
                    off_table += cfg.step;
                    if off_table >= cfg.edge_run {
                        found = Some((Structure::Edge, candidate.unwrap()));
                        break;
                    }
                }
            }
        }
        let half = half.unwrap_or(0.0);
        let reading = match found {
            Some((st, s)) if s - half <= cfg.max_reach => DirectionReading { direction: dir, structure: Some(st), distance: Some((s - half).max(0.0)) },
            _ => DirectionReading { direction: dir, structure: None, distance: None },
        };
        readings.push(reading);
    }
    let best = readings.iter().filter(|r| r.structure.is_some()).min_by(|a, b| a.distance.unwrap().total_cmp(&b.distance.unwrap()));
    let world = Some([p.x, p.y, p.z]);
    match best {
        Some(r) => {
            let t = PlanTuple::new(r.direction, object, r.structure.unwrap());
            HeuristicPlan { sentence: canonical_sentence(&t), plan: Some(t), object_pixel: Some((cu, cv)), object_world: world, object_pixels: n, readings }
        }
        None => none(Some((cu, cv)), world, n, readings, "no edge or wall is within reach"),
    }
}

/// The object a prompt asks about ("How to grasp the book?" → "book").
pub fn object_of_prompt(prompt: &str) -> Option<String> {
    let p = prompt.trim().trim_end_matches('?').to_lowercase();
    let i = p.rfind(" the ")?;
    let name = p[i + 5..].trim();
    (!name.is_empty()).then(|| crate::language::canonical_object(name))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic top-down-ish scene: table, a red book, a blue wall on the image's left.
    fn scene(cam: &Pinhole, w: usize, h: usize, book: [f64; 2], wall_y: Option<f64>, table_half: [f64; 2]) -> Vec<u8> {
        let mut img = vec![0u8; w * h * 3];
        for v in 0..h {
            for u in 0..w {
                let q = cam.unproject_to_height(w, h, u as f64, v as f64, 0.0);
                // A 10 cm wall standing on the table along y = wall_y: the ray meets it above the table first.
                let hits_wall = |y: f64| -> bool {
                    let (Some(a), Some(b)) = (q, cam.unproject_to_height(w, h, u as f64, v as f64, 0.1)) else { return false };
                    let z = 0.1 * (y - a.y) / (b.y - a.y);
                    let x = a.x + (b.x - a.x) * z / 0.1;
                    (0.0..=0.1).contains(&z) && (x - 0.5).abs() < table_half[0]
                };
                let col = match q {
                    Some(_) if wall_y.is_some_and(hits_wall) => [90, 115, 190],
                    Some(q) if (q.x - 0.5).abs() < table_half[0] && q.y.abs() < table_half[1] => {
                        let b = cam.unproject_to_height(w, h, u as f64, v as f64, 0.02).unwrap();
                        if (b.x - book[0]).abs() < 0.1 && (b.y - book[1]).abs() < 0.15 {
                            [230, 40, 40]
                        } else {
                            [176, 144, 112]
                        }
                    }
                    _ => [112, 112, 112],
                };
                img[3 * (v * w + u)..3 * (v * w + u) + 3].copy_from_slice(&col);
            }
        }
        img
    }

    #[test]
    fn it_picks_the_closest_structure_and_measures_the_distance() {
        let cam = Pinhole::look_at([1.5, 0.0, 1.2], [0.5, 0.0, 0.0], 50.0);
        let (w, h) = (256, 256);
        // Table ±0.3 (x) × ±0.4 (y) around (0.5, 0); the book 5 cm from the right edge.
        let img = scene(&cam, w, h, [0.5, 0.2], None, [0.3, 0.4]);
        let r = plan(&Rgb { width: w, height: h, data: &img }, &cam, "book", &HeuristicConfig::default());
        assert_eq!(r.plan.as_ref().map(|t| t.to_string()).as_deref(), Some("right<book, edge>"), "{r:?}");
        let right = r.readings.iter().find(|x| x.direction == Direction::Right).unwrap();
        assert!((right.distance.unwrap() - 0.05).abs() < 0.02, "{right:?}");
        let o = r.object_world.unwrap();
        assert!((o[0] - 0.5).abs() < 0.02 && (o[1] - 0.2).abs() < 0.02, "{o:?}");
        // A wall 5 cm to the book's left beats the edge 15 cm to its right.
        let img = scene(&cam, w, h, [0.5, -0.1], Some(-0.3), [0.3, 0.4]);
        let r = plan(&Rgb { width: w, height: h, data: &img }, &cam, "book", &HeuristicConfig::default());
        assert_eq!(r.plan.map(|t| t.to_string()).as_deref(), Some("left<book, wall>"));
    }

    #[test]
    fn nothing_in_reach_or_no_object_is_said_so() {
        let cam = Pinhole::look_at([1.5, 0.0, 1.2], [0.5, 0.0, 0.0], 50.0);
        let (w, h) = (200, 200);
        // A huge table: every edge is over 45 cm away.
        let img = scene(&cam, w, h, [0.5, 0.0], None, [1.2, 1.2]);
        let r = plan(&Rgb { width: w, height: h, data: &img }, &cam, "book", &HeuristicConfig::default());
        assert!(r.plan.is_none() && r.sentence.contains("no edge or wall is within reach"), "{r:?}");
        assert_eq!(crate::parse(&r.sentence).unwrap().tuple(), None);
        let grey = vec![112u8; w * h * 3];
        let r = plan(&Rgb { width: w, height: h, data: &grey }, &cam, "book", &HeuristicConfig::default());
        assert!(r.plan.is_none() && r.sentence.contains("no object"));
    }

    #[test]
    fn the_prompt_names_the_object() {
        assert_eq!(object_of_prompt("How to grasp the tool box?").as_deref(), Some("toolbox"));
        assert_eq!(object_of_prompt("How to grasp the book?").as_deref(), Some("book"));
        assert_eq!(object_of_prompt("grasp it"), None);
    }
}
