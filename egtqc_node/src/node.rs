//! The DDS shell of `egtqc_policy`: it creates the topics and services, waits for DDS,
//! feeds what arrives to the [`Serving`] core and the learner thread, and publishes (and
//! records) what the core returns. Every decision is the core's.
//!
//! The loop is event-driven (mio): an observation or a request is handled as soon as DDS
//! delivers it, which is what keeps the `get_action` round trip well under a millisecond.
//! Periodic work (status, diagnostics, watchdog, picking up new weights) runs on a 10 ms
//! poll timeout.
//!
//! Shutdown order: the learner saves and stops, the bag is finished, then the DDS entities
//! are dropped, then the node (whose spinner is joined), then the participant, so RustDDS
//! removes every reader and writer while its event loop still runs.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, TryRecvError};
use std::time::{Duration, Instant};

use egtqc_core::memory::Memory;
use egtqc_msgs::srv::{GetAction, Trigger};
use egtqc_msgs::{
    DiagnosticArray, Float64MultiArray, GetActionRequest, GetActionResponse, LearnerStatus,
    Observation, TriggerRequest, TriggerResponse,
};
use egtqc_ros::params::TypedParams;
use egtqc_ros::qos::{control_loop_profile, default_profile};
use egtqc_ros::{
    open_context, topics, BagTopic, Network, NodeSetup, Recording, RecordingError, RosError,
    RosNode, Stop,
};
use ros2_client::{Publisher, RmwRequestId, Server, Subscription};
use rustdds::mio1::{Events, Interest, Poll, Token};
use thiserror::Error;

use crate::load::{LoadError, Loaded};
use crate::online::{OnlineLearner, OnlineOptions};
use crate::params::PolicyParams;
use crate::policy::{Policy, Snapshot};
use crate::serving::{Output, Serving, ServingConfig};
use crate::summary::RunSummary;
use crate::transitions::TransitionBuilder;

pub use crate::load::load;
pub use crate::params::default_save_dir;

/// How long the node waits for the learner to write the online checkpoint on exit.
const EXIT_SAVE_LIMIT: Duration = Duration::from_secs(120);
/// Longest wait for DDS between two rounds of periodic work.
const POLL_PERIOD: Duration = Duration::from_millis(10);

/// How the node is started.
#[derive(Clone, Debug)]
pub struct PolicyOptions {
    /// Expected task; must match the checkpoint's when given.
    pub task: Option<String>,
    /// The served checkpoint folder.
    pub checkpoint: PathBuf,
    /// ROS domain.
    pub domain_id: u16,
    /// DDS interfaces.
    pub network: Network,
    /// Run time limit, if any.
    pub duration: Option<Duration>,
    /// Record the session into `DIR/egtqc_policy`.
    pub record: Option<PathBuf>,
    /// Seed of action sampling and of the learner's minibatches.
    pub seed: u64,
    /// Threads of the learner's matrix products.
    pub learner_threads: usize,
    /// New actor weights are served every this many updates.
    pub sync_interval: u64,
}

/// Why the node could not run.
#[derive(Debug, Error)]
pub enum NodeError {
    /// The checkpoint cannot be served.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// DDS, names, parameters or signals.
    #[error(transparent)]
    Ros(#[from] RosError),
    /// The session bag.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// The learner thread did not start.
    #[error("cannot start the learner thread: {0}")]
    Learner(#[source] std::io::Error),
    /// Waiting for DDS events failed.
    #[error("waiting for DDS events: {0}")]
    Poll(#[source] std::io::Error),
}

/// The parameters `ros2 param` sees, with their defaults (see [`PolicyParams::declare`]).
pub fn parameters(
    checkpoint: &str,
    action_low: &[f64],
    action_high: &[f64],
) -> Vec<egtqc_ros::params::ParamSpec> {
    PolicyParams::declare(checkpoint, action_low, action_high)
}

/// Runs the node until SIGINT/SIGTERM or the end of `opts.duration`.
///
/// # Errors
/// [`NodeError`]: bad parameters, DDS setup, the bag, or the learner thread.
pub fn run(
    opts: &PolicyOptions,
    loaded: Loaded,
    setup: NodeSetup,
) -> Result<RunSummary, NodeError> {
    let stop = Stop::install(opts.duration)?;
    let params = PolicyParams::from_specs(&setup.params)?;
    let task = loaded.task().to_string();
    let (mut serving, learner) = start(opts, loaded, params)?;
    // Declared before the shell: the participant outlives the entities (see the module docs).
    let context = open_context(opts.domain_id, &opts.network)?;
    let mut shell = Shell::create(&context, setup, opts)?;
    tracing::info!(
        "egtqc_policy {} on ROS domain {} ({:?}): task {task}, checkpoint {}",
        shell.node.fully_qualified_name(),
        opts.domain_id,
        opts.network,
        opts.checkpoint.display()
    );
    shell.serve(&mut serving, &learner, &stop)?;
    let mut summary = finish(&serving, learner);
    summary.recorded_messages = shell.close()?;
    Ok(summary)
}

/// The serving core and the learner thread, from the checkpoint.
fn start(
    opts: &PolicyOptions,
    loaded: Loaded,
    params: PolicyParams,
) -> Result<(Serving, OnlineLearner), NodeError> {
    let Loaded {
        checkpoint: mut ckpt,
        interface,
    } = loaded;
    let (spec, goal_dim) = (interface.spec(), interface.goal_dim().unwrap_or(0));
    let config = ckpt.meta.config.clone();
    let policy = Policy::new(
        Snapshot::of(&ckpt.learner, 1),
        spec.clone(),
        goal_dim,
        config.learner.kept_atoms(),
    );
    // Continue on the experience the checkpoint was trained with (plain or hindsight): a
    // fresh, tiny buffer with updates on every step overfits and undoes the training.
    let mut memory = ckpt.take_memory().unwrap_or_else(|| {
        Memory::new(
            config.train.buffer_size,
            spec.obs_dim,
            spec.act_dim(),
            (goal_dim > 0).then_some(goal_dim),
            config.train.her.unwrap_or_default(),
        )
    });
    // A checkpoint saved inside an episode holds its first steps; what the node sees next
    // belongs to other episodes, and relabelling must not join the two.
    memory.abandon_episode();
    tracing::info!(
        "online learning starts with {} stored transitions",
        memory.len()
    );
    let online = OnlineOptions {
        initial_version: 1,
        learning: params.learning,
        updates_per_step: params.updates_per_step,
        adaptive: params.adaptive_updates,
        sync_interval: opts.sync_interval,
        threads: opts.learner_threads,
        channel: 4096,
        seed: opts.seed ^ 0x5eed,
    };
    let (task, goal) = (interface.name.clone(), interface.goal);
    let learner = OnlineLearner::spawn(ckpt.learner, memory, config, interface, online)
        .map_err(NodeError::Learner)?;
    let serving = ServingConfig {
        task,
        policy,
        transitions: TransitionBuilder::new(spec, goal_dim),
        goal,
        params,
        checkpoint: opts.checkpoint.clone(),
        seed: opts.seed,
    };
    Ok((Serving::new(serving, Instant::now()), learner))
}

/// The summary, after the save on exit; stops the learner.
fn finish(serving: &Serving, learner: OnlineLearner) -> RunSummary {
    let stats = learner.shared().stats();
    let mut summary = RunSummary::new(serving.counters(), serving.policy_version(), stats);
    // What was learned online is worth keeping: save it on a clean shutdown.
    if let Some(dir) = serving.exit_save_dir(summary.stats.updates) {
        match learner.request_save(&dir).recv_timeout(EXIT_SAVE_LIMIT) {
            Ok(Ok(dir)) => {
                tracing::info!("saved the online checkpoint to {}", dir.display());
                summary.saved_checkpoint = Some(dir);
            }
            Ok(Err(e)) => tracing::error!("could not save the online checkpoint: {e}"),
            Err(_) => tracing::error!("the learner did not save the online checkpoint in time"),
        }
    }
    learner.stop();
    summary
}

/// The node's own bag: the commands it sent, its learner status and diagnostics (the
/// observations are in the bridge's bag).
struct PolicyBag {
    rec: Recording,
    commands: BagTopic<Float64MultiArray>,
    status: BagTopic<LearnerStatus>,
    diagnostics: BagTopic<DiagnosticArray>,
}

impl PolicyBag {
    fn create(dir: &Path) -> Result<Self, RecordingError> {
        let rec = Recording::create(dir)?;
        Ok(Self {
            commands: rec.topic(topics::COMMANDS)?,
            status: rec.topic(&format!("/{}/status", topics::POLICY_NODE))?,
            diagnostics: rec.topic(topics::DIAGNOSTICS)?,
            rec,
        })
    }
}

/// A `save_checkpoint` request the learner has not answered yet.
struct PendingSave {
    id: RmwRequestId,
    reply: Receiver<Result<PathBuf, String>>,
}

const OBSERVATIONS: Token = Token(0);
const GET_ACTION: Token = Token(1);
const SAVE: Token = Token(2);

/// The node's DDS entities. Field order is drop order: entities, then the node.
struct Shell {
    observations: Subscription<Observation>,
    commands: Publisher<Float64MultiArray>,
    status: Publisher<LearnerStatus>,
    diagnostics: Publisher<DiagnosticArray>,
    get_action: Server<GetActionRequest, GetActionResponse>,
    save: Server<TriggerRequest, TriggerResponse>,
    poll: Poll,
    events: Events,
    pending: Vec<PendingSave>,
    bag: Option<PolicyBag>,
    node: RosNode,
}

impl Shell {
    fn create(
        context: &ros2_client::Context,
        setup: NodeSetup,
        opts: &PolicyOptions,
    ) -> Result<Self, NodeError> {
        let mut node = RosNode::create(context, setup)?;
        let mut observations = node.subscription(topics::OBSERVATION, default_profile())?;
        let commands = node.publisher(topics::COMMANDS, control_loop_profile())?;
        let status = node.publisher(topics::STATUS, default_profile())?;
        let diagnostics = node.publisher(topics::DIAGNOSTICS, default_profile())?;
        let mut get_action = node.server::<GetAction>(topics::GET_ACTION, default_profile())?;
        let mut save = node.server::<Trigger>(topics::SAVE_CHECKPOINT, default_profile())?;
        node.start_spinner()?;
        let bag = match &opts.record {
            Some(dir) => Some(PolicyBag::create(&dir.join(topics::POLICY_NODE))?),
            None => None,
        };
        let poll = Poll::new().map_err(NodeError::Poll)?;
        let registry = poll.registry();
        registry
            .register(&mut observations, OBSERVATIONS, Interest::READABLE)
            .and_then(|()| registry.register(&mut get_action, GET_ACTION, Interest::READABLE))
            .and_then(|()| registry.register(&mut save, SAVE, Interest::READABLE))
            .map_err(NodeError::Poll)?;
        Ok(Self {
            observations,
            commands,
            status,
            diagnostics,
            get_action,
            save,
            poll,
            events: Events::with_capacity(64),
            pending: Vec::new(),
            bag,
            node,
        })
    }

    /// Serves until `stop`.
    fn serve(
        &mut self,
        serving: &mut Serving,
        learner: &OnlineLearner,
        stop: &Stop,
    ) -> Result<(), NodeError> {
        while !stop.should_stop() {
            self.wait()?;
            let now = Instant::now();
            for change in self.node.parameter_changes() {
                if let Err(e) = serving.set_parameter(&change.name, &change.value) {
                    tracing::warn!("parameter {} not applied: {e}", change.name);
                }
            }
            if let Some(snapshot) = learner.take_snapshot() {
                serving.new_weights(snapshot);
            }
            self.take_observations(serving, now);
            self.apply(serving, learner);
            self.answer_requests(serving);
            self.take_saves(serving, learner);
            serving.tick(now, || learner.shared().stats());
            self.apply(serving, learner);
        }
        Ok(())
    }

    /// Waits for DDS events or the poll period.
    fn wait(&mut self) -> Result<(), NodeError> {
        match self.poll.poll(&mut self.events, Some(POLL_PERIOD)) {
            // A signal (the SIGTERM that stops us) interrupts the wait: not an error.
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Ok(()),
            Err(e) => Err(NodeError::Poll(e)),
            Ok(()) => Ok(()),
        }
    }

    fn take_observations(&mut self, serving: &mut Serving, now: Instant) {
        loop {
            match self.observations.take() {
                Ok(Some((msg, _))) => serving.observation(now, &msg),
                Ok(None) => break,
                Err(e) => serving.undecodable_observation(now, &e),
            }
        }
    }

    fn answer_requests(&mut self, serving: &mut Serving) {
        while let Ok(Some((id, req))) = self.get_action.receive_request() {
            let response = serving.get_action(&req);
            if let Err(e) = self.get_action.send_response(id, response) {
                tracing::warn!("get_action response not sent: {e:?}");
            }
        }
    }

    /// Checkpoint requests: answered when the learner thread has written the files.
    fn take_saves(&mut self, serving: &Serving, learner: &OnlineLearner) {
        while let Ok(Some((id, _))) = self.save.receive_request() {
            let reply = learner.request_save(&serving.save_dir());
            self.pending.push(PendingSave { id, reply });
        }
        let save = &self.save;
        self.pending.retain(|p| {
            let result = match p.reply.try_recv() {
                Ok(result) => Some(result),
                Err(TryRecvError::Empty) => return true,
                Err(TryRecvError::Disconnected) => None,
            };
            if let Err(e) = save.send_response(p.id, Serving::save_reply(result)) {
                tracing::warn!("save_checkpoint response not sent: {e:?}");
            }
            false
        });
    }

    /// Does what the core asked for: publish (and record), feed the learner.
    fn apply(&mut self, serving: &mut Serving, learner: &OnlineLearner) {
        let mut published = 0;
        for output in serving.drain() {
            match output {
                Output::Command(command) => {
                    if let Some(bag) = &mut self.bag {
                        bag.rec.record(bag.commands, &command);
                    }
                    published += u64::from(self.commands.publish(command).is_ok());
                }
                Output::SafeCommand(zero) => {
                    let _ = self.commands.publish(zero);
                }
                Output::Status(status) => {
                    if let Some(bag) = &mut self.bag {
                        bag.rec.record(bag.status, &status);
                    }
                    let _ = self.status.publish(status);
                }
                Output::Diagnostics(array) => {
                    if let Some(bag) = &mut self.bag {
                        bag.rec.record(bag.diagnostics, &array);
                    }
                    let _ = self.diagnostics.publish(array);
                }
                Output::Learn(event) => {
                    learner.offer(event);
                }
                Output::Switches {
                    learning,
                    updates_per_step,
                    adaptive,
                } => {
                    let shared = learner.shared();
                    shared.learning.store(learning, Ordering::Relaxed);
                    shared
                        .updates_per_step
                        .store(updates_per_step, Ordering::Relaxed);
                    shared.adaptive.store(adaptive, Ordering::Relaxed);
                }
                Output::RollBack(order) => learner.rollback(order.snapshot, order.epoch),
            }
        }
        serving.commands_published(published);
    }

    /// Finishes the bag, then drops the entities and the node in order; returns the number
    /// of recorded messages.
    fn close(mut self) -> Result<u64, NodeError> {
        let recorded = match self.bag.take() {
            Some(bag) => bag.rec.finish()?.bag.message_count,
            None => 0,
        };
        drop(self);
        Ok(recorded)
    }
}
