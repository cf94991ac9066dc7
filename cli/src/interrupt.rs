//! `egtqc train` stopped by SIGINT or SIGTERM (Ctrl-C, `kill`, a batch system's preemption):
//! the run ends at its next episode end with a checkpoint, as a periodic one, so
//! `egtqc train --resume` continues it bit for bit instead of from the last periodic
//! checkpoint. Learning is not changed by it: a checkpoint only reads the run's state.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use egtqc_core::checkpoint::SaveHook;
use egtqc_core::metrics::EvalRecord;
use egtqc_core::trainer::{RoundInfo, TrainCallback, TrainSummary};
use signal_hook::consts::{SIGINT, SIGTERM};

/// A callback that passes everything on to `inner` and asks the run to stop once SIGINT or
/// SIGTERM came.
pub struct StopOnSignal<'a> {
    inner: &'a mut dyn TrainCallback,
    signalled: Arc<AtomicBool>,
}

impl<'a> StopOnSignal<'a> {
    /// `inner`, with SIGINT and SIGTERM turned into a request to stop (for this process,
    /// from now on).
    ///
    /// # Errors
    /// The handlers cannot be installed.
    pub fn install(inner: &'a mut dyn TrainCallback) -> std::io::Result<Self> {
        let signalled = Arc::new(AtomicBool::new(false));
        for signal in [SIGINT, SIGTERM] {
            signal_hook::flag::register(signal, Arc::clone(&signalled))?;
        }
        Ok(Self { inner, signalled })
    }
}

impl TrainCallback for StopOnSignal<'_> {
    fn on_start(&mut self, start_step: u64, total_steps: u64) {
        self.inner.on_start(start_step, total_steps);
    }

    fn on_round(&mut self, round: &RoundInfo) {
        self.inner.on_round(round);
    }

    fn on_eval(&mut self, eval: &EvalRecord) {
        self.inner.on_eval(eval);
    }

    fn on_checkpoint(&mut self, step: u64, dir: &Path) {
        self.inner.on_checkpoint(step, dir);
    }

    fn on_end(&mut self, summary: &TrainSummary) {
        self.inner.on_end(summary);
    }

    fn save_hook(&self) -> Option<&dyn SaveHook> {
        self.inner.save_hook()
    }

    fn stop_requested(&self) -> bool {
        self.signalled.load(Ordering::Relaxed) || self.inner.stop_requested()
    }
}
