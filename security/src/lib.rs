//! DDS Security keystores in SROS2's layout, so `ROS_SECURITY_KEYSTORE` can point at one this
//! crate made or one `ros2 security create_keystore` made, interchangeably:
//!
//! ```text
//! keystore/public/{ca.cert.pem, identity_ca.cert.pem → ca.cert.pem, permissions_ca.cert.pem → ca.cert.pem}
//! keystore/private/{ca.key.pem, identity_ca.key.pem → ca.key.pem, permissions_ca.key.pem → ca.key.pem}
//! keystore/enclaves/{governance.xml, governance.p7s}
//! keystore/enclaves/<enclave>/{cert.pem, key.pem, permissions.xml, permissions.p7s,
//!                              identity_ca.cert.pem, permissions_ca.cert.pem, governance.p7s (links)}
//! ```
//!
//! One self-signed CA (EC prime256v1, as DDS Security 9.3.1 and sros2 use) is both the
//! identity CA (it signs each enclave's `cert.pem`, subject `CN=<enclave>`) and the
//! permissions CA (it signs `governance.xml` and each `permissions.xml` as detached, text
//! S/MIME, what `openssl smime -sign -text` writes and the DDS Security plugins read).
//! The governance document is sros2's default with one workaround for RustDDS 0.15.1 on
//! service topics ([`governance_xml`]); the permissions are sros2's wildcard policy unless
//! narrowed ([`Permissions`], [`permissions_xml`]).
//!
//! Why the `openssl` crate and not the `openssl` command: it is the binding RustDDS's
//! `security` feature already links (system libssl 3), so the node binaries gain no crypto
//! code from it and the same library that signs here verifies at run time; keys never pass
//! through temporary files or command lines; and failures arrive as typed errors rather
//! than as a child's stderr, with no dependence on which `openssl` is first on `PATH`.
//!
//! The enclave-name rules and file names come from [`egtqc_ros::security`], the side that
//! reads keystores, so writer and reader cannot drift apart.

use std::fs::{self, OpenOptions};
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use egtqc_ros::security::{enclave_relative_path, SecurityError};
use openssl::asn1::Asn1Time;
use openssl::bn::{BigNum, MsbOption};
use openssl::ec::{EcGroup, EcKey};
use openssl::error::ErrorStack;
use openssl::hash::MessageDigest;
use openssl::nid::Nid;
use openssl::pkcs7::{Pkcs7, Pkcs7Flags};
use openssl::pkey::{PKey, Private};
use openssl::stack::Stack;
use openssl::x509::extension::BasicConstraints;
use openssl::x509::{X509Name, X509};

/// The CA's subject common name (sros2 uses `sros2CA`; the name carries no meaning).
const CA_COMMON_NAME: &str = "egtqcCA";
/// Certificates start a day in the past (sros2 does so that peers with a clock a little
/// behind, and Connext, do not see them as not yet valid) and last ten years.
const BACKDATE_S: i64 = 24 * 3600;
const LIFETIME_S: i64 = 3650 * 24 * 3600;
/// Every ROS domain id: governance and permissions do not pin the keystore to one
/// `ROS_DOMAIN_ID` (sros2 writes the one set at creation time).
const DOMAINS: &str = "<id_range><min>0</min><max>232</max></id_range>";

/// The ROS 2 topic families on DDS (sros2's wildcard policy `/*` for topics, services and
/// actions): `rt/` topics, `rq/…Request` and `rr/…Reply` service topics, and the
/// `ros_discovery_info` graph topic every rmw node writes and reads.
pub const ROS_TOPIC_PATTERNS: [&str; 4] = ["rt/*", "rq/*", "rr/*", "ros_discovery_info"];

/// What can go wrong making a keystore or an enclave.
#[derive(Debug, thiserror::Error)]
pub enum KeystoreError {
    /// `create_keystore` on a keystore.
    #[error("{} is already a keystore; use it, or pick another folder", .dir.display())]
    Exists {
        /// The folder.
        dir: PathBuf,
    },
    /// `create_keystore` on a folder with other things in it.
    #[error("{} exists and is not empty (and not a keystore): pick an empty or new folder", .dir.display())]
    NotEmpty {
        /// The folder.
        dir: PathBuf,
    },
    /// `create_enclave` on a folder that is no keystore.
    #[error(
        "{} is not a keystore (no public/, private/ CA files or enclaves/governance.p7s): \
         create one with `egtqc security keystore create {}`",
        .dir.display(), .dir.display()
    )]
    NotAKeystore {
        /// The folder.
        dir: PathBuf,
    },
    /// A bad enclave name.
    #[error(transparent)]
    Enclave(#[from] SecurityError),
    /// A topic pattern that cannot go into a permissions document.
    #[error("topic pattern {pattern:?}: {reason}")]
    Pattern {
        /// The pattern as given.
        pattern: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// Reading or writing a file failed.
    #[error("cannot {what} {}", .path.display())]
    Io {
        /// The operation.
        what: &'static str,
        /// The path.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: std::io::Error,
    },
    /// OpenSSL refused an operation.
    #[error("OpenSSL could not {what}")]
    Openssl {
        /// The operation.
        what: &'static str,
        /// OpenSSL's error queue.
        #[source]
        source: ErrorStack,
    },
}

type Result<T> = std::result::Result<T, KeystoreError>;

fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> KeystoreError {
    let path = path.to_path_buf();
    move |source| KeystoreError::Io { what, path, source }
}

fn ssl(what: &'static str) -> impl FnOnce(ErrorStack) -> KeystoreError {
    move |source| KeystoreError::Openssl { what, source }
}

/// Which topics an enclave may publish and subscribe (DDS topic names, glob patterns as the
/// DDS Security permissions schema has them: `rt/sim_bridge/*`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Permissions {
    /// Topics it may write.
    pub publish: Vec<String>,
    /// Topics it may read.
    pub subscribe: Vec<String>,
}

impl Default for Permissions {
    /// Every ROS topic, service and action, both ways ([`ROS_TOPIC_PATTERNS`]).
    fn default() -> Self {
        let all: Vec<String> = ROS_TOPIC_PATTERNS.iter().map(|p| p.to_string()).collect();
        Self {
            publish: all.clone(),
            subscribe: all,
        }
    }
}

impl Permissions {
    /// The default, with each non-empty list replacing its side.
    pub fn restricted(publish: Vec<String>, subscribe: Vec<String>) -> Self {
        let all = Self::default();
        Self {
            publish: if publish.is_empty() {
                all.publish
            } else {
                publish
            },
            subscribe: if subscribe.is_empty() {
                all.subscribe
            } else {
                subscribe
            },
        }
    }

    fn check(&self) -> Result<()> {
        for pattern in self.publish.iter().chain(&self.subscribe) {
            let bad = |reason| KeystoreError::Pattern {
                pattern: pattern.clone(),
                reason,
            };
            if pattern.is_empty() {
                return Err(bad("is empty"));
            }
            if pattern
                .chars()
                .any(|c| c.is_whitespace() || "<>&\"'".contains(c))
            {
                return Err(bad("has white space or an XML special character"));
            }
        }
        Ok(())
    }
}

/// Whether `dir` holds the CA files and signed governance document of a keystore (sros2's
/// test).
pub fn is_keystore(dir: &Path) -> bool {
    [
        "public/permissions_ca.cert.pem",
        "public/identity_ca.cert.pem",
        "private/permissions_ca.key.pem",
        "private/identity_ca.key.pem",
        "enclaves/governance.p7s",
    ]
    .iter()
    .all(|f| dir.join(f).is_file())
}

/// Makes a keystore in `dir` (created if missing; it must be new or empty).
///
/// # Errors
/// [`KeystoreError::Exists`], [`KeystoreError::NotEmpty`], or a file or OpenSSL failure.
pub fn create_keystore(dir: &Path) -> Result<()> {
    if is_keystore(dir) {
        return Err(KeystoreError::Exists {
            dir: dir.to_path_buf(),
        });
    }
    if dir.exists() {
        let mut entries = fs::read_dir(dir).map_err(io("read the folder", dir))?;
        if entries.next().is_some() {
            return Err(KeystoreError::NotEmpty {
                dir: dir.to_path_buf(),
            });
        }
    }
    for sub in ["public", "private", "enclaves"] {
        let p = dir.join(sub);
        fs::create_dir_all(&p).map_err(io("create the folder", &p))?;
    }
    let key = new_key()?;
    let cert = certificate(CA_COMMON_NAME, &key, None)?;
    write_private(&dir.join("private/ca.key.pem"), &key)?;
    write_file(
        &dir.join("public/ca.cert.pem"),
        &cert.to_pem().map_err(ssl("write a certificate"))?,
    )?;
    for role in ["identity_ca", "permissions_ca"] {
        symlink("ca.cert.pem", &dir.join(format!("public/{role}.cert.pem")))?;
        symlink("ca.key.pem", &dir.join(format!("private/{role}.key.pem")))?;
    }
    let governance = governance_xml();
    write_file(&dir.join("enclaves/governance.xml"), governance.as_bytes())?;
    let signed = smime_sign(&cert, &key, governance.as_bytes())?;
    write_file(&dir.join("enclaves/governance.p7s"), &signed)
}

/// Makes (or remakes the permissions of) enclave `name` in `keystore`: its key and identity
/// certificate (kept when they exist, as sros2 does), its signed permissions, and links to
/// the CA certificates and governance document. Returns the enclave's folder.
///
/// # Errors
/// [`KeystoreError::NotAKeystore`], a bad enclave name or topic pattern, or a file or
/// OpenSSL failure.
pub fn create_enclave(keystore: &Path, name: &str, permissions: &Permissions) -> Result<PathBuf> {
    let relative = enclave_relative_path(name)?;
    permissions.check()?;
    if !is_keystore(keystore) {
        return Err(KeystoreError::NotAKeystore {
            dir: keystore.to_path_buf(),
        });
    }
    let dir = keystore.join("enclaves").join(&relative);
    fs::create_dir_all(&dir).map_err(io("create the folder", &dir))?;
    let up = "../".repeat(relative.components().count());
    for cert in ["identity_ca.cert.pem", "permissions_ca.cert.pem"] {
        symlink(&format!("{up}../public/{cert}"), &dir.join(cert))?;
    }
    if !up.is_empty() {
        // The root enclave `/` is enclaves/ itself, where governance.p7s already is.
        symlink(&format!("{up}governance.p7s"), &dir.join("governance.p7s"))?;
    }
    let ca_cert = read_cert(&keystore.join("public/identity_ca.cert.pem"))?;
    let ca_key = read_key(&keystore.join("private/identity_ca.key.pem"))?;
    let (cert_path, key_path) = (dir.join("cert.pem"), dir.join("key.pem"));
    if !cert_path.is_file() || !key_path.is_file() {
        let key = new_key()?;
        let cert = certificate(name, &key, Some((&ca_cert, &ca_key)))?;
        write_private(&key_path, &key)?;
        write_file(
            &cert_path,
            &cert.to_pem().map_err(ssl("write a certificate"))?,
        )?;
    }
    let (not_before, not_after) = validity_of(&read_cert(&cert_path)?)?;
    let xml = permissions_xml(name, &not_before, &not_after, permissions);
    write_file(&dir.join("permissions.xml"), xml.as_bytes())?;
    let perm_cert = read_cert(&keystore.join("public/permissions_ca.cert.pem"))?;
    let perm_key = read_key(&keystore.join("private/permissions_ca.key.pem"))?;
    let signed = smime_sign(&perm_cert, &perm_key, xml.as_bytes())?;
    write_file(&dir.join("permissions.p7s"), &signed)?;
    Ok(dir)
}

/// sros2's default governance: no unauthenticated participants, join access control,
/// discovery and liveliness encrypted, RTPS messages signed, and on every topic read and
/// write access control with metadata and data encrypted.
///
/// One deviation, for service topics (`rq/*`, `rr/*`) only: their payloads are not
/// protected separately (`data_protection_kind` NONE) but travel inside the encrypted
/// submessage (`metadata_protection_kind` ENCRYPT), so they are still encrypted and
/// authenticated on the wire. RustDDS 0.15.1 cannot decode a protected payload of a
/// request or reply sample (the ones carrying `related_sample_identity`): with sros2's
/// rule the server fails every request with a ring "Unspecified" error and no service call
/// (get_action, lifecycle, parameters) ever completes between secured participants.
pub fn governance_xml() -> String {
    let rule = |expression: &str, data: &str| {
        format!(
            r#"        <topic_rule>
          <topic_expression>{expression}</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>{data}</data_protection_kind>
        </topic_rule>
"#
        )
    };
    let rules = [
        rule("rq/*", "NONE"),
        rule("rr/*", "NONE"),
        rule("*", "ENCRYPT"),
    ]
    .concat();
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        {DOMAINS}
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
{rules}      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"#
    )
}

/// The permissions document of enclave `name` (subject `CN=<name>`, as its certificate),
/// valid from `not_before` to `not_after` (`YYYY-MM-DDTHH:MM:SS`, UTC): allowed to publish
/// and subscribe what `permissions` lists on every domain, everything else denied.
pub fn permissions_xml(
    name: &str,
    not_before: &str,
    not_after: &str,
    permissions: &Permissions,
) -> String {
    let topics = |patterns: &[String]| -> String {
        patterns
            .iter()
            .map(|p| format!("\n            <topic>{p}</topic>"))
            .collect()
    };
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{name}">
      <subject_name>CN={name}</subject_name>
      <validity>
        <not_before>{not_before}</not_before>
        <not_after>{not_after}</not_after>
      </validity>
      <allow_rule>
        <domains>
          {DOMAINS}
        </domains>
        <publish>
          <topics>{}
          </topics>
        </publish>
        <subscribe>
          <topics>{}
          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
"#,
        topics(&permissions.publish),
        topics(&permissions.subscribe),
    )
}

fn new_key() -> Result<PKey<Private>> {
    let group = EcGroup::from_curve_name(Nid::X9_62_PRIME256V1).map_err(ssl("load prime256v1"))?;
    let ec = EcKey::generate(&group).map_err(ssl("generate an EC key"))?;
    PKey::from_ec_key(ec).map_err(ssl("wrap an EC key"))
}

/// A certificate for `common_name`'s `key`: self-signed CA when `issuer` is `None`, else an
/// end-entity certificate the issuer signs.
fn certificate(
    common_name: &str,
    key: &PKey<Private>,
    issuer: Option<(&X509, &PKey<Private>)>,
) -> Result<X509> {
    build_certificate(common_name, key, issuer, unix_now()).map_err(ssl("build a certificate"))
}

fn build_certificate(
    common_name: &str,
    key: &PKey<Private>,
    issuer: Option<(&X509, &PKey<Private>)>,
    now: i64,
) -> std::result::Result<X509, ErrorStack> {
    let mut name = X509Name::builder()?;
    name.append_entry_by_nid(Nid::COMMONNAME, common_name)?;
    let name = name.build();
    let mut serial = BigNum::new()?;
    serial.rand(159, MsbOption::MAYBE_ZERO, false)?;
    let mut b = X509::builder()?;
    b.set_version(2)?;
    let serial = serial.to_asn1_integer()?;
    b.set_serial_number(&serial)?;
    b.set_subject_name(&name)?;
    b.set_issuer_name(issuer.map_or(&name, |(c, _)| c.subject_name()))?;
    b.set_pubkey(key)?;
    let (not_before, not_after) = (
        Asn1Time::from_unix(now - BACKDATE_S)?,
        Asn1Time::from_unix(now + LIFETIME_S)?,
    );
    b.set_not_before(&not_before)?;
    b.set_not_after(&not_after)?;
    let constraints = match issuer {
        None => BasicConstraints::new().critical().ca().pathlen(1).build()?,
        Some(_) => BasicConstraints::new().build()?,
    };
    b.append_extension(constraints)?;
    b.sign(issuer.map_or(key, |(_, k)| k), MessageDigest::sha256())?;
    Ok(b.build())
}

/// `data` signed by `cert`/`key` as detached, text S/MIME (PKCS7_DETACHED | PKCS7_TEXT,
/// what sros2 and `openssl smime -sign -text` write).
fn smime_sign(cert: &X509, key: &PKey<Private>, data: &[u8]) -> Result<Vec<u8>> {
    let flags = Pkcs7Flags::DETACHED | Pkcs7Flags::TEXT;
    let no_extra = Stack::new().map_err(ssl("sign a document"))?;
    let p7 = Pkcs7::sign(cert, key, &no_extra, data, flags).map_err(ssl("sign a document"))?;
    p7.to_smime(data, flags).map_err(ssl("write S/MIME"))
}

/// The certificate's validity as the permissions document writes it.
fn validity_of(cert: &X509) -> Result<(String, String)> {
    let epoch = Asn1Time::from_unix(0).map_err(ssl("read a validity"))?;
    let secs = |t: &openssl::asn1::Asn1TimeRef| -> Result<String> {
        let d = epoch.diff(t).map_err(ssl("read a validity"))?;
        Ok(iso8601(i64::from(d.days) * 86_400 + i64::from(d.secs)))
    };
    Ok((secs(cert.not_before())?, secs(cert.not_after())?))
}

/// `YYYY-MM-DDTHH:MM:SS` (UTC) of a Unix time; times chrono cannot represent (beyond
/// ±262,000 years, which no certificate has) print as the epoch.
fn iso8601(unix: i64) -> String {
    let t = chrono::DateTime::from_timestamp(unix, 0).unwrap_or_default();
    t.format("%Y-%m-%dT%H:%M:%S").to_string()
}

fn unix_now() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_secs()).unwrap_or(i64::MAX))
}

fn read_cert(path: &Path) -> Result<X509> {
    let pem = fs::read(path).map_err(io("read", path))?;
    X509::from_pem(&pem).map_err(ssl("read a certificate"))
}

fn read_key(path: &Path) -> Result<PKey<Private>> {
    let pem = fs::read(path).map_err(io("read", path))?;
    PKey::private_key_from_pem(&pem).map_err(ssl("read a private key"))
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    fs::write(path, bytes).map_err(io("write", path))
}

/// A private key as unencrypted PKCS#8 PEM (what sros2 writes and RustDDS reads), readable
/// by its owner only.
fn write_private(path: &Path, key: &PKey<Private>) -> Result<()> {
    let pem = key
        .private_key_to_pem_pkcs8()
        .map_err(ssl("write a private key"))?;
    let _ = fs::remove_file(path);
    OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .and_then(|mut f| f.write_all(&pem))
        .map_err(io("write", path))
}

/// `link → target` (relative), replacing whatever `link` was.
fn symlink(target: &str, link: &Path) -> Result<()> {
    if fs::symlink_metadata(link).is_ok() {
        fs::remove_file(link).map_err(io("replace", link))?;
    }
    std::os::unix::fs::symlink(target, link).map_err(io("link", link))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso8601_matches_known_dates() {
        assert_eq!(iso8601(0), "1970-01-01T00:00:00");
        assert_eq!(iso8601(951_782_400), "2000-02-29T00:00:00");
        assert_eq!(iso8601(1_767_225_599), "2025-12-31T23:59:59");
    }

    #[test]
    fn keystore_layout_and_signatures() {
        let tmp = tempfile::tempdir().unwrap();
        let ks = tmp.path().join("ks");
        create_keystore(&ks).unwrap();
        assert!(is_keystore(&ks));
        assert!(matches!(
            create_keystore(&ks),
            Err(KeystoreError::Exists { .. })
        ));
        let dir = create_enclave(&ks, "/robot/arm", &Permissions::default()).unwrap();
        assert_eq!(dir, ks.join("enclaves/robot/arm"));
        for f in egtqc_ros::security::ENCLAVE_FILES {
            assert!(dir.join(f).is_file(), "{f}");
        }
        let mode = fs::metadata(dir.join("key.pem")).unwrap().permissions();
        assert_eq!(std::os::unix::fs::PermissionsExt::mode(&mode) & 0o077, 0);

        // The identity certificate: CN=<enclave>, issued by the CA.
        let ca = read_cert(&ks.join("public/ca.cert.pem")).unwrap();
        let cert = read_cert(&dir.join("cert.pem")).unwrap();
        let cn = cert
            .subject_name()
            .entries_by_nid(Nid::COMMONNAME)
            .next()
            .unwrap();
        assert_eq!(cn.data().as_slice(), b"/robot/arm");
        assert!(cert.verify(&ca.public_key().unwrap()).unwrap());

        // permissions.p7s: detached text S/MIME over permissions.xml, verifiable with the CA.
        let signed = fs::read(dir.join("permissions.p7s")).unwrap();
        let text = String::from_utf8_lossy(&signed);
        assert!(text.contains("multipart/signed"), "{text}");
        assert!(text.contains("CN=/robot/arm"), "{text}");
        let (p7, content) = Pkcs7::from_smime(&signed).unwrap();
        let mut store = openssl::x509::store::X509StoreBuilder::new().unwrap();
        store.add_cert(ca.clone()).unwrap();
        let store = store.build();
        let mut out = Vec::new();
        p7.verify(
            &Stack::new().unwrap(),
            &store,
            content.as_deref(),
            Some(&mut out),
            Pkcs7Flags::TEXT,
        )
        .unwrap();
        // (Verified as S/MIME canonical text: CRLF line ends.)
        let out = String::from_utf8(out).unwrap().replace("\r\n", "\n");
        assert_eq!(
            out,
            fs::read_to_string(dir.join("permissions.xml")).unwrap()
        );

        // Remaking keeps the identity; a root enclave works too.
        let before = fs::read(dir.join("cert.pem")).unwrap();
        create_enclave(&ks, "/robot/arm", &Permissions::default()).unwrap();
        assert_eq!(before, fs::read(dir.join("cert.pem")).unwrap());
        let root = create_enclave(&ks, "/", &Permissions::default()).unwrap();
        assert!(egtqc_ros::security::missing_files(&root).is_empty());
    }

    #[test]
    fn bad_inputs_are_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let e = create_enclave(tmp.path(), "/a", &Permissions::default()).unwrap_err();
        assert!(matches!(e, KeystoreError::NotAKeystore { .. }), "{e}");
        assert!(matches!(
            create_enclave(tmp.path(), "a", &Permissions::default()),
            Err(KeystoreError::Enclave(_))
        ));
        fs::write(tmp.path().join("x"), "x").unwrap();
        assert!(matches!(
            create_keystore(tmp.path()),
            Err(KeystoreError::NotEmpty { .. })
        ));
        let e = create_keystore(&tmp.path().join("x")).unwrap_err();
        assert!(matches!(e, KeystoreError::Io { .. }), "{e}");
        let p = Permissions::restricted(vec!["rt/<x>".into()], vec![]);
        assert!(matches!(p.check(), Err(KeystoreError::Pattern { .. })));
    }

    #[test]
    fn governance_is_sros2s_with_service_payloads_inside_encrypted_submessages() {
        let g = governance_xml();
        for part in [
            "<allow_unauthenticated_participants>false<",
            "<enable_join_access_control>true<",
            "<discovery_protection_kind>ENCRYPT<",
            "<liveliness_protection_kind>ENCRYPT<",
            "<rtps_protection_kind>SIGN<",
        ] {
            assert!(g.contains(part), "{part}");
        }
        assert_eq!(g.matches("<metadata_protection_kind>ENCRYPT<").count(), 3);
        assert_eq!(g.matches("<enable_read_access_control>true<").count(), 3);
        // The catch-all rule comes last: RustDDS takes the first rule that matches.
        let (services, rest) = g.split_at(g.find("<topic_expression>*<").unwrap());
        assert_eq!(services.matches("<data_protection_kind>NONE<").count(), 2);
        assert!(rest.contains("<data_protection_kind>ENCRYPT<"));
    }

    #[test]
    fn restricted_permissions_replace_one_side() {
        let p = Permissions::restricted(vec![], vec!["rt/rosout".into()]);
        assert_eq!(p.publish, Permissions::default().publish);
        assert_eq!(p.subscribe, vec!["rt/rosout".to_string()]);
        let xml = permissions_xml("/e", "2020-01-01T00:00:00", "2030-01-01T00:00:00", &p);
        assert!(xml.contains("<subject_name>CN=/e</subject_name>"));
        assert!(xml.contains("<topic>rt/rosout</topic>"));
        assert!(xml.contains("<default>DENY</default>"));
    }
}
