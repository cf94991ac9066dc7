//! Reading a large bag keeps memory bounded: the reader maps the file and decodes one chunk
//! at a time, so the resident set grows by a few chunks, not by the bag's size, on both the
//! indexed path and the recovery scan.
//!
//! A ceiling on growth, not a timing: a 200 MB bag of incompressible payloads is written,
//! then iterated while `/proc/self/status` is sampled. Linux only (elsewhere it returns
//! early). This binary holds this one test, so no other test shares the process's RSS.

mod common;

use egtqc_bag::{BagReader, BagWriter, QosSummary, WriterOptions};
use egtqc_msgs::{Header, JointState, Time};

const BAG_BYTES: u64 = 200 << 20;
/// f64s per message: 64 KiB payloads, 16 to a default 1 MiB chunk.
const VALUES: usize = 8192;
/// Allowed growth of the resident set while reading (the bag is 200 MB).
const CEILING_KB: u64 = 64 << 10;

/// `key`'s value in /proc/self/status, in kB (VmRSS, RssAnon, RssFile).
fn status_kb(key: &str) -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix(':'))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or_else(|| panic!("no {key} in /proc/self/status"))
}

/// Resident set: total, anonymous (our allocations), file-backed (mapped pages).
#[derive(Debug, Clone, Copy, Default)]
struct Rss {
    total: u64,
    anon: u64,
    file: u64,
}

impl Rss {
    fn now() -> Self {
        Self {
            total: status_kb("VmRSS"),
            anon: status_kb("RssAnon"),
            file: status_kb("RssFile"),
        }
    }

    fn max(self, other: Self) -> Self {
        Self {
            total: self.total.max(other.total),
            anon: self.anon.max(other.anon),
            file: self.file.max(other.file),
        }
    }

    fn growth(self, base: Self) -> Self {
        Self {
            total: self.total.saturating_sub(base.total),
            anon: self.anon.saturating_sub(base.anon),
            file: self.file.saturating_sub(base.file),
        }
    }
}

fn mb(kb: u64) -> f64 {
    kb as f64 / 1024.0
}

/// SplitMix64: incompressible, reproducible payloads.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn message(i: u64, seed: &mut u64) -> JointState {
    let mut position: Vec<f64> = (0..VALUES)
        .map(|_| f64::from_bits(splitmix(seed)))
        .collect();
    position[0] = i as f64;
    JointState {
        header: Header::new(Time::from_nanos(i), "base"),
        position,
        ..Default::default()
    }
}

/// Iterates every message, checking order and a sample of contents; returns the count, the
/// payload bytes and the peak resident set seen.
fn read_all(r: &BagReader) -> (u64, u64, Rss) {
    let mut peak = Rss::now();
    let (mut n, mut bytes, mut last) = (0u64, 0u64, 0u64);
    for m in r.messages(&[]) {
        assert!(m.log_time >= last, "out of order at {n}");
        last = m.log_time;
        if n.is_multiple_of(256) {
            let js: JointState = m.decode().unwrap();
            assert_eq!(js.position[0], m.log_time as f64);
            peak = peak.max(Rss::now());
        }
        bytes += m.data.len() as u64;
        n += 1;
    }
    (n, bytes, peak.max(Rss::now()))
}

fn check(label: &str, base: Rss, peak: Rss, after: Rss) {
    let g = peak.growth(base);
    eprintln!(
        "{label}: RSS before {:.1} MB, peak {:.1} MB (+{:.1} MB: anon +{:.1} MB, file +{:.1} MB), \
         after {:.1} MB",
        mb(base.total),
        mb(peak.total),
        mb(g.total),
        mb(g.anon),
        mb(g.file),
        mb(after.total)
    );
    assert!(
        g.total < CEILING_KB,
        "{label}: resident set grew by {:.1} MB reading a {} MB bag",
        mb(g.total),
        BAG_BYTES >> 20
    );
}

#[test]
fn reading_a_200_mb_bag_keeps_memory_bounded() {
    if !cfg!(target_os = "linux") {
        return;
    }
    let dir = common::tmp("mem");
    let started = std::time::Instant::now();
    let mut w = BagWriter::create(&dir, WriterOptions::default()).unwrap();
    let t = w
        .add_topic::<JointState>("/big", QosSummary::default())
        .unwrap();
    let per_message = (VALUES * 8) as u64;
    let count = BAG_BYTES / per_message;
    let mut seed = 7;
    for i in 0..count {
        w.write(t, 1_000 + i, &message(1_000 + i, &mut seed))
            .unwrap();
    }
    let summary = w.finish().unwrap();
    assert!(
        summary.file_bytes >= BAG_BYTES,
        "{} bytes",
        summary.file_bytes
    );
    eprintln!(
        "wrote {count} messages, {:.1} MB in {} chunks, in {:.1} s",
        summary.file_bytes as f64 / 1e6,
        summary.chunks,
        started.elapsed().as_secs_f64()
    );

    // Indexed: opening reads the summary only.
    let before_open = Rss::now();
    let r = BagReader::open(&dir).unwrap();
    assert!(
        r.is_indexed() && r.warnings().is_empty(),
        "{:?}",
        r.warnings()
    );
    let base = Rss::now();
    check("open (summary)", before_open, base, base);
    let (n, bytes, peak) = read_all(&r);
    assert_eq!(n, count);
    assert!(bytes >= count * per_message);
    check("indexed iteration", base, peak, Rss::now());
    drop(r);

    // Recovery: the footer torn off, as by a crash; the scan walks the whole file at open.
    let mcap = summary.mcap_path;
    let file = std::fs::OpenOptions::new().write(true).open(&mcap).unwrap();
    file.set_len(summary.file_bytes - 30).unwrap();
    drop(file);
    let before_open = Rss::now();
    let r = BagReader::open(&mcap).unwrap();
    assert!(!r.is_indexed());
    let base = Rss::now();
    check("open (recovery scan)", before_open, base, base);
    let (n, _, peak) = read_all(&r);
    assert_eq!(n, count);
    check("scanned iteration", base, peak, Rss::now());
    eprintln!("total {:.1} s", started.elapsed().as_secs_f64());
}
