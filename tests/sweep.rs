//! `supervisor sweep` and `supervisor plot` on a small grid.

use crate::common::*;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Checks that `text` is well-formed XML as far as elements go: one root, every start tag
/// closed in order, attributes quoted, nothing after the root. Returns the root's name.
fn well_formed_xml(text: &str) -> Result<String, String> {
    let mut rest = text.trim_start();
    if let Some(r) = rest.strip_prefix("<?xml") {
        rest = &r[r.find("?>").ok_or("unterminated XML declaration")? + 2..];
    }
    let mut stack: Vec<String> = Vec::new();
    let mut root = None;
    while let Some(lt) = rest.find('<') {
        let between = &rest[..lt];
        if stack.is_empty() && !between.trim().is_empty() {
            return Err(format!(
                "text outside the root: {:?}",
                &between[..between.len().min(40)]
            ));
        }
        if between.contains('&') {
            for (i, _) in between.match_indices('&') {
                let ent = &between[i..];
                let end = ent.find(';').ok_or("unterminated entity")?;
                let name = &ent[1..end];
                let known =
                    ["amp", "lt", "gt", "quot", "apos"].contains(&name) || name.starts_with('#');
                if !known {
                    return Err(format!("unknown entity &{name};"));
                }
            }
        }
        rest = &rest[lt..];
        if let Some(r) = rest.strip_prefix("<!--") {
            rest = &r[r.find("-->").ok_or("unterminated comment")? + 3..];
            continue;
        }
        let gt = {
            // The end of the tag, skipping quoted attribute values.
            let mut quote = None;
            let mut end = None;
            for (i, c) in rest.char_indices().skip(1) {
                match (quote, c) {
                    (None, '"' | '\'') => quote = Some(c),
                    (Some(q), c) if c == q => quote = None,
                    (None, '<') => return Err("'<' inside a tag".into()),
                    (None, '>') => {
                        end = Some(i);
                        break;
                    }
                    _ => {}
                }
            }
            end.ok_or("unterminated tag")?
        };
        let tag = &rest[1..gt];
        rest = &rest[gt + 1..];
        if let Some(name) = tag.strip_prefix('/') {
            let open = stack
                .pop()
                .ok_or_else(|| format!("</{name}> closes nothing"))?;
            if open != name.trim() {
                return Err(format!("<{open}> closed by </{name}>"));
            }
            if stack.is_empty() && !rest.trim().is_empty() {
                return Err("content after the root element".into());
            }
            continue;
        }
        let self_closing = tag.ends_with('/');
        let name: String = tag
            .trim_end_matches('/')
            .split_whitespace()
            .next()
            .unwrap_or("")
            .to_string();
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_alphanumeric() || "-_:.".contains(c))
        {
            return Err(format!("bad element name in <{tag}>"));
        }
        if stack.is_empty() {
            if root.is_some() {
                return Err("two root elements".into());
            }
            root = Some(name.clone());
        }
        if !self_closing {
            stack.push(name);
        } else if stack.is_empty() && !rest.trim().is_empty() {
            return Err("content after the root element".into());
        }
    }
    if !stack.is_empty() {
        return Err(format!("unclosed elements {stack:?}"));
    }
    root.ok_or_else(|| "no root element".into())
}

fn assert_valid_svg(p: &Path) {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert_eq!(
        well_formed_xml(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
        "svg",
        "{}",
        p.display()
    );
    assert!(
        text.contains("<text"),
        "{}: an SVG plot without any text (labels, legend)",
        p.display()
    );
}

/// A valid PNG of non-zero size: the signature, then the IHDR chunk; returns (w, h).
fn assert_valid_png(p: &Path) -> (u32, u32) {
    let b = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert!(b.len() > 33, "{}: too short for a PNG", p.display());
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{}: PNG signature",
        p.display()
    );
    assert_eq!(&b[12..16], b"IHDR", "{}: IHDR first", p.display());
    assert_eq!(
        &b[b.len() - 8..b.len() - 4],
        b"IEND",
        "{}: IEND last",
        p.display()
    );
    let w = u32::from_be_bytes(b[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(b[20..24].try_into().unwrap());
    assert!(w > 0 && h > 0);
    (w, h)
}

fn plot_files(dir: &Path) -> BTreeSet<PathBuf> {
    std::fs::read_dir(dir.join("plots"))
        .map(|rd| rd.flatten().map(|e| e.path()).collect())
        .unwrap_or_default()
}

#[test]
fn the_well_formedness_check_rejects_broken_xml() {
    assert_eq!(
        well_formed_xml("<?xml version=\"1.0\"?><svg a=\"1>2\"><g/><text>x &amp; y</text></svg>")
            .unwrap(),
        "svg"
    );
    for bad in [
        "<svg><g></svg>",
        "<svg></svg><svg></svg>",
        "<svg>",
        "<svg a=\"1></svg>",
        "<svg>&nbsp;</svg>",
        "x<svg/>",
    ] {
        assert!(well_formed_xml(bad).is_err(), "{bad:?} passed");
    }
}

#[test]
fn a_sweep_with_faults_gives_each_run_s_recovery_figures_from_its_summary() {
    let dir = scratch("sweep-faults");
    let (cfg, out) = (dir.join("faults.toml"), dir.join("results"));
    std::fs::write(
        &cfg,
        "[[faults.schedule]]\nkind = \"partition\"\nline = { x = 0.0 }\nat = 5\nfor = 40\n\
         [[faults.schedule]]\nkind = \"mute\"\nrobots = [1]\nat = 50\nfor = 10\n",
    )
    .unwrap();
    let o = run(&[
        "sweep",
        "--config",
        cfg.to_str().unwrap(),
        "--algorithms",
        "improved",
        "--sizes",
        "12,20",
        "--alphas",
        "2",
        "--placements",
        "2",
        "--repetitions",
        "1",
        "--steps",
        "80",
        "--transport",
        "inproc",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = csv_columns(
        &out.join("sweep.csv"),
        &[
            "dir",
            "faults",
            "heal_ticks_max",
            "fault_min_connected",
            "fault_lost_max",
        ],
    );
    assert_eq!(rows.len(), 4);
    for r in rows {
        let rec = summary(&out.join(&r[0]))["recovery"]
            .as_array()
            .unwrap()
            .clone();
        assert_eq!(r[1], rec.len().to_string());
        assert_eq!(rec.len(), 2, "{}: {rec:?}", r[0]);
        let least = rec.iter().filter_map(|f| f["min_connected"].as_u64()).min();
        let most = rec.iter().map(|f| f["lost"].as_u64().unwrap()).max();
        assert_eq!(
            r[3],
            least.map_or(String::new(), |v| v.to_string()),
            "{}",
            r[0]
        );
        assert_eq!(
            r[4],
            most.map_or(String::new(), |v| v.to_string()),
            "{}",
            r[0]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A scenario's radio log and trace, in a sweep, are each run's own, in its folder: one
/// path for all would have the runs (two at a time) write over one another.
#[test]
fn a_sweep_gives_each_run_its_own_radio_log_and_trace_in_its_folder() {
    let dir = scratch("sweep-own-logs");
    std::fs::write(
        dir.join("logs.toml"),
        "radio_log = \"radio.csv\"\ntrace = \"trace.json\"\n[asynchronous]\nradio_loss = 0.2\n",
    )
    .unwrap();
    let o = supervisor()
        .current_dir(&dir)
        .args([
            "sweep",
            "--config",
            "logs.toml",
            "--algorithms",
            "improved",
            "--sizes",
            "6,9",
            "--alphas",
            "2",
            "--placements",
            "1",
            "--repetitions",
            "2",
            "--steps",
            "30",
            "--jobs",
            "2",
            "--transport",
            "inproc",
            "--no-plots",
            "--out",
            "results",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for stray in ["radio.csv", "trace.json"] {
        assert!(
            !dir.join(stray).exists(),
            "{stray} written beside the config"
        );
    }
    let rows = csv_columns(&dir.join("results/sweep.csv"), &["dir"]);
    assert_eq!(rows.len(), 4);
    for r in rows {
        let run = dir.join("results").join(&r[0]);
        // Each log holds exactly its own run's losses, tick by tick as metrics.csv counts.
        let lost = csv_rows(&run.join("radio.csv"))
            .iter()
            .filter(|row| &row[4] == "lost")
            .count();
        let dropped: u64 = metric_column(&run, "dropped_broadcasts").iter().sum();
        assert!(lost > 0, "{}: nothing lost at 0.2", r[0]);
        assert_eq!(lost as u64, dropped, "{}", r[0]);
        let trace: serde_json::Value =
            serde_json::from_slice(&std::fs::read(run.join("trace.json")).unwrap())
                .unwrap_or_else(|e| panic!("{}: trace.json: {e}", r[0]));
        assert!(trace.is_object() || trace.is_array(), "{}", r[0]);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_small_sweep_writes_one_row_per_run_and_plots_that_plot_redraws_identically() {
    let dir = scratch("sweep");
    let out = dir.join("results");
    let o = run(&[
        "sweep",
        "--algorithms",
        "alpha,improved",
        "--sizes",
        "5,8",
        "--alphas",
        "1-2",
        "--placements",
        "2",
        "--repetitions",
        "1",
        "--steps",
        "40",
        "--seed",
        "11",
        "--transport",
        "inproc",
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "sweep failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );

    // One row per run: 2 algorithms × 2 sizes × 2 α × 2 placements × 1 repetition.
    let text = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    for c in [
        "algorithm",
        "robots",
        "alpha",
        "beta",
        "placement",
        "repetition",
        "seed",
        "final_subswarms",
        "final_connected",
        "final_distance",
        "time_to_stabilise",
        "time_to_settle",
        "mean_speed",
        "faults",
        "heal_ticks_max",
        "fault_min_connected",
        "fault_lost_max",
    ] {
        assert!(
            header.contains(&c),
            "sweep.csv lacks column {c}: {header:?}"
        );
    }
    let col = |name: &str| header.iter().position(|c| *c == name).unwrap();
    let rows = csv_rows(&out.join("sweep.csv"));
    assert_eq!(rows.len(), 16);
    let mut keys = BTreeSet::new();
    for r in &rows {
        let key = (
            r[col("algorithm")].to_string(),
            r[col("robots")].parse::<u32>().unwrap(),
            r[col("alpha")].parse::<u32>().unwrap(),
            r[col("placement")].parse::<u32>().unwrap(),
        );
        assert_eq!(&r[col("repetition")], "0");
        assert_eq!(&r[col("reason")], "completed");
        assert_eq!(&r[col("transport")], "inproc");
        assert_eq!((&r[col("faults")], &r[col("heal_ticks_max")]), ("0", ""));
        assert_eq!(
            (&r[col("fault_min_connected")], &r[col("fault_lost_max")]),
            ("", "")
        );
        // Seed S + p·K + k with S = 11, K = 1.
        assert_eq!(
            r[col("seed")].parse::<u64>().unwrap(),
            11 + u64::from(key.3)
        );
        // The row's numbers are the run's: its folder, its scenario, its last metrics row.
        let run_dir = out.join(&r[col("dir")]);
        let scenario = std::fs::read_to_string(run_dir.join("scenario.toml")).unwrap();
        assert!(
            scenario.contains(&format!("robots = {}", key.1)),
            "{scenario}"
        );
        assert!(
            scenario.contains(&format!("alpha = {}", key.2)),
            "{scenario}"
        );
        assert!(
            scenario.contains(&format!("algorithm = \"{}\"", key.0)),
            "{scenario}"
        );
        let m = csv_rows(&run_dir.join("metrics.csv"));
        assert_eq!(m.len(), 41, "ticks 0..=40");
        let last = m.last().unwrap();
        assert_eq!(&r[col("final_connected")], &last[2]);
        assert_eq!(&r[col("final_subswarms")], &last[3]);
        assert_eq!(
            r[col("final_distance")].parse::<f64>().unwrap(),
            last[4].parse::<f64>().unwrap()
        );
        let speed: f64 = r[col("mean_speed")].parse().unwrap();
        assert!((speed - last[4].parse::<f64>().unwrap() / 40.0).abs() < 1e-12);
        let t: u64 = r[col("time_to_stabilise")].parse().unwrap();
        assert!(t <= 40);
        // From that tick on nothing changes, and just before it something did.
        let cs: Vec<(&str, &str)> = m
            .iter()
            .map(|x| (x.get(2).unwrap(), x.get(3).unwrap()))
            .collect();
        assert!(cs[t as usize..].iter().all(|&v| v == cs[40]));
        if t > 0 {
            assert_ne!(cs[t as usize - 1], cs[40]);
        }
        assert!(keys.insert(key), "duplicate run");
    }
    let expected: BTreeSet<_> = ["alpha", "improved"]
        .iter()
        .flat_map(|a| {
            [5u32, 8].into_iter().flat_map(move |n| {
                [1u32, 2].into_iter().flat_map(move |al| {
                    [0u32, 1]
                        .into_iter()
                        .map(move |p| (a.to_string(), n, al, p))
                })
            })
        })
        .collect();
    assert_eq!(keys, expected);
    assert!(out.join("means.csv").is_file() && out.join("sweep.json").is_file());
    assert_eq!(
        csv_rows(&out.join("means.csv")).len(),
        8,
        "one line per (algorithm, size, α)"
    );

    // The plots: for each (algorithm, size), the four figures as SVG and PNG.
    let files = plot_files(&out);
    for alg in ["alpha", "improved"] {
        for n in [5, 8] {
            for kind in ["connected", "subswarms", "dual", "distance"] {
                for ext in ["svg", "png"] {
                    let f = out
                        .join("plots")
                        .join(format!("{kind}_{alg}_n{n}_ca-on_noise-none.{ext}"));
                    assert!(
                        files.contains(&f),
                        "missing {}; have {files:?}",
                        f.display()
                    );
                }
            }
        }
    }
    assert_eq!(files.len(), 2 * 2 * 4 * 2, "{files:?}");
    let mut before = Vec::new();
    for f in &files {
        if f.extension().is_some_and(|e| e == "svg") {
            assert_valid_svg(f);
        } else {
            assert_eq!(assert_valid_png(f), (1100, 640));
        }
        before.push((f.clone(), std::fs::read(f).unwrap()));
    }
    let dual =
        std::fs::read_to_string(out.join("plots/dual_improved_n8_ca-on_noise-none.svg")).unwrap();
    for label in [
        "α = 1",
        "α = 2",
        "time (ticks)",
        "connected robots",
        "sub-swarms",
    ] {
        assert!(dual.contains(label), "the dual plot lacks {label:?}");
    }

    // `supervisor plot DIR` redraws them from the folder alone, byte for byte.
    std::fs::remove_dir_all(out.join("plots")).unwrap();
    let o = run(&["plot", out.to_str().unwrap()]);
    assert!(
        o.status.success(),
        "plot failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(plot_files(&out), files);
    for (f, bytes) in before {
        assert!(
            std::fs::read(&f).unwrap() == bytes,
            "{} differs when redrawn",
            f.display()
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_sweep_flags_exit_2_naming_the_flag_and_start_nothing() {
    let dir = scratch("sweep-bad");
    let out = dir.join("never");
    let o = out.to_str().unwrap();
    for (args, flag) in [
        (vec!["--alphas", "3-1"], "--alphas"),
        (vec!["--alphas", "0"], "--alphas"),
        (vec!["--sizes", "x"], "--sizes"),
        (vec!["--algorithms", "alpha,gamma"], "--algorithms"),
        (vec!["--jobs", "0"], "--jobs"),
        (vec!["--placements", "0"], "--placements"),
        (vec!["--noise", "thesis:150"], "--noise"),
        (
            vec!["--collision-avoidance", "maybe"],
            "--collision-avoidance",
        ),
        (
            vec!["--algorithms", "improved", "--sizes", "3", "--alphas", "5"],
            "--alphas",
        ),
    ] {
        let mut full = vec!["sweep"];
        full.extend(&args);
        full.extend(["--out", o]);
        let r = run(&full);
        assert_eq!(r.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(
            err.contains(flag),
            "{args:?}: message does not name {flag}: {err}"
        );
        assert!(!out.exists(), "{args:?} created the results folder");
    }
    // A folder that is not a sweep's.
    let r = run(&["plot", dir.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("sweep.csv"));
    // A hand-edited sweep.csv: a field that is no number, a column gone.
    let header = supervisor_sweep_columns().join(",");
    let mut row: Vec<&str> = vec!["1"; supervisor_sweep_columns().len()];
    row[1] = "ten";
    let csv = dir.join("sweep.csv");
    for (text, says) in [
        (
            format!("{header}\n{}\n", row.join(",")),
            "row 2: robots = \"ten\"",
        ),
        (header.replace("alpha,", "") + "\n", "no column alpha"),
    ] {
        std::fs::write(&csv, text).unwrap();
        let r = run(&["plot", dir.to_str().unwrap()]);
        assert_eq!(r.status.code(), Some(2), "{says}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains("sweep.csv") && err.contains(says), "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_interrupted_sweep_starts_no_new_run_and_writes_sweep_csv_for_what_ran() {
    let dir = scratch("sweep-stop");
    let out = dir.join("results");
    // 210 runs, one at a time: far more than can finish before the signal.
    let mut sup = Running::start(&[
        "sweep",
        "--algorithms",
        "improved",
        "--sizes",
        "8",
        "--alphas",
        "1-7",
        "--placements",
        "10",
        "--repetitions",
        "3",
        "--steps",
        "300",
        "--transport",
        "inproc",
        "--jobs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    let finished = || {
        std::fs::read_dir(out.join("runs"))
            .map(|rd| {
                rd.flatten()
                    .filter(|e| e.path().join("summary.json").is_file())
                    .count()
            })
            .unwrap_or(0)
    };
    eventually(
        "two runs have finished",
        std::time::Duration::from_secs(60),
        || finished() >= 2,
    );
    let status = sup.stop(nix::sys::signal::Signal::SIGINT);
    assert_eq!(status.code(), Some(130), "an interrupted sweep exits 130");
    let rows = csv_rows(&out.join("sweep.csv"));
    let on_disk = std::fs::read_dir(out.join("runs")).unwrap().count();
    assert!(rows.len() >= 2 && rows.len() < 210, "{} rows", rows.len());
    assert_eq!(
        on_disk,
        rows.len(),
        "every run started is in sweep.csv, and none started after the signal"
    );
    let header = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let cols: Vec<&str> = header.lines().next().unwrap().split(',').collect();
    let reason = cols.iter().position(|c| *c == "reason").unwrap();
    let completed = rows.iter().filter(|r| &r[reason] == "completed").count();
    assert!(completed >= 2);
    assert!(rows
        .iter()
        .all(|r| &r[reason] == "completed" || &r[reason] == "interrupted"));
    assert!(
        rows.len() - completed <= 1,
        "with --jobs 1 at most one run is cut short"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `supervisor args` with a watchdog: killed (and the test failed) after 60 s.
fn run_bounded(args: &[&str]) -> std::process::Output {
    let mut c = supervisor();
    c.args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let mut child = c.spawn().expect("starting supervisor");
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > std::time::Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("supervisor {args:?} did not exit within 60 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn sweeps_and_studies_past_the_run_limit_exit_2_naming_the_flags_and_write_nothing() {
    let dir = scratch("sweep-huge");
    let out = dir.join("never");
    let o = out.to_str().unwrap();
    for (args, flags) in [
        (
            vec!["sweep", "--repetitions", "4294967295"],
            &["--repetitions", "--placements"][..],
        ),
        (
            vec!["sweep", "--placements", "4294967295"],
            &["--placements", "--repetitions"][..],
        ),
        (
            vec![
                "study",
                "timing",
                "--parameter",
                "jitter",
                "--values",
                "0,0.1",
                "--repetitions",
                "4294967295",
            ],
            &["--repetitions", "--values"][..],
        ),
    ] {
        let mut full = args.clone();
        full.extend(["--out", o]);
        let r = run_bounded(&full);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        for flag in flags {
            assert!(err.contains(flag), "{args:?}: does not name {flag}: {err}");
        }
        assert!(err.contains("100000"), "{args:?}: no limit named: {err}");
        assert!(!out.exists(), "{args:?} created the results folder");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The columns of `path` (a CSV file) named in `keep`, row by row.
fn columns(path: &Path, keep: &[&str]) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at: Vec<usize> = keep
        .iter()
        .map(|k| header.iter().position(|h| h == k).unwrap())
        .collect();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            at.iter().map(|&i| f[i].to_string()).collect()
        })
        .collect()
}

#[test]
fn a_sweep_run_in_three_shards_and_merged_equals_the_unsharded_sweep() {
    let dir = scratch("sweep-shard");
    let grid = [
        "sweep",
        "--algorithms",
        "alpha,improved",
        "--sizes",
        "5,8",
        "--alphas",
        "1-2",
        "--placements",
        "2",
        "--repetitions",
        "1",
        "--steps",
        "40",
        "--seed",
        "11",
        "--jobs",
        "1",
        "--no-plots",
    ];
    let at = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let with = |extra: &[&str]| -> Vec<String> {
        grid.iter().chain(extra).map(|s| s.to_string()).collect()
    };
    let whole = with(&["--out", &at("whole")]);
    assert!(run(&whole.iter().map(String::as_str).collect::<Vec<_>>())
        .status
        .success());
    // The three parts at once, as three machines would run them.
    let mut parts: Vec<_> = (1..=3)
        .map(|i| {
            let shard = format!("{i}/3");
            let mut c = supervisor();
            c.args(with(&[
                "--shard",
                &shard,
                "--out",
                &at(&format!("part{i}")),
            ]));
            c.stdout(std::process::Stdio::null());
            c.spawn().unwrap()
        })
        .collect();
    for p in &mut parts {
        assert!(p.wait().unwrap().success());
    }
    let counts: Vec<usize> = (1..=3)
        .map(|i| csv_rows(&dir.join(format!("part{i}/sweep.csv"))).len())
        .collect();
    assert_eq!(counts, [6, 5, 5], "16 runs dealt out over 3 parts");

    let merged = at("merged");
    let o = run(&[
        "sweep",
        "merge",
        &at("part3"),
        &at("part1"),
        &at("part2"),
        "--out",
        &merged,
    ]);
    assert!(o.status.success());
    let merged = PathBuf::from(merged);
    let whole = dir.join("whole");
    // Every column but the run's wall time, in the same order.
    let results: Vec<&str> = supervisor_sweep_columns()
        .into_iter()
        .filter(|c| *c != "wall_seconds")
        .collect();
    let a = columns(&whole.join("sweep.csv"), &results);
    assert_eq!(a.len(), 16);
    assert_eq!(a, columns(&merged.join("sweep.csv"), &results));
    assert_eq!(
        std::fs::read(whole.join("means.csv")).unwrap(),
        std::fs::read(merged.join("means.csv")).unwrap(),
        "means.csv differs"
    );
    let names = |d: &Path| -> BTreeSet<_> {
        std::fs::read_dir(d.join("runs"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect()
    };
    assert_eq!(names(&whole), names(&merged));
    for name in names(&whole) {
        let m = |d: &Path| {
            columns(
                &d.join("runs").join(&name).join("metrics.csv"),
                &["tick", "alive", "connected", "subswarms", "distance"],
            )
        };
        assert_eq!(m(&whole), m(&merged), "{name:?}");
    }
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(merged.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(meta["runs_completed"], 16);

    // Merges that must be refused, writing nothing.
    // A part of another grid (seed 12), and a part that lost a row.
    let mut other = with(&["--shard", "2/3", "--out", &at("other")]);
    let seed = other.iter().position(|a| a == "11").unwrap();
    other[seed] = "12".into();
    assert!(run(&other.iter().map(String::as_str).collect::<Vec<_>>())
        .status
        .success());
    let short = dir.join("short");
    std::fs::create_dir_all(&short).unwrap();
    std::fs::copy(dir.join("part2/sweep.json"), short.join("sweep.json")).unwrap();
    let text = std::fs::read_to_string(dir.join("part2/sweep.csv")).unwrap();
    let kept: Vec<&str> = text.lines().take(text.lines().count() - 1).collect();
    std::fs::write(short.join("sweep.csv"), kept.join("\n") + "\n").unwrap();
    // A part whose run folder is gone: found before anything is written.
    let lost = dir.join("lost");
    std::fs::create_dir_all(lost.join("runs")).unwrap();
    for f in ["sweep.json", "sweep.csv"] {
        std::fs::copy(dir.join("part2").join(f), lost.join(f)).unwrap();
    }
    let gone = csv_rows(&dir.join("part2/sweep.csv"))[1]
        .get(
            supervisor_sweep_columns()
                .iter()
                .position(|c| *c == "dir")
                .unwrap(),
        )
        .unwrap()
        .to_string();
    for e in std::fs::read_dir(dir.join("part2/runs")).unwrap().flatten() {
        if !gone.ends_with(&*e.file_name().to_string_lossy()) {
            let copied = std::process::Command::new("cp")
                .arg("-a")
                .arg(e.path())
                .arg(lost.join("runs"))
                .status()
                .unwrap();
            assert!(copied.success());
        }
    }
    let never = at("never");
    for (parts, says) in [
        (vec![at("part1"), at("lost"), at("part3")], "does not exist"),
        (vec![at("part1"), at("short"), at("part3")], "4 rows"),
        (vec![at("part1"), at("part3")], "2/3"),
        (
            vec![at("part1"), at("other"), at("part3")],
            "different sweeps",
        ),
        (vec![at("part1"), at("part1"), at("part2")], "both part 1/3"),
        (vec![at("whole")], "shard"),
    ] {
        let mut args = vec!["sweep".to_string(), "merge".into()];
        args.extend(parts.iter().cloned());
        args.extend(["--out".into(), never.clone()]);
        let r = run(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(r.status.code(), Some(2), "{parts:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(says), "{parts:?}: {err}");
        assert!(!Path::new(&never).exists());
    }
    let hidden: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(hidden.is_empty(), "a failed merge left {hidden:?}");
    // Without --out: a sweep-merge folder under runs/ of the current folder.
    let o = supervisor()
        .current_dir(&dir)
        .args([
            "sweep",
            "merge",
            &at("part1"),
            &at("part2"),
            &at("part3"),
            "--no-plots",
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    let made: Vec<String> = std::fs::read_dir(dir.join("runs"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        made.len() == 1 && made[0].starts_with("sweep-merge-"),
        "{made:?}"
    );
    // A part beyond the grid's 16 runs would be empty; a negative part is a bad part.
    for bad in ["0/3", "4/3", "1/0", "x", "-1/3", "17/20"] {
        let r = run(&with(&["--shard", bad, "--out", &never])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>());
        assert_eq!(r.status.code(), Some(2), "{bad}");
        assert!(String::from_utf8_lossy(&r.stderr).contains("--shard"));
        assert!(!Path::new(&never).exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The header of `sweep.csv`, as the supervisor writes it.
fn supervisor_sweep_columns() -> Vec<&'static str> {
    supervisor::lab::sweep_csv::columns().to_vec()
}

/// `supervisor study` over a fault setting: each run's recovery columns are its
/// summary.json's, a rate of 0 has no fault, and the recovery plot is drawn.
#[test]
fn a_study_of_the_chaos_kill_rate_measures_recovery_per_value_and_plots_it() {
    let dir = scratch("study-chaos");
    let out = dir.join("s");
    let o = run_bounded(&[
        "study",
        "--parameter",
        "faults.chaos_kill_rate",
        "--values",
        "0,0.01",
        "--repetitions",
        "2",
        "--robots",
        "8",
        "--steps",
        "80",
        "--transport",
        "iceoryx2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let recovery = [
        "faults",
        "heal_ticks_median",
        "heal_ticks_max",
        "never_healed",
        "min_connected_median",
        "lost_median",
    ];
    let mut keep = vec!["parameter", "value", "reason", "dir"];
    keep.extend(recovery);
    let runs = csv_columns(&out.join("study.csv"), &keep);
    assert_eq!(runs.len(), 4);
    for r in &runs {
        assert_eq!(
            (r[0].as_str(), r[2].as_str()),
            ("faults.chaos_kill_rate", "completed")
        );
        let faults = summary(&out.join(&r[3]))["recovery"]
            .as_array()
            .unwrap()
            .clone();
        assert_eq!(
            r[4],
            faults.len().to_string(),
            "{r:?}: the summary's faults"
        );
        let healed: Vec<u64> = faults
            .iter()
            .filter_map(|f| f["heal_ticks"].as_u64())
            .collect();
        assert_eq!(
            r[6],
            healed.iter().max().map_or(String::new(), |m| m.to_string()),
            "{r:?}"
        );
        assert_eq!(r[7], (faults.len() - healed.len()).to_string(), "{r:?}");
        if r[1] == "0" {
            assert_eq!(&r[4..], ["0", "", "", "0", "", ""], "no fault at rate 0");
        }
    }
    let values = csv_columns(
        &out.join("values.csv"),
        &[&["value", "runs"][..], &recovery].concat(),
    );
    assert_eq!(values.len(), 2);
    assert_eq!(values[0][..3], ["0", "2", "0"]);
    let (value, faults) = (&values[1][0], values[1][2].parse::<usize>().unwrap());
    assert_eq!(value, "0.01");
    assert!(
        faults > 0,
        "8 robots at 1 % a tick over 80 ticks: {values:?}"
    );
    assert!(
        !values[1][6].is_empty(),
        "a min_connected median: {values:?}"
    );
    assert!(!values[1][7].is_empty(), "a lost median: {values:?}");
    let md = std::fs::read_to_string(out.join("values.md")).unwrap();
    assert!(
        md.contains("| heal_ticks_median |") && md.contains("| 0.01 |"),
        "{md}"
    );
    let plots = out.join("plots");
    let svg = plots.join("recovery_vs_faults_chaos_kill_rate.svg");
    assert_valid_svg(&svg);
    let text = std::fs::read_to_string(&svg).unwrap();
    for series in [
        "self-heal time",
        "robots lost for good",
        "median over faults",
    ] {
        assert!(text.contains(series), "{}: no {series}", svg.display());
    }
    assert!(
        text.contains("<circle"),
        "{}: no point drawn",
        svg.display()
    );
    assert_eq!(
        assert_valid_png(&plots.join("recovery_vs_faults_chaos_kill_rate.png")),
        (1000, 1060)
    );
    // `study plot` redraws it from the folder (recovery read back from each summary.json).
    std::fs::remove_file(&svg).unwrap();
    let o = run_bounded(&["study", "plot", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read_to_string(&svg).unwrap(), text);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A loss model is a text value: the study runs it and plots it on a categorical axis.
#[test]
fn a_study_of_loss_models_runs_text_values_in_the_order_given() {
    let dir = scratch("study-loss-models");
    let out = dir.join("s");
    let o = run_bounded(&[
        "study",
        "--parameter",
        "asynchronous.radio_loss",
        "--values",
        "ge:0.05,0.3,0,1;0.2",
        "--repetitions",
        "1",
        "--robots",
        "6",
        "--steps",
        "40",
        "--transport",
        "inproc",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = csv_columns(&out.join("study.csv"), &["value", "radio_loss", "reason"]);
    assert_eq!(
        rows,
        [
            ["ge:0.05,0.3,0,1", "ge:0.05,0.3,0,1", "completed"],
            ["0.2", "0.2", "completed"]
        ]
    );
    let svg = out.join("plots/subswarms_vs_asynchronous_radio_loss.svg");
    assert_valid_svg(&svg);
    let text = std::fs::read_to_string(&svg).unwrap();
    // Each text element's content stands on the line after its tag; the values label
    // the x axis (one row of texts) in the order given, left to right.
    let lines: Vec<&str> = text.lines().collect();
    let attr = |tag: &str, name: &str| -> f64 {
        let at = format!(" {name}=\"");
        let v = &tag[tag.find(&at).expect("a text's position") + at.len()..];
        v[..v.find('"').unwrap()].parse().unwrap()
    };
    let placed = |label: &str| -> Vec<(f64, f64)> {
        (1..lines.len())
            .filter(|&i| lines[i].trim() == label)
            .map(|i| (attr(lines[i - 1], "x"), attr(lines[i - 1], "y")))
            .collect()
    };
    let ge = placed("ge:0.05,0.3,0,1");
    assert_eq!(ge.len(), 1, "{}: the model labels the axis", svg.display());
    let (x, y) = ge[0];
    assert!(
        placed("0.2").iter().any(|&(x2, y2)| y2 == y && x2 > x),
        "{}: 0.2 labels the axis right of the model",
        svg.display()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A name that is no setting, a file-only setting and a value out of the setting's range
/// exit 2 naming the argument and the setting, before anything is written.
#[test]
fn a_study_of_a_bad_parameter_or_value_exits_2_naming_it() {
    let dir = scratch("study-bad");
    let out = dir.join("never");
    let o = out.to_str().unwrap();
    for (args, names) in [
        (
            &["--parameter", "faults.nope", "--values", "0"][..],
            &["--parameter", "faults.nope"][..],
        ),
        (
            &["--parameter", "faults.schedule", "--values", "0"],
            &["--parameter", "faults.schedule"],
        ),
        (
            &["--parameter", "faults.chaos_kill_rate", "--values", "0,2"],
            &["--values", "faults.chaos_kill_rate"],
        ),
        (
            &[
                "--parameter",
                "asynchronous.radio_loss",
                "--values",
                "0,bursty",
            ],
            &["--values", "asynchronous.radio_loss"],
        ),
    ] {
        let mut full = vec!["study"];
        full.extend(args);
        full.extend(["--robots", "4", "--steps", "5", "--out", o]);
        let r = run_bounded(&full);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        for n in names {
            assert!(err.contains(n), "{args:?}: does not name {n}: {err}");
        }
        assert!(!out.exists(), "{args:?} created the results folder");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
