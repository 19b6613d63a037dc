//! The run's timeline (`supervisor run --trace FILE`): where each traced process writes
//! its marks, and their merge into one Chrome trace-event JSON file at the end.
//!
//! Tracks: the supervisor (pid 1: kills, pauses, respawns, deaths as instants), the
//! medium (pid 2: its tick phases `frames`, `wait`, `step`, `snapshot` — in process,
//! `robots` (every robot senses and decides) and `step` —, deadline misses,
//! the median age of information and loop latency as counters) and one thread track per
//! traced robot under pid 3 (`sense`, `decide`, `act`). Flow arrows go from the medium's
//! `frames` slice that published a frame to the robot's `sense` slice that took it, and
//! from a robot's `act` slice to the medium's `step` slice that used the action (in
//! async, the first step after the action was published, and only the robot's last
//! action before it). Times are µs since the supervisor started the run, on the
//! `CLOCK_MONOTONIC` every process of the machine shares.
//!
//! Bounded: each process's own file holds at most its share of `trace_limit_mb` (a
//! quarter of it: a mark grows about fourfold as JSON), and the merged file stops at the
//! limit with a last instant (and a message) that says where it was cut.

use crate::observe::events::Event;
use anyhow::{Context, Result};
use shared::scenario::Scenario;
use shared::timeline::{self, Kind, Mark, TraceOut};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

const SUPERVISOR: (u32, u32) = (1, 1);
const MEDIUM: (u32, u32) = (2, 2);
const ROBOTS_PID: u32 = 3;
/// A robot's tid: unique across the trace (viewers key threads by tid).
const ROBOT_TID0: u32 = 1000;

/// `CLOCK_MONOTONIC`, ns.
pub fn monotonic_ns() -> u64 {
    use nix::time::{clock_gettime, ClockId};
    clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
    })
}

/// The folder of the processes' own files in run folder `dir`.
pub fn dir_of(dir: &Path) -> PathBuf {
    dir.join("trace")
}

/// Whether robot `id` of `s` is traced.
pub fn traced(s: &Scenario, id: u32) -> bool {
    s.trace.is_some() && s.trace_robots.as_ref().is_none_or(|r| r.contains(id))
}

fn traced_count(s: &Scenario) -> u64 {
    (0..s.robots).filter(|&i| traced(s, i)).count() as u64
}

fn share(s: &Scenario) -> u64 {
    (s.trace_limit_mb << 20) / 4 / (traced_count(s) + 1)
}

/// Where robot `id` writes its marks, when it is traced.
pub fn robot_out(s: &Scenario, dir: Option<&Path>, id: u32) -> Option<TraceOut> {
    let dir = dir?;
    traced(s, id).then(|| TraceOut {
        path: dir.join(format!("robot-{id}.trace")),
        cap: share(s),
    })
}

/// Where the medium writes its marks, when the run is traced.
pub fn medium_out(s: &Scenario, dir: Option<&Path>) -> Option<TraceOut> {
    Some(TraceOut {
        path: dir?.join("medium.trace"),
        cap: share(s),
    })
}

/// What a merge wrote.
#[derive(Debug, Default, PartialEq)]
pub struct Merged {
    /// Trace events written.
    pub events: u64,
    /// Robots whose file was found.
    pub robots: u32,
    /// Files that hit their cap: (who, tick).
    pub capped: Vec<(String, u64)>,
    /// Lines that were not marks.
    pub bad_lines: u64,
    /// Whether the merged file was cut at the limit.
    pub cut: bool,
}

/// The JSON writer, counting bytes against the limit.
struct Out {
    w: std::io::BufWriter<std::fs::File>,
    origin: u64,
    bytes: u64,
    limit: u64,
    events: u64,
    cut: bool,
    line: String,
}

impl Out {
    fn ts(&self, ns: u64) -> String {
        let rel = ns.saturating_sub(self.origin);
        format!("{}.{:03}", rel / 1000, rel % 1000)
    }

    /// Writes one event (the text of an object); false once the limit is reached.
    fn event(&mut self, body: std::fmt::Arguments) -> Result<bool> {
        if self.cut {
            return Ok(false);
        }
        self.line.clear();
        let _ = self.line.write_fmt(body);
        // Room for the cut's own instant and the closing brackets.
        if self.bytes + self.line.len() as u64 + 512 > self.limit {
            self.cut = true;
            return Ok(false);
        }
        let sep = if self.events == 0 { "\n" } else { ",\n" };
        self.w.write_all(sep.as_bytes())?;
        self.w.write_all(self.line.as_bytes())?;
        self.bytes += (sep.len() + self.line.len()) as u64;
        self.events += 1;
        Ok(true)
    }

    fn span(&mut self, (pid, tid): (u32, u32), cat: &str, m: &Mark) -> Result<bool> {
        let (ts, dur) = (self.ts(m.start), m.end - m.start);
        let name = m.kind.name();
        let tick = m.tick;
        let d = format!("{}.{:03}", dur / 1000, dur % 1000);
        self.event(format_args!(
            r#"{{"name":"{name}","cat":"{cat}","ph":"X","pid":{pid},"tid":{tid},"ts":{ts},"dur":{d},"args":{{"tick":{tick}}}}}"#
        ))
    }

    fn instant(&mut self, (pid, tid): (u32, u32), name: &str, at: u64, args: &str) -> Result<bool> {
        let ts = self.ts(at);
        let name = serde_json::to_string(name)?;
        self.event(format_args!(
            r#"{{"name":{name},"ph":"i","s":"t","pid":{pid},"tid":{tid},"ts":{ts},"args":{args}}}"#
        ))
    }

    /// One end of flow `id`: `s` (start) or `f` (finish, bound to the enclosing slice).
    fn flow(
        &mut self,
        (pid, tid): (u32, u32),
        ph: char,
        cat: &str,
        id: u64,
        at: u64,
    ) -> Result<bool> {
        let ts = self.ts(at);
        let bp = if ph == 'f' { r#","bp":"e""# } else { "" };
        self.event(format_args!(
            r#"{{"name":"{cat}","cat":"{cat}","ph":"{ph}","id":{id},"pid":{pid},"tid":{tid},"ts":{ts}{bp}}}"#
        ))
    }

    fn name(
        &mut self,
        (pid, tid): (u32, u32),
        process: bool,
        name: &str,
        sort: u32,
    ) -> Result<bool> {
        let (what, sort_what) = if process {
            ("process_name", "process_sort_index")
        } else {
            ("thread_name", "thread_sort_index")
        };
        let name = serde_json::to_string(name)?;
        self.event(format_args!(
            r#"{{"name":"{what}","ph":"M","pid":{pid},"tid":{tid},"args":{{"name":{name}}}}}"#
        ))?;
        self.event(format_args!(
            r#"{{"name":"{sort_what}","ph":"M","pid":{pid},"tid":{tid},"args":{{"sort_index":{sort}}}}}"#
        ))
    }
}

/// The medium's `frames` slice a frame published at `sent` came from: the slice holding
/// `sent` (lockstep stamps each frame inside it), else the one stamped `sent` (async
/// stamps a round's frames with its start); the flow starts at the returned instant.
fn frame_origin(frames: &[Mark], sent: u64) -> Option<u64> {
    let k = frames.partition_point(|m| m.start <= sent);
    if k > 0 && frames[k - 1].end >= sent {
        return Some(sent);
    }
    frames.iter().find(|m| m.value == sent).map(|m| m.start)
}

/// Merges the files in `trace_dir` and the supervisor's `events` into `out`: every
/// traced robot of `s`, the medium and the supervisor; `started_ns` is the run's start
/// (events count their `wall_seconds` from it, and it is the trace's zero).
pub fn merge(
    s: &Scenario,
    trace_dir: &Path,
    events: &[Event],
    started_ns: u64,
    out: &Path,
) -> Result<Merged> {
    let mut merged = Merged::default();
    let read_limit = share(s).saturating_add(4096);
    let mut read = |p: &Path, who: String| -> Vec<Mark> {
        match timeline::read(p, read_limit) {
            Ok((marks, bad, full)) => {
                merged.bad_lines += bad;
                if let Some(t) = full {
                    merged.capped.push((who, t));
                }
                marks
            }
            Err(_) => Vec::new(),
        }
    };
    let medium = read(&trace_dir.join("medium.trace"), "radio-medium".into());
    let mut robots: Vec<(u32, Vec<Mark>)> = Vec::new();
    for id in (0..s.robots).filter(|&i| traced(s, i)) {
        let p = trace_dir.join(format!("robot-{id}.trace"));
        if p.exists() {
            robots.push((id, read(&p, format!("robot {id}"))));
        }
    }
    merged.robots = robots.len() as u32;
    let mut frames: Vec<Mark> = medium
        .iter()
        .filter(|m| m.kind == Kind::Frames)
        .copied()
        .collect();
    frames.sort_by_key(|m| m.start);
    let mut steps: Vec<Mark> = medium
        .iter()
        .filter(|m| m.kind == Kind::Step)
        .copied()
        .collect();
    steps.sort_by_key(|m| m.start);

    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let mut o = Out {
        w: std::io::BufWriter::new(file),
        origin: started_ns,
        bytes: 0,
        limit: s.trace_limit_mb << 20,
        events: 0,
        cut: false,
        line: String::new(),
    };
    o.w.write_all(br#"{"displayTimeUnit":"ms","traceEvents":["#)?;
    o.name(SUPERVISOR, true, "supervisor", 0)?;
    o.name(SUPERVISOR, false, "supervisor", 0)?;
    let medium_name = match s.transport {
        shared::scenario::Transport::Inproc => "radio-medium (in process)",
        _ => "radio-medium",
    };
    o.name(MEDIUM, true, medium_name, 1)?;
    o.name(MEDIUM, false, medium_name, 0)?;
    o.name((ROBOTS_PID, ROBOT_TID0), true, "robots", 2)?;
    for (id, _) in &robots {
        o.name(
            (ROBOTS_PID, ROBOT_TID0 + id),
            false,
            &format!("robot {id}"),
            *id,
        )?;
    }
    for e in events {
        let at = started_ns + (e.wall_seconds * 1e9) as u64;
        let args =
            serde_json::json!({"tick": e.tick, "robot": e.robot, "cause": e.cause}).to_string();
        o.instant(SUPERVISOR, e.kind.name(), at, &args)?;
        if let Some(r) = e.robot.filter(|&r| traced(s, r)) {
            o.instant((ROBOTS_PID, ROBOT_TID0 + r), e.kind.name(), at, &args)?;
        }
    }
    for m in &medium {
        match m.kind {
            Kind::Miss => {
                let args = format!(r#"{{"tick":{},"robot":{}}}"#, m.tick, m.value);
                o.instant(MEDIUM, m.kind.name(), m.start, &args)?;
                if traced(s, m.value as u32) && m.value < u64::from(s.robots) {
                    o.instant(
                        (ROBOTS_PID, ROBOT_TID0 + m.value as u32),
                        m.kind.name(),
                        m.start,
                        &args,
                    )?;
                }
            }
            Kind::Aoi | Kind::Latency => {
                let (name, ts, v) = (m.kind.name(), o.ts(m.start), m.value);
                let (pid, tid) = MEDIUM;
                o.event(format_args!(
                    r#"{{"name":"{name}","ph":"C","pid":{pid},"tid":{tid},"ts":{ts},"args":{{"{name}":{v}}}}}"#
                ))?;
            }
            _ => {
                o.span(MEDIUM, "medium", m)?;
            }
        }
    }
    let mut flow_id = 0u64;
    let lockstep = s.timing == shared::scenario::Timing::Lockstep;
    for (id, marks) in &robots {
        let track = (ROBOTS_PID, ROBOT_TID0 + id);
        // Async: (step index, act) of the last action before each step.
        let mut used: Vec<(usize, Mark)> = Vec::new();
        for m in marks {
            o.span(track, "robot", m)?;
            match m.kind {
                Kind::Sense if m.value != 0 => {
                    if let Some(from) = frame_origin(&frames, m.value) {
                        // Inside the sense slice, not before the publish.
                        let to = from.max(m.start) + (m.end - from.max(m.start)) / 2;
                        if from <= to && to <= m.end {
                            flow_id += 1;
                            o.flow(MEDIUM, 's', "frame", flow_id, from)?;
                            o.flow(track, 'f', "frame", flow_id, to)?;
                        }
                    }
                }
                Kind::Act => {
                    let k = if lockstep {
                        // The medium may step before the robot's send returned.
                        steps
                            .iter()
                            .position(|st| st.tick == m.tick && st.start >= m.start)
                    } else {
                        Some(steps.partition_point(|st| st.start < m.end))
                            .filter(|&k| k < steps.len())
                    };
                    if let Some(k) = k {
                        match used.last_mut() {
                            Some(last) if last.0 == k => last.1 = *m,
                            _ => used.push((k, *m)),
                        }
                    }
                }
                _ => {}
            }
        }
        for (k, act) in used {
            let st = steps[k];
            let to = st.start + (st.end - st.start) / 2;
            flow_id += 1;
            o.flow(
                track,
                's',
                "action",
                flow_id,
                (act.start + (act.end - act.start) / 2).min(to),
            )?;
            o.flow(MEDIUM, 'f', "action", flow_id, to)?;
        }
    }
    if o.cut {
        o.cut = false;
        let at = medium.iter().map(|m| m.end).max().unwrap_or(started_ns);
        let args = format!(r#"{{"limit_mb":{}}}"#, s.trace_limit_mb);
        o.instant(SUPERVISOR, "trace cut at its limit", at, &args)?;
        merged.cut = true;
    }
    for (who, tick) in &merged.capped {
        let args = format!(r#"{{"tick":{tick},"who":{}}}"#, serde_json::to_string(who)?);
        o.instant(SUPERVISOR, "trace file full", started_ns, &args)?;
    }
    o.w.write_all(b"\n]}\n")?;
    o.w.flush()?;
    merged.events = o.events;
    Ok(merged)
}

/// What the merge says on stderr when something was left out.
pub fn warnings(m: &Merged, s: &Scenario) -> Vec<String> {
    let mut w = Vec::new();
    if m.cut {
        w.push(format!(
            "trace: cut at --trace-limit-mb {} (later robots' events are left out); raise it or trace fewer robots (--trace-robots)",
            s.trace_limit_mb
        ));
    }
    for (who, tick) in &m.capped {
        w.push(format!(
            "trace: {who}'s own file reached its share of --trace-limit-mb {} at tick {tick}; its later events are left out",
            s.trace_limit_mb
        ));
    }
    w
}
