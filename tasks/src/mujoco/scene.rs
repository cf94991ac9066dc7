//! What a viewer needs of a MuJoCo task: the body tree, every body's pose, the geoms and the
//! goal, read from a kinematic copy of the task's model.
//!
//! A [`Scene`] holds its own `mjData` of the task's model and follows the task through
//! [`SimState`] (what [`egtqc_core::env::Env::snapshot`] gives): [`Scene::update`] copies
//! `qpos` and the mocap pose and runs `mj_kinematics`. So it works behind any `dyn Env` (a
//! dynamics-shifted task included: a shift changes masses, friction and gains, never the
//! kinematic tree or the shapes), and its poses always belong to the state the task reports,
//! also where the task's own `xpos` is a substep stale (MuJoCo computes positions at the start
//! of `mj_step`).
//!
//! Poses are [`nalgebra::Isometry3`]s. MuJoCo writes quaternions `w` first, like
//! [`nalgebra::Quaternion::new`]'s arguments; ROS writes them `x` first: that conversion is the
//! ROS side's (sim_bridge's scene module).

use std::path::Path;

use mujoco_rs::prelude::{MjData, MjModel, MjtGeomBase, MjtObjBase};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use thiserror::Error;

use super::{load_model, MujocoError};
use crate::task_id::{FetchId, TaskId};
use crate::{dmc, fetch};
use egtqc_core::env::SimState;

/// The world body's index: the root of every model's tree.
pub const WORLD: usize = 0;

/// Name of the site Gymnasium-Robotics moves to the goal (`_render_callback`); its size and
/// colour draw the goal.
pub const GOAL_SITE: &str = "target0";

/// Why a scene could not be built or updated.
#[derive(Debug, Error)]
pub enum SceneError {
    /// The task's model did not load.
    #[error(transparent)]
    Mujoco(#[from] MujocoError),
    /// A state array does not fit the model (a state of another task, say).
    #[error("{what} has {got} values, the scene's model needs {expected}")]
    State {
        /// `qpos`, `mocap_pos` or `mocap_quat`.
        what: &'static str,
        /// Given length.
        got: usize,
        /// The model's length.
        expected: usize,
    },
}

/// One body of the tree.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Body {
    /// The model's name; `None` when the body is unnamed.
    pub name: Option<String>,
    /// The parent's index ([`WORLD`] for the world body itself).
    pub parent: usize,
}

/// A geom's shape, with MuJoCo's sizes (half extents and radii, m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A plane in the geom's x-y, facing +z; a half size of 0 means infinite along that axis.
    Plane {
        /// Half sizes along x and y.
        half: [f64; 2],
    },
    /// A sphere.
    Sphere {
        /// Radius.
        radius: f64,
    },
    /// A cylinder with hemispherical caps, along z.
    Capsule {
        /// Radius of the cylinder and the caps.
        radius: f64,
        /// Half the length of the cylindrical part.
        half_length: f64,
    },
    /// An ellipsoid.
    Ellipsoid {
        /// Radii along x, y, z.
        radii: [f64; 3],
    },
    /// A cylinder along z.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Half the length.
        half_length: f64,
    },
    /// A box.
    Box {
        /// Half sizes along x, y, z.
        half: [f64; 3],
    },
    /// A mesh, height field or SDF, given by its axis-aligned bounding box in the geom frame
    /// (`geom_aabb`).
    Bounds {
        /// Which of the three it is.
        kind: BoundedKind,
        /// Centre of the box in the geom frame.
        center: [f64; 3],
        /// Half sizes of the box.
        half: [f64; 3],
    },
}

/// What a [`Shape::Bounds`] stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoundedKind {
    /// A triangle mesh.
    Mesh,
    /// A height field.
    HeightField,
    /// A signed distance field.
    Sdf,
}

/// One geom, in its body's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Geom {
    /// The model's name, if any.
    pub name: Option<String>,
    /// Index of the body it is fixed to.
    pub body: usize,
    /// Shape and size.
    pub shape: Shape,
    /// Pose in the body frame (`geom_pos`, `geom_quat`).
    pub local: Isometry3<f64>,
    /// Colour as MuJoCo draws it: the material's unless the geom sets its own.
    pub rgba: [f32; 4],
    /// Visibility group (MuJoCo's viewer shows groups 0–2 by default).
    pub group: i32,
}

/// One named site (a point MuJoCo tracks on a body: Fetch's tool point `robot0:grip`, its
/// object's centre `object0`), in its body's frame. Sites are not bodies, so they have no tf
/// frame of their own unless a publisher makes one (sim_bridge does in standard mode).
#[derive(Clone, Debug, PartialEq)]
pub struct Site {
    /// The model's name.
    pub name: String,
    /// Index of the body it is fixed to.
    pub body: usize,
    /// Pose in the body frame (`site_pos`, `site_quat`).
    pub local: Isometry3<f64>,
}

/// The goal of a goal task, where the task's state puts it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Goal {
    /// Position in the world frame.
    pub position: [f64; 3],
    /// Radius to draw it with ([`GOAL_SITE`]'s size, else 2 cm).
    pub radius: f64,
    /// Colour to draw it with ([`GOAL_SITE`]'s, else red).
    pub rgba: [f32; 4],
}

/// A kinematic copy of a task's model, following its state (see the module docs).
pub struct Scene {
    data: MjData<Box<MjModel>>,
    bodies: Vec<Body>,
    geoms: Vec<Geom>,
    sites: Vec<Site>,
    /// Radius and colour of the goal marker.
    goal_look: (f64, [f32; 4]),
    goal: Option<[f64; 3]>,
}

impl std::fmt::Debug for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scene")
            .field("bodies", &self.bodies.len())
            .field("geoms", &self.geoms.len())
            .field("goal", &self.goal)
            .finish_non_exhaustive()
    }
}

/// MuJoCo's default geom colour: a geom left at it takes its material's colour.
const DEFAULT_RGBA: [f32; 4] = [0.5, 0.5, 0.5, 1.0];

impl Scene {
    /// The scene of a registry task (`dmc:walker-walk`, `fetch:reach`, ...) or of a Fetch
    /// task's Gymnasium id (`FetchReach-v4`, which the `fetch` module also builds), or `None`
    /// for a task without a MuJoCo model (Pendulum) or an unknown name.
    ///
    /// # Errors
    /// [`SceneError::Mujoco`] when the model does not load.
    pub fn for_task(name: &str) -> Result<Option<Self>, SceneError> {
        let path = match TaskId::parse(name) {
            Ok(TaskId::Dmc(id)) => Some(dmc::model_path(id)),
            _ => FetchId::from_name(name).map(fetch::model_path),
        };
        match path {
            Some(path) => Ok(Some(Self::load(path)?)),
            None => Ok(None),
        }
    }

    /// The scene of a model file (a relative path is taken below the assets folder).
    ///
    /// # Errors
    /// [`SceneError::Mujoco`] when the model does not load.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, SceneError> {
        Ok(Self::new(load_model(path)?))
    }

    /// The scene of a loaded model, in the model's reference pose (`qpos0`) until the first
    /// [`Scene::update`].
    pub fn new(model: MjModel) -> Self {
        let bodies = read_bodies(&model);
        let geoms = read_geoms(&model);
        let sites = read_sites(&model);
        let goal_look = goal_look(&model);
        let mut data = MjData::new(Box::new(model));
        data.kinematics();
        Self {
            data,
            bodies,
            geoms,
            sites,
            goal_look,
            goal: None,
        }
    }

    /// Follows `state`: its `qpos`, its mocap pose when it has one, its goal when that is a
    /// position; then forward kinematics.
    ///
    /// # Errors
    /// [`SceneError::State`] when an array does not fit the model; the scene is unchanged.
    pub fn update(&mut self, state: &SimState) -> Result<(), SceneError> {
        let m = self.data.model().ffi();
        let nmocap = m.nmocap as usize;
        let mut checks = vec![("qpos", state.qpos.len(), m.nq as usize)];
        if let Some(p) = &state.mocap_pos {
            checks.push(("mocap_pos", p.len(), 3 * nmocap));
        }
        if let Some(q) = &state.mocap_quat {
            checks.push(("mocap_quat", q.len(), 4 * nmocap));
        }
        if let Some((what, got, expected)) = checks.into_iter().find(|(_, g, e)| g != e) {
            return Err(SceneError::State {
                what,
                got,
                expected,
            });
        }
        self.data.qpos_mut().copy_from_slice(&state.qpos);
        if let Some(p) = &state.mocap_pos {
            for (row, v) in self.data.mocap_pos_mut().iter_mut().zip(p.chunks_exact(3)) {
                row.copy_from_slice(v);
            }
        }
        if let Some(q) = &state.mocap_quat {
            for (row, v) in self.data.mocap_quat_mut().iter_mut().zip(q.chunks_exact(4)) {
                row.copy_from_slice(v);
            }
        }
        self.data.kinematics();
        self.goal = match state.goal.as_deref() {
            Some(&[x, y, z]) => Some([x, y, z]),
            _ => None,
        };
        Ok(())
    }

    /// The model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// Every body, in model order: index 0 is the world, and a parent always comes before
    /// its children.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// Every geom, in model order.
    pub fn geoms(&self) -> &[Geom] {
        &self.geoms
    }

    /// Every named site, in model order (unnamed ones are left out: nothing could ask for
    /// them by name).
    pub fn sites(&self) -> &[Site] {
        &self.sites
    }

    /// The goal of the last state, when it had a position goal.
    pub fn goal(&self) -> Option<Goal> {
        let (radius, rgba) = self.goal_look;
        self.goal.map(|position| Goal {
            position,
            radius,
            rgba,
        })
    }

    /// The pose of `body` in the world frame (MuJoCo's `xpos`, `xquat`).
    ///
    /// # Panics
    /// When `body` is not an index of [`Scene::bodies`].
    pub fn world_pose(&self, body: usize) -> Isometry3<f64> {
        isometry(self.data.xpos()[body], self.data.xquat()[body])
    }

    /// The pose of `body` in its parent's frame: `parent⁻¹ · body` of the world poses (the
    /// identity for the world body).
    ///
    /// # Panics
    /// When `body` is not an index of [`Scene::bodies`].
    pub fn local_pose(&self, body: usize) -> Isometry3<f64> {
        let parent = self.bodies[body].parent;
        if parent == body {
            return Isometry3::identity();
        }
        self.world_pose(parent).inv_mul(&self.world_pose(body))
    }
}

/// The isometry of a MuJoCo position and `w`-first quaternion (normalised here, so a
/// quaternion MuJoCo left unnormalised still is a rotation).
pub fn isometry(pos: [f64; 3], quat_wxyz: [f64; 4]) -> Isometry3<f64> {
    let [w, x, y, z] = quat_wxyz;
    let q = Quaternion::new(w, x, y, z);
    let rotation = if q.norm() > 0.0 {
        UnitQuaternion::from_quaternion(q)
    } else {
        UnitQuaternion::identity()
    };
    Isometry3::from_parts(Translation3::new(pos[0], pos[1], pos[2]), rotation)
}

fn name(model: &MjModel, ty: MjtObjBase, id: usize) -> Option<String> {
    model
        .id_to_name(ty, id)
        .filter(|n| !n.is_empty())
        .map(str::to_string)
}

fn read_bodies(model: &MjModel) -> Vec<Body> {
    let parents = model.body_parentid();
    (0..model.ffi().nbody as usize)
        .map(|b| Body {
            name: name(model, MjtObjBase::mjOBJ_BODY, b),
            // MuJoCo's parents are valid, earlier indices; anything else hangs off the world.
            parent: usize::try_from(parents[b])
                .ok()
                .filter(|&p| p < b || b == WORLD)
                .unwrap_or(WORLD),
        })
        .collect()
}

fn read_geoms(model: &MjModel) -> Vec<Geom> {
    let nbody = model.ffi().nbody as usize;
    (0..model.ffi().ngeom as usize)
        .map(|g| {
            let size = model.geom_size()[g];
            let aabb = model.geom_aabb()[g];
            let bounds = |kind| Shape::Bounds {
                kind,
                center: [aabb[0], aabb[1], aabb[2]],
                half: [aabb[3], aabb[4], aabb[5]],
            };
            let shape = match model.geom_type()[g] {
                MjtGeomBase::mjGEOM_PLANE => Shape::Plane {
                    half: [size[0], size[1]],
                },
                MjtGeomBase::mjGEOM_SPHERE => Shape::Sphere { radius: size[0] },
                MjtGeomBase::mjGEOM_CAPSULE => Shape::Capsule {
                    radius: size[0],
                    half_length: size[1],
                },
                MjtGeomBase::mjGEOM_ELLIPSOID => Shape::Ellipsoid { radii: size },
                MjtGeomBase::mjGEOM_CYLINDER => Shape::Cylinder {
                    radius: size[0],
                    half_length: size[1],
                },
                MjtGeomBase::mjGEOM_BOX => Shape::Box { half: size },
                MjtGeomBase::mjGEOM_MESH => bounds(BoundedKind::Mesh),
                MjtGeomBase::mjGEOM_HFIELD => bounds(BoundedKind::HeightField),
                MjtGeomBase::mjGEOM_SDF => bounds(BoundedKind::Sdf),
            };
            let body = usize::try_from(model.geom_bodyid()[g])
                .ok()
                .filter(|&b| b < nbody)
                .unwrap_or(WORLD);
            Geom {
                name: name(model, MjtObjBase::mjOBJ_GEOM, g),
                body,
                shape,
                local: isometry(model.geom_pos()[g], model.geom_quat()[g]),
                rgba: geom_rgba(model, g),
                group: model.geom_group()[g],
            }
        })
        .collect()
}

fn read_sites(model: &MjModel) -> Vec<Site> {
    let nbody = model.ffi().nbody as usize;
    (0..model.ffi().nsite as usize)
        .filter_map(|site| {
            let name = name(model, MjtObjBase::mjOBJ_SITE, site)?;
            let body = usize::try_from(model.site_bodyid()[site])
                .ok()
                .filter(|&b| b < nbody)
                .unwrap_or(WORLD);
            Some(Site {
                name,
                body,
                local: isometry(model.site_pos()[site], model.site_quat()[site]),
            })
        })
        .collect()
}

/// MuJoCo's rule (`mjv_addGeoms`): a geom left at the default colour takes its material's.
fn geom_rgba(model: &MjModel, g: usize) -> [f32; 4] {
    let own = model.geom_rgba()[g];
    match usize::try_from(model.geom_matid()[g]) {
        Ok(mat) if own == DEFAULT_RGBA && mat < model.ffi().nmat as usize => model.mat_rgba()[mat],
        _ => own,
    }
}

fn goal_look(model: &MjModel) -> (f64, [f32; 4]) {
    match model.name_to_id(MjtObjBase::mjOBJ_SITE, GOAL_SITE) {
        Some(site) => (model.site_size()[site][0], model.site_rgba()[site]),
        None => (0.02, [1.0, 0.0, 0.0, 1.0]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_core::env::Env;

    /// Composes the parent-relative poses from the world down (parents come first).
    fn composed(scene: &Scene) -> Vec<Isometry3<f64>> {
        let mut world: Vec<Isometry3<f64>> = Vec::new();
        for (b, body) in scene.bodies().iter().enumerate() {
            let pose = if b == WORLD {
                Isometry3::identity()
            } else {
                world[body.parent] * scene.local_pose(b)
            };
            world.push(pose);
        }
        world
    }

    /// Every body's composed pose against MuJoCo's `xpos`/`xquat` of the task's own data.
    fn assert_matches(scene: &Scene, xpos: &[[f64; 3]], xquat: &[[f64; 4]]) {
        let world = composed(scene);
        assert_eq!(world.len(), xpos.len());
        for (b, pose) in world.iter().enumerate() {
            let t = pose.translation.vector;
            for i in 0..3 {
                assert!((t[i] - xpos[b][i]).abs() < 1e-12, "body {b} xpos[{i}]");
            }
            let q = pose.rotation.quaternion();
            let got = [q.w, q.i, q.j, q.k];
            // q and −q are one rotation; MuJoCo keeps its sign, so ours must too.
            for i in 0..4 {
                assert!(
                    (got[i] - xquat[b][i]).abs() < 1e-12,
                    "body {b} xquat {got:?}"
                );
            }
        }
    }

    #[test]
    fn fetch_reach_poses_compose_to_mujocos() {
        let mut task = fetch::make("fetch:reach").unwrap();
        let mut scene = Scene::for_task("fetch:reach").unwrap().unwrap();
        task.reset(3);
        for k in 0..4 {
            task.step(&[0.5, -0.3, 0.2 * k as f64, 0.1]).unwrap();
        }
        scene.update(&task.snapshot().unwrap()).unwrap();
        let d = task.data();
        assert_matches(&scene, d.xpos(), d.xquat());
        let goal = scene.goal().unwrap();
        assert_eq!(
            goal.position,
            <[f64; 3]>::try_from(task.desired_goal()).unwrap()
        );
        assert_eq!((goal.radius, goal.rgba), (0.02, [1.0, 0.0, 0.0, 1.0]));
        assert!(scene.bodies()[1..]
            .iter()
            .any(|b| b.name.as_deref() == Some("robot0:mocap")));
    }

    /// A site's body pose times its local pose is MuJoCo's `site_xpos`/`site_xmat` (after a
    /// blocked-gripper step, whose final `mj_forward` leaves them current).
    #[test]
    fn fetch_sites_compose_to_mujocos() {
        let mut task = fetch::make("fetch:push").unwrap();
        let mut scene = Scene::for_task("fetch:push").unwrap().unwrap();
        task.reset(4);
        for k in 0..5 {
            task.step(&[0.4, 0.6, -0.2 * k as f64, 0.0]).unwrap();
        }
        scene.update(&task.snapshot().unwrap()).unwrap();
        let names: Vec<&str> = scene.sites().iter().map(|s| s.name.as_str()).collect();
        for want in ["robot0:grip", "object0", GOAL_SITE] {
            assert!(names.contains(&want), "{names:?}");
        }
        let world = composed(&scene);
        let d = task.data();
        for site in scene.sites() {
            let id = scene
                .model()
                .name_to_id(MjtObjBase::mjOBJ_SITE, &site.name)
                .unwrap();
            let pose = world[site.body] * site.local;
            let t = pose.translation.vector;
            let m = pose.rotation.to_rotation_matrix();
            for i in 0..3 {
                assert!((t[i] - d.site_xpos()[id][i]).abs() < 1e-12, "{}", site.name);
                for j in 0..3 {
                    let x = d.site_xmat()[id][3 * i + j];
                    assert!((m[(i, j)] - x).abs() < 1e-12, "{}", site.name);
                }
            }
        }
    }

    #[test]
    fn walker_poses_compose_to_mujocos() {
        let mut task = dmc::DmcTask::new("dmc:walker-walk").unwrap();
        let mut scene = Scene::for_task("dmc:walker-walk").unwrap().unwrap();
        task.reset(5);
        for _ in 0..6 {
            task.step(&[0.3, -0.2, 0.5, -0.4, 0.1, 0.6]).unwrap();
        }
        scene.update(&task.snapshot().unwrap()).unwrap();
        let d = task.physics().data();
        assert_matches(&scene, d.xpos(), d.xquat());
        assert_eq!(scene.goal(), None);
        assert!(matches!(
            scene
                .geoms()
                .iter()
                .find(|g| g.name.as_deref() == Some("floor"))
                .unwrap()
                .shape,
            Shape::Plane { .. }
        ));
        assert!(scene
            .geoms()
            .iter()
            .any(|g| matches!(g.shape, Shape::Capsule { .. })));
    }

    #[test]
    fn states_of_another_model_are_refused() {
        let mut scene = Scene::for_task("dmc:walker-walk").unwrap().unwrap();
        let err = scene
            .update(&SimState {
                qpos: vec![0.0; 3],
                ..SimState::default()
            })
            .unwrap_err();
        assert!(
            matches!(
                err,
                SceneError::State {
                    what: "qpos",
                    got: 3,
                    expected: 9
                }
            ),
            "{err}"
        );
        assert!(Scene::for_task("pendulum").unwrap().is_none());
        assert!(Scene::for_task("dmc:walker-fly").unwrap().is_none());
        // The spellings it took before TaskId: a DMC task needs its prefix, while Fetch's
        // Gymnasium ids name their models.
        assert!(Scene::for_task("walker-walk").unwrap().is_none());
        let gym = Scene::for_task("FetchReach-v4").unwrap().unwrap();
        let reach = Scene::for_task("fetch:reach").unwrap().unwrap();
        assert_eq!(gym.bodies().len(), reach.bodies().len());
    }

    #[test]
    fn unnamed_bodies_and_no_geoms_are_fine() {
        let model = MjModel::from_xml_string(
            "<mujoco><worldbody><body pos='0 0 1'><joint type='hinge'/>\
             <inertial pos='0 0 0' mass='1' diaginertia='1 1 1'/>\
             <body pos='1 0 0'/></body></worldbody></mujoco>",
        )
        .unwrap();
        let scene = Scene::new(model);
        assert_eq!(scene.bodies().len(), 3);
        assert_eq!(scene.bodies()[0].name.as_deref(), Some("world"));
        assert_eq!(
            (scene.bodies()[1].name.as_deref(), scene.bodies()[2].parent),
            (None, 1)
        );
        assert!(scene.geoms().is_empty());
        let t = scene.local_pose(2).translation.vector;
        assert_eq!([t.x, t.y, t.z], [1.0, 0.0, 0.0]);
        assert_eq!(scene.local_pose(WORLD), Isometry3::identity());
    }
}
