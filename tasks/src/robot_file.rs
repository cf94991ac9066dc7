//! The robot file of a shipped task: the terms that rebuild the task's observation, in its
//! order, from what the task's robot publishes through standard interfaces
//! (`sim_bridge --interfaces standard`): `/joint_states` (every hinge and slide, by name),
//! `/tf` (every body, named as the body; for Fetch also the sites it observes, see
//! [`GRIP_FRAME`] and [`OBJECT_FRAME`]), `/sensors/<sensor>` (a `Float64MultiArray` per
//! MuJoCo sensor), `/odom` (the floating base, if any) and [`GOAL_TOPIC`] (a goal task's
//! goal, `geometry_msgs/PointStamped`).
//!
//! A DeepMind Control task's action goes to `/effort_controller/commands` with the actuated
//! joints in actuator order; the step's reward, which no standard message carries, is read
//! from [`REWARD_TOPIC`] (a one-value `Float64MultiArray`, which sim_bridge publishes and a
//! real robot's task node would), so the node can learn online on these interfaces too. A
//! Fetch task's reward is its goal rule's (no reward term); its action goes where a real
//! Fetch takes it: the Cartesian step of the gripper as a `geometry_msgs/TwistStamped` on
//! [`SERVO_TOPIC`] (MoveIt Servo's default input; m/s, see [`FETCH_SPEED_PER_ACTION`]) and
//! the fingers on the forward command controller [`GRIPPER_CONTROLLER`].
//!
//! `egtqc robot-config --task T` writes this file, so a user starts from one that runs and
//! edits the topics and names to their robot's. The observation layouts are the DeepMind
//! Control ones documented in [`crate::dmc`]'s task modules and Gymnasium-Robotics'
//! `MujocoFetchEnv._get_obs` ([`crate::fetch`]).

use std::fmt::Write;

use mujoco_rs::prelude::{MjModel, MjtJoint, MjtObjBase};

use crate::fetch::{MOCAP_STEP, N_SUBSTEPS};
use crate::mujoco::scene::{Scene, SceneError};
use crate::task_id::{DmcId, FetchId, TaskId};

/// The node the file's parameters are for.
pub const NODE: &str = "egtqc_policy";
/// The controller the commands go to.
pub const CONTROLLER: &str = "effort_controller";
/// Prefix of the per-sensor topics.
pub const SENSOR_TOPIC_PREFIX: &str = "/sensors/";
/// The topic of the step's reward.
pub const REWARD_TOPIC: &str = "/reward";
/// The name of the reward term.
pub const REWARD_TERM: &str = "task_reward";
/// The topic of a goal task's goal (`geometry_msgs/PointStamped`, in the world frame).
pub const GOAL_TOPIC: &str = "/goal";
/// The tf frame of Fetch's tool point, the `robot0:grip` site (a child of
/// `robot0:gripper_link`).
pub const GRIP_FRAME: &str = "robot0:grip";
/// The tf frame of a Fetch object's centre, the `object0` site: the body of the same name
/// already has the frame `object0`, so sim_bridge suffixes the site's with `_site`.
pub const OBJECT_FRAME: &str = "object0_site";
/// MoveIt Servo's default Cartesian command topic, where Fetch's arm takes its twists.
pub const SERVO_TOPIC: &str = "/servo_node/delta_twist_cmds";
/// The forward command controller of Fetch's fingers (`/gripper_controller/commands`, one
/// value: the action's last component).
pub const GRIPPER_CONTROLLER: &str = "gripper_controller";
/// The finger joint named by the gripper controller (the model's two fingers take the same
/// command: a mimic pair on a real gripper).
pub const GRIPPER_JOINT: &str = "robot0:l_gripper_finger_joint";
/// The fingers as Fetch observes them: the last two `robot*` joints, in model order.
const FINGER_JOINTS: [&str; 2] = [
    "robot0:r_gripper_finger_joint",
    "robot0:l_gripper_finger_joint",
];

/// The gripper's speed per unit of action for a control period of `period` seconds, m/s: one
/// unit of action moves Fetch's mocap target [`MOCAP_STEP`] in one period (1.25 m/s at
/// Fetch's 0.04 s). The twist's linear velocity is `action × this`, and sim_bridge divides by
/// it again.
pub fn fetch_speed_per_action(period: f64) -> f64 {
    MOCAP_STEP / period
}

/// Why a task has no robot file.
#[derive(Debug, thiserror::Error)]
pub enum RobotFileError {
    /// Not a registry name.
    #[error("unknown task `{0}`")]
    Unknown(String),
    /// A task whose observation has no standard-interface terms here yet.
    #[error("no robot file for `{0}` yet: the standard-interface terms exist for the DeepMind Control and Fetch tasks")]
    Unsupported(String),
    /// The model does not load.
    #[error(transparent)]
    Scene(#[from] SceneError),
}

/// One term of the file: its name and its keys, as YAML flow-mapping entries.
struct Term {
    name: String,
    keys: Vec<(String, String)>,
}

fn term(name: &str, keys: &[(&str, String)]) -> Term {
    Term {
        name: name.to_string(),
        keys: keys
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect(),
    }
}

fn names(list: &[String]) -> String {
    format!("[{}]", list.join(", "))
}

/// The robot file of `task` as params-file text.
///
/// # Errors
/// [`RobotFileError`] for an unknown task or one without standard-interface terms.
pub fn robot_file(task: &str) -> Result<String, RobotFileError> {
    robot_file_with_history(task, 0)
}

/// The name of the action-history term [`robot_file_with_history`] appends.
pub const HISTORY_TERM: &str = "last_actions";

/// The robot file of `task` for a policy trained with `train.action_history = length`: the
/// task's terms followed by `{type: action_history, length}` (none for 0), the order in
/// which the trainer's `ActionHistory` wrapper appends the past actions.
///
/// # Errors
/// As [`robot_file`].
pub fn robot_file_with_history(task: &str, length: usize) -> Result<String, RobotFileError> {
    let id = TaskId::parse(task).map_err(|_| RobotFileError::Unknown(task.to_string()))?;
    let scene = || Scene::for_task(task)?.ok_or_else(|| RobotFileError::Unknown(task.into()));
    let mut parts = match id {
        TaskId::Dmc(dmc) => dmc_parts(dmc, &scene()?),
        TaskId::Fetch(fetch) => fetch_parts(fetch, &scene()?),
        TaskId::Pendulum => return Err(RobotFileError::Unsupported(task.to_string())),
    };
    if length > 0 {
        parts.observation.push(term(
            HISTORY_TERM,
            &[
                ("type", "action_history".into()),
                ("length", length.to_string()),
            ],
        ));
    }
    Ok(render(task, &parts))
}

/// The parts of a file: the terms of each list and the outputs, in order.
struct Parts {
    observation: Vec<Term>,
    achieved_goal: Vec<Term>,
    desired_goal: Vec<Term>,
    reward: Vec<Term>,
    outputs: Vec<Term>,
}

/// A DeepMind Control task: its observation, the `/reward` term, one effort controller.
fn dmc_parts(dmc: DmcId, scene: &Scene) -> Parts {
    let model = scene.model();
    let body = |b: usize| {
        scene.bodies()[b]
            .name
            .clone()
            .unwrap_or(format!("body_{b}"))
    };
    let joints = scalar_joints(model);
    let velocity = term(
        "velocity",
        &[
            ("type", "joint_velocity".into()),
            ("joints", names(&joints)),
        ],
    );
    let height = |name: &str, frame: &str| {
        term(
            name,
            &[
                ("type", "tf_position".into()),
                ("frame", frame.into()),
                ("indices", "[2]".into()),
            ],
        )
    };
    let sensor = |name: &str, size: usize, log1p: bool| {
        let mut keys = vec![
            ("type", "array".to_string()),
            ("topic", format!("{SENSOR_TOPIC_PREFIX}{name}")),
            ("size", size.to_string()),
        ];
        if log1p {
            keys.push(("function", "log1p".into()));
        }
        term(name, &keys)
    };
    let observation = match dmc {
        DmcId::WalkerStand | DmcId::WalkerWalk | DmcId::WalkerRun => {
            // orientations (xx, xz of every body's xmat), height, velocity.
            let mut terms: Vec<Term> = (1..scene.bodies().len())
                .map(|b| {
                    term(
                        &format!("orientation_{}", body(b)),
                        &[
                            ("type", "tf_rotation".into()),
                            ("frame", body(b)),
                            ("indices", "[0, 2]".into()),
                        ],
                    )
                })
                .collect();
            terms.push(height("height", "torso"));
            terms.push(velocity);
            terms
        }
        DmcId::HopperStand | DmcId::HopperHop => vec![
            // position (qpos without rootx), velocity, log1p of the touch sensors.
            term(
                "position",
                &[
                    ("type", "joint_position".into()),
                    ("joints", names(&joints[1..])),
                ],
            ),
            velocity,
            sensor("touch_toe", 1, true),
            sensor("touch_heel", 1, true),
        ],
        DmcId::HumanoidStand | DmcId::HumanoidWalk | DmcId::HumanoidRun => {
            let mut terms = vec![
                term(
                    "joint_angles",
                    &[
                        ("type", "joint_position".into()),
                        ("joints", names(&joints)),
                    ],
                ),
                height("head_height", "head"),
            ];
            for limb in ["left_hand", "left_foot", "right_hand", "right_foot"] {
                terms.push(term(
                    limb,
                    &[
                        ("type", "tf_position".into()),
                        ("frame", limb.into()),
                        ("parent", "torso".into()),
                    ],
                ));
            }
            terms.push(term(
                "torso_vertical",
                &[
                    ("type", "tf_rotation".into()),
                    ("frame", "torso".into()),
                    ("indices", "[6, 7, 8]".into()),
                ],
            ));
            terms.push(sensor("torso_subtreelinvel", 3, false));
            // qvel: the free joint's world-axes linear and body-axes angular velocity, then
            // the hinges.
            terms.push(term(
                "base_linear_velocity",
                &[
                    ("type", "odom_linear_velocity".into()),
                    ("expressed_in", "parent".into()),
                ],
            ));
            terms.push(term(
                "base_angular_velocity",
                &[("type", "odom_angular_velocity".into())],
            ));
            terms.push(velocity);
            terms
        }
    };
    let effort = term(
        "effort",
        &[
            ("type", "forward_command".into()),
            ("controller", CONTROLLER.into()),
            ("joints", names(&actuated_joints(model))),
        ],
    );
    Parts {
        observation,
        achieved_goal: Vec::new(),
        desired_goal: Vec::new(),
        reward: vec![term(
            REWARD_TERM,
            &[
                ("type", "array".into()),
                ("topic", REWARD_TOPIC.into()),
                ("size", "1".into()),
            ],
        )],
        outputs: vec![effort],
    }
}

/// A Fetch task: `MujocoFetchEnv._get_obs` from tf, `/joint_states` and `/goal`; the arm on
/// MoveIt Servo, the fingers on a forward command controller.
///
/// Upstream's velocities are MuJoCo's instantaneous site velocities times the control
/// period `dt` (a displacement per step); tf carries no velocities, so here they are the
/// finite-difference velocities over the period (`tf_linear_velocity`, …) scaled by `dt`: the
/// displacement over the last step, which matches upstream only as closely as the average
/// velocity of a step matches the velocity at its end (`sim_bridge/tests/
/// standard_interfaces.rs` measures how closely). The fingers' velocities are on
/// `/joint_states` and exact.
fn fetch_parts(fetch: FetchId, scene: &Scene) -> Parts {
    let dt = scene.model().ffi().opt.timestep * N_SUBSTEPS as f64;
    let frame = |name: &str, ty: &str, frame: &str, scale: Option<f64>| {
        let mut keys = vec![("type", ty.to_string()), ("frame", frame.to_string())];
        if let Some(scale) = scale {
            keys.push(("scale", scale.to_string()));
        }
        term(name, &keys)
    };
    let fingers = |name: &str, ty: &str, scale: Option<f64>| {
        let list: Vec<String> = FINGER_JOINTS.iter().map(|j| j.to_string()).collect();
        let mut keys = vec![("type", ty.to_string()), ("joints", names(&list))];
        if let Some(scale) = scale {
            keys.push(("scale", scale.to_string()));
        }
        term(name, &keys)
    };
    let grip_pos = frame("grip_pos", "tf_position", GRIP_FRAME, None);
    let gripper_state = fingers("gripper_state", "joint_position", None);
    let grip_velp = frame("grip_velp", "tf_linear_velocity", GRIP_FRAME, Some(dt));
    let gripper_vel = fingers("gripper_vel", "joint_velocity", Some(dt));
    let (observation, achieved) = if fetch == FetchId::Reach {
        let achieved = frame("achieved", "tf_position", GRIP_FRAME, None);
        (
            vec![grip_pos, gripper_state, grip_velp, gripper_vel],
            achieved,
        )
    } else {
        let offset = |name: &str, ty: &str, scale: Option<f64>| {
            let mut keys = vec![
                ("type", ty.to_string()),
                ("frame", OBJECT_FRAME.to_string()),
                ("origin", GRIP_FRAME.to_string()),
            ];
            if let Some(scale) = scale {
                keys.push(("scale", scale.to_string()));
            }
            term(name, &keys)
        };
        let observation = vec![
            grip_pos,
            frame("object_pos", "tf_position", OBJECT_FRAME, None),
            offset("object_rel_pos", "tf_offset", None),
            gripper_state,
            frame("object_rot", "tf_euler", OBJECT_FRAME, None),
            offset("object_velp", "tf_offset_velocity", Some(dt)),
            frame("object_velr", "tf_angular_velocity", OBJECT_FRAME, Some(dt)),
            grip_velp,
            gripper_vel,
        ];
        let achieved = frame("achieved", "tf_position", OBJECT_FRAME, None);
        (observation, achieved)
    };
    let arm = term(
        "arm",
        &[
            ("type", "twist".into()),
            ("topic", SERVO_TOPIC.into()),
            ("axes", "[linear.x, linear.y, linear.z]".into()),
            ("frame_id", "world".into()),
            ("scale", fetch_speed_per_action(dt).to_string()),
        ],
    );
    let gripper = term(
        "gripper",
        &[
            ("type", "forward_command".into()),
            ("controller", GRIPPER_CONTROLLER.into()),
            ("joints", format!("[{GRIPPER_JOINT}]")),
        ],
    );
    Parts {
        observation,
        achieved_goal: vec![achieved],
        desired_goal: vec![term(
            "goal",
            &[("type", "point".into()), ("topic", GOAL_TOPIC.into())],
        )],
        reward: Vec::new(),
        outputs: vec![arm, gripper],
    }
}

fn render(task: &str, parts: &Parts) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Robot file of {task}: the policy's observation from standard interfaces"
    );
    let _ = writeln!(
        out,
        "# (sim_bridge --interfaces standard publishes these topics). Edit the topics,"
    );
    let _ = writeln!(
        out,
        "# joints and frames to your robot's; load with --params-file."
    );
    let _ = writeln!(out, "{NODE}:\n  ros__parameters:\n    robot:");
    let lists = [
        ("observation", &parts.observation),
        ("achieved_goal", &parts.achieved_goal),
        ("desired_goal", &parts.desired_goal),
        ("reward", &parts.reward),
        ("outputs", &parts.outputs),
    ];
    for (list, terms) in lists {
        if !terms.is_empty() {
            let list_names: Vec<String> = terms.iter().map(|t| t.name.clone()).collect();
            let _ = writeln!(out, "      {list}: {}", names(&list_names));
        }
    }
    for (_, terms) in lists {
        for t in terms {
            let keys: Vec<String> = t.keys.iter().map(|(k, v)| format!("{k}: {v}")).collect();
            let _ = writeln!(out, "      {}: {{{}}}", t.name, keys.join(", "));
        }
    }
    out
}

/// The hinge and slide joints, in model order (the `/joint_states` names).
fn scalar_joints(model: &MjModel) -> Vec<String> {
    let njnt = model.ffi().njnt as usize;
    (0..njnt)
        .filter(|&j| {
            matches!(
                model.jnt_type()[j],
                MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE
            )
        })
        .map(|j| joint_name(model, j))
        .collect()
}

/// The joint each actuator drives, in actuator order (the action's order).
fn actuated_joints(model: &MjModel) -> Vec<String> {
    let n = model.ffi().nu as usize;
    (0..n)
        .map(|a| joint_name(model, model.actuator_trnid()[a][0] as usize))
        .collect()
}

fn joint_name(model: &MjModel, j: usize) -> String {
    match model.id_to_name(MjtObjBase::mjOBJ_JOINT, j) {
        Some(n) if !n.is_empty() => n.to_string(),
        _ => format!("joint{j}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line<'a>(text: &'a str, key: &str) -> &'a str {
        text.lines()
            .find(|l| l.trim_start().starts_with(&format!("{key}:")))
            .unwrap_or_else(|| panic!("no `{key}` in\n{text}"))
    }

    #[test]
    fn fetch_files_list_the_goal_terms_and_the_two_outputs_without_a_reward() {
        let push = robot_file("fetch:push").unwrap();
        assert_eq!(
            line(&push, "observation").trim(),
            "observation: [grip_pos, object_pos, object_rel_pos, gripper_state, object_rot, \
             object_velp, object_velr, grip_velp, gripper_vel]"
        );
        assert_eq!(
            line(&push, "achieved_goal").trim(),
            "achieved_goal: [achieved]"
        );
        assert_eq!(line(&push, "desired_goal").trim(), "desired_goal: [goal]");
        assert_eq!(line(&push, "outputs").trim(), "outputs: [arm, gripper]");
        assert!(
            !push.contains("reward"),
            "a goal task's reward is its rule's:\n{push}"
        );
        assert!(line(&push, "arm").contains(&format!("topic: {SERVO_TOPIC}")));
        assert!(line(&push, "arm").contains("scale: 1.25"), "{push}");
        assert!(line(&push, "object_velp").contains("type: tf_offset_velocity"));
        assert!(line(&push, "grip_velp").contains("scale: 0.04"), "{push}");
        let reach = robot_file("fetch:reach").unwrap();
        assert_eq!(
            line(&reach, "observation").trim(),
            "observation: [grip_pos, gripper_state, grip_velp, gripper_vel]"
        );
        assert!(line(&reach, "achieved").contains(&format!("frame: {GRIP_FRAME}")));
        assert!((fetch_speed_per_action(0.04) - 1.25).abs() < 1e-12);
    }

    #[test]
    fn dmc_files_keep_their_reward_and_pendulum_has_none() {
        let walker = robot_file("dmc:walker-walk").unwrap();
        assert_eq!(line(&walker, "reward").trim(), "reward: [task_reward]");
        assert_eq!(line(&walker, "outputs").trim(), "outputs: [effort]");
        assert!(!walker.contains("achieved_goal"));
        assert!(matches!(
            robot_file("pendulum"),
            Err(RobotFileError::Unsupported(_))
        ));
        assert!(matches!(
            robot_file("fetch:fly"),
            Err(RobotFileError::Unknown(_))
        ));
    }
}
