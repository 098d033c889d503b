//! The heuristic planner on real MuJoCo renders: it finds the object where the simulator put
//! it and measures the table edge and the wall as far as they really are.

use dexdiff_core::Direction;
use dexdiff_planner::heuristic::{self, HeuristicConfig, Rgb};
use dexdiff_sim::render::{Renderer, View};
use dexdiff_sim::{scenarios, Env, EnvConfig, RobotSource};
use studio::jobs::planner::scene_camera;

#[test]
fn the_heuristic_planner_measures_what_the_simulator_built() {
    let size = 224;
    for (scene, dir) in [("empty", Direction::Right), ("broad", Direction::Front)] {
        let spec = scenarios::load(scene).unwrap();
        let mut env = Env::new(EnvConfig { spec: spec.clone(), robot: RobotSource::Builtin }).unwrap();
        let (cam, table_z) = scene_camera(&spec, "front").unwrap();
        let mut r = Renderer::new(env.world.model(), size, size).unwrap();
        for seed in 0..6 {
            env.reset(seed).unwrap();
            r.set_view(env.world.model(), View::Fixed(env.world.idx.camera("front").unwrap()));
            let img = r.render(&mut env.world.data).unwrap();
            let p = heuristic::plan(&Rgb { width: size, height: size, data: &img.data }, &cam, "book", &HeuristicConfig { table_z, ..Default::default() });
            let o = env.object_pose();
            let w = p.object_world.expect("the book is found");
            // Laterally within 3 cm; in depth (x, along the camera's view) within 6 cm: the arm
            // above the book hides part of its top, which pulls the visible centroid.
            assert!((w[0] - o.pos.x).abs() < 0.06 && (w[1] - o.pos.y).abs() < 0.03, "{scene} seed {seed}: found at {w:?}, the book is at {}", o.pos);
            // The true gap between the book's side and the structure, the book's yaw included.
            let yaw = o.rot.euler_angles().2;
            let half = env.object_params().half_extents();
            let (hx, hy) = ((half.x * yaw.cos()).abs() + (half.y * yaw.sin()).abs(), (half.x * yaw.sin()).abs() + (half.y * yaw.cos()).abs());
            let truth = match scene {
                "empty" => spec.table.center[1] + spec.table.size[1] / 2.0 - (o.pos.y + hy),
                _ => spec.walls[0].center[0] - spec.walls[0].size[0] / 2.0 - (o.pos.x + hx),
            };
            let reading = p.readings.iter().find(|x| x.direction == dir).unwrap();
            let d = reading.distance.unwrap_or_else(|| panic!("{scene} seed {seed}: nothing found {dir}: {:?}", p.readings));
            if scene == "empty" {
                assert!((d - truth).abs() < 0.025, "{scene} seed {seed}: measured {d:.3} m {dir}, truly {truth:.3} m");
            } else {
                // broad's wall stands between the camera and the book and hides the book's near
                // half, so from this view the gap can only be bounded: the hidden part is added.
                assert!(d >= truth - 0.025 && d < truth + 0.08, "{scene} seed {seed}: measured {d:.3} m {dir}, truly {truth:.3} m");
            }
            assert_eq!(p.plan.as_ref().unwrap().to_string(), spec_plan(scene), "{scene} seed {seed}: {:?} {:?}", p.readings, p.object_pixel);
        }
    }
}

fn spec_plan(scene: &str) -> &'static str {
    match scene {
        "empty" => "right<book, edge>",
        _ => "front<book, wall>",
    }
}

/// Renders `n` randomized layouts of `style` (seeds never used for the shipped planner's
/// corpora) and scores a planner on them.
fn score_on_fresh_layouts(style: dexdiff_sim::layouts::LayoutStyle, n: usize, planners: &[(&str, Option<std::path::PathBuf>)]) -> Vec<f64> {
    use studio::jobs::planner::{eval_planner, EvalPlannerJob};
    let dir = std::env::temp_dir().join(format!("dexdiff-layouts-{style:?}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let job = studio::jobs::corpus::RenderJob {
        out: dir.clone(),
        n,
        scenarios: vec!["basic".into()],
        size: 224,
        camera: "front".into(),
        seed: 97,
        threads: 2,
        layouts: Some(style),
    };
    studio::jobs::corpus::render(&job, &studio::jobs::Silent).unwrap();
    let scores = planners
        .iter()
        .map(|(p, ck)| {
            let job = EvalPlannerJob { corpus: dir.clone(), planner: p.to_string(), checkpoint: ck.clone(), split: None, limit: 0, out: None };
            let r = eval_planner(&job, &studio::jobs::Silent).unwrap();
            assert_eq!(r.images, n);
            eprintln!("{p} {ck:?}: tuple {:.3} structure {:.3} direction {:.3}", r.tuple_accuracy, r.structure_accuracy, r.direction_accuracy);
            r.tuple_accuracy
        })
        .collect();
    let _ = std::fs::remove_dir_all(&dir);
    scores
}

#[test]
fn the_shipped_vision_language_planner_beats_the_heuristic_on_unseen_layouts() {
    assert!(studio::jobs::planner::default_vlm_checkpoint().is_some(), "assets/models/planner ships");
    let s = score_on_fresh_layouts(dexdiff_sim::layouts::LayoutStyle::Lab, 60, &[("vlm", None), ("heuristic", None)]);
    assert!(s[0] >= 0.65 && s[0] > s[1] + 0.1, "vlm {:.3} vs heuristic {:.3}", s[0], s[1]);
}

#[test]
fn the_lora_adapter_fits_the_unseen_shelf_structures_the_base_misreads() {
    let shelf = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/models/planner-shelf");
    let s = score_on_fresh_layouts(dexdiff_sim::layouts::LayoutStyle::Shelf, 60, &[("vlm", None), ("vlm", Some(shelf))]);
    assert!(s[1] > s[0] + 0.1, "adapted {:.3} vs base {:.3}", s[1], s[0]);
}
