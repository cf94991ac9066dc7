//! When a node should stop: SIGINT or SIGTERM (Ctrl-C, `egtqc launch`, systemd), or the end of
//! `--duration`. Nodes check it between loop iterations so they always shut down cleanly
//! (recording finished, checkpoint written).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::RosError;

/// The stop condition.
#[derive(Clone, Debug)]
pub struct Stop {
    signalled: Arc<AtomicBool>,
    deadline: Option<Instant>,
}

impl Stop {
    /// Installs handlers for SIGINT and SIGTERM; `duration` adds a deadline from now.
    ///
    /// # Errors
    /// The handlers cannot be registered.
    pub fn install(duration: Option<Duration>) -> Result<Self, RosError> {
        let signalled = Arc::new(AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(signal, Arc::clone(&signalled))?;
        }
        Ok(Self {
            signalled,
            // A deadline beyond what `Instant` can hold is no deadline.
            deadline: duration.and_then(|d| Instant::now().checked_add(d)),
        })
    }

    /// Whether to stop now.
    pub fn should_stop(&self) -> bool {
        self.signalled.load(Ordering::Relaxed) || self.deadline.is_some_and(|d| Instant::now() >= d)
    }

    /// Whether a signal (rather than the deadline) asked to stop.
    pub fn signalled(&self) -> bool {
        self.signalled.load(Ordering::Relaxed)
    }

    /// Sleeps until `until`, waking early (within 50 ms) when asked to stop.
    pub fn sleep_until(&self, until: Instant) {
        loop {
            let now = Instant::now();
            if now >= until || self.should_stop() {
                return;
            }
            std::thread::sleep((until - now).min(Duration::from_millis(50)));
        }
    }
}
