//! Observation normalization against stable-baselines3 (`tools/normalize/reference.py` wrote
//! the fixture with sb3's own `RunningMeanStd` and `VecNormalize`).

use egtqc_core::normalize::{NormalizeConfig, ObsNormalizer, RunningMeanStd};
use serde_json::Value;

fn fixture() -> Value {
    let text = include_str!("fixtures/normalize_reference.json");
    serde_json::from_str(text).expect("fixture parses")
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn f32s(v: &Value) -> Vec<f32> {
    f64s(v).into_iter().map(|x| x as f32).collect()
}

fn rows(v: &Value) -> Vec<Vec<f32>> {
    v.as_array().expect("rows").iter().map(f32s).collect()
}

/// Every step of the stream: both statistics equal sb3's to the bit, and so does the probe
/// input normalized with them.
#[test]
fn the_observer_matches_running_mean_std_bit_for_bit() {
    let f = fixture();
    let config = NormalizeConfig {
        clip: f["clip"].as_f64().unwrap(),
        epsilon: f["epsilon"].as_f64().unwrap(),
    };
    let (o, g) = (
        f["obs_dim"].as_u64().unwrap() as usize,
        f["goal_dim"].as_u64().unwrap() as usize,
    );
    let s = &f["observer"];
    let (obs, achieved, desired) = (rows(&s["obs"]), rows(&s["achieved"]), rows(&s["desired"]));
    let probe = f32s(&s["probe"]);
    let mut n = ObsNormalizer::new(config, o, Some(g));
    for (t, want) in s["steps"].as_array().unwrap().iter().enumerate() {
        let input: Vec<f32> = obs[t].iter().chain(&desired[t]).copied().collect();
        n.observe(&input, Some(&achieved[t]));
        let (os, gs) = (n.obs(), n.goal().unwrap());
        assert_eq!(os.mean, f64s(&want["obs_mean"]), "obs mean at step {t}");
        assert_eq!(os.var, f64s(&want["obs_var"]), "obs var at step {t}");
        assert_eq!(os.count, want["obs_count"].as_f64().unwrap());
        assert_eq!(gs.mean, f64s(&want["goal_mean"]), "goal mean at step {t}");
        assert_eq!(gs.var, f64s(&want["goal_var"]), "goal var at step {t}");
        assert_eq!(gs.count, want["goal_count"].as_f64().unwrap());
        let mut x = probe.clone();
        n.normalize(&mut x);
        assert_eq!(
            x,
            f32s(&want["normalized_probe"]),
            "normalized probe at step {t}"
        );
    }
}

/// sb3's `VecNormalize` over two copies, which updates its statistic once per vector step
/// (two rows, the reset included) and returns the normalized observations.
#[test]
fn a_two_row_update_per_step_matches_vec_normalize() {
    let f = fixture();
    let (clip, epsilon) = (f["clip"].as_f64().unwrap(), f["epsilon"].as_f64().unwrap());
    let v = &f["vecnormalize"];
    let copies: Vec<Vec<Vec<f32>>> = v["rows"].as_array().unwrap().iter().map(rows).collect();
    let dim = copies[0][0].len();
    let mut stat = RunningMeanStd::new(dim);
    for (t, want) in v["normalized"].as_array().unwrap().iter().enumerate() {
        let both: Vec<f32> = copies[0][t].iter().chain(&copies[1][t]).copied().collect();
        stat.update(&both);
        for (c, want_row) in rows(want).iter().enumerate() {
            let got: Vec<f32> = copies[c][t]
                .iter()
                .zip(stat.mean.iter().zip(&stat.var))
                .map(|(&x, (m, var))| {
                    ((f64::from(x) - m) / (var + epsilon).sqrt()).clamp(-clip, clip) as f32
                })
                .collect();
            let worst = got
                .iter()
                .zip(want_row)
                .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
                .fold(0.0f32, f32::max);
            assert!(
                worst <= 1e-6,
                "copy {c} at step {t}: {got:?} vs {want_row:?}"
            );
        }
    }
    let (mean, var) = (f64s(&v["mean"]), f64s(&v["var"]));
    for i in 0..dim {
        assert!((stat.mean[i] - mean[i]).abs() <= 1e-12 * (1.0 + mean[i].abs()));
        assert!((stat.var[i] - var[i]).abs() <= 1e-12 * (1.0 + var[i].abs()));
    }
    assert_eq!(stat.count, v["count"].as_f64().unwrap());
}
