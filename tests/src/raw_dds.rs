//! What a stranger on the DDS domain can send: a RustDDS writer of raw bytes (no serde type)
//! on any topic and type name, so a test can offer a node truncated samples, lengths that lie
//! and unknown encodings on exactly the topics its subscriptions and services read; and a
//! well-behaved ros2-client service caller, to see that the node keeps answering.

use std::cell::Cell;
use std::net::Ipv4Addr;
use std::time::{Duration, Instant};

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Client, Message, Name, Node, QosProfile, ServiceMapping, ServiceTypeName};
use rustdds::bytes::Bytes;
use rustdds::mio1::{Events, Interest, Poll, Token};
use rustdds::no_key::{DataWriter, SerializerAdapter};
use rustdds::policy::{Durability as DdsDurability, History as DdsHistory, Reliability};
use rustdds::StatusEvented;
use rustdds::{DataWriterStatus, DomainParticipant, DomainParticipantBuilder, QosPolicyBuilder};
use rustdds::{RepresentationIdentifier, TopicKind};

/// One sample's bytes, written as they are after the encapsulation header.
#[derive(Clone, Debug)]
pub struct Raw(pub Vec<u8>);

/// The encapsulation a [`RawWriter`] announces in each sample's header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encapsulation {
    /// CDR little endian, what ROS 2 peers send.
    CdrLe,
    /// CDR big endian: a little-endian body read this way has byte-swapped lengths.
    CdrBe,
    /// XML: no CDR decoder takes it.
    Xml,
}

/// [`SerializerAdapter`]s of [`Raw`], one per [`Encapsulation`].
pub struct RawAs<const E: u8>;

impl<const E: u8> SerializerAdapter<Raw> for RawAs<E> {
    type Error = std::convert::Infallible;

    fn output_encoding() -> RepresentationIdentifier {
        match E {
            0 => RepresentationIdentifier::CDR_LE,
            1 => RepresentationIdentifier::CDR_BE,
            _ => RepresentationIdentifier::XML,
        }
    }

    fn to_bytes(value: &Raw) -> Result<Bytes, Self::Error> {
        Ok(Bytes::copy_from_slice(&value.0))
    }
}

/// Raw writers on one topic, one per encapsulation.
pub struct RawWriter {
    le: DataWriter<Raw, RawAs<0>>,
    be: DataWriter<Raw, RawAs<1>>,
    xml: DataWriter<Raw, RawAs<2>>,
    /// Readers each writer is matched with, as its last `PublicationMatched` said.
    matched: [Cell<i32>; 3],
}

impl RawWriter {
    /// Writers of `topic` (the DDS name, e.g. `rt/sim_bridge/commands`,
    /// `rq/egtqc_policy/get_actionRequest`) with DDS type name `type_name` (e.g.
    /// `std_msgs::msg::dds_::Float64MultiArray_`), reliable and volatile like the nodes'
    /// readers.
    ///
    /// # Panics
    /// When the DDS entities cannot be made.
    pub fn new(participant: &DomainParticipant, topic: &str, type_name: &str) -> Self {
        let qos = QosPolicyBuilder::new()
            .reliability(Reliability::Reliable {
                max_blocking_time: rustdds::Duration::from_millis(100),
            })
            .durability(DdsDurability::Volatile)
            .history(DdsHistory::KeepLast { depth: 16 })
            .build();
        let t = participant
            .create_topic(topic.into(), type_name.into(), &qos, TopicKind::NoKey)
            .expect("topic");
        let publisher = participant.create_publisher(&qos).expect("publisher");
        Self {
            le: publisher
                .create_datawriter_no_key(&t, None)
                .expect("writer"),
            be: publisher
                .create_datawriter_no_key(&t, None)
                .expect("writer"),
            xml: publisher
                .create_datawriter_no_key(&t, None)
                .expect("writer"),
            matched: Default::default(),
        }
    }

    /// Waits up to `limit` until every writer has matched a reader (samples written before
    /// are lost: the nodes' readers are volatile); false if they did not.
    ///
    /// Matching is read from each writer's status events (`PublicationMatched` carries the
    /// current number of matched readers): RustDDS's `get_matched_subscriptions` is a
    /// placeholder that panics.
    pub fn wait_matched(&self, limit: Duration) -> bool {
        let started = Instant::now();
        loop {
            let matched = [
                Self::drain_matched(&self.le, &self.matched[0]),
                Self::drain_matched(&self.be, &self.matched[1]),
                Self::drain_matched(&self.xml, &self.matched[2]),
            ];
            if matched.iter().all(|&n| n > 0) {
                return true;
            }
            if started.elapsed() >= limit {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Takes `writer`'s pending status events into `current` (its matched readers now);
    /// returns that count.
    fn drain_matched<const E: u8>(writer: &DataWriter<Raw, RawAs<E>>, current: &Cell<i32>) -> i32 {
        while let Some(status) = writer.try_recv_status() {
            if let DataWriterStatus::PublicationMatched { current: now, .. } = status {
                current.set(now.count());
            }
        }
        current.get()
    }

    /// Writes `bytes` with the header of `encapsulation`; false when the writer refused it
    /// (a full window: the reader is slow, which is allowed).
    pub fn send(&self, encapsulation: Encapsulation, bytes: &[u8]) -> bool {
        let raw = Raw(bytes.to_vec());
        match encapsulation {
            Encapsulation::CdrLe => self.le.write(raw, None).is_ok(),
            Encapsulation::CdrBe => self.be.write(raw, None).is_ok(),
            Encapsulation::Xml => self.xml.write(raw, None).is_ok(),
        }
    }
}

/// A participant that only uses 127.0.0.1 on `domain_id`, for [`RawWriter`]s.
///
/// # Panics
/// When it cannot be made.
pub fn loopback_participant(domain_id: u16) -> DomainParticipant {
    DomainParticipantBuilder::new(domain_id)
        .with_only_networks([Ipv4Addr::LOCALHOST])
        .build()
        .expect("participant")
}

/// A service client that calls and waits on mio, without sleeping.
pub struct Caller<Q: Message + 'static, A: Message + 'static> {
    client: Client<Q, A>,
    poll: Poll,
    events: Events,
}

impl<Q: Message + Clone + 'static, A: Message + 'static> Caller<Q, A> {
    /// A client of service `namespace/name` of type `package/srv/service`.
    ///
    /// # Panics
    /// When the client cannot be made.
    pub fn new(node: &mut Node, namespace: &str, name: &str, service: (&str, &str)) -> Self {
        let qos: QosProfile = QosProfile::publisher_default()
            .reliability_reliable(WhenFull::DEFAULT)
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: 10 });
        let mut client = node
            .create_client::<Q, A>(
                ServiceMapping::Enhanced,
                &Name::new(namespace, name).expect("service name"),
                &ServiceTypeName::new(service.0, service.1),
                qos.clone(),
                qos,
            )
            .expect("client");
        let poll = Poll::new().expect("poll");
        poll.registry()
            .register(&mut client, Token(0), Interest::READABLE)
            .expect("register");
        Self {
            client,
            poll,
            events: Events::with_capacity(8),
        }
    }

    /// Sends `request` without waiting; false when it could not be sent.
    pub fn send(&mut self, request: Q) -> bool {
        self.client.send_request(request).is_ok()
    }

    /// One call: the response within `limit`, and how long it took.
    pub fn call(&mut self, request: Q, limit: Duration) -> Option<(A, Duration)> {
        let t = Instant::now();
        let id = self.client.send_request(request).ok()?;
        loop {
            while let Ok(Some((rid, resp))) = self.client.receive_response() {
                if rid == id {
                    return Some((resp, t.elapsed()));
                }
            }
            let left = limit.checked_sub(t.elapsed())?;
            let _ = self
                .poll
                .poll(&mut self.events, Some(left.min(Duration::from_millis(50))));
        }
    }

    /// Calls until one is answered (the first ones may go out before the service is
    /// matched), giving up after `limit`.
    pub fn call_until_answered(&mut self, request: &Q, limit: Duration) -> Option<A> {
        let started = Instant::now();
        while started.elapsed() < limit {
            if let Some((a, _)) = self.call(request.clone(), Duration::from_millis(500)) {
                return Some(a);
            }
        }
        None
    }
}

/// A CDR (little-endian) body built field by field, so a test can write what serde would
/// not: lengths that lie, sizes a type does not have, values no publisher sends.
#[derive(Clone, Debug, Default)]
pub struct CdrBody(pub Vec<u8>);

impl CdrBody {
    /// Pads to a multiple of `n` (CDR aligns primitives to their size, from the body's start).
    pub fn align(mut self, n: usize) -> Self {
        while !self.0.len().is_multiple_of(n) {
            self.0.push(0);
        }
        self
    }

    /// A `uint32` (also a sequence's or string's length).
    pub fn u32(self, v: u32) -> Self {
        let mut s = self.align(4);
        s.0.extend_from_slice(&v.to_le_bytes());
        s
    }

    /// An `int32`.
    pub fn i32(self, v: i32) -> Self {
        self.u32(v as u32)
    }

    /// A `float64`.
    pub fn f64(self, v: f64) -> Self {
        let mut s = self.align(8);
        s.0.extend_from_slice(&v.to_le_bytes());
        s
    }

    /// A `bool` or `uint8`.
    pub fn u8(mut self, v: u8) -> Self {
        self.0.push(v);
        self
    }

    /// A `string`: its length with the terminating NUL, the bytes, the NUL.
    pub fn string(self, s: &str) -> Self {
        let mut b = self.u32(s.len() as u32 + 1);
        b.0.extend_from_slice(s.as_bytes());
        b.0.push(0);
        b
    }

    /// A `sequence<float64>`.
    pub fn f64s(self, values: &[f64]) -> Self {
        let mut s = self.u32(values.len() as u32);
        if !values.is_empty() {
            s = s.align(8);
        }
        for v in values {
            s.0.extend_from_slice(&v.to_le_bytes());
        }
        s
    }

    /// The bytes.
    pub fn bytes(self) -> Vec<u8> {
        self.0
    }
}
