//! Malformed samples over DDS: a raw RustDDS writer (bytes, no serde type) on exactly the
//! topics and type names the nodes read — observations, commands, the `get_action`,
//! `save_checkpoint` and `reset` request topics, the parameter services — sends truncated
//! samples, lengths of 2³²−1, unknown and byte-swapped encodings, NaN and ±inf, wrong sizes,
//! 10⁶-element arrays and seeded random bytes, twice. Throughout and after, a normal client's
//! valid requests are answered; the nodes count what they reject (in `/diagnostics` and the
//! exit summary), and their resident memory does not grow from one barrage to the next.
//!
//! Needs the workspace binaries (`cargo build --release --workspace --bins`).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use egtqc_msgs::{
    DiagnosticArray, GetActionRequest, GetActionResponse, TriggerRequest, TriggerResponse,
};
use egtqc_tests::nodes::scratch;
use egtqc_tests::raw_dds::{loopback_participant, Caller, CdrBody, Encapsulation, RawWriter};
use egtqc_tests::victim::{small_checkpoint, Victim};
use egtqc_tests::{loopback_context, spawn_spinner, test_domain_id};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};

const DISCOVERY: Duration = Duration::from_secs(30);
/// One valid call may take this long while the node is flooded.
const PATIENCE: Duration = Duration::from_secs(3);
/// What a barrage may leave in resident memory beyond the one before it (allocator slack).
const RSS_SLACK_KIB: u64 = 32 * 1024;

/// SplitMix64, for the random samples.
struct Draw(u64);

impl Draw {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

type Sample = (Encapsulation, Vec<u8>);

/// Samples no decoder of a type whose valid body is `valid` can take: empty and cut bodies,
/// a first length of 2³²−1 or 2³¹−1, the body under an XML header, seeded random bytes.
fn undecodable(valid: &[u8], draw: &mut Draw) -> Vec<Sample> {
    use Encapsulation::*;
    let mut huge = vec![0xff, 0xff, 0xff, 0xff];
    huge.extend_from_slice(&[0; 12]);
    let mut half_huge = vec![0xff, 0xff, 0xff, 0x7f];
    half_huge.extend_from_slice(&[1; 12]);
    let mut out = vec![
        (CdrLe, vec![]),
        (CdrLe, vec![0]),
        (CdrLe, vec![0, 0, 0]),
        (CdrLe, huge),
        (CdrLe, half_huge),
        (Xml, valid.to_vec()),
    ];
    for cut in [1, valid.len() / 3, valid.len() / 2, valid.len() - 1] {
        out.push((CdrLe, valid[..cut].to_vec()));
    }
    for _ in 0..20 {
        let len = 1 + draw.next() as usize % 200;
        out.push((CdrLe, (0..len).map(|_| draw.next() as u8).collect()));
    }
    out
}

/// A CDR `Header` (stamp and frame).
fn header(body: CdrBody) -> CdrBody {
    body.i32(1).u32(0).string("raw")
}

/// `egtqc_msgs/msg/Observation` with `obs` and `action`, the rest plausible.
fn observation(obs: &[f64], action: &[f64]) -> Vec<u8> {
    header(CdrBody::default())
        .f64s(obs)
        .f64s(&[])
        .f64s(&[])
        .f64s(action)
        .f64(-1.0)
        .u8(0)
        .u8(0)
        .u32(1)
        .u32(7)
        .bytes()
}

/// `egtqc_msgs/srv/GetAction` request.
fn get_action(obs: &[f64], goal: &[f64]) -> Vec<u8> {
    CdrBody::default().f64s(obs).f64s(goal).u8(1).bytes()
}

/// `std_msgs/msg/Float64MultiArray` with no dimensions.
fn commands(data: &[f64]) -> Vec<u8> {
    CdrBody::default().u32(0).u32(0).f64s(data).bytes()
}

/// Decodable samples of a flat-vector type whose vector must hold `n` finite values, made by
/// `make`, that break that rule: sizes off by one, NaN, ±inf, 10⁶ elements; the valid body
/// under a big-endian header (every length byte-swapped).
fn wrong_content(n: usize, make: &dyn Fn(&[f64]) -> Vec<u8>) -> Vec<Sample> {
    use Encapsulation::*;
    let ok = vec![0.5; n];
    let mut nan = ok.clone();
    nan[0] = f64::NAN;
    let mut inf = ok.clone();
    inf[n - 1] = f64::INFINITY;
    let mut neg = ok.clone();
    neg[0] = f64::NEG_INFINITY;
    vec![
        (CdrLe, make(&vec![0.5; n - 1])),
        (CdrLe, make(&vec![0.5; n + 1])),
        (CdrLe, make(&[])),
        (CdrLe, make(&nan)),
        (CdrLe, make(&inf)),
        (CdrLe, make(&neg)),
        (CdrBe, make(&ok)),
        (CdrLe, make(&vec![0.25; 1_000_000])),
    ]
}

/// A writer and what it sends.
struct Target {
    topic: &'static str,
    writer: RawWriter,
    samples: Vec<Sample>,
}

/// Sends every target's samples, interleaved, with a pause after each (longer after a big
/// one); returns how many went out.
fn barrage(targets: &[Target]) -> usize {
    let longest = targets.iter().map(|t| t.samples.len()).max().unwrap_or(0);
    let mut sent = 0;
    for i in 0..longest {
        for t in targets {
            if let Some((enc, bytes)) = t.samples.get(i) {
                sent += usize::from(t.writer.send(*enc, bytes));
                let pause = if bytes.len() > 100_000 { 100 } else { 1 };
                std::thread::sleep(Duration::from_millis(pause));
            }
        }
    }
    sent
}

/// The latest `/diagnostics` array, kept by a subscriber thread.
struct Diagnostics {
    last: Arc<Mutex<Option<DiagnosticArray>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Diagnostics {
    fn listen(domain: u16) -> Self {
        let last = Arc::new(Mutex::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let (l, s) = (last.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let ctx = loopback_context(domain).expect("context");
            let mut node = ctx
                .new_node(
                    NodeName::new("/malformed", "diagnostics").unwrap(),
                    NodeOptions::new(),
                )
                .expect("node");
            let qos = QosProfile::publisher_default()
                .reliability_reliable(WhenFull::DEFAULT)
                .durability(Durability::Volatile)
                .history(History::KeepLast { depth: 10 });
            let topic = node
                .create_topic(
                    &Name::parse("/diagnostics").unwrap(),
                    MessageTypeName::new("diagnostic_msgs", "DiagnosticArray"),
                    &qos,
                )
                .expect("topic");
            let sub = node
                .create_subscription::<DiagnosticArray>(&topic, None)
                .expect("subscription");
            let _spinner = spawn_spinner(&mut node);
            while !s.load(Ordering::Relaxed) {
                match sub.take() {
                    Ok(Some((m, _))) => *l.lock().unwrap() = Some(m),
                    _ => std::thread::sleep(Duration::from_millis(20)),
                }
            }
        });
        Self {
            last,
            stop,
            thread: Some(thread),
        }
    }

    /// `key` of the latest array, as a number.
    fn value(&self, key: &str) -> Option<u64> {
        let last = self.last.lock().unwrap();
        last.as_ref()?.status.iter().find_map(|s| {
            s.values
                .iter()
                .find(|kv| kv.key == key)
                .and_then(|kv| kv.value.parse().ok())
        })
    }

    /// Waits up to `limit` for `key` to be at least `at_least`; its last value.
    fn wait_for(&self, key: &str, at_least: u64, limit: Duration) -> Option<u64> {
        let started = Instant::now();
        loop {
            let v = self.value(key);
            if v.is_some_and(|v| v >= at_least) || started.elapsed() > limit {
                return v;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Diagnostics {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Valid calls made by a thread while it runs: how many were answered and the slowest.
struct Steady {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<(u32, u32, Duration)>>,
}

impl Steady {
    /// Calls `call` until stopped; `call` returns the time of an answered call, `None` when
    /// no answer came within [`PATIENCE`].
    fn run(mut call: impl FnMut() -> Option<Duration> + Send + 'static) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::spawn(move || {
            let (mut answered, mut missed, mut slowest) = (0, 0, Duration::ZERO);
            while !s.load(Ordering::Relaxed) {
                match call() {
                    Some(t) => {
                        answered += 1;
                        slowest = slowest.max(t);
                    }
                    None => missed += 1,
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            (answered, missed, slowest)
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }

    /// Stops; (answered, missed, slowest).
    fn finish(mut self) -> (u32, u32, Duration) {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().unwrap().join().unwrap()
    }
}

/// Asks for one valid call and gets its time (`None`: no valid answer in time).
type CallSender = std::sync::mpsc::Sender<std::sync::mpsc::Sender<Option<Duration>>>;

/// A service caller on a participant of its own thread, answered once already: each call of
/// the returned function makes one call of `request` and counts it answered when `ok`.
fn caller<Q, A>(
    domain: u16,
    service: (&'static str, &'static str),
    service_type: (&'static str, &'static str),
    request: Q,
    ok: fn(&A) -> bool,
) -> impl FnMut() -> Option<Duration> + Send + 'static
where
    Q: ros2_client::Message + Clone + Send + 'static,
    A: ros2_client::Message + 'static,
{
    let (tx, rx) = std::sync::mpsc::channel::<(bool, CallSender)>();
    std::thread::spawn(move || {
        let ctx = loopback_context(domain).expect("context");
        let mut node = ctx
            .new_node(
                NodeName::new("/malformed", "client").unwrap(),
                NodeOptions::new(),
            )
            .expect("node");
        let mut caller = Caller::<Q, A>::new(&mut node, service.0, service.1, service_type);
        let _spinner = spawn_spinner(&mut node);
        let first = caller.call_until_answered(&request, DISCOVERY);
        let (call_tx, call_rx) = std::sync::mpsc::channel();
        tx.send((first.is_some_and(|a| ok(&a)), call_tx)).unwrap();
        while let Ok(reply) = call_rx.recv() {
            let reply: std::sync::mpsc::Sender<Option<Duration>> = reply;
            let answer = caller
                .call(request.clone(), PATIENCE)
                .filter(|(a, _)| ok(a))
                .map(|(_, t)| t);
            let _ = reply.send(answer);
        }
    });
    let (answered, calls) = rx.recv().unwrap();
    assert!(answered, "{}/{} never answered", service.0, service.1);
    move || {
        let (tx, rx) = std::sync::mpsc::channel();
        calls.send(tx).ok()?;
        rx.recv().ok().flatten()
    }
}

/// The raw writers of `targets`, matched with the node's readers.
fn wait_matched(targets: &[Target]) {
    for t in targets {
        assert!(
            t.writer.wait_matched(DISCOVERY),
            "no reader of {} matched the raw writer",
            t.topic
        );
    }
}

/// Two barrages with valid calls going on; returns (samples sent, RSS before, after the
/// first, after the second in KiB, (answered, missed, slowest)).
fn two_barrages(
    node: &Victim,
    targets: &[Target],
    call: impl FnMut() -> Option<Duration> + Send + 'static,
) -> (usize, [u64; 3], (u32, u32, Duration)) {
    let rss = || node.rss_kib().expect("VmRSS");
    let before = rss();
    let steady = Steady::run(call);
    let mut sent = barrage(targets);
    std::thread::sleep(Duration::from_secs(1));
    let first = rss();
    sent += barrage(targets);
    std::thread::sleep(Duration::from_secs(1));
    let second = rss();
    (sent, [before, first, second], steady.finish())
}

/// The checks every node gets: valid calls all answered, memory flat across barrages.
fn assert_survived(name: &str, rss: [u64; 3], calls: (u32, u32, Duration), logs: &str) {
    let (answered, missed, slowest) = calls;
    assert_eq!(missed, 0, "{name}: {missed} valid calls unanswered\n{logs}");
    assert!(answered >= 10, "{name}: only {answered} valid calls");
    assert!(
        rss[2] <= rss[1] + RSS_SLACK_KIB,
        "{name}: resident memory grew from {} to {} KiB in the second barrage",
        rss[1],
        rss[2]
    );
    eprintln!(
        "{name}: {answered} valid calls answered during the barrages (slowest {:.1} ms); \
         VmRSS {} → {} → {} KiB",
        slowest.as_secs_f64() * 1e3,
        rss[0],
        rss[1],
        rss[2]
    );
}

/// Malformed service requests with no decodable sample among them: an empty body, one
/// under an XML header. (A Trigger request is one byte, so any other bytes would be a valid
/// request, and a valid save or reset is not what this test sends.)
fn undecodable_triggers() -> Vec<Sample> {
    (0..5)
        .flat_map(|_| {
            [
                (Encapsulation::CdrLe, vec![]),
                (Encapsulation::Xml, vec![0]),
            ]
        })
        .collect()
}

/// The parameter services' request topics of `node`, flooded with undecodable samples.
fn parameter_targets(
    participant: &rustdds::DomainParticipant,
    node: &str,
    draw: &mut Draw,
) -> Vec<Target> {
    [
        ("set_parameters", "SetParameters"),
        ("get_parameters", "GetParameters"),
        ("list_parameters", "ListParameters"),
        ("describe_parameters", "DescribeParameters"),
    ]
    .into_iter()
    .map(|(service, ty)| {
        // A parameter request starts with a sequence or a string: its length comes first.
        let valid = CdrBody::default().u32(1).string("learning").bytes();
        Target {
            topic: service,
            writer: RawWriter::new(
                participant,
                &format!("rq/{node}/{service}Request"),
                &format!("rcl_interfaces::srv::dds_::{ty}_Request_"),
            ),
            samples: undecodable(&valid, draw),
        }
    })
    .collect()
}

#[test]
fn policy_node_keeps_serving_through_malformed_samples() {
    let started = Instant::now();
    let domain = test_domain_id(71);
    let tmp = scratch("malformed-policy");
    let served = small_checkpoint(&tmp.path().join("train"), 1);
    let ckpt = served.to_str().unwrap();
    let args = ["--checkpoint", ckpt, "--duration", "120"];
    let node = Victim::spawn("egtqc_node", &args, &[], domain, tmp.path());
    let diagnostics = Diagnostics::listen(domain);
    let request = GetActionRequest {
        observation: vec![1.0, 0.0, 0.0],
        desired_goal: vec![],
        deterministic: true,
    };
    let call = caller::<_, GetActionResponse>(
        domain,
        ("/egtqc_policy", "get_action"),
        ("egtqc_msgs", "GetAction"),
        request,
        |a| a.success && a.action.len() == 1,
    );

    let participant = loopback_participant(domain);
    let mut draw = Draw(71);
    let mut observations = undecodable(&observation(&[0.5; 3], &[0.1]), &mut draw);
    observations.extend(wrong_content(3, &|v| observation(v, &[0.1])));
    // A desired goal claiming 2³²−1 values after a valid observation.
    let mut lying = header(CdrBody::default()).f64s(&[0.5; 3]).f64s(&[]);
    lying = lying.u32(u32::MAX).f64(1.0);
    observations.push((Encapsulation::CdrLe, lying.bytes()));
    let mut requests = undecodable(&get_action(&[1.0, 0.0, 0.0], &[]), &mut draw);
    let wrong_requests = wrong_content(3, &|v| get_action(v, &[]));
    requests.extend(wrong_requests.iter().cloned());
    let mut targets = vec![
        Target {
            topic: "observation",
            writer: RawWriter::new(
                &participant,
                "rt/sim_bridge/observation",
                "egtqc_msgs::msg::dds_::Observation_",
            ),
            samples: observations,
        },
        Target {
            topic: "get_action",
            writer: RawWriter::new(
                &participant,
                "rq/egtqc_policy/get_actionRequest",
                "egtqc_msgs::srv::dds_::GetAction_Request_",
            ),
            samples: requests,
        },
        Target {
            topic: "save_checkpoint",
            writer: RawWriter::new(
                &participant,
                "rq/egtqc_policy/save_checkpointRequest",
                "std_srvs::srv::dds_::Trigger_Request_",
            ),
            samples: undecodable_triggers(),
        },
    ];
    targets.extend(parameter_targets(&participant, "egtqc_policy", &mut draw));
    wait_matched(&targets);
    let observations_sent = 2 * targets[0].samples.len() as u64;

    let (sent, rss, calls) = two_barrages(&node, &targets, call);
    assert_survived("egtqc_node", rss, calls, &node.logs());
    // Every observation was malformed one way or another; the node counts what reached it.
    let rejected = diagnostics
        .wait_for(
            "rejected_observations",
            observations_sent,
            Duration::from_secs(5),
        )
        .unwrap_or(0);
    let rejected_requests = diagnostics.value("rejected_requests").unwrap_or(0);
    let status = node.terminate(Duration::from_secs(15));
    assert!(status.success(), "egtqc_node exit: {status}");
    assert!(
        rejected * 2 >= observations_sent,
        "only {rejected} of {observations_sent} malformed observations counted"
    );
    assert!(
        rejected_requests * 2 >= 2 * wrong_requests.len() as u64,
        "only {rejected_requests} of {} invalid get_action requests counted",
        2 * wrong_requests.len()
    );
    eprintln!(
        "egtqc_node: {sent} malformed samples on {} topics in {:.1} s; rejected_observations \
         {rejected} of {observations_sent}, rejected_requests {rejected_requests} (of {} \
         decodable invalid ones)",
        targets.len(),
        started.elapsed().as_secs_f64(),
        2 * wrong_requests.len()
    );
}

#[test]
fn sim_bridge_keeps_serving_through_malformed_samples() {
    let started = Instant::now();
    let domain = test_domain_id(72);
    let tmp = scratch("malformed-bridge");
    let args = ["--task", "pendulum", "--duration", "120"];
    let bridge = Victim::spawn("sim_bridge", &args, &[], domain, tmp.path());
    let diagnostics = Diagnostics::listen(domain);
    let call = caller::<_, TriggerResponse>(
        domain,
        ("/sim_bridge", "reset"),
        ("std_srvs", "Trigger"),
        TriggerRequest::default(),
        |a| a.success,
    );

    let participant = loopback_participant(domain);
    let mut draw = Draw(72);
    let mut commands_ = undecodable(&commands(&[0.5]), &mut draw);
    let wrong = wrong_content(1, &|v| commands(v));
    commands_.extend(wrong.iter().cloned());
    let mut targets = vec![
        Target {
            topic: "commands",
            writer: RawWriter::new(
                &participant,
                "rt/sim_bridge/commands",
                "std_msgs::msg::dds_::Float64MultiArray_",
            ),
            samples: commands_,
        },
        Target {
            topic: "reset",
            writer: RawWriter::new(
                &participant,
                "rq/sim_bridge/resetRequest",
                "std_srvs::srv::dds_::Trigger_Request_",
            ),
            samples: undecodable_triggers(),
        },
    ];
    targets.extend(parameter_targets(&participant, "sim_bridge", &mut draw));
    wait_matched(&targets);
    let commands_sent = 2 * targets[0].samples.len() as u64;

    let (sent, rss, calls) = two_barrages(&bridge, &targets, call);
    assert_survived("sim_bridge", rss, calls, &bridge.logs());
    let key = |k: &str| diagnostics.value(k).unwrap_or(0);
    diagnostics.wait_for("commands_malformed", 1, Duration::from_secs(5));
    let counted =
        key("commands_malformed") + key("commands_wrong_length") + key("commands_non_finite");
    let status = bridge.terminate(Duration::from_secs(15));
    assert!(status.success(), "sim_bridge exit: {status}");
    assert!(
        counted * 2 >= commands_sent,
        "only {counted} of {commands_sent} malformed commands counted"
    );
    eprintln!(
        "sim_bridge: {sent} malformed samples on {} topics in {:.1} s; commands rejected \
         {counted} of {commands_sent} (malformed {}, wrong length {}, non-finite {})",
        targets.len(),
        started.elapsed().as_secs_f64(),
        key("commands_malformed"),
        key("commands_wrong_length"),
        key("commands_non_finite"),
    );
}
