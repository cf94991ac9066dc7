//! `cargo xtask book`: builds the mdBook in `docs/book/` and checks its links.
//!
//! mdBook is a pinned crates.io binary, installed like the project's other tools into the
//! ignored cache (`.cache/tools/mdbook/bin/mdbook`, [`ensure_mdbook`]) the first time it is
//! needed; a present binary of the pinned version is used as it is.
//!
//! Pages may link to files outside `docs/book/src/` (figures in `docs/figures/`, source
//! files, zoo entries) with relative paths that work on GitHub. mdBook copies only what is
//! inside `src/`, so the build output mirrors the repository instead: the book is rendered into
//! `target/book/docs/book/src/`, and every file outside `src/` that a page links to (an image,
//! a source file, anything but a markdown page or a folder) is copied to
//! `target/book/<its path in the repository>`. The same relative path then reaches it from the
//! rendered page as from the markdown. `target/book/index.html` forwards to the book's first
//! page. See `docs/book/README.md`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::links;
use crate::provision;
use crate::util::{self, Error, Result};

/// The mdBook release the book is built with (0.4.x: 0.5 changed the theme and the
/// preprocessor protocol).
pub const MDBOOK_VERSION: &str = "0.4.52";

/// `cargo xtask book`: takes no arguments.
pub fn run_cli(args: &[String]) -> Result<()> {
    if let Some(a) = args.first() {
        return Err(Error::usage(format!("book: unexpected argument `{a}`")));
    }
    let index = build()?;
    println!("book: {}", index.display());
    Ok(())
}

/// The book's folder, with `book.toml`.
pub fn book_dir() -> PathBuf {
    util::root().join("docs").join("book")
}

/// The book's markdown sources.
pub fn src_dir() -> PathBuf {
    book_dir().join("src")
}

/// Where the repository mirror of the build goes (`target/book`).
pub fn out_root() -> PathBuf {
    util::target_dir().join("book")
}

/// Where mdBook renders the book: the place of `src/` inside the mirror.
pub fn html_dir() -> PathBuf {
    out_root().join("docs").join("book").join("src")
}

/// `.cache/tools/mdbook`, the `cargo install --root` of mdBook.
pub fn mdbook_root() -> PathBuf {
    provision::cache_dir().join("tools").join("mdbook")
}

/// The mdBook binary [`ensure_mdbook`] installs.
pub fn mdbook_bin() -> PathBuf {
    mdbook_root().join("bin").join("mdbook")
}

/// What `mdbook --version` prints for [`MDBOOK_VERSION`].
fn expected_version() -> String {
    format!("mdbook v{MDBOOK_VERSION}")
}

/// The version line of the installed binary, if it runs.
fn installed_version(bin: &Path) -> Option<String> {
    let out = std::process::Command::new(bin)
        .arg("--version")
        .stdin(std::process::Stdio::null())
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Installs mdBook [`MDBOOK_VERSION`] into [`mdbook_root`] unless that version is there.
///
/// `cargo install --locked` with only the `search` feature (no `serve`/`watch`: no tokio,
/// axum or notify to compile); about 2 minutes on two cores.
pub fn ensure_mdbook() -> Result<PathBuf> {
    let bin = mdbook_bin();
    let expected = expected_version();
    if installed_version(&bin).as_deref() == Some(expected.as_str()) {
        println!("{expected}: already in {}", util::rel(&bin));
        return Ok(bin);
    }
    provision::ensure_cache_dir()?;
    let start = Instant::now();
    util::run(
        util::cargo()
            .args(["install", "mdbook", "--version"])
            .arg(format!("={MDBOOK_VERSION}"))
            .args([
                "--locked",
                "--force",
                "--no-default-features",
                "--features",
                "search",
                "--root",
            ])
            .arg(mdbook_root()),
    )
    .map_err(|e| {
        Error::new(format!(
            "{}\ninstalling mdbook {MDBOOK_VERSION} from crates.io failed (see cargo's output \
             above): check that crates.io is reachable, then retry with `cargo xtask book`",
            e.msg
        ))
    })?;
    match installed_version(&bin) {
        Some(v) if v == expected => {
            println!(
                "{expected}: installed into {} in {}",
                util::rel(&bin),
                util::format_duration(start.elapsed().as_secs_f64())
            );
            Ok(bin)
        }
        other => Err(Error::new(format!(
            "{} reports {other:?} after installing, not `{expected}`",
            util::rel(&bin)
        ))),
    }
}

/// Builds the book and checks the links of its pages and of the repository's top-level
/// markdown; returns the book's `index.html`.
///
/// # Errors
/// mdBook failing, a broken link (all of them listed with file and line), or a file that
/// could not be copied.
pub fn build() -> Result<PathBuf> {
    let start = Instant::now();
    util::header("book: mdBook");
    let mdbook = ensure_mdbook()?;

    util::header("book: link check");
    let files = links::markdown_files(&util::root(), &src_dir())?;
    let report = links::check(&util::root(), &src_dir(), &files)?;
    println!(
        "{} links in {} files checked ({} web links not fetched)",
        report.checked,
        files.len(),
        report.external
    );
    if !report.broken.is_empty() {
        let list: Vec<String> = report.broken.iter().map(ToString::to_string).collect();
        return Err(Error::new(format!(
            "{} broken links:\n{}",
            list.len(),
            list.join("\n")
        )));
    }

    util::header("book: mdbook build");
    let out = out_root();
    if out.exists() {
        std::fs::remove_dir_all(&out)
            .map_err(|e| Error::new(format!("could not remove {}: {e}", out.display())))?;
    }
    util::run(
        util::cmd(&mdbook)
            .arg("build")
            .arg(book_dir())
            .arg("--dest-dir")
            .arg(html_dir()),
    )?;
    let copied = copy_assets(&report.outside)?;
    util::write(&out.join("index.html"), REDIRECT)?;
    println!(
        "copied {copied} files from outside docs/book/src into {}; built in {}",
        util::rel(&out),
        util::format_duration(start.elapsed().as_secs_f64())
    );
    Ok(html_dir().join("index.html"))
}

/// `target/book/index.html`: forwards to the book inside the mirror.
const REDIRECT: &str = "<!DOCTYPE html>\n<meta charset=\"utf-8\">\n<title>egtqc</title>\n\
<meta http-equiv=\"refresh\" content=\"0; url=docs/book/src/index.html\">\n\
<a href=\"docs/book/src/index.html\">egtqc</a>\n";

/// Copies each repository file a book page links to from outside `src/` to the same path
/// below [`out_root`]; markdown pages and folders are left out (mdBook turns links to `.md`
/// into `.html`, which only the book's own pages have). Returns how many were copied.
fn copy_assets(outside: &[PathBuf]) -> Result<usize> {
    let root = util::root();
    let mut copied = 0;
    for path in outside {
        let is_markdown = path.extension().is_some_and(|e| e == "md");
        if is_markdown || !path.is_file() {
            continue;
        }
        let Ok(rel) = path.strip_prefix(&root) else {
            continue;
        };
        let dest = out_root().join(rel);
        if let Some(parent) = dest.parent() {
            util::create_dir_all(parent)?;
        }
        std::fs::copy(path, &dest).map_err(|e| {
            Error::new(format!(
                "could not copy {} to {}: {e}",
                path.display(),
                dest.display()
            ))
        })?;
        copied += 1;
    }
    Ok(copied)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mirror_puts_the_book_where_src_is() {
        // A page's `../../figures/x.png` must reach target/book/docs/figures/x.png.
        let page_dir = html_dir();
        let resolved = links::normalize(&page_dir.join("../../figures/x.png"));
        assert_eq!(resolved, out_root().join("docs/figures/x.png"));
        assert!(mdbook_bin().ends_with(".cache/tools/mdbook/bin/mdbook"));
        assert_eq!(expected_version(), format!("mdbook v{MDBOOK_VERSION}"));
    }
}
