//! Three EG-TQC updates checked against an independent PyTorch (float64, autograd) reference.
//!
//! The fixture comes from `tools/golden/tqc_golden.py` (regenerate with
//! `.cache/venvs/torch/bin/python tools/golden/tqc_golden.py`); it holds the initial weights,
//! batches and policy noise as f32 and every reference output as f64. Tolerance: per tensor,
//! max |rust − torch| ≤ 1e-4 · max |torch| (relative to the tensor's scale, so entries that
//! happen to be near zero do not make the check meaningless or flaky).

use std::collections::HashMap;

use egtqc_core::actor::Actor;
use egtqc_core::critic::critic_shape;
use egtqc_core::discount::{DiscountConfig, EntropyGuidedConfig};
use egtqc_core::naming::{actor_tensors, critic_tensors, NamedRange};
use egtqc_core::nn::{Adam, AdamConfig};
use egtqc_core::{Batch, Learner, LearnerConfig, LearnerState};
use safetensors::{Dtype, SafeTensors};

const FIXTURE: &[u8] = include_bytes!("fixtures/tqc_golden.safetensors");
const REL_TOL: f64 = 1e-4;

struct Fixture<'a>(SafeTensors<'a>);

impl Fixture<'_> {
    fn get(&self, name: &str) -> Vec<f64> {
        let t = self
            .0
            .tensor(name)
            .unwrap_or_else(|e| panic!("fixture lacks {name}: {e}"));
        match t.dtype() {
            Dtype::F32 => t
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().unwrap()) as f64)
                .collect(),
            Dtype::F64 => t
                .data()
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
                .collect(),
            other => panic!("{name}: unexpected dtype {other:?}"),
        }
    }

    fn get_f32(&self, name: &str) -> Vec<f32> {
        self.get(name).into_iter().map(|x| x as f32).collect()
    }

    fn scalar(&self, name: &str) -> f64 {
        self.get(name)[0]
    }

    /// Assembles a flat parameter buffer from named tensors.
    fn flat(&self, names: &[NamedRange], prefix: &str, len: usize) -> Vec<f32> {
        let mut out = vec![f32::NAN; len];
        for t in names {
            out[t.range.clone()].copy_from_slice(&self.get_f32(&format!("{prefix}{}", t.name)));
        }
        assert!(
            out.iter().all(|x| x.is_finite()),
            "names did not cover the buffer"
        );
        out
    }
}

fn assert_close(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-12);
    let err = got
        .iter()
        .zip(want)
        .fold(0.0f64, |m, (g, w)| m.max((g - w).abs()));
    assert!(
        err <= REL_TOL * scale,
        "{what}: max abs error {err:.3e} exceeds {REL_TOL:e} × scale {scale:.3e}"
    );
}

fn to64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn by_name(names: &[NamedRange], flat: &[f32]) -> HashMap<String, Vec<f64>> {
    names
        .iter()
        .map(|t| (t.name.clone(), to64(&flat[t.range.clone()])))
        .collect()
}

#[test]
fn three_updates_match_pytorch() {
    let fx = Fixture(SafeTensors::deserialize(FIXTURE).expect("fixture parses"));
    let meta: serde_json::Value =
        serde_json::from_str(include_str!("fixtures/tqc_golden.json")).unwrap();
    let c = &meta["config"];
    let (obs_dim, act_dim) = (
        c["obs_dim"].as_u64().unwrap() as usize,
        c["act_dim"].as_u64().unwrap() as usize,
    );
    let hidden: Vec<usize> = c["hidden"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let rows = c["batch_size"].as_u64().unwrap() as usize;
    let steps = c["steps"].as_u64().unwrap() as usize;
    let config = LearnerConfig {
        actor_hidden: hidden.clone(),
        critic_hidden: hidden.clone(),
        critics: c["n_critics"].as_u64().unwrap() as usize,
        atoms: c["n_atoms"].as_u64().unwrap() as usize,
        drop_per_net: c["top_atoms_dropped_per_net"].as_u64().unwrap() as usize,
        batch_size: rows,
        actor_lr: c["lr_actor"].as_f64().unwrap() as f32,
        critic_lr: c["lr_critic"].as_f64().unwrap() as f32,
        alpha_lr: c["lr_alpha"].as_f64().unwrap() as f32,
        tau: c["tau"].as_f64().unwrap() as f32,
        initial_alpha: 1.0,
        target_entropy: Some(c["target_entropy"].as_f64().unwrap() as f32),
        discount: DiscountConfig::EntropyGuided(EntropyGuidedConfig {
            gamma_min: c["gamma_min"].as_f64().unwrap(),
            gamma_max: c["gamma_max"].as_f64().unwrap(),
            initial: None,
            omega: c["omega"].as_f64().unwrap(),
            eta: c["eta"].as_f64().unwrap(),
        }),
    };
    assert_eq!(
        config.kept_atoms(),
        c["n_target_atoms_kept"].as_u64().unwrap() as usize
    );

    let actor_shape = Actor::shape(obs_dim, act_dim, &hidden);
    let cshape = critic_shape(obs_dim, act_dim, &hidden, config.critics, config.atoms);
    let actor_names = actor_tensors(&actor_shape, "actor");
    let critic_names = critic_tensors(&cshape, "critic");
    let target_names = critic_tensors(&cshape, "critic_target");
    let adam = |lr: f32, n: usize| Adam::new(AdamConfig::with_lr(lr), n);
    let state = LearnerState {
        actor: fx.flat(&actor_names, "", actor_shape.param_count()),
        critic: fx.flat(&critic_names, "", cshape.param_count()),
        critic_target: fx.flat(&target_names, "", cshape.param_count()),
        actor_adam: adam(config.actor_lr, actor_shape.param_count()),
        critic_adam: adam(config.critic_lr, cshape.param_count()),
        alpha_adam: adam(config.alpha_lr, 1),
        log_alpha: fx.scalar("log_alpha") as f32,
        gamma: fx.scalar("gamma"),
        velocity: fx.scalar("velocity"),
        updates: 0,
    };
    let mut learner = Learner::from_state(config, obs_dim, act_dim, state)
        .expect("fixture fits the configuration");

    for t in 0..steps {
        let batch = Batch {
            rows,
            obs: fx.get_f32(&format!("batch.{t}.obs")),
            action: fx.get_f32(&format!("batch.{t}.action")),
            reward: fx.get_f32(&format!("batch.{t}.reward")),
            next_obs: fx.get_f32(&format!("batch.{t}.next_obs")),
            terminated: fx.get_f32(&format!("batch.{t}.terminated")),
        };
        let stats = learner.update_with_noise(
            &batch,
            &fx.get_f32(&format!("noise.{t}.pi")),
            &fx.get_f32(&format!("noise.{t}.next")),
        );
        let o = |k: &str| fx.get(&format!("out.{t}.{k}"));
        assert_close(
            &format!("step {t} alpha_loss"),
            &[stats.alpha_loss],
            &o("alpha_loss"),
        );
        assert_close(
            &format!("step {t} critic_loss"),
            &[stats.critic_loss],
            &o("critic_loss"),
        );
        assert_close(
            &format!("step {t} actor_loss"),
            &[stats.actor_loss],
            &o("actor_loss"),
        );
        assert_close(
            &format!("step {t} entropy"),
            &[stats.entropy],
            &o("entropy"),
        );
        assert_close(
            &format!("step {t} gamma"),
            &[stats.discount.gamma],
            &o("gamma"),
        );
        assert_close(
            &format!("step {t} velocity"),
            &[stats.discount.velocity],
            &o("velocity"),
        );
        assert_close(
            &format!("step {t} log_alpha"),
            &[learner.temperature().log_alpha as f64],
            &o("log_alpha"),
        );
        let samples = learner.last_samples();
        assert_close(
            &format!("step {t} log_prob"),
            &to64(&samples.log_prob[..rows]),
            &o("log_prob"),
        );
        assert_close(
            &format!("step {t} next_log_prob"),
            &to64(&samples.next_log_prob[..rows]),
            &o("next_log_prob"),
        );
        assert_close(
            &format!("step {t} action_pi"),
            &to64(&samples.actions[..rows * act_dim]),
            &o("action_pi"),
        );
        assert_close(
            &format!("step {t} target"),
            &to64(&samples.target[..rows * learner.config().kept_atoms()]),
            &o("target"),
        );

        if t == 0 {
            let (critic_grads, actor_grads) = learner.last_gradients();
            for (name, got) in by_name(&critic_names, critic_grads) {
                assert_close(
                    &format!("grad {name}"),
                    &got,
                    &fx.get(&format!("grad.0.{name}")),
                );
            }
            for (name, got) in by_name(&actor_names, actor_grads) {
                assert_close(
                    &format!("grad {name}"),
                    &got,
                    &fx.get(&format!("grad.0.{name}")),
                );
            }
        }
    }

    // Final weights of actor and critics, compared as the change from the initial weights: the
    // change is what the optimiser computed, and its scale (~1e-3) is far below the weights' own.
    let groups = [
        (&actor_names, learner.actor().net().params()),
        (&critic_names, learner.critic().params()),
    ];
    for (names, params) in groups {
        for (name, got) in by_name(names, params) {
            let initial = fx.get(&name);
            let want: Vec<f64> = fx
                .get(&format!("final.{name}"))
                .iter()
                .zip(&initial)
                .map(|(f, i)| f - i)
                .collect();
            let got: Vec<f64> = got.iter().zip(&initial).map(|(f, i)| f - i).collect();
            assert_close(&format!("final change of {name}"), &got, &want);
        }
    }
    // Target critics move by τ·(online − target) ≈ 5e-4 per step, close to the f32 spacing of
    // the weights themselves, so they are compared as values.
    for (name, got) in by_name(&target_names, learner.critic_target().params()) {
        assert_close(
            &format!("final {name}"),
            &got,
            &fx.get(&format!("final.{name}")),
        );
    }
    let (_, critic_adam) = learner.optimizers();
    let w = critic_names
        .iter()
        .find(|t| t.name == "critic.0.l1.weight")
        .unwrap();
    assert_close(
        "Adam m",
        &to64(&critic_adam.m[w.range.clone()]),
        &fx.get("final.adam.critic.0.l1.weight.m"),
    );
    assert_close(
        "Adam v",
        &to64(&critic_adam.v[w.range.clone()]),
        &fx.get("final.adam.critic.0.l1.weight.v"),
    );
    assert_close(
        "final gamma",
        &[learner.discount().gamma()],
        &fx.get("final.gamma"),
    );
    assert_close(
        "final velocity",
        &[learner.discount().velocity()],
        &fx.get("final.velocity"),
    );
    assert_close(
        "final log_alpha",
        &[learner.temperature().log_alpha as f64],
        &fx.get("final.log_alpha"),
    );
}
