//! Bags: whole `.mcap` files through [`BagReader`] (the summary path, and the recovery scan
//! when the summary is damaged), with mutations aimed at single records and at the records
//! inside a chunk (lengths and CRCs recomputed, so the damage gets past the checksums), and
//! rosbag2's `metadata.yaml`.
//!
//! Seeds: the rosbag2 Jazzy fixture bags (bag/tests/fixtures) and bags written by
//! [`BagWriter`], zstd and uncompressed, finished and cut short (no summary).

use std::path::{Path, PathBuf};

use crate::scratch;
use egtqc_bag::{BagInfo, BagMetadata, BagReader, BagWriter, QosSummary, WriterOptions};
use egtqc_fuzz::{Campaign, Mutator};
use egtqc_msgs::{
    DiagnosticArray, DiagnosticStatus, Header, JointState, KeyValue, Observation, Time,
};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../bag/tests/fixtures/rosbag2");
const FIXTURE_BAGS: [&str; 3] = [
    "jazzy_talker/talker.mcap",
    "jazzy_cdr_test/cdr_test_0.mcap",
    "jazzy_bag_with_topics_and_service_events/bag_with_topics_and_service_events.mcap",
];

/// A bag written by egtqc itself: observations, joint states and diagnostics over a few
/// small chunks.
fn written_bag(dir: &Path, compress: bool) -> Vec<u8> {
    let folder = dir.join(format!("written-{compress}"));
    let mut w = BagWriter::create(
        &folder,
        WriterOptions {
            chunk_size: 1500,
            compress,
            ..Default::default()
        },
    )
    .unwrap();
    let obs = w
        .add_topic::<Observation>("/observation", QosSummary::default())
        .unwrap();
    let js = w
        .add_topic::<JointState>("/joint_states", QosSummary::sensor_data())
        .unwrap();
    let diag = w
        .add_topic::<DiagnosticArray>("/diagnostics", QosSummary::latched())
        .unwrap();
    for i in 0..16u32 {
        let header = Header::new(Time { sec: 1, nanosec: i }, "base");
        let o = Observation {
            header: header.clone(),
            observation: (0..6).map(|k| f64::from(i * k)).collect(),
            applied_action: vec![0.5; 2],
            reward: f64::from(i),
            step: i,
            ..Default::default()
        };
        w.write(obs, 1_000 + u64::from(i), &o).unwrap();
        let j = JointState {
            header,
            name: vec!["a".into(), "b".into()],
            position: vec![0.1, 0.2],
            ..Default::default()
        };
        w.write(js, 1_000 + u64::from(i), &j).unwrap();
        if i % 8 == 0 {
            let d = DiagnosticArray {
                status: vec![DiagnosticStatus {
                    name: "n".into(),
                    values: vec![KeyValue::new("k", i)],
                    ..Default::default()
                }],
                ..Default::default()
            };
            w.write(diag, 1_000 + u64::from(i), &d).unwrap();
        }
    }
    let summary = w.finish().unwrap();
    std::fs::read(summary.mcap_path).unwrap()
}

fn seeds(dir: &Path) -> Vec<Vec<u8>> {
    let mut out: Vec<Vec<u8>> = FIXTURE_BAGS
        .iter()
        .map(|p| std::fs::read(Path::new(FIXTURES).join(p)).unwrap())
        .collect();
    let zstd = written_bag(dir, true);
    let plain = written_bag(dir, false);
    // A recording cut short: no summary, no footer, half a chunk (the recovery scan's case).
    out.push(plain[..plain.len() * 2 / 3].to_vec());
    out.push(zstd);
    out.push(plain);
    out
}

/// Opens the bag at `path` and reads everything a user can ask of it: info, every message
/// of every topic through its schema, the warnings. Accepted when it opened and no chunk
/// was lost.
fn read_all(path: &Path) -> bool {
    let Ok(reader) = BagReader::open(path) else {
        return false;
    };
    let _ = BagInfo::from_reader(&reader, "fuzz");
    let schemas: Vec<_> = reader.topics().iter().map(|t| reader.schema(t)).collect();
    let mut messages = reader.messages(&[]);
    let lost = !messages.warnings().is_empty();
    for m in messages.by_ref() {
        let i = reader
            .topics()
            .iter()
            .position(|t| t.channel_id == m.topic.channel_id);
        if let Some(Ok(schema)) = i.map(|i| &schemas[i]) {
            let _ = schema.decode(&m.data);
        }
    }
    !lost && reader.warnings().is_empty()
}

/// A case runner that writes each input to one file and reads it back as a bag.
fn file_target(name: &str, dir: &Path) -> impl FnMut(&[u8]) -> bool {
    let path: PathBuf = dir.join(format!("{}.mcap", name.replace('/', "-")));
    move |input| {
        std::fs::write(&path, input).unwrap();
        read_all(&path)
    }
}

#[test]
fn mcap_files() {
    let dir = scratch("files");
    // The cut-short bag reads with warnings, so it is no seed (seeds must read cleanly) but
    // still a source of splices.
    let all = seeds(dir.path());
    Campaign::new("mcap/file", clean(&all))
        .generate(move |m, _| m.case(&all))
        .run(file_target("file", dir.path()));
}

/// `(opcode, start of the record, end of its body)` of each record after the magic.
fn records(file: &[u8], from: usize, to: usize) -> Vec<(u8, usize, usize)> {
    let mut out = Vec::new();
    let mut pos = from;
    while pos + 9 <= to {
        let len = u64::from_le_bytes(file[pos + 1..pos + 9].try_into().unwrap());
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|l| (pos + 9).checked_add(l))
        else {
            break;
        };
        if end > to {
            break;
        }
        out.push((file[pos], pos, end));
        pos = end;
    }
    out
}

const MAGIC_LEN: usize = 8;
const OP_CHUNK: u8 = 0x06;
const OP_FOOTER: u8 = 0x02;
const OP_DATA_END: u8 = 0x0f;

/// Recomputes what a writer would have: each uncompressed chunk's size and CRC, the data
/// section CRC, the summary CRC. A mutation then reaches the parsers behind the checksums.
fn fix_checksums(file: &mut [u8]) {
    let recs = records(file, MAGIC_LEN, file.len());
    for &(op, start, end) in &recs {
        match op {
            OP_CHUNK => fix_chunk(file, start + 9, end),
            OP_DATA_END if end - start >= 13 => {
                let crc = crc32fast::hash(&file[..start]);
                file[start + 9..start + 13].copy_from_slice(&crc.to_le_bytes());
            }
            OP_FOOTER if end - start >= 29 => {
                // Footer: summary_start u64, summary_offset_start u64, summary_crc u32, over
                // the summary section up to the CRC field itself.
                let summary = u64::from_le_bytes(file[start + 9..start + 17].try_into().unwrap());
                let from = usize::try_from(summary).unwrap_or(usize::MAX);
                if summary != 0 && from <= start + 25 {
                    let crc = crc32fast::hash(&file[from..start + 25]);
                    file[start + 25..start + 29].copy_from_slice(&crc.to_le_bytes());
                }
            }
            _ => {}
        }
    }
}

/// Chunk body: message_start u64, message_end u64, uncompressed_size u64,
/// uncompressed_crc u32, compression (u32 length + text), records (u64 length + bytes).
fn chunk_layout(file: &[u8], body: usize, end: usize) -> Option<(usize, usize)> {
    let clen = u32::from_le_bytes(file.get(body + 28..body + 32)?.try_into().ok()?) as usize;
    let compression = file.get(body + 32..body + 32 + clen)?;
    let records_at = body + 32 + clen;
    let rlen = u64::from_le_bytes(file.get(records_at..records_at + 8)?.try_into().ok()?);
    let records_end = (records_at + 8).checked_add(usize::try_from(rlen).ok()?)?;
    (compression.is_empty() && records_end <= end).then_some((records_at + 8, records_end))
}

fn fix_chunk(file: &mut [u8], body: usize, end: usize) {
    if let Some((from, to)) = chunk_layout(file, body, end) {
        let crc = crc32fast::hash(&file[from..to]);
        file[body + 16..body + 24].copy_from_slice(&((to - from) as u64).to_le_bytes());
        file[body + 24..body + 28].copy_from_slice(&crc.to_le_bytes());
    }
}

/// Replaces `file[start..end]` by `body`, rewriting the 8-byte length at `len_at` (the length
/// of `start..end`) and every enclosing length in `enclosing`.
fn replace(file: &mut Vec<u8>, start: usize, end: usize, body: Vec<u8>, lens: &[usize]) {
    let delta = body.len() as i64 - (end - start) as i64;
    file.splice(start..end, body);
    for &at in lens {
        let old = u64::from_le_bytes(file[at..at + 8].try_into().unwrap());
        let new = (old as i64 + delta).max(0) as u64;
        file[at..at + 8].copy_from_slice(&new.to_le_bytes());
    }
}

/// One record of the file (schema, channel, chunk header, message index, chunk index,
/// statistics, footer, ...) mutated with its length kept consistent (mostly).
fn mutate_record(m: &mut Mutator, seeds: &[Vec<u8>]) -> Vec<u8> {
    let mut file = m.rng.pick(seeds).clone();
    let recs = records(&file, MAGIC_LEN, file.len());
    if recs.is_empty() {
        return file;
    }
    let &(_, start, end) = m.rng.pick(&recs);
    let mut body = file[start + 9..end].to_vec();
    let bodies: Vec<Vec<u8>> = recs
        .iter()
        .map(|&(_, s, e)| file[s + 9..e].to_vec())
        .collect();
    for _ in 0..m.rng.range(1, 3) {
        m.mutate(&mut body, &bodies);
    }
    let lens: &[usize] = if m.rng.one_in(8) { &[] } else { &[start + 1] };
    replace(&mut file, start + 9, end, body, lens);
    if !m.rng.one_in(8) {
        fix_checksums(&mut file);
    }
    file
}

/// One record inside an uncompressed chunk mutated, the chunk's lengths and CRC recomputed.
fn mutate_in_chunk(m: &mut Mutator, seeds: &[Vec<u8>]) -> Vec<u8> {
    let mut file = m.rng.pick(seeds).clone();
    let chunks: Vec<(usize, usize, usize, usize)> = records(&file, MAGIC_LEN, file.len())
        .into_iter()
        .filter(|r| r.0 == OP_CHUNK)
        .filter_map(|(_, s, e)| chunk_layout(&file, s + 9, e).map(|(f, t)| (s, e, f, t)))
        .collect();
    if chunks.is_empty() {
        return mutate_record(m, seeds);
    }
    let &(start, _, from, to) = m.rng.pick(&chunks);
    let inner = records(&file, from, to);
    if inner.is_empty() {
        return file;
    }
    let &(_, rs, re) = m.rng.pick(&inner);
    let mut body = file[rs + 9..re].to_vec();
    let bodies: Vec<Vec<u8>> = inner
        .iter()
        .map(|&(_, s, e)| file[s + 9..e].to_vec())
        .collect();
    for _ in 0..m.rng.range(1, 3) {
        m.mutate(&mut body, &bodies);
    }
    let lens: Vec<usize> = if m.rng.one_in(8) {
        vec![start + 1, from - 8]
    } else {
        vec![rs + 1, start + 1, from - 8]
    };
    replace(&mut file, rs + 9, re, body, &lens);
    fix_checksums(&mut file);
    file
}

/// The seeds that read cleanly (all but the cut-short bag).
fn clean(seeds: &[Vec<u8>]) -> Vec<Vec<u8>> {
    let mut s = seeds.to_vec();
    s.remove(3);
    s
}

fn clean_seeds(dir: &Path) -> Vec<Vec<u8>> {
    clean(&seeds(dir))
}

#[test]
fn mcap_records() {
    let dir = scratch("records");
    Campaign::new("mcap/record", clean_seeds(dir.path()))
        .generate(mutate_record)
        .run(file_target("record", dir.path()));
}

#[test]
fn mcap_chunks() {
    let dir = scratch("chunks");
    Campaign::new("mcap/chunk", clean_seeds(dir.path()))
        .generate(mutate_in_chunk)
        .run(file_target("chunk", dir.path()));
}

/// The fixture CRC fix-up is right: a re-stamped seed still reads cleanly, so mutations
/// that reach a parser behind a checksum are not rejected by the checksum instead.
#[test]
fn checksum_fixup_keeps_seeds_valid() {
    let dir = scratch("fixup");
    for (i, mut s) in clean_seeds(dir.path()).into_iter().enumerate() {
        fix_checksums(&mut s);
        let path = dir.path().join(format!("{i}.mcap"));
        std::fs::write(&path, &s).unwrap();
        assert!(read_all(&path), "seed {i} no longer reads cleanly");
    }
}

#[test]
fn metadata_yaml() {
    let mut seeds: Vec<Vec<u8>> = [
        "jazzy_talker",
        "jazzy_cdr_test",
        "jazzy_bag_with_topics_and_service_events",
    ]
    .iter()
    .map(|d| std::fs::read(Path::new(FIXTURES).join(d).join("metadata.yaml")).unwrap())
    .collect();
    let dir = scratch("metadata");
    written_bag(dir.path(), true);
    seeds.push(std::fs::read(dir.path().join("written-true/metadata.yaml")).unwrap());
    Campaign::new("bag/metadata.yaml", seeds)
        .text()
        .run(|input| {
            let text = String::from_utf8_lossy(input);
            match BagMetadata::parse(&text) {
                Ok(m) => {
                    // What the writer makes of it must read back.
                    let _ = BagMetadata::parse(&m.to_yaml());
                    true
                }
                Err(_) => false,
            }
        });
}
