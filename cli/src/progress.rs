//! The terminal progress bar of a training run: a [`TrainCallback`], so the learner knows
//! nothing of terminals.

use egtqc_core::trainer::{RoundInfo, TrainCallback, TrainSummary};
use indicatif::{ProgressBar, ProgressStyle};

/// Draws `{elapsed} {bar} step/total (steps/s) eval … γ_H … α …` on stderr.
pub struct ProgressBarCallback {
    bar: ProgressBar,
}

impl ProgressBarCallback {
    /// A visible bar, or a hidden one when `show` is false (`--no-progress`).
    pub fn new(show: bool) -> Self {
        let bar = if show {
            ProgressBar::new(0)
        } else {
            ProgressBar::hidden()
        };
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps ({per_sec}) {msg}",
            )
            .expect("valid template"),
        );
        Self { bar }
    }
}

impl TrainCallback for ProgressBarCallback {
    fn on_start(&mut self, start_step: u64, total_steps: u64) {
        self.bar.set_length(total_steps);
        self.bar.set_position(start_step);
    }

    fn on_round(&mut self, r: &RoundInfo) {
        self.bar.set_position(r.step);
        self.bar.set_message(format!(
            "eval {:.1}  γ_H {:.5}  α {:.3}",
            r.last_eval, r.gamma, r.alpha
        ));
    }

    fn on_end(&mut self, _summary: &TrainSummary) {
        self.bar.finish_and_clear();
    }
}
