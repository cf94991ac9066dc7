//! `egtqc bench bag`: write throughput of sensor_msgs/JointState (10 joints) through the
//! [`BagWriter`] directly and through the [`Recorder`], and what `Recorder::record` costs the
//! calling thread (the control loop's budget).

use egtqc_bag::error::{BagError, Result};
use egtqc_bag::{cdr, BagWriter, QosSummary, Recorder, RecorderOptions, WriterOptions};
use egtqc_msgs::{Header, JointState, Time};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// One write path's numbers.
#[derive(Debug, Clone, Serialize)]
pub struct PathBench {
    /// Messages offered.
    pub messages: u64,
    /// Messages the path dropped (a full recorder queue).
    pub dropped: u64,
    /// Wall time of the whole write, finishing the file included.
    pub seconds: f64,
    /// Messages per second.
    pub messages_per_s: f64,
    /// Serialised payload megabytes (10⁶ B) per second.
    pub payload_mb_per_s: f64,
    /// Size of the bag file, MB.
    pub file_mb: f64,
}

/// Result of `egtqc bench bag`.
#[derive(Debug, Clone, Serialize)]
pub struct BagBench {
    /// Joints per JointState message.
    pub joints: usize,
    /// CDR bytes per message.
    pub payload_bytes: usize,
    /// `BagWriter` on the caller's thread.
    pub writer: PathBench,
    /// `Recorder` (background writer thread).
    pub recorder: PathBench,
    /// `Recorder::record` on the caller's thread (serialise + try_send), median nanoseconds.
    pub record_p50_ns: f64,
    /// Its 99th percentile.
    pub record_p99_ns: f64,
    /// Its maximum.
    pub record_max_ns: f64,
    /// Caller-side cost when the messages arrive at a 1 kHz control rate instead of a tight
    /// loop (the queue then never fills), median nanoseconds.
    pub paced_record_p50_ns: f64,
    /// Its 99th percentile.
    pub paced_record_p99_ns: f64,
    /// Messages dropped at the paced rate.
    pub paced_dropped: u64,
}

fn joint_state(i: u64, joints: usize) -> JointState {
    let x = i as f64 * 1e-3;
    JointState {
        header: Header::new(Time::from_nanos(i * 1_000_000), "base_link"),
        name: (0..joints).map(|j| format!("joint_{j}")).collect(),
        position: (0..joints).map(|j| (x + j as f64).sin()).collect(),
        velocity: (0..joints).map(|j| (x + j as f64).cos()).collect(),
        effort: (0..joints).map(|j| x * j as f64).collect(),
    }
}

fn percentile(sorted: &[u64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize] as f64
}

fn file_mb(dir: &Path) -> f64 {
    std::fs::read_dir(dir)
        .map(|it| {
            it.filter_map(|e| e.ok()?.metadata().ok())
                .map(|m| m.len())
                .sum::<u64>()
        })
        .unwrap_or(0) as f64
        / 1e6
}

/// Runs the benchmark with `messages` messages per path in a scratch folder under `scratch`.
///
/// # Errors
/// I/O and bag errors.
pub fn bench_bag(messages: u64, paced: u64, scratch: &Path) -> Result<BagBench> {
    const JOINTS: usize = 10;
    let payload_bytes = cdr::encode(&joint_state(0, JOINTS))?.len();
    let msgs: Vec<JointState> = (0..1024).map(|i| joint_state(i, JOINTS)).collect();
    let dir = |name: &str| scratch.join(format!("egtqc-bench-bag-{}-{name}", std::process::id()));

    // Direct writer.
    let wdir = dir("writer");
    let _ = std::fs::remove_dir_all(&wdir);
    let start = Instant::now();
    let mut w = BagWriter::create(&wdir, WriterOptions::default())?;
    let topic = w.add_topic::<JointState>("/joint_states", QosSummary::default())?;
    for i in 0..messages {
        w.write(topic, i * 1_000_000, &msgs[(i % 1024) as usize])?;
    }
    w.finish()?;
    let secs = start.elapsed().as_secs_f64();
    let writer = PathBench {
        messages,
        dropped: 0,
        seconds: secs,
        messages_per_s: messages as f64 / secs,
        payload_mb_per_s: (messages as f64 * payload_bytes as f64) / secs / 1e6,
        file_mb: file_mb(&wdir),
    };
    let _ = std::fs::remove_dir_all(&wdir);

    // Recorder, tight loop: the caller outruns the writer thread on purpose.
    let rdir = dir("recorder");
    let _ = std::fs::remove_dir_all(&rdir);
    let rec = Recorder::create(&rdir, RecorderOptions::default())?;
    let topic = rec.add_topic::<JointState>("/joint_states", QosSummary::default())?;
    let mut lat = Vec::with_capacity(messages as usize);
    let start = Instant::now();
    for i in 0..messages {
        let t0 = Instant::now();
        rec.record(topic, i * 1_000_000, &msgs[(i % 1024) as usize])?;
        lat.push(t0.elapsed().as_nanos() as u64);
    }
    let stats = rec.finish()?;
    let secs = start.elapsed().as_secs_f64();
    let written = stats.bag.message_count;
    let recorder = PathBench {
        messages: written,
        dropped: stats.dropped,
        seconds: secs,
        messages_per_s: written as f64 / secs,
        payload_mb_per_s: (written as f64 * payload_bytes as f64) / secs / 1e6,
        file_mb: file_mb(&rdir),
    };
    let _ = std::fs::remove_dir_all(&rdir);
    lat.sort_unstable();

    // Recorder at 1 kHz.
    let pdir = dir("paced");
    let _ = std::fs::remove_dir_all(&pdir);
    let rec = Recorder::create(&pdir, RecorderOptions::default())?;
    let topic = rec.add_topic::<JointState>("/joint_states", QosSummary::default())?;
    let mut paced_lat = Vec::with_capacity(paced as usize);
    let start = Instant::now();
    for i in 0..paced {
        let due = start + std::time::Duration::from_micros(i * 1000);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let t0 = Instant::now();
        rec.record(topic, i * 1_000_000, &msgs[(i % 1024) as usize])?;
        paced_lat.push(t0.elapsed().as_nanos() as u64);
    }
    let paced_stats = rec.finish()?;
    let _ = std::fs::remove_dir_all(&pdir);
    paced_lat.sort_unstable();
    if written + stats.dropped != messages {
        return Err(BagError::RecorderStopped(format!(
            "{written} written + {} dropped != {messages} recorded",
            stats.dropped
        )));
    }
    Ok(BagBench {
        joints: JOINTS,
        payload_bytes,
        writer,
        recorder,
        record_p50_ns: percentile(&lat, 0.5),
        record_p99_ns: percentile(&lat, 0.99),
        record_max_ns: lat.last().copied().unwrap_or(0) as f64,
        paced_record_p50_ns: percentile(&paced_lat, 0.5),
        paced_record_p99_ns: percentile(&paced_lat, 0.99),
        paced_dropped: paced_stats.dropped,
    })
}

impl BagBench {
    /// The table `egtqc bench bag` prints.
    pub fn table(&self) -> String {
        let row = |name: &str, p: &PathBench| {
            format!(
                "| {name:<22} | {:>9} | {:>7} | {:>12.0} | {:>9.1} | {:>8.2} |\n",
                p.messages, p.dropped, p.messages_per_s, p.payload_mb_per_s, p.file_mb
            )
        };
        let mut s = format!(
            "sensor_msgs/JointState, {} joints, {} B CDR payload\n\n\
             | path                   | written   | dropped | messages/s   | MB/s      | file MB  |\n\
             |------------------------|-----------|---------|--------------|-----------|----------|\n",
            self.joints, self.payload_bytes
        );
        s.push_str(&row("BagWriter (direct)", &self.writer));
        s.push_str(&row("Recorder (tight loop)", &self.recorder));
        s.push_str(&format!(
            "\nRecorder::record on the caller: p50 {:.0} ns, p99 {:.0} ns, max {:.0} ns (tight loop); \
             p50 {:.0} ns, p99 {:.0} ns, {} dropped at 1 kHz\n",
            self.record_p50_ns,
            self.record_p99_ns,
            self.record_max_ns,
            self.paced_record_p50_ns,
            self.paced_record_p99_ns,
            self.paced_dropped
        ));
        s
    }
}
