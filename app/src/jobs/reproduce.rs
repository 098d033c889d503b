//! `reproduce`: the paper's tables as one resumable command. Collects (or reuses) each scene's
//! dataset, trains every method on it with one preset, evaluates every (planner, method,
//! scene) closed loop, and writes Table 1 and the planner table as Markdown and CSV beside the
//! paper's numbers, with Wilson 95% intervals, failure phases, plots, the config and each
//! stage's wall time. A finished stage (a dataset, a trained run, an evaluation) is not redone.

use super::eval::{wilson, EvalJob, EvalReport};
use super::Progress;
use dexdiff_policy::Method;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReproduceJob {
    /// Tables, plots, the per-evaluation reports and the config go here.
    pub out: PathBuf,
    /// Datasets are read from (or collected into) DATA/<scene>.
    pub data: PathBuf,
    /// Trained runs go to RUNS/<scene>-<method>.
    pub runs: PathBuf,
    pub scenarios: Vec<String>,
    pub methods: Vec<Method>,
    /// Planners of the planner table; the first one gives Table 1 (the paper's: vlm).
    pub planners: Vec<String>,
    pub planner_checkpoint: Option<PathBuf>,
    pub preset: String,
    /// Training steps of every method (the preset's when None)...
    pub steps: Option<usize>,
    /// ...unless this names the method: the methods' costs per step differ up to ~75× here, so
    /// an equal-compute comparison gives each its own count.
    #[serde(default)]
    pub method_steps: BTreeMap<String, usize>,
    /// Episodes collected per scene when its dataset is missing.
    pub collect_episodes: usize,
    /// Closed-loop episodes per (planner, method, scene).
    pub episodes: usize,
    pub seed: u64,
    pub threads: usize,
    /// Also evaluate (first planner) on each scene's variant beyond the training ranges,
    /// `assets/scenarios/generalization/<scene>.toml`, with the policies trained on the scene.
    #[serde(default)]
    pub generalization: bool,
}

/// The generalization variant of a built-in scene, if one ships.
pub fn generalization_spec(scene: &str) -> Option<PathBuf> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenarios/generalization").join(format!("{scene}.toml"));
    p.is_file().then_some(p)
}

/// The paper's Table 1 (Finetuned-VLM + method): (distance error, success rate) per scene in
/// the order basic, empty, broad, surround; None where the paper prints "-".
pub fn paper_table1(method: Method) -> [(f64, Option<f64>); 4] {
    match method {
        Method::Bc => [(-21.2, None), (-20.6, None), (-17.2, None), (-17.4, None)],
        Method::Dt => [(-9.71, None), (-9.72, None), (-15.6, None), (-17.2, None)],
        Method::Dpc => [(-3.99, Some(0.03)), (-3.67, Some(0.14)), (-4.88, Some(0.14)), (-4.67, Some(0.09))],
        Method::Dpt => [(-3.95, Some(0.31)), (-3.87, Some(0.29)), (-4.80, Some(0.14)), (-4.82, Some(0.17))],
        Method::Gcad => [(-1.93, Some(0.85)), (-1.97, Some(0.80)), (-3.24, Some(0.63)), (-4.27, Some(0.51))],
    }
}

/// The paper's planner table: average success rate of (planner, method).
pub fn paper_planner_table(planner: &str, method: Method) -> Option<f64> {
    match (planner, method) {
        ("heuristic", Method::Bc) => Some(0.0),
        ("heuristic", Method::Dpt) => Some(0.13),
        ("heuristic", Method::Gcad) => Some(0.35),
        ("vlm", Method::Bc) => Some(0.0),
        ("vlm", Method::Dpt) => Some(0.23),
        ("vlm", Method::Gcad) => Some(0.70),
        _ => None,
    }
}

const PAPER_SCENES: [&str; 4] = ["basic", "empty", "broad", "surround"];

#[derive(Debug, Clone, Serialize)]
pub struct StageTime {
    pub stage: String,
    pub what: String,
    pub wall_time_s: f64,
    /// False when an earlier run had finished it (reused).
    pub ran: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct Cell {
    pub planner: String,
    pub method: String,
    pub scenario: String,
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub ci95: (f64, f64),
    pub mean_distance_error: f64,
    /// Steps the evaluated run was trained for (from its checkpoint).
    pub train_steps: Option<usize>,
    /// Failed episodes by the phase that failed.
    pub failures: BTreeMap<String, usize>,
}

impl Cell {
    /// planner,method,scenario,episodes,successes,success_rate,ci_low,ci_high,mean_distance_error
    fn csv(&self) -> String {
        format!(
            "{},{},{},{},{},{:.4},{:.4},{:.4},{:.4}",
            self.planner, self.method, self.scenario, self.episodes, self.successes, self.success_rate, self.ci95.0, self.ci95.1, self.mean_distance_error
        )
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct ReproduceReport {
    pub out: PathBuf,
    pub cells: Vec<Cell>,
    /// The same, on the generalization variants (scenario = the base scene's name).
    pub generalization: Vec<Cell>,
    pub stages: Vec<StageTime>,
    pub files: Vec<PathBuf>,
    /// Table 1's average success rate per method (first planner).
    pub averages: BTreeMap<String, f64>,
}

/// Which phase an unsuccessful episode failed in, from its record (the paper's failure
/// analysis): no plan; the pre-grasp (push or pivot) never brought the gripper to the goal
/// grasp pose; the grasp closed without both fingers on the object; or the lift dropped it.
pub fn failure_phase(e: &dexdiff_sim::EpisodeInfo) -> &'static str {
    if e.plan == "none" {
        "planning (no plan)"
    } else if !(e.pos_error <= 0.03) {
        "pre-grasp (goal pose not reached)"
    } else if !e.both_fingers {
        "grasp (fingers not both on the object)"
    } else {
        "lift (object not held)"
    }
}

/// Forwards only the cancel flag (inner stages run silently under one outer progress bar).
struct CancelOnly<'a>(&'a dyn Progress);
impl Progress for CancelOnly<'_> {
    fn cancelled(&self) -> bool {
        self.0.cancelled()
    }
}

fn timed<T>(stages: &mut Vec<StageTime>, stage: &str, what: String, ran: bool, f: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<T> {
    let t0 = std::time::Instant::now();
    let r = f()?;
    stages.push(StageTime { stage: stage.into(), what, wall_time_s: t0.elapsed().as_secs_f64(), ran });
    Ok(r)
}

fn run_dir(job: &ReproduceJob, scene: &str, m: Method) -> PathBuf {
    job.runs.join(format!("{scene}-{}", m.as_str()))
}

/// The configured number of training steps of a method (the preset's unless overridden).
fn target_steps(job: &ReproduceJob, scene: &str, m: Method) -> anyhow::Result<usize> {
    Ok(super::train::config_for(&train_job(job, scene, m))?.train.steps)
}

fn train_job(job: &ReproduceJob, scene: &str, m: Method) -> super::train::TrainJob {
    super::train::TrainJob {
        method: m,
        data: job.data.join(scene),
        out: run_dir(job, scene, m),
        preset: job.preset.clone(),
        steps: job.method_steps.get(m.as_str()).copied().or(job.steps),
        batch_size: None,
        lr: None,
        checkpoint_every: None,
        seed: job.seed,
        strategy: None,
        resume: true,
        // Trainings run job.threads at a time, one thread each.
        threads: 1,
    }
}

fn trained(job: &ReproduceJob, scene: &str, m: Method) -> bool {
    let ck = run_dir(job, scene, m).join("checkpoint");
    match (dexdiff_policy::checkpoint::load_meta(&ck), target_steps(job, scene, m)) {
        (Ok((_, meta)), Ok(steps)) => meta.step >= steps,
        _ => false,
    }
}

pub fn run(job: &ReproduceJob, progress: &dyn Progress) -> anyhow::Result<ReproduceReport> {
    if job.scenarios.is_empty() || job.methods.is_empty() || job.planners.is_empty() {
        anyhow::bail!("reproduce needs at least one scene, method and planner");
    }
    std::fs::create_dir_all(job.out.join("evals"))?;
    std::fs::write(job.out.join("config.json"), serde_json::to_string_pretty(job)?)?;
    let mut stages = vec![];
    let quiet = CancelOnly(progress);
    // 1. Datasets.
    for scene in &job.scenarios {
        let dir = job.data.join(scene);
        let have = dir.join("meta/info.json").is_file();
        timed(&mut stages, "collect", scene.clone(), !have, || {
            if !have {
                progress.set_message(&format!("collecting {scene}"));
                let cfg = super::collect::CollectConfig {
                    scenario: scene.clone(),
                    episodes: job.collect_episodes,
                    out: dir.clone(),
                    seed: job.seed,
                    threads: job.threads,
                    images: None,
                };
                super::collect::run(&cfg, &quiet)?;
            }
            Ok(())
        })?;
        if progress.cancelled() {
            anyhow::bail!("cancelled");
        }
    }
    // 2. Training, `threads` runs side by side (each on one core: faster than two cores per run).
    let todo: Vec<(String, Method)> = job.scenarios.iter().flat_map(|s| job.methods.iter().map(move |m| (s.clone(), *m))).collect();
    progress.start("train", todo.len() as u64);
    for chunk in todo.chunks(job.threads.max(1)) {
        let results: Vec<anyhow::Result<StageTime>> = std::thread::scope(|sc| {
            let handles: Vec<_> = chunk
                .iter()
                .map(|(scene, m)| {
                    let quiet = &quiet;
                    sc.spawn(move || -> anyhow::Result<StageTime> {
                        let t0 = std::time::Instant::now();
                        let done = trained(job, scene, *m);
                        if !done {
                            super::train::run(&train_job(job, scene, *m), quiet)?;
                        }
                        Ok(StageTime { stage: "train".into(), what: format!("{scene} {}", m.as_str()), wall_time_s: t0.elapsed().as_secs_f64(), ran: !done })
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("a training thread panicked")))).collect()
        });
        for r in results {
            stages.push(r?);
            progress.advance(1);
        }
        if progress.cancelled() {
            anyhow::bail!("cancelled");
        }
    }
    progress.finish();
    // 3. Closed-loop evaluations, then (optionally) the generalization variants.
    let evals: Vec<(String, Method, String)> =
        job.planners.iter().flat_map(|p| job.scenarios.iter().flat_map(move |s| job.methods.iter().map(move |m| (p.clone(), *m, s.clone())))).collect();
    let cells = evaluate(job, &evals, false, &mut stages, progress)?;
    let generalization = if job.generalization {
        let evals: Vec<_> = job
            .scenarios
            .iter()
            .filter(|s| generalization_spec(s).is_some())
            .flat_map(|s| job.methods.iter().map(move |m| (job.planners[0].clone(), *m, s.clone())))
            .collect();
        evaluate(job, &evals, true, &mut stages, progress)?
    } else {
        vec![]
    };
    // 4. Tables and plots.
    let mut files = write_tables(job, &cells, &stages)?;
    if !generalization.is_empty() {
        files.extend(write_generalization(job, &cells, &generalization)?);
    }
    let first = &job.planners[0];
    let averages = job
        .methods
        .iter()
        .map(|m| {
            let c: Vec<&Cell> = cells.iter().filter(|c| c.planner == *first && c.method == m.as_str()).collect();
            (m.as_str().to_string(), c.iter().map(|c| c.success_rate).sum::<f64>() / c.len().max(1) as f64)
        })
        .collect();
    Ok(ReproduceReport { out: job.out.clone(), cells, generalization, stages, files, averages })
}

/// Runs (or reuses) the closed-loop evaluations of (planner, method, scene); on the scene's
/// generalization variant when `ood`.
fn evaluate(
    job: &ReproduceJob,
    evals: &[(String, Method, String)],
    ood: bool,
    stages: &mut Vec<StageTime>,
    progress: &dyn Progress,
) -> anyhow::Result<Vec<Cell>> {
    let quiet = CancelOnly(progress);
    let tag = if ood { "-ood" } else { "" };
    progress.start(if ood { "eval (generalization)" } else { "eval" }, evals.len() as u64);
    let mut cells = vec![];
    for (planner, m, scene) in evals {
        let file = job.out.join("evals").join(format!("{planner}-{}-{scene}{tag}.json", m.as_str()));
        let have = file.is_file();
        let scenario = if ood { generalization_spec(scene).expect("only scenes with a variant").display().to_string() } else { scene.clone() };
        let report: EvalReport = timed(stages, "eval", format!("{planner} {} {scene}{tag}", m.as_str()), !have, || {
            if have {
                return Ok(serde_json::from_str(&std::fs::read_to_string(&file)?)?);
            }
            let e = EvalJob {
                scenario: scenario.clone(),
                checkpoint: super::eval::checkpoint_dir(run_dir(job, scene, *m)),
                episodes: job.episodes,
                seed: job.seed,
                threads: job.threads,
                plan: None,
                shard: (0, 1),
                sampler: None,
                out: Some(file.clone()),
                planner: planner.clone(),
                planner_checkpoint: job.planner_checkpoint.clone(),
            };
            super::eval::run(&e, &quiet)
        })?;
        let mut failures = BTreeMap::new();
        for e in report.episodes.iter().filter(|e| !e.success) {
            *failures.entry(failure_phase(e).to_string()).or_insert(0) += 1;
        }
        cells.push(Cell {
            planner: planner.clone(),
            method: m.as_str().into(),
            scenario: scene.clone(),
            episodes: report.episodes.len(),
            successes: report.successes,
            success_rate: report.success_rate,
            ci95: report.ci95,
            mean_distance_error: report.mean_distance_error,
            train_steps: dexdiff_policy::checkpoint::load_meta(&run_dir(job, scene, *m).join("checkpoint")).ok().map(|(_, meta)| meta.step),
            failures,
        });
        progress.advance(1);
        if progress.cancelled() {
            anyhow::bail!("cancelled");
        }
    }
    progress.finish();
    Ok(cells)
}

fn write_generalization(job: &ReproduceJob, cells: &[Cell], ood: &[Cell]) -> anyhow::Result<Vec<PathBuf>> {
    let first = &job.planners[0];
    let mut md = format!("# Generalization: the policies on each scene's variant beyond the training ranges ({first} planner)

`assets/scenarios/generalization/<scene>.toml`: object position ±0.05 m (training ±0.03), yaw ±20° (±10°), size ×0.85–1.15, mass ×0.7–1.5, friction ×0.7–1.3, gripper start ±0.05 m (±0.03). {} episodes per cell.

| method | scene | SR (Wilson 95%) | in distribution | D | D in distribution |\n|---|---|---|---|---|---|\n", job.episodes);
    let mut csv = String::from("planner,method,scenario,episodes,successes,success_rate,ci_low,ci_high,mean_distance_error,in_distribution_success_rate\n");
    for c in ood {
        let base = cells.iter().find(|b| b.planner == c.planner && b.method == c.method && b.scenario == c.scenario);
        writeln!(
            md,
            "| {} | {} | {} {} | {} | {:.3} | {} |",
            c.method,
            c.scenario,
            pct(c.success_rate),
            ci(c.ci95),
            base.map(|b| pct(b.success_rate)).unwrap_or_else(|| "-".into()),
            c.mean_distance_error,
            base.map(|b| format!("{:.3}", b.mean_distance_error)).unwrap_or_else(|| "-".into())
        )?;
        writeln!(csv, "{},{}", c.csv(), base.map(|b| format!("{:.4}", b.success_rate)).unwrap_or_default())?;
    }
    let files = vec![job.out.join("generalization.md"), job.out.join("generalization.csv")];
    std::fs::write(&files[0], md)?;
    std::fs::write(&files[1], csv)?;
    Ok(files)
}

fn pct(x: f64) -> String {
    format!("{:.2}", x)
}

fn ci(c: (f64, f64)) -> String {
    format!("[{:.2}, {:.2}]", c.0, c.1)
}

/// Pooled success over the cells (the same number of episodes each) with its Wilson interval.
fn pooled(cells: &[&Cell]) -> (usize, usize, f64, (f64, f64)) {
    let k: usize = cells.iter().map(|c| c.successes).sum();
    let n: usize = cells.iter().map(|c| c.episodes).sum();
    (k, n, k as f64 / n.max(1) as f64, wilson(k, n))
}

fn write_tables(job: &ReproduceJob, cells: &[Cell], stages: &[StageTime]) -> anyhow::Result<Vec<PathBuf>> {
    let cell = |p: &str, m: Method, s: &str| cells.iter().find(|c| c.planner == p && c.method == m.as_str() && c.scenario == s);
    let first = job.planners[0].as_str();
    let mut md = String::new();
    let mut csv = String::from(
        "planner,method,scenario,episodes,successes,success_rate,ci_low,ci_high,mean_distance_error,paper_success_rate,paper_distance_error,train_steps\n",
    );
    writeln!(md, "# Table 1: closed-loop success with the {first} planner\n")?;
    writeln!(md, "{} episodes per cell, seed {}, preset `{}`. Success rate (SR) with its Wilson 95% interval; D = 25·ΔT + 4·ΔR (ΔT m, ΔR rad) between the gripper and the goal grasp pose at the end of the horizon, the paper's α₁ = 25, α₂ = 4 (the paper prints it negated, as a reward). Paper numbers in parentheses.\n", job.episodes, job.seed, job.preset)?;
    let mut header = String::from("| method |");
    let mut rule = String::from("|---|");
    for s in &job.scenarios {
        write!(header, " {s} SR | {s} D |")?;
        rule.push_str("---|---|");
    }
    header.push_str(" average SR |");
    rule.push_str("---|");
    writeln!(md, "{header}\n{rule}")?;
    for &m in &job.methods {
        let paper = paper_table1(m);
        let mut row = format!("| {} |", m.as_str());
        let mut mine = vec![];
        for s in &job.scenarios {
            let pi = PAPER_SCENES.iter().position(|p| p == s);
            match cell(first, m, s) {
                Some(c) => {
                    mine.push(c);
                    let p_sr =
                        pi.and_then(|i| paper[i].1).map(|v| format!(" ({v:.2})")).unwrap_or_else(|| if pi.is_some() { " (-)".into() } else { String::new() });
                    let p_d = pi.map(|i| format!(" ({:.2})", paper[i].0)).unwrap_or_default();
                    write!(row, " {} {}{} | {:.3}{} |", pct(c.success_rate), ci(c.ci95), p_sr, c.mean_distance_error, p_d)?;
                    writeln!(
                        csv,
                        "{},{},{},{}",
                        c.csv(),
                        pi.and_then(|i| paper[i].1).map(|v| v.to_string()).unwrap_or_default(),
                        pi.map(|i| paper[i].0.to_string()).unwrap_or_default(),
                        c.train_steps.map(|v| v.to_string()).unwrap_or_default()
                    )?;
                }
                None => write!(row, " - | - |")?,
            }
        }
        let (k, n, p, w) = pooled(&mine);
        let paper_avg: Vec<f64> = paper.iter().filter_map(|x| x.1).collect();
        let pa = if paper_avg.len() == 4 { format!(" ({:.2})", paper_avg.iter().sum::<f64>() / 4.0) } else { " (-)".into() };
        writeln!(row, " {} {} {k}/{n}{pa} |", pct(p), ci(w))?;
        md.push_str(&row);
    }
    // Training budget of each evaluated run.
    writeln!(md, "\n## Training steps of each run\n")?;
    writeln!(md, "| method | {} |\n|---|{}", job.scenarios.join(" | "), "---|".repeat(job.scenarios.len()))?;
    for &m in &job.methods {
        let steps: Vec<String> =
            job.scenarios.iter().map(|s| cell(first, m, s).and_then(|c| c.train_steps).map(|v| v.to_string()).unwrap_or_else(|| "-".into())).collect();
        writeln!(md, "| {} | {} |", m.as_str(), steps.join(" | "))?;
    }
    // Failure phases.
    writeln!(md, "\n## Where the failures happened ({first} planner, all scenes)\n")?;
    let phases: std::collections::BTreeSet<String> = cells.iter().flat_map(|c| c.failures.keys().cloned()).collect();
    writeln!(md, "| method | {} |", phases.iter().cloned().collect::<Vec<_>>().join(" | "))?;
    writeln!(md, "|---|{}", "---|".repeat(phases.len()))?;
    for &m in &job.methods {
        let counts: Vec<String> = phases
            .iter()
            .map(|ph| {
                cells
                    .iter()
                    .filter(|c| c.planner == first && c.method == m.as_str())
                    .map(|c| c.failures.get(ph).copied().unwrap_or(0))
                    .sum::<usize>()
                    .to_string()
            })
            .collect();
        writeln!(md, "| {} | {} |", m.as_str(), counts.join(" | "))?;
    }
    // The planner table.
    let mut pmd =
        String::from("# Planner table: average success over the scenes\n\n| planner | method | SR (pooled, Wilson 95%) | paper |\n|---|---|---|---|\n");
    let mut pcsv = String::from("planner,method,successes,episodes,success_rate,ci_low,ci_high,paper\n");
    for p in &job.planners {
        for &m in &job.methods {
            let c: Vec<&Cell> = cells.iter().filter(|c| c.planner == *p && c.method == m.as_str()).collect();
            let (k, n, r, w) = pooled(&c);
            let paper = paper_planner_table(p, m).map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
            writeln!(pmd, "| {p} | {} | {} {} ({k}/{n}) | {paper} |", m.as_str(), pct(r), ci(w))?;
            writeln!(pcsv, "{p},{},{k},{n},{r:.4},{:.4},{:.4},{}", m.as_str(), w.0, w.1, paper_planner_table(p, m).map(|v| v.to_string()).unwrap_or_default())?;
        }
    }
    // Stage times.
    let mut smd = String::from("# Wall time of each stage\n\n| stage | what | s | ran |\n|---|---|---|---|\n");
    for s in stages {
        writeln!(smd, "| {} | {} | {:.1} | {} |", s.stage, s.what, s.wall_time_s, if s.ran { "yes" } else { "reused" })?;
    }
    let out = &job.out;
    let files = vec![
        out.join("table1.md"),
        out.join("table1.csv"),
        out.join("planners.md"),
        out.join("planners.csv"),
        out.join("stages.md"),
        out.join("success.png"),
        out.join("distance.png"),
    ];
    std::fs::write(&files[0], md)?;
    std::fs::write(&files[1], csv)?;
    std::fs::write(&files[2], pmd)?;
    std::fs::write(&files[3], pcsv)?;
    std::fs::write(&files[4], smd)?;
    let series = |f: &dyn Fn(&Cell) -> f64| -> Vec<(String, Vec<f64>)> {
        job.methods.iter().map(|m| (m.as_str().to_string(), job.scenarios.iter().map(|s| cell(first, *m, s).map(f).unwrap_or(0.0)).collect())).collect()
    };
    super::plots::bar_chart(&files[5], &format!("success rate ({first} planner)"), &job.scenarios, &series(&|c| c.success_rate), Some(1.0))?;
    super::plots::bar_chart(
        &files[6],
        &format!("distance error D = 25·ΔT + 4·ΔR ({first} planner)"),
        &job.scenarios,
        &series(&|c| if c.mean_distance_error.is_finite() { c.mean_distance_error } else { 0.0 }),
        None,
    )?;
    Ok(files)
}

pub fn summary(r: &ReproduceReport) -> String {
    let avg: Vec<String> = r.averages.iter().map(|(m, v)| format!("{m} {v:.2}")).collect();
    format!("reproduce: {} evaluations; average success with the first planner: {}; tables in {}", r.cells.len(), avg.join(", "), r.out.display())
}
