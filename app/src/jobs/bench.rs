//! `bench sim`: what users wait on in the simulator, measured here.

use dexdiff_sim::render::{Renderer, View};
use dexdiff_sim::{scenarios, Env, EnvConfig, RobotSource};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::time::Instant;

#[derive(Debug, Serialize)]
pub struct SimBench {
    pub scenario: String,
    pub control_hz: f64,
    pub substeps_per_action: usize,
    pub env_steps_per_s: f64,
    pub env_step_ms: f64,
    pub osc_substep_us: f64,
    pub bare_substep_us: f64,
    pub osc_over_bare: f64,
    pub render: Vec<RenderBench>,
}

#[derive(Debug, Serialize)]
pub struct RenderBench {
    pub size: usize,
    pub frames_per_s: f64,
}

pub fn sim(scenario: &str, actions: usize, frames: usize) -> anyhow::Result<SimBench> {
    let spec = scenarios::load(scenario)?;
    let mut env = Env::new(EnvConfig { spec, robot: RobotSource::Builtin })?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    // Env steps with random actions, across episodes.
    env.reset(0)?;
    let t0 = Instant::now();
    let mut episode = 0;
    for _ in 0..actions {
        if env.done {
            episode += 1;
            env.reset(episode)?;
        }
        let a: [f64; 6] = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
        env.step(&a)?;
    }
    let per_step = t0.elapsed().as_secs_f64() / actions as f64;
    let timing = env.time_substeps(3, 5000)?;
    let mut render = Vec::new();
    for size in [128usize, 256] {
        env.reset(1)?;
        let cam = env.world.idx.camera("front").unwrap();
        let mut r = Renderer::new(env.world.model(), size, size)?;
        r.set_view(env.world.model(), View::Fixed(cam));
        r.render(&mut env.world.data)?; // warm-up
        let t0 = Instant::now();
        for _ in 0..frames {
            r.render(&mut env.world.data)?;
        }
        render.push(RenderBench { size, frames_per_s: frames as f64 / t0.elapsed().as_secs_f64() });
    }
    Ok(SimBench {
        scenario: env.spec().name.clone(),
        control_hz: env.spec().control_hz,
        substeps_per_action: env.spec().substeps(),
        env_steps_per_s: 1.0 / per_step,
        env_step_ms: per_step * 1e3,
        osc_substep_us: timing.osc_step_s * 1e6,
        bare_substep_us: timing.bare_step_s * 1e6,
        osc_over_bare: timing.osc_step_s / timing.bare_step_s,
        render,
    })
}

pub fn print_sim(b: &SimBench) {
    println!("| what | value |");
    println!("|---|---|");
    println!(
        "| env steps/s on `{}` ({} Hz, {} substeps/action, random actions) | {:.2} ({:.1} ms/step) |",
        b.scenario, b.control_hz, b.substeps_per_action, b.env_steps_per_s, b.env_step_ms
    );
    println!("| physics + OSC per substep | {:.1} µs |", b.osc_substep_us);
    println!("| bare mj_step per substep | {:.1} µs |", b.bare_substep_us);
    println!("| ratio (target ≤ 1.3) | {:.2} |", b.osc_over_bare);
    for r in &b.render {
        println!("| render {0}×{0} (front camera, sync + render + readback) | {1:.0} fps |", r.size, r.frames_per_s);
    }
}

#[derive(Debug, Serialize)]
pub struct PolicyBench {
    pub method: String,
    pub preset: String,
    pub parameters: usize,
    pub batch_size: usize,
    /// (sampler, steps, threads, ms per chunk)
    pub latency: Vec<(String, usize, usize, f64)>,
    /// (threads, samples/s) with candle's own threads (one graph, each op split)
    pub training: Vec<(usize, f64)>,
    /// (threads, samples/s) data-parallel: each thread a part of the batch, candle on one thread
    pub data_parallel: Vec<(usize, f64)>,
}

/// Inference latency per action chunk and training throughput of a method's preset, on
/// synthetic data of the real observation/action sizes.
pub fn policy(method: dexdiff_policy::Method, preset: &str, reps: usize, train_steps: usize) -> anyhow::Result<PolicyBench> {
    use dexdiff_policy::data::{Episode, Trajectories};
    use dexdiff_policy::{Policy, PolicyConfig};
    let (od, ad) = (dexdiff_core::ObservationLayout::DIM, dexdiff_core::obs::ActionLayout::DIM);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let episodes = (0..40)
        .map(|_| Episode {
            obs: (0..70 * od).map(|_| rng.gen_range(-1.0..1.0)).collect(),
            actions: (0..70 * ad).map(|_| rng.gen_range(-1.0..1.0)).collect(),
            rewards: (0..70).map(|_| rng.gen_range(-0.1..0.0)).collect(),
            success: true,
        })
        .collect();
    let data = Trajectories { obs_dim: od, action_dim: ad, episodes };
    let dir = std::env::temp_dir().join(format!("dexdiff-bench-{}", std::process::id()));
    let mut cfg = PolicyConfig::preset(method, preset, od, ad).map_err(anyhow::Error::msg)?;
    cfg.train.steps = train_steps;
    cfg.train.checkpoint_every = 0;
    let mut training = Vec::new();
    let mut parameters = 0;
    for threads in [1usize, 2] {
        std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
        let r = dexdiff_policy::train::train(&cfg, &data, &dir, None, 1, |_, _| true)?;
        parameters = r.parameters;
        training.push((threads, r.samples_per_s));
    }
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let data_parallel = vec![(2, dexdiff_policy::train::train(&cfg, &data, &dir, None, 2, |_, _| true)?.samples_per_s)];
    let mut latency = Vec::new();
    if method.is_diffusion() || method == dexdiff_policy::Method::Bc {
        let mut policy = Policy::load(&dir.join("checkpoint"), None)?;
        let window = vec![vec![0.1; od]; policy.cfg.obs_horizon];
        let samplers: Vec<(&str, usize)> = if method.is_diffusion() { vec![("ddpm", 100), ("ddim", 10)] } else { vec![("mlp", 1)] };
        for (sampler, steps) in samplers {
            if method.is_diffusion() {
                policy.cfg.sampler = sampler.to_string();
                policy.cfg.inference_steps = steps;
            }
            for threads in [1usize, 2] {
                std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
                policy.sample(&window, 0.0, &mut rng, false)?; // warm-up
                let t0 = Instant::now();
                for _ in 0..reps {
                    policy.sample(&window, 0.0, &mut rng, false)?;
                }
                latency.push((sampler.to_string(), steps, threads, t0.elapsed().as_secs_f64() * 1e3 / reps as f64));
            }
        }
    }
    std::env::remove_var("RAYON_NUM_THREADS");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(PolicyBench { method: method.as_str().into(), preset: preset.into(), parameters, batch_size: cfg.train.batch_size, latency, training, data_parallel })
}

pub fn print_policy(b: &PolicyBench) {
    println!("{} ({} preset, {} parameters)", b.method, b.preset, b.parameters);
    println!("| what | threads | value |");
    println!("|---|---|---|");
    for (s, n, t, ms) in &b.latency {
        println!("| inference per action chunk, {s} {n} steps | {t} | {ms:.2} ms |");
    }
    for (t, sps) in &b.training {
        println!("| training, batch {} | {t} | {sps:.0} samples/s |", b.batch_size);
    }
    for (t, sps) in &b.data_parallel {
        println!("| training, batch {}, data-parallel | {t} | {sps:.0} samples/s |", b.batch_size);
    }
}

#[derive(Debug, Serialize)]
pub struct CorpusBench {
    pub images: usize,
    pub import_s: f64,
    /// One label save (a transaction with its event, fsync'd): what each keystroke costs.
    pub save_label_ms: f64,
    pub submit_ms: f64,
    pub list_all_ms: f64,
    pub export_s: Vec<(String, f64)>,
}

/// Import `images` into a fresh corpus, label, submit and accept every image, then export it
/// in every format, timing each stage.
pub fn corpus(images: &std::path::Path, work: &std::path::Path) -> anyhow::Result<CorpusBench> {
    use dexdiff_annotate::export::{export, ExportFormat, ExportOptions};
    use dexdiff_annotate::{Corpus, ImageFilter, Label, ReviewState};
    let _ = std::fs::remove_dir_all(work);
    let files = dexdiff_annotate::import::list_images(images)?;
    let mut c = Corpus::open(&work.join("corpus"))?;
    let t0 = Instant::now();
    let r = dexdiff_annotate::import::import_files(&mut c, &files, "bench", |_, _| true)?;
    let import_s = t0.elapsed().as_secs_f64();
    let t = dexdiff_core::PlanTuple::new(dexdiff_core::Direction::Right, "book", dexdiff_core::Structure::Edge);
    let label = Label::of_plan(&t, dexdiff_planner::canonical_sentence(&t));
    let t0 = Instant::now();
    let rows = c.images(&ImageFilter::default())?;
    let list_all_ms = t0.elapsed().as_secs_f64() * 1e3;
    let t0 = Instant::now();
    for row in &rows {
        c.save_label(row.id, "ann", &label, false)?;
    }
    let save_label_ms = t0.elapsed().as_secs_f64() * 1e3 / rows.len().max(1) as f64;
    let t0 = Instant::now();
    for row in &rows {
        c.set_state(row.id, ReviewState::Submitted, "ann", None)?;
    }
    let submit_ms = t0.elapsed().as_secs_f64() * 1e3 / rows.len().max(1) as f64;
    for row in &rows {
        c.set_state(row.id, ReviewState::Accepted, "rev", None)?;
    }
    let mut export_s = vec![];
    for f in [ExportFormat::Jsonl, ExportFormat::Llava, ExportFormat::Imagefolder] {
        let t0 = Instant::now();
        export(&c, &ExportOptions { format: f, out: work.join(format!("export-{f:?}")), seed: 0, include_submitted: false })?;
        export_s.push((format!("{f:?}").to_lowercase(), t0.elapsed().as_secs_f64()));
    }
    Ok(CorpusBench { images: r.added, import_s, save_label_ms, submit_ms, list_all_ms, export_s })
}

pub fn print_corpus(b: &CorpusBench) {
    println!("| what ({} images) | time |", b.images);
    println!("|---|---|");
    println!("| import (hash, full decode, copy, one transaction each) | {:.2} s |", b.import_s);
    println!("| list every image (the grid's query) | {:.1} ms |", b.list_all_ms);
    println!("| save one label (transaction + event, fsync) | {:.2} ms |", b.save_label_ms);
    println!("| submit one label (checks + transaction) | {:.2} ms |", b.submit_ms);
    for (f, s) in &b.export_s {
        println!("| export {f} (accepted labels) | {s:.2} s |");
    }
}

#[derive(Debug, Serialize)]
pub struct PlannerBench {
    pub preset: String,
    pub parameters: usize,
    pub batch_size: usize,
    /// (decoding, threads, ms per answer, image encoding included)
    pub latency: Vec<(String, usize, f64)>,
    /// (threads, samples/s)
    pub training: Vec<(usize, f64)>,
}

/// The vision-language planner's answer latency (greedy and beam) and training throughput of
/// a preset, on synthetic images of its input size and real plan sentences.
pub fn planner(preset: &str, reps: usize, train_steps: usize) -> anyhow::Result<PlannerBench> {
    use dexdiff_planner::vlm::{self, Decoding, Sample, VlmConfig, VlmPlanner};
    let mut cfg = VlmConfig::preset(preset).ok_or_else(|| anyhow::anyhow!("unknown planner preset '{preset}'"))?;
    cfg.train.steps = train_steps;
    cfg.train.val_images = 0;
    let s = cfg.vision.image_size;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let samples: Vec<Sample> = dexdiff_sim::layouts::OBJECT_KINDS
        .iter()
        .flat_map(|o| dexdiff_core::Direction::ALL.map(|d| (o, d)))
        .map(|(o, d)| {
            let t = dexdiff_core::PlanTuple::new(d, *o, dexdiff_core::Structure::Edge);
            Sample {
                image: (0..3 * s * s).map(|_| rng.gen()).collect(),
                prompt: dexdiff_planner::prompt(o),
                answer: dexdiff_planner::canonical_sentence(&t),
                object: o.to_string(),
            }
        })
        .collect();
    let dir = std::env::temp_dir().join(format!("dexdiff-bench-planner-{}", std::process::id()));
    let mut training = vec![];
    let mut parameters = 0;
    for threads in [1usize, 2] {
        std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
        let r = vlm::train(&cfg, &samples, &[], &dir, |_, _| true)?;
        parameters = r.parameters;
        training.push((threads, r.samples_per_s));
    }
    let p = VlmPlanner::load(&dir.join("checkpoint"))?;
    let mut latency = vec![];
    for (name, dec) in [("greedy", Decoding::Greedy), ("beam 3", Decoding::Beam(3))] {
        for threads in [1usize, 2] {
            std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
            p.answer(&samples[0].image, &samples[0].prompt, "book", dec)?;
            let t0 = Instant::now();
            for _ in 0..reps {
                p.answer(&samples[0].image, &samples[0].prompt, "book", dec)?;
            }
            latency.push((name.to_string(), threads, t0.elapsed().as_secs_f64() * 1e3 / reps as f64));
        }
    }
    std::env::remove_var("RAYON_NUM_THREADS");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(PlannerBench { preset: preset.into(), parameters, batch_size: cfg.train.batch_size, latency, training })
}

pub fn print_planner(b: &PlannerBench) {
    println!("vision-language planner ({} preset, {} parameters)", b.preset, b.parameters);
    println!("| what | threads | value |");
    println!("|---|---|---|");
    for (d, t, ms) in &b.latency {
        println!("| answer (image → sentence), {d} | {t} | {ms:.1} ms |");
    }
    for (t, sps) in &b.training {
        println!("| training, batch {} | {t} | {sps:.0} samples/s |", b.batch_size);
    }
}
