//! Joint readouts: what a robot driver publishes as `sensor_msgs/JointState`.
//!
//! Only hinge and slide joints are reported: a `JointState` entry holds one scalar position,
//! and free/ball joints (a floating base, say) have no such scalar. Effort is the actuator
//! force projected on the joint (`qfrc_actuator`), which is what a torque sensor would read.

use egtqc_core::env::JointReadout;
use mujoco_rs::prelude::{MjModel, MjtJoint, MjtObjBase};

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
