//! The grid file of `egtqc sweep` (tasks × variants × seeds over one run file), the runs
//! it expands to and each run's resolved configuration: the sweep's planning, as data.
//!
//! Everything here is deterministic and free of processes, so the planning is unit tested
//! without starting a run; [`super::pool`] and [`super::slurm`] start the runs, and
//! [`super::layout`] says where a sweep folder keeps them and what a run folder shows.
//!
//! Why in the CLI, beside the sweep, and not in `egtqc_analysis` (where it was): only the
//! sweep plans with a grid (`egtqc report` needs just two of [`super::layout`]'s file names),
//! and the analysis crate links MuJoCo. Nothing of the analysis crate needs a grid either:
//! what a report needs of a run (task, variant, seed, evaluations, provenance) is that crate's
//! own fact type, `egtqc_analysis::aggregate::RawRun`, which `egtqc report` and the sweep's
//! [`super::record`] fill from a run folder, so no piece of the planning stayed behind.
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

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use egtqc_core::run_config::{Algo, RunConfig, RunConfigError, ShippedRunFile};
use serde::Deserialize;
use thiserror::Error;

/// Keys of the run file that the grid and the sweep own.
pub(crate) const OWNED_KEYS: [(&str, &str); 4] = [
    ("train.task", "list the tasks in sweep.tasks"),
    ("train.seed", "list the seeds in sweep.seeds"),
    ("train.steps", "use sweep.steps"),
    ("train.threads", "use `egtqc sweep --threads`"),
];

/// Problems with a grid, its run file, or a sweep folder.
#[derive(Debug, Error)]
pub enum GridError {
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

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> GridError + '_ {
    move |source| GridError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// One learner setting of a sweep.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// Folder and legend name (letters, digits, `.`, `_`, `-`).
    pub name: String,
    /// `eg-tqc` or `tqc`.
    pub algo: Algo,
    /// tqc: the fixed γ; eg-tqc: the initial γ_H (see [`RunConfig::with_algo`]).
    #[serde(default)]
    pub gamma: Option<f64>,
    /// Run-file keys for this variant only, applied after the grid's `set`.
    #[serde(default)]
    pub set: toml::Table,
}

/// The `[sweep]` table of a grid file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// A shipped run file by name, or a path (relative to the grid file's folder).
    pub run_file: String,
    /// Task registry names.
    pub tasks: Vec<String>,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Environment steps of every run (default: the run file's).
    #[serde(default)]
    pub steps: Option<u64>,
    /// Run-file keys (dotted) set for every run.
    #[serde(default)]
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
    /// [`GridError::Parse`] for invalid TOML and unknown or mistyped keys (named),
    /// [`GridError::Invalid`] for empty lists, duplicates and bad names.
    pub fn parse(text: &str, origin: &str) -> Result<Self, GridError> {
        let file: GridFile = toml::from_str(text).map_err(|e| GridError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        file.sweep.validate(origin)?;
        Ok(file.sweep)
    }

    /// Reads and parses a grid file.
    ///
    /// # Errors
    /// See [`Grid::parse`]; [`GridError::Io`] when it cannot be read.
    pub fn load(path: &Path) -> Result<Self, GridError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        Self::parse(&text, &path.display().to_string())
    }

    fn validate(&self, origin: &str) -> Result<(), GridError> {
        let invalid = |message: String| GridError::Invalid {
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
    /// [`GridError::Changed`] naming the first difference.
    pub fn check_extends(&self, old: &Grid) -> Result<(), GridError> {
        let changed = |what: String| Err(GridError::Changed(what));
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
    /// A `set` key the run file rejects ([`GridError::SetKey`], naming it), or an invalid
    /// resulting configuration ([`GridError::RunFile`]).
    pub fn config(
        &self,
        base: &BaseRunFile,
        point: &Point,
        threads: usize,
    ) -> Result<RunConfig, GridError> {
        let variant = self
            .variant(&point.variant)
            .ok_or_else(|| GridError::RunFile {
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
        let fail = |message: String| GridError::RunFile {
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
    /// [`GridError::RunFile`] when neither exists or the file is not a valid run file.
    pub fn resolve(run_file: &str, grid_dir: &Path) -> Result<Self, GridError> {
        let (origin, text) = match ShippedRunFile::by_name(run_file) {
            Some(f) => (format!("{}.toml", f.name), f.text.to_string()),
            None => {
                let path = grid_dir.join(run_file);
                let text = std::fs::read_to_string(&path).map_err(|e| GridError::RunFile {
                    origin: path.display().to_string(),
                    message: format!(
                        "{e} (run_file is neither a shipped run file — pendulum, dmc, fetch — \
                         nor a readable path)"
                    ),
                })?;
                (path.display().to_string(), text)
            }
        };
        let fail = |message: String| GridError::RunFile {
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
) -> Result<RunConfig, GridError> {
    let fail = |key: &str, table: &str, message: String| GridError::SetKey {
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
            .unwrap_or_else(|| GridError::RunFile {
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
/// [`GridError::RunFile`] if it does not (a setting TOML cannot hold).
pub fn run_file_text(config: &RunConfig, origin: &str) -> Result<String, GridError> {
    let fail = |message: String| GridError::RunFile {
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
