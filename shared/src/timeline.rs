//! The timeline a process records for `supervisor run --trace`: its marks and the file
//! they go to.
//!
//! A traced process (the medium, a robot) keeps its [`Mark`]s in its own buffer — no lock
//! shared with anyone, no system call per mark — and appends them as text to its own
//! file in the run folder, one `write` per [`CHUNK`] marks or [`HOLD_NS`] of them, and
//! once at its end (so a killed robot loses at most its last 100 ms). The supervisor merges the files into one
//! trace at the end of the run. Times are `CLOCK_MONOTONIC` ns, which every process on
//! one machine shares.
//!
//! A line is `KIND TICK START END VALUE`; a file that reached its byte cap ends with
//! `full TICK 0 0 0`, so the merger can say where it was cut.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

/// Marks held before one `write`.
pub const CHUNK: usize = 4096;
/// Marks are held at most this long (ns, by their own times) before one `write`: a
/// killed process loses at most this much of its timeline.
pub const HOLD_NS: u64 = 100_000_000;

/// What a mark is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Robot: taking its frame off its subscriber; `value` is the frame's publish time.
    Sense,
    /// Robot: its controller's step.
    Decide,
    /// Robot: publishing its action.
    Act,
    /// Medium: sensing and publishing every frame of a tick.
    Frames,
    /// Medium: waiting for the tick's actions (lockstep).
    Wait,
    /// Medium: stepping the world.
    Step,
    /// Medium: publishing the truth snapshot.
    Snapshot,
    /// In-process engine: every robot senses and decides (on the thread pool).
    Robots,
    /// Medium: robot `value` missed the tick's deadline (an instant).
    Miss,
    /// Medium: the median age of information, µs (`value`, a counter).
    Aoi,
    /// Medium: the median loop latency, µs (`value`, a counter).
    Latency,
    /// The file reached its cap at this tick; nothing after it was kept.
    Full,
}

impl Kind {
    const ALL: [Kind; 12] = [
        Kind::Sense,
        Kind::Decide,
        Kind::Act,
        Kind::Frames,
        Kind::Wait,
        Kind::Step,
        Kind::Snapshot,
        Kind::Robots,
        Kind::Miss,
        Kind::Aoi,
        Kind::Latency,
        Kind::Full,
    ];

    /// Its name in a file and in the trace.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Sense => "sense",
            Kind::Decide => "decide",
            Kind::Act => "act",
            Kind::Frames => "frames",
            Kind::Wait => "wait",
            Kind::Step => "step",
            Kind::Snapshot => "snapshot",
            Kind::Robots => "robots",
            Kind::Miss => "deadline-miss",
            Kind::Aoi => "aoi_p50_us",
            Kind::Latency => "latency_p50_us",
            Kind::Full => "full",
        }
    }

    /// The kind named `name`.
    pub fn from_name(name: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// One mark: a span `start..end`, an instant or a counter value (`start == end`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mark {
    /// What it is.
    pub kind: Kind,
    /// The tick it belongs to.
    pub tick: u64,
    /// Start, monotonic ns.
    pub start: u64,
    /// End, monotonic ns (the start for an instant).
    pub end: u64,
    /// The kind's value (see [`Kind`]), else 0.
    pub value: u64,
}

impl Mark {
    /// Reads one line; `None` for a line that is not a mark.
    pub fn parse(line: &str) -> Option<Mark> {
        let mut f = line.split_ascii_whitespace();
        let kind = Kind::from_name(f.next()?)?;
        let mut num = || f.next()?.parse::<u64>().ok();
        let (tick, start, end, value) = (num()?, num()?, num()?, num()?);
        (end >= start).then_some(Mark {
            kind,
            tick,
            start,
            end,
            value,
        })
    }
}

/// Where a traced process writes its marks, and how many bytes it may write.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TraceOut {
    /// The file (appended to: a respawned robot continues its predecessor's).
    pub path: std::path::PathBuf,
    /// Bytes the file may hold.
    pub cap: u64,
}

/// A process's marks on their way to its file.
#[derive(Debug)]
pub struct Recorder {
    file: std::fs::File,
    marks: Vec<Mark>,
    text: String,
    room: u64,
    full: bool,
}

impl Recorder {
    /// Opens (appending) the file `out` names; open it before the process enters its
    /// box, which opens nothing.
    pub fn open(out: &TraceOut) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&out.path)?;
        let had = file.metadata()?.len();
        Ok(Self::new(file, out.cap.saturating_sub(had)))
    }

    /// A recorder writing to `file`, at most `room` bytes.
    pub fn new(file: std::fs::File, room: u64) -> Self {
        Self {
            file,
            marks: Vec::with_capacity(CHUNK),
            text: String::new(),
            room,
            full: false,
        }
    }

    /// Holds one mark; every [`CHUNK`] marks, or when the first held is [`HOLD_NS`]
    /// older, they are written.
    #[inline]
    pub fn push(&mut self, mark: Mark) {
        let held_since = self.marks.first().map_or(mark.start, |m| m.start);
        if self.marks.len() == CHUNK || mark.end.saturating_sub(held_since) > HOLD_NS {
            self.flush();
        }
        self.marks.push(mark);
    }

    /// Holds a span of `kind` at `tick`, `start..end`.
    #[inline]
    pub fn span(&mut self, kind: Kind, tick: u64, start: u64, end: u64, value: u64) {
        self.push(Mark {
            kind,
            tick,
            start,
            end: end.max(start),
            value,
        });
    }

    /// Writes the marks held (one `write`); past the cap, a last `full` line and nothing
    /// more. A failed write is given up quietly: the trace is an observer of the run.
    pub fn flush(&mut self) {
        if self.marks.is_empty() || self.full {
            self.marks.clear();
            return;
        }
        self.text.clear();
        let mut cut = None;
        for m in &self.marks {
            let before = self.text.len();
            let _ = writeln!(
                self.text,
                "{} {} {} {} {}",
                m.kind.name(),
                m.tick,
                m.start,
                m.end,
                m.value
            );
            // Room for the `full` line is kept.
            if self.text.len() as u64 + 64 > self.room {
                self.text.truncate(before);
                cut = Some(m.tick);
                break;
            }
        }
        if let Some(tick) = cut {
            let _ = writeln!(self.text, "full {tick} 0 0 0");
            self.full = true;
        }
        self.room = self.room.saturating_sub(self.text.len() as u64);
        let _ = self.file.write_all(self.text.as_bytes());
        self.marks.clear();
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.flush();
    }
}

/// Reads the marks of a file: the marks, lines that were not marks, and the tick of a
/// `full` line if there was one. Reads at most `limit` bytes of it.
pub fn read(path: &Path, limit: u64) -> std::io::Result<(Vec<Mark>, u64, Option<u64>)> {
    use std::io::{BufRead, Read};
    let file = std::fs::File::open(path)?;
    let mut marks = Vec::new();
    let (mut bad, mut full) = (0, None);
    for line in std::io::BufReader::new(file.take(limit)).lines() {
        let Ok(line) = line else {
            bad += 1;
            continue;
        };
        match Mark::parse(&line) {
            Some(m) if m.kind == Kind::Full => full = Some(m.tick),
            Some(m) => marks.push(m),
            None => bad += 1,
        }
    }
    Ok((marks, bad, full))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marks_written_are_read_back_and_a_cap_ends_the_file_with_a_full_line() {
        let dir = std::env::temp_dir().join(format!("timeline-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("r.trace");
        let _ = std::fs::remove_file(&path);
        let out = TraceOut {
            path: path.clone(),
            cap: 1000,
        };
        {
            let mut r = Recorder::open(&out).unwrap();
            for t in 0..100 {
                r.span(Kind::Sense, t, 10 * t, 10 * t + 5, 7);
            }
        }
        let (marks, bad, full) = read(&path, u64::MAX).unwrap();
        assert_eq!(bad, 0);
        assert!(!marks.is_empty() && marks.len() < 100, "{}", marks.len());
        assert_eq!(full, Some(marks.len() as u64));
        assert_eq!(
            marks[3],
            Mark {
                kind: Kind::Sense,
                tick: 3,
                start: 30,
                end: 35,
                value: 7
            }
        );
        assert!(std::fs::metadata(&path).unwrap().len() <= 1000);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_line_that_is_not_a_mark_is_refused() {
        for l in [
            "",
            "sense 1 2",
            "nonsense 1 2 3 4",
            "act 1 5 4 0",
            "act -1 2 3 4",
        ] {
            assert_eq!(Mark::parse(l), None, "{l:?}");
        }
    }
}
