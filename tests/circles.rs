//! No import circle anywhere in the tree: in every crate's module tree, a module that
//! names another (`crate::`, `super::`, `self::` paths, `use` lists, a bare path to a
//! child) may not be named back by it, directly or around a longer loop. A parent's
//! `mod child;` is a declaration, not a use; so a child may use its siblings, but not its
//! parent's own items when the parent uses the child — that shared part belongs in a
//! sibling module the parent re-exports.
//!
//! The check reads source text, not the compiler's resolution: comments and string
//! literals are blanked, a path is cut at the longest prefix that names a module, and a
//! name brought in by `use` and used bare later counts once, at the `use`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A module by its path from the crate root (`[]` is the root).
type ModPath = Vec<String>;

/// Module → the modules it names, each with where it first does (for the failure text).
type Graph = BTreeMap<ModPath, BTreeMap<ModPath, String>>;

/// The source folders checked, each with its crate roots (a folder can hold several).
fn roots() -> Vec<PathBuf> {
    let top = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let mut roots = Vec::new();
    for src in [
        "shared/src",
        "robot-agent/src",
        "radio-medium/src",
        "supervisor/src",
    ] {
        for root in ["lib.rs", "main.rs"] {
            let p = top.join(src).join(root);
            if p.exists() {
                roots.push(p);
            }
        }
        if let Ok(bins) = std::fs::read_dir(top.join(src).join("bin")) {
            roots.extend(bins.map(|e| e.unwrap().path()));
        }
    }
    roots.push(top.join("supervisor/benches/performance/main.rs"));
    roots.push(top.join("tests/tests.rs"));
    roots
}

/// `text` with comments, string and char literals overwritten by spaces (newlines kept),
/// so byte offsets and line numbers still match the original.
fn blank(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = b.to_vec();
    let ident = |c: u8| c.is_ascii_alphanumeric() || c == b'_';
    let wipe = |out: &mut Vec<u8>, from: usize, to: usize| {
        for c in &mut out[from..to.min(b.len())] {
            if *c != b'\n' {
                *c = b' ';
            }
        }
    };
    let mut i = 0;
    while i < b.len() {
        let start = i;
        if b[i..].starts_with(b"//") {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i..].starts_with(b"/*") {
            let mut depth = 0;
            while i < b.len() {
                if b[i..].starts_with(b"/*") {
                    depth += 1;
                    i += 2;
                } else if b[i..].starts_with(b"*/") {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if b[i] == b'r'
            && (i == 0 || !ident(b[i - 1]) || b[i - 1] == b'b')
            && matches!(b.get(i + 1), Some(b'"' | b'#'))
        {
            // A raw string r"…" or r#"…"#: it ends at a quote followed by as many #.
            let mut j = i + 1;
            while b.get(j) == Some(&b'#') {
                j += 1;
            }
            if b.get(j) != Some(&b'"') {
                i += 1;
                continue;
            }
            let hashes = j - i - 1;
            j += 1;
            while j < b.len()
                && !(b[j] == b'"'
                    && b[j + 1..].iter().take_while(|c| **c == b'#').count() >= hashes)
            {
                j += 1;
            }
            i = j + 1 + hashes;
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
        } else if b[i] == b'\'' {
            // A char literal ('x', '\n', '\u{..}'), not a lifetime ('a).
            let len = if b.get(i + 1) == Some(&b'\\') {
                b[i + 3..].iter().position(|c| *c == b'\'').map(|p| p + 4)
            } else {
                let ch = text[i + 1..].chars().next().map_or(1, char::len_utf8);
                (b.get(i + 1 + ch) == Some(&b'\'')).then_some(ch + 2)
            };
            match len {
                Some(n) => i += n,
                None => {
                    i += 1;
                    continue;
                }
            }
        } else {
            i += 1;
            continue;
        }
        wipe(&mut out, start, i);
    }
    String::from_utf8(out).expect("only whole characters are blanked")
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// Where the keyword `word` starts in `code`, as a whole word.
fn keyword_at(code: &str, word: &str) -> Vec<usize> {
    code.match_indices(word)
        .map(|(i, _)| i)
        .filter(|&i| {
            !code[..i].chars().next_back().is_some_and(is_ident)
                && !code[i + word.len()..].chars().next().is_some_and(is_ident)
        })
        .collect()
}

/// The identifier at the start of `s` (after blanks) and the rest.
fn ident_then(s: &str) -> Option<(&str, &str)> {
    let s = s.trim_start();
    let n = s.find(|c: char| !is_ident(c)).unwrap_or(s.len());
    (n > 0).then(|| (&s[..n], &s[n..]))
}

/// The `mod name;` declarations of a (blanked) module text, with the `#[path]` each
/// carries in the original text.
fn declared(code: &str, raw: &str) -> Vec<(String, Option<String>)> {
    let mut out = Vec::new();
    for at in keyword_at(code, "mod") {
        let Some((name, rest)) = ident_then(&code[at + 3..]) else {
            continue;
        };
        if !rest.trim_start().starts_with(';') {
            continue; // an inline `mod name { … }`
        }
        // Attributes sit on the lines just above the declaration.
        let line_start = raw[..at].rfind('\n').map_or(0, |i| i + 1);
        let mut path = None;
        for line in raw[..line_start].lines().rev() {
            let l = line.trim();
            if !l.starts_with("#[") {
                break;
            }
            if let Some(p) = l.strip_prefix("#[path = \"") {
                path = p.split('"').next().map(str::to_string);
            }
        }
        out.push((name.to_string(), path));
    }
    out
}

/// Every file module reachable from a crate root through `mod name;`, with its text.
fn file_modules(root: &Path) -> Vec<(ModPath, PathBuf, String)> {
    let mut out = Vec::new();
    let mut todo = vec![(Vec::new(), root.to_path_buf())];
    while let Some((path, file)) = todo.pop() {
        let raw =
            std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let dir = file.parent().unwrap();
        let stem = file.file_stem().unwrap().to_string_lossy();
        // A root or mod.rs holds its children beside it; `x.rs` holds them in `x/`.
        let children_dir = if path.is_empty() || stem == "mod" {
            dir.to_path_buf()
        } else {
            dir.join(&*stem)
        };
        for (name, at) in declared(&blank(&raw), &raw) {
            let child = match at {
                Some(p) => dir.join(p),
                None if children_dir.join(format!("{name}.rs")).exists() => {
                    children_dir.join(format!("{name}.rs"))
                }
                None => children_dir.join(&name).join("mod.rs"),
            };
            let mut child_path = path.clone();
            child_path.push(name);
            todo.push((child_path, child));
        }
        out.push((path, file, raw));
    }
    out
}

/// A file's text split into its own code and its inline `mod name { … }` modules
/// (recursively), each blanked out of its parent's code.
fn inline_modules(path: &ModPath, code: &str, out: &mut Vec<(ModPath, String)>) {
    let mut own = code.to_string();
    for at in keyword_at(code, "mod") {
        if own.as_bytes()[at] == b' ' {
            continue; // inside an inline module already taken out
        }
        let Some((name, rest)) = ident_then(&code[at + 3..]) else {
            continue;
        };
        if !rest.trim_start().starts_with('{') {
            continue;
        }
        let open = code.len() - rest.trim_start().len();
        let mut depth = 0;
        let mut close = code.len();
        for (i, c) in code[open..].char_indices() {
            match c {
                '{' => depth += 1,
                '}' => depth -= 1,
                _ => {}
            }
            if depth == 0 {
                close = open + i + 1;
                break;
            }
        }
        let mut child = path.clone();
        child.push(name.to_string());
        let body: String = code[..open + 1]
            .bytes()
            .map(|c| if c == b'\n' { '\n' } else { ' ' })
            .chain(code[open + 1..close - 1].chars())
            .collect();
        inline_modules(&child, &body, out);
        let blanked: String = code[at..close]
            .chars()
            .map(|c| if c == '\n' { '\n' } else { ' ' })
            .collect();
        own.replace_range(at..close, &blanked);
    }
    out.push((path.clone(), own));
}

/// The leaf paths of one `use` tree (`a::{b, c::{d, e}}` gives a::b, a::c::d, a::c::e).
fn use_leaves(tree: &str) -> Vec<Vec<String>> {
    let tree: String = tree.split_whitespace().collect::<Vec<_>>().join(" ");
    fn walk(prefix: &[String], s: &str, out: &mut Vec<Vec<String>>) {
        // Split `s` at top-level commas, then each part into a path and an optional group.
        let mut depth = 0;
        let mut start = 0;
        let mut parts = Vec::new();
        for (i, c) in s.char_indices() {
            match c {
                '{' => depth += 1,
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    parts.push(&s[start..i]);
                    start = i + 1;
                }
                _ => {}
            }
        }
        parts.push(&s[start..]);
        for part in parts {
            let part = part.trim().trim_start_matches("::");
            if part.is_empty() {
                continue;
            }
            let (head, group) = match part.find('{') {
                Some(i) => (
                    &part[..i],
                    Some(&part[i + 1..part.rfind('}').unwrap_or(part.len())]),
                ),
                None => (part, None),
            };
            let head = head.split(" as ").next().unwrap_or(head);
            let mut path = prefix.to_vec();
            path.extend(
                head.split("::")
                    .map(str::trim)
                    .filter(|s| !s.is_empty() && *s != "*")
                    .map(str::to_string),
            );
            match group {
                Some(g) => walk(&path, g, out),
                None => out.push(path),
            }
        }
    }
    let mut out = Vec::new();
    walk(&[], &tree, &mut out);
    out
}

/// The module a path written in `cur` leads to: the longest prefix naming a module.
/// `None` for a path into another crate or to an item of `cur` itself.
fn resolve(modules: &BTreeSet<ModPath>, cur: &ModPath, segs: &[String]) -> Option<ModPath> {
    let mut at = cur.clone();
    let mut rest = segs;
    match rest.first().map(String::as_str) {
        Some("crate") => {
            at.clear();
            rest = &rest[1..];
        }
        Some("super" | "self") => {
            while let Some(s) = rest.first() {
                match s.as_str() {
                    "super" => {
                        at.pop()?;
                    }
                    "self" => {}
                    _ => break,
                }
                rest = &rest[1..];
            }
        }
        Some(first) => {
            let mut child = cur.clone();
            child.push(first.to_string());
            if !modules.contains(&child) {
                return None;
            }
        }
        None => return None,
    }
    for s in rest {
        at.push(s.clone());
        if !modules.contains(&at) {
            at.pop();
            break;
        }
    }
    (at != *cur).then_some(at)
}

/// The import graph of one crate, from its file modules' paths and texts.
fn graph(files: &[(ModPath, String)]) -> Graph {
    let mut parts = Vec::new();
    for (path, raw) in files {
        inline_modules(path, &blank(raw), &mut parts);
    }
    let modules: BTreeSet<ModPath> = parts.iter().map(|(p, _)| p.clone()).collect();
    let mut g = Graph::new();
    for (cur, code) in &parts {
        let out = g.entry(cur.clone()).or_default();
        let line = |at: usize| code[..at].matches('\n').count() + 1;
        let mut add = |segs: Vec<String>, at: usize| {
            if let Some(to) = resolve(&modules, cur, &segs) {
                out.entry(to)
                    .or_insert_with(|| format!("line {}: {}", line(at), segs.join("::")));
            }
        };
        // `use` trees first, then blanked, so a group's `super::{` is not read as `super`.
        let mut rest = code.clone();
        for at in keyword_at(code, "use") {
            let Some(len) = code[at..].find(';') else {
                continue;
            };
            for leaf in use_leaves(&code[at + 3..at + len]) {
                add(leaf, at);
            }
            rest.replace_range(at..at + len, &" ".repeat(len));
        }
        // Any other path: identifiers joined by `::`, not itself the tail of a path.
        let b = rest.as_bytes();
        let mut i = 0;
        while i < b.len() {
            let c = b[i] as char;
            let starts = is_ident(c)
                && !c.is_ascii_digit()
                && (i == 0 || !(is_ident(b[i - 1] as char) || b[i - 1] == b':'));
            if !starts {
                i += 1;
                continue;
            }
            let (start, mut segs) = (i, Vec::new());
            loop {
                let n = rest[i..]
                    .find(|c: char| !is_ident(c))
                    .unwrap_or(rest.len() - i);
                segs.push(rest[i..i + n].to_string());
                i += n;
                let next = rest[i..].trim_start();
                let ahead = rest.len() - next.len();
                match next.strip_prefix("::") {
                    Some(after) if after.trim_start().starts_with(|c: char| is_ident(c)) => {
                        i = rest.len() - after.trim_start().len();
                    }
                    _ => {
                        i = ahead.max(i);
                        break;
                    }
                }
            }
            // A lone `crate` or `super` is a visibility (`pub(crate)`), not a use.
            if segs.len() > 1 {
                add(segs, start);
            }
        }
    }
    g
}

/// Each circle of a graph (a strongly connected part of more than one module), as one
/// loop through it and the edges that make it, with where each is written.
fn circles(g: &Graph) -> Vec<String> {
    let name = |m: &ModPath| {
        if m.is_empty() {
            "crate".to_string()
        } else {
            m.join("::")
        }
    };
    let reach = |from: &ModPath| {
        let mut seen = BTreeSet::new();
        let mut todo = vec![from.clone()];
        while let Some(m) = todo.pop() {
            for to in g.get(&m).into_iter().flat_map(|e| e.keys()) {
                if seen.insert(to.clone()) {
                    todo.push(to.clone());
                }
            }
        }
        seen
    };
    let reaches: BTreeMap<&ModPath, BTreeSet<ModPath>> = g.keys().map(|m| (m, reach(m))).collect();
    let mut done = BTreeSet::new();
    let mut out = Vec::new();
    for m in g.keys() {
        if done.contains(m) || !reaches[m].contains(m) {
            continue;
        }
        let part: BTreeSet<&ModPath> = g
            .keys()
            .filter(|n| reaches[m].contains(*n) && reaches[*n].contains(m))
            .collect();
        let mut text = format!(
            "circle: {}\n",
            part.iter().map(|n| name(n)).collect::<Vec<_>>().join(" ↔ ")
        );
        for from in &part {
            for (to, at) in &g[*from] {
                if part.contains(to) {
                    text += &format!("  {} → {} ({at})\n", name(from), name(to));
                }
            }
            done.insert((*from).clone());
        }
        out.push(text);
    }
    out
}

#[test]
fn no_module_names_a_module_that_names_it_back() {
    let mut found = Vec::new();
    let mut read = BTreeSet::new();
    for root in roots() {
        let modules = file_modules(&root);
        let texts: Vec<(ModPath, String)> = modules
            .into_iter()
            .map(|(p, file, t)| {
                read.insert(file.canonicalize().unwrap());
                (p, t)
            })
            .collect();
        for c in circles(&graph(&texts)) {
            found.push(format!("{}: {c}", root.display()));
        }
    }
    // A file the walk of `mod` declarations missed would go unchecked.
    let mut unread = Vec::new();
    for root in roots() {
        let mut todo = vec![root.parent().unwrap().to_path_buf()];
        while let Some(dir) = todo.pop() {
            for e in std::fs::read_dir(&dir).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    todo.push(p);
                } else if p.extension().is_some_and(|x| x == "rs")
                    && !read.contains(&p.canonicalize().unwrap())
                {
                    unread.push(p.display().to_string());
                }
            }
        }
    }
    assert!(read.len() > 200, "read only {} files", read.len());
    assert!(unread.is_empty(), "files no module declares: {unread:?}");
    assert!(found.is_empty(), "import circles:\n{}", found.join("\n"));
}

fn planted(files: &[(&str, &str)]) -> Vec<String> {
    let files: Vec<(ModPath, String)> = files
        .iter()
        .map(|(p, t)| {
            let path = p.split("::").filter(|s| !s.is_empty()).map(str::to_string);
            (path.collect(), t.to_string())
        })
        .collect();
    circles(&graph(&files))
}

#[test]
fn a_child_naming_its_parents_item_is_a_circle_when_the_parent_names_the_child() {
    let lib = "mod a;\nmod b;\npub struct T;\npub use a::f;";
    let found = planted(&[
        ("", lib),
        ("a", "pub fn f() -> super::T { super::T }"),
        ("b", ""),
    ]);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(found[0].starts_with("circle: crate ↔ a\n"), "{}", found[0]);
    assert!(
        found[0].contains("a → crate (line 1: super::T)"),
        "{}",
        found[0]
    );
    // A loop through a sibling and a `use` group counts as well.
    let found = planted(&[
        ("", "mod a;\nmod b;"),
        ("a", "use super::{b::G, x};\nfn f() -> G { G }"),
        ("b", "pub struct G;\nfn g() { crate::a::f(); }"),
    ]);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(found[0].starts_with("circle: a ↔ b\n"), "{}", found[0]);
}

#[test]
fn siblings_comments_strings_and_inline_tests_make_no_circle() {
    let lib = "mod a;\nmod b;\nmod types;\npub use types::T;\nfn main() { a::f(); b::g(); }";
    let a = "use super::types::T;\n// super::f\npub fn f() -> T { let _ = \"crate::b\"; T }\n\
             #[cfg(test)]\nmod tests {\n    use super::*;\n    #[test] fn t() { f(); }\n}";
    let b = "pub fn g() { let _ = '\"'; crate::a::f(); let _s = r#\"super::x\"#; }";
    let found = planted(&[("", lib), ("a", a), ("b", b), ("types", "pub struct T;")]);
    assert!(found.is_empty(), "{found:?}");
}
