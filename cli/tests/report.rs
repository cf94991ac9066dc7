//! `egtqc report` on results.csv files: its tables, figures and JSON, and its statistics
//! against rliable 1.2.0 itself (`tools/rliable_check/check.py` in the `.cache/venvs/rliable`
//! venv that `cargo xtask provision` creates from `tools/rliable_check/requirements.txt`;
//! `EGTQC_RLIABLE_PYTHON` names another interpreter).
//!
//! Point estimates (IQM, median, mean, optimality gap, probability of improvement) must agree
//! to 1e-9. Bootstrap intervals cannot agree exactly (the two implementations draw different
//! replicates), so each end of ours must lie in rliable's bracket: the quantiles of rliable's
//! own bootstrap distribution at p ∓ 6·sqrt(p(1 − p)/reps) around that end's probability p.
//! The rank of a p-quantile among `reps` independent draws is Binomial(reps, p), so two
//! correct implementations land in it except with negligible probability, while a wrong
//! resampling scheme (unstratified, or runs and tasks resampled together) moves the ends out
//! of it. Where resampling cannot vary (one run per task, or equal runs within each task) the
//! interval must equal the estimate in both.

use std::path::{Path, PathBuf};
use std::process::Command;

use egtqc_analysis::results::{self, ResultRow};
use egtqc_core::metrics::{EvalRecord, Record};
use egtqc_core::trainer::TrainSummary;
use serde_json::{json, Value};

mod common;
use common::{egtqc, text};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("report")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn report_json(inputs: &[&Path], out: &Path, extra: &[&str]) -> Value {
    let mut args = vec!["report".to_string()];
    args.extend(inputs.iter().map(|p| p.display().to_string()));
    args.extend(["--json".into(), "--out".into(), out.display().to_string()]);
    args.extend(extra.iter().map(|s| s.to_string()));
    let o = egtqc(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// A variant's raw DMC returns, runs × tasks.
struct Variant {
    name: &'static str,
    algo: &'static str,
    returns: Vec<Vec<f64>>,
}

/// Returns in [0, 1000) on a grid of 20 (so that ties occur), from a 64-bit LCG.
fn returns(seed: u64, runs: usize, tasks: usize, offset: f64) -> Vec<Vec<f64>> {
    let mut x = seed;
    (0..runs)
        .map(|_| {
            (0..tasks)
                .map(|_| {
                    x = x
                        .wrapping_mul(6_364_136_223_846_793_005)
                        .wrapping_add(1_442_695_040_888_963_407);
                    (((x >> 33) % 50) as f64 * 20.0 + offset).min(980.0)
                })
                .collect()
        })
        .collect()
}

const TASKS: [&str; 3] = ["dmc:cheetah-run", "dmc:walker-walk", "dmc:hopper-hop"];

fn variants() -> Vec<Variant> {
    vec![
        Variant {
            name: "eg-tqc",
            algo: "eg-tqc",
            returns: returns(1, 5, 3, 200.0),
        },
        Variant {
            name: "tqc-0.99",
            algo: "tqc",
            returns: returns(2, 5, 3, 0.0),
        },
        Variant {
            name: "tqc-0.97",
            algo: "tqc",
            returns: returns(3, 4, 3, 100.0),
        },
        // Deterministic bootstrap: one run per task, and equal runs within each task.
        Variant {
            name: "single",
            algo: "other",
            returns: returns(4, 1, 3, 0.0),
        },
        Variant {
            name: "flat",
            algo: "other",
            returns: vec![vec![120.0, 640.0, 380.0]; 4],
        },
    ]
}

/// results.csv of the variants: one evaluation per run at step 1000, written with the rows
/// the report reads.
fn results_csv(variants: &[Variant]) -> Vec<u8> {
    let mut rows = Vec::new();
    for v in variants {
        for (seed, run) in v.returns.iter().enumerate() {
            for (task, &score) in TASKS.iter().zip(run) {
                rows.push(ResultRow {
                    task: task.to_string(),
                    algo: v.algo.into(),
                    gamma: None,
                    seed: seed as u64,
                    step: 1000,
                    score,
                    variant: Some(v.name.into()),
                    provenance: None,
                });
            }
        }
    }
    results::to_bytes(&rows)
}

/// The rliable interpreter, or None (with a message) where the venv is absent outside CI.
fn rliable_python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("EGTQC_RLIABLE_PYTHON") {
        return Some(PathBuf::from(p));
    }
    let python = root().join(".cache/venvs/rliable/bin/python");
    if python.exists() {
        return Some(python);
    }
    let ci = std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false" && v != "0");
    assert!(
        !ci,
        "{} is missing: `cargo xtask provision` creates it from tools/rliable_check/requirements.txt",
        python.display()
    );
    eprintln!(
        "SKIPPED: the rliable comparison needs {} (run `cargo xtask provision`); it is required \
         when CI is set",
        python.display()
    );
    None
}

const REPS: usize = 5000;

/// Our aggregate entry of `variant` and `metric`.
fn ours<'a>(report: &'a Value, variant: &str, metric: &str) -> &'a Value {
    report["aggregates"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["variant"] == variant && a["metric"] == metric)
        .unwrap_or_else(|| panic!("no {metric} of {variant}"))
}

/// Checks one estimate against rliable's entry; returns a table row.
fn compare(what: &str, ours: &Value, theirs: &Value, deterministic: bool) -> String {
    let f = |v: &Value| v.as_f64().unwrap();
    let (est, lo, hi) = (
        f(&ours["estimate"]),
        f(&ours["ci_low"]),
        f(&ours["ci_high"]),
    );
    let (r_est, r_lo, r_hi) = (
        f(&theirs["estimate"]),
        f(&theirs["ci"][0]),
        f(&theirs["ci"][1]),
    );
    assert!(
        (est - r_est).abs() <= 1e-9,
        "{what}: estimate {est} vs rliable {r_est}"
    );
    if deterministic {
        for v in [lo, hi, r_lo, r_hi] {
            assert!(
                (v - est).abs() <= 1e-12,
                "{what}: interval {v} should be {est}"
            );
        }
    } else {
        for (end, v, bracket) in [
            ("low", lo, &theirs["low_bracket"]),
            ("high", hi, &theirs["high_bracket"]),
        ] {
            let (a, b) = (f(&bracket[0]), f(&bracket[1]));
            assert!(
                a - 1e-9 <= v && v <= b + 1e-9,
                "{what}: our {end} end {v} is outside rliable's bracket [{a}, {b}] (rliable's \
                 end: {})",
                if end == "low" { r_lo } else { r_hi }
            );
        }
    }
    format!(
        "{what:32} {est:.6} vs {r_est:.6} | CI [{lo:.4}, {hi:.4}] vs rliable [{r_lo:.4}, {r_hi:.4}]"
    )
}

#[test]
fn statistics_agree_with_rliable() {
    let Some(python) = rliable_python() else {
        return;
    };
    let dir = scratch("rliable");
    let variants = variants();
    let csv = dir.join("results.csv");
    std::fs::write(&csv, results_csv(&variants)).unwrap();
    let reps = REPS.to_string();
    let ours_report = report_json(
        &[&csv],
        &dir.join("out"),
        &["--last", "1", "--reps", &reps, "--seed", "1"],
    );

    let spec = json!({
        "reps": REPS,
        "seed": 0,
        "confidence": 0.95,
        "scale": 1000.0,
        "scores": variants
            .iter()
            .map(|v| (v.name.to_string(), json!(v.returns)))
            .collect::<serde_json::Map<_, _>>(),
        "pairs": [["eg-tqc", "tqc-0.99"], ["eg-tqc", "tqc-0.97"]],
        "reps_of": {"single": 500, "flat": 500},
    });
    let spec_path = dir.join("scores.json");
    std::fs::write(&spec_path, spec.to_string()).unwrap();
    let started = std::time::Instant::now();
    let o = Command::new(&python)
        .arg(root().join("tools/rliable_check/check.py"))
        .arg(&spec_path)
        .output()
        .unwrap_or_else(|e| panic!("could not start {}: {e}", python.display()));
    assert!(
        o.status.success(),
        "check.py failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let theirs: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        theirs["consistent"], true,
        "rliable's intervals are its distribution's percentiles"
    );

    let mut table = vec![format!(
        "rliable ran in {:.1} s",
        started.elapsed().as_secs_f64()
    )];
    for v in &variants {
        let deterministic = matches!(v.name, "single" | "flat");
        for m in ["iqm", "median", "mean", "optimality_gap"] {
            table.push(compare(
                &format!("{} {m}", v.name),
                ours(&ours_report, v.name, m),
                &theirs["aggregates"][v.name][m],
                deterministic,
            ));
        }
    }
    for poi in ours_report["probability_of_improvement"]
        .as_array()
        .unwrap()
    {
        let key = format!(
            "{}>{}",
            poi["variant"].as_str().unwrap(),
            poi["over"].as_str().unwrap()
        );
        table.push(compare(
            &format!("P({key})"),
            poi,
            &theirs["probability_of_improvement"][&key],
            false,
        ));
    }
    assert_eq!(
        ours_report["probability_of_improvement"]
            .as_array()
            .unwrap()
            .len(),
        2
    );
    eprintln!("{}", table.join("\n"));
}

#[test]
fn report_writes_tables_figures_and_json_from_a_results_csv() {
    let dir = scratch("csv");
    let csv = dir.join("results.csv");
    std::fs::write(
        &csv,
        "task,algo,gamma,seed,step,score\n\
         dmc:walker-walk,eg-tqc,,0,1000,500\n\
         dmc:walker-walk,eg-tqc,,0,2000,700\n\
         dmc:walker-walk,eg-tqc,,1,1000,300\n\
         dmc:walker-walk,eg-tqc,,1,2000,900\n\
         dmc:walker-walk,tqc,0.99,0,1000,400\n\
         dmc:walker-walk,tqc,0.99,0,2000,600\n\
         fetch:reach,eg-tqc,,0,2000,0.9\n\
         fetch:reach,tqc,0.99,0,2000,0.5\n\
         pendulum,tqc,0.99,0,2000,-150\n",
    )
    .unwrap();
    let out = dir.join("out");
    let a = report_json(&[&csv], &out, &["--last", "1"]);
    let runs = a["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 6);
    let score = |task: &str, variant: &str, seed: u64| {
        runs.iter()
            .find(|r| r["task"] == task && r["variant"] == variant && r["seed"] == seed)
            .unwrap()["score"]
            .as_f64()
            .unwrap()
    };
    assert_eq!(score("dmc:walker-walk", "eg-tqc", 1), 0.9);
    assert_eq!(score("fetch:reach", "tqc-0.99", 0), 0.5);
    assert_eq!(score("pendulum", "tqc-0.99", 0), 0.9);
    assert_eq!(a["settings"]["last"], 1);
    let poi = &a["probability_of_improvement"][0];
    assert_eq!(
        (poi["variant"].as_str(), poi["over"].as_str()),
        (Some("eg-tqc"), Some("tqc-0.99"))
    );
    // walker-walk: 0.7 and 0.9 both beat 0.6; reach: 0.9 beats 0.5.
    assert_eq!(poi["estimate"], 1.0);
    assert_eq!(poi["tasks"], 2);
    for file in [
        "report.md",
        "results.csv",
        "aggregates.png",
        "aggregates.svg",
        "profiles.png",
        "iqm_curves.png",
    ] {
        assert!(out.join(file).is_file(), "{file}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("| variant | IQM | median | mean | optimality gap |"),
        "{md}"
    );
    assert!(md.contains("(return + 1500) ÷ 1500"), "{md}");
    // By default the mean of the last three evaluations (here both): (0.5 + 0.7) / 2.
    let b = report_json(&[&csv], &dir.join("out3"), &[]);
    let s = b["runs"].as_array().unwrap()[0]["score"].as_f64().unwrap();
    assert!((s - 0.6).abs() < 1e-12, "{s}");
    // Deterministic: the same input gives the same output.
    assert_eq!(b, report_json(&[&csv], &dir.join("again"), &[]));

    std::fs::write(dir.join("bad.csv"), "task,seed,score\nx,0,1\n").unwrap();
    let o = egtqc(&[
        "report",
        dir.join("bad.csv").to_str().unwrap(),
        "--out",
        dir.join("bad").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.csv") && err.contains("no column algo, gamma, step"),
        "{err}"
    );
}

#[test]
fn a_quoted_field_is_read_and_written_back_quoted() {
    let dir = scratch("quoted");
    let csv = dir.join("results.csv");
    std::fs::write(
        &csv,
        "task,algo,gamma,seed,step,score,variant\n\
         dmc:walker-walk,eg-tqc,,0,1000,500,\"eg-tqc, lr 3e-4\"\n\
         dmc:walker-walk,tqc,0.99,0,1000,400,\"say \"\"γ\"\"\"\n",
    )
    .unwrap();
    let out = dir.join("out");
    let a = report_json(&[&csv], &out, &[]);
    let variants: Vec<&str> = a["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["variant"].as_str().unwrap())
        .collect();
    assert_eq!(variants, ["eg-tqc, lr 3e-4", "say \"γ\""]);
    // Written back quoted, so the report reads its own results.csv to the same runs.
    let written = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert!(written.ends_with(",400,\"say \"\"γ\"\"\"\n"), "{written}");
    let b = report_json(&[&out.join("results.csv")], &dir.join("again"), &[]);
    assert_eq!(a["runs"], b["runs"]);
}

/// A pendulum TQC run's summary, as the trainer writes it.
fn summary() -> Value {
    serde_json::to_value(TrainSummary {
        task: "pendulum".into(),
        algo: "tqc".into(),
        seed: 4,
        steps: 2000,
        updates: 1900,
        wall_s: 1.5,
        final_eval_mean_return: -300.0,
        final_success_rate: None,
        best_eval_mean_return: -300.0,
        final_gamma: 0.98,
        prefilled: None,
        final_alpha: 0.1,
        // As a summary written before runs recorded where they trained: it still reads.
        provenance: None,
    })
    .unwrap()
}

/// A run folder outside a sweep, with neither run.toml nor a checkpoint (so the summary says
/// what the run was): two evaluations in metrics.jsonl and `summary` as summary.json.
fn run_folder(dir: &Path, summary: &str) {
    std::fs::create_dir_all(dir).unwrap();
    let metrics: String = [(1000, -900.0), (2000, -300.0)]
        .map(|(step, mean_return)| {
            let eval = Record::Eval(EvalRecord {
                step,
                mean_return,
                episodes: 1,
                gamma: 0.98,
                ..EvalRecord::default()
            });
            serde_json::to_string(&eval).unwrap() + "\n"
        })
        .concat();
    std::fs::write(dir.join("metrics.jsonl"), metrics).unwrap();
    std::fs::write(dir.join("summary.json"), summary).unwrap();
}

#[test]
fn run_summaries_are_read_as_the_trainers_type() {
    let dir = scratch("summary");
    let good = dir.join("good");
    run_folder(&good, &serde_json::to_string_pretty(&summary()).unwrap());
    // A summary cut short is a run caught writing it: left out, not an error.
    let torn = dir.join("torn");
    let text_of_good = serde_json::to_string_pretty(&summary()).unwrap();
    run_folder(&torn, &text_of_good[..text_of_good.len() / 2]);
    let a = report_json(&[&good, &torn], &dir.join("out"), &[]);
    let run = &a["runs"][0];
    assert_eq!(
        (&run["task"], &run["variant"], &run["seed"]),
        (&json!("pendulum"), &json!("tqc-0.98"), &json!(4))
    );
    // (−900 + 1500) / 1500 and (−300 + 1500) / 1500, averaged.
    assert!(
        (run["score"].as_f64().unwrap() - 0.6).abs() < 1e-12,
        "{run}"
    );
    assert_eq!(
        a["left_out"],
        json!([{"run": torn.display().to_string(), "why": "not finished (summary.json is incomplete)"}])
    );

    for (case, key) in [("missing", "steps"), ("renamed", "final_gamma")] {
        let mut s = summary();
        let fields = s.as_object_mut().unwrap();
        let value = fields.remove(key).unwrap();
        if case == "renamed" {
            fields.insert("gamma_final".into(), value);
        }
        let run = dir.join(case);
        run_folder(&run, &s.to_string());
        let out = dir.join(format!("{case}-out"));
        let o = egtqc(&[
            "report",
            run.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(!o.status.success(), "{case}");
        let err = text(&o.stderr);
        let file = run.join("summary.json").display().to_string();
        assert!(
            err.contains(&file) && err.contains(&format!("missing field `{key}`")),
            "{case}: {err}"
        );
    }
}
