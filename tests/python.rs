//! The Python door: Python controllers over both transports and both timings, mixed
//! fleets, and every way a Python controller can go wrong.

use crate::common::*;
use std::path::{Path, PathBuf};

/// A file in the project's `examples/python/`.
fn example(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .join("examples/python")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

/// Writes `text` to `dir/name` and returns the path.
fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// `events.csv` rows as (tick, robot, kind, cause).
fn events(dir: &Path) -> Vec<(u64, String, String, String)> {
    csv_rows(&dir.join("events.csv"))
        .iter()
        .map(|r| (r[0].parse().unwrap(), r[2].into(), r[3].into(), r[4].into()))
        .collect()
}

#[test]
fn the_python_grid_alpha_gives_poses_byte_identical_to_the_rust_alpha_over_both_transports() {
    let dir = scratch("py-alpha");
    let python = format!("python:{}", example("alpha_grid.py"));
    for (seed, extra) in [
        ("7", &[][..]),
        (
            "3",
            &["--alpha", "2", "--noise", "thesis:10", "--control", "N@60"][..],
        ),
    ] {
        let base = ["--robots", "20", "--steps", "150", "--seed", seed];
        let with = |algorithm: &str| {
            let mut a: Vec<String> = base.iter().map(|s| s.to_string()).collect();
            a.extend(extra.iter().map(|s| s.to_string()));
            a.extend(["--algorithm".into(), algorithm.to_string()]);
            a
        };
        let rust = with("alpha");
        let py = with(&python);
        let rust: Vec<&str> = rust.iter().map(String::as_str).collect();
        let py: Vec<&str> = py.iter().map(String::as_str).collect();
        let reference = poses_of_run(&rust, "inproc", &dir.join(format!("rust-{seed}")));
        for transport in ["inproc", "iceoryx2"] {
            let out = dir.join(format!("py-{transport}-{seed}"));
            let poses = poses_of_run(&py, transport, &out);
            assert!(
                poses == reference,
                "seed {seed}: Python alpha over {transport} differs from Rust alpha"
            );
            let s = summary(&out);
            assert_eq!(s["algorithm"], format!("{python}:AlphaGrid"));
            assert_eq!(s["invalid_samples"]["action"], 0);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_mixed_fleet_of_python_and_rust_robots_shares_one_run() {
    let dir = scratch("py-mixed");
    // Robots 1, 4 and 6 run the Python port, the rest the Rust alpha: the same
    // controller either way, so the poses are those of an all-Rust run.
    let cfg = write(
        &dir,
        "mixed.toml",
        &format!(
            "robots = 8\nsteps = 120\nseed = 5\nalgorithm = \"alpha\"\n\n[[overrides]]\nrobots = [1, 4, 6]\nalgorithm = \"python:{}\"\n",
            example("alpha_grid.py")
        ),
    );
    let out = dir.join("mixed");
    let mixed = poses_of_run(&["--config", cfg.to_str().unwrap()], "iceoryx2", &out);
    let all_rust = poses_of_run(
        &[
            "--robots",
            "8",
            "--steps",
            "120",
            "--seed",
            "5",
            "--algorithm",
            "alpha",
        ],
        "iceoryx2",
        &dir.join("rust"),
    );
    assert!(mixed == all_rust, "the mixed fleet's poses differ");
    let inproc = poses_of_run(
        &["--config", cfg.to_str().unwrap()],
        "inproc",
        &dir.join("in"),
    );
    assert!(
        inproc == mixed,
        "the mixed fleet differs between transports"
    );
    // The scenario written beside the results names the override, resolved.
    let written = std::fs::read_to_string(out.join("scenario.toml")).unwrap();
    assert!(
        written.contains("[[overrides]]") && written.contains("AlphaGrid"),
        "{written}"
    );

    // A non-grid mixed fleet: improved with two Python huddlers, seeded, reproducible
    // and identical across transports.
    let cfg = write(
        &dir,
        "huddle.toml",
        &format!(
            "robots = 10\nsteps = 100\nseed = 9\nalgorithm = \"improved\"\n\n[[overrides]]\nrobots = [2, 7]\nalgorithm = \"python:{}\"\n",
            example("huddle.py")
        ),
    );
    let a = poses_of_run(
        &["--config", cfg.to_str().unwrap()],
        "iceoryx2",
        &dir.join("h1"),
    );
    let b = poses_of_run(
        &["--config", cfg.to_str().unwrap()],
        "inproc",
        &dir.join("h2"),
    );
    assert!(
        a == b,
        "a seeded Python controller differs between transports"
    );

    // Grid and non-grid controllers cannot share a run: the medium moves all one way.
    let bad = write(
        &dir,
        "bad.toml",
        &format!(
            "robots = 8\nalgorithm = \"improved\"\n\n[[overrides]]\nrobots = [1]\nalgorithm = \"python:{}\"\n",
            example("alpha_grid.py")
        ),
    );
    let o = run(&[
        "run",
        "--config",
        bad.to_str().unwrap(),
        "--out",
        dir.join("never").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("overrides.algorithm"));
    assert!(!dir.join("never").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Whether process `pid` has libpython mapped.
fn maps_libpython(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/maps"))
        .unwrap_or_else(|e| panic!("/proc/{pid}/maps: {e}"))
        .contains("libpython")
}

#[test]
fn only_the_python_robots_of_a_mixed_fleet_run_robot_agent_python_and_load_libpython() {
    let dir = scratch("py-binaries");
    let cfg = write(
        &dir,
        "mixed.toml",
        &format!(
            "robots = 6\nseed = 5\nalgorithm = \"alpha\"\n\n[[overrides]]\nrobots = [1, 4]\nalgorithm = \"python:{}\"\n",
            example("alpha_grid.py")
        ),
    );
    let out = dir.join("run");
    let mut sup = Running::start(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--steps",
        "1000000",
        "--out",
        out.to_str().unwrap(),
    ]);
    // Ticks recorded: every robot said hello, so each has loaded all it links.
    sup.wait_for_rows(5);
    let pids = robot_pids(sup.pid());
    assert_eq!(pids.len(), 6, "{pids:?}");
    let names: std::collections::BTreeMap<u32, String> =
        children_of_run(sup.pid()).into_iter().collect();
    for (id, pid) in &pids {
        let python = [1, 4].contains(id);
        let want = if python {
            "robot-agent-python"
        } else {
            "robot-agent"
        };
        assert_eq!(names[pid], want, "robot {id}");
        assert_eq!(
            maps_libpython(*pid),
            python,
            "robot {id} ({want}) and libpython"
        );
    }
    sup.stop(nix::sys::signal::Signal::SIGTERM);
    assert_nothing_left(sup.pid());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_python_scenario_without_robot_agent_python_exits_2_naming_it() {
    let dir = scratch("py-no-binary");
    let bins = dir.join("bin");
    std::fs::create_dir_all(&bins).unwrap();
    for b in ["radio-medium", "robot-agent"] {
        std::os::unix::fs::symlink(bin_dir().join(b), bins.join(b)).unwrap();
    }
    let with = |algorithm: &str, out: &str| {
        run(&[
            "run",
            "--robots",
            "3",
            "--steps",
            "5",
            "--algorithm",
            algorithm,
            "--bin-dir",
            bins.to_str().unwrap(),
            "--out",
            dir.join(out).to_str().unwrap(),
        ])
    };
    let o = with(&format!("python:{}", example("alpha_grid.py")), "never");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&bins.join("robot-agent-python").display().to_string()),
        "{err}"
    );
    assert!(!dir.join("never").exists());
    // A fleet of Rust controllers does not need it.
    assert!(with("alpha", "rust").status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_build_without_the_python_door_runs_rust_robots_without_libpython_and_refuses_python_naming_the_build(
) {
    // What a plain `cargo build` makes: the front page's main job.
    let bins = bin_dir_without_python();
    let dir = scratch("py-not-built");
    let plain = |args: &[&str]| {
        let mut c = std::process::Command::new(bins.join("supervisor"));
        c.env("SWARM_BIN_DIR", bins).args(args);
        c
    };
    for transport in ["iceoryx2", "inproc"] {
        let out = dir.join(transport);
        let o = plain(&[
            "run",
            "--robots",
            "3",
            "--steps",
            "5",
            "--transport",
            transport,
            "--algorithm",
            &format!("python:{}", example("alpha_grid.py")),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{transport}: {err}");
        assert!(err.contains("no Python door"), "{transport}: {err}");
        assert!(
            err.contains("cargo build --release --features python"),
            "{transport}: {err}"
        );
        assert!(!out.exists(), "{transport}: nothing is written");
    }
    // Rust robots run, and nothing of the run maps libpython.
    let out = dir.join("rust");
    let mut sup = Running::spawn(plain(&[
        "run",
        "--robots",
        "3",
        "--steps",
        "1000000",
        "--out",
        out.to_str().unwrap(),
    ]));
    sup.wait_for_rows(3);
    let mut pids: Vec<u32> = children_of_run(sup.pid())
        .into_iter()
        .map(|(p, _)| p)
        .collect();
    pids.push(sup.pid());
    assert!(pids.len() >= 5, "supervisor, medium and 3 robots: {pids:?}");
    for pid in pids {
        assert!(!maps_libpython(pid), "pid {pid} maps libpython");
    }
    sup.stop(nix::sys::signal::Signal::SIGTERM);
    assert_nothing_left(sup.pid());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_python_controller_runs_in_async_timing() {
    let dir = scratch("py-async");
    let out = dir.join("run");
    let o = run(&[
        "run",
        "--robots",
        "6",
        "--steps",
        "40",
        "--timing",
        "async",
        "--algorithm",
        &format!("python:{}", example("huddle.py")),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let s = summary(&out);
    assert_eq!(s["reason"], "completed");
    assert_eq!(s["final"]["alive"], 6);
    assert_eq!(s["invalid_samples"]["action"], 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_file_a_syntax_error_or_a_missing_class_exits_2_naming_file_and_line() {
    let dir = scratch("py-load");
    let syntax = write(
        &dir,
        "syntax.py",
        "class A:\n    def step(self, frame):\n        return (\n",
    );
    let raises = write(&dir, "raises.py", "import math\n\nx = 1 / 0\n");
    let noclass = write(
        &dir,
        "noclass.py",
        "class Other:\n    def step(self, f):\n        pass\n",
    );
    let ctor = write(
        &dir,
        "ctor.py",
        "class C:\n    def __init__(self, p):\n        raise ValueError('bad alpha')\n    def step(self, f):\n        pass\n",
    );
    let missing = dir.join("missing.py");
    let cases: Vec<(String, Vec<&str>)> = vec![
        (
            format!("python:{}", missing.display()),
            vec!["missing.py", "no such file"],
        ),
        (
            format!("python:{}", syntax.display()),
            vec!["syntax.py:", "SyntaxError"],
        ),
        (
            format!("python:{}", raises.display()),
            vec!["raises.py:3", "ZeroDivisionError"],
        ),
        (
            format!("python:{}:Missing", noclass.display()),
            vec!["noclass.py", "no class 'Missing'", "Other"],
        ),
        (
            format!("python:{}", ctor.display()),
            vec!["ctor.py:3", "ValueError: bad alpha"],
        ),
    ];
    for (algorithm, wants) in cases {
        for transport in ["iceoryx2", "inproc"] {
            let out = dir.join("never");
            let mut sup = Running::start(&[
                "run",
                "--robots",
                "4",
                "--steps",
                "10",
                "--transport",
                transport,
                "--algorithm",
                &algorithm,
                "--out",
                out.to_str().unwrap(),
            ]);
            let pid = sup.pid();
            let status = sup.wait();
            assert_eq!(status.code(), Some(2), "{algorithm} over {transport}");
            assert!(!out.exists(), "{algorithm}: nothing is written");
            assert_nothing_left(pid);
            let o = run(&[
                "run",
                "--transport",
                transport,
                "--algorithm",
                &algorithm,
                "--out",
                out.to_str().unwrap(),
            ]);
            let err = String::from_utf8_lossy(&o.stderr);
            for w in &wants {
                assert!(err.contains(w), "{algorithm}: {err:?} lacks {w:?}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A controller that misbehaves for robot `who` from tick `from` on, as `body` says;
/// otherwise it keeps its heading.
fn faulty(dir: &Path, who: u32, from: u64, body: &str) -> String {
    let p = write(
        dir,
        "faulty.py",
        &format!(
            "from swarm import Action\n\n\ndef helper(frame):\n    return 1 / 0\n\n\nclass Faulty:\n    def __init__(self, p):\n        self.id = p.id\n\n    def step(self, frame):\n        if self.id == {who} and frame.tick >= {from}:\n            {body}\n        return Action(frame.compass)\n"
        ),
    );
    format!("python:{}", p.display())
}

#[test]
fn an_exception_stops_that_robot_logs_controller_error_and_keeps_the_traceback() {
    let dir = scratch("py-raise");
    let algorithm = faulty(&dir, 2, 5, "return helper(frame)");
    for transport in ["iceoryx2", "inproc"] {
        let out = dir.join(transport);
        let mut sup = Running::start(&[
            "run",
            "--robots",
            "5",
            "--steps",
            "30",
            "--transport",
            transport,
            "--algorithm",
            &algorithm,
            "--out",
            out.to_str().unwrap(),
        ]);
        let pid = sup.pid();
        assert!(
            sup.wait().success(),
            "{transport}: the run goes on and completes"
        );
        assert_nothing_left(pid);
        let s = summary(&out);
        assert_eq!(s["reason"], "completed");
        assert_eq!(s["final"]["alive"], 4, "{transport}: robot 2 is dead");
        let ev = events(&out);
        let err: Vec<_> = ev.iter().filter(|e| e.2 == "controller-error").collect();
        assert_eq!(err.len(), 1, "{transport}: {ev:?}");
        assert_eq!((err[0].0, err[0].1.as_str()), (5, "2"), "{transport}");
        assert_eq!(err[0].3, "ZeroDivisionError: division by zero");
        assert!(
            ev.iter()
                .any(|e| e.2 == "death" && e.1 == "2" && e.3 == "controller-error"),
            "{transport}: {ev:?}"
        );
        let tb = std::fs::read_to_string(out.join("logs/robot-2.traceback")).unwrap();
        for w in [
            "at tick 5",
            "Traceback (most recent call last)",
            "faulty.py",
            "in helper",
            "ZeroDivisionError: division by zero",
        ] {
            assert!(tb.contains(w), "{transport}: traceback lacks {w:?}:\n{tb}");
        }
        // It died at tick 5: alive in the truth of tick 5, dead from tick 6 on.
        let rows = csv_rows(&out.join("metrics.csv"));
        let alive_at = |t: usize| rows[t].iter().nth(1).unwrap().to_string();
        assert_eq!(alive_at(5), "5", "{transport}");
        assert_eq!(alive_at(7), "4", "{transport}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_wrong_return_type_or_a_non_finite_heading_is_dropped_and_counted() {
    let dir = scratch("py-garbage");
    for (name, body) in [
        ("none", "return None"),
        ("nan", "return Action(float('nan'))"),
        ("state", "return Action(0.0, 'dancing')"),
    ] {
        let d = dir.join(name);
        std::fs::create_dir_all(&d).unwrap();
        // Robot 1 answers garbage at ticks 3 and 4 only.
        let algorithm = faulty(
            &d,
            1,
            3,
            &format!("if frame.tick < 5:\n                {body}"),
        );
        for transport in ["iceoryx2", "inproc"] {
            let out = d.join(transport);
            let mut sup = Running::start(&[
                "run",
                "--robots",
                "4",
                "--steps",
                "12",
                "--deadline-ms",
                "300",
                "--transport",
                transport,
                "--algorithm",
                &algorithm,
                "--out",
                out.to_str().unwrap(),
            ]);
            let pid = sup.pid();
            assert!(sup.wait().success(), "{name} over {transport}");
            assert_nothing_left(pid);
            let s = summary(&out);
            assert_eq!(s["reason"], "completed");
            assert_eq!(
                s["final"]["alive"], 4,
                "{name} {transport}: nobody dies of garbage"
            );
            assert_eq!(s["invalid_samples"]["action"], 2, "{name} over {transport}");
            assert!(events(&out).is_empty(), "{name} {transport}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_controller_that_never_returns_misses_its_deadlines_and_the_run_goes_on() {
    let dir = scratch("py-stuck");
    let algorithm = faulty(&dir, 1, 2, "while True:\n                pass");
    let out = dir.join("run");
    let mut sup = Running::start(&[
        "run",
        "--robots",
        "3",
        "--steps",
        "6",
        "--deadline-ms",
        "200",
        "--algorithm",
        &algorithm,
        "--out",
        out.to_str().unwrap(),
    ]);
    let pid = sup.pid();
    assert!(sup.wait().success());
    assert_nothing_left(pid);
    let s = summary(&out);
    assert_eq!(s["reason"], "completed");
    // Ticks 2..=5 each wait out the deadline for robot 1, which keeps its heading.
    assert_eq!(s["deadline_misses"], 4);
    assert_eq!(s["final"]["alive"], 3);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn in_process_a_controller_that_never_returns_still_ends_on_sigterm_with_its_summary() {
    let dir = scratch("py-stuck-inproc");
    let algorithm = faulty(&dir, 1, 5, "while True:\n                pass");
    let out = dir.join("run");
    let mut sup = Running::start(&[
        "run",
        "--robots",
        "3",
        "--steps",
        "100000",
        "--transport",
        "inproc",
        "--algorithm",
        &algorithm,
        "--out",
        out.to_str().unwrap(),
    ]);
    // Ticks 0-4 are written; at tick 5 robot 1's step never returns.
    sup.wait_for_rows(4);
    let status = sup.stop(nix::sys::signal::Signal::SIGTERM);
    assert!(!status.success(), "an interrupted run exits non-zero");
    let s = summary(&out);
    assert_eq!(s["reason"], "interrupted", "{s}");
    assert_nothing_left(sup.pid());
    let _ = std::fs::remove_dir_all(&dir);
}
