//! `studio`: DexDiff Studio. `studio --headless <job>` runs every job without a display.

use studio::{gui, jobs};

use clap::{Parser, Subcommand};
use jobs::{JobSpec, Progress, Silent, TerminalProgress};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

#[derive(Parser, Debug)]
#[command(name = "studio", version, about = "DexDiff Studio: extrinsic-dexterity grasping of ungraspable objects")]
struct Cli {
    /// Run a job without a display.
    #[arg(long)]
    headless: bool,
    /// Print one JSON object on stdout instead of a table.
    #[arg(long, global = true)]
    json: bool,
    #[command(flatten)]
    window: WindowArgs,
    #[command(subcommand)]
    job: Option<Job>,
}

/// Options of the studio window (`studio` with no job).
#[derive(clap::Args, Debug)]
struct WindowArgs {
    /// Open the Rollout panel with this scene loaded (a built-in name or a spec file).
    #[arg(long)]
    scenario: Option<String>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The rollout's controller: zero, expert or policy (policy needs --checkpoint).
    #[arg(long, default_value = "expert")]
    controller: String,
    /// A policy run folder or checkpoint for the rollout.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Play the loaded rollout at once.
    #[arg(long)]
    play: bool,
    /// Start on this panel: rollout, annotate, dispatch, jobs or plans.
    #[arg(long)]
    panel: Option<String>,
    /// Save a PNG screenshot of the window once it has settled, then quit (GUI checks).
    #[arg(long)]
    screenshot: Option<PathBuf>,
    /// Record the rollouts to this rerun .rrd (needs the `rerun` feature).
    #[arg(long)]
    rrd: Option<PathBuf>,
    /// Benchmark: measure this many frames while the rollout plays (or, with --panel annotate,
    /// while the grid scrolls), print the frame times, quit.
    #[arg(long)]
    bench_frames: Option<usize>,
    /// Open this annotation corpus in the Annotate panel.
    #[arg(long)]
    corpus: Option<PathBuf>,
    /// The window renderer: wgpu (default) or glow (OpenGL; several times faster where the
    /// GPU is a software rasterizer, e.g. Mesa llvmpipe under Xvfb).
    #[arg(long, default_value = "wgpu")]
    renderer: String,
    /// The window size, WIDTHxHEIGHT.
    #[arg(long, default_value = "1500x950")]
    window: String,
}

#[derive(Subcommand, Debug)]
enum Job {
    /// List the scenes with their key facts.
    Scenes,
    /// Run a scene with a simple controller and report the final metrics.
    Sim {
        /// A built-in scene name (basic, empty, broad, surround) or a spec file path.
        #[arg(long, default_value = "basic")]
        scenario: String,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, value_enum, default_value = "zero")]
        policy: jobs::sim::SimPolicy,
        /// Actions to run (default: the horizon; 0 renders the start state).
        #[arg(long)]
        steps: Option<usize>,
        /// Write a PNG of the final state from --camera.
        #[arg(long)]
        render: Option<PathBuf>,
        #[arg(long, default_value = "front")]
        camera: String,
        #[arg(long, default_value_t = 640)]
        width: usize,
        #[arg(long, default_value_t = 480)]
        height: usize,
        /// An external Panda MJCF (e.g. Menagerie's panda.xml) instead of the built-in one.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// The policy run or checkpoint for --policy policy.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Record the rollout to this rerun .rrd (needs the `rerun` feature).
        #[arg(long)]
        rrd: Option<PathBuf>,
    },
    /// The scripted expert's success rate and mean distance error over many seeds.
    Expert {
        #[arg(long, default_value = "basic")]
        scenario: String,
        #[arg(long, default_value_t = 200)]
        seeds: usize,
        #[arg(long, default_value_t = 0)]
        first_seed: u64,
        /// A plan tuple such as "left<book, wall>" (default: the scene's optimal plan).
        #[arg(long)]
        plan: Option<String>,
        #[arg(long, default_value_t = jobs::default_threads())]
        threads: usize,
    },
    /// Collect a mixed-quality demonstration dataset (LeRobot v3.0 layout).
    Collect {
        #[arg(long, default_value = "basic")]
        scenario: String,
        #[arg(long, default_value_t = 400)]
        episodes: usize,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value_t = jobs::default_threads())]
        threads: usize,
        /// Also store camera images: CAMERA:SIZE, e.g. front:96.
        #[arg(long)]
        images: Option<String>,
    },
    /// Train a policy on a dataset.
    Train {
        #[arg(long, value_parser = parse_method)]
        method: dexdiff_policy::Method,
        #[arg(long)]
        data: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value = "cpu")]
        preset: String,
        #[arg(long)]
        steps: Option<usize>,
        #[arg(long)]
        batch_size: Option<usize>,
        /// Peak learning rate (default: the preset's).
        #[arg(long)]
        lr: Option<f64>,
        /// Write OUT/checkpoint every N steps (default: the preset's).
        #[arg(long)]
        checkpoint_every: Option<usize>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Only episodes of this strategy tuple, e.g. "right<book, edge>".
        #[arg(long)]
        strategy: Option<String>,
        /// Continue from OUT/checkpoint if it exists.
        #[arg(long)]
        resume: bool,
        /// Data-parallel threads: each takes a part of every batch (the result does not
        /// depend on it beyond rounding and dropout masks).
        #[arg(long, default_value_t = jobs::default_threads())]
        threads: usize,
    },
    /// Closed-loop evaluation of a policy checkpoint in a scene (`eval merge` joins shards).
    #[command(args_conflicts_with_subcommands = true)]
    Eval {
        #[command(subcommand)]
        what: Option<EvalWhat>,
        #[arg(long, default_value = "basic")]
        scenario: String,
        /// The policy run or checkpoint (default: the model of --method that ships for the scene).
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Without --checkpoint: which shipped model (gcad or dt: assets/models/<scene>-<method>).
        #[arg(long, value_parser = parse_method, default_value = "gcad")]
        method: dexdiff_policy::Method,
        /// Who chooses each episode's plan from its start image: oracle (the scene's designed
        /// plan), heuristic or vlm (ignored when --plan is given).
        #[arg(long, default_value = "oracle")]
        planner: String,
        /// The vision-language planner for --planner vlm (default: assets/models/planner).
        #[arg(long)]
        planner_checkpoint: Option<PathBuf>,
        #[arg(long, default_value_t = 35)]
        episodes: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The plan tuple to execute (default: the scene's optimal plan).
        #[arg(long)]
        plan: Option<String>,
        /// i/n: run every n-th episode starting at i.
        #[arg(long, default_value = "0/1")]
        shard: String,
        /// Sampler override: ddpm or ddim (diffusion methods).
        #[arg(long)]
        sampler: Option<String>,
        /// Denoising steps for --sampler ddim (ddpm always runs all of them).
        #[arg(long, default_value_t = 10)]
        inference_steps: usize,
        /// Write the report (every episode's record) here as JSON, its config beside it.
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long, default_value_t = jobs::default_threads())]
        threads: usize,
    },
    /// The annotation corpus: import, export, stats.
    Corpus {
        #[command(subcommand)]
        what: CorpusWhat,
    },
    /// A planner's answer for one scene image.
    Plan {
        #[arg(long)]
        image: PathBuf,
        /// The scene the image shows (its camera model measures the table).
        #[arg(long, default_value = "basic")]
        scenario: String,
        #[arg(long, default_value = "front")]
        camera: String,
        #[arg(long, default_value = "How to grasp the book?")]
        prompt: String,
        /// heuristic or vlm.
        #[arg(long, default_value = "vlm")]
        planner: String,
        /// The vision-language planner (default: assets/models/planner).
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Beam width for the VLM's decoding (1: greedy).
        #[arg(long, default_value_t = 1)]
        beam: usize,
    },
    /// A planner over a corpus's rendered images, compared with their labels.
    EvalPlanner {
        #[arg(long)]
        corpus: PathBuf,
        /// heuristic or vlm.
        #[arg(long, default_value = "vlm")]
        planner: String,
        /// The vision-language planner (default: assets/models/planner).
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Only this split of the corpus: train, validation or test.
        #[arg(long)]
        split: Option<String>,
        #[arg(long, default_value_t = 0)]
        limit: usize,
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The paper's tables: collect (or reuse) datasets, train every method, evaluate every
    /// planner × method × scene, write Table 1 and the planner table (resumable).
    Reproduce {
        #[arg(long, default_value = "results/reproduce")]
        out: PathBuf,
        /// Datasets are read from (or collected into) DATA/<scene>.
        #[arg(long, default_value = "data")]
        data: PathBuf,
        #[arg(long, default_value = "runs/reproduce")]
        runs: PathBuf,
        /// Repeatable; default: basic, empty, broad, surround.
        #[arg(long = "scenario")]
        scenarios: Vec<String>,
        /// Repeatable; default: gcad, dpt, dpc, bc, dt.
        #[arg(long = "method", value_parser = parse_method)]
        methods: Vec<dexdiff_policy::Method>,
        /// Repeatable; default: vlm, heuristic (the first gives Table 1).
        #[arg(long = "planner")]
        planners: Vec<String>,
        #[arg(long)]
        planner_checkpoint: Option<PathBuf>,
        #[arg(long, default_value = "cpu")]
        preset: String,
        /// Training steps (the preset's when absent): N for every method, or METHOD=N for one
        /// (repeatable, e.g. `--steps 15000 --steps dt=2200`).
        #[arg(long = "steps", value_parser = parse_steps)]
        steps: Vec<(Option<dexdiff_policy::Method>, usize)>,
        #[arg(long, default_value_t = 400)]
        collect_episodes: usize,
        #[arg(long, default_value_t = 35)]
        episodes: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value_t = jobs::default_threads())]
        threads: usize,
        /// Also evaluate on assets/scenarios/generalization/<scene>.toml (beyond the training ranges).
        #[arg(long)]
        generalization: bool,
    },
    /// Train the vision-language planner on corpora (train splits; validation splits held out).
    TrainPlanner {
        /// Repeatable: the corpora are pooled.
        #[arg(long = "corpus", required = true)]
        corpora: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        /// tiny, cpu or gpu.
        #[arg(long, default_value = "cpu")]
        preset: String,
        #[arg(long)]
        steps: Option<usize>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Fine-tune LoRA adapters of a trained planner on a second corpus (the base stays frozen).
    FinetunePlanner {
        /// Repeatable: the corpora are pooled.
        #[arg(long = "corpus", required = true)]
        corpora: Vec<PathBuf>,
        /// The planner to adapt (default: assets/models/planner).
        #[arg(long)]
        base: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 8)]
        rank: usize,
        #[arg(long, default_value_t = 16.0)]
        alpha: f64,
        #[arg(long, default_value_t = 600)]
        steps: usize,
        #[arg(long, default_value_t = 32)]
        batch_size: usize,
        #[arg(long, default_value_t = 2e-3)]
        lr: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// The operator flow on the simulated robot: propose, preview, approve (--approve), dispatch, audit.
    Dispatch {
        #[arg(long, default_value = "basic")]
        scenario: String,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// oracle, heuristic or vlm.
        #[arg(long, default_value = "vlm")]
        planner: String,
        /// The vision-language planner for --planner vlm (default: assets/models/planner).
        #[arg(long)]
        planner_checkpoint: Option<PathBuf>,
        /// The policy run to execute with (default: the scripted expert).
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        #[arg(long)]
        operator: String,
        /// Approve the previewed plan (without it the flow stops after the preview).
        #[arg(long)]
        approve: bool,
        #[arg(long, default_value = "out/audit.sqlite")]
        audit: PathBuf,
        /// Dispatch to the UR5e at this host (RTDE 30004, Dashboard 29999) instead of the simulated robot.
        #[arg(long)]
        ur5e: Option<String>,
    },
    /// The dispatch audit log.
    Audit {
        #[arg(long)]
        db: PathBuf,
        #[arg(long)]
        flow: Option<String>,
    },
    /// Datasets.
    Dataset {
        #[command(subcommand)]
        what: DatasetWhat,
    },
    /// Benchmarks that print a table.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

#[derive(Subcommand, Debug)]
enum EvalWhat {
    /// Join the reports of `eval --shard i/n --out` runs into one report.
    Merge {
        #[arg(required = true)]
        reports: Vec<PathBuf>,
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Subcommand, Debug)]
enum CorpusWhat {
    /// Import PNG/JPEG files or folders (bad files are reported and skipped).
    Import {
        #[arg(long)]
        corpus: PathBuf,
        #[arg(long, default_value = "cli")]
        actor: String,
        #[arg(required = true)]
        paths: Vec<PathBuf>,
    },
    /// Export labels for the planner's training: jsonl, llava or imagefolder.
    Export {
        #[arg(long)]
        corpus: PathBuf,
        #[arg(long, default_value = "jsonl")]
        format: String,
        #[arg(long)]
        out: PathBuf,
        /// Seed of the train/validation/test split hash.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Also export submitted labels not yet reviewed.
        #[arg(long)]
        include_submitted: bool,
    },
    /// Render scene images (MuJoCo) with their oracle plans as pre-filled drafts into a corpus.
    Render {
        #[arg(long, default_value_t = 1600)]
        n: usize,
        #[arg(long)]
        out: PathBuf,
        /// Scenes to cycle through (repeatable; default: the four built-in scenes).
        #[arg(long = "scenario")]
        scenarios: Vec<String>,
        #[arg(long, default_value_t = 224)]
        size: usize,
        #[arg(long, default_value = "front")]
        camera: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value_t = jobs::default_threads())]
        threads: usize,
        /// Randomized layouts (lab: as the built-in scenes; shelf: unseen structures for
        /// fine-tuning) derived from the first --scenario (default basic), with careful oracle plans.
        #[arg(long)]
        layouts: Option<dexdiff_sim::layouts::LayoutStyle>,
    },
    /// Images per review state and agreement per field.
    Stats {
        #[arg(long)]
        corpus: PathBuf,
    },
}

#[derive(Subcommand, Debug)]
enum DatasetWhat {
    /// Episodes, frames, success rate, strategies and per-feature stats.
    Inspect { root: PathBuf },
}

#[derive(Subcommand, Debug)]
enum BenchWhat {
    /// Inference latency per action chunk and training samples/s.
    Policy {
        #[arg(long, value_parser = parse_method, default_value = "gcad")]
        method: dexdiff_policy::Method,
        #[arg(long, default_value = "cpu")]
        preset: String,
        #[arg(long, default_value_t = 50)]
        reps: usize,
        #[arg(long, default_value_t = 40)]
        train_steps: usize,
    },
    /// The vision-language planner: answer latency (greedy, beam) and training samples/s.
    Planner {
        #[arg(long, default_value = "cpu")]
        preset: String,
        #[arg(long, default_value_t = 20)]
        reps: usize,
        #[arg(long, default_value_t = 20)]
        train_steps: usize,
    },
    /// Corpus import, label save latency and export times on a folder of images.
    Corpus {
        #[arg(long)]
        images: PathBuf,
        /// Scratch folder (replaced).
        #[arg(long, default_value = "out/bench-corpus")]
        work: PathBuf,
    },
    /// Env steps/s, OSC cost against a bare mj_step, render frames/s.
    Sim {
        #[arg(long, default_value = "basic")]
        scenario: String,
        #[arg(long, default_value_t = 140)]
        actions: usize,
        #[arg(long, default_value_t = 300)]
        frames: usize,
    },
}

fn parse_method(s: &str) -> Result<dexdiff_policy::Method, String> {
    s.parse()
}

/// `N` (every method) or `METHOD=N`.
fn parse_steps(s: &str) -> Result<(Option<dexdiff_policy::Method>, usize), String> {
    let (method, n) = match s.split_once('=') {
        Some((m, n)) => (Some(parse_method(m.trim())?), n),
        None => (None, s),
    };
    let n = n.trim().parse::<usize>().map_err(|e| format!("'{s}': the number of steps: {e}"))?;
    Ok((method, n))
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let Some(job) = cli.job else {
        if cli.headless {
            anyhow::bail!("--headless runs a job; name one, e.g. `studio --headless sim --scenario basic` (see `studio --help`)");
        }
        return open_window(cli.window);
    };
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let c = cancel.clone();
        // Ctrl-C asks the running job to stop; a second one ends the process.
        let _ = ctrlc::set_handler(move || {
            if c.swap(true, std::sync::atomic::Ordering::SeqCst) {
                std::process::exit(130);
            }
            eprintln!("\ncancelling (Ctrl-C again to quit now)...");
        });
    }
    let progress: Box<dyn Progress> = if cli.json { Box::new(Silent) } else { Box::new(TerminalProgress::new(cancel)) };
    match job {
        Job::Scenes => {
            let facts = jobs::scenes::run()?;
            if cli.json {
                println!("{}", serde_json::to_string(&serde_json::json!({ "scenes": facts }))?);
            } else {
                jobs::scenes::print_table(&facts);
            }
        }
        Job::Sim { scenario, seed, policy, steps, render, camera, width, height, robot, checkpoint, rrd } => {
            let policy = if checkpoint.is_some() && policy == jobs::sim::SimPolicy::Zero { jobs::sim::SimPolicy::Policy } else { policy };
            let cfg = jobs::sim::SimConfig { scenario, seed, policy, steps, render, camera, width, height, robot, checkpoint, rrd };
            run_spec(JobSpec::Sim(cfg), cli.json, progress.as_ref())?;
        }
        Job::Expert { scenario, seeds, first_seed, plan, threads } => {
            run_spec(JobSpec::Expert(jobs::expert::ExpertJob { scenario, plan, seeds, first_seed, threads }), cli.json, progress.as_ref())?;
        }
        Job::Collect { scenario, episodes, out, seed, threads, images } => {
            let images = images.as_deref().map(jobs::collect::parse_images).transpose()?;
            run_spec(JobSpec::Collect(jobs::collect::CollectConfig { scenario, episodes, out, seed, threads, images }), cli.json, progress.as_ref())?;
        }
        Job::Train { method, data, out, preset, steps, batch_size, lr, checkpoint_every, seed, strategy, resume, threads } => {
            let job = jobs::train::TrainJob { method, data, out, preset, steps, batch_size, lr, checkpoint_every, seed, strategy, resume, threads };
            run_spec(JobSpec::Train(job), cli.json, progress.as_ref())?;
        }
        Job::Eval { what: Some(EvalWhat::Merge { reports, out }), .. } => {
            let r = jobs::eval::merge(&reports)?;
            if let Some(path) = &out {
                std::fs::write(path, serde_json::to_string_pretty(&r)?)?;
            }
            if cli.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!("{} (merged from {} reports)", jobs::eval::summary(&r), reports.len());
            }
        }
        Job::Eval {
            what: None,
            scenario,
            checkpoint,
            method,
            planner,
            planner_checkpoint,
            episodes,
            seed,
            plan,
            shard,
            threads,
            sampler,
            inference_steps,
            out,
        } => {
            let checkpoint = checkpoint
                .or_else(|| jobs::eval::shipped_model(&scenario, method))
                .ok_or_else(|| anyhow::anyhow!("eval needs --checkpoint RUN (no {} model ships for '{scenario}' in assets/models)", method.as_str()))?;
            let shard = jobs::eval::parse_shard(&shard)?;
            let checkpoint = jobs::eval::checkpoint_dir(checkpoint);
            let sampler = sampler.map(|s| (s, inference_steps));
            let job = jobs::eval::EvalJob { scenario, checkpoint, episodes, seed, threads, plan, shard, sampler, out, planner, planner_checkpoint };
            run_spec(JobSpec::Eval(job), cli.json, progress.as_ref())?;
        }
        Job::Corpus { what: CorpusWhat::Import { corpus, actor, paths } } => {
            run_spec(JobSpec::CorpusImport(jobs::corpus::ImportJob { corpus, paths, actor }), cli.json, progress.as_ref())?;
        }
        Job::Corpus { what: CorpusWhat::Export { corpus, format, out, seed, include_submitted } } => {
            let format = format.parse().map_err(anyhow::Error::msg)?;
            run_spec(JobSpec::CorpusExport(jobs::corpus::ExportJob { corpus, format, out, seed, include_submitted }), cli.json, progress.as_ref())?;
        }
        Job::Corpus { what: CorpusWhat::Render { n, out, scenarios, size, camera, seed, threads, layouts } } => {
            let scenarios = match (scenarios.is_empty(), layouts.is_some()) {
                (true, true) => vec!["basic".to_string()],
                (true, false) => dexdiff_sim::scenarios::names().into_iter().map(String::from).collect(),
                _ => scenarios,
            };
            run_spec(JobSpec::CorpusRender(jobs::corpus::RenderJob { out, n, scenarios, size, camera, seed, threads, layouts }), cli.json, progress.as_ref())?;
        }
        Job::Corpus { what: CorpusWhat::Stats { corpus } } => {
            let s = jobs::corpus::stats(&corpus)?;
            if cli.json {
                println!("{}", serde_json::to_string(&s)?);
            } else {
                jobs::corpus::print_stats(&s);
            }
        }
        Job::Plan { image, scenario, camera, prompt, planner, checkpoint, beam } => {
            let mut p = jobs::planner::ImagePlanner::load(&planner, checkpoint.as_deref())?;
            if let jobs::planner::ImagePlanner::Vlm { decoding, .. } = &mut p {
                *decoding = if beam > 1 { dexdiff_planner::vlm::Decoding::Beam(beam) } else { dexdiff_planner::vlm::Decoding::Greedy };
            }
            let spec = dexdiff_sim::scenarios::load(&scenario)?;
            let object = dexdiff_planner::heuristic::object_of_prompt(&prompt)
                .ok_or_else(|| anyhow::anyhow!("the prompt '{prompt}' names no object (ask 'How to grasp the book?')"))?;
            let img = image::open(&image).map_err(|e| anyhow::anyhow!("{}: {e}", image.display()))?.to_rgb8();
            let out = p.plan(Some(&spec), &camera, img.width() as usize, img.height() as usize, img.as_raw(), &object)?;
            if cli.json {
                println!("{}", serde_json::to_string(&serde_json::json!({"planner": p.name(), "answer": out}))?);
            } else {
                println!("{} [{}] → {} ({:.1} ms)", prompt, p.name(), out.sentence, out.ms);
                println!("  tuple: {}", out.plan.map(|t| t.to_string()).unwrap_or_else(|| "none".into()));
                if let Some(r) = out.rejected {
                    println!("  the parser rejected the sentence: {r}");
                }
                for r in &out.readings {
                    println!(
                        "  {:>5}: {}",
                        r.direction.to_string(),
                        r.structure.map(|s| format!("{s} at {:.3} m", r.distance.unwrap_or(0.0))).unwrap_or_else(|| "nothing within reach".into())
                    );
                }
            }
        }
        Job::Reproduce {
            out,
            data,
            runs,
            scenarios,
            methods,
            planners,
            planner_checkpoint,
            preset,
            steps,
            collect_episodes,
            episodes,
            seed,
            threads,
            generalization,
        } => {
            let job = jobs::reproduce::ReproduceJob {
                out,
                data,
                runs,
                scenarios: if scenarios.is_empty() { ["basic", "empty", "broad", "surround"].map(String::from).to_vec() } else { scenarios },
                methods: if methods.is_empty() { dexdiff_policy::Method::ALL.to_vec() } else { methods },
                planners: if planners.is_empty() { vec!["vlm".into(), "heuristic".into()] } else { planners },
                planner_checkpoint,
                preset,
                steps: steps.iter().rev().find(|(m, _)| m.is_none()).map(|(_, n)| *n),
                method_steps: steps.iter().filter_map(|(m, n)| m.map(|m| (m.as_str().to_string(), *n))).collect(),
                collect_episodes,
                episodes,
                seed,
                threads,
                generalization,
            };
            run_spec(JobSpec::Reproduce(job), cli.json, progress.as_ref())?;
        }
        Job::TrainPlanner { corpora, out, preset, steps, seed } => {
            run_spec(JobSpec::TrainPlanner(jobs::planner::TrainPlannerJob { corpora, out, preset, steps, seed }), cli.json, progress.as_ref())?;
        }
        Job::FinetunePlanner { corpora, base, out, rank, alpha, steps, batch_size, lr, seed } => {
            let options =
                dexdiff_planner::vlm::FinetuneOptions { lora: dexdiff_planner::vlm::LoraConfig { rank, alpha }, steps, batch_size, lr, seed, val_images: 200 };
            run_spec(JobSpec::FinetunePlanner(jobs::planner::FinetunePlannerJob { corpora, base, out, options }), cli.json, progress.as_ref())?;
        }
        Job::EvalPlanner { corpus, planner, checkpoint, split, limit, out } => {
            run_spec(JobSpec::EvalPlanner(jobs::planner::EvalPlannerJob { corpus, planner, checkpoint, split, limit, out }), cli.json, progress.as_ref())?;
        }
        Job::Dispatch { scenario, seed, planner, planner_checkpoint, checkpoint, operator, approve, audit, ur5e } => {
            let job = jobs::dispatch::DispatchJob { scenario, seed, planner, planner_checkpoint, checkpoint, operator, approve, audit: audit.clone(), ur5e };
            let r = jobs::dispatch::run(&job)?;
            let log = studio::dispatch::AuditLog::open(&audit)?;
            let trail = log.entries(Some(&r.flow))?;
            if cli.json {
                println!("{}", serde_json::to_string(&serde_json::json!({"report": r, "audit": trail}))?);
            } else {
                studio::dispatch::audit::print_trail(&trail);
                println!(
                    "dispatch {} on {} seed {}: {} — {:?}{}; audit {}",
                    r.flow,
                    job.scenario,
                    job.seed,
                    r.plan,
                    r.stage,
                    r.result
                        .as_ref()
                        .map(|x| format!(" (success={:?}, D {:.3}, {} actions)", x.success, x.distance_error, x.steps))
                        .unwrap_or_else(|| " (not approved: rerun with --approve)".into()),
                    audit.display()
                );
            }
        }
        Job::Audit { db, flow } => {
            let log = studio::dispatch::AuditLog::open(&db)?;
            let trail = log.entries(flow.as_deref())?;
            if cli.json {
                println!("{}", serde_json::to_string(&trail)?);
            } else {
                studio::dispatch::audit::print_trail(&trail);
            }
        }
        Job::Dataset { what: DatasetWhat::Inspect { root } } => {
            let r = jobs::dataset::inspect(&root)?;
            if cli.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                jobs::dataset::print(&r);
            }
        }
        Job::Bench { what: BenchWhat::Policy { method, preset, reps, train_steps } } => {
            let b = jobs::bench::policy(method, &preset, reps, train_steps)?;
            if cli.json {
                println!("{}", serde_json::to_string(&b)?);
            } else {
                jobs::bench::print_policy(&b);
            }
        }
        Job::Bench { what: BenchWhat::Planner { preset, reps, train_steps } } => {
            let b = jobs::bench::planner(&preset, reps, train_steps)?;
            if cli.json {
                println!("{}", serde_json::to_string(&b)?);
            } else {
                jobs::bench::print_planner(&b);
            }
        }
        Job::Bench { what: BenchWhat::Corpus { images, work } } => {
            let b = jobs::bench::corpus(&images, &work)?;
            if cli.json {
                println!("{}", serde_json::to_string(&b)?);
            } else {
                jobs::bench::print_corpus(&b);
            }
        }
        Job::Bench { what: BenchWhat::Sim { scenario, actions, frames } } => {
            let b = jobs::bench::sim(&scenario, actions, frames)?;
            if cli.json {
                println!("{}", serde_json::to_string(&b)?);
            } else {
                jobs::bench::print_sim(&b);
            }
        }
    }
    Ok(())
}

fn open_window(w: WindowArgs) -> anyhow::Result<()> {
    use gui::rollout::{ControllerChoice, RolloutRequest};
    let controller = match w.controller.as_str() {
        "zero" => ControllerChoice::Zero,
        "expert" => ControllerChoice::Expert,
        "policy" => ControllerChoice::Policy,
        other => anyhow::bail!("--controller takes zero, expert or policy, not '{other}'"),
    };
    let checkpoint = w.checkpoint.or_else(|| w.scenario.as_deref().and_then(jobs::eval::default_checkpoint));
    if controller == ControllerChoice::Policy && checkpoint.is_none() {
        anyhow::bail!("--controller policy needs --checkpoint RUN (no default model ships for this scene)");
    }
    let panel = match w.panel.as_deref() {
        None => None,
        Some("rollout") => Some(gui::Panel::Rollout),
        Some("jobs") => Some(gui::Panel::Jobs),
        Some("annotate") => Some(gui::Panel::Annotate),
        Some("dispatch") => Some(gui::Panel::Dispatch),
        Some("plans") => Some(gui::Panel::Plans),
        Some(other) => anyhow::bail!("--panel takes rollout, annotate, dispatch, jobs or plans, not '{other}'"),
    };
    let scenario = w.scenario.or_else(|| w.bench_frames.filter(|_| panel != Some(gui::Panel::Annotate)).map(|_| "basic".to_string()));
    let glow = match w.renderer.as_str() {
        "wgpu" => false,
        "glow" => true,
        other => anyhow::bail!("--renderer takes wgpu or glow, not '{other}'"),
    };
    let window = w
        .window
        .split_once('x')
        .and_then(|(a, b)| Some([a.parse::<f32>().ok()?, b.parse::<f32>().ok()?]))
        .filter(|[a, b]| *a >= 400.0 && *b >= 300.0)
        .ok_or_else(|| anyhow::anyhow!("--window takes WIDTHxHEIGHT (at least 400x300), e.g. 1500x950"))?;
    let rollout =
        scenario.map(|scenario| RolloutRequest { scenario, seed: w.seed, controller, checkpoint: checkpoint.clone(), target_return: None, plan: None });
    gui::run(gui::GuiOptions {
        rollout,
        play: w.play,
        screenshot: w.screenshot,
        panel,
        rrd: w.rrd,
        bench_frames: w.bench_frames,
        corpus: w.corpus,
        glow,
        window,
    })
}

/// Runs a job and prints its one-line summary (or its report as JSON).
fn run_spec(spec: JobSpec, json: bool, progress: &dyn Progress) -> anyhow::Result<()> {
    let out = spec.run(progress)?;
    if json {
        println!("{}", serde_json::to_string(&out.report)?);
    } else {
        println!("{}", out.summary);
        for d in &out.details {
            println!("  {d}");
        }
    }
    Ok(())
}
