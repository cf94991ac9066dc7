//! Uniform experience replay over a ring buffer of `f32` transitions.
//!
//! Columns are stored separately (structure of arrays) and sized at construction, so memory is
//! the raw transition bytes and nothing more; `vec![0.0; n]` maps zero pages lazily, so a
//! 1e6-transition buffer only becomes resident as it fills.
//!
//! A checkpoint's `replay.safetensors` holds a plain buffer's slots as the F32 columns
//! `obs`, `action`, `reward`, `next_obs`, `terminated` (`ReplayBuffer::write_tensors`), its
//! length and cursor in the sidecar, so a resumed run samples the same slots.

use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::checkpoint::{
    check_capacity, CheckpointError, CheckpointMeta, TensorReader, TensorWriter,
};
use crate::rng::Rng;
use crate::tqc::Batch;

/// Rejected transitions.
#[derive(Debug, Error, PartialEq)]
pub enum ReplayError {
    /// A slice of the wrong length.
    #[error("{field} has length {got}, expected {expected}")]
    Length {
        /// Which column.
        field: &'static str,
        /// Given length.
        got: usize,
        /// Expected length.
        expected: usize,
    },
    /// NaN or infinity in a transition.
    #[error("{field} contains a non-finite value")]
    NonFinite {
        /// Which column.
        field: &'static str,
    },
    /// Sampling an empty buffer.
    #[error("cannot sample from an empty replay buffer")]
    Empty,
}

/// One transition, borrowed.
#[derive(Clone, Copy, Debug)]
pub struct Transition<'a> {
    /// s.
    pub obs: &'a [f32],
    /// a, squashed into [−1, 1].
    pub action: &'a [f32],
    /// r.
    pub reward: f32,
    /// s′.
    pub next_obs: &'a [f32],
    /// Whether s′ is terminal (truncation is not termination).
    pub terminated: bool,
}

/// Part of every minibatch drawn from the newest transitions (`train.recent_mix`): for
/// fine-tuning on a robot that differs from the one the buffer's older data came from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecentMix {
    /// Fraction of each minibatch, in [0, 1].
    pub fraction: f64,
    /// How many of the newest transitions those rows are drawn from (≥ 1).
    pub window: usize,
}

impl RecentMix {
    /// Rows of a `rows`-row minibatch drawn from the window (rounded to the nearest row).
    pub fn rows(&self, rows: usize) -> usize {
        ((self.fraction * rows as f64).round() as usize).min(rows)
    }

    /// Whether the values are in range.
    pub fn is_valid(&self) -> bool {
        (0.0..=1.0).contains(&self.fraction) && self.window >= 1
    }
}

/// A fixed-capacity ring buffer of transitions.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<f32>,
}

impl ReplayBuffer {
    /// An empty buffer for `capacity` transitions.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        assert!(capacity > 0, "replay capacity must be positive");
        Self {
            capacity,
            obs_dim,
            act_dim,
            len: 0,
            next: 0,
            obs: vec![0.0; capacity * obs_dim],
            action: vec![0.0; capacity * act_dim],
            reward: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            terminated: vec![0.0; capacity],
        }
    }

    /// Stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum stored transitions.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Bytes of transition storage (the raw `f32` columns).
    pub fn storage_bytes(&self) -> usize {
        4 * (self.obs.len()
            + self.action.len()
            + self.reward.len()
            + self.next_obs.len()
            + self.terminated.len())
    }

    /// Appends a transition, overwriting the oldest when full.
    ///
    /// # Errors
    /// Wrong lengths or non-finite values; the buffer is then unchanged.
    pub fn push(&mut self, t: Transition<'_>) -> Result<(), ReplayError> {
        for (field, v, expected) in [
            ("obs", t.obs, self.obs_dim),
            ("action", t.action, self.act_dim),
            ("next_obs", t.next_obs, self.obs_dim),
        ] {
            if v.len() != expected {
                return Err(ReplayError::Length {
                    field,
                    got: v.len(),
                    expected,
                });
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(ReplayError::NonFinite { field });
            }
        }
        if !t.reward.is_finite() {
            return Err(ReplayError::NonFinite { field: "reward" });
        }
        let i = self.next;
        let (o, a) = (self.obs_dim, self.act_dim);
        self.obs[i * o..(i + 1) * o].copy_from_slice(t.obs);
        self.action[i * a..(i + 1) * a].copy_from_slice(t.action);
        self.reward[i] = t.reward;
        self.next_obs[i * o..(i + 1) * o].copy_from_slice(t.next_obs);
        self.terminated[i] = if t.terminated { 1.0 } else { 0.0 };
        self.next = (i + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        Ok(())
    }

    /// Transition `i` in insertion order among those stored (0 = oldest).
    pub fn get(&self, i: usize) -> Option<Transition<'_>> {
        if i >= self.len {
            return None;
        }
        let slot = if self.len < self.capacity {
            i
        } else {
            (self.next + i) % self.capacity
        };
        Some(self.slot(slot))
    }

    fn slot(&self, i: usize) -> Transition<'_> {
        let (o, a) = (self.obs_dim, self.act_dim);
        Transition {
            obs: &self.obs[i * o..(i + 1) * o],
            action: &self.action[i * a..(i + 1) * a],
            reward: self.reward[i],
            next_obs: &self.next_obs[i * o..(i + 1) * o],
            terminated: self.terminated[i] != 0.0,
        }
    }

    /// Fills `batch` (its `rows` decide how many) with uniformly drawn transitions.
    ///
    /// # Errors
    /// [`ReplayError::Empty`] when nothing is stored.
    pub fn sample_into(&self, batch: &mut Batch, rng: &mut Rng) -> Result<(), ReplayError> {
        if self.len == 0 {
            return Err(ReplayError::Empty);
        }
        for r in 0..batch.rows {
            let i = rng.below(self.len as u64) as usize;
            self.copy_row(batch, r, i);
        }
        Ok(())
    }

    /// Fills `batch` like [`ReplayBuffer::sample_into`], except that its first
    /// `mix.rows(batch.rows)` rows are drawn uniformly from the newest `mix.window`
    /// transitions (RLPD's symmetric sampling when the window is what a fine-tuning run has
    /// collected): what lets new data outweigh a large old buffer without throwing it away.
    ///
    /// # Errors
    /// [`ReplayError::Empty`] when nothing is stored.
    pub fn sample_mixed_into(
        &self,
        batch: &mut Batch,
        mix: RecentMix,
        rng: &mut Rng,
    ) -> Result<(), ReplayError> {
        if self.len == 0 {
            return Err(ReplayError::Empty);
        }
        let recent_rows = mix.rows(batch.rows);
        let window = mix.window.clamp(1, self.len);
        for r in 0..batch.rows {
            let i = if r < recent_rows {
                // The j-th newest slot, walking back from the write cursor around the ring.
                let j = rng.below(window as u64) as usize;
                (self.next + self.capacity - 1 - j) % self.capacity
            } else {
                rng.below(self.len as u64) as usize
            };
            self.copy_row(batch, r, i);
        }
        Ok(())
    }

    fn copy_row(&self, batch: &mut Batch, r: usize, i: usize) {
        let (o, a) = (self.obs_dim, self.act_dim);
        batch.obs[r * o..(r + 1) * o].copy_from_slice(&self.obs[i * o..(i + 1) * o]);
        batch.action[r * a..(r + 1) * a].copy_from_slice(&self.action[i * a..(i + 1) * a]);
        batch.reward[r] = self.reward[i];
        batch.next_obs[r * o..(r + 1) * o].copy_from_slice(&self.next_obs[i * o..(i + 1) * o]);
        batch.terminated[r] = self.terminated[i];
    }

    /// Dimensions `(obs_dim, act_dim)`.
    pub fn dims(&self) -> (usize, usize) {
        (self.obs_dim, self.act_dim)
    }

    /// The stored columns in slot order plus the write cursor — exactly what
    /// [`ReplayBuffer::from_columns`] needs to rebuild an identical buffer (same slots, so the
    /// same seeded samples). Columns: obs, action, reward, next_obs, terminated.
    pub fn columns(&self) -> ([&[f32]; 5], usize) {
        let (o, a, n) = (self.obs_dim, self.act_dim, self.len);
        (
            [
                &self.obs[..n * o],
                &self.action[..n * a],
                &self.reward[..n],
                &self.next_obs[..n * o],
                &self.terminated[..n],
            ],
            self.next,
        )
    }

    /// Rebuilds a buffer from [`ReplayBuffer::columns`].
    ///
    /// # Errors
    /// Columns of inconsistent lengths, more rows than `capacity`, a cursor out of range, or
    /// non-finite values.
    pub fn from_columns(
        capacity: usize,
        obs_dim: usize,
        act_dim: usize,
        cols: [&[f32]; 5],
        next: usize,
    ) -> Result<Self, ReplayError> {
        let n = cols[2].len();
        let mut buf = Self::new(capacity.max(1), obs_dim, act_dim);
        let expected = [n * obs_dim, n * act_dim, n, n * obs_dim, n];
        let fields = ["obs", "action", "reward", "next_obs", "terminated"];
        for ((col, want), field) in cols.iter().zip(expected).zip(fields) {
            if col.len() != want || n > capacity {
                return Err(ReplayError::Length {
                    field,
                    got: col.len(),
                    expected: want,
                });
            }
            if col.iter().any(|x| !x.is_finite()) {
                return Err(ReplayError::NonFinite { field });
            }
        }
        let cursor_ok = if n < capacity {
            next == n
        } else {
            next < capacity
        };
        if !cursor_ok {
            return Err(ReplayError::Length {
                field: "cursor",
                got: next,
                expected: n % capacity,
            });
        }
        buf.obs[..n * obs_dim].copy_from_slice(cols[0]);
        buf.action[..n * act_dim].copy_from_slice(cols[1]);
        buf.reward[..n].copy_from_slice(cols[2]);
        buf.next_obs[..n * obs_dim].copy_from_slice(cols[3]);
        buf.terminated[..n].copy_from_slice(cols[4]);
        buf.len = n;
        buf.next = next;
        Ok(buf)
    }
}

/// The columns' tensor names in a replay file, in [`ReplayBuffer::columns`]' order.
const TENSORS: [&str; 5] = ["obs", "action", "reward", "next_obs", "terminated"];

/// The plain buffer's part of a checkpoint.
impl ReplayBuffer {
    /// Adds the stored slots' columns to `w` (see the module doc); returns the length and
    /// the write cursor the sidecar records.
    pub(crate) fn write_tensors(&self, w: &mut TensorWriter) -> (usize, usize) {
        let ((o, a), n) = (self.dims(), self.len());
        let (cols, cursor) = self.columns();
        let shapes = [vec![n, o], vec![n, a], vec![n], vec![n, o], vec![n]];
        for ((name, shape), col) in TENSORS.iter().zip(shapes).zip(cols) {
            w.f32s(*name, shape, col);
        }
        (n, cursor)
    }

    /// The buffer [`ReplayBuffer::write_tensors`] wrote into `r`, with the length, cursor,
    /// sizes and configured capacity of the sidecar `meta` (the file `sidecar`).
    ///
    /// # Errors
    /// A missing or misshapen column, a capacity that cannot be allocated, or columns that
    /// do not form a buffer.
    pub(crate) fn read_tensors(
        r: &TensorReader<'_>,
        meta: &CheckpointMeta,
        sidecar: &Path,
    ) -> Result<Self, CheckpointError> {
        let (n, o, a) = (meta.replay_len, meta.obs_dim, meta.act_dim);
        let shapes = [vec![n, o], vec![n, a], vec![n], vec![n, o], vec![n]];
        let mut cols = Vec::with_capacity(TENSORS.len());
        for (name, shape) in TENSORS.iter().zip(&shapes) {
            cols.push(r.f32s(name, shape)?);
        }
        let capacity = meta.config.train.buffer_size.max(n);
        Self::check_capacity(capacity, o, a, sidecar)?;
        let cols = [&cols[0][..], &cols[1], &cols[2], &cols[3], &cols[4]];
        Self::from_columns(capacity, o, a, cols, meta.replay_cursor).map_err(|e| {
            CheckpointError::Tensors {
                path: r.path().to_path_buf(),
                message: e.to_string(),
            }
        })
    }

    /// Whether a buffer of `rows` slots of `obs_dim` / `act_dim` can be allocated, probed
    /// before a sidecar's sizes are trusted (see [`check_capacity`]).
    ///
    /// # Errors
    /// [`CheckpointError::Meta`] on `sidecar`.
    pub(crate) fn check_capacity(
        rows: usize,
        obs_dim: usize,
        act_dim: usize,
        sidecar: &Path,
    ) -> Result<(), CheckpointError> {
        let row = (2 * obs_dim + act_dim + 2) * 4;
        check_capacity(rows, row, "replay buffer", sidecar)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn push(buf: &mut ReplayBuffer, k: f32) {
        buf.push(Transition {
            obs: &[k, k],
            action: &[k],
            reward: k,
            next_obs: &[k + 1.0, k + 1.0],
            terminated: (k as u32).is_multiple_of(2),
        })
        .unwrap();
    }

    #[test]
    fn ring_overwrites_oldest_and_keeps_order() {
        let mut buf = ReplayBuffer::new(3, 2, 1);
        for k in 0..5 {
            push(&mut buf, k as f32);
        }
        assert_eq!(buf.len(), 3);
        let rewards: Vec<f32> = (0..3).map(|i| buf.get(i).unwrap().reward).collect();
        assert_eq!(rewards, [2.0, 3.0, 4.0]);
        assert!(buf.get(0).unwrap().terminated && !buf.get(1).unwrap().terminated);
        let (cols, next) = buf.columns();
        let copy = ReplayBuffer::from_columns(3, 2, 1, cols, next).unwrap();
        assert_eq!(copy, buf);
        assert!(ReplayBuffer::from_columns(3, 2, 1, cols, 7).is_err());
    }

    /// The mixed rows come from the newest `window` slots also after the ring wrapped, the
    /// rest from the whole buffer; a fraction of 0 is exactly uniform sampling.
    #[test]
    fn a_recent_mix_draws_its_rows_from_the_newest_transitions() {
        let mut buf = ReplayBuffer::new(10, 2, 1);
        for k in 0..15 {
            push(&mut buf, k as f32); // slots hold 5..=14, the newest (14) in slot 4
        }
        let mix = RecentMix {
            fraction: 0.25,
            window: 3,
        };
        let mut batch = Batch::zeros(400, 2, 1);
        buf.sample_mixed_into(&mut batch, mix, &mut Rng::seed_from_u64(1))
            .unwrap();
        assert_eq!(mix.rows(400), 100);
        let (recent, rest) = batch.reward.split_at(100);
        assert!(
            recent.iter().all(|&r| (12.0..=14.0).contains(&r)),
            "{recent:?}"
        );
        for k in [12.0, 13.0, 14.0] {
            assert!(recent.contains(&k), "{k} never drawn from the window");
        }
        assert!(
            rest.iter().any(|&r| r < 12.0),
            "the other rows span the whole buffer"
        );
        for r in 0..400 {
            let k = batch.reward[r];
            assert_eq!(
                batch.obs[2 * r..2 * r + 2],
                [k, k],
                "rows stay whole transitions"
            );
            assert_eq!(batch.next_obs[2 * r], k + 1.0);
        }

        let none = RecentMix {
            fraction: 0.0,
            window: 3,
        };
        let mut uniform = Batch::zeros(64, 2, 1);
        let mut mixed = Batch::zeros(64, 2, 1);
        buf.sample_into(&mut uniform, &mut Rng::seed_from_u64(2))
            .unwrap();
        buf.sample_mixed_into(&mut mixed, none, &mut Rng::seed_from_u64(2))
            .unwrap();
        assert_eq!(uniform.reward, mixed.reward);
        assert!(!RecentMix {
            fraction: 1.5,
            window: 3
        }
        .is_valid());
        assert!(!RecentMix {
            fraction: 0.5,
            window: 0
        }
        .is_valid());
    }

    #[test]
    fn sampling_is_uniform_seeded_and_consistent() {
        let mut buf = ReplayBuffer::new(10, 2, 1);
        for k in 0..10 {
            push(&mut buf, k as f32);
        }
        let mut batch = Batch::zeros(2000, 2, 1);
        buf.sample_into(&mut batch, &mut Rng::seed_from_u64(4))
            .unwrap();
        let mut counts = [0usize; 10];
        for r in 0..batch.rows {
            let k = batch.reward[r];
            assert_eq!(batch.obs[2 * r], k);
            assert_eq!(batch.next_obs[2 * r], k + 1.0);
            counts[k as usize] += 1;
        }
        assert!(
            counts.iter().all(|&c| (150..250).contains(&c)),
            "{counts:?}"
        );
        let mut again = Batch::zeros(2000, 2, 1);
        buf.sample_into(&mut again, &mut Rng::seed_from_u64(4))
            .unwrap();
        assert_eq!(batch, again);
    }

    #[test]
    fn bad_transitions_are_rejected_without_change() {
        let mut buf = ReplayBuffer::new(4, 2, 1);
        let bad = Transition {
            obs: &[0.0],
            action: &[0.0],
            reward: 0.0,
            next_obs: &[0.0, 0.0],
            terminated: false,
        };
        assert!(matches!(
            buf.push(bad),
            Err(ReplayError::Length { field: "obs", .. })
        ));
        let nan = Transition {
            obs: &[0.0, f32::NAN],
            ..bad
        };
        assert_eq!(buf.push(nan), Err(ReplayError::NonFinite { field: "obs" }));
        assert!(buf.is_empty());
        let mut batch = Batch::zeros(1, 2, 1);
        assert_eq!(
            buf.sample_into(&mut batch, &mut Rng::seed_from_u64(0)),
            Err(ReplayError::Empty)
        );
    }

    #[test]
    fn storage_is_the_raw_transition_bytes() {
        let buf = ReplayBuffer::new(1000, 11, 3);
        let raw = 1000 * 4 * (11 + 3 + 1 + 11 + 1);
        assert_eq!(buf.storage_bytes(), raw);
    }
}
