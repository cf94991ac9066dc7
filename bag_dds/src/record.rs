//! `record`: subscribe to ROS topics as raw CDR and write them into a bag, like
//! `ros2 bag record`.
//!
//! Types come from the DDS graph, not from the command line: the recorder polls RustDDS's
//! discovery data once a second, so topics whose publishers start later are picked up. A
//! topic is subscribed once at least one writer of it is known, with the QoS that matches all
//! its known writers ([`Profile::for_writers`]). Schemas are the `ros2msg` texts egtqc_msgs
//! ships; a type it does not ship is still recorded, with an empty schema and a warning, so
//! the bytes are kept and `play` and `bag info` work (only schema-driven decoding, `bag echo`,
//! cannot read those topics).

use std::collections::{BTreeSet, HashMap};
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use egtqc_bag::{BagWriter, TopicId, WriteSummary, WriterOptions};
use egtqc_ros::Stop;
use rustdds::discovery::DiscoveredWriterData;
use rustdds::no_key::SimpleDataReader;
use rustdds::{DomainParticipant, QosPolicies, Subscriber, TopicKind};

use crate::error::BagDdsError;
use crate::names;
use crate::qos::Profile;
use crate::raw::{RawCdr, RawReaderAdapter};

/// How often the DDS graph is checked for new topics.
const DISCOVERY_PERIOD: Duration = Duration::from_secs(1);

/// Sleep between polls when no reader had data; bounds the added latency, not the rate.
const IDLE_SLEEP: Duration = Duration::from_millis(2);

/// History depth of the recorder's readers. Depth is local buffering on the reader side
/// (it does not affect matching), and keep-last 10 overflowed between two polls at a few
/// kHz; the bag still stores the profile with the ROS default depth.
const READER_DEPTH: u32 = 1000;

/// What to record, and where.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The bag folder to create (must not exist or be empty).
    pub output: PathBuf,
    /// ROS topic names (made absolute); ignored with `all`.
    pub topics: Vec<String>,
    /// Every ROS topic (`rt/...`) that appears, instead of `topics`.
    pub all: bool,
    /// How the bag is written: chunking, compression and flushing.
    pub writer: WriterOptions,
}

/// A topic being recorded.
struct Recorded {
    reader: SimpleDataReader<RawCdr, RawReaderAdapter>,
    id: TopicId,
    dds_type: String,
    /// What the reader requested (its depth aside).
    profile: Profile,
    /// Whether a writer the reader cannot hear was already reported.
    warned: bool,
}

/// The recorder's state between discovery polls.
struct Recorder<'a> {
    participant: &'a DomainParticipant,
    subscriber: Subscriber,
    options: &'a RecordOptions,
    wanted: BTreeSet<String>,
    recorded: HashMap<String, Recorded>,
    /// Topics already reported as not recordable, so each is logged once.
    refused: BTreeSet<String>,
}

/// Records until `stop` says so; returns what the finished bag holds (metadata.yaml is
/// written before this returns).
///
/// # Errors
/// [`BagDdsError::NoTopics`] without topics or `all`; bag creation/writing errors; DDS
/// entity creation errors.
pub fn record(
    participant: &DomainParticipant,
    options: &RecordOptions,
    stop: &Stop,
) -> Result<WriteSummary, BagDdsError> {
    if !options.all && options.topics.is_empty() {
        return Err(BagDdsError::NoTopics);
    }
    let mut writer = BagWriter::create(&options.output, options.writer.clone())?;
    let subscriber = participant
        .create_subscriber(&QosPolicies::qos_none())
        .map_err(|e| BagDdsError::create("subscriber", "", e))?;
    let mut recorder = Recorder {
        participant,
        subscriber,
        options,
        wanted: options
            .topics
            .iter()
            .map(|t| names::absolute_topic(t))
            .collect(),
        recorded: HashMap::new(),
        refused: BTreeSet::new(),
    };
    tracing::info!(
        bag = %options.output.display(),
        topics = ?recorder.wanted,
        all = options.all,
        "recording"
    );
    let mut next_discovery = Instant::now();
    loop {
        let stopping = stop.should_stop();
        if !stopping && Instant::now() >= next_discovery {
            recorder.discover(&mut writer)?;
            next_discovery = Instant::now() + DISCOVERY_PERIOD;
        }
        // One last drain after the stop request, so samples already received are kept.
        let taken = recorder.drain(&mut writer)?;
        if stopping {
            break;
        }
        if taken == 0 {
            writer.flush_if_due()?;
            std::thread::sleep(IDLE_SLEEP);
        }
    }
    let missing: Vec<&String> = recorder
        .wanted
        .iter()
        .filter(|t| !recorder.recorded.contains_key(*t))
        .collect();
    if !missing.is_empty() {
        tracing::warn!("never saw a publisher of {missing:?}: not in the bag");
    }
    let summary = writer.finish()?;
    tracing::info!(
        messages = summary.message_count,
        topics = ?summary.topics,
        bag = %summary.folder.display(),
        "recording finished"
    );
    Ok(summary)
}

impl Recorder<'_> {
    /// Subscribes to wanted topics that now have writers.
    fn discover(&mut self, writer: &mut BagWriter) -> Result<(), BagDdsError> {
        let writers = self.participant.discovered_writers();
        for topic in self.participant.discovered_topics() {
            let Some(name) = names::ros_topic(topic.topic_name()) else {
                continue;
            };
            if let Some(recorded) = self.recorded.get_mut(&name) {
                recorded.check_writers(&name, topic.type_name(), &writers, topic.topic_name());
                continue;
            }
            if self.refused.contains(&name) {
                continue;
            }
            if !self.options.all && !self.wanted.contains(&name) {
                continue;
            }
            let dds_name = topic.topic_name();
            let dds_type = topic.type_name();
            let mut offered = writers
                .iter()
                .filter(|w| &w.publication_topic_data.topic_name == dds_name)
                .peekable();
            if offered.peek().is_none() {
                continue; // only readers so far: wait for a writer and its QoS
            }
            let profile = Profile::for_writers(offered);
            let Some(type_name) = names::ros_type(dds_type) else {
                tracing::warn!(
                    "not recording {name}: DDS type `{dds_type}` is not a ROS message type"
                );
                self.refused.insert(name);
                continue;
            };
            let schema = match egtqc_msgs::schema_text(&type_name) {
                Ok(text) => text,
                Err(e) => {
                    tracing::warn!(
                        "{name}: no definition of `{type_name}` shipped ({e}); recording it \
                         with an empty schema (play and info work, echo cannot decode it)"
                    );
                    String::new()
                }
            };
            let qos = Profile {
                depth: READER_DEPTH,
                ..profile
            }
            .to_dds();
            let dds_topic = self
                .participant
                .create_topic(dds_name.clone(), dds_type.clone(), &qos, TopicKind::NoKey)
                .map_err(|e| BagDdsError::create("topic", &name, e))?;
            let reader = self
                .subscriber
                .create_simple_datareader_no_key::<RawCdr, RawReaderAdapter>(&dds_topic, Some(qos))
                .map_err(|e| BagDdsError::create("reader", &name, e))?;
            let id = writer.add_topic_raw(
                &name,
                &type_name,
                &schema,
                &profile.to_summary().to_yaml(),
            )?;
            tracing::info!(
                topic = %name,
                r#type = %type_name,
                reliable = profile.reliable,
                transient_local = profile.transient_local,
                "subscribed"
            );
            self.recorded.insert(
                name,
                Recorded {
                    reader,
                    id,
                    dds_type: dds_type.clone(),
                    profile,
                    warned: false,
                },
            );
        }
        Ok(())
    }

    /// Writes every sample waiting in the readers; returns how many.
    fn drain(&mut self, writer: &mut BagWriter) -> Result<usize, BagDdsError> {
        let mut taken = 0;
        for (name, topic) in &self.recorded {
            topic.reader.drain_read_notifications();
            loop {
                match topic.reader.try_take_one() {
                    Ok(Some(change)) => {
                        let payload = change.into_value().to_payload();
                        writer.write_serialized(topic.id, now_ns(), &payload)?;
                        taken += 1;
                    }
                    Ok(None) => break,
                    Err(e) => {
                        tracing::warn!("{name}: dropped a sample: {}", egtqc_ros::with_causes(&e));
                        break;
                    }
                }
            }
        }
        Ok(taken)
    }
}

/// Wall-clock receive time, rosbag2's log time.
impl Recorded {
    /// Reports (once) writers that appeared after the subscription and that its reader
    /// cannot hear: another type, or weaker QoS (best effort, volatile). DDS would silently
    /// not match them; the bag would then lack their messages without any sign.
    fn check_writers(
        &mut self,
        name: &str,
        dds_type: &str,
        writers: &[DiscoveredWriterData],
        dds_name: &str,
    ) {
        if self.warned {
            return;
        }
        let now = Profile::for_writers(
            writers
                .iter()
                .filter(|w| w.publication_topic_data.topic_name == dds_name),
        );
        let weaker = (self.profile.reliable && !now.reliable)
            || (self.profile.transient_local && !now.transient_local);
        if dds_type != self.dds_type {
            tracing::warn!(
                "{name}: a writer of type `{dds_type}` appeared; recording only `{}`",
                self.dds_type
            );
            self.warned = true;
        } else if weaker {
            tracing::warn!(
                "{name}: a writer offers weaker QoS (reliable: {}, transient local: {}) than \
                 the recorder subscribed with ({}, {}); its messages are not recorded",
                now.reliable,
                now.transient_local,
                self.profile.reliable,
                self.profile.transient_local
            );
            self.warned = true;
        }
    }
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}
