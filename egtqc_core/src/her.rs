//! Hindsight Experience Replay (Andrychowicz et al., 2017) for goal-conditioned tasks.
//!
//! Each step of a goal-conditioned task (Gymnasium-Robotics Fetch style) carries an observation
//! `o`, the goal it achieved `ag` and the goal it was asked for `g`. When a transition is drawn,
//! its goal is replaced, with probability `k / (k + 1)` for `k = n_sampled_goal`, by a goal the
//! *same episode* actually achieved, and its reward is recomputed with a caller-supplied
//! `reward_fn(achieved_next, goal)`. The policy sees `concat(obs, goal)` and the critic target
//! `concat(next_obs, goal)`, so the [`Batch`] it fills has observation width
//! `obs_dim + goal_dim`.
//!
//! # Episodes and the ring
//!
//! Steps live in a ring of `capacity` slots, each tagged with its episode id, its index `t`
//! within the episode and (once the episode has ended) the episode length `T`. The slots always
//! form, in ring order from `head`,
//!
//! ```text
//! [ complete episodes (sampleable) … ][ the in-progress episode (not sampleable) ][ free ]
//! ```
//!
//! Like stable-baselines3's `HerReplayBuffer`, only complete episodes can be sampled: the
//! in-progress episode becomes sampleable the moment a step with `terminated || truncated` is
//! pushed. When a push needs a slot still held by the oldest complete episode, that **whole**
//! episode is evicted first, so a stored episode is always stored entirely and a relabelled goal
//! can never come from another episode, across the overwrite boundary included. An episode can
//! therefore be at most `capacity` steps long; a longer one is refused with
//! [`HerError::EpisodeTooLong`] (end it, or [`HerReplayBuffer::abandon_episode`]).
//!
//! # Goal strategies (as in stable-baselines3)
//!
//! For a drawn transition `t` of an episode of length `T` (0-based steps, step `t` going from
//! `o_t` to `o_{t+1}`), the relabelled goal is `next_achieved_goal[t']`, i.e. the goal achieved
//! at `o_{t'+1}`, with
//! - [`GoalStrategy::Future`]: `t'` uniform in `[t, T − 1]` (observations `t + 1 ..= T`);
//! - [`GoalStrategy::Final`]: `t' = T − 1`, the episode's last achieved goal;
//! - [`GoalStrategy::Episode`]: `t'` uniform in `[0, T − 1]`.
//!
//! Rewards of relabelled rows are `reward_fn(next_achieved_goal[t], goal)`; other rows keep the
//! stored reward and desired goal. `terminated` is always the stored flag.
//!
//! # Memory
//!
//! All columns are preallocated at construction (`vec![0.0; n]`, so pages become resident as
//! the ring fills). Per slot: `4 · (2·obs_dim + 3·goal_dim + act_dim + 2)` bytes of `f32`
//! columns (obs, next_obs; achieved, desired and next-achieved goal; action; reward and
//! terminated) plus 16 bytes of episode bookkeeping (`u64` episode id, `u32` index and `u32`
//! length); see [`HerReplayBuffer::storage_bytes`]. Fetch (`obs 25, goal 3, act 4`) at 10⁶
//! slots is 10⁶ · (4 · 69 + 16) B ≈ 292 MB.
//!
//! # In a checkpoint
//!
//! `replay.safetensors` holds the live rows in ring order from `head` as the tensors `her.*`
//! (`HerReplayBuffer::write_tensors`: F32 columns, U64 episode ids, U32 steps and lengths;
//! checkpoints written before stored those as F64 and still load), the bookkeeping in the
//! sidecar's [`HerMeta`], so goal-task runs resume and online learning continues on the
//! trained data.

use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::checkpoint::{
    check_capacity, CheckpointError, CheckpointMeta, HerMeta, TensorReader, TensorWriter,
};
use crate::rng::Rng;
use crate::tqc::Batch;

/// Rejected steps and impossible samples.
#[derive(Debug, Error, PartialEq)]
pub enum HerError {
    /// A slice of the wrong length (a step's column or the batch's).
    #[error("{field} has length {got}, expected {expected}")]
    Length {
        /// Which column.
        field: &'static str,
        /// Given length.
        got: usize,
        /// Expected length.
        expected: usize,
    },
    /// NaN or infinity in a step, or returned by the reward function.
    #[error("{field} contains a non-finite value")]
    NonFinite {
        /// Which column.
        field: &'static str,
    },
    /// Sampling before any episode is complete.
    #[error("no complete episode to sample from")]
    Empty,
    /// A snapshot whose bookkeeping does not describe a valid buffer.
    #[error("invalid HER snapshot: {0}")]
    Snapshot(String),
    /// The in-progress episode already fills the whole ring.
    #[error("episode would exceed the buffer capacity of {capacity} steps")]
    EpisodeTooLong {
        /// Ring capacity.
        capacity: usize,
    },
}

/// Which achieved goal replaces the desired one in a relabelled transition.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalStrategy {
    /// The goal achieved at a uniformly chosen later observation of the same episode.
    #[default]
    Future,
    /// The last goal the episode achieved.
    Final,
    /// The goal achieved at a uniformly chosen observation of the same episode.
    Episode,
}

/// HER settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HerConfig {
    /// How relabelled goals are chosen.
    #[serde(default)]
    pub strategy: GoalStrategy,
    /// Virtual transitions per real one: a drawn row is relabelled with probability
    /// `k / (k + 1)`; 0 disables relabelling.
    #[serde(default = "default_n_sampled_goal")]
    pub n_sampled_goal: usize,
}

fn default_n_sampled_goal() -> usize {
    4
}

impl Default for HerConfig {
    fn default() -> Self {
        Self {
            strategy: GoalStrategy::Future,
            n_sampled_goal: default_n_sampled_goal(),
        }
    }
}

impl HerConfig {
    /// Probability that a drawn row is relabelled: `1 − 1 / (1 + n_sampled_goal)`.
    pub fn relabel_probability(&self) -> f64 {
        1.0 - 1.0 / (1.0 + self.n_sampled_goal as f64)
    }
}

/// One environment step, borrowed.
#[derive(Clone, Copy, Debug)]
pub struct HerStep<'a> {
    /// o_t (without the goal).
    pub obs: &'a [f32],
    /// Goal achieved at o_t.
    pub achieved_goal: &'a [f32],
    /// Goal the episode was asked to reach.
    pub desired_goal: &'a [f32],
    /// a_t, squashed into [−1, 1].
    pub action: &'a [f32],
    /// r_t as the environment gave it (used for rows that are not relabelled).
    pub reward: f32,
    /// o_{t+1} (without the goal).
    pub next_obs: &'a [f32],
    /// Goal achieved at o_{t+1}.
    pub next_achieved_goal: &'a [f32],
    /// Whether o_{t+1} is terminal (kept as stored in every sample).
    pub terminated: bool,
    /// Whether the episode was cut off (time limit); the episode ends on
    /// `terminated || truncated`.
    pub truncated: bool,
}

/// The live part of a [`HerReplayBuffer`]: its bookkeeping and the rows of its stored steps in
/// ring order from `head` (complete episodes first, then the episode in progress). What a
/// checkpoint stores; [`HerReplayBuffer::from_snapshot`] puts every row back into the same
/// slot, so a resumed run samples exactly what the uninterrupted one would have.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HerSnapshot {
    /// Ring slot of the oldest stored step.
    pub head: usize,
    /// Steps of complete episodes.
    pub n_complete: usize,
    /// Complete episodes stored.
    pub n_episodes: usize,
    /// Steps of the episode in progress.
    pub cur_len: usize,
    /// Id of the episode in progress.
    pub cur_id: u64,
    /// o_t per row (without the goal).
    pub obs: Vec<f32>,
    /// Goal achieved at o_t per row.
    pub achieved_goal: Vec<f32>,
    /// The episode's desired goal per row.
    pub desired_goal: Vec<f32>,
    /// Action per row, in [−1, 1].
    pub action: Vec<f32>,
    /// Stored reward per row.
    pub reward: Vec<f32>,
    /// o_{t+1} per row.
    pub next_obs: Vec<f32>,
    /// Goal achieved at o_{t+1} per row.
    pub next_achieved_goal: Vec<f32>,
    /// 1.0 where the step terminated the episode.
    pub terminated: Vec<f32>,
    /// Episode id per row.
    pub ep_id: Vec<u64>,
    /// Step index within its episode per row.
    pub ep_t: Vec<u32>,
    /// Length of the row's episode, as the buffer tracks it.
    pub ep_len: Vec<u32>,
}

impl HerSnapshot {
    /// Rows stored (complete-episode steps plus in-progress steps).
    pub fn rows(&self) -> usize {
        self.n_complete + self.cur_len
    }
}

/// A ring buffer of goal-conditioned steps that relabels goals within whole episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct HerReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    goal_dim: usize,
    act_dim: usize,
    config: HerConfig,
    /// Slot of the oldest complete episode's first step.
    head: usize,
    /// Steps in complete episodes (slots `head .. head + n_complete`, ring order).
    n_complete: usize,
    /// Complete episodes stored.
    n_episodes: usize,
    /// Steps of the in-progress episode (the slots right after the complete ones).
    cur_len: usize,
    /// Id of the in-progress episode; ids count up from 0.
    cur_id: u64,
    obs: Vec<f32>,
    achieved_goal: Vec<f32>,
    desired_goal: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    next_achieved_goal: Vec<f32>,
    terminated: Vec<f32>,
    ep_id: Vec<u64>,
    /// Index of the step within its episode.
    ep_t: Vec<u32>,
    /// Length of the step's episode; 0 while that episode is in progress.
    ep_len: Vec<u32>,
}

impl HerReplayBuffer {
    /// An empty buffer for `capacity` steps.
    ///
    /// # Panics
    /// `capacity` is 0 or does not fit in a `u32`.
    pub fn new(
        capacity: usize,
        obs_dim: usize,
        goal_dim: usize,
        act_dim: usize,
        config: HerConfig,
    ) -> Self {
        assert!(capacity > 0, "replay capacity must be positive");
        assert!(
            u32::try_from(capacity).is_ok(),
            "replay capacity must fit in a u32"
        );
        Self {
            capacity,
            obs_dim,
            goal_dim,
            act_dim,
            config,
            head: 0,
            n_complete: 0,
            n_episodes: 0,
            cur_len: 0,
            cur_id: 0,
            obs: vec![0.0; capacity * obs_dim],
            achieved_goal: vec![0.0; capacity * goal_dim],
            desired_goal: vec![0.0; capacity * goal_dim],
            action: vec![0.0; capacity * act_dim],
            reward: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            next_achieved_goal: vec![0.0; capacity * goal_dim],
            terminated: vec![0.0; capacity],
            ep_id: vec![0; capacity],
            ep_t: vec![0; capacity],
            ep_len: vec![0; capacity],
        }
    }

    /// Sampleable steps (those of complete episodes).
    pub fn len(&self) -> usize {
        self.n_complete
    }

    /// Whether nothing can be sampled yet.
    pub fn is_empty(&self) -> bool {
        self.n_complete == 0
    }

    /// Complete episodes stored.
    pub fn episodes(&self) -> usize {
        self.n_episodes
    }

    /// Steps of the in-progress episode (stored, not yet sampleable).
    pub fn in_progress_len(&self) -> usize {
        self.cur_len
    }

    /// Maximum stored steps.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Dimensions `(obs_dim, goal_dim, act_dim)`.
    pub fn dims(&self) -> (usize, usize, usize) {
        (self.obs_dim, self.goal_dim, self.act_dim)
    }

    /// `(obs_dim + goal_dim, act_dim)`: the dimensions to build the [`Batch`] with.
    pub fn batch_dims(&self) -> (usize, usize) {
        (self.obs_dim + self.goal_dim, self.act_dim)
    }

    /// The relabelling settings.
    pub fn config(&self) -> HerConfig {
        self.config
    }

    /// Bytes of storage: the `f32` columns plus 16 bytes of episode bookkeeping per slot.
    pub fn storage_bytes(&self) -> usize {
        let floats = self.obs.len()
            + self.achieved_goal.len()
            + self.desired_goal.len()
            + self.action.len()
            + self.reward.len()
            + self.next_obs.len()
            + self.next_achieved_goal.len()
            + self.terminated.len();
        4 * floats + 8 * self.ep_id.len() + 4 * (self.ep_t.len() + self.ep_len.len())
    }

    /// The live rows and bookkeeping, for checkpoints.
    pub fn snapshot(&self) -> HerSnapshot {
        let (o, g, a) = (self.obs_dim, self.goal_dim, self.act_dim);
        let rows = self.n_complete + self.cur_len;
        let slots: Vec<usize> = (0..rows).map(|k| (self.head + k) % self.capacity).collect();
        let gather = |col: &[f32], w: usize| -> Vec<f32> {
            slots
                .iter()
                .flat_map(|&i| col[i * w..(i + 1) * w].iter().copied())
                .collect()
        };
        HerSnapshot {
            head: self.head,
            n_complete: self.n_complete,
            n_episodes: self.n_episodes,
            cur_len: self.cur_len,
            cur_id: self.cur_id,
            obs: gather(&self.obs, o),
            achieved_goal: gather(&self.achieved_goal, g),
            desired_goal: gather(&self.desired_goal, g),
            action: gather(&self.action, a),
            reward: gather(&self.reward, 1),
            next_obs: gather(&self.next_obs, o),
            next_achieved_goal: gather(&self.next_achieved_goal, g),
            terminated: gather(&self.terminated, 1),
            ep_id: slots.iter().map(|&i| self.ep_id[i]).collect(),
            ep_t: slots.iter().map(|&i| self.ep_t[i]).collect(),
            ep_len: slots.iter().map(|&i| self.ep_len[i]).collect(),
        }
    }

    /// Rebuilds a buffer from [`HerReplayBuffer::snapshot`].
    ///
    /// # Errors
    /// [`HerError::Snapshot`] when the bookkeeping does not fit the capacity or the columns,
    /// [`HerError::NonFinite`] for NaN or infinite values.
    pub fn from_snapshot(
        capacity: usize,
        obs_dim: usize,
        goal_dim: usize,
        act_dim: usize,
        config: HerConfig,
        snap: &HerSnapshot,
    ) -> Result<Self, HerError> {
        let rows = snap.rows();
        let bad = |m: String| Err(HerError::Snapshot(m));
        if capacity == 0 || rows > capacity || (rows > 0 && snap.head >= capacity) {
            return bad(format!(
                "{rows} rows from slot {} do not fit {capacity} slots",
                snap.head
            ));
        }
        let (o, g, a) = (obs_dim, goal_dim, act_dim);
        let columns: [(&'static str, &[f32], usize); 8] = [
            ("obs", &snap.obs, o),
            ("achieved_goal", &snap.achieved_goal, g),
            ("desired_goal", &snap.desired_goal, g),
            ("action", &snap.action, a),
            ("reward", &snap.reward, 1),
            ("next_obs", &snap.next_obs, o),
            ("next_achieved_goal", &snap.next_achieved_goal, g),
            ("terminated", &snap.terminated, 1),
        ];
        for (field, col, w) in columns {
            if col.len() != rows * w {
                return Err(HerError::Length {
                    field,
                    got: col.len(),
                    expected: rows * w,
                });
            }
            if col.iter().any(|x| !x.is_finite()) {
                return Err(HerError::NonFinite { field });
            }
        }
        if snap.ep_id.len() != rows || snap.ep_t.len() != rows || snap.ep_len.len() != rows {
            return bad("episode bookkeeping columns do not have one entry per row".into());
        }
        let complete_lengths_ok = snap.ep_len[..snap.n_complete].iter().all(|&l| l > 0)
            && snap.ep_len[snap.n_complete..].iter().all(|&l| l == 0);
        if !complete_lengths_ok || (snap.n_episodes == 0) != (snap.n_complete == 0) {
            return bad("episode lengths do not match the complete/in-progress split".into());
        }
        let mut buf = Self::new(capacity, o, g, a, config);
        for k in 0..rows {
            let i = (snap.head + k) % capacity;
            let put = |dst: &mut [f32], src: &[f32], w: usize| {
                dst[i * w..(i + 1) * w].copy_from_slice(&src[k * w..(k + 1) * w]);
            };
            put(&mut buf.obs, &snap.obs, o);
            put(&mut buf.achieved_goal, &snap.achieved_goal, g);
            put(&mut buf.desired_goal, &snap.desired_goal, g);
            put(&mut buf.action, &snap.action, a);
            put(&mut buf.reward, &snap.reward, 1);
            put(&mut buf.next_obs, &snap.next_obs, o);
            put(&mut buf.next_achieved_goal, &snap.next_achieved_goal, g);
            put(&mut buf.terminated, &snap.terminated, 1);
            buf.ep_id[i] = snap.ep_id[k];
            buf.ep_t[i] = snap.ep_t[k];
            buf.ep_len[i] = snap.ep_len[k];
        }
        buf.head = if rows == 0 { 0 } else { snap.head };
        buf.n_complete = snap.n_complete;
        buf.n_episodes = snap.n_episodes;
        buf.cur_len = snap.cur_len;
        buf.cur_id = snap.cur_id;
        Ok(buf)
    }

    /// Drops the in-progress episode's steps (for instance after an environment reset that
    /// was not reported through `terminated`/`truncated`).
    pub fn abandon_episode(&mut self) {
        if self.cur_len > 0 {
            self.cur_len = 0;
            self.cur_id += 1;
        }
    }

    /// Appends a step to the in-progress episode; the episode becomes sampleable when the step
    /// has `terminated || truncated`. When the ring is full, the oldest complete episode is
    /// evicted as a whole first.
    ///
    /// # Errors
    /// Wrong lengths, non-finite values, or an episode longer than the capacity; the buffer is
    /// then unchanged.
    pub fn push(&mut self, s: HerStep<'_>) -> Result<(), HerError> {
        let (o, g, a) = (self.obs_dim, self.goal_dim, self.act_dim);
        for (field, v, expected) in [
            ("obs", s.obs, o),
            ("achieved_goal", s.achieved_goal, g),
            ("desired_goal", s.desired_goal, g),
            ("action", s.action, a),
            ("next_obs", s.next_obs, o),
            ("next_achieved_goal", s.next_achieved_goal, g),
        ] {
            if v.len() != expected {
                return Err(HerError::Length {
                    field,
                    got: v.len(),
                    expected,
                });
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(HerError::NonFinite { field });
            }
        }
        if !s.reward.is_finite() {
            return Err(HerError::NonFinite { field: "reward" });
        }
        if self.cur_len == self.capacity {
            return Err(HerError::EpisodeTooLong {
                capacity: self.capacity,
            });
        }
        if self.n_complete + self.cur_len == self.capacity {
            // The next slot is the oldest complete episode's first: evict that whole episode.
            let evicted = self.ep_len[self.head] as usize;
            debug_assert!(evicted > 0 && evicted <= self.n_complete);
            self.head = (self.head + evicted) % self.capacity;
            self.n_complete -= evicted;
            self.n_episodes -= 1;
        }
        let i = (self.head + self.n_complete + self.cur_len) % self.capacity;
        self.obs[i * o..(i + 1) * o].copy_from_slice(s.obs);
        self.achieved_goal[i * g..(i + 1) * g].copy_from_slice(s.achieved_goal);
        self.desired_goal[i * g..(i + 1) * g].copy_from_slice(s.desired_goal);
        self.action[i * a..(i + 1) * a].copy_from_slice(s.action);
        self.reward[i] = s.reward;
        self.next_obs[i * o..(i + 1) * o].copy_from_slice(s.next_obs);
        self.next_achieved_goal[i * g..(i + 1) * g].copy_from_slice(s.next_achieved_goal);
        self.terminated[i] = if s.terminated { 1.0 } else { 0.0 };
        self.ep_id[i] = self.cur_id;
        self.ep_t[i] = self.cur_len as u32;
        self.ep_len[i] = 0;
        self.cur_len += 1;
        if s.terminated || s.truncated {
            let start = (self.head + self.n_complete) % self.capacity;
            for k in 0..self.cur_len {
                self.ep_len[(start + k) % self.capacity] = self.cur_len as u32;
            }
            self.n_complete += self.cur_len;
            self.n_episodes += 1;
            self.cur_len = 0;
            self.cur_id += 1;
        }
        Ok(())
    }

    /// Fills `batch` (its `rows` decide how many) with transitions drawn uniformly from the
    /// complete episodes, each relabelled with probability
    /// [`HerConfig::relabel_probability`]. Rows are `concat(obs, goal)`, the action, the reward
    /// (`reward_fn(next_achieved_goal, goal)` for relabelled rows, the stored one otherwise),
    /// `concat(next_obs, goal)` and the stored `terminated`. Returns how many rows were
    /// relabelled.
    ///
    /// # Errors
    /// [`HerError::Empty`] before any episode is complete, [`HerError::Length`] for a batch
    /// not shaped by [`HerReplayBuffer::batch_dims`], and [`HerError::NonFinite`] when
    /// `reward_fn` returns NaN or infinity (the batch is then partly written).
    pub fn sample_into(
        &self,
        batch: &mut Batch,
        reward_fn: &dyn Fn(&[f32], &[f32]) -> f32,
        rng: &mut Rng,
    ) -> Result<usize, HerError> {
        let (o, g, a) = (self.obs_dim, self.goal_dim, self.act_dim);
        let w = o + g;
        let rows = batch.rows;
        for (field, got, expected) in [
            ("batch.obs", batch.obs.len(), rows * w),
            ("batch.action", batch.action.len(), rows * a),
            ("batch.reward", batch.reward.len(), rows),
            ("batch.next_obs", batch.next_obs.len(), rows * w),
            ("batch.terminated", batch.terminated.len(), rows),
        ] {
            if got != expected {
                return Err(HerError::Length {
                    field,
                    got,
                    expected,
                });
            }
        }
        if self.n_complete == 0 {
            return Err(HerError::Empty);
        }
        let cap = self.capacity;
        let p = self.config.relabel_probability();
        let mut relabelled = 0;
        for r in 0..rows {
            let i = (self.head + rng.below(self.n_complete as u64) as usize) % cap;
            let (goal, reward) = if self.config.n_sampled_goal > 0 && rng.uniform() < p {
                let t = self.ep_t[i] as usize;
                let len = self.ep_len[i] as usize;
                let t_goal = match self.config.strategy {
                    GoalStrategy::Future => t + rng.below((len - t) as u64) as usize,
                    GoalStrategy::Final => len - 1,
                    GoalStrategy::Episode => rng.below(len as u64) as usize,
                };
                let j = (i + cap - t + t_goal) % cap;
                let goal = &self.next_achieved_goal[j * g..(j + 1) * g];
                let reward = reward_fn(&self.next_achieved_goal[i * g..(i + 1) * g], goal);
                if !reward.is_finite() {
                    return Err(HerError::NonFinite { field: "reward_fn" });
                }
                relabelled += 1;
                (goal, reward)
            } else {
                (&self.desired_goal[i * g..(i + 1) * g], self.reward[i])
            };
            let row = &mut batch.obs[r * w..(r + 1) * w];
            row[..o].copy_from_slice(&self.obs[i * o..(i + 1) * o]);
            row[o..].copy_from_slice(goal);
            let row = &mut batch.next_obs[r * w..(r + 1) * w];
            row[..o].copy_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            row[o..].copy_from_slice(goal);
            batch.action[r * a..(r + 1) * a].copy_from_slice(&self.action[i * a..(i + 1) * a]);
            batch.reward[r] = reward;
            batch.terminated[r] = self.terminated[i];
        }
        Ok(relabelled)
    }
}

/// How many values a row of a hindsight column holds.
#[derive(Clone, Copy, Debug)]
enum Width {
    Obs,
    Goal,
    Action,
    One,
}

impl Width {
    /// The column's tensor shape for `rows` rows of a buffer with `(obs, goal, action)` sizes.
    fn shape(self, rows: usize, (o, g, a): (usize, usize, usize)) -> Vec<usize> {
        match self {
            Width::Obs => vec![rows, o],
            Width::Goal => vec![rows, g],
            Width::Action => vec![rows, a],
            Width::One => vec![rows],
        }
    }
}

/// One column of a [`HerSnapshot`], by element type.
enum Column<'a> {
    F32(&'a mut Vec<f32>),
    U64(&'a mut Vec<u64>),
    U32(&'a mut Vec<u32>),
}

/// A hindsight column: tensor name, row width, and the snapshot field it holds.
type HerColumn = (&'static str, Width, fn(&mut HerSnapshot) -> Column<'_>);

/// The tensors of a saved hindsight buffer, in file order. Saving and loading both walk this
/// table; each tensor has its field's element type (F32, U64 episode ids, U32 steps and
/// lengths).
const HER_COLUMNS: [HerColumn; 11] = [
    ("her.obs", Width::Obs, |s| Column::F32(&mut s.obs)),
    ("her.achieved_goal", Width::Goal, |s| {
        Column::F32(&mut s.achieved_goal)
    }),
    ("her.desired_goal", Width::Goal, |s| {
        Column::F32(&mut s.desired_goal)
    }),
    ("her.action", Width::Action, |s| Column::F32(&mut s.action)),
    ("her.reward", Width::One, |s| Column::F32(&mut s.reward)),
    ("her.next_obs", Width::Obs, |s| Column::F32(&mut s.next_obs)),
    ("her.next_achieved_goal", Width::Goal, |s| {
        Column::F32(&mut s.next_achieved_goal)
    }),
    ("her.terminated", Width::One, |s| {
        Column::F32(&mut s.terminated)
    }),
    ("her.episode_id", Width::One, |s| Column::U64(&mut s.ep_id)),
    ("her.episode_step", Width::One, |s| Column::U32(&mut s.ep_t)),
    ("her.episode_length", Width::One, |s| {
        Column::U32(&mut s.ep_len)
    }),
];

/// The hindsight buffer's part of a checkpoint (see the module doc).
impl HerReplayBuffer {
    /// Adds the live rows to `w` ([`HER_COLUMNS`]); returns the bookkeeping the sidecar
    /// records.
    pub(crate) fn write_tensors(&self, w: &mut TensorWriter) -> HerMeta {
        let mut snap = self.snapshot();
        let (rows, dims) = (snap.rows(), self.dims());
        for &(name, width, field) in &HER_COLUMNS {
            let shape = width.shape(rows, dims);
            match field(&mut snap) {
                Column::F32(v) => w.f32s(name, shape, v),
                Column::U64(v) => w.u64s(name, shape, v),
                Column::U32(v) => w.u32s(name, shape, v),
            }
        }
        HerMeta {
            obs_dim: dims.0,
            goal_dim: dims.1,
            head: snap.head,
            n_complete: snap.n_complete,
            n_episodes: snap.n_episodes,
            cur_len: snap.cur_len,
            cur_id: snap.cur_id,
        }
    }

    /// The buffer [`HerReplayBuffer::write_tensors`] wrote into `r`, with the bookkeeping `h`
    /// and the action size, capacity and relabelling of the sidecar `meta` (the file
    /// `sidecar`).
    ///
    /// # Errors
    /// Step counts that overflow or cannot be allocated, a missing or misshapen column, or
    /// rows that do not form a buffer.
    pub(crate) fn read_tensors(
        r: &TensorReader<'_>,
        meta: &CheckpointMeta,
        h: &HerMeta,
        sidecar: &Path,
    ) -> Result<Self, CheckpointError> {
        let n = h
            .n_complete
            .checked_add(h.cur_len)
            .ok_or_else(|| CheckpointError::Meta {
                path: sidecar.to_path_buf(),
                message: "the hindsight step counts overflow".into(),
            })?;
        let dims = (h.obs_dim, h.goal_dim, meta.act_dim);
        let mut snap = HerSnapshot {
            head: h.head,
            n_complete: h.n_complete,
            n_episodes: h.n_episodes,
            cur_len: h.cur_len,
            cur_id: h.cur_id,
            ..HerSnapshot::default()
        };
        for &(name, width, field) in &HER_COLUMNS {
            match field(&mut snap) {
                Column::F32(v) => *v = r.f32s(name, &width.shape(n, dims))?,
                Column::U64(v) => *v = r.u64s(name, n)?,
                Column::U32(v) => *v = r.u32s(name, n)?,
            }
        }
        let capacity = meta.config.train.buffer_size.max(n);
        let config = meta.config.train.her.unwrap_or_default();
        let (o, g, a) = dims;
        let row = [o, o, g, g, g, a, 2]
            .iter()
            .try_fold(16usize, |b, &f| b.checked_add(f.checked_mul(4)?));
        let row = row.unwrap_or(usize::MAX);
        check_capacity(capacity, row, "replay buffer", sidecar)?;
        Self::from_snapshot(capacity, o, g, a, config, &snap).map_err(|e| {
            CheckpointError::Tensors {
                path: r.path().to_path_buf(),
                message: e.to_string(),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Marks a desired goal, so rows that were not relabelled are recognisable.
    const DESIRED: f32 = 1000.0;

    /// Reward of the stored (not relabelled) transitions.
    const STORED_REWARD: f32 = 7.0;

    /// Fetch-style sparse reward: −1 unless within 0.05 of the goal.
    fn sparse(achieved: &[f32], desired: &[f32]) -> f32 {
        let d2: f32 = achieved
            .iter()
            .zip(desired)
            .map(|(x, y)| (x - y) * (x - y))
            .sum();
        -f32::from(d2.sqrt() > 0.05)
    }

    /// Pushes episode `e` of `len` steps. Step `t`: obs `[e, t]`, achieved goal `[e, t − 1]`,
    /// next achieved goal `[e, t]`, desired goal `[e, DESIRED]`, action `[t]`,
    /// next obs `[e, t + 1]`; terminated on the last step iff `e` is even, truncated otherwise.
    fn push_episode(buf: &mut HerReplayBuffer, e: usize, len: usize) {
        let e = e as f32;
        for t in 0..len {
            let tf = t as f32;
            let last = t + 1 == len;
            buf.push(HerStep {
                obs: &[e, tf],
                achieved_goal: &[e, tf - 1.0],
                desired_goal: &[e, DESIRED],
                action: &[tf],
                reward: STORED_REWARD,
                next_obs: &[e, tf + 1.0],
                next_achieved_goal: &[e, tf],
                terminated: last && (e as u32).is_multiple_of(2),
                truncated: last && !(e as u32).is_multiple_of(2),
            })
            .unwrap();
        }
    }

    fn buffer(capacity: usize, strategy: GoalStrategy) -> HerReplayBuffer {
        HerReplayBuffer::new(
            capacity,
            2,
            2,
            1,
            HerConfig {
                strategy,
                n_sampled_goal: 4,
            },
        )
    }

    fn sample(buf: &HerReplayBuffer, rows: usize, seed: u64) -> (Batch, usize) {
        let (w, a) = buf.batch_dims();
        let mut batch = Batch::zeros(rows, w, a);
        let n = buf
            .sample_into(&mut batch, &sparse, &mut Rng::seed_from_u64(seed))
            .unwrap();
        (batch, n)
    }

    /// One decoded row: (episode, t, goal episode, goal step or None when not relabelled).
    fn decode(batch: &Batch, r: usize) -> (f32, f32, f32, Option<f32>) {
        let row = &batch.obs[4 * r..4 * r + 4];
        let next = &batch.next_obs[4 * r..4 * r + 4];
        assert_eq!(next[0], row[0], "next_obs belongs to the same episode");
        assert_eq!(next[1], row[1] + 1.0, "next_obs is the step's successor");
        assert_eq!(
            &next[2..],
            &row[2..],
            "obs and next_obs carry the same goal"
        );
        assert_eq!(batch.action[r], row[1], "action belongs to the step");
        let goal_step = (row[3] != DESIRED).then_some(row[3]);
        (row[0], row[1], row[2], goal_step)
    }

    /// Checks every row against the episode lengths (`lens[e]`) and returns the relabelled
    /// rows' (t, goal step, episode length).
    fn check_rows(batch: &Batch, lens: &[usize]) -> Vec<(usize, usize, usize)> {
        let mut out = Vec::new();
        for r in 0..batch.rows {
            let (e, t, ge, goal_step) = decode(batch, r);
            let len = lens[e as usize];
            assert_eq!(ge, e, "goal from another episode in row {r}");
            assert!((t as usize) < len);
            let last = t as usize + 1 == len;
            let terminated = last && (e as u32).is_multiple_of(2);
            assert_eq!(batch.terminated[r], f32::from(terminated), "stored flag");
            match goal_step {
                None => assert_eq!(batch.reward[r], STORED_REWARD),
                Some(tg) => {
                    assert!(tg >= 0.0 && (tg as usize) < len, "goal outside episode");
                    // The step's next achieved goal is [e, t]; the goal is [e, tg].
                    let expected = sparse(&[e, t], &[e, tg]);
                    assert_eq!(batch.reward[r], expected, "recomputed reward");
                    assert_eq!(expected, if tg == t { 0.0 } else { -1.0 });
                    out.push((t as usize, tg as usize, len));
                }
            }
        }
        out
    }

    #[test]
    fn future_goals_are_later_steps_of_the_same_episode() {
        let mut buf = buffer(1000, GoalStrategy::Future);
        let lens = [5, 1, 9, 3, 12, 7];
        for (e, &len) in lens.iter().enumerate() {
            push_episode(&mut buf, e, len);
        }
        assert_eq!(buf.len(), lens.iter().sum::<usize>());
        assert_eq!(buf.episodes(), lens.len());
        let (batch, n) = sample(&buf, 20_000, 1);
        let rows = check_rows(&batch, &lens);
        assert_eq!(rows.len(), n);
        assert!(
            rows.iter().all(|&(t, tg, _)| tg >= t),
            "future goal before t"
        );
        // The whole range [t, T − 1] is used, both ends included.
        assert!(rows.iter().any(|&(t, tg, len)| tg == t && len - t > 1));
        assert!(rows.iter().any(|&(t, tg, len)| tg == len - 1 && tg > t));
        // Relabel fraction k/(k+1) = 0.8: binomial sd is 0.0028 at 20 000 rows; allow ~5 sd.
        let frac = n as f64 / batch.rows as f64;
        assert!((frac - 0.8).abs() < 0.015, "relabel fraction {frac}");
        // Goals are uniform over [t, T − 1]: for t = 0 of the 12-step episode, mean tg ≈ 5.5.
        let first: Vec<usize> = rows
            .iter()
            .filter(|&&(t, _, len)| t == 0 && len == 12)
            .map(|&(_, tg, _)| tg)
            .collect();
        let mean = first.iter().sum::<usize>() as f64 / first.len() as f64;
        assert!(first.len() > 100 && (mean - 5.5).abs() < 1.0, "{mean}");
    }

    #[test]
    fn final_and_episode_strategies() {
        let lens = [4, 6, 2];
        let mut fin = buffer(100, GoalStrategy::Final);
        let mut epi = buffer(100, GoalStrategy::Episode);
        for (e, &len) in lens.iter().enumerate() {
            push_episode(&mut fin, e, len);
            push_episode(&mut epi, e, len);
        }
        let (batch, n) = sample(&fin, 5000, 2);
        let rows = check_rows(&batch, &lens);
        assert!(n > 3500);
        assert!(rows.iter().all(|&(_, tg, len)| tg == len - 1), "not final");
        let (batch, _) = sample(&epi, 5000, 3);
        let rows = check_rows(&batch, &lens);
        assert!(
            rows.iter().any(|&(t, tg, _)| tg < t),
            "episode never looks back"
        );
        assert!(rows.iter().any(|&(t, tg, _)| tg > t));
    }

    #[test]
    fn in_progress_episode_is_not_sampled() {
        let mut buf = buffer(100, GoalStrategy::Future);
        let (w, a) = buf.batch_dims();
        let mut batch = Batch::zeros(8, w, a);
        let mut rng = Rng::seed_from_u64(0);
        push_episode(&mut buf, 0, 3);
        // Episode 1: two steps, no end flag yet.
        for t in 0..2 {
            let tf = t as f32;
            buf.push(HerStep {
                obs: &[1.0, tf],
                achieved_goal: &[1.0, tf - 1.0],
                desired_goal: &[1.0, DESIRED],
                action: &[tf],
                reward: STORED_REWARD,
                next_obs: &[1.0, tf + 1.0],
                next_achieved_goal: &[1.0, tf],
                terminated: false,
                truncated: false,
            })
            .unwrap();
        }
        assert_eq!(
            (buf.len(), buf.in_progress_len(), buf.episodes()),
            (3, 2, 1)
        );
        for _ in 0..50 {
            buf.sample_into(&mut batch, &sparse, &mut rng).unwrap();
            assert!((0..8).all(|r| batch.obs[4 * r] == 0.0 && batch.obs[4 * r + 2] == 0.0));
        }
        buf.abandon_episode();
        assert_eq!((buf.len(), buf.in_progress_len()), (3, 0));
    }

    #[test]
    fn ring_overwrite_evicts_whole_episodes() {
        let cap = 17;
        let mut buf = buffer(cap, GoalStrategy::Episode);
        let mut lens = Vec::new();
        let mut rng = Rng::seed_from_u64(9);
        for e in 0..200 {
            let len = 1 + rng.below(8) as usize;
            lens.push(len);
            push_episode(&mut buf, e, len);
            // Stored episodes are the newest ones that fit, each stored entirely.
            let mut expect = 0;
            let mut n_eps = 0;
            for &l in lens.iter().rev() {
                if expect + l > cap {
                    break;
                }
                expect += l;
                n_eps += 1;
            }
            // Eviction happens lazily (only when a slot is needed): the stored episodes are
            // a suffix of those pushed, the newest included, never more than the ring holds.
            let kept: usize = lens.iter().rev().take(buf.episodes()).sum();
            assert!(buf.episodes() >= 1 && buf.episodes() <= n_eps);
            assert_eq!(buf.len(), kept);
            assert!(kept <= cap && kept <= expect);
            // Internal invariant: every sampleable slot belongs to a complete episode whose
            // steps sit contiguously from its start, with one id.
            for k in 0..buf.len() {
                let i = (buf.head + k) % cap;
                let (t, l) = (buf.ep_t[i] as usize, buf.ep_len[i] as usize);
                assert!(t < l);
                let start = (i + cap - t) % cap;
                for s in 0..l {
                    let j = (start + s) % cap;
                    assert_eq!(buf.ep_id[j], buf.ep_id[i]);
                    assert_eq!(buf.ep_t[j] as usize, s);
                }
            }
            let (batch, _) = sample(&buf, 300, e as u64);
            let first_kept = e + 1 - buf.episodes();
            for r in 0..batch.rows {
                assert!(
                    batch.obs[4 * r] as usize >= first_kept,
                    "evicted episode sampled"
                );
            }
            check_rows(&batch, &lens);
        }
    }

    #[test]
    fn seeded_sampling_is_deterministic() {
        let mut buf = buffer(64, GoalStrategy::Future);
        for e in 0..20 {
            push_episode(&mut buf, e, 3 + e % 5);
        }
        let (a, na) = sample(&buf, 256, 42);
        let (b, nb) = sample(&buf, 256, 42);
        let (c, _) = sample(&buf, 256, 43);
        assert_eq!((a.clone(), na), (b, nb));
        assert_ne!(a, c);
    }

    #[test]
    fn no_relabelling_when_k_is_zero() {
        let mut buf = HerReplayBuffer::new(
            50,
            2,
            2,
            1,
            HerConfig {
                strategy: GoalStrategy::Future,
                n_sampled_goal: 0,
            },
        );
        push_episode(&mut buf, 0, 10);
        let (batch, n) = sample(&buf, 500, 5);
        assert_eq!(n, 0);
        assert!(check_rows(&batch, &[10]).is_empty());
    }

    #[test]
    fn bad_input_is_rejected_without_change() {
        let mut buf = buffer(3, GoalStrategy::Future);
        let good = HerStep {
            obs: &[0.0, 0.0],
            achieved_goal: &[0.0, 0.0],
            desired_goal: &[0.0, 0.0],
            action: &[0.0],
            reward: 0.0,
            next_obs: &[0.0, 0.0],
            next_achieved_goal: &[0.0, 0.0],
            terminated: false,
            truncated: true,
        };
        let short = HerStep {
            desired_goal: &[0.0],
            ..good
        };
        assert_eq!(
            buf.push(short),
            Err(HerError::Length {
                field: "desired_goal",
                got: 1,
                expected: 2
            })
        );
        let nan = HerStep {
            next_achieved_goal: &[0.0, f32::NAN],
            ..good
        };
        assert_eq!(
            buf.push(nan),
            Err(HerError::NonFinite {
                field: "next_achieved_goal"
            })
        );
        let inf = HerStep {
            reward: f32::INFINITY,
            ..good
        };
        assert_eq!(buf.push(inf), Err(HerError::NonFinite { field: "reward" }));
        let pristine = buffer(3, GoalStrategy::Future);
        assert_eq!(buf, pristine);

        let mut batch = Batch::zeros(2, 4, 1);
        let mut rng = Rng::seed_from_u64(0);
        assert_eq!(
            buf.sample_into(&mut batch, &sparse, &mut rng),
            Err(HerError::Empty)
        );
        buf.push(good).unwrap();
        let mut narrow = Batch::zeros(2, 2, 1);
        assert!(matches!(
            buf.sample_into(&mut narrow, &sparse, &mut rng),
            Err(HerError::Length {
                field: "batch.obs",
                ..
            })
        ));
        let nan_reward = |_: &[f32], _: &[f32]| f32::NAN;
        let mut always = buffer(3, GoalStrategy::Final);
        always.config.n_sampled_goal = usize::MAX;
        always.push(good).unwrap();
        assert_eq!(
            always.sample_into(&mut batch, &nan_reward, &mut rng),
            Err(HerError::NonFinite { field: "reward_fn" })
        );

        // An episode may not outgrow the ring.
        let open = HerStep {
            truncated: false,
            ..good
        };
        let mut small = buffer(2, GoalStrategy::Future);
        small.push(open).unwrap();
        small.push(open).unwrap();
        let before = small.clone();
        assert_eq!(
            small.push(open),
            Err(HerError::EpisodeTooLong { capacity: 2 })
        );
        assert_eq!(small, before);
    }

    #[test]
    fn config_serde_and_storage_bytes() {
        let cfg: HerConfig = toml::from_str("").unwrap();
        assert_eq!(cfg, HerConfig::default());
        assert_eq!(cfg.strategy, GoalStrategy::Future);
        assert!((cfg.relabel_probability() - 0.8).abs() < 1e-12);
        let cfg: HerConfig = toml::from_str("strategy = \"final\"\nn_sampled_goal = 2").unwrap();
        assert_eq!(cfg.strategy, GoalStrategy::Final);
        assert!(toml::from_str::<HerConfig>("strategy = \"bogus\"").is_err());
        let json = serde_json::to_string(&HerConfig::default()).unwrap();
        assert_eq!(json, r#"{"strategy":"future","n_sampled_goal":4}"#);

        let buf = HerReplayBuffer::new(1000, 25, 3, 4, HerConfig::default());
        assert_eq!(
            buf.storage_bytes(),
            1000 * (4 * (2 * 25 + 3 * 3 + 4 + 2) + 16)
        );
    }
}
