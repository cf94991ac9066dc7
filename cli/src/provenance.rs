//! What only the `egtqc` binary knows of where a run trains, for the provenance its summary
//! records ([`egtqc_core::trainer::Provenance`]): the CPU model and the commit the binary was
//! built from (`cli/build.rs`). The learner library fills in the rest (kernel class, threads,
//! run file hash) and reads neither `/proc` nor git itself.

use egtqc_core::trainer::HostInfo;

/// This machine's CPU model and this binary's commit.
pub fn host() -> HostInfo {
    HostInfo {
        cpu: cpu_model(),
        commit: commit(),
    }
}

/// `git rev-parse --short=12 HEAD` at build time, `-dirty` appended for edited sources; `None`
/// for a build without git (a source tarball).
pub fn commit() -> Option<String> {
    option_env!("EGTQC_COMMIT").map(str::to_string)
}

/// The `model name` of `/proc/cpuinfo` (Linux on x86; `None` elsewhere, or where the file
/// names no model, as on many ARM kernels).
pub fn cpu_model() -> Option<String> {
    model_name(&std::fs::read_to_string("/proc/cpuinfo").ok()?)
}

/// The first `model name : …` of a cpuinfo text, trimmed.
fn model_name(cpuinfo: &str) -> Option<String> {
    cpuinfo
        .lines()
        .filter_map(|l| l.split_once(':'))
        .find(|(key, _)| key.trim() == "model name")
        .map(|(_, value)| value.trim().to_string())
        .filter(|v| !v.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_name_is_the_first_one_trimmed() {
        let text = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 9R14 96-Core Processor  \n\
                    \nprocessor\t: 1\nmodel name\t: other\n";
        assert_eq!(
            model_name(text).as_deref(),
            Some("AMD EPYC 9R14 96-Core Processor")
        );
        assert_eq!(model_name("processor\t: 0\nCPU part\t: 0xd0c\n"), None);
        assert_eq!(model_name("model name\t:  \n"), None);
    }

    #[test]
    fn the_commit_is_embedded_in_a_git_checkout() {
        // The tests build inside the repository, where git runs.
        if let Some(c) = commit() {
            let hex = c.strip_suffix("-dirty").unwrap_or(&c);
            assert!(
                hex.len() == 12 && hex.bytes().all(|b| b.is_ascii_hexdigit()),
                "{c}"
            );
        }
    }
}
