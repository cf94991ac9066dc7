//! A robot that speaks only standard interfaces loses nothing: for every DeepMind Control
//! task, the observation the policy node assembles from `/joint_states`, `/tf`,
//! `/sensors/<name>` and `/odom` (through the robot file `egtqc robot-config --task` writes)
//! equals the task's own observation to 1e-9 at every step of an episode.

use egtqc_core::rng::Rng;
use egtqc_msgs::Time;
use egtqc_robot::{Assembler, RobotFile};
use egtqc_tasks::mujoco::scene::Scene;
use egtqc_tasks::robot_file::{robot_file, REWARD_TOPIC};
use egtqc_tasks::{DmcId, TaskId};
use sim_bridge::scene::{frame_names, transforms};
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
