//! `cargo xtask <command>`: workspace automation for egtqc.
//!
//! Plain `std::process::Command` orchestration, no third-party dependencies.
//! Every external command is echoed before it runs; a failing command is
//! reported with its full command line and its exit status is propagated.

mod bench;
mod ci;
mod demo;
mod json;
mod provision;
mod ros;
mod table;
mod util;

use std::process::ExitCode;

use util::{Error, Result};

const USAGE: &str = "\
usage: cargo xtask <command> [options]

commands:
  provision [--bench]          fill the ignored cache .cache/: libmujoco 3.17.0 and the dm_control /
                               Fetch model assets (from PyPI wheels; needs python3 with pip), the
                               rclpy venv .cache/venvs/ros and the egtqc_msgs interfaces; with
                               --bench also the Python venv .cache/venvs/torch
  test                         provision, then cargo fmt --check, clippy -D warnings, cargo test
                               (all --release)
  demo [--steps N] [--out DIR] [--seed S]
                               provision, then train EG-TQC on Pendulum-v1 (default --out
                               runs/demo, --seed 0, steps from egtqc_core/configs/pendulum.toml)
  bench [update|learning|env|all] [--quick]
                               update throughput vs SB3 TQC, the Pendulum learning benchmark
                               and/or env steps/s vs dm_control / Gymnasium-Robotics (env needs
                               .cache/venvs/parity and parity-fetch; default all); results go
                               to target/bench/
  help                         print this message
";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match dispatch(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if e.show_usage {
                eprintln!("error: {}\n\n{USAGE}", e.msg);
            } else {
                eprintln!("error: {}", e.msg);
            }
            ExitCode::from(e.code)
        }
    }
}

fn dispatch(args: &[String]) -> Result<()> {
    let Some((cmd, rest)) = args.split_first() else {
        return Err(Error::usage("no command given"));
    };
    match cmd.as_str() {
        "provision" => provision::run_cli(rest),
        "test" => ci::run_cli(rest),
        "demo" => demo::run_cli(rest),
        "bench" => bench::run_cli(rest),
        "help" | "-h" | "--help" => {
            print!("{USAGE}");
            Ok(())
        }
        other => Err(Error::usage(format!("unknown command `{other}`"))),
    }
}
