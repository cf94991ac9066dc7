//! MuJoCo 3.17.0 through [`mujoco_rs`] 7.0.0: where the provisioned model assets live, and
//! loading a model with an error that says how to fix a missing asset.
//!
//! `cargo xtask provision` puts `libmujoco.so` in `<root>/.cache/mujoco/3.17.0/lib` (linked
//! through `MUJOCO_DYNAMIC_LINK_DIR`, found at run time through the rpath that
//! `tasks/build.rs` embeds) and the model XMLs in `<root>/.cache/assets`:
//!
//! - `dm_control/suite/{hopper,walker,humanoid,cheetah,...}.xml` and `dm_control/suite/common/`
//! - `gymnasium_robotics/envs/assets/fetch/{reach,push,slide,pick_and_place}.xml`, with the
//!   meshes in `.../stls/fetch/` and textures in `.../textures/` where the XMLs expect them.
//!
//! [`scene`] reads a task's body tree, poses, geoms and goal for viewers (sim_bridge's `/tf`
//! and markers).

pub mod scene;

use std::path::{Path, PathBuf};

use thiserror::Error;

pub use mujoco_rs::prelude::{MjData, MjModel};

/// The MuJoCo release mujoco-rs 7.0.0 binds and `cargo xtask provision` fetches.
pub const MUJOCO_VERSION: &str = "3.17.0";

/// Environment variable overriding [`assets_dir`].
pub const ASSETS_ENV: &str = "EGTQC_ASSETS";

/// A loaded MuJoCo model.
pub type Model = MjModel;

/// Errors of loading MuJoCo models.
#[derive(Debug, Error)]
pub enum MujocoError {
    /// The model file is not there (assets not provisioned, or a wrong path).
    #[error(
        "MuJoCo model {} does not exist; run `cargo xtask provision` to download the model \
         assets into .cache/assets (or set {ASSETS_ENV} to a folder holding them)",
        path.display()
    )]
    MissingAsset {
        /// The path looked at.
        path: PathBuf,
    },
    /// MuJoCo rejected the model.
    #[error("MuJoCo could not load {}: {message}", path.display())]
    Load {
        /// The model file.
        path: PathBuf,
        /// MuJoCo's message.
        message: String,
    },
}

/// The folder of the provisioned model assets: `$EGTQC_ASSETS` when set and not empty, else
/// `<workspace root>/.cache/assets`.
pub fn assets_dir() -> PathBuf {
    match std::env::var_os(ASSETS_ENV) {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => default_assets_dir(),
    }
}

fn default_assets_dir() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest
        .parent()
        .unwrap_or(manifest)
        .join(".cache")
        .join("assets")
}

/// `path` if absolute, else `path` below [`assets_dir`].
pub fn asset_path(path: impl AsRef<Path>) -> PathBuf {
    let path = path.as_ref();
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        assets_dir().join(path)
    }
}

/// Loads an MJCF model; a relative `path` is taken below [`assets_dir`]
/// (e.g. `dm_control/suite/hopper.xml`).
///
/// # Panics
/// When the linked libmujoco is not 3.17.0 (mujoco-rs checks), or `path` contains a NUL byte.
pub fn load_model(path: impl AsRef<Path>) -> Result<Model, MujocoError> {
    let path = asset_path(path);
    if !path.is_file() {
        return Err(MujocoError::MissingAsset { path });
    }
    MjModel::from_xml(&path).map_err(|e| MujocoError::Load {
        message: e.to_string(),
        path,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Loads a provisioned model, failing with the error's message (which says to provision).
    fn load(path: &str) -> Model {
        load_model(path).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Steps `model` `n` times with zero control; returns the data.
    fn step_zero_control(model: &Model, n: usize) -> MjData<&Model> {
        let mut data = model.make_data();
        data.ctrl_mut().fill(0.0);
        for _ in 0..n {
            data.step();
        }
        data
    }

    #[test]
    fn links_mujoco_3_17_0() {
        let version = mujoco_rs::mujoco_version();
        assert_eq!(version, "3.17.0", "linked libmujoco reports {version}");
    }

    #[test]
    fn hopper_loads_and_steps() {
        let model = load("dm_control/suite/hopper.xml");
        let m = model.ffi();
        // rootx, rootz, rooty + waist, hip, knee, ankle hinges; four motors.
        assert_eq!((m.nq, m.nv, m.nu), (7, 7, 4));
        assert_eq!(m.opt.timestep, 0.005);

        let data = step_zero_control(&model, 10);
        assert!((data.ffi().time - 0.05).abs() < 1e-12);
        // The same 10 steps in Python `mujoco` 3.17.0 (same library): the hopper starts to fall.
        let expected = [
            -0.0010324153547302322,
            -0.013341161896601521,
            -0.006693042049910431,
            -0.006644605983178023,
            -0.014765333917808838,
            0.08137701613273512,
            -0.0035924419225464303,
        ];
        for (i, (got, want)) in data.qpos().iter().zip(expected).enumerate() {
            assert!(
                (got - want).abs() < 1e-9,
                "qpos[{i}] = {got}, Python gave {want}"
            );
        }
    }

    #[test]
    fn dm_control_walker_and_humanoid_load() {
        let walker = load("dm_control/suite/walker.xml");
        let w = walker.ffi();
        assert_eq!((w.nq, w.nv, w.nu), (9, 9, 6));
        let humanoid = load("dm_control/suite/humanoid.xml");
        let h = humanoid.ffi();
        // Free root joint: 7 positions, 6 velocities.
        assert_eq!((h.nq, h.nv, h.nu), (28, 27, 21));
        let data = step_zero_control(&humanoid, 10);
        assert!(data.qpos().iter().all(|q| q.is_finite()));
    }

    #[test]
    fn fetch_reach_loads_with_meshes_and_steps() {
        let model = load("gymnasium_robotics/envs/assets/fetch/reach.xml");
        let m = model.ffi();
        // Position control goes through the mocap body, so no actuators.
        assert_eq!((m.nq, m.nv, m.nu), (15, 15, 0));
        assert_eq!(m.nmocap, 1);
        assert_eq!(m.nmesh, 18, "the meshes of ../stls/fetch");
        let data = step_zero_control(&model, 10);
        assert!((data.ffi().time - 0.02).abs() < 1e-12);
        assert!(data.qpos().iter().all(|q| q.is_finite()));
    }

    #[test]
    fn missing_asset_says_to_provision() {
        let err = load_model("dm_control/suite/no_such_model.xml").unwrap_err();
        assert!(matches!(err, MujocoError::MissingAsset { .. }));
        let msg = err.to_string();
        assert!(msg.contains("cargo xtask provision"), "{msg}");
        assert!(msg.contains("no_such_model.xml"), "{msg}");
    }

    #[test]
    fn bad_model_is_a_load_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.xml");
        std::fs::write(
            &path,
            "<mujoco><worldbody><body><geom type='nope'/></body></worldbody></mujoco>",
        )
        .unwrap();
        let err = load_model(&path).unwrap_err();
        match err {
            MujocoError::Load { message, .. } => assert!(!message.is_empty()),
            other => panic!("expected a load error, got {other}"),
        }
    }

    #[test]
    fn relative_paths_resolve_below_assets_dir() {
        assert_eq!(asset_path("a/b.xml"), assets_dir().join("a/b.xml"));
        assert_eq!(asset_path("/abs/x.xml"), PathBuf::from("/abs/x.xml"));
        if std::env::var_os(ASSETS_ENV).is_none() {
            assert!(assets_dir().ends_with(".cache/assets"));
        }
    }
}
