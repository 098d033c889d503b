//! Jobs: plain functions (config in, report out, progress to a sink) shared by the headless
//! CLI and the GUI's worker threads. [`JobSpec`] names every long job with its config, so
//! both faces start them the same way and get the same [`JobOutput`].

pub mod bench;
pub mod collect;
pub mod corpus;
pub mod dataset;
pub mod dispatch;
pub mod eval;
pub mod expert;
pub mod planner;
pub mod plots;
pub mod reproduce;
pub mod scenes;
pub mod sim;
pub mod train;

use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A long-running job and its config: what the CLI parses and the GUI's forms build.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "job", rename_all = "lowercase")]
pub enum JobSpec {
    Sim(sim::SimConfig),
    Expert(expert::ExpertJob),
    Collect(collect::CollectConfig),
    Train(train::TrainJob),
    Eval(eval::EvalJob),
    #[serde(rename = "corpus-import")]
    CorpusImport(corpus::ImportJob),
    #[serde(rename = "corpus-export")]
    CorpusExport(corpus::ExportJob),
    #[serde(rename = "corpus-render")]
    CorpusRender(corpus::RenderJob),
    #[serde(rename = "eval-planner")]
    EvalPlanner(planner::EvalPlannerJob),
    #[serde(rename = "train-planner")]
    TrainPlanner(planner::TrainPlannerJob),
    #[serde(rename = "finetune-planner")]
    FinetunePlanner(planner::FinetunePlannerJob),
    Reproduce(reproduce::ReproduceJob),
}

/// What a finished job reports: one line for people, the full report as JSON, and the
/// files and folders it wrote.
#[derive(Debug, Clone, Serialize)]
pub struct JobOutput {
    pub summary: String,
    /// Further lines worth showing under the summary (e.g. failed seeds).
    pub details: Vec<String>,
    pub report: serde_json::Value,
    pub outputs: Vec<PathBuf>,
}

impl JobSpec {
    pub fn name(&self) -> &'static str {
        match self {
            JobSpec::Sim(_) => "sim",
            JobSpec::Expert(_) => "expert",
            JobSpec::Collect(_) => "collect",
            JobSpec::Train(_) => "train",
            JobSpec::Eval(_) => "eval",
            JobSpec::CorpusImport(_) => "corpus import",
            JobSpec::CorpusExport(_) => "corpus export",
            JobSpec::CorpusRender(_) => "corpus render",
            JobSpec::EvalPlanner(_) => "eval-planner",
            JobSpec::TrainPlanner(_) => "train-planner",
            JobSpec::FinetunePlanner(_) => "finetune-planner",
            JobSpec::Reproduce(_) => "reproduce",
        }
    }

    /// A short description of the job's subject for lists ("train gcad → runs/x").
    pub fn title(&self) -> String {
        match self {
            JobSpec::Sim(c) => format!("sim {} seed {} ({:?})", c.scenario, c.seed, c.policy),
            JobSpec::Expert(j) => format!("expert {} × {} seeds", j.scenario, j.seeds),
            JobSpec::Collect(c) => format!("collect {} × {} → {}", c.scenario, c.episodes, c.out.display()),
            JobSpec::Train(t) => format!("train {} on {} → {}", t.method.as_str(), t.data.display(), t.out.display()),
            JobSpec::Eval(e) => format!("eval {} on {} × {}", e.checkpoint.display(), e.scenario, e.episodes),
            JobSpec::CorpusImport(j) => format!("import {} path(s) into {}", j.paths.len(), j.corpus.display()),
            JobSpec::CorpusExport(j) => format!("export {} as {:?} → {}", j.corpus.display(), j.format, j.out.display()),
            JobSpec::CorpusRender(j) => format!("render {} scene images → {}", j.n, j.out.display()),
            JobSpec::EvalPlanner(j) => format!("eval-planner {} on {}", j.planner, j.corpus.display()),
            JobSpec::TrainPlanner(j) => format!("train-planner {} on {} corpus(es) → {}", j.preset, j.corpora.len(), j.out.display()),
            JobSpec::FinetunePlanner(j) => format!("finetune-planner LoRA r{} on {} corpus(es) → {}", j.options.lora.rank, j.corpora.len(), j.out.display()),
            JobSpec::Reproduce(j) => {
                format!("reproduce {} scenes × {} methods × {} planners → {}", j.scenarios.len(), j.methods.len(), j.planners.len(), j.out.display())
            }
        }
    }

    pub fn run(&self, progress: &dyn Progress) -> anyhow::Result<JobOutput> {
        fn out<R: Serialize>(summary: String, details: Vec<String>, r: &R, outputs: Vec<PathBuf>) -> anyhow::Result<JobOutput> {
            Ok(JobOutput { summary, details, report: serde_json::to_value(r)?, outputs })
        }
        match self {
            JobSpec::Sim(c) => {
                let r = sim::run(c, progress)?;
                let files = r.render.iter().flat_map(|p| [p.clone(), p.with_extension("config.json")]).collect();
                out(r.summary(), vec![], &r, files)
            }
            JobSpec::Expert(j) => {
                let r = expert::run(j, progress)?;
                let details = r.failures.iter().map(|(phase, seeds)| format!("failed in {phase}: seeds {seeds:?}")).collect();
                out(r.summary(), details, &r, vec![])
            }
            JobSpec::Collect(c) => {
                let r = collect::run(c, progress)?;
                out(r.summary(), vec![], &r, vec![r.out.clone()])
            }
            JobSpec::Train(t) => {
                let r = train::run(t, progress)?;
                out(train::summary(&r), vec![], &r, vec![t.out.clone()])
            }
            JobSpec::Eval(e) => {
                let r = eval::run(e, progress)?;
                let files = e.out.iter().flat_map(|p| [p.clone(), p.with_extension("config.json")]).collect();
                out(eval::summary(&r), vec![], &r, files)
            }
            JobSpec::CorpusImport(j) => {
                let r = corpus::import(j, progress)?;
                let details = r.skipped.iter().map(|(p, why)| format!("skipped {}: {why}", p.display())).collect();
                out(
                    format!("imported {} images into {} ({} duplicates, {} skipped)", r.added, j.corpus.display(), r.duplicates, r.skipped.len()),
                    details,
                    &r,
                    vec![j.corpus.clone()],
                )
            }
            JobSpec::CorpusExport(j) => {
                let r = corpus::run_export(j, progress)?;
                out(corpus::export_summary(j, &r), vec![], &r, r.files.clone())
            }
            JobSpec::CorpusRender(j) => {
                let r = corpus::render(j, progress)?;
                let s = format!(
                    "rendered {} images into {} and imported {} as oracle-labelled drafts ({} duplicates, {} skipped) in {:.1} s ({:.1} images/s)",
                    r.rendered,
                    r.out.display(),
                    r.import.added,
                    r.import.duplicates,
                    r.import.skipped.len(),
                    r.wall_time_s,
                    r.images_per_s
                );
                out(s, vec![], &r, vec![j.out.clone()])
            }
            JobSpec::EvalPlanner(j) => {
                let r = planner::eval_planner(j, progress)?;
                out(planner::summary(&r), vec![], &r, j.out.iter().cloned().collect())
            }
            JobSpec::TrainPlanner(j) => {
                let r = planner::train_planner(j, progress)?;
                out(planner::train_summary("train-planner", &r), vec![], &r, vec![j.out.clone()])
            }
            JobSpec::FinetunePlanner(j) => {
                let r = planner::finetune_planner(j, progress)?;
                out(planner::train_summary("finetune-planner", &r), vec![], &r, vec![j.out.clone()])
            }
            JobSpec::Reproduce(j) => {
                let r = reproduce::run(j, progress)?;
                let details = r.stages.iter().filter(|s| s.ran).map(|s| format!("{} {}: {:.1} s", s.stage, s.what, s.wall_time_s)).collect();
                out(reproduce::summary(&r), details, &r, r.files.clone())
            }
        }
    }
}

/// Where a job reports progress; it can also ask whether it was cancelled.
pub trait Progress: Send + Sync {
    fn start(&self, _what: &str, _total: u64) {}
    fn advance(&self, _n: u64) {}
    fn set_message(&self, _msg: &str) {}
    fn finish(&self) {}
    fn cancelled(&self) -> bool {
        false
    }
}

/// A sink that ignores progress (tests, JSON output).
pub struct Silent;
impl Progress for Silent {}

/// A terminal progress bar (indicatif), cancelled by Ctrl-C.
pub struct TerminalProgress {
    bar: std::sync::Mutex<Option<indicatif::ProgressBar>>,
    cancel: Arc<AtomicBool>,
}

impl TerminalProgress {
    pub fn new(cancel: Arc<AtomicBool>) -> Self {
        Self { bar: std::sync::Mutex::new(None), cancel }
    }
}

impl Progress for TerminalProgress {
    fn start(&self, what: &str, total: u64) {
        let bar = indicatif::ProgressBar::new(total);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{prefix:>12} [{bar:40}] {pos}/{len} {msg} ({elapsed}, eta {eta})").unwrap().progress_chars("=> "),
        );
        bar.set_prefix(what.to_string());
        *self.bar.lock().unwrap() = Some(bar);
    }
    fn advance(&self, n: u64) {
        if let Some(b) = &*self.bar.lock().unwrap() {
            b.inc(n);
        }
    }
    fn set_message(&self, msg: &str) {
        if let Some(b) = &*self.bar.lock().unwrap() {
            b.set_message(msg.to_string());
        }
    }
    fn finish(&self) {
        if let Some(b) = self.bar.lock().unwrap().take() {
            b.finish_and_clear();
        }
    }
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
}

/// Runs `work(state, i)` for i in 0..n on `threads` workers, each with its own state from
/// `init` (an Env, a renderer). Results come back in index order, so the output does not
/// depend on the thread count. Stops early (Err) when the progress sink is cancelled.
pub fn parallel_map<S, T, E>(
    n: usize,
    threads: usize,
    progress: &dyn Progress,
    init: impl Fn() -> Result<S, E> + Sync,
    work: impl Fn(&mut S, usize) -> Result<T, E> + Sync,
) -> anyhow::Result<Vec<T>>
where
    T: Send,
    E: std::fmt::Display + Send,
{
    use std::sync::atomic::AtomicUsize;
    let next = AtomicUsize::new(0);
    let threads = threads.max(1).min(n.max(1));
    let (tx, rx) = std::sync::mpsc::channel::<(usize, Result<T, String>)>();
    std::thread::scope(|scope| {
        for _ in 0..threads {
            let tx = tx.clone();
            let (next, init, work) = (&next, &init, &work);
            scope.spawn(move || {
                let mut state = match init() {
                    Ok(s) => s,
                    Err(e) => {
                        let _ = tx.send((usize::MAX, Err(e.to_string())));
                        return;
                    }
                };
                loop {
                    if progress.cancelled() {
                        return;
                    }
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= n {
                        return;
                    }
                    let r = work(&mut state, i).map_err(|e| e.to_string());
                    let failed = r.is_err();
                    let _ = tx.send((i, r));
                    if failed {
                        return;
                    }
                }
            });
        }
        drop(tx);
        let mut out: Vec<Option<T>> = (0..n).map(|_| None).collect();
        let mut first_err = None;
        for (i, r) in rx {
            match r {
                Ok(v) => {
                    out[i] = Some(v);
                    progress.advance(1);
                }
                Err(e) => {
                    first_err.get_or_insert(if i == usize::MAX { e } else { format!("item {i}: {e}") });
                }
            }
        }
        if let Some(e) = first_err {
            anyhow::bail!(e);
        }
        if progress.cancelled() {
            anyhow::bail!("cancelled");
        }
        Ok(out.into_iter().map(|v| v.expect("every item ran")).collect())
    })
}

/// Threads to use by default: the machine's cores.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}
