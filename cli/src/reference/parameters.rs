//! `parameters.md`: every ROS parameter of the policy node and of sim_bridge, from their
//! declarations (`egtqc_ros::params::ParamSpec`: name, type and default from the declared
//! value, range, when it can be set and what it does), exactly as the nodes declare them.

use egtqc_ros::params::{type_name, ParamSpec};
use ros2_client::ParameterValue;

use super::markdown::{cell, code, generated_note, table};

/// The page.
pub fn render() -> String {
    let mut out = String::from("# Node parameters\n\n");
    out.push_str(&generated_note());
    out.push_str(
        "Set them at start with `--ros-args -p NAME:=VALUE` (or `--params-file FILE`), and \
         while a node runs with `ros2 param set NODE NAME VALUE`. A value of the wrong type \
         or outside its range is refused with the reason. *Live* parameters take effect at \
         once; *while unconfigured* ones only in the lifecycle's `unconfigured` state; \
         *read-only* ones only at start-up.\n\n",
    );
    out.push_str("## egtqc_policy (`egtqc_node`)\n\n");
    out.push_str(
        "`checkpoint` defaults to `--checkpoint`; the action bounds are declared empty and \
         filled in by `configure` from the checkpoint. A robot file adds the `robot.…` \
         parameters of [robot files](robot-file.md). The fleet learner, `egtqc_learner`, \
         declares none: its settings are [flags](cli.md#egtqc_learner).\n\n",
    );
    out.push_str(&parameter_table(
        &egtqc_node::params::PolicyParams::declare("", &[], &[]),
    ));
    out.push_str("\n## sim_bridge\n\n");
    out.push_str(
        "`realtime` defaults to the opposite of `--fast`, `dynamics` to `--dynamics`.\n\n",
    );
    let dynamics = Default::default();
    out.push_str(&parameter_table(&sim_bridge::node::parameters(
        true, &dynamics,
    )));
    out
}

/// One row per parameter.
fn parameter_table(specs: &[ParamSpec]) -> String {
    let rows: Vec<Vec<String>> = specs
        .iter()
        .map(|spec| {
            assert!(
                !spec.description.is_empty(),
                "{} has no description: add one to its declaration",
                spec.name
            );
            vec![
                format!("`{}`", spec.name),
                type_name(&spec.value).to_string(),
                code(&value_text(&spec.value)),
                spec.range.as_deref().map_or("—".to_string(), cell),
                spec.settable.describe().to_string(),
                cell(spec.description),
            ]
        })
        .collect();
    table(
        &["name", "type", "default", "range", "set", "description"],
        &rows,
    )
}

/// A value as `ros2 param get` would show it (doubles with their point).
fn value_text(value: &ParameterValue) -> String {
    fn list<T>(items: &[T], f: impl Fn(&T) -> String) -> String {
        format!("[{}]", items.iter().map(f).collect::<Vec<_>>().join(", "))
    }
    match value {
        ParameterValue::NotSet => String::new(),
        ParameterValue::Boolean(b) => b.to_string(),
        ParameterValue::Integer(i) => i.to_string(),
        ParameterValue::Double(x) => format!("{x:?}"),
        ParameterValue::String(s) => format!("{s:?}"),
        ParameterValue::ByteArray(v) => list(v, u8::to_string),
        ParameterValue::BooleanArray(v) => list(v, bool::to_string),
        ParameterValue::IntegerArray(v) => list(v, i64::to_string),
        ParameterValue::DoubleArray(v) => list(v, |x| format!("{x:?}")),
        ParameterValue::StringArray(v) => list(v, |s| format!("{s:?}")),
    }
}
