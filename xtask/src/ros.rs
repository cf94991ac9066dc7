//! The ROS 2 peer of the interop tests (part of the default `cargo xtask provision`):
//!
//! - `.cache/venvs/ros`: rclpy and the ROS 2 Kilted wheels from PyPI, pinned in
//!   `tools/ros_peer/requirements.txt`.
//! - `.cache/ros/egtqc_msgs`: the install prefix of the `msgs/` interface package, built with
//!   the real rosidl generators of that venv (cmake + Ninja, build tree in
//!   `.cache/ros/build/egtqc_msgs`), so rclpy can import `egtqc_msgs.msg` / `egtqc_msgs.srv`.
//!
//! The build is stamped with the text of every input it reads (the interface files and the
//! requirements), so a re-run is instant and any edit to `msgs/` rebuilds it.
//! `tools/ros_peer/README.md` describes the environment rclpy needs to use both.

use std::path::{Path, PathBuf};

use crate::provision::{cache_dir, ensure_venv};
use crate::util::{self, Error, Result};

/// `<root>/.cache/venvs/ros`.
pub fn venv_dir() -> PathBuf {
    cache_dir().join("venvs").join("ros")
}

/// `<root>/.cache/ros/egtqc_msgs`: the interface package's install prefix.
pub fn install_dir() -> PathBuf {
    cache_dir().join("ros").join("egtqc_msgs")
}

fn build_dir() -> PathBuf {
    cache_dir().join("ros").join("build").join("egtqc_msgs")
}

fn requirements_file() -> PathBuf {
    util::root()
        .join("tools")
        .join("ros_peer")
        .join("requirements.txt")
}

fn msgs_dir() -> PathBuf {
    util::root().join("msgs")
}

fn stamp_file() -> PathBuf {
    install_dir().join(".egtqc-provisioned")
}

/// Creates the venv and builds the interface package into it, unless both are current.
pub fn ensure() -> Result<()> {
    let req_path = requirements_file();
    let requirements = util::read_to_string(&req_path)?;
    let python = ensure_venv(&venv_dir(), &requirements)?;
    println!("python: {}", util::rel(&python));

    let fingerprint = fingerprint(&requirements)?;
    if std::fs::read_to_string(stamp_file()).ok().as_deref() == Some(fingerprint.as_str())
        && python_package_dir(&install_dir()).is_some()
    {
        println!(
            "egtqc_msgs: interfaces unchanged; already built in {}",
            util::rel(&install_dir())
        );
        return Ok(());
    }
    build_interfaces(&python)?;
    util::write(&stamp_file(), fingerprint)?;
    println!("egtqc_msgs: installed in {}", util::rel(&install_dir()));
    Ok(())
}

/// Every input of the interface build, by name and content: the stamp must change whenever
/// the generated code could.
fn fingerprint(requirements: &str) -> Result<String> {
    let msgs = msgs_dir();
    let mut files = vec![msgs.join("package.xml"), msgs.join("CMakeLists.txt")];
    for (sub, ext) in [("msg", "msg"), ("srv", "srv")] {
        files.extend(list_files(&msgs.join(sub), ext)?);
    }
    let mut text = format!("requirements\n{requirements}\n");
    for f in files {
        text.push_str(&format!(
            "== {}\n{}\n",
            util::rel(&f),
            util::read_to_string(&f)?
        ));
    }
    Ok(text)
}

/// The files in `dir` ending in `.ext`, sorted.
fn list_files(dir: &Path, ext: &str) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir)
        .map_err(|e| Error::new(format!("could not read {}: {e}", dir.display())))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == ext))
        .collect();
    files.sort();
    Ok(files)
}

/// `<prefix>/lib/python3.X/site-packages/egtqc_msgs`, where the build put the Python package.
fn python_package_dir(prefix: &Path) -> Option<PathBuf> {
    let lib = std::fs::read_dir(prefix.join("lib")).ok()?;
    lib.filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("python3"))
        })
        .map(|p| p.join("site-packages").join("egtqc_msgs"))
        .find(|p| p.join("msg").is_dir() && p.join("srv").is_dir())
}

fn build_interfaces(python: &Path) -> Result<()> {
    util::header("provision: egtqc_msgs interfaces (rosidl generators, cmake + Ninja)");
    check_compilers()?;
    let venv = venv_dir();
    let bin = venv.join("bin");
    let (py_include, numpy_include) = python_includes(python)?;
    let patched = patch_python_exports(&venv, &py_include, &numpy_include)?;
    println!(
        "rewrote the Python/numpy include paths of {patched} rosidl_generator_py export file(s)"
    );

    let (build, install) = (build_dir(), install_dir());
    for dir in [&build, &install] {
        if dir.exists() {
            std::fs::remove_dir_all(dir).map_err(|e| {
                Error::new(format!("could not remove the stale {}: {e}", dir.display()))
            })?;
        }
    }
    // The generators are venv Python scripts and the cmake/ninja wheels live in the venv's bin.
    let path = match std::env::var_os("PATH") {
        Some(p) => {
            let mut parts = vec![bin.clone()];
            parts.extend(std::env::split_paths(&p));
            std::env::join_paths(parts).map_err(|e| Error::new(format!("bad PATH: {e}")))?
        }
        None => bin.clone().into_os_string(),
    };
    let cmake = bin.join("cmake");
    let ros_env = |c: &mut std::process::Command| {
        c.env("PATH", &path)
            .env("AMENT_PREFIX_PATH", &venv)
            .env_remove("CMAKE_PREFIX_PATH")
            .env_remove("PYTHONPATH");
    };

    let mut configure = util::cmd(&cmake);
    ros_env(&mut configure);
    configure
        .arg("-S")
        .arg(msgs_dir())
        .arg("-B")
        .arg(&build)
        .args([
            "-G",
            "Ninja",
            "-DCMAKE_BUILD_TYPE=Release",
            "-DBUILD_TESTING=OFF",
        ])
        .arg(define("CMAKE_MAKE_PROGRAM", &bin.join("ninja")))
        .arg(define("CMAKE_PREFIX_PATH", &venv))
        .arg(define("CMAKE_INSTALL_PREFIX", &install))
        .arg(define("Python3_EXECUTABLE", python));
    util::run(&mut configure).map_err(|e| with_hint(e, "configuring"))?;

    let jobs = std::thread::available_parallelism().map_or(2, |n| n.get());
    let mut compile = util::cmd(&cmake);
    ros_env(&mut compile);
    compile
        .arg("--build")
        .arg(&build)
        .args(["--parallel", &jobs.to_string()]);
    util::run(&mut compile).map_err(|e| with_hint(e, "building"))?;

    let mut inst = util::cmd(&cmake);
    ros_env(&mut inst);
    inst.arg("--install").arg(&build);
    util::run(&mut inst).map_err(|e| with_hint(e, "installing"))?;

    if python_package_dir(&install).is_none() {
        return Err(Error::new(format!(
            "the egtqc_msgs build left no Python package under {}/lib/python3*/site-packages",
            util::rel(&install)
        )));
    }
    Ok(())
}

fn define(name: &str, value: &Path) -> String {
    format!("-D{name}={}", value.display())
}

fn with_hint(e: Error, what: &str) -> Error {
    Error::new(format!(
        "{}\n{what} the egtqc_msgs interface package failed (see the output above); the \
         build tree is {}",
        e.msg,
        util::rel(&build_dir())
    ))
}

/// The generated C needs a C and a C++ compiler (typesupport libraries, Python extension).
fn check_compilers() -> Result<()> {
    for cc in ["cc", "c++"] {
        let ok = std::process::Command::new(cc)
            .arg("--version")
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            return Err(Error::new(format!(
                "building the egtqc_msgs interfaces needs a C and C++ compiler (`{cc}` is \
                 missing): install them (Debian/Ubuntu: `apt-get install build-essential`), \
                 then retry with `cargo xtask provision`"
            )));
        }
    }
    Ok(())
}

/// The venv interpreter's C include folder and numpy's, which the Python typesupport
/// extension compiles against.
fn python_includes(python: &Path) -> Result<(String, String)> {
    let out = util::run_stdout(util::cmd(python).args([
        "-c",
        "import sysconfig, numpy; print(sysconfig.get_paths()['include']); \
         print(numpy.get_include())",
    ]))?;
    let mut lines = out.lines().map(str::trim).filter(|l| !l.is_empty());
    match (lines.next(), lines.next()) {
        (Some(py), Some(np)) => Ok((py.to_string(), np.to_string())),
        _ => Err(Error::new(format!(
            "could not read the Python and numpy include folders from `{}` (got {out:?})",
            python.display()
        ))),
    }
}

/// The wheels' `share/*/cmake/export_*__rosidl_generator_pyExport.cmake` name the Python and
/// numpy include folders of the machine that built them (`/opt/python/cp311-cp311/...`);
/// cmake rejects imported targets whose include folders do not exist, so every such entry is
/// pointed at the local folders. Returns how many files changed (0 on a re-run).
fn patch_python_exports(venv: &Path, py_include: &str, numpy_include: &str) -> Result<usize> {
    let share = venv.join("share");
    let packages = std::fs::read_dir(&share)
        .map_err(|e| Error::new(format!("could not read {}: {e}", share.display())))?;
    let mut changed = 0;
    for pkg in packages.filter_map(|e| e.ok().map(|e| e.path())) {
        let Ok(files) = std::fs::read_dir(pkg.join("cmake")) else {
            continue;
        };
        for file in files.filter_map(|e| e.ok().map(|e| e.path())) {
            let is_export = file.file_name().is_some_and(|n| {
                let n = n.to_string_lossy();
                n.starts_with("export_") && n.ends_with("__rosidl_generator_pyExport.cmake")
            });
            if !is_export {
                continue;
            }
            let text = util::read_to_string(&file)?;
            let patched = rewrite_includes(&text, py_include, numpy_include);
            if patched != text {
                util::write(&file, patched)?;
                changed += 1;
            }
        }
    }
    Ok(changed)
}

/// Rewrites the `INTERFACE_INCLUDE_DIRECTORIES "a;b"` entries that do not exist here and
/// look like a Python or numpy include folder.
fn rewrite_includes(text: &str, py_include: &str, numpy_include: &str) -> String {
    const KEY: &str = "INTERFACE_INCLUDE_DIRECTORIES \"";
    let mut out = String::with_capacity(text.len());
    for line in text.split_inclusive('\n') {
        let Some(start) = line.find(KEY).map(|i| i + KEY.len()) else {
            out.push_str(line);
            continue;
        };
        let Some(len) = line[start..].find('"') else {
            out.push_str(line);
            continue;
        };
        let entries: Vec<&str> = line[start..start + len]
            .split(';')
            .map(|entry| {
                let foreign = !entry.contains("${") && !Path::new(entry).exists();
                if foreign
                    && (entry.ends_with("numpy/_core/include")
                        || entry.ends_with("numpy/core/include"))
                {
                    numpy_include
                } else if foreign && entry.contains("/include/python3") {
                    py_include
                } else {
                    entry
                }
            })
            .collect();
        out.push_str(&line[..start]);
        out.push_str(&entries.join(";"));
        out.push_str(&line[start + len..]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rewrites_foreign_python_and_numpy_includes_only() {
        let text = "set_target_properties(x PROPERTIES\n  INTERFACE_INCLUDE_DIRECTORIES \
                    \"/opt/python/cp311-cp311/include/python3.11;/opt/python/cp311-cp311/lib/\
                    python3.11/site-packages/numpy/_core/include;${_IMPORT_PREFIX}/include\"\n)\n";
        let out = rewrite_includes(text, "/py/include", "/np/include");
        assert_eq!(
            out,
            "set_target_properties(x PROPERTIES\n  INTERFACE_INCLUDE_DIRECTORIES \
             \"/py/include;/np/include;${_IMPORT_PREFIX}/include\"\n)\n"
        );
        // Idempotent: a second pass changes nothing.
        assert_eq!(rewrite_includes(&out, "/py/include", "/np/include"), out);
    }

    #[test]
    fn layout() {
        assert!(venv_dir().ends_with(".cache/venvs/ros"));
        assert!(install_dir().ends_with(".cache/ros/egtqc_msgs"));
        let fp = fingerprint("x==1\n").expect("msgs/ is readable");
        assert!(fp.contains("msgs/msg/Observation.msg"));
        assert!(fp.contains("msgs/srv/GetAction.srv"));
        assert!(fp.contains("float64[] observation"));
    }
}
