//! `train.action_history` on a goal task: through the trainer's registry (`ShiftedTasks`)
//! fetch:reach's observation is the task's followed by its last actions, newest first, while
//! the goal view (what HER and the success rate read) stays the task's.

use egtqc_core::env::dynamics::Dynamics;
use egtqc_core::env::{ShiftedTasks, TaskInterface, TaskRegistry};
use egtqc_tasks::Registry;

#[test]
fn fetch_reach_on_a_delayed_robot_sees_the_commands_it_sent() {
    let dynamics: Dynamics = "action_delay=2".parse().unwrap();
    let wrapped_tasks = ShiftedTasks {
        inner: &Registry,
        dynamics,
        action_history: 2,
        action_repeat: 1,
        time_feature: false,
    };
    let mut wrapped = wrapped_tasks.make("fetch:reach").unwrap();
    let mut plain = egtqc_tasks::make_shifted("fetch:reach", &dynamics).unwrap();
    let (obs_dim, act_dim) = (plain.spec().obs_dim, plain.spec().act_dim());
    assert_eq!(wrapped.spec().obs_dim, obs_dim + 2 * act_dim);
    let interface = TaskInterface::of(wrapped.as_ref());
    assert_eq!(interface.obs_dim, obs_dim + 2 * act_dim);
    assert_eq!(interface.goal, plain.as_goal_env().map(|g| g.goal_rule()));
    let obs = wrapped.reset(3);
    assert_eq!(obs[..obs_dim], plain.reset(3)[..]);
    assert!(obs[obs_dim..].iter().all(|&x| x == 0.0));
    let mut previous = vec![0.0; act_dim];
    for k in 0..6 {
        let action: Vec<f64> = (0..act_dim).map(|i| 0.1 * (k + i) as f64 - 0.3).collect();
        let got = wrapped.step(&action).unwrap();
        let want = plain.step(&action).unwrap();
        assert_eq!(got.obs[..obs_dim], want.obs[..]);
        assert_eq!(
            got.obs[obs_dim..obs_dim + act_dim],
            action[..],
            "newest first"
        );
        assert_eq!(got.obs[obs_dim + act_dim..], previous[..]);
        assert_eq!(got.reward.to_bits(), want.reward.to_bits());
        let (g, p) = (wrapped.as_goal_env().unwrap(), plain.as_goal_env().unwrap());
        assert_eq!(g.achieved_goal(), p.achieved_goal());
        assert_eq!(g.desired_goal(), p.desired_goal());
        previous = action;
    }
    // A new episode forgets the commands of the last.
    let obs = wrapped.reset(4);
    assert!(obs[obs_dim..].iter().all(|&x| x == 0.0));
}
