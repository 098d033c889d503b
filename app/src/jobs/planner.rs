//! `plan` and `eval-planner`: the planners on scene images. `plan` answers one image's
//! prompt; `eval-planner` runs a planner over a corpus and compares it with the labels
//! (per-field accuracy, confusion matrices, time per image).

use super::Progress;
use dexdiff_annotate::{Corpus, ImageFilter};
use dexdiff_core::camera::Pinhole;
use dexdiff_core::PlanTuple;
use dexdiff_core::ScenarioSpec;
use dexdiff_planner::heuristic::{self, HeuristicConfig, HeuristicPlan, Rgb};
use dexdiff_planner::vlm::{Decoding, VlmPlanner};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The camera and table height a scene's image was taken with.
pub fn scene_camera(spec: &ScenarioSpec, camera: &str) -> anyhow::Result<(Pinhole, f64)> {
    let c = spec.camera(camera).ok_or_else(|| anyhow::anyhow!("scene {} has no camera '{camera}'", spec.name))?;
    Ok((Pinhole::look_at(c.pos, c.target, c.fovy), spec.table.height))
}

/// The heuristic planner on an image that `camera` of `spec` took: the one place that ties
/// the planner to a scene's camera model and table height.
pub fn heuristic_on(spec: &ScenarioSpec, camera: &str, width: usize, height: usize, data: &[u8], object: &str) -> anyhow::Result<HeuristicPlan> {
    let (cam, table_z) = scene_camera(spec, camera)?;
    Ok(heuristic::plan(&Rgb { width, height, data }, &cam, object, &HeuristicConfig { table_z, ..Default::default() }))
}

/// The vision-language planner that ships with the project (`assets/models/planner`), if
/// present; `scripts/train-default-planner.sh` retrains it.
pub fn default_vlm_checkpoint() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/models/planner");
    dir.join("config.json").is_file().then_some(dir)
}

/// A planner that reads scene images: the heuristic baseline or a vision-language model.
#[derive(Clone)]
pub enum ImagePlanner {
    Heuristic,
    Vlm { planner: Arc<VlmPlanner>, checkpoint: PathBuf, decoding: Decoding },
}

/// What an image planner answered: its sentence, and the tuple when the sentence is a plan
/// (None: it says nothing is in reach, or the parser rejected it, with the reason).
#[derive(Debug, Clone, Serialize)]
pub struct PlannerOutput {
    pub plan: Option<PlanTuple>,
    pub sentence: String,
    pub rejected: Option<String>,
    pub ms: f64,
    /// The heuristic's reading of each direction (empty for the VLM).
    pub readings: Vec<heuristic::DirectionReading>,
}

impl ImagePlanner {
    /// `heuristic`, or `vlm` from `checkpoint` (default: the planner that ships).
    pub fn load(name: &str, checkpoint: Option<&Path>) -> anyhow::Result<Self> {
        match name {
            "heuristic" => Ok(Self::Heuristic),
            "vlm" => {
                let dir = match checkpoint {
                    Some(c) => c.to_path_buf(),
                    None => default_vlm_checkpoint().ok_or_else(|| anyhow::anyhow!("no vision-language planner ships in assets/models/planner: train one (scripts/train-default-planner.sh) or pass --planner-checkpoint"))?,
                };
                let dir = super::eval::checkpoint_dir(dir);
                Ok(Self::Vlm { planner: Arc::new(VlmPlanner::load(&dir)?), checkpoint: dir, decoding: Decoding::Greedy })
            }
            other => anyhow::bail!("unknown image planner '{other}' (heuristic, vlm)"),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Self::Heuristic => "heuristic",
            Self::Vlm { .. } => "vlm",
        }
    }

    /// Plans for `object` on an image that `camera` of `spec` took. The heuristic measures
    /// through the scene's camera, so it needs `spec`; the VLM needs only the image.
    pub fn plan(&self, spec: Option<&ScenarioSpec>, camera: &str, width: usize, height: usize, data: &[u8], object: &str) -> anyhow::Result<PlannerOutput> {
        let t0 = std::time::Instant::now();
        let (plan, sentence, rejected, readings) = match self {
            Self::Heuristic => {
                let spec = spec.ok_or_else(|| anyhow::anyhow!("the heuristic planner needs the scene's camera (pick the scene)"))?;
                let p = heuristic_on(spec, camera, width, height, data, object)?;
                (p.plan, p.sentence, None, p.readings)
            }
            Self::Vlm { planner, decoding, .. } => {
                let a = planner.plan(&Rgb { width, height, data }, &dexdiff_planner::prompt(object), *decoding)?;
                match a.parsed {
                    Ok(p) => (p.tuple().cloned(), a.sentence, None, vec![]),
                    Err(e) => (None, a.sentence, Some(e.to_string()), vec![]),
                }
            }
        };
        Ok(PlannerOutput { plan, sentence, rejected, ms: t0.elapsed().as_secs_f64() * 1e3, readings })
    }
}

/// The start state of episode `seed` of `env`'s scene, seen by its front camera through `r`.
pub fn start_image(env: &mut dexdiff_sim::Env, r: &mut dexdiff_sim::render::Renderer, seed: u64) -> anyhow::Result<dexdiff_sim::render::RgbImage> {
    env.reset(seed)?;
    let cam = env.world.idx.camera("front").ok_or_else(|| anyhow::anyhow!("scene {} has no front camera", env.spec().name))?;
    r.set_view(env.world.model(), dexdiff_sim::render::View::Fixed(cam));
    Ok(r.render(&mut env.world.data)?)
}

/// An image planner on the start state of episode `seed` (`start_image`), with the image it saw.
pub fn plan_start_state(
    env: &mut dexdiff_sim::Env,
    r: &mut dexdiff_sim::render::Renderer,
    seed: u64,
    planner: &ImagePlanner,
) -> anyhow::Result<(PlannerOutput, dexdiff_sim::render::RgbImage)> {
    let img = start_image(env, r, seed)?;
    let out = planner.plan(Some(env.spec()), "front", img.width, img.height, &img.data, &env.spec().object.name)?;
    Ok((out, img))
}

/// The spec of the scene a corpus image shows: the layout's own spec when the record holds
/// one (randomized layouts), else the named scene.
pub fn spec_of_record(scene: &serde_json::Value, cache: &mut BTreeMap<String, ScenarioSpec>) -> anyhow::Result<ScenarioSpec> {
    if let Some(spec) = scene.get("spec") {
        return Ok(serde_json::from_value(spec.clone())?);
    }
    let name = scene["scene"].as_str().unwrap_or("").to_string();
    if !cache.contains_key(&name) {
        cache.insert(name.clone(), dexdiff_sim::scenarios::load(&name)?);
    }
    Ok(cache[&name].clone())
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalPlannerJob {
    pub corpus: PathBuf,
    pub planner: String,
    /// The VLM checkpoint (default: the one that ships).
    #[serde(default)]
    pub checkpoint: Option<PathBuf>,
    /// Only the images of this split ("train", "validation", "test"; None: all), as the exports and train-planner split them (seed 0).
    #[serde(default)]
    pub split: Option<String>,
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
    let planner = ImagePlanner::load(&job.planner, job.checkpoint.as_deref())?;
    let corpus = Corpus::open(&job.corpus)?;
    let mut rows: Vec<_> = corpus.images(&ImageFilter { source: Some("rendered".into()), ..Default::default() })?;
    if let Some(split) = &job.split {
        rows.retain(|r| dexdiff_annotate::store::split_of(&r.hash, 0) == split);
    }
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
        let camera = scene["camera"].as_str().unwrap_or("front").to_string();
        let spec = spec_of_record(&scene, &mut specs).map_err(|e| anyhow::anyhow!("image {}: {e}", row.path))?;
        let human = corpus.human_label(row.id)?.filter(|_| row.state == dexdiff_annotate::ReviewState::Accepted);
        let reference = human.clone().or(corpus.current_label(row.id)?);
        let object = reference.as_ref().map(|r| r.label.object.clone()).filter(|o| !o.is_empty()).unwrap_or_else(|| "book".into());
        let img = image::open(corpus.image_path(row)).map_err(|e| anyhow::anyhow!("{}: {e}", row.path))?.to_rgb8();
        let p = planner.plan(Some(&spec), &camera, img.width() as usize, img.height() as usize, img.as_raw(), &object)?;
        records.push(PlannerRecord {
            image_id: row.id,
            path: row.path.clone(),
            reference: reference.and_then(|r| r.label.tuple()).map(|t| t.to_string()),
            reference_is_human: human.is_some(),
            predicted: p.plan.map(|t| t.to_string()),
            sentence: p.sentence,
            ms: p.ms,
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

/// `train-planner`: a vision-language planner from scratch on a corpus's labelled images
/// (the human label when accepted, else the oracle's draft; rejected images are left out),
/// its train split for training and its validation split for the held-out accuracy.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainPlannerJob {
    /// One or more corpora, pooled.
    pub corpora: Vec<PathBuf>,
    pub out: PathBuf,
    pub preset: String,
    pub steps: Option<usize>,
    pub seed: u64,
}

/// `finetune-planner`: LoRA adapters on a trained planner, on a second corpus.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FinetunePlannerJob {
    pub corpora: Vec<PathBuf>,
    /// The planner to adapt (default: the one that ships).
    pub base: Option<PathBuf>,
    pub out: PathBuf,
    pub options: dexdiff_planner::vlm::FinetuneOptions,
}

/// The labelled images of `split` as planner samples at `size` × `size`.
pub fn corpus_samples(corpus: &Path, split: &str, size: usize, progress: &dyn Progress) -> anyhow::Result<Vec<dexdiff_planner::vlm::Sample>> {
    let corpus = Corpus::open(corpus)?;
    let rows: Vec<_> = corpus.images(&ImageFilter::default())?.into_iter().filter(|r| dexdiff_annotate::store::split_of(&r.hash, 0) == split).collect();
    progress.start(&format!("load {split}"), rows.len() as u64);
    let mut out = vec![];
    for row in rows {
        progress.advance(1);
        if row.state == dexdiff_annotate::ReviewState::Rejected {
            continue;
        }
        let Some(label) = corpus.current_label(row.id)? else { continue };
        let l = label.label;
        if l.sentence.trim().is_empty() || l.object.trim().is_empty() {
            continue;
        }
        let img = match image::open(corpus.image_path(&row)) {
            Ok(i) => i.to_rgb8(),
            // A corrupt file is reported and skipped; the rest loads.
            Err(e) => {
                eprintln!("skipping {}: {e}", row.path);
                continue;
            }
        };
        let rgb = Rgb { width: img.width() as usize, height: img.height() as usize, data: img.as_raw() };
        out.push(dexdiff_planner::vlm::Sample {
            image: dexdiff_planner::vlm::resize_rgb(&rgb, size),
            prompt: l.prompt.clone(),
            answer: l.sentence.clone(),
            object: l.object.clone(),
        });
    }
    progress.finish();
    Ok(out)
}

/// The train and validation splits of several corpora, pooled.
fn pooled_samples(
    corpora: &[PathBuf],
    size: usize,
    progress: &dyn Progress,
) -> anyhow::Result<(Vec<dexdiff_planner::vlm::Sample>, Vec<dexdiff_planner::vlm::Sample>)> {
    if corpora.is_empty() {
        anyhow::bail!("name at least one corpus");
    }
    let (mut train, mut val) = (vec![], vec![]);
    for c in corpora {
        train.extend(corpus_samples(c, "train", size, progress)?);
        val.extend(corpus_samples(c, "validation", size, progress)?);
    }
    Ok((train, val))
}

pub fn train_planner(job: &TrainPlannerJob, progress: &dyn Progress) -> anyhow::Result<dexdiff_planner::vlm::TrainReport> {
    let mut cfg =
        dexdiff_planner::vlm::VlmConfig::preset(&job.preset).ok_or_else(|| anyhow::anyhow!("unknown planner preset '{}' (tiny, cpu, gpu)", job.preset))?;
    cfg.seed = job.seed;
    if let Some(s) = job.steps {
        cfg.train.steps = s;
    }
    training(job, &job.corpora, &job.out, cfg.vision.image_size, "train-planner", cfg.train.steps, progress, |train, val, on_step| {
        dexdiff_planner::vlm::train(&cfg, train, val, &job.out, on_step)
    })
}

pub fn finetune_planner(job: &FinetunePlannerJob, progress: &dyn Progress) -> anyhow::Result<dexdiff_planner::vlm::TrainReport> {
    let base = match &job.base {
        Some(b) => b.clone(),
        None => default_vlm_checkpoint().ok_or_else(|| anyhow::anyhow!("no planner ships in assets/models/planner; pass --base"))?,
    };
    let base = super::eval::checkpoint_dir(base);
    let size = VlmPlanner::load(&base)?.cfg.vision.image_size;
    training(job, &job.corpora, &job.out, size, "finetune-planner", job.options.steps, progress, |train, val, on_step| {
        dexdiff_planner::vlm::finetune(&base, &job.options, train, val, &job.out, on_step)
    })
}

type Samples = Vec<dexdiff_planner::vlm::Sample>;

/// What both planner trainings share: the pooled splits, the job's config beside its output,
/// and a progress bar over the steps with the loss, which cancels the training.
#[allow(clippy::too_many_arguments)]
fn training<J: Serialize>(
    job: &J,
    corpora: &[PathBuf],
    out: &Path,
    size: usize,
    what: &str,
    steps: usize,
    progress: &dyn Progress,
    f: impl FnOnce(&Samples, &Samples, &mut dyn FnMut(usize, f64) -> bool) -> anyhow::Result<dexdiff_planner::vlm::TrainReport>,
) -> anyhow::Result<dexdiff_planner::vlm::TrainReport> {
    let (train, val) = pooled_samples(corpora, size, progress)?;
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("job.json"), serde_json::to_string_pretty(job)?)?;
    progress.start(what, steps as u64);
    let r = f(&train, &val, &mut |_, loss| {
        progress.advance(1);
        progress.set_message(&format!("loss {loss:.4}"));
        !progress.cancelled()
    })?;
    progress.finish();
    Ok(r)
}

pub fn train_summary(what: &str, r: &dexdiff_planner::vlm::TrainReport) -> String {
    format!(
        "{what}: {} steps on {} images in {:.0} s ({:.0} samples/s), loss {:.4}, {} of {} parameters trained; held-out tuple accuracy {} on {} images; checkpoint {}",
        r.steps,
        r.train_samples,
        r.wall_time_s,
        r.samples_per_s,
        r.final_loss,
        r.trained_parameters,
        r.parameters,
        r.val_tuple_accuracy.map(|a| format!("{:.1}%", 100.0 * a)).unwrap_or_else(|| "-".into()),
        r.val_images,
        r.checkpoint
    )
}
