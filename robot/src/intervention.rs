//! A gamepad that takes over: `sensor_msgs/Joy` mapped to the action a human commands, without
//! I/O. The policy node feeds each `Joy` message to [`Intervention::action`] and treats what it
//! returns exactly as a message on `~/intervention` (the action in task units): while such
//! actions keep arriving they replace the policy's commands.
//!
//! ```yaml
//! robot:
//!   intervention:
//!     topic: /joy              # default /joy
//!     axes: [1, 0, 4, 3]       # the Joy axis of each action component, in action order
//!     scale: [0.8, 0.8, 0.8, 1.0]   # action = axis * scale + offset (one value or one each)
//!     enable_button: 5         # optional deadman switch: only while this button is held
//! ```
//!
//! With an `enable_button` a released button sends nothing, so the take-over ends after the
//! node's `intervention_timeout`, as when a human stops publishing; without one every `Joy`
//! message takes over (a stick at rest commands the offset).

use egtqc_msgs::robot::Joy;

use crate::error::RobotError;

/// Topic a robot file's intervention reads without a `topic` key (the `joy` driver's).
pub const DEFAULT_TOPIC: &str = "/joy";

/// The `robot.intervention` table of a robot file.
#[derive(Debug, Clone, PartialEq)]
pub struct Intervention {
    /// The `sensor_msgs/Joy` topic.
    pub topic: String,
    /// The Joy axis index of each action component, in action order.
    pub axes: Vec<usize>,
    /// `action = axis * scale + offset`, one value or one per component.
    pub scale: Vec<f64>,
    /// See `scale`.
    pub offset: Vec<f64>,
    /// A button that must be held (value ≠ 0) for the gamepad to take over.
    pub enable_button: Option<usize>,
}

impl Intervention {
    /// How many action components it commands.
    pub fn width(&self) -> usize {
        self.axes.len()
    }

    /// The action `joy` commands, or `None` while the enable button is released.
    ///
    /// # Errors
    /// [`RobotError::Action`] when the message lacks a mapped axis or the enable button, or
    /// an axis is not finite: the message is refused (and counted by the node), never a panic.
    pub fn action(&self, joy: &Joy) -> Result<Option<Vec<f64>>, RobotError> {
        if let Some(b) = self.enable_button {
            match joy.buttons.get(b) {
                None => {
                    return Err(RobotError::Action(format!(
                        "intervention: the Joy message has {} buttons, enable_button is {b}",
                        joy.buttons.len()
                    )))
                }
                Some(0) => return Ok(None),
                Some(_) => {}
            }
        }
        let at = |v: &[f64], i: usize| if v.len() == 1 { v[0] } else { v[i] };
        self.axes
            .iter()
            .enumerate()
            .map(|(i, &axis)| {
                let value = *joy.axes.get(axis).ok_or_else(|| {
                    RobotError::Action(format!(
                        "intervention: the Joy message has {} axes, component {i} reads axis \
                         {axis}",
                        joy.axes.len()
                    ))
                })?;
                if !value.is_finite() {
                    return Err(RobotError::Action(format!(
                        "intervention: axis {axis} is {value}"
                    )));
                }
                Ok(f64::from(value) * at(&self.scale, i) + at(&self.offset, i))
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pad(axes: &[f32], buttons: &[i32]) -> Joy {
        Joy {
            axes: axes.to_vec(),
            buttons: buttons.to_vec(),
            ..Default::default()
        }
    }

    fn mapping(enable_button: Option<usize>) -> Intervention {
        Intervention {
            topic: DEFAULT_TOPIC.into(),
            axes: vec![1, 0, 3],
            scale: vec![0.5, 0.5, -1.0],
            offset: vec![0.0, 0.1, 0.0],
            enable_button,
        }
    }

    #[test]
    fn axes_map_to_the_action_in_action_order() {
        let joy = pad(&[0.25, -1.0, 0.0, 0.5], &[]);
        let action = mapping(None).action(&joy).unwrap().unwrap();
        assert_eq!(action, vec![-0.5, 0.25 * 0.5 + 0.1, -0.5]);
    }

    #[test]
    fn a_released_deadman_sends_nothing_and_a_held_one_takes_over() {
        let m = mapping(Some(2));
        assert_eq!(m.action(&pad(&[0.0, 1.0, 0.0, 0.0], &[0, 0, 0])), Ok(None));
        let held = m.action(&pad(&[0.0, 1.0, 0.0, 0.0], &[0, 0, 1])).unwrap();
        assert_eq!(held, Some(vec![0.5, 0.1, 0.0]));
    }

    #[test]
    fn a_short_or_non_finite_message_is_refused_naming_what_is_wrong() {
        let m = mapping(Some(2));
        let no_button = m.action(&pad(&[0.0; 4], &[1])).unwrap_err();
        assert!(
            no_button.to_string().contains("enable_button is 2"),
            "{no_button}"
        );
        let short = mapping(None).action(&pad(&[0.0, 0.0], &[])).unwrap_err();
        assert!(short.to_string().contains("reads axis 3"), "{short}");
        let nan = mapping(None)
            .action(&pad(&[0.0, f32::NAN, 0.0, 0.0], &[]))
            .unwrap_err();
        assert!(nan.to_string().contains("axis 1 is NaN"), "{nan}");
    }
}
