//! The run summaries the two nodes print as their last line of stdout when they exit: one serde
//! type per node, [`PolicySummary`] (egtqc_node) and [`BridgeSummary`] (sim_bridge), written
//! with serde_json by the node and read back into the same type by every reader (`cargo xtask
//! soak`, the cross-crate tests, `ros_bench`).
//!
//! Why typed on both ends: readers used to look keys up by name with a default of 0, so a
//! counter renamed or dropped on the writer's side read as zero and the soak's checks compared
//! zeros. Reading the type the node wrote turns that into an error that names the missing
//! field ([`ReadError::Invalid`]). Keys a reader does not know are ignored, so a summary may
//! grow without breaking older readers.
//!
//! Why a crate of its own: xtask reads the summaries but is built before anything is
//! provisioned (sim_bridge links libmujoco), and the tests crate does not depend on sim_bridge;
//! both depend on this crate, which needs only serde.
//!
//! For the same reason it holds [`RunDir`], the names inside a training run's folder
//! (`summary.json`, `metrics.jsonl`, `checkpoint/`): the trainer in egtqc_core writes them, and
//! the CLI, the analysis, the policy node and xtask read them, so this is the one crate all of
//! them can depend on without pulling in the learner or MuJoCo.

mod fields;

pub mod bridge;
pub mod fleet;
pub mod policy;
mod run_dir;

pub use bridge::{BridgeSummary, TimingSummary};
pub use fleet::{EdgeTotals, FleetLearnerSummary, RobotCounts};
pub use policy::{AutosaveTotals, Counters, LearnerTotals, PolicySummary};
pub use run_dir::RunDir;

use serde::de::DeserializeOwned;
use serde::Serialize;

/// Why a node's output did not read as its run summary.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// No line of the output holds a JSON object.
    #[error("no run summary of {node} in its output (no line is a JSON object): {shown:?}")]
    NoSummary {
        /// The node whose summary was looked for.
        node: &'static str,
        /// The start of the output.
        shown: String,
    },
    /// The line is not this node's summary: a key missing or renamed, a value of the wrong
    /// type, another node's summary, or not JSON at all.
    #[error("not a run summary of {node}: {line}")]
    Invalid {
        /// The node whose summary was expected.
        node: &'static str,
        /// The line read.
        line: String,
        /// What serde_json refused (it names the field).
        source: serde_json::Error,
    },
}

/// A node's run summary: how it is printed and read back.
pub trait Summary: Serialize + DeserializeOwned {
    /// The node that prints it, the summary's `node` value.
    const NODE: &'static str;

    /// One JSON object on one line, what the node prints on exit.
    fn to_json(&self) -> String {
        // Cannot fail for these types: their keys are strings, serde_json writes non-finite
        // floats as null, and paths are written lossily (`fields::lossy_path`).
        serde_json::to_string(self).expect("a run summary always serializes")
    }

    /// Reads one summary line.
    ///
    /// # Errors
    /// [`ReadError::Invalid`] when it is not this node's summary (see the variant).
    fn from_json(line: &str) -> Result<Self, ReadError> {
        serde_json::from_str(line.trim()).map_err(|source| ReadError::Invalid {
            node: Self::NODE,
            line: line.trim().to_string(),
            source,
        })
    }

    /// The summary in a node's stdout: its last line that starts with `{` (the nodes log to
    /// stderr, but a wrapper may print before it). That line must be the summary: one that does
    /// not read is an error, not a reason to look further up.
    ///
    /// # Errors
    /// [`ReadError::NoSummary`] without such a line, else as [`Summary::from_json`].
    fn from_output(stdout: &str) -> Result<Self, ReadError> {
        let line = stdout
            .lines()
            .rev()
            .map(str::trim)
            .find(|l| l.starts_with('{'))
            .ok_or_else(|| ReadError::NoSummary {
                node: Self::NODE,
                shown: stdout.trim().chars().take(400).collect(),
            })?;
        Self::from_json(line)
    }
}

impl Summary for PolicySummary {
    const NODE: &'static str = "egtqc_policy";
}

impl Summary for BridgeSummary {
    const NODE: &'static str = "sim_bridge";
}

impl Summary for FleetLearnerSummary {
    const NODE: &'static str = "egtqc_learner";
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    fn policy() -> PolicySummary {
        let counters = Counters {
            observations: 120,
            rejected_observations: 1,
            commands: 118,
            safe_commands: 2,
            requests: 3,
            rejected_requests: 1,
            watchdog_events: 1,
            rollbacks: 0,
            pauses: 1,
            rate_limited: 4,
            interventions: 5,
            rejected_interventions: 1,
        };
        let learner = LearnerTotals {
            updates: 40,
            buffer_size: 119,
            transitions: 119,
            dropped_transitions: 0,
            skipped_updates: 0,
            extra_updates: 0,
            gamma_h: 0.99,
            alpha: 0.05,
            autosave: AutosaveTotals {
                autosaves: 2,
                autosave_failures: 1,
                last_autosave_seconds: 0.25,
                longest_autosave_seconds: 0.5,
                last_autosave_transitions: 100,
                replayed_events: 12,
                wal_missing_events: 1,
                wal_failures: 0,
            },
        };
        let mut s = PolicySummary::new(counters, 7, learner);
        s.recorded_messages = 300;
        s.saved_checkpoint = Some("/tmp/online/checkpoint".into());
        s
    }

    /// The whole message of a refusal, causes included (what a reader shows).
    fn message(e: &ReadError) -> String {
        format!(
            "{e}: {}",
            e.source().map(ToString::to_string).unwrap_or_default()
        )
    }

    #[test]
    fn the_policy_summary_reads_back_as_written() {
        let s = policy();
        let line = s.to_json();
        assert!(!line.contains('\n'));
        assert!(
            line.starts_with(r#"{"node":"egtqc_policy","observations":120,"#),
            "{line}"
        );
        // Flat, with the keys the hand-written line had (and the rate limit's count).
        for key in [
            "\"safe_commands\":2",
            "\"policy_version\":7",
            "\"updates\":40",
            "\"gamma_h\":0.99",
            "\"alpha\":0.05",
            "\"rate_limited_commands\":4",
            "\"autosaves\":2",
            "\"autosave_failures\":1",
            "\"last_autosave_transitions\":100",
            "\"saved_checkpoint\":\"/tmp/online/checkpoint\"",
        ] {
            assert!(line.contains(key), "{key} in {line}");
        }
        assert_eq!(PolicySummary::from_json(&line).unwrap(), s);
        let none = PolicySummary::default().to_json();
        assert!(none.contains("\"saved_checkpoint\":null"), "{none}");
        assert_eq!(
            PolicySummary::from_json(&none).unwrap(),
            PolicySummary::default()
        );
    }

    #[test]
    fn the_bridge_summary_reads_back_as_written() {
        let mut s = BridgeSummary {
            steps: 500,
            commands_accepted: 498,
            ..BridgeSummary::default()
        };
        s.timing = TimingSummary {
            ticks: 500,
            p50_us: 12.34,
            p99_us: 80.06,
            max_us: 401.0,
            overruns: 1,
        };
        let line = s.to_json();
        assert!(
            line.starts_with(r#"{"node":"sim_bridge","steps":500,"episodes":0,"#),
            "{line}"
        );
        // Lateness in tenths of a µs, as `{:.1}` printed it.
        assert!(
            line.ends_with(
                r#""ticks":500,"late_p50_us":12.3,"late_p99_us":80.1,"late_max_us":401.0,"overruns":1}"#
            ),
            "{line}"
        );
        let back = BridgeSummary::from_json(&line).unwrap();
        assert_eq!((back.steps, back.timing.p50_us), (500, 12.3));
    }

    #[test]
    fn a_renamed_or_missing_key_is_refused_by_name() {
        let line = policy().to_json();
        let renamed = line.replace("\"safe_commands\"", "\"zero_commands\"");
        let e = PolicySummary::from_json(&renamed).unwrap_err();
        assert!(matches!(e, ReadError::Invalid { .. }));
        assert!(
            message(&e).contains("missing field `safe_commands`"),
            "{}",
            message(&e)
        );
        let missing = line.replace("\"updates\":40,", "");
        let e = PolicySummary::from_json(&missing).unwrap_err();
        assert!(
            message(&e).contains("missing field `updates`"),
            "{}",
            message(&e)
        );

        let bridge = BridgeSummary::default().to_json();
        let renamed = bridge.replace("\"late_p99_us\"", "\"p99_us\"");
        let e = BridgeSummary::from_json(&renamed).unwrap_err();
        assert!(message(&e).contains("late_p99_us"), "{}", message(&e));
        // A count must be a count.
        let text = bridge.replace("\"steps\":0", "\"steps\":\"many\"");
        assert!(BridgeSummary::from_json(&text).is_err());
    }

    #[test]
    fn one_nodes_summary_is_not_the_others() {
        let e = PolicySummary::from_json(&BridgeSummary::default().to_json()).unwrap_err();
        assert!(message(&e).contains("egtqc_policy"), "{}", message(&e));
        assert!(BridgeSummary::from_json(&policy().to_json()).is_err());
        let e = BridgeSummary::from_json(&PolicySummary::default().to_json()).unwrap_err();
        assert!(
            e.to_string().starts_with("not a run summary of sim_bridge"),
            "{e}"
        );
    }

    #[test]
    fn unknown_keys_are_ignored() {
        let line = policy().to_json().replacen('{', r#"{"added_later":1,"#, 1);
        assert_eq!(PolicySummary::from_json(&line).unwrap(), policy());
    }

    #[test]
    fn a_diverged_learner_still_reads() {
        let mut s = policy();
        s.learner.alpha = f64::NAN;
        s.learner.gamma_h = f64::INFINITY;
        let line = s.to_json();
        assert!(line.contains("\"gamma_h\":null,\"alpha\":null"), "{line}");
        let back = PolicySummary::from_json(&line).unwrap();
        assert!(back.learner.alpha.is_nan() && back.learner.gamma_h.is_nan());
        // Null where a count belongs is still refused.
        assert!(
            PolicySummary::from_json(&line.replace("\"updates\":40", "\"updates\":null")).is_err()
        );
    }

    #[test]
    fn the_summary_is_the_last_json_line_of_the_output() {
        let out = format!(
            "warming up\n{{\"not\":\"this\"}}\nINFO bye\n{}\n\n",
            BridgeSummary::default().to_json()
        );
        assert_eq!(
            BridgeSummary::from_output(&out).unwrap(),
            BridgeSummary::default()
        );
        let e = BridgeSummary::from_output("no json here\n").unwrap_err();
        assert!(matches!(e, ReadError::NoSummary { .. }), "{e}");
        // The last JSON line must be the summary: an earlier one is not looked for.
        let out = format!("{}\n{{\"other\":1}}\n", BridgeSummary::default().to_json());
        assert!(BridgeSummary::from_output(&out).is_err());
    }
}
