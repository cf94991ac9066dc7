//! `egtqc plot`: learning curves of run folders as SVG or PNG.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use egtqc_analysis::plot;
use egtqc_summary::RunDir;

/// Arguments of `egtqc plot`.
#[derive(Args)]
pub struct PlotArgs {
    /// Run directories (each with metrics.jsonl and summary.json).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Output file: .svg, or .png (same figure, text drawn with the embedded font).
    #[arg(long)]
    out: PathBuf,
    /// Figure title.
    #[arg(long, default_value = "EG-TQC vs TQC")]
    title: String,
    /// Draw only up to this environment step.
    #[arg(long)]
    until: Option<u64>,
}

/// Runs `egtqc plot`.
pub fn run(args: PlotArgs) -> Result<()> {
    let out = &args.out;
    match out.extension().and_then(|e| e.to_str()) {
        Some("svg" | "png") => {}
        _ => bail!(
            "--out must name an .svg or .png file (got {})",
            out.display()
        ),
    }
    let curves = args
        .runs
        .iter()
        .map(|r| {
            plot::load_run(r)
                .map(|c| match args.until {
                    Some(step) => c.until(step as f64),
                    None => c,
                })
                .with_context(|| format!("reading {}", RunDir::new(r).metrics().display()))
        })
        .collect::<Result<Vec<_>>>()?;
    plot::write_learning_curves(&curves, &args.title, out)
        .with_context(|| format!("drawing {}", out.display()))?;
    println!("wrote {}", out.display());
    Ok(())
}
