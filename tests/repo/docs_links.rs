//! Every `docs/<file>.md §<n>` citation in the repository points at a
//! document and a numbered section heading that exist (no GPU, std only).
//!
//! Scanned: the text files under `src/`, `tests/`, `train/`, `benches/`,
//! `shaders/` and `docs/`, and `README.md`. A citation is `docs/<file>.md`
//! (optionally followed by a backtick) and then one or more sections:
//! `§4`, `§4.2`, `§2.2, §2.4`, `§3 and §4`, `§2–3` (both ends checked).
//! Inside `docs/` a bare `§<n>` refers to the same file. Outside `docs/`
//! a `§` that belongs to no `docs/…` citation is an error: it would be a
//! label whose document nobody can tell.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

const SCANNED: [&str; 6] = ["src", "tests", "train", "benches", "shaders", "docs"];

/// One cited section, with where it was cited.
#[derive(Debug)]
struct Citation {
    file: String,
    section: String,
    at: String,
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.starts_with('.') || name == "target" || name == "__pycache__" {
            continue;
        }
        if p.is_dir() {
            walk(&p, out);
        } else {
            out.push(p);
        }
    }
}

/// Section numbers of a document: the leading `4`, `4.2`, … of its headings.
fn sections(text: &str) -> BTreeSet<String> {
    text.lines()
        .filter(|l| l.starts_with('#'))
        .filter_map(|l| {
            let first = l.trim_start_matches('#').split_whitespace().next()?;
            let number = first.trim_end_matches('.');
            let ok = !number.is_empty()
                && number
                    .split('.')
                    .all(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()));
            ok.then(|| number.to_string())
        })
        .collect()
}

/// Parses a section number (`4`, `4.2`, `8.10`) at the start of `s`; a
/// trailing dot is not part of it.
fn number(s: &str) -> Option<&str> {
    let mut end = 0;
    let b = s.as_bytes();
    while end < b.len() && (b[end].is_ascii_digit() || b[end] == b'.') {
        end += 1;
    }
    let n = s[..end].trim_end_matches('.');
    (!n.is_empty() && n.split('.').all(|p| !p.is_empty())).then_some(n)
}

/// After a section: the separator that continues the list, and how many
/// bytes it takes (up to and including a `§` when it has one).
fn continuation(s: &str) -> Option<(usize, bool)> {
    for sep in [", §", " and §", "–§", "-§", ", and §"] {
        if s.starts_with(sep) {
            return Some((sep.len(), true));
        }
    }
    // A range without a second `§`: `§2–3`.
    if let Some(rest) = s.strip_prefix('–')
        && rest.starts_with(|c: char| c.is_ascii_digit())
    {
        return Some(('–'.len_utf8(), false));
    }
    None
}

/// The citations of one file's text; `bare` lists the byte offsets of the
/// `§`s that belong to no citation when `default` is `None`.
fn citations(text: &str, default: Option<&str>, at: &str) -> (Vec<Citation>, Vec<usize>) {
    let mut out = Vec::new();
    let mut bare = Vec::new();
    let mut consumed = BTreeSet::new();
    let line_of = |i: usize| text[..i].matches('\n').count() + 1;
    // Citations with a file name.
    let mut from = 0;
    while let Some(k) = text[from..].find("docs/") {
        let start = from + k + "docs/".len();
        from = start;
        let name_len = text[start..]
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '-' || c == '_'))
            .unwrap_or(text.len() - start);
        let name = &text[start..start + name_len];
        let mut i = start + name_len;
        if name.is_empty() || !text[i..].starts_with(".md") {
            continue;
        }
        i += ".md".len();
        if text[i..].starts_with('`') {
            i += 1;
        }
        // Spaces or a line break (Markdown wraps lines; in code comments the
        // file and its first section stay on one line, or the `§` is bare).
        let spaces = text[i..].len() - text[i..].trim_start_matches([' ', '\n']).len();
        if !text[i + spaces..].starts_with('§') {
            continue;
        }
        i += spaces;
        chain(
            text,
            &mut i,
            &format!("{name}.md"),
            at,
            &line_of,
            &mut out,
            &mut consumed,
        );
    }
    // Bare `§`s.
    for (i, _) in text.match_indices('§') {
        let numbered = text[i + '§'.len_utf8()..].starts_with(|c: char| c.is_ascii_digit());
        if consumed.contains(&i) || !numbered {
            continue;
        }
        match default {
            Some(file) => {
                let mut j = i;
                chain(text, &mut j, file, at, &line_of, &mut out, &mut consumed);
            }
            None => bare.push(i),
        }
    }
    (out, bare)
}

/// Reads `§a[, §b | –c | and §d]…` at `*i`, recording every section.
fn chain(
    text: &str,
    i: &mut usize,
    file: &str,
    at: &str,
    line_of: &dyn Fn(usize) -> usize,
    out: &mut Vec<Citation>,
    consumed: &mut BTreeSet<usize>,
) {
    let mut has_mark = true;
    loop {
        if has_mark {
            consumed.insert(*i);
            *i += '§'.len_utf8();
        }
        // A `§` without a number (`§<n>` in prose) cites nothing.
        let Some(n) = number(&text[*i..]) else {
            return;
        };
        out.push(Citation {
            file: file.to_string(),
            section: n.to_string(),
            at: format!("{at}:{}", line_of(*i)),
        });
        *i += n.len();
        match continuation(&text[*i..]) {
            Some((len, mark)) => {
                *i += len;
                if mark {
                    *i -= '§'.len_utf8();
                }
                has_mark = mark;
            }
            None => return,
        }
    }
}

/// Problems found under `root`: unknown documents, unknown sections and
/// `§`s outside `docs/` that cite no document.
fn problems(root: &Path) -> Vec<String> {
    let mut docs: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut doc_files = Vec::new();
    walk(&root.join("docs"), &mut doc_files);
    for p in &doc_files {
        if p.extension().is_some_and(|e| e == "md")
            && let Ok(text) = fs::read_to_string(p)
        {
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            docs.insert(name, sections(&text));
        }
    }
    let mut files = vec![root.join("README.md")];
    for d in SCANNED {
        walk(&root.join(d), &mut files);
    }
    let me = root.join(file!());
    let mut found = Vec::new();
    for p in files.iter().filter(|p| **p != me) {
        let Ok(text) = fs::read_to_string(p) else {
            continue; // binary fixtures and weights
        };
        let rel = p.strip_prefix(root).unwrap_or(p).display().to_string();
        let in_docs = rel.starts_with("docs/") || rel.starts_with("docs\\");
        let default = in_docs.then(|| p.file_name().unwrap().to_string_lossy().to_string());
        let (cites, bare) = citations(&text, default.as_deref(), &rel);
        for c in cites {
            match docs.get(&c.file) {
                None => found.push(format!(
                    "{}: cites docs/{}, which does not exist",
                    c.at, c.file
                )),
                Some(s) if !s.contains(&c.section) => found.push(format!(
                    "{}: cites docs/{} §{}, which has no such numbered section",
                    c.at, c.file, c.section
                )),
                Some(_) => {}
            }
        }
        for i in bare {
            let line = text[..i].matches('\n').count() + 1;
            found.push(format!(
                "{rel}:{line}: `§` without a `docs/<file>.md` in front of it"
            ));
        }
    }
    found
}

#[test]
fn every_docs_citation_resolves() {
    let found = problems(&root());
    assert!(
        found.is_empty(),
        "{} dead or unlabelled citation(s):\n{}",
        found.len(),
        found.join("\n")
    );
}

#[test]
fn the_checker_finds_bad_citations() {
    let dir = std::env::temp_dir().join(format!("trajtrack-docs-links-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(dir.join("docs")).unwrap();
    fs::create_dir_all(dir.join("src")).unwrap();
    fs::write(
        dir.join("docs/a.md"),
        "# A\n\n## 1. One\n\n### 1.2 Sub\n\nSee §1 and §3.\n",
    )
    .unwrap();
    fs::write(
        dir.join("src/x.rs"),
        "// docs/a.md §1.2, §1 and docs/a.md §2–3; docs/b.md §1; notes §4; `docs/a.md` §1\n",
    )
    .unwrap();
    fs::write(dir.join("README.md"), "").unwrap();
    let found = problems(&dir);
    let _ = fs::remove_dir_all(&dir);
    let expect = [
        "docs/a.md:7: cites docs/a.md §3",
        "src/x.rs:1: cites docs/a.md §2,",
        "src/x.rs:1: cites docs/a.md §3,",
        "src/x.rs:1: cites docs/b.md, which does not exist",
        "src/x.rs:1: `§` without",
    ];
    for e in expect {
        assert!(
            found.iter().any(|f| f.starts_with(e)),
            "missing {e:?} in {found:#?}"
        );
    }
    assert_eq!(found.len(), expect.len(), "{found:#?}");
}
