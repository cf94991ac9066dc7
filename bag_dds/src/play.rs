//! `play`: republish a bag's messages onto DDS, raw CDR, at the recorded pace, like
//! `ros2 bag play`.
//!
//! Each topic gets a writer with the bag's type name and its first offered QoS profile.
//! Message `i` goes out `(log_time_i - log_time_0) / rate` after the start, so inter-message
//! gaps are preserved; a slow subscriber only delays later messages, it never bunches them.
//! Writers of reliable topics wait (bounded) for acknowledgements before the process exits,
//! so the last messages are not lost when the player quits right after sending them.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use egtqc_bag::{BagReader, TopicInfo};
use egtqc_ros::Stop;
use rustdds::no_key::DataWriter;
use rustdds::{DomainParticipant, Publisher, QosPolicies, Timestamp, TopicKind};

use crate::error::BagDdsError;
use crate::names;
use crate::qos::Profile;
use crate::raw::{RawBeWriterAdapter, RawCdr, RawLeWriterAdapter};

/// The slowest `--rate`.
pub const MIN_RATE: f64 = 1e-3;
/// The fastest `--rate`; with [`MIN_RATE`] it keeps every scaled offset a valid `Duration`.
pub const MAX_RATE: f64 = 1e6;

/// Longest wait for subscribers to acknowledge the last messages of reliable topics.
const ACK_WAIT: Duration = Duration::from_secs(2);

/// How to play.
#[derive(Debug, Clone)]
pub struct PlayOptions {
    /// The bag to play: its folder or its `.mcap` file.
    pub bag: PathBuf,
    /// Speed factor: 2.0 plays twice as fast.
    pub rate: f64,
    /// Start over at the end until stopped.
    pub looped: bool,
    /// Only these topics (absolute names); all when empty.
    pub topics: Vec<String>,
    /// Before the first message, wait until every topic has this many subscribers (at most
    /// `wait_timeout`): DDS discovery takes a moment, and volatile messages sent before a
    /// subscriber matched are gone for it. 0: do not wait.
    pub wait_for_subscribers: usize,
    /// Longest wait for `wait_for_subscribers`; playback then starts anyway, with a warning.
    pub wait_timeout: Duration,
    /// Sleep this long before the first message (`ros2 bag play --delay`).
    pub delay: Duration,
}

/// What a playback did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PlayReport {
    /// Messages written to DDS, over all passes.
    pub published: u64,
    /// Messages not sent: unsupported encoding, too short, or the write failed.
    pub skipped: u64,
    /// Passes over the bag (more than one with `looped`).
    pub passes: u64,
}

/// One topic's writers: RustDDS fixes the encapsulation per writer type, so a
/// big-endian writer is made only if a big-endian message shows up.
struct TopicWriters {
    name: String,
    dds_name: String,
    dds_type: String,
    qos: QosPolicies,
    le: DataWriter<RawCdr, RawLeWriterAdapter>,
    be: Option<DataWriter<RawCdr, RawBeWriterAdapter>>,
    reliable: bool,
}

/// Plays the bag until its end (or, looped, until `stop`).
///
/// # Errors
/// The bag cannot be opened, a requested topic is not in it, a type name is malformed, a
/// DDS entity cannot be created, or the rate is not positive.
pub fn play(
    participant: &DomainParticipant,
    options: &PlayOptions,
    stop: &Stop,
) -> Result<PlayReport, BagDdsError> {
    // Bounded so that every scaled offset stays a valid Duration/Instant.
    if !(MIN_RATE..=MAX_RATE).contains(&options.rate) {
        return Err(BagDdsError::Rate(options.rate));
    }
    let reader = BagReader::open(&options.bag)?;
    for w in reader.warnings() {
        tracing::warn!("{}: {w}", options.bag.display());
    }
    let selected = select_topics(&reader, options)?;
    let publisher = participant
        .create_publisher(&QosPolicies::qos_none())
        .map_err(|e| BagDdsError::create("publisher", "", e))?;
    let mut writers: HashMap<u16, TopicWriters> = HashMap::new();
    for topic in &selected {
        writers.insert(
            topic.channel_id,
            TopicWriters::new(participant, &publisher, topic)?,
        );
    }
    if options.wait_for_subscribers > 0 {
        wait_for_subscribers(participant, &writers, options, stop);
    }
    stop.sleep_until(Instant::now() + options.delay);

    let names: Vec<&str> = selected.iter().map(|t| t.name.as_str()).collect();
    let mut report = PlayReport::default();
    while !stop.should_stop() {
        let messages = reader.messages(&names);
        for w in messages.warnings() {
            tracing::warn!("{}: {w}", options.bag.display());
        }
        report.passes += 1;
        let mut first: Option<u64> = None;
        let start = Instant::now();
        for m in messages {
            let t0 = *first.get_or_insert(m.log_time);
            let offset = Duration::from_nanos(m.log_time.saturating_sub(t0));
            stop.sleep_until(start + offset.div_f64(options.rate));
            if stop.should_stop() {
                break;
            }
            let Some(topic) = writers.get_mut(&m.topic.channel_id) else {
                continue;
            };
            if topic.send(participant, &publisher, &m.data) {
                report.published += 1;
            } else {
                report.skipped += 1;
            }
        }
        if !options.looped {
            break;
        }
    }
    for topic in writers.values() {
        topic.wait_for_acks();
    }
    tracing::info!(
        published = report.published,
        skipped = report.skipped,
        passes = report.passes,
        "playback finished"
    );
    Ok(report)
}

fn select_topics(
    reader: &BagReader,
    options: &PlayOptions,
) -> Result<Vec<std::sync::Arc<TopicInfo>>, BagDdsError> {
    if options.topics.is_empty() {
        return Ok(reader.topics().to_vec());
    }
    options
        .topics
        .iter()
        .map(|t| {
            let name = names::absolute_topic(t);
            reader
                .topic(&name)
                .cloned()
                .ok_or_else(|| BagDdsError::TopicNotInBag {
                    topic: name,
                    bag: options.bag.clone(),
                    have: reader.topics().iter().map(|t| t.name.clone()).collect(),
                })
        })
        .collect()
}

/// Waits until each topic has `options.wait_for_subscribers` discovered readers, the
/// timeout passed, or `stop`. (RustDDS has no per-writer matched-subscription query yet, so
/// this counts the participant's discovered readers.)
fn wait_for_subscribers(
    participant: &DomainParticipant,
    writers: &HashMap<u16, TopicWriters>,
    options: &PlayOptions,
    stop: &Stop,
) {
    let wanted = options.wait_for_subscribers;
    let deadline = Instant::now() + options.wait_timeout;
    loop {
        let readers = participant.discovered_readers();
        let waiting: Vec<&str> = writers
            .values()
            .filter(|w| {
                readers
                    .iter()
                    .filter(|r| r.subscription_topic_data.topic_name() == &w.dds_name)
                    .count()
                    < wanted
            })
            .map(|w| w.name.as_str())
            .collect();
        if waiting.is_empty() {
            // Our reader discovery and the readers' discovery of us are not simultaneous;
            // give the other direction a moment before the first volatile message.
            stop.sleep_until(Instant::now() + Duration::from_millis(200));
            return;
        }
        if Instant::now() >= deadline || stop.should_stop() {
            tracing::warn!(
                "fewer than {wanted} subscribers of {waiting:?} after {:?}; playing anyway",
                options.wait_timeout
            );
            return;
        }
        stop.sleep_until(Instant::now() + Duration::from_millis(20));
    }
}

impl TopicWriters {
    fn new(
        participant: &DomainParticipant,
        publisher: &Publisher,
        topic: &TopicInfo,
    ) -> Result<Self, BagDdsError> {
        let dds_type = names::dds_type(&topic.type_name).ok_or_else(|| BagDdsError::TypeName {
            topic: topic.name.clone(),
            type_name: topic.type_name.clone(),
        })?;
        let profile = Profile::from_offered_yaml(&topic.qos);
        let qos = profile.to_dds();
        let dds_name = names::dds_topic(&topic.name);
        let le = make_writer(
            participant,
            publisher,
            &topic.name,
            &dds_name,
            &dds_type,
            &qos,
        )?;
        tracing::info!(
            topic = %topic.name,
            r#type = %topic.type_name,
            reliable = profile.reliable,
            transient_local = profile.transient_local,
            "advertised"
        );
        Ok(Self {
            name: topic.name.clone(),
            dds_name,
            dds_type,
            qos,
            le,
            be: None,
            reliable: profile.reliable,
        })
    }

    /// Sends one stored payload; `false` (logged) when it could not be.
    fn send(
        &mut self,
        participant: &DomainParticipant,
        publisher: &Publisher,
        data: &[u8],
    ) -> bool {
        let raw = match RawCdr::from_payload(data) {
            Ok(raw) => raw,
            Err(e) => {
                tracing::warn!(
                    "{}: skipped a message: {}",
                    self.name,
                    egtqc_ros::with_causes(&e)
                );
                return false;
            }
        };
        let now = Some(Timestamp::now());
        let result = if raw.is_cdr_le() {
            self.le.write(raw, now).map_err(|e| e.to_string())
        } else if raw.is_cdr_be() {
            if self.be.is_none() {
                match make_writer(
                    participant,
                    publisher,
                    &self.name,
                    &self.dds_name,
                    &self.dds_type,
                    &self.qos,
                ) {
                    Ok(w) => self.be = Some(w),
                    Err(e) => {
                        tracing::warn!("{e}");
                        return false;
                    }
                }
            }
            match &self.be {
                Some(be) => be.write(raw, now).map_err(|e| e.to_string()),
                None => Err("no big-endian writer".to_string()),
            }
        } else {
            Err(format!(
                "encapsulation {:02x}{:02x} is not classic CDR; only CDR_LE/CDR_BE are replayed",
                raw.encoding[0], raw.encoding[1]
            ))
        };
        match result {
            Ok(()) => true,
            Err(e) => {
                tracing::warn!("{}: message not sent: {e}", self.name);
                false
            }
        }
    }

    fn wait_for_acks(&self) {
        if !self.reliable {
            return;
        }
        let waits = [
            self.le
                .wait_for_acknowledgments(ACK_WAIT)
                .map_err(|e| e.to_string()),
            self.be.as_ref().map_or(Ok(true), |be| {
                be.wait_for_acknowledgments(ACK_WAIT)
                    .map_err(|e| e.to_string())
            }),
        ];
        for w in waits {
            match w {
                Ok(true) => {}
                Ok(false) => tracing::warn!("{}: not all messages acknowledged", self.name),
                Err(e) => tracing::warn!("{}: waiting for acknowledgements: {e}", self.name),
            }
        }
    }
}

fn make_writer<SA: rustdds::no_key::SerializerAdapter<RawCdr>>(
    participant: &DomainParticipant,
    publisher: &Publisher,
    name: &str,
    dds_name: &str,
    dds_type: &str,
    qos: &QosPolicies,
) -> Result<DataWriter<RawCdr, SA>, BagDdsError> {
    let topic = participant
        .create_topic(
            dds_name.to_string(),
            dds_type.to_string(),
            qos,
            TopicKind::NoKey,
        )
        .map_err(|e| BagDdsError::create("topic", name, e))?;
    publisher
        .create_datawriter_no_key::<RawCdr, SA>(&topic, Some(qos.clone()))
        .map_err(|e| BagDdsError::create("writer", name, e))
}
