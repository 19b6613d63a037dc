//! The run's timeline (`supervisor run --trace FILE`): where each traced process writes
//! its marks, and their merge into one Chrome trace-event JSON file at the end.
//!
//! Tracks: the supervisor (pid 1: kills, pauses, respawns, deaths as instants), the
//! medium (pid 2: its tick phases `frames`, `wait`, `step`, `snapshot` — in process,
//! `robots` (every robot senses and decides) and `step` —, deadline misses,
//! the median age of information, loop latency and radio messages lost as counters) and one thread track per
//! traced robot under pid 3 (`sense`, `decide`, `act`). Flow arrows go from the medium's
//! `frames` slice that published a frame to the robot's `sense` slice that took it, and
//! from a robot's `act` slice to the medium's `step` slice that used the action (in
//! async, the first step after the action was published, and only the robot's last
//! action before it). Times are µs since the supervisor started the run, on the
//! `CLOCK_MONOTONIC` every process of the machine shares.
//!
//! Remote hosts (`--host`): their robots' files come back through their bridge, already
//! moved onto this machine's clock by the measured offset ([`crate::hosts::trace`]), and
//! go on the robots' tracks like local ones; each host has a process of four tracks, its
//! agent's and its bridge's two relay loops (`relay-frames`, `relay-actions` per batch).
//! A remote robot's frame arrows are matched by the frame's own stamp, which crossed the
//! link unchanged (exact); its action arrows in lockstep go to the step of the act's tick
//! (exact), but in async which step first used the action depends on when it crossed
//! the link, which no mark says: there a remote robot has no action arrows.
//!
//! Bounded: each process's own file holds at most its share of `trace_limit_mb` (an
//! eighth of it: a 32-byte mark grows about sixfold as JSON, its flows included), and the
//! merged file stops at the limit with a last instant (and a message) that says where it
//! was cut.

use crate::observe::events::Event;
use anyhow::{Context, Result};
use shared::scenario::Scenario;
use shared::timeline::{self, Kind, Mark, TraceOut};
use std::io::Write as _;
use std::path::{Path, PathBuf};

const SUPERVISOR: (u32, u32) = (1, 1);
const MEDIUM: (u32, u32) = (2, 2);
const ROBOTS_PID: u32 = 3;
/// A robot's tid: unique across the trace (viewers key threads by tid).
const ROBOT_TID0: u32 = 1000;
/// Host `k`'s pid is this plus `k`; its relay loops' tids follow [`HOST_TID0`].
const HOST_PID0: u32 = 10;
const HOST_TID0: u32 = 100;
/// A host's relay loops: (who, what, track name).
const RELAYS: [(&str, &str, &str); 4] = [
    ("agent", "frames", "agent: frames in"),
    ("agent", "actions", "agent: actions out"),
    ("bridge", "frames", "bridge: frames out"),
    ("bridge", "actions", "bridge: actions in"),
];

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

/// Each file's cap: an eighth of the limit over the traced robots, the medium and each
/// host's four relay loops.
pub fn share(s: &Scenario) -> u64 {
    let files = traced_count(s) + 1 + RELAYS.len() as u64 * s.hosts.len() as u64;
    (s.trace_limit_mb << 20) / 8 / files
}

/// Where robot `id` writes its marks, when it is traced.
pub fn robot_out(s: &Scenario, dir: Option<&Path>, id: u32) -> Option<TraceOut> {
    let dir = dir?;
    traced(s, id).then(|| TraceOut {
        path: dir.join(format!("robot-{id}.trace")),
        cap: share(s),
    })
}

/// One relay loop's file name in the trace folder: `who` is `agent` or `bridge`,
/// `what` `frames` or `actions`.
pub fn relay_file(who: &str, host: &str, what: &str) -> String {
    format!("{who}-{host}-{what}.trace")
}

/// Where a host's relay loop writes its marks (`who` `agent` or `bridge`, `what`
/// `frames` or `actions`), when the run is traced.
pub fn relay_out(
    s: &Scenario,
    dir: Option<&Path>,
    who: &str,
    host: &str,
    what: &str,
) -> Option<TraceOut> {
    Some(TraceOut {
        path: dir?.join(relay_file(who, host, what)),
        cap: share(s),
    })
    .filter(|_| s.trace.is_some())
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
    /// Records that were not marks (a remote host's included).
    pub bad_lines: u64,
    /// Files left out whole: (who, why).
    pub unreadable: Vec<(String, String)>,
    /// Whether the merged file was cut at the limit.
    pub cut: bool,
}

/// Bytes of JSON held before one `write`.
const BLOCK: usize = 1 << 20;

/// One hot event's text (a span or a flow's end: each bounded), its separator first,
/// built in a fixed array so that each piece is a few moves, not a `memcpy` call.
struct Line {
    b: [u8; 256],
    n: usize,
}

impl Line {
    const SEP: &'static [u8] = b",\n";

    /// Empties it but for the separator.
    #[inline(always)]
    fn clear(&mut self) {
        self.b[..2].copy_from_slice(Self::SEP);
        self.n = 2;
    }

    #[inline(always)]
    fn s(&mut self, s: &[u8]) {
        self.b[self.n..self.n + s.len()].copy_from_slice(s);
        self.n += s.len();
    }

    /// `v` in decimal, written in place two digits at a time.
    #[inline(always)]
    fn u(&mut self, mut v: u64) {
        const PAIRS: &[u8; 200] = b"000102030405060708091011121314151617181920212223242526272829\
            303132333435363738394041424344454647484950515253545556575859\
            606162636465666768697071727374757677787980818283848586878889\
            90919293949596979899";
        let end = self.n + v.checked_ilog10().unwrap_or(0) as usize + 1;
        let mut i = end;
        while v >= 100 {
            let d = (v % 100) as usize * 2;
            v /= 100;
            i -= 2;
            self.b[i..i + 2].copy_from_slice(&PAIRS[d..d + 2]);
        }
        if v >= 10 {
            let d = v as usize * 2;
            self.b[i - 2..i].copy_from_slice(&PAIRS[d..d + 2]);
        } else {
            self.b[i - 1] = b'0' + v as u8;
        }
        self.n = end;
    }

    /// `ns` as µs with three decimals.
    #[inline(always)]
    fn us(&mut self, ns: u64) {
        self.u(ns / 1000);
        let f = ns % 1000;
        let digit = |d: u64| b'0' + d as u8;
        self.s(&[b'.', digit(f / 100), digit(f / 10 % 10), digit(f % 10)]);
    }
}

/// A track's event openings, written once: a span's of each kind up to its `ts`, and
/// each flow end's up to its `ts`.
struct Track {
    ids: (u32, u32),
    spans: Vec<Vec<u8>>,
    /// (`s` frame, `f` frame, `s` action, `f` action).
    flows: [Vec<u8>; 4],
}

impl Track {
    fn new(ids: (u32, u32)) -> Self {
        let (pid, tid) = ids;
        let track = format!(r#""pid":{pid},"tid":{tid},"ts":"#);
        let flow = |cat: &str, ph: &str| {
            let bp = if ph == "f" { r#""bp":"e","# } else { "" };
            format!(r#"{{"name":"{cat}","cat":"{cat}","ph":"{ph}",{bp}{track}"#).into_bytes()
        };
        Self {
            ids,
            spans: Kind::ALL
                .iter()
                .map(|k| format!(r#"{{"name":"{}","ph":"X",{track}"#, k.name()).into_bytes())
                .collect(),
            flows: [
                flow("frame", "s"),
                flow("frame", "f"),
                flow("action", "s"),
                flow("action", "f"),
            ],
        }
    }
}

/// A flow's kind and end, as [`Track::flows`] orders them.
#[derive(Clone, Copy)]
enum FlowEnd {
    FrameStart = 0,
    FrameEnd = 1,
    ActionStart = 2,
    ActionEnd = 3,
}

/// A JSON string.
fn json_str(s: &str) -> Result<String> {
    Ok(serde_json::to_string(s)?)
}

/// The JSON writer: events written into one buffer, the buffer in blocks; their bytes
/// counted against the limit.
struct Out {
    file: std::fs::File,
    buf: Vec<u8>,
    line: Line,
    origin: u64,
    /// Bytes of the events kept (separators included).
    bytes: u64,
    /// Bytes the events may take; `reserve` of them are kept for the closing instants.
    limit: u64,
    reserve: u64,
    events: u64,
    cut: bool,
}

impl Out {
    fn new(file: std::fs::File, origin: u64, limit: u64, reserve: u64) -> Self {
        Self {
            file,
            buf: Vec::with_capacity(BLOCK + 4096),
            line: Line { b: [0; 256], n: 0 },
            origin,
            bytes: 0,
            limit,
            reserve,
            events: 0,
            cut: false,
        }
    }

    /// Counts an event of `len` bytes if it fits, with room for the closing instants and
    /// brackets; false once the limit is reached.
    #[inline]
    fn fits(&mut self, len: usize) -> bool {
        if self.cut || self.bytes + len as u64 + self.reserve > self.limit {
            self.cut = true;
            return false;
        }
        self.bytes += len as u64;
        self.events += 1;
        true
    }

    #[inline]
    fn spill(&mut self) -> Result<()> {
        if self.buf.len() >= BLOCK {
            self.file.write_all(&self.buf)?;
            self.buf.clear();
        }
        Ok(())
    }

    /// Writes one event, `sep_and_text` (the first event has no comma).
    fn event(&mut self, sep_and_text: &[u8]) -> Result<bool> {
        let text = &sep_and_text[usize::from(self.events == 0)..];
        if !self.fits(text.len()) {
            return Ok(false);
        }
        self.buf.extend_from_slice(text);
        self.spill()?;
        Ok(true)
    }

    /// Writes the line built.
    #[inline]
    fn line(&mut self) -> Result<bool> {
        let n = std::mem::replace(&mut self.line.n, 0);
        let skip = usize::from(self.events == 0);
        if !self.fits(n - skip) {
            return Ok(false);
        }
        self.buf.extend_from_slice(&self.line.b[skip..n]);
        self.spill()?;
        Ok(true)
    }

    fn span(&mut self, track: &Track, m: &Mark) -> Result<bool> {
        if self.cut {
            return Ok(false);
        }
        let l = &mut self.line;
        l.clear();
        l.s(&track.spans[m.kind as usize]);
        l.us(m.start.saturating_sub(self.origin));
        l.s(br#","dur":"#);
        l.us(m.end - m.start);
        l.s(br#","args":{"tick":"#);
        l.u(m.tick);
        l.s(b"}}");
        self.line()
    }

    /// One end of flow `id` (a finish binds to the enclosing slice).
    fn flow(&mut self, track: &Track, end: FlowEnd, id: u64, at: u64) -> Result<bool> {
        if self.cut {
            return Ok(false);
        }
        let l = &mut self.line;
        l.clear();
        l.s(&track.flows[end as usize]);
        l.us(at.saturating_sub(self.origin));
        l.s(br#","id":"#);
        l.u(id);
        l.s(b"}");
        self.line()
    }

    fn counter(&mut self, track: &Track, m: &Mark) -> Result<bool> {
        let (pid, tid) = track.ids;
        let name = m.kind.name();
        self.other(format_args!(
            r#"{{"name":"{name}","ph":"C","pid":{pid},"tid":{tid},"ts":{},"args":{{"{name}":{}}}}}"#,
            Us(m.start.saturating_sub(self.origin)),
            m.value
        ))
    }

    /// Any other event (rare: formatted).
    fn other(&mut self, text: std::fmt::Arguments) -> Result<bool> {
        if self.cut {
            return Ok(false);
        }
        let text = format!(",\n{text}");
        self.event(text.as_bytes())
    }

    fn instant(&mut self, (pid, tid): (u32, u32), name: &str, at: u64, args: &str) -> Result<bool> {
        let name = json_str(name)?;
        let ts = Us(at.saturating_sub(self.origin));
        self.other(format_args!(
            r#"{{"name":{name},"ph":"i","s":"t","pid":{pid},"tid":{tid},"ts":{ts},"args":{args}}}"#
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
        let name = json_str(name)?;
        self.other(format_args!(
            r#"{{"name":"{what}","ph":"M","pid":{pid},"tid":{tid},"args":{{"name":{name}}}}}"#
        ))?;
        self.other(format_args!(
            r#"{{"name":"{sort_what}","ph":"M","pid":{pid},"tid":{tid},"args":{{"sort_index":{sort}}}}}"#
        ))
    }

    /// Writes what is held and the closing brackets.
    fn finish(mut self) -> Result<u64> {
        self.buf.extend_from_slice(b"\n]}\n");
        self.file.write_all(&self.buf)?;
        Ok(self.events)
    }
}

/// ns shown as µs with three decimals.
struct Us(u64);

impl std::fmt::Display for Us {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}.{:03}", self.0 / 1000, self.0 % 1000)
    }
}

/// The medium's marks of `kind`, sorted by start.
fn by_start(medium: &[Mark], kind: Kind) -> Vec<Mark> {
    let mut marks: Vec<Mark> = medium.iter().filter(|m| m.kind == kind).copied().collect();
    marks.sort_by_key(|m| m.start);
    marks
}

/// The medium's `frames` slices, sorted by start, and by their stamp (`value`, then
/// start) for [`frame_origin`].
struct Frames {
    by_start: Vec<Mark>,
    by_stamp: Vec<(u64, u64)>,
}

impl Frames {
    fn new(medium: &[Mark]) -> Self {
        let by_start = by_start(medium, Kind::Frames);
        let mut by_stamp: Vec<(u64, u64)> = by_start.iter().map(|m| (m.value, m.start)).collect();
        by_stamp.sort_unstable();
        Self { by_start, by_stamp }
    }

    /// The medium's `frames` slice a frame published at `sent` came from: the slice
    /// holding `sent` (lockstep stamps each frame inside it), else the first one stamped
    /// `sent` (async stamps a round's frames with its start); the flow starts at the
    /// returned instant. `at` is where the robot's last search ended.
    fn origin(&self, sent: u64, at: &mut [usize; 2]) -> Option<u64> {
        let frames = &self.by_start;
        let k = partition_near(frames, &mut at[0], |m| m.start <= sent);
        if k > 0 && frames[k - 1].end >= sent {
            return Some(sent);
        }
        let j = partition_near(&self.by_stamp, &mut at[1], |&(v, _)| v < sent);
        self.by_stamp
            .get(j)
            .filter(|&&(v, _)| v == sent)
            .map(|&(_, start)| start)
    }
}

/// The medium's `step` slices, sorted by start, and their (tick, start, index) sorted,
/// to find the step that used an action without a scan per action.
struct Steps {
    by_start: Vec<Mark>,
    by_tick: Vec<(u64, u64, usize)>,
}

impl Steps {
    fn new(medium: &[Mark]) -> Self {
        let by_start = by_start(medium, Kind::Step);
        let mut by_tick: Vec<(u64, u64, usize)> = by_start
            .iter()
            .enumerate()
            .map(|(k, m)| (m.tick, m.start, k))
            .collect();
        by_tick.sort_unstable();
        Self { by_start, by_tick }
    }

    /// Lockstep: the first step of the act's tick starting at or after the act (the
    /// medium may step before the robot's send returned). Async: the first step after
    /// the action was published. `at` is where the robot's last search ended.
    fn used(&self, act: &Mark, lockstep: bool, at: &mut usize) -> Option<usize> {
        if lockstep {
            let j = partition_near(&self.by_tick, at, |&(t, s, _)| {
                (t, s) < (act.tick, act.start)
            });
            let &(t, _, k) = self.by_tick.get(j)?;
            // The earliest-starting such step is the first by start too.
            (t == act.tick).then_some(k)
        } else {
            Some(partition_near(&self.by_start, at, |st| st.start < act.end))
                .filter(|&k| k < self.by_start.len())
        }
    }
}

/// `v.partition_point(pred)`, trying first where the last search ended (`at`) and the
/// index after it: a robot's marks come in time order, a tick at a time.
fn partition_near<T>(v: &[T], at: &mut usize, pred: impl Fn(&T) -> bool) -> usize {
    let is =
        |k: usize| k <= v.len() && (k == 0 || pred(&v[k - 1])) && (k == v.len() || !pred(&v[k]));
    let k = [*at, *at + 1]
        .into_iter()
        .find(|&k| is(k))
        .unwrap_or_else(|| v.partition_point(&pred));
    *at = k;
    k
}

/// Merges the files in `trace_dir` and the supervisor's `events` into `out`: every
/// traced robot of `s`, the medium and the supervisor; `started_ns` is the run's start
/// (events count their `wall_seconds` from it, and it is the trace's zero). Robots'
/// files are read one at a time, as they are written out.
pub fn merge(
    s: &Scenario,
    trace_dir: &Path,
    events: &[Event],
    started_ns: u64,
    out: &Path,
) -> Result<Merged> {
    let mut merged = Merged::default();
    let read_limit = share(s).saturating_add(4096);
    let read = |merged: &mut Merged, p: &Path, who: String| -> Vec<Mark> {
        match timeline::read(p, read_limit) {
            Ok((marks, bad, full)) => {
                merged.bad_lines += bad;
                if let Some(t) = full {
                    merged.capped.push((who, t));
                }
                marks
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => {
                merged.unreadable.push((who, e.to_string()));
                Vec::new()
            }
        }
    };
    let medium = read(
        &mut merged,
        &trace_dir.join("medium.trace"),
        "radio-medium".into(),
    );
    let robots: Vec<(u32, PathBuf)> = (0..s.robots)
        .filter(|&i| traced(s, i))
        .map(|id| (id, trace_dir.join(format!("robot-{id}.trace"))))
        .filter(|(_, p)| p.exists())
        .collect();
    merged.robots = robots.len() as u32;
    let frames = Frames::new(&medium);
    let steps = Steps::new(&medium);

    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    // The closing instants (the cut, each full file) have room kept for them.
    let reserve =
        512 + 256 * (robots.len() as u64 + 1 + RELAYS.len() as u64 * s.hosts.len() as u64);
    let mut o = Out::new(file, started_ns, s.trace_limit_mb << 20, reserve);
    o.buf
        .extend_from_slice(br#"{"displayTimeUnit":"ms","traceEvents":["#);
    let medium_track = Track::new(MEDIUM);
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
    let mut relays = Vec::new();
    for (k, h) in s.hosts.iter().enumerate() {
        let pid = HOST_PID0 + k as u32;
        o.name(
            (pid, HOST_TID0),
            true,
            &format!("host {}", h.name),
            3 + k as u32,
        )?;
        for (j, (who, what, name)) in RELAYS.iter().enumerate() {
            let ids = (pid, HOST_TID0 + (RELAYS.len() * k + j) as u32);
            o.name(ids, false, name, j as u32)?;
            let path = trace_dir.join(relay_file(who, &h.name, what));
            relays.push((Track::new(ids), path, format!("host {}'s {name}", h.name)));
        }
    }
    let remote: Vec<std::ops::Range<u32>> = s.host_ids();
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
            Kind::Aoi | Kind::Latency | Kind::Dropped => {
                o.counter(&medium_track, m)?;
            }
            _ => {
                o.span(&medium_track, m)?;
            }
        }
    }
    for (track, path, who) in &relays {
        for m in read(&mut merged, path, who.clone()) {
            o.span(track, &m)?;
        }
    }
    let mut flow_id = 0u64;
    let lockstep = s.timing == shared::scenario::Timing::Lockstep;
    for (id, path) in &robots {
        if o.cut {
            // Nothing more is written; a capped file is still said.
            let _ = read(&mut merged, path, format!("robot {id}"));
            continue;
        }
        let marks = read(&mut merged, path, format!("robot {id}"));
        let track = Track::new((ROBOTS_PID, ROBOT_TID0 + id));
        // Which step used a remote robot's async action is not known (see above).
        let action_arrows = lockstep || !remote.iter().any(|r| r.contains(id));
        // Async: (step index, act) of the last action before each step.
        let mut used: Vec<(usize, Mark)> = Vec::new();
        let (mut frame_at, mut step_at) = ([0, 0], 0);
        for m in &marks {
            o.span(&track, m)?;
            match m.kind {
                Kind::Sense if m.value != 0 => {
                    if let Some(from) = frames.origin(m.value, &mut frame_at) {
                        // Inside the sense slice, not before the publish.
                        let to = from.max(m.start) + (m.end - from.max(m.start)) / 2;
                        if from <= to && to <= m.end {
                            flow_id += 1;
                            o.flow(&medium_track, FlowEnd::FrameStart, flow_id, from)?;
                            o.flow(&track, FlowEnd::FrameEnd, flow_id, to)?;
                        }
                    }
                }
                Kind::Act if action_arrows => {
                    if let Some(k) = steps.used(m, lockstep, &mut step_at) {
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
            let st = steps.by_start[k];
            let to = st.start + (st.end - st.start) / 2;
            flow_id += 1;
            o.flow(
                &track,
                FlowEnd::ActionStart,
                flow_id,
                (act.start + (act.end - act.start) / 2).min(to),
            )?;
            o.flow(&medium_track, FlowEnd::ActionEnd, flow_id, to)?;
        }
    }
    // The closing instants use the room kept for them.
    merged.cut = o.cut;
    (o.cut, o.reserve) = (false, 8);
    if merged.cut {
        let at = medium.iter().map(|m| m.end).max().unwrap_or(started_ns);
        let args = format!(r#"{{"limit_mb":{}}}"#, s.trace_limit_mb);
        o.instant(SUPERVISOR, "trace cut at its limit", at, &args)?;
    }
    for (who, tick) in &merged.capped {
        let args = format!(r#"{{"tick":{tick},"who":{}}}"#, serde_json::to_string(who)?);
        o.instant(SUPERVISOR, "trace file full", started_ns, &args)?;
    }
    merged.events = o.finish()?;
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
    for (who, why) in &m.unreadable {
        w.push(format!("trace: {who}'s own file was left out: {why}"));
    }
    if m.bad_lines > 0 {
        w.push(format!(
            "trace: {} records were not marks and are left out (a file damaged, or sent wrong by a host)",
            m.bad_lines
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

#[cfg(test)]
mod tests {
    use super::*;
    use shared::timeline::Recorder;

    /// A lockstep run's files, each capped at `cap` bytes: the medium's phases and the
    /// robots' marks for `ticks`.
    fn write_run(dir: &Path, s: &Scenario, ticks: u64, cap: u64) {
        let open = |name: String| {
            Recorder::open(&TraceOut {
                path: dir.join(name),
                cap,
            })
            .unwrap()
        };
        let mut medium = open("medium.trace".into());
        let mut robots: Vec<Recorder> = (0..s.robots)
            .map(|i| open(format!("robot-{i}.trace")))
            .collect();
        for tick in 0..ticks {
            let t = 1_000_000 + tick * 100_000;
            medium.span(Kind::Frames, tick, t, t + 10_000, 0);
            medium.span(Kind::Wait, tick, t + 10_000, t + 50_000, 0);
            medium.span(Kind::Step, tick, t + 50_000, t + 60_000, 0);
            medium.span(Kind::Aoi, tick, t + 60_000, t + 60_000, 7);
            for (i, r) in robots.iter_mut().enumerate() {
                let sent = t + 100 * i as u64;
                let a = t + 12_000 + 1000 * i as u64;
                r.span(Kind::Sense, tick, a, a + 500, sent);
                r.span(Kind::Decide, tick, a + 500, a + 900, 0);
                r.span(Kind::Act, tick, a + 900, a + 1000, 0);
            }
        }
    }

    /// A fresh folder `merge-NAME-PID` and a traced scenario of three robots.
    fn three_robots(name: &str) -> (PathBuf, Scenario) {
        let dir = std::env::temp_dir().join(format!("merge-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let s = Scenario {
            robots: 3,
            trace: Some(dir.join("t.json")),
            ..Scenario::default()
        };
        (dir, s)
    }

    #[test]
    fn every_answer_gets_its_frame_and_action_flows() {
        let (dir, s) = three_robots("flows");
        write_run(&dir, &s, 50, share(&s));
        let out = dir.join("t.json");
        let m = merge(&s, &dir, &[], 0, &out).unwrap();
        assert!(!m.cut && m.capped.is_empty() && m.bad_lines == 0, "{m:?}");
        let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        let count = |ph: &str, name: &str| {
            doc["traceEvents"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|e| e["ph"] == ph && e["name"] == name)
                .count()
        };
        for flow in ["frame", "action"] {
            assert_eq!((count("s", flow), count("f", flow)), (150, 150), "{flow}");
        }
        assert_eq!((count("X", "sense"), count("X", "step")), (150, 50));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_file_of_another_format_is_left_out_and_said() {
        let (dir, s) = three_robots("alien");
        write_run(&dir, &s, 20, share(&s));
        // Robot 1's file as an older build wrote it: text, no header.
        std::fs::write(dir.join("robot-1.trace"), "sense 3 100 200 0\n".repeat(40)).unwrap();
        let out = dir.join("t.json");
        let m = merge(&s, &dir, &[], 0, &out).unwrap();
        assert_eq!(m.unreadable.len(), 1, "{m:?}");
        assert_eq!(m.unreadable[0].0, "robot 1");
        let w = warnings(&m, &s).join("\n");
        assert!(
            w.contains("robot 1's own file was left out") && w.contains("header"),
            "{w}"
        );
        let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        let spans_of = |tid: u64| {
            doc["traceEvents"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|e| e["ph"] == "X" && e["tid"] == tid)
                .count()
        };
        assert_eq!(
            spans_of(u64::from(ROBOT_TID0) + 1),
            0,
            "nothing of robot 1's file"
        );
        assert_eq!(spans_of(u64::from(ROBOT_TID0)), 60);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_cut_trace_ends_with_the_cut_and_full_instants_within_its_limit() {
        let (dir, mut s) = three_robots("cut");
        s.trace_limit_mb = 1;
        // Full files, and more kills than the limit holds.
        write_run(&dir, &s, 4000, share(&s));
        let kills: Vec<Event> = (0..10_000)
            .map(|i| Event {
                tick: i,
                wall_seconds: i as f64 * 1e-3,
                robot: Some(1),
                kind: crate::observe::events::EventKind::Kill,
                cause: "schedule".into(),
            })
            .collect();
        let out = dir.join("t.json");
        let m = merge(&s, &dir, &kills, 0, &out).unwrap();
        assert!(m.cut && !m.capped.is_empty(), "{m:?}");
        assert!(std::fs::metadata(&out).unwrap().len() <= 1 << 20);
        let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        let names: Vec<&str> = doc["traceEvents"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|e| e["name"].as_str())
            .collect();
        assert!(names.contains(&"trace cut at its limit"));
        assert_eq!(
            names.iter().filter(|&&n| n == "trace file full").count(),
            m.capped.len()
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn line(f: impl FnOnce(&mut Line)) -> String {
        let mut l = Line { b: [0; 256], n: 0 };
        f(&mut l);
        String::from_utf8(l.b[..l.n].to_vec()).unwrap()
    }

    #[test]
    fn numbers_and_times_are_written_as_fmt_writes_them() {
        for v in [0, 7, 10, 99, 100, 101, 12_345, 999_999, 1 << 40, u64::MAX] {
            assert_eq!(line(|l| l.u(v)), v.to_string());
            assert_eq!(line(|l| l.us(v)), Us(v).to_string());
            assert_eq!(line(|l| l.us(v)), format!("{}.{:03}", v / 1000, v % 1000));
        }
    }

    #[test]
    fn a_search_near_the_last_one_finds_what_a_binary_search_finds() {
        let v: Vec<u64> = (0..200).map(|i| i * 3 / 2).collect();
        let mut at = 0;
        for x in (0..320).chain((0..320).rev()).chain([5, 290, 0, 400, 17]) {
            assert_eq!(
                partition_near(&v, &mut at, |&e| e < x),
                v.partition_point(|&e| e < x),
                "{x}"
            );
        }
        assert_eq!(partition_near(&[] as &[u64], &mut at, |_| true), 0);
    }
}
