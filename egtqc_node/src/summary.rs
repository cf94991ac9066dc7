//! The run summary printed as one JSON line on exit: [`PolicySummary`], defined in
//! `egtqc_summary` so that its readers (`cargo xtask soak`, the cross-crate tests) deserialize
//! the very type written here, and a renamed or missing key fails there instead of reading
//! as 0. It embeds the serving core's [`Counters`] as they are and the learner's
//! [`LearnerTotals`].

pub use egtqc_summary::{AutosaveTotals, Counters, LearnerTotals, PolicySummary, Summary};

use egtqc_msgs::KeyValue;

use crate::online::LearnerStats;

impl LearnerStats {
    /// The part of these numbers a run summary prints: totals and the learned γ_H and α (the
    /// losses and rates of the last update are the status topic's).
    pub fn totals(&self) -> LearnerTotals {
        LearnerTotals {
            updates: self.updates,
            buffer_size: self.buffer_size,
            transitions: self.transitions,
            dropped_transitions: self.dropped_transitions,
            skipped_updates: self.skipped_updates,
            extra_updates: self.extra_updates,
            gamma_h: self.gamma_h,
            alpha: self.alpha,
            autosave: self.autosave,
        }
    }
}

impl LearnerStats {
    /// The autosave's numbers for `/diagnostics`, under their summary names.
    pub fn autosave_key_values(&self) -> Vec<KeyValue> {
        let a = &self.autosave;
        vec![
            KeyValue::new("autosaves", a.autosaves),
            KeyValue::new("autosave_failures", a.autosave_failures),
            KeyValue::new(
                "last_autosave_seconds",
                format!("{:.3}", a.last_autosave_seconds),
            ),
            KeyValue::new(
                "longest_autosave_seconds",
                format!("{:.3}", a.longest_autosave_seconds),
            ),
            KeyValue::new("last_autosave_transitions", a.last_autosave_transitions),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_prints_the_learner_totals_under_their_old_keys() {
        let stats = LearnerStats {
            updates: 12,
            buffer_size: 30,
            transitions: 31,
            dropped_transitions: 1,
            skipped_updates: 2,
            extra_updates: 3,
            gamma_h: 0.98,
            alpha: 0.2,
            // Not a total: not in the summary.
            critic_loss: 5.0,
            ..LearnerStats::default()
        };
        let counters = Counters {
            safe_commands: 4,
            ..Counters::default()
        };
        let line = PolicySummary::new(counters, 9, stats.totals()).to_json();
        assert!(
            line.ends_with(
                "\"policy_version\":9,\"updates\":12,\"buffer_size\":30,\"transitions\":31,\
                 \"dropped_transitions\":1,\"skipped_updates\":2,\"extra_updates\":3,\
                 \"gamma_h\":0.98,\"alpha\":0.2,\"autosaves\":0,\"autosave_failures\":0,\
                 \"last_autosave_seconds\":0.0,\"longest_autosave_seconds\":0.0,\
                 \"last_autosave_transitions\":0,\"replayed_events\":0,\
                 \"wal_missing_events\":0,\"wal_failures\":0,\"recorded_messages\":0,\
                 \"saved_checkpoint\":null}"
            ),
            "{line}"
        );
        assert!(line.contains("\"safe_commands\":4,"), "{line}");
        assert!(!line.contains("critic_loss"), "{line}");
        assert_eq!(
            PolicySummary::from_json(&line).unwrap().learner,
            stats.totals()
        );
    }
}
