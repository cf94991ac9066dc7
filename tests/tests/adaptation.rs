//! The online-adaptation path end to end, short: `launch_configs/adaptation.launch.yaml` run
//! three times over DDS (nominal robot, shifted robot with learning off, shifted robot learning
//! online), each recording both nodes, then a fourth time serving the policy the learning
//! session saved, frozen; `egtqc bag eval` reads the sessions and `egtqc bag adaptation`
//! compares them. Whether learning recovers the shift's cost takes minutes of
//! real time and is measured by the documented runs (BENCHMARKS.md), not here.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use egtqc_tests::nodes::{binary, tiny_checkpoint};
use egtqc_tests::test_domain_id;
use serde_json::Value;

/// Seconds each session runs: a few Pendulum episodes (200 steps of 50 ms) at 4× real time.
const SECONDS: &str = "14";

fn launch_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_configs/adaptation.launch.yaml")
}

/// One session of the adaptation launch file.
#[derive(Clone, Copy)]
struct Run {
    /// Salt of its ROS domain.
    salt: u16,
    /// Its folder (bags) and log name.
    name: &'static str,
    dynamics: &'static str,
    learning: bool,
    /// Further launch arguments.
    extra: &'static [&'static str],
}

impl Run {
    const fn new(salt: u16, name: &'static str, dynamics: &'static str, learning: bool) -> Self {
        Self {
            salt,
            name,
            dynamics,
            learning,
            extra: &[],
        }
    }
}

/// Starts one session of the adaptation launch file on its own ROS domain.
fn session(dir: &Path, checkpoint: &Path, run: Run) -> Child {
    let Run {
        salt,
        name,
        dynamics,
        learning,
        extra,
    } = run;
    let domain = test_domain_id(40 + salt);
    let log = std::fs::File::create(dir.join(format!("{name}.log"))).unwrap();
    Command::new(binary("egtqc"))
        .arg("launch")
        .arg(launch_file())
        .arg(format!("checkpoint:={}", checkpoint.display()))
        .args([
            "task:=pendulum",
            &format!("dynamics:={dynamics}"),
            &format!("learning:={learning}"),
            "real_time_factor:=4",
            &format!("duration:={SECONDS}"),
        ])
        .args(extra)
        .arg(format!("record:={}", dir.join(name).display()))
        .arg(format!(
            "save_directory:={}",
            dir.join(format!("{name}-online")).display()
        ))
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(Stdio::from(log.try_clone().unwrap()))
        .stderr(Stdio::from(log))
        .spawn()
        .expect("start egtqc launch")
}

fn egtqc_json(args: &[&str]) -> Value {
    let out = Command::new(binary("egtqc")).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "egtqc {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("egtqc {args:?}: {e}\n{stdout}"))
}

#[test]
fn an_adaptation_session_is_recorded_evaluated_and_compared() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let checkpoint = tiny_checkpoint(&dir.join("train"));
    // Pendulum has no MuJoCo model to change; the shift is the observation noise.
    let runs = [
        Run::new(0, "nominal", "none", false),
        Run::new(1, "shifted", "obs_noise=0.5", false),
        // Served as BENCHMARKS.md's walker sessions are: the mean action, half of each
        // minibatch from the newest transitions.
        Run {
            extra: &["deterministic:=true", "recent_fraction:=0.5"],
            ..Run::new(2, "adapted", "obs_noise=0.5", true)
        },
    ];
    let children: Vec<(&str, Child)> = runs
        .iter()
        .map(|&run| (run.name, session(dir, &checkpoint, run)))
        .collect();
    for (name, mut child) in children {
        let status = child.wait().unwrap();
        let log = std::fs::read_to_string(dir.join(format!("{name}.log"))).unwrap_or_default();
        assert!(status.success(), "{name} session failed:\n{log}");
    }
    // The policy the learning session ended with, served with learning off.
    let online = dir.join("adapted-online");
    let frozen_run = Run {
        extra: &["deterministic:=true"],
        ..Run::new(3, "frozen", "obs_noise=0.5", false)
    };
    let status = session(dir, &online, frozen_run).wait().unwrap();
    let log = std::fs::read_to_string(dir.join("frozen.log")).unwrap_or_default();
    assert!(status.success(), "frozen session failed:\n{log}");

    let adapted = dir.join("adapted");
    let eval = egtqc_json(&["bag", "eval", adapted.to_str().unwrap(), "--json"]);
    let summary = &eval["summary"];
    assert!(
        summary["complete_episodes"].as_u64().unwrap() >= 2,
        "{summary}"
    );
    assert!(
        summary["status_messages"].as_u64().unwrap() >= 5,
        "{summary}"
    );
    // The learner ran: the last status has more updates than the checkpoint brought, and the
    // episodes say which policy version served them.
    let episodes = eval["episodes"].as_array().unwrap();
    let versions: Vec<u64> = episodes
        .iter()
        .filter_map(|e| e["policy_version_at_start"].as_u64())
        .collect();
    assert_eq!(versions.len(), episodes.len(), "{eval}");
    assert!(versions.windows(2).all(|w| w[0] <= w[1]), "{versions:?}");
    assert!(eval["status_summary"]["updates_last"].as_u64().unwrap() > 0);
    // The bridge's bag records the shift it simulated.
    let metadata =
        std::fs::read_to_string(adapted.join("sim_bridge").join("metadata.yaml")).unwrap();
    assert!(metadata.contains("obs_noise=0.5"), "{metadata}");

    let shifted = dir.join("shifted");
    let nominal = dir.join("nominal");
    let frozen = dir.join("frozen");
    let out = dir.join("compare");
    let result = egtqc_json(&[
        "bag",
        "adaptation",
        "--nominal",
        nominal.to_str().unwrap(),
        "--shifted",
        shifted.to_str().unwrap(),
        "--adapted",
        adapted.to_str().unwrap(),
        "--frozen",
        frozen.to_str().unwrap(),
        "--window",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(result["score"], "return");
    let sessions = result["sessions"].as_array().unwrap();
    assert_eq!(sessions.len(), 4, "{result}");
    assert_eq!(sessions[3]["role"], "frozen", "{result}");
    assert!(result["frozen_recovered"].is_f64(), "{result}");
    let nominal_mean = result["nominal"].as_f64().unwrap();
    let loss = result["loss"].as_f64().unwrap();
    assert!(
        (nominal_mean - result["shifted"].as_f64().unwrap() - loss).abs() < 1e-9,
        "{result}"
    );
    for file in [
        "adaptation.md",
        "adaptation.json",
        "adaptation.svg",
        "adaptation.png",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
}
