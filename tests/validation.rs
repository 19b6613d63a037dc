//! Every input is hostile: malformed scenario files and flag sets are refused with exit
//! code 2 and one message naming the field or flag, before anything starts, and nothing
//! on disk is created or overwritten.
//!
//! Each case runs the real `supervisor run` twice: once with `--out` set to a folder that
//! holds a sentinel file (the command fails, the folder holds exactly the sentinel,
//! unchanged), once with `--out` set to a path that does not exist (the command fails
//! and the path is still absent). Both run in an empty working folder, which must stay
//! empty (no `runs/…` default folder, nothing written beside the user's files).

use crate::common::*;
use std::path::Path;
use std::process::Output;

/// Where the scenario file of a case comes from.
#[derive(Clone, Copy)]
enum Config {
    /// No `--config`.
    None,
    /// A file holding this TOML text.
    Toml(&'static str),
    /// A file holding these bytes (not UTF-8).
    Bytes(&'static [u8]),
    /// A path that does not exist.
    Missing,
    /// A folder instead of a file.
    Folder,
}

/// Which `--out` runs a case gets.
#[derive(Clone, Copy, PartialEq)]
enum Out {
    /// A folder with a sentinel, then a fresh path.
    Both,
    /// Only the folder with a sentinel (the case is about that folder).
    SentinelOnly,
    /// No `--out` flag at all (the case sets `out` in its file).
    NoFlag,
    /// `--out` names an existing regular file, which must stay as it was.
    File,
    /// `--out` is a folder that cannot be created (under `/proc`, refused even to root).
    Uncreatable,
}

struct Case {
    name: &'static str,
    config: Config,
    args: &'static [&'static str],
    /// Each must appear in stderr: the field or flag, and for a range error the value
    /// and what is allowed.
    needles: &'static [&'static str],
    out: Out,
}

const fn file(name: &'static str, toml: &'static str, needles: &'static [&'static str]) -> Case {
    Case {
        name,
        config: Config::Toml(toml),
        args: &[],
        needles,
        out: Out::Both,
    }
}

const fn flags(
    name: &'static str,
    args: &'static [&'static str],
    needles: &'static [&'static str],
) -> Case {
    Case {
        name,
        config: Config::None,
        args,
        needles,
        out: Out::Both,
    }
}

/// Malformed scenario files: the parser (unknown keys, wrong types, bad syntax) or
/// `Scenario::validate` (ranges and relations) refuses them.
const FILES: &[Case] = &[
    file("unknown key", "robotz = 3\n", &["robotz", "unknown field"]),
    file(
        "unknown affinity",
        "affinity = \"fast\"\n",
        &["affinity", "fast", "`spread`"],
    ),
    file(
        "unknown follow heading",
        "follow_heading = \"sector\"\n",
        &["follow_heading", "sector", "`exact`", "`bom`"],
    ),
    file(
        "follow timing not a string",
        "follow_timing = 1\n",
        &["follow_timing"],
    ),
    file(
        "unknown follow priority",
        "follow_priority = \"age\"\n",
        &["follow_priority", "age", "`chain`", "`pair`"],
    ),
    file(
        "unknown lone turn",
        "lone_turn = \"spin\"\n",
        &["lone_turn", "spin", "`keep`", "`uturn`"],
    ),
    file(
        "unknown key in [placement]",
        "[placement]\nindx = 1\n",
        &["indx", "unknown field"],
    ),
    file(
        "unknown key in [faults]",
        "[faults]\nkil = [\"3@5\"]\n",
        &["kil", "unknown field"],
    ),
    file(
        "unknown table",
        "[extras]\nx = 1\n",
        &["extras", "unknown field"],
    ),
    file(
        "wrong type: string for robots",
        "robots = \"many\"\n",
        &["robots", "invalid type"],
    ),
    file("wrong type: negative robots", "robots = -3\n", &["robots"]),
    file("wrong type: float for steps", "steps = 1.5\n", &["steps"]),
    file(
        "wrong type: kill not a list",
        "[faults]\nkill = \"3@5\"\n",
        &["kill"],
    ),
    file("TOML syntax error", "robots = = 3\n", &["line 1"]),
    file(
        "robots 0",
        "robots = 0\n",
        &["invalid value for `robots`", "0", "allowed: 1..="],
    ),
    file(
        "alpha 0",
        "alpha = 0\n",
        &["invalid value for `alpha`", "allowed: 1..=19"],
    ),
    file(
        "alpha >= robots",
        "robots = 5\nalpha = 7\n",
        &["invalid value for `alpha`", "7", "allowed: 1..=4"],
    ),
    file(
        "beta >= robots",
        "robots = 4\nbeta = 4\n",
        &["invalid value for `beta`", "allowed: 1..=3"],
    ),
    file(
        "negative radius",
        "radius = -1.0\n",
        &["invalid value for `radius`", "-1", "allowed:"],
    ),
    file(
        "NaN radius via TOML nan",
        "radius = nan\n",
        &["invalid value for `radius`", "NaN", "finite"],
    ),
    file(
        "inf radius via TOML inf",
        "radius = inf\n",
        &["invalid value for `radius`", "inf", "finite"],
    ),
    file(
        "inf step_length",
        "step_length = +inf\n",
        &["invalid value for `step_length`", "inf"],
    ),
    file(
        "NaN avoid_radius",
        "avoid_radius = nan\n",
        &["invalid value for `avoid_radius`", "NaN"],
    ),
    file(
        "avoid_radius >= radius",
        "radius = 0.5\navoid_radius = 0.5\nbridge_inner_radius = 0.4\n",
        &["invalid value for `avoid_radius`", "less than radius"],
    ),
    file(
        "bridge_inner_radius >= radius (default 0.8 with r 0.5)",
        "radius = 0.5\n",
        &[
            "invalid value for `bridge_inner_radius`",
            "0.8",
            "less than radius",
        ],
    ),
    file(
        "noise thesis:150",
        "noise = \"thesis:150\"\n",
        &["noise", "thesis:150"],
    ),
    file(
        "noise thesis:nan",
        "noise = \"thesis:nan\"\n",
        &["noise", "thesis:nan"],
    ),
    file(
        "control tick beyond steps",
        "steps = 100\ncontrol = \"90@101\"\n",
        &["invalid value for `control`", "90@101", "0..=100"],
    ),
    file(
        "grid alpha with control 45",
        "algorithm = \"alpha\"\ncontrol = \"45@10\"\n",
        &["invalid value for `control`", "45@10", "multiple of 90"],
    ),
    file(
        "deadline 0",
        "deadline_ms = 0\n",
        &["invalid value for `deadline_ms`", "allowed: 1..="],
    ),
    file(
        "matrix with improved",
        "transport = \"matrix\"\n",
        &["invalid value for `transport`", "matrix", "alpha"],
    ),
    file(
        "placement spread 0",
        "[placement]\nspread = 0.0\n",
        &["invalid value for `placement.spread`"],
    ),
    file(
        "placement min_separation -inf",
        "[placement]\nmin_separation = -inf\n",
        &["invalid value for `placement.min_separation`", "-inf"],
    ),
    file(
        "kill tick beyond steps",
        "steps = 100\n[faults]\nkill = [\"3@101\"]\n",
        &["invalid value for `faults.kill`", "3@101", "0..=100"],
    ),
    file(
        "kill robot id >= robots",
        "robots = 4\n[faults]\nkill = [\"1,4@10\"]\n",
        &["invalid value for `faults.kill`", "1,4@10", "robot 4"],
    ),
    file(
        "kill more robots than exist",
        "robots = 4\n[faults]\nkill = [\"#5@10\"]\n",
        &["invalid value for `faults.kill`", "#5@10"],
    ),
    file(
        "kill 150%",
        "[faults]\nkill = [\"150%@10\"]\n",
        &["kill", "150%@10"],
    ),
    file(
        "kill syntax",
        "[faults]\nkill = [\"three@10\"]\n",
        &["kill", "three@10"],
    ),
    file(
        "pause duration 0",
        "[faults]\npause = [\"3@10+0\"]\n",
        &[
            "invalid value for `faults.pause`",
            "3@10+0",
            "DURATION >= 1",
        ],
    ),
    file(
        "pause ending after the run",
        "steps = 100\n[faults]\npause = [\"3@90+20\"]\n",
        &["invalid value for `faults.pause`", "3@90+20"],
    ),
    file(
        "overlapping pauses",
        "[faults]\npause = [\"3@10+20\", \"1,3@20+5\"]\n",
        &["invalid value for `faults.pause`", "robot 3"],
    ),
    file(
        "respawn_after 0",
        "[faults]\nrespawn_after = 0\n",
        &["invalid value for `faults.respawn_after`"],
    ),
    file(
        "max_restarts 0 with respawn",
        "[faults]\nrespawn_after = 10\nmax_restarts = 0\n",
        &["invalid value for `faults.max_restarts`"],
    ),
    file(
        "restart_window 0",
        "[faults]\nrestart_window = 0\n",
        &["invalid value for `faults.restart_window`"],
    ),
    file(
        "chaos rate 2",
        "[faults]\nchaos_kill_rate = 2.0\n",
        &["invalid value for `faults.chaos_kill_rate`", "2", "[0, 1]"],
    ),
    file(
        "chaos rate nan",
        "[faults]\nchaos_kill_rate = nan\n",
        &["invalid value for `faults.chaos_kill_rate`", "NaN"],
    ),
    file(
        "chaos spec of no kind",
        "[faults]\nchaos = [\"boil:0.1:2\"]\n",
        &["chaos = ", "\"boil:0.1:2\" is not KIND:RATE[:FOR]"],
    ),
    file(
        "clock-step in lockstep",
        "[[faults.schedule]]\nkind = \"clock-step\"\nrobots = [1]\nat = 5\noffset_ms = 100\n",
        &["invalid value for `faults.schedule`", "timing async"],
    ),
    file(
        "sensor bias in async",
        "timing = \"async\"\ntransport = \"iceoryx2\"\n[[faults.schedule]]\nkind = \"sensor-bias\"\nrobots = [1]\nat = 5\nfor = 3\nscale = 1.2\n",
        &["invalid value for `faults.schedule`", "a sensor-bias fault", "only in lockstep"],
    ),
    file(
        "chaos span past the run",
        "steps = 10\n[faults]\nchaos = [\"mute:0.1:30\"]\n",
        &["invalid value for `faults.chaos`", "mute:0.1:30", "1..=10"],
    ),
    Case {
        name: "a flag makes a valid file invalid",
        config: Config::Toml("robots = 10\n"),
        args: &["--alpha", "10"],
        needles: &["invalid value for `alpha`", "[flag --alpha,"],
        out: Out::Both,
    },
    Case {
        name: "empty out in the file",
        config: Config::Toml("out = \"\"\n"),
        args: &["--steps", "2", "--robots", "2"],
        needles: &["invalid value for `out`"],
        out: Out::NoFlag,
    },
];

/// Malformed flag sets: clap refuses what it cannot parse, `Scenario::validate` the rest.
const FLAGS: &[Case] = &[
    flags("unknown flag", &["--bogus"], &["--bogus"]),
    flags(
        "unknown affinity",
        &["--affinity", "bogus"],
        &["--affinity", "bogus", "auto, single, split, spread"],
    ),
    flags(
        "unknown follow heading",
        &["--follow-heading", "sector"],
        &["--follow-heading", "sector", "exact, bom"],
    ),
    flags(
        "unknown follow timing",
        &["--follow-timing", "late"],
        &["--follow-timing", "late", "sensed, signal"],
    ),
    flags(
        "unknown follow priority",
        &["--follow-priority", "age"],
        &["--follow-priority", "age", "chain, pair"],
    ),
    flags(
        "unknown lone turn",
        &["--lone-turn", "spin"],
        &["--lone-turn", "spin", "uturn, keep"],
    ),
    flags("flag without its value", &["--robots"], &["--robots"]),
    flags(
        "robots not a number",
        &["--robots", "many"],
        &["--robots", "many"],
    ),
    flags("negative seed", &["--seed=-1"], &["--seed"]),
    flags(
        "negative robots, with a space",
        &["--robots", "-4"],
        &[
            "invalid value for `robots`",
            "-4",
            "1..=",
            "[flag --robots,",
        ],
    ),
    flags(
        "negative radius, with a space",
        &["--radius", "-2.5"],
        &["invalid value for `radius`", "-2.5", "[flag --radius,"],
    ),
    flags(
        "negative steps, with a space",
        &["--steps", "-1"],
        &["invalid value for `steps`", "-1", "0..=100000000"],
    ),
    flags(
        "negative seed, with a space",
        &["--seed", "-1"],
        &["invalid value for `seed`", "-1", "[flag --seed,"],
    ),
    flags(
        "negative deadline with a unit",
        &["--deadline-ms", "-2s"],
        &[
            "invalid value for `deadline_ms`",
            "-2000",
            "[flag --deadline-ms,",
        ],
    ),
    flags(
        "an async-only flag in a lockstep run",
        &["--jitter", "0.2"],
        &["--jitter", "--timing async", "lockstep"],
    ),
    flags(
        "a physics rate in a lockstep run with no delay to time",
        &["--physics-hz", "25"],
        &["--physics-hz", "--timing async"],
    ),
    flags(
        "a time in an unknown unit",
        &["--tick-period-ms", "5min"],
        &["--tick-period-ms", "5min", "ms or s"],
    ),
    flags(
        "a deadline in seconds past its range",
        &["--deadline-ms", "3601s"],
        &["invalid value for `deadline_ms`", "3601000"],
    ),
    flags(
        "robots 0",
        &["--robots", "0"],
        &["invalid value for `robots`", "[flag --robots,"],
    ),
    flags(
        "robots above the maximum",
        &["--robots", "1000001"],
        &["invalid value for `robots`", "1000001"],
    ),
    flags(
        "steps above the maximum",
        &["--steps", "100000001"],
        &["invalid value for `steps`", "[flag --steps,"],
    ),
    flags(
        "alpha 0",
        &["--alpha", "0"],
        &["invalid value for `alpha`", "[flag --alpha,"],
    ),
    flags(
        "alpha >= robots",
        &["--robots", "5", "--alpha", "5"],
        &["invalid value for `alpha`", "5", "1..=4"],
    ),
    flags(
        "alpha above a frame's capacity",
        &["--robots", "100", "--alpha", "33"],
        &["invalid value for `alpha`", "33", "1..=32"],
    ),
    flags(
        "beta 0",
        &["--beta", "0"],
        &["invalid value for `beta`", "[flag --beta,"],
    ),
    flags(
        "negative radius",
        &["--radius=-1"],
        &["invalid value for `radius`", "[flag --radius,"],
    ),
    flags(
        "radius NaN",
        &["--radius", "NaN"],
        &["invalid value for `radius`", "NaN"],
    ),
    flags(
        "radius inf",
        &["--radius", "inf"],
        &["invalid value for `radius`", "inf"],
    ),
    flags(
        "radius too large",
        &["--radius", "1e300"],
        &["invalid value for `radius`"],
    ),
    flags(
        "step_length >= radius",
        &["--step-length", "1"],
        &["invalid value for `step_length`", "[flag --step-length,"],
    ),
    flags(
        "avoid_radius >= radius",
        &["--avoid-radius", "1.0"],
        &["invalid value for `avoid_radius`", "[flag --avoid-radius,"],
    ),
    flags(
        "bridge_inner_radius >= radius",
        &["--bridge-inner-radius", "1.5"],
        &[
            "invalid value for `bridge_inner_radius`",
            "[flag --bridge-inner-radius,",
        ],
    ),
    flags(
        "noise thesis:150",
        &["--noise", "thesis:150"],
        &["--noise", "thesis:150", "0 <= P < 100"],
    ),
    flags(
        "noise gaussian:-1",
        &["--noise", "gaussian:-1"],
        &["--noise", "gaussian:-1", "SIGMA >= 0"],
    ),
    flags("noise garbage", &["--noise", "pink"], &["--noise", "pink"]),
    flags(
        "noise gaussian too wide",
        &["--noise", "gaussian:1e12"],
        &["invalid value for `noise`", "[flag --noise,"],
    ),
    flags(
        "control bad syntax",
        &["--control", "90"],
        &["--control", "HEADING@TICK"],
    ),
    flags(
        "control NaN heading",
        &["--control", "NaN@5"],
        &["--control", "NaN@5"],
    ),
    flags(
        "control heading beyond a turn",
        &["--control", "720@5"],
        &["invalid value for `control`", "720@5"],
    ),
    flags(
        "control tick beyond steps",
        &["--steps", "100", "--control", "90@101"],
        &["invalid value for `control`", "[flag --control,"],
    ),
    flags(
        "grid alpha with control 45@10",
        &["--algorithm", "alpha", "--control", "45@10"],
        &["invalid value for `control`", "45@10", "multiple of 90"],
    ),
    flags(
        "unknown algorithm",
        &["--algorithm", "gamma"],
        &["--algorithm", "gamma"],
    ),
    flags(
        "unknown transport",
        &["--transport", "tcp"],
        &["--transport", "tcp"],
    ),
    flags(
        "transport matrix with improved",
        &["--transport", "matrix", "--algorithm", "improved"],
        &["invalid value for `transport`", "[flag --transport,"],
    ),
    flags(
        "switch neither on nor off",
        &["--collision-avoidance", "maybe"],
        &["--collision-avoidance", "maybe"],
    ),
    flags(
        "deadline 0",
        &["--deadline-ms", "0"],
        &["invalid value for `deadline_ms`", "[flag --deadline-ms,"],
    ),
    flags(
        "kill tick beyond steps",
        &["--steps", "100", "--kill", "3@101"],
        &["invalid value for `faults.kill`", "3@101", "flag --kill,"],
    ),
    flags(
        "kill robot id >= robots",
        &["--robots", "4", "--kill", "4@10"],
        &["invalid value for `faults.kill`", "robot 4"],
    ),
    flags("kill syntax", &["--kill", "3"], &["--kill", "TARGET@TICK"]),
    flags(
        "pause duration 0",
        &["--pause", "7@100+0"],
        &["invalid value for `faults.pause`", "7@100+0"],
    ),
    flags(
        "pause without duration",
        &["--pause", "7@100"],
        &["--pause", "TARGET@TICK+DURATION"],
    ),
    flags(
        "overlapping pauses",
        &["--pause", "7@100+50", "--pause", "7@150+1"],
        &["invalid value for `faults.pause`", "robot 7"],
    ),
    flags(
        "respawn_after 0",
        &["--respawn-after", "0"],
        &["invalid value for `faults.respawn_after`"],
    ),
    flags(
        "chaos rate 2",
        &["--chaos-kill-rate", "2"],
        &["invalid value for `faults.chaos_kill_rate`", "[0, 1]"],
    ),
    flags(
        "chaos rate NaN",
        &["--chaos-kill-rate", "NaN"],
        &["invalid value for `faults.chaos_kill_rate`", "NaN"],
    ),
    flags(
        "chaos pause with no span",
        &["--chaos", "pause:0.1"],
        &[
            "for '--chaos <KIND:RATE[:FOR]>'",
            "\"pause:0.1\" is not KIND:RATE[:FOR]",
        ],
    ),
    flags(
        "chaos mute in async",
        &[
            "--chaos",
            "mute:0.1:3",
            "--timing",
            "async",
            "--transport",
            "iceoryx2",
        ],
        &["invalid value for `faults.chaos`", "only in lockstep"],
    ),
];

/// Bad paths: the scenario file cannot be read, or the output folder cannot be used.
const PATHS: &[Case] = &[
    Case {
        name: "config path does not exist",
        config: Config::Missing,
        args: &[],
        needles: &["--config", "no-such-scenario.toml"],
        out: Out::Both,
    },
    Case {
        name: "config path is a folder",
        config: Config::Folder,
        args: &[],
        needles: &["--config"],
        out: Out::Both,
    },
    Case {
        name: "config file is not UTF-8",
        config: Config::Bytes(b"robots = 3\n\xff\xfe\n"),
        args: &[],
        needles: &["--config", "UTF-8"],
        out: Out::Both,
    },
    Case {
        name: "out is a regular file",
        config: Config::None,
        args: &["--robots", "2", "--steps", "2"],
        needles: &["--out"],
        out: Out::File,
    },
    Case {
        name: "out folder cannot be created",
        config: Config::None,
        args: &["--robots", "2", "--steps", "2"],
        needles: &["--out", "cannot create"],
        out: Out::Uncreatable,
    },
    Case {
        name: "out folder is not empty",
        config: Config::None,
        args: &["--robots", "2", "--steps", "2"],
        needles: &["--out", "not empty"],
        out: Out::SentinelOnly,
    },
];

const SENTINEL: &str = "keep-me.txt";
const SENTINEL_TEXT: &str = "results of an earlier run\n";

/// Lays out the case's files under `dir`; returns the `--config` arguments.
fn config_args(config: Config, dir: &Path) -> Vec<String> {
    let path = match config {
        Config::None => return vec![],
        Config::Toml(t) => {
            let p = dir.join("scenario.toml");
            std::fs::write(&p, t).unwrap();
            p
        }
        Config::Bytes(b) => {
            let p = dir.join("scenario.toml");
            std::fs::write(&p, b).unwrap();
            p
        }
        Config::Missing => dir.join("no-such-scenario.toml"),
        Config::Folder => {
            let p = dir.join("a-folder.toml");
            std::fs::create_dir_all(&p).unwrap();
            p
        }
    };
    vec!["--config".into(), path.to_str().unwrap().into()]
}

/// Every entry of `dir`, sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Runs `supervisor run` in the empty folder `cwd` with the case's arguments.
fn run_in(cwd: &Path, args: &[String]) -> Output {
    supervisor()
        .current_dir(cwd)
        .arg("run")
        .args(args)
        .output()
        .expect("starting supervisor")
}

/// What is wrong with the outcome of one run of a case, if anything.
fn judge(case: &Case, how: &str, out: &Output, cwd: &Path) -> Vec<String> {
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let mut bad = vec![];
    if out.status.code() != Some(2) {
        bad.push(format!("exit status {:?}, expected code 2", out.status));
    }
    for n in case.needles {
        if !stderr.contains(n) {
            bad.push(format!("stderr does not name {n:?}"));
        }
    }
    if stderr.contains("panicked") {
        bad.push("the supervisor panicked".into());
    }
    // One message: clap's or the supervisor's, not a run's worth of output.
    if stderr.matches("supervisor:").count() + stderr.matches("error:").count() != 1 {
        bad.push("stderr is not exactly one message".into());
    }
    if !stdout.trim().is_empty() {
        bad.push(format!("something ran: stdout {stdout:?}"));
    }
    let left = listing(cwd);
    if !left.is_empty() {
        bad.push(format!("the working folder got {left:?}"));
    }
    bad.into_iter()
        .map(|b| {
            format!(
                "[{}] ({how}): {b}\n    stderr: {}",
                case.name,
                stderr.trim_end().replace('\n', "\n            ")
            )
        })
        .collect()
}

/// Runs every case of `cases` both ways; panics with every failure found.
fn check_all(table: &str, cases: &[Case]) {
    let root = scratch(&format!("validation-{table}"));
    let mut failures = vec![];
    for (i, case) in cases.iter().enumerate() {
        let dir = root.join(format!("case{i}"));
        let cwd = dir.join("cwd");
        std::fs::create_dir_all(&cwd).unwrap();
        let mut base = config_args(case.config, &dir);
        base.extend(case.args.iter().map(|s| s.to_string()));
        // Should validation wrongly pass, run in one process rather than spawning a fleet.
        let sets_transport = matches!(case.config, Config::Toml(t) if t.contains("transport"));
        if !sets_transport && !base.iter().any(|a| a.starts_with("--transport")) {
            base.extend(["--transport".into(), "inproc".into()]);
        }

        match case.out {
            Out::NoFlag => {
                let out = run_in(&cwd, &base);
                failures.extend(judge(case, "no --out", &out, &cwd));
            }
            Out::File => {
                let f = dir.join("results.csv");
                std::fs::write(&f, SENTINEL_TEXT).unwrap();
                let mut args = base.clone();
                args.extend(["--out".into(), path_arg(&f)]);
                let out = run_in(&cwd, &args);
                failures.extend(judge(case, "--out naming a file", &out, &cwd));
                if std::fs::read_to_string(&f).ok().as_deref() != Some(SENTINEL_TEXT) {
                    failures.push(format!(
                        "[{}]: the file named by --out was changed",
                        case.name
                    ));
                }
            }
            Out::Uncreatable => {
                let p = Path::new("/proc/swarm-validation-test/run");
                let mut args = base.clone();
                args.extend(["--out".into(), path_arg(p)]);
                let out = run_in(&cwd, &args);
                failures.extend(judge(case, "uncreatable --out", &out, &cwd));
                if p.parent().unwrap().exists() {
                    failures.push(format!("[{}]: {} exists", case.name, p.display()));
                }
            }
            Out::Both | Out::SentinelOnly => {
                // An existing folder with earlier results: refused, untouched.
                let kept = dir.join("kept");
                std::fs::create_dir_all(&kept).unwrap();
                std::fs::write(kept.join(SENTINEL), SENTINEL_TEXT).unwrap();
                let mut args = base.clone();
                args.extend(["--out".into(), path_arg(&kept)]);
                let out = run_in(&cwd, &args);
                failures.extend(judge(case, "--out holding a sentinel", &out, &cwd));
                if listing(&kept) != [SENTINEL]
                    || std::fs::read_to_string(kept.join(SENTINEL)).unwrap() != SENTINEL_TEXT
                {
                    failures.push(format!(
                        "[{}]: the --out folder was changed: {:?}",
                        case.name,
                        listing(&kept)
                    ));
                }
                if case.out == Out::Both {
                    // A fresh path: refused before the folder is created.
                    let fresh = dir.join("fresh").join("run");
                    let mut args = base.clone();
                    args.extend(["--out".into(), path_arg(&fresh)]);
                    let out = run_in(&cwd, &args);
                    failures.extend(judge(case, "fresh --out", &out, &cwd));
                    if dir.join("fresh").exists() {
                        failures.push(format!(
                            "[{}]: the fresh --out folder was created",
                            case.name
                        ));
                    }
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of the {table} cases failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
    let _ = std::fs::remove_dir_all(&root);
}

fn path_arg(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

#[test]
fn malformed_scenario_files_exit_2_naming_the_field_and_touch_nothing() {
    assert!(FILES.len() >= 25);
    check_all("files", FILES);
}

#[test]
fn malformed_flag_sets_exit_2_naming_the_flag_and_touch_nothing() {
    assert!(FLAGS.len() >= 25);
    check_all("flags", FLAGS);
}

#[test]
fn unreadable_configs_and_unusable_out_folders_exit_2_and_touch_nothing() {
    check_all("paths", PATHS);
}

/// The harness itself: the same commands, made valid, do run and write their folder, so
/// the failures above are the validator's doing.
#[test]
fn valid_inputs_in_the_same_harness_run_and_write_their_folder() {
    let root = scratch("validation-valid");
    let cwd = root.join("cwd");
    std::fs::create_dir_all(&cwd).unwrap();
    let cfg = root.join("ok.toml");
    // A bad value in the file that a flag corrects, and edge values that are allowed.
    std::fs::write(
        &cfg,
        "robots = 3\nalpha = 9\nsteps = 0\n[placement]\nindex = 4294967295\n",
    )
    .unwrap();
    for (i, args) in [
        vec!["--robots", "3", "--steps", "2"],
        vec![
            "--config",
            cfg.to_str().unwrap(),
            "--alpha",
            "2",
            "--steps",
            "4",
            "--control",
            "N@4",
        ],
    ]
    .into_iter()
    .enumerate()
    {
        let out_dir = root.join(format!("out{i}"));
        let mut a: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        a.extend(["--transport", "inproc", "--out", out_dir.to_str().unwrap()].map(String::from));
        let o = run_in(&cwd, &a);
        assert!(
            o.status.success(),
            "{a:?}: {:?}\n{}",
            o.status,
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            out_dir.join("summary.json").exists(),
            "{a:?} wrote no summary"
        );
    }
    assert!(
        listing(&cwd).is_empty(),
        "the working folder got {:?}",
        listing(&cwd)
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A full disk: the error names the file whose write failed (not only `summary.json`),
/// and no half-written `.summary.json.tmp` stays. The disk is a 64 KiB tmpfs in a mount
/// namespace of the test's own (CI runs as root).
#[test]
fn a_full_disk_names_the_file_that_failed_and_leaves_no_temporary_file() {
    let dir = scratch("full-disk");
    let mnt = dir.join("mnt");
    std::fs::create_dir_all(&mnt).unwrap();
    let script = format!(
        "mount -t tmpfs -o size=64k tmpfs {m} && {sup} run --robots 20 --steps 2000 \
         --transport inproc --poses --out {m}/run; echo rc=$?; ls -a {m}/run",
        m = mnt.display(),
        sup = bin_dir().join("supervisor").display()
    );
    let o = std::process::Command::new("timeout")
        .args(["120", "unshare", "--mount", "sh", "-c", &script])
        .output()
        .expect("unshare (util-linux)");
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(out.contains("rc=1"), "stdout: {out}\nstderr: {err}");
    assert!(err.contains("writing poses.csv"), "{err}");
    assert!(out.contains("metrics.csv"), "{out}");
    assert!(!out.contains(".summary.json.tmp"), "{out}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Negative numbers reach the range check in sweeps and studies too (clap would read
/// `-3` as an unknown flag): exit 2, the flag named, nothing written.
#[test]
fn negative_counts_for_sweep_and_study_exit_2_naming_the_flag() {
    let dir = scratch("negative-lab");
    let cases: [(&[&str], &str); 5] = [
        (&["sweep", "--repetitions", "-3"], "--repetitions"),
        (&["sweep", "--placements", "-1"], "--placements"),
        (&["sweep", "--seed", "-1"], "--seed"),
        (&["sweep", "--sizes", "-8"], "--sizes"),
        (
            &[
                "study",
                "timing",
                "--parameter",
                "jitter",
                "--values",
                "0",
                "--repetitions",
                "-2",
            ],
            "--repetitions",
        ),
    ];
    for (i, (args, flag)) in cases.iter().enumerate() {
        let out = dir.join(format!("out-{i}"));
        let mut a = args.to_vec();
        a.extend(["--out", out.to_str().unwrap()]);
        let o = run(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(flag), "{args:?}: {err}");
        assert!(!err.contains("unexpected argument"), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote its folder");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A reader that has gone (`supervisor … | head -1`) is input from outside too: the
/// command does its work and exits 0, with no panic, when every write to stdout fails.
#[test]
fn a_closed_stdout_stops_the_printing_not_the_work() {
    let dir = scratch("closed-stdout");
    let keys = dir.join("keys");
    let out = dir.join("run");
    let cases: [Vec<&str>; 2] = [
        vec!["keys", "init", keys.to_str().unwrap(), "--hosts", "a,b"],
        vec![
            "run",
            "--robots",
            "4",
            "--steps",
            "5",
            "--transport",
            "inproc",
            "--out",
            out.to_str().unwrap(),
        ],
    ];
    for args in &cases {
        // The read end is closed before the child starts, so its first write fails.
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let o = supervisor()
            .args(args)
            .stdout(writer)
            .stderr(std::process::Stdio::piped())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{args:?}: {} {err}", o.status);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    assert!(keys.join("host-b.key").exists(), "keys init wrote no key");
    assert!(
        out.join("summary.json").exists(),
        "the run wrote no summary"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
