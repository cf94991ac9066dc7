//! `egtqc demo`: the whole system on one task, end to end, in three timed phases:
//!
//! 1. `train`: trains an EG-TQC policy (or reuses the checkpoint of an earlier demo); with
//!    `--policy zoo/<task>` (or any checkpoint) it is `policy` instead: no training, the
//!    given policy is checked and copied to `OUT/policy/checkpoint`, so the node's online
//!    checkpoint lands beside the copy (`OUT/policy/checkpoint-online`) and never inside
//!    `zoo/`;
//! 2. `serve+record`: launches `launch_configs/system.launch.yaml`: sim_bridge runs the task
//!    in real time, egtqc_node drives it with the policy and keeps learning, both record the
//!    session;
//! 3. `evaluate`: evaluates the recorded session against the policy it started from
//!    (`egtqc bag eval`);
//!
//! then says where the checkpoint, the online checkpoint, the bags and the report are, and
//! prints how long each phase took. Each phase starts with a header `=== demo N/M NAME: what`
//! and ends with `=== demo N/M NAME: done in DURATION` (on stderr); `OUT/timings.json` holds
//! the phases' seconds (rewritten after each phase). `cargo xtask demo` runs its own phases
//! (`provision`, `build`) first and passes their times in with the hidden
//! `--prior-phase NAME=SECONDS`, so the numbering, the table and timings.json cover them too.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use egtqc_core::run_config::{RunConfig, ShippedRunFile};
use egtqc_core::trainer::{train, TrainOptions};
use egtqc_summary::RunDir;

use crate::zoo::Policy;

/// Options of `egtqc demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Task (default fetch:reach, which learns in a few minutes on 2 cores; with --policy,
    /// the policy's task).
    #[arg(long)]
    task: Option<String>,
    /// Skip training: serve this trained policy, a zoo entry (`zoo/fetch-reach`) or a
    /// checkpoint folder (a run's `checkpoint/` or the run folder). It is copied into
    /// OUT/policy, so the online checkpoint is written there.
    #[arg(long, conflicts_with_all = ["train_steps", "reuse"])]
    policy: Option<PathBuf>,
    /// Training steps before going online (default: 10000 for Fetch tasks, else the
    /// shipped configuration's).
    #[arg(long)]
    train_steps: Option<u64>,
    /// Seconds the policy drives the simulated robot online, learning and recording.
    #[arg(long, default_value_t = 60.0)]
    online_seconds: f64,
    /// Reuse OUT/train/checkpoint when it exists instead of training again.
    #[arg(long)]
    reuse: bool,
    /// Output folder.
    #[arg(long, default_value = "runs/demo")]
    out: PathBuf,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Launch file to run (default: the repository's launch_configs/system.launch.yaml).
    #[arg(long)]
    launch_file: Option<PathBuf>,
    /// A phase that ran before this command, as NAME=SECONDS (`cargo xtask demo` passes its
    /// provision and build times); numbered, tabulated and saved with the demo's own.
    #[arg(long = "prior-phase", hide = true, value_parser = parse_phase)]
    prior_phase: Vec<PhaseTime>,
}

/// How long one phase took.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseTime {
    name: String,
    seconds: f64,
}

/// Parses `NAME=SECONDS`.
fn parse_phase(text: &str) -> std::result::Result<PhaseTime, String> {
    let (name, seconds) = text
        .split_once('=')
        .ok_or_else(|| format!("`{text}` is not NAME=SECONDS"))?;
    let seconds: f64 = seconds
        .parse()
        .map_err(|e| format!("`{seconds}` in `{text}` is not a number of seconds: {e}"))?;
    if name.is_empty() || !(seconds.is_finite() && seconds >= 0.0) {
        return Err(format!("`{text}` is not NAME=SECONDS with SECONDS >= 0"));
    }
    Ok(PhaseTime {
        name: name.to_string(),
        seconds,
    })
}

/// The phases `egtqc demo` runs itself, in order.
const OWN_PHASES: [&str; 3] = ["train", "serve+record", "evaluate"];

/// `12.3 s` below a minute, else `4 min 05 s`.
fn format_duration(seconds: f64) -> String {
    if seconds < 59.95 {
        format!("{seconds:.1} s")
    } else {
        let whole = seconds.round() as u64;
        format!("{} min {:02} s", whole / 60, whole % 60)
    }
}

/// The numbered phases of the demo: prints their headers, times them, and keeps
/// `OUT/timings.json` up to date.
struct Phases {
    done: Vec<PhaseTime>,
    count: usize,
    file: PathBuf,
}

impl Phases {
    fn new(prior: Vec<PhaseTime>, file: PathBuf) -> Self {
        let count = prior.len() + OWN_PHASES.len();
        Phases {
            done: prior,
            count,
            file,
        }
    }

    /// Runs the next phase, `name`, described by `what`.
    fn run<T>(&mut self, name: &str, what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let n = self.done.len() + 1;
        eprintln!("\n=== demo {n}/{} {name}: {what}", self.count);
        let start = Instant::now();
        let value = f()?;
        let seconds = start.elapsed().as_secs_f64();
        eprintln!(
            "=== demo {n}/{} {name}: done in {}",
            self.count,
            format_duration(seconds)
        );
        self.done.push(PhaseTime {
            name: name.to_string(),
            seconds,
        });
        self.write()?;
        Ok(value)
    }

    fn total_seconds(&self) -> f64 {
        self.done.iter().map(|p| p.seconds).sum()
    }

    /// `{"phases": [{"number", "name", "seconds"}...], "total_seconds", "complete"}`.
    fn write(&self) -> Result<()> {
        let phases: Vec<_> = self
            .done
            .iter()
            .enumerate()
            .map(
                |(i, p)| serde_json::json!({"number": i + 1, "name": p.name, "seconds": p.seconds}),
            )
            .collect();
        let json = serde_json::json!({
            "phases": phases,
            "total_seconds": self.total_seconds(),
            "complete": self.done.len() == self.count,
        });
        let text = serde_json::to_string_pretty(&json)? + "\n";
        std::fs::write(&self.file, text).with_context(|| format!("writing {}", self.file.display()))
    }

    /// The table of phase durations and their total.
    fn table(&self) -> String {
        let mut s = String::from("=== demo: time per phase\n");
        let width = self
            .done
            .iter()
            .map(|p| p.name.len())
            .max()
            .unwrap_or(0)
            .max(5);
        for (i, p) in self.done.iter().enumerate() {
            s += &format!(
                "  {}/{}  {:<width$}  {:>12}\n",
                i + 1,
                self.count,
                p.name,
                format_duration(p.seconds)
            );
        }
        let pad = " ".repeat(self.count.to_string().len() * 2 + 1);
        s += &format!(
            "  {pad}  {:<width$}  {:>12}\n",
            "total",
            format_duration(self.total_seconds())
        );
        s
    }
}

/// The demo's run of `task`: the shipped run file of its family, Fetch's shortened to 10 000
/// steps (enough for `fetch:reach` to learn in a few minutes on 2 cores).
///
/// The shortening follows the run file it shortens rather than a parsed
/// [`egtqc_tasks::TaskId`]: a misspelt `fetch:` task gets Fetch's run file, so its phase header
/// says 10 000 steps as it always did before training refuses the name.
fn config_for(task: &str) -> Result<RunConfig> {
    let file = ShippedRunFile::for_task(task);
    let mut config = file.config_for(task)?;
    if file.name == "fetch" {
        config.train.steps = 10_000;
    }
    Ok(config)
}

fn default_launch_file() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest
        .parent()
        .unwrap_or(manifest)
        .join("launch_configs/system.launch.yaml")
}

/// The task the demo runs when neither `--task` nor `--policy` names one.
const DEFAULT_TASK: &str = "fetch:reach";

/// Where the demo's policy comes from.
enum Source {
    /// Trained (or reused) in `OUT/train`.
    Trained { train_dir: PathBuf },
    /// `--policy`: a trained policy from elsewhere, copied into `OUT/policy`.
    Given(Policy),
}

pub fn run(args: DemoArgs) -> Result<()> {
    if !(args.online_seconds.is_finite() && args.online_seconds > 0.0) {
        bail!("--online-seconds must be > 0");
    }
    // A --policy that is no checkpoint fails here, before anything is written or launched.
    let (source, task, checkpoint) = match &args.policy {
        Some(path) => {
            let policy = Policy::resolve(path, args.task.as_deref())?;
            let task = policy.task.clone();
            let checkpoint = RunDir::new(args.out.join("policy")).checkpoint();
            (Source::Given(policy), task, checkpoint)
        }
        None => {
            let train_dir = args.out.join("train");
            let checkpoint = RunDir::new(&train_dir).checkpoint();
            let task = args.task.clone().unwrap_or_else(|| DEFAULT_TASK.into());
            (Source::Trained { train_dir }, task, checkpoint)
        }
    };
    let session = args.out.join("session");
    let report = args.out.join("report");
    let launch_file = args.launch_file.clone().unwrap_or_else(default_launch_file);
    if !launch_file.is_file() {
        bail!(
            "launch file {} not found (run from the repository, or pass --launch-file)",
            launch_file.display()
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let timings = args.out.join("timings.json");
    let _ = std::fs::remove_file(&timings); // an earlier run's
    let mut phases = Phases::new(args.prior_phase.clone(), timings.clone());

    match &source {
        Source::Given(policy) => {
            let what = format!(
                "using the trained policy {} (no training)",
                policy.dir.display()
            );
            phases.run("policy", &what, || {
                policy.copy_to(&checkpoint)?;
                eprintln!("{}", policy.describe());
                Ok(())
            })?;
        }
        Source::Trained { .. } if args.reuse && checkpoint.join("meta.json").is_file() => {
            phases.run(
                "train",
                &format!("reusing {}", checkpoint.display()),
                || check_reusable(&checkpoint, &task),
            )?;
        }
        Source::Trained { train_dir } => {
            let mut config = config_for(&task)?;
            if let Some(steps) = args.train_steps {
                config.train.steps = steps;
            }
            config.train.seed = args.seed;
            config.train.threads = 2;
            config.validate()?;
            let what = format!("training EG-TQC on {task} for {} steps", config.train.steps);
            phases.run("train", &what, || train_policy(config, train_dir))?;
        }
    }

    let what = format!(
        "sim_bridge + egtqc_node on ROS 2 for {} s (learning online, recording)",
        args.online_seconds
    );
    phases.run("serve+record", &what, || {
        serve_and_record(&args, &task, &launch_file, &checkpoint, &session)
    })?;

    phases.run(
        "evaluate",
        "evaluating the recorded session against the policy it started from",
        || evaluate(&session, &checkpoint, &report),
    )?;

    eprintln!("\n=== demo: outputs");
    print_outputs(&source, &checkpoint, &session, &report);
    println!("timings:                   {}", timings.display());
    println!();
    print!("{}", phases.table());
    Ok(())
}

/// Checks that the checkpoint `--reuse` would take was trained on `task`.
fn check_reusable(checkpoint: &Path, task: &str) -> Result<()> {
    let meta = egtqc_core::checkpoint::load_meta(checkpoint)?;
    if meta.config.train.task != task {
        bail!(
            "{} was trained on {}, not {}; drop --reuse",
            checkpoint.display(),
            meta.config.train.task,
            task
        );
    }
    Ok(())
}

fn train_policy(config: RunConfig, train_dir: &Path) -> Result<()> {
    let opts = TrainOptions {
        out: train_dir.to_path_buf(),
        resume: false,
        host: crate::provenance::host(),
    };
    let mut bar = crate::progress::ProgressBarCallback::new(true);
    let s = train(config, &opts, &egtqc_tasks::Registry, &mut bar)
        .with_context(|| format!("training into {}", train_dir.display()))?;
    match s.final_success_rate {
        Some(rate) => eprintln!(
            "trained: final evaluation success rate {rate:.2}, γ_H {:.4}",
            s.final_gamma
        ),
        None => eprintln!(
            "trained: final evaluation return {:.1}, γ_H {:.4}",
            s.final_eval_mean_return, s.final_gamma
        ),
    }
    Ok(())
}

/// Runs both nodes through the launch file for `--online-seconds`, recording into `session`.
fn serve_and_record(
    args: &DemoArgs,
    task: &str,
    launch_file: &Path,
    checkpoint: &Path,
    session: &Path,
) -> Result<()> {
    if session.exists() {
        eprintln!("removing the previous demo session {}", session.display());
        std::fs::remove_dir_all(session)
            .with_context(|| format!("removing {}", session.display()))?;
    }
    std::fs::create_dir_all(session)?;
    let launch = egtqc_launch::cli::LaunchArgs {
        file: launch_file.to_path_buf(),
        overrides: vec![
            format!("checkpoint:={}", checkpoint.display()),
            format!("task:={task}"),
            format!("record:={}", session.display()),
            format!("duration:={}", args.online_seconds),
        ],
        dry_run: false,
        show_args: false,
        grace: 10.0,
    };
    let code = egtqc_launch::cli::run(&launch)?;
    if code != 0 {
        bail!("the launched nodes exited with code {code}");
    }
    Ok(())
}

/// `egtqc bag eval SESSION --policy CHECKPOINT --out REPORT`.
fn evaluate(session: &Path, checkpoint: &Path, report: &Path) -> Result<()> {
    let exe = std::env::current_exe().context("locating the egtqc binary")?;
    let status = Command::new(exe)
        .args(["bag", "eval"])
        .arg(session)
        .arg("--policy")
        .arg(checkpoint)
        .arg("--out")
        .arg(report)
        .status()
        .context("running egtqc bag eval")?;
    if !status.success() {
        bail!("egtqc bag eval failed ({status})");
    }
    Ok(())
}

fn print_outputs(source: &Source, checkpoint: &Path, session: &Path, report: &Path) {
    let online = checkpoint.with_file_name("checkpoint-online");
    match source {
        Source::Trained { train_dir } => {
            println!("checkpoint (trained):      {}", checkpoint.display());
            println!("checkpoint (after online): {}", online.display());
            println!(
                "training metrics:          {}",
                RunDir::new(train_dir).metrics().display()
            );
        }
        Source::Given(policy) => {
            println!("policy (--policy):         {}", policy.dir.display());
            println!("checkpoint (its copy):     {}", checkpoint.display());
            println!("checkpoint (after online): {}", online.display());
        }
    }
    println!(
        "session bags:              {}/{{sim_bridge,egtqc_policy}}",
        session.display()
    );
    println!(
        "report:                    {}",
        report.join("report.md").display()
    );
    let mut plots: Vec<_> = std::fs::read_dir(report)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    plots.retain(|p| p.extension().is_some_and(|e| e == "png"));
    plots.sort();
    for p in plots {
        println!("plot:                      {}", p.display());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prior_phases_parse() {
        let p = parse_phase("build=12.5").unwrap();
        assert_eq!(p.name, "build");
        assert_eq!(p.seconds, 12.5);
        for bad in ["build", "=3", "build=x", "build=-1", "build=inf"] {
            assert!(parse_phase(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn only_fetch_runs_are_shortened() {
        let shipped = |name: &str| {
            ShippedRunFile::by_name(name)
                .unwrap()
                .config_for("t")
                .unwrap()
                .train
                .steps
        };
        for task in ["fetch:reach", "fetch:slide", "fetch:misspelt"] {
            assert_eq!(config_for(task).unwrap().train.steps, 10_000, "{task}");
        }
        assert_eq!(
            config_for("dmc:walker-walk").unwrap().train.steps,
            shipped("dmc")
        );
        assert_eq!(
            config_for("pendulum").unwrap().train.steps,
            shipped("pendulum")
        );
    }

    #[test]
    fn durations_read_well() {
        assert_eq!(format_duration(4.24), "4.2 s");
        assert_eq!(format_duration(59.9), "59.9 s");
        assert_eq!(format_duration(59.96), "1 min 00 s");
        assert_eq!(format_duration(926.0), "15 min 26 s");
    }

    #[test]
    fn table_numbers_every_phase_and_totals() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("timings.json");
        let prior = vec![
            parse_phase("provision=30").unwrap(),
            parse_phase("build=90").unwrap(),
        ];
        let mut phases = Phases::new(prior, file.clone());
        for name in OWN_PHASES {
            phases.run(name, "test", || Ok(())).unwrap();
        }
        let table = phases.table();
        assert!(table.contains("1/5  provision"), "{table}");
        assert!(table.contains("5/5  evaluate"), "{table}");
        assert!(
            table.contains("total") && table.contains("2 min 00 s"),
            "{table}"
        );
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        let names: Vec<_> = json["phases"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["name"].as_str().unwrap().to_string())
            .collect();
        assert_eq!(
            names,
            ["provision", "build", "train", "serve+record", "evaluate"]
        );
        assert_eq!(json["complete"], true);
        assert!(json["total_seconds"].as_f64().unwrap() >= 120.0);
    }
}
