//! `train.time_feature` and `train.action_repeat` on the MuJoCo tasks, through the trainer's
//! registry (`ShiftedTasks`): fetch:reach's observation ends with the time left (after an
//! action history) while its goals stay the task's; dmc:hopper-stand with action repeat 2 is
//! two task steps per action, rewards summed, half the episode length; a goal task refuses
//! action repeat by name.

use egtqc_core::env::dynamics::Dynamics;
use egtqc_core::env::{ShiftedTasks, TaskInterface, TaskRegistry};
use egtqc_tasks::Registry;

fn tasks(action_history: usize, action_repeat: usize, time_feature: bool) -> ShiftedTasks<'static> {
    ShiftedTasks {
        inner: &Registry,
        dynamics: Dynamics::default(),
        action_history,
        action_repeat,
        time_feature,
    }
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn fetch_reach_ends_its_observation_with_the_time_left_and_keeps_its_goals() {
    let mut wrapped = tasks(1, 1, true).make("fetch:reach").unwrap();
    let mut plain = egtqc_tasks::make("fetch:reach").unwrap();
    let (obs_dim, act_dim) = (plain.spec().obs_dim, plain.spec().act_dim());
    let limit = plain.spec().max_episode_steps;
    assert_eq!(limit, 50);
    let interface = TaskInterface::of(wrapped.as_ref());
    assert_eq!(interface.obs_dim, obs_dim + act_dim + 1);
    assert_eq!(interface.max_episode_steps, limit);
    assert_eq!(interface.goal, plain.as_goal_env().map(|g| g.goal_rule()));
    let obs = wrapped.reset(3);
    assert_eq!(bits(&obs[..obs_dim]), bits(&plain.reset(3)));
    assert_eq!(obs[obs_dim..], [vec![0.0; act_dim], vec![1.0]].concat()[..]);
    for t in 1..=limit {
        let action: Vec<f64> = (0..act_dim)
            .map(|i| 0.1 * ((t + i) % 7) as f64 - 0.3)
            .collect();
        let got = wrapped.step(&action).unwrap();
        let want = plain.step(&action).unwrap();
        assert_eq!(bits(&got.obs[..obs_dim]), bits(&want.obs));
        assert_eq!(got.obs[obs_dim..obs_dim + act_dim], action[..]);
        assert_eq!(got.obs[obs_dim + act_dim], 1.0 - t as f64 / limit as f64);
        assert_eq!(got.reward.to_bits(), want.reward.to_bits());
        assert_eq!(got.truncated, want.truncated);
        let (g, p) = (wrapped.as_goal_env().unwrap(), plain.as_goal_env().unwrap());
        assert_eq!(g.achieved_goal(), p.achieved_goal());
        assert_eq!(g.desired_goal(), p.desired_goal());
        assert_eq!(g.achieved_goal().len(), g.goal_dim());
    }
    assert_eq!(*wrapped.reset(4).last().unwrap(), 1.0);
}

#[test]
fn hopper_stand_with_action_repeat_two_is_two_task_steps_per_action() {
    let mut wrapped = tasks(0, 2, false).make("dmc:hopper-stand").unwrap();
    let mut plain = egtqc_tasks::make("dmc:hopper-stand").unwrap();
    let limit = plain.spec().max_episode_steps;
    let interface = TaskInterface::of(wrapped.as_ref());
    assert_eq!(interface.obs_dim, plain.spec().obs_dim);
    assert_eq!(interface.max_episode_steps, limit.div_ceil(2));
    assert_eq!(interface.control_timestep, 2.0 * plain.control_timestep());
    assert_eq!(bits(&wrapped.reset(9)), bits(&plain.reset(9)));
    let act_dim = plain.spec().act_dim();
    let (mut got_return, mut want_return, mut steps) = (0.0, 0.0, 0);
    loop {
        let action: Vec<f64> = (0..act_dim)
            .map(|i| ((steps + i) as f64 * 0.3).sin())
            .collect();
        let got = wrapped.step(&action).unwrap();
        let first = plain.step(&action).unwrap();
        let second = plain.step(&action).unwrap();
        assert_eq!(bits(&got.obs), bits(&second.obs), "step {steps}");
        assert_eq!(
            got.reward.to_bits(),
            (first.reward + second.reward).to_bits()
        );
        got_return += got.reward;
        want_return += first.reward + second.reward;
        steps += 1;
        assert!(!first.truncated && !first.terminated);
        assert_eq!(got.truncated, second.truncated);
        if got.truncated || got.terminated {
            break;
        }
    }
    assert_eq!(steps, limit / 2);
    assert_eq!(got_return.to_bits(), want_return.to_bits());
}

#[test]
fn a_goal_task_refuses_action_repeat_by_name() {
    let Err(err) = tasks(0, 2, false).make("fetch:reach") else {
        panic!("fetch:reach with action repeat 2 was built");
    };
    let text = err.to_string();
    assert!(text.contains("train.action_repeat = 2"), "{text}");
    assert!(text.contains("hindsight"), "{text}");
    // Off, the registry's task itself.
    let off = tasks(0, 1, false).make("fetch:reach").unwrap();
    let plain = egtqc_tasks::make("fetch:reach").unwrap();
    assert_eq!(off.spec(), plain.spec());
}
