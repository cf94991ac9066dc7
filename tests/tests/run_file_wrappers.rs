//! A policy trained with `train.time_feature` and `train.action_repeat = 2`, served by
//! egtqc_policy to sim_bridge over DDS: the bridge runs the plain task and knows nothing of
//! either, the node appends the time left to each policy step's observation and holds each
//! action for two robot steps (`egtqc_node::policy_steps`). So the bridge is commanded on
//! every step it takes, the node rejects none of its observations (they have the robot's
//! size, one less than the policy's input), and the learner takes one transition per two
//! robot steps.
//!
//! Needs `cargo xtask provision` and the workspace binaries, as `nodes.rs`.

use std::time::Duration;

use egtqc_tests::nodes::{scratch, train_checkpoint, NodeProcess};
use egtqc_tests::test_domain_id;

#[test]
fn a_time_feature_and_action_repeat_policy_is_served_to_the_bridge() {
    let domain = test_domain_id(107);
    let tmp = scratch("wrappers");
    let dir = tmp.path();
    let run = dir.join("run.toml");
    std::fs::write(
        &run,
        "[train]\ntask = \"pendulum\"\nsteps = 300\nseed = 1\ntime_feature = true\n\
         action_repeat = 2\n",
    )
    .unwrap();
    let args = [std::ffi::OsStr::new("--config"), run.as_os_str()];
    let checkpoint = train_checkpoint(&dir.join("train"), &args);
    let ckpt = checkpoint.to_str().unwrap();
    // Lockstep: the bridge steps once commanded, or after its watchdog's timeout with zeros
    // (before the node is up); so steps the node failed to answer (holds it missed) would
    // show as watchdog steps.
    let bridge = NodeProcess::spawn(
        "sim_bridge",
        &["--task", "pendulum", "--fast", "--duration", "15"],
        domain,
        dir,
    );
    let node = NodeProcess::spawn(
        "egtqc_node",
        &["--checkpoint", ckpt, "--duration", "15"],
        domain,
        dir,
    );
    let bridge = bridge.wait(Duration::from_secs(40));
    let node = node.wait(Duration::from_secs(40));
    assert!(
        bridge.status.success() && node.status.success(),
        "{bridge:?}\n{node:?}"
    );
    let (b, n) = (bridge.bridge_summary(), node.policy_summary());
    // Whole 200-step episodes went by, every step commanded once the node was up.
    assert!(b.steps >= 400 && b.episodes >= 2, "{b:?}");
    assert!(
        b.commands_accepted + b.watchdog_steps + 2 >= b.steps,
        "{b:?}"
    );
    assert!(b.watchdog_steps * 10 < b.steps, "{b:?}");
    assert_eq!(n.counters.rejected_observations, 0, "{n:?}");
    assert!(
        n.counters.commands + b.watchdog_steps + 2 >= b.steps,
        "{n:?}\n{b:?}"
    );
    // One transition per two robot steps (100 per 200-step episode), whatever the learner
    // kept or dropped.
    let learned = n.learner.transitions + n.learner.dropped_transitions;
    let seen = n.counters.observations;
    assert!(
        learned * 2 <= seen && learned * 2 + 2 * b.episodes + 4 >= seen,
        "{learned} transitions of {seen} observations: {n:?}"
    );
}
