//! Reading a recording tick by tick, stopping cleanly at the first damaged frame.

use super::format::{
    kind, read_frame, read_prefix, split_tick, unpack, FileHeader, FrameError, HeaderError, RunEnd,
    TruthCodec,
};
use super::translate::{event_from_record, hash_from_meta, header_from_meta};
use crate::observe::events::Event;
use shared::scenario::Scenario;
use shared::wire::{RobotTruth, SnapshotHeader};
use std::fmt;
use std::io::{BufReader, Read};
use std::path::Path;

/// One tick as recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct TickRecord {
    /// The snapshot counters, as the transport gave them.
    pub header: SnapshotHeader,
    /// Nanoseconds from the first recorded tick, by the recorder's clock.
    pub wall_ns: u64,
    /// Every robot's truth.
    pub truth: Vec<RobotTruth>,
    /// The world hash written with it (`record::world_hash`); `None` in recordings older
    /// than the hash.
    pub world_hash: Option<u64>,
}

/// What a recording holds, in file order.
#[derive(Clone, Debug, PartialEq)]
pub enum Item {
    /// A tick (ticks come in order from 0, none missing).
    Tick(TickRecord),
    /// A fault or detection event.
    Event(Event),
    /// The end record (last item).
    End(RunEnd),
}

/// How a recording is damaged.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Damage {
    /// The file ends inside a frame (or inside the header).
    Torn,
    /// A frame (or the header) is damaged; why.
    Corrupt(String),
    /// Reading failed.
    Io(String),
}

/// A recording that cannot be read to its end: where and up to which tick it is readable.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReadError {
    /// Byte offset of the frame (or header) that failed.
    pub offset: u64,
    /// The last tick read in full, if any.
    pub last_tick: Option<u64>,
    /// What is wrong.
    pub damage: Damage,
}

impl fmt::Display for ReadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match &self.damage {
            Damage::Torn if self.offset == 0 => "the file ends inside its header".to_string(),
            Damage::Torn => format!(
                "the file ends inside the frame at byte {} (the run was killed while writing, or is still writing)",
                self.offset
            ),
            Damage::Corrupt(why) if self.offset == 0 => format!("bad header: {why}"),
            Damage::Corrupt(why) => format!("corrupt frame at byte {}: {why}", self.offset),
            Damage::Io(e) => format!("read error at byte {}: {e}", self.offset),
        };
        match self.last_tick {
            Some(t) => write!(f, "{what}; readable up to tick {t} ({} ticks)", t + 1),
            None => write!(f, "{what}; no tick is readable"),
        }
    }
}

impl std::error::Error for ReadError {}

fn header_error(e: HeaderError) -> ReadError {
    ReadError {
        offset: 0,
        last_tick: None,
        damage: match e {
            HeaderError::Torn => Damage::Torn,
            HeaderError::Bad(s) => Damage::Corrupt(s),
            HeaderError::Io(e) => Damage::Io(e.to_string()),
        },
    }
}

/// Parses the header's scenario.
pub fn scenario_of(h: &FileHeader) -> Result<Scenario, String> {
    serde_json::from_str(&h.scenario_json).map_err(|e| format!("scenario: {e}"))
}

/// Reads a recording front to back.
pub struct Reader<R> {
    r: R,
    offset: u64,
    header: FileHeader,
    scenario: Scenario,
    codec: TruthCodec,
    payload: Vec<u8>,
    scratch: Vec<u8>,
    last_tick: Option<u64>,
    end: Option<RunEnd>,
    done: bool,
}

impl Reader<BufReader<std::fs::File>> {
    /// Opens a recording file. The outer error is the file's (missing, unreadable); the
    /// inner one the header's.
    pub fn open(path: &Path) -> std::io::Result<Result<Self, ReadError>> {
        let f = std::fs::File::open(path)?;
        Ok(Self::new(BufReader::with_capacity(1 << 20, f)))
    }
}

impl<R: Read> Reader<R> {
    /// Reads the header from `r`.
    pub fn new(mut r: R) -> Result<Self, ReadError> {
        let (header, offset) = read_prefix(&mut r).map_err(header_error)?;
        let step = header.step_length;
        let scenario = scenario_of(&header).map_err(|e| ReadError {
            offset: 0,
            last_tick: None,
            damage: Damage::Corrupt(e),
        })?;
        Ok(Self {
            r,
            offset,
            header,
            scenario,
            codec: TruthCodec::new(step),
            payload: vec![],
            scratch: vec![],
            last_tick: None,
            end: None,
            done: false,
        })
    }

    /// The file header.
    pub fn header(&self) -> &FileHeader {
        &self.header
    }

    /// The recorded scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The last tick read in full.
    pub fn last_tick(&self) -> Option<u64> {
        self.last_tick
    }

    /// The end record, once read.
    pub fn end(&self) -> Option<&RunEnd> {
        self.end.as_ref()
    }

    /// Bytes read in full (header and good frames).
    pub fn offset(&self) -> u64 {
        self.offset
    }

    fn fail(&mut self, damage: Damage) -> ReadError {
        self.done = true;
        ReadError {
            offset: self.offset,
            last_tick: self.last_tick,
            damage,
        }
    }

    /// The next item; `Ok(None)` after the end record or at a clean end of file (check
    /// [`Reader::end`] to tell them apart). After an error, `Ok(None)`.
    pub fn next_item(&mut self) -> Result<Option<Item>, ReadError> {
        if self.done {
            return Ok(None);
        }
        match self.read_one() {
            Ok(v) => Ok(v),
            Err(FrameError::Torn) => Err(self.fail(Damage::Torn)),
            Err(FrameError::Corrupt(s)) => Err(self.fail(Damage::Corrupt(s))),
            Err(FrameError::Io(e)) => Err(self.fail(Damage::Io(e.to_string()))),
        }
    }

    fn read_one(&mut self) -> Result<Option<Item>, FrameError> {
        let Some(head) = read_frame(&mut self.r, &mut self.payload)? else {
            self.done = true;
            return Ok(None);
        };
        let raw = unpack(&head, &self.payload, &mut self.scratch)?;
        let item = match head.base() {
            kind::KEY | kind::DELTA => {
                let expected = self.last_tick.map_or(0, |t| t + 1);
                if head.tick != expected {
                    return Err(FrameError::Corrupt(format!(
                        "tick {} where tick {expected} was expected",
                        head.tick
                    )));
                }
                let (meta, cols) = split_tick(raw)?;
                let mut truth = vec![];
                self.codec
                    .decode(cols, meta.n as usize, head.base() == kind::KEY, &mut truth)
                    .map_err(FrameError::Corrupt)?;
                self.last_tick = Some(head.tick);
                Item::Tick(TickRecord {
                    header: header_from_meta(head.tick, &meta)?,
                    wall_ns: meta.wall_ns,
                    world_hash: hash_from_meta(&meta),
                    truth,
                })
            }
            kind::EVENT => Item::Event(event_from_record(head.tick, &super::codec::decode(raw)?)?),
            _ => {
                let end: RunEnd = super::codec::decode(raw)?;
                self.end = Some(end.clone());
                self.done = true;
                Item::End(end)
            }
        };
        self.offset += head.disk_len;
        Ok(Some(item))
    }
}

/// Everything a recording holds but the ticks, after reading it to its end or its first
/// damaged frame.
#[derive(Clone, Debug)]
pub struct Scan {
    /// The file header.
    pub header: FileHeader,
    /// The recorded scenario.
    pub scenario: Scenario,
    /// The last tick readable.
    pub last_tick: Option<u64>,
    /// The events readable.
    pub events: Vec<Event>,
    /// The end record, if the run ended and the file is whole.
    pub end: Option<RunEnd>,
    /// Why the file is not readable to its end record, if it is not.
    pub problem: Option<ReadError>,
    /// Bytes readable (header and good frames).
    pub good_bytes: u64,
    /// Bytes after the end record (a whole recording has none).
    pub trailing: u64,
}

impl Scan {
    /// Ticks readable.
    pub fn ticks(&self) -> u64 {
        self.last_tick.map_or(0, |t| t + 1)
    }

    /// Whether the file is whole: every frame good, up to the end record, and nothing
    /// after it.
    pub fn complete(&self) -> bool {
        self.problem.is_none() && self.end.is_some() && self.trailing == 0
    }

    /// One sentence on what is missing, if anything.
    pub fn problem_text(&self) -> Option<String> {
        match (&self.problem, &self.end) {
            (Some(p), _) => Some(p.to_string()),
            (None, None) => Some(match self.last_tick {
                Some(t) => format!("the recording stops after tick {t} without its end record (the run was killed, or is still running); readable up to tick {t} ({} ticks)", t + 1),
                None => "the recording holds no tick and no end record".to_string(),
            }),
            (None, Some(_)) if self.trailing > 0 => Some(format!(
                "{} bytes follow the end record at byte {} (the file was appended to or damaged); readable up to tick {}",
                self.trailing,
                self.good_bytes,
                self.last_tick.map_or("none".to_string(), |t| t.to_string())
            )),
            (None, Some(_)) => None,
        }
    }
}

/// Reads a whole recording from `r`, decoding every frame. Fails only when the header
/// cannot be read.
pub fn scan<R: Read>(r: R) -> Result<Scan, ReadError> {
    let mut rd = Reader::new(r)?;
    let mut events = vec![];
    let problem = loop {
        match rd.next_item() {
            Ok(Some(Item::Event(e))) => events.push(e),
            Ok(Some(_)) => {}
            Ok(None) => break None,
            Err(e) => break Some(e),
        }
    };
    // Anything after the end record is counted, not silently dropped.
    let trailing = if problem.is_none() && rd.end.is_some() {
        std::io::copy(&mut rd.r, &mut std::io::sink()).unwrap_or(0)
    } else {
        0
    };
    Ok(Scan {
        trailing,
        header: rd.header.clone(),
        scenario: rd.scenario.clone(),
        last_tick: rd.last_tick,
        events,
        end: rd.end.clone(),
        problem,
        good_bytes: rd.offset,
    })
}
