//! The link check of the book and the repository's top-level markdown (`cargo xtask book`).
//!
//! mdBook itself checks no links. Every relative link or image target must exist in the
//! repository, and every `#anchor` into a markdown page must name one of that page's headings
//! (by the slug rules of GitHub or of mdBook, which agree but for non-ASCII capitals) or an
//! explicit `id`/`name` in it. Web links (`http:`, `https:`, `mailto:`) are counted, never
//! fetched: the check needs no network. Links inside code (fenced blocks, inline spans) are not
//! links. Every broken link is reported with its file and line.

use std::collections::{BTreeSet, HashMap};
use std::path::{Component, Path, PathBuf};

use crate::util::{self, Result};

/// The repository's markdown outside the book that is checked too (where present).
pub const TOP_LEVEL: [&str; 5] = [
    "README.md",
    "ARCHITECTURE.md",
    "BENCHMARKS.md",
    "zoo/README.md",
    "docs/book/README.md",
];

/// A link that does not resolve.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Broken {
    /// The file it is in, relative to the repository root.
    pub file: String,
    /// Its line (1-based).
    pub line: usize,
    /// The target as written.
    pub target: String,
    /// What is wrong.
    pub reason: String,
}

impl std::fmt::Display for Broken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}:{}: `{}`: {}",
            self.file, self.line, self.target, self.reason
        )
    }
}

/// What [`check`] found.
#[derive(Debug, Default)]
pub struct Report {
    /// Links and images checked (web links included).
    pub checked: usize,
    /// Web links, not fetched.
    pub external: usize,
    /// Every link that does not resolve.
    pub broken: Vec<Broken>,
    /// Existing files outside `src/` that the book's pages link to (the build copies them).
    pub outside: Vec<PathBuf>,
}

/// The book's pages (every `.md` below `src`) and the [`TOP_LEVEL`] files that exist.
///
/// # Errors
/// A folder that cannot be read.
pub fn markdown_files(root: &Path, src: &Path) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    walk(src, &mut files)?;
    files.sort();
    files.extend(
        TOP_LEVEL
            .iter()
            .map(|f| root.join(f))
            .filter(|p| p.is_file()),
    );
    Ok(files)
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let entries = std::fs::read_dir(dir)
        .map_err(|e| util::Error::new(format!("could not read {}: {e}", dir.display())))?;
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            walk(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "md") {
            out.push(path);
        }
    }
    Ok(())
}

/// Checks every link of `files`; `src` is the book's source folder (links from its pages to
/// files outside it are collected in [`Report::outside`]).
///
/// # Errors
/// A file that cannot be read.
pub fn check(root: &Path, src: &Path, files: &[PathBuf]) -> Result<Report> {
    let mut report = Report::default();
    let mut anchors: HashMap<PathBuf, BTreeSet<String>> = HashMap::new();
    let mut outside = BTreeSet::new();
    for file in files {
        let text = util::read_to_string(file)?;
        let in_book = file.starts_with(src);
        for link in links(&text) {
            report.checked += 1;
            if is_external(&link.target) {
                report.external += 1;
                continue;
            }
            match resolve(root, file, &link.target, &mut anchors) {
                Ok(path) => {
                    if in_book && !path.starts_with(src) {
                        outside.insert(path);
                    }
                }
                Err(reason) => report.broken.push(Broken {
                    file: util::rel(file),
                    line: link.line,
                    target: link.target.clone(),
                    reason,
                }),
            }
        }
    }
    report.outside = outside.into_iter().collect();
    Ok(report)
}

/// A scheme other than a relative path: `https:`, `mailto:` and the like.
fn is_external(target: &str) -> bool {
    let scheme = target.split_once(':').map(|(s, _)| s);
    scheme.is_some_and(|s| {
        !s.is_empty()
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c))
            && !s.contains('/')
    })
}

/// The file `target` points at from `file`, with its anchor checked; `Err` says why not.
fn resolve(
    root: &Path,
    file: &Path,
    target: &str,
    anchors: &mut HashMap<PathBuf, BTreeSet<String>>,
) -> std::result::Result<PathBuf, String> {
    let (path, anchor) = match target.split_once('#') {
        Some((p, a)) => (p, Some(a)),
        None => (target, None),
    };
    let path = percent_decode(path);
    let resolved = if path.is_empty() {
        file.to_path_buf()
    } else if let Some(from_root) = path.strip_prefix('/') {
        normalize(&root.join(from_root))
    } else {
        normalize(&file.parent().unwrap_or(root).join(&path))
    };
    if !resolved.starts_with(root) {
        return Err("points outside the repository".into());
    }
    if !resolved.exists() {
        return Err(format!("{} does not exist", util::rel(&resolved)));
    }
    let is_markdown = resolved.extension().is_some_and(|e| e == "md");
    if let (Some(anchor), true) = (anchor, is_markdown) {
        if !anchors.contains_key(&resolved) {
            let text = std::fs::read_to_string(&resolved).map_err(|e| e.to_string())?;
            anchors.insert(resolved.clone(), page_anchors(&text));
        }
        let known = &anchors[&resolved];
        let anchor = percent_decode(anchor);
        if !known.contains(&anchor) {
            return Err(format!(
                "{} has no heading with the anchor #{anchor}",
                util::rel(&resolved)
            ));
        }
    }
    Ok(resolved)
}

/// `a/./b/../c` → `a/c`, without touching the file system.
pub fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

/// `%20` and the like, as browsers and GitHub decode them in a link.
fn percent_decode(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = bytes
            .get(i + 1..i + 3)
            .and_then(|h| std::str::from_utf8(h).ok())
            .and_then(|h| u8::from_str_radix(h, 16).ok());
        match (bytes[i], hex) {
            (b'%', Some(b)) => {
                out.push(b);
                i += 3;
            }
            (b, _) => {
                out.push(b);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// One link or image target and its line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Link {
    /// 1-based line.
    pub line: usize,
    /// The target as written (without `<>` and title).
    pub target: String,
}

/// Every link and image target of a markdown text: inline `[..](..)`, reference definitions
/// `[..]: ..`, and `src`/`href` attributes of HTML, outside code.
pub fn links(text: &str) -> Vec<Link> {
    let mut out = Vec::new();
    for (n, line) in prose_lines(text) {
        let line = strip_code_spans(&line);
        let mut push = |target: &str| {
            let target = clean_target(target);
            if !target.is_empty() {
                out.push(Link { line: n, target });
            }
        };
        if let Some(def) = reference_definition(&line) {
            push(def);
        }
        inline_targets(&line, &mut push);
        for attr in ["src=\"", "href=\""] {
            let mut rest = line.as_str();
            while let Some(i) = rest.find(attr) {
                rest = &rest[i + attr.len()..];
                if let Some(end) = rest.find('"') {
                    push(&rest[..end]);
                }
            }
        }
    }
    out
}

/// The lines outside fenced code blocks, numbered from 1.
fn prose_lines(text: &str) -> Vec<(usize, String)> {
    let mut fence: Option<String> = None;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let trimmed = line.trim_start();
        let marker: String = trimmed
            .chars()
            .take_while(|&c| c == '`' || c == '~')
            .collect();
        let opens = marker.len() >= 3 && marker.chars().all(|c| c == marker.as_bytes()[0] as char);
        match &fence {
            Some(open) => {
                if opens
                    && marker.starts_with(open.as_str())
                    && trimmed[marker.len()..].trim().is_empty()
                {
                    fence = None;
                }
            }
            None if opens => fence = Some(marker),
            None => out.push((i + 1, line.to_string())),
        }
    }
    out
}

/// The line with the contents of its `code spans` blanked out.
fn strip_code_spans(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut rest = line;
    while let Some(start) = rest.find('`') {
        let ticks = rest[start..].chars().take_while(|&c| c == '`').count();
        let after = &rest[start + ticks..];
        let closer = "`".repeat(ticks);
        match after.find(&closer) {
            Some(end) => {
                out.push_str(&rest[..start]);
                out.push_str("``");
                rest = &after[end + ticks..];
            }
            None => break,
        }
    }
    out.push_str(rest);
    out
}

/// `[label]: target` at the start of a line.
fn reference_definition(line: &str) -> Option<&str> {
    let t = line.trim_start();
    let rest = t.strip_prefix('[')?;
    let close = rest.find("]:")?;
    if rest[..close].starts_with('^') {
        return None; // a footnote
    }
    let target = rest[close + 2..].trim();
    target.split_whitespace().next()
}

/// Calls `push` with the target of every `](target)` of the line (balanced parentheses).
fn inline_targets(line: &str, push: &mut impl FnMut(&str)) {
    let mut rest = line;
    while let Some(i) = rest.find("](") {
        let after = &rest[i + 2..];
        let mut depth = 0usize;
        let mut end = None;
        for (j, c) in after.char_indices() {
            match c {
                '(' => depth += 1,
                ')' if depth == 0 => {
                    end = Some(j);
                    break;
                }
                ')' => depth -= 1,
                _ => {}
            }
        }
        match end {
            Some(j) => {
                push(&after[..j]);
                rest = &after[j + 1..];
            }
            None => break,
        }
    }
}

/// `<target> "title"` → `target`.
fn clean_target(raw: &str) -> String {
    let raw = raw.trim();
    if let Some(inner) = raw.strip_prefix('<') {
        return inner.split('>').next().unwrap_or("").to_string();
    }
    raw.split_whitespace().next().unwrap_or("").to_string()
}

/// The anchors a page offers: its headings' slugs (GitHub's and mdBook's, with `-1`, `-2`
/// for repeats), `{#id}` heading attributes, and HTML `id`/`name` attributes.
pub fn page_anchors(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut seen: [HashMap<String, usize>; 2] = [HashMap::new(), HashMap::new()];
    let lines = prose_lines(text);
    for (k, (n, line)) in lines.iter().enumerate() {
        let next = lines
            .get(k + 1)
            .filter(|(m, _)| *m == n + 1)
            .map(|(_, l)| l.as_str());
        let Some(heading) = heading_text(line, next) else {
            for attr in ["id=\"", "name=\""] {
                let mut rest = line.as_str();
                while let Some(i) = rest.find(attr) {
                    rest = &rest[i + attr.len()..];
                    if let Some(end) = rest.find('"') {
                        out.insert(rest[..end].to_string());
                    }
                }
            }
            continue;
        };
        let (heading, explicit) = match heading.rsplit_once("{#") {
            Some((h, id)) if id.ends_with('}') => (h.trim().to_string(), Some(&id[..id.len() - 1])),
            _ => (heading, None),
        };
        if let Some(id) = explicit {
            out.insert(id.to_string());
        }
        let plain = plain_heading(&heading);
        for (i, slug) in [github_slug(&plain), mdbook_slug(&plain)]
            .into_iter()
            .enumerate()
        {
            let count = seen[i].entry(slug.clone()).or_insert(0);
            out.insert(if *count == 0 {
                slug.clone()
            } else {
                format!("{slug}-{count}")
            });
            *count += 1;
        }
    }
    out
}

/// The text of an ATX heading (`## Text`), or of a setext one (`Text` over `===`/`---`).
fn heading_text(line: &str, next: Option<&str>) -> Option<String> {
    let t = line.trim_start();
    let hashes = t.chars().take_while(|&c| c == '#').count();
    if (1..=6).contains(&hashes) && t[hashes..].starts_with([' ', '\t']) {
        let text = t[hashes..].trim().trim_end_matches('#').trim();
        return Some(text.to_string());
    }
    let underline = next?.trim();
    let setext = !underline.is_empty()
        && (underline.chars().all(|c| c == '=') || underline.chars().all(|c| c == '-'));
    let plain_line = !t.is_empty()
        && !t.starts_with(['|', '-', '*', '>', '<'])
        && !t.chars().next().is_some_and(|c| c.is_ascii_digit());
    (setext && plain_line && line.len() - t.len() < 4).then(|| t.trim().to_string())
}

/// A heading's text as rendered: links reduced to their text, code ticks and HTML tags gone.
fn plain_heading(heading: &str) -> String {
    let mut out = String::new();
    let mut rest = heading;
    while let Some(i) = rest.find("](") {
        out.push_str(&rest[..i]);
        let after = &rest[i + 2..];
        rest = after.find(')').map_or("", |j| &after[j + 1..]);
    }
    out.push_str(rest);
    let mut text = String::new();
    let mut in_tag = false;
    for c in out.chars() {
        match c {
            '<' => in_tag = true,
            '>' if in_tag => in_tag = false,
            _ if in_tag => {}
            '[' | ']' | '`' => {}
            c => text.push(c),
        }
    }
    text.trim().to_string()
}

/// GitHub's anchor of a heading: lower case, letters, digits, `-` and `_` kept, spaces to
/// `-`, everything else dropped.
pub fn github_slug(text: &str) -> String {
    text.chars()
        .flat_map(char::to_lowercase)
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// mdBook's (`normalize_id`): as GitHub's, but only ASCII letters are lowered and any
/// whitespace becomes `-`.
pub fn mdbook_slug(text: &str) -> String {
    text.chars()
        .filter_map(|c| {
            if c.is_alphanumeric() || c == '_' || c == '-' {
                Some(c.to_ascii_lowercase())
            } else if c.is_whitespace() {
                Some('-')
            } else {
                None
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn targets(text: &str) -> Vec<(usize, String)> {
        links(text)
            .into_iter()
            .map(|l| (l.line, l.target))
            .collect()
    }

    #[test]
    fn links_are_found_outside_code() {
        let text = "See [a](a.md#x) and ![fig](../f.png \"title\").\n\
                    `[not](a link)` but [b](<b c.md>)\n\
                    ```\n[no](inside.md)\n```\n\
                    [ref]: ref.md\n[^note]: a footnote\n\
                    <img src=\"img.svg\"> [p](f(x).md)\n";
        assert_eq!(
            targets(text),
            vec![
                (1, "a.md#x".to_string()),
                (1, "../f.png".to_string()),
                (2, "b c.md".to_string()),
                (6, "ref.md".to_string()),
                (8, "f(x).md".to_string()),
                (8, "img.svg".to_string()),
            ]
        );
    }

    #[test]
    fn anchors_follow_the_slug_rules() {
        let text = "# The `egtqc` command line\n## γ_H, and where it departs (v2)!\n\
                    ## Repeat\n## Repeat\nSetext\n------\n## Custom {#mine}\n\
                    <a id=\"here\"></a>\n## [Linked](x.md) heading\n";
        let anchors = page_anchors(text);
        for a in [
            "the-egtqc-command-line",
            "γ_h-and-where-it-departs-v2",
            "repeat",
            "repeat-1",
            "setext",
            "mine",
            "here",
            "linked-heading",
        ] {
            assert!(anchors.contains(a), "{a} not in {anchors:?}");
        }
        assert_eq!(github_slug("Ärger Über"), "ärger-über");
        assert_eq!(mdbook_slug("Ärger Über"), "Ärger-Über");
    }

    #[test]
    fn web_links_and_paths_are_told_apart() {
        assert!(is_external("https://example.org/x"));
        assert!(is_external("mailto:a@b"));
        assert!(!is_external("docs/a.md"));
        assert!(!is_external("a.md#b:c"));
        assert_eq!(percent_decode("a%20b.md"), "a b.md");
        assert_eq!(
            normalize(Path::new("/r/a/./b/../c")),
            PathBuf::from("/r/a/c")
        );
    }

    #[test]
    fn broken_links_are_reported_with_file_and_line() {
        let dir = std::env::temp_dir().join(format!("xtask-links-{}", std::process::id()));
        let src = dir.join("book").join("src");
        std::fs::create_dir_all(&src).unwrap();
        std::fs::create_dir_all(dir.join("figures")).unwrap();
        std::fs::write(dir.join("figures").join("f.png"), b"png").unwrap();
        std::fs::write(src.join("b.md"), "# Bee\n").unwrap();
        let page = src.join("a.md");
        std::fs::write(
            &page,
            "# A\n[ok](b.md#bee) [self](#a) ![f](../../figures/f.png)\n\
             [gone](c.md)\n[no anchor](b.md#wasp) [web](https://x.org)\n",
        )
        .unwrap();
        let report = check(&dir, &src, std::slice::from_ref(&page)).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(report.checked, 6);
        assert_eq!(report.external, 1);
        let lines: Vec<(usize, &str)> = report
            .broken
            .iter()
            .map(|b| (b.line, b.target.as_str()))
            .collect();
        assert_eq!(lines, vec![(3, "c.md"), (4, "b.md#wasp")]);
        assert_eq!(report.outside, vec![dir.join("figures").join("f.png")]);
    }
}
