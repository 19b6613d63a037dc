//! The timeline a process records for `supervisor run --trace`: its marks and the file
//! they go to.
//!
//! A traced process (the medium, a robot) keeps its [`Mark`]s in its own buffer, as
//! fixed-size binary records — no lock shared with anyone, no system call and no
//! formatting per mark — and appends them to its own file in the run folder, one
//! `write` per [`CHUNK`] marks or [`HOLD_NS`] of them, and once at its end (so a killed
//! robot loses at most its last 100 ms). The supervisor merges the files into one trace
//! at the end of the run. Times are `CLOCK_MONOTONIC` ns, which every process on one
//! machine shares.
//!
//! A record is four native-endian `u64`s: `kind + 1 | tick << 8`, start, end, value. A
//! file starts with a [`HEADER`] record (so a file of another format, e.g. left by binaries
//! of another build, is refused rather than read as marks) and, when it reached its byte
//! cap, ends with a `full` record of the tick it was cut at, so the merger can say where.

use std::io::Write as _;
use std::path::Path;

/// Bytes of one record in a file.
pub const RECORD: usize = 32;
/// A file's first record: `swarmtrc` and the format's version.
pub const HEADER: [u64; 4] = [u64::from_le_bytes(*b"swarmtrc"), 1, 0, 0];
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
    /// Medium: radio messages (frames and broadcasts) lost in the tick (`value`, a
    /// counter). Later kinds come last, so the earlier kinds keep their codes.
    Dropped,
    /// A host agent or a bridge: one batch of frames relayed across machines (`value`:
    /// its entries).
    RelayFrames,
    /// A host agent or a bridge: one batch of actions relayed across machines (`value`:
    /// its entries).
    RelayActions,
}

impl Kind {
    /// Every kind, in declaration order (`kind as usize` indexes it).
    pub const ALL: [Kind; 15] = [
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
        Kind::Dropped,
        Kind::RelayFrames,
        Kind::RelayActions,
    ];

    /// Its name in the trace.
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
            Kind::Dropped => "dropped",
            Kind::RelayFrames => "relay-frames",
            Kind::RelayActions => "relay-actions",
        }
    }

    /// The kind named `name`.
    pub fn from_name(name: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Its code in a record (0 is no record).
    fn code(self) -> u64 {
        self as u64 + 1
    }

    fn from_code(code: u64) -> Option<Kind> {
        Kind::ALL
            .get(usize::try_from(code.checked_sub(1)?).ok()?)
            .copied()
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
    /// Its record's four words: the header (`kind + 1 | tick << 8`), start, end, value.
    pub fn words(&self) -> [u64; 4] {
        [
            self.kind.code() | self.tick << 8,
            self.start,
            self.end,
            self.value,
        ]
    }

    /// Reads one record; `None` for one that is not a mark.
    pub fn from_words([head, start, end, value]: [u64; 4]) -> Option<Mark> {
        let kind = Kind::from_code(head & 0xff)?;
        (end >= start).then_some(Mark {
            kind,
            tick: head >> 8,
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
    /// The records held.
    held: Vec<u8>,
    /// The first held mark's start.
    held_since: u64,
    room: u64,
    full: bool,
}

impl Recorder {
    /// Opens (appending) the file `out` names; open it before the process enters its
    /// box, which opens nothing.
    pub fn open(out: &TraceOut) -> std::io::Result<Self> {
        // Created with its header when new.
        append(&out.path, &[])?;
        let file = std::fs::OpenOptions::new().append(true).open(&out.path)?;
        let had = file.metadata()?.len();
        Ok(Self {
            file,
            held: Vec::with_capacity(CHUNK * RECORD),
            held_since: 0,
            room: out.cap.saturating_sub(had),
            full: false,
        })
    }

    /// Holds one mark; every [`CHUNK`] marks, or when the first held is [`HOLD_NS`]
    /// older, they are written. Past the cap, a last `full` record and nothing more.
    #[inline]
    pub fn push(&mut self, mark: Mark) {
        if self.full {
            return;
        }
        if self.held.is_empty() {
            self.held_since = mark.start;
        } else if self.held.len() == CHUNK * RECORD
            || mark.end.saturating_sub(self.held_since) > HOLD_NS
        {
            self.flush();
            self.held_since = mark.start;
        }
        // Room for this mark and the `full` record is kept.
        let mark = if (self.held.len() + 2 * RECORD) as u64 > self.room {
            self.full = true;
            Mark {
                kind: Kind::Full,
                start: 0,
                end: 0,
                value: 0,
                ..mark
            }
        } else {
            mark
        };
        if (self.held.len() + RECORD) as u64 <= self.room {
            put(&mark, &mut self.held);
        }
        if self.full {
            self.flush();
        }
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

    /// Writes the marks held (one `write`). A failed write is given up quietly: the
    /// trace is an observer of the run.
    pub fn flush(&mut self) {
        if self.held.is_empty() {
            return;
        }
        let _ = self.file.write_all(&self.held);
        self.room = self.room.saturating_sub(self.held.len() as u64);
        self.held.clear();
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.flush();
    }
}

/// The records of `bytes`, each a mark or `None` for one that is not (a trailing part of
/// a record is left out).
pub fn records(bytes: &[u8]) -> impl Iterator<Item = Option<Mark>> + '_ {
    bytes.chunks_exact(RECORD).map(|r| {
        let mut w = [0u64; 4];
        for (i, w) in w.iter_mut().enumerate() {
            *w = u64::from_ne_bytes(r[8 * i..8 * i + 8].try_into().unwrap_or_default());
        }
        Mark::from_words(w)
    })
}

/// A file's records after its [`HEADER`]; `None` when it does not start with one.
pub fn body(file: &[u8]) -> Option<&[u8]> {
    file.strip_prefix(&HEADER.map(u64::to_ne_bytes).concat()[..])
}

/// Appends `records` to the file at `path`, starting it with the [`HEADER`] when it is new.
pub fn append(path: &Path, records: &[u8]) -> std::io::Result<()> {
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)?;
    if file.metadata()?.len() == 0 {
        file.write_all(&HEADER.map(u64::to_ne_bytes).concat())?;
    }
    file.write_all(records)
}

/// Appends `m`'s record to `out`.
pub fn put(m: &Mark, out: &mut Vec<u8>) {
    for w in m.words() {
        out.extend_from_slice(&w.to_ne_bytes());
    }
}

/// Reads the marks of a file: the marks, records that were not marks, and the tick of
/// a `full` record if there was one. Reads at most `limit` bytes of it. A file that does
/// not start with [`HEADER`] is refused (`InvalidData`).
pub fn read(path: &Path, limit: u64) -> std::io::Result<(Vec<Mark>, u64, Option<u64>)> {
    use std::io::Read;
    let mut bytes = Vec::new();
    std::fs::File::open(path)?
        .take(limit)
        .read_to_end(&mut bytes)?;
    let bytes = body(&bytes).ok_or_else(|| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "not a trace file of this build (its header is missing)",
        )
    })?;
    let mut marks = Vec::with_capacity(bytes.len() / RECORD);
    let (mut bad, mut full) = (0, None);
    for m in records(bytes) {
        match m {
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

    fn out(name: &str, cap: u64) -> (std::path::PathBuf, TraceOut) {
        let dir = std::env::temp_dir().join(format!("timeline-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("r.trace");
        let _ = std::fs::remove_file(&path);
        (dir, TraceOut { path, cap })
    }

    #[test]
    fn marks_written_are_read_back_and_a_cap_ends_the_file_with_a_full_record() {
        let (dir, out) = out("cap", 1000);
        {
            let mut r = Recorder::open(&out).unwrap();
            for t in 0..100 {
                r.span(Kind::Sense, t, 10 * t, 10 * t + 5, 7);
            }
        }
        let (marks, bad, full) = read(&out.path, u64::MAX).unwrap();
        assert_eq!(bad, 0);
        // The header, the marks, the `full` record.
        assert_eq!(marks.len(), 1000 / RECORD - 2);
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
        assert!(std::fs::metadata(&out.path).unwrap().len() <= 1000);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_reopened_file_keeps_its_marks_and_continues_after_them() {
        let (dir, out) = out("again", 1 << 16);
        for life in 0..2 {
            let mut r = Recorder::open(&out).unwrap();
            for t in 0..10 {
                r.span(Kind::Act, 10 * life + t, t, t + 1, 0);
            }
        }
        let (marks, bad, full) = read(&out.path, u64::MAX).unwrap();
        assert_eq!((bad, full), (0, None));
        let ticks: Vec<u64> = marks.iter().map(|m| m.tick).collect();
        assert_eq!(ticks, (0..20).collect::<Vec<_>>());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn kinds_are_listed_in_their_order_with_distinct_names() {
        for (i, k) in Kind::ALL.into_iter().enumerate() {
            assert_eq!(k as usize, i);
            assert_eq!(Kind::from_name(k.name()), Some(k));
        }
    }

    #[test]
    fn a_file_without_the_header_is_refused_not_read_as_marks() {
        let (dir, out) = out("headless", 1 << 16);
        let forged = Mark {
            kind: Kind::Sense,
            tick: 1,
            start: 2,
            end: 3,
            value: 0,
        };
        std::fs::write(&out.path, forged.words().map(u64::to_ne_bytes).concat()).unwrap();
        let e = read(&out.path, u64::MAX).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        assert!(e.to_string().contains("header"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_record_that_is_not_a_mark_is_refused() {
        let ok = Mark {
            kind: Kind::Act,
            tick: 1,
            start: 4,
            end: 5,
            value: 0,
        };
        assert_eq!(Mark::from_words(ok.words()), Some(ok));
        for w in [
            [0, 1, 2, 3],
            [Kind::ALL.len() as u64 + 1, 1, 2, 3],
            [0xff | 1 << 8, 1, 2, 3],
            [Kind::Act.code() | 1 << 8, 5, 4, 0],
        ] {
            assert_eq!(Mark::from_words(w), None, "{w:?}");
        }
    }
}
