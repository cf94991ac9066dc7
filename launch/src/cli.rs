//! `egtqc launch FILE [name:=value ...] [--dry-run]`: shared by `egtqc` and `egtqc-launch`.

use std::io::Write;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context as _, Result};

use crate::command::ExecSearch;
use crate::file::{Entry, LaunchFile};
use crate::resolve::{parse_overrides, resolve, ResolveOptions};
use crate::shell;
use crate::supervisor::{self, Output, SupervisorOptions};

/// Run a ROS 2 launch YAML file without ROS.
#[derive(Debug, Clone, clap::Args)]
pub struct LaunchArgs {
    /// The launch file (ROS 2 YAML launch format).
    pub file: PathBuf,
    /// Launch arguments, `name:=value`.
    pub overrides: Vec<String>,
    /// Print the resolved command lines instead of running them.
    #[arg(long)]
    pub dry_run: bool,
    /// Print the launch file's arguments with their defaults and descriptions, then exit.
    #[arg(long, short = 's')]
    pub show_args: bool,
    /// Seconds the nodes get to stop after SIGINT before they are killed.
    #[arg(long, default_value_t = supervisor::DEFAULT_GRACE.as_secs_f64())]
    pub grace: f64,
}

/// Runs the command; returns the exit code the process should end with.
pub fn run(args: &LaunchArgs) -> Result<i32> {
    let overrides = parse_overrides(&args.overrides)?;
    let mut stdout = std::io::stdout().lock();
    if args.show_args {
        let file = LaunchFile::load(&args.file)?;
        for entry in &file.entries {
            if let Entry::Arg(a) = entry {
                let default = match &a.default {
                    Some(d) => format!("(default: {})", shell::quote(d)),
                    None => "(required)".to_string(),
                };
                writeln!(stdout, "{} {default}", a.name)?;
                if let Some(d) = &a.description {
                    writeln!(stdout, "    {d}")?;
                }
            }
        }
        return Ok(0);
    }
    let options = ResolveOptions {
        search: ExecSearch::from_env(),
        allow_missing_executables: args.dry_run,
        ..ResolveOptions::default()
    };
    let plan = resolve(&args.file, &overrides, &options)
        .with_context(|| format!("cannot launch {}", args.file.display()))?;
    if args.dry_run {
        for node in &plan.nodes {
            writeln!(stdout, "[{}] {}", node.label, node.command_line())?;
        }
        return Ok(0);
    }
    drop(stdout);
    let grace = Duration::try_from_secs_f64(args.grace)
        .with_context(|| format!("--grace {}: not a number of seconds", args.grace))?;
    // The children's lines come out on our stdout: colour them when that is a terminal.
    let colour = crate::logging::colour(std::io::IsTerminal::is_terminal(&std::io::stdout()));
    let options = SupervisorOptions {
        grace,
        colour: Some(colour),
    };
    let out: Output = Arc::new(Mutex::new(Box::new(std::io::stdout())));
    let outcome = supervisor::run(&plan.nodes, &options, out)?;
    Ok(outcome.code)
}
