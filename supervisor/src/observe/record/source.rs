//! A recording file opened for viewing: indexed frame by frame as far as it is written,
//! re-polled while it grows, ticks decoded on demand (from the key frame of their group).

use crate::observe::events::Event;
use crate::observe::record::format::{
    kind, read_frame, read_prefix, split_tick, unpack, FileHeader, FrameError, HeaderError, RunEnd,
    TruthCodec,
};
use crate::observe::record::reader::scenario_of;
use crate::observe::record::reader::{Damage, ReadError, TickRecord};
use crate::observe::record::translate::{event_from_record, hash_from_meta, header_from_meta};
use shared::scenario::Scenario;
use std::fs::File;
use std::io::Read;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Reads a file from a position with `pread`, never moving a shared cursor.
struct At<'a> {
    file: &'a File,
    pos: u64,
}

impl Read for At<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.file.read_at(buf, self.pos)?;
        self.pos += n as u64;
        Ok(n)
    }
}

/// Buffers `At` for the indexing scan.
fn buffered(file: &File, pos: u64) -> std::io::BufReader<At<'_>> {
    std::io::BufReader::with_capacity(1 << 20, At { file, pos })
}

#[derive(Clone, Copy, Debug)]
struct TickRef {
    offset: u64,
    key: bool,
}

/// A recording being viewed.
pub struct Source {
    path: PathBuf,
    file: Option<File>,
    header: Option<(FileHeader, Scenario)>,
    /// Offset of the next frame to index.
    next: u64,
    ticks: Vec<TickRef>,
    events: Vec<Event>,
    end: Option<RunEnd>,
    damage: Option<ReadError>,
    fatal: Option<String>,
    last_growth: Option<Instant>,
    /// Whether a poll found no file: a file that appears afterwards was written while
    /// watched. A file there from the first poll has not grown until its size changes.
    seen_missing: bool,
    size: u64,
    codec: TruthCodec,
    cached: Option<TickRecord>,
    payload: Vec<u8>,
    scratch: Vec<u8>,
    /// Ticks and events indexed at most ([`Source::limited`]).
    limits: (usize, usize),
}

impl Source {
    /// A source on `path` (which may not exist yet).
    pub fn new(path: &Path) -> Self {
        Self {
            path: path.to_path_buf(),
            file: None,
            header: None,
            next: 0,
            ticks: vec![],
            events: vec![],
            end: None,
            damage: None,
            fatal: None,
            last_growth: None,
            seen_missing: false,
            size: 0,
            codec: TruthCodec::default(),
            cached: None,
            payload: vec![],
            scratch: vec![],
            limits: (usize::MAX, usize::MAX),
        }
    }

    /// Indexes at most `ticks` ticks and `events` events (a server's memory bound): a
    /// longer file reads as damaged after them, saying so.
    pub fn limited(mut self, ticks: usize, events: usize) -> Self {
        self.limits = (ticks, events);
        self
    }

    /// A source on a file the caller opened (and checked: a reader of untrusted folders
    /// opens it without following links, see `observe::files`); `path` names it in
    /// messages. It counts as growing only once its size changes.
    pub fn opened(path: &Path, file: File) -> Self {
        let mut s = Self::new(path);
        s.size = file.metadata().map_or(0, |m| m.len());
        s.file = Some(file);
        s
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The recorded scenario, once the header is read.
    pub fn scenario(&self) -> Option<&Scenario> {
        self.header.as_ref().map(|h| &h.1)
    }

    /// The last tick indexed.
    pub fn last_tick(&self) -> Option<u64> {
        (self.ticks.len() as u64).checked_sub(1)
    }

    /// The events indexed.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// The end record, once indexed.
    pub fn end(&self) -> Option<&RunEnd> {
        self.end.as_ref()
    }

    /// Where and how the file is damaged, once a damaged frame is indexed.
    pub fn damage(&self) -> Option<&ReadError> {
        self.damage.as_ref()
    }

    /// Whether the file could not be read as a recording at all (why is in [`Self::status`]).
    pub fn unreadable(&self) -> bool {
        self.fatal.is_some()
    }

    /// Whether nothing more will come: the end record is in, or the file is damaged.
    pub fn finished(&self) -> bool {
        self.end.is_some() || self.damage.is_some() || self.fatal.is_some()
    }

    /// One phrase on the state of the file.
    pub fn status(&self) -> String {
        if let Some(f) = &self.fatal {
            return f.clone();
        }
        if let Some(d) = &self.damage {
            return format!("damaged: {d}");
        }
        if let Some(e) = &self.end {
            return format!("complete ({})", e.reason);
        }
        if self.file.is_none() {
            return format!("waiting for {}", self.path.display());
        }
        match self.last_growth {
            Some(t) if t.elapsed() < Duration::from_secs(3) => "live".into(),
            _ => "no end record yet (run still going, stalled or killed)".into(),
        }
    }

    /// Indexes what was written since the last call, for at most `budget`.
    pub fn poll(&mut self, budget: Duration) {
        if self.finished() {
            return;
        }
        let t0 = Instant::now();
        if self.file.is_none() {
            // Never a blocking open: a FIFO or a device there is refused, not waited on.
            match crate::observe::files::open_named(&self.path) {
                Err(crate::observe::files::OpenError::Kind(k)) => {
                    self.fatal = Some(format!(
                        "{} is {k}, not a recording file",
                        self.path.display()
                    ));
                    return;
                }
                Ok(f) => {
                    if !self.seen_missing {
                        // A cut or stalled file is not live just because it was opened.
                        self.size = f.metadata().map_or(0, |m| m.len());
                    }
                    self.file = Some(f);
                }
                Err(_) => {
                    self.seen_missing = true;
                    return;
                }
            }
        }
        let Some(file) = self.file.as_ref() else {
            return;
        };
        let size = file.metadata().map_or(0, |m| m.len());
        if size != self.size {
            self.size = size;
            self.last_growth = Some(Instant::now());
        }
        if self.header.is_none() {
            let mut r = At { file, pos: 0 };
            match read_prefix(&mut r) {
                Ok((h, off)) => match scenario_of(&h) {
                    Ok(s) => {
                        self.codec = TruthCodec::new(h.step_length);
                        self.header = Some((h, s));
                        self.next = off;
                    }
                    Err(e) => {
                        self.fatal = Some(format!("not a readable recording: {e}"));
                        return;
                    }
                },
                Err(HeaderError::Torn) => return,
                Err(HeaderError::Bad(e)) => {
                    self.fatal = Some(format!("not a readable recording: {e}"));
                    return;
                }
                Err(HeaderError::Io(e)) => {
                    self.fatal = Some(format!("reading: {e}"));
                    return;
                }
            }
        }
        if self.next >= size {
            return;
        }
        let Some(file) = self.file.as_ref() else {
            return;
        };
        let mut r = buffered(file, self.next);
        let mut payload = std::mem::take(&mut self.payload);
        let mut scratch = std::mem::take(&mut self.scratch);
        while t0.elapsed() < budget {
            let at = self.next;
            let damage = match read_frame(&mut r, &mut payload) {
                Ok(None) | Err(FrameError::Torn) => break, // not written yet
                Ok(Some(head)) => match head.base() {
                    kind::KEY | kind::DELTA if self.ticks.len() >= self.limits.0 => {
                        Some(Damage::Corrupt(format!(
                            "more than {} ticks: this reader indexes no more",
                            self.limits.0
                        )))
                    }
                    kind::EVENT if self.events.len() >= self.limits.1 => {
                        Some(Damage::Corrupt(format!(
                            "more than {} events: this reader indexes no more",
                            self.limits.1
                        )))
                    }
                    kind::KEY | kind::DELTA => {
                        if head.tick != self.ticks.len() as u64 {
                            Some(Damage::Corrupt(format!(
                                "tick {} where tick {} was expected",
                                head.tick,
                                self.ticks.len()
                            )))
                        } else {
                            self.ticks.push(TickRef {
                                offset: at,
                                key: head.base() == kind::KEY,
                            });
                            self.next += head.disk_len;
                            None
                        }
                    }
                    base => {
                        let decoded = unpack(&head, &payload, &mut scratch).and_then(|raw| {
                            if base == kind::EVENT {
                                let rec = crate::observe::record::codec::decode(raw)?;
                                self.events.push(event_from_record(head.tick, &rec)?);
                            } else {
                                self.end = Some(crate::observe::record::codec::decode(raw)?);
                            }
                            Ok(())
                        });
                        match decoded {
                            Ok(()) => {
                                self.next += head.disk_len;
                                None
                            }
                            Err(FrameError::Corrupt(s)) => Some(Damage::Corrupt(s)),
                            Err(FrameError::Io(e)) => Some(Damage::Io(e.to_string())),
                            Err(FrameError::Torn) => Some(Damage::Torn),
                        }
                    }
                },
                Err(FrameError::Corrupt(s)) => Some(Damage::Corrupt(s)),
                Err(FrameError::Io(e)) => Some(Damage::Io(e.to_string())),
            };
            if let Some(d) = damage {
                self.damage = Some(ReadError {
                    offset: at,
                    last_tick: self.last_tick(),
                    damage: d,
                });
                break;
            }
            if self.end.is_some() {
                break;
            }
        }
        self.payload = payload;
        self.scratch = scratch;
    }

    /// The truth of tick `t` (an indexed tick). Decodes from the group's key frame unless
    /// `t` follows the tick decoded last.
    pub fn load(&mut self, t: u64) -> Result<&TickRecord, LoadError> {
        let idx = usize::try_from(t).map_err(|_| LoadError::OutOfRange)?;
        if idx >= self.ticks.len() {
            return Err(LoadError::NotRecorded(t));
        }
        let cached = self.cached.as_ref().map(|c| c.header.tick);
        if cached == Some(t) {
            return self.cached.as_ref().ok_or(LoadError::NotRecorded(t));
        }
        let from = if cached.is_some_and(|c| c + 1 == t) || self.ticks[idx].key {
            idx
        } else {
            (0..=idx)
                .rev()
                .find(|&i| self.ticks[i].key)
                .ok_or(LoadError::NoKeyFrame)?
        };
        if !self.ticks[from].key && cached.map(|c| c + 1) != Some(t) {
            return Err(LoadError::NoKeyFrame);
        }
        for i in from..idx {
            let rec = self.decode(i)?;
            self.cached = Some(rec);
        }
        let rec = self.decode(idx)?;
        Ok(self.cached.insert(rec))
    }

    fn decode(&mut self, i: usize) -> Result<TickRecord, LoadError> {
        let file = self.file.as_ref().ok_or(LoadError::NoFile)?;
        let r = self.ticks[i];
        let mut at = At {
            file,
            pos: r.offset,
        };
        let head = read_frame(&mut at, &mut self.payload)?.ok_or(LoadError::Vanished)?;
        let raw = unpack(&head, &self.payload, &mut self.scratch)?;
        let (meta, cols) = split_tick(raw)?;
        let mut truth = vec![];
        if let Err(e) = self.codec.decode(cols, meta.n as usize, r.key, &mut truth) {
            self.cached = None;
            return Err(LoadError::Frame(e));
        }
        Ok(TickRecord {
            header: header_from_meta(head.tick, &meta)?,
            wall_ns: meta.wall_ns,
            world_hash: hash_from_meta(&meta),
            truth,
        })
    }
}

/// Why [`Source::load`] has no truth for a tick.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// A tick past `usize`.
    #[error("tick out of range")]
    OutOfRange,
    /// A tick not indexed, or not written yet.
    #[error("tick {0} is not recorded (yet)")]
    NotRecorded(u64),
    /// No key frame to decode the tick's delta from.
    #[error("no key frame before this tick")]
    NoKeyFrame,
    /// The file is not open.
    #[error("no file")]
    NoFile,
    /// The indexed frame is no longer there.
    #[error("frame vanished (file truncated?)")]
    Vanished,
    /// The frame is damaged or could not be read: what was wrong.
    #[error("{0}")]
    Frame(String),
}

impl From<FrameError> for LoadError {
    fn from(e: FrameError) -> Self {
        match e {
            FrameError::Torn => Self::Vanished,
            FrameError::Corrupt(s) => Self::Frame(s),
            FrameError::Io(e) => Self::Frame(e.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::record::tests::{synthetic, tempdir};
    use crate::observe::record::Recording;
    use crate::observe::sink::TickSink;

    #[test]
    fn a_growing_recording_is_indexed_as_it_is_written_and_ticks_load_in_any_order() {
        let dir = tempdir("source");
        let path = dir.join("live.swarm");
        let mut src = Source::new(&path);
        src.poll(Duration::from_millis(50));
        assert!(src.status().starts_with("waiting"), "{}", src.status());
        let s = Scenario {
            robots: 10,
            ..Default::default()
        };
        let world = synthetic(10, 300, 5);
        let mut rec = Recording::create(&path, &s).unwrap();
        for (h, t) in &world[..150] {
            rec.tick(h, t).unwrap();
        }
        src.poll(Duration::from_secs(1));
        assert_eq!(src.last_tick(), Some(149));
        assert_eq!(src.status(), "live");
        for (h, t) in &world[150..] {
            rec.tick(h, t).unwrap();
        }
        src.poll(Duration::from_secs(1));
        assert_eq!(src.last_tick(), Some(299));
        assert!(!src.finished());
        for t in [299u64, 0, 1, 2, 77, 64, 63, 200, 201, 150, 5] {
            let got = src.load(t).unwrap();
            assert_eq!(got.header, world[t as usize].0);
            assert!(got
                .truth
                .iter()
                .zip(&world[t as usize].1)
                .all(|(a, b)| a.x.to_bits() == b.x.to_bits()
                    && a.heading.to_bits() == b.heading.to_bits()));
        }
        assert!(matches!(src.load(300), Err(LoadError::NotRecorded(300))));
        rec.finish(&crate::observe::record::tests::summary_for(&s, 300))
            .unwrap();
        src.poll(Duration::from_secs(1));
        assert!(src.finished());
        assert_eq!(src.status(), "complete (completed)");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_cut_recording_opened_later_is_not_shown_as_live() {
        let dir = tempdir("source-cut");
        let path = dir.join("cut.swarm");
        let s = Scenario {
            robots: 5,
            ..Default::default()
        };
        let mut rec = Recording::create(&path, &s).unwrap();
        for (h, t) in &synthetic(5, 40, 3) {
            rec.tick(h, t).unwrap();
        }
        drop(rec);
        let mut src = Source::new(&path);
        src.poll(Duration::from_secs(1));
        assert_eq!(src.last_tick(), Some(39));
        assert!(!src.finished());
        assert!(
            src.status().starts_with("no end record yet"),
            "{}",
            src.status()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_limited_source_indexes_no_more_than_its_limit_and_says_so() {
        let dir = tempdir("source-limit");
        let path = dir.join("long.swarm");
        let s = Scenario {
            robots: 5,
            ..Default::default()
        };
        let mut rec = Recording::create(&path, &s).unwrap();
        for (h, t) in &synthetic(5, 100, 3) {
            rec.tick(h, t).unwrap();
        }
        rec.finish(&crate::observe::record::tests::summary_for(&s, 100))
            .unwrap();
        let mut src = Source::opened(&path, std::fs::File::open(&path).unwrap()).limited(64, 1000);
        src.poll(Duration::from_secs(1));
        assert_eq!(src.last_tick(), Some(63));
        // Damaged from there on: nothing more will come, as after a corrupt frame.
        assert!(src.finished());
        assert!(
            src.status().starts_with("damaged") && src.status().contains("more than 64 ticks"),
            "{}",
            src.status()
        );
        let mut whole =
            Source::opened(&path, std::fs::File::open(&path).unwrap()).limited(100, 1000);
        whole.poll(Duration::from_secs(1));
        assert_eq!(whole.last_tick(), Some(99));
        assert_eq!(whole.status(), "complete (completed)");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
