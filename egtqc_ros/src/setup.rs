//! From a command line's `--ros-args` section to a [`NodeSetup`]: the node's name and
//! namespace, remaps, and parameter overrides applied to the declared parameters.

use std::collections::BTreeMap;

use egtqc_launch::params::ParamValue;
use egtqc_launch::ros_args::RosArgs;
use ros2_client::ParameterValue;

use crate::params::ParamSpec;
use crate::{NodeSetup, RosError};

/// Builds the setup of a node named `default_name` (unless `__node` renames it).
///
/// # Errors
/// [`RosError::Param`] when an override has the wrong type or fails a check, or a params
/// file cannot be read.
pub fn node_setup(
    default_name: &str,
    ros: &RosArgs,
    params: Vec<ParamSpec>,
) -> Result<NodeSetup, RosError> {
    node_setup_claiming(default_name, ros, params, None).map(|(setup, _)| setup)
}

/// As [`node_setup`], and the overrides named `<prefix>.…` returned as given instead of
/// warned about: a table of parameters the node reads as a whole (the policy node's robot
/// file, `robot.…`) rather than declaring each.
///
/// # Errors
/// As [`node_setup`].
pub fn node_setup_claiming(
    default_name: &str,
    ros: &RosArgs,
    mut params: Vec<ParamSpec>,
    prefix: Option<&str>,
) -> Result<(NodeSetup, BTreeMap<String, ParamValue>), RosError> {
    let overrides = ros
        .parameters(default_name)
        .map_err(|e| RosError::Param(crate::with_causes(&e)))?;
    let mut claimed = BTreeMap::new();
    for (name, value) in overrides {
        let is_claimed = prefix.is_some_and(|p| {
            name.strip_prefix(p)
                .is_some_and(|rest| rest.starts_with('.'))
        });
        match params.iter_mut().find(|p| p.name == name) {
            Some(spec) => spec
                .set_override(to_ros(value))
                .map_err(|e| RosError::Param(format!("-p {name}: {e}")))?,
            None if is_claimed => {
                claimed.insert(name, value);
            }
            None => tracing::warn!("ignoring override of undeclared parameter `{name}`"),
        }
    }
    let setup = NodeSetup {
        name: ros.node_name_or(default_name).to_string(),
        namespace: ros.namespace(),
        remaps: ros
            .remaps
            .iter()
            .filter(|r| {
                r.node
                    .as_deref()
                    .is_none_or(|n| n == ros.node_name_or(default_name))
            })
            .map(|r| (r.from.clone(), r.to.clone()))
            .collect(),
        params,
    };
    Ok((setup, claimed))
}

fn to_ros(value: ParamValue) -> ParameterValue {
    match value {
        ParamValue::Bool(b) => ParameterValue::Boolean(b),
        ParamValue::Integer(i) => ParameterValue::Integer(i),
        ParamValue::Double(x) => ParameterValue::Double(x),
        ParamValue::String(s) => ParameterValue::String(s),
        ParamValue::BoolArray(v) => ParameterValue::BooleanArray(v),
        ParamValue::IntegerArray(v) => ParameterValue::IntegerArray(v),
        ParamValue::DoubleArray(v) => ParameterValue::DoubleArray(v),
        ParamValue::StringArray(v) => ParameterValue::StringArray(v),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_rename_and_remap() {
        let argv = [
            "--task",
            "pendulum",
            "--ros-args",
            "-r",
            "__node:=bridge2",
            "-r",
            "__ns:=/robot",
            "-p",
            "realtime:=false",
            "-p",
            "command_timeout:=2",
            "-r",
            "/joint_states:=/js",
        ];
        let (program, ros) = RosArgs::from_argv(&argv).unwrap();
        assert_eq!(program, ["--task", "pendulum"]);
        let params = vec![
            ParamSpec::new("realtime", ParameterValue::Boolean(true)),
            ParamSpec::new("command_timeout", ParameterValue::Double(0.5)),
        ];
        let setup = node_setup("sim_bridge", &ros, params).unwrap();
        assert_eq!(
            (setup.name.as_str(), setup.namespace.as_str()),
            ("bridge2", "/robot")
        );
        assert!(matches!(
            setup.params[0].value,
            ParameterValue::Boolean(false)
        ));
        assert!(matches!(setup.params[1].value, ParameterValue::Double(x) if x == 2.0));
        assert!(setup
            .remaps
            .contains(&("/joint_states".into(), "/js".into())));

        let (_, ros) = RosArgs::from_argv(&["--ros-args", "-p", "realtime:=3"]).unwrap();
        let params = vec![ParamSpec::new("realtime", ParameterValue::Boolean(true))];
        let err = node_setup("sim_bridge", &ros, params)
            .unwrap_err()
            .to_string();
        assert!(err.contains("realtime") && err.contains("bool"), "{err}");
    }

    #[test]
    fn a_claimed_table_is_handed_back_and_not_declared() {
        let argv = [
            "--ros-args",
            "-p",
            "robot.observation:=[q]",
            "-p",
            "robotic:=1",
            "-p",
            "realtime:=false",
        ];
        let (_, ros) = RosArgs::from_argv(&argv).unwrap();
        let params = vec![ParamSpec::new("realtime", ParameterValue::Boolean(true))];
        let (setup, claimed) =
            node_setup_claiming("egtqc_policy", &ros, params, Some("robot")).unwrap();
        assert!(matches!(
            setup.params[0].value,
            ParameterValue::Boolean(false)
        ));
        assert_eq!(claimed.len(), 1, "robotic is not robot.…: {claimed:?}");
        assert_eq!(
            claimed["robot.observation"],
            ParamValue::StringArray(vec!["q".into()])
        );
    }
}
