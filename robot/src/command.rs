//! The policy's action as the messages the robot's controllers take, without I/O: each output
//! of the robot file consumes the next components of the action, maps them
//! (`action * scale + offset`) and becomes one message for its topic.

use egtqc_msgs::robot::{JointTrajectory, JointTrajectoryPoint, Twist, TwistStamped};
use egtqc_msgs::scene::Duration;
use egtqc_msgs::{Float64MultiArray, Header, Time};

use crate::error::RobotError;
use crate::file::{Output, OutputKind, RobotFile, TrajectoryInterface, TwistAxis};

/// One message for one controller.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// For a forward command controller.
    Forward(Float64MultiArray),
    /// For a joint trajectory controller.
    Trajectory(JointTrajectory),
    /// For MoveIt Servo.
    Twist(TwistStamped),
}

/// A command and the topic it goes to.
#[derive(Debug, Clone, PartialEq)]
pub struct Addressed {
    /// The output's topic.
    pub topic: String,
    /// The message.
    pub command: Command,
}

/// The commands of one action, one per output in the file's order, stamped `stamp`, for a
/// control period of `period` seconds (a trajectory's one point is reached after it).
///
/// # Errors
/// [`RobotError::Action`] when the action's length is not the outputs' total or a value is
/// not finite (nothing is sent then).
pub fn commands(
    file: &RobotFile,
    action: &[f64],
    stamp: Time,
    period: f64,
) -> Result<Vec<Addressed>, RobotError> {
    let total: usize = file.outputs.iter().map(Output::width).sum();
    if action.len() != total {
        return Err(RobotError::Action(format!(
            "{} values, the outputs take {total}",
            action.len()
        )));
    }
    if let Some(i) = action.iter().position(|a| !a.is_finite()) {
        return Err(RobotError::Action(format!(
            "component {i} is {}",
            action[i]
        )));
    }
    let mut rest = action;
    let mut out = Vec::with_capacity(file.outputs.len());
    for output in &file.outputs {
        let (mine, next) = rest.split_at(output.width());
        rest = next;
        let at = |v: &[f64], i: usize| if v.len() == 1 { v[0] } else { v[i] };
        let values: Vec<f64> = mine
            .iter()
            .enumerate()
            .map(|(i, a)| a * at(&output.scale, i) + at(&output.offset, i))
            .collect();
        out.push(Addressed {
            topic: output.topic.clone(),
            command: message(output, values, stamp, period)?,
        });
    }
    Ok(out)
}

fn message(
    output: &Output,
    values: Vec<f64>,
    stamp: Time,
    period: f64,
) -> Result<Command, RobotError> {
    Ok(match &output.kind {
        OutputKind::ForwardCommand { controller_joints } => {
            let data = controller_joints
                .iter()
                .map(|j| {
                    let at = output.joints.iter().position(|n| n == j);
                    at.map(|i| values[i]).ok_or_else(|| {
                        RobotError::Action(format!(
                            "output `{}`: controller joint `{j}` is not one of its joints",
                            output.name
                        ))
                    })
                })
                .collect::<Result<_, _>>()?;
            Command::Forward(Float64MultiArray {
                data,
                ..Default::default()
            })
        }
        OutputKind::JointTrajectory { interface } => {
            let nanos = (period * 1e9).round() as u64;
            let mut point = JointTrajectoryPoint {
                time_from_start: Duration {
                    sec: (nanos / 1_000_000_000) as i32,
                    nanosec: (nanos % 1_000_000_000) as u32,
                },
                ..Default::default()
            };
            match interface {
                TrajectoryInterface::Position => point.positions = values,
                TrajectoryInterface::Velocity => point.velocities = values,
            }
            Command::Trajectory(JointTrajectory {
                header: Header::new(stamp, ""),
                joint_names: output.joints.clone(),
                points: vec![point],
            })
        }
        OutputKind::Twist { axes, frame_id } => {
            let mut twist = Twist::default();
            for (axis, v) in axes.iter().zip(values) {
                let slot = match axis {
                    TwistAxis::LinearX => &mut twist.linear.x,
                    TwistAxis::LinearY => &mut twist.linear.y,
                    TwistAxis::LinearZ => &mut twist.linear.z,
                    TwistAxis::AngularX => &mut twist.angular.x,
                    TwistAxis::AngularY => &mut twist.angular.y,
                    TwistAxis::AngularZ => &mut twist.angular.z,
                };
                *slot = v;
            }
            Command::Twist(TwistStamped {
                header: Header::new(stamp, frame_id),
                twist,
            })
        }
    })
}
