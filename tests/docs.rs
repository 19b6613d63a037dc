//! The user's pages against the code they describe: every flag of every subcommand is on
//! the page that documents it, every link between the pages leads somewhere, and the
//! README stays a front page.

use crate::common::*;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// The long flags `supervisor <command> --help` lists (`--help` and `--version` aside).
fn flags_of(command: &[&str]) -> Vec<String> {
    let o = supervisor()
        .args(command)
        .arg("--help")
        .output()
        .expect("supervisor --help");
    assert!(o.status.success(), "{command:?} --help");
    let mut flags = Vec::new();
    for line in String::from_utf8_lossy(&o.stdout).lines() {
        let l = line.trim_start();
        let l = match l.split_once(", ") {
            Some((short, rest)) if short.len() == 2 && short.starts_with('-') => rest,
            _ => l,
        };
        let Some(name) = l.strip_prefix("--") else {
            continue;
        };
        let name: String = name
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
            .collect();
        if !name.is_empty() && name != "help" && name != "version" {
            flags.push(format!("--{name}"));
        }
    }
    assert!(!flags.is_empty(), "{command:?}: no flags found");
    flags
}

/// Whether `text` names `flag` as a whole word (`--robots` is not `--robots-per-…`).
fn names(text: &str, flag: &str) -> bool {
    text.match_indices(flag).any(|(i, _)| {
        !text[i + flag.len()..]
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphanumeric() || c == '-')
    })
}

#[test]
fn every_flag_of_every_subcommand_is_on_the_page_that_documents_it() {
    let pages: &[(&[&str], &str)] = &[
        (&["run"], "docs/run.md"),
        (&["sweep"], "docs/sweeps.md"),
        (&["sweep", "merge"], "docs/sweeps.md"),
        (&["study"], "docs/sweeps.md"),
        (&["study", "timing"], "docs/sweeps.md"),
        (&["replay"], "docs/view.md"),
        (&["watch"], "docs/view.md"),
        (&["serve"], "docs/view.md"),
        (&["render"], "docs/view.md"),
        (&["host"], "docs/hosts.md"),
        (&["verify"], "docs/timing.md"),
        (&["keys", "init"], "docs/hosts.md"),
    ];
    let mut missing = Vec::new();
    for (command, page) in pages {
        let text = read(page);
        for f in flags_of(command) {
            if !names(&text, &f) {
                missing.push(format!("{} {f} (in {page})", command.join(" ")));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "flags missing from their page: {missing:#?}"
    );
}

/// A heading's anchor as GitHub makes it: lower case, punctuation dropped, spaces → `-`.
fn anchor(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == ' ' || *c == '-' || *c == '_')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

#[test]
fn every_link_of_the_readme_and_the_docs_leads_to_a_file_and_heading_that_exist() {
    let mut files = vec![PathBuf::from("README.md")];
    for e in std::fs::read_dir(root().join("docs")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "md") {
            files.push(p.strip_prefix(root()).unwrap().to_path_buf());
        }
    }
    assert!(files.len() > 5, "{files:?}");
    let mut broken = Vec::new();
    for f in &files {
        let text = read(f.to_str().unwrap());
        let dir = f.parent().unwrap_or(Path::new(""));
        for (i, _) in text.match_indices("](") {
            let rest = &text[i + 2..];
            let Some(end) = rest.find(')') else { continue };
            let target = &rest[..end];
            if target.contains("://") || target.starts_with("mailto:") {
                continue;
            }
            let (path, frag) = target.split_once('#').unwrap_or((target, ""));
            let file = if path.is_empty() {
                f.clone()
            } else {
                dir.join(path)
            };
            if !root().join(&file).is_file() {
                broken.push(format!("{}: {target} (no file)", f.display()));
                continue;
            }
            let has = frag.is_empty()
                || std::fs::read_to_string(root().join(&file))
                    .unwrap_or_default()
                    .lines()
                    .filter_map(|l| l.strip_prefix('#'))
                    .any(|h| anchor(h.trim_start_matches('#')) == frag);
            if !has {
                broken.push(format!("{}: {target} (no such heading)", f.display()));
            }
        }
    }
    assert!(broken.is_empty(), "broken links: {broken:#?}");
}

#[test]
fn the_readme_is_a_front_page_of_at_most_200_lines_whose_commands_exist() {
    let readme = read("README.md");
    let lines = readme.lines().count();
    assert!(lines <= 200, "README.md has {lines} lines");
    // Every `$S <subcommand>` of its examples is a subcommand of the supervisor.
    let help = supervisor().arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout).into_owned();
    let subcommands: Vec<&str> = help
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    let used: Vec<&str> = readme
        .lines()
        .filter_map(|l| l.trim_start().strip_prefix("$S "))
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert!(used.len() >= 5, "{used:?}");
    for u in used {
        assert!(
            subcommands.contains(&u),
            "README runs `{u}`: not in {subcommands:?}"
        );
    }
}
