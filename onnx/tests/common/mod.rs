//! What the export tests share: small checkpoints with random weights (plain and goal tasks,
//! with and without far-from-identity normalization), egtqc's reference numbers, `.npy`
//! files, and the onnx venv's check.
// Every test binary compiles this module and uses only part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use egtqc_core::actor::Actor;
use egtqc_core::checkpoint::{self, Checkpoint};
use egtqc_core::critic::critic_shape;
use egtqc_core::env::{GoalRewardKind, GoalRule, TaskInterface};
use egtqc_core::inference::Inference;
use egtqc_core::nn::Ensemble;
use egtqc_core::normalize::{NormalizeConfig, ObsNormalizer};
use egtqc_core::rng::Rng;
use egtqc_core::run_config::{RunConfig, PENDULUM_TOML};
use egtqc_core::Learner;
use tempfile::TempDir;

/// Observations of every check (the brief asks for at least 10 000).
pub const ROWS: usize = 10_000;

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("onnx/ sits in the workspace")
        .to_path_buf()
}

/// A plain task: 5 observations, 3 actions with bounds that are not [−1, 1].
pub fn plain_task() -> TaskInterface {
    TaskInterface {
        name: "test:plain".into(),
        obs_dim: 5,
        action_low: vec![-2.0, 0.0, -0.5],
        action_high: vec![2.0, 1.0, 3.0],
        max_episode_steps: 100,
        control_timestep: 0.02,
        goal: None,
    }
}

/// A goal task: 4 observations, a 3-value goal, 2 actions.
pub fn goal_task() -> TaskInterface {
    TaskInterface {
        name: "test:goal".into(),
        obs_dim: 4,
        action_low: vec![-0.5, 0.0],
        action_high: vec![1.5, 5.0],
        max_episode_steps: 50,
        control_timestep: 0.04,
        goal: Some(GoalRule {
            goal_dim: 3,
            distance_threshold: 0.05,
            reward: GoalRewardKind::Sparse,
        }),
    }
}

/// Statistics far from identity for [`goal_task`]: means up to 120 that are not float32
/// values, standard deviations from 10⁻³ to 5, clip 5 (the HER code's), ε 10⁻⁸.
pub fn far_normalizer() -> ObsNormalizer {
    let config = NormalizeConfig {
        clip: 5.0,
        epsilon: 1e-8,
    };
    let stats = [
        (
            "normalize.obs.mean",
            vec![120.123_456_789, -3.5, 0.25, 1e-3],
        ),
        ("normalize.obs.var", vec![4e-4, 30.0, 1e-6, 2.5]),
        ("normalize.obs.count", vec![5000.0]),
        ("normalize.goal.mean", vec![1.3, 0.75, 0.420_000_01]),
        ("normalize.goal.var", vec![0.01, 0.0025, 9e-4]),
        ("normalize.goal.count", vec![10000.0]),
    ];
    ObsNormalizer::from_tensors(config, 4, Some(3), |name| {
        stats
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| v.clone())
    })
    .expect("valid statistics")
}

/// A small run file around `task` (3 critics of 7 atoms, 2 dropped: 15 kept).
fn run_config(normalize: Option<NormalizeConfig>) -> RunConfig {
    let mut c = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").expect("built-in run file");
    c.learner.actor_hidden = vec![32, 32];
    c.learner.critic_hidden = vec![32, 32];
    c.learner.critics = 3;
    c.learner.atoms = 7;
    c.learner.drop_per_net = 2;
    c.learner.batch_size = 16;
    c.train.buffer_size = 64;
    c.train.normalize = normalize;
    c
}

/// A learner with random weights, scaled by 2 so that the actions reach tanh's saturation
/// and the atoms spread over several units (PyTorch's initialisation alone keeps both near
/// zero, where little could go wrong).
fn random_learner(config: &RunConfig, input: usize, act: usize, seed: u64) -> Learner {
    let mut rng = Rng::seed_from_u64(seed);
    let lc = &config.learner;
    let mut actor = Actor::new(input, act, &lc.actor_hidden, &mut rng);
    let cshape = critic_shape(input, act, &lc.critic_hidden, lc.critics, lc.atoms);
    let mut critic: Ensemble<f32> = Ensemble::init(cshape, &mut rng);
    for p in actor.net_mut().params_mut().iter_mut() {
        *p *= 2.0;
    }
    for p in critic.params_mut().iter_mut() {
        *p *= 2.0;
    }
    Learner::from_parts(lc.clone(), actor, critic.clone(), critic).expect("shapes fit")
}

/// A saved checkpoint (and the folder it lives in, deleted on drop).
pub struct Saved {
    _tmp: TempDir,
    /// The checkpoint folder.
    pub dir: PathBuf,
}

/// Saves a random learner for `task` (normalizing with `normalizer` when given).
pub fn save(name: &str, task: &TaskInterface, normalizer: Option<ObsNormalizer>) -> Saved {
    let config = run_config(normalizer.as_ref().map(|n| *n.config()));
    let goal = task.goal.as_ref().map_or(0, |g| g.goal_dim);
    let act = task.action_low.len();
    let mut learner = random_learner(&config, task.obs_dim + goal, act, 7);
    learner.set_normalizer(normalizer).expect("sizes fit");
    let tmp = tempfile::Builder::new()
        .prefix(&format!("egtqc-onnx-{name}-"))
        .tempdir()
        .expect("temporary folder");
    let dir = tmp.path().join("checkpoint");
    checkpoint::save(checkpoint::Save::new(&dir, &config, task, &learner))
        .expect("checkpoint saved");
    Saved { _tmp: tmp, dir }
}

/// `rows` raw policy inputs drawn uniformly from `ranges` (one `(low, high)` per value).
pub fn inputs(ranges: &[(f64, f64)], rows: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(rows * ranges.len());
    for _ in 0..rows {
        for &(lo, hi) in ranges {
            out.push(rng.uniform_range(lo, hi) as f32);
        }
    }
    out
}

/// Ranges around the normalizer's statistics, μ ± 7σ: with clip 5 about a third of the
/// values are clipped, the rest span the normalized range.
pub fn ranges_of(n: &ObsNormalizer) -> Vec<(f64, f64)> {
    std::iter::once(n.obs())
        .chain(n.goal())
        .flat_map(|s| s.mean.iter().zip(&s.var))
        .map(|(m, v)| (m - 7.0 * v.sqrt(), m + 7.0 * v.sqrt()))
        .collect()
}

/// What egtqc computes for `inputs`: the deterministic actions in the task's units
/// (`Learner::act`, which normalizes, then `EnvSpec::scale_action`) and the truncated return
/// atoms of (normalized input, unit action) (`Inference::return_atoms`, as the node serves
/// them).
pub fn reference(ckpt: &mut Checkpoint, inputs: &[f32]) -> (Vec<f64>, Vec<f32>) {
    let spec = ckpt.meta.task.as_ref().expect("task interface").spec();
    let learner = &mut ckpt.learner;
    let (d, a) = (learner.obs_dim(), learner.act_dim());
    let kept = learner.config().kept_atoms();
    let mut inference = Inference::new(learner.actor(), learner.critic());
    let mut rng = Rng::seed_from_u64(0);
    let (mut actions, mut atoms) = (Vec::new(), Vec::new());
    let (mut unit, mut scaled) = (vec![0.0f32; a], vec![0.0f64; a]);
    for input in inputs.chunks_exact(d) {
        learner.act(input, true, &mut rng, &mut unit);
        spec.scale_action(&unit, &mut scaled);
        actions.extend_from_slice(&scaled);
        let mut normalized = input.to_vec();
        if let Some(n) = learner.normalizer() {
            n.normalize(&mut normalized);
        }
        atoms.extend_from_slice(inference.return_atoms(learner.critic(), &normalized, &unit, kept));
    }
    (actions, atoms)
}

/// A NumPy `.npy` file (format 1.0) of a C-order array.
fn npy(descr: &str, shape: &[usize], data: Vec<u8>) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let mut header = format!(
        "{{'descr': '{descr}', 'fortran_order': False, 'shape': ({},), }}",
        dims.join(", ")
    );
    // Magic (6) + version (2) + length (2) + header + '\n', padded to 64 bytes.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend(data);
    out
}

/// Writes a float32 array.
pub fn write_f32(path: &Path, shape: &[usize], values: &[f32]) {
    let data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, npy("<f4", shape, data)).expect("npy written");
}

/// Writes a float64 array.
pub fn write_f64(path: &Path, shape: &[usize], values: &[f64]) {
    let data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, npy("<f8", shape, data)).expect("npy written");
}

/// The onnx venv's interpreter; a missing venv fails the test, saying what creates it.
pub fn onnx_python() -> PathBuf {
    let python = root().join(".cache/venvs/onnx/bin/python");
    assert!(
        python.exists(),
        "{} is missing: `cargo xtask provision` creates it from tools/onnx_check/requirements.txt",
        python.display()
    );
    python
}

/// Writes `inputs` and egtqc's numbers for them into `data`, runs `tools/onnx_check/check.py`
/// on `model`, and returns its JSON report.
pub fn check(
    model: &Path,
    data: &Path,
    ckpt: &mut Checkpoint,
    inputs: &[f32],
    with_critic: bool,
) -> serde_json::Value {
    let (d, a) = (ckpt.learner.obs_dim(), ckpt.learner.act_dim());
    let kept = ckpt.learner.config().kept_atoms();
    let rows = inputs.len() / d;
    let (actions, atoms) = reference(ckpt, inputs);
    std::fs::create_dir_all(data).expect("data folder");
    write_f32(&data.join("observations.npy"), &[rows, d], inputs);
    write_f64(&data.join("actions.npy"), &[rows, a], &actions);
    if with_critic {
        write_f32(&data.join("return_atoms.npy"), &[rows, kept], &atoms);
    }
    let out = Command::new(onnx_python())
        .arg(root().join("tools/onnx_check/check.py"))
        .arg(model)
        .arg(data)
        .output()
        .expect("python runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().unwrap_or_else(|| {
        panic!(
            "check.py printed nothing; stderr:\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    serde_json::from_str(line).unwrap_or_else(|e| {
        panic!(
            "check.py's line is not JSON ({e}): {line}\nstderr:\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}
