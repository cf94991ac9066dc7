//! The layout of a sweep folder, the one place its fixed names are spelled, and what a run
//! folder shows of its run ([`probe_run`]: finished, being trained, resumable or new).
//!
//! `DIR/grid.toml` (a copy of the grid), `DIR/results.csv` (the evaluations of every
//! finished run, [`super::record`]), `DIR/sweep.lock` (the pid of the local sweep running
//! into it, while one does), and one ordinary run folder per point,
//! `DIR/<task, ':' → '_'>/<variant>/seed<k>`, holding what `egtqc train` writes (metrics.jsonl,
//! summary.json, checkpoint/) plus the sweep's `run.toml` (the resolved run file the run was
//! started from), `train.log` (the run's output) and, while it trains, `sweep.pid` (a
//! [`RunMarker`]: the training process's pid, its host and, under Slurm, its array task).
//! A sweep submitted to Slurm (`egtqc sweep --slurm`) also keeps `DIR/slurm/`: the script
//! of each submission, `array-<job id>.sh`, and Slurm's output of each array task,
//! `<job id>_<task>.out`.
//!
//! The names the trainer writes into a run folder are [`RunDir`]'s (egtqc_summary, so the
//! trainer, the node and xtask spell them once too); the names here are the sweep's own.

use std::path::Path;

use egtqc_core::metrics::{read_records, Record};
use egtqc_core::run_config::RunConfig;
use egtqc_core::trainer::TrainSummary;
use egtqc_summary::RunDir;
use serde::{Deserialize, Serialize};

/// File name of the grid copy in a sweep folder.
pub const GRID_FILE: &str = "grid.toml";
/// File name of a run's resolved run file.
pub const RUN_FILE: &str = "run.toml";
/// File name of the marker of a run's training process (a [`RunMarker`]).
pub const PID_FILE: &str = "sweep.pid";
/// Folder of a sweep folder holding what its Slurm submissions leave.
pub const SLURM_DIR: &str = "slurm";
/// File name of a run's output (`egtqc train`'s stdout and stderr) in its run folder.
pub const LOG_FILE: &str = "train.log";
/// File name of the lock that keeps a second local sweep out of a sweep folder.
pub const LOCK_FILE: &str = "sweep.lock";
/// File name of the evaluations of every finished run of a sweep folder ([`super::record`]).
pub const RESULTS_FILE: &str = "results.csv";

/// The marker `sweep.pid` of a run being trained: which process trains it, and where.
///
/// Written as TOML (`pid = 123`, `host = "node07"`, `slurm_job = "4711_3"`); the marker of
/// an older sweep, a bare pid, reads as a marker of this host without a Slurm job.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunMarker {
    /// Pid of the `egtqc train` process, on `host`.
    pub pid: u32,
    /// Host it runs on (absent in the markers of older sweeps, which ran here).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host: Option<String>,
    /// The Slurm job that runs it: `<array job>_<task>` for an array task, else the job id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slurm_job: Option<String>,
}

impl RunMarker {
    /// Reads a marker's text: TOML, or a bare pid. None when it is neither.
    pub fn parse(text: &str) -> Option<Self> {
        if let Ok(pid) = text.trim().parse::<u32>() {
            return Some(Self {
                pid,
                ..Self::default()
            });
        }
        toml::from_str(text).ok()
    }

    /// The marker as the text of `sweep.pid`.
    pub fn to_text(&self) -> String {
        toml::to_string(self).expect("a marker serialises")
    }

    /// Whether the process runs on `host` (a marker without a host does).
    pub fn is_on(&self, host: &str) -> bool {
        self.host.as_deref().is_none_or(|h| h == host)
    }

    /// The Slurm array job of `slurm_job` (`4711` of `4711_3`).
    pub fn slurm_array_job(&self) -> Option<&str> {
        self.slurm_job
            .as_deref()
            .map(|j| j.split_once('_').map_or(j, |(array, _)| array))
    }
}

/// What a run folder shows of its run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunProbe {
    /// Steps of `summary.json` (a finished run).
    pub summary_steps: Option<u64>,
    /// Step of the resumable checkpoint.
    pub checkpoint_step: Option<u64>,
    /// The marker of a training process that is alive.
    pub running: Option<RunMarker>,
    /// The last step metrics.jsonl records.
    pub latest_step: Option<u64>,
    /// Environment steps per second of the last logging window.
    pub steps_per_s: Option<f64>,
    /// The configuration in `run.toml`, if any.
    pub run_file: Option<RunConfig>,
    /// The sweep's results file records the run, trained with the run file the grid gives
    /// it ([`super::record::Records`]): done, whatever its folder holds (or lacks).
    pub recorded: bool,
}

/// Where a run stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunState {
    /// Finished with the grid's steps (its summary says so, or the results file records it).
    Done,
    /// A training process is writing into it.
    Running,
    /// Continues from its checkpoint at `from`.
    Resume {
        /// Step of the checkpoint.
        from: u64,
    },
    /// Starts from scratch.
    New,
}

impl RunState {
    /// `done`, `running`, `resume` or `new`.
    pub fn label(self) -> &'static str {
        match self {
            Self::Done => "done",
            Self::Running => "running",
            Self::Resume { .. } => "resume",
            Self::New => "new",
        }
    }
}

impl RunProbe {
    /// The state of a run of `target` steps.
    ///
    /// # Errors
    /// A finished run longer than `target` (the grid's steps were lowered).
    pub fn state(&self, target: u64) -> Result<RunState, String> {
        if self.running.is_some() {
            return Ok(RunState::Running);
        }
        match (self.summary_steps, self.checkpoint_step) {
            (Some(s), _) if s == target => Ok(RunState::Done),
            (Some(s), _) if s > target => Err(format!(
                "finished with {s} steps, more than the grid's {target}"
            )),
            _ if self.recorded => Ok(RunState::Done),
            (_, Some(from)) => Ok(RunState::Resume { from }),
            _ => Ok(RunState::New),
        }
    }

    /// Steps done: the latest recorded step while running, else the checkpoint's (where a
    /// resumed run starts) or the summary's.
    pub fn progress(&self, state: RunState, target: u64) -> u64 {
        match state {
            RunState::Done => target,
            RunState::Running => self.latest_step.or(self.checkpoint_step).unwrap_or(0),
            RunState::Resume { from } => from,
            RunState::New => 0,
        }
        .min(target)
    }
}

/// Reads a run folder (missing files are absent facts); `alive` tells whether the process
/// of the folder's `sweep.pid` marker is a live training process of this folder.
pub fn probe_run(dir: &Path, alive: impl Fn(&RunMarker, &Path) -> bool) -> RunProbe {
    // Read as the trainer's type: a summary that does not read (cut off mid-write, or of
    // another shape) is no finished run.
    let run = RunDir::new(dir);
    let summary_steps = std::fs::read_to_string(run.summary())
        .ok()
        .and_then(|s| serde_json::from_str::<TrainSummary>(&s).ok())
        .map(|summary| summary.steps);
    let checkpoint_step = egtqc_core::checkpoint::load_meta(&run.checkpoint())
        .ok()
        .and_then(|m| m.progress)
        .map(|p| p.step);
    let running = std::fs::read_to_string(dir.join(PID_FILE))
        .ok()
        .and_then(|s| RunMarker::parse(&s))
        .filter(|m| alive(m, dir));
    let mut probe = RunProbe {
        summary_steps,
        checkpoint_step,
        running,
        run_file: RunConfig::load(&dir.join(RUN_FILE)).ok(),
        ..RunProbe::default()
    };
    if let Ok((records, _)) = read_records(&run.metrics()) {
        for r in records {
            match r {
                Record::Train(t) => {
                    probe.latest_step = Some(t.step);
                    probe.steps_per_s = Some(t.steps_per_s).filter(|s| s.is_finite());
                }
                Record::Eval(e) => probe.latest_step = Some(e.step),
            }
        }
    }
    probe
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_are_classified_from_their_files() {
        let done = RunProbe {
            summary_steps: Some(600),
            checkpoint_step: Some(600),
            ..RunProbe::default()
        };
        assert_eq!(done.state(600), Ok(RunState::Done));
        assert_eq!(done.state(1000), Ok(RunState::Resume { from: 600 }));
        assert!(done.state(400).is_err());
        let partial = RunProbe {
            checkpoint_step: Some(200),
            latest_step: Some(300),
            ..RunProbe::default()
        };
        assert_eq!(partial.state(600), Ok(RunState::Resume { from: 200 }));
        assert_eq!(RunProbe::default().state(600), Ok(RunState::New));
        // A run the results file records is done without its folder, or past its checkpoint.
        let recorded = RunProbe {
            recorded: true,
            ..RunProbe::default()
        };
        assert_eq!(recorded.state(600), Ok(RunState::Done));
        let recorded = RunProbe {
            recorded: true,
            ..partial.clone()
        };
        assert_eq!(recorded.state(600), Ok(RunState::Done));
        let running = RunProbe {
            running: Some(RunMarker {
                pid: 1,
                ..RunMarker::default()
            }),
            ..partial.clone()
        };
        assert_eq!(running.state(600), Ok(RunState::Running));
        assert_eq!(running.progress(RunState::Running, 600), 300);
    }

    #[test]
    fn markers_read_old_and_new_forms() {
        let old = RunMarker::parse("29649\n").unwrap();
        assert_eq!(
            old,
            RunMarker {
                pid: 29649,
                host: None,
                slurm_job: None
            }
        );
        assert!(old.is_on("anywhere") && old.slurm_array_job().is_none());
        let slurm = RunMarker {
            pid: 12,
            host: Some("node07".into()),
            slurm_job: Some("4711_3".into()),
        };
        let text = slurm.to_text();
        assert_eq!(
            text,
            "pid = 12\nhost = \"node07\"\nslurm_job = \"4711_3\"\n"
        );
        assert_eq!(RunMarker::parse(&text), Some(slurm.clone()));
        assert!(slurm.is_on("node07") && !slurm.is_on("login1"));
        assert_eq!(slurm.slurm_array_job(), Some("4711"));
        let job = RunMarker {
            slurm_job: Some("815".into()),
            ..slurm
        };
        assert_eq!(job.slurm_array_job(), Some("815"));
        assert_eq!(RunMarker::parse("pid = \"x\""), None);
        assert_eq!(RunMarker::parse(""), None);
        // probe_run hands the marker to `alive`.
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(PID_FILE), text).unwrap();
        let probe = probe_run(dir.path(), |m, _| m.slurm_job.is_some());
        assert_eq!(probe.running.map(|m| m.pid), Some(12));
        assert_eq!(probe_run(dir.path(), |_, _| false).running, None);
    }
}
