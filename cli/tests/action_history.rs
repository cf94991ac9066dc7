//! `train.action_history` end to end: a run trained with the last actions in its input
//! records the wider interface, is evaluated on the same wrapped task, and gets a robot file
//! whose last term is that history, so the sizes add up.

use std::path::Path;

mod common;
use common::checkpoint_meta as meta;
use common::{egtqc, small_run_file, text, train_run};

/// The shipped Pendulum run file with `action_history = K` in `[train]` and small networks
/// (the test checks the plumbing, not learning).
fn run_file(dir: &Path, task: &str, k: usize) -> String {
    small_run_file(
        dir,
        &format!("run-{k}"),
        task,
        &format!("action_history = {k}\n"),
    )
}

#[test]
fn a_pendulum_run_with_two_past_actions_checkpoints_and_evaluates() {
    let tmp = tempfile::tempdir().unwrap();
    let config = run_file(tmp.path(), "pendulum", 2);
    let run = tmp.path().join("run");
    let out = run.to_string_lossy().into_owned();
    train_run(&config, Path::new(&out), "300");
    let meta = meta(&run);
    // Pendulum's 3 observations and 2 past 1-D actions.
    assert_eq!(meta["task"]["obs_dim"], 5, "{meta}");
    assert_eq!(meta["config"]["train"]["action_history"], 2, "{meta}");
    let o = egtqc(&["eval", &out, "--episodes", "2", "--json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let report: serde_json::Value = serde_json::from_str(text(&o.stdout).trim()).unwrap();
    assert!(report["mean_return"].as_f64().unwrap().is_finite());
    // Resuming continues on the same wrapped task.
    let o = egtqc(&[
        "train",
        "--config",
        &config,
        "--steps",
        "500",
        "--out",
        &out,
        "--resume",
        "--no-progress",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
}

#[test]
fn a_run_without_the_key_records_no_trace_of_it() {
    let tmp = tempfile::tempdir().unwrap();
    let config = run_file(tmp.path(), "pendulum", 0);
    let run = tmp.path().join("run");
    train_run(&config, &run, "150");
    let meta = meta(&run);
    assert_eq!(meta["task"]["obs_dim"], 3, "{meta}");
    assert!(
        meta["config"]["train"].get("action_history").is_none(),
        "{meta}"
    );
}

#[test]
fn robot_config_ends_the_observation_with_the_action_history() {
    let tmp = tempfile::tempdir().unwrap();
    let config = run_file(tmp.path(), "dmc:hopper-stand", 2);
    let run = tmp.path().join("run");
    train_run(&config, &run, "150");
    assert_eq!(
        meta(&run)["task"]["obs_dim"],
        15 + 2 * 4,
        "the hopper's 15, 2 past 4-D actions"
    );
    let file = tmp.path().join("robot.yaml");
    let o = egtqc(&[
        "robot-config",
        "--checkpoint",
        &run.to_string_lossy(),
        "-o",
        &file.to_string_lossy(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let robot = egtqc_robot::RobotFile::load(&file, "/egtqc_policy").unwrap();
    robot.check_sizes(15 + 2 * 4, 0, 4).unwrap();
    let yaml = std::fs::read_to_string(&file).unwrap();
    assert!(
        yaml.contains("last_actions: {type: action_history, length: 2}"),
        "{yaml}"
    );
    let last = robot.observation.last().unwrap();
    assert_eq!(last.name, "last_actions", "{yaml}");
}
