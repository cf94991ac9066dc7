//! Unit tests of the Fetch tasks (parity with Python is in `tests/fetch_parity.rs`).

use super::*;

fn task(name: &str) -> FetchTask {
    make(name).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn unknown_names_list_the_fetch_tasks() {
    let err = make("fetch:juggle").unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("fetch:pick-and-place"), "{msg}");
    assert!(matches!(err, FetchError::Env(EnvError::UnknownTask { .. })));
}

#[test]
fn rewards_are_sparse_and_batched() {
    assert_eq!(compute_reward(&[0.0, 0.0, 0.0], &[0.0, 0.0, 0.049]), 0.0);
    assert_eq!(compute_reward(&[0.0, 0.0, 0.0], &[0.0, 0.03, 0.049]), -1.0);
    let a = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0];
    let d = [0.0, 0.0, 0.01, 1.0, 1.2, 1.0];
    assert_eq!(compute_rewards(&a, &d), vec![0.0, -1.0]);
    assert!(is_success(&a[..3], &d[..3]));
}

#[test]
fn mat2euler_matches_rotations_py() {
    assert_eq!(
        mat2euler(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
        [-0.0, -0.0, -0.0]
    );
    // A rotation of 0.3 rad about z: rotations.mat2euler gives [0, 0, 0.3] up to sign
    // conventions of the upstream code (-atan2(m01, m00)).
    let (s, c) = 0.3f64.sin_cos();
    let e = mat2euler(&[c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]);
    assert!(
        (e[2] - 0.3).abs() < 1e-15 && e[0] == 0.0 && e[1] == 0.0,
        "{e:?}"
    );
}

#[test]
fn specs_and_observation_sizes() {
    for (name, obs_dim) in [("fetch:reach", 10), ("fetch:push", 25)] {
        let mut t = task(name);
        assert_eq!(t.spec().obs_dim, obs_dim);
        assert_eq!(t.spec().act_dim(), 4);
        assert_eq!(t.spec().max_episode_steps, 50);
        assert!((t.dt() - 0.04).abs() < 1e-15);
        let obs = t.reset(3);
        assert_eq!(obs.len(), obs_dim);
        assert_eq!(t.goal_dim(), 3);
        assert_eq!(t.achieved_goal().len(), 3);
    }
}

#[test]
fn bad_actions_and_finished_episodes_are_errors() {
    let mut t = task("fetch:reach");
    assert_eq!(
        t.step(&[0.0; 4]).unwrap_err(),
        EnvError::NeedsReset,
        "a new task needs a reset"
    );
    t.reset(1);
    assert!(matches!(
        t.step(&[0.0; 3]),
        Err(EnvError::ActionDimension {
            got: 3,
            expected: 4
        })
    ));
    assert!(matches!(
        t.step(&[0.0, f64::NAN, 0.0, 0.0]),
        Err(EnvError::NonFiniteAction { index: 1, .. })
    ));
    for i in 0..50 {
        let r = t.step(&[0.3, -2.0, 0.1, 1.0]).unwrap();
        assert!(!r.terminated);
        assert_eq!(r.truncated, i == 49);
        assert_eq!(
            r.reward,
            compute_reward(t.achieved_goal(), t.desired_goal())
        );
    }
    assert_eq!(t.step(&[0.0; 4]).unwrap_err(), EnvError::NeedsReset);
}

#[test]
fn resets_are_seeded_and_goals_in_range() {
    for name in TASKS {
        let mut t = task(name);
        let a = t.reset(7);
        let ga = t.desired_goal().to_vec();
        t.step(&[0.5, 0.5, 0.5, 0.5]).unwrap();
        let b = t.reset(7);
        assert_eq!(a, b, "{name}");
        assert_eq!(ga, t.desired_goal(), "{name}");
        t.reset(8);
        assert_ne!(ga, t.desired_goal(), "{name}");
        let init = t.initial_gripper_xpos();
        let r = t.cfg.target_range;
        for ((g, i), o) in t.desired_goal()[..2]
            .iter()
            .zip(init)
            .zip(t.cfg.target_offset)
        {
            let off = g - i - o;
            assert!(off.abs() <= r, "{name}: goal offset {off}");
        }
        if t.cfg.has_object {
            let z = t.desired_goal()[2] - t.height_offset();
            assert!((0.0..0.45).contains(&z), "{name}: goal height {z}");
            let obj = t.achieved_goal();
            let d = ((obj[0] - init[0]).powi(2) + (obj[1] - init[1]).powi(2)).sqrt();
            assert!(d >= 0.1, "{name}: object {d} from the gripper");
        }
    }
}

#[test]
fn set_state_checks_lengths() {
    let mut t = task("fetch:reach");
    let (time, qpos, qvel) = t.initial_state();
    let (qpos, qvel) = (qpos.to_vec(), qvel.to_vec());
    let err = t
        .set_state(
            &qpos[1..],
            &qvel,
            &[0.0; 3],
            &[0.0; 3],
            &[1.0, 0.0, 0.0, 0.0],
            time,
        )
        .unwrap_err();
    assert_eq!(err.what, "qpos");
    let obs = t
        .set_state(
            &qpos,
            &qvel,
            &[1.0, 0.7, 0.5],
            &[0.0; 3],
            &[1.0, 0.0, 0.0, 0.0],
            time,
        )
        .unwrap();
    assert_eq!(obs.len(), 10);
    assert_eq!(t.desired_goal(), &[1.0, 0.7, 0.5]);
    assert!(t.step(&[0.0; 4]).is_ok());
}

#[test]
fn snapshots_after_reset_replay_exactly() {
    for name in ["fetch:reach", "fetch:pick-and-place"] {
        let mut t = task(name);
        t.reset(11);
        let state = t.snapshot().unwrap();
        let actions: Vec<[f64; 4]> = (0..10)
            .map(|i| [0.3, -0.2, (i as f64 * 0.7).sin(), -0.5])
            .collect();
        let first: Vec<_> = actions.iter().map(|a| t.step(a).unwrap()).collect();
        t.reset(12);
        t.restore(&state).unwrap();
        assert_eq!(t.desired_goal(), state.goal.as_deref().unwrap());
        for (a, want) in actions.iter().zip(first) {
            assert_eq!(t.step(a).unwrap(), want, "{name}");
        }
        // Without mocap pose and time, restore takes what a reset leaves.
        let bare = SimState {
            qpos: state.qpos.clone(),
            qvel: state.qvel.clone(),
            ..SimState::default()
        };
        t.restore(&bare).unwrap();
        assert_eq!(t.snapshot().unwrap(), state, "{name}");
        let short = SimState {
            qpos: vec![0.0],
            ..bare
        };
        assert!(matches!(t.restore(&short), Err(EnvError::State(_))));
    }
}

/// The goal rule a checkpoint stores is Fetch's reward and success test, bit for bit, on
/// seeded random goal pairs at distances around the threshold (and exactly on it).
#[test]
fn the_goal_rule_is_fetchs_reward_and_success_bit_for_bit() {
    let mut rng = Rng::seed_from_u64(2024);
    let mut pairs: Vec<([f64; 3], [f64; 3])> = vec![
        ([0.0; 3], [DISTANCE_THRESHOLD, 0.0, 0.0]),
        ([0.0; 3], [0.0, 0.0, -DISTANCE_THRESHOLD]),
        ([1.3, 0.75, 0.42], [1.3, 0.75, 0.42]),
    ];
    for _ in 0..20_000 {
        let achieved = [
            rng.uniform_range(1.0, 1.6),
            rng.uniform_range(0.4, 1.1),
            rng.uniform_range(0.4, 0.9),
        ];
        // A random direction, at a distance within ±20 % of the threshold.
        let dir = [rng.normal(), rng.normal(), rng.normal()];
        let norm = GoalRule::distance(&dir, &[0.0; 3]).max(1e-12);
        let r = DISTANCE_THRESHOLD * rng.uniform_range(0.8, 1.2);
        let desired = [0, 1, 2].map(|i| achieved[i] + dir[i] / norm * r);
        pairs.push((achieved, desired));
    }
    let (mut inside, mut outside) = (0, 0);
    for (a, d) in &pairs {
        let reward = GoalReward::compute_reward(&GOAL_RULE, a, d);
        assert_eq!(
            reward.to_bits(),
            compute_reward(a, d).to_bits(),
            "{a:?} {d:?}"
        );
        assert_eq!(GOAL_RULE.is_success(a, d), is_success(a, d), "{a:?} {d:?}");
        if is_success(a, d) {
            inside += 1;
        } else {
            outside += 1;
        }
    }
    assert!(inside > 5_000 && outside > 5_000, "{inside} / {outside}");
    // Exactly on the threshold: reward 0 (not beyond it), yet no success (not within it).
    let on = ([0.0; 3], [DISTANCE_THRESHOLD, 0.0, 0.0]);
    assert_eq!(GoalReward::compute_reward(&GOAL_RULE, &on.0, &on.1), 0.0);
    assert!(!GOAL_RULE.is_success(&on.0, &on.1));
}
