//! What `egtqc env rollout` reads (cli/src/env.rs): an init-state JSON (`SimState`, as
//! `env reset-state` prints it or a user writes it from dm_control / Gymnasium-Robotics) and
//! one JSON action array per line, restored into and stepped through the real MuJoCo tasks.
//! The cli does exactly these calls (serde_json into `SimState`, `Env::restore`, serde_json
//! into `Vec<f64>` per non-blank line, `Env::step` until an error or the episode's end), so
//! the target repeats them on the parsed inputs rather than spawning the binary per case.
//!
//! A case is `[task index] ++ state JSON ++ "\n\n" ++ action lines`; the seeds are seeded
//! resets of a DeepMind Control and a Fetch task with actions written as Python would.

use egtqc_core::env::{Env, SimState};
use egtqc_fuzz::Campaign;

const TASKS: [&str; 2] = ["dmc:walker-walk", "fetch:reach"];
/// Action lines in a seed; every line is parsed, the first [`STEPPED`] are stepped.
const STEPS: usize = 4;
/// Steps simulated per case: MuJoCo steps dominate the target's time, and the validation
/// of an action happens before its step.
const STEPPED: usize = 2;

fn seed_case(i: usize, env: &mut dyn Env) -> Vec<u8> {
    env.reset(7 + i as u64);
    let state = env.snapshot().expect("the task reports its state");
    let mut text = serde_json::to_string(&state).unwrap();
    text.push_str("\n\n");
    let dim = env.spec().act_dim();
    for t in 0..STEPS {
        let action: Vec<String> = (0..dim)
            .map(|k| format!("{:?}", ((t * 7 + k * 3) % 11) as f64 / 11.0 - 0.45))
            .collect();
        text.push_str(&format!("[{}]\n", action.join(", ")));
    }
    [&[i as u8][..], text.as_bytes()].concat()
}

/// States past this magnitude are parsed and checked but not simulated: MuJoCo takes them
/// (they are finite, all `SimState::check` asks) and goes unstable, printing a warning per
/// case (hundreds per run). States within it still can (an all-zero quaternion does): those
/// few warnings are printed, and MuJoCo's `MUJOCO_LOG.TXT` goes to the target's tmp folder.
const SIMULATED: f64 = 1e6;

fn moderate(state: &SimState) -> bool {
    let optional = [&state.goal, &state.mocap_pos, &state.mocap_quat];
    let values = state.qpos.iter().chain(&state.qvel);
    let values = values.chain(optional.into_iter().flatten().flatten());
    values.chain(&state.time).all(|v| v.abs() <= SIMULATED)
}

/// The cli's reading of the two files, on `env`: false at the first error.
fn rollout(env: &mut dyn Env, state: &str, actions: &str) -> bool {
    let Ok(state) = serde_json::from_str::<SimState>(state) else {
        return false;
    };
    let simulate = moderate(&state);
    if !simulate {
        return state.check(state.qpos.len(), state.qvel.len()).is_ok();
    }
    if env.restore(&state).is_err() {
        return false;
    }
    for (i, line) in actions.lines().filter(|l| !l.trim().is_empty()).enumerate() {
        let Ok(action) = serde_json::from_str::<Vec<f64>>(line) else {
            return false;
        };
        if i >= STEPPED || action.iter().any(|a| a.abs() > SIMULATED) {
            continue;
        }
        match env.step(&action) {
            Ok(step) if step.terminated || step.truncated => break,
            Ok(step) => {
                let _ = serde_json::json!({"obs": step.obs, "reward": step.reward}).to_string();
            }
            Err(_) => return false,
        }
    }
    true
}

#[test]
fn rollout_inputs() {
    // MuJoCo appends its warnings to MUJOCO_LOG.TXT in the working directory; no other
    // target of this binary uses a relative path.
    std::env::set_current_dir(env!("CARGO_TARGET_TMPDIR")).unwrap();
    let mut envs: Vec<Box<dyn Env>> = TASKS
        .iter()
        .map(|t| egtqc_tasks::make(t).unwrap())
        .collect();
    let seeds = envs
        .iter_mut()
        .enumerate()
        .map(|(i, e)| seed_case(i, e.as_mut()))
        .collect();
    Campaign::new("env-rollout/state+actions", seeds)
        .text()
        .generate(|m, seeds| {
            let i = m.rng.below(seeds.len());
            let bodies: Vec<Vec<u8>> = seeds.iter().map(|s| s[1..].to_vec()).collect();
            let mut body = bodies[i].clone();
            for _ in 0..m.rng.range(1, 4) {
                m.mutate(&mut body, &bodies);
            }
            [&[i as u8][..], &body].concat()
        })
        .run(|input| {
            let Some((&i, body)) = input.split_first() else {
                return false;
            };
            let text = String::from_utf8_lossy(body);
            let (state, actions) = text.split_once("\n\n").unwrap_or((&text, ""));
            let n = envs.len();
            // Each case starts with a restore, which sets the whole state, as after `make`.
            rollout(envs[usize::from(i) % n].as_mut(), state, actions)
        });
}
