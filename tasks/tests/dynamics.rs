//! Dynamics shifts (`egtqc_tasks::dynamics`): each key changes the task as documented, bad
//! shifts are refused naming what is wrong, and the identity changes nothing, bit for bit.

use egtqc_core::env::{Env, EnvError};
use egtqc_tasks::dmc::DmcTask;
use egtqc_tasks::dynamics::{Dynamics, ShiftError, ShiftedEnv};
use egtqc_tasks::fetch;
use egtqc_tasks::mujoco::MjModel;
use egtqc_tasks::{make_shifted, TaskId};
use mujoco_rs::prelude::MjtBias;

fn shift(text: &str) -> Dynamics {
    text.parse().unwrap_or_else(|e| panic!("{text}: {e}"))
}

fn dmc(name: &str, text: &str) -> (DmcTask, DmcTask) {
    let plain = DmcTask::new(name).unwrap_or_else(|e| panic!("{e}"));
    let shifted = DmcTask::new_shifted(name, &shift(text)).unwrap_or_else(|e| panic!("{e}"));
    (plain, shifted)
}

fn fetch_pair(name: &str, text: &str) -> (fetch::FetchTask, fetch::FetchTask) {
    let plain = fetch::make(name).unwrap_or_else(|e| panic!("{e}"));
    let shifted = fetch::make_shifted(name, &shift(text)).unwrap_or_else(|e| panic!("{e}"));
    (plain, shifted)
}

fn close(got: f64, want: f64) -> bool {
    (got - want).abs() <= 1e-12 * want.abs().max(1.0)
}

/// Every body's mass and inertia is `k` times the original's, and so is every subtree mass
/// (recomputed by mj_setConst); friction and gear are untouched.
fn assert_masses_scaled(plain: &MjModel, shifted: &MjModel, k: f64) {
    let (pm, sm) = (plain.body_mass(), shifted.body_mass());
    assert!(pm.iter().any(|&m| m > 0.0));
    for b in 0..pm.len() {
        assert_eq!(sm[b], k * pm[b], "body {b} mass");
        for i in 0..3 {
            assert_eq!(
                shifted.body_inertia()[b][i],
                k * plain.body_inertia()[b][i],
                "body {b} inertia"
            );
        }
        let (ps, ss) = (plain.body_subtreemass()[b], shifted.body_subtreemass()[b]);
        assert!(
            close(ss, k * ps),
            "body {b} subtree mass {ss} vs {k} × {ps}"
        );
    }
    assert_eq!(plain.geom_friction(), shifted.geom_friction());
    assert_eq!(plain.actuator_gear(), shifted.actuator_gear());
}

fn assert_friction_scaled(plain: &MjModel, shifted: &MjModel, k: f64) {
    let (pf, sf) = (plain.geom_friction(), shifted.geom_friction());
    assert!(!pf.is_empty());
    for g in 0..pf.len() {
        for i in 0..3 {
            assert_eq!(sf[g][i], k * pf[g][i], "geom {g} friction {i}");
        }
    }
    assert_eq!(plain.body_mass(), shifted.body_mass());
}

/// Steps both tasks from the same reset with the same actions; returns whether any
/// observation differed.
fn rollouts_differ(a: &mut dyn Env, b: &mut dyn Env, seed: u64, steps: usize) -> bool {
    let n = a.spec().act_dim();
    let mut differ = a.reset(seed) != b.reset(seed);
    for t in 0..steps {
        let action = command(t, n);
        differ |= a.step(&action).unwrap().obs != b.step(&action).unwrap().obs;
    }
    differ
}

/// A deterministic command in [−0.9, 0.9] for step `t`.
fn command(t: usize, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| (((t * 7 + i * 3) % 11) as f64 / 5.0 - 1.0) * 0.9)
        .collect()
}

#[test]
fn mass_scales_every_body_mass_and_inertia() {
    let (mut plain, mut shifted) = dmc("walker-walk", "mass=2");
    assert_masses_scaled(plain.physics().model(), shifted.physics().model(), 2.0);
    assert!(rollouts_differ(&mut plain, &mut shifted, 1, 20));
    let (mut plain, mut shifted) = fetch_pair("fetch:push", "mass=0.5");
    assert_masses_scaled(plain.data().model(), shifted.data().model(), 0.5);
    assert!(rollouts_differ(&mut plain, &mut shifted, 1, 5));
}

#[test]
fn friction_scales_every_geom_friction() {
    let (mut plain, mut shifted) = dmc("walker-walk", "friction=0.5");
    assert_friction_scaled(plain.physics().model(), shifted.physics().model(), 0.5);
    assert!(rollouts_differ(&mut plain, &mut shifted, 2, 60));
    let (plain, shifted) = fetch_pair("fetch:slide", "friction=0.5");
    assert_friction_scaled(plain.data().model(), shifted.data().model(), 0.5);
}

#[test]
fn dmc_actuator_gain_scales_the_motors_torque() {
    let (mut plain, mut shifted) = dmc("hopper-hop", "actuator_gain=0.5");
    let (pm, sm) = (plain.physics().model(), shifted.physics().model());
    for a in 0..pm.actuator_gear().len() {
        // Motors: no bias, so the joint torque is gear · ctrl.
        assert_eq!(pm.actuator_biastype()[a], MjtBias::mjBIAS_NONE);
        for i in 0..6 {
            assert_eq!(sm.actuator_gear()[a][i], 0.5 * pm.actuator_gear()[a][i]);
        }
    }
    assert_eq!(pm.body_mass(), sm.body_mass());
    assert_eq!(plain.reset(3), shifted.reset(3));
    let action = [0.8, -0.6, 0.4, 1.0];
    plain.step(&action).unwrap();
    shifted.step(&action).unwrap();
    let (pe, se) = (plain.joint_states().effort, shifted.joint_states().effort);
    assert!(pe.iter().any(|&e| e != 0.0));
    for (p, s) in pe.iter().zip(&se) {
        assert_eq!(*s, 0.5 * p, "joint torque halves for the same command");
    }
    let (pa, sa) = (
        plain.physics().data().qacc(),
        shifted.physics().data().qacc(),
    );
    assert_ne!(pa, sa, "the same command accelerates differently");
}

#[test]
fn fetch_actuator_gain_scales_the_mocap_step() {
    let (mut plain, mut shifted) = fetch_pair("fetch:reach", "actuator_gain=0.5");
    assert_eq!(plain.reset(2), shifted.reset(2));
    let start = plain.achieved_goal().to_vec();
    let action = [1.0, -0.5, 0.25, 0.0];
    let mocap = |t: &fetch::FetchTask| t.data().mocap_pos()[0];
    for step in 0..5 {
        plain.step(&action).unwrap();
        shifted.step(&action).unwrap();
        if step == 0 {
            // Both targets start from the same gripper pose: the shifted one moves half as far.
            let (p, s) = (mocap(&plain), mocap(&shifted));
            for i in 0..3 {
                let step_plain = fetch::MOCAP_STEP * action[i];
                let origin = p[i] - step_plain;
                assert!(
                    close(s[i] - origin, 0.5 * step_plain),
                    "axis {i}: moved {} instead of {}",
                    s[i] - origin,
                    0.5 * step_plain
                );
            }
        }
    }
    // And so does the gripper, roughly.
    let moved = |t: &fetch::FetchTask| {
        t.achieved_goal()
            .iter()
            .zip(&start)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let ratio = moved(&shifted) / moved(&plain);
    assert!(
        (0.35..0.65).contains(&ratio),
        "gripper moved {ratio} × as far"
    );
}

#[test]
fn action_delay_applies_each_command_that_many_steps_late() {
    for name in ["pendulum", "dmc:hopper-stand", "fetch:reach"] {
        let mut plain = egtqc_tasks::make(name).unwrap();
        let mut delayed = make_shifted(name, &shift("action_delay=2")).unwrap();
        let n = plain.spec().act_dim();
        let zero = vec![0.0; n];
        let commands: Vec<Vec<f64>> = (1..=8).map(|t| command(t, n)).collect();
        for seed in [4, 5] {
            // A new episode starts with an empty (zero-filled) queue again.
            assert_eq!(plain.reset(seed), delayed.reset(seed), "{name}");
            for (t, c) in commands.iter().enumerate() {
                // Steps 1 and 2 apply zeros, step 3 applies command 1, ...
                let applied = if t < 2 { &zero } else { &commands[t - 2] };
                let want = plain.step(applied).unwrap();
                let got = delayed.step(c).unwrap();
                assert_eq!(got, want, "{name}, step {}", t + 1);
            }
        }
    }
}

#[test]
fn the_delay_queue_starts_neutral_and_refuses_bad_commands() {
    let inner = egtqc_tasks::make("pendulum").unwrap();
    let mut env = ShiftedEnv::new(inner, &shift("action_delay=2"));
    env.reset(0);
    let queued = |env: &ShiftedEnv| env.pending().map(<[f64]>::to_vec).collect::<Vec<_>>();
    assert_eq!(queued(&env), [[0.0], [0.0]]);
    env.step(&[1.5]).unwrap();
    assert_eq!(queued(&env), [[0.0], [1.5]]);
    assert!(matches!(
        env.step(&[1.0, 2.0]),
        Err(EnvError::ActionDimension { .. })
    ));
    assert!(env.step(&[f64::NAN]).is_err());
    assert_eq!(
        queued(&env),
        [[0.0], [1.5]],
        "a refused command is not queued"
    );
    env.reset(1);
    assert_eq!(queued(&env), [[0.0], [0.0]]);
}

#[test]
fn obs_noise_has_the_given_std_and_is_reproducible() {
    let sigma = 0.1;
    let noisy = shift("obs_noise=0.1");
    let mut plain = egtqc_tasks::make("pendulum").unwrap();
    let mut a = make_shifted("pendulum", &noisy).unwrap();
    let mut b = make_shifted("pendulum", &noisy).unwrap();
    let mut noise = Vec::new();
    for seed in 0..20 {
        let clean = plain.reset(seed);
        let seen = a.reset(seed);
        assert_eq!(b.reset(seed), seen, "same seed, same noise");
        noise.extend(seen.iter().zip(&clean).map(|(s, c)| s - c));
        for _ in 0..200 {
            let clean = plain.step(&[0.5]).unwrap();
            let seen = a.step(&[0.5]).unwrap();
            assert_eq!(b.step(&[0.5]).unwrap(), seen);
            assert_eq!(seen.reward, clean.reward, "rewards stay exact");
            noise.extend(seen.obs.iter().zip(&clean.obs).map(|(s, c)| s - c));
        }
    }
    let n = noise.len() as f64;
    let mean = noise.iter().sum::<f64>() / n;
    let std = (noise.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(mean.abs() < 4.0 * sigma / n.sqrt(), "mean {mean}");
    assert!((std / sigma - 1.0).abs() < 0.03, "std {std}, want {sigma}");
    assert_ne!(a.reset(100), b.reset(101), "other seeds, other noise");
}

#[test]
fn obs_noise_leaves_goals_and_rewards_exact() {
    let mut plain = egtqc_tasks::make("fetch:reach").unwrap();
    let mut noisy = make_shifted("fetch:reach", &shift("obs_noise=0.05")).unwrap();
    assert_ne!(plain.reset(3), noisy.reset(3));
    for t in 0..10 {
        let action = command(t, 4);
        let (p, s) = (plain.step(&action).unwrap(), noisy.step(&action).unwrap());
        assert_ne!(p.obs, s.obs);
        assert_eq!(p.reward, s.reward);
        let (pg, sg) = (plain.as_goal_env().unwrap(), noisy.as_goal_env().unwrap());
        assert_eq!(pg.achieved_goal(), sg.achieved_goal());
        assert_eq!(pg.desired_goal(), sg.desired_goal());
        assert_eq!(pg.goal_rule(), sg.goal_rule());
    }
}

#[test]
fn bad_shifts_are_refused_naming_the_key() {
    for key in ["mass", "friction", "actuator_gain"] {
        let err = make_shifted("pendulum", &shift(&format!("{key}=2")))
            .err()
            .unwrap();
        assert!(
            matches!(&err, ShiftError::Unsupported { key: k, .. } if *k == key),
            "{err}"
        );
        let msg = err.to_string();
        assert!(msg.contains(key) && msg.contains("pendulum"), "{msg}");
    }
    let invalid = Dynamics {
        friction: -1.0,
        ..Dynamics::default()
    };
    let err = make_shifted("dmc:walker-walk", &invalid).err().unwrap();
    assert!(matches!(err, ShiftError::Invalid(_)), "{err}");
    assert!(err.to_string().contains("friction"), "{err}");
    assert!(matches!(
        make_shifted("dmc:walker-fly", &shift("mass=2"))
            .err()
            .unwrap(),
        ShiftError::Env(EnvError::UnknownTask { .. })
    ));
    let err = "gravity=2".parse::<Dynamics>().unwrap_err().to_string();
    assert!(err.contains("gravity"), "{err}");
    let err = "action_delay=1000"
        .parse::<Dynamics>()
        .unwrap_err()
        .to_string();
    assert!(err.contains("action_delay=1000"), "{err}");
}

/// Every observation, reward, flag and joint state of a rollout, as bits.
fn trace(env: &mut dyn Env, seed: u64, steps: usize) -> Vec<u64> {
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let n = env.spec().act_dim();
    let mut out = bits(&env.reset(seed));
    for t in 0..steps {
        let r = env.step(&command(t, n)).unwrap();
        out.extend(bits(&r.obs));
        out.extend([
            r.reward.to_bits(),
            u64::from(r.terminated),
            u64::from(r.truncated),
        ]);
        let j = env.joint_states();
        out.extend(bits(&j.position));
        out.extend(bits(&j.velocity));
        out.extend(bits(&j.effort));
        if let Some(g) = env.as_goal_env() {
            out.extend(bits(g.achieved_goal()));
            out.extend(bits(g.desired_goal()));
        }
        if r.terminated || r.truncated {
            break;
        }
    }
    out
}

#[test]
fn the_identity_leaves_every_task_bit_identical() {
    let identity = Dynamics::default();
    for name in egtqc_tasks::task_names() {
        let want = trace(egtqc_tasks::make(&name).unwrap().as_mut(), 7, 60);
        let mut shifted = make_shifted(&name, &identity).unwrap();
        assert_eq!(trace(shifted.as_mut(), 7, 60), want, "{name}");
        // The tasks' own shifted constructors with an identity shift load the same model.
        let direct: Option<Box<dyn Env>> = match TaskId::parse(&name).unwrap() {
            TaskId::Dmc(id) => Some(Box::new(
                DmcTask::new_shifted(id.suite_name(), &identity).unwrap(),
            )),
            TaskId::Fetch(_) => Some(Box::new(fetch::make_shifted(&name, &identity).unwrap())),
            TaskId::Pendulum => None,
        };
        if let Some(mut env) = direct {
            assert_eq!(trace(env.as_mut(), 7, 60), want, "{name}");
        }
    }
}
