//! `egtqc bench wal`: what the policy node's write-ahead log costs the serving loop per
//! event it hands the learner: [`WalWriter::append`] of a fetch:pick-and-place-sized
//! transition (25 observations, 4 actions, three 3-value goals), each append closing its
//! chunk so it reaches the OS before the next control step (see
//! `egtqc_node::online::wal`), and the log's bytes per record.

use std::path::Path;
use std::time::Instant;

use egtqc_msgs::Experience;
use egtqc_node::online::wal::{WalError, WalFolder, WalWriter};
use serde::Serialize;

/// Result of `egtqc bench wal`.
#[derive(Debug, Clone, Serialize)]
pub struct WalBench {
    /// Records appended.
    pub records: u64,
    /// Median nanoseconds of one append (serialise, write, hand the chunk to the OS).
    pub append_p50_ns: f64,
    /// Its 99th percentile.
    pub append_p99_ns: f64,
    /// Its maximum (the first append opens the bag).
    pub append_max_ns: f64,
    /// Bytes of the log per record.
    pub bytes_per_record: f64,
}

fn record(i: u64) -> Experience {
    let x = i as f32 * 1e-3;
    let v = |n: usize, k: f32| {
        (0..n)
            .map(|j| (x + j as f32 * k).sin())
            .collect::<Vec<f32>>()
    };
    Experience {
        observation: v(25, 0.1),
        action: v(4, 0.3),
        reward: -1.0,
        next_observation: v(25, 0.2),
        achieved_goal: v(3, 0.5),
        desired_goal: v(3, 0.7),
        next_achieved_goal: v(3, 0.9),
        observed: true,
        ..Experience::default()
    }
}

fn percentile(sorted: &[u64], q: f64) -> f64 {
    sorted
        .get(((sorted.len().max(1) - 1) as f64 * q).round() as usize)
        .map_or(0.0, |&n| n as f64)
}

fn folder_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir).map_or(0, |it| {
        it.filter_map(Result::ok)
            .map(|e| {
                let p = e.path();
                if p.is_dir() {
                    folder_bytes(&p)
                } else {
                    e.metadata().map_or(0, |m| m.len())
                }
            })
            .sum()
    })
}

/// Appends `records` records to a log in a scratch folder under `scratch`.
///
/// # Errors
/// The log's I/O and bag errors.
pub fn bench_wal(records: u64, scratch: &Path) -> Result<WalBench, WalError> {
    let root = scratch.join(format!("egtqc-bench-wal-{}", std::process::id()));
    let folder = WalFolder::of_autosave(&root);
    let mut writer = WalWriter::new(folder.clone(), "bench", 1, true);
    let mut lat = Vec::with_capacity(records as usize);
    for i in 0..records {
        let r = record(i);
        let t0 = Instant::now();
        writer.append(r)?;
        lat.push(t0.elapsed().as_nanos() as u64);
    }
    writer.finish()?;
    let bytes = folder_bytes(folder.path());
    folder.clear()?;
    lat.sort_unstable();
    Ok(WalBench {
        records,
        append_p50_ns: percentile(&lat, 0.5),
        append_p99_ns: percentile(&lat, 0.99),
        append_max_ns: lat.last().copied().unwrap_or(0) as f64,
        bytes_per_record: bytes as f64 / records.max(1) as f64,
    })
}

impl WalBench {
    /// The line `egtqc bench wal` prints.
    pub fn table(&self) -> String {
        format!(
            "write-ahead log, fetch:pick-and-place-sized records ({} of them)\n\n\
             | append p50 | append p99 | append max | bytes/record |\n\
             |------------|------------|------------|--------------|\n\
             | {:>7.1} µs | {:>7.1} µs | {:>7.1} µs | {:>12.0} |\n",
            self.records,
            self.append_p50_ns / 1e3,
            self.append_p99_ns / 1e3,
            self.append_max_ns / 1e3,
            self.bytes_per_record
        )
    }
}
