//! The README's first command in a shortened mode: `egtqc demo` on Pendulum with a small
//! training budget and a short online phase, end to end (train → both nodes over DDS with
//! online learning and recording → bag evaluation), then the artifacts are checked,
//! timings.json with every phase among them.

use std::process::Command;

use egtqc_bag::BagReader;
use egtqc_core::checkpoint;
use egtqc_msgs::Observation;
use egtqc_summary::{BridgeSummary, PolicySummary, Summary};
use egtqc_tests::nodes::{binary, scratch, tiny_checkpoint};
use egtqc_tests::test_domain_id;

#[test]
fn shortened_demo_produces_a_loadable_checkpoint_bags_and_a_report() {
    let tmp = scratch("demo");
    let out = tmp.path().join("demo");
    let run = Command::new(binary("egtqc"))
        .args([
            "demo",
            "--task",
            "pendulum",
            "--train-steps",
            "400",
            "--online-seconds",
            "10",
            // What `cargo xtask demo` passes: the times of its provision and build phases.
            "--prior-phase=provision=1.5",
            "--prior-phase=build=2.5",
            "--out",
        ])
        .arg(&out)
        .env("ROS_DOMAIN_ID", test_domain_id(21).to_string())
        .output()
        .expect("run egtqc demo");
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        run.status.success(),
        "demo failed\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );

    // The trained and the online checkpoints load.
    let trained = checkpoint::load(&out.join("train/checkpoint")).unwrap();
    assert_eq!(trained.meta.config.train.task, "pendulum");
    let online = checkpoint::load(&out.join("train/checkpoint-online")).unwrap();
    assert!(
        online.meta.updates > trained.meta.updates,
        "the node learned online"
    );

    // The bridge's bag reads back: observations of whole episodes from the 10 s session
    // (20 Hz control → about 200 steps).
    let bag = BagReader::open(out.join("session/sim_bridge")).unwrap();
    let observations: Vec<Observation> = bag
        .messages(&["/sim_bridge/observation"])
        .map(|m| m.decode::<Observation>().unwrap())
        .collect();
    assert!(
        observations.len() > 100,
        "{} observations",
        observations.len()
    );
    assert!(observations.iter().any(|o| !o.applied_action.is_empty()));
    assert!(out.join("session/egtqc_policy/metadata.yaml").is_file());

    // The report has the per-episode table and its figures.
    let report = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    assert!(report.contains("## Episodes"), "{report}");
    let rows = report
        .lines()
        .filter(|l| l.starts_with("| 0 |") || l.starts_with("| 1 |"))
        .count();
    assert!(rows >= 1, "no per-episode rows:\n{report}");
    for png in ["returns.png", "learner.png"] {
        let bytes = std::fs::read(out.join("report").join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
    }
    assert!(
        stdout.contains("report:") && stdout.contains("checkpoint (after online):"),
        "{stdout}"
    );

    // Every phase is timed: headers and durations as it goes, then the table, then the file.
    let phases = ["provision", "build", "train", "serve+record", "evaluate"];
    for (i, name) in phases.iter().enumerate().skip(2) {
        let n = i + 1;
        assert!(
            stderr.contains(&format!("=== demo {n}/5 {name}: "))
                && stderr.contains(&format!("=== demo {n}/5 {name}: done in ")),
            "no header or duration for phase {n} {name}:\n{stderr}"
        );
    }
    assert!(stdout.contains("=== demo: time per phase"), "{stdout}");
    for name in phases {
        assert!(
            stdout.lines().any(|l| l.contains(&format!("/5  {name} "))),
            "{name} not in the table:\n{stdout}"
        );
    }
    assert!(
        stdout.lines().any(|l| l.trim_start().starts_with("total ")),
        "{stdout}"
    );
    let timings: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timings.json")).unwrap()).unwrap();
    let listed = timings["phases"].as_array().expect("phases array");
    let names: Vec<&str> = listed.iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names, phases, "{timings}");
    let mut sum = 0.0;
    for (i, p) in listed.iter().enumerate() {
        assert_eq!(p["number"].as_u64(), Some(i as u64 + 1), "{timings}");
        let seconds = p["seconds"].as_f64().expect("seconds");
        assert!(seconds > 0.0, "{timings}");
        sum += seconds;
    }
    assert_eq!(
        listed[1]["seconds"].as_f64(),
        Some(2.5),
        "prior phases kept"
    );
    // The online phase lasts at least its --online-seconds.
    assert!(listed[3]["seconds"].as_f64().unwrap() >= 10.0, "{timings}");
    let total = timings["total_seconds"].as_f64().expect("total_seconds");
    assert!((total - sum).abs() < 1e-6, "{timings}");
    assert_eq!(timings["complete"], true, "{timings}");
}

/// `egtqc launch launch_configs/system.launch.yaml` with nothing but the checkpoint: the
/// defaults (`record:=''`, `duration:=0`) must reach both nodes as "no recording" and "run
/// until stopped" (here `duration:=4` stops them; a recording default would write bags).
#[test]
fn system_launch_file_runs_with_its_defaults() {
    let tmp = scratch("launch-defaults");
    let dir = tmp.path();
    let checkpoint = tiny_checkpoint(&dir.join("train"));
    let launch_file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../launch_configs/system.launch.yaml");
    let run = Command::new(binary("egtqc"))
        .arg("launch")
        .arg(&launch_file)
        .arg(format!("checkpoint:={}", checkpoint.display()))
        .args(["task:=pendulum", "duration:=4"])
        .current_dir(dir)
        .env("ROS_DOMAIN_ID", test_domain_id(22).to_string())
        .output()
        .expect("run egtqc launch");
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        run.status.success(),
        "launch failed\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );
    // Each node prints its JSON summary on a clean exit, behind the launcher's prefix, and
    // it reads as the node's summary type.
    let summary = |node: &str| {
        stdout
            .lines()
            .rev()
            .filter(|l| l.starts_with(&format!("[{node}]")))
            .find_map(|l| l.find('{').map(|at| &l[at..]))
            .unwrap_or_else(|| panic!("no summary from {node}:\n{stdout}"))
            .to_string()
    };
    BridgeSummary::from_json(&summary("sim_bridge")).expect("sim_bridge's summary");
    PolicySummary::from_json(&summary("egtqc_policy")).expect("egtqc_policy's summary");
    let entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(entries, ["train"], "nothing recorded by default");
}
