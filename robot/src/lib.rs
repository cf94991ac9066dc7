//! A robot described by standard ROS 2 interfaces instead of egtqc's own `Observation`
//! message: the robot file ([`file`]) says which joints of a `sensor_msgs/JointState`, which
//! IMU, which tf frames, odometry and goal topics make the policy's input, in the checkpoint's
//! order, and which controllers take its output; [`Assembler`] builds the input from the
//! newest messages and [`commands`] the controllers' messages from an action.
//!
//! Everything here is free of I/O and of threads, the way ros2_control describes a robot by
//! joint names and interfaces rather than by index: the policy node subscribes to the topics
//! the file names, feeds what arrives to the assembler, and publishes what [`commands`]
//! returns. [`PolicySteps`] turns the robot's control steps into the steps of a policy
//! trained with a time feature or action repeat, live in the node and over recordings.

pub mod assemble;
pub mod command;
pub mod error;
pub mod file;
pub mod frames;
pub mod intervention;
pub mod policy_steps;

pub use assemble::{Assembler, Inputs, Refused};
pub use command::{commands, Addressed, Command};
pub use error::RobotError;
pub use file::RobotFile;
pub use intervention::Intervention;
pub use policy_steps::{PolicySteps, RobotStep};
