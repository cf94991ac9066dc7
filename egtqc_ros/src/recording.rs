//! The session bag a node writes with `--record DIR`: an [`egtqc_bag::Recorder`] (serialise
//! and `try_send`, never block the control loop) behind typed topic handles, with failures
//! logged at most once a second instead of returned into the loop.

use std::collections::BTreeMap;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egtqc_bag::{
    BagError, BagMetadata, QosSummary, RecordStats, Recorder, RecorderOptions, TopicId,
};
use egtqc_msgs::{RosType, Time};

use crate::Throttle;

/// Why a bag could not be started or finished.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The bag folder or its writer could not be created.
    #[error("creating the bag {dir}")]
    Create {
        /// Bag folder.
        dir: PathBuf,
        /// What the bag writer said.
        #[source]
        source: Box<BagError>,
    },
    /// A topic could not be added.
    #[error("adding {topic} to the bag {dir}")]
    Topic {
        /// Bag folder.
        dir: PathBuf,
        /// Topic name.
        topic: String,
        /// What the bag writer said.
        #[source]
        source: Box<BagError>,
    },
    /// The writer failed while finishing (summary, `metadata.yaml`).
    #[error("finishing the bag {dir}")]
    Finish {
        /// Bag folder.
        dir: PathBuf,
        /// What the bag writer said.
        #[source]
        source: Box<BagError>,
    },
}

/// A topic of a [`Recording`]; only messages of type `T` can be recorded on it.
#[derive(Debug)]
pub struct BagTopic<T> {
    id: TopicId,
    _msg: PhantomData<fn(&T)>,
}

impl<T> Clone for BagTopic<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for BagTopic<T> {}

/// A node's bag, open for recording.
pub struct Recording {
    recorder: Recorder,
    folder: PathBuf,
    errors: Throttle,
    /// `custom_data` entries for metadata.yaml, written by [`Recording::finish`].
    custom_data: BTreeMap<String, String>,
}

impl Recording {
    /// Creates the bag folder `dir` (it must not exist yet) and starts its writer thread.
    ///
    /// # Errors
    /// [`RecordingError::Create`] when the folder or the writer cannot be created.
    pub fn create(dir: &Path) -> Result<Self, RecordingError> {
        let recorder = Recorder::create(dir, RecorderOptions::default()).map_err(|source| {
            RecordingError::Create {
                dir: dir.to_path_buf(),
                source: Box::new(source),
            }
        })?;
        Ok(Self {
            recorder,
            folder: dir.to_path_buf(),
            errors: Throttle::new(Duration::from_secs(1)),
            custom_data: BTreeMap::new(),
        })
    }

    /// Adds (or replaces) the entry `key: value` of metadata.yaml's `custom_data`, rosbag2's
    /// place for what a recorder wants to say about the session (the bridge's dynamics
    /// shift, say). Written when the bag is finished.
    pub fn set_custom_data(&mut self, key: impl Into<String>, value: impl Into<String>) {
        self.custom_data.insert(key.into(), value.into());
    }

    /// Adds the topic `name` of type `T` (with the default QoS summary). Call at start-up: it
    /// waits for the writer thread.
    ///
    /// # Errors
    /// [`RecordingError::Topic`]: a type without a shipped definition, a duplicate topic, or
    /// a writer that stopped.
    pub fn topic<T: RosType>(&self, name: &str) -> Result<BagTopic<T>, RecordingError> {
        self.topic_with_qos(name, QosSummary::default())
    }

    /// [`Recording::topic`] with the QoS the topic is published with (e.g.
    /// [`QosSummary::latched`]), so that `ros2 bag play` offers it the same way.
    ///
    /// # Errors
    /// As [`Recording::topic`].
    pub fn topic_with_qos<T: RosType>(
        &self,
        name: &str,
        qos: QosSummary,
    ) -> Result<BagTopic<T>, RecordingError> {
        let id =
            self.recorder
                .add_topic::<T>(name, qos)
                .map_err(|source| RecordingError::Topic {
                    dir: self.folder.clone(),
                    topic: name.to_string(),
                    source: Box::new(source),
                })?;
        Ok(BagTopic {
            id,
            _msg: PhantomData,
        })
    }

    /// Records `msg` on `topic`, stamped with the wall clock (rosbag2's log time). Never
    /// blocks; a failure (a dead writer, a full disk) is logged, at most once a second.
    pub fn record<T: RosType>(&mut self, topic: BagTopic<T>, msg: &T) {
        if let Err(e) = self.recorder.record(topic.id, Time::now().as_nanos(), msg) {
            if let Some(n) = self.errors.allow(Instant::now()) {
                tracing::error!(
                    "recording failed ({n} more suppressed): {}",
                    crate::with_causes(&e)
                );
            }
        }
    }

    /// The bag folder.
    pub fn folder(&self) -> &Path {
        &self.folder
    }

    /// Drains the queue, finishes the bag, adds the [`Recording::set_custom_data`] entries to
    /// its metadata.yaml and logs what it holds.
    ///
    /// # Errors
    /// [`RecordingError::Finish`] with the writer thread's first error, or when metadata.yaml
    /// cannot be read back or rewritten.
    pub fn finish(self) -> Result<RecordStats, RecordingError> {
        let folder = self.folder;
        let finish_error = |source| RecordingError::Finish {
            dir: folder.clone(),
            source: Box::new(source),
        };
        let stats = self.recorder.finish().map_err(finish_error)?;
        if !self.custom_data.is_empty() {
            add_custom_data(&folder, self.custom_data).map_err(finish_error)?;
        }
        tracing::info!(
            "recorded {} messages into {} ({} dropped)",
            stats.bag.message_count,
            folder.display(),
            stats.dropped
        );
        Ok(stats)
    }
}

/// Merges `entries` into the `custom_data` of the finished bag's metadata.yaml. The bag writer
/// writes the file last and whole; this rewrites it the same way (a temporary file renamed
/// over it), so a reader never sees half a file.
fn add_custom_data(folder: &Path, entries: BTreeMap<String, String>) -> Result<(), BagError> {
    let path = folder.join("metadata.yaml");
    let text = std::fs::read_to_string(&path).map_err(|e| BagError::io(&path, e))?;
    let mut meta = BagMetadata::parse(&text)?;
    meta.custom_data.get_or_insert_default().extend(entries);
    let tmp = folder.join("metadata.yaml.tmp");
    std::fs::write(&tmp, meta.to_yaml()).map_err(|e| BagError::io(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| BagError::io(&path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_bag::BagReader;
    use egtqc_msgs::Float64MultiArray;

    #[test]
    fn records_typed_topics_into_a_readable_bag() {
        let dir = tempfile::tempdir().unwrap();
        let bag = dir.path().join("node");
        let mut rec = Recording::create(&bag).unwrap();
        let commands = rec.topic::<Float64MultiArray>("/commands").unwrap();
        assert!(
            rec.topic::<Float64MultiArray>("/commands").is_err(),
            "duplicate topic"
        );
        for i in 0..3 {
            rec.record(commands, &Float64MultiArray::from_vec(vec![f64::from(i)]));
        }
        assert_eq!(rec.folder(), bag);
        let stats = rec.finish().unwrap();
        assert_eq!((stats.bag.message_count, stats.dropped), (3, 0));
        let reader = BagReader::open(&bag).unwrap();
        assert_eq!(reader.metadata().unwrap().custom_data, None);
        assert!(matches!(
            Recording::create(&bag),
            Err(RecordingError::Create { .. })
        ));
    }

    #[test]
    fn custom_data_lands_in_metadata_yaml() {
        let dir = tempfile::tempdir().unwrap();
        let bag = dir.path().join("node");
        let mut rec = Recording::create(&bag).unwrap();
        let commands = rec.topic::<Float64MultiArray>("/commands").unwrap();
        rec.record(commands, &Float64MultiArray::from_vec(vec![1.0]));
        rec.set_custom_data("dynamics", "none");
        rec.set_custom_data("dynamics", "mass=2,friction=0.5");
        rec.set_custom_data("note", "");
        let stats = rec.finish().unwrap();
        assert_eq!(stats.bag.message_count, 1);
        let reader = BagReader::open(&bag).unwrap();
        let meta = reader.metadata().unwrap();
        let custom = meta.custom_data.as_ref().unwrap();
        assert_eq!(custom["dynamics"], "mass=2,friction=0.5");
        assert_eq!(custom["note"], "");
        assert_eq!(meta.message_count, 1, "the rest of the metadata is kept");
        assert!(!bag.join("metadata.yaml.tmp").exists());
    }
}
