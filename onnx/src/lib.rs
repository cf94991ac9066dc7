//! # egtqc_onnx
//!
//! A checkpoint's deterministic policy as one ONNX graph (opset 17, ai.onnx only), so that
//! C++ stacks — a ros2_control controller, Isaac ROS, rl_sar, anything with onnxruntime or
//! TensorRT — run the policy egtqc trained without egtqc. Sans-IO: a loaded
//! [`Checkpoint`] in, protobuf bytes out (`egtqc export onnx` does the files).
//!
//! The graph computes what [`egtqc_core::Learner::act`] (deterministic) and the serving node
//! compute, in this order:
//!
//! 1. input `observation`, float32 `[N, policy_input_dim]` (the observation, then the
//!    desired goal for goal tasks; `N` is a dynamic batch);
//! 2. when the checkpoint normalizes its inputs, `clip((x − μ)/√(σ² + ε), ±clip)` with the
//!    saved statistics folded in as constants (`Sub`, `Div`, `Clip`);
//! 3. the actor's ReLU MLP (`Gemm` with `transB = 1`, PyTorch's `nn.Linear` layout, so the
//!    initializers keep the checkpoint's tensor names) and `tanh` of its μ head;
//! 4. output `action`, float32 `[N, act_dim]`: that unit action scaled onto the task's
//!    bounds, in the task's units;
//! 5. with [`ExportOptions::with_critic`], output `return_atoms`, float32 `[N, kept]`: the
//!    critics' pooled atoms of Z(normalized input, unit action), sorted ascending, the
//!    smallest `kept = N_critics·(M − d)` (TQC's truncated return distribution, as
//!    `egtqc_core::inference::Inference::return_atoms`), so a controller can watch the
//!    policy's own estimate of what is coming.
//!
//! Everything is float32 (runtimes such as TensorRT have no float64 kernels); where egtqc
//! computes in float64 (the normalization) the graph is arranged to stay within float32's
//! rounding of it (see `model::normalize`). `tools/onnx_check/check.py` runs the graph in
//! onnxruntime against egtqc's own numbers (`tests/onnxruntime.rs`).
//!
//! The model's `metadata_props` say what the graph expects and produces; the keys are in
//! [`keys`].

pub mod proto;

mod graph;
mod model;

use egtqc_core::checkpoint::Checkpoint;
use egtqc_core::env::TaskInterface;
use prost::Message;
use serde_json::json;
use thiserror::Error;

use crate::graph::Graph;
use crate::proto::{ModelProto, OperatorSetIdProto, StringStringEntryProto, IR_VERSION};

/// The ai.onnx opset the graph uses.
pub const OPSET: i64 = 17;
/// Name of the graph's input.
pub const INPUT: &str = "observation";
/// Name of the action output.
pub const ACTION: &str = "action";
/// Name of the return-distribution output (with [`ExportOptions::with_critic`]).
pub const RETURN_ATOMS: &str = "return_atoms";

/// The `metadata_props` keys of an exported model. Values are strings; lists and records
/// are JSON.
pub mod keys {
    /// The task's registry name (`dmc:walker-walk`).
    pub const TASK: &str = "task";
    /// The input's parts in order, JSON `[{"name": "observation", "size": 10},
    /// {"name": "desired_goal", "size": 3}]` (a plain task has only the first); with a robot
    /// file, its terms: `{"name", "part", "type", "size", "reads", "scale", "offset"}` each.
    pub const OBSERVATION_TERMS: &str = "observation_terms";
    /// Width of the `observation` input (the sum of the terms' sizes).
    pub const OBSERVATION_DIM: &str = "observation_dim";
    /// Width of the `action` output.
    pub const ACTION_DIM: &str = "action_dim";
    /// Lower action bounds in the task's units, JSON list.
    pub const ACTION_LOW: &str = "action_low";
    /// Upper action bounds in the task's units, JSON list.
    pub const ACTION_HIGH: &str = "action_high";
    /// Seconds between two actions (the task's control period).
    pub const CONTROL_PERIOD_S: &str = "control_period_s";
    /// The egtqc version that wrote the model.
    pub const EGTQC_VERSION: &str = "egtqc_version";
    /// The checkpoint's `model_checksum` (FNV-1a of its model.safetensors): which weights
    /// these are.
    pub const MODEL_CHECKSUM: &str = "model_checksum";
    /// `"true"` when observation normalization is folded into the graph (feed raw
    /// observations either way), `"false"` when the policy was trained without it.
    pub const NORMALIZATION_FOLDED: &str = "normalization_folded";
    /// The normalization's clip and ε, JSON `{"clip": 10.0, "epsilon": 1e-8}` (only when
    /// folded).
    pub const NORMALIZATION: &str = "normalization";
    /// The graph's outputs, JSON list (`["action"]` or `["action", "return_atoms"]`).
    pub const OUTPUTS: &str = "outputs";
    /// Width of `return_atoms`, N·(M − d) (only with the critic).
    pub const RETURN_ATOMS_KEPT: &str = "return_atoms_kept";
    /// What each action component commands, in action order (joint names, or twist axes such
    /// as `linear.x`), JSON list — written when the export was given a robot file
    /// (`--robot-file`), which names them; absent otherwise.
    pub const JOINT_NAMES: &str = "joint_names";
}

/// What to export besides the policy.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExportOptions {
    /// Also output the truncated return distribution (`return_atoms`).
    pub with_critic: bool,
    /// How a robot's messages make the input and which joints the action drives (from a
    /// robot file): written into the metadata, so a C++ runtime wires the graph by name.
    pub robot: Option<RobotInterface>,
}

/// A robot's side of the graph, by name: what a robot file says, for the metadata.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RobotInterface {
    /// The input's terms in the graph's order: the observation's, then the desired goal's.
    pub terms: Vec<InputTerm>,
    /// What each action component commands, in action order: a joint's name, or a twist
    /// axis such as `linear.x`.
    pub action_names: Vec<String>,
}

/// One term of the input: where its values come from and how they are mapped.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InputTerm {
    /// `observation` or `desired_goal`.
    pub part: &'static str,
    /// Its name in the robot file.
    pub name: String,
    /// Its `type` in the robot file (`joint_position`, `tf_position`, …).
    pub kind: String,
    /// How many input values it gives.
    pub size: usize,
    /// What it reads: joint names, frames, or a topic.
    pub reads: Vec<String>,
    /// `value = (raw − offset) · scale`, one value or one per component.
    pub scale: Vec<f64>,
    /// See `scale`.
    pub offset: Vec<f64>,
}

/// A checkpoint that cannot become a self-contained ONNX policy.
#[derive(Debug, Error, PartialEq)]
pub enum ExportError {
    /// Saved before checkpoints recorded their task: no action bounds or control period.
    #[error(
        "the checkpoint records no task interface (action bounds, control period); \
         `egtqc checkpoint upgrade` records it"
    )]
    NoTaskInterface,
    /// A bound the graph cannot scale to (egtqc's scaling is undefined there too).
    #[error("action {index} has bounds [{low}, {high}]; only finite bounds can be exported")]
    UnboundedAction {
        /// Action index.
        index: usize,
        /// Its lower bound.
        low: f64,
        /// Its upper bound.
        high: f64,
    },
    /// A robot interface whose terms or action names do not add up to the graph's sizes.
    #[error("the robot interface gives {terms} input values and names {actions} action components, the graph takes {input} and gives {graph_actions}")]
    RobotSizes {
        /// Sum of the terms' sizes.
        terms: usize,
        /// Action names given.
        actions: usize,
        /// The graph's input size.
        input: usize,
        /// The graph's action size.
        graph_actions: usize,
    },
    /// An interface whose sizes are not the networks' (a hand-built checkpoint; `load`
    /// refuses such files).
    #[error(
        "the task interface has {interface_input} inputs and {interface_actions} actions, \
         the networks {input} and {actions}"
    )]
    Sizes {
        /// Observation plus goal size of the interface.
        interface_input: usize,
        /// Action size of the interface.
        interface_actions: usize,
        /// The actor's input size.
        input: usize,
        /// The actor's action size.
        actions: usize,
    },
}

/// The checkpoint's policy as ONNX protobuf bytes (a `.onnx` file's content).
///
/// # Errors
/// See [`build`].
pub fn export(ckpt: &Checkpoint, options: &ExportOptions) -> Result<Vec<u8>, ExportError> {
    Ok(build(ckpt, options)?.encode_to_vec())
}

/// The checkpoint's policy as an ONNX model (see the crate docs for the graph).
///
/// # Errors
/// [`ExportError::NoTaskInterface`] for a checkpoint without a task interface,
/// [`ExportError::UnboundedAction`] for infinite action bounds, [`ExportError::Sizes`] for an
/// interface that does not fit the networks.
pub fn build(ckpt: &Checkpoint, options: &ExportOptions) -> Result<ModelProto, ExportError> {
    let task = ckpt
        .meta
        .task
        .as_ref()
        .ok_or(ExportError::NoTaskInterface)?;
    let learner = &ckpt.learner;
    let goal_dim = task.goal.as_ref().map_or(0, |g| g.goal_dim);
    let (input_dim, act_dim) = (learner.obs_dim(), learner.act_dim());
    if task.obs_dim + goal_dim != input_dim || task.action_low.len() != act_dim {
        return Err(ExportError::Sizes {
            interface_input: task.obs_dim + goal_dim,
            interface_actions: task.action_low.len(),
            input: input_dim,
            actions: act_dim,
        });
    }
    check_bounds(task)?;
    if let Some(robot) = &options.robot {
        let terms: usize = robot.terms.iter().map(|t| t.size).sum();
        if terms != input_dim || robot.action_names.len() != act_dim {
            return Err(ExportError::RobotSizes {
                terms,
                actions: robot.action_names.len(),
                input: input_dim,
                graph_actions: act_dim,
            });
        }
    }

    let mut g = Graph::default();
    let input = match learner.normalizer() {
        Some(n) => model::normalize(&mut g, INPUT, n),
        None => INPUT.to_string(),
    };
    let unit = model::actor(&mut g, &input, learner.actor());
    model::scale(&mut g, &unit, &task.action_low, &task.action_high, ACTION);
    let mut outputs = vec![(
        ACTION,
        act_dim,
        "the deterministic action tanh(μ), in the task's units",
    )];
    let kept = learner.config().kept_atoms();
    if options.with_critic {
        model::return_atoms(&mut g, &input, &unit, learner.critic(), kept, RETURN_ATOMS);
        outputs.push((
            RETURN_ATOMS,
            kept,
            "the critics' pooled atoms of Z(observation, action), ascending, truncated",
        ));
    }
    let graph = g.finish(
        "egtqc_policy",
        &format!("The deterministic EG-TQC policy of {}", task.name),
        &[(
            INPUT,
            input_dim,
            "raw observation (then desired goal), unnormalized",
        )],
        &outputs,
    );
    let mut props = metadata(ckpt, task, options);
    if options.with_critic {
        props.push((keys::RETURN_ATOMS_KEPT, kept.to_string()));
    }
    Ok(ModelProto {
        ir_version: Some(IR_VERSION),
        opset_import: vec![OperatorSetIdProto {
            domain: Some(String::new()),
            version: Some(OPSET),
        }],
        producer_name: Some("egtqc".into()),
        producer_version: Some(env!("CARGO_PKG_VERSION").into()),
        domain: None,
        model_version: Some(1),
        doc_string: Some(format!(
            "EG-TQC policy for {} (model checksum {})",
            task.name, ckpt.meta.model_checksum
        )),
        graph: Some(graph),
        metadata_props: props
            .into_iter()
            .map(|(k, v)| StringStringEntryProto {
                key: Some(k.into()),
                value: Some(v),
            })
            .collect(),
    })
}

fn check_bounds(task: &TaskInterface) -> Result<(), ExportError> {
    let bad = task
        .action_low
        .iter()
        .zip(&task.action_high)
        .position(|(l, h)| !l.is_finite() || !h.is_finite());
    match bad {
        Some(index) => Err(ExportError::UnboundedAction {
            index,
            low: task.action_low[index],
            high: task.action_high[index],
        }),
        None => Ok(()),
    }
}

/// The `metadata_props` (keys in [`keys`]), in a fixed order.
fn metadata(
    ckpt: &Checkpoint,
    task: &TaskInterface,
    options: &ExportOptions,
) -> Vec<(&'static str, String)> {
    let terms = match &options.robot {
        Some(robot) => robot
            .terms
            .iter()
            .map(|t| {
                json!({"name": t.name, "part": t.part, "type": t.kind, "size": t.size,
                       "reads": t.reads, "scale": t.scale, "offset": t.offset})
            })
            .collect(),
        None => {
            let mut terms = vec![json!({"name": "observation", "size": task.obs_dim})];
            if let Some(goal) = &task.goal {
                terms.push(json!({"name": "desired_goal", "size": goal.goal_dim}));
            }
            terms
        }
    };
    let normalizer = ckpt.learner.normalizer();
    let mut outputs = vec![ACTION];
    if options.with_critic {
        outputs.push(RETURN_ATOMS);
    }
    let mut props = vec![
        (keys::TASK, task.name.clone()),
        (keys::OBSERVATION_TERMS, json!(terms).to_string()),
        (keys::OBSERVATION_DIM, ckpt.learner.obs_dim().to_string()),
        (keys::ACTION_DIM, ckpt.learner.act_dim().to_string()),
        (keys::ACTION_LOW, json!(task.action_low).to_string()),
        (keys::ACTION_HIGH, json!(task.action_high).to_string()),
        (
            keys::CONTROL_PERIOD_S,
            json!(task.control_timestep).to_string(),
        ),
        (keys::EGTQC_VERSION, env!("CARGO_PKG_VERSION").to_string()),
        (keys::MODEL_CHECKSUM, ckpt.meta.model_checksum.clone()),
        (keys::NORMALIZATION_FOLDED, normalizer.is_some().to_string()),
    ];
    if let Some(n) = normalizer {
        let c = n.config();
        let value = json!({"clip": c.clip, "epsilon": c.epsilon});
        props.push((keys::NORMALIZATION, value.to_string()));
    }
    props.push((keys::OUTPUTS, json!(outputs).to_string()));
    if let Some(robot) = &options.robot {
        props.push((keys::JOINT_NAMES, json!(robot.action_names).to_string()));
    }
    props
}
