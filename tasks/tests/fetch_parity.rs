//! Parity of the Fetch tasks with Gymnasium-Robotics 1.4.2 (`FetchReach-v4`, ...) on
//! MuJoCo 3.17.0: `tools/parity/fetch/reference.py`, run in the reference venv (see
//! [`reference`]), records the state right after a Python `reset`, 50 actions and every step's
//! observation, goals, reward and flags. Each test
//! puts the Rust task in that state, replays the actions and compares everything to 1e-8.
//! The setup constants (`_env_setup`: initial qpos/qvel/time, gripper position, table height)
//! are compared as well, since the Rust `reset` starts from them.
//!
//! With `FETCH_PARITY_TRACE=1` the comparisons print every error (and where in the vector it
//! is largest) instead of stopping at the first failure.

mod reference;

use egtqc_core::env::Env;
use egtqc_core::env::GoalReward;
use egtqc_tasks::fetch::{self, FetchTask};
use serde_json::Value;

const TOL: f64 = 1e-8;

/// Episodes known to leave the 1e-8 band, `(task, kind, first step off)`: from that step on
/// only finiteness and the episode flags are checked, and the recording must show Python itself
/// ill-conditioned there (`horizon` ≤ that step: one-ulp perturbations of the reset state move
/// Python's own trajectory by more than 1e-8). The Python wheel's libmujoco and the one Rust
/// links are different builds of 3.17.0 that differ by ~1e-16; in the scripted FetchSlide
/// episode the left finger first touches the puck at step 2 and the puck contacts amplify that
/// to ~5e-3 (object angular velocity) within the step.
const KNOWN_DIVERGENCE: &[(&str, &str, usize)] = &[("slide", "scripted", 2)];

fn recorded(task: &str) -> Value {
    let text = reference::read("fetch", task);
    serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("Gymnasium-Robotics reference of {task}: {e}"))
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Largest |a − b|, asserting equal lengths.
fn max_err(what: &str, got: &[f64], want: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len(), "{what}: length");
    got.iter()
        .zip(want)
        .map(|(g, w)| (g - w).abs())
        .fold(0.0, f64::max)
}

fn check(what: &str, got: &[f64], want: &[f64], worst: &mut f64) {
    let e = max_err(what, got, want);
    if std::env::var_os("FETCH_PARITY_TRACE").is_some() {
        let (i, d) = got
            .iter()
            .zip(want)
            .map(|(g, w)| (g - w).abs())
            .enumerate()
            .fold((0, 0.0), |b, (i, d)| if d > b.1 { (i, d) } else { b });
        eprintln!("{what}: max error {e:e} at index {i} ({d:e})");
        *worst = worst.max(e);
        return;
    }
    assert!(
        e <= TOL,
        "{what}: max error {e:e}\n got  {got:?}\n want {want:?}"
    );
    *worst = worst.max(e);
}

fn make(task: &str) -> FetchTask {
    fetch::make(&format!("fetch:{task}")).unwrap_or_else(|e| panic!("{e}"))
}

/// `_env_setup` of the Rust task against Python's.
fn setup_matches(task: &str) -> f64 {
    let fx = recorded(task);
    let env = make(task);
    let s = &fx["setup"];
    let mut worst = 0.0f64;
    let (time, qpos, qvel) = env.initial_state();
    check(
        "initial_time",
        &[time],
        &[s["initial_time"].as_f64().unwrap()],
        &mut worst,
    );
    check(
        "initial_qpos",
        qpos,
        &floats(&s["initial_qpos"]),
        &mut worst,
    );
    check(
        "initial_qvel",
        qvel,
        &floats(&s["initial_qvel"]),
        &mut worst,
    );
    check(
        "initial_gripper_xpos",
        &env.initial_gripper_xpos(),
        &floats(&s["initial_gripper_xpos"]),
        &mut worst,
    );
    if let Some(h) = s["height_offset"].as_f64() {
        check("height_offset", &[env.height_offset()], &[h], &mut worst);
    }
    assert!((env.dt() - fx["dt"].as_f64().unwrap()).abs() < 1e-15);
    eprintln!("{task}: setup max error {worst:e}");
    worst
}

/// Replays each of the recorded episodes (on one task) from its post-reset state.
fn replay_matches(task: &str) -> f64 {
    let fx = recorded(task);
    let mut env = make(task);
    let mut worst = 0.0f64;
    for ep in fx["episodes"].as_array().unwrap() {
        let kind = ep["kind"].as_str().unwrap();
        let off = KNOWN_DIVERGENCE
            .iter()
            .find(|(t, k, _)| *t == task && *k == kind)
            .map(|&(_, _, step)| step);
        if let Some(step) = off {
            let h = ep["horizon"].as_u64().map(|h| h as usize);
            assert!(
                h.is_some_and(|h| h <= step),
                "{task} ({kind}): Python's own horizon {h:?} does not explain a divergence at {step}"
            );
        }
        let e = replay_episode(&mut env, &format!("{task} ({kind})"), ep, off);
        eprintln!("{task} ({kind}): replay max error {e:e}");
        worst = worst.max(e);
    }
    worst
}

fn replay_episode(env: &mut FetchTask, task: &str, ep: &Value, off: Option<usize>) -> f64 {
    let r = &ep["reset"];
    let obs = env
        .set_state(
            &floats(&r["qpos"]),
            &floats(&r["qvel"]),
            &floats(&r["goal"]),
            &floats(&r["mocap_pos"]),
            &floats(&r["mocap_quat"]),
            r["time"].as_f64().unwrap(),
        )
        .unwrap();
    let mut worst = 0.0f64;
    check(
        "reset observation",
        &obs,
        &floats(&r["observation"]),
        &mut worst,
    );
    check(
        "reset achieved_goal",
        env.achieved_goal(),
        &floats(&r["achieved_goal"]),
        &mut worst,
    );
    check(
        "reset desired_goal",
        env.desired_goal(),
        &floats(&r["desired_goal"]),
        &mut worst,
    );
    let steps = ep["steps"].as_array().unwrap();
    assert_eq!(steps.len(), env.spec().max_episode_steps);
    for (i, s) in steps.iter().enumerate() {
        let out = env.step(&floats(&s["action"])).unwrap();
        let at = |what: &str| format!("{task} step {i}: {what}");
        if off.is_some_and(|o| i >= o) {
            let e = max_err("observation", &out.obs, &floats(&s["observation"]));
            if i == off.unwrap_or(0) {
                eprintln!("{task}: off the 1e-8 band from step {i} (error {e:e}), as known");
            }
            assert!(out.obs.iter().all(|x| x.is_finite()), "{}", at("finite"));
            assert!(!out.terminated, "{}", at("terminated"));
            assert_eq!(
                out.truncated,
                s["truncated"].as_bool().unwrap(),
                "{}",
                at("truncated")
            );
            continue;
        }
        check(
            &at("observation"),
            &out.obs,
            &floats(&s["observation"]),
            &mut worst,
        );
        check(
            &at("achieved_goal"),
            env.achieved_goal(),
            &floats(&s["achieved_goal"]),
            &mut worst,
        );
        check(
            &at("desired_goal"),
            env.desired_goal(),
            &floats(&s["desired_goal"]),
            &mut worst,
        );
        assert_eq!(
            out.reward,
            s["reward"].as_f64().unwrap(),
            "{}",
            at("reward")
        );
        assert_eq!(
            env.compute_reward(env.achieved_goal(), env.desired_goal()),
            out.reward
        );
        assert_eq!(
            f64::from(u8::from(env.is_success())),
            s["is_success"].as_f64().unwrap(),
            "{}",
            at("is_success")
        );
        assert_eq!(
            out.terminated,
            s["terminated"].as_bool().unwrap(),
            "{}",
            at("terminated")
        );
        assert_eq!(
            out.truncated,
            s["truncated"].as_bool().unwrap(),
            "{}",
            at("truncated")
        );
    }
    worst
}

/// The Rust `reset` reproduces Python's post-reset state up to the seeded draws: the same qpos
/// except the object's x, y, the same velocities, time and mocap pose.
fn reset_matches_except_draws(task: &str) {
    let fx = recorded(task);
    let mut env = make(task);
    env.reset(5);
    let r = &fx["episodes"][0]["reset"];
    let d = env.data();
    let mut qpos = d.qpos().to_vec();
    let want = floats(&r["qpos"]);
    if task != "reach" {
        // object0:joint is the last (free) joint: x, y at nq − 7, nq − 6.
        let n = qpos.len();
        qpos[n - 7] = want[n - 7];
        qpos[n - 6] = want[n - 6];
    }
    let mut worst = 0.0;
    check("reset qpos", &qpos, &want, &mut worst);
    check("reset qvel", d.qvel(), &floats(&r["qvel"]), &mut worst);
    check(
        "reset mocap_pos",
        d.mocap_pos().as_flattened(),
        &floats(&r["mocap_pos"]),
        &mut worst,
    );
    check(
        "reset mocap_quat",
        d.mocap_quat().as_flattened(),
        &floats(&r["mocap_quat"]),
        &mut worst,
    );
    check(
        "reset time",
        &[d.ffi().time],
        &[r["time"].as_f64().unwrap()],
        &mut worst,
    );
}

macro_rules! parity {
    ($name:ident, $task:literal) => {
        #[test]
        fn $name() {
            setup_matches($task);
            reset_matches_except_draws($task);
            replay_matches($task);
        }
    };
}

parity!(reach, "reach");
parity!(push, "push");
parity!(pick_and_place, "pick-and-place");
parity!(slide, "slide");

/// The reference script records every Fetch task of the Rust registry.
#[test]
fn every_task_has_a_reference() {
    for name in fetch::TASKS {
        let task = name.strip_prefix("fetch:").unwrap();
        assert_eq!(recorded(task)["task"], task);
    }
}
