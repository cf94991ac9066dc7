//! `egtqc security`: SROS2-layout DDS Security keystores and enclaves (crate
//! `egtqc_security`), for nodes started with `ROS_SECURITY_ENABLE=true`.
//!
//! Behind the `security` feature, like the nodes' DDS Security: it links OpenSSL, which a
//! plain build (and the demo's) does without. Without the feature the commands still parse
//! and say how to get them, so a user never wonders whether they ran.

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;

/// `egtqc security …`.
#[derive(Subcommand)]
pub enum SecurityCommand {
    /// Keystores: one CA (identity and permissions) and the signed governance document.
    #[command(subcommand)]
    Keystore(KeystoreCommand),
    /// Enclaves: one identity (key, certificate) and signed permissions per node.
    #[command(subcommand)]
    Enclave(EnclaveCommand),
}

/// `egtqc security keystore …`.
#[derive(Subcommand)]
pub enum KeystoreCommand {
    /// Make a keystore in DIR (new or empty): CA, governance.xml and governance.p7s.
    Create {
        /// The keystore folder (what ROS_SECURITY_KEYSTORE names).
        dir: PathBuf,
    },
}

/// `egtqc security enclave …`.
#[derive(Subcommand)]
pub enum EnclaveCommand {
    /// Make enclave ENCLAVE (e.g. /egtqc_policy, a node's fully qualified name) in KEYSTORE:
    /// key, certificate and permissions signed by the keystore's CA. By default it may
    /// publish and subscribe every ROS topic, service and action on every domain.
    Create {
        /// The keystore folder.
        keystore: PathBuf,
        /// The enclave's name: an absolute path like /egtqc_policy or /robot/arm.
        enclave: String,
        /// Only publish DDS topics matching PATTERN (repeatable; ROS names mangled:
        /// rt/NAME for topics, rq/NAMERequest and rr/NAMEReply for services, and
        /// ros_discovery_info). Default: rt/*, rq/*, rr/*, ros_discovery_info.
        #[arg(long = "allow-publish", value_name = "PATTERN")]
        publish: Vec<String>,
        /// Only subscribe DDS topics matching PATTERN (repeatable, as --allow-publish).
        #[arg(long = "allow-subscribe", value_name = "PATTERN")]
        subscribe: Vec<String>,
    },
}

/// Runs an `egtqc security` command.
pub fn run(cmd: SecurityCommand) -> Result<()> {
    imp::run(cmd)
}

#[cfg(feature = "security")]
mod imp {
    use anyhow::{Context, Result};
    use egtqc_security::{create_enclave, create_keystore, Permissions};

    use super::{EnclaveCommand, KeystoreCommand, SecurityCommand};

    pub fn run(cmd: SecurityCommand) -> Result<()> {
        match cmd {
            SecurityCommand::Keystore(KeystoreCommand::Create { dir }) => {
                create_keystore(&dir)
                    .with_context(|| format!("creating keystore {}", dir.display()))?;
                println!("created keystore {}", dir.display());
            }
            SecurityCommand::Enclave(EnclaveCommand::Create {
                keystore,
                enclave,
                publish,
                subscribe,
            }) => {
                let permissions = Permissions::restricted(publish, subscribe);
                let dir = create_enclave(&keystore, &enclave, &permissions).with_context(|| {
                    format!("creating enclave {enclave} in {}", keystore.display())
                })?;
                println!("created enclave {enclave} in {}", dir.display());
            }
        }
        Ok(())
    }
}

#[cfg(not(feature = "security"))]
mod imp {
    use anyhow::{bail, Result};

    use super::SecurityCommand;

    pub fn run(_cmd: SecurityCommand) -> Result<()> {
        bail!(
            "this egtqc was built without DDS Security; rebuild it with \
             `cargo build --release -p egtqc_cli --features security`"
        )
    }
}
