//! Damaged bags: truncation, flipped bytes, missing metadata.yaml, empty and foreign files,
//! and a writer killed mid-recording. Each gives a typed error or warnings, never a panic, and
//! every intact chunk is still read.

use egtqc_bag::{BagError, BagReader, BagWarning, BagWriter, QosSummary, WriterOptions};
use egtqc_msgs::{Header, JointState, Time};
use std::path::{Path, PathBuf};

mod common;
use common::{tmp, TmpBag};

fn msg(i: u64) -> JointState {
    JointState {
        header: Header::new(Time::from_nanos(i), "base"),
        name: (0..4).map(|j| format!("j{j}")).collect(),
        position: (0..4).map(|j| (i * 4 + j) as f64).collect(),
        velocity: vec![i as f64; 4],
        effort: vec![],
    }
}

/// A bag of `n` messages in small chunks; returns the folder and the .mcap path.
fn small_chunk_bag(name: &str, n: u64) -> (TmpBag, PathBuf) {
    let dir = tmp(name);
    let mut w = common::small_chunk_writer(&dir);
    let t = w
        .add_topic::<JointState>("/js", QosSummary::default())
        .unwrap();
    for i in 0..n {
        w.write(t, 1_000 + i, &msg(i)).unwrap();
    }
    let s = w.finish().unwrap();
    assert!(s.chunks >= n / 200, "{} chunks", s.chunks);
    let mcap = s.mcap_path.clone();
    (dir, mcap)
}

/// Every recovered message decodes and is one that was written.
fn check_messages(r: &BagReader) -> u64 {
    let mut n = 0;
    for m in r.messages(&[]) {
        let v: JointState = m.decode().unwrap();
        assert_eq!(v, msg(m.log_time - 1_000));
        n += 1;
    }
    n
}

fn recovered(r: &BagReader) -> (u64, u64, u64) {
    r.warnings()
        .iter()
        .find_map(|w| match w {
            BagWarning::Recovered {
                chunks_read,
                chunks_lost,
                records_lost,
                ..
            } => Some((*chunks_read, *chunks_lost, *records_lost)),
            _ => None,
        })
        .expect("a Recovered warning")
}

#[test]
fn truncated_files_keep_every_complete_chunk() {
    let (dir, mcap) = small_chunk_bag("trunc", 2000);
    let full = std::fs::read(&mcap).unwrap();
    let intact = BagReader::open(&dir).unwrap();
    assert_eq!(intact.message_count(), 2000);
    let chunks = intact.chunk_count();
    for fraction in [0.15, 0.5, 0.8, 0.97, 0.9999] {
        let cut = (full.len() as f64 * fraction) as usize;
        let path = dir.join("cut.mcap");
        std::fs::write(&path, &full[..cut]).unwrap();
        let r = BagReader::open(&path).unwrap();
        assert!(!r.is_indexed());
        let n = check_messages(&r);
        assert_eq!(n, r.message_count());
        let (read, _, _) = recovered(&r);
        // A cut loses at most the chunk it falls in.
        assert!(
            read + 1 >= (chunks as f64 * fraction) as u64,
            "{fraction}: {read}/{chunks}"
        );
        assert!(n > 0 && n <= 2000);
        if fraction > 0.99 {
            // Cut inside the summary: every message is still there.
            assert_eq!(n, 2000);
        }
    }
    // Cut right after the magic: no messages, still not an error.
    let path = dir.join("cut.mcap");
    std::fs::write(&path, &full[..12]).unwrap();
    let r = BagReader::open(&path).unwrap();
    assert_eq!(r.message_count(), 0);
}

/// Offsets of the top-level records with `opcode`, walking record lengths.
fn record_offsets(file: &[u8], opcode: u8) -> Vec<usize> {
    let mut out = Vec::new();
    let mut pos = 8;
    while pos + 9 <= file.len() {
        let len = u64::from_le_bytes(file[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if file[pos] == opcode {
            out.push(pos);
        }
        pos += 9 + len;
    }
    out
}

#[test]
fn flipped_bytes_lose_only_their_chunk() {
    let (dir, mcap) = small_chunk_bag("flip", 2000);
    let full = std::fs::read(&mcap).unwrap();
    // Damage the middle of the data section (inside a chunk's compressed bytes).
    let mut bad = full.clone();
    let at = full.len() / 3;
    for b in &mut bad[at..at + 4] {
        *b ^= 0x5a;
    }
    std::fs::write(&mcap, &bad).unwrap();
    let r = BagReader::open(&dir).unwrap();
    let lost_while_reading: Vec<_> = r.messages(&[]).warnings().to_vec();
    assert!(!lost_while_reading.is_empty());
    let n = check_messages(&r);
    // Messages decode chunk by chunk, yet `warnings()` is the whole list whenever asked:
    // before iterating (it checks the chunks ahead), half-way, or after; on a fresh reader or
    // on `r`, which knows every chunk's fate by now. (An iterator outlives its reader.)
    let fresh = || BagReader::open(&dir).unwrap();
    for known in [false, true] {
        let reader = || {
            if known {
                r.messages(&[])
            } else {
                fresh().messages(&[])
            }
        };
        let early = reader();
        assert_eq!(early.warnings(), &lost_while_reading[..]);
        assert_eq!(early.count() as u64, n);
        let mut after = reader();
        assert_eq!(after.by_ref().count() as u64, n);
        assert_eq!(after.warnings(), &lost_while_reading[..]);
        let mut halfway = reader();
        let first = halfway.by_ref().take(1000).count();
        assert_eq!(halfway.warnings(), &lost_while_reading[..]);
        assert_eq!((first + halfway.by_ref().count()) as u64, n);
        assert_eq!(halfway.warnings(), &lost_while_reading[..]);
    }
    let lost: u64 = lost_while_reading
        .iter()
        .chain(r.warnings())
        .filter_map(|w| match w {
            BagWarning::ChunkLost { messages, .. } => Some(messages.unwrap_or(0)),
            _ => None,
        })
        .sum();
    assert!(n < 2000 && n > 1500, "{n}");
    assert_eq!(
        n + lost,
        2000,
        "warnings {lost_while_reading:?} {:?}",
        r.warnings()
    );

    // Damage the footer's magic as well: the linear scan still finds the same chunks.
    // (Readers map the file: close them before rewriting it.)
    drop(r);
    let len = bad.len();
    bad[len - 8..].fill(0);
    std::fs::write(&mcap, &bad).unwrap();
    let r = BagReader::open(&dir).unwrap();
    assert!(!r.is_indexed());
    let (_, chunks_lost, records_lost) = recovered(&r);
    assert!(chunks_lost >= 1);
    assert_eq!(check_messages(&r) + records_lost, 2000);

    // A record length destroyed: the scan resynchronises on the next intact chunk.
    drop(r);
    let mut bad = full.clone();
    let chunk_offsets = record_offsets(&full, 0x06);
    let third = chunk_offsets[3];
    bad[third + 1..third + 9].copy_from_slice(&u64::MAX.to_le_bytes());
    let len = bad.len();
    bad[len - 30..].fill(0);
    std::fs::write(&mcap, &bad).unwrap();
    let r = BagReader::open(&dir).unwrap();
    assert!(r
        .warnings()
        .iter()
        .any(|w| matches!(w, BagWarning::BytesSkipped { .. })));
    let n = check_messages(&r);
    assert!(n > 1500, "{n}");
}

#[test]
fn metadata_missing_empty_and_foreign_files() {
    let (dir, _) = small_chunk_bag("meta", 100);
    std::fs::remove_file(dir.join("metadata.yaml")).unwrap();
    let r = BagReader::open(&dir).unwrap();
    assert!(r
        .warnings()
        .iter()
        .any(|w| matches!(w, BagWarning::MissingMetadata { .. })));
    assert_eq!(check_messages(&r), 100);
    std::fs::write(dir.join("metadata.yaml"), "rosbag2_bagfile_information: [").unwrap();
    let r = BagReader::open(&dir).unwrap();
    assert!(r
        .warnings()
        .iter()
        .any(|w| matches!(w, BagWarning::BadMetadata { .. })));
    assert_eq!(r.message_count(), 100);

    let empty = tmp("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert!(matches!(
        BagReader::open(&empty),
        Err(BagError::NoMcapFile(_))
    ));
    std::fs::write(empty.join("x.mcap"), b"").unwrap();
    assert!(matches!(
        BagReader::open(&empty),
        Err(BagError::NotMcap { .. })
    ));
    std::fs::write(empty.join("x.mcap"), b"SQLite format 3\0 and more bytes").unwrap();
    assert!(matches!(
        BagReader::open(&empty),
        Err(BagError::NotMcap { .. })
    ));
    assert!(matches!(
        BagReader::open(empty.join("nope.mcap")),
        Err(BagError::Io { .. })
    ));
    assert!(matches!(
        BagWriter::create(&dir, WriterOptions::default()),
        Err(BagError::AlreadyExists(_))
    ));
}

fn killed_writer_child(dir: &Path) {
    let mut w = BagWriter::create(
        dir,
        WriterOptions {
            chunk_size: 8192,
            ..Default::default()
        },
    )
    .unwrap();
    let t = w
        .add_topic::<JointState>("/js", QosSummary::default())
        .unwrap();
    for i in 0.. {
        w.write(t, 1_000 + i, &msg(i)).unwrap();
        if i == 3000 {
            // The parent kills us once it sees the marker.
            std::fs::write(dir.join("ready"), b"").unwrap();
        }
    }
}

#[test]
fn writer_killed_with_sigkill_leaves_a_readable_bag() {
    if let Some(dir) = std::env::var_os("EGTQC_BAG_KILL_CHILD") {
        killed_writer_child(Path::new(&dir));
        return;
    }
    let dir = tmp("killed");
    let exe = std::env::current_exe().unwrap();
    let mut child = std::process::Command::new(exe)
        .args([
            "--exact",
            "writer_killed_with_sigkill_leaves_a_readable_bag",
            "--nocapture",
        ])
        .env("EGTQC_BAG_KILL_CHILD", dir.as_os_str())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while !dir.join("ready").exists() {
        assert!(start.elapsed().as_secs() < 60, "child never got ready");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    std::fs::remove_file(dir.join("ready")).unwrap();
    assert!(!dir.join("metadata.yaml").exists());
    let r = BagReader::open(&dir).unwrap();
    assert!(!r.is_indexed());
    assert!(r
        .warnings()
        .iter()
        .any(|w| matches!(w, BagWarning::MissingMetadata { .. })));
    let n = check_messages(&r);
    let (chunks, lost, _) = recovered(&r);
    assert!(n >= 2500, "recovered {n} messages from {chunks} chunks");
    assert!(lost <= 1);
    // Recovered messages are a prefix: no gaps before the torn tail.
    let times: Vec<u64> = r.messages(&[]).map(|m| m.log_time).collect();
    assert!(times
        .iter()
        .enumerate()
        .all(|(i, t)| *t == 1_000 + i as u64));
}

#[test]
fn forgotten_writer_keeps_flushed_chunks() {
    let dir = tmp("forgot");
    let mut w = common::small_chunk_writer(&dir);
    let t = w
        .add_topic::<JointState>("/js", QosSummary::default())
        .unwrap();
    for i in 0..1000 {
        w.write(t, 1_000 + i, &msg(i)).unwrap();
    }
    std::mem::forget(w);
    let r = BagReader::open(&dir).unwrap();
    let n = check_messages(&r);
    assert!((900..1000).contains(&n), "{n}");
}
