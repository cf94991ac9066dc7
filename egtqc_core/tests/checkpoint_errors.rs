//! Checkpoints round-trip exactly, and damaged ones fail with errors that say what is wrong.

use std::path::{Path, PathBuf};

use egtqc_core::checkpoint::{self, CheckpointError};
use egtqc_core::her::{HerConfig, HerReplayBuffer, HerStep};
use egtqc_core::memory::Memory;
use egtqc_core::replay::{ReplayBuffer, Transition};
use egtqc_core::rng::Rng;
use egtqc_core::run_config::{RunConfig, PENDULUM_TOML};
use egtqc_core::{Batch, Learner};

fn small_config() -> RunConfig {
    let mut c = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
    c.learner.actor_hidden = vec![16];
    c.learner.critic_hidden = vec![16, 16];
    c.learner.batch_size = 16;
    c.train.buffer_size = 64;
    c
}

/// A learner that has taken a few updates (so moments, α and γ_H are non-trivial), saved.
fn saved(name: &str) -> (PathBuf, RunConfig, Learner, ReplayBuffer) {
    let config = small_config();
    let mut rng = Rng::seed_from_u64(11);
    let mut learner = Learner::new(config.learner.clone(), 3, 1, &mut rng).unwrap();
    let mut replay = ReplayBuffer::new(64, 3, 1);
    for k in 0..40 {
        let x = k as f32 * 0.1;
        replay
            .push(Transition {
                obs: &[x, -x, 0.5],
                action: &[x.sin()],
                reward: -x,
                next_obs: &[x + 0.1, -x, 0.4],
                terminated: k % 7 == 0,
            })
            .unwrap();
    }
    let mut batch = Batch::zeros(16, 3, 1);
    for _ in 0..5 {
        replay.sample_into(&mut batch, &mut rng).unwrap();
        learner.update(&batch, &mut rng);
    }
    let dir = std::env::temp_dir().join(format!("egtqc-ckpt-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let memory = Memory::Plain(replay.clone());
    checkpoint::save(&dir, &config, &learner, Some(&memory), None).unwrap();
    (dir, config, learner, replay)
}

#[test]
fn save_then_load_gives_back_the_same_state() {
    let (dir, config, learner, replay) = saved("roundtrip");
    let ckpt = checkpoint::load(&dir).unwrap();
    assert_eq!(ckpt.learner.export_state(), learner.export_state());
    assert_eq!(ckpt.replay.as_ref(), Some(&replay));
    assert_eq!(ckpt.meta.config, config);
    assert_eq!(ckpt.meta.updates, 5);
}

#[test]
fn tensor_names_follow_pytorch_modules() {
    let (dir, ..) = saved("names");
    let bytes = std::fs::read(dir.join(checkpoint::MODEL_FILE)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let w = st.tensor("actor.l0.weight").unwrap();
    assert_eq!(w.shape(), &[16, 3]); // nn.Linear(3, 16).weight
    assert_eq!(st.tensor("actor.mu.weight").unwrap().shape(), &[1, 16]);
    assert_eq!(st.tensor("actor.log_std.bias").unwrap().shape(), &[1]);
    assert_eq!(st.tensor("critic.1.l2.weight").unwrap().shape(), &[25, 16]);
    assert_eq!(
        st.tensor("critic_target.0.l0.weight").unwrap().shape(),
        &[16, 4]
    );
}

fn flip_byte(path: &Path, at: usize) {
    let mut bytes = std::fs::read(path).unwrap();
    let i = at.min(bytes.len() - 1);
    bytes[i] ^= 0x40;
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn flipped_bytes_are_caught_by_the_checksum() {
    let (dir, ..) = saved("flip");
    let model = dir.join(checkpoint::MODEL_FILE);
    let len = std::fs::metadata(&model).unwrap().len() as usize;
    flip_byte(&model, len / 2);
    let err = checkpoint::load(&dir).unwrap_err();
    assert!(matches!(err, CheckpointError::Checksum { .. }), "{err}");
    assert!(err.to_string().contains("model.safetensors"), "{err}");
}

#[test]
fn truncated_replay_file_is_reported() {
    let (dir, ..) = saved("truncate");
    let replay = dir.join(checkpoint::REPLAY_FILE);
    let bytes = std::fs::read(&replay).unwrap();
    std::fs::write(&replay, &bytes[..bytes.len() / 3]).unwrap();
    let err = checkpoint::load(&dir).unwrap_err();
    assert!(matches!(err, CheckpointError::Checksum { .. }), "{err}");
}

#[test]
fn missing_sidecar_names_the_file() {
    let (dir, ..) = saved("nometa");
    std::fs::remove_file(dir.join(checkpoint::META_FILE)).unwrap();
    let err = checkpoint::load(&dir).unwrap_err();
    assert!(matches!(err, CheckpointError::Io { .. }));
    assert!(err.to_string().contains("meta.json"), "{err}");
}

#[test]
fn sidecar_that_disagrees_with_the_tensors_is_a_mismatch() {
    let (dir, ..) = saved("mismatch");
    let meta_path = dir.join(checkpoint::META_FILE);
    let mut meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&meta_path).unwrap()).unwrap();
    meta["config"]["learner"]["actor_hidden"] = serde_json::json!([32]);
    std::fs::write(&meta_path, serde_json::to_vec(&meta).unwrap()).unwrap();
    let err = checkpoint::load(&dir).unwrap_err();
    assert!(
        matches!(&err, CheckpointError::Mismatch { name, .. } if name == "actor.l0.weight"),
        "{err}"
    );
}

#[test]
fn future_format_versions_are_refused() {
    let (dir, ..) = saved("version");
    let meta_path = dir.join(checkpoint::META_FILE);
    let text = std::fs::read_to_string(&meta_path).unwrap();
    std::fs::write(
        &meta_path,
        text.replace("\"format_version\": 1", "\"format_version\": 99"),
    )
    .unwrap();
    assert!(matches!(
        checkpoint::load(&dir),
        Err(CheckpointError::Version { found: 99 })
    ));
}

/// A goal task's hindsight buffer survives a checkpoint exactly: same live rows in the same
/// slots (the ring has wrapped and evicted whole episodes), same bookkeeping, an episode in
/// progress included, so sampling after a resume is what it would have been.
#[test]
fn hindsight_buffers_round_trip_exactly() {
    let mut config = small_config();
    config.train.buffer_size = 23;
    let mut rng = Rng::seed_from_u64(5);
    let (o, g, a) = (2, 3, 1);
    let learner = Learner::new(config.learner.clone(), o + g, a, &mut rng).unwrap();
    let mut her = HerReplayBuffer::new(23, o, g, a, HerConfig::default());
    for k in 0..61u32 {
        let x = k as f32 * 0.01;
        her.push(HerStep {
            obs: &[x, -x],
            achieved_goal: &[x, 0.0, 1.0],
            desired_goal: &[0.5, 0.5, x],
            action: &[x.cos()],
            reward: -1.0,
            next_obs: &[x + 0.01, -x],
            next_achieved_goal: &[x + 0.01, 0.0, 1.0],
            terminated: false,
            truncated: k % 5 == 4,
        })
        .unwrap();
    }
    assert!(
        her.in_progress_len() > 0,
        "the test wants an episode in progress"
    );
    let dir = std::env::temp_dir().join(format!("egtqc-ckpt-her-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    checkpoint::save(
        &dir,
        &config,
        &learner,
        Some(&Memory::Her(her.clone())),
        None,
    )
    .unwrap();
    let mut ckpt = checkpoint::load(&dir).unwrap();
    assert!(ckpt.replay.is_none());
    let back = ckpt.her.take().expect("hindsight buffer restored");
    // Evicted slots are not saved (they are never read again); every live one is.
    assert_eq!(back.snapshot(), her.snapshot());
    assert_eq!(
        (back.len(), back.episodes(), back.in_progress_len()),
        (her.len(), her.episodes(), her.in_progress_len())
    );
    // Same draws from the same seed.
    let reward = |ach: &[f32], des: &[f32]| if ach[0] == des[0] { 0.0 } else { -1.0 };
    let (mut b1, mut b2) = (Batch::zeros(8, o + g, a), Batch::zeros(8, o + g, a));
    her.sample_into(&mut b1, &reward, &mut Rng::seed_from_u64(9))
        .unwrap();
    back.sample_into(&mut b2, &reward, &mut Rng::seed_from_u64(9))
        .unwrap();
    assert_eq!(b1, b2);
    let _ = std::fs::remove_dir_all(&dir);
}
