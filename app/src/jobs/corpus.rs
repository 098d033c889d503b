//! `corpus`: the annotation corpus from the command line and the GUI's jobs: import image
//! folders or files, export for the planner's training, and a summary (counts, agreement).

use super::Progress;
use dexdiff_annotate::export::{export, ExportFormat, ExportOptions, ExportReport};
use dexdiff_annotate::import::{import_files, list_images, ImportReport};
use dexdiff_annotate::Corpus;
use dexdiff_core::ScenarioSpec;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImportJob {
    pub corpus: PathBuf,
    /// Folders (searched recursively) and files.
    pub paths: Vec<PathBuf>,
    pub actor: String,
}

pub fn import(job: &ImportJob, progress: &dyn Progress) -> anyhow::Result<ImportReport> {
    let mut files = vec![];
    for p in &job.paths {
        if p.is_dir() {
            files.extend(list_images(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?);
        } else {
            files.push(p.clone());
        }
    }
    let mut corpus = Corpus::open(&job.corpus)?;
    progress.start("import", files.len() as u64);
    let r = import_files(&mut corpus, &files, &job.actor, |_, _| {
        progress.advance(1);
        !progress.cancelled()
    })?;
    progress.finish();
    if progress.cancelled() {
        anyhow::bail!("cancelled after {} images ({} added; nothing half-written)", r.added + r.duplicates + r.skipped.len(), r.added);
    }
    Ok(r)
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExportJob {
    pub corpus: PathBuf,
    pub format: ExportFormat,
    pub out: PathBuf,
    pub seed: u64,
    pub include_submitted: bool,
}

pub fn run_export(job: &ExportJob, progress: &dyn Progress) -> anyhow::Result<ExportReport> {
    let corpus = Corpus::open(&job.corpus)?;
    progress.start("export", 1);
    let r = export(&corpus, &ExportOptions { format: job.format, out: job.out.clone(), seed: job.seed, include_submitted: job.include_submitted })?;
    progress.advance(1);
    progress.finish();
    Ok(r)
}

pub fn export_summary(job: &ExportJob, r: &ExportReport) -> String {
    let splits: Vec<String> = r.per_split.iter().map(|(s, n)| format!("{s} {n}")).collect();
    format!("exported {} labels ({}) as {:?} into {} (split seed {})", r.records, splits.join(", "), job.format, job.out.display(), job.seed)
}

#[derive(Debug, Serialize)]
pub struct CorpusStats {
    pub corpus: PathBuf,
    pub images: usize,
    pub states: Vec<(String, usize)>,
    pub agreement: Vec<dexdiff_annotate::agreement::FieldAgreement>,
    pub schema_version: i64,
}

pub fn stats(corpus: &std::path::Path) -> anyhow::Result<CorpusStats> {
    let c = Corpus::open(corpus)?;
    let states: Vec<(String, usize)> = c.counts()?.into_iter().map(|(s, n)| (s.to_string(), n)).collect();
    Ok(CorpusStats {
        corpus: corpus.to_path_buf(),
        images: states.iter().map(|s| s.1).sum(),
        states,
        agreement: dexdiff_annotate::agreement::corpus_agreement(&c)?,
        schema_version: c.schema_version()?,
    })
}

pub fn print_stats(s: &CorpusStats) {
    let states: Vec<String> = s.states.iter().map(|(k, n)| format!("{k} {n}")).collect();
    println!("corpus {}: {} images ({}), schema v{}", s.corpus.display(), s.images, states.join(", "), s.schema_version);
    for f in &s.agreement {
        if f.pairs > 0 {
            println!("  agreement {:<10} {:>5} pairs  {:>5.1}%  κ {:.2}", f.field, f.pairs, 100.0 * f.observed, f.kappa);
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RenderJob {
    /// The corpus root: images go to ROOT/images/, the manifest to ROOT/manifest.jsonl.
    pub out: PathBuf,
    pub n: usize,
    /// Scenes to cycle through (built-in names or spec files).
    pub scenarios: Vec<String>,
    pub size: usize,
    pub camera: String,
    pub seed: u64,
    pub threads: usize,
    /// Randomized layouts (edges and walls on any side, five object kinds, distractors,
    /// camera jitter) derived from the first scene, each with its careful oracle plan,
    /// instead of episodes of the scenes themselves.
    #[serde(default)]
    pub layouts: Option<dexdiff_sim::layouts::LayoutStyle>,
}

#[derive(Debug, Serialize)]
pub struct RenderReport {
    pub out: PathBuf,
    pub rendered: usize,
    pub import: ImportReport,
    pub wall_time_s: f64,
    pub images_per_s: f64,
}

fn render_camera(env: &mut dexdiff_sim::Env, r: &mut dexdiff_sim::render::Renderer, camera: &str) -> anyhow::Result<dexdiff_sim::render::RgbImage> {
    let cam = env.world.idx.camera(camera).ok_or_else(|| anyhow::anyhow!("no camera '{camera}' in {}", env.spec().name))?;
    r.set_view(env.world.model(), dexdiff_sim::render::View::Fixed(cam));
    Ok(r.render(&mut env.world.data)?)
}

/// One randomized layout: its own model and renderer (the geometry changes every image),
/// the image, and the careful oracle's plan or "nothing in reach". The scene record holds
/// the whole spec, so the heuristic planner knows the camera the image was taken with.
fn render_layout(
    base: &ScenarioSpec,
    style: dexdiff_sim::layouts::LayoutStyle,
    seed: u64,
    i: usize,
    job: &RenderJob,
    dir: &std::path::Path,
) -> anyhow::Result<dexdiff_annotate::import::RenderedImage> {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (spec, plan) = dexdiff_sim::layouts::random_layout(base, style, &mut rng);
    let mut env = dexdiff_sim::Env::new(dexdiff_sim::EnvConfig { spec: spec.clone(), robot: dexdiff_sim::RobotSource::Builtin })?;
    let mut r = dexdiff_sim::render::Renderer::new(env.world.model(), job.size, job.size)?;
    env.reset(seed)?;
    let img = render_camera(&mut env, &mut r, &job.camera)?;
    let file = dir.join(format!("{}-{i:05}.png", spec.name));
    img.save_png(&file)?;
    let object = spec.object.name.clone();
    let oracle = match &plan {
        Some(p) => dexdiff_annotate::Label::of_plan(p, dexdiff_planner::canonical_sentence(p)),
        None => dexdiff_annotate::Label::no_plan(&object, dexdiff_planner::no_plan_sentence(&object)),
    };
    let scene = serde_json::json!({
        "scene": spec.name, "seed": seed, "camera": job.camera, "layout": style,
        "object": {"kind": object, "pos": spec.object.position, "size": spec.object.size},
        "oracle_plan": plan.as_ref().map(|p| p.to_string()).unwrap_or_else(|| "none".into()),
        "spec": spec,
    });
    Ok(dexdiff_annotate::import::RenderedImage { file, scene, oracle })
}

/// Renders scene images (MuJoCo, front camera) of randomized episodes of the given scenes,
/// each with its oracle plan (the scene's optimal plan) as a pre-filled draft, and imports
/// them into the corpus at `out`.
pub fn render(job: &RenderJob, progress: &dyn Progress) -> anyhow::Result<RenderReport> {
    use dexdiff_annotate::import::{import_rendered, RenderedImage};
    use dexdiff_sim::render::Renderer;
    use dexdiff_sim::{scenarios, Env, EnvConfig, RobotSource};
    let t0 = std::time::Instant::now();
    let specs = job.scenarios.iter().map(|s| scenarios::load(s)).collect::<Result<Vec<_>, _>>()?;
    if specs.is_empty() {
        anyhow::bail!("name at least one scene to render");
    }
    let dir = job.out.join("images");
    std::fs::create_dir_all(&dir)?;
    std::fs::write(job.out.join("render.json"), serde_json::to_string_pretty(job)?)?;
    progress.start("render", job.n as u64);
    let images = super::parallel_map(
        job.n,
        job.threads,
        progress,
        || -> anyhow::Result<Vec<Option<(Env, Renderer)>>> { Ok(specs.iter().map(|_| None).collect()) },
        |envs, i| -> anyhow::Result<RenderedImage> {
            let seed = job.seed * 1_000_000 + i as u64;
            if let Some(style) = job.layouts {
                return render_layout(&specs[0], style, seed, i, job, &dir);
            }
            let k = i % specs.len();
            if envs[k].is_none() {
                let env = Env::new(EnvConfig { spec: specs[k].clone(), robot: RobotSource::Builtin })?;
                let r = Renderer::new(env.world.model(), job.size, job.size)?;
                envs[k] = Some((env, r));
            }
            let (env, r) = envs[k].as_mut().unwrap();
            env.reset(seed)?;
            let img = render_camera(env, r, &job.camera)?;
            let file = dir.join(format!("{}-{i:05}.png", env.spec().name));
            img.save_png(&file)?;
            let plan = env.plan.clone();
            let o = env.object_pose();
            let scene = serde_json::json!({
                "scene": env.spec().name, "seed": seed, "camera": job.camera,
                "object": {"pos": [o.pos.x, o.pos.y, o.pos.z], "size": env.object_params().size},
                "oracle_plan": plan.to_string(),
            });
            let oracle = dexdiff_annotate::Label::of_plan(&plan, dexdiff_planner::canonical_sentence(&plan));
            Ok(RenderedImage { file, scene, oracle })
        },
    )?;
    progress.finish();
    {
        use std::io::Write;
        let mut w = std::io::BufWriter::new(std::fs::File::create(job.out.join("manifest.jsonl"))?);
        for im in &images {
            writeln!(w, "{}", serde_json::to_string(im)?)?;
        }
    }
    let mut corpus = Corpus::open(&job.out)?;
    progress.start("import", images.len() as u64);
    let import = import_rendered(&mut corpus, &images, |_, _| {
        progress.advance(1);
        !progress.cancelled()
    })?;
    progress.finish();
    let wall = t0.elapsed().as_secs_f64();
    Ok(RenderReport { out: job.out.clone(), rendered: images.len(), import, wall_time_s: wall, images_per_s: images.len() as f64 / wall })
}
