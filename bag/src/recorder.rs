//! [`Recorder`]: what the ROS nodes call from their control loops. The caller only serialises
//! (a few hundred ns for a JointState) and `try_send`s into a bounded channel; a background
//! thread owns the [`BagWriter`] and does the compression and disk I/O. When the channel is
//! full the message is dropped and counted, never waited for: a late control step costs more
//! than a missing log line.

use super::cdr;
use super::error::{BagError, Result};
use super::qos::QosSummary;
use super::writer::{BagWriter, TopicId, WriteSummary, WriterOptions};
use egtqc_msgs::RosType;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Recorder settings.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// Messages that may wait for the writer thread before `record` starts dropping.
    pub queue_capacity: usize,
    /// How the bag is chunked and compressed.
    pub writer: WriterOptions,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            queue_capacity: 4096,
            writer: WriterOptions::default(),
        }
    }
}

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordStats {
    /// The finished bag.
    pub bag: WriteSummary,
    /// Messages `record` dropped because the queue was full.
    pub dropped: u64,
}

enum Command {
    AddTopic {
        name: String,
        type_name: &'static str,
        schema: String,
        qos: String,
        reply: mpsc::Sender<Result<TopicId>>,
    },
    Message {
        topic: TopicId,
        time_ns: u64,
        payload: Vec<u8>,
    },
}

struct Shared {
    dropped: AtomicU64,
    /// Nanoseconds after `epoch` of the last "dropping" log line.
    last_drop_log: AtomicU64,
    epoch: Instant,
    /// Why the writer thread stopped early, for `record` to report.
    failure: Mutex<Option<String>>,
}

/// Records messages into a bag from any thread without blocking it (see the module docs).
pub struct Recorder {
    tx: Option<SyncSender<Command>>,
    thread: Option<JoinHandle<Result<WriteSummary>>>,
    shared: Arc<Shared>,
    folder: PathBuf,
}

impl Recorder {
    /// Creates the bag folder and starts the writer thread.
    ///
    /// # Errors
    /// What [`BagWriter::create`] returns, or [`BagError::Io`] if the thread cannot start.
    pub fn create(dir: impl AsRef<Path>, options: RecorderOptions) -> Result<Self> {
        let folder = dir.as_ref().to_path_buf();
        let writer = BagWriter::create(&folder, options.writer.clone())?;
        let (tx, rx) = mpsc::sync_channel(options.queue_capacity.max(1));
        let shared = Arc::new(Shared {
            dropped: AtomicU64::new(0),
            last_drop_log: AtomicU64::new(0),
            epoch: Instant::now(),
            failure: Mutex::new(None),
        });
        let thread_shared = shared.clone();
        let thread = std::thread::Builder::new()
            .name("egtqc-bag".into())
            .spawn(move || run(writer, rx, thread_shared))
            .map_err(|e| BagError::io(&folder, e))?;
        Ok(Self {
            tx: Some(tx),
            thread: Some(thread),
            shared,
            folder,
        })
    }

    /// Adds a topic (waits for the writer thread: call at start-up, not in the loop).
    ///
    /// # Errors
    /// [`BagError::Schema`] for a type without a shipped definition, [`BagError::DuplicateTopic`],
    /// [`BagError::RecorderStopped`].
    pub fn add_topic<T: RosType>(&self, name: &str, qos: QosSummary) -> Result<TopicId> {
        let schema = egtqc_msgs::schema_text(T::TYPE_NAME).map_err(|source| BagError::Schema {
            type_name: T::TYPE_NAME.into(),
            source,
        })?;
        let (reply, answer) = mpsc::channel();
        self.sender()?
            .send(Command::AddTopic {
                name: name.into(),
                type_name: T::TYPE_NAME,
                schema,
                qos: qos.to_yaml(),
                reply,
            })
            .map_err(|_| self.stopped())?;
        answer.recv().map_err(|_| self.stopped())?
    }

    /// Serialises `msg` and queues it; returns at once. A full queue drops the message (see
    /// [`Recorder::dropped`]).
    ///
    /// # Errors
    /// [`BagError::Encode`] when the value does not serialise, [`BagError::RecorderStopped`]
    /// when the writer thread has died (e.g. the disk is full).
    pub fn record<T: RosType>(&self, topic: TopicId, time_ns: u64, msg: &T) -> Result<()> {
        let payload = cdr::encode(msg)?;
        self.record_serialized(topic, time_ns, payload)
    }

    /// [`Recorder::record`] for an already serialised payload (header + CDR body).
    pub fn record_serialized(&self, topic: TopicId, time_ns: u64, payload: Vec<u8>) -> Result<()> {
        match self.sender()?.try_send(Command::Message {
            topic,
            time_ns,
            payload,
        }) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => {
                let total = self.shared.dropped.fetch_add(1, Ordering::Relaxed) + 1;
                self.log_drop(total);
                Ok(())
            }
            Err(TrySendError::Disconnected(_)) => Err(self.stopped()),
        }
    }

    /// Messages dropped so far because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// The bag folder.
    pub fn folder(&self) -> &Path {
        &self.folder
    }

    /// Drains the queue, finishes the bag (summary, metadata.yaml) and joins the thread.
    ///
    /// # Errors
    /// The writer thread's first error.
    pub fn finish(mut self) -> Result<RecordStats> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<RecordStats> {
        self.tx = None; // disconnects: the thread drains and finishes
        let thread = self.thread.take().ok_or(BagError::Finished)?;
        let bag = thread
            .join()
            .map_err(|_| BagError::RecorderStopped("the writer thread panicked".into()))??;
        Ok(RecordStats {
            bag,
            dropped: self.dropped(),
        })
    }

    fn sender(&self) -> Result<&SyncSender<Command>> {
        self.tx.as_ref().ok_or(BagError::Finished)
    }

    fn stopped(&self) -> BagError {
        let why = self
            .shared
            .failure
            .lock()
            .ok()
            .and_then(|f| f.clone())
            .unwrap_or_else(|| "unknown reason".into());
        BagError::RecorderStopped(why)
    }

    /// Logs at most once a second, so a saturated disk does not also flood the log.
    fn log_drop(&self, total: u64) {
        let now = self.shared.epoch.elapsed().as_nanos() as u64;
        let last = self.shared.last_drop_log.load(Ordering::Relaxed);
        if (last == 0 || now.saturating_sub(last) >= 1_000_000_000)
            && self
                .shared
                .last_drop_log
                .compare_exchange(last, now.max(1), Ordering::Relaxed, Ordering::Relaxed)
                .is_ok()
        {
            tracing::warn!(
                folder = %self.folder.display(),
                dropped = total,
                "bag recorder queue full; dropping messages"
            );
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.thread.is_some() {
            if let Err(e) = self.finish_inner() {
                tracing::warn!(folder = %self.folder.display(), "bag recorder: {e}");
            }
        }
    }
}

fn run(mut writer: BagWriter, rx: Receiver<Command>, shared: Arc<Shared>) -> Result<WriteSummary> {
    // The thread polls instead of blocking in `recv`: a blocked receiver makes every
    // `try_send` pay a futex wake-up (a syscall, microseconds) on the control loop's thread.
    let poll = Duration::from_millis(2);
    let folder = writer.folder().to_path_buf();
    let fail = |e: BagError| {
        if let Ok(mut f) = shared.failure.lock() {
            *f = Some(failure_text(&folder, &e));
        }
        e
    };
    loop {
        match rx.try_recv() {
            Ok(Command::Message {
                topic,
                time_ns,
                payload,
            }) => writer
                .write_serialized(topic, time_ns, &payload)
                .map_err(fail)?,
            Ok(Command::AddTopic {
                name,
                type_name,
                schema,
                qos,
                reply,
            }) => {
                // A bad topic is the caller's error, not the recorder's.
                let _ = reply.send(writer.add_topic_raw(&name, type_name, &schema, &qos));
            }
            Err(mpsc::TryRecvError::Empty) => {
                writer.flush_if_due().map_err(fail)?;
                std::thread::sleep(poll);
            }
            Err(mpsc::TryRecvError::Disconnected) => break,
        }
    }
    writer.finish().map_err(fail)
}

/// Why the writer thread stopped, for [`BagError::RecorderStopped`]: the bag folder and the
/// whole chain of causes, since that text is all a caller gets (an MCAP I/O error says
/// "I/O error from writing" and only its source says "No space left on device").
fn failure_text(folder: &Path, e: &BagError) -> String {
    let mut text = format!("{}: {e}", folder.display());
    let mut source = std::error::Error::source(e);
    while let Some(s) = source {
        let s_text = s.to_string();
        // A foreign error that prints its own source would otherwise say it twice.
        if !text.ends_with(&s_text) {
            text.push_str(": ");
            text.push_str(&s_text);
        }
        source = s.source();
    }
    text
}
