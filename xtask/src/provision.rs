//! `cargo xtask provision [--bench]`: prepares the ignored cache `.cache/`.
//!
//! Each provisioning step is its own function so later steps (libmujoco,
//! model assets) slot in beside the existing ones.

use std::path::PathBuf;

use crate::util::{self, Arg, Args, Error, Result};

#[derive(Debug, Default, Clone, Copy)]
pub struct Options {
    /// Also provision what `cargo xtask bench` needs (the torch venv).
    pub bench: bool,
}

pub fn run_cli(args: &[String]) -> Result<()> {
    let mut opts = Options::default();
    let mut it = Args::new(args);
    while let Some(arg) = it.next_arg() {
        match arg {
            Arg::Flag("bench", v) => {
                util::no_value("bench", v)?;
                opts.bench = true;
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
    run(opts)
}

pub fn run(opts: Options) -> Result<()> {
    util::header("provision: cache directory");
    let cache = ensure_cache_dir()?;
    println!("cache: {}", util::rel(&cache));
    if opts.bench {
        util::header("provision: torch venv for benchmarks");
        let python = ensure_torch_venv()?;
        println!("python: {}", util::rel(&python));
    }
    Ok(())
}

/// `<root>/.cache`, ignored by git.
pub fn cache_dir() -> PathBuf {
    util::root().join(".cache")
}

/// `<root>/.cache/venvs/torch`.
pub fn torch_venv_dir() -> PathBuf {
    cache_dir().join("venvs").join("torch")
}

/// The venv's interpreter, used to run the SB3 benchmark scripts.
pub fn torch_python() -> PathBuf {
    torch_venv_dir().join("bin").join("python")
}

fn requirements_file() -> PathBuf {
    util::root().join("bench").join("requirements.txt")
}

/// Stamp holding the requirements content last installed successfully.
fn requirements_stamp() -> PathBuf {
    torch_venv_dir().join(".egtqc-requirements")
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

/// Creates `.cache/venvs/torch` if missing and installs `bench/requirements.txt`
/// into it, skipping pip when the stamp matches the current requirements.
pub fn ensure_torch_venv() -> Result<PathBuf> {
    let req_path = requirements_file();
    if !req_path.is_file() {
        return Err(Error::new(format!(
            "{} does not exist; it lists the Python packages the SB3 benchmark needs \
             (torch, stable-baselines3, sb3-contrib, ...)",
            util::rel(&req_path)
        )));
    }
    let requirements = util::read_to_string(&req_path)?;
    ensure_cache_dir()?;

    let venv = torch_venv_dir();
    let python = torch_python();
    if !python.exists() {
        util::run(
            util::cmd("python3")
                .args(["-m", "venv"])
                .arg(&venv)
                .env_remove("VIRTUAL_ENV"),
        )?;
    }

    let stamp = requirements_stamp();
    let installed = std::fs::read_to_string(&stamp).ok();
    if installed.as_deref() == Some(requirements.as_str()) {
        println!(
            "{} unchanged since the last install; skipping pip",
            util::rel(&req_path)
        );
        return Ok(python);
    }
    util::run(
        util::cmd(&python)
            .args(["-m", "pip", "install", "--disable-pip-version-check", "-r"])
            .arg(&req_path),
    )?;
    util::write(&stamp, &requirements)?;
    Ok(python)
}
