//! The dependency direction of the crate's rooms (see the crate header), checked by
//! reading every `crate::` path of the non-test code.

use std::path::{Path, PathBuf};

/// The rooms from top to bottom; rooms of one rank never use each other.
const RANKS: &[&[&str]] = &[
    &["cli"],
    &["lab"],
    &["run"],
    &["engines", "fleet", "view"],
    &["hosts"],
    &["children"],
    &["observe"],
    &["scenario"],
    &["usage"],
];

fn rank(room: &str) -> Option<usize> {
    RANKS.iter().position(|r| r.contains(&room))
}

/// The room a source file belongs to: its folder, or its own name at the top.
fn room_of(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).expect("file under src");
    let first = rel.components().next().expect("non-empty path");
    let name = first.as_os_str().to_string_lossy();
    name.trim_end_matches(".rs").to_string()
}

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).expect("readable src folder") {
        let p = e.expect("entry").path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The code before the file's `#[cfg(test)] mod …` (test modules come last).
fn non_test(text: &str) -> &str {
    let mut at = 0;
    for line in text.split_inclusive('\n') {
        let next = text[at + line.len()..].trim_start();
        if line.trim() == "#[cfg(test)]"
            && (next.starts_with("mod ") || next.starts_with("pub(crate) mod "))
        {
            return &text[..at];
        }
        at += line.len();
    }
    text
}

/// Every `crate::<room>` a text's code names (comments are passed over).
fn used_rooms(text: &str) -> Vec<String> {
    let code: String = text
        .lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n");
    let mut found = Vec::new();
    let mut rest = code.as_str();
    while let Some(i) = rest.find("crate::") {
        let before = rest[..i].chars().next_back();
        rest = &rest[i + "crate::".len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue; // e.g. `radio_medium_crate::`
        }
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        found.push(name);
    }
    found
}

#[test]
fn no_room_uses_a_room_above_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    files.sort();
    let mut wrong = Vec::new();
    for f in &files {
        let room = room_of(&src, f);
        if room == "lib" || room == "main" || room == "rooms" {
            continue;
        }
        let from =
            rank(&room).unwrap_or_else(|| panic!("{}: room {room} has no rank", f.display()));
        let text = std::fs::read_to_string(f).expect("readable source");
        for used in used_rooms(non_test(&text)) {
            let to =
                rank(&used).unwrap_or_else(|| panic!("{}: crate::{used} is no room", f.display()));
            if used != room && to <= from {
                wrong.push(format!("{} ({room}) uses crate::{used}", f.display()));
            }
        }
    }
    assert!(files.len() > 20, "found only {} files", files.len());
    assert!(
        wrong.is_empty(),
        "uses against the direction:\n{}",
        wrong.join("\n")
    );
}

#[test]
fn the_check_sees_uses_and_skips_test_modules() {
    let text = "use crate::run::x;\n//! see crate::fleet\nfn f() { crate::lab::g() }\n#[cfg(test)]\nmod tests { use crate::cli::Cli; }\n";
    assert_eq!(used_rooms(non_test(text)), ["run", "lab"]);
    assert_eq!(used_rooms("my_crate::x"), Vec::<String>::new());
}
