//! `cargo xtask provision [--demo | --bench | --learning]`: prepares the ignored cache `.cache/`.
//!
//! What it provisions is a [`Parts`]. `--demo` ([`Parts::Demo`], what `cargo xtask demo`
//! uses) provisions only what building and running the binaries needs:
//!
//! - `.cache/mujoco/<MUJOCO_VERSION>/lib/libmujoco.so.<MUJOCO_VERSION>` (+ `libmujoco.so`
//!   symlink), taken from the `mujoco` wheel on PyPI; its license files sit in
//!   `.cache/mujoco/<MUJOCO_VERSION>/`. `.cargo/config.toml` points mujoco-rs at the `lib/`
//!   folder through `MUJOCO_DYNAMIC_LINK_DIR`.
//! - `.cache/assets/dm_control/suite/*.xml` (+ `suite/common/`), from the `dm_control` wheel.
//! - `.cache/assets/gymnasium_robotics/envs/assets/{fetch,stls/fetch,textures}/`, from the
//!   `gymnasium-robotics` wheel (the Fetch XMLs use `meshdir="../stls/fetch"` and
//!   `texturedir="../textures"`, so the wheel's layout is kept).
//!
//! Wheels are fetched with `python3 -m pip download --no-deps --only-binary=:all:` and
//! unpacked with Python's `zipfile`, so xtask stays std-only. Each package is staged under
//! `.cache/tmp/` and moved into place, then stamped; a present stamp skips the package.
//!
//! By default ([`Parts::Tests`], what `cargo xtask test` uses) it also creates the Python
//! environments the tests check against:
//!
//! - `.cache/venvs/ros` and `.cache/ros/egtqc_msgs`: rclpy and the egtqc_msgs interfaces, for
//!   the ROS 2 interop tests (see `ros.rs`).
//! - `.cache/venvs/colcon` and `COLCON_IGNORE` markers in `.cache/`, the target dir and
//!   `runs/`: colcon, for `colcon build` of the ROS 2 packages (see `colcon.rs`).
//! - `.cache/venvs/bag`: the Python bag readers the MCAP tests check our bags with.
//! - `.cache/venvs/parity`: dm_control and Gymnasium-Robotics on MuJoCo 3.17.0
//!   (`tools/parity/requirements.txt`), the reference environments the parity tests run.
//! - `.cache/tools/mdbook`: mdBook, from crates.io with `cargo install --locked` (see
//!   `book.rs`), which `cargo xtask test` builds the book with.
//!
//! With `--bench` it also creates `.cache/venvs/torch` from `bench/requirements.txt`: the
//! peers `cargo xtask bench update` compares against (sb3-contrib on PyTorch, sbx on
//! JAX/XLA), in one venv.

use std::path::{Path, PathBuf};

use crate::util::{self, Arg, Args, Error, Result};

/// The MuJoCo release that mujoco-rs 7.0.0 binds (`7.0.0+mj-3.17.0`).
pub const MUJOCO_VERSION: &str = "3.17.0";
/// `dm_control` release whose suite XMLs are provisioned.
pub const DM_CONTROL_VERSION: &str = "1.0.50";
/// `gymnasium-robotics` release whose Fetch assets are provisioned.
pub const GYMNASIUM_ROBOTICS_VERSION: &str = "1.4.2";

/// What `provision` fills in. Each part includes the ones before it.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Parts {
    /// libmujoco and the model assets: what building and running the binaries needs, and all
    /// that `cargo xtask demo` provisions (its nodes are Rust; nothing in it runs Python).
    /// `cargo xtask provision --demo`.
    Demo,
    /// Also the rclpy venv with the egtqc_msgs interfaces, the bag-reader venv and the
    /// reference-environment venv: everything `cargo xtask test` needs. The default of
    /// `cargo xtask provision`.
    #[default]
    Tests,
    /// Also the benchmark venv of `cargo xtask bench` (torch + sb3-contrib, sbx + JAX).
    /// `cargo xtask provision --bench`.
    Bench,
}

impl Parts {
    /// What the parts are, for messages.
    pub fn describe(self) -> &'static str {
        match self {
            Parts::Demo => "libmujoco and the model assets",
            Parts::Tests => "libmujoco, the model assets and the test venvs",
            Parts::Bench => {
                "libmujoco, the model assets, the test venvs and the benchmark venv \
                 (torch, sb3-contrib, sbx, JAX)"
            }
        }
    }
}

/// The older way to say [`Parts::Tests`] or, with `bench`, [`Parts::Bench`]; [`run`] takes
/// it as well as a [`Parts`] (`cargo xtask bench` passes `Options { bench: true }`).
#[derive(Debug, Default, Clone, Copy)]
pub struct Options {
    /// Also provision what `cargo xtask bench` needs (the Python venvs).
    pub bench: bool,
}

impl From<Options> for Parts {
    fn from(opts: Options) -> Self {
        if opts.bench {
            Parts::Bench
        } else {
            Parts::Tests
        }
    }
}

/// `cargo xtask provision [--demo | --bench]`.
pub fn parse(args: &[String]) -> Result<Parts> {
    let mut demo = false;
    let mut bench = false;
    let mut it = Args::new(args);
    while let Some(arg) = it.next_arg() {
        match arg {
            Arg::Flag("bench", v) => {
                util::no_value("bench", v)?;
                bench = true;
            }
            Arg::Flag("demo", v) => {
                util::no_value("demo", v)?;
                demo = true;
            }
            Arg::Flag(name, _) => {
                return Err(Error::usage(format!("provision: unknown option --{name}")))
            }
            Arg::Positional(p) => {
                return Err(Error::usage(format!(
                    "provision: unexpected argument `{p}`"
                )))
            }
        }
    }
    match (demo, bench) {
        (true, true) => Err(Error::usage(
            "provision: --demo (only what the demo needs) and --bench (everything, plus the \
             benchmark venv) exclude each other",
        )),
        (true, false) => Ok(Parts::Demo),
        (false, true) => Ok(Parts::Bench),
        (false, false) => Ok(Parts::Tests),
    }
}

/// `cargo xtask provision [--demo | --bench | --learning]`; `--learning` is what the
/// learning-parity runs need (`bench/learning/parity.sh`): the demo's parts and the venv of
/// sb3-contrib + Gymnasium-Robotics, nothing of the tests.
pub fn run_cli(args: &[String]) -> Result<()> {
    if args.iter().any(|a| a == "--learning") {
        if args.len() > 1 {
            return Err(Error::usage(
                "provision: --learning takes no other option (it provisions the demo's parts \
                 and the learning-parity venv)",
            ));
        }
        run(Parts::Demo)?;
        util::header("provision: learning-parity venv (sb3-contrib + HER, gymnasium-robotics)");
        let python = ensure_learning_venv()?;
        println!("python: {}", util::rel(&python));
        return Ok(());
    }
    run(parse(args)?)
}

pub fn run(parts: impl Into<Parts>) -> Result<()> {
    let parts = parts.into();
    util::header("provision: cache directory");
    let cache = ensure_cache_dir()?;
    println!("cache: {}", util::rel(&cache));

    util::header(&format!(
        "provision: MuJoCo {MUJOCO_VERSION} shared library"
    ));
    let lib = ensure_mujoco()?;
    println!("libmujoco: {}", util::rel(&lib));

    util::header("provision: MuJoCo model assets");
    for wheel in [dm_control_wheel(), gymnasium_robotics_wheel()] {
        ensure_wheel(&wheel)?;
    }
    println!("assets: {}", util::rel(&assets_dir()));

    if parts >= Parts::Tests {
        util::header("provision: ROS 2 peer (rclpy venv, egtqc_msgs interfaces)");
        crate::ros::ensure()?;

        util::header("provision: colcon venv (colcon build of the ROS 2 packages)");
        let colcon = crate::colcon::ensure()?;
        println!("colcon: {}", util::rel(&colcon));

        util::header("provision: bag-reader venv (rosbags, mcap-ros2-support)");
        let python = ensure_bag_venv()?;
        println!("python: {}", util::rel(&python));

        util::header("provision: reference-environment venv (dm_control, gymnasium-robotics)");
        let python = ensure_parity_venv()?;
        println!("python: {}", util::rel(&python));

        util::header("provision: rliable venv (the reference of `egtqc report`'s statistics)");
        let python = ensure_rliable_venv()?;
        println!("python: {}", util::rel(&python));

        util::header(&format!(
            "provision: mdBook {} (the book of docs/book)",
            crate::book::MDBOOK_VERSION
        ));
        let mdbook = crate::book::ensure_mdbook()?;
        println!("mdbook: {}", util::rel(&mdbook));

        util::header("provision: onnx venv (onnx + onnxruntime, the peer of `egtqc export onnx`)");
        let python = ensure_onnx_venv()?;
        println!("python: {}", util::rel(&python));
    }

    if parts >= Parts::Bench {
        util::header("provision: benchmark venv (torch + sb3-contrib, sbx + JAX)");
        let python = ensure_torch_venv()?;
        println!("python: {}", util::rel(&python));
    }
    Ok(())
}

/// `<root>/.cache`, ignored by git.
pub fn cache_dir() -> PathBuf {
    util::root().join(".cache")
}

/// `<root>/.cache/mujoco/<MUJOCO_VERSION>`: the library's licenses, and `lib/`.
pub fn mujoco_dir() -> PathBuf {
    cache_dir().join("mujoco").join(MUJOCO_VERSION)
}

/// `<root>/.cache/mujoco/<MUJOCO_VERSION>/lib`, the `MUJOCO_DYNAMIC_LINK_DIR` of `.cargo/config.toml`.
pub fn mujoco_lib_dir() -> PathBuf {
    mujoco_dir().join("lib")
}

/// `<root>/.cache/assets`, the default of `egtqc_core`'s `EGTQC_ASSETS`.
pub fn assets_dir() -> PathBuf {
    cache_dir().join("assets")
}

/// `<root>/.cache/venvs/torch`.
pub fn torch_venv_dir() -> PathBuf {
    cache_dir().join("venvs").join("torch")
}

/// The venv's interpreter, used to run the sb3-contrib, sbx and torch SGEMM benchmark scripts.
pub fn torch_python() -> PathBuf {
    torch_venv_dir().join("bin").join("python")
}

fn requirements_file() -> PathBuf {
    util::root().join("bench").join("requirements.txt")
}

pub fn ensure_cache_dir() -> Result<PathBuf> {
    let cache = cache_dir();
    util::create_dir_all(&cache)?;
    let tag = cache.join("CACHEDIR.TAG");
    if !tag.exists() {
        util::write(
            &tag,
            "Signature: 8a477f597d28d172789f06886806bc55\n\
             # egtqc provisioning cache (cargo xtask provision); safe to delete.\n",
        )?;
    }
    Ok(cache)
}

// ------------------------------------------------------------- wheels ---

/// Which wheel members to unpack, and where to (relative to [`Wheel::dest`]).
#[derive(Debug)]
enum Pick {
    /// One member, to one file.
    File {
        member: &'static str,
        to: &'static str,
    },
    /// The files below `prefix` (only directly in it unless `recursive`) whose names end in
    /// `suffix`, to `to` + their path below `prefix`.
    Dir {
        prefix: &'static str,
        recursive: bool,
        suffix: &'static str,
        to: &'static str,
    },
}

impl Pick {
    /// Where `member` goes (relative to the destination), if this pick takes it.
    fn target(&self, member: &str) -> Option<String> {
        match *self {
            Pick::File { member: m, to } => (member == m).then(|| to.to_string()),
            Pick::Dir {
                prefix,
                recursive,
                suffix,
                to,
            } => {
                let rest = member.strip_prefix(prefix)?;
                let take = !rest.is_empty()
                    && !rest.ends_with('/')
                    && rest.ends_with(suffix)
                    && (recursive || !rest.contains('/'))
                    && !rest.split('/').any(|c| c == ".." || c == ".");
                take.then(|| format!("{to}{rest}"))
            }
        }
    }
}

/// A PyPI wheel to download and partly unpack into `.cache/`.
#[derive(Debug)]
struct Wheel {
    /// pip requirement, e.g. `mujoco==3.17.0`.
    requirement: String,
    /// Extra `pip download` arguments (platform pins).
    pip_args: &'static [&'static str],
    /// The folder the picked files end up in; replaced whole when (re)provisioned.
    dest: PathBuf,
    picks: Vec<Pick>,
    /// Files (relative to `dest`) that must exist afterwards; checked before skipping.
    required: &'static [&'static str],
    /// Symlinks (`link`, `target`), relative to `dest`, made after unpacking.
    symlinks: &'static [(&'static str, &'static str)],
}

impl Wheel {
    fn stamp(&self) -> PathBuf {
        self.dest.join(".egtqc-provisioned")
    }

    /// The stamp's content: changes whenever what this wheel provisions changes.
    fn fingerprint(&self) -> String {
        format!(
            "{}\npip {:?}\npicks {:?}\nsymlinks {:?}\n",
            self.requirement, self.pip_args, self.picks, self.symlinks
        )
    }

    fn is_provisioned(&self) -> bool {
        std::fs::read_to_string(self.stamp()).ok().as_deref() == Some(&self.fingerprint())
            && self.required.iter().all(|f| self.dest.join(f).is_file())
            && self
                .symlinks
                .iter()
                .all(|(link, _)| self.dest.join(link).is_file())
    }
}

fn mujoco_wheel() -> Wheel {
    Wheel {
        requirement: format!("mujoco=={MUJOCO_VERSION}"),
        // Always the CPython 3.11 manylinux x86_64 wheel, whatever python3 runs pip:
        // libmujoco.so inside it is the same in every wheel of the release.
        pip_args: &[
            "--platform",
            "manylinux_2_28_x86_64",
            "--python-version",
            "3.11",
            "--implementation",
            "cp",
            "--abi",
            "cp311",
        ],
        dest: mujoco_dir(),
        picks: vec![
            Pick::File {
                member: "mujoco/libmujoco.so.3.17.0",
                to: "lib/libmujoco.so.3.17.0",
            },
            Pick::Dir {
                prefix: "mujoco-3.17.0.dist-info/licenses/",
                recursive: true,
                suffix: "",
                to: "",
            },
        ],
        required: &["lib/libmujoco.so.3.17.0", "LICENSE"],
        // The library's SONAME is `libmujoco.so.3.17.0`, so the loader needs no other name;
        // `libmujoco.so` is what the linker's `-lmujoco` (and mujoco-rs's build script) looks for.
        symlinks: &[("lib/libmujoco.so", "libmujoco.so.3.17.0")],
    }
}

fn dm_control_wheel() -> Wheel {
    Wheel {
        requirement: format!("dm_control=={DM_CONTROL_VERSION}"),
        pip_args: &[],
        dest: assets_dir().join("dm_control"),
        picks: vec![
            Pick::Dir {
                prefix: "dm_control/suite/",
                recursive: false,
                suffix: ".xml",
                to: "suite/",
            },
            Pick::Dir {
                prefix: "dm_control/suite/common/",
                recursive: true,
                suffix: ".xml",
                to: "suite/common/",
            },
            Pick::Dir {
                prefix: "dm_control-1.0.50.dist-info/licenses/",
                recursive: true,
                suffix: "",
                to: "",
            },
        ],
        required: &[
            "suite/hopper.xml",
            "suite/walker.xml",
            "suite/humanoid.xml",
            "suite/cheetah.xml",
            "suite/common/materials.xml",
            "suite/common/skybox.xml",
            "suite/common/visual.xml",
            "LICENSE",
        ],
        symlinks: &[],
    }
}

fn gymnasium_robotics_wheel() -> Wheel {
    Wheel {
        requirement: format!("gymnasium-robotics=={GYMNASIUM_ROBOTICS_VERSION}"),
        pip_args: &[],
        dest: assets_dir().join("gymnasium_robotics"),
        picks: vec![
            Pick::Dir {
                prefix: "gymnasium_robotics/envs/assets/fetch/",
                recursive: true,
                suffix: "",
                to: "envs/assets/fetch/",
            },
            Pick::Dir {
                prefix: "gymnasium_robotics/envs/assets/stls/fetch/",
                recursive: true,
                suffix: "",
                to: "envs/assets/stls/fetch/",
            },
            Pick::Dir {
                prefix: "gymnasium_robotics/envs/assets/textures/",
                recursive: true,
                suffix: "",
                to: "envs/assets/textures/",
            },
            Pick::File {
                member: "gymnasium_robotics/envs/assets/LICENSE.md",
                to: "envs/assets/LICENSE.md",
            },
            Pick::Dir {
                prefix: "gymnasium_robotics-1.4.2.dist-info/licenses/",
                recursive: true,
                suffix: "",
                to: "",
            },
        ],
        required: &[
            "envs/assets/fetch/reach.xml",
            "envs/assets/fetch/push.xml",
            "envs/assets/fetch/slide.xml",
            "envs/assets/fetch/pick_and_place.xml",
            "envs/assets/fetch/shared.xml",
            "envs/assets/fetch/robot.xml",
            "envs/assets/textures/block.png",
            "envs/assets/LICENSE.md",
        ],
        symlinks: &[],
    }
}

/// Provisions `libmujoco.so` into `.cache/mujoco/<MUJOCO_VERSION>/lib`; returns the
/// `libmujoco.so` path.
pub fn ensure_mujoco() -> Result<PathBuf> {
    let wheel = mujoco_wheel();
    ensure_wheel(&wheel)?;
    Ok(mujoco_lib_dir().join("libmujoco.so"))
}

/// Downloads and unpacks `wheel` unless its stamp says it is already in place.
fn ensure_wheel(wheel: &Wheel) -> Result<PathBuf> {
    if wheel.is_provisioned() {
        println!(
            "{}: already in {}",
            wheel.requirement,
            util::rel(&wheel.dest)
        );
        return Ok(wheel.dest.clone());
    }
    check_pip()?;
    let work = cache_dir().join("tmp").join(format!(
        "{}-{}",
        stem(&wheel.requirement),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&work);
    util::create_dir_all(&work)?;
    let result = download_and_unpack(wheel, &work);
    let _ = std::fs::remove_dir_all(&work);
    if let Some(tmp) = work.parent() {
        let _ = std::fs::remove_dir(tmp); // only if empty
    }
    result?;
    Ok(wheel.dest.clone())
}

/// `mujoco==3.17.0` → `mujoco-3.17.0`, for folder names.
fn stem(requirement: &str) -> String {
    requirement.replace("==", "-")
}

fn download_and_unpack(wheel: &Wheel, work: &Path) -> Result<()> {
    let download = work.join("download");
    util::create_dir_all(&download)?;
    util::run(
        util::cmd("python3")
            .args([
                "-m",
                "pip",
                "download",
                "--disable-pip-version-check",
                "--progress-bar",
                "off",
                "--no-deps",
                "--only-binary=:all:",
                "--dest",
            ])
            .arg(&download)
            .args(wheel.pip_args)
            .arg(&wheel.requirement),
    )
    .map_err(|e| {
        Error::new(format!(
            "{}\ndownloading `{}` from PyPI failed (see pip's output above): check that PyPI \
             is reachable from this machine (network, proxy, PIP_INDEX_URL), then retry with \
             `cargo xtask provision`",
            e.msg, wheel.requirement
        ))
    })?;
    let whl = find_wheel(&download, &wheel.requirement)?;

    // Which members go where.
    let list_py = work.join("list_members.py");
    util::write(&list_py, LIST_PY)?;
    let members = list_members(&list_py, &whl)?;
    let mut plan: Vec<(String, String)> = Vec::new();
    for pick in &wheel.picks {
        let before = plan.len();
        plan.extend(
            members
                .iter()
                .filter_map(|m| pick.target(m).map(|to| (m.clone(), to))),
        );
        if plan.len() == before {
            return Err(Error::new(format!(
                "{} has no member matching {pick:?}; the wheel's layout is not what \
                 xtask/src/provision.rs expects",
                util::rel(&whl)
            )));
        }
    }

    // Unpack into a staging folder, then move it into place whole.
    let stage = work.join("stage");
    util::create_dir_all(&stage)?;
    let mut plan_text = String::new();
    for (member, to) in &plan {
        if member.contains(['\t', '\n']) || to.contains(['\t', '\n']) {
            return Err(Error::new(format!(
                "odd member name {member:?} in {}",
                whl.display()
            )));
        }
        plan_text.push_str(&format!("{member}\t{}\n", stage.join(to).display()));
    }
    let plan_file = work.join("plan.tsv");
    util::write(&plan_file, &plan_text)?;
    let unpack_py = work.join("unpack.py");
    util::write(&unpack_py, UNPACK_PY)?;
    util::run(
        util::cmd("python3")
            .arg(&unpack_py)
            .arg(&whl)
            .arg(&plan_file),
    )?;
    println!(
        "{}: unpacked {} files from {} into {}",
        wheel.requirement,
        plan.len(),
        display_name(&whl),
        util::rel(&wheel.dest)
    );

    for (link, target) in wheel.symlinks {
        symlink(target, &stage.join(link))?;
    }
    for f in wheel.required {
        if !stage.join(f).is_file() {
            return Err(Error::new(format!(
                "{} lacks {f}; the wheel's layout is not what xtask/src/provision.rs expects",
                display_name(&whl)
            )));
        }
    }
    #[cfg(unix)]
    for (_, to) in plan
        .iter()
        .filter(|(_, to)| to.ends_with(".so") || to.contains(".so."))
    {
        use std::os::unix::fs::PermissionsExt;
        let path = stage.join(to);
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755))
            .map_err(|e| Error::new(format!("could not chmod {}: {e}", path.display())))?;
    }
    util::write(&stage.join(".egtqc-provisioned"), wheel.fingerprint())?;

    if wheel.dest.exists() {
        std::fs::remove_dir_all(&wheel.dest).map_err(|e| {
            Error::new(format!(
                "could not remove the stale {}: {e}",
                wheel.dest.display()
            ))
        })?;
    }
    if let Some(parent) = wheel.dest.parent() {
        util::create_dir_all(parent)?;
    }
    std::fs::rename(&stage, &wheel.dest).map_err(|e| {
        Error::new(format!(
            "could not move {} to {}: {e}",
            stage.display(),
            wheel.dest.display()
        ))
    })
}

/// Python 3 with pip is what downloads the wheels.
fn check_pip() -> Result<()> {
    let ok = util::cmd("python3")
        .args(["-m", "pip", "--version"])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if ok {
        Ok(())
    } else {
        Err(Error::new(
            "provisioning MuJoCo and its model assets needs `python3` with pip on PATH (it \
             downloads wheels from PyPI with `python3 -m pip download`): install them (Debian/\
             Ubuntu: `apt-get install python3 python3-pip`), then retry with \
             `cargo xtask provision`",
        ))
    }
}

fn find_wheel(dir: &Path, requirement: &str) -> Result<PathBuf> {
    let entries = std::fs::read_dir(dir)
        .map_err(|e| Error::new(format!("could not read {}: {e}", dir.display())))?;
    let mut wheels: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "whl"))
        .collect();
    match wheels.len() {
        1 => Ok(wheels.remove(0)),
        n => Err(Error::new(format!(
            "pip download of `{requirement}` left {n} wheels in {} (expected one)",
            dir.display()
        ))),
    }
}

fn display_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

fn list_members(script: &Path, whl: &Path) -> Result<Vec<String>> {
    let out = util::run_stdout(util::cmd("python3").arg(script).arg(whl))?;
    Ok(out.lines().map(str::to_string).collect())
}

/// `python3 LIST_PY WHEEL`: prints the wheel's member names, one a line.
const LIST_PY: &str = "import sys, zipfile\n\
for name in zipfile.ZipFile(sys.argv[1]).namelist():\n    print(name)\n";

/// `python3 UNPACK_PY WHEEL PLAN`: PLAN has lines `member<TAB>absolute destination`.
const UNPACK_PY: &str = "import os, shutil, sys, zipfile\n\
with zipfile.ZipFile(sys.argv[1]) as z, open(sys.argv[2], encoding='utf-8') as plan:\n    \
for line in plan:\n        \
member, dest = line.rstrip('\\n').split('\\t')\n        \
os.makedirs(os.path.dirname(dest), exist_ok=True)\n        \
with z.open(member) as src, open(dest, 'wb') as out:\n            \
shutil.copyfileobj(src, out)\n";

fn symlink(target: &str, link: &Path) -> Result<()> {
    let _ = std::fs::remove_file(link);
    #[cfg(unix)]
    let made = std::os::unix::fs::symlink(target, link);
    #[cfg(not(unix))]
    let made = std::fs::copy(link.with_file_name(target), link).map(|_| ());
    made.map_err(|e| {
        Error::new(format!(
            "could not link {} -> {target}: {e}",
            link.display()
        ))
    })
}

// ---------------------------------------------------------- torch venv ---

/// `<root>/.cache/venvs/parity`: the reference environments of the parity tests and of
/// `bench env`.
pub fn parity_venv_dir() -> PathBuf {
    cache_dir().join("venvs").join("parity")
}

/// Creates [`parity_venv_dir`] with `tools/parity/requirements.txt` (dm_control 1.0.50 and
/// gymnasium-robotics 1.4.2 on mujoco 3.17.0, all dependencies pinned).
pub fn ensure_parity_venv() -> Result<PathBuf> {
    let req_path = util::root()
        .join("tools")
        .join("parity")
        .join("requirements.txt");
    let requirements = util::read_to_string(&req_path)?;
    ensure_venv(&parity_venv_dir(), &requirements)
}

/// Creates `.cache/venvs/learning` with `bench/learning/requirements.txt`: sb3-contrib's TQC
/// with stable-baselines3's `HerReplayBuffer` on Gymnasium-Robotics 1.4.2 and MuJoCo 3.17.0,
/// the reference of the learning-parity runs.
pub fn ensure_learning_venv() -> Result<PathBuf> {
    let path = util::root()
        .join("bench")
        .join("learning")
        .join("requirements.txt");
    let requirements = util::read_to_string(&path)?;
    ensure_venv(&cache_dir().join("venvs").join("learning"), &requirements)
}

/// Creates `.cache/venvs/torch` if missing and installs `bench/requirements.txt` into it.
pub fn ensure_torch_venv() -> Result<PathBuf> {
    let req_path = requirements_file();
    if !req_path.is_file() {
        return Err(Error::new(format!(
            "{} does not exist; it lists the Python packages the benchmark peers need \
             (torch, stable-baselines3, sb3-contrib, sbx-rl, jax, ...)",
            util::rel(&req_path)
        )));
    }
    let requirements = util::read_to_string(&req_path)?;
    ensure_venv(&torch_venv_dir(), &requirements)
}

/// Creates `.cache/venvs/rliable` with `tools/rliable_check/requirements.txt`: rliable 1.2.0,
/// which `cli/tests/report.rs` checks `egtqc report`'s statistics against.
pub fn ensure_rliable_venv() -> Result<PathBuf> {
    let req_path = util::root()
        .join("tools")
        .join("rliable_check")
        .join("requirements.txt");
    let requirements = util::read_to_string(&req_path)?;
    ensure_venv(&cache_dir().join("venvs").join("rliable"), &requirements)
}

/// Creates `.cache/venvs/onnx` with `tools/onnx_check/requirements.txt`: onnx 1.24.0 and
/// onnxruntime 1.32.0, which `onnx/tests/onnxruntime.rs` runs exported policies in.
pub fn ensure_onnx_venv() -> Result<PathBuf> {
    let req_path = util::root()
        .join("tools")
        .join("onnx_check")
        .join("requirements.txt");
    let requirements = util::read_to_string(&req_path)?;
    ensure_venv(&cache_dir().join("venvs").join("onnx"), &requirements)
}

/// Creates `.cache/venvs/bag` with `tools/bag_check/requirements.txt`: the Python bag readers
/// `bag/tests/bag_python.rs` checks our bags against.
pub fn ensure_bag_venv() -> Result<PathBuf> {
    let req_path = util::root()
        .join("tools")
        .join("bag_check")
        .join("requirements.txt");
    let requirements = util::read_to_string(&req_path)?;
    ensure_venv(&cache_dir().join("venvs").join("bag"), &requirements)
}

/// Creates the venv `dir` if missing and pip-installs `requirements` (requirements-file
/// text) into it, skipping pip when the stamp in the venv records the same text.
pub fn ensure_venv(dir: &Path, requirements: &str) -> Result<PathBuf> {
    ensure_cache_dir()?;
    let python = dir.join("bin").join("python");
    if !python.exists() {
        util::run(
            util::cmd("python3")
                .args(["-m", "venv"])
                .arg(dir)
                .env_remove("VIRTUAL_ENV"),
        )?;
    }
    let stamp = dir.join(".egtqc-requirements");
    if std::fs::read_to_string(&stamp).ok().as_deref() == Some(requirements) {
        println!("{}: requirements unchanged; skipping pip", util::rel(dir));
        return Ok(python);
    }
    let req_path = dir.join("requirements.txt");
    util::write(&req_path, requirements)?;
    util::run(
        util::cmd(&python)
            .args(["-m", "pip", "install", "--disable-pip-version-check", "-r"])
            .arg(&req_path),
    )?;
    util::write(&stamp, requirements)?;
    Ok(python)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_select_members() {
        let file = Pick::File {
            member: "mujoco/libmujoco.so.3.17.0",
            to: "lib/libmujoco.so.3.17.0",
        };
        assert_eq!(
            file.target("mujoco/libmujoco.so.3.17.0").as_deref(),
            Some("lib/libmujoco.so.3.17.0")
        );
        assert_eq!(file.target("mujoco/libmujoco.so"), None);

        let xml = Pick::Dir {
            prefix: "dm_control/suite/",
            recursive: false,
            suffix: ".xml",
            to: "suite/",
        };
        assert_eq!(
            xml.target("dm_control/suite/hopper.xml").as_deref(),
            Some("suite/hopper.xml")
        );
        assert_eq!(xml.target("dm_control/suite/hopper.py"), None);
        assert_eq!(xml.target("dm_control/suite/common/visual.xml"), None);
        assert_eq!(xml.target("dm_control/suite/"), None);

        let tree = Pick::Dir {
            prefix: "a/",
            recursive: true,
            suffix: "",
            to: "b/",
        };
        assert_eq!(tree.target("a/x/y.stl").as_deref(), Some("b/x/y.stl"));
        assert_eq!(tree.target("a/x/"), None);
        assert_eq!(tree.target("a/../evil"), None);
    }

    fn parse_args(args: &[&str]) -> Result<Parts> {
        parse(&args.iter().map(|a| a.to_string()).collect::<Vec<_>>())
    }

    #[test]
    fn flags_pick_the_parts() {
        assert_eq!(parse_args(&[]).unwrap(), Parts::Tests);
        assert_eq!(Parts::default(), Parts::Tests);
        assert_eq!(parse_args(&["--demo"]).unwrap(), Parts::Demo);
        assert_eq!(parse_args(&["--bench"]).unwrap(), Parts::Bench);
        assert!(parse_args(&["--demo", "--bench"]).is_err());
        assert!(parse_args(&["--demo=1"]).is_err());
        assert!(parse_args(&["--tests"]).is_err());
        assert_eq!(Parts::from(Options { bench: true }), Parts::Bench);
        assert_eq!(Parts::from(Options::default()), Parts::Tests);
        // Each part includes the ones before it.
        assert!(Parts::Demo < Parts::Tests && Parts::Tests < Parts::Bench);
    }

    #[test]
    fn layout() {
        assert!(mujoco_lib_dir().ends_with(".cache/mujoco/3.17.0/lib"));
        assert!(mujoco_wheel().fingerprint().starts_with("mujoco==3.17.0\n"));
        assert_eq!(stem("dm_control==1.0.50"), "dm_control-1.0.50");
        // The member names spell out the pinned versions; keep them in step.
        let dm = dm_control_wheel().fingerprint();
        assert!(dm.contains(&format!("dm_control-{DM_CONTROL_VERSION}.dist-info")));
        let gr = gymnasium_robotics_wheel().fingerprint();
        assert!(gr.contains(&format!(
            "gymnasium_robotics-{GYMNASIUM_ROBOTICS_VERSION}.dist-info"
        )));
        let mj = mujoco_wheel().fingerprint();
        assert!(mj.contains(&format!("libmujoco.so.{MUJOCO_VERSION}")));
    }
}
