//! `egtqc bag record|play` run the sibling `egtqc-bag-dds` with the same arguments (the
//! DDS half of `egtqc bag` lives outside egtqc_core), and say how to build it when missing.

use std::path::{Path, PathBuf};
use std::process::Command;

/// A private folder holding a copy of the egtqc binary, so the test controls its siblings
/// (`current_exe` resolves symlinks, so the binary itself must be there).
fn egtqc_in_own_folder(name: &str) -> (PathBuf, PathBuf) {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("bag_forward_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let exe = dir.join("egtqc");
    let original = Path::new(env!("CARGO_BIN_EXE_egtqc"));
    if std::fs::hard_link(original, &exe).is_err() {
        std::fs::copy(original, &exe).unwrap();
    }
    (dir, exe)
}

#[test]
fn missing_sibling_binary_is_named_with_its_build_command() {
    let (dir, exe) = egtqc_in_own_folder("missing");
    let out = Command::new(&exe)
        .args(["bag", "record", "-o", "x", "--all"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("egtqc-bag-dds"), "{stderr}");
    assert!(
        stderr.contains("cargo build --release -p egtqc_bag_dds"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[test]
fn record_and_play_forward_their_arguments_verbatim() {
    use std::os::unix::fs::PermissionsExt;
    let (dir, exe) = egtqc_in_own_folder("forward");
    let fake = dir.join("egtqc-bag-dds");
    std::fs::write(&fake, "#!/bin/sh\nprintf '%s\\n' \"$@\"\nexit 3\n").unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    for (sub, rest) in [
        ("play", vec!["my bag", "--rate", "2", "--help", "-l"]),
        ("record", vec!["-o", "out", "--duration", "1.5", "/a", "b"]),
    ] {
        let out = Command::new(&exe)
            .arg("bag")
            .arg(sub)
            .args(&rest)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let got: Vec<&str> = stdout.lines().collect();
        let mut want = vec![sub];
        want.extend(&rest);
        assert_eq!(got, want, "{}", String::from_utf8_lossy(&out.stderr));
        // exec: the sibling's exit status is egtqc's.
        assert_eq!(out.status.code(), Some(3));
    }
    let _ = std::fs::remove_dir_all(&dir);
}
