//! The write-ahead log of online learning: every event the node hands its learner
//! (transitions and gaps, [`Event`]) is appended, numbered, to a bag beside the autosave,
//! and a node started with `resume` replays the ones its autosave does not hold yet. So a
//! SIGKILL loses at most what the node had not yet handed over (the observation being
//! processed), not everything since the last autosave.
//!
//! Layout (one type per fact: [`WalFolder`]): `<autosave_dir>.wal/` holds `lineage` (the
//! `model_checksum` of the checkpoint the online session started from, as in the sidecar's
//! [`OnlineProgress`](egtqc_core::checkpoint::OnlineProgress)) and the bags of the
//! session's processes, `000001/`, `000002/`, … (a process starts a new one every
//! [`SEGMENT_RECORDS`] events), each with the topic [`TOPIC`] of `egtqc_msgs/msg/Experience`
//! messages. A bag is never rewritten: a killed process's last one has no `metadata.yaml`
//! and ends at its last chunk, which the reader takes as it is.
//!
//! Numbering: events are numbered from 1 over the whole session ([`Experience::sequence`]);
//! the learner counts the same events, and every checkpoint it saves records how many it had
//! handled (`OnlineProgress::events`). Replay ([`plan_replay`]) takes the events after that
//! count, in order; a hole in the numbers (a process killed between handing an event over and
//! logging it) is replayed as a gap, so no transition is joined across it.
//!
//! Why the serving side logs and not the learner: an event is logged right after the
//! learner's queue took it, before the learner has stored it, so events waiting in the queue
//! (during an autosave, seconds at a large buffer) are in the log too. Each append closes the
//! bag's chunk, handing it to the OS: a killed process's log survives in the page cache (a
//! machine that loses power loses what the OS had not written; fsync per step would cost
//! milliseconds). One uncompressed append costs a few microseconds (measured in
//! BENCHMARKS.md, "Write-ahead log").

use std::fs;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use egtqc_bag::{BagError, BagReader, BagWriter, QosSummary, TopicId, WriterOptions};
use egtqc_msgs::Experience;

use crate::transitions::{Event, Transition};

/// The log's topic in each process's bag.
pub const TOPIC: &str = "/egtqc_policy/experience";

/// Why the log cannot be written or read.
#[derive(Debug, thiserror::Error)]
pub enum WalError {
    /// A file or folder of the log.
    #[error("{path}")]
    Io {
        /// The path.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// A bag of the log.
    #[error("the log bag {path}")]
    Bag {
        /// The bag folder.
        path: PathBuf,
        /// What the bag layer said.
        #[source]
        source: Box<BagError>,
    },
    /// The log belongs to another session (another served checkpoint).
    #[error(
        "the log {folder} belongs to the session of checkpoint {found}, not {expected}: not \
         replayed"
    )]
    Lineage {
        /// The log folder.
        folder: PathBuf,
        /// Its session's origin.
        found: String,
        /// The origin of the session being resumed.
        expected: String,
    },
}

/// One logged event: its number in the session, what it was, and whether its transition
/// was added to the input statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Logged {
    /// Position in the session's events, from 1.
    pub sequence: u64,
    /// The event (a transition or a gap; never [`Event::Start`]).
    pub event: Event,
    /// `freeze_normalization` was off when it was handed over.
    pub observed: bool,
}

/// The record of `event`, handed over with normalization frozen or not (`observed`); its
/// number is the writer's to give. `None` for [`Event::Start`], which is not an event of the
/// log (the learner does nothing with it).
pub fn experience(event: &Event, observed: bool) -> Option<Experience> {
    let mut m = Experience {
        observed,
        ..Experience::default()
    };
    match event {
        Event::Transition(t) => {
            m.observation.clone_from(&t.obs);
            m.action.clone_from(&t.action);
            m.reward = t.reward;
            m.next_observation.clone_from(&t.next_obs);
            m.terminated = t.terminated;
            m.truncated = t.truncated;
            if let Some([achieved, desired, next]) = &t.goals {
                m.achieved_goal.clone_from(achieved);
                m.desired_goal.clone_from(desired);
                m.next_achieved_goal.clone_from(next);
            }
        }
        Event::Gap => m.gap = true,
        Event::Start => return None,
    }
    Some(m)
}

impl Logged {
    /// Its transition, unless it is a gap.
    pub fn transition(&self) -> Option<&Transition> {
        match &self.event {
            Event::Transition(t) => Some(t),
            Event::Gap | Event::Start => None,
        }
    }

    /// As the message the log holds.
    pub fn to_message(&self) -> Experience {
        let mut m = experience(&self.event, self.observed).unwrap_or_default();
        m.sequence = self.sequence;
        m
    }

    /// From the message the log holds.
    pub fn from_message(m: Experience) -> Self {
        let event = if m.gap {
            Event::Gap
        } else {
            let goal = !m.desired_goal.is_empty();
            Event::Transition(Transition {
                obs: m.observation,
                action: m.action,
                reward: m.reward,
                next_obs: m.next_observation,
                terminated: m.terminated,
                truncated: m.truncated,
                goals: goal.then_some([m.achieved_goal, m.desired_goal, m.next_achieved_goal]),
            })
        };
        Self {
            sequence: m.sequence,
            event,
            observed: m.observed,
        }
    }
}

/// What a resumed learner replays: the events after its checkpoint's count, in order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Replay {
    /// The events to hand the learner, holes replaced by gaps (numbered as the event before
    /// the hole's end, so the learner's count stays that of the log).
    pub events: Vec<Logged>,
    /// Ranges of numbers missing from the log (first, last), each replayed as one gap.
    pub holes: Vec<(u64, u64)>,
    /// The number of the last event replayed (the checkpoint's count when there is none):
    /// the next event of the session is numbered one more.
    pub last: u64,
}

/// The events of `logged` (from any number of the session's bags, in any order) that come
/// after `after`, the count a checkpoint holds. Numbers logged twice keep their first record.
pub fn plan_replay(mut logged: Vec<Logged>, after: u64) -> Replay {
    logged.retain(|l| l.sequence > after);
    logged.sort_by_key(|l| l.sequence);
    logged.dedup_by_key(|l| l.sequence);
    let mut replay = Replay {
        last: after,
        ..Replay::default()
    };
    for l in logged {
        if l.sequence > replay.last + 1 {
            replay.holes.push((replay.last + 1, l.sequence - 1));
            replay.events.push(Logged {
                sequence: l.sequence - 1,
                event: Event::Gap,
                observed: false,
            });
        }
        replay.last = l.sequence;
        replay.events.push(l);
    }
    replay
}

/// The log folder of an autosave folder and the files in it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WalFolder(PathBuf);

impl WalFolder {
    /// The log beside the autosave folder `autosave`: `<autosave>.wal`.
    pub fn of_autosave(autosave: &Path) -> Self {
        let mut name = autosave.as_os_str().to_os_string();
        name.push(".wal");
        Self(PathBuf::from(name))
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.0
    }

    fn lineage_file(&self) -> PathBuf {
        self.0.join("lineage")
    }

    /// The bags of the processes, oldest first.
    fn segments(&self) -> Result<Vec<PathBuf>, WalError> {
        let entries = match fs::read_dir(&self.0) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(source) => return Err(self.io(source)),
        };
        let mut segments: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.is_dir() && segment_number(p).is_some())
            .collect();
        segments.sort_by_key(|p| segment_number(p));
        Ok(segments)
    }

    fn io(&self, source: std::io::Error) -> WalError {
        WalError::Io {
            path: self.0.clone(),
            source,
        }
    }

    /// Every event the session `origin` logged; none when there is no log.
    ///
    /// # Errors
    /// [`WalError::Lineage`] for a log of another session; I/O and bag errors.
    pub fn read(&self, origin: &str) -> Result<Vec<Logged>, WalError> {
        let found = match fs::read_to_string(self.lineage_file()) {
            Ok(s) => s.trim().to_string(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(source) => return Err(self.io(source)),
        };
        if found != origin {
            return Err(WalError::Lineage {
                folder: self.0.clone(),
                found,
                expected: origin.into(),
            });
        }
        let mut logged = Vec::new();
        for segment in self.segments()? {
            let reader = match BagReader::open(&segment) {
                Ok(r) => r,
                // A process killed before its first chunk reached the OS left an empty file.
                Err(BagError::NotMcap { .. } | BagError::NoMcapFile(_)) => continue,
                Err(e) => return Err(bag_error(&segment, e)),
            };
            for message in reader.messages(&[TOPIC]) {
                match message.decode::<Experience>() {
                    Ok(m) => logged.push(Logged::from_message(m)),
                    Err(e) => tracing::warn!(
                        "write-ahead log {}: a record that does not decode is skipped: {e}",
                        segment.display()
                    ),
                }
            }
        }
        Ok(logged)
    }

    /// Deletes the bags whose every event is at or before `upto` (a checkpoint holds them).
    pub fn prune(&self, logged_by_segment_upto: u64) -> Result<(), WalError> {
        for segment in self.segments()? {
            let last = BagReader::open(&segment)
                .ok()
                .and_then(|r| {
                    r.messages(&[TOPIC])
                        .filter_map(|m| m.decode::<Experience>().ok())
                        .map(|m| m.sequence)
                        .max()
                })
                .unwrap_or(0);
            if last <= logged_by_segment_upto {
                fs::remove_dir_all(&segment).map_err(|source| WalError::Io {
                    path: segment.clone(),
                    source,
                })?;
            }
        }
        Ok(())
    }

    /// Removes the whole log (a new session starts).
    pub fn clear(&self) -> Result<(), WalError> {
        match fs::remove_dir_all(&self.0) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(self.io(e)),
            _ => Ok(()),
        }
    }
}

fn segment_number(path: &Path) -> Option<u64> {
    let name = path.file_name()?.to_str()?;
    (name.len() == 6).then(|| name.parse().ok()).flatten()
}

fn bag_error(path: &Path, source: BagError) -> WalError {
    WalError::Bag {
        path: path.to_path_buf(),
        source: Box::new(source),
    }
}

/// This process's bag of the log. It is opened at the first append, so a node that hands
/// its learner nothing writes nothing; for a new session (`fresh`) the previous session's log
/// is removed then too, not before: a node started without `resume` by mistake and stopped
/// again at once leaves the log it would have resumed from.
pub struct WalWriter {
    folder: WalFolder,
    origin: String,
    fresh: bool,
    next: u64,
    open: Option<Segment>,
    /// Full bags being finished on threads of their own.
    finishing: Vec<std::thread::JoinHandle<()>>,
}

/// An open bag of the log.
struct Segment {
    writer: BagWriter,
    topic: TopicId,
    dir: PathBuf,
    /// Records written to it.
    records: u64,
}

/// Finishes a full bag on a thread of its own: writing its summary takes milliseconds the
/// serving loop, which appends, must not wait (every record is already with the OS; a
/// process killed meanwhile leaves a bag without summary, which reads as a killed one's).
fn finish_aside(segment: Segment) -> Option<std::thread::JoinHandle<()>> {
    let Segment { writer, dir, .. } = segment;
    let spawned = std::thread::Builder::new()
        .name("wal-finish".into())
        .spawn(move || {
            if let Err(e) = writer.finish() {
                tracing::warn!(
                    "write-ahead log bag {} not finished (it reads to its last record): {e}",
                    dir.display()
                );
            }
        });
    spawned
        .map_err(|e| {
            tracing::warn!("write-ahead log: no thread to finish a full bag ({e}); left as it is")
        })
        .ok()
}

/// Records per bag of the log before the next starts. Each record is a chunk of its own (so
/// it reaches the OS at once), and the MCAP writer keeps every chunk's index in memory until
/// the bag is finished (≈ 0.7 KB per record, measured: 200k records held 155 MB): bounded
/// bags keep the node's memory flat over a long session (200k records: 18 MB). Finishing one
/// writes its summary, ≈ 1 MB, on another thread ([`finish_aside`]).
pub const SEGMENT_RECORDS: u64 = 10_000;

impl std::fmt::Debug for WalWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WalWriter")
            .field("folder", &self.folder)
            .field("next", &self.next)
            .field("open", &self.open.as_ref().map(|s| &s.dir))
            .finish()
    }
}

impl WalWriter {
    /// This process's bag in `folder` for the session `origin`, whose first event is
    /// numbered `next`; `fresh` for a new session, whose first append removes the old log.
    pub fn new(folder: WalFolder, origin: &str, next: u64, fresh: bool) -> Self {
        Self {
            folder,
            origin: origin.into(),
            fresh,
            next,
            open: None,
            finishing: Vec::new(),
        }
    }

    /// The number the next event gets.
    pub fn next_sequence(&self) -> u64 {
        self.next
    }

    /// Numbers `record` (an event the learner's queue just took) with the next number and
    /// appends it, handing it to the OS. The number is taken even when the write fails: the
    /// learner counts the event, and replay then finds a hole there.
    ///
    /// # Errors
    /// I/O and bag errors (the caller counts them; the event is still learned from).
    pub fn append(&mut self, mut record: Experience) -> Result<u64, WalError> {
        record.sequence = self.next;
        self.next += 1;
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let segment = match self.open.take() {
            Some(segment) => segment,
            None => self.open_segment()?,
        };
        let segment = self.open.insert(segment);
        segment
            .writer
            .write(segment.topic, now, &record)
            .and_then(|()| segment.writer.close_chunk())
            .map_err(|e| bag_error(&segment.dir, e))?;
        segment.records += 1;
        if segment.records >= SEGMENT_RECORDS {
            if let Some(full) = self.open.take() {
                self.finishing.retain(|h| !h.is_finished());
                self.finishing.extend(finish_aside(full));
            }
        }
        Ok(record.sequence)
    }

    /// Starts this process's bag: the folder (emptied first for a new session), its
    /// `lineage`, and the next segment number.
    fn open_segment(&mut self) -> Result<Segment, WalError> {
        let folder = &self.folder;
        if std::mem::take(&mut self.fresh) {
            folder.clear()?;
        }
        fs::create_dir_all(folder.path()).map_err(|s| folder.io(s))?;
        fs::write(folder.lineage_file(), format!("{}\n", self.origin)).map_err(|s| folder.io(s))?;
        let number = folder
            .segments()?
            .last()
            .and_then(|p| segment_number(p))
            .map_or(1, |n| n + 1);
        let dir = folder.path().join(format!("{number:06}"));
        let options = WriterOptions {
            // Each append closes its chunk (see the module docs); compressing a chunk of
            // one record would cost more than it saves.
            compress: false,
            ..WriterOptions::default()
        };
        let mut writer = BagWriter::create(&dir, options).map_err(|e| bag_error(&dir, e))?;
        let topic = writer
            .add_topic::<Experience>(TOPIC, QosSummary::default())
            .map_err(|e| bag_error(&dir, e))?;
        Ok(Segment {
            writer,
            topic,
            dir,
            records: 0,
        })
    }

    /// Finishes the bag, if one was opened (summary and `metadata.yaml`).
    ///
    /// # Errors
    /// Bag errors.
    pub fn finish(self) -> Result<(), WalError> {
        for h in self.finishing {
            let _ = h.join();
        }
        match self.open {
            Some(Segment { writer, dir, .. }) => {
                writer.finish().map(|_| ()).map_err(|e| bag_error(&dir, e))
            }
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn transition(x: f32, goals: bool) -> Event {
        Event::Transition(Transition {
            obs: vec![x, x + 1.0],
            action: vec![0.5],
            reward: -x,
            next_obs: vec![x + 2.0, x + 3.0],
            terminated: false,
            truncated: x > 2.0,
            goals: goals.then(|| [vec![x], vec![1.0], vec![x + 0.5]]),
        })
    }

    fn logged(sequence: u64, event: Event) -> Logged {
        Logged {
            sequence,
            event,
            observed: sequence.is_multiple_of(2),
        }
    }

    #[test]
    fn messages_carry_every_field_of_an_event() {
        for event in [transition(1.0, false), transition(3.0, true), Event::Gap] {
            let l = logged(7, event);
            assert_eq!(Logged::from_message(l.to_message()), l);
        }
    }

    #[test]
    fn replay_takes_what_follows_the_checkpoint_and_fills_holes_with_gaps() {
        let all: Vec<Logged> = [1, 2, 3, 4, 6, 7, 3]
            .into_iter()
            .map(|s| logged(s, transition(s as f32, false)))
            .collect();
        let replay = plan_replay(all, 2);
        let numbers: Vec<(u64, bool)> = replay
            .events
            .iter()
            .map(|l| (l.sequence, l.event == Event::Gap))
            .collect();
        assert_eq!(
            numbers,
            [(3, false), (4, false), (5, true), (6, false), (7, false)]
        );
        assert_eq!((replay.holes, replay.last), (vec![(5, 5)], 7));
        let none = plan_replay(Vec::new(), 9);
        assert_eq!((none.events.len(), none.last), (0, 9));
    }

    #[test]
    fn a_long_session_goes_into_bounded_bags_and_reads_back_whole() {
        let tmp = tempfile::tempdir().unwrap();
        let folder = WalFolder::of_autosave(&tmp.path().join("a"));
        let mut w = WalWriter::new(folder.clone(), "abc", 1, false);
        let n = SEGMENT_RECORDS + 3;
        for s in 1..=n {
            w.append(logged(s, Event::Gap).to_message()).unwrap();
        }
        w.finish().unwrap();
        assert_eq!(folder.segments().unwrap().len(), 2);
        let read = folder.read("abc").unwrap();
        assert_eq!(read.len() as u64, n);
        assert!(read.iter().zip(1..).all(|(l, s)| l.sequence == s));
    }

    #[test]
    fn bags_of_several_processes_read_back_and_prune() {
        let tmp = tempfile::tempdir().unwrap();
        let folder = WalFolder::of_autosave(&tmp.path().join("ckpt-autosave"));
        assert_eq!(folder.read("abc").unwrap(), Vec::new(), "no log yet");
        let mut first = WalWriter::new(folder.clone(), "abc", 1, false);
        for s in 1..=3 {
            let event = if s == 2 {
                Event::Gap
            } else {
                transition(s as f32, true)
            };
            assert_eq!(first.append(logged(s, event).to_message()).unwrap(), s);
        }
        assert_eq!(experience(&Event::Start, true), None);
        // Killed: never finished. The next process reads it as it stands.
        drop(first);
        let mut second = WalWriter::new(folder.clone(), "abc", 4, false);
        second
            .append(logged(4, transition(4.0, true)).to_message())
            .unwrap();
        second.finish().unwrap();
        let read = folder.read("abc").unwrap();
        assert_eq!(
            read.iter().map(|l| l.sequence).collect::<Vec<_>>(),
            [1, 2, 3, 4]
        );
        assert_eq!(read[1].event, Event::Gap);
        assert!(matches!(
            folder.read("other"),
            Err(WalError::Lineage { .. })
        ));
        folder.prune(3).unwrap();
        let left = folder.read("abc").unwrap();
        assert_eq!(left.iter().map(|l| l.sequence).collect::<Vec<_>>(), [4]);
        // A new session: nothing changes until its first event, which replaces the log.
        let mut third = WalWriter::new(folder.clone(), "def", 1, true);
        assert_eq!(folder.read("abc").unwrap().len(), 1);
        third.append(logged(1, Event::Gap).to_message()).unwrap();
        third.finish().unwrap();
        assert!(folder.read("abc").is_err(), "another session's log now");
        assert_eq!(folder.read("def").unwrap().len(), 1);
        folder.clear().unwrap();
        assert!(!folder.path().exists());
        WalWriter::new(folder.clone(), "def", 1, true)
            .finish()
            .unwrap();
        assert!(
            !folder.path().exists(),
            "nothing handed over, nothing written"
        );
    }
}
