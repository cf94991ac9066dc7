//! `train.time_feature` and `train.action_repeat` end to end: a run trained with them records
//! the interface they give the task (one more input for the time feature; ⌈T / k⌉ steps and
//! k times the control period for action repeat), is evaluated by `egtqc eval` on the same
//! wrapped task and exported with that input size; `robot-config` writes the robot's file at
//! the robot's sizes (the node adds the time feature and holds repeated actions itself); a
//! run without them records no trace of either.

use std::path::Path;

mod common;
use common::checkpoint_meta as meta;
use common::{egtqc, small_run_file as run_file, text, train_run as train};

/// `egtqc eval --json` of the run in `run`.
fn eval(run: &Path, episodes: &str) -> serde_json::Value {
    let o = egtqc(&[
        "eval",
        &run.to_string_lossy(),
        "--episodes",
        episodes,
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    serde_json::from_str(text(&o.stdout).trim()).unwrap()
}

#[test]
fn a_pendulum_run_with_both_checkpoints_evaluates_and_exports() {
    let tmp = tempfile::tempdir().unwrap();
    let config = run_file(
        tmp.path(),
        "both",
        "pendulum",
        "time_feature = true\naction_repeat = 2\n",
    );
    let run = tmp.path().join("run");
    train(&config, &run, "300");
    let meta = meta(&run);
    // Pendulum's 3 observations and the time feature; 200 task steps in steps of 2.
    assert_eq!(meta["task"]["obs_dim"], 4, "{meta}");
    assert_eq!(meta["task"]["max_episode_steps"], 100, "{meta}");
    assert_eq!(meta["task"]["control_timestep"], 0.1, "{meta}");
    assert_eq!(meta["config"]["train"]["time_feature"], true, "{meta}");
    assert_eq!(meta["config"]["train"]["action_repeat"], 2, "{meta}");
    let report = eval(&run, "2");
    let returns = report["returns"].as_array().unwrap();
    assert_eq!(returns.len(), 2, "{report}");
    // An episode's return sums all 200 task rewards, each in [−16.3, 0].
    for r in returns {
        let r = r.as_f64().unwrap();
        assert!((-200.0 * 16.3..=0.0).contains(&r), "{report}");
    }
    // Resuming continues on the same wrapped task.
    let o = egtqc(&[
        "train",
        "--config",
        &config,
        "--steps",
        "400",
        "--out",
        &run.to_string_lossy(),
        "--resume",
        "--no-progress",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    // The exported actor reads the checkpoint's 4 inputs.
    let onnx = tmp.path().join("policy.onnx");
    let o = egtqc(&[
        "export",
        "onnx",
        &run.to_string_lossy(),
        "-o",
        &onnx.to_string_lossy(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stdout = text(&o.stdout);
    assert!(
        stdout.contains("observation [N, 4] -> action [N, 1]"),
        "{stdout}"
    );
}

#[test]
fn a_run_without_them_records_no_trace_of_either() {
    let tmp = tempfile::tempdir().unwrap();
    let config = run_file(tmp.path(), "plain", "pendulum", "");
    let run = tmp.path().join("run");
    train(&config, &run, "150");
    let meta = meta(&run);
    assert_eq!(meta["task"]["obs_dim"], 3, "{meta}");
    assert_eq!(meta["task"]["max_episode_steps"], 200, "{meta}");
    let train = &meta["config"]["train"];
    assert!(train.get("time_feature").is_none(), "{meta}");
    assert!(train.get("action_repeat").is_none(), "{meta}");
    let run_json = std::fs::read_to_string(run.join("checkpoint/meta.json")).unwrap();
    assert!(!run_json.contains("time_feature") && !run_json.contains("action_repeat"));
}

#[test]
fn hopper_stand_with_action_repeat_two_takes_half_the_steps_per_episode() {
    let tmp = tempfile::tempdir().unwrap();
    let config = run_file(
        tmp.path(),
        "repeat",
        "dmc:hopper-stand",
        "action_repeat = 2\n",
    );
    let run = tmp.path().join("run");
    train(&config, &run, "200");
    let meta = meta(&run);
    assert_eq!(meta["task"]["obs_dim"], 15, "{meta}");
    assert_eq!(meta["task"]["max_episode_steps"], 500, "{meta}");
    let period = meta["task"]["control_timestep"].as_f64().unwrap();
    assert!(
        (period - 0.04).abs() < 1e-12,
        "twice the hopper's 0.02 s: {meta}"
    );
    let report = eval(&run, "1");
    // A DMC return sums every one of the 1000 task rewards, each in [0, 1].
    let r = report["returns"][0].as_f64().unwrap();
    assert!((0.0..=1000.0).contains(&r), "{report}");
    // The robot is the hopper itself: its 15 observations, one command per 0.02 s period.
    let file = robot_file(&run);
    assert!(file.contains("dmc:hopper-stand"), "{file}");
}

/// `egtqc robot-config --checkpoint` of the run in `run`: the file it prints, which it has
/// checked against the checkpoint's robot-level sizes.
fn robot_file(run: &Path) -> String {
    let o = egtqc(&["robot-config", "--checkpoint", &run.to_string_lossy()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    text(&o.stdout)
}

#[test]
fn fetch_reach_with_the_time_feature_has_one_more_input() {
    let tmp = tempfile::tempdir().unwrap();
    let config = run_file(tmp.path(), "time", "fetch:reach", "time_feature = true\n");
    let run = tmp.path().join("run");
    train(&config, &run, "200");
    let meta = meta(&run);
    assert_eq!(meta["task"]["obs_dim"], 10 + 1, "{meta}");
    assert_eq!(meta["task"]["max_episode_steps"], 50, "{meta}");
    assert_eq!(meta["task"]["goal"]["goal_dim"], 3, "{meta}");
    assert_eq!(
        meta["obs_dim"],
        10 + 1 + 3,
        "the policy's input: observation and goal"
    );
    let report = eval(&run, "2");
    assert!(report["success_rate"].as_f64().is_some(), "{report}");
    // The robot shows the arm's 10 observations; the node appends the time left.
    let file = robot_file(&run);
    let terms = "observation: [grip_pos, gripper_state, grip_velp, gripper_vel]";
    assert!(file.contains(terms), "{file}");
}

#[test]
fn action_repeat_on_a_goal_task_is_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let config = run_file(tmp.path(), "goal", "fetch:reach", "action_repeat = 2\n");
    let o = egtqc(&[
        "train",
        "--config",
        &config,
        "--steps",
        "10",
        "--out",
        &tmp.path().join("run").to_string_lossy(),
        "--no-progress",
    ]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(err.contains("train.action_repeat = 2"), "{err}");
    assert!(err.contains("hindsight"), "{err}");
}
