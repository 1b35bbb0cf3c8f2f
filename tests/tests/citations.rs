//! Every citation stays inside the repository (docs/style.md §12): whoever clones it can follow
//! each one.
//!
//! The test reads every tracked or new, not ignored, text file and fails on:
//! - a reference to a file outside the repository: the paper's former digest and its LaTeX
//!   source, a directory beside the checkout, the former style guide kept there;
//! - a phrase that names how the code was made instead of what it stands for (a work item by
//!   number or by title, a note addressed to a person);
//! - a citation `docs/<name>.md` of a file that does not exist, `docs/<name>.md §N` (also
//!   `section N`, and lists such as `§1, §2 and §4`) of a section that file does not have, and
//!   `docs/<name>.md "Heading"` of a heading it does not have.
//!
//! A `§N` section exists when one of the file's headings carries `§N`, as in `docs/paper.md`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Strings that point outside the repository. Each is built from pieces, so that this file
/// neither matches itself nor is rewritten by a search-and-replace over the tree.
const OUTSIDE: &[&str] = &[
    concat!("targets", ".md"),
    concat!("vlca-paper", ".tex"),
    concat!("..", "/shared"),
    concat!("shared", "/paper"),
    concat!("STYLE", ".md"),
    concat!("shared", " folder"),
];

/// Phrases, matched without regard to case, that name a work item or its audience rather than
/// the document a requirement lives in. `issue` followed by a digit is checked separately.
const PROCESS: &[&str] = &[
    concat!("issue", " \""),
    concat!("the issue", "'s"),
    concat!("(issue", ")"),
    concat!("(issue", ":"),
    concat!("(the ", "issue"),
    concat!("for the ", "lead)"),
];

/// This file, relative to the root: its synthetic examples are made to fail, so the scan skips it.
const SELF: &str = "tests/tests/citations.rs";

/// The repository's root (the parent of the `tests/` crate).
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// Tracked and new, not ignored, files relative to `root`; a directory walk when git is missing.
fn files(root: &Path) -> Vec<PathBuf> {
    let out = Command::new("git")
        .args([
            "ls-files",
            "-z",
            "--cached",
            "--others",
            "--exclude-standard",
        ])
        .current_dir(root)
        .output();
    match out {
        Ok(o) if o.status.success() => o
            .stdout
            .split(|b| *b == 0)
            .filter(|p| !p.is_empty())
            .map(|p| PathBuf::from(String::from_utf8_lossy(p).into_owned()))
            .collect(),
        _ => {
            let mut v = Vec::new();
            walk(root, Path::new(""), &mut v);
            v
        }
    }
}

fn walk(root: &Path, rel: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(root.join(rel)) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let path = rel.join(&name);
        match e.file_type() {
            Ok(t) if t.is_dir() => {
                let skip = matches!(
                    name.as_str(),
                    "target" | ".git" | ".venv" | "out" | "__pycache__" | "node_modules"
                ) || name.starts_with("target-");
                if !skip {
                    walk(root, &path, out);
                }
            }
            Ok(t) if t.is_file() => out.push(path),
            _ => {}
        }
    }
}

/// The `docs/*.md` files by name (`paper.md`), with their text.
fn docs(root: &Path) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    if let Ok(entries) = std::fs::read_dir(root.join("docs")) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.ends_with(".md") {
                if let Ok(text) = std::fs::read_to_string(e.path()) {
                    m.insert(name, text);
                }
            }
        }
    }
    m
}

/// Whether `doc` has a heading that carries `§n` (not `§n` followed by another digit).
fn has_section(doc: &str, n: u32) -> bool {
    let tag = format!("§{n}");
    doc.lines().filter(|l| l.starts_with('#')).any(|l| {
        l.match_indices(&tag).any(|(i, _)| {
            !l[i + tag.len()..]
                .chars()
                .next()
                .is_some_and(|c| c.is_ascii_digit())
        })
    })
}

/// Whether `doc` has a heading whose text contains `title`, regardless of case (`"Leg"` names
/// the heading "Two-DOF leg").
fn has_heading(doc: &str, title: &str) -> bool {
    let title = title.to_lowercase();
    doc.lines()
        .filter(|l| l.starts_with('#'))
        .any(|l| l.to_lowercase().contains(&title))
}

/// Parses a run of digits at the start of `s`: the number and the rest.
fn number(s: &str) -> Option<(u32, &str)> {
    let end = s.find(|c: char| !c.is_ascii_digit()).unwrap_or(s.len());
    if end == 0 {
        return None;
    }
    s[..end].parse().ok().map(|n| (n, &s[end..]))
}

/// The section numbers cited right after a document name: `§1`, `section 1`, `§1, §2 and §4`.
fn sections_after(mut s: &str) -> Vec<u32> {
    let mut v = Vec::new();
    let first = s.strip_prefix('§').or_else(|| s.strip_prefix("section "));
    let Some((n, rest)) = first.and_then(number) else {
        return v;
    };
    v.push(n);
    s = rest;
    loop {
        let next = [", §", " and §", " or §", "/§", ", and §"]
            .iter()
            .find_map(|sep| s.strip_prefix(sep));
        match next.and_then(number) {
            Some((n, rest)) => {
                v.push(n);
                s = rest;
            }
            None => return v,
        }
    }
}

/// Everything wrong with the citations in `text` (the contents of `path`), given the repository's
/// `docs/*.md` files. Each problem is one line naming the file and the line.
fn problems(path: &str, text: &str, docs: &BTreeMap<String, String>) -> Vec<String> {
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let at = format!("{path}:{}", ln + 1);
        for bad in OUTSIDE {
            if line.contains(bad) {
                out.push(format!(
                    "{at}: points outside the repository ({bad}): {line}"
                ));
            }
        }
        let lower = line.to_lowercase();
        for bad in PROCESS {
            if lower.contains(bad) {
                out.push(format!("{at}: names a work item ({bad}): {line}"));
            }
        }
        for (i, _) in lower.match_indices("issue ") {
            let before = lower[..i].chars().next_back();
            let word_start = !before.is_some_and(|c| c.is_alphanumeric() || c == '_');
            let digit = lower[i + 6..]
                .chars()
                .next()
                .is_some_and(|c| c.is_ascii_digit());
            if word_start && digit {
                out.push(format!("{at}: names a work item by number: {line}"));
            }
        }
        for (i, _) in line.match_indices("docs/") {
            // `x/docs/...` is another folder's docs, not this repository's.
            if line[..i]
                .chars()
                .next_back()
                .is_some_and(|c| c.is_alphanumeric() || c == '/' || c == '_' || c == '-')
            {
                continue;
            }
            let rest = &line[i + 5..];
            let end = rest
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '-'))
                .unwrap_or(rest.len());
            let Some(after) = rest[end..].strip_prefix(".md") else {
                continue;
            };
            if end == 0 {
                continue;
            }
            let name = format!("{}.md", &rest[..end]);
            let Some(doc) = docs.get(&name) else {
                out.push(format!("{at}: docs/{name} does not exist: {line}"));
                continue;
            };
            let after = after.strip_prefix('`').unwrap_or(after);
            let after = after.strip_prefix(',').unwrap_or(after);
            let Some(after) = after.strip_prefix(' ') else {
                continue;
            };
            for n in sections_after(after) {
                if !has_section(doc, n) {
                    out.push(format!("{at}: docs/{name} has no §{n}: {line}"));
                }
            }
            if let Some(q) = after.strip_prefix('"') {
                if let Some(title) = q.split('"').next().filter(|t| !t.is_empty()) {
                    if !has_heading(doc, title) {
                        out.push(format!(
                            "{at}: docs/{name} has no heading \"{title}\": {line}"
                        ));
                    }
                }
            }
        }
    }
    out
}

#[test]
fn every_citation_stays_inside_the_repository() {
    let root = root();
    let docs = docs(&root);
    assert!(
        docs.contains_key("paper.md") && docs.contains_key("style.md"),
        "docs/paper.md and docs/style.md exist"
    );
    let mut all = Vec::new();
    let mut checked = 0usize;
    for rel in files(&root) {
        if rel == Path::new(SELF) {
            continue;
        }
        // Text files only: images and other binaries are not valid UTF-8.
        let Ok(text) = std::fs::read_to_string(root.join(&rel)) else {
            continue;
        };
        checked += 1;
        all.extend(problems(&rel.to_string_lossy(), &text, &docs));
    }
    assert!(checked > 100, "only {checked} files read: wrong root?");
    assert!(
        all.is_empty(),
        "{} problems:\n{}",
        all.len(),
        all.join("\n")
    );
}

#[cfg(test)]
mod synthetic {
    use super::*;

    fn docs() -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert(
            "paper.md".to_string(),
            "# Paper\n\n## §1. Parameters\n\ntext §3 not a heading\n\n## §12. Twelve\n".to_string(),
        );
        m.insert(
            "sim.md".to_string(),
            "# Sim\n\n## Sign convention and chain\n".to_string(),
        );
        m
    }

    fn count(text: &str) -> usize {
        problems("x.rs", text, &docs()).len()
    }

    #[test]
    fn good_citations_pass() {
        assert_eq!(count("// k_r (docs/paper.md §1)."), 0);
        assert_eq!(count("/// (`docs/paper.md` §1, §12)"), 0);
        assert_eq!(count("// targets (docs/paper.md section 1)"), 0);
        assert_eq!(
            count("//! the convention of docs/sim.md, \"Sign convention and chain\""),
            0
        );
        assert_eq!(count("see docs/sim.md for the plant"), 0);
        assert_eq!(count("host/python/docs/missing.md is another tree"), 0);
        assert_eq!(count("the ball-screw lead, and an issue tracker"), 0);
    }

    #[test]
    fn outside_references_fail() {
        for bad in OUTSIDE {
            assert_eq!(count(&format!("// see {bad} §1")), 1, "{bad}");
        }
    }

    #[test]
    fn work_items_fail() {
        assert_eq!(count(&format!("// the fault matrix of {} 9", "issue")), 1);
        assert_eq!(count(&format!("// {} 12: bus load", "Issue")), 1);
        for bad in PROCESS {
            assert_eq!(count(&format!("// gate {bad} here")), 1, "{bad}");
        }
        assert_eq!(count("// tissue 3 is a word, not a work item"), 0);
    }

    #[test]
    fn missing_files_and_sections_fail() {
        assert_eq!(count("// (docs/nothere.md §1)"), 1);
        assert_eq!(count("// (docs/paper.md §2)"), 1);
        assert_eq!(count("// (docs/paper.md §3)"), 1, "§3 is not in a heading");
        assert_eq!(count("// (`docs/paper.md` §1, §2 and §9)"), 2);
        assert_eq!(count("// (docs/paper.md section 4)"), 1);
        assert_eq!(count("// (docs/paper.md §1 and docs/paper.md §2)"), 1);
        assert_eq!(count("// docs/sim.md \"No such heading\""), 1);
        assert_eq!(count("// docs/sim.md \"sign CONVENTION\""), 0);
    }

    #[test]
    fn sections_are_parsed() {
        assert_eq!(sections_after("§1, §2, §4; rest"), vec![1, 2, 4]);
        assert_eq!(sections_after("§7 and §4)"), vec![7, 4]);
        assert_eq!(sections_after("section 1)"), vec![1]);
        assert_eq!(sections_after("for the plant"), Vec::<u32>::new());
        assert!(has_section("## §1. A\n", 1));
        assert!(!has_section("## §12. A\n", 1));
    }
}
