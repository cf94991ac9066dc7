//! Sweeps as data: the grid file of `egtqc sweep` (tasks × variants × seeds over one run file),
//! the runs it expands to, each run's resolved configuration, and where a sweep folder stands.
//!
//! Everything here is deterministic and free of processes, so the sweep's planning is unit
//! tested; `egtqc sweep` (cli) starts the runs.
//!
//! # Grid file
//!
//! ```toml
//! [sweep]
//! run_file = "dmc"            # a shipped run file (pendulum, dmc, fetch) or a path
//! tasks = ["dmc:walker-walk", "dmc:walker-run"]
//! seeds = [0, 1, 2, 3, 4]
//! steps = 100000              # optional: overrides the run file's train.steps
//! [sweep.set]                 # optional: run-file keys, dotted
//! "train.eval_interval" = 5000
//! [[sweep.variant]]
//! name = "eg-tqc"
//! algo = "eg-tqc"             # eg-tqc or tqc
//! [[sweep.variant]]
//! name = "tqc-0.99"
//! algo = "tqc"
//! gamma = 0.99                # tqc: the fixed γ; eg-tqc: the initial γ_H
//! # [sweep.variant.set]       # optional: keys for this variant only (after [sweep.set])
//! ```
//!
//! A relative `run_file` path is relative to the grid file's folder. Unknown keys are errors
//! that name the key. `train.task`, `train.seed`, `train.steps` and `train.threads` cannot be
//! set through `set`: the grid's `tasks`, `seeds`, `steps` and the sweep's `--threads` own
//! them.
//!
//! # Layout of a sweep folder
//!
//! `DIR/grid.toml` (a copy of the grid), and one ordinary run folder per point,
//! `DIR/<task, ':' → '_'>/<variant>/seed<k>`, holding what `egtqc train` writes (metrics.jsonl,
//! summary.json, checkpoint/) plus the sweep's `run.toml` (the resolved run file the run was
//! started from), `train.log` (the run's output) and, while it trains, `sweep.pid` (a
//! [`RunMarker`]: the training process's pid, its host and, under Slurm, its array task).
//! A sweep submitted to Slurm (`egtqc sweep --slurm`) also keeps `DIR/slurm/`: the script
//! of each submission, `array-<job id>.sh`, and Slurm's output of each array task,
//! `<job id>_<task>.out`.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use egtqc_core::metrics::{read_records, Record};
use egtqc_core::run_config::{Algo, RunConfig, RunConfigError, ShippedRunFile};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// File name of the grid copy in a sweep folder.
pub const GRID_FILE: &str = "grid.toml";
/// File name of a run's resolved run file.
pub const RUN_FILE: &str = "run.toml";
/// File name of the marker of a run's training process (a [`RunMarker`]).
pub const PID_FILE: &str = "sweep.pid";
/// Folder of a sweep folder holding what its Slurm submissions leave.
pub const SLURM_DIR: &str = "slurm";

/// Keys of the run file that the grid and the sweep own.
const OWNED_KEYS: [(&str, &str); 4] = [
    ("train.task", "list the tasks in sweep.tasks"),
    ("train.seed", "list the seeds in sweep.seeds"),
    ("train.steps", "use sweep.steps"),
    ("train.threads", "use `egtqc sweep --threads`"),
];

/// Problems with a grid, its run file, or a sweep folder.
#[derive(Debug, Error)]
pub enum StudyError {
    /// The grid file is not valid TOML or has unknown or mistyped keys.
    #[error("{origin}: {message}")]
    Parse {
        /// File.
        origin: String,
        /// What is wrong, with the key.
        message: String,
    },
    /// Values that cannot form a sweep (empty lists, duplicates, bad names).
    #[error("{origin}: {message}")]
    Invalid {
        /// File.
        origin: String,
        /// What is wrong.
        message: String,
    },
    /// A `set` key the run file does not have, or a value it rejects.
    #[error("{table} `{key}`: {message}")]
    SetKey {
        /// `[sweep.set]` or `[sweep.variant.set]` of a variant.
        table: String,
        /// The dotted key.
        key: String,
        /// Why.
        message: String,
    },
    /// The run file cannot be found or parsed, or a point's configuration is invalid.
    #[error("{origin}: {message}")]
    RunFile {
        /// Run file, or the run that failed.
        origin: String,
        /// Why.
        message: String,
    },
    /// A different grid than the one the sweep folder was started with.
    #[error("the sweep folder was started with another grid: {0} (only seeds, steps, tasks and variants may be extended; use another --out)")]
    Changed(String),
    /// A run file that is not a valid run (its own error names the file).
    #[error(transparent)]
    RunConfig(#[from] RunConfigError),
    /// A file of the sweep folder.
    #[error("{path}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> StudyError + '_ {
    move |source| StudyError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// One learner setting of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// Folder and legend name (letters, digits, `.`, `_`, `-`).
    pub name: String,
    /// `eg-tqc` or `tqc`.
    pub algo: Algo,
    /// tqc: the fixed γ; eg-tqc: the initial γ_H (see [`RunConfig::with_algo`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gamma: Option<f64>,
    /// Run-file keys for this variant only, applied after the grid's `set`.
    #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
    pub set: toml::Table,
}

/// The `[sweep]` table of a grid file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// A shipped run file by name, or a path (relative to the grid file's folder).
    pub run_file: String,
    /// Task registry names.
    pub tasks: Vec<String>,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Environment steps of every run (default: the run file's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<u64>,
    /// Run-file keys (dotted) set for every run.
    #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
    pub set: toml::Table,
    /// The learner settings compared.
    #[serde(rename = "variant")]
    pub variants: Vec<Variant>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    sweep: Grid,
}

/// One run of a sweep: a task, a variant and a seed.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Point {
    /// Task registry name.
    pub task: String,
    /// Variant name.
    pub variant: String,
    /// Seed.
    pub seed: u64,
}

/// The folder name of a task: `:` becomes `_` (`dmc:walker-walk` → `dmc_walker-walk`).
pub fn task_dir(task: &str) -> String {
    task.replace(':', "_")
}

impl Point {
    /// `<task dir>/<variant>/seed<k>`, relative to the sweep folder.
    pub fn rel_dir(&self) -> PathBuf {
        Path::new(&task_dir(&self.task))
            .join(&self.variant)
            .join(format!("seed{}", self.seed))
    }

    /// The run's name in messages: its relative folder with `/`.
    pub fn name(&self) -> String {
        format!(
            "{}/{}/seed{}",
            task_dir(&self.task),
            self.variant,
            self.seed
        )
    }
}

fn is_name(s: &str) -> bool {
    !s.is_empty()
        && s != "."
        && s != ".."
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
}

fn duplicate<T: Ord + Clone>(items: impl IntoIterator<Item = T>) -> Option<T> {
    let mut seen = BTreeSet::new();
    items.into_iter().find(|i| !seen.insert(i.clone()))
}

impl Grid {
    /// Parses a grid file's text (`origin` names it in errors) and checks its values.
    ///
    /// # Errors
    /// [`StudyError::Parse`] for invalid TOML and unknown or mistyped keys (named),
    /// [`StudyError::Invalid`] for empty lists, duplicates and bad names.
    pub fn parse(text: &str, origin: &str) -> Result<Self, StudyError> {
        let file: GridFile = toml::from_str(text).map_err(|e| StudyError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        file.sweep.validate(origin)?;
        Ok(file.sweep)
    }

    /// Reads and parses a grid file.
    ///
    /// # Errors
    /// See [`Grid::parse`]; [`StudyError::Io`] when it cannot be read.
    pub fn load(path: &Path) -> Result<Self, StudyError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The grid as grid-file text (the `[sweep]` table).
    pub fn to_toml(&self) -> String {
        #[derive(Serialize)]
        struct Out<'a> {
            sweep: &'a Grid,
        }
        toml::to_string(&Out { sweep: self }).expect("a grid serialises")
    }

    fn validate(&self, origin: &str) -> Result<(), StudyError> {
        let invalid = |message: String| StudyError::Invalid {
            origin: origin.to_string(),
            message,
        };
        if self.tasks.is_empty() || self.seeds.is_empty() || self.variants.is_empty() {
            return Err(invalid(
                "sweep.tasks, sweep.seeds and sweep.variant must not be empty".into(),
            ));
        }
        if self.steps == Some(0) {
            return Err(invalid("sweep.steps must be at least 1".into()));
        }
        if let Some(t) = duplicate(self.tasks.iter().map(|t| task_dir(t))) {
            return Err(invalid(format!("two tasks have the folder name {t:?}")));
        }
        if let Some(s) = duplicate(self.seeds.iter().copied()) {
            return Err(invalid(format!("seed {s} is listed twice")));
        }
        if let Some(v) = duplicate(self.variants.iter().map(|v| v.name.clone())) {
            return Err(invalid(format!("two variants are called {v:?}")));
        }
        for t in &self.tasks {
            if !is_name(&task_dir(t)) {
                return Err(invalid(format!(
                    "task {t:?}: names of letters, digits, ':', '.', '_' and '-' only"
                )));
            }
        }
        for v in &self.variants {
            if !is_name(&v.name) {
                return Err(invalid(format!(
                    "variant name {:?}: letters, digits, '.', '_' and '-' only",
                    v.name
                )));
            }
        }
        Ok(())
    }

    /// Every run, seed by seed (all tasks and variants of seed 0 first), so that a sweep
    /// stopped half-way has balanced results.
    pub fn points(&self) -> Vec<Point> {
        let mut out = Vec::new();
        for &seed in &self.seeds {
            for task in &self.tasks {
                for v in &self.variants {
                    out.push(Point {
                        task: task.clone(),
                        variant: v.name.clone(),
                        seed,
                    });
                }
            }
        }
        out
    }

    /// Whether `self` is `old` with only seeds, tasks, variants added or steps raised.
    ///
    /// # Errors
    /// [`StudyError::Changed`] naming the first difference.
    pub fn check_extends(&self, old: &Grid) -> Result<(), StudyError> {
        let changed = |what: String| Err(StudyError::Changed(what));
        if self.run_file != old.run_file {
            return changed(format!(
                "run_file {:?} was {:?}",
                self.run_file, old.run_file
            ));
        }
        if leaves(&self.set) != leaves(&old.set) {
            return changed("[sweep.set] differs".into());
        }
        if let Some(t) = old.tasks.iter().find(|t| !self.tasks.contains(t)) {
            return changed(format!("task {t:?} was dropped"));
        }
        if let Some(s) = old.seeds.iter().find(|s| !self.seeds.contains(s)) {
            return changed(format!("seed {s} was dropped"));
        }
        for v in &old.variants {
            match self.variants.iter().find(|n| n.name == v.name) {
                None => return changed(format!("variant {:?} was dropped", v.name)),
                Some(n)
                    if (n.algo, n.gamma, leaves(&n.set)) != (v.algo, v.gamma, leaves(&v.set)) =>
                {
                    return changed(format!("variant {:?} differs", v.name))
                }
                Some(_) => {}
            }
        }
        match (old.steps, self.steps) {
            (Some(a), Some(b)) if b < a => changed(format!("steps {b} is below {a}")),
            (Some(a), None) => changed(format!("steps {a} was removed")),
            _ => Ok(()),
        }
    }

    /// The variant called `name`.
    pub fn variant(&self, name: &str) -> Option<&Variant> {
        self.variants.iter().find(|v| v.name == name)
    }

    /// The configuration of `point`: the run file with the grid's and the variant's `set`
    /// keys, the point's task and seed, the grid's steps, the variant's algorithm and γ, and
    /// `threads`.
    ///
    /// # Errors
    /// A `set` key the run file rejects ([`StudyError::SetKey`], naming it), or an invalid
    /// resulting configuration ([`StudyError::RunFile`]).
    pub fn config(
        &self,
        base: &BaseRunFile,
        point: &Point,
        threads: usize,
    ) -> Result<RunConfig, StudyError> {
        let variant = self
            .variant(&point.variant)
            .ok_or_else(|| StudyError::RunFile {
                origin: point.name(),
                message: format!("no variant {:?} in the grid", point.variant),
            })?;
        let variant_table = format!("[sweep.variant.set] of {:?}", variant.name);
        let keys: Vec<(String, toml::Value, &str)> = leaves(&self.set)
            .into_iter()
            .map(|(k, v)| (k, v, "[sweep.set]"))
            .chain(
                leaves(&variant.set)
                    .into_iter()
                    .map(|(k, v)| (k, v, variant_table.as_str())),
            )
            .collect();
        let table = with_keys(base, &keys)?;
        let fail = |message: String| StudyError::RunFile {
            origin: point.name(),
            message,
        };
        let mut config = table;
        config.train.task = point.task.clone();
        config.train.seed = point.seed;
        config.train.threads = threads;
        if let Some(steps) = self.steps {
            config.train.steps = steps;
        }
        let config = config
            .with_algo(variant.algo, variant.gamma)
            .map_err(|e| fail(e.to_string()))?;
        config.validate().map_err(|e| fail(e.to_string()))?;
        Ok(config)
    }
}

/// The run file a grid starts from, as a TOML table.
#[derive(Clone, Debug, PartialEq)]
pub struct BaseRunFile {
    /// Its name in messages (`pendulum.toml`, or the path).
    pub origin: String,
    /// Its contents.
    pub table: toml::Table,
}

impl BaseRunFile {
    /// The shipped run file called `run_file`, or else the file at `run_file` (relative to
    /// `grid_dir`).
    ///
    /// # Errors
    /// [`StudyError::RunFile`] when neither exists or the file is not a valid run file.
    pub fn resolve(run_file: &str, grid_dir: &Path) -> Result<Self, StudyError> {
        let (origin, text) = match ShippedRunFile::by_name(run_file) {
            Some(f) => (format!("{}.toml", f.name), f.text.to_string()),
            None => {
                let path = grid_dir.join(run_file);
                let text = std::fs::read_to_string(&path).map_err(|e| StudyError::RunFile {
                    origin: path.display().to_string(),
                    message: format!(
                        "{e} (run_file is neither a shipped run file — pendulum, dmc, fetch — \
                         nor a readable path)"
                    ),
                })?;
                (path.display().to_string(), text)
            }
        };
        let fail = |message: String| StudyError::RunFile {
            origin: origin.clone(),
            message,
        };
        RunConfig::parse(&text, &origin)?;
        let table = toml::from_str(&text).map_err(|e| fail(e.to_string()))?;
        Ok(Self { origin, table })
    }
}

/// The `set` keys of a table as dotted paths to their (non-table) values, in order.
pub fn leaves(table: &toml::Table) -> Vec<(String, toml::Value)> {
    let mut out = Vec::new();
    for (k, v) in table {
        match v {
            toml::Value::Table(t) => {
                out.extend(
                    leaves(t)
                        .into_iter()
                        .map(|(sub, v)| (format!("{k}.{sub}"), v)),
                );
            }
            v => out.push((k.clone(), v.clone())),
        }
    }
    out
}

/// The run file with `keys` (dotted key, value, the table they come from) applied, parsed.
/// An error names the first key the run file rejects on its own, or else lists them all.
fn with_keys(
    base: &BaseRunFile,
    keys: &[(String, toml::Value, &str)],
) -> Result<RunConfig, StudyError> {
    let fail = |key: &str, table: &str, message: String| StudyError::SetKey {
        table: table.to_string(),
        key: key.to_string(),
        message,
    };
    for (key, _, table) in keys {
        if let Some((_, hint)) = OWNED_KEYS.iter().find(|(k, _)| k == key) {
            return Err(fail(key, table, format!("the sweep sets this key: {hint}")));
        }
    }
    let parse = |keys: &[(String, toml::Value, &str)]| {
        let mut t = base.table.clone();
        for (key, value, _) in keys {
            apply_set(&mut t, key, value);
        }
        t.try_into::<RunConfig>()
            .map_err(|e| e.to_string().trim().to_string())
    };
    parse(keys).map_err(|all| {
        keys.iter()
            .find_map(|one| {
                parse(std::slice::from_ref(one))
                    .err()
                    .map(|e| fail(&one.0, one.2, e))
            })
            .unwrap_or_else(|| StudyError::RunFile {
                origin: format!("{} with the set keys", base.origin),
                message: all,
            })
    })
}

/// Sets `key` (dotted: `train.eval_interval`) to `value` in `table`, creating tables on the
/// way; a table value is merged into an existing table key by key.
pub fn apply_set(table: &mut toml::Table, key: &str, value: &toml::Value) {
    let (head, rest) = match key.split_once('.') {
        Some((h, r)) => (h, Some(r)),
        None => (key, None),
    };
    match rest {
        Some(rest) => {
            let entry = table
                .entry(head.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if !entry.is_table() {
                *entry = toml::Value::Table(toml::Table::new());
            }
            let sub = entry.as_table_mut().expect("made a table above");
            apply_set(sub, rest, value);
        }
        None => match (table.get_mut(head), value) {
            (Some(toml::Value::Table(old)), toml::Value::Table(new)) => {
                for (k, v) in new {
                    apply_set(old, k, v);
                }
            }
            _ => {
                table.insert(head.to_string(), value.clone());
            }
        },
    }
}

/// Whether two run configurations describe the same run apart from its length and threads
/// (what a resumed or extended run may change).
pub fn same_run(a: &RunConfig, b: &RunConfig) -> bool {
    let mut b = b.clone();
    b.train.steps = a.train.steps;
    b.train.threads = a.train.threads;
    *a == b
}

/// The configuration as run-file text that parses back to the same value.
///
/// # Errors
/// [`StudyError::RunFile`] if it does not (a setting TOML cannot hold).
pub fn run_file_text(config: &RunConfig, origin: &str) -> Result<String, StudyError> {
    let fail = |message: String| StudyError::RunFile {
        origin: origin.to_string(),
        message,
    };
    let text = toml::to_string(config).map_err(|e| fail(e.to_string()))?;
    let back = RunConfig::parse(&text, origin)?;
    if back != *config {
        return Err(fail("the configuration does not survive TOML".into()));
    }
    Ok(format!(
        "# Written by `egtqc sweep`: the run file this run trains with.\n{text}"
    ))
}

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
}

/// Where a run stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunState {
    /// Finished with the grid's steps.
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
    let summary_steps = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|s| serde_json::from_str::<egtqc_core::trainer::TrainSummary>(&s).ok())
        .map(|summary| summary.steps);
    let checkpoint_step = egtqc_core::checkpoint::load_meta(&dir.join("checkpoint"))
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
    if let Ok((records, _)) = read_records(&dir.join("metrics.jsonl")) {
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

/// One run in a [`SweepStatus`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunStatus {
    /// Run name (`<task>/<variant>/seed<k>`).
    pub name: String,
    /// `done`, `running`, `resume` or `new`.
    pub state: String,
    /// Steps done.
    pub step: u64,
    /// Steps the grid asks for.
    pub target: u64,
    /// While running: the host of its training process, when the marker names one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub host: Option<String>,
    /// While running under Slurm: its job (`<array job>_<task>`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slurm_job: Option<String>,
}

/// Where a sweep stands, with an estimate of the time left.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepStatus {
    /// Runs in the grid.
    pub total: usize,
    /// Finished runs.
    pub done: usize,
    /// Runs being trained now.
    pub running: usize,
    /// Runs not finished and not running (`resumable` of them from a checkpoint).
    pub left: usize,
    /// Of `left`, runs with a checkpoint.
    pub resumable: usize,
    /// Environment steps done, over all runs.
    pub steps_done: u64,
    /// Environment steps of the whole grid.
    pub steps_total: u64,
    /// Median over the runs with metrics of their last window's steps/s (one run's speed).
    pub steps_per_s: Option<f64>,
    /// Seconds left: steps left ÷ (`steps_per_s` × max(running, 1)).
    pub eta_s: Option<f64>,
    /// Every run, in grid order.
    pub runs: Vec<RunStatus>,
}

/// The median of finite values (None when there are none).
fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Aggregates runs `(name, probe, target steps)` into a [`SweepStatus`]; a run whose state
/// cannot be told counts as left.
pub fn summarize(runs: &[(String, RunProbe, u64)]) -> SweepStatus {
    let mut status = SweepStatus {
        total: runs.len(),
        done: 0,
        running: 0,
        left: 0,
        resumable: 0,
        steps_done: 0,
        steps_total: 0,
        steps_per_s: median(runs.iter().filter_map(|r| r.1.steps_per_s).collect()),
        eta_s: None,
        runs: Vec::with_capacity(runs.len()),
    };
    for (name, probe, target) in runs {
        let state = probe.state(*target).unwrap_or(RunState::New);
        match state {
            RunState::Done => status.done += 1,
            RunState::Running => status.running += 1,
            RunState::Resume { .. } => {
                status.left += 1;
                status.resumable += 1;
            }
            RunState::New => status.left += 1,
        }
        let step = probe.progress(state, *target);
        status.steps_done += step;
        status.steps_total += target;
        let marker = probe
            .running
            .as_ref()
            .filter(|_| state == RunState::Running);
        status.runs.push(RunStatus {
            name: name.clone(),
            state: state.label().to_string(),
            step,
            target: *target,
            host: marker.and_then(|m| m.host.clone()),
            slurm_job: marker.and_then(|m| m.slurm_job.clone()),
        });
    }
    let remaining = status.steps_total - status.steps_done;
    status.eta_s = match status.steps_per_s {
        _ if remaining == 0 => Some(0.0),
        Some(rate) if rate > 0.0 => Some(remaining as f64 / (rate * status.running.max(1) as f64)),
        _ => None,
    };
    status
}

#[cfg(test)]
mod tests {
    use super::*;

    const GRID: &str = r#"
[sweep]
run_file = "pendulum"
tasks = ["pendulum", "dmc:walker-walk"]
seeds = [0, 1]
steps = 600
[sweep.set]
"train.eval_interval" = 200
learner.batch_size = 64
[[sweep.variant]]
name = "eg-tqc"
algo = "eg-tqc"
[[sweep.variant]]
name = "tqc-0.98"
algo = "tqc"
gamma = 0.98
"#;

    fn grid() -> Grid {
        Grid::parse(GRID, "grid.toml").unwrap()
    }

    fn base() -> BaseRunFile {
        BaseRunFile::resolve("pendulum", Path::new(".")).unwrap()
    }

    #[test]
    fn points_are_seed_major_with_stable_folders() {
        let points = grid().points();
        assert_eq!(points.len(), 8);
        assert_eq!(points[0].name(), "pendulum/eg-tqc/seed0");
        assert_eq!(points[3].name(), "dmc_walker-walk/tqc-0.98/seed0");
        assert_eq!(points[4].seed, 1);
        assert_eq!(
            points[3].rel_dir(),
            Path::new("dmc_walker-walk/tqc-0.98/seed0")
        );
    }

    #[test]
    fn a_point_resolves_to_the_run_file_with_the_grid_applied() {
        let g = grid();
        let c = g.config(&base(), &g.points()[1], 3).unwrap();
        assert_eq!(c.train.task, "pendulum");
        assert_eq!((c.train.steps, c.train.seed, c.train.threads), (600, 0, 3));
        assert_eq!(c.train.eval_interval, 200);
        assert_eq!(c.learner.batch_size, 64);
        assert_eq!(c.algo(), Algo::Tqc);
        assert_eq!(
            c.learner.discount,
            egtqc_core::discount::DiscountConfig::Fixed { gamma: 0.98 }
        );
        // The shipped file's other settings stay.
        assert_eq!(c.train.checkpoint_interval, 5000);
        let text = run_file_text(&c, "run.toml").unwrap();
        assert_eq!(RunConfig::parse(&text, "run.toml").unwrap(), c);
    }

    #[test]
    fn unknown_keys_are_named() {
        let bad = GRID.replace("steps = 600", "steps = 600\nstpes = 3");
        let e = Grid::parse(&bad, "g.toml").unwrap_err().to_string();
        assert!(e.contains("stpes") && e.contains("g.toml"), "{e}");
        let bad = GRID.replace("algo = \"tqc\"", "algo = \"tqc\"\ngama = 0.9");
        let e = Grid::parse(&bad, "g.toml").unwrap_err().to_string();
        assert!(e.contains("gama"), "{e}");
        let bad = GRID.replace("\"train.eval_interval\"", "\"train.eval_intervl\"");
        let g = Grid::parse(&bad, "g.toml").unwrap();
        let e = g
            .config(&base(), &g.points()[0], 1)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("[sweep.set] `train.eval_intervl`") && e.contains("eval_intervl"),
            "{e}"
        );
        let bad = GRID.replace("\"train.eval_interval\"", "\"train.seed\"");
        let g = Grid::parse(&bad, "g.toml").unwrap();
        let e = g
            .config(&base(), &g.points()[0], 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("sweep.seeds"), "{e}");
    }

    #[test]
    fn invalid_grids_are_refused() {
        for (from, to, needle) in [
            ("seeds = [0, 1]", "seeds = [0, 0]", "twice"),
            ("seeds = [0, 1]", "seeds = []", "empty"),
            ("name = \"tqc-0.98\"", "name = \"eg-tqc\"", "two variants"),
            ("name = \"tqc-0.98\"", "name = \"a/b\"", "variant name"),
            (
                "\"pendulum\", \"dmc",
                "\"a:b\", \"a_b\", \"dmc",
                "folder name",
            ),
        ] {
            let e = Grid::parse(&GRID.replace(from, to), "g.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{from} → {to}: {e}");
        }
    }

    #[test]
    fn only_extensions_of_a_grid_are_accepted() {
        let old = grid();
        let mut new = old.clone();
        new.seeds.push(7);
        new.tasks.push("dmc:walker-run".into());
        new.steps = Some(1000);
        new.variants.push(Variant {
            name: "tqc-0.97".into(),
            algo: Algo::Tqc,
            gamma: Some(0.97),
            set: toml::Table::new(),
        });
        new.check_extends(&old).unwrap();
        let mut changed = old.clone();
        changed.variants[1].gamma = Some(0.99);
        let e = changed.check_extends(&old).unwrap_err().to_string();
        assert!(e.contains("\"tqc-0.98\" differs"), "{e}");
        let mut fewer = old.clone();
        fewer.steps = Some(100);
        assert!(fewer.check_extends(&old).is_err());
        let mut set = old.clone();
        set.set.insert("train.eval_episodes".into(), 3.into());
        assert!(set.check_extends(&old).is_err());
        // The grid survives its own TOML.
        assert_eq!(Grid::parse(&old.to_toml(), "copy").unwrap(), old);
    }

    #[test]
    fn nested_and_dotted_set_keys_merge() {
        let mut t: toml::Table =
            toml::from_str("[learner.discount]\nmode = \"fixed\"\ngamma = 0.9\n").unwrap();
        apply_set(&mut t, "learner.discount.gamma", &0.95.into());
        let sub: toml::Table = toml::from_str("batch_size = 3").unwrap();
        apply_set(&mut t, "learner", &toml::Value::Table(sub));
        assert_eq!(t["learner"]["discount"]["gamma"].as_float(), Some(0.95));
        assert_eq!(t["learner"]["discount"]["mode"].as_str(), Some("fixed"));
        assert_eq!(t["learner"]["batch_size"].as_integer(), Some(3));
    }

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
    fn status_counts_runs_and_estimates_the_time_left() {
        let p = |summary, ckpt, pid: Option<u32>, latest, rate| RunProbe {
            summary_steps: summary,
            checkpoint_step: ckpt,
            running: pid.map(|pid| RunMarker {
                pid,
                host: Some("node07".into()),
                slurm_job: Some("4711_3".into()),
            }),
            latest_step: latest,
            steps_per_s: rate,
            run_file: None,
        };
        let runs = vec![
            (
                "a".into(),
                p(Some(100), Some(100), None, Some(100), Some(10.0)),
                100,
            ),
            (
                "b".into(),
                p(None, Some(40), Some(9), Some(60), Some(30.0)),
                100,
            ),
            (
                "c".into(),
                p(None, Some(20), None, Some(30), Some(20.0)),
                100,
            ),
            ("d".into(), p(None, None, None, None, None), 100),
        ];
        let s = summarize(&runs);
        assert_eq!(
            (s.total, s.done, s.running, s.left, s.resumable),
            (4, 1, 1, 2, 1)
        );
        assert_eq!((s.steps_done, s.steps_total), (100 + 60 + 20, 400));
        assert_eq!(s.steps_per_s, Some(20.0));
        // 220 steps left at 20 steps/s on one running run.
        assert_eq!(s.eta_s, Some(11.0));
        assert_eq!(s.runs[2].state, "resume");
        assert_eq!(
            (s.runs[1].host.as_deref(), s.runs[1].slurm_job.as_deref()),
            (Some("node07"), Some("4711_3"))
        );
        assert_eq!((&s.runs[2].host, &s.runs[2].slurm_job), (&None, &None));
        assert_eq!(summarize(&runs[..1]).eta_s, Some(0.0));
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

    #[test]
    fn same_run_ignores_length_and_threads_only() {
        let g = grid();
        let a = g.config(&base(), &g.points()[0], 1).unwrap();
        let mut b = a.clone();
        b.train.steps = 9;
        b.train.threads = 4;
        assert!(same_run(&a, &b));
        b.train.eval_episodes = 1;
        assert!(!same_run(&a, &b));
    }
}
