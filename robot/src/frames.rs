//! The tf tree as the robot's drivers publish it on `/tf` and `/tf_static`: the newest
//! transform of every child frame, and the pose of any frame in any other connected one.
//!
//! No interpolation in time: the node assembles an input once per control step from the
//! newest state, as a controller reads its state interfaces.

use std::collections::HashMap;

use egtqc_msgs::scene::TFMessage;
use egtqc_msgs::Time;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// Longest chain of parents followed before the tree is taken to have a cycle.
const MAX_DEPTH: usize = 256;

#[derive(Debug, Clone)]
struct Edge {
    parent: String,
    pose: Isometry3<f64>,
    stamp: Time,
    is_static: bool,
}

/// The newest transform per child frame.
#[derive(Debug, Clone, Default)]
pub struct FrameTree {
    edges: HashMap<String, Edge>,
    /// Transforms refused because they were older than the one held for the same child.
    pub out_of_order: u64,
    /// Transforms refused for a quaternion that is zero or not finite, or a NaN translation.
    pub invalid: u64,
}

/// Why a pose cannot be looked up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LookupError {
    /// No transform ever named this frame (as child or as parent).
    Unknown(String),
    /// Both frames are known but in different trees.
    NotConnected {
        /// Root of the frame's tree.
        frame_root: String,
        /// Root of the parent's tree.
        parent_root: String,
    },
    /// Following parents did not end.
    Cycle(String),
}

impl std::fmt::Display for LookupError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LookupError::Unknown(frame) => write!(f, "frame `{frame}` has not appeared in /tf"),
            LookupError::NotConnected {
                frame_root,
                parent_root,
            } => write!(
                f,
                "the frames are not connected in /tf (one tree ends at `{frame_root}`, the other \
                 at `{parent_root}`)"
            ),
            LookupError::Cycle(frame) => write!(f, "/tf has a cycle through `{frame}`"),
        }
    }
}

impl FrameTree {
    /// Takes every transform of a `/tf` (`is_static` false) or `/tf_static` message. A
    /// transform older than the one held for its child is refused and counted (a static one
    /// replaces anything); so is one that is not a valid pose. Returns how many were taken.
    pub fn insert(&mut self, msg: &TFMessage, is_static: bool) -> usize {
        let mut taken = 0;
        for t in &msg.transforms {
            let (tr, q) = (&t.transform.translation, &t.transform.rotation);
            let quaternion = Quaternion::new(q.w, q.x, q.y, q.z);
            let finite = [tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w]
                .iter()
                .all(|v| v.is_finite());
            if !finite || quaternion.norm() < 1e-9 || t.child_frame_id.is_empty() {
                self.invalid += 1;
                continue;
            }
            if let Some(held) = self.edges.get(&t.child_frame_id) {
                if !is_static && !held.is_static && t.header.stamp < held.stamp {
                    self.out_of_order += 1;
                    continue;
                }
            }
            let pose = Isometry3::from_parts(
                Translation3::new(tr.x, tr.y, tr.z),
                UnitQuaternion::from_quaternion(quaternion),
            );
            self.edges.insert(
                t.child_frame_id.clone(),
                Edge {
                    parent: t.header.frame_id.trim_start_matches('/').to_string(),
                    pose,
                    stamp: t.header.stamp,
                    is_static,
                },
            );
            taken += 1;
        }
        taken
    }

    /// Forgets every transform (a restarted robot driver republishes its tree).
    pub fn clear(&mut self) {
        self.edges.clear();
    }

    /// The pose of `frame` in `parent`, and the oldest stamp of the dynamic transforms it was
    /// composed from (none when all are static or the frames are the same).
    ///
    /// # Errors
    /// [`LookupError`] when a frame is unknown or the two are not connected.
    pub fn lookup(
        &self,
        frame: &str,
        parent: &str,
    ) -> Result<(Isometry3<f64>, Option<Time>), LookupError> {
        let (frame_root, in_root, frame_stamp) = self.to_root(frame)?;
        let (parent_root, parent_in_root, parent_stamp) = self.to_root(parent)?;
        if frame_root != parent_root {
            return Err(LookupError::NotConnected {
                frame_root,
                parent_root,
            });
        }
        let stamp = match (frame_stamp, parent_stamp) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        Ok((parent_in_root.inverse() * in_root, stamp))
    }

    /// Root of the frame's tree, the frame's pose in it, and the oldest dynamic stamp on the
    /// way.
    fn to_root(&self, frame: &str) -> Result<(String, Isometry3<f64>, Option<Time>), LookupError> {
        let mut current = frame.trim_start_matches('/');
        let mut pose = Isometry3::identity();
        let mut oldest: Option<Time> = None;
        let known =
            self.edges.contains_key(current) || self.edges.values().any(|e| e.parent == current);
        if !known {
            return Err(LookupError::Unknown(current.to_string()));
        }
        for _ in 0..MAX_DEPTH {
            let Some(edge) = self.edges.get(current) else {
                return Ok((current.to_string(), pose, oldest));
            };
            pose = edge.pose * pose;
            if !edge.is_static {
                oldest = Some(oldest.map_or(edge.stamp, |o| o.min(edge.stamp)));
            }
            current = &edge.parent;
        }
        Err(LookupError::Cycle(frame.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_msgs::scene::{Quaternion as Q, Transform, TransformStamped, Vector3};
    use egtqc_msgs::Header;

    fn edge(parent: &str, child: &str, x: f64, yaw: f64, sec: i32) -> TransformStamped {
        TransformStamped {
            header: Header::new(Time { sec, nanosec: 0 }, parent),
            child_frame_id: child.into(),
            transform: Transform {
                translation: Vector3::new(x, 0.0, 0.0),
                rotation: Q {
                    x: 0.0,
                    y: 0.0,
                    z: (yaw / 2.0).sin(),
                    w: (yaw / 2.0).cos(),
                },
            },
        }
    }

    #[test]
    fn poses_compose_through_the_tree_and_between_branches() {
        let mut tree = FrameTree::default();
        let half_pi = std::f64::consts::FRAC_PI_2;
        let msg = TFMessage {
            transforms: vec![
                edge("world", "base", 1.0, half_pi, 5),
                edge("base", "hand", 2.0, 0.0, 3),
                edge("world", "object", 0.0, 0.0, 4),
            ],
        };
        assert_eq!(tree.insert(&msg, false), 3);
        // hand: base turned 90° about z at x = 1; 2 m along base's x is +y in world.
        let (hand, stamp) = tree.lookup("hand", "world").unwrap();
        assert!((hand.translation.vector - nalgebra::Vector3::new(1.0, 2.0, 0.0)).norm() < 1e-12);
        assert_eq!(stamp, Some(Time { sec: 3, nanosec: 0 }));
        // object (at the world origin) seen from the hand.
        let (object, _) = tree.lookup("object", "hand").unwrap();
        let expected = hand.inverse() * nalgebra::Point3::origin();
        assert!((object.translation.vector - expected.coords).norm() < 1e-12);
        assert_eq!(
            tree.lookup("hand", "nowhere"),
            Err(LookupError::Unknown("nowhere".into()))
        );
    }

    #[test]
    fn older_and_invalid_transforms_are_refused_and_counted() {
        let mut tree = FrameTree::default();
        tree.insert(
            &TFMessage {
                transforms: vec![edge("world", "a", 1.0, 0.0, 10)],
            },
            false,
        );
        let older = TFMessage {
            transforms: vec![edge("world", "a", 5.0, 0.0, 9)],
        };
        assert_eq!(tree.insert(&older, false), 0);
        assert_eq!(tree.out_of_order, 1);
        let mut bad = edge("world", "a", f64::NAN, 0.0, 11);
        bad.transform.rotation.w = 1.0;
        assert_eq!(
            tree.insert(
                &TFMessage {
                    transforms: vec![bad]
                },
                false
            ),
            0
        );
        assert_eq!(tree.invalid, 1);
        let (a, _) = tree.lookup("a", "world").unwrap();
        assert_eq!(a.translation.vector.x, 1.0);
        tree.insert(
            &TFMessage {
                transforms: vec![edge("x", "y", 0.0, 0.0, 0)],
            },
            true,
        );
        assert!(matches!(
            tree.lookup("a", "y"),
            Err(LookupError::NotConnected { .. })
        ));
    }
}
