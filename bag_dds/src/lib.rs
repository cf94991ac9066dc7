//! `egtqc bag record` / `egtqc bag play`: rosbag2-compatible MCAP bags recorded from, and
//! replayed onto, a live ROS 2 graph over DDS.
//!
//! This lives outside egtqc_core because egtqc_core is the offline core and must not depend
//! on DDS; the `egtqc` CLI forwards these two subcommands to this crate's `egtqc-bag-dds`
//! binary. Messages travel as raw CDR ([`raw`]), so any ROS type can be recorded and
//! replayed without a Rust definition of it.

pub mod error;
pub mod names;
pub mod play;
pub mod qos;
pub mod raw;
pub mod record;

pub use error::BagDdsError;
pub use play::{play, PlayOptions, PlayReport};
pub use record::{record, RecordOptions};
