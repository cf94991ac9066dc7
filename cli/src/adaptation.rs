//! `egtqc bag adaptation`: whether online learning recovered what a dynamics shift cost,
//! from recorded sessions of three kinds (see `egtqc_analysis::adaptation`).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use egtqc_analysis::adaptation::{self, Curve, Role, Settings};
use egtqc_analysis::eval::{self, EvalReport};

use crate::train::positive_usize;

/// Arguments of `egtqc bag adaptation`.
#[derive(Args)]
pub struct AdaptationArgs {
    /// Sessions of the policy on the robot it was trained for, learning off (the level to
    /// get back to).
    #[arg(long, num_args = 1.., required = true)]
    nominal: Vec<PathBuf>,
    /// Sessions on the shifted robot with learning off (the control).
    #[arg(long, num_args = 1.., required = true)]
    shifted: Vec<PathBuf>,
    /// Sessions on the shifted robot with online learning.
    #[arg(long, num_args = 1.., required = true)]
    adapted: Vec<PathBuf>,
    /// Sessions on the shifted robot serving, with learning off, the policy an adapted session
    /// ended with (its saved online checkpoint): what was recovered by the end of the budget.
    #[arg(long, num_args = 1..)]
    frozen: Vec<PathBuf>,
    /// The task, when the bags' episodes need its success rule (goal tasks).
    #[arg(long)]
    task: Option<String>,
    /// Episodes in the moving mean and in the final window.
    #[arg(long, default_value_t = 10, value_parser = positive_usize)]
    window: usize,
    /// Count only episodes that ended within this many transitions of a session's start.
    #[arg(long, default_value_t = 20_000, value_parser = positive_usize)]
    budget: usize,
    /// Score the episode return even where episodes have a success flag.
    #[arg(long)]
    returns: bool,
    /// Folder for adaptation.md, adaptation.json and the figure (SVG and PNG).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the result as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs `egtqc bag adaptation`.
pub fn run(args: AdaptationArgs) -> Result<()> {
    let opts = eval::EvalOptions {
        policy: None,
        task: args.task.clone(),
        gamma: None,
        intervention_timeout: None,
    };
    let mut reports: Vec<(Role, EvalReport)> = Vec::new();
    for (role, bags) in [
        (Role::Nominal, &args.nominal),
        (Role::Shifted, &args.shifted),
        (Role::Adapted, &args.adapted),
        (Role::Frozen, &args.frozen),
    ] {
        for bag in bags {
            let r = eval::evaluate_bag(bag, &opts)
                .with_context(|| format!("evaluating {}", bag.display()))?;
            for w in &r.warnings {
                tracing::warn!("{w}");
            }
            reports.push((role, r));
        }
    }
    let success = !args.returns
        && reports
            .iter()
            .all(|(_, r)| r.episodes.iter().all(|e| e.success.is_some()));
    let curves: Vec<Curve> = reports
        .iter()
        .map(|(role, r)| Curve::of(r, *role, success, args.budget))
        .collect();
    if let Some(c) = curves.iter().find(|c| c.episodes.is_empty()) {
        bail!(
            "{}: no complete episode within {} transitions",
            c.bag,
            args.budget
        );
    }
    let settings = Settings {
        window: args.window,
        budget: args.budget,
        ..Settings::default()
    };
    let result = adaptation::compare(curves, success, settings);
    if result.loss <= 0.0 {
        tracing::warn!(
            "the shifted sessions score no lower than the nominal ones ({:.3} vs {:.3}): there is no loss to recover",
            result.shifted,
            result.nominal
        );
    }
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let md = out.join("adaptation.md");
        std::fs::write(&md, result.markdown())
            .with_context(|| format!("writing {}", md.display()))?;
        let js = out.join("adaptation.json");
        std::fs::write(&js, serde_json::to_string_pretty(&result)?)
            .with_context(|| format!("writing {}", js.display()))?;
        let title = format!(
            "online adaptation: {}",
            args.task.as_deref().unwrap_or("session")
        );
        result
            .figure(&title)
            .write_svg_and_png(out, "adaptation")
            .with_context(|| format!("writing the figure into {}", out.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&result)?);
    } else {
        print!("{}", result.markdown());
    }
    Ok(())
}
