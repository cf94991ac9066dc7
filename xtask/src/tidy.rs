//! Conventions of the workspace's sources that neither rustc nor clippy checks, as tests
//! (`cargo test -p xtask`, part of `cargo xtask test`).

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    /// The workspace's own `.rs` files (not `target/`, `.cache/` or `.git/`).
    fn rust_sources() -> Vec<PathBuf> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .expect("xtask sits in the workspace")
            .to_path_buf();
        let mut out = Vec::new();
        let mut dirs = vec![root];
        while let Some(dir) = dirs.pop() {
            for entry in std::fs::read_dir(&dir).expect("workspace folder readable") {
                let path = entry.expect("folder entry").path();
                let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
                if path.is_dir() {
                    if !matches!(name, "target" | ".cache" | ".git") {
                        dirs.push(path);
                    }
                } else if name.ends_with(".rs") {
                    out.push(path);
                }
            }
        }
        out
    }

    /// `#[error(...)]` attributes that print a cause their variant also returns from
    /// `source()` (a field named `source`, or a `#[from]`/`#[source]` tuple field printed as
    /// `{0}`), as `file:line`.
    fn doubled_causes(text: &str) -> Vec<usize> {
        let lines: Vec<&str> = text.lines().collect();
        let mut found = Vec::new();
        for (i, line) in lines.iter().enumerate() {
            if !line.trim_start().starts_with("#[error(") {
                continue;
            }
            // The attribute, which may span lines, and the variant after it.
            let mut end = i;
            while end + 1 < lines.len() && !lines[end].trim_end().ends_with(")]") {
                end += 1;
            }
            let attribute = lines[i..=end].join(" ");
            let variant = lines[end + 1..lines.len().min(end + 4)].join(" ");
            let prints_source = attribute.contains("{source") || attribute.contains(".source");
            let prints_tuple_cause = (attribute.contains("{0") || attribute.contains(".0"))
                && (variant.contains("(#[from]") || variant.contains("(#[source]"));
            if prints_source || prints_tuple_cause {
                found.push(i + 1);
            }
        }
        found
    }

    /// Error types print their own message and return what caused it from `source()`, never
    /// both: anyhow's `{:#}` (the binaries) and `egtqc_ros::with_causes` (the nodes' logs and
    /// replies) then print each cause once.
    #[test]
    fn errors_print_each_cause_once() {
        let mut offenders = Vec::new();
        // This file's own examples are the exception.
        for path in rust_sources()
            .into_iter()
            .filter(|p| !p.ends_with("xtask/src/tidy.rs"))
        {
            let text = std::fs::read_to_string(&path).expect("source readable");
            for line in doubled_causes(&text) {
                offenders.push(format!("{}:{line}", path.display()));
            }
        }
        assert!(
            offenders.is_empty(),
            "these #[error] messages print a cause that source() also returns (drop it from \
             the message):\n{}",
            offenders.join("\n")
        );
    }

    #[test]
    fn the_check_sees_both_forms() {
        let text = r#"
            #[error("{path}: {source}")]
            Io { path: PathBuf, source: std::io::Error },
            #[error("MCAP: {0}")]
            Mcap(#[from] mcap::McapError),
            #[error("{path}")]
            Fine { path: PathBuf, source: std::io::Error },
            #[error("bad value: {0}")]
            Text(String),
        "#;
        assert_eq!(doubled_causes(text), vec![2, 4]);
    }
}
