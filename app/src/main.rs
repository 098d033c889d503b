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
    /// Benchmarks that print a table.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

#[derive(Subcommand, Debug)]
enum BenchWhat {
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
        Job::Bench { .. } => "bench sim",
    }
}
