//! `cargo xtask demo`, in five numbered, timed phases:
//!
//! 1. `provision`: what the demo needs and is missing: libmujoco and the model assets only
//!    ([`provision::Parts::Demo`]; the demo's nodes are Rust, so none of the test venvs);
//! 2. `build`: the binaries the demo runs, in release: `egtqc` (which also launches the nodes
//!    and evaluates the bags in-process), `egtqc_node` and `sim_bridge` (the executables of
//!    `launch_configs/system.launch.yaml`, found next to `egtqc`);
//! 3. to 5. `egtqc demo`: `train` EG-TQC on the embedded default (fetch:reach),
//!    `serve+record` it on ROS 2 with sim_bridge standing in for the robot while it keeps
//!    learning, `evaluate` the recorded bags.
//!
//! Phases 1 and 2 reach `egtqc demo` as `--prior-phase NAME=SECONDS`, so its closing table
//! and `OUT/timings.json` list all five. Flags are passed through (`--task`, `--policy`,
//! `--train-steps`, `--online-seconds`, `--reuse`, `--out`, `--seed`, `--launch-file`);
//! `--policy zoo/<task>` makes phase 3 `policy` (a trained policy from `zoo/`, no training).

use std::path::Path;

use egtqc_summary::RunDir;
use serde::Deserialize;

use crate::provision;
use crate::util::{self, Error, Result};

pub const PENDULUM_CONFIG: &str = "egtqc_core/configs/pendulum.toml";

/// Flags `egtqc demo` takes (checked here so a typo fails before the build).
const FLAGS: [&str; 8] = [
    "--task",
    "--policy",
    "--train-steps",
    "--online-seconds",
    "--reuse",
    "--out",
    "--seed",
    "--launch-file",
];

pub fn parse(args: &[String]) -> Result<Vec<String>> {
    for a in args {
        if a.starts_with("--") {
            let name = a.split('=').next().unwrap_or(a);
            if !FLAGS.contains(&name) && name != "--help" {
                return Err(Error::usage(format!(
                    "demo: unknown option {name} (known: {})",
                    FLAGS.join(", ")
                )));
            }
        }
    }
    Ok(args.to_vec())
}

pub fn run_cli(args: &[String]) -> Result<()> {
    let args = parse(args)?;
    if args.iter().any(|a| a == "--help" || a == "-h") {
        print!("{}", usage());
        return Ok(());
    }
    run(&args)
}

/// `cargo xtask demo --help`: the demo's entry of `cargo xtask help`, printed at once (asking
/// for help must not provision and build for minutes first), and where the full flag list is.
fn usage() -> String {
    let mut entry = Vec::new();
    for line in crate::USAGE.lines() {
        let starts_command = line.starts_with("  ") && !line.starts_with("   ");
        if starts_command && !entry.is_empty() {
            break;
        }
        if line.starts_with("  demo ") || !entry.is_empty() {
            entry.push(line);
        }
    }
    format!(
        "usage: cargo xtask demo [options]\n\n{}\n\nThe options are `egtqc demo`'s, passed \
         through; once built,\n`target/release/egtqc demo --help` describes each.\n",
        entry.join("\n")
    )
}

/// The packages whose binaries the demo runs: `egtqc`, and the two nodes the launch file
/// names (`exec: sim_bridge`, `exec: egtqc_node`).
pub const DEMO_PACKAGES: [&str; 3] = ["egtqc_cli", "egtqc_node", "sim_bridge"];

/// The phases: these two, then the three of `egtqc demo`.
const PHASES: usize = 5;

/// `cargo build --release -p egtqc_cli -p egtqc_node -p sim_bridge --bins`.
fn build_command() -> std::process::Command {
    let mut c = util::cargo();
    c.args(["build", "--release"]);
    for p in DEMO_PACKAGES {
        c.args(["-p", p]);
    }
    c.arg("--bins");
    c
}

pub fn run(args: &[String]) -> Result<()> {
    let parts = provision::Parts::Demo;
    let provision_s = util::phase(1, PHASES, "provision", parts.describe(), || {
        provision::run(parts)
    })?;
    let build_s = util::phase(
        2,
        PHASES,
        "build",
        "egtqc, egtqc_node and sim_bridge (release)",
        || util::run(&mut build_command()),
    )?;
    let bin = util::target_dir().join("release").join("egtqc");
    let mut c = std::process::Command::new(bin);
    c.arg("demo")
        .arg(format!("--prior-phase=provision={provision_s:.3}"))
        .arg(format!("--prior-phase=build={build_s:.3}"))
        .args(args)
        .current_dir(util::root());
    // A demo domain, unless the user picked one: keeps it apart from ROS 2 systems on 0.
    if std::env::var_os("ROS_DOMAIN_ID").is_none() {
        c.env("ROS_DOMAIN_ID", "42");
    }
    util::run(&mut c)
}

/// What the learning benchmark reads of a training run's `summary.json` (egtqc_core's
/// `TrainSummary`, which xtask does not build). Each key must be there, so a renamed one fails
/// the read instead of showing as n/a; its value may be null, which is how the trainer's NaN
/// (no evaluation yet) is written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TrainSummary {
    /// Seconds of the training invocation.
    #[serde(deserialize_with = "Option::deserialize")]
    pub wall_s: Option<f64>,
    /// Mean return of the last evaluation.
    #[serde(deserialize_with = "Option::deserialize")]
    pub final_eval_mean_return: Option<f64>,
    /// Best evaluation mean return.
    #[serde(deserialize_with = "Option::deserialize")]
    pub best_eval_mean_return: Option<f64>,
}

impl TrainSummary {
    /// Parses the text of a `summary.json`.
    pub fn parse(text: &str) -> std::result::Result<TrainSummary, String> {
        serde_json::from_str(text).map_err(|e| e.to_string())
    }
}

/// Reads and parses `<dir>/summary.json`.
pub fn read_summary(dir: &Path) -> Result<TrainSummary> {
    let path = RunDir::new(dir).summary();
    let text = util::read_to_string(&path)?;
    TrainSummary::parse(&text).map_err(|e| Error::new(format!("{}: {e}", util::rel(&path))))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &[&str]) -> Vec<String> {
        s.iter().map(|a| a.to_string()).collect()
    }

    #[test]
    fn passes_known_flags_through() {
        assert!(parse(&[]).unwrap().is_empty());
        let a = args(&["--task", "pendulum", "--online-seconds=20", "--reuse"]);
        assert_eq!(parse(&a).unwrap(), a);
        let a = args(&["--policy", "zoo/fetch-reach", "--online-seconds=30"]);
        assert_eq!(parse(&a).unwrap(), a);
    }

    #[test]
    fn builds_only_what_the_demo_runs() {
        let line = util::display(&build_command());
        assert!(
            line.ends_with("build --release -p egtqc_cli -p egtqc_node -p sim_bridge --bins"),
            "{line}"
        );
        // The launch file's executables are among the packages built.
        let launch =
            util::read_to_string(&util::root().join("launch_configs/system.launch.yaml")).unwrap();
        for exec in launch
            .lines()
            .filter_map(|l| l.trim().strip_prefix("exec:"))
        {
            assert!(DEMO_PACKAGES.contains(&exec.trim()), "{exec}");
        }
    }

    #[test]
    fn help_is_the_usage_entry_with_every_flag() {
        let text = usage();
        assert!(text.contains("  demo [--task T]"), "{text}");
        assert!(!text.contains("  bench"), "{text}");
        for flag in FLAGS {
            assert!(text.contains(flag), "{flag} missing from\n{text}");
        }
    }

    #[test]
    fn refuses_unknown_flags() {
        let e = format!("{:?}", parse(&args(&["--steps", "5"])).unwrap_err());
        assert!(e.contains("--steps") && e.contains("--train-steps"), "{e}");
    }
}
