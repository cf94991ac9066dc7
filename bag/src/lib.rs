//! # egtqc_bag
//!
//! MCAP rosbags: rosbag2-compatible bag folders (`DIR/DIR_0.mcap` + `metadata.yaml`), written
//! in-process by the nodes ([`Recorder`] over [`BagWriter`]) and read back by
//! [`BagReader`] — indexed through the MCAP summary, or by a linear recovery scan when a crash
//! or damage took the summary — with typed ([`BagMessage::decode`]) and schema-driven
//! ([`dynamic`]) decoding. The reader memory-maps the `.mcap` and decodes it chunk by chunk
//! while iterating, so reading a bag costs a few chunks of memory whatever its size.
//!
//! It knows neither the learner nor MuJoCo: the policy node, sim_bridge, `egtqc-bag-dds` and
//! the analysis crate all read and write bags through it.

#![warn(missing_docs)]

pub mod cdr;
pub mod dynamic;
pub mod error;
pub mod info;
mod mapped;
pub mod metadata;
pub mod qos;
pub mod reader;
pub mod recorder;
mod records;
mod scan;
pub mod writer;

pub use dynamic::{MsgSchema, Value};
pub use error::{BagError, BagWarning};
pub use info::BagInfo;
pub use metadata::BagMetadata;
pub use qos::QosSummary;
pub use reader::{BagMessage, BagReader, Messages, TopicInfo};
pub use recorder::{RecordStats, Recorder, RecorderOptions};
pub use writer::{BagWriter, TopicId, WriteSummary, WriterOptions};
