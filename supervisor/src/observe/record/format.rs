//! The bytes of a recording file (format version 1).
//!
//! ```text
//! file    = prefix header frame*
//! prefix  = "SWARMREC" version:u16 reserved:u16 header_len:u32 header_crc:u32   (20 bytes, LE)
//! header  = codec(FileHeader)                      (header_len bytes, CRC-32 header_crc)
//! frame   = len:u32 crc:u32 kind:u8 tick:u64 payload[len]        (17 + len bytes, LE)
//!           crc = CRC-32 (IEEE) of kind, tick and payload
//!           kind = KEY | DELTA | EVENT | END, plus COMPRESSED (0x80) when the payload is
//!           raw_len:u32 lz4_block (lz4_flex block format) instead of the raw bytes
//! KEY, DELTA raw payload = meta_len:u32 codec(TickMeta) columns[26·n]
//! EVENT raw payload      = codec(EventRecord)
//! END raw payload        = codec(RunEnd)
//! ```
//!
//! Columns hold the `n` robots' truth of one tick as planes: the 8 byte planes (least
//! significant first) of x, then of y, then of heading, then the state bytes, then the
//! alive bytes. A KEY frame stores the values' bits as they are; a DELTA frame stores them
//! XORed with a prediction from the previous tick: heading, state and alive the previous
//! ones; x and y the previous position moved by the header's step length along the new
//! heading (with [`det_sincos`], bit-identical on every machine), as the medium moves a
//! live robot. A prediction that is right or a few ulps off leaves mostly zero bytes,
//! which lz4 then squeezes. A key frame starts every group of [`KEYFRAME_INTERVAL`] ticks
//! (and whenever the fleet size changes), so a viewer can seek by decoding at most one
//! group. The frame head's tick and kind are outside the compression, so a file can be
//! indexed without decompressing it.
//!
//! Frames come in the order they were written: ticks 0, 1, 2, ... (none missing), events
//! after the tick they happened at (or all together at the end of the run), the END frame
//! last; bytes after it are ignored.
//!
//! One frame per tick, written with a single `write` call as soon as the tick arrives: a
//! run killed at any moment leaves every tick before the one being written readable; a
//! torn last frame is recognised by its length (the file ends inside it) or its CRC. (The
//! file is synced to disk only at the end: a crash of the machine itself can lose what the
//! operating system had not written yet.)

use super::codec::{self, CodecError};
use serde::{Deserialize, Serialize};
use shared::wire::RobotTruth;
use std::io::Read;

/// The first 8 bytes of every recording.
pub const MAGIC: [u8; 8] = *b"SWARMREC";
/// The format version this code writes and reads.
pub const VERSION: u16 = 1;
/// Bytes before the header.
pub const PREFIX_LEN: usize = 20;
/// Bytes of a frame's head (len, crc, kind, tick).
pub const FRAME_HEAD: usize = 17;
/// The largest header accepted.
pub const MAX_HEADER: usize = 1 << 20;
/// The largest payload accepted, on disk and decompressed (a million robots' truth is
/// 26 MB).
pub const MAX_PAYLOAD: usize = 64 << 20;
/// Bytes per robot in the columns.
pub const TRUTH_BYTES: usize = 26;
/// Ticks per group (a key frame and its delta frames).
pub const KEYFRAME_INTERVAL: u32 = 64;

/// Frame kinds.
pub mod kind {
    /// A tick whose truth is stored as it is.
    pub const KEY: u8 = 1;
    /// A tick whose truth is stored against the previous ticks.
    pub const DELTA: u8 = 2;
    /// A fault or detection event.
    pub const EVENT: u8 = 3;
    /// The end of the run (what `summary.json` needs that truth cannot give).
    pub const END: u8 = 4;
    /// Flag: the payload is lz4-compressed.
    pub const COMPRESSED: u8 = 0x80;
}

/// What the file says about itself and the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FileHeader {
    /// The writing program (`supervisor`).
    pub program: String,
    /// Its version (`CARGO_PKG_VERSION`).
    pub program_version: String,
    /// The run seed.
    pub seed: u64,
    /// Fleet size.
    pub robots: u32,
    /// Ticks per key-frame group.
    pub keyframe_interval: u32,
    /// The step length the position predictions of delta frames use.
    pub step_length: f64,
    /// When the recording started, Unix seconds.
    pub created_unix_s: u64,
    /// The whole scenario as JSON (so that fields added later take their defaults).
    pub scenario_json: String,
}

/// A tick's counters: the `SnapshotHeader` less its tick, as (tag, value) pairs with the
/// zero ones left out (tags in `record::COUNTERS`; a reader ignores tags it does not know
/// and takes 0 for those missing, so counters can be added without a new format version),
/// plus the recorder's clock and the number of robots in the columns.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TickMeta {
    /// Nanoseconds from the first recorded tick to this one, by the recorder's clock.
    pub wall_ns: u64,
    /// Robots in the truth columns.
    pub n: u32,
    /// Non-zero counters, (tag, value).
    pub counters: Vec<(u8, u64)>,
}

/// An event as stored (its tick is the frame's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// Seconds since the run started.
    pub wall_seconds: f64,
    /// The robot, if any.
    pub robot: Option<u32>,
    /// The kind's code (see `record::event_code`).
    pub kind: u8,
    /// The cause.
    pub cause: String,
}

/// What the run's summary has that the ticks do not.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunEnd {
    /// `Summary::reason`.
    pub reason: crate::observe::output::Reason,
    /// `Summary::detail`.
    pub detail: Option<String>,
    /// `Summary::ticks_recorded` (a consistency check).
    pub ticks_recorded: u64,
    /// `Summary::wall_seconds`.
    pub wall_seconds: f64,
    /// `Summary::ticks_per_second`.
    pub ticks_per_second: f64,
    /// `Summary::startup_seconds`.
    pub startup_seconds: f64,
    /// `Summary::invalid_samples.snapshot`.
    pub invalid_snapshots: u64,
    /// The whole `summary.json` of the live run, compact (for the fields the ticks cannot
    /// give, like detection latencies, and to compare a replay against).
    pub summary_json: String,
}

/// Why a frame could not be read.
#[derive(Debug)]
pub enum FrameError {
    /// The file ends inside the frame.
    Torn,
    /// The frame is damaged.
    Corrupt(String),
    /// Reading failed.
    Io(std::io::Error),
}

impl From<CodecError> for FrameError {
    fn from(e: CodecError) -> Self {
        FrameError::Corrupt(e.0)
    }
}

/// The file prefix and header bytes.
pub fn encode_prefix(h: &FileHeader) -> Result<Vec<u8>, CodecError> {
    let mut body = vec![];
    codec::encode(h, &mut body)?;
    if body.len() > MAX_HEADER {
        return Err(CodecError(format!(
            "header of {} bytes exceeds {MAX_HEADER}",
            body.len()
        )));
    }
    let mut out = Vec::with_capacity(PREFIX_LEN + body.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    out.extend_from_slice(&(body.len() as u32).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
    out.extend_from_slice(&body);
    Ok(out)
}

/// Reads exactly `buf.len()` bytes unless the input ends first; returns how many it got.
fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Reads `len` bytes into `out` (growing it only as bytes arrive); `false` if the input
/// ended first.
fn read_exact_into<R: Read>(r: &mut R, len: usize, out: &mut Vec<u8>) -> std::io::Result<bool> {
    out.clear();
    let got = r.by_ref().take(len as u64).read_to_end(out)?;
    Ok(got == len)
}

/// Why the prefix or header could not be read.
#[derive(Debug)]
pub enum HeaderError {
    /// The file ends inside them.
    Torn,
    /// Not a recording, another version, or damaged.
    Bad(String),
    /// Reading failed.
    Io(std::io::Error),
}

/// Reads the prefix and header; returns the header and the byte offset of the first frame.
pub fn read_prefix<R: Read>(r: &mut R) -> Result<(FileHeader, u64), HeaderError> {
    let mut p = [0u8; PREFIX_LEN];
    let got = read_full(r, &mut p).map_err(HeaderError::Io)?;
    if got >= MAGIC.len() && p[..8] != MAGIC || got < MAGIC.len() && p[..got] != MAGIC[..got] {
        return Err(HeaderError::Bad(
            "not a swarm recording (wrong magic bytes)".into(),
        ));
    }
    if got < PREFIX_LEN {
        return Err(HeaderError::Torn);
    }
    let version = u16::from_le_bytes([p[8], p[9]]);
    if version != VERSION {
        return Err(HeaderError::Bad(format!(
            "format version {version}; this program reads version {VERSION}"
        )));
    }
    let reserved = u16::from_le_bytes([p[10], p[11]]);
    if reserved != 0 {
        return Err(HeaderError::Bad(format!(
            "unknown header flags {reserved:#x}"
        )));
    }
    let len = u32::from_le_bytes([p[12], p[13], p[14], p[15]]) as usize;
    let crc = u32::from_le_bytes([p[16], p[17], p[18], p[19]]);
    if len > MAX_HEADER {
        return Err(HeaderError::Bad(format!(
            "header length {len} exceeds {MAX_HEADER}"
        )));
    }
    let mut body = vec![];
    if !read_exact_into(r, len, &mut body).map_err(HeaderError::Io)? {
        return Err(HeaderError::Torn);
    }
    if crc32fast::hash(&body) != crc {
        return Err(HeaderError::Bad("header CRC mismatch".into()));
    }
    let h: FileHeader =
        codec::decode(&body).map_err(|e| HeaderError::Bad(format!("header: {e}")))?;
    Ok((h, (PREFIX_LEN + len) as u64))
}

/// Appends one frame to `out`, compressing the payload when that makes it smaller.
pub fn push_frame(out: &mut Vec<u8>, k: u8, tick: u64, raw: &[u8], compress: bool) {
    let start = out.len();
    out.extend_from_slice(&[0u8; FRAME_HEAD]);
    let mut flag = 0;
    if compress && raw.len() > 64 {
        let bound = lz4_flex::block::get_maximum_output_size(raw.len());
        out.extend_from_slice(&(raw.len() as u32).to_le_bytes());
        let at = out.len();
        out.resize(at + bound, 0);
        match lz4_flex::block::compress_into(raw, &mut out[at..]) {
            Ok(c) if 4 + c < raw.len() => {
                out.truncate(at + c);
                flag = kind::COMPRESSED;
            }
            _ => out.truncate(start + FRAME_HEAD),
        }
    }
    if flag == 0 {
        out.extend_from_slice(raw);
    }
    let len = (out.len() - start - FRAME_HEAD) as u32;
    out[start..start + 4].copy_from_slice(&len.to_le_bytes());
    out[start + 8] = k | flag;
    out[start + 9..start + 17].copy_from_slice(&tick.to_le_bytes());
    let crc = crc32fast::hash(&out[start + 8..]);
    out[start + 4..start + 8].copy_from_slice(&crc.to_le_bytes());
}

/// A frame's head, its CRC checked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameHead {
    /// Kind byte, the compression flag included.
    pub kind: u8,
    /// The tick.
    pub tick: u64,
    /// Bytes on disk, head included.
    pub disk_len: u64,
}

impl FrameHead {
    /// The kind without the compression flag.
    pub fn base(&self) -> u8 {
        self.kind & !kind::COMPRESSED
    }
}

/// Reads one frame's head and payload (as on disk) into `payload` and checks its CRC.
/// `Ok(None)` at a clean end of input (on a frame boundary).
pub fn read_frame<R: Read>(
    r: &mut R,
    payload: &mut Vec<u8>,
) -> Result<Option<FrameHead>, FrameError> {
    let mut h = [0u8; FRAME_HEAD];
    match read_full(r, &mut h).map_err(FrameError::Io)? {
        0 => return Ok(None),
        FRAME_HEAD => {}
        _ => return Err(FrameError::Torn),
    }
    let len = u32::from_le_bytes([h[0], h[1], h[2], h[3]]) as usize;
    let crc = u32::from_le_bytes([h[4], h[5], h[6], h[7]]);
    if len > MAX_PAYLOAD {
        return Err(FrameError::Corrupt(format!(
            "frame length {len} exceeds the limit {MAX_PAYLOAD}"
        )));
    }
    if !read_exact_into(r, len, payload).map_err(FrameError::Io)? {
        return Err(FrameError::Torn);
    }
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(&h[8..]);
    hasher.update(payload);
    if hasher.finalize() != crc {
        return Err(FrameError::Corrupt("CRC mismatch".into()));
    }
    let k = h[8];
    let base = k & !kind::COMPRESSED;
    if !(kind::KEY..=kind::END).contains(&base) {
        return Err(FrameError::Corrupt(format!("unknown frame kind {k:#x}")));
    }
    let mut t = [0u8; 8];
    t.copy_from_slice(&h[9..17]);
    Ok(Some(FrameHead {
        kind: k,
        tick: u64::from_le_bytes(t),
        disk_len: (FRAME_HEAD + len) as u64,
    }))
}

/// The raw payload of a frame: `payload` itself, or its decompression into `scratch`.
pub fn unpack<'a>(
    head: &FrameHead,
    payload: &'a [u8],
    scratch: &'a mut Vec<u8>,
) -> Result<&'a [u8], FrameError> {
    if head.kind & kind::COMPRESSED == 0 {
        return Ok(payload);
    }
    if payload.len() < 4 {
        return Err(FrameError::Corrupt(
            "compressed frame without its size".into(),
        ));
    }
    let raw_len = u32::from_le_bytes([payload[0], payload[1], payload[2], payload[3]]) as usize;
    if raw_len > MAX_PAYLOAD {
        return Err(FrameError::Corrupt(format!(
            "decompressed size {raw_len} exceeds the limit {MAX_PAYLOAD}"
        )));
    }
    // lz4 expands at most 255:1; refuse sizes the input cannot produce before allocating.
    if raw_len > payload.len().saturating_mul(255) {
        return Err(FrameError::Corrupt(format!(
            "decompressed size {raw_len} impossible for {} bytes",
            payload.len()
        )));
    }
    scratch.clear();
    scratch.resize(raw_len, 0);
    match lz4_flex::block::decompress_into(&payload[4..], scratch) {
        Ok(n) if n == raw_len => Ok(&scratch[..]),
        Ok(n) => Err(FrameError::Corrupt(format!(
            "decompressed to {n} bytes, {raw_len} announced"
        ))),
        Err(e) => Err(FrameError::Corrupt(format!("lz4: {e}"))),
    }
}

/// Splits a tick payload into its counters and its columns.
pub fn split_tick(raw: &[u8]) -> Result<(TickMeta, &[u8]), FrameError> {
    if raw.len() < 4 {
        return Err(FrameError::Corrupt("tick frame too short".into()));
    }
    let ml = u32::from_le_bytes([raw[0], raw[1], raw[2], raw[3]]) as usize;
    if ml > raw.len() - 4 {
        return Err(FrameError::Corrupt(
            "tick counters overrun the frame".into(),
        ));
    }
    let meta: TickMeta = codec::decode(&raw[4..4 + ml])?;
    Ok((meta, &raw[4 + ml..]))
}

/// Builds a tick payload.
pub fn build_tick(meta: &TickMeta, columns: &[u8], out: &mut Vec<u8>) -> Result<(), CodecError> {
    out.clear();
    out.extend_from_slice(&[0; 4]);
    codec::encode(meta, out)?;
    let ml = (out.len() - 4) as u32;
    out[..4].copy_from_slice(&ml.to_le_bytes());
    out.extend_from_slice(columns);
    Ok(())
}

/// Encodes and decodes the truth columns, keeping the previous tick for deltas.
#[derive(Default, Clone)]
pub struct TruthCodec {
    step: f64,
    prev: Vec<RobotTruth>,
    have_prev: bool,
    res: Vec<u64>,
}

/// `(sin a, cos a)` from additions and multiplications only, so that every machine gets
/// the very same bits (unlike the platform's `sin`/`cos`): a prediction the writer and the
/// reader of a recording must agree on. Accurate to a few ulps; any value for non-finite
/// or huge `a`.
pub fn det_sincos(a: f64) -> (f64, f64) {
    use std::f64::consts::FRAC_2_PI;
    const PIO2_1: f64 = 1.570_796_326_734_125_6; // π/2, high part (fdlibm)
    const PIO2_1T: f64 = 6.077_100_506_506_192e-11; // π/2 - PIO2_1
    if !a.is_finite() || a.abs() > 1e9 {
        return (0.0, 1.0);
    }
    let k = (a * FRAC_2_PI).round();
    let r = (a - k * PIO2_1) - k * PIO2_1T;
    let z = r * r;
    let s = r
        * (1.0
            + z * (-1.0 / 6.0
                + z * (1.0 / 120.0
                    + z * (-1.0 / 5040.0
                        + z * (1.0 / 362_880.0
                            + z * (-1.0 / 39_916_800.0
                                + z * (1.0 / 6_227_020_800.0
                                    + z * (-1.0 / 1_307_674_368_000.0))))))));
    let c = 1.0
        + z * (-0.5
            + z * (1.0 / 24.0
                + z * (-1.0 / 720.0
                    + z * (1.0 / 40_320.0
                        + z * (-1.0 / 3_628_800.0
                            + z * (1.0 / 479_001_600.0
                                + z * (-1.0 / 87_178_291_200.0
                                    + z * (1.0 / 20_922_789_888_000.0))))))));
    match (k as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// Writes the 8 byte planes of `vals` into `planes` (8·n bytes).
fn put_planes(planes: &mut [u8], vals: &[u64]) {
    let n = vals.len();
    for (b, plane) in planes.chunks_exact_mut(n.max(1)).take(8).enumerate() {
        let shift = 8 * b as u32;
        for (dst, v) in plane.iter_mut().zip(vals) {
            *dst = (v >> shift) as u8;
        }
    }
}

/// Reads the 8 byte planes of `planes` (8·n bytes) into `vals` (n values).
fn get_planes(planes: &[u8], vals: &mut [u64]) {
    let n = vals.len();
    vals.fill(0);
    for (b, plane) in planes.chunks_exact(n.max(1)).take(8).enumerate() {
        let shift = 8 * b as u32;
        for (v, &src) in vals.iter_mut().zip(plane) {
            *v |= u64::from(src) << shift;
        }
    }
}

impl TruthCodec {
    /// A codec for robots that move `step` a tick along their heading (the scenario's step
    /// length): the prediction of a live robot's position is the previous one plus `step`
    /// along its new heading, as the medium moves it.
    pub fn new(step: f64) -> Self {
        Self {
            step: if step.is_finite() { step } else { 0.0 },
            ..Default::default()
        }
    }

    /// Whether the next tick of `n` robots can be a delta frame.
    pub fn can_delta(&self, n: usize) -> bool {
        self.have_prev && self.prev.len() == n
    }

    fn keep(&mut self, truth: &[RobotTruth]) {
        self.prev.clear();
        self.prev.extend_from_slice(truth);
        self.have_prev = true;
    }

    /// The predicted (x, y) bits of robot `i`, given its new heading and alive flag.
    fn predict_xy(&self, i: usize, heading: f64, alive: u8) -> (u64, u64) {
        let a = &self.prev[i];
        if alive != 1 {
            return (a.x.to_bits(), a.y.to_bits());
        }
        let (s, c) = det_sincos(heading);
        let (px, py) = (a.x + self.step * c, a.y + self.step * s);
        (
            if px.is_finite() { px } else { a.x }.to_bits(),
            if py.is_finite() { py } else { a.y }.to_bits(),
        )
    }

    /// Appends the columns of `truth` to `out`; `key` starts a new group.
    pub fn encode(&mut self, truth: &[RobotTruth], key: bool, out: &mut Vec<u8>) {
        let n = truth.len();
        let delta = !key && self.can_delta(n);
        let start = out.len();
        out.resize(start + n * TRUTH_BYTES, 0);
        let mut res = std::mem::take(&mut self.res);
        res.clear();
        res.resize(3 * n, 0);
        {
            let cols = &mut out[start..];
            let (planes, rest) = cols.split_at_mut(24 * n);
            let (st, al) = rest.split_at_mut(n);
            for (i, t) in truth.iter().enumerate() {
                if delta {
                    let p = &self.prev[i];
                    let (px, py) = self.predict_xy(i, t.heading, t.alive);
                    res[i] = t.x.to_bits() ^ px;
                    res[n + i] = t.y.to_bits() ^ py;
                    res[2 * n + i] = t.heading.to_bits() ^ p.heading.to_bits();
                    st[i] = t.state ^ p.state;
                    al[i] = t.alive ^ p.alive;
                } else {
                    res[i] = t.x.to_bits();
                    res[n + i] = t.y.to_bits();
                    res[2 * n + i] = t.heading.to_bits();
                    st[i] = t.state;
                    al[i] = t.alive;
                }
            }
            for f in 0..3 {
                put_planes(
                    &mut planes[8 * n * f..8 * n * (f + 1)],
                    &res[n * f..n * (f + 1)],
                );
            }
        }
        self.res = res;
        self.keep(truth);
    }

    /// Decodes the columns of `n` robots into `out`; `key` for a key frame.
    pub fn decode(
        &mut self,
        cols: &[u8],
        n: usize,
        key: bool,
        out: &mut Vec<RobotTruth>,
    ) -> Result<(), String> {
        if n.checked_mul(TRUTH_BYTES) != Some(cols.len()) {
            return Err(format!(
                "truth columns of {} bytes for {n} robots",
                cols.len()
            ));
        }
        if !key && !self.can_delta(n) {
            return Err("delta frame without the tick it depends on".into());
        }
        let (planes, rest) = cols.split_at(24 * n);
        let (st, al) = rest.split_at(n);
        let mut res = std::mem::take(&mut self.res);
        res.clear();
        res.resize(3 * n, 0);
        for f in 0..3 {
            get_planes(
                &planes[8 * n * f..8 * n * (f + 1)],
                &mut res[n * f..n * (f + 1)],
            );
        }
        out.clear();
        out.reserve(n);
        for i in 0..n {
            let t = if key {
                RobotTruth {
                    x: f64::from_bits(res[i]),
                    y: f64::from_bits(res[n + i]),
                    heading: f64::from_bits(res[2 * n + i]),
                    state: st[i],
                    alive: al[i],
                    _pad: [0; 6],
                }
            } else {
                let p = &self.prev[i];
                let heading = f64::from_bits(res[2 * n + i] ^ p.heading.to_bits());
                let alive = al[i] ^ p.alive;
                let (px, py) = self.predict_xy(i, heading, alive);
                RobotTruth {
                    x: f64::from_bits(res[i] ^ px),
                    y: f64::from_bits(res[n + i] ^ py),
                    heading,
                    state: st[i] ^ p.state,
                    alive,
                    _pad: [0; 6],
                }
            };
            out.push(t);
        }
        self.res = res;
        self.keep(out);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn det_sincos_is_close_to_the_platform_s() {
        let mut worst: f64 = 0.0;
        for i in -20_000..20_000 {
            let a = i as f64 * 0.000_7 + 0.123;
            let (s, c) = det_sincos(a);
            worst = worst.max((s - a.sin()).abs()).max((c - a.cos()).abs());
        }
        assert!(worst < 1e-15, "worst error {worst:e}");
        assert_eq!(det_sincos(f64::NAN), (0.0, 1.0));
    }
}
