//! A robot that speaks only standard interfaces loses nothing: for every DeepMind Control
//! task, the observation the policy node assembles from `/joint_states`, `/tf`,
//! `/sensors/<name>` and `/odom` (through the robot file `egtqc robot-config --task` writes)
//! equals the task's own observation to 1e-9 at every step of an episode. For every Fetch
//! task the same holds for everything a standard message carries (see
//! [`every_fetch_task_observation_is_rebuilt_from_standard_interfaces`] for the finite
//! differences that stand in for MuJoCo's site velocities).

use egtqc_core::rng::Rng;
use egtqc_msgs::Time;
use egtqc_robot::{Assembler, RobotFile};
use egtqc_tasks::mujoco::scene::Scene;
use egtqc_tasks::robot_file::{robot_file, GOAL_TOPIC, REWARD_TOPIC};
use egtqc_tasks::{DmcId, FetchId, TaskId};
use sim_bridge::scene::{frame_names, transforms, SceneFeed};
use sim_bridge::standard::{standard_messages, ODOM_TOPIC};

/// Steps per task: enough for contacts (the hopper's touch sensors) and a fall or two.
const STEPS: usize = 150;

fn max_abs_difference(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn check(task: &str) -> f64 {
    let text = robot_file(task).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("robot.yaml");
    std::fs::write(&path, &text).unwrap();
    let robot = RobotFile::load(&path, "/egtqc_policy").unwrap_or_else(|e| panic!("{task}: {e}"));
    let mut env = egtqc_tasks::make(task).unwrap();
    let spec = env.spec().clone();
    let action_dim = spec.action_low.len();
    let period = env.control_timestep();
    let mut asm = Assembler::new(robot, spec.obs_dim, 0, action_dim, period)
        .unwrap_or_else(|e| panic!("{task}: {e}"));
    let mut scene = Scene::for_task(task).unwrap().unwrap();
    let frames = frame_names(scene.bodies());
    let mut rng = Rng::seed_from_u64(7);
    let mut obs = env.reset(3);
    let mut reward = 0.0;
    let mut worst = 0.0f64;
    for step in 0..STEPS {
        let stamp = Time::from_nanos((step as f64 * period * 1e9).round() as u64);
        let messages = standard_messages(env.as_ref(), stamp, reward);
        asm.on_joint_state("/joint_states", messages.joint_state);
        asm.on_array(REWARD_TOPIC, messages.reward);
        for (topic, array) in messages.sensors {
            asm.on_array(&topic, array);
        }
        if let Some(odometry) = messages.odometry {
            asm.on_odometry(ODOM_TOPIC, odometry);
        }
        scene.update(&env.snapshot().unwrap()).unwrap();
        asm.on_tf(&transforms(&scene, &frames, stamp), false);
        let assembled = asm
            .assemble(stamp)
            .unwrap_or_else(|e| panic!("{task} step {step}: {e}"));
        let d = max_abs_difference(&assembled.observation, &obs);
        assert!(
            d <= 1e-9,
            "{task} step {step}: assembled differs by {d:e}\n{:?}\n{obs:?}",
            assembled.observation
        );
        worst = worst.max(d);
        assert_eq!(
            assembled.reward,
            Some(reward),
            "{task} step {step}: the reward term"
        );
        let action: Vec<f64> = spec
            .action_low
            .iter()
            .zip(&spec.action_high)
            .map(|(lo, hi)| lo + (hi - lo) * rng.uniform())
            .collect();
        asm.sent(&action).unwrap();
        let result = env.step(&action).unwrap();
        obs = result.obs;
        reward = result.reward;
        if result.terminated || result.truncated {
            obs = env.reset(step as u64);
            reward = 0.0;
            asm.reset();
        }
    }
    worst
}

#[test]
fn every_dmc_task_observation_is_rebuilt_from_standard_interfaces() {
    for id in DmcId::ALL {
        let task = TaskId::Dmc(id).to_string();
        let worst = check(&task);
        eprintln!("{task}: largest difference over {STEPS} steps {worst:e}");
    }
}

/// The largest difference of Euler angles as angles: at the ±π cut the last bit of the
/// rotation decides the side, and π and −π are one angle (the zoo pick-and-place policy turns
/// the block there now and then, which random actions do not).
fn angle_difference(a: &[f64], b: &[f64]) -> f64 {
    use std::f64::consts::{PI, TAU};
    a.iter()
        .zip(b)
        .map(|(x, y)| ((x - y + PI).rem_euclid(TAU) - PI).abs())
        .fold(0.0, f64::max)
}

/// The largest difference of each observation term of a Fetch task (and of the two goals)
/// between what the robot file assembles and the task's own values, over [`STEPS`] steps of
/// random actions.
fn fetch_differences(task: &str) -> Vec<(String, f64)> {
    let text = robot_file(task).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("robot.yaml");
    std::fs::write(&path, &text).unwrap();
    let robot = RobotFile::load(&path, "/egtqc_policy").unwrap_or_else(|e| panic!("{task}: {e}"));
    let widths: Vec<(String, usize)> = robot
        .observation
        .iter()
        .map(|t| (t.name.clone(), t.width(4)))
        .collect();
    let mut env = egtqc_tasks::make(task).unwrap();
    let spec = env.spec().clone();
    let period = env.control_timestep();
    let mut asm =
        Assembler::new(robot, spec.obs_dim, 3, 4, period).unwrap_or_else(|e| panic!("{task}: {e}"));
    let mut feed = SceneFeed::for_task(task)
        .unwrap()
        .unwrap()
        .with_site_frames();
    let mut rng = Rng::seed_from_u64(11);
    let mut obs = env.reset(3);
    let mut worst: Vec<(String, f64)> = widths
        .iter()
        .map(|(n, _)| (n.clone(), 0.0))
        .chain([("achieved_goal".into(), 0.0), ("desired_goal".into(), 0.0)])
        .collect();
    for step in 0..STEPS {
        let stamp = Time::from_nanos((step as f64 * period * 1e9).round() as u64);
        let messages = standard_messages(env.as_ref(), stamp, 0.0);
        asm.on_joint_state("/joint_states", messages.joint_state);
        asm.on_point(GOAL_TOPIC, messages.goal.expect("a goal task's goal"));
        let scene = feed.update(&env.snapshot().unwrap(), stamp).unwrap();
        asm.on_tf(&scene.tf, false);
        let assembled = asm
            .assemble(stamp)
            .unwrap_or_else(|e| panic!("{task} step {step}: {e}"));
        let goals = env.as_goal_env().unwrap();
        let mut at = 0;
        for (k, (name, width)) in widths.iter().enumerate() {
            let (a, b) = (&assembled.observation[at..at + width], &obs[at..at + width]);
            let d = if name == "object_rot" {
                angle_difference(a, b)
            } else {
                max_abs_difference(a, b)
            };
            worst[k].1 = worst[k].1.max(d);
            at += width;
        }
        let n = widths.len();
        let d = max_abs_difference(&assembled.achieved_goal, goals.achieved_goal());
        worst[n].1 = worst[n].1.max(d);
        let d = max_abs_difference(&assembled.desired_goal, goals.desired_goal());
        worst[n + 1].1 = worst[n + 1].1.max(d);
        let action: Vec<f64> = (0..4).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
        asm.sent(&action).unwrap();
        let result = env.step(&action).unwrap();
        obs = result.obs;
        if result.terminated || result.truncated {
            obs = env.reset(step as u64);
            asm.reset();
        }
    }
    worst
}

/// How far the finite-difference velocities (`grip_velp`, `object_velp`, `object_velr`: the
/// displacement over the last control step) may lie from upstream's instantaneous site
/// velocities times `dt`, in the observation's units (m or rad per step). Measured over
/// [`STEPS`] steps of random actions: grip_velp 0.0103 (reach), 0.0165 (push), 0.0102
/// (pick-and-place), 0.0168 (slide); object_velp the same to 1e-8 (the object rarely moves
/// under random actions, so the relative velocity is the gripper's); object_velr ≤ 1.6e-6.
/// A random action jumps the mocap target every step, so the gripper's speed at a step's
/// end is not its average over the step: up to a third of the 0.05 m a step can move.
/// The zoo policies, which start each episode at full speed from rest, reach 0.0242 (reach,
/// 200 episodes; the closed-loop test in `tests/tests/standard_interfaces.rs` serves them).
const FETCH_VELOCITY_TOLERANCE: f64 = 0.025;

/// How far pick-and-place's positions (and so its achieved goal and the object's angles) may
/// lie from upstream's. Its gripper is not blocked, so upstream calls no `mj_forward` after
/// the last `mj_step`, and `_get_obs` reads the site positions MuJoCo computed at the start
/// of that substep: 2 ms before the state that `qpos` (and so tf) holds. A real robot's tf
/// is of the current state. Measured: grip_pos and object_rel_pos 1.46e-3 (the gripper at
/// up to ~0.7 m/s), object_pos 3.5e-10, object_rot 1.3e-11.
const SUBSTEP_LAG_TOLERANCE: f64 = 2.5e-3;

/// Everything else a standard message carries exactly.
const EXACT: f64 = 1e-9;

/// For every Fetch task, what the policy node assembles from `/joint_states`, `/tf` (the
/// bodies and, in standard mode, the `robot0:grip` and `object0` sites) and `/goal` through
/// the robot file `egtqc robot-config` writes equals the task's `_get_obs` to 1e-9 for every
/// term a message carries: positions, the object's Euler angles, the fingers' positions and
/// velocities, the achieved and the desired goal; pick-and-place's positions lag a physics
/// substep upstream ([`SUBSTEP_LAG_TOLERANCE`]).
///
/// The three site velocities are in no standard message: upstream observes MuJoCo's
/// instantaneous site velocities times `dt`, the robot file the displacement over the last
/// control step (finite differences of tf, zero at an episode's first step). Under random
/// actions (the harshest case) they differ by at most [`FETCH_VELOCITY_TOLERANCE`].
#[test]
fn every_fetch_task_observation_is_rebuilt_from_standard_interfaces() {
    let velocities = ["grip_velp", "object_velp", "object_velr"];
    let lagging = [
        "grip_pos",
        "object_pos",
        "object_rel_pos",
        "object_rot",
        "achieved_goal",
    ];
    for id in FetchId::ALL {
        let task = TaskId::Fetch(id).to_string();
        let worst = fetch_differences(&task);
        eprintln!("{task}: largest difference per term over {STEPS} steps {worst:?}");
        for (term, d) in worst {
            let bound = if velocities.contains(&term.as_str()) {
                FETCH_VELOCITY_TOLERANCE
            } else if id == FetchId::PickAndPlace && lagging.contains(&term.as_str()) {
                SUBSTEP_LAG_TOLERANCE
            } else {
                EXACT
            };
            assert!(
                d <= bound,
                "{task} {term}: differs by {d:e}, bound {bound:e}"
            );
        }
    }
}
