//! `egtqc train` stopped by SIGINT or SIGTERM (Ctrl-C, `kill`, a batch system's preemption):
//! the run ends at its next episode end with a checkpoint, as a periodic one, so
//! `egtqc train --resume` continues it bit for bit instead of from the last periodic
//! checkpoint. Learning is not changed by it: a checkpoint only reads the run's state.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use egtqc_core::trainer::TrainCallback;
use signal_hook::consts::{SIGINT, SIGTERM};

/// A callback that asks the run to stop once SIGINT or SIGTERM came; it watches nothing else
/// (a [`egtqc_core::trainer::CallbackList`] puts it beside the others).
pub struct StopOnSignal {
    signalled: Arc<AtomicBool>,
}

impl StopOnSignal {
    /// SIGINT and SIGTERM turned into a request to stop (for this process, from now on).
    ///
    /// # Errors
    /// The handlers cannot be installed.
    pub fn install() -> std::io::Result<Self> {
        let signalled = Arc::new(AtomicBool::new(false));
        for signal in [SIGINT, SIGTERM] {
            signal_hook::flag::register(signal, Arc::clone(&signalled))?;
        }
        Ok(Self { signalled })
    }
}

impl TrainCallback for StopOnSignal {
    fn stop_requested(&self) -> bool {
        self.signalled.load(Ordering::Relaxed)
    }
}
