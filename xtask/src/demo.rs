//! `cargo xtask demo`: trains EG-TQC on Pendulum-v1 and says where the outputs are.

use std::path::{Path, PathBuf};

use crate::json::Json;
use crate::provision;
use crate::util::{self, Arg, Args, Error, Result};

pub const PENDULUM_CONFIG: &str = "egtqc_core/configs/pendulum.toml";

#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// `None`: the config's step count.
    pub steps: Option<u64>,
    pub out: PathBuf,
    pub seed: u64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            steps: None,
            out: PathBuf::from("runs/demo"),
            seed: 0,
        }
    }
}

pub fn parse(args: &[String]) -> Result<Options> {
    let mut opts = Options::default();
    let mut it = Args::new(args);
    while let Some(arg) = it.next_arg() {
        match arg {
            Arg::Flag("steps", v) => {
                opts.steps = Some(util::parse_u64("steps", it.value("steps", v)?)?)
            }
            Arg::Flag("out", v) => opts.out = PathBuf::from(it.value("out", v)?),
            Arg::Flag("seed", v) => opts.seed = util::parse_u64("seed", it.value("seed", v)?)?,
            Arg::Flag(name, _) => {
                return Err(Error::usage(format!("demo: unknown option --{name}")))
            }
            Arg::Positional(p) => {
                return Err(Error::usage(format!("demo: unexpected argument `{p}`")))
            }
        }
    }
    Ok(opts)
}

pub fn run_cli(args: &[String]) -> Result<()> {
    run(&parse(args)?)
}

/// The `egtqc train` arguments for the demo (after `--`).
pub fn train_args(opts: &Options) -> Vec<String> {
    let mut args: Vec<String> = [
        "train",
        "--config",
        PENDULUM_CONFIG,
        "--algo",
        "eg-tqc",
        "--out",
    ]
    .map(String::from)
    .to_vec();
    args.push(opts.out.display().to_string());
    args.extend(["--seed".to_string(), opts.seed.to_string()]);
    if let Some(steps) = opts.steps {
        args.extend(["--steps".to_string(), steps.to_string()]);
    }
    args
}

pub fn run(opts: &Options) -> Result<()> {
    provision::run(provision::Options::default())?;

    util::header("demo: training EG-TQC on Pendulum-v1");
    util::run(
        util::cargo()
            .args([
                "run",
                "--release",
                "-p",
                "egtqc_core",
                "--bin",
                "egtqc",
                "--",
            ])
            .args(train_args(opts)),
    )?;

    // Relative --out paths are relative to the workspace root (where cargo ran).
    let out = util::root().join(&opts.out);
    let summary = read_summary(&out)?;
    util::header("demo: outputs");
    let show = |p: &Path| util::rel(p);
    println!("metrics:    {}", show(&out.join("metrics.jsonl")));
    println!("summary:    {}", show(&out.join("summary.json")));
    println!("checkpoint: {}/", show(&out.join("checkpoint")));
    let field = |k: &str| summary.text(k).unwrap_or_else(|| "?".to_string());
    println!(
        "run:        algo {}, seed {}, {} steps, {} s wall",
        field("algo"),
        field("seed"),
        field("steps"),
        field("wall_s")
    );
    match summary.num("final_eval_mean_return") {
        Some(r) => println!("final evaluation mean return: {r:.1}"),
        None => println!("final evaluation mean return: n/a (missing in summary.json)"),
    }
    Ok(())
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
    fn defaults() {
        let o = parse(&[]).unwrap();
        assert_eq!(o, Options::default());
        assert_eq!(
            train_args(&o).join(" "),
            "train --config egtqc_core/configs/pendulum.toml --algo eg-tqc --out runs/demo --seed 0"
        );
    }

    #[test]
    fn options() {
        let o = parse(&args(&["--steps", "500", "--out=runs/x", "--seed", "3"])).unwrap();
        assert_eq!(o.steps, Some(500));
        assert_eq!(o.seed, 3);
        assert!(train_args(&o)
            .join(" ")
            .ends_with("--out runs/x --seed 3 --steps 500"));
    }

    #[test]
    fn bad_options() {
        assert!(parse(&args(&["--steps"])).is_err());
        assert!(parse(&args(&["--steps", "-1"])).is_err());
        assert!(parse(&args(&["--bogus"])).is_err());
        assert!(parse(&args(&["extra"])).is_err());
    }
}
