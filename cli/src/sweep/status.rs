//! `egtqc sweep --status`: where the runs of a grid stand, read from their folders wherever
//! they were trained (a local pool or Slurm array tasks on other hosts).

use std::path::Path;

use anyhow::Result;
use egtqc_analysis::study::{self, BaseRunFile, Grid, SweepStatus};

use super::live::Liveness;
use super::slurm;

/// Prints how many runs of `grid` are done, running and left in `out` (text, or one JSON
/// object); `threads` is the sweep's `--threads` (it does not change a run's steps).
pub fn print(
    grid: &Grid,
    base: &BaseRunFile,
    out: &Path,
    threads: usize,
    json: bool,
) -> Result<()> {
    let live = Liveness::here();
    let runs = grid
        .points()
        .into_iter()
        .map(|point| {
            let target = grid.config(base, &point, threads)?.train.steps;
            let probe = study::probe_run(&out.join(point.rel_dir()), |m, d| live.alive(m, d));
            Ok((point.name(), probe, target))
        })
        .collect::<Result<Vec<_>>>()?;
    let status = study::summarize(&runs);
    let queue = slurm::Queue::of(out);
    if json {
        let mut value = serde_json::to_value(&status)?;
        if let Some(q) = &queue {
            value["slurm"] = serde_json::json!({
                "jobs": q.jobs,
                "active_tasks": q.active.as_ref().map(|a| a.len()),
            });
        }
        println!("{value}");
        return Ok(());
    }
    print!("{}", text(out, &status));
    if let Some(q) = &queue {
        println!("{}", q.describe());
    }
    Ok(())
}

/// Seconds as `1h 02m`, `3m 05s` or `12 s`.
fn duration(s: f64) -> String {
    let s = s.round() as u64;
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{}m {:02}s", s / 60, s % 60),
        _ => format!("{}h {:02}m", s / 3600, (s % 3600) / 60),
    }
}

/// The text of `--status`.
fn text(out: &Path, s: &SweepStatus) -> String {
    let mut text = format!(
        "{}: {} runs: {} done, {} running, {} left ({} resumable)\n",
        out.display(),
        s.total,
        s.done,
        s.running,
        s.left,
        s.resumable
    );
    let pct = 100.0 * s.steps_done as f64 / s.steps_total.max(1) as f64;
    text += &format!("steps: {}/{} ({pct:.1} %)", s.steps_done, s.steps_total);
    match (s.steps_per_s, s.eta_s) {
        (_, Some(eta)) if s.left + s.running == 0 => text += &format!("; ETA {}", duration(eta)),
        (Some(rate), Some(eta)) => {
            text += &format!(
                "; {rate:.0} steps/s per run × {} running; ETA {}",
                s.running.max(1),
                duration(eta)
            )
        }
        _ => text += "; ETA unknown (no run has logged its speed yet)",
    }
    text.push('\n');
    for r in s.runs.iter().filter(|r| r.state == "running") {
        let place = match (&r.host, &r.slurm_job) {
            (Some(h), Some(j)) => format!("  (on {h}, Slurm job {j})"),
            (Some(h), None) => format!("  (on {h})"),
            (None, Some(j)) => format!("  (Slurm job {j})"),
            (None, None) => String::new(),
        };
        text += &format!("running  {}  {}/{}{place}\n", r.name, r.step, r.target);
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_analysis::study::{RunMarker, RunProbe};

    #[test]
    fn durations_read_naturally() {
        assert_eq!(duration(12.4), "12 s");
        assert_eq!(duration(185.0), "3m 05s");
        assert_eq!(duration(3720.0), "1h 02m");
    }

    #[test]
    fn running_runs_say_where_they_run() {
        let running = |host: Option<&str>, job: Option<&str>| RunProbe {
            running: Some(RunMarker {
                pid: 7,
                host: host.map(Into::into),
                slurm_job: job.map(Into::into),
            }),
            latest_step: Some(50),
            ..RunProbe::default()
        };
        let runs = vec![
            (
                "a".to_string(),
                running(Some("node07"), Some("4711_0")),
                100,
            ),
            ("b".to_string(), running(None, None), 100),
        ];
        let t = text(Path::new("out"), &study::summarize(&runs));
        assert!(
            t.starts_with("out: 2 runs: 0 done, 2 running, 0 left"),
            "{t}"
        );
        assert!(
            t.contains("running  a  50/100  (on node07, Slurm job 4711_0)\n"),
            "{t}"
        );
        assert!(t.contains("running  b  50/100\n"), "{t}");
    }
}
