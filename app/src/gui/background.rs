//! One piece of panel work at a time off the UI thread (a planner answer, a preview rollout),
//! and its result once done: the panel starts it, shows a spinner while it runs, and takes the
//! result in a later frame.

use std::sync::{Arc, Mutex};

enum State<T> {
    Idle,
    Running,
    Done(T),
}

pub struct Background<T>(Arc<Mutex<State<T>>>);

impl<T> Default for Background<T> {
    fn default() -> Self {
        Self(Arc::new(Mutex::new(State::Idle)))
    }
}

impl<T: Send + 'static> Background<T> {
    /// Runs `work` on a new thread and repaints when it is done (a result not yet taken is
    /// dropped).
    pub fn start(&self, ctx: &egui::Context, work: impl FnOnce() -> T + Send + 'static) {
        *self.0.lock().unwrap() = State::Running;
        let (slot, ctx) = (self.0.clone(), ctx.clone());
        std::thread::spawn(move || {
            let r = work();
            *slot.lock().unwrap() = State::Done(r);
            ctx.request_repaint();
        });
    }

    pub fn running(&self) -> bool {
        matches!(*self.0.lock().unwrap(), State::Running)
    }

    /// The result, once, when the work is done.
    pub fn take(&self) -> Option<T> {
        let mut s = self.0.lock().unwrap();
        if !matches!(*s, State::Done(_)) {
            return None;
        }
        match std::mem::replace(&mut *s, State::Idle) {
            State::Done(r) => Some(r),
            _ => unreachable!(),
        }
    }
}
