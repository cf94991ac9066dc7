//! sim_bridge: a MuJoCo task behind the topics a robot driver offers.
//!
//! The simulator side has no I/O, so its behaviour is tested without DDS:
//! - [`cli`]: the command line;
//! - [`endpoints`]: the topics and services, as one typed list;
//! - [`managed`]: the lifecycle callbacks (`configure` builds the task, `activate` steps);
//! - [`bridge`]: commands in (validated, clipped, watchdog), observations, joint states and
//!   clock out, episodes rolled over;
//! - [`cartesian`]: a Fetch task's commands through standard interfaces (a MoveIt Servo
//!   twist and a gripper command) paired into its action;
//! - [`pacing`]: when to step (real time at a factor, or lockstep with the controller);
//! - [`params`]: the bridge's parameters as one typed value;
//! - [`report`]: `/diagnostics` and the exit summary;
//! - [`scene`]: `/tf` and the scene's markers (a robot you can see in RViz or Foxglove);
//! - [`task`]: building the task (with its dynamics shift), and the bridge's error;
//! - [`timing`]: the real-time loop's lateness.
//!
//! [`node`] is the thin DDS shell around them.

#![warn(missing_docs)]

pub mod bridge;
pub mod cartesian;
pub mod cli;
pub mod endpoints;
pub mod managed;
pub mod node;
pub mod pacing;
pub mod params;
pub mod report;
pub mod scene;
pub mod standard;
pub mod task;
pub mod timing;
