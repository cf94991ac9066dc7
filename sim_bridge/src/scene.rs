//! The robot you can see: the MuJoCo scene of the task as `/tf` and a `MarkerArray`, without
//! I/O (the node publishes and records what [`SceneFeed::update`] returns).
//!
//! - **Frames.** Every MuJoCo body is a tf frame named after the body; the world body is
//!   [`WORLD_FRAME`]; an unnamed body is `body_<index>` (its index in the model, stable for a
//!   model), made unique if the model already uses that name; a leading `/`, which tf2
//!   rejects, is dropped.
//! - **`/tf`** ([`TF_TOPIC`]): after every reset and step, one `TFMessage` with one transform
//!   per body but the world, from its parent in the model's body tree, stamped with the
//!   simulation time of `/clock` and the joint states. Bodies welded to the world are on
//!   `/tf` too, not `/tf_static`, so one topic carries the whole tree.
//! - **Sites** (standard mode only, [`SceneFeed::with_site_frames`]): every named MuJoCo site
//!   but the goal's as a frame of its own, a child of its body's at the site's fixed pose
//!   ([`site_frames`]): a real robot's tf has its tool point (Fetch's `robot0:grip`) and a
//!   perception node the object's pose (`object0`), which Fetch observes at sites, not
//!   bodies. The egtqc mode leaves them out, so its `/tf` and bags stay as they were. The goal
//!   site is left out because upstream moves it by hand to draw the goal (the scene does not
//!   follow that); the goal is on `/goal` and the markers.
//! - **Markers** ([`MARKERS_TOPIC`], latched): each visible geom (groups 0–2 with a non-zero
//!   alpha: what MuJoCo's viewer shows by default) as markers in its body's frame with
//!   `frame_locked`, so viewers move them with `/tf`; sizes are constant, so they are sent
//!   once, and again whenever the goal moves (a new episode of a goal task), with the goal as
//!   a sphere in the world frame. Meshes, height fields and SDFs are drawn as their bounding
//!   boxes: a `MESH_RESOURCE` needs a URI every viewer of a bag can resolve, and the
//!   provisioned asset folder is not one.
//!
//! Why `/sim_bridge/markers`: the bridge's other topics are `/sim_bridge/...`, the markers
//! describe this bridge's simulator only, and an absolute name is the same on the wire and in
//! the bag (remappable with `-r`).
//!
//! The pose math is nalgebra's ([`egtqc_tasks::mujoco::scene`] gives `Isometry3`s); here
//! they become ROS's `x, y, z, w` quaternions.

use std::collections::HashSet;

use egtqc_core::env::SimState;
use egtqc_msgs::scene::{
    ColorRGBA, Marker, MarkerArray, Point, Pose, Quaternion, TFMessage, Transform,
    TransformStamped, Vector3,
};
use egtqc_msgs::{Header, Time};
use egtqc_tasks::mujoco::scene::{Body, Goal, Scene, SceneError, Shape, GOAL_SITE, WORLD};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

/// tf's topic.
pub const TF_TOPIC: &str = "/tf";
/// The latched `visualization_msgs/MarkerArray` of the scene (see the module docs for why
/// this name).
pub const MARKERS_TOPIC: &str = "/sim_bridge/markers";
/// The frame of MuJoCo's world body, the root of the tree.
pub const WORLD_FRAME: &str = "world";
/// Marker namespace of the geoms.
pub const GEOMS_NS: &str = "geoms";
/// Marker namespace of the goal.
pub const GOAL_NS: &str = "goal";
/// Thickness of the flat box a plane is drawn as, m; its top face is the plane.
pub const PLANE_THICKNESS: f64 = 0.002;
/// Half size a plane is drawn with along an axis MuJoCo makes infinite (size 0), m.
pub const INFINITE_PLANE_HALF: f64 = 10.0;
/// Highest geom group drawn (MuJoCo's viewer shows 0–2 by default).
pub const MAX_VISIBLE_GROUP: i32 = 2;

/// What a site's frame name gets when a body's frame already has the site's name (Fetch's
/// object body and its centre site are both `object0`).
pub const SITE_SUFFIX: &str = "_site";

/// A site published as a tf frame: its index in [`Scene::sites`] and its frame name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SiteFrame {
    /// Index in [`Scene::sites`].
    pub site: usize,
    /// Its tf frame: the site's name, suffixed with [`SITE_SUFFIX`] (then `_`s) until no
    /// body's or earlier site's frame has it.
    pub name: String,
}

/// The frames of a scene's sites (see the module docs), given the body frames.
pub fn site_frames(scene: &Scene, body_frames: &[String]) -> Vec<SiteFrame> {
    let mut used: HashSet<String> = body_frames.iter().cloned().collect();
    scene
        .sites()
        .iter()
        .enumerate()
        .filter(|(_, s)| s.name != GOAL_SITE && !clean(&s.name).is_empty())
        .map(|(site, s)| {
            let mut name = clean(&s.name).to_string();
            if used.contains(&name) {
                name.push_str(SITE_SUFFIX);
            }
            while !used.insert(name.clone()) {
                name.push('_');
            }
            SiteFrame { site, name }
        })
        .collect()
}

/// The transforms of the site frames, each from its body's frame, stamped `stamp`.
pub fn site_transforms(
    scene: &Scene,
    body_frames: &[String],
    sites: &[SiteFrame],
    stamp: Time,
) -> Vec<TransformStamped> {
    sites
        .iter()
        .filter_map(|f| {
            let site = scene.sites().get(f.site)?;
            Some(TransformStamped {
                header: Header::new(
                    stamp,
                    body_frames
                        .get(site.body)
                        .map_or(WORLD_FRAME, String::as_str),
                ),
                child_frame_id: f.name.clone(),
                transform: ros_transform(&site.local),
            })
        })
        .collect()
}

/// The frame names of a body tree (see the module docs): index `b` names body `b`.
pub fn frame_names(bodies: &[Body]) -> Vec<String> {
    let mut used: HashSet<String> = bodies
        .iter()
        .skip(1)
        .filter_map(|b| b.name.as_deref().map(clean))
        .filter(|n| !n.is_empty())
        .map(str::to_string)
        .collect();
    used.insert(WORLD_FRAME.to_string());
    bodies
        .iter()
        .enumerate()
        .map(|(b, body)| {
            if b == WORLD {
                return WORLD_FRAME.to_string();
            }
            match body.name.as_deref().map(clean) {
                Some(name) if !name.is_empty() => name.to_string(),
                _ => {
                    let mut name = format!("body_{b}");
                    while !used.insert(name.clone()) {
                        name.push('_');
                    }
                    name
                }
            }
        })
        .collect()
}

fn clean(name: &str) -> &str {
    name.trim_start_matches('/')
}

/// ROS's `x, y, z, w` of a rotation.
pub fn ros_quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

/// A pose as a `geometry_msgs/Transform`.
pub fn ros_transform(pose: &Isometry3<f64>) -> Transform {
    let t = pose.translation.vector;
    Transform {
        translation: Vector3::new(t.x, t.y, t.z),
        rotation: ros_quaternion(&pose.rotation),
    }
}

/// A pose as a `geometry_msgs/Pose`.
pub fn ros_pose(pose: &Isometry3<f64>) -> Pose {
    let t = pose.translation.vector;
    Pose {
        position: Point {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        orientation: ros_quaternion(&pose.rotation),
    }
}

/// The pose of a `geometry_msgs/Transform` (the inverse of [`ros_transform`]).
pub fn from_ros_transform(t: &Transform) -> Isometry3<f64> {
    let (v, q) = (t.translation, t.rotation);
    let rotation = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
    Isometry3::from_parts(Translation3::new(v.x, v.y, v.z), rotation)
}

/// `/tf` of the scene's current state: one transform per body but the world, from its parent.
pub fn transforms(scene: &Scene, frames: &[String], stamp: Time) -> TFMessage {
    let frame = |b: usize| frames.get(b).map_or(WORLD_FRAME, String::as_str);
    let transforms = scene
        .bodies()
        .iter()
        .enumerate()
        .skip(1)
        .map(|(b, body)| TransformStamped {
            header: Header::new(stamp, frame(body.parent)),
            child_frame_id: frame(b).to_string(),
            transform: ros_transform(&scene.local_pose(b)),
        })
        .collect();
    TFMessage { transforms }
}

/// One marker of a shape: its type, its full extents and its pose in the geom frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Part {
    /// A `Marker::CUBE`-style type.
    pub kind: i32,
    /// Full extents (diameters, edge lengths), m.
    pub scale: Vector3,
    /// Pose in the geom frame.
    pub offset: Isometry3<f64>,
}

/// The markers that draw a shape: one each, but a capsule is a cylinder and two spheres, and
/// a plane a flat box whose top face is the plane.
pub fn shape_parts(shape: &Shape) -> Vec<Part> {
    let at = |z: f64| Isometry3::translation(0.0, 0.0, z);
    let part = |kind, x: f64, y: f64, z: f64, offset| Part {
        kind,
        scale: Vector3::new(x, y, z),
        offset,
    };
    let identity: Isometry3<f64> = Isometry3::identity();
    match *shape {
        Shape::Plane { half } => {
            let extent = |h: f64| 2.0 * if h > 0.0 { h } else { INFINITE_PLANE_HALF };
            let (x, y) = (extent(half[0]), extent(half[1]));
            vec![part(
                Marker::CUBE,
                x,
                y,
                PLANE_THICKNESS,
                at(-PLANE_THICKNESS / 2.0),
            )]
        }
        Shape::Sphere { radius: r } => {
            vec![part(Marker::SPHERE, 2.0 * r, 2.0 * r, 2.0 * r, identity)]
        }
        Shape::Capsule {
            radius: r,
            half_length: h,
        } => vec![
            part(Marker::CYLINDER, 2.0 * r, 2.0 * r, 2.0 * h, identity),
            part(Marker::SPHERE, 2.0 * r, 2.0 * r, 2.0 * r, at(h)),
            part(Marker::SPHERE, 2.0 * r, 2.0 * r, 2.0 * r, at(-h)),
        ],
        Shape::Ellipsoid { radii: [a, b, c] } => {
            vec![part(Marker::SPHERE, 2.0 * a, 2.0 * b, 2.0 * c, identity)]
        }
        Shape::Cylinder {
            radius: r,
            half_length: h,
        } => vec![part(Marker::CYLINDER, 2.0 * r, 2.0 * r, 2.0 * h, identity)],
        Shape::Box { half: [a, b, c] } => {
            vec![part(Marker::CUBE, 2.0 * a, 2.0 * b, 2.0 * c, identity)]
        }
        Shape::Bounds { center, half, .. } => vec![part(
            Marker::CUBE,
            2.0 * half[0],
            2.0 * half[1],
            2.0 * half[2],
            Isometry3::translation(center[0], center[1], center[2]),
        )],
    }
}

/// The markers of every visible geom, in their bodies' frames, ids from 0 in model order.
/// Their stamps are left at zero: [`SceneFeed::markers`] stamps them when sent.
pub fn geom_markers(scene: &Scene, frames: &[String]) -> Vec<Marker> {
    let visible = scene
        .geoms()
        .iter()
        .filter(|g| (0..=MAX_VISIBLE_GROUP).contains(&g.group) && g.rgba[3] > 0.0);
    let mut markers = Vec::new();
    for geom in visible {
        let frame = frames.get(geom.body).map_or(WORLD_FRAME, String::as_str);
        for part in shape_parts(&geom.shape) {
            markers.push(Marker {
                header: Header::new(Time::default(), frame),
                ns: GEOMS_NS.to_string(),
                id: i32::try_from(markers.len()).unwrap_or(i32::MAX),
                type_: part.kind,
                action: Marker::ADD,
                pose: ros_pose(&(geom.local * part.offset)),
                scale: part.scale,
                color: ColorRGBA::from_array(geom.rgba),
                frame_locked: true,
                ..Marker::default()
            });
        }
    }
    markers
}

/// The goal as a sphere in the world frame.
pub fn goal_marker(goal: &Goal, stamp: Time) -> Marker {
    let d = 2.0 * goal.radius;
    let [x, y, z] = goal.position;
    Marker {
        header: Header::new(stamp, WORLD_FRAME),
        ns: GOAL_NS.to_string(),
        id: 0,
        type_: Marker::SPHERE,
        action: Marker::ADD,
        pose: Pose {
            position: Point { x, y, z },
            orientation: Quaternion::default(),
        },
        scale: Vector3::new(d, d, d),
        color: ColorRGBA::from_array(goal.rgba),
        ..Marker::default()
    }
}

/// What to publish after a reset or step.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneMessages {
    /// For `/tf`.
    pub tf: TFMessage,
    /// For the markers topic, when they changed (first call, a new goal).
    pub markers: Option<MarkerArray>,
}

/// The scene of the bridge's task and what of it was sent.
#[derive(Debug)]
pub struct SceneFeed {
    scene: Scene,
    frames: Vec<String>,
    /// The site frames on `/tf` (standard mode; none otherwise).
    sites: Vec<SiteFrame>,
    geometry: Vec<Marker>,
    /// The goal the last markers showed (`Some(None)`: sent, without a goal).
    sent: Option<Option<[f64; 3]>>,
}

impl SceneFeed {
    /// The feed of a registry task; `None` for a task without a MuJoCo model.
    ///
    /// # Errors
    /// [`SceneError`] when the task's model does not load.
    pub fn for_task(task: &str) -> Result<Option<Self>, SceneError> {
        Ok(Scene::for_task(task)?.map(Self::new))
    }

    /// The feed of a scene.
    pub fn new(scene: Scene) -> Self {
        let frames = frame_names(scene.bodies());
        let geometry = geom_markers(&scene, &frames);
        Self {
            scene,
            frames,
            sites: Vec::new(),
            geometry,
            sent: None,
        }
    }

    /// The same feed with the sites' frames on `/tf` too (standard mode, see the module
    /// docs).
    pub fn with_site_frames(mut self) -> Self {
        self.sites = site_frames(&self.scene, &self.frames);
        self
    }

    /// The site frames it publishes.
    pub fn site_frames(&self) -> &[SiteFrame] {
        &self.sites
    }

    /// The scene (as of the last update).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Frame names, one per body.
    pub fn frames(&self) -> &[String] {
        &self.frames
    }

    /// Follows the task's `state` (its snapshot after a reset or step); `/tf` stamped `stamp`,
    /// and the markers when they are due.
    ///
    /// # Errors
    /// [`SceneError::State`] when the state does not fit the model.
    pub fn update(&mut self, state: &SimState, stamp: Time) -> Result<SceneMessages, SceneError> {
        self.scene.update(state)?;
        let goal = self.scene.goal().map(|g| g.position);
        let markers = if self.sent == Some(goal) {
            None
        } else {
            self.sent = Some(goal);
            Some(self.markers(stamp))
        };
        let mut tf = transforms(&self.scene, &self.frames, stamp);
        tf.transforms.extend(site_transforms(
            &self.scene,
            &self.frames,
            &self.sites,
            stamp,
        ));
        Ok(SceneMessages { tf, markers })
    }

    /// Every marker now: the geoms, then the goal if there is one; stamped `stamp`.
    pub fn markers(&self, stamp: Time) -> MarkerArray {
        let mut markers = self.geometry.clone();
        for m in &mut markers {
            m.header.stamp = stamp;
        }
        markers.extend(self.scene.goal().map(|g| goal_marker(&g, stamp)));
        MarkerArray { markers }
    }
}

#[cfg(test)]
mod tests;
