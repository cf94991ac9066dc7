//! The DDS shell of the bridge: entities, the loop that feeds commands and resets to the
//! [`Bridge`] and steps it when the [`Pacer`](crate::pacing::Pacer) says so, publishing (and
//! recording) what comes out.
//!
//! Shutdown order: the bag is finished, then the DDS entities are dropped, then the node
//! (whose spinner is joined), then the participant, so RustDDS removes every reader and
//! writer while its event loop still runs.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

use egtqc_bag::QosSummary;
use egtqc_msgs::robot::{Odometry, PointStamped, TwistStamped};
use egtqc_msgs::scene::{MarkerArray, TFMessage};
use egtqc_msgs::srv::Trigger;
use egtqc_msgs::{
    Clock, DiagnosticArray, Float64MultiArray, JointState, Observation, TriggerRequest,
    TriggerResponse,
};
use egtqc_ros::clock::{NodeClock, USE_SIM_TIME};
use egtqc_ros::lifecycle::{self, LifecycleServer};
use egtqc_ros::params::{ParamSpec, TypedParams};
use egtqc_ros::qos::{control_loop_profile, default_profile, latched_profile};
use egtqc_ros::{
    diagnostics, open_context_in, topics, BagTopic, Network, NodeSetup, Recording, RecordingError,
    RosNode, Stop, Throttle,
};
use egtqc_tasks::dynamics::Dynamics;
use ros2_client::{Publisher, Server, Subscription};

use crate::bridge::{Bridge, Waiting};
use crate::cartesian::CartesianCommand;
use crate::managed::{Managed, Sim};
use crate::pacing::Demand;
use crate::params::{self, BridgeParams, EpisodeEnd};
use crate::report::{diagnostics_message, BridgeSummary};
use crate::scene::{SceneFeed, MARKERS_TOPIC, TF_TOPIC};
use crate::standard::{standard_messages, CommandTopics, Interfaces, GOAL_TOPIC, ODOM_TOPIC};
use crate::task::BridgeError;
use egtqc_tasks::robot_file::{fetch_speed_per_action, REWARD_TOPIC};

/// How the bridge is started.
#[derive(Clone, Debug)]
pub struct BridgeOptions {
    /// Task to simulate.
    pub task: String,
    /// Seed of the first episode's reset (episode k uses seed + k).
    pub seed: u64,
    /// ROS domain.
    pub domain_id: u16,
    /// DDS interfaces.
    pub network: Network,
    /// Run time limit, if any.
    pub duration: Option<Duration>,
    /// Record the session into `DIR/sim_bridge`.
    pub record: Option<PathBuf>,
    /// egtqc's interfaces or only standard ones ([`Interfaces`]).
    pub interfaces: Interfaces,
}

/// The parameters `ros2 param` sees, with their defaults (see [`BridgeParams::declare`]).
pub fn parameters(realtime: bool, dynamics: &Dynamics) -> Vec<ParamSpec> {
    BridgeParams::declare(realtime, dynamics)
}

/// Runs the bridge until SIGINT/SIGTERM or the end of `opts.duration`.
///
/// The task is built with the `dynamics` parameter's shift (read-only from here on, see
/// [`params::freeze`]). With `autostart` (the default) it is built before DDS starts, so a
/// bad task stops the bridge with its error as before, and the node configures and
/// activates itself; without, it waits in `unconfigured` for a lifecycle manager.
///
/// # Errors
/// [`BridgeError`]: the task, the dynamics, the DDS entities, a bad parameter or the bag.
pub fn run(opts: &BridgeOptions, mut setup: NodeSetup) -> Result<BridgeSummary, BridgeError> {
    let mut params = BridgeParams::from_specs(&setup.params)?;
    params::freeze(&mut setup.params);
    let dynamics = params.dynamics;
    let mut managed = Managed::new(&opts.task, opts.seed, dynamics, Instant::now());
    if params.autostart {
        managed.preload(Instant::now())?;
    }
    let stop = Stop::install(opts.duration)?;
    // Declared before the shell: the participant outlives the entities (see the module docs).
    let context = open_context_in(opts.domain_id, &opts.network, &setup.fully_qualified_name())?;
    let mut shell = Shell::create(&context, setup, opts, &dynamics)?;
    tracing::info!(
        "sim_bridge {} on ROS domain {} ({:?}): task {}, dynamics {}{}",
        shell.node.fully_qualified_name(),
        opts.domain_id,
        opts.network,
        opts.task,
        dynamics,
        if params.autostart {
            ""
        } else {
            "; unconfigured, waiting for a lifecycle `configure`"
        }
    );
    // The bridge's own clock: with `use_sim_time`, the simulated time it publishes.
    let mut clock = NodeClock::new(params.use_sim_time);
    let stamp = |clock: &NodeClock| clock.stamp_nanos(SystemTime::now());
    if params.autostart
        && !lifecycle::autostart(&mut shell.lifecycle, &mut managed, || stamp(&clock))
    {
        return Err(managed.take_failure().unwrap_or(BridgeError::Activate));
    }
    while !stop.should_stop() {
        let now = Instant::now();
        shell.follow_use_sim_time(&mut clock);
        if let Some(sim_time) = managed.sim_time() {
            clock.on_clock(sim_time, now);
        }
        shell.lifecycle.serve(&mut managed, || stamp(&clock));
        shell.apply_parameter_changes(&mut params);
        let diagnostics_stamp = clock.stamp(SystemTime::now());
        let nap = match managed.active_sim() {
            Some(sim) => shell.active_round(sim, now, &params, &opts.task, diagnostics_stamp),
            None => {
                shell.idle();
                if managed.report_mut().due(now) {
                    let state = shell.lifecycle.state();
                    let status = managed.report_mut().status(state);
                    shell.publish_diagnostics(diagnostics::array_at(
                        diagnostics_stamp,
                        vec![status],
                    ));
                }
                IDLE_NAP
            }
        };
        std::thread::sleep(nap);
    }
    let failures = shell.failures;
    let recorded = shell.close()?;
    let mut summary = managed.finish();
    summary.publish_failures = failures;
    summary.recorded_messages = recorded.as_ref().map_or(0, |s| s.bag.message_count);
    summary.recording_dropped = recorded.as_ref().map_or(0, |s| s.dropped);
    Ok(summary)
}

/// How long the loop sleeps between looks while the bridge is not stepping.
const IDLE_NAP: Duration = Duration::from_millis(10);

/// The scene of `task` for `/tf` and the markers (with the sites' frames in standard mode);
/// `None` (logged) when it has none or its model does not load here, and the bridge runs
/// without them. A task without a MuJoCo model (Pendulum) is a normal run, so that is info,
/// not a warning: a clean demo prints no WARN.
fn scene_feed(task: &str, interfaces: Interfaces) -> Option<SceneFeed> {
    match SceneFeed::for_task(task) {
        Ok(Some(feed)) if interfaces == Interfaces::Standard => Some(feed.with_site_frames()),
        Ok(Some(feed)) => Some(feed),
        Ok(None) => {
            tracing::info!("task {task} has no MuJoCo model: no /tf or scene markers");
            None
        }
        Err(e) => {
            tracing::warn!(
                "no /tf or markers for task {task}: {}",
                egtqc_ros::with_causes(&e)
            );
            None
        }
    }
}

/// The session bag: what the bridge published and the commands it accepted.
struct BridgeBag {
    rec: Recording,
    observation: BagTopic<Observation>,
    joint_states: BagTopic<JointState>,
    clock: BagTopic<Clock>,
    commands: BagTopic<Float64MultiArray>,
    diagnostics: BagTopic<DiagnosticArray>,
    tf: BagTopic<TFMessage>,
    markers: BagTopic<MarkerArray>,
}

impl BridgeBag {
    /// Creates the bag; its metadata.yaml will hold `custom_data: {dynamics: <canonical>}`
    /// (`none` for the unshifted task).
    fn create(dir: &Path, dynamics: &Dynamics) -> Result<Self, RecordingError> {
        let mut rec = Recording::create(dir)?;
        rec.set_custom_data("dynamics", dynamics.to_string());
        Ok(Self {
            observation: rec.topic(topics::OBSERVATION)?,
            joint_states: rec.topic(topics::JOINT_STATES)?,
            clock: rec.topic(topics::CLOCK)?,
            commands: rec.topic(topics::COMMANDS)?,
            diagnostics: rec.topic(topics::DIAGNOSTICS)?,
            tf: rec.topic(TF_TOPIC)?,
            markers: rec.topic_with_qos(MARKERS_TOPIC, QosSummary::latched())?,
            rec,
        })
    }
}

/// The bridge's DDS entities. Field order is drop order: entities, then the node.
struct Shell {
    joint_states: Publisher<JointState>,
    observation: Publisher<Observation>,
    clock: Publisher<Clock>,
    diagnostics: Publisher<DiagnosticArray>,
    /// The whole action (egtqc's `/egtqc/commands`, a forward command controller), or a
    /// Fetch task's finger command in standard mode.
    commands: Subscription<Float64MultiArray>,
    /// A Fetch task in standard mode: the arm's twists and the pairing of the two parts.
    cartesian: Option<(Subscription<TwistStamped>, CartesianCommand)>,
    reset: Server<TriggerRequest, TriggerResponse>,
    tf: Publisher<TFMessage>,
    markers: Publisher<MarkerArray>,
    /// The task's scene for `/tf` and the markers; `None` without a MuJoCo model.
    scene: Option<SceneFeed>,
    bag: Option<BridgeBag>,
    /// Publishes that failed.
    failures: u64,
    publish_warn: Throttle,
    command_warn: Throttle,
    /// The lifecycle services and `~/transition_event`.
    lifecycle: LifecycleServer,
    /// With standard interfaces: the sensors' and the floating base's publishers, created
    /// at their first message; `None` with egtqc's.
    standard: Option<StandardPublishers>,
    node: RosNode,
}

/// What only `--interfaces standard` publishes.
#[derive(Default)]
struct StandardPublishers {
    /// `/sensors/<name>` and `/reward`, by topic.
    sensors: std::collections::BTreeMap<String, Publisher<Float64MultiArray>>,
    odometry: Option<Publisher<Odometry>>,
    goal: Option<Publisher<PointStamped>>,
}

impl Shell {
    fn create(
        context: &ros2_client::Context,
        setup: NodeSetup,
        opts: &BridgeOptions,
        dynamics: &Dynamics,
    ) -> Result<Self, BridgeError> {
        let bag_dir = opts
            .record
            .as_ref()
            .map(|dir| setup.bag_folder(dir, topics::SIM_BRIDGE_NODE));
        let mut node = RosNode::create(context, setup)?;
        let (command_topic, cartesian) = match (opts.interfaces, CommandTopics::of(&opts.task)) {
            (Interfaces::Egtqc, _) => (topics::COMMANDS.to_string(), None),
            (Interfaces::Standard, CommandTopics::Forward(topic)) => (topic, None),
            (Interfaces::Standard, CommandTopics::Cartesian { twist, gripper }) => {
                let twists = node.subscription(&twist, default_profile())?;
                (gripper, Some((twists, CartesianCommand::new())))
            }
        };
        let mut shell = Self {
            joint_states: node.publisher(topics::JOINT_STATES, control_loop_profile())?,
            observation: node.publisher(topics::OBSERVATION, control_loop_profile())?,
            clock: node.publisher(topics::CLOCK, control_loop_profile())?,
            diagnostics: node.publisher(topics::DIAGNOSTICS, default_profile())?,
            commands: node.subscription(&command_topic, default_profile())?,
            cartesian,
            reset: node.server::<Trigger>(topics::RESET, default_profile())?,
            tf: node.publisher(TF_TOPIC, control_loop_profile())?,
            markers: node.publisher(MARKERS_TOPIC, latched_profile())?,
            scene: scene_feed(&opts.task, opts.interfaces),
            bag: match &bag_dir {
                Some(dir) => Some(BridgeBag::create(dir, dynamics)?),
                None => None,
            },
            failures: 0,
            publish_warn: Throttle::new(Duration::from_secs(1)),
            command_warn: Throttle::new(Duration::from_secs(1)),
            lifecycle: LifecycleServer::create(&mut node)?,
            standard: (opts.interfaces == Interfaces::Standard).then(StandardPublishers::default),
            node,
        };
        shell.node.start_spinner()?;
        Ok(shell)
    }

    /// One round of an active bridge: what `activate` owes, commands, resets, the step when
    /// due, diagnostics; returns how long to sleep.
    fn active_round(
        &mut self,
        sim: &mut Sim,
        now: Instant,
        params: &BridgeParams,
        task: &str,
        stamp: egtqc_msgs::Time,
    ) -> Duration {
        if std::mem::take(&mut sim.announce) {
            self.publish_step(&sim.bridge, vec![sim.bridge.observation()]);
        }
        sim.bridge.set_hold(params.episode_end == EpisodeEnd::Hold);
        self.take_commands(&mut sim.bridge, now);
        let mut first = None;
        if self.serve_resets(&mut sim.bridge) && params.episode_end == EpisodeEnd::Hold {
            sim.pacer.defer(now, params);
            first = Some(sim.bridge.observation());
        }
        if sim.bridge.waiting() == Waiting::No {
            sim.reset_observation = None;
            let demand = Demand {
                fresh_command: sim.bridge.has_fresh_command(),
                controlled: sim.bridge.counters().commands_accepted > 0,
            };
            if sim.pacer.due(now, params, demand) {
                self.step(&mut sim.bridge, now, params.command_timeout);
                if sim.bridge.waiting() != Waiting::No {
                    // The episode's last state just went out: held, it goes out again a
                    // period later (a reset asked at once is answered before).
                    sim.pacer.defer(now, params);
                }
            }
        } else if sim.pacer.held_due(now, params) {
            // Holding (`episode_end:=hold`): the state again, not stepped; the reset's
            // `Observation` once, with the first of these.
            let first = sim.reset_observation.take().into_iter().collect();
            self.publish_step(&sim.bridge, first);
        }
        if first.is_some() {
            sim.reset_observation = first;
        }
        if sim.pacer.diagnostics_due(now) {
            let mut array = diagnostics_message(
                &sim.bridge,
                task,
                sim.pacer.timing(),
                self.failures,
                params.realtime,
                &params.dynamics,
            );
            array.header.stamp = stamp;
            self.publish_diagnostics(array);
        }
        sim.pacer.nap(Instant::now(), params)
    }

    /// Follows `use_sim_time` (ros2-client keeps that parameter to itself: its changes are
    /// read here rather than announced).
    fn follow_use_sim_time(&self, clock: &mut NodeClock) {
        if let Some(ros2_client::ParameterValue::Boolean(on)) =
            self.node.node().get_parameter(USE_SIM_TIME)
        {
            clock.set_use_sim_time(on);
        }
    }

    /// Not stepping (unconfigured, inactive or finalized): commands are dropped, resets
    /// refused with the reason.
    fn idle(&mut self) {
        while let Ok(Some(_)) | Err(_) = self.commands.take() {}
        if let Some((twists, pairing)) = &mut self.cartesian {
            while let Ok(Some(_)) | Err(_) = twists.take() {}
            *pairing = CartesianCommand::new();
        }
        while let Ok(Some((id, _))) = self.reset.receive_request() {
            let response = TriggerResponse {
                success: false,
                message: format!(
                    "sim_bridge is {} (lifecycle): activate it to step and reset",
                    self.lifecycle.state()
                ),
            };
            if let Err(e) = self.reset.send_response(id, response) {
                tracing::warn!("reset response not sent: {e:?}");
            }
        }
    }

    /// Every command that arrived, in order (recorded whether or not the bridge takes it).
    fn take_commands(&mut self, bridge: &mut Bridge, now: Instant) {
        if self.cartesian.is_some() {
            self.take_cartesian(bridge, now);
            return;
        }
        loop {
            match self.commands.take() {
                Ok(Some((msg, _))) => {
                    if let Some(bag) = &mut self.bag {
                        bag.rec.record(bag.commands, &msg);
                    }
                    if let Err(e) = bridge.offer_command(&msg.data, now) {
                        if let Some(n) = self.command_warn.allow(now) {
                            tracing::warn!(
                                "rejected command ({n} more suppressed): {}",
                                egtqc_ros::with_causes(&e)
                            );
                        }
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    bridge.count_malformed();
                    if let Some(n) = self.command_warn.allow(now) {
                        tracing::warn!("undecodable command ({n} more suppressed): {e:?}");
                    }
                }
            }
        }
    }

    /// A Fetch task's twists and finger commands, paired into actions ([`crate::cartesian`]):
    /// a refused part is counted and logged; a complete action is recorded and offered.
    fn take_cartesian(&mut self, bridge: &mut Bridge, now: Instant) {
        let Some((twists, pairing)) = &mut self.cartesian else {
            return;
        };
        let mut refused = Vec::new();
        loop {
            match twists.take() {
                Ok(Some((msg, _))) => refused.extend(pairing.on_twist(&msg, now).err()),
                Ok(None) => break,
                Err(e) => {
                    bridge.count_malformed();
                    tracing::debug!("undecodable twist: {e:?}");
                }
            }
        }
        let task = bridge.env().spec().name.clone();
        loop {
            match self.commands.take() {
                Ok(Some((msg, _))) => {
                    refused.extend(pairing.on_gripper(&msg.data, &task, now).err());
                }
                Ok(None) => break,
                Err(e) => {
                    bridge.count_malformed();
                    tracing::debug!("undecodable gripper command: {e:?}");
                }
            }
        }
        let speed = fetch_speed_per_action(bridge.env().control_timestep());
        let action = pairing.ready(now, speed);
        for e in &refused {
            bridge.count_refused(e);
            if let Some(n) = self.command_warn.allow(now) {
                tracing::warn!("rejected command ({n} more suppressed): {e}");
            }
        }
        if let Some(action) = action {
            let msg = Float64MultiArray::from_vec(action.to_vec());
            if let Some(bag) = &mut self.bag {
                bag.rec.record(bag.commands, &msg);
            }
            if let Err(e) = bridge.offer_command(&msg.data, now) {
                if let Some(n) = self.command_warn.allow(now) {
                    tracing::warn!("rejected command ({n} more suppressed): {e}");
                }
            }
        }
    }

    /// `reset` requests: a new episode each, answered with its number; returns whether one
    /// came. The first observation goes out at once, or, holding at episodes' ends, after
    /// the answer with the held state (a robot that waits for its reset publishes its new
    /// state after it answered, so a node that asked takes no stale state as the first).
    fn serve_resets(&mut self, bridge: &mut Bridge) -> bool {
        let mut served = false;
        while let Ok(Some((id, _))) = self.reset.receive_request() {
            served = true;
            let first = bridge.reset();
            let episode = first.episode;
            if bridge.waiting() == Waiting::No {
                self.publish_step(bridge, vec![first]);
            }
            let response = TriggerResponse {
                success: true,
                message: format!("started episode {episode}"),
            };
            if let Err(e) = self.reset.send_response(id, response) {
                tracing::warn!("reset response not sent: {e:?}");
            }
        }
        served
    }

    fn apply_parameter_changes(&self, params: &mut BridgeParams) {
        for change in self.node.parameter_changes() {
            if let Err(e) = params.set(&change.name, &change.value) {
                tracing::warn!("parameter {} not applied: {e}", change.name);
            }
        }
    }

    /// One control step; a failing step starts a new episode.
    fn step(&mut self, bridge: &mut Bridge, now: Instant, timeout: Duration) {
        match bridge.step(now, timeout) {
            Ok(observations) => self.publish_step(bridge, observations),
            Err(e) => {
                tracing::error!(
                    "task step failed, starting a new episode: {}",
                    egtqc_ros::with_causes(&e)
                );
                let first = bridge.reset();
                self.publish_step(bridge, vec![first]);
            }
        }
    }

    /// The observations of a step, then `/joint_states` and `/clock` of the state after it
    /// (with standard interfaces: the sensors, odometry and `/tf` first, `/joint_states` last).
    fn publish_step(&mut self, bridge: &Bridge, observations: Vec<Observation>) {
        let joints = bridge.joint_state();
        let clock = bridge.clock();
        if let Some(bag) = &mut self.bag {
            for obs in &observations {
                bag.rec.record(bag.observation, obs);
            }
            bag.rec.record(bag.joint_states, &joints);
            bag.rec.record(bag.clock, &clock);
        }
        let standard = self.standard.is_some();
        if standard {
            // A robot's step is closed by its `/joint_states` (what the policy node's robot
            // file paces on): everything else of the step goes out first.
            // The reward of the step the published state follows (0 after a reset).
            let reward = observations.last().map_or(0.0, |o| o.reward);
            self.publish_standard(bridge, clock.clock, reward);
            self.publish_scene(bridge, clock.clock);
        } else {
            for obs in observations {
                let r = self.observation.publish(obs).map_err(|e| format!("{e:?}"));
                self.check(r, topics::OBSERVATION);
            }
        }
        let r = self
            .joint_states
            .publish(joints)
            .map_err(|e| format!("{e:?}"));
        self.check(r, topics::JOINT_STATES);
        let r = self.clock.publish(clock).map_err(|e| format!("{e:?}"));
        self.check(r, topics::CLOCK);
        if !standard {
            self.publish_scene(bridge, clock.clock);
        }
    }

    /// With standard interfaces: every sensor on `/sensors/<name>`, the step's `reward` on
    /// `/reward`, the floating base on `/odom` and the goal on `/goal`, of the state after the
    /// step (stamped like `/clock`).
    fn publish_standard(&mut self, bridge: &Bridge, stamp: egtqc_msgs::Time, reward: f64) {
        let Some(standard) = &mut self.standard else {
            return;
        };
        let messages = standard_messages(bridge.env(), stamp, reward);
        let mut results = Vec::new();
        let reward = (REWARD_TOPIC.to_string(), messages.reward);
        for (topic, array) in messages.sensors.into_iter().chain([reward]) {
            if !standard.sensors.contains_key(&topic) {
                match self.node.publisher(&topic, control_loop_profile()) {
                    Ok(p) => {
                        standard.sensors.insert(topic.clone(), p);
                    }
                    Err(e) => {
                        results.push((topic, Err(e.to_string())));
                        continue;
                    }
                }
            }
            let r = standard.sensors[&topic]
                .publish(array)
                .map_err(|e| format!("{e:?}"));
            results.push((topic, r));
        }
        if let Some(odometry) = messages.odometry {
            if standard.odometry.is_none() {
                match self.node.publisher(ODOM_TOPIC, control_loop_profile()) {
                    Ok(p) => standard.odometry = Some(p),
                    Err(e) => results.push((ODOM_TOPIC.into(), Err(e.to_string()))),
                }
            }
            if let Some(p) = &standard.odometry {
                let r = p.publish(odometry).map_err(|e| format!("{e:?}"));
                results.push((ODOM_TOPIC.into(), r));
            }
        }
        if let Some(goal) = messages.goal {
            if standard.goal.is_none() {
                match self.node.publisher(GOAL_TOPIC, control_loop_profile()) {
                    Ok(p) => standard.goal = Some(p),
                    Err(e) => results.push((GOAL_TOPIC.into(), Err(e.to_string()))),
                }
            }
            if let Some(p) = &standard.goal {
                let r = p.publish(goal).map_err(|e| format!("{e:?}"));
                results.push((GOAL_TOPIC.into(), r));
            }
        }
        for (topic, r) in results {
            self.check(r, &topic);
        }
    }

    /// `/tf` of the state after a step (stamped like `/clock`), and the markers when due.
    fn publish_scene(&mut self, bridge: &Bridge, stamp: egtqc_msgs::Time) {
        let (Some(scene), Some(state)) = (&mut self.scene, bridge.env().snapshot()) else {
            return;
        };
        let out = match scene.update(&state, stamp) {
            Ok(out) => out,
            Err(e) => {
                if let Some(n) = self.publish_warn.allow(Instant::now()) {
                    tracing::warn!(
                        "no /tf for this state ({n} more suppressed): {}",
                        egtqc_ros::with_causes(&e)
                    );
                }
                return;
            }
        };
        if let Some(bag) = &mut self.bag {
            bag.rec.record(bag.tf, &out.tf);
            if let Some(markers) = &out.markers {
                bag.rec.record(bag.markers, markers);
            }
        }
        let r = self.tf.publish(out.tf).map_err(|e| format!("{e:?}"));
        self.check(r, TF_TOPIC);
        if let Some(markers) = out.markers {
            let r = self.markers.publish(markers).map_err(|e| format!("{e:?}"));
            self.check(r, MARKERS_TOPIC);
        }
    }

    fn publish_diagnostics(&mut self, array: DiagnosticArray) {
        if let Some(bag) = &mut self.bag {
            bag.rec.record(bag.diagnostics, &array);
        }
        if let Err(e) = self.diagnostics.publish(array) {
            tracing::debug!("diagnostics not published: {e:?}");
        }
    }

    fn check(&mut self, result: Result<(), String>, topic: &str) {
        if let Err(e) = result {
            self.failures += 1;
            if let Some(n) = self.publish_warn.allow(Instant::now()) {
                tracing::warn!("publishing on {topic} failed ({n} more suppressed): {e}");
            }
        }
    }

    /// Finishes the bag, then drops the entities and the node in order.
    fn close(mut self) -> Result<Option<egtqc_bag::RecordStats>, BridgeError> {
        let recorded = match self.bag.take() {
            Some(bag) => Some(bag.rec.finish()?),
            None => None,
        };
        drop(self);
        Ok(recorded)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::endpoints::{
        BRIDGE, WITH_EGTQC_INTERFACES, WITH_STANDARD_FETCH, WITH_STANDARD_INTERFACES,
    };
    use egtqc_bag::BagReader;
    use egtqc_ros::endpoints::{check_created, Endpoint};

    /// The endpoint list the reference page shows is what the shell creates: names, types,
    /// QoS, with either interfaces (the standard sensors come with the first step).
    #[test]
    fn the_shell_creates_what_its_endpoint_list_says() {
        // ROS domains end at 232 (RustDDS overflows its port arithmetic above).
        let domain = 210 + (std::process::id() % 20) as u16;
        let context = open_context_in(domain, &Network::Loopback, "/sim_bridge").unwrap();
        let mut list: Vec<Endpoint> = BRIDGE.to_vec();
        list.extend(lifecycle::ENDPOINTS);
        for (interfaces, task, when) in [
            (Interfaces::Egtqc, "pendulum", WITH_EGTQC_INTERFACES),
            (Interfaces::Standard, "pendulum", WITH_STANDARD_INTERFACES),
            (Interfaces::Standard, "fetch:reach", WITH_STANDARD_FETCH),
        ] {
            let setup = NodeSetup {
                name: topics::SIM_BRIDGE_NODE.into(),
                namespace: "/".into(),
                remaps: Vec::new(),
                params: parameters(true, &Dynamics::default()),
            };
            let opts = BridgeOptions {
                task: task.into(),
                seed: 0,
                domain_id: domain,
                network: Network::Loopback,
                duration: None,
                record: None,
                interfaces,
            };
            let shell = Shell::create(&context, setup, &opts, &Dynamics::default()).unwrap();
            if let Err(problems) = check_created(shell.node.created(), &list, &["", when]) {
                panic!("{interfaces:?}:\n{problems}");
            }
        }
    }

    #[test]
    fn the_bag_metadata_names_the_dynamics() {
        let dir = tempfile::tempdir().unwrap();
        for (name, text) in [("shifted", "friction=0.5,mass=2"), ("plain", "")] {
            let dynamics: Dynamics = text.parse().unwrap();
            let bag = dir.path().join(name);
            let mut b = BridgeBag::create(&bag, &dynamics).unwrap();
            b.rec
                .record(b.commands, &Float64MultiArray::from_vec(vec![0.5]));
            b.rec.finish().unwrap();
            let reader = BagReader::open(&bag).unwrap();
            let custom = reader.metadata().unwrap().custom_data.clone().unwrap();
            let want = if text.is_empty() {
                "none"
            } else {
                "mass=2,friction=0.5"
            };
            assert_eq!(custom["dynamics"], want);
            assert_eq!(custom["dynamics"].parse::<Dynamics>().unwrap(), dynamics);
        }
    }
}
