//! Background jobs for the GUI: each [`JobSpec`] runs on its own worker thread with a
//! progress sink the UI reads every frame; it can be cancelled and keeps its log.

use crate::jobs::{JobOutput, JobSpec, Progress};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, PartialEq)]
pub enum JobState {
    Running,
    Done,
    Failed(String),
    Cancelled,
}

#[derive(Debug, Default, Clone)]
pub struct ProgressState {
    pub what: String,
    pub total: u64,
    pub pos: u64,
    pub message: String,
}

impl ProgressState {
    pub fn fraction(&self) -> f32 {
        if self.total == 0 {
            0.0
        } else {
            (self.pos as f32 / self.total as f32).min(1.0)
        }
    }
}

/// What the worker and the UI share.
pub struct JobShared {
    pub progress: Mutex<ProgressState>,
    pub log: Mutex<Vec<String>>,
    pub cancel: AtomicBool,
    pub result: Mutex<Option<Result<JobOutput, String>>>,
    repaint: Box<dyn Fn() + Send + Sync>,
    started: Instant,
}

impl JobShared {
    fn log_line(&self, line: String) {
        let t = self.started.elapsed().as_secs_f64();
        self.log.lock().unwrap().push(format!("[{t:7.1} s] {line}"));
    }
}

/// The progress sink a GUI job reports to.
struct GuiProgress(Arc<JobShared>);

impl Progress for GuiProgress {
    fn start(&self, what: &str, total: u64) {
        *self.0.progress.lock().unwrap() = ProgressState { what: what.to_string(), total, pos: 0, message: String::new() };
        self.0.log_line(format!("{what}: {total} to do"));
        (self.0.repaint)();
    }
    fn advance(&self, n: u64) {
        self.0.progress.lock().unwrap().pos += n;
        (self.0.repaint)();
    }
    fn set_message(&self, msg: &str) {
        self.0.progress.lock().unwrap().message = msg.to_string();
    }
    fn finish(&self) {
        let p = self.0.progress.lock().unwrap().clone();
        self.0.log_line(format!("{}: {}/{} done {}", p.what, p.pos, p.total, p.message));
    }
    fn cancelled(&self) -> bool {
        self.0.cancel.load(Ordering::Relaxed)
    }
}

/// One job the GUI started.
pub struct JobEntry {
    pub id: usize,
    pub spec: JobSpec,
    pub shared: Arc<JobShared>,
    pub started: Instant,
    pub finished: Option<Duration>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl JobEntry {
    pub fn state(&self) -> JobState {
        match &*self.shared.result.lock().unwrap() {
            None => JobState::Running,
            Some(Ok(_)) => JobState::Done,
            Some(Err(e)) if e == "cancelled" || e.starts_with("cancelled") => JobState::Cancelled,
            Some(Err(e)) => JobState::Failed(e.clone()),
        }
    }
    pub fn output(&self) -> Option<JobOutput> {
        self.shared.result.lock().unwrap().as_ref().and_then(|r| r.as_ref().ok().cloned())
    }
    pub fn cancel(&self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
    }
    pub fn elapsed(&self) -> Duration {
        self.finished.unwrap_or_else(|| self.started.elapsed())
    }
}

/// All jobs of this session, newest last.
#[derive(Default)]
pub struct JobRunner {
    pub jobs: Vec<JobEntry>,
    next_id: usize,
}

impl JobRunner {
    /// Starts `spec` on a worker thread; `repaint` wakes the UI when something changed.
    pub fn start(&mut self, spec: JobSpec, repaint: impl Fn() + Send + Sync + 'static) -> usize {
        let id = self.next_id;
        self.next_id += 1;
        let shared = Arc::new(JobShared {
            progress: Mutex::new(ProgressState::default()),
            log: Mutex::new(Vec::new()),
            cancel: AtomicBool::new(false),
            result: Mutex::new(None),
            repaint: Box::new(repaint),
            started: Instant::now(),
        });
        shared.log_line(format!("config: {}", serde_json::to_string(&spec).unwrap_or_default()));
        let (s, job) = (shared.clone(), spec.clone());
        let thread = std::thread::Builder::new()
            .name(format!("job-{id}-{}", spec.name()))
            .spawn(move || {
                let progress = GuiProgress(s.clone());
                // A panic inside a job is reported as its failure, never takes the studio down.
                let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job.run(&progress)))
                    .unwrap_or_else(|p| Err(anyhow::anyhow!("the job panicked: {}", panic_text(&p))));
                let r = r.map_err(|e| format!("{e:#}"));
                match &r {
                    Ok(out) => {
                        s.log_line(out.summary.clone());
                        for d in &out.details {
                            s.log_line(d.clone());
                        }
                        for o in &out.outputs {
                            s.log_line(format!("wrote {}", o.display()));
                        }
                    }
                    Err(e) => s.log_line(format!("error: {e}")),
                }
                *s.result.lock().unwrap() = Some(r);
                (s.repaint)();
            })
            .expect("spawn a job thread");
        self.jobs.push(JobEntry { id, spec, shared, started: Instant::now(), finished: None, thread: Some(thread) });
        id
    }

    /// Joins finished threads and stamps their durations; call once per frame.
    pub fn poll(&mut self) {
        for j in &mut self.jobs {
            if j.finished.is_none() && j.shared.result.lock().unwrap().is_some() {
                j.finished = Some(j.started.elapsed());
                if let Some(t) = j.thread.take() {
                    let _ = t.join();
                }
            }
        }
    }

    pub fn running(&self) -> usize {
        self.jobs.iter().filter(|j| j.state() == JobState::Running).count()
    }

    pub fn get(&self, id: usize) -> Option<&JobEntry> {
        self.jobs.iter().find(|j| j.id == id)
    }

    /// Asks every running job to stop and waits for them (on exit).
    pub fn cancel_all_and_wait(&mut self) {
        for j in &self.jobs {
            j.cancel();
        }
        for j in &mut self.jobs {
            if let Some(t) = j.thread.take() {
                let _ = t.join();
            }
        }
    }
}

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_else(|| "unknown panic".into())
}
