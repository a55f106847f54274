//! Background work of the viewer (exports, opening a model): a thread with a progress count
//! the UI reads each frame, and one result, so that the UI never waits for it.

use std::sync::mpsc::{Receiver, TryRecvError, channel};
use std::sync::{Arc, Mutex};

use crate::Result;

/// Progress of a task: steps done of a total (0 when not known yet).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Progress {
    pub done: usize,
    pub total: usize,
}

impl Progress {
    /// Fraction done, 0–1 (0 while the total is unknown).
    pub fn fraction(self) -> f32 {
        if self.total == 0 {
            0.0
        } else {
            (self.done as f32 / self.total as f32).min(1.0)
        }
    }
}

/// A report of progress from inside a task: `(done, total)`.
pub type ProgressFn<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// A thread doing one piece of work, producing a `T`.
pub struct Task<T> {
    /// What it does, for the status line ("exporting the PNG sequence").
    pub label: String,
    progress: Arc<Mutex<Progress>>,
    result: Receiver<Result<T>>,
}

impl<T: Send + 'static> Task<T> {
    /// Run `job` on its own thread; `wake` is called on each progress report and at the end.
    pub fn spawn(
        label: impl Into<String>,
        wake: impl Fn() + Send + Sync + 'static,
        job: impl FnOnce(ProgressFn) -> Result<T> + Send + 'static,
    ) -> Task<T> {
        let progress = Arc::new(Mutex::new(Progress::default()));
        let (sender, result) = channel();
        let shared = progress.clone();
        let label = label.into();
        let spawned = std::thread::Builder::new()
            .name(format!("kneesim {label}"))
            .spawn(move || {
                let report = |done, total| {
                    if let Ok(mut p) = shared.lock() {
                        *p = Progress { done, total };
                    }
                    wake();
                };
                let outcome = job(&report);
                let _ = sender.send(outcome);
                wake();
            });
        if let Err(e) = spawned {
            let (sender, failed) = channel();
            let _ = sender.send(Err(crate::Error::invalid(format!(
                "could not start a thread for {label}: {e}"
            ))));
            return Task {
                label,
                progress,
                result: failed,
            };
        }
        Task {
            label,
            progress,
            result,
        }
    }

    /// The progress reported so far.
    pub fn progress(&self) -> Progress {
        self.progress.lock().map(|p| *p).unwrap_or_default()
    }

    /// The result once the task has ended, without waiting.
    pub fn poll(&self) -> Option<Result<T>> {
        match self.result.try_recv() {
            Ok(result) => Some(result),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => Some(Err(crate::Error::invalid(format!(
                "{}: the task ended without a result",
                self.label
            )))),
        }
    }
}

impl<T> std::fmt::Debug for Task<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Task")
            .field("label", &self.label)
            .finish_non_exhaustive()
    }
}
