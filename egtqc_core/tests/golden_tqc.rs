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
use egtqc_core::{Batch, Learner, LearnerConfig, LearnerState, UpdateStats};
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

/// The reference run's settings, read from `fixtures/tqc_golden.json`.
struct Setup {
    config: LearnerConfig,
    obs_dim: usize,
    act_dim: usize,
    hidden: Vec<usize>,
    steps: usize,
}

fn setup() -> Setup {
    let meta: serde_json::Value =
        serde_json::from_str(include_str!("fixtures/tqc_golden.json")).unwrap();
    let c = &meta["config"];
    let int = |k: &str| c[k].as_u64().unwrap_or_else(|| panic!("config.{k}")) as usize;
    let float = |k: &str| c[k].as_f64().unwrap_or_else(|| panic!("config.{k}"));
    let hidden: Vec<usize> = c["hidden"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let config = LearnerConfig {
        actor_hidden: hidden.clone(),
        critic_hidden: hidden.clone(),
        critics: int("n_critics"),
        atoms: int("n_atoms"),
        drop_per_net: int("top_atoms_dropped_per_net"),
        batch_size: int("batch_size"),
        actor_lr: float("lr_actor") as f32,
        critic_lr: float("lr_critic") as f32,
        alpha_lr: float("lr_alpha") as f32,
        tau: float("tau") as f32,
        initial_alpha: 1.0,
        target_entropy: Some(float("target_entropy") as f32),
        discount: DiscountConfig::EntropyGuided(EntropyGuidedConfig {
            gamma_min: float("gamma_min"),
            gamma_max: float("gamma_max"),
            initial: None,
            omega: float("omega"),
            eta: float("eta"),
        }),
    };
    assert_eq!(config.kept_atoms(), int("n_target_atoms_kept"));
    Setup {
        config,
        obs_dim: int("obs_dim"),
        act_dim: int("act_dim"),
        hidden,
        steps: int("steps"),
    }
}

/// The names of every parameter tensor, as the PyTorch reference calls them.
struct Names {
    actor: Vec<NamedRange>,
    critic: Vec<NamedRange>,
    target: Vec<NamedRange>,
}

/// The learner at the reference's initial weights, α and discount, with fresh Adam states.
fn initial_learner(fx: &Fixture<'_>, setup: &Setup) -> (Learner, Names) {
    let Setup {
        config,
        obs_dim,
        act_dim,
        hidden,
        ..
    } = setup;
    let actor_shape = Actor::shape(*obs_dim, *act_dim, hidden);
    let cshape = critic_shape(*obs_dim, *act_dim, hidden, config.critics, config.atoms);
    let names = Names {
        actor: actor_tensors(&actor_shape, "actor"),
        critic: critic_tensors(&cshape, "critic"),
        target: critic_tensors(&cshape, "critic_target"),
    };
    let adam = |lr: f32, n: usize| Adam::new(AdamConfig::with_lr(lr), n);
    let state = LearnerState {
        actor: fx.flat(&names.actor, "", actor_shape.param_count()),
        critic: fx.flat(&names.critic, "", cshape.param_count()),
        critic_target: fx.flat(&names.target, "", cshape.param_count()),
        actor_adam: adam(config.actor_lr, actor_shape.param_count()),
        critic_adam: adam(config.critic_lr, cshape.param_count()),
        alpha_adam: adam(config.alpha_lr, 1),
        log_alpha: fx.scalar("log_alpha") as f32,
        gamma: fx.scalar("gamma"),
        velocity: fx.scalar("velocity"),
        updates: 0,
    };
    let learner = Learner::from_state(config.clone(), *obs_dim, *act_dim, state)
        .expect("fixture fits the configuration");
    (learner, names)
}

/// Update `t` on the reference's batch and noise.
fn reference_update(fx: &Fixture<'_>, learner: &mut Learner, t: usize) -> UpdateStats {
    let batch = Batch {
        rows: learner.config().batch_size,
        obs: fx.get_f32(&format!("batch.{t}.obs")),
        action: fx.get_f32(&format!("batch.{t}.action")),
        reward: fx.get_f32(&format!("batch.{t}.reward")),
        next_obs: fx.get_f32(&format!("batch.{t}.next_obs")),
        terminated: fx.get_f32(&format!("batch.{t}.terminated")),
    };
    learner.update_with_noise(
        &batch,
        &fx.get_f32(&format!("noise.{t}.pi")),
        &fx.get_f32(&format!("noise.{t}.next")),
    )
}

/// The losses, temperature, discount, samples and targets of update `t`.
fn check_step(fx: &Fixture<'_>, learner: &Learner, stats: &UpdateStats, t: usize) {
    let want = |k: &str| fx.get(&format!("out.{t}.{k}"));
    let scalars = [
        ("alpha_loss", stats.alpha_loss),
        ("critic_loss", stats.critic_loss),
        ("actor_loss", stats.actor_loss),
        ("entropy", stats.entropy),
        ("gamma", stats.discount.gamma),
        ("velocity", stats.discount.velocity),
        ("log_alpha", learner.temperature().log_alpha as f64),
    ];
    for (name, got) in scalars {
        assert_close(&format!("step {t} {name}"), &[got], &want(name));
    }
    let rows = learner.config().batch_size;
    let samples = learner.last_samples();
    let tensors = [
        ("log_prob", &samples.log_prob[..rows]),
        ("next_log_prob", &samples.next_log_prob[..rows]),
        ("action_pi", &samples.actions[..rows * learner.act_dim()]),
        (
            "target",
            &samples.target[..rows * learner.config().kept_atoms()],
        ),
    ];
    for (name, got) in tensors {
        assert_close(&format!("step {t} {name}"), &to64(got), &want(name));
    }
}

/// Every gradient of the first update, tensor by tensor.
fn check_first_gradients(fx: &Fixture<'_>, learner: &Learner, names: &Names) {
    let (critic_grads, actor_grads) = learner.last_gradients();
    for (names, grads) in [(&names.critic, critic_grads), (&names.actor, actor_grads)] {
        for (name, got) in by_name(names, grads) {
            assert_close(
                &format!("grad {name}"),
                &got,
                &fx.get(&format!("grad.0.{name}")),
            );
        }
    }
}

/// Weights, Adam moments, discount and temperature after the last update.
fn check_final(fx: &Fixture<'_>, learner: &Learner, names: &Names) {
    // Actor and critics are compared as the change from the initial weights: the change is
    // what the optimiser computed, and its scale (~1e-3) is far below the weights' own.
    let groups = [
        (&names.actor, learner.actor().net().params()),
        (&names.critic, learner.critic().params()),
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
    for (name, got) in by_name(&names.target, learner.critic_target().params()) {
        assert_close(
            &format!("final {name}"),
            &got,
            &fx.get(&format!("final.{name}")),
        );
    }
    let (_, critic_adam) = learner.optimizers();
    let w = names
        .critic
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
    let scalars = [
        ("gamma", learner.discount().gamma()),
        ("velocity", learner.discount().velocity()),
        ("log_alpha", learner.temperature().log_alpha as f64),
    ];
    for (name, got) in scalars {
        assert_close(
            &format!("final {name}"),
            &[got],
            &fx.get(&format!("final.{name}")),
        );
    }
}

#[test]
fn three_updates_match_pytorch() {
    let fx = Fixture(SafeTensors::deserialize(FIXTURE).expect("fixture parses"));
    let setup = setup();
    let (mut learner, names) = initial_learner(&fx, &setup);
    for t in 0..setup.steps {
        let stats = reference_update(&fx, &mut learner, t);
        check_step(&fx, &learner, &stats, t);
        if t == 0 {
            check_first_gradients(&fx, &learner, &names);
        }
    }
    check_final(&fx, &learner, &names);
}
