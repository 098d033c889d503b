//! `studio`: DexDiff Studio. `studio --headless <job>` runs every job without a display.

mod jobs;

use clap::{Parser, Subcommand};
use jobs::{Progress, Silent, TerminalProgress};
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
    #[command(subcommand)]
    job: Option<Job>,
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
    },
    /// Closed-loop evaluation of a policy checkpoint in a scene.
    Eval {
        #[arg(long, default_value = "basic")]
        scenario: String,
        #[arg(long)]
        checkpoint: PathBuf,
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

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let Some(job) = cli.job else {
        anyhow::bail!(
            "the studio window is not built yet; run a job with `studio --headless <job>` (see `studio --help`)"
        );
    };
    if !cli.headless {
        anyhow::bail!("jobs run with --headless (the GUI is not built yet): studio --headless {}", job_name(&job));
    }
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
        Job::Sim { scenario, seed, policy, steps, render, camera, width, height, robot } => {
            let cfg = jobs::sim::SimConfig { scenario, seed, policy, steps, render, camera, width, height, robot };
            let report = jobs::sim::run(&cfg, progress.as_ref())?;
            if let Some(png) = &report.render {
                let cfg_path = png.with_extension("config.json");
                std::fs::write(&cfg_path, serde_json::to_string_pretty(&cfg)?)?;
            }
            if cli.json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!("{}", report.summary());
            }
        }
        Job::Expert { scenario, seeds, first_seed, plan, threads } => {
            let r = jobs::expert::run(&scenario, plan.as_deref(), seeds, first_seed, threads, progress.as_ref())?;
            if cli.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!("{}", r.summary());
                for (phase, seeds) in &r.failures {
                    println!("  failed in {phase}: seeds {seeds:?}");
                }
            }
        }
        Job::Collect { scenario, episodes, out, seed, threads, images } => {
            let images = match images {
                None => None,
                Some(s) => {
                    let (cam, size) = s.split_once(':').ok_or_else(|| anyhow::anyhow!("--images takes CAMERA:SIZE, e.g. front:96"))?;
                    Some((cam.to_string(), size.parse().map_err(|_| anyhow::anyhow!("--images: '{size}' is not a size in pixels"))?))
                }
            };
            let cfg = jobs::collect::CollectConfig { scenario, episodes, out, seed, threads, images };
            let r = jobs::collect::run(&cfg, progress.as_ref())?;
            if cli.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!("{}", r.summary());
            }
        }
        Job::Train { method, data, out, preset, steps, batch_size, lr, checkpoint_every, seed, strategy, resume } => {
            let job = jobs::train::TrainJob { method, data, out, preset, steps, batch_size, lr, checkpoint_every, seed, strategy, resume };
            let r = jobs::train::run(&job, progress.as_ref())?;
            if cli.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!("{}", jobs::train::summary(&r));
            }
        }
        Job::Eval { scenario, checkpoint, episodes, seed, plan, shard, threads, sampler, inference_steps, out } => {
            let (i, n) = shard.split_once('/').and_then(|(i, n)| Some((i.parse().ok()?, n.parse().ok()?))).filter(|(i, n): &(usize, usize)| *n > 0 && i < n).ok_or_else(|| anyhow::anyhow!("--shard takes i/n with i < n, e.g. 0/4"))?;
            // Batch-1 inference gains nothing from threads inside candle; the workers are the parallelism.
            std::env::set_var("RAYON_NUM_THREADS", "1");
            let checkpoint = if checkpoint.join("checkpoint").is_dir() { checkpoint.join("checkpoint") } else { checkpoint };
            let sampler = sampler.map(|s| (s, inference_steps));
            let job = jobs::eval::EvalJob { scenario, checkpoint, episodes, seed, threads, plan, shard: (i, n), sampler };
            let r = jobs::eval::run(&job, progress.as_ref())?;
            if let Some(path) = &out {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir)?;
                }
                std::fs::write(path, serde_json::to_string_pretty(&r)?)?;
                std::fs::write(path.with_extension("config.json"), serde_json::to_string_pretty(&job)?)?;
            }
            if cli.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!("{}", jobs::eval::summary(&r));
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

fn job_name(job: &Job) -> &'static str {
    match job {
        Job::Scenes => "scenes",
        Job::Sim { .. } => "sim",
        Job::Expert { .. } => "expert",
        Job::Collect { .. } => "collect",
        Job::Dataset { .. } => "dataset inspect",
        Job::Train { .. } => "train",
        Job::Eval { .. } => "eval",
        Job::Bench { .. } => "bench sim",
    }
}
