//! The exit report: one JSON line of what the shim did (no serde: the shim keeps its
//! dependencies to libc and thiserror, and the numbers are all plain).

use crate::config::Config;

/// What the shim did to one process's datagrams.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Report {
    /// The process.
    pub pid: u32,
    /// The loss probability it ran with.
    pub loss: f64,
    /// Mean delay, ms.
    pub delay_ms: f64,
    /// Jitter half-width, ms.
    pub jitter_ms: f64,
    /// The seed.
    pub seed: u64,
    /// UDP datagrams the process sent (each counted once, whatever became of it).
    pub datagrams: u64,
    /// Of them, dropped.
    pub dropped: u64,
    /// Of them, sent at once (no delay configured).
    pub sent_at_once: u64,
    /// Of them, held to be sent later.
    pub delayed: u64,
    /// Held ones that were sent.
    pub delivered_delayed: u64,
    /// Real sends that failed (a full socket buffer, a `dup` that failed).
    pub send_errors: u64,
    /// Held ones still waiting when the process exited: never sent.
    pub pending_at_exit: u64,
}

impl Report {
    /// An empty report of this process under `config`.
    pub fn new(pid: u32, config: &Config) -> Self {
        Self {
            pid,
            loss: config.loss,
            delay_ms: config.delay.as_secs_f64() * 1e3,
            jitter_ms: config.jitter.as_secs_f64() * 1e3,
            seed: config.seed,
            ..Self::default()
        }
    }

    /// One JSON object on one line, `{"shim":"egtqc_lossy_net",...}`.
    pub fn to_json(&self) -> String {
        format!(
            "{{\"shim\":\"egtqc_lossy_net\",\"pid\":{},\"loss\":{},\"delay_ms\":{},\"jitter_ms\":{},\
             \"seed\":{},\"datagrams\":{},\"dropped\":{},\"sent_at_once\":{},\"delayed\":{},\
             \"delivered_delayed\":{},\"send_errors\":{},\"pending_at_exit\":{}}}",
            self.pid,
            self.loss,
            self.delay_ms,
            self.jitter_ms,
            self.seed,
            self.datagrams,
            self.dropped,
            self.sent_at_once,
            self.delayed,
            self.delivered_delayed,
            self.send_errors,
            self.pending_at_exit
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn the_report_is_one_json_line() {
        let config = Config {
            loss: 0.05,
            delay: Duration::from_millis(20),
            jitter: Duration::from_millis(5),
            seed: 9,
            report: None,
        };
        let mut r = Report::new(42, &config);
        r.datagrams = 100;
        r.dropped = 5;
        r.delayed = 95;
        r.delivered_delayed = 94;
        r.pending_at_exit = 1;
        let line = r.to_json();
        assert!(!line.contains('\n'));
        assert_eq!(
            line,
            "{\"shim\":\"egtqc_lossy_net\",\"pid\":42,\"loss\":0.05,\"delay_ms\":20,\"jitter_ms\":5,\
             \"seed\":9,\"datagrams\":100,\"dropped\":5,\"sent_at_once\":0,\"delayed\":95,\
             \"delivered_delayed\":94,\"send_errors\":0,\"pending_at_exit\":1}"
        );
    }
}
