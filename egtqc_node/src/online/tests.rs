//! The learner thread end to end. Every test synchronises through the learner's own
//! answers, never through elapsed time: a save is answered after everything sent before it
//! is stored, a settle request ([`OnlineLearner::settle`]) once the learner has nothing
//! left to run as well; the budget's rules themselves are tested without a thread in
//! [`super::budget`].

use std::path::Path;
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use egtqc_core::checkpoint::{self, AfterStage, SaveHook};
use egtqc_core::env::{GoalRewardKind, GoalRule, TaskInterface};
use egtqc_core::memory::Memory;
use egtqc_core::normalize::{NormalizeConfig, ObsNormalizer, INITIAL_COUNT};
use egtqc_core::replay::RecentMix;
use egtqc_core::rng::Rng;
use egtqc_core::run_config::{RunConfig, PENDULUM_TOML};
use egtqc_core::{Batch, Learner};

use super::wal::Replay;
use super::*;
use crate::params::MAX_UPDATES_PER_STEP;
use crate::transitions::{Event, Transition};

/// How long a test waits for an answer before it fails.
const ANSWER: Duration = Duration::from_secs(30);

/// The options most tests run the learner thread with: publish every 2 updates, one
/// thread, learning, no mix, no hooks; each test states what it changes.
fn test_options() -> OnlineOptions {
    OnlineOptions {
        sync_interval: 2,
        threads: 1,
        channel: 64,
        seed: 0,
        initial_version: 1,
        learning: true,
        updates_per_step: 1,
        adaptive: false,
        recent_mix: None,
        freeze_normalization: false,
        save_hook: None,
        autosave: AutosavePlan::off(),
        lineage: Lineage::default(),
        replay: Replay::default(),
    }
}

/// A goal task without a simulator: 2 observations, 2-value goals, 1 action.
fn goal_task() -> TaskInterface {
    TaskInterface {
        name: "test:goal".into(),
        obs_dim: 2,
        action_low: vec![-1.0],
        action_high: vec![1.0],
        max_episode_steps: 5,
        control_timestep: 0.04,
        goal: Some(GoalRule {
            goal_dim: 2,
            distance_threshold: 0.05,
            reward: GoalRewardKind::Sparse,
        }),
    }
}

fn transition(t: usize) -> Transition {
    let x = t as f32 * 0.1;
    Transition {
        obs: vec![x, -x],
        action: vec![0.5],
        reward: -1.0,
        next_obs: vec![x + 0.1, -x],
        terminated: false,
        truncated: t == 4,
        goals: Some([vec![x, 0.0], vec![1.0, 1.0], vec![x + 0.1, 0.0]]),
    }
}

/// The pendulum run file on tiny networks and minibatches of 8.
fn tiny_config() -> RunConfig {
    let mut config = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
    config.learner.actor_hidden = vec![8];
    config.learner.critic_hidden = vec![8];
    config.learner.batch_size = 8;
    config
}

/// The stats once the learner is at rest with everything sent so far.
fn settle(online: &OnlineLearner) -> LearnerStats {
    online.settle().recv_timeout(ANSWER).expect("settled")
}

/// The checkpoint the learner saves into `dir` now, with everything sent so far stored.
fn save(online: &OnlineLearner, dir: &Path) -> std::path::PathBuf {
    online
        .request_save(dir)
        .recv_timeout(ANSWER)
        .unwrap()
        .unwrap()
}

/// Sends the three switches of `Output::Switches`.
fn switch(online: &OnlineLearner, learning: bool, updates_per_step: u64, adaptive: bool) {
    assert!(online.control(Control::Switches(Switches {
        learning,
        updates_per_step,
        adaptive,
    })));
}

#[test]
fn hindsight_updates_use_the_interface_goal_rule_and_saves_record_it() {
    let config = tiny_config();
    let task = goal_task();
    let mut rng = Rng::seed_from_u64(2);
    let learner = Learner::new(config.learner.clone(), 4, 1, &mut rng).unwrap();
    let memory = Memory::new(256, 2, 1, Some(2), Default::default());
    let opts = OnlineOptions { ..test_options() };
    let online = OnlineLearner::spawn(learner, memory, config, task.clone(), opts).unwrap();
    for _ in 0..4 {
        for t in 0..5 {
            assert!(online.offer(Event::Transition(transition(t))));
        }
    }
    let stats = settle(&online);
    assert!(
        stats.updates >= 4,
        "HER sampling needs the goal rule: {stats:?}"
    );
    assert_eq!(stats.transitions, 20);
    let snapshot = online.take_snapshot().expect("new weights every 2 updates");
    assert!(snapshot.version > 1);

    let dir = tempfile::tempdir().unwrap();
    let saved = save(&online, &dir.path().join("online"));
    online.stop();
    let meta = checkpoint::load_meta(&saved).unwrap();
    assert_eq!(meta.task_interface(), Some(&task));
}

/// A goal-task learner thread with fresh input statistics (`[train.normalize]`), updating
/// every transition and publishing every 2 updates; `frozen` is `freeze_normalization` at
/// start.
fn normalizing_learner(frozen: bool) -> OnlineLearner {
    let mut config = tiny_config();
    let normalize = NormalizeConfig::default();
    config.train.normalize = Some(normalize);
    let mut rng = Rng::seed_from_u64(2);
    let mut learner = Learner::new(config.learner.clone(), 4, 1, &mut rng).unwrap();
    learner
        .set_normalizer(Some(ObsNormalizer::new(normalize, 2, Some(2))))
        .unwrap();
    let memory = Memory::new(256, 2, 1, Some(2), Default::default());
    let opts = OnlineOptions {
        freeze_normalization: frozen,
        ..test_options()
    };
    OnlineLearner::spawn(learner, memory, config, goal_task(), opts).unwrap()
}

/// The input statistics of a checkpoint the learner saves now: the save is queued behind
/// every transition offered before, so they count all of those.
fn saved_statistics(online: &OnlineLearner, dir: &Path) -> ObsNormalizer {
    let ckpt = checkpoint::load(&save(online, dir)).unwrap();
    ckpt.learner
        .normalizer()
        .cloned()
        .expect("saved with the learner")
}

/// Statistics fed what the node stores for `transition(t)`, t in `range`: the observation
/// the action was chosen on with its desired goal, and the goal achieved then.
fn expected_statistics(mut n: ObsNormalizer, range: std::ops::Range<usize>) -> ObsNormalizer {
    for t in range {
        let t = transition(t);
        let [achieved, desired, _] = t.goals.unwrap();
        let input: Vec<f32> = t.obs.iter().chain(&desired).copied().collect();
        n.observe(&input, Some(&achieved));
    }
    n
}

/// Stored transitions update the statistics exactly as the trainer's per-step update
/// would; `freeze_normalization` (at start and switched at run time) holds them still
/// while the learner keeps updating on normalized minibatches, and the snapshots it
/// publishes carry the statistics of their moment.
#[test]
fn stored_transitions_update_the_statistics_unless_frozen() {
    let dir = tempfile::tempdir().unwrap();
    let online = normalizing_learner(true);
    let fresh = ObsNormalizer::new(NormalizeConfig::default(), 2, Some(2));
    for t in 0..10 {
        assert!(online.offer(Event::Transition(transition(t % 5))));
    }
    let s = settle(&online);
    assert_eq!(s.updates, 10, "learning goes on while frozen: {s:?}");
    let frozen = saved_statistics(&online, &dir.path().join("frozen"));
    assert_eq!(frozen, fresh, "frozen from the start");

    assert!(online.control(Control::FreezeNormalization(false)));
    for t in 0..6 {
        assert!(online.offer(Event::Transition(transition(t))));
    }
    let learned = saved_statistics(&online, &dir.path().join("learned"));
    assert_eq!(learned, expected_statistics(fresh, 0..6));
    assert_eq!(learned.obs().count, 6.0 + INITIAL_COUNT);
    let goal_rows = learned.goal().unwrap().count;
    assert_eq!(goal_rows, 12.0 + INITIAL_COUNT, "achieved and desired");
    // Update 16 needs all 16 transitions stored, and it publishes (every 2 updates).
    let s = settle(&online);
    assert_eq!(s.updates, 16);
    assert!(s.critic_loss.is_finite(), "{s:?}");
    let published = online.take_snapshot().expect("published at update 16");
    assert_eq!(published.normalizer.as_ref(), Some(&learned));

    assert!(online.control(Control::FreezeNormalization(true)));
    for t in 0..5 {
        assert!(online.offer(Event::Transition(transition(t))));
    }
    let again = saved_statistics(&online, &dir.path().join("frozen-again"));
    assert_eq!(again, learned, "frozen at run time");
    let s = settle(&online);
    assert_eq!(s.transitions, 21);
    online.stop();
}

/// A rollback takes the snapshot's statistics back with its weights: what the learner
/// saves afterwards has them, not the ones it had moved on to, and the transitions
/// stored next update them from there.
#[test]
fn a_rollback_takes_the_snapshots_statistics_back() {
    let dir = tempfile::tempdir().unwrap();
    let online = normalizing_learner(false);
    for t in 0..10 {
        assert!(online.offer(Event::Transition(transition(t % 5))));
    }
    // Update 10 (published) needs all ten transitions stored.
    assert_eq!(settle(&online).updates, 10);
    let best = online.take_snapshot().expect("published at update 10");
    let kept = best.normalizer.clone().expect("published with statistics");
    let fresh = ObsNormalizer::new(NormalizeConfig::default(), 2, Some(2));
    let mut ten = expected_statistics(fresh, 0..5);
    ten = expected_statistics(ten, 0..5);
    assert_eq!(kept, ten);
    switch(&online, false, 1, false);
    for t in 0..5 {
        assert!(online.offer(Event::Transition(transition(t))));
    }
    let moved = saved_statistics(&online, &dir.path().join("moved"));
    assert_ne!(moved, kept, "the statistics moved on");
    let order = Control::RollBack {
        snapshot: Arc::new(best),
        epoch: 1,
    };
    assert!(online.control(order));
    assert_eq!(settle(&online).rollbacks, 1);
    let back = saved_statistics(&online, &dir.path().join("rolled-back"));
    assert_eq!(back, kept, "the snapshot's statistics are back");
    assert!(online.offer(Event::Transition(transition(0))));
    let next = saved_statistics(&online, &dir.path().join("next"));
    assert_eq!(next, expected_statistics(kept, 0..1));
    online.stop();
}

/// The weights of the learner thread after ten transitions stored while paused and one
/// update on all eleven (with `normalize` statistics, under `mix` sent as an order), and
/// the weights of that update repeated by hand: a minibatch sampled from raw replay with the
/// thread's seeded draws, normalized, then the update.
fn online_and_by_hand(
    normalize: Option<NormalizeConfig>,
    mix: Option<RecentMix>,
    autosave: AutosavePlan,
) -> (Vec<u32>, Vec<u32>) {
    let mut config = tiny_config();
    config.train.normalize = normalize;
    let fresh = || {
        let mut rng = Rng::seed_from_u64(5);
        let mut l = Learner::new(config.learner.clone(), 2, 1, &mut rng).unwrap();
        l.set_normalizer(normalize.map(|n| ObsNormalizer::new(n, 2, None)))
            .unwrap();
        l.with_threads(1)
    };
    let memory = || Memory::new(1024, 2, 1, None, Default::default());
    let opts = OnlineOptions {
        sync_interval: 1000,
        seed: 9,
        learning: false,
        autosave,
        ..test_options()
    };
    let online =
        OnlineLearner::spawn(fresh(), memory(), config.clone(), plain_task(), opts).unwrap();
    offer(&online, 0..10);
    assert_eq!(settle(&online).transitions, 10);
    assert!(online.control(Control::RecentMix(mix)));
    switch(&online, true, 1, false);
    offer(&online, 10..11);
    assert_eq!(settle(&online).updates, 1);
    let dir = tempfile::tempdir().unwrap();
    let saved = save(&online, &dir.path().join("online"));
    online.stop();
    let online_learner = checkpoint::load(&saved).unwrap().learner;

    let (mut learner, mut replay) = (fresh(), memory());
    for t in (0..11).map(plain_transition) {
        if let Some(n) = learner.normalizer_mut() {
            n.observe(&t.obs, None);
        }
        let (o, a, r, n) = (&t.obs, &t.action, t.reward, &t.next_obs);
        replay
            .push(o, a, r, n, t.terminated, t.truncated, None)
            .unwrap();
    }
    let mut rng = Rng::seed_from_u64(9);
    let mut batch = Batch::zeros(8, 2, 1);
    replay
        .sample_mixed_into(&mut batch, None, mix, &mut rng)
        .unwrap();
    learner.normalize_batch(&mut batch);
    learner.update(&batch, &mut rng);
    assert_eq!(online_learner.normalizer(), learner.normalizer());
    let bits = |l: &Learner| -> Vec<u32> {
        let critic = l.critic().params().iter();
        let actor = l.actor().net().params().iter();
        actor.chain(critic).map(|x| x.to_bits()).collect()
    };
    (bits(&online_learner), bits(&learner))
}

/// The update the learner thread runs is the trainer's: a minibatch sampled from raw
/// replay, normalized with the current statistics, then the update, with the thread's
/// seeded draws; repeated here by hand, its weights come out bit for bit. Without
/// statistics the same holds on raw minibatches, and the two differ.
#[test]
fn updates_learn_on_normalized_minibatches() {
    let mut actors = Vec::new();
    for normalize in [None, Some(NormalizeConfig::default())] {
        let (online, by_hand) = online_and_by_hand(normalize, None, AutosavePlan::off());
        assert_eq!(online, by_hand, "{normalize:?}");
        actors.push(by_hand);
    }
    assert_ne!(
        actors[0], actors[1],
        "normalized minibatches teach otherwise"
    );
}

/// The mix sent as an order is the one the next updates sample with, bit for bit; a mix
/// with a fraction of 0 samples (and draws) exactly as uniform minibatches do.
#[test]
fn the_minibatch_mix_sent_is_the_one_the_next_updates_sample_with() {
    let mix = RecentMix {
        fraction: 0.25,
        window: 3,
    };
    let (online, by_hand) = online_and_by_hand(None, Some(mix), AutosavePlan::off());
    assert_eq!(online, by_hand);
    let (uniform, _) = online_and_by_hand(None, None, AutosavePlan::off());
    assert_ne!(online, uniform, "the newest transitions weigh more");
    let none = RecentMix {
        fraction: 0.0,
        ..mix
    };
    let (zero, _) = online_and_by_hand(None, Some(none), AutosavePlan::off());
    assert_eq!(zero, uniform);
}

/// Autosaving after every transition and every millisecond changes no number: the weights
/// are still those of the update repeated by hand. (The save reads; it draws nothing.)
#[test]
fn autosaves_change_no_number() {
    let dir = tempfile::tempdir().unwrap();
    let plan = AutosavePlan {
        dir: dir.path().join("autosave"),
        every_transitions: 1,
        every: Some(Duration::from_millis(1)),
    };
    let normalize = Some(NormalizeConfig::default());
    let (online, by_hand) = online_and_by_hand(normalize, None, plan);
    assert_eq!(online, by_hand);
    let meta = checkpoint::load_meta(&dir.path().join("autosave")).unwrap();
    assert_eq!(meta.replay_len, 11, "it autosaved");
    assert_eq!(meta.online.map(|o| o.session_transitions), Some(11));
}

/// Waits (at most [`ANSWER`]) until the learner's posted stats satisfy `done`.
fn wait_for(online: &OnlineLearner, done: impl Fn(&LearnerStats) -> bool) -> LearnerStats {
    let started = std::time::Instant::now();
    loop {
        let s = online.stats();
        if done(&s) {
            return s;
        }
        assert!(started.elapsed() < ANSWER, "never happened: {s:?}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A count-based autosave falls right after every `every_transitions`-th stored transition
/// and holds exactly those, with the session's record (the transitions of the processes it
/// continues included); `save_checkpoint` records the session too.
#[test]
fn count_based_autosaves_hold_exact_multiples_of_the_interval() {
    let dir = tempfile::tempdir().unwrap();
    let auto = dir.path().join("autosave");
    let online = plain_learner_with(OnlineOptions {
        learning: false,
        autosave: AutosavePlan {
            dir: auto.clone(),
            every_transitions: 4,
            every: None,
        },
        lineage: Lineage {
            origin: "f00d".into(),
            transitions: 100,
            events: 50,
        },
        ..test_options()
    });
    offer(&online, 0..10);
    let a = settle(&online).autosave;
    assert_eq!(
        (
            a.autosaves,
            a.autosave_failures,
            a.last_autosave_transitions
        ),
        (2, 0, 108)
    );
    assert!(a.longest_autosave_seconds >= a.last_autosave_seconds);
    let ckpt = checkpoint::load(&auto).unwrap();
    assert_eq!(ckpt.meta.replay_len, 8, "the 8th transition's autosave");
    let record = checkpoint::OnlineProgress {
        transitions: 108,
        session_transitions: 8,
        origin: "f00d".into(),
        events: Some(58),
    };
    assert_eq!(ckpt.meta.online, Some(record));
    let manual = save(&online, &dir.path().join("manual"));
    let meta = checkpoint::load_meta(&manual).unwrap();
    assert_eq!(meta.online.map(|o| o.transitions), Some(110));
    online.stop();
}

/// A time-based autosave comes once the period has passed, also while the learner idles,
/// and not again until something changed.
#[test]
fn time_based_autosaves_come_when_due_and_only_after_a_change() {
    let dir = tempfile::tempdir().unwrap();
    let auto = dir.path().join("autosave");
    let online = plain_learner_with(OnlineOptions {
        learning: false,
        autosave: AutosavePlan {
            dir: auto.clone(),
            every_transitions: 0,
            every: Some(Duration::from_millis(20)),
        },
        ..test_options()
    });
    offer(&online, 0..3);
    wait_for(&online, |s| s.autosave.autosaves == 1);
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(
        online.stats().autosave.autosaves,
        1,
        "nothing changed since"
    );
    offer(&online, 3..4);
    wait_for(&online, |s| s.autosave.autosaves == 2);
    assert_eq!(checkpoint::load_meta(&auto).unwrap().replay_len, 4);
    online.stop();
}

/// An autosave that cannot be written (here its folder would be inside a file) is logged
/// and counted, and learning goes on; a plan sent later is used from then on.
#[test]
fn a_failing_autosave_is_counted_and_learning_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, "not a folder").unwrap();
    let online = plain_learner_with(OnlineOptions {
        autosave: AutosavePlan {
            dir: file.join("autosave"),
            every_transitions: 5,
            every: None,
        },
        ..test_options()
    });
    offer(&online, 0..12);
    let s = settle(&online);
    assert_eq!((s.autosave.autosaves, s.autosave.autosave_failures), (0, 2));
    assert_eq!((s.transitions, s.updates), (12, 12), "{s:?}");
    let plan = AutosavePlan {
        dir: dir.path().join("autosave"),
        every_transitions: 5,
        every: None,
    };
    assert!(online.control(Control::Autosave(plan)));
    offer(&online, 12..15);
    let s = settle(&online);
    assert_eq!((s.autosave.autosaves, s.autosave.autosave_failures), (1, 2));
    assert_eq!(s.autosave.last_autosave_transitions, 15);
    assert!(checkpoint::load(&dir.path().join("autosave")).is_ok());
    online.stop();
}

/// A plain task without a simulator: 2 observations, 1 action.
fn plain_task() -> TaskInterface {
    TaskInterface {
        goal: None,
        ..goal_task()
    }
}

fn plain_transition(t: usize) -> Transition {
    Transition {
        goals: None,
        truncated: false,
        ..transition(t % 4)
    }
}

/// A learner thread on tiny networks for the plain task, seed 1, with `opts`.
fn plain_learner_with(opts: OnlineOptions) -> OnlineLearner {
    let config = tiny_config();
    let mut rng = Rng::seed_from_u64(5);
    let learner = Learner::new(config.learner.clone(), 2, 1, &mut rng).unwrap();
    let memory = Memory::new(1024, 2, 1, None, Default::default());
    let opts = OnlineOptions { seed: 1, ..opts };
    OnlineLearner::spawn(learner, memory, config, plain_task(), opts).unwrap()
}

/// A learner thread on tiny networks for the plain task.
fn plain_learner(sync_interval: u64, adaptive: bool) -> OnlineLearner {
    plain_learner_with(OnlineOptions {
        sync_interval,
        adaptive,
        ..test_options()
    })
}

fn offer(online: &OnlineLearner, range: std::ops::Range<usize>) {
    for t in range {
        assert!(online.offer(Event::Transition(plain_transition(t))));
    }
}

#[test]
fn pausing_keeps_storing_and_resuming_updates_again() {
    let online = plain_learner(1000, false);
    offer(&online, 0..10);
    // One update per transition, owed while the buffer fills up to a batch.
    let s = settle(&online);
    assert_eq!((s.updates, s.buffer_size), (10, 10), "{s:?}");
    switch(&online, false, 1, false);
    offer(&online, 10..20);
    let s = settle(&online);
    assert_eq!((s.buffer_size, s.updates), (20, 10), "paused: {s:?}");
    switch(&online, true, 1, false);
    offer(&online, 20..25);
    let s = settle(&online);
    assert_eq!((s.updates, s.buffer_size, s.update_backlog), (15, 25, 0));
    assert_eq!(s.skipped_updates, 0);
    online.stop();
}

/// With nothing else arriving, the idle learner runs each transition's whole allowance;
/// transitions arriving faster than that replace the allowance rather than add to it; off,
/// exactly `updates_per_step` again. (How many extras fit between two transitions depends
/// on the learner's speed: that part is the budget's, tested in [`super::budget`].)
#[test]
fn adaptive_updates_fill_idle_time_up_to_the_cap_per_transition() {
    let online = plain_learner(1000, true);
    let max = MAX_UPDATES_PER_STEP as u64;
    offer(&online, 0..8);
    // The 8th transition makes a batch: 8 owed, then 63 extra before the next one.
    let s = settle(&online);
    assert_eq!(s.updates, 8 + max - 1, "{s:?}");
    offer(&online, 8..9);
    let s = settle(&online);
    assert_eq!(s.updates, 8 + max - 1 + max, "the cap, once more: {s:?}");
    let before = s.updates;
    offer(&online, 9..29);
    let s = settle(&online);
    // Never more than the cap per transition, and at least the last one's whole allowance.
    assert!(s.updates <= before + 20 * max, "{s:?}");
    assert!(s.updates >= before + 20 + (max - 1), "{s:?}");
    assert_eq!(s.extra_updates, s.updates - 29, "all owed ran: {s:?}");
    assert_eq!((s.update_backlog, s.skipped_updates), (0, 0));
    // Off: exactly updates_per_step again.
    switch(&online, true, 1, false);
    let before = settle(&online).updates;
    offer(&online, 29..34);
    let s = settle(&online);
    assert_eq!((s.transitions, s.updates), (34, before + 5), "{s:?}");
    online.stop();
}

#[test]
fn after_a_rollback_the_learner_continues_from_the_snapshot() {
    let online = plain_learner(2, false);
    offer(&online, 0..12);
    assert_eq!(settle(&online).updates, 12);
    let best = online.take_snapshot().expect("published every 2 updates");
    assert_eq!((best.version, best.epoch), (7, 0));
    offer(&online, 12..20);
    let s = settle(&online);
    assert_eq!((s.updates, s.policy_version), (20, 11));
    switch(&online, false, 1, false);
    let order = Control::RollBack {
        snapshot: Arc::new(best.clone()),
        epoch: 1,
    };
    assert!(online.control(order));
    let s = settle(&online);
    assert_eq!(
        (s.rollbacks, s.updates, s.buffer_size),
        (1, 20, 20),
        "the count and the buffer go on"
    );
    assert!(
        online.take_snapshot().is_none(),
        "older weights are dropped"
    );

    let dir = tempfile::tempdir().unwrap();
    let saved = save(&online, &dir.path().join("rolled-back"));
    let restored = checkpoint::load(&saved).unwrap().learner;
    assert_eq!(restored.actor().net().params(), best.actor.net().params());
    assert_eq!(restored.critic().params(), best.critic.params());
    assert_eq!(
        restored.critic_target().params(),
        best.critic_target.params()
    );
    assert_eq!(restored.temperature().log_alpha, best.log_alpha);
    assert_eq!(restored.discount().gamma(), best.gamma);
    assert_eq!(restored.updates(), 20);

    // Learning on again: new versions, in the new epoch.
    switch(&online, true, 1, false);
    offer(&online, 20..22);
    assert_eq!(settle(&online).updates, 22);
    let next = online.take_snapshot().expect("a new version");
    assert_eq!((next.version, next.epoch), (12, 1));
    online.stop();
}

/// A save hook that holds the learner inside its next save until told to go on: it says
/// when it holds, so a test knows the learner takes nothing off the queue meanwhile.
#[derive(Debug)]
struct Hold {
    holding: Mutex<Sender<()>>,
    go_on: Mutex<Receiver<()>>,
}

impl SaveHook for Hold {
    fn begin(&self, _dir: &Path, _step: Option<u64>) -> Option<AfterStage<'_>> {
        let _ = self.holding.lock().unwrap().send(());
        let _ = self.go_on.lock().unwrap().recv_timeout(ANSWER);
        None
    }
}

/// While the learner is busy (held inside a save), events beyond the queue's capacity are
/// dropped at once and counted, and orders are taken all the same and applied in their
/// place: here learning switched off behind four transitions, so the eight after them are
/// stored and owe nothing.
#[test]
fn a_full_queue_drops_and_counts_events_but_never_an_order() {
    let (holding, held) = mpsc::channel();
    let (go_on, wait) = mpsc::channel();
    let hook = Hold {
        holding: Mutex::new(holding),
        go_on: Mutex::new(wait),
    };
    let online = plain_learner_with(OnlineOptions {
        channel: 4,
        save_hook: Some(Arc::new(hook)),
        ..test_options()
    });
    let dir = tempfile::tempdir().unwrap();
    let saved = online.request_save(&dir.path().join("held"));
    held.recv_timeout(ANSWER)
        .expect("the learner is in the save");
    let taken: Vec<bool> = (0..10)
        .map(|t| online.offer(Event::Transition(plain_transition(t))))
        .collect();
    let expected: Vec<bool> = (0..10).map(|t| t < 4).collect();
    assert_eq!(taken, expected, "four slots");
    assert_eq!(online.stats().dropped_transitions, 6);
    switch(&online, false, 1, false);
    go_on.send(()).unwrap();
    saved.recv_timeout(ANSWER).unwrap().unwrap();
    let s = settle(&online);
    assert_eq!((s.transitions, s.dropped_transitions), (4, 6), "{s:?}");
    // Four at a time: the queue holds four.
    offer(&online, 4..8);
    settle(&online);
    offer(&online, 8..12);
    let s = settle(&online);
    assert_eq!(
        (s.buffer_size, s.updates),
        (12, 0),
        "paused in order: {s:?}"
    );
    online.stop();
}

/// A learner killed after its last autosave and resumed from that autosave plus the replay
/// of its write-ahead log holds the buffer of the learner that never stopped: the same
/// transitions in the same order, the gap in the same place, the same counts recorded.
#[test]
fn an_autosave_and_the_log_replayed_give_the_buffer_of_an_uninterrupted_learner() {
    use super::wal::{plan_replay, WalFolder, WalWriter};
    let dir = tempfile::tempdir().unwrap();
    let auto = dir.path().join("autosave");
    let folder = WalFolder::of_autosave(&auto);
    let lineage = Lineage {
        origin: "f00d".into(),
        transitions: 0,
        events: 0,
    };
    let first = plain_learner_with(OnlineOptions {
        learning: false,
        autosave: AutosavePlan {
            dir: auto.clone(),
            every_transitions: 7,
            every: None,
        },
        lineage: lineage.clone(),
        ..test_options()
    })
    .with_log(WalWriter::new(folder.clone(), "f00d", 1, false), false);
    offer(&first, 0..10);
    assert!(first.offer(Event::Gap));
    assert!(first.offer(Event::Start), "not an event of the log");
    offer(&first, 10..13);
    settle(&first);
    let uninterrupted = save(&first, &dir.path().join("uninterrupted"));
    // Dropped as a kill would leave it, but for the last chunk: every append reached the OS.
    first.stop();

    let saved = checkpoint::load(&auto).unwrap();
    let holds = saved.meta.online.clone().unwrap();
    assert_eq!((holds.transitions, holds.events), (7, Some(7)));
    let replay = plan_replay(folder.read("f00d").unwrap(), 7);
    assert_eq!(
        (replay.events.len(), replay.holes.len(), replay.last),
        (7, 0, 14),
        "transitions 8–10, the gap, transitions 11–13"
    );
    let mut saved = saved;
    let memory = saved.take_memory().unwrap();
    let resumed = OnlineLearner::spawn(
        saved.learner,
        memory,
        tiny_config(),
        plain_task(),
        OnlineOptions {
            learning: false,
            seed: 1,
            lineage: Lineage {
                events: 7,
                transitions: 7,
                ..lineage
            },
            replay,
            ..test_options()
        },
    )
    .unwrap();
    let stats = settle(&resumed);
    assert_eq!(
        (
            stats.autosave.replayed_events,
            stats.transitions,
            stats.gaps
        ),
        (7, 6, 1)
    );
    let again = save(&resumed, &dir.path().join("resumed"));
    resumed.stop();
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    assert_eq!(
        read(&again, "replay.safetensors"),
        read(&uninterrupted, "replay.safetensors"),
        "the same buffer, byte for byte"
    );
    let (a, b) = (
        checkpoint::load_meta(&uninterrupted).unwrap().online,
        checkpoint::load_meta(&again).unwrap().online,
    );
    let counts = |o: Option<checkpoint::OnlineProgress>| o.map(|o| (o.transitions, o.events));
    assert_eq!(counts(a), Some((13, Some(14))));
    assert_eq!(counts(b), Some((13, Some(14))));
}
