//! Shared helpers: error type, workspace paths, running commands.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// An error that ends the xtask with a message and an exit code.
#[derive(Debug)]
pub struct Error {
    pub msg: String,
    pub code: u8,
    pub show_usage: bool,
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn new(msg: impl Into<String>) -> Self {
        Error {
            msg: msg.into(),
            code: 1,
            show_usage: false,
        }
    }

    /// A command-line mistake: prints the usage text too, exit code 2.
    pub fn usage(msg: impl Into<String>) -> Self {
        Error {
            msg: msg.into(),
            code: 2,
            show_usage: true,
        }
    }
}

/// The workspace root: the parent of this crate's manifest directory.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives one level below the workspace root")
        .to_path_buf()
}

/// Cargo's target directory (honours `CARGO_TARGET_DIR`, else `<root>/target`).
pub fn target_dir() -> PathBuf {
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(dir) if !dir.is_empty() => {
            let dir = PathBuf::from(dir);
            if dir.is_absolute() {
                dir
            } else {
                root().join(dir)
            }
        }
        _ => root().join("target"),
    }
}

/// The cargo that invoked us (so `cargo +toolchain xtask` stays consistent).
pub fn cargo() -> Command {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    cmd(cargo)
}

/// A command that runs in the workspace root and inherits the environment
/// (including `ROS_DOMAIN_ID`, which is passed through untouched).
pub fn cmd(program: impl AsRef<std::ffi::OsStr>) -> Command {
    let mut c = Command::new(program);
    c.current_dir(root());
    c
}

/// Prints a step header.
pub fn header(text: &str) {
    println!("==> {text}");
}

/// `12.3 s` below a minute, else `4 min 05 s` (the format `egtqc demo` prints too).
pub fn format_duration(seconds: f64) -> String {
    if seconds < 59.95 {
        format!("{seconds:.1} s")
    } else {
        let whole = seconds.round() as u64;
        format!("{} min {:02} s", whole / 60, whole % 60)
    }
}

/// Runs `f` as phase `n` of `count`, `name`, between the headers `=== demo N/M NAME: what`
/// and `=== demo N/M NAME: done in DURATION` (the format of `egtqc demo`'s own phases);
/// returns the seconds it took.
pub fn phase(
    n: usize,
    count: usize,
    name: &str,
    what: &str,
    f: impl FnOnce() -> Result<()>,
) -> Result<f64> {
    println!("\n=== demo {n}/{count} {name}: {what}");
    let start = std::time::Instant::now();
    f()?;
    let seconds = start.elapsed().as_secs_f64();
    println!(
        "=== demo {n}/{count} {name}: done in {}",
        format_duration(seconds)
    );
    Ok(seconds)
}

/// Renders a command line for messages, quoting arguments where needed.
pub fn display(c: &Command) -> String {
    let mut s = quote(&c.get_program().to_string_lossy());
    for arg in c.get_args() {
        s.push(' ');
        s.push_str(&quote(&arg.to_string_lossy()));
    }
    s
}

fn quote(arg: &str) -> String {
    let plain = !arg.is_empty()
        && arg
            .chars()
            .all(|ch| ch.is_ascii_alphanumeric() || "-_./=:+,@%".contains(ch));
    if plain {
        arg.to_string()
    } else {
        format!("'{}'", arg.replace('\'', r"'\''"))
    }
}

fn spawn_error(c: &Command, e: std::io::Error) -> Error {
    let mut msg = format!("could not start `{}`: {e}", display(c));
    if e.kind() == std::io::ErrorKind::NotFound {
        let _ = write!(
            msg,
            " (is `{}` installed and on PATH?)",
            c.get_program().to_string_lossy()
        );
    }
    Error::new(msg)
}

fn status_error(c: &Command, status: std::process::ExitStatus) -> Error {
    let code = status
        .code()
        .map(|code| u8::try_from(code).ok().filter(|&c| c != 0).unwrap_or(1))
        .unwrap_or(1);
    let how = match status.code() {
        Some(code) => format!("exit status {code}"),
        None => format!("{status}"),
    };
    Error {
        msg: format!("command failed ({how}): {}", display(c)),
        code,
        show_usage: false,
    }
}

/// Runs a command with inherited stdio; fails (propagating its exit code) unless it succeeds.
pub fn run(c: &mut Command) -> Result<()> {
    println!("$ {}", display(c));
    let status = c.status().map_err(|e| spawn_error(c, e))?;
    if status.success() {
        Ok(())
    } else {
        Err(status_error(c, status))
    }
}

/// Runs a command, capturing stdout (stderr is shown live); fails unless it succeeds.
pub fn run_stdout(c: &mut Command) -> Result<String> {
    println!("$ {}", display(c));
    let out = c
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .output()
        .map_err(|e| spawn_error(c, e))?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    if out.status.success() {
        Ok(stdout)
    } else {
        if !stdout.trim().is_empty() {
            eprintln!("{}", stdout.trim_end());
        }
        Err(status_error(c, out.status))
    }
}

pub fn read_to_string(path: &Path) -> Result<String> {
    std::fs::read_to_string(path)
        .map_err(|e| Error::new(format!("could not read {}: {e}", path.display())))
}

pub fn write(path: &Path, contents: impl AsRef<[u8]>) -> Result<()> {
    if let Some(parent) = path.parent() {
        create_dir_all(parent)?;
    }
    std::fs::write(path, contents)
        .map_err(|e| Error::new(format!("could not write {}: {e}", path.display())))
}

pub fn create_dir_all(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path)
        .map_err(|e| Error::new(format!("could not create {}: {e}", path.display())))
}

/// Path relative to the workspace root when possible, for messages.
pub fn rel(path: &Path) -> String {
    let root = root();
    path.strip_prefix(&root)
        .unwrap_or(path)
        .display()
        .to_string()
}

/// Parses `--flag VALUE` / `--flag=VALUE` style options by hand.
pub struct Args<'a> {
    args: std::slice::Iter<'a, String>,
}

pub enum Arg<'a> {
    /// `--name` with an optional inline `=value`.
    Flag(&'a str, Option<&'a str>),
    Positional(&'a str),
}

impl<'a> Args<'a> {
    pub fn new(args: &'a [String]) -> Self {
        Args { args: args.iter() }
    }

    pub fn next_arg(&mut self) -> Option<Arg<'a>> {
        let a = self.args.next()?;
        Some(match a.strip_prefix("--") {
            Some(flag) => match flag.split_once('=') {
                Some((name, value)) => Arg::Flag(name, Some(value)),
                None => Arg::Flag(flag, None),
            },
            None => Arg::Positional(a.as_str()),
        })
    }
}

pub fn no_value(name: &str, inline: Option<&str>) -> Result<()> {
    match inline {
        Some(_) => Err(Error::usage(format!("--{name} takes no value"))),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_well() {
        assert_eq!(format_duration(0.04), "0.0 s");
        assert_eq!(format_duration(41.26), "41.3 s");
        assert_eq!(format_duration(59.96), "1 min 00 s");
        assert_eq!(format_duration(926.4), "15 min 26 s");
    }
}
