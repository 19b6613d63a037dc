//! `supervisor replay FILE [--out DIR] [--partial]`: rebuilds a run's outputs from its
//! recording alone.
//!
//! The recorded ticks go through the very `Recorder` a live run uses, so `metrics.csv`
//! (and `poses.csv` when the recorded scenario has `poses` on) come out byte for byte as
//! the live run wrote them; `events.csv` and `scenario.toml` too. `summary.json` is rebuilt
//! from the ticks (`ticks_recorded`, `final`, `deadline_misses`, `invalid_samples.action`,
//! `events`, the scenario) and, for what ticks cannot tell, from the recording's end record:
//! `reason`, `detail`, the wall-clock fields `wall_seconds`, `ticks_per_second`,
//! `startup_seconds`, and `invalid_samples.snapshot` and `detection`. A whole recording
//! therefore gives the live run's `summary.json`; replay says so, or names the fields that
//! differ.
//!
//! A recording that is torn (the run was killed) or damaged is refused with the tick up to
//! which it is readable (exit code 1, nothing written); `--partial` replays that much.
//! Then `summary.json` has `reason` `partial-recording`, `detail` saying what is missing,
//! `wall_seconds` and `ticks_per_second` from the recording's own clock (the recorder's,
//! not the live metrics', so they differ slightly from what the live run would have
//! written), and `startup_seconds`, `invalid_samples.snapshot` 0 and `detection` null
//! (unknown).
//!
//! No plots: `crate::lab::plot` draws sweep folders only.

use crate::observe::events::EventLog;
use crate::observe::metrics::{centroid, TickMetrics};
use crate::observe::output::{Detection, Reason, Summary};
use crate::observe::record::{self, Item, Reader, RunEnd, Scan};
use crate::observe::sink::TickSink;
use crate::observe::sink::{Outcome, Recorder};
use crate::usage::UsageError;
use anyhow::{anyhow, Context, Result};
use clap::Args;
use shared::scenario::Scenario;
use shared::wire::{RobotTruth, SnapshotHeader};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `supervisor replay` flags.
#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The recording (written by `supervisor run --record FILE`).
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Output folder; must not exist or be empty [default: FILE.replay].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replay as much of a torn or damaged recording as is readable, instead of refusing it.
    #[arg(long)]
    pub partial: bool,
}

/// Replays a recording; returns the exit code.
pub fn main(args: &ReplayArgs) -> Result<u8> {
    let r = replay(&args.file, args.out.as_deref(), args.partial)?;
    say!("{}", r.describe());
    Ok(0)
}

/// What a replay did.
#[derive(Debug)]
pub struct Replayed {
    /// The output folder.
    pub dir: PathBuf,
    /// The summary written.
    pub summary: Summary,
    /// Why the recording was not whole, if it was not (then only a part was replayed).
    pub problem: Option<String>,
    /// For a whole recording: the top-level `summary.json` fields that differ from the live
    /// run's (empty: identical).
    pub differs: Option<Vec<String>>,
}

impl Replayed {
    /// A few lines for the terminal.
    pub fn describe(&self) -> String {
        let s = &self.summary;
        let f = s.r#final.unwrap_or_default();
        let mut out = format!(
            "replayed {} ticks (0..={}) of {} robots, {} over {}, seed {}\n  final tick {}: alive {}, connected {}, sub-swarms {}, distance {:.3}\n  results in {}",
            s.ticks_recorded, f.tick, s.robots, s.algorithm, s.transport, s.seed, f.tick, f.alive, f.connected, f.subswarms, f.distance, self.dir.display()
        );
        if let Some(p) = &self.problem {
            out.push_str(&format!("\n  partial: {p}"));
        }
        match &self.differs {
            Some(d) if d.is_empty() => {
                out.push_str("\n  summary.json: identical to the live run's")
            }
            Some(d) => out.push_str(&format!(
                "\n  summary.json: differs from the live run's in {}",
                d.join(", ")
            )),
            None => {}
        }
        out
    }
}

/// The default output folder of a replay: `FILE.replay` next to the file.
pub fn default_out(file: &Path) -> PathBuf {
    let mut s = file.as_os_str().to_os_string();
    s.push(".replay");
    PathBuf::from(s)
}

fn open(file: &Path) -> Result<Reader<std::io::BufReader<std::fs::File>>> {
    match Reader::open(file) {
        Err(e) => Err(UsageError(format!("FILE {}: {e}", file.display())).into()),
        Ok(Err(e)) => Err(UsageError(format!(
            "FILE {} is not a readable recording: {e}",
            file.display()
        ))
        .into()),
        Ok(Ok(r)) => Ok(r),
    }
}

fn scan_file(file: &Path) -> Result<Scan> {
    let f = std::fs::File::open(file)
        .map_err(|e| UsageError(format!("FILE {}: {e}", file.display())))?;
    // The scan fails only on the header: not a recording at all (bad input, exit 2). A
    // recording damaged after its header is the scan's `problem` (an error, exit 1).
    record::scan(std::io::BufReader::with_capacity(1 << 20, f)).map_err(|e| {
        UsageError(format!(
            "FILE {} is not a readable recording: {e}",
            file.display()
        ))
        .into()
    })
}

/// The `final` row of `summary.json`, as the live `Recorder` computes it.
fn final_row(
    s: &Scenario,
    start: Option<(f64, f64)>,
    h: &SnapshotHeader,
    truth: &[RobotTruth],
) -> TickMetrics {
    crate::observe::sink::tick_metrics(
        h,
        truth,
        crate::observe::metrics::MetricParams::of(s),
        start,
    )
}

/// `detection` of the live run's summary, from the end record.
fn detection_of(end: &RunEnd) -> Option<Detection> {
    #[derive(serde::Deserialize)]
    struct D {
        kills: usize,
        median_ticks: f64,
        max_ticks: u64,
        median_ms: f64,
        max_ms: f64,
    }
    let v: serde_json::Value = serde_json::from_str(&end.summary_json).ok()?;
    let d: D = serde_json::from_value(v.get("detection")?.clone()).ok()?;
    Some(Detection {
        kills: d.kills,
        median_ticks: d.median_ticks,
        max_ticks: d.max_ticks,
        median_ms: d.median_ms,
        max_ms: d.max_ms,
    })
}

/// The top-level keys whose values differ between two JSON objects.
fn differing_keys(a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
        return vec!["(not an object)".into()];
    };
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .cloned()
        .collect()
}

/// Replays `file` into `out` (default [`default_out`]); `partial` accepts a torn or
/// damaged recording and replays what is readable.
pub fn replay(file: &Path, out: Option<&Path>, partial: bool) -> Result<Replayed> {
    // Before opening it: opening a FIFO blocks, where no signal reaches the run's flag.
    if !file.is_file() {
        let why = if file.exists() {
            "not a regular file (a replay reads the file twice: a FIFO, device or folder cannot be replayed)"
        } else {
            "no such file"
        };
        return Err(UsageError(format!("FILE {}: {why}", file.display())).into());
    }
    let scan = scan_file(file)?;
    let problem = scan.problem_text();
    if let Some(p) = &problem {
        if !partial {
            let hint = match scan.last_tick {
                Some(t) => format!("; `supervisor replay --partial` replays ticks 0..={t}"),
                None => String::new(),
            };
            return Err(anyhow!("{}: {p}{hint}; nothing written", file.display()));
        }
        if scan.last_tick.is_none() {
            return Err(anyhow!("{}: {p}; nothing to replay", file.display()));
        }
    }
    let dir = out.map_or_else(|| default_out(file), Path::to_path_buf);
    let mut s = scan.scenario.clone();
    let recorded_out = s.out.take();
    s.out = Some(dir.clone());
    let dir = crate::observe::output::prepare_out(&s)?;
    s.out = recorded_out;

    std::fs::write(
        crate::observe::run_dir::RunDir::new(&dir).scenario(),
        toml::to_string(&s).context("serialising scenario")?,
    )
    .context("writing scenario.toml")?;
    let mut rec = Recorder::new(&dir, &s)?;
    let mut events = EventLog::create(&dir)?;
    events.name_hosts(&s);
    let mut reader = open(file)?;
    let last_tick = scan.last_tick;
    let mut start = None;
    let mut last: Option<(SnapshotHeader, Vec<RobotTruth>, u64)> = None;
    let mut rows = 0u64;
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    loop {
        let item = match reader.next_item() {
            Ok(Some(it)) => it,
            Ok(None) => break,
            // The scan found the same damage: stop where it did.
            Err(_) => break,
        };
        match item {
            Item::Tick(t) => {
                if Some(t.header.tick) > last_tick {
                    break;
                }
                if t.header.tick == 0 {
                    start = centroid(&t.truth);
                }
                rec.tick(&t.header, &t.truth)?;
                rows += 1;
                last = Some((t.header, t.truth, t.wall_ns));
            }
            Item::Event(e) => {
                *counts.entry(e.kind.name().to_string()).or_default() += 1;
                events.push(e)?;
            }
            Item::End(_) => break,
        }
    }
    let r#final = last.as_ref().map(|(h, t, _)| final_row(&s, start, h, t));
    let end = if problem.is_none() {
        scan.end.as_ref()
    } else {
        None
    };
    let (reason, detail, wall, tps, startup, snapshot, detection) = match end {
        Some(e) => (
            e.reason,
            e.detail.clone(),
            e.wall_seconds,
            Some(e.ticks_per_second),
            e.startup_seconds,
            e.invalid_snapshots,
            detection_of(e),
        ),
        None => {
            let wall = last.as_ref().map_or(0.0, |l| l.2 as f64 / 1e9);
            (
                Reason::PartialRecording,
                problem.clone(),
                wall,
                None,
                0.0,
                0,
                None,
            )
        }
    };
    // Where the live run's processes ran is not in the ticks: carry it over.
    let live = end
        .as_ref()
        .and_then(|e| serde_json::from_str::<serde_json::Value>(&e.summary_json).ok());
    let cpu = live
        .as_ref()
        .and_then(|v| v.get("cpu")?.as_u64())
        .map(|c| c as usize);
    let cpus = live
        .as_ref()
        .and_then(|v| serde_json::from_value(v.get("cpus")?.clone()).ok())
        .unwrap_or_default();
    let hosts: Vec<crate::observe::output::HostReport> = live
        .as_ref()
        .and_then(|v| serde_json::from_value(v.get("hosts")?.clone()).ok())
        .unwrap_or_default();
    let outcome = Outcome {
        reason,
        detail,
        r#final,
        ticks_recorded: rows,
        wall_seconds: wall,
        ticks_per_second: tps,
        startup_seconds: startup,
        cpu,
        cpus,
        events: counts,
        detection,
        invalid_snapshots: snapshot,
        recovery: rec.recovery(events.events()),
        hosts,
    };
    let summary = rec.summary(&s, outcome);
    summary.write(&dir)?;
    let differs = end.map(|e| {
        let live: serde_json::Value =
            serde_json::from_str(&e.summary_json).unwrap_or(serde_json::Value::Null);
        let ours = serde_json::to_value(&summary).unwrap_or(serde_json::Value::Null);
        differing_keys(&live, &ours)
    });
    Ok(Replayed {
        dir,
        summary,
        problem,
        differs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::record::tests::{expected_last, sample, tempdir, tick_ends};
    use crate::observe::record::RecordOptions;

    fn lines(p: &Path) -> Vec<String> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .map(str::to_string)
            .collect()
    }

    #[test]
    fn a_whole_recording_replays_to_one_metrics_row_per_tick_and_its_live_summary() {
        let (bytes, s, world) = sample(12, 90, RecordOptions::default(), true);
        let dir = tempdir("whole");
        let f = dir.join("r.swarm");
        std::fs::write(&f, &bytes).unwrap();
        let r = replay(&f, None, false).unwrap();
        assert_eq!(r.dir, dir.join("r.swarm.replay"));
        assert!(r.problem.is_none());
        let m = lines(&r.dir.join("metrics.csv"));
        assert_eq!(m.len(), 1 + world.len());
        assert_eq!(r.summary.ticks_recorded, 90);
        assert_eq!(r.summary.reason, Reason::Completed);
        assert_eq!(r.summary.scenario, s);
        // The synthetic end record was made from a summary without `final` and events:
        // those differ; what it holds (the wall-clock fields, reason...) is taken over.
        let d = r.differs.clone().unwrap();
        assert!(
            d.contains(&"final".to_string()) && d.contains(&"events".to_string()),
            "{d:?}"
        );
        for k in [
            "wall_seconds",
            "ticks_per_second",
            "startup_seconds",
            "reason",
            "scenario",
            "ticks_recorded",
        ] {
            assert!(!d.contains(&k.to_string()), "{k} differs: {d:?}");
        }
        assert_eq!(r.summary.wall_seconds, 1.25);
        assert_eq!(r.summary.invalid_samples.snapshot, 3);
        assert_eq!(lines(&r.dir.join("events.csv")).len(), 3);
        // The folder is not reused.
        assert!(replay(&f, None, false).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_cut_recording_is_refused_with_its_last_tick_and_replayed_that_far_with_partial() {
        let (bytes, _, _) = sample(9, 120, RecordOptions::default(), true);
        let (start, ends) = tick_ends(&bytes);
        let dir = tempdir("cut");
        let whole = dir.join("whole.swarm");
        std::fs::write(&whole, &bytes).unwrap();
        let full = lines(&replay(&whole, None, false).unwrap().dir.join("metrics.csv"));
        let mut cuts: Vec<u64> = (0..60)
            .map(|i| start + (bytes.len() as u64 - start) * i / 60)
            .collect();
        cuts.extend(ends.iter().take(5).map(|e| e.0));
        cuts.extend([start - 1, start, start + 1, bytes.len() as u64 - 1]);
        for (i, &cut) in cuts.iter().enumerate() {
            let f = dir.join(format!("cut{i}.swarm"));
            std::fs::write(&f, &bytes[..cut as usize]).unwrap();
            let err = replay(&f, Some(&dir.join(format!("no{i}"))), false)
                .unwrap_err()
                .to_string();
            assert!(
                !dir.join(format!("no{i}")).join("metrics.csv").exists(),
                "nothing written"
            );
            let want = expected_last(&ends, cut);
            match want {
                Some(t) => assert!(
                    err.contains(&format!("readable up to tick {t} ")),
                    "cut {cut}: {err}"
                ),
                None => assert!(err.contains("no tick"), "cut {cut}: {err}"),
            }
            let r = replay(&f, Some(&dir.join(format!("p{i}"))), true);
            match want {
                None => assert!(r.is_err()),
                Some(t) => {
                    let r = r.unwrap();
                    let m = lines(&r.dir.join("metrics.csv"));
                    assert_eq!(m.len() as u64, t + 2, "cut {cut}: header and ticks 0..={t}");
                    assert_eq!(m[..], full[..m.len()], "the rows are the whole replay's");
                    assert_eq!(r.summary.reason, Reason::PartialRecording);
                    assert_eq!(r.summary.ticks_recorded, t + 1);
                    assert!(r.problem.is_some());
                }
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_flipped_byte_is_refused_and_partial_replays_the_ticks_before_it() {
        let (mut bytes, _, _) = sample(9, 100, RecordOptions::default(), true);
        let (_, ends) = tick_ends(&bytes);
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0x10;
        let dir = tempdir("flip");
        let f = dir.join("r.swarm");
        std::fs::write(&f, &bytes).unwrap();
        let err = replay(&f, Some(&dir.join("a")), false)
            .unwrap_err()
            .to_string();
        assert!(err.contains("corrupt frame at byte"), "{err}");
        let r = replay(&f, Some(&dir.join("b")), true).unwrap();
        let frame_start = ends
            .iter()
            .map(|e| e.0)
            .rfind(|&e| e <= mid as u64)
            .unwrap();
        let t = expected_last(&ends, frame_start).unwrap();
        assert_eq!(r.summary.ticks_recorded, t + 1);
        assert!(r
            .problem
            .unwrap()
            .contains(&format!("readable up to tick {t} ")));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn missing_and_foreign_files_are_clear_errors() {
        let dir = tempdir("foreign");
        let e = replay(&dir.join("nope.swarm"), None, false).unwrap_err();
        assert!(e.downcast_ref::<UsageError>().is_some(), "{e}");
        let f = dir.join("x.swarm");
        std::fs::write(&f, b"hello, this is not a recording").unwrap();
        let e = replay(&f, None, true).unwrap_err().to_string();
        assert!(e.contains("not a swarm recording"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
