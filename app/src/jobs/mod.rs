//! Jobs: plain functions (config in, report out, progress to a sink) shared by the headless
//! CLI and, later, the GUI's worker threads.

pub mod bench;
pub mod scenes;
pub mod sim;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Where a job reports progress; it can also ask whether it was cancelled.
pub trait Progress: Send + Sync {
    fn start(&self, _what: &str, _total: u64) {}
    fn advance(&self, _n: u64) {}
    fn message(&self, _msg: &str) {}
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
            indicatif::ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} ({elapsed}, eta {eta})")
                .unwrap()
                .progress_chars("=> "),
        );
        bar.set_message(what.to_string());
        *self.bar.lock().unwrap() = Some(bar);
    }
    fn advance(&self, n: u64) {
        if let Some(b) = &*self.bar.lock().unwrap() {
            b.inc(n);
        }
    }
    fn message(&self, msg: &str) {
        match &*self.bar.lock().unwrap() {
            Some(b) => b.println(msg),
            None => eprintln!("{msg}"),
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
