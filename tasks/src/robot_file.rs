//! The robot file of a shipped task: the terms that rebuild the task's observation, in its
//! order, from what the task's robot publishes through standard interfaces
//! (`sim_bridge --interfaces standard`): `/joint_states` (every hinge and slide, by name),
//! `/tf` (every body, named as the body), `/sensors/<sensor>` (a `Float64MultiArray` per
//! MuJoCo sensor) and `/odom` (the floating base, if any). The action goes to
//! `/effort_controller/commands` with the actuated joints in actuator order. The step's
//! reward, which no standard message carries, is read from [`REWARD_TOPIC`] (a
//! one-value `Float64MultiArray`, which sim_bridge publishes and a real robot's task node
//! would), so the node can learn online on these interfaces too.
//!
//! `egtqc robot-config --task T` writes this file, so a user starts from one that runs and
//! edits the topics and names to their robot's. The observation layouts are the DeepMind
//! Control ones documented in [`crate::dmc`]'s task modules.

use std::fmt::Write;

use mujoco_rs::prelude::{MjModel, MjtJoint, MjtObjBase};

use crate::mujoco::scene::{Scene, SceneError};
use crate::task_id::{DmcId, TaskId};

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

/// Why a task has no robot file.
#[derive(Debug, thiserror::Error)]
pub enum RobotFileError {
    /// Not a registry name.
    #[error("unknown task `{0}`")]
    Unknown(String),
    /// A task whose observation has no standard-interface terms here yet.
    #[error("no robot file for `{0}` yet: the standard-interface terms exist for the DeepMind Control tasks")]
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
    let TaskId::Dmc(dmc) = id else {
        return Err(RobotFileError::Unsupported(task.to_string()));
    };
    let scene = Scene::for_task(task)?.ok_or_else(|| RobotFileError::Unknown(task.into()))?;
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
    let terms = match dmc {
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
    let mut terms = terms;
    if length > 0 {
        terms.push(term(
            HISTORY_TERM,
            &[
                ("type", "action_history".into()),
                ("length", length.to_string()),
            ],
        ));
    }
    Ok(render(task, &terms, &actuated_joints(model)))
}

fn render(task: &str, terms: &[Term], actuated: &[String]) -> String {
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
    let list: Vec<String> = terms.iter().map(|t| t.name.clone()).collect();
    let _ = writeln!(out, "      observation: {}", names(&list));
    let _ = writeln!(out, "      reward: [{REWARD_TERM}]");
    let _ = writeln!(out, "      outputs: [effort]");
    for t in terms {
        let keys: Vec<String> = t.keys.iter().map(|(k, v)| format!("{k}: {v}")).collect();
        let _ = writeln!(out, "      {}: {{{}}}", t.name, keys.join(", "));
    }
    let _ = writeln!(
        out,
        "      {REWARD_TERM}: {{type: array, topic: {REWARD_TOPIC}, size: 1}}"
    );
    let _ = writeln!(
        out,
        "      effort: {{type: forward_command, controller: {CONTROLLER}, joints: {}}}",
        names(actuated)
    );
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
