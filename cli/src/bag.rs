//! `egtqc bag`: inspect, decode and evaluate bags here; record and play over DDS through the
//! sibling `egtqc-bag-dds`.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use egtqc_analysis::{eval, report};
use egtqc_bag::{BagError, BagInfo, BagReader, BagWarning, MsgSchema};
use serde_json::json;

/// `egtqc bag …`.
#[derive(Subcommand)]
pub enum BagCommand {
    /// Topics, types, counts, duration, size and compression of a bag.
    Info {
        /// Bag folder or .mcap file.
        bag: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Decode messages with their schemas and print them as JSON lines.
    Echo {
        /// Bag folder or .mcap file.
        bag: PathBuf,
        /// Only these topics (repeatable).
        #[arg(long)]
        topic: Vec<String>,
        /// At most this many messages.
        #[arg(long)]
        limit: Option<usize>,
    },
    /// Record ROS 2 topics over DDS (runs `egtqc-bag-dds record`; `record --help` for more).
    #[command(disable_help_flag = true)]
    Record {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Play a bag onto ROS 2 over DDS (runs `egtqc-bag-dds play`; `play --help` for more).
    #[command(disable_help_flag = true)]
    Play {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Per-episode returns and success, action statistics, γ_H/α traces and (with --policy)
    /// action divergence and critic calibration of a recorded session; writes report.md and
    /// SVG/PNG figures.
    Eval {
        /// Bag folder, .mcap file, or folder of bag folders (one per node).
        bag: PathBuf,
        /// Checkpoint (a run's `checkpoint/` or the run directory).
        #[arg(long)]
        policy: Option<PathBuf>,
        /// Task name, when no checkpoint gives it (is_success, size checks).
        #[arg(long)]
        task: Option<String>,
        /// Output folder; default BAG/report (BAG-report for an .mcap file).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Discount of the actual returns, in (0, 1] (default: the checkpoint's γ_H).
        #[arg(long, value_parser = crate::train::parse_discount)]
        gamma: Option<f64>,
        /// The policy node's `intervention_timeout` in the session, seconds (default 0.5):
        /// how long each recorded take-over message commanded, for the interventions per
        /// episode.
        #[arg(long, value_parser = parse_timeout)]
        intervention_timeout: Option<f64>,
        /// Print one JSON summary object.
        #[arg(long)]
        json: bool,
    },
    /// Whether online learning recovered what a dynamics shift cost: sessions on the nominal
    /// robot, on the shifted one with learning off, and on the shifted one learning online;
    /// prints the table and writes a figure of the moving means against transitions.
    Adaptation(crate::adaptation::AdaptationArgs),
}

/// Runs `egtqc-bag-dds SUBCOMMAND ARGS...` from egtqc's own folder, like a git/cargo
/// external subcommand: the DDS half of `egtqc bag` lives in its own crate because
/// neither the learner nor the bag crate depend on DDS.
fn forward_to_bag_dds(subcommand: &str, args: Vec<std::ffi::OsString>) -> Result<()> {
    let name = format!("egtqc-bag-dds{}", std::env::consts::EXE_SUFFIX);
    let exe = std::env::current_exe().context("locating the egtqc executable")?;
    let sibling = exe.parent().map(|d| d.join(&name)).unwrap_or_default();
    if !sibling.is_file() {
        bail!(
            "`egtqc bag {subcommand}` runs `{name}`, which is not next to egtqc (looked for {}); \
             build it with `cargo build --release -p egtqc_bag_dds`",
            sibling.display()
        );
    }
    let mut command = std::process::Command::new(&sibling);
    command.arg(subcommand).args(args);
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt;
        let e = command.exec(); // returns only on failure
        Err(e).with_context(|| format!("running {}", sibling.display()))
    }
    #[cfg(not(unix))]
    {
        let status = command
            .status()
            .with_context(|| format!("running {}", sibling.display()))?;
        std::process::exit(status.code().unwrap_or(1));
    }
}

/// Runs `egtqc bag …`.
pub fn run(cmd: BagCommand) -> Result<()> {
    match cmd {
        BagCommand::Record { args } => return forward_to_bag_dds("record", args),
        BagCommand::Play { args } => return forward_to_bag_dds("play", args),
        BagCommand::Info { bag, json } => {
            let text = info(&bag, json).with_context(|| format!("reading {}", bag.display()))?;
            print!("{text}");
        }
        BagCommand::Echo { bag, topic, limit } => {
            let stdout = std::io::stdout();
            let mut out = std::io::BufWriter::new(stdout.lock());
            let warnings = echo(&bag, &topic, limit, &mut out)
                .with_context(|| format!("reading {}", bag.display()))?;
            std::io::Write::flush(&mut out)?;
            for w in warnings {
                tracing::warn!("{}: {w}", bag.display());
            }
        }
        BagCommand::Eval {
            bag,
            policy,
            task,
            out,
            gamma,
            intervention_timeout,
            json,
        } => run_bag_eval(
            bag,
            policy,
            task,
            out,
            eval::EvalOptions {
                gamma,
                intervention_timeout,
                ..eval::EvalOptions::default()
            },
            json,
        )?,
        BagCommand::Adaptation(args) => crate::adaptation::run(args)?,
    }
    Ok(())
}

/// A timeout in seconds: finite and not negative.
fn parse_timeout(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a number of seconds ≥ 0")),
    }
}

/// `bag eval`; `options` carries γ and the intervention timeout (policy and task are the
/// other arguments).
fn run_bag_eval(
    bag: PathBuf,
    policy: Option<PathBuf>,
    task: Option<String>,
    out: Option<PathBuf>,
    options: eval::EvalOptions,
    json: bool,
) -> Result<()> {
    let opts = eval::EvalOptions {
        policy,
        task,
        ..options
    };
    let r =
        eval::evaluate_bag(&bag, &opts).with_context(|| format!("evaluating {}", bag.display()))?;
    for w in &r.warnings {
        tracing::warn!("{w}");
    }
    let out = out.unwrap_or_else(|| {
        if bag.is_dir() {
            bag.join("report")
        } else {
            let mut name = bag.file_stem().unwrap_or_default().to_os_string();
            name.push("-report");
            bag.with_file_name(name)
        }
    });
    let files = report::write_report(&r, &out)
        .with_context(|| format!("writing the report into {}", out.display()))?;
    if json {
        let mut v = serde_json::to_value(&r)?;
        v["report"] = json!(out.join("report.md").display().to_string());
        println!("{v}");
    } else {
        let s = &r.summary;
        println!(
            "{}: {} episodes ({} complete), {} transitions, mean return {:.3} ± {:.3}{}",
            bag.display(),
            s.episodes,
            s.complete_episodes,
            s.transitions,
            s.mean_return,
            s.std_return,
            s.success_rate
                .map(|x| format!(", success rate {x:.3}"))
                .unwrap_or_default()
        );
        if let Some(p) = &r.policy {
            println!(
                "policy: mean action divergence {:.4}; critic vs actual return: correlation {:.3}, mean error {:.3}",
                p.divergence.overall, p.calibration.correlation, p.calibration.mean_error
            );
        }
        println!(
            "report: {} ({} files)",
            out.join("report.md").display(),
            files.len()
        );
    }
    Ok(())
}

/// `egtqc bag info`: the table, or one JSON object.
///
/// # Errors
/// The bag cannot be opened (see [`BagReader::open`]).
fn info(path: &Path, json: bool) -> egtqc_bag::error::Result<String> {
    let reader = BagReader::open(path)?;
    let info = BagInfo::from_reader(&reader, &path.display().to_string());
    Ok(if json {
        serde_json::to_string_pretty(&info).unwrap_or_default() + "\n"
    } else {
        info.to_string()
    })
}

/// `egtqc bag echo`: one JSON line per message (`topic`, `log_time`, `type`, `message`), in
/// log-time order, at most `limit`. Returns the warnings met, for the caller to log.
///
/// # Errors
/// The bag cannot be opened, a schema does not parse, a message does not decode, or `out`
/// fails.
fn echo(
    path: &Path,
    topics: &[String],
    limit: Option<usize>,
    out: &mut dyn Write,
) -> egtqc_bag::error::Result<Vec<BagWarning>> {
    let reader = BagReader::open(path)?;
    let topics: Vec<&str> = topics.iter().map(String::as_str).collect();
    let messages = reader.messages(&topics);
    let mut warnings = reader.warnings().to_vec();
    warnings.extend_from_slice(messages.warnings());
    let mut schemas: HashMap<u16, MsgSchema> = HashMap::new();
    for m in messages.take(limit.unwrap_or(usize::MAX)) {
        let schema = match schemas.entry(m.topic.channel_id) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => e.insert(reader.schema(&m.topic)?),
        };
        let line = serde_json::json!({
            "topic": m.topic.name,
            "log_time": m.log_time,
            "type": m.topic.type_name,
            "message": schema.decode(&m.data)?.to_json(),
        });
        writeln!(out, "{line}").map_err(|e| BagError::io("stdout", e))?;
    }
    Ok(warnings)
}
