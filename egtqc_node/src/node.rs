//! The DDS shell of `egtqc_policy`: it creates the topics and services (the lifecycle ones
//! included), waits for DDS, feeds what arrives to the lifecycle [`Session`], the [`Serving`]
//! core and the learner thread, and publishes (and records) what they return. Every
//! decision is theirs.
//!
//! The loop is event-driven (mio): an observation or a request is handled as soon as DDS
//! delivers it, which is what keeps the `get_action` round trip well under a millisecond.
//! Periodic work (status, diagnostics, watchdog, picking up new weights, lifecycle requests)
//! runs on a 10 ms poll timeout. `~/intervention` (a human's take-over) is read there too,
//! before the observations: it is not registered with the poll, since a message only matters
//! at the next control step, which an observation wakes the loop for.
//!
//! Shutdown order: the learner saves and stops, the bag is finished, then the DDS entities
//! are dropped, then the node (whose spinner is joined), then the participant, so RustDDS
//! removes every reader and writer while its event loop still runs.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use egtqc_core::checkpoint::SaveHook;
use egtqc_msgs::srv::{GetAction, Trigger};
use egtqc_msgs::{
    Clock, DiagnosticArray, Float64MultiArray, GetActionRequest, GetActionResponse, LearnerStatus,
    Observation, Time, TriggerRequest, TriggerResponse,
};
use egtqc_robot::RobotFile;
use egtqc_ros::clock::{NodeClock, USE_SIM_TIME};
use egtqc_ros::lifecycle::{self, LifecycleServer, State};
use egtqc_ros::params::TypedParams;
use egtqc_ros::qos::{control_loop_profile, default_profile};
use egtqc_ros::{
    diagnostics, open_context_in, topics, BagTopic, Network, NodeSetup, Recording, RecordingError,
    RosError, RosNode, Stop,
};
use ros2_client::QosProfile;
use ros2_client::{ParameterValue, Publisher, RmwRequestId, Server, Subscription};
use rustdds::mio1::{Events, Interest, Poll, Token};
use thiserror::Error;

use crate::fleet::edge::EdgeLink;
use crate::managed::{ConfigureError, ParamEffect, RobotPath, Session, SessionOptions};
use crate::online::{Control, OnlineLearner, Switches};
use crate::params::{PolicyParams, AUTOSTART_LOCKED};
use crate::robot_io::RobotShell;
use crate::serving::{Output, Serving};
use crate::summary::PolicySummary;

pub use crate::load::load;
pub use crate::params::default_save_dir;

/// Longest wait for DDS between two rounds of periodic work.
const POLL_PERIOD: Duration = Duration::from_millis(10);

/// A human's commands, in task units, that replace the policy's while they arrive (see
/// [`crate::serving`]).
pub const INTERVENTION: &str = "~/intervention";

/// `~/intervention`'s QoS: best effort, so that a reliable publisher (`ros2 topic pub`,
/// rclpy's default) and a best-effort one (a joystick node) both match; a human who thinks
/// they have taken over must not be silently unmatched. Only the latest message counts.
pub(crate) fn intervention_profile() -> QosProfile {
    default_profile().reliability_best_effort()
}

/// How the node is started.
#[derive(Clone, Debug)]
pub struct PolicyOptions {
    /// Expected task; must match the checkpoint's when given.
    pub task: Option<String>,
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
    /// Told of each stage of the online checkpoint's saves: the fault tests' hook, which
    /// `main` builds from `EGTQC_FAULT_SAVE_PAUSE`; `None` in normal use.
    pub save_hook: Option<Arc<dyn SaveHook>>,
    /// A robot file (`robot.…` parameters): the robot is read and commanded through the
    /// standard interfaces it names instead of `Observation` and `/egtqc/commands`.
    pub robot: Option<RobotFile>,
    /// The fleet's edge role ([`crate::fleet`]): this robot's id, under which its experience
    /// goes to the fleet learner, whose policy versions it serves. `None`: the node learns
    /// by itself.
    pub fleet_robot: Option<String>,
}

/// Why the node could not run.
#[derive(Debug, Error)]
pub enum NodeError {
    /// `autostart` could not configure the node (the checkpoint cannot be served, say).
    #[error(transparent)]
    Configure(#[from] ConfigureError),
    /// DDS, names, parameters or signals.
    #[error(transparent)]
    Ros(#[from] RosError),
    /// The session bag.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// `autostart` could not activate the node.
    #[error("autostart could not activate egtqc_policy")]
    Activate,
    /// Waiting for DDS events failed.
    #[error("waiting for DDS events")]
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
/// With `autostart` (the default) the checkpoint is loaded before DDS starts, so a bad one
/// stops the node with its error as before, and the node configures and activates itself;
/// without, it waits in `unconfigured` for a lifecycle manager.
///
/// # Errors
/// [`NodeError`]: bad parameters, DDS setup, the bag, or (with `autostart`) a checkpoint
/// that cannot be served.
pub fn run(opts: &PolicyOptions, setup: NodeSetup) -> Result<PolicySummary, NodeError> {
    let stop = Stop::install(opts.duration)?;
    let params = PolicyParams::from_specs(&setup.params)?;
    let autostart = params.autostart;
    let preloaded = if autostart {
        Some(Session::load(&params, opts.task.as_deref())?)
    } else {
        None
    };
    let session_options = SessionOptions {
        task: opts.task.clone(),
        seed: opts.seed,
        learner_threads: opts.learner_threads,
        sync_interval: opts.sync_interval,
        save_hook: opts.save_hook.clone(),
    };
    let mut session = Session::new(session_options, params, preloaded, Instant::now());
    // A checkpoint trained with `train.action_history` is served only through a robot file,
    // whose `action_history` term carries the commands an `Observation` does not.
    session.set_robot(RobotPath::of(opts.robot.as_ref()));
    // Declared before the shell: the participant outlives the entities (see the module docs).
    let context = open_context_in(opts.domain_id, &opts.network, &setup.fully_qualified_name())?;
    let mut shell = Shell::create(&context, setup, opts, session.use_sim_time())?;
    tracing::info!(
        "egtqc_policy {} on ROS domain {} ({:?}){}",
        shell.node.fully_qualified_name(),
        opts.domain_id,
        opts.network,
        if autostart {
            ""
        } else {
            ": unconfigured, waiting for a lifecycle `configure`"
        }
    );
    session.set_now(shell.clock.instant(Instant::now()));
    let clock = &shell.clock;
    let stamp = || clock.stamp_nanos(SystemTime::now());
    if autostart && !lifecycle::autostart(&mut shell.lifecycle, &mut session, stamp) {
        return Err(match session.take_failure() {
            Some(e) => e.into(),
            None => NodeError::Activate,
        });
    }
    shell.apply_effects(&mut session);
    shell.serve(&mut session, &stop)?;
    let mut summary = session.finish();
    summary.fleet = shell.fleet.as_ref().map(EdgeLink::totals);
    summary.recorded_messages = shell.close()?;
    Ok(summary)
}

/// The node's own bag: the commands it sent, its learner status and diagnostics (the
/// observations are in the bridge's bag), and the interventions it took: each marks the
/// control steps of the next `intervention_timeout` seconds as a human's (the commands
/// recorded beside them are what was sent).
struct PolicyBag {
    rec: Recording,
    commands: BagTopic<Float64MultiArray>,
    interventions: BagTopic<Float64MultiArray>,
    status: BagTopic<LearnerStatus>,
    diagnostics: BagTopic<DiagnosticArray>,
}

impl PolicyBag {
    fn create(dir: &Path) -> Result<Self, RecordingError> {
        let rec = Recording::create(dir)?;
        Ok(Self {
            commands: rec.topic(topics::COMMANDS)?,
            interventions: rec.topic(&format!("/{}/intervention", topics::POLICY_NODE))?,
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
const ROBOT: Token = Token(3);

/// The node's DDS entities. Field order is drop order: entities, then the node.
struct Shell {
    observations: Subscription<Observation>,
    interventions: Subscription<Float64MultiArray>,
    commands: Publisher<Float64MultiArray>,
    status: Publisher<LearnerStatus>,
    diagnostics: Publisher<DiagnosticArray>,
    get_action: Server<GetActionRequest, GetActionResponse>,
    save: Server<TriggerRequest, TriggerResponse>,
    lifecycle: LifecycleServer,
    clock_samples: Subscription<Clock>,
    /// Wall or simulated time (`use_sim_time`).
    clock: NodeClock,
    poll: Poll,
    events: Events,
    pending: Vec<PendingSave>,
    bag: Option<PolicyBag>,
    /// The robot of a robot file, in place of `Observation` and `/egtqc/commands`.
    robot: Option<RobotShell>,
    /// The edge role: experience to, and weights from, the fleet learner.
    fleet: Option<EdgeLink>,
    node: RosNode,
}

impl Shell {
    fn create(
        context: &ros2_client::Context,
        setup: NodeSetup,
        opts: &PolicyOptions,
        use_sim_time: bool,
    ) -> Result<Self, NodeError> {
        let bag_dir = opts
            .record
            .as_ref()
            .map(|dir| setup.bag_folder(dir, topics::POLICY_NODE));
        let mut node = RosNode::create(context, setup)?;
        node.lock_parameter(lifecycle::AUTOSTART, AUTOSTART_LOCKED);
        let mut observations = node.subscription(topics::OBSERVATION, default_profile())?;
        let interventions = node.subscription(INTERVENTION, intervention_profile())?;
        let commands = node.publisher(topics::COMMANDS, control_loop_profile())?;
        let status = node.publisher(topics::STATUS, default_profile())?;
        let diagnostics = node.publisher(topics::DIAGNOSTICS, default_profile())?;
        let mut get_action = node.server::<GetAction>(topics::GET_ACTION, default_profile())?;
        let mut save = node.server::<Trigger>(topics::SAVE_CHECKPOINT, default_profile())?;
        let lifecycle = LifecycleServer::create(&mut node)?;
        let clock_samples = node.subscription(topics::CLOCK, default_profile())?;
        let fleet = match &opts.fleet_robot {
            Some(robot) => Some(EdgeLink::create(&mut node, robot)?),
            None => None,
        };
        node.start_spinner()?;
        let bag = match &bag_dir {
            Some(dir) => Some(PolicyBag::create(dir)?),
            None => None,
        };
        let poll = Poll::new().map_err(NodeError::Poll)?;
        let registry = poll.registry();
        let robot = match &opts.robot {
            Some(file) => Some(RobotShell::create(
                &mut node,
                file.clone(),
                registry,
                ROBOT,
            )?),
            None => None,
        };
        registry
            .register(&mut observations, OBSERVATIONS, Interest::READABLE)
            .and_then(|()| registry.register(&mut get_action, GET_ACTION, Interest::READABLE))
            .and_then(|()| registry.register(&mut save, SAVE, Interest::READABLE))
            .map_err(NodeError::Poll)?;
        Ok(Self {
            observations,
            interventions,
            commands,
            status,
            diagnostics,
            get_action,
            save,
            lifecycle,
            clock_samples,
            clock: NodeClock::new(use_sim_time),
            poll,
            events: Events::with_capacity(64),
            pending: Vec::new(),
            bag,
            robot,
            fleet,
            node,
        })
    }

    /// Serves until `stop`.
    fn serve(&mut self, session: &mut Session, stop: &Stop) -> Result<(), NodeError> {
        while !stop.should_stop() {
            self.wait()?;
            self.follow_clock();
            let now = self.clock.instant(Instant::now());
            let stamp = self.clock.stamp(SystemTime::now());
            session.set_now(now);
            for change in self.node.parameter_changes() {
                if let Err(e) = session.set_parameter(&change.name, &change.value) {
                    tracing::warn!("parameter {} not applied: {e}", change.name);
                }
            }
            let clock = &self.clock;
            self.lifecycle
                .serve(session, || clock.stamp_nanos(SystemTime::now()));
            self.apply_effects(session);
            match session.live_mut() {
                Some(live) => {
                    let (serving, learner) = (&mut live.serving, &live.learner);
                    if let Some(snapshot) = learner.take_snapshot() {
                        serving.new_weights(snapshot);
                    }
                    if let Some(fleet) = &mut self.fleet {
                        fleet.take_weights(serving, &mut self.node);
                    }
                    self.take_interventions(serving, now);
                    match &mut self.robot {
                        Some(robot) => {
                            // `Observation`s are not this robot's: dropped.
                            while let Ok(Some(_)) | Err(_) = self.observations.take() {}
                            for taken in robot.take_joy(serving, now) {
                                if let Some(bag) = &mut self.bag {
                                    bag.rec.record(bag.interventions, &taken);
                                }
                            }
                            robot.take(&self.node, serving, now);
                        }
                        None => self.take_observations(serving, now),
                    }
                    self.apply(serving, learner);
                    self.answer_requests(serving);
                    self.take_saves(serving, learner);
                    serving.tick_at(now, stamp, || learner.stats());
                    self.apply(serving, learner);
                }
                None => self.unloaded(),
            }
            self.answer_pending_saves();
            if !session.is_active() && session.report_mut().due(now) {
                let state = self.lifecycle.state();
                self.publish_report(session, state, stamp);
            }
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

    /// Takes the `/clock` samples, and follows `use_sim_time` (ros2-client keeps that
    /// parameter to itself: its changes are read here rather than announced).
    fn follow_clock(&mut self) {
        if let Some(ParameterValue::Boolean(on)) = self.node.node().get_parameter(USE_SIM_TIME) {
            if on != self.clock.uses_sim_time() {
                tracing::info!(
                    "use_sim_time {on}: the node's clock is now {}",
                    if on { "/clock" } else { "the wall clock" }
                );
                self.clock.set_use_sim_time(on);
            }
        }
        let wall = Instant::now();
        loop {
            match self.clock_samples.take() {
                Ok(Some((sample, _))) => self.clock.on_clock(sample.clock, wall),
                Ok(None) => break,
                Err(e) => tracing::debug!("undecodable /clock sample: {e:?}"),
            }
        }
    }

    /// Makes the parameter changes the session asked for on the node itself.
    fn apply_effects(&mut self, session: &mut Session) {
        for effect in session.take_effects() {
            match effect {
                ParamEffect::Lock(name, reason) => self.node.lock_parameter(name, reason),
                ParamEffect::Unlock(name) => self.node.unlock_parameter(name),
                ParamEffect::Set(name, value) => {
                    if let Err(e) = self.node.node().set_parameter(name, value) {
                        tracing::warn!("could not set parameter {name}: {e}");
                    }
                }
            }
        }
    }

    /// Nothing is loaded (unconfigured or finalized): observations are dropped, requests
    /// refused with the reason.
    fn unloaded(&mut self) {
        while let Ok(Some(_)) | Err(_) = self.observations.take() {}
        while let Ok(Some(_)) | Err(_) = self.interventions.take() {}
        let state = self.lifecycle.state();
        let why = format!("egtqc_policy is {state} (lifecycle): no checkpoint is loaded");
        while let Ok(Some((id, _))) = self.get_action.receive_request() {
            let response = GetActionResponse::rejected(why.clone(), 0);
            if let Err(e) = self.get_action.send_response(id, response) {
                tracing::warn!("get_action response not sent: {e:?}");
            }
        }
        while let Ok(Some((id, _))) = self.save.receive_request() {
            let response = TriggerResponse {
                success: false,
                message: why.clone(),
            };
            if let Err(e) = self.save.send_response(id, response) {
                tracing::warn!("save_checkpoint response not sent: {e:?}");
            }
        }
    }

    /// The lifecycle entry of `/diagnostics` (while the node is not active).
    fn publish_report(&mut self, session: &mut Session, state: State, stamp: Time) {
        let array = diagnostics::array_at(stamp, vec![session.report_mut().status(state)]);
        if let Some(bag) = &mut self.bag {
            bag.rec.record(bag.diagnostics, &array);
        }
        let _ = self.diagnostics.publish(array);
    }

    /// Observations feed the core while it is active; otherwise they are dropped.
    fn take_observations(&mut self, serving: &mut Serving, now: Instant) {
        let active = serving.is_active();
        loop {
            match self.observations.take() {
                Ok(Some((msg, _))) if active => serving.observation(now, &msg),
                Ok(Some(_)) => {}
                Ok(None) => break,
                Err(e) if active => serving.undecodable_observation(now, &e),
                Err(_) => {}
            }
        }
    }

    /// Interventions feed the core (which ignores them while inactive); those it takes are
    /// recorded.
    fn take_interventions(&mut self, serving: &mut Serving, now: Instant) {
        loop {
            match self.interventions.take() {
                Ok(Some((msg, _))) => {
                    if serving.intervention(now, &msg) {
                        if let Some(bag) = &mut self.bag {
                            bag.rec.record(bag.interventions, &msg);
                        }
                    }
                }
                Ok(None) => break,
                Err(e) => serving.undecodable_intervention(now, &e),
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

    /// Checkpoint requests: handed to the learner, answered when it has written the files
    /// (see [`Shell::answer_pending_saves`]).
    fn take_saves(&mut self, serving: &Serving, learner: &OnlineLearner) {
        while let Ok(Some((id, _))) = self.save.receive_request() {
            let reply = learner.request_save(&serving.save_dir());
            self.pending.push(PendingSave { id, reply });
        }
    }

    /// Answers the checkpoint requests the learner has answered (or will never answer: it
    /// stopped, at `cleanup` say).
    fn answer_pending_saves(&mut self) {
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
        let (mut published, mut safe) = (0, 0);
        for output in serving.drain() {
            match output {
                Output::Command(command) => {
                    if let Some(bag) = &mut self.bag {
                        bag.rec.record(bag.commands, &command);
                    }
                    published += u64::from(self.send(command));
                }
                // Recorded like the policy's commands: a bag shows every command the robot got.
                Output::SafeCommand(zero) => {
                    if let Some(bag) = &mut self.bag {
                        bag.rec.record(bag.commands, &zero);
                    }
                    safe += u64::from(self.send(zero));
                }
                Output::Status(status) => {
                    if let Some(bag) = &mut self.bag {
                        bag.rec.record(bag.status, &status);
                    }
                    let _ = self.status.publish(status);
                }
                Output::Diagnostics(mut array) => {
                    let robot = self.robot.as_ref();
                    array
                        .status
                        .extend(robot.and_then(|r| r.diagnostic_status(topics::POLICY_NODE)));
                    if let Some(bag) = &mut self.bag {
                        bag.rec.record(bag.diagnostics, &array);
                    }
                    let _ = self.diagnostics.publish(array);
                }
                // An edge's learner is the fleet's; its own thread gets nothing to learn from.
                Output::Learn(event) => match &mut self.fleet {
                    Some(fleet) => fleet.send(&event),
                    None => {
                        learner.offer(event);
                    }
                },
                Output::Switches {
                    learning,
                    updates_per_step,
                    adaptive,
                } => {
                    learner.control(Control::Switches(Switches {
                        learning,
                        updates_per_step,
                        adaptive,
                    }));
                }
                Output::RollBack(order) => {
                    learner.control(Control::RollBack {
                        snapshot: order.snapshot,
                        epoch: order.epoch,
                    });
                }
                Output::RecentMix(mix) => {
                    learner.control(Control::RecentMix(mix));
                }
                Output::FreezeNormalization(frozen) => {
                    learner.control(Control::FreezeNormalization(frozen));
                }
            }
        }
        serving.commands_published(published);
        serving.safe_commands_published(safe);
    }

    /// A command (task units) to the robot: through the robot file's outputs when there is
    /// one, else on `/egtqc/commands`. Returns whether it was published.
    fn send(&mut self, command: Float64MultiArray) -> bool {
        match &mut self.robot {
            Some(robot) => robot.publish(
                &command,
                self.clock.stamp(SystemTime::now()),
                Instant::now(),
            ),
            None => self.commands.publish(command).is_ok(),
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::endpoints::{POLICY, WITHOUT_ROBOT_FILE, WITH_FLEET};
    use egtqc_ros::endpoints::{check_created, Endpoint};

    fn options(fleet_robot: Option<&str>) -> PolicyOptions {
        PolicyOptions {
            task: None,
            domain_id: 0,
            network: Network::Loopback,
            duration: None,
            record: None,
            seed: 0,
            learner_threads: 1,
            sync_interval: 1,
            save_hook: None,
            robot: None,
            fleet_robot: fleet_robot.map(str::to_string),
        }
    }

    /// The endpoint list the reference page shows is what the shell creates: names, types,
    /// QoS, with and without the fleet role (robot files name their own topics).
    #[test]
    fn the_shell_creates_what_its_endpoint_list_says() {
        let domain = 200 + (std::process::id() % 30) as u16;
        let context = open_context_in(domain, &Network::Loopback, "/egtqc_policy").unwrap();
        let mut list: Vec<Endpoint> = POLICY.to_vec();
        list.extend(lifecycle::ENDPOINTS);
        for fleet in [None, Some("robot0")] {
            let setup = NodeSetup {
                name: topics::POLICY_NODE.into(),
                namespace: "/".into(),
                remaps: Vec::new(),
                params: PolicyParams::declare("", &[], &[]),
            };
            let shell = Shell::create(&context, setup, &options(fleet), false).unwrap();
            let mut active = vec!["", WITHOUT_ROBOT_FILE];
            if fleet.is_some() {
                active.push(WITH_FLEET);
            }
            if let Err(problems) = check_created(shell.node.created(), &list, &active) {
                panic!("fleet {fleet:?}:\n{problems}");
            }
        }
    }
}
