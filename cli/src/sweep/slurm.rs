//! `egtqc sweep --slurm`: the runs of a grid that are not done, as one Slurm job array.
//!
//! Array task `i` runs `egtqc sweep GRID --out DIR --run NAME_i`, which trains (or resumes, or
//! skips) that one run with the local pool's code ([`super::pool`]), so a submission resumes
//! exactly as a local sweep does: submitting again skips the finished runs and resumes the
//! interrupted ones from their checkpoints. The script is a pure function of what is
//! submitted ([`script`]), kept in `DIR/slurm/array-<job id>.sh`; Slurm writes each task's
//! own output to `DIR/slurm/<job id>_<task>.out`, the run's output goes to its `train.log`.
//! Both `DIR` and the `egtqc` binary must be on a file system the compute nodes share.
//!
//! Slurm is reached through its commands only: `sbatch --parsable` submits, `squeue` tells
//! which tasks of the submitted arrays are still queued or running.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::fs;
use std::io::ErrorKind;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::str::FromStr;

use anyhow::{bail, Context, Result};

use super::grid::{BaseRunFile, Grid};
use super::layout::{RunMarker, RunState, GRID_FILE, RESULTS_FILE, SLURM_DIR};
use super::live::Liveness;
use super::{plan, refuse_running, Lock, Sources, SweepArgs};

/// Options the script sets itself, with what to use instead.
const OWNED: [(&str, &str); 5] = [
    ("array", "the array lists the runs that are not done"),
    ("cpus-per-task", "use --threads"),
    ("ntasks", "each array task is one run"),
    ("output", "Slurm's output goes to DIR/slurm/%A_%a.out"),
    ("error", "Slurm's output goes to DIR/slurm/%A_%a.out"),
];

/// The job states in which a task may still write into its run folder.
const ACTIVE_STATES: &str = "PENDING,CONFIGURING,RUNNING,SUSPENDED,STOPPED,COMPLETING,REQUEUED,\
                             REQUEUE_HOLD,RESIZING,SIGNALING,STAGE_OUT";

/// One `--slurm-arg KEY=VALUE` (or `KEY`): an `#SBATCH --KEY=VALUE` line of the script.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SlurmArg {
    /// sbatch's long option, without `--` (`partition`, `time`, `account`).
    pub key: String,
    /// Its value; None for a flag (`exclusive`).
    pub value: Option<String>,
}

impl FromStr for SlurmArg {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (key, value) = match s.split_once('=') {
            Some((k, v)) => (k, Some(v)),
            None => (s, None),
        };
        let key = key.trim_start_matches('-');
        if key.len() < 2
            || !key
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(format!(
                "{s:?}: KEY=VALUE with KEY one of sbatch's long options (partition, time, \
                 account, qos, mem, …)"
            ));
        }
        if let Some((_, hint)) = OWNED.iter().find(|(k, _)| *k == key) {
            return Err(format!("--{key} is set by the sweep: {hint}"));
        }
        if let Some(v) = value {
            if v.is_empty() || !sbatch_safe(v) {
                return Err(format!(
                    "{s:?}: the value must be one word (no spaces, quotes or '#')"
                ));
            }
        }
        Ok(Self {
            key: key.to_string(),
            value: value.map(str::to_string),
        })
    }
}

/// Whether `s` survives an `#SBATCH` line as one word.
fn sbatch_safe(s: &str) -> bool {
    !s.chars()
        .any(|c| c.is_whitespace() || matches!(c, '"' | '\'' | '#' | '\\'))
}

/// `s` quoted for bash.
fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// What one submission asks Slurm for.
pub struct ArraySpec<'a> {
    /// The `egtqc` binary each task runs.
    pub exe: &'a Path,
    /// The grid file (absolute).
    pub grid: &'a Path,
    /// The sweep folder (absolute).
    pub out: &'a Path,
    /// `--results` (absolute), when the sweep records into a file of its own.
    pub results: Option<&'a Path>,
    /// The runs (names), in array order: task `i` trains `runs[i]`.
    pub runs: &'a [String],
    /// `--threads` of new runs, and the CPUs of each task.
    pub threads: usize,
    /// At most this many tasks at once (`%N`).
    pub max_running: Option<usize>,
    /// `--slurm-arg` options, in order.
    pub args: &'a [SlurmArg],
}

/// The sbatch script of `spec`.
///
/// # Errors
/// A sweep folder whose path an `#SBATCH` line cannot hold (spaces, quotes), or no runs.
pub fn script(spec: &ArraySpec) -> Result<String> {
    let out = spec.out.display().to_string();
    if !sbatch_safe(&out) {
        bail!("--out {out}: Slurm's #SBATCH lines split at spaces and quotes; use a plain path");
    }
    if spec.runs.is_empty() {
        bail!("no runs to submit");
    }
    let mut s = String::from("#!/bin/bash\n");
    if !spec.args.iter().any(|a| a.key == "job-name") {
        let name = spec
            .out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .filter(|n| sbatch_safe(n))
            .unwrap_or_else(|| "sweep".into());
        writeln!(s, "#SBATCH --job-name=egtqc-sweep-{name}")?;
    }
    let throttle = spec
        .max_running
        .map(|n| format!("%{n}"))
        .unwrap_or_default();
    writeln!(s, "#SBATCH --array=0-{}{throttle}", spec.runs.len() - 1)?;
    writeln!(s, "#SBATCH --ntasks=1")?;
    writeln!(s, "#SBATCH --cpus-per-task={}", spec.threads)?;
    writeln!(s, "#SBATCH --output={out}/{SLURM_DIR}/%A_%a.out")?;
    for a in spec.args {
        match &a.value {
            Some(v) => writeln!(s, "#SBATCH --{}={v}", a.key)?,
            None => writeln!(s, "#SBATCH --{}", a.key)?,
        }
    }
    writeln!(
        s,
        "# Written by `egtqc sweep --slurm`: array task i trains run i below (the runs of\n\
         # {out} not done at submission) as a local sweep's worker does: into its run\n\
         # folder, resuming from its checkpoint, skipping it once it is done."
    )?;
    s += "set -eu\nruns=(\n";
    for r in spec.runs {
        writeln!(s, "  {}", sh_quote(r))?;
    }
    s += ")\n";
    let results = spec
        .results
        .map(|f| format!(" --results {}", sh_quote(&f.display().to_string())))
        .unwrap_or_default();
    writeln!(
        s,
        "exec {} sweep {} --out {}{results} --threads {} --run \"${{runs[$SLURM_ARRAY_TASK_ID]}}\"",
        sh_quote(&spec.exe.display().to_string()),
        sh_quote(&spec.grid.display().to_string()),
        sh_quote(&out),
        spec.threads
    )?;
    Ok(s)
}

/// Which tasks (`<job>_<task>`) of the jobs `jobs` Slurm has queued or running; None when
/// `squeue` cannot be run or fails.
pub fn active_tasks(jobs: &[String]) -> Option<BTreeSet<String>> {
    let out = Command::new("squeue")
        .args(["--noheader", "--array", "--format=%i"])
        .arg(format!("--jobs={}", jobs.join(",")))
        .arg(format!("--states={ACTIVE_STATES}"))
        .output()
        .ok()?;
    if !out.status.success() {
        // Jobs that ended long ago are no longer known: nothing of them is queued.
        let known = !String::from_utf8_lossy(&out.stderr).contains("Invalid job id");
        return (!known).then(BTreeSet::new);
    }
    Some(
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .map(str::to_string)
            .collect(),
    )
}

/// The array jobs submitted for a sweep folder, and what Slurm still has of them.
pub struct Queue {
    /// Job ids, in order of submission (from `DIR/slurm/array-<id>.sh`).
    pub jobs: Vec<String>,
    /// Their tasks that are queued or running; None when Slurm cannot be asked.
    pub active: Option<BTreeSet<String>>,
}

impl Queue {
    /// The submissions of `out`; None when it has none (`squeue` is then not run).
    pub fn of(out: &Path) -> Option<Self> {
        let mut jobs: Vec<u64> = fs::read_dir(out.join(SLURM_DIR))
            .ok()?
            .filter_map(|e| {
                let name = e.ok()?.file_name().into_string().ok()?;
                name.strip_prefix("array-")?
                    .strip_suffix(".sh")?
                    .parse()
                    .ok()
            })
            .collect();
        if jobs.is_empty() {
            return None;
        }
        jobs.sort_unstable();
        let jobs: Vec<String> = jobs.iter().map(u64::to_string).collect();
        let active = active_tasks(&jobs);
        Some(Self { jobs, active })
    }

    /// One line: the jobs and how many of their tasks Slurm still has.
    pub fn describe(&self) -> String {
        let jobs = self.jobs.join(", ");
        match &self.active {
            Some(a) if a.is_empty() => format!("slurm: array jobs {jobs}: none queued or running"),
            Some(a) => format!(
                "slurm: array jobs {jobs}: {} tasks queued or running",
                a.len()
            ),
            None => format!("slurm: array jobs {jobs}: squeue cannot tell what is queued"),
        }
    }

    /// Refuses to start runs while tasks of these arrays are queued or running; where Slurm
    /// cannot be asked, refuses if `strict`, else warns.
    pub fn check(&self, strict: bool) -> Result<()> {
        match &self.active {
            Some(a) if a.is_empty() => Ok(()),
            Some(a) => bail!(
                "Slurm still has {} tasks of this sweep's array jobs ({}) queued or running; \
                 wait for them (`squeue -j {}`) or cancel them (`scancel`)",
                a.len(),
                self.jobs.join(", "),
                self.jobs.join(",")
            ),
            None if strict => bail!(
                "cannot ask Slurm (`squeue`) whether this sweep's array jobs {} are over",
                self.jobs.join(", ")
            ),
            None => {
                eprintln!(
                    "sweep: warning: cannot ask Slurm whether the array jobs {} of this folder \
                     are over (no `squeue` here?); make sure they are",
                    self.jobs.join(", ")
                );
                Ok(())
            }
        }
    }
}

/// `sbatch --parsable SCRIPT`: the job id.
fn sbatch(script: &Path) -> Result<String> {
    let out = match Command::new("sbatch")
        .arg("--parsable")
        .arg(script)
        .output()
    {
        Err(e) if e.kind() == ErrorKind::NotFound => bail!(
            "`sbatch` is not on PATH: --slurm submits through Slurm's sbatch, so run it where \
             Slurm's commands are (a cluster's login node), or drop --slurm for a local pool"
        ),
        r => r.context("running sbatch")?,
    };
    if !out.status.success() {
        bail!(
            "sbatch failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // `--parsable` prints `<job id>` or `<job id>;<cluster>`.
    let id = text.trim().split(';').next().unwrap_or_default();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        bail!("sbatch printed {:?}, not a job id", text.trim());
    }
    Ok(id.to_string())
}

/// `egtqc sweep GRID --out DIR --slurm [--dry-run]`: submits the runs that are not done as
/// one array (or, with `--dry-run`, prints its script).
pub fn submit(args: &SweepArgs, grid: &Grid, base: &BaseRunFile, text: &str) -> Result<()> {
    let out = if args.dry_run {
        std::path::absolute(&args.out)?
    } else {
        fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        fs::canonicalize(&args.out)?
    };
    let _lock = if args.dry_run {
        None
    } else {
        Some(Lock::take(&out)?)
    };
    if let Some(q) = Queue::of(&out) {
        q.check(!args.dry_run)?;
    }
    let live = Liveness::here();
    let results = match &args.results {
        Some(f) => Some(std::path::absolute(f)?),
        None => None,
    };
    let results_file = results.clone().unwrap_or_else(|| out.join(RESULTS_FILE));
    let alive = |m: &RunMarker, d: &Path| live.alive(m, d);
    let from = Sources::read(&out, results_file, &alive)?;
    let plan = plan(grid, base, &from, args.threads, grid.points())?;
    refuse_running(&plan)?;
    let todo: Vec<_> = plan.iter().filter(|p| p.state != RunState::Done).collect();
    for p in &todo {
        if let Some(note) = &p.note {
            eprintln!("{}: {note}", p.point.name());
        }
    }
    if todo.is_empty() {
        println!(
            "sweep: all {} runs of {} are done; nothing to submit",
            plan.len(),
            out.display()
        );
        return Ok(());
    }
    let runs: Vec<String> = todo.iter().map(|p| p.point.name()).collect();
    let grid_path = fs::canonicalize(&args.grid)?;
    let exe = std::env::current_exe().context("locating the egtqc binary")?;
    let spec = ArraySpec {
        exe: &exe,
        grid: &grid_path,
        out: &out,
        results: results.as_deref(),
        runs: &runs,
        // A resumed run keeps the threads of its run.toml.
        threads: todo
            .iter()
            .map(|p| p.config.train.threads)
            .max()
            .unwrap_or(args.threads),
        max_running: args.workers,
        args: &args.slurm_arg,
    };
    let script = script(&spec)?;
    let done = plan.len() - todo.len();
    if args.dry_run {
        eprintln!(
            "sweep: {} runs, {done} done already; would submit {} array tasks:",
            plan.len(),
            todo.len()
        );
        print!("{script}");
        return Ok(());
    }
    fs::write(out.join(GRID_FILE), text)?;
    let dir = out.join(SLURM_DIR);
    fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let pending = dir.join("submit.sh");
    fs::write(&pending, &script)?;
    let job = sbatch(&pending).inspect_err(|_| {
        let _ = fs::remove_file(&pending);
    })?;
    let kept: PathBuf = dir.join(format!("array-{job}.sh"));
    fs::rename(&pending, &kept)?;
    println!(
        "sweep: submitted Slurm array job {job}: {} tasks, one per run not done ({done} of {} \
         done already)",
        todo.len(),
        plan.len()
    );
    println!(
        "logs: each run's train.log; Slurm's output of task i in {}/{job}_i.out; script {}",
        dir.display(),
        kept.display()
    );
    println!(
        "follow: egtqc sweep {} --out {} --status",
        args.grid.display(),
        args.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_script_lists_the_runs_as_array_tasks() {
        let runs = [
            "pendulum/eg-tqc/seed0".to_string(),
            "pendulum/tqc/seed0".into(),
        ];
        let args = [
            "partition=debug".parse().unwrap(),
            "time=0-01:00:00".parse().unwrap(),
            "--exclusive".parse().unwrap(),
        ];
        let spec = ArraySpec {
            exe: Path::new("/opt/egtqc/bin/egtqc"),
            grid: Path::new("/home/me/grid.toml"),
            out: Path::new("/scratch/study"),
            results: None,
            runs: &runs,
            threads: 2,
            max_running: Some(8),
            args: &args,
        };
        assert_eq!(
            script(&spec).unwrap(),
            "#!/bin/bash
#SBATCH --job-name=egtqc-sweep-study
#SBATCH --array=0-1%8
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=2
#SBATCH --output=/scratch/study/slurm/%A_%a.out
#SBATCH --partition=debug
#SBATCH --time=0-01:00:00
#SBATCH --exclusive
# Written by `egtqc sweep --slurm`: array task i trains run i below (the runs of
# /scratch/study not done at submission) as a local sweep's worker does: into its run
# folder, resuming from its checkpoint, skipping it once it is done.
set -eu
runs=(
  'pendulum/eg-tqc/seed0'
  'pendulum/tqc/seed0'
)
exec '/opt/egtqc/bin/egtqc' sweep '/home/me/grid.toml' --out '/scratch/study' --threads 2 --run \"${runs[$SLURM_ARRAY_TASK_ID]}\"
"
        );
        let named = ["job-name=mine".parse().unwrap()];
        let spec = ArraySpec {
            runs: &runs[..1],
            max_running: None,
            args: &named,
            ..spec
        };
        let text = script(&spec).unwrap();
        assert!(text.contains("#SBATCH --array=0-0\n"), "{text}");
        assert!(text.contains("#SBATCH --job-name=mine\n"), "{text}");
        assert!(!text.contains("egtqc-sweep-"), "{text}");
        // A sweep recording into a file of its own has its tasks record there too.
        let kept = ArraySpec {
            results: Some(Path::new("/home/me/study's results.csv")),
            ..spec
        };
        assert!(script(&kept).unwrap().contains(
            "--out '/scratch/study' --results '/home/me/study'\\''s results.csv' --threads 2"
        ));
        let spaced = ArraySpec {
            out: Path::new("/my study"),
            ..spec
        };
        assert!(script(&spaced)
            .unwrap_err()
            .to_string()
            .contains("plain path"));
    }

    #[test]
    fn slurm_args_are_checked() {
        let a: SlurmArg = "account=proj42".parse().unwrap();
        assert_eq!(
            (a.key.as_str(), a.value.as_deref()),
            ("account", Some("proj42"))
        );
        for (bad, needle) in [
            ("array=0-3", "set by the sweep"),
            ("cpus-per-task=4", "--threads"),
            ("comment=two words", "one word"),
            ("p=debug", "long options"),
            ("partition=", "one word"),
        ] {
            let e = bad.parse::<SlurmArg>().unwrap_err();
            assert!(e.contains(needle), "{bad}: {e}");
        }
    }

    #[test]
    fn quoting_survives_quotes() {
        assert_eq!(sh_quote("a'b"), r"'a'\''b'");
    }
}
