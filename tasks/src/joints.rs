//! Joint, sensor and floating-base readouts: what a robot's drivers publish as
//! `sensor_msgs/JointState`, one array per sensor, and `nav_msgs/Odometry`.
//!
//! Only hinge and slide joints are in the joint readout: a `JointState` entry holds one scalar
//! position, and free/ball joints (a floating base, say) have no such scalar; the free joint's
//! body is the floating base instead. Effort is the actuator force projected on the joint
//! (`qfrc_actuator`), which is what a torque sensor would read.

use egtqc_core::env::{BaseReadout, JointReadout, SensorReadout};
use mujoco_rs::prelude::{MjModel, MjtJoint, MjtObjBase};

/// Every sensor of a model with its `sensordata` entries, in model order.
pub fn read_sensors(model: &MjModel, sensordata: &[f64]) -> Vec<SensorReadout> {
    let n = model.ffi().nsensor as usize;
    (0..n)
        .map(|i| {
            let (adr, dim) = (
                model.sensor_adr()[i] as usize,
                model.sensor_dim()[i] as usize,
            );
            SensorReadout {
                name: match model.id_to_name(MjtObjBase::mjOBJ_SENSOR, i) {
                    Some(name) if !name.is_empty() => name.to_string(),
                    _ => format!("sensor{i}"),
                },
                values: sensordata[adr..adr + dim].to_vec(),
            }
        })
        .collect()
}

/// The body of the model's first free joint, with its pose from `qpos` and velocity from
/// `qvel` as MuJoCo keeps them (see [`BaseReadout`]).
pub fn read_floating_base(model: &MjModel, qpos: &[f64], qvel: &[f64]) -> Option<BaseReadout> {
    let njnt = model.ffi().njnt as usize;
    let j = (0..njnt).find(|&j| model.jnt_type()[j] == MjtJoint::mjJNT_FREE)?;
    let body = model.jnt_bodyid()[j] as usize;
    let (qa, da) = (
        model.jnt_qposadr()[j] as usize,
        model.jnt_dofadr()[j] as usize,
    );
    let three = |v: &[f64]| [v[0], v[1], v[2]];
    Some(BaseReadout {
        body: match model.id_to_name(MjtObjBase::mjOBJ_BODY, body) {
            Some(name) if !name.is_empty() => name.to_string(),
            _ => format!("body_{body}"),
        },
        position: three(&qpos[qa..]),
        quaternion_wxyz: [qpos[qa + 3], qpos[qa + 4], qpos[qa + 5], qpos[qa + 6]],
        linear_velocity_world: three(&qvel[da..]),
        angular_velocity_body: three(&qvel[da + 3..]),
    })
}

/// Reads the hinge and slide joints of a model from its data's `qpos`, `qvel` and
/// `qfrc_actuator` (taken apart so any `MjData` owner type works).
pub fn read_joints(model: &MjModel, qpos: &[f64], qvel: &[f64], qfrc: &[f64]) -> JointReadout {
    let njnt = model.ffi().njnt as usize;
    let mut out = JointReadout::default();
    for j in 0..njnt {
        if !matches!(
            model.jnt_type()[j],
            MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE
        ) {
            continue;
        }
        let name = match model.id_to_name(MjtObjBase::mjOBJ_JOINT, j) {
            Some(n) if !n.is_empty() => n.to_string(),
            _ => format!("joint{j}"),
        };
        let (qa, da) = (
            model.jnt_qposadr()[j] as usize,
            model.jnt_dofadr()[j] as usize,
        );
        out.name.push(name);
        out.position.push(qpos[qa]);
        out.velocity.push(qvel[da]);
        out.effort.push(qfrc[da]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mujoco::load_model;

    #[test]
    fn walker_reports_its_named_hinges_and_slides() {
        let model = load_model("dm_control/suite/walker.xml").unwrap_or_else(|e| panic!("{e}"));
        let mut data = model.make_data();
        data.qpos_mut()[3] = 0.25;
        data.ctrl_mut().fill(0.5);
        data.forward();
        let joints = read_joints(&model, data.qpos(), data.qvel(), data.qfrc_actuator());
        // walker.xml: rootz, rootx, rooty (slides/hinge of the planar base), then six hinges.
        assert_eq!(
            joints.name,
            [
                "rootz",
                "rootx",
                "rooty",
                "right_hip",
                "right_knee",
                "right_ankle",
                "left_hip",
                "left_knee",
                "left_ankle"
            ]
        );
        assert_eq!(joints.position[3], 0.25);
        assert_eq!(joints.velocity.len(), 9);
        assert!(joints.effort[3] != 0.0, "actuated hip shows an effort");
        assert_eq!(joints.effort[0], 0.0, "unactuated base slide");
    }
}
