//! The `egtqc` binary as a user runs it.

use std::process::Output;

mod common;
use common::egtqc;

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn train_then_eval_then_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let out = dir.to_str().unwrap();
    let o = egtqc(&[
        "train",
        "--steps",
        "400",
        "--seed",
        "3",
        "--algo",
        "tqc",
        "--gamma",
        "0.97",
        "--out",
        out,
        "--no-progress",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("pendulum tqc seed 3"), "{}", stdout(&o));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["algo"], "tqc");
    assert_eq!(summary["steps"], 400);
    assert_eq!(summary["final_gamma"], 0.97);
    assert!(summary["final_eval_mean_return"].as_f64().unwrap() < 0.0);

    let o = egtqc(&["eval", out, "--episodes", "2", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(report["episodes"], 2);
    assert_eq!(report["returns"].as_array().unwrap().len(), 2);
    assert!(report["mean_return"].as_f64().unwrap().is_finite());

    let o = egtqc(&[
        "train",
        "--steps",
        "600",
        "--seed",
        "3",
        "--algo",
        "tqc",
        "--gamma",
        "0.97",
        "--out",
        out,
        "--resume",
        "--no-progress",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 600);
    assert_eq!(summary["updates"], 500);
}

#[test]
fn bench_update_prints_one_json_object() {
    let o = egtqc(&[
        "bench",
        "update",
        "--critics",
        "2",
        "--threads",
        "1",
        "--updates",
        "3",
        "--warmup",
        "1",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    for key in [
        "updates_per_s",
        "peak_rss_mb",
        "sgemm_peak_gflops",
        "fraction_of_peak",
    ] {
        assert!(r[key].as_f64().unwrap() > 0.0, "{key} in {r}");
    }
    assert_eq!(r["critics"], 2);
    assert_eq!(r["obs_dim"], 11);
    assert_eq!(r["act_dim"], 3);
}

#[test]
fn bench_inference_reports_both_latencies_for_the_tasks_sizes() {
    let o = egtqc(&[
        "bench",
        "inference",
        "--task",
        "fetch:reach",
        "--calls",
        "200",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    // fetch:reach: 10 observation + 3 goal values, 4 action values.
    assert_eq!(
        (r["input_dim"].as_u64(), r["act_dim"].as_u64()),
        (Some(13), Some(4))
    );
    for key in [
        "action_p50_us",
        "action_p99_us",
        "decide_p50_us",
        "decide_p99_us",
    ] {
        assert!(r[key].as_f64().unwrap() > 0.0, "{key} in {r}");
    }
    assert!(
        r["action_p50_us"].as_f64() <= r["action_p99_us"].as_f64(),
        "{r}"
    );
    let bad = egtqc(&["bench", "inference", "--task", "dmc:no-such-task"]);
    assert!(!bad.status.success());
    assert!(stderr(&bad).contains("no-such-task"), "{}", stderr(&bad));
}

#[test]
fn bench_train_times_the_steps_after_the_warm_up() {
    let o = egtqc(&[
        "bench", "train", "--task", "pendulum", "--warmup", "256", "--steps", "40", "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(r["warmup_steps"], 256);
    // Rounds are one step each; the clock starts at the round that ends the warm-up (step
    // 256), so all 40 steps with an update are timed.
    assert_eq!(r["timed_steps"], 40, "{r}");
    assert!(r["steps_per_s"].as_f64().unwrap() > 0.0, "{r}");
}

#[test]
fn bench_replay_reports_memory_close_to_the_raw_bytes() {
    let o = egtqc(&["bench", "replay", "--capacity", "200000", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    let raw = r["raw_mb"].as_f64().unwrap();
    assert!(
        (raw - 200_000.0 * 27.0 * 4.0 / 1048576.0).abs() < 1e-9,
        "{r}"
    );
    assert!(r["rss_growth_mb"].as_f64().unwrap() > 0.0);
}

#[test]
fn reset_state_and_rollout_replay_a_seeded_episode() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    for task in ["pendulum", "dmc:hopper-stand", "fetch:reach"] {
        let o = egtqc(&["env", "reset-state", "--task", task, "--seed", "5"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let state: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
        let act_dim = if task == "pendulum" { 1 } else { 4 };
        let goal_task = task.starts_with("fetch:");
        let state_path = dir.join("state.json");
        std::fs::write(&state_path, stdout(&o)).unwrap();
        let actions: String = (0..5)
            .map(|k| format!("{:?}\n", vec![0.1 * k as f64; act_dim]))
            .collect();
        let actions_path = dir.join("actions.jsonl");
        std::fs::write(&actions_path, actions).unwrap();
        let out = dir.join("rollout.jsonl");
        let run = |out: &std::path::Path| {
            let o = egtqc(&[
                "env",
                "rollout",
                "--task",
                task,
                "--init-state",
                state_path.to_str().unwrap(),
                "--actions",
                actions_path.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ]);
            assert!(o.status.success(), "{task}: {}", stderr(&o));
            std::fs::read_to_string(out).unwrap()
        };
        let first = run(&out);
        let lines: Vec<serde_json::Value> = first
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 5, "{task}");
        assert!(lines
            .iter()
            .all(|l| l["reward"].is_number() && l["obs"].is_array()));
        assert_eq!(lines[0]["desired_goal"].is_array(), goal_task, "{task}");
        assert_eq!(lines[0]["achieved_goal"].is_array(), goal_task, "{task}");
        assert_eq!(
            first,
            run(&dir.join("again.jsonl")),
            "{task}: rollouts are deterministic"
        );
        assert!(state["qpos"].is_array());
    }
}

/// Runs egtqc expecting failure with `message` on stderr.
fn fails_with(args: &[&str], message: &str) {
    let o = egtqc(args);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert!(stderr(&o).contains(message), "{args:?}: {}", stderr(&o));
}

#[test]
fn bad_input_gets_a_clear_message_and_a_failure_code() {
    // A folder that never holds a checkpoint.
    let tmp = tempfile::tempdir().unwrap();
    let never_dir = tmp.path().join("never");
    let never = never_dir.to_string_lossy().into_owned();
    fails_with(
        &[
            "train",
            "--task",
            "dmc:cartpole-fly",
            "--steps",
            "10",
            "--out",
            &never,
        ],
        "unknown task \"dmc:cartpole-fly\"",
    );
    fails_with(&["eval", "/nonexistent/run"], "meta.json");
    fails_with(
        &[
            "train", "--algo", "eg-tqc", "--gamma", "0.5", "--out", &never,
        ],
        "outside [0.97, 0.99]",
    );
    fails_with(
        &["plot", &never, "--out", "x.pdf"],
        "must name an .svg or .png file",
    );
    // Resuming needs a checkpoint to resume from (goal tasks included: their hindsight
    // buffer is checkpointed).
    fails_with(
        &[
            "train",
            "--task",
            "fetch:reach",
            "--resume",
            "--out",
            &never,
        ],
        "meta.json",
    );

    let o = egtqc(&["env", "list"]);
    assert!(o.status.success());
    assert!(stdout(&o).lines().any(|l| l == "pendulum"));
}

/// Every cause of an error is printed once: error types print their own message and return
/// the cause from `source()`, and the binary prints the chain.
#[test]
fn each_cause_of_an_error_is_printed_once() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run").to_string_lossy().into_owned();
    for args in [
        &["eval", "/nonexistent/run"][..],
        &["launch", "/nonexistent/demo.launch.yaml"],
        &["train", "--config", "/nonexistent/run.toml", "--out", &out],
    ] {
        let o = egtqc(args);
        assert!(!o.status.success(), "{args:?} succeeded");
        let err = stderr(&o);
        // The operating system's reason (Linux's text of ENOENT).
        let count = err.matches("No such file or directory").count();
        assert_eq!(count, 1, "{args:?}: {err}");
    }
}

/// A checkpoint saved before checkpoints recorded their task (here: a fresh one with `task`
/// removed from meta.json) gets its interface from `checkpoint upgrade`; `checkpoint info`
/// shows it; a second upgrade leaves it alone.
#[test]
fn checkpoint_upgrade_records_the_interface_and_info_shows_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let config = dir.join("small.toml");
    std::fs::write(
        &config,
        "[train]\ntask = \"pendulum\"\nsteps = 150\neval_episodes = 1\n\n\
         [learner]\nactor_hidden = [16]\ncritic_hidden = [16, 16]\nbatch_size = 16\n",
    )
    .unwrap();
    let run = dir.join("run");
    let (run_s, config_s) = (run.to_str().unwrap(), config.to_str().unwrap());
    let o = egtqc(&[
        "train",
        "--config",
        config_s,
        "--out",
        run_s,
        "--no-progress",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));

    let info = |args: &[&str]| {
        let o = egtqc(args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        stdout(&o)
    };
    let json = |path: &str| -> serde_json::Value {
        serde_json::from_str(info(&["checkpoint", "info", path, "--json"]).trim()).unwrap()
    };
    let fresh = json(run_s);
    assert_eq!(fresh["task"], "pendulum");
    assert_eq!(fresh["interface"]["name"], "pendulum");
    assert_eq!(fresh["interface"]["action_high"], serde_json::json!([2.0]));
    assert_eq!(
        (fresh["obs_dim"].as_u64(), fresh["act_dim"].as_u64()),
        (Some(3), Some(1))
    );
    assert_eq!(fresh["updates"], 50);
    assert!(fresh["gamma_h"].as_f64().unwrap() > 0.9);
    assert_eq!(fresh["replay"]["kind"], "plain");
    assert_eq!(fresh["replay"]["rows"], 150);
    let o = egtqc(&["checkpoint", "upgrade", run_s]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("already records"), "{}", stdout(&o));

    // Make it an old checkpoint: no `task` in the sidecar.
    let ckpt = run.join("checkpoint");
    let meta_path = ckpt.join("meta.json");
    let mut meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&meta_path).unwrap()).unwrap();
    let recorded = meta.as_object_mut().unwrap().remove("task").unwrap();
    std::fs::write(&meta_path, serde_json::to_vec_pretty(&meta).unwrap()).unwrap();
    let model = std::fs::read(ckpt.join("model.safetensors")).unwrap();
    let ckpt_s = ckpt.to_str().unwrap();
    assert!(json(ckpt_s)["interface"].is_null());
    assert!(
        info(&["checkpoint", "info", ckpt_s]).contains("no interface recorded"),
        "the text form says what is missing"
    );

    let out = info(&["checkpoint", "upgrade", ckpt_s]);
    assert!(out.contains("recorded the interface of pendulum"), "{out}");
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&meta_path).unwrap()).unwrap();
    assert_eq!(
        meta["task"], recorded,
        "the interface the trainer would have recorded"
    );
    assert_eq!(
        std::fs::read(ckpt.join("model.safetensors")).unwrap(),
        model
    );
    let text = info(&["checkpoint", "info", run_s]);
    assert!(
        text.contains("task: pendulum (observation 3, action 1"),
        "{text}"
    );
    assert!(text.contains("replay: plain, 150 transitions"), "{text}");
    // The upgraded checkpoint still evaluates.
    let o = egtqc(&["eval", run_s, "--episodes", "1", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));

    fails_with(&["checkpoint", "info", "/nonexistent/run"], "meta.json");
}

/// A run file with `[train.normalize]`: training saves the statistics and `eval` acts with
/// them (and says so); a bad clip is refused, naming the setting.
#[test]
fn a_normalizing_run_file_trains_evaluates_and_bad_settings_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let shipped = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../egtqc_core/configs/pendulum.toml"),
    )
    .unwrap();
    let with = |extra: &str| {
        let path = tmp.path().join(format!("run-{}.toml", extra.len()));
        std::fs::write(&path, format!("{shipped}\n{extra}\n")).unwrap();
        path.to_string_lossy().into_owned()
    };
    let good = with("[train.normalize]\nclip = 5.0");
    let out = tmp.path().join("run").to_string_lossy().into_owned();
    let o = egtqc(&[
        "train",
        "--config",
        &good,
        "--steps",
        "300",
        "--out",
        &out,
        "--no-progress",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = egtqc(&["eval", &out, "--episodes", "1", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(report["normalized_inputs"], true);

    let bad = with("[train.normalize]\nclip = -1.0");
    fails_with(
        &["train", "--config", &bad, "--steps", "10", "--out", &out],
        "normalize needs a positive clip",
    );
}
