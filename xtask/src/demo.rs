//! `cargo xtask demo`: provisions what is missing, builds everything, and runs `egtqc demo`:
//! train EG-TQC on the embedded default (fetch:reach), serve it on ROS 2 with sim_bridge
//! standing in for the robot while it keeps learning, record the session, evaluate the bag.
//! Flags are passed through (`--task`, `--train-steps`, `--online-seconds`, `--reuse`,
//! `--out`, `--seed`).

use std::path::Path;

use crate::json::Json;
use crate::provision;
use crate::util::{self, Error, Result};

pub const PENDULUM_CONFIG: &str = "egtqc_core/configs/pendulum.toml";

/// Flags `egtqc demo` takes (checked here so a typo fails before the build).
const FLAGS: [&str; 7] = [
    "--task",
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
    run(&parse(args)?)
}

pub fn run(args: &[String]) -> Result<()> {
    provision::run(provision::Options::default())?;
    util::header("demo: building the workspace (release)");
    util::run(util::cargo().args(["build", "--release", "--workspace", "--bins"]))?;
    util::header("demo: egtqc demo");
    let bin = util::target_dir().join("release").join("egtqc");
    let mut c = std::process::Command::new(bin);
    c.arg("demo").args(args).current_dir(util::root());
    // A demo domain, unless the user picked one: keeps it apart from ROS 2 systems on 0.
    if std::env::var_os("ROS_DOMAIN_ID").is_none() {
        c.env("ROS_DOMAIN_ID", "42");
    }
    util::run(&mut c)
}

/// Reads and parses `<dir>/summary.json`.
pub fn read_summary(dir: &Path) -> Result<Json> {
    let path = dir.join("summary.json");
    let text = util::read_to_string(&path)?;
    Json::parse(&text).map_err(|e| Error::new(format!("{}: {e}", util::rel(&path))))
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
    }

    #[test]
    fn refuses_unknown_flags() {
        let e = format!("{:?}", parse(&args(&["--steps", "5"])).unwrap_err());
        assert!(e.contains("--steps") && e.contains("--train-steps"), "{e}");
    }
}
