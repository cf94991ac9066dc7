//! What can go wrong recording from or playing onto DDS.

use std::path::PathBuf;

/// Errors of [`crate::record()`] and [`crate::play()`].
#[derive(Debug, thiserror::Error)]
pub enum BagDdsError {
    #[error(transparent)]
    Bag(#[from] egtqc_bag::BagError),
    #[error("cannot create the DDS {what} for `{topic}`: {message}")]
    Create {
        what: &'static str,
        topic: String,
        message: String,
    },
    #[error("topic `{topic}` is not in {}; it has: {}", bag.display(), have.join(", "))]
    TopicNotInBag {
        topic: String,
        bag: PathBuf,
        have: Vec<String>,
    },
    #[error("topic `{topic}` has type `{type_name}`, which is not a ROS type name pkg/msg/Name")]
    TypeName { topic: String, type_name: String },
    #[error("--rate must be between 0.001 and 1e6, not {0}")]
    Rate(f64),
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
