//! The learner thread's loop: it owns the [`Learner`], the replay memory and the seeded
//! random draws, takes events and orders off the channel in the order they were sent,
//! follows the [`Budget`] for what to run, and posts its numbers and snapshots on the
//! [`Board`].
//!
//! One turn: wait for a message if there is nothing to run (else take what has arrived),
//! store every message that has arrived (storing is cheap, and an event left in the queue
//! holds a slot the serving side may need), run at most one update, post the numbers,
//! answer the [`Control::Settle`] requests if nothing is left to run. Updates interleave
//! with arrivals that way, as they always have: a given sequence of messages handled in
//! the same turns gives the same updates in the same order with the same draws.
//!
//! Autosaves ([`Schedule`]) are taken on this thread too: a count-based one right after the
//! transition that makes it due, a time-based one before the turn's update. A save reads
//! the learner and the memory and draws nothing, so the numbers are those of a learner that
//! does not autosave; only the timing of the turns around it changes.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant};

use egtqc_core::checkpoint::{self, CheckpointError, Save};
use egtqc_core::env::{GoalReward, TaskInterface};
use egtqc_core::memory::{Memory, MemoryError, StepGoals};
use egtqc_core::replay::RecentMix;
use egtqc_core::rng::Rng;
use egtqc_core::run_config::RunConfig;
use egtqc_core::tqc::LearnerError;
use egtqc_core::{Batch, Learner, LearnerState};

use super::autosave::{Lineage, Progress, Schedule};
use super::budget::{Budget, RateMeter, Switches};
use super::control::{Control, Message, SaveReply};
use super::shared::{Board, OnlineOptions};
use super::stats::LearnerStats;
use crate::policy::Snapshot;
use crate::transitions::{Event, Transition};

/// How long an idle learner waits for a message before it looks at the stop flag and the
/// rate meter again.
const IDLE_WAIT: Duration = Duration::from_millis(50);

/// The learner thread's state.
pub(super) struct Worker {
    learner: Learner,
    memory: Memory,
    config: RunConfig,
    task: TaskInterface,
    board: Arc<Board>,
    /// What is owed and allowed, and the switches it follows.
    budget: Budget,
    /// The minibatch mix in force (`None`: uniform).
    recent_mix: Option<RecentMix>,
    /// `freeze_normalization` in force.
    frozen: bool,
    /// The numbers it posts, kept up to date here.
    stats: LearnerStats,
    rate: RateMeter,
    /// Updates since the last published snapshot.
    since_sync: u64,
    version: u64,
    epoch: u64,
    rng: Rng,
    /// The policy input of the transition being stored (observation, desired goal), for the
    /// input statistics; reused so storing allocates nothing for it.
    seen: Vec<f32>,
    /// [`Control::Settle`] requests waiting for the learner to be at rest.
    settles: Vec<Sender<LearnerStats>>,
    /// When the next autosave is due.
    autosave: Schedule,
    /// What the saves record of the online session.
    lineage: Lineage,
    /// Learner events (transitions and gaps) of the session handled so far, every
    /// process's: the number of the last one, as the write-ahead log numbers them.
    events: u64,
    opts: OnlineOptions,
}

impl Worker {
    /// The learner thread's state at start, from the options' switches.
    pub(super) fn new(
        learner: Learner,
        memory: Memory,
        config: RunConfig,
        task: TaskInterface,
        board: Arc<Board>,
        opts: OnlineOptions,
    ) -> Self {
        let stats = LearnerStats {
            policy_version: opts.initial_version,
            gamma_h: learner.discount().gamma(),
            gamma_velocity: learner.discount().velocity(),
            alpha: f64::from(learner.temperature().alpha()),
            ..LearnerStats::default()
        };
        let budget = Budget::new(Switches {
            learning: opts.learning,
            updates_per_step: opts.updates_per_step,
            adaptive: opts.adaptive,
        });
        let start = Progress {
            transitions: 0,
            updates: learner.updates(),
        };
        Self {
            autosave: Schedule::new(opts.autosave.clone(), Instant::now(), start),
            lineage: opts.lineage.clone(),
            events: opts.lineage.events,
            rate: RateMeter::new(Instant::now(), 0, learner.updates()),
            learner,
            memory,
            config,
            task,
            board,
            budget,
            recent_mix: uniform_unless_mixed(opts.recent_mix),
            frozen: opts.freeze_normalization,
            stats,
            since_sync: 0,
            version: opts.initial_version,
            epoch: 0,
            rng: Rng::seed_from_u64(opts.seed),
            seen: Vec::new(),
            settles: Vec::new(),
            opts,
        }
    }

    /// Replays what the write-ahead log holds past the checkpoint (each event with the
    /// normalization switch it was handed over with), then breaks the episode in progress:
    /// what the node sees next belongs to other episodes (a checkpoint saved, or a process
    /// killed, inside an episode holds its first steps), and relabelling must not join them.
    fn replay(&mut self) {
        let replay = std::mem::take(&mut self.opts.replay);
        self.stats.autosave.wal_missing_events = replay
            .holes
            .iter()
            .map(|(first, last)| last - first + 1)
            .sum();
        let Some(first) = replay.events.first().map(|l| l.sequence) else {
            self.memory.abandon_episode();
            return;
        };
        let count = replay.events.len();
        for logged in replay.events {
            self.frozen = !logged.observed;
            self.event(logged.event);
            self.events = logged.sequence;
        }
        self.frozen = self.opts.freeze_normalization;
        self.memory.abandon_episode();
        self.stats.autosave.replayed_events = count as u64;
        tracing::info!(
            "write-ahead log: replayed events {first}..={} ({count} records), {} transitions \
             in the buffer",
            self.events,
            self.memory.len()
        );
    }

    /// Runs turns until the node stops it or hangs up.
    pub(super) fn run(mut self, rx: Receiver<Message>) {
        self.replay();
        self.post();
        let lc = &self.config.learner;
        let mut batch = Batch::zeros(
            lc.batch_size,
            self.learner.obs_dim(),
            self.learner.act_dim(),
        );
        while !self.board.stopping() {
            let idle = self.budget.next().is_none() || !self.can_update();
            let mut next = if idle {
                match rx.recv_timeout(IDLE_WAIT) {
                    Ok(m) => Some(m),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => break,
                }
            } else {
                rx.try_recv().ok()
            };
            while let Some(message) = next.take() {
                if self.board.stopping() {
                    return;
                }
                self.handle(message);
                next = rx.try_recv().ok();
            }
            if self.autosave.due_by_time(Instant::now(), self.progress()) {
                self.autosave();
            }
            self.step(&mut batch);
            self.post();
        }
    }

    fn handle(&mut self, message: Message) {
        match message {
            Message::Event(event) => {
                self.board.slots.give_back();
                self.event(*event);
            }
            Message::Control(control) => self.apply(control),
        }
    }

    fn apply(&mut self, control: Control) {
        match control {
            Control::Switches(switches) => self.budget.set(switches),
            Control::RecentMix(mix) => self.recent_mix = uniform_unless_mixed(mix),
            Control::FreezeNormalization(frozen) => self.frozen = frozen,
            Control::Autosave(plan) => self.autosave.set(plan),
            Control::RollBack { snapshot, epoch } => self.roll_back(&snapshot, epoch),
            Control::Save { dir, reply } => {
                let _ = reply.send(self.save_to(dir));
            }
            Control::Settle { reply } => self.settles.push(reply),
        }
    }

    fn event(&mut self, event: Event) {
        if !matches!(event, Event::Start) {
            self.events += 1;
        }
        match event {
            Event::Transition(t) => match self.store(&t) {
                Ok(()) => {
                    self.stats.transitions += 1;
                    if !self.frozen {
                        self.observe(&t);
                    }
                    self.budget.stored();
                    if self.autosave.due_by_count(self.progress()) {
                        self.autosave();
                    }
                }
                Err(e) => {
                    tracing::warn!("transition not stored: {}", egtqc_ros::with_causes(&e))
                }
            },
            Event::Gap => {
                self.stats.gaps += 1;
                self.memory.abandon_episode();
            }
            Event::Start => {}
        }
    }

    /// The update the budget allows now, if the memory can give a minibatch.
    fn step(&mut self, batch: &mut Batch) {
        if !self.can_update() {
            return;
        }
        let Some(kind) = self.budget.next() else {
            return;
        };
        match self.update(batch) {
            Ok(()) => self.budget.ran(kind),
            Err(e) => {
                tracing::warn!("cannot sample a batch: {}", egtqc_ros::with_causes(&e));
                self.budget.abandon();
            }
        }
    }

    /// Posts the numbers on the board, and answers the settle requests if nothing is left
    /// to run.
    fn post(&mut self) {
        let s = &mut self.stats;
        s.updates = self.learner.updates();
        s.buffer_size = self.memory.len() as u64;
        s.policy_version = self.version;
        s.update_backlog = self.budget.backlog();
        s.skipped_updates = self.budget.skipped();
        s.extra_updates = self.budget.extra_run();
        if let Some(r) = self.rate.measure(Instant::now(), s.transitions, s.updates) {
            s.updates_per_step_effective = r;
        }
        if let Ok(mut posted) = self.board.stats.lock() {
            posted.clone_from(&self.stats);
        }
        let at_rest = self.budget.next().is_none() || !self.can_update();
        if at_rest && !self.settles.is_empty() {
            let stats = self.board.with_dropped(self.stats.clone());
            for reply in self.settles.drain(..) {
                let _ = reply.send(stats.clone());
            }
        }
    }

    fn roll_back(&mut self, snapshot: &Snapshot, epoch: u64) {
        match self.restore(snapshot) {
            Ok(learner) => {
                self.learner = learner;
                self.epoch = epoch;
                self.since_sync = 0;
                self.stats.rollbacks += 1;
                // Weights made before the rollback must not be served after it.
                if let Ok(mut slot) = self.board.snapshot.lock() {
                    *slot = None;
                }
                tracing::info!(
                    "learner continues from policy version {} (rollback {epoch})",
                    snapshot.version
                );
            }
            // Cannot happen with the learner's own snapshots; the node then keeps serving the
            // best weights (it drops snapshots of the old epoch) while this is in the log.
            Err(e) => tracing::error!(
                "the learner cannot roll back: {}",
                egtqc_ros::with_causes(&e)
            ),
        }
    }

    /// A learner with `snapshot`'s networks, controllers and input statistics and this one's
    /// optimiser state and update count (see the module docs of [`super`]).
    fn restore(&self, snapshot: &Snapshot) -> Result<Learner, LearnerError> {
        let current = self.learner.export_state();
        let state = LearnerState {
            actor: snapshot.actor.net().params().to_vec(),
            critic: snapshot.critic.params().to_vec(),
            critic_target: snapshot.critic_target.params().to_vec(),
            log_alpha: snapshot.log_alpha,
            gamma: snapshot.gamma,
            velocity: snapshot.velocity,
            ..current
        };
        let mut learner = Learner::from_state(
            self.learner.config().clone(),
            self.learner.obs_dim(),
            self.learner.act_dim(),
            state,
        )?;
        learner.set_normalizer(snapshot.normalizer.clone())?;
        Ok(learner.with_threads(self.opts.threads.max(1)))
    }

    /// One update on a fresh minibatch (relabelled with the goal rule on goal tasks, then
    /// normalized with the input statistics, if any: replay holds raw observations); every
    /// `sync_interval` updates the new weights are published.
    fn update(&mut self, batch: &mut Batch) -> Result<(), MemoryError> {
        let goal = self.task.goal.as_ref().map(|g| g as &dyn GoalReward);
        self.memory
            .sample_mixed_into(batch, goal, self.recent_mix, &mut self.rng)?;
        self.learner.normalize_batch(batch);
        let u = self.learner.update(batch, &mut self.rng);
        let s = &mut self.stats;
        s.gamma_h = u.discount.gamma;
        s.gamma_velocity = u.discount.velocity;
        s.j_alpha = u.alpha_loss;
        s.alpha = u.alpha;
        s.entropy = u.entropy;
        s.critic_loss = u.critic_loss;
        s.actor_loss = u.actor_loss;
        self.since_sync += 1;
        if self.since_sync >= self.opts.sync_interval.max(1) {
            self.since_sync = 0;
            self.version += 1;
            if let Ok(mut slot) = self.board.snapshot.lock() {
                *slot = Some(Snapshot::of(&self.learner, self.version).with_epoch(self.epoch));
            }
        }
        Ok(())
    }

    /// Where the session stands, for the autosave schedule.
    fn progress(&self) -> Progress {
        Progress {
            transitions: self.stats.transitions,
            updates: self.learner.updates(),
        }
    }

    /// Writes the autosave the plan names, timed and counted; a failure is logged and
    /// counted, and learning goes on (the next attempt is an interval later).
    fn autosave(&mut self) {
        let dir = self.autosave.plan().dir.clone();
        let progress = self.progress();
        let started = Instant::now();
        let saved = self.save(&dir);
        let seconds = started.elapsed().as_secs_f64();
        self.autosave.attempted(Instant::now(), progress);
        let totals = &mut self.stats.autosave;
        match saved {
            Ok(()) => {
                totals.autosaves += 1;
                totals.last_autosave_seconds = seconds;
                totals.longest_autosave_seconds = totals.longest_autosave_seconds.max(seconds);
                totals.last_autosave_transitions = self
                    .lineage
                    .record(progress.transitions, self.events)
                    .transitions;
                tracing::info!(
                    "autosave {} to {} in {seconds:.3} s: {} transitions stored ({} by this \
                     process), {} in the buffer, {} updates",
                    totals.autosaves,
                    dir.display(),
                    totals.last_autosave_transitions,
                    progress.transitions,
                    self.memory.len(),
                    progress.updates
                );
            }
            Err(e) => {
                totals.autosave_failures += 1;
                tracing::error!(
                    "autosave to {} failed (failure {}), learning goes on: {}",
                    dir.display(),
                    totals.autosave_failures,
                    egtqc_ros::with_causes(&e)
                );
            }
        }
    }

    /// [`Worker::save`] as a request's answer.
    fn save_to(&self, dir: PathBuf) -> SaveReply {
        self.save(&dir)
            .map(|()| dir)
            .map_err(|e| egtqc_ros::with_causes(&e))
    }

    /// A resumable checkpoint of the current learner and experience, with the task
    /// interface, so the online checkpoint is served the way the trained one was, and the
    /// session's online progress, so it can be resumed. The input statistics go with the
    /// learner; `self.config` is the served checkpoint's, whose `[train.normalize]` is there
    /// exactly when the learner has statistics (the loader builds them from it), as
    /// `checkpoint::save` requires.
    fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        let online = self.lineage.record(self.stats.transitions, self.events);
        let save = Save {
            hook: self.opts.save_hook.as_deref(),
            ..Save::new(dir, &self.config, &self.task, &self.learner)
                .with_memory(&self.memory)
                .with_online(online)
        };
        checkpoint::save(save)
    }

    fn can_update(&self) -> bool {
        self.budget.switches().learning
            && self.memory.ready()
            && self.memory.len() >= self.config.learner.batch_size
    }

    /// Adds a stored transition's first observation to the input statistics, if the learner
    /// has any: the input its action was chosen on (observation, desired goal) and, for goal
    /// tasks, the goal achieved then. Sizes were checked when the transition was built and
    /// stored; one that still does not fit the statistics is skipped with a warning rather
    /// than let the learner thread panic.
    fn observe(&mut self, t: &Transition) {
        let Some(n) = self.learner.normalizer_mut() else {
            return;
        };
        let (desired, achieved) = match &t.goals {
            Some([achieved, desired, _]) => (&desired[..], Some(&achieved[..])),
            None => (&[][..], None),
        };
        self.seen.clear();
        self.seen.extend_from_slice(&t.obs);
        self.seen.extend_from_slice(desired);
        let fits =
            self.seen.len() == n.input_dim() && achieved.map_or(0, <[f32]>::len) == n.goal_dim();
        if fits {
            n.observe(&self.seen, achieved);
        } else {
            tracing::warn!(
                "a transition of {} + {} values does not fit input statistics of {}; not counted",
                t.obs.len(),
                desired.len(),
                n.input_dim()
            );
        }
    }

    fn store(&mut self, t: &Transition) -> Result<(), MemoryError> {
        let goals = t
            .goals
            .as_ref()
            .map(|[achieved, desired, next_achieved]| StepGoals {
                achieved,
                desired,
                next_achieved,
            });
        self.memory.push(
            &t.obs,
            &t.action,
            t.reward,
            &t.next_obs,
            t.terminated,
            t.truncated,
            goals,
        )
    }
}

/// A mix with a fraction of 0 (or below) samples uniformly, as `None` does, and is sampled
/// the uniform way, so both draw the same.
fn uniform_unless_mixed(mix: Option<RecentMix>) -> Option<RecentMix> {
    mix.filter(|m| m.fraction > 0.0)
}
