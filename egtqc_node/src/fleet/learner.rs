//! The fleet learner (`egtqc_learner`): the learner thread of the policy node
//! ([`OnlineLearner`]) fed by every edge's experience over DDS ([`super::intake`]), publishing
//! each new snapshot as a policy version ([`super::weights`]), with its counts per robot in
//! `/diagnostics` and in the summary it prints on exit.
//!
//! It learns from the start (there is no robot to wait for), at the update-to-data ratio it
//! is given, over the fleet's transitions together; it autosaves like the node
//! (`--autosave-dir`), and a restart from that autosave (`--checkpoint` pointing at it)
//! continues the training. On exit it saves to `--save-directory`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use egtqc_core::run_config::NotServable;
use egtqc_msgs::{
    DiagnosticArray, DiagnosticLevel, Experience, Header, KeyValue, PolicyWeights, Time,
};
use egtqc_ros::qos::default_profile;
use egtqc_ros::{
    diagnostics, open_context_in, topics, Network, NodeSetup, RosError, RosNode, Stop,
};
use egtqc_summary::FleetLearnerSummary;
use rustdds::mio1::{Events, Interest, Poll, Token};

use super::intake::Intake;
use super::weights::{self, encode};
use super::{experience_profile, policy_profile, EXPERIENCE, POLICY};
use crate::load::{load, memory, LoadError};
use crate::online::{AutosavePlan, Lineage, OnlineLearner, OnlineOptions};
use crate::policy::Snapshot;
use crate::transitions::Event;

/// The learner's node name.
pub const LEARNER_NODE: &str = "egtqc_learner";
/// Period of `/diagnostics`.
const DIAGNOSTICS_PERIOD: Duration = Duration::from_secs(1);
/// Longest wait for experience between two looks at the learner's snapshots.
const POLL_PERIOD: Duration = Duration::from_millis(10);
/// Longest wait for the exit save.
const SAVE_LIMIT: Duration = Duration::from_secs(120);

/// How the learner is started.
#[derive(Clone, Debug)]
pub struct LearnerOptions {
    /// The checkpoint the fleet starts from (or an autosave of this learner).
    pub checkpoint: PathBuf,
    /// ROS domain.
    pub domain_id: u16,
    /// DDS interfaces.
    pub network: Network,
    /// Run time limit, if any.
    pub duration: Option<Duration>,
    /// Seed of the learner's minibatches.
    pub seed: u64,
    /// Threads of the learner's matrix products.
    pub threads: usize,
    /// A new version is published every this many updates.
    pub sync_interval: u64,
    /// Gradient updates per stored transition.
    pub updates_per_step: u64,
    /// Autosave (off when its folder is empty).
    pub autosave: AutosavePlan,
    /// Where the exit save goes (`None`: no exit save).
    pub save_directory: Option<PathBuf>,
}

/// Why the learner could not run.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// The checkpoint.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// A checkpoint trained with wrappers the edges cannot undo on their robots (they refuse
    /// it too, so no robot would stream its steps).
    #[error(transparent)]
    NotServable(#[from] NotServable),
    /// DDS, names, signals.
    #[error(transparent)]
    Ros(#[from] RosError),
    /// The learner thread or the poll.
    #[error("{what}")]
    Io {
        /// What failed.
        what: &'static str,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

const EXPERIENCE_TOKEN: Token = Token(0);

/// Runs the learner until SIGINT/SIGTERM or the end of `opts.duration`.
///
/// # Errors
/// [`LearnerError`]: a checkpoint that cannot be loaded, DDS setup.
pub fn run(opts: &LearnerOptions, setup: NodeSetup) -> Result<FleetLearnerSummary, LearnerError> {
    let stop = Stop::install(opts.duration)?;
    let loaded = load(&opts.checkpoint, None)?;
    let (mut ckpt, interface) = (loaded.checkpoint, loaded.interface);
    // The edges turn their robots' steps into the policy's (`policy_steps`): what they
    // stream is the trained task's, as the memory here is.
    ckpt.meta.config.train.servable()?;
    let (spec, goal_dim) = (interface.spec(), interface.goal_dim().unwrap_or(0));
    let config = ckpt.meta.config.clone();
    let memory = memory(&mut ckpt, &interface);
    let online = OnlineOptions {
        autosave: opts.autosave.clone(),
        lineage: Lineage {
            origin: ckpt.meta.model_checksum.clone(),
            transitions: 0,
            events: 0,
        },
        replay: Default::default(),
        initial_version: 1,
        learning: true,
        updates_per_step: opts.updates_per_step,
        adaptive: false,
        recent_mix: None,
        freeze_normalization: false,
        sync_interval: opts.sync_interval,
        threads: opts.threads,
        channel: 4096,
        seed: opts.seed ^ 0x5eed,
        save_hook: None,
    };
    let task = interface.name.clone();
    tracing::info!(
        "fleet learner for {task}: {} stored transitions to start with",
        memory.len()
    );
    // The chunking of every version, and the history depth that holds one whole.
    let chunk_bytes = weights::chunk_bytes();
    let chunks = weights::chunks_per_version(&Snapshot::of(&ckpt.learner, 1), chunk_bytes);
    let learner = OnlineLearner::spawn(ckpt.learner, memory, config, interface, online).map_err(
        |source| LearnerError::Io {
            what: "starting the learner thread",
            source,
        },
    )?;
    let context = open_context_in(opts.domain_id, &opts.network, &setup.fully_qualified_name())?;
    let mut node = RosNode::create(&context, setup)?;
    let (mut experience, weights, diagnostics_pub) = create_entities(&mut node, chunks)?;
    node.start_spinner()?;
    let mut poll = Poll::new().map_err(|source| LearnerError::Io {
        what: "creating the poll",
        source,
    })?;
    poll.registry()
        .register(&mut experience, EXPERIENCE_TOKEN, Interest::READABLE)
        .map_err(|source| LearnerError::Io {
            what: "waiting on the experience topic",
            source,
        })?;
    let mut events = Events::with_capacity(16);
    let mut intake = Intake::new(spec, goal_dim);
    let mut summary = FleetLearnerSummary::default();
    let mut next_diagnostics = Instant::now();
    // A new id each start, so edges serve a restarted learner's versions (counted from 1
    // again) rather than wait for it to pass the count they serve.
    let session = format!(
        "{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos())
    );
    tracing::info!(
        "{LEARNER_NODE} on ROS domain {}: taking {EXPERIENCE}, publishing {POLICY}",
        opts.domain_id
    );
    while !stop.should_stop() {
        if let Err(e) = poll.poll(&mut events, Some(POLL_PERIOD)) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(LearnerError::Io {
                    what: "waiting for DDS events",
                    source: e,
                });
            }
        }
        while let Ok(Some((msg, _))) = experience.take() {
            let (robot, handed) = intake.offer(msg);
            for event in handed {
                let transition = matches!(event, Event::Transition(_));
                let taken = learner.offer(event);
                if transition {
                    intake.handed(&robot, taken);
                }
            }
        }
        if let Some(snapshot) = learner.take_snapshot() {
            let chunks = encode(&snapshot, &task, &session, chunk_bytes);
            let published = chunks.into_iter().all(|c| weights.publish(c).is_ok());
            if published {
                summary.versions_published += 1;
                summary.policy_version = snapshot.version;
            } else {
                tracing::warn!("policy version {} not published whole", snapshot.version);
            }
        }
        if Instant::now() >= next_diagnostics {
            next_diagnostics = Instant::now() + DIAGNOSTICS_PERIOD;
            let array = diagnostics_of(&intake, &task, summary.policy_version);
            let _ = diagnostics_pub.publish(array);
        }
    }
    let stats = learner.settled_stats(SAVE_LIMIT);
    summary.learner = stats.totals();
    summary.robots = intake.counts();
    if let Some(dir) = &opts.save_directory {
        summary.saved_checkpoint =
            learner.save_and_wait(dir, SAVE_LIMIT, "the fleet learner's checkpoint");
    }
    learner.stop();
    drop((experience, weights, diagnostics_pub));
    drop(node);
    Ok(summary)
}

/// `/diagnostics`: one entry per robot with its counts.
fn diagnostics_of(intake: &Intake, task: &str, version: u64) -> DiagnosticArray {
    let status = intake
        .counts()
        .into_iter()
        .map(|(robot, c)| {
            let level = if c.missing + c.refused + c.dropped > 0 {
                DiagnosticLevel::Warn
            } else {
                DiagnosticLevel::Ok
            };
            let values = vec![
                KeyValue::new("task", task),
                KeyValue::new("policy_version", version),
                KeyValue::new("received", c.received),
                KeyValue::new("stored", c.stored),
                KeyValue::new("dropped", c.dropped),
                KeyValue::new("gaps", c.gaps),
                KeyValue::new("missing", c.missing),
                KeyValue::new("duplicates", c.duplicates),
                KeyValue::new("refused", c.refused),
                KeyValue::new("restarts", c.restarts),
                KeyValue::new("held", c.held),
            ];
            let message = format!(
                "{} stored, {} missing, {} refused",
                c.stored, c.missing, c.refused
            );
            diagnostics::status(
                level,
                &format!("{LEARNER_NODE}: robot {robot}"),
                message,
                &robot,
                values,
            )
        })
        .collect();
    DiagnosticArray {
        header: Header::new(Time::now(), ""),
        status,
    }
}

/// The learner's topics: the edges' experience in, the policy versions and diagnostics out.
type Entities = (
    ros2_client::Subscription<Experience>,
    ros2_client::Publisher<PolicyWeights>,
    ros2_client::Publisher<DiagnosticArray>,
);

/// Creates the learner's topics (listed in [`crate::endpoints::LEARNER`]), the versions'
/// `chunks` deep: one whole version.
fn create_entities(node: &mut RosNode, chunks: usize) -> Result<Entities, RosError> {
    let experience = node.subscription::<Experience>(EXPERIENCE, experience_profile())?;
    let weights = node.publisher::<PolicyWeights>(POLICY, policy_profile(chunks))?;
    let diagnostics = node.publisher::<DiagnosticArray>(topics::DIAGNOSTICS, default_profile())?;
    Ok((experience, weights, diagnostics))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The endpoint list the reference page shows is what the learner creates.
    #[test]
    fn the_learner_creates_what_its_endpoint_list_says() {
        // ROS domains end at 232 (RustDDS overflows its port arithmetic above).
        let domain = 170 + (std::process::id() % 20) as u16;
        let context = open_context_in(domain, &Network::Loopback, "/egtqc_learner").unwrap();
        let setup = NodeSetup {
            name: LEARNER_NODE.into(),
            namespace: "/".into(),
            remaps: Vec::new(),
            params: Vec::new(),
        };
        let mut node = RosNode::create(&context, setup).unwrap();
        let entities = create_entities(&mut node, 3).unwrap();
        let created = node.created().to_vec();
        drop(entities);
        let list = crate::endpoints::LEARNER;
        if let Err(problems) = egtqc_ros::endpoints::check_created(&created, &list, &[""]) {
            panic!("{problems}");
        }
    }
}
