//! `plan` and `eval-planner`: the planners on scene images. `plan` answers one image's
//! prompt; `eval-planner` runs a planner over a corpus and compares it with the labels
//! (per-field accuracy, confusion matrices, time per image).

use super::Progress;
use dexdiff_annotate::{Corpus, ImageFilter};
use dexdiff_core::camera::Pinhole;
use dexdiff_core::ScenarioSpec;
use dexdiff_planner::heuristic::{self, HeuristicConfig, HeuristicPlan, Rgb};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The camera and table height a scene's image was taken with.
pub fn scene_camera(spec: &ScenarioSpec, camera: &str) -> anyhow::Result<(Pinhole, f64)> {
    let c = spec.camera(camera).ok_or_else(|| anyhow::anyhow!("scene {} has no camera '{camera}'", spec.name))?;
    Ok((Pinhole::look_at(c.pos, c.target, c.fovy), spec.table.height))
}

/// Runs the heuristic planner on an image file seen by `camera` of `scenario`.
pub fn plan_image(image: &Path, scenario: &str, camera: &str, prompt: &str) -> anyhow::Result<(HeuristicPlan, f64)> {
    let img = image::open(image).map_err(|e| anyhow::anyhow!("{}: {e}", image.display()))?.to_rgb8();
    plan_rgb(img.width() as usize, img.height() as usize, img.as_raw(), scenario, camera, prompt)
}

/// Runs the heuristic planner on an RGB image seen by `camera` of `scenario`; also how long it took (ms).
pub fn plan_rgb(width: usize, height: usize, data: &[u8], scenario: &str, camera: &str, prompt: &str) -> anyhow::Result<(HeuristicPlan, f64)> {
    let spec = dexdiff_sim::scenarios::load(scenario)?;
    let object = heuristic::object_of_prompt(prompt).ok_or_else(|| anyhow::anyhow!("the prompt '{prompt}' names no object (ask 'How to grasp the book?')"))?;
    let t0 = std::time::Instant::now();
    let p = heuristic_on(&spec, camera, width, height, data, &object)?;
    Ok((p, t0.elapsed().as_secs_f64() * 1e3))
}

/// The heuristic planner on an image that `camera` of `spec` took: the one place that ties
/// the planner to a scene's camera model and table height.
pub fn heuristic_on(spec: &ScenarioSpec, camera: &str, width: usize, height: usize, data: &[u8], object: &str) -> anyhow::Result<HeuristicPlan> {
    let (cam, table_z) = scene_camera(spec, camera)?;
    Ok(heuristic::plan(&Rgb { width, height, data }, &cam, object, &HeuristicConfig { table_z, ..Default::default() }))
}

/// The heuristic planner on the start state of episode `seed` of `env`'s scene, seen by its
/// front camera through `r`.
pub fn plan_start_state(env: &mut dexdiff_sim::Env, r: &mut dexdiff_sim::render::Renderer, seed: u64) -> anyhow::Result<HeuristicPlan> {
    env.reset(seed)?;
    let cam = env.world.idx.camera("front").ok_or_else(|| anyhow::anyhow!("scene {} has no front camera", env.spec().name))?;
    r.set_view(env.world.model(), dexdiff_sim::render::View::Fixed(cam));
    let img = r.render(&mut env.world.data)?;
    heuristic_on(env.spec(), "front", img.width, img.height, &img.data, &env.spec().object.name)
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalPlannerJob {
    pub corpus: PathBuf,
    pub planner: String,
    /// At most this many images (0: all).
    pub limit: usize,
    pub out: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PlannerRecord {
    pub image_id: i64,
    pub path: String,
    pub reference: Option<String>,
    /// Whether the reference is a person's accepted label (else the oracle's pre-fill).
    pub reference_is_human: bool,
    pub predicted: Option<String>,
    pub sentence: String,
    pub ms: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalPlannerReport {
    pub planner: String,
    pub images: usize,
    pub tuple_accuracy: f64,
    pub structure_accuracy: f64,
    pub direction_accuracy: f64,
    /// confusion[reference][predicted] for the structure and the push direction ("none" = no plan).
    pub structure_confusion: BTreeMap<String, BTreeMap<String, usize>>,
    pub direction_confusion: BTreeMap<String, BTreeMap<String, usize>>,
    pub mean_ms: f64,
    pub records: Vec<PlannerRecord>,
}

pub fn eval_planner(job: &EvalPlannerJob, progress: &dyn Progress) -> anyhow::Result<EvalPlannerReport> {
    if job.planner != "heuristic" {
        anyhow::bail!("planner '{}' is not available: this build has the heuristic planner (the vision-language planner is not built yet)", job.planner);
    }
    let corpus = Corpus::open(&job.corpus)?;
    let mut rows: Vec<_> = corpus.images(&ImageFilter { source: Some("rendered".into()), ..Default::default() })?;
    if job.limit > 0 {
        rows.truncate(job.limit);
    }
    let mut specs: BTreeMap<String, ScenarioSpec> = BTreeMap::new();
    let mut records = vec![];
    progress.start("eval-planner", rows.len() as u64);
    for row in &rows {
        if progress.cancelled() {
            anyhow::bail!("cancelled");
        }
        let scene: serde_json::Value = serde_json::from_str(row.scene.as_deref().unwrap_or("{}"))?;
        let (name, camera) = (scene["scene"].as_str().unwrap_or("").to_string(), scene["camera"].as_str().unwrap_or("front").to_string());
        if !specs.contains_key(&name) {
            let spec = dexdiff_sim::scenarios::load(&name).map_err(|e| anyhow::anyhow!("image {}: {e}", row.path))?;
            specs.insert(name.clone(), spec);
        }
        let spec = &specs[&name];
        let human = corpus.human_label(row.id)?.filter(|_| row.state == dexdiff_annotate::ReviewState::Accepted);
        let reference = human.clone().or(corpus.current_label(row.id)?);
        let object = reference.as_ref().map(|r| r.label.object.clone()).filter(|o| !o.is_empty()).unwrap_or_else(|| "book".into());
        let img = image::open(corpus.image_path(row)).map_err(|e| anyhow::anyhow!("{}: {e}", row.path))?.to_rgb8();
        let t0 = std::time::Instant::now();
        let p = heuristic_on(spec, &camera, img.width() as usize, img.height() as usize, img.as_raw(), &object)?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        records.push(PlannerRecord {
            image_id: row.id,
            path: row.path.clone(),
            reference: reference.and_then(|r| r.label.tuple()).map(|t| t.to_string()),
            reference_is_human: human.is_some(),
            predicted: p.plan.map(|t| t.to_string()),
            sentence: p.sentence,
            ms,
        });
        progress.advance(1);
    }
    progress.finish();
    let parse = |s: &Option<String>| s.as_ref().and_then(|t| t.parse::<dexdiff_core::PlanTuple>().ok());
    let n = records.len().max(1) as f64;
    let mut sc: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    let mut dc: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    let (mut tuple_ok, mut st_ok, mut dir_ok) = (0, 0, 0);
    for r in &records {
        let (a, b) = (parse(&r.reference), parse(&r.predicted));
        let s = |t: &Option<dexdiff_core::PlanTuple>| t.as_ref().map(|t| t.structure.to_string()).unwrap_or_else(|| "none".into());
        let d = |t: &Option<dexdiff_core::PlanTuple>| t.as_ref().map(|t| t.push.to_string()).unwrap_or_else(|| "none".into());
        *sc.entry(s(&a)).or_default().entry(s(&b)).or_default() += 1;
        *dc.entry(d(&a)).or_default().entry(d(&b)).or_default() += 1;
        tuple_ok += (r.reference == r.predicted) as usize;
        st_ok += (s(&a) == s(&b)) as usize;
        dir_ok += (d(&a) == d(&b)) as usize;
    }
    let report = EvalPlannerReport {
        planner: job.planner.clone(),
        images: records.len(),
        tuple_accuracy: tuple_ok as f64 / n,
        structure_accuracy: st_ok as f64 / n,
        direction_accuracy: dir_ok as f64 / n,
        structure_confusion: sc,
        direction_confusion: dc,
        mean_ms: records.iter().map(|r| r.ms).sum::<f64>() / n,
        records,
    };
    if let Some(out) = &job.out {
        if let Some(d) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d)?;
        }
        std::fs::write(out, serde_json::to_string_pretty(&report)?)?;
        std::fs::write(out.with_extension("config.json"), serde_json::to_string_pretty(job)?)?;
    }
    Ok(report)
}

pub fn summary(r: &EvalPlannerReport) -> String {
    let conf = |c: &BTreeMap<String, BTreeMap<String, usize>>| -> String {
        c.iter().map(|(a, row)| format!("{a} → {}", row.iter().map(|(b, n)| format!("{b} {n}")).collect::<Vec<_>>().join(", "))).collect::<Vec<_>>().join("; ")
    };
    format!(
        "{} planner on {} images: tuple {:.1}%, structure {:.1}%, push direction {:.1}% agree with the labels; {:.2} ms per image\n  structure (label → planner): {}\n  direction (label → planner): {}",
        r.planner,
        r.images,
        100.0 * r.tuple_accuracy,
        100.0 * r.structure_accuracy,
        100.0 * r.direction_accuracy,
        r.mean_ms,
        conf(&r.structure_confusion),
        conf(&r.direction_confusion)
    )
}
