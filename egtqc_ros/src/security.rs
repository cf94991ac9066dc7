//! DDS Security the way ROS 2 (rcl + SROS2) configures it, from the environment.
//!
//! - `ROS_SECURITY_ENABLE=true` turns it on (`false`, empty or unset: off);
//! - `ROS_SECURITY_KEYSTORE` is the keystore folder (`egtqc security keystore create`, or
//!   `ros2 security create_keystore`);
//! - `ROS_SECURITY_ENCLAVE_OVERRIDE` names the enclave; without it the enclave is the
//!   node's fully qualified name (`/egtqc_policy`, `/sim_bridge`), so each node of a
//!   deployment gets its own identity and permissions without extra flags;
//! - `ROS_SECURITY_STRATEGY=Enforce` refuses to start when the enclave's files are missing;
//!   `Permissive` (the default, as in rcl) warns and runs unsecured.
//!
//! The enclave's files are `<keystore>/enclaves/<enclave>/{identity_ca.cert.pem, cert.pem,
//! key.pem, permissions_ca.cert.pem, governance.p7s, permissions.p7s}`, the names rmw
//! implementations look for, which RustDDS's `with_ros_default_names` uses too.
//!
//! Parsing and resolution are sans-IO ([`SecurityRequest::from_vars`],
//! [`SecurityRequest::resolve_with`]) so tests can cover every rule without touching the
//! process environment; [`from_env`] and [`resolve`] are the thin IO wrappers.
//!
//! Where rcl is lax this module is strict, because a silent fall-back to an unsecured
//! participant is the failure that matters: a `ROS_SECURITY_ENABLE` or
//! `ROS_SECURITY_STRATEGY` value other than the documented ones (`True`, `1`, `enforce`) is
//! an error here where rcl reads it as "off" or "permissive"; and a binary built without
//! the `security` feature refuses to start when security is asked for, in either strategy.

use std::path::{Path, PathBuf};

/// The files of an enclave folder, as rmw_dds_common names them.
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

/// The command that builds the node binaries with DDS Security.
pub const BUILD_HINT: &str = "cargo build --release -p egtqc_node -p sim_bridge -p egtqc_bag_dds \
     --features egtqc_node/security,sim_bridge/security,egtqc_bag_dds/security";

/// What goes wrong turning DDS Security on.
#[derive(Debug, thiserror::Error)]
pub enum SecurityError {
    /// `ROS_SECURITY_ENABLE` is neither `true` nor `false`.
    #[error(
        "ROS_SECURITY_ENABLE={value:?}: use `true` (or `false`/unset for no security); rcl would \
         silently read this value as \"off\""
    )]
    Enable {
        /// The variable's value.
        value: String,
    },
    /// `ROS_SECURITY_STRATEGY` is neither `Enforce` nor `Permissive`.
    #[error("ROS_SECURITY_STRATEGY={value:?}: use `Enforce` or `Permissive` (case matters)")]
    Strategy {
        /// The variable's value.
        value: String,
    },
    /// Security is on but no keystore is named.
    #[error("ROS_SECURITY_ENABLE=true needs ROS_SECURITY_KEYSTORE (a keystore folder)")]
    NoKeystore,
    /// The enclave name is not an absolute ROS namespace-like path.
    #[error("enclave `{name}`: {reason}")]
    Enclave {
        /// The name as given.
        name: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// `Enforce`, and the enclave lacks some of its files.
    #[error(
        "ROS_SECURITY_STRATEGY=Enforce: enclave `{enclave}` ({dir}) lacks {missing}; create it \
         with `egtqc security enclave create KEYSTORE {enclave}`"
    )]
    MissingFiles {
        /// The enclave's name.
        enclave: String,
        /// Its folder.
        dir: PathBuf,
        /// The missing file names, comma-separated.
        missing: String,
    },
    /// Security was asked for but this binary was built without it.
    #[error(
        "ROS_SECURITY_ENABLE=true, but this binary was built without DDS Security; rebuild \
         with it (`{hint}`) or unset ROS_SECURITY_ENABLE"
    )]
    NotBuilt {
        /// How to build with security.
        hint: &'static str,
    },
}

/// What to do when the enclave's files are missing (`ROS_SECURITY_STRATEGY`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Strategy {
    /// Refuse to start.
    Enforce,
    /// Warn and run without security (rcl's default).
    #[default]
    Permissive,
}

/// Security as the environment asks for it (only when `ROS_SECURITY_ENABLE=true`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SecurityRequest {
    /// `ROS_SECURITY_KEYSTORE`.
    pub keystore: PathBuf,
    /// `ROS_SECURITY_ENCLAVE_OVERRIDE`, when set and not empty.
    pub enclave_override: Option<String>,
    /// `ROS_SECURITY_STRATEGY`.
    pub strategy: Strategy,
}

/// How the participant will run, after the enclave's files were looked for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Resolved {
    /// No security asked for.
    Off,
    /// Secured with the files of this enclave.
    Enclave {
        /// The enclave's name, e.g. `/egtqc_policy`.
        name: String,
        /// `<keystore>/enclaves/<name>`.
        dir: PathBuf,
    },
    /// `Permissive` and files missing: unsecured, with a warning.
    Unsecured {
        /// Why, for the warning.
        warning: String,
    },
}

impl SecurityRequest {
    /// Reads the `ROS_SECURITY_*` variables through `var` (`None` when unset).
    ///
    /// # Errors
    /// [`SecurityError::Enable`], [`SecurityError::Strategy`] for values outside the
    /// documented ones, [`SecurityError::NoKeystore`] when security is on without a keystore.
    pub fn from_vars(
        var: impl Fn(&str) -> Option<String>,
    ) -> Result<Option<SecurityRequest>, SecurityError> {
        match var("ROS_SECURITY_ENABLE").as_deref().map(str::trim) {
            None | Some("" | "false") => return Ok(None),
            Some("true") => {}
            Some(other) => {
                return Err(SecurityError::Enable {
                    value: other.to_string(),
                })
            }
        }
        let strategy = match var("ROS_SECURITY_STRATEGY").as_deref().map(str::trim) {
            None | Some("") | Some("Permissive") => Strategy::Permissive,
            Some("Enforce") => Strategy::Enforce,
            Some(other) => {
                return Err(SecurityError::Strategy {
                    value: other.to_string(),
                })
            }
        };
        let keystore = var("ROS_SECURITY_KEYSTORE")
            .filter(|k| !k.trim().is_empty())
            .ok_or(SecurityError::NoKeystore)?;
        let enclave_override = var("ROS_SECURITY_ENCLAVE_OVERRIDE").filter(|e| !e.is_empty());
        Ok(Some(SecurityRequest {
            keystore: PathBuf::from(keystore),
            enclave_override,
            strategy,
        }))
    }

    /// The enclave this participant uses: the override, else `default_enclave`.
    pub fn enclave<'a>(&'a self, default_enclave: &'a str) -> &'a str {
        self.enclave_override.as_deref().unwrap_or(default_enclave)
    }

    /// Decides how to run, given which of the enclave's files are missing (`missing`, asked
    /// with the enclave's folder).
    ///
    /// # Errors
    /// A bad enclave name; [`SecurityError::MissingFiles`] under `Enforce`.
    pub fn resolve_with(
        &self,
        default_enclave: &str,
        missing: impl FnOnce(&Path) -> Vec<&'static str>,
    ) -> Result<Resolved, SecurityError> {
        let name = self.enclave(default_enclave);
        let dir = enclave_dir(&self.keystore, name)?;
        let missing = missing(&dir);
        if missing.is_empty() {
            return Ok(Resolved::Enclave {
                name: name.to_string(),
                dir,
            });
        }
        let missing = missing.join(", ");
        match self.strategy {
            Strategy::Enforce => Err(SecurityError::MissingFiles {
                enclave: name.to_string(),
                dir,
                missing,
            }),
            Strategy::Permissive => Ok(Resolved::Unsecured {
                warning: format!(
                    "ROS_SECURITY_STRATEGY=Permissive: enclave `{name}` ({}) lacks {missing}; \
                     running WITHOUT DDS Security (set ROS_SECURITY_STRATEGY=Enforce to refuse)",
                    dir.display()
                ),
            }),
        }
    }
}

/// `ROS_SECURITY_*` from the process environment.
///
/// # Errors
/// As [`SecurityRequest::from_vars`].
pub fn from_env() -> Result<Option<SecurityRequest>, SecurityError> {
    SecurityRequest::from_vars(|k| std::env::var(k).ok())
}

/// The environment's request resolved against the file system for a participant whose
/// enclave defaults to `default_enclave`.
///
/// # Errors
/// As [`SecurityRequest::from_vars`] and [`SecurityRequest::resolve_with`].
pub fn resolve(default_enclave: &str) -> Result<Resolved, SecurityError> {
    match from_env()? {
        None => Ok(Resolved::Off),
        Some(request) => request.resolve_with(default_enclave, missing_files),
    }
}

/// Which of [`ENCLAVE_FILES`] are not readable files in `dir` (symbolic links followed, as
/// sros2 makes the CA certificates and the governance links).
pub fn missing_files(dir: &Path) -> Vec<&'static str> {
    ENCLAVE_FILES
        .into_iter()
        .filter(|f| !dir.join(f).is_file())
        .collect()
}

/// Checks `name` the way sros2 checks enclave names (a ROS namespace: absolute,
/// `/`-separated tokens of letters, digits and `_`, none starting with a digit) and returns
/// it relative to `enclaves/` (empty for the root enclave `/`).
///
/// # Errors
/// [`SecurityError::Enclave`] saying what is wrong.
pub fn enclave_relative_path(name: &str) -> Result<PathBuf, SecurityError> {
    let bad = |reason| SecurityError::Enclave {
        name: name.to_string(),
        reason,
    };
    let rest = name
        .strip_prefix('/')
        .ok_or_else(|| bad("must be absolute (start with `/`)"))?;
    if rest.is_empty() {
        return Ok(PathBuf::new());
    }
    let mut path = PathBuf::new();
    for token in rest.split('/') {
        if token.is_empty() {
            return Err(bad("has an empty segment (`//` or a trailing `/`)"));
        }
        if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(bad("may only contain letters, digits, `_` and `/`"));
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(bad("has a segment starting with a digit"));
        }
        path.push(token);
    }
    Ok(path)
}

/// `<keystore>/enclaves/<name>`.
///
/// # Errors
/// A bad enclave name ([`enclave_relative_path`]).
pub fn enclave_dir(keystore: &Path, name: &str) -> Result<PathBuf, SecurityError> {
    Ok(keystore.join("enclaves").join(enclave_relative_path(name)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            pairs
                .iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn off_unless_enable_is_true() {
        assert_eq!(SecurityRequest::from_vars(vars(&[])).unwrap(), None);
        for v in ["", "false"] {
            let env = [("ROS_SECURITY_ENABLE", v), ("ROS_SECURITY_KEYSTORE", "/k")];
            assert_eq!(SecurityRequest::from_vars(vars(&env)).unwrap(), None);
        }
        for v in ["True", "1", "yes"] {
            let env = [("ROS_SECURITY_ENABLE", v), ("ROS_SECURITY_KEYSTORE", "/k")];
            let e = SecurityRequest::from_vars(vars(&env)).unwrap_err();
            assert!(matches!(e, SecurityError::Enable { .. }), "{v}: {e}");
        }
    }

    #[test]
    fn request_reads_keystore_override_and_strategy() {
        let env = [
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_KEYSTORE", "/ks"),
        ];
        let r = SecurityRequest::from_vars(vars(&env)).unwrap().unwrap();
        assert_eq!(r.keystore, PathBuf::from("/ks"));
        assert_eq!(r.strategy, Strategy::Permissive);
        assert_eq!(r.enclave("/egtqc_policy"), "/egtqc_policy");

        let env = [
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_KEYSTORE", "/ks"),
            ("ROS_SECURITY_STRATEGY", "Enforce"),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/robot/arm"),
        ];
        let r = SecurityRequest::from_vars(vars(&env)).unwrap().unwrap();
        assert_eq!(r.strategy, Strategy::Enforce);
        assert_eq!(r.enclave("/egtqc_policy"), "/robot/arm");

        let env = [("ROS_SECURITY_ENABLE", "true")];
        assert!(matches!(
            SecurityRequest::from_vars(vars(&env)),
            Err(SecurityError::NoKeystore)
        ));
        let env = [
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_KEYSTORE", "/ks"),
            ("ROS_SECURITY_STRATEGY", "enforce"),
        ];
        assert!(matches!(
            SecurityRequest::from_vars(vars(&env)),
            Err(SecurityError::Strategy { .. })
        ));
    }

    #[test]
    fn enclave_names_follow_sros2() {
        assert_eq!(enclave_relative_path("/").unwrap(), PathBuf::new());
        assert_eq!(
            enclave_relative_path("/robot/arm_1").unwrap(),
            PathBuf::from("robot/arm_1")
        );
        for bad in ["egtqc", "/a//b", "/a/", "/../x", "/a b", "/1a", "/a/./b"] {
            assert!(enclave_relative_path(bad).is_err(), "{bad}");
        }
        assert_eq!(
            enclave_dir(Path::new("/ks"), "/egtqc_policy").unwrap(),
            PathBuf::from("/ks/enclaves/egtqc_policy")
        );
    }

    #[test]
    fn missing_files_enforce_fails_permissive_warns() {
        let mut r = SecurityRequest {
            keystore: PathBuf::from("/ks"),
            enclave_override: None,
            strategy: Strategy::Enforce,
        };
        let none = |_: &Path| Vec::new();
        assert_eq!(
            r.resolve_with("/sim_bridge", none).unwrap(),
            Resolved::Enclave {
                name: "/sim_bridge".into(),
                dir: PathBuf::from("/ks/enclaves/sim_bridge")
            }
        );
        let some = |_: &Path| vec!["key.pem", "permissions.p7s"];
        let e = r.resolve_with("/sim_bridge", some).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("key.pem, permissions.p7s"), "{msg}");
        assert!(msg.contains("/ks/enclaves/sim_bridge"), "{msg}");
        r.strategy = Strategy::Permissive;
        match r.resolve_with("/sim_bridge", some).unwrap() {
            Resolved::Unsecured { warning } => assert!(warning.contains("WITHOUT"), "{warning}"),
            other => panic!("{other:?}"),
        }
        assert!(r.resolve_with("bad name", none).is_err());
    }

    #[test]
    fn missing_files_reads_the_folder() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(missing_files(dir.path()), ENCLAVE_FILES.to_vec());
        for f in ENCLAVE_FILES {
            std::fs::write(dir.path().join(f), "x").unwrap();
        }
        assert!(missing_files(dir.path()).is_empty());
    }
}
