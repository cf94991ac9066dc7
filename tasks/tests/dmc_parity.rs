//! Parity of the DeepMind Control Suite ports with dm_control 1.0.50 on MuJoCo 3.17.0.
//!
//! `tools/parity/dmc/reference.py` runs dm_control in the reference venv (see
//! [`reference`]) and records, per task, the physics state right after dm_control's `reset`,
//! then a seeded sequence of actions with, per step, the flattened observation, the reward and
//! whether the episode ended. Here each task is started from the recorded state, the actions
//! are replayed, and every observation and reward must agree to 1e-8 (absolute, or relative
//! to the magnitude above 1).

mod reference;

use egtqc_core::env::Env;
use egtqc_tasks::dmc::{DmcTask, TASKS};
use serde::Deserialize;

const TOL: f64 = 1e-8;

#[derive(Deserialize)]
struct Step {
    obs: Vec<f64>,
    reward: f64,
    last: bool,
}

#[derive(Deserialize)]
struct Recording {
    task: String,
    n_sub_steps: usize,
    episode_length: usize,
    action_low: Vec<f64>,
    action_high: Vec<f64>,
    episodes: Vec<Episode>,
}

/// An episode from dm_control's random reset (`start == "reset"`) or from the upright pose
/// moving forwards (`"upright"`).
#[derive(Deserialize)]
struct Episode {
    start: String,
    time: f64,
    qpos_bits: Vec<u64>,
    qvel_bits: Vec<u64>,
    reset_obs: Vec<f64>,
    actions: Vec<Vec<f64>>,
    steps: Vec<Step>,
}

fn recorded(task: &str) -> Recording {
    let text = reference::read("dmc", task);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("dm_control reference of {task}: {e}"))
}

fn err(got: f64, want: f64) -> f64 {
    (got - want).abs() / want.abs().max(1.0)
}

/// Largest error over the components; panics naming the first component beyond [`TOL`].
fn compare(what: &str, got: &[f64], want: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let mut max = 0.0f64;
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let e = err(g, w);
        assert!(
            e <= TOL,
            "{what}[{i}]: Rust {g:?}, dm_control {w:?} (error {e:e})"
        );
        max = max.max(e);
    }
    max
}

fn check(task: &str) {
    let fx = recorded(task);
    assert_eq!(fx.task, task);
    let mut env = DmcTask::new(task).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(env.n_sub_steps(), fx.n_sub_steps, "{task}: n_sub_steps");
    assert_eq!(
        env.spec().action_low,
        fx.action_low,
        "{task}: action bounds"
    );
    assert_eq!(
        env.spec().action_high,
        fx.action_high,
        "{task}: action bounds"
    );
    assert_eq!(
        env.spec().max_episode_steps,
        fx.episode_length,
        "{task}: episode length"
    );
    let (mut max_obs, mut max_reward) = (0.0f64, 0.0f64);
    for ep in &fx.episodes {
        let name = format!("{task} ({} episode)", ep.start);
        let qpos: Vec<f64> = ep.qpos_bits.iter().map(|&b| f64::from_bits(b)).collect();
        let qvel: Vec<f64> = ep.qvel_bits.iter().map(|&b| f64::from_bits(b)).collect();
        let obs = env.set_state(&qpos, &qvel, ep.time);
        max_obs = max_obs.max(compare(&format!("{name} reset obs"), &obs, &ep.reset_obs));
        assert!(!ep.steps.is_empty() && ep.actions.len() == ep.steps.len());
        for (t, (action, want)) in ep.actions.iter().zip(&ep.steps).enumerate() {
            let r = env.step(action).unwrap();
            max_obs = max_obs.max(compare(&format!("{name} step {t} obs"), &r.obs, &want.obs));
            let e = err(r.reward, want.reward);
            assert!(
                e <= TOL,
                "{name} step {t} reward: Rust {:?}, dm_control {:?}",
                r.reward,
                want.reward
            );
            max_reward = max_reward.max(e);
            assert_eq!(
                r.terminated || r.truncated,
                want.last,
                "{name} step {t}: episode end"
            );
        }
    }
    assert!(fx
        .episodes
        .iter()
        .any(|e| e.start == "reset" && e.steps.len() >= 200));
    assert!(fx.episodes.iter().any(|e| e.start == "upright"));
    println!("{task}: max obs error {max_obs:e}, max reward error {max_reward:e}");
}

#[test]
fn hopper_stand() {
    check("hopper-stand");
}

#[test]
fn hopper_hop() {
    check("hopper-hop");
}

#[test]
fn walker_stand() {
    check("walker-stand");
}

#[test]
fn walker_walk() {
    check("walker-walk");
}

#[test]
fn walker_run() {
    check("walker-run");
}

#[test]
fn humanoid_stand() {
    check("humanoid-stand");
}

#[test]
fn humanoid_walk() {
    check("humanoid-walk");
}

#[test]
fn humanoid_run() {
    check("humanoid-run");
}

/// The reference script records the same task list the Rust registry has.
#[test]
fn every_task_has_a_reference() {
    for task in TASKS {
        let fx = recorded(task);
        assert_eq!(fx.task, *task);
    }
}
