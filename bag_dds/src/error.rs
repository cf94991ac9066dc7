//! What can go wrong recording from or playing onto DDS.

use std::path::PathBuf;

/// Errors of [`crate::record()`] and [`crate::play()`].
#[derive(Debug, thiserror::Error)]
pub enum BagDdsError {
    /// Opening, reading, creating or writing the bag failed.
    #[error(transparent)]
    Bag(#[from] egtqc_bag::BagError),
    /// RustDDS refused to create a publisher, subscriber, topic, reader or writer.
    #[error("cannot create the DDS {what} for `{topic}`: {message}")]
    Create {
        /// The kind of entity: `publisher`, `subscriber`, `topic`, `reader` or `writer`.
        what: &'static str,
        /// The ROS topic it was for; empty for the publisher and subscriber.
        topic: String,
        /// RustDDS's error, as text.
        message: String,
    },
    /// `play` was asked for a topic the bag does not hold.
    #[error("topic `{topic}` is not in {}; it has: {}", bag.display(), have.join(", "))]
    TopicNotInBag {
        /// The requested topic, made absolute.
        topic: String,
        /// The bag being played.
        bag: PathBuf,
        /// The topics the bag does hold.
        have: Vec<String>,
    },
    /// A bag topic's type has no DDS type name because it is not `pkg/kind/Name`.
    #[error("topic `{topic}` has type `{type_name}`, which is not a ROS type name pkg/msg/Name")]
    TypeName {
        /// The ROS topic.
        topic: String,
        /// The type name the bag stores for it.
        type_name: String,
    },
    /// `--rate` is below [`MIN_RATE`](crate::play::MIN_RATE), above
    /// [`MAX_RATE`](crate::play::MAX_RATE), or NaN; holds the value given.
    #[error("--rate must be between 0.001 and 1e6, not {0}")]
    Rate(f64),
    /// `record` was given no topics and not `--all`.
    #[error("nothing to record: name topics or pass --all")]
    NoTopics,
}

impl BagDdsError {
    /// A DDS entity (`what`) of `topic` could not be created.
    pub(crate) fn create(what: &'static str, topic: &str, e: impl std::fmt::Display) -> Self {
        Self::Create {
            what,
            topic: topic.to_string(),
            message: e.to_string(),
        }
    }
}
