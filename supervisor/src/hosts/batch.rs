//! The messages of a running run between a bridge and its host, one per host per tick
//! each way: `…/down` carries a tick's frames for the host's robots, `…/up` their actions,
//! `…/dead` a robot's death. Each is a [`Batch`]: a number (rising, per direction), a tick,
//! entries of (robot id, bytes), and a tag under the run's key over all of it; frames and
//! actions inside are a compact byte layout (header and valid entries only), decoded with
//! every length checked and then validated as shared memory is. A batch of frames
//! ([`FrameBatch`]) carries each distinct broadcast once, in a last entry of its own
//! ([`BROADCASTS`]), and its frames name broadcasts by index: one robot's broadcast is
//! heard by most of its neighbours, so carrying it in every frame sent it ~27 times.

use crate::hosts::protocol::{RunKey, Tag};
use shared::wire::{Action, Broadcast, Frame, HeardNeighbour, Neighbour, MAX_NEIGHBOURS};
use std::collections::HashMap;

/// Frames for the host (bridge → host).
pub const DOWN: &str = "down";
/// Actions from the host (host → bridge).
pub const UP: &str = "up";
/// A robot's death (host → bridge).
pub const DEAD: &str = "dead";
/// A death's kind: the process ended.
pub const DIED: u8 = 0;
/// A death's kind: its controller raised (the traceback follows).
pub const CONTROLLER_ERROR: u8 = 1;
/// Longest traceback carried with a death.
pub const MAX_TRACEBACK: usize = 64 * 1024;

const HEADER: usize = 8 + 8 + 4;
const TAG: usize = 32;
/// An encoded broadcast with every entry.
const MAX_BROADCAST: usize = 4 + 4 + 4 + 4 + 8 + MAX_NEIGHBOURS * (4 + 1 + 8);

/// The robot id of a frame batch's last entry: its broadcasts.
pub const BROADCASTS: u32 = u32::MAX;

/// The longest frame batch for `n` robots: each frame with every neighbour, and every
/// broadcast of them distinct.
pub fn max_frame_batch(n: usize) -> usize {
    let frame = 40 + MAX_NEIGHBOURS * (4 + 1 + 1 + 8 + 4);
    max_batch(n, frame) + 8 + 4 + n * MAX_NEIGHBOURS * MAX_BROADCAST
}

/// The longest encoded action.
pub fn max_action_bytes() -> usize {
    8 + 8 + 8 + 4 + 1 + 1 + 1 + 8 + MAX_BROADCAST
}

/// The longest batch of `n` entries of at most `entry` bytes.
pub fn max_batch(n: usize, entry: usize) -> usize {
    HEADER + TAG + n * (8 + entry)
}

/// Whether encoded frame `b` has the stop flag (read without decoding the rest).
pub fn is_stop_frame(b: &[u8]) -> bool {
    b.get(20..24)
        .and_then(|f| f.try_into().ok())
        .is_some_and(|f| u32::from_le_bytes(f) & shared::wire::FRAME_STOP != 0)
}

/// A batch being written.
pub struct BatchWriter {
    buf: Vec<u8>,
    count: u32,
}

impl BatchWriter {
    /// Batch number `seq` of tick `tick`, reusing `buf`.
    pub fn new(mut buf: Vec<u8>, seq: u64, tick: u64) -> Self {
        buf.clear();
        buf.extend_from_slice(&seq.to_le_bytes());
        buf.extend_from_slice(&tick.to_le_bytes());
        buf.extend_from_slice(&0u32.to_le_bytes());
        Self { buf, count: 0 }
    }

    /// Adds robot `id`'s entry, written by `write`.
    pub fn push(&mut self, id: u32, write: impl FnOnce(&mut Vec<u8>)) {
        self.buf.extend_from_slice(&id.to_le_bytes());
        let at = self.buf.len();
        self.buf.extend_from_slice(&0u32.to_le_bytes());
        write(&mut self.buf);
        let len = (self.buf.len() - at - 4) as u32;
        self.buf[at..at + 4].copy_from_slice(&len.to_le_bytes());
        self.count += 1;
    }

    /// Entries so far.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// The batch, sealed under `key` for direction `label`.
    pub fn seal(mut self, key: &RunKey, label: &str) -> Vec<u8> {
        self.buf[16..20].copy_from_slice(&self.count.to_le_bytes());
        let tag: Tag = key.tag(label, &[&self.buf]);
        self.buf.extend_from_slice(&tag);
        self.buf
    }
}

/// A batch opened: its number, tick and entries.
pub struct Batch<'a> {
    /// Its number in its direction.
    pub seq: u64,
    /// Its tick.
    pub tick: u64,
    count: u32,
    entries: &'a [u8],
}

/// Why received bytes are no batch.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum BadBatch {
    /// Too short, too long, or the wrong tag: not from this run's other side.
    #[error("a message not sealed for this run")]
    Unsealed,
    /// Sealed, but its entries do not add up.
    #[error("a malformed batch")]
    Malformed,
}

/// The batch in `bytes`, if sealed under `key` for `label` and at most `max` bytes.
pub fn open_batch<'a>(
    key: &RunKey,
    label: &str,
    bytes: &'a [u8],
    max: usize,
) -> Result<Batch<'a>, BadBatch> {
    if bytes.len() < HEADER + TAG || bytes.len() > max {
        return Err(BadBatch::Unsealed);
    }
    let (body, tag) = bytes.split_at(bytes.len() - TAG);
    if !key.check(label, &[body], tag) {
        return Err(BadBatch::Unsealed);
    }
    let word = |at: usize| u64::from_le_bytes(body[at..at + 8].try_into().unwrap_or_default());
    Ok(Batch {
        seq: word(0),
        tick: word(8),
        count: u32::from_le_bytes(body[16..20].try_into().unwrap_or_default()),
        entries: &body[HEADER..],
    })
}

impl<'a> Batch<'a> {
    /// Its entries, (robot id, bytes); a malformed one ends the list with an error.
    pub fn entries(&self) -> impl Iterator<Item = Result<(u32, &'a [u8]), BadBatch>> + 'a {
        let mut rest = self.entries;
        let mut left = self.count;
        std::iter::from_fn(move || {
            if left == 0 {
                return (!rest.is_empty()).then(|| {
                    rest = &[];
                    Err(BadBatch::Malformed)
                });
            }
            left -= 1;
            let entry = (|| {
                let id = u32::from_le_bytes(rest.get(..4)?.try_into().ok()?);
                let len = u32::from_le_bytes(rest.get(4..8)?.try_into().ok()?) as usize;
                let bytes = rest.get(8..8usize.checked_add(len)?)?;
                rest = &rest[8 + len..];
                Some((id, bytes))
            })();
            match entry {
                Some(e) => Some(Ok(e)),
                None => {
                    left = 0;
                    rest = &[];
                    Some(Err(BadBatch::Malformed))
                }
            }
        })
    }
}

/// Why an entry's bytes are no frame or action.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
#[error("malformed {0}")]
pub struct Malformed(&'static str);

struct Reader<'a> {
    b: &'a [u8],
    what: &'static str,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], Malformed> {
        let (head, rest) = self
            .b
            .split_first_chunk::<N>()
            .ok_or(Malformed(self.what))?;
        self.b = rest;
        Ok(*head)
    }
    fn u8(&mut self) -> Result<u8, Malformed> {
        Ok(self.take::<1>()?[0])
    }
    fn u32(&mut self) -> Result<u32, Malformed> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> Result<u64, Malformed> {
        Ok(u64::from_le_bytes(self.take()?))
    }
    fn f64(&mut self) -> Result<f64, Malformed> {
        Ok(f64::from_le_bytes(self.take()?))
    }
    fn count(&mut self) -> Result<usize, Malformed> {
        let n = self.u32()? as usize;
        if n > MAX_NEIGHBOURS {
            return Err(Malformed(self.what));
        }
        Ok(n)
    }
    fn end(&self) -> Result<(), Malformed> {
        if self.b.is_empty() {
            Ok(())
        } else {
            Err(Malformed(self.what))
        }
    }
}

fn put_broadcast(b: &Broadcast, out: &mut Vec<u8>) {
    let e = b.entries();
    out.extend_from_slice(&b.sender.to_le_bytes());
    out.extend_from_slice(&(e.len() as u32).to_le_bytes());
    out.extend_from_slice(&b.root.to_le_bytes());
    out.extend_from_slice(&b.hops.to_le_bytes());
    out.extend_from_slice(&b.heading.to_le_bytes());
    for h in e {
        out.extend_from_slice(&h.id.to_le_bytes());
        out.push(h.follow);
        out.extend_from_slice(&h.range.to_le_bytes());
    }
}

fn get_broadcast(r: &mut Reader, b: &mut Broadcast) -> Result<(), Malformed> {
    b.sender = r.u32()?;
    let n = r.count()?;
    b.len = n as u32;
    b.root = r.u32()?;
    b.hops = r.u32()?;
    b.heading = r.f64()?;
    for e in &mut b.entries[..n] {
        *e = HeardNeighbour {
            id: r.u32()?,
            follow: r.u8()?,
            _pad: [0; 3],
            range: r.f64()?,
        };
    }
    Ok(())
}

/// A batch of frames being written: each distinct broadcast is kept once, in the table
/// that [`FrameBatch::seal`] appends as the last entry.
pub struct FrameBatch {
    batch: BatchWriter,
    table: BroadcastTable,
}

impl FrameBatch {
    /// Batch number `seq` of tick `tick`, reusing `buf` and `table`.
    pub fn new(buf: Vec<u8>, mut table: BroadcastTable, seq: u64, tick: u64) -> Self {
        table.clear();
        Self {
            batch: BatchWriter::new(buf, seq, tick),
            table,
        }
    }

    /// Adds `f`, its broadcasts by index into the table.
    pub fn push(&mut self, f: &Frame) {
        let table = &mut self.table;
        self.batch.push(f.robot, |out| encode_frame(f, table, out));
    }

    /// Frames so far.
    pub fn count(&self) -> u32 {
        self.batch.count()
    }

    /// The batch with its table, sealed under `key`; and the table, to be reused.
    pub fn seal(mut self, key: &RunKey) -> (Vec<u8>, BroadcastTable) {
        let table = &self.table;
        self.batch.push(BROADCASTS, |out| table.write(out));
        (self.batch.seal(key, DOWN), self.table)
    }
}

/// The distinct broadcasts of a frame batch, encoded, and where each sender's are.
#[derive(Default)]
pub struct BroadcastTable {
    bytes: Vec<u8>,
    count: u32,
    /// Per sender: (start, end, index) of its broadcasts in `bytes`.
    by_sender: HashMap<u32, Vec<(usize, usize, u32)>>,
    scratch: Vec<u8>,
}

impl BroadcastTable {
    fn clear(&mut self) {
        self.bytes.clear();
        self.count = 0;
        self.by_sender.values_mut().for_each(Vec::clear);
    }

    /// The index of `b`, added if no broadcast so far has its bytes.
    fn index_of(&mut self, b: &Broadcast) -> u32 {
        self.scratch.clear();
        put_broadcast(b, &mut self.scratch);
        let known = self.by_sender.entry(b.sender).or_default();
        if let Some(&(_, _, i)) = known
            .iter()
            .find(|&&(start, end, _)| self.bytes[start..end] == self.scratch[..])
        {
            return i;
        }
        let start = self.bytes.len();
        self.bytes.extend_from_slice(&self.scratch);
        let i = self.count;
        self.count += 1;
        known.push((start, self.bytes.len(), i));
        i
    }

    fn write(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.count.to_le_bytes());
        out.extend_from_slice(&self.bytes);
    }
}

/// The broadcasts of a received frame batch, read from its table entry into `into`
/// (reused between batches).
pub fn read_broadcasts(bytes: &[u8], into: &mut Vec<Broadcast>) -> Result<(), Malformed> {
    let mut r = Reader {
        b: bytes,
        what: "broadcast table",
    };
    let n = r.u32()? as usize;
    // Each takes at least 24 bytes: a count past that is a lie, not an allocation.
    if n > r.b.len() / 24 {
        return Err(Malformed("broadcast table"));
    }
    into.resize(n, Broadcast::empty(0));
    for b in into.iter_mut() {
        get_broadcast(&mut r, b)?;
    }
    r.end()
}

/// Appends `f`'s header and valid entries to `out`, its broadcasts as indices into `table`.
fn encode_frame(f: &Frame, table: &mut BroadcastTable, out: &mut Vec<u8>) {
    out.extend_from_slice(&f.tick.to_le_bytes());
    out.extend_from_slice(&f.sent_at_ns.to_le_bytes());
    out.extend_from_slice(&f.robot.to_le_bytes());
    out.extend_from_slice(&f.flags.to_le_bytes());
    out.extend_from_slice(&f.compass.to_le_bytes());
    let n = f.neighbours();
    let b = f.broadcasts();
    out.extend_from_slice(&(n.len() as u32).to_le_bytes());
    out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    for x in n {
        out.extend_from_slice(&x.id.to_le_bytes());
        out.push(x.bearing_sector);
        out.push(x.orientation_sector);
        out.extend_from_slice(&x.range.to_le_bytes());
    }
    for x in b {
        out.extend_from_slice(&table.index_of(x).to_le_bytes());
    }
}

/// Reads a frame written by [`FrameBatch::push`] into `f`, its broadcasts from `table`
/// (entries past the counts are left as they were); the caller still validates it.
pub fn decode_frame(bytes: &[u8], table: &[Broadcast], f: &mut Frame) -> Result<(), Malformed> {
    let mut r = Reader {
        b: bytes,
        what: "frame",
    };
    f.tick = r.u64()?;
    f.sent_at_ns = r.u64()?;
    f.robot = r.u32()?;
    f.flags = r.u32()?;
    f.compass = r.f64()?;
    let n = r.count()?;
    let b = r.count()?;
    f.neighbour_count = n as u32;
    f.broadcast_count = b as u32;
    for x in &mut f.neighbours[..n] {
        *x = Neighbour {
            id: r.u32()?,
            bearing_sector: r.u8()?,
            orientation_sector: r.u8()?,
            _pad: [0; 2],
            range: r.f64()?,
        };
    }
    for x in &mut f.broadcasts[..b] {
        let from = table.get(r.u32()? as usize).ok_or(Malformed("frame"))?;
        let len = from.len as usize;
        x.sender = from.sender;
        x.len = from.len;
        x.root = from.root;
        x.hops = from.hops;
        x.heading = from.heading;
        x.entries[..len].copy_from_slice(&from.entries[..len]);
    }
    r.end()
}

/// Appends `a` to `out`.
pub fn encode_action(a: &Action, out: &mut Vec<u8>) {
    out.extend_from_slice(&a.tick.to_le_bytes());
    out.extend_from_slice(&a.sent_at_ns.to_le_bytes());
    out.extend_from_slice(&a.frame_sent_at_ns.to_le_bytes());
    out.extend_from_slice(&a.robot.to_le_bytes());
    out.push(a.state);
    out.push(a.kind);
    out.push(a.stand);
    out.extend_from_slice(&a.heading.to_le_bytes());
    put_broadcast(&a.broadcast, out);
}

/// Reads an action written by [`encode_action`]; the caller still validates it.
pub fn decode_action(bytes: &[u8]) -> Result<Action, Malformed> {
    let mut r = Reader {
        b: bytes,
        what: "action",
    };
    let mut a = Action::hello(0);
    a.tick = r.u64()?;
    a.sent_at_ns = r.u64()?;
    a.frame_sent_at_ns = r.u64()?;
    a.robot = r.u32()?;
    a.state = r.u8()?;
    a.kind = r.u8()?;
    a.stand = r.u8()?;
    a.heading = r.f64()?;
    get_broadcast(&mut r, &mut a.broadcast)?;
    r.end()?;
    Ok(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::wire::RobotState;

    fn key() -> RunKey {
        let k = crate::hosts::protocol::Secret::from_bytes(b"0123456789abcdef");
        let c = crate::hosts::protocol::Challenger::new().issue(&[0; 16], 0);
        k.run_key("b", "r1", &c)
    }

    /// `frames` through a sealed batch and back: (id, frame) each, and the batch's size.
    fn round_trip(frames: &[&Frame]) -> (Vec<(u32, Box<Frame>)>, usize) {
        let mut w = FrameBatch::new(vec![], BroadcastTable::default(), 1, 9);
        for f in frames {
            w.push(f);
        }
        let key = key();
        let (sealed, _) = w.seal(&key);
        let b = open_batch(&key, DOWN, &sealed, max_frame_batch(frames.len())).ok();
        let b = b.unwrap();
        let entries: Vec<_> = b.entries().map(Result::unwrap).collect();
        let (last, table_bytes) = *entries.last().unwrap();
        assert_eq!(last, BROADCASTS);
        let mut table = vec![];
        read_broadcasts(table_bytes, &mut table).unwrap();
        let out = entries[..entries.len() - 1]
            .iter()
            .map(|&(id, bytes)| {
                let mut g = Frame::boxed_zeroed();
                decode_frame(bytes, &table, &mut g).unwrap();
                (id, g)
            })
            .collect();
        (out, sealed.len())
    }

    fn sample_frame(robot: u32, senders: &[u32]) -> Box<Frame> {
        let mut f = Frame::boxed_zeroed();
        *f = Frame::empty(robot, 9);
        f.sent_at_ns = 123;
        f.compass = 1.5;
        f.neighbour_count = senders.len() as u32;
        f.broadcast_count = senders.len() as u32;
        for (k, &s) in senders.iter().enumerate() {
            f.neighbours[k].id = s;
            f.neighbours[k].range = 0.25 + k as f64;
            f.broadcasts[k] = Broadcast::empty(s);
            f.broadcasts[k].len = 2;
            f.broadcasts[k].heading = f64::from(s);
            f.broadcasts[k].entries[1].id = s + 1;
        }
        f
    }

    #[test]
    fn frames_survive_the_batch_and_each_broadcast_travels_once() {
        let one = sample_frame(5, &[7, 8]);
        let mut two = sample_frame(6, &[7, 8, 9]);
        // Robot 8's broadcast as robot 6 heard it differs (a delayed one): kept apart.
        two.broadcasts[1].hops = 3;
        let (back, _) = round_trip(&[&one, &two]);
        assert_eq!(back.len(), 2);
        assert_eq!((back[0].0, &back[0].1), (5, &one));
        assert_eq!((back[1].0, &back[1].1), (6, &two));
        // 20 robots all hearing the same 20: the batch grows by a frame's neighbours, not
        // by its broadcasts.
        let senders: Vec<u32> = (100..120).collect();
        let frames: Vec<_> = (0..20).map(|r| sample_frame(r, &senders)).collect();
        let refs: Vec<&Frame> = frames.iter().map(|f| &**f).collect();
        let (back, size) = round_trip(&refs);
        assert!(back.iter().zip(&frames).all(|((_, g), f)| g == f));
        let each_broadcast = 24 + 2 * 13;
        assert!(size < 20 * 20 * each_broadcast, "{size} bytes");
    }

    #[test]
    fn truncated_or_lying_frames_and_tables_are_malformed_not_a_panic() {
        let f = sample_frame(5, &[7, 8]);
        let mut table = BroadcastTable::default();
        let mut bytes = vec![];
        encode_frame(&f, &mut table, &mut bytes);
        let mut t = vec![];
        table.write(&mut t);
        let mut read = vec![];
        read_broadcasts(&t, &mut read).unwrap();
        let mut g = Frame::boxed_zeroed();
        decode_frame(&bytes, &read, &mut g).unwrap();
        assert_eq!(g, f);
        for cut in 0..bytes.len() {
            assert!(
                decode_frame(&bytes[..cut], &read, &mut g).is_err(),
                "cut at {cut}"
            );
        }
        bytes.push(0);
        assert!(decode_frame(&bytes, &read, &mut g).is_err());
        // An index past the table.
        bytes.pop();
        assert!(decode_frame(&bytes, &read[..1], &mut g).is_err());
        for cut in 0..t.len() {
            assert!(
                read_broadcasts(&t[..cut], &mut read).is_err(),
                "cut at {cut}"
            );
        }
        let mut lying = u32::MAX.to_le_bytes().to_vec();
        lying.extend_from_slice(&[0; 48]);
        assert!(read_broadcasts(&lying, &mut read).is_err());
        let mut over = vec![0u8; 32];
        over.extend_from_slice(&1000u32.to_le_bytes());
        over.extend_from_slice(&0u32.to_le_bytes());
        assert!(decode_frame(&over, &read, &mut g).is_err());
    }

    #[test]
    fn actions_survive_the_codec_and_truncations_are_malformed() {
        let mut a = Action::new(5, 9, 2.0, RobotState::Forward);
        a.frame_sent_at_ns = 123;
        a.stand = 1;
        let mut bytes = vec![];
        encode_action(&a, &mut bytes);
        assert_eq!(decode_action(&bytes), Ok(a));
        assert!(decode_action(&bytes[..bytes.len() - 1]).is_err());
    }

    #[test]
    fn the_bounds_hold_the_fullest_batch_and_action_and_stop_is_read_in_place() {
        let mut frames = vec![];
        for r in 0..3u32 {
            let mut f = Frame::boxed_zeroed();
            f.robot = r;
            f.neighbour_count = MAX_NEIGHBOURS as u32;
            f.broadcast_count = MAX_NEIGHBOURS as u32;
            for (k, b) in f.broadcasts.iter_mut().enumerate() {
                b.sender = r * 100 + k as u32;
                b.len = MAX_NEIGHBOURS as u32;
            }
            frames.push(f);
        }
        let refs: Vec<&Frame> = frames.iter().map(|f| &**f).collect();
        let (_, size) = round_trip(&refs);
        assert_eq!(size, max_frame_batch(3));
        let mut out = vec![];
        encode_frame(&frames[0], &mut BroadcastTable::default(), &mut out);
        assert!(!is_stop_frame(&out));
        frames[0].flags = shared::wire::FRAME_STOP;
        out.clear();
        encode_frame(&frames[0], &mut BroadcastTable::default(), &mut out);
        assert!(is_stop_frame(&out));
        let mut a = Action::hello(1);
        a.broadcast.len = MAX_NEIGHBOURS as u32;
        out.clear();
        encode_action(&a, &mut out);
        assert_eq!(out.len(), max_action_bytes());
    }

    #[test]
    fn a_batch_opens_only_under_its_key_and_direction_and_lists_its_entries() {
        let k = crate::hosts::protocol::Secret::from_bytes(b"0123456789abcdef");
        let c = crate::hosts::protocol::Challenger::new().issue(&[0; 16], 0);
        let key = k.run_key("b", "r1", &c);
        let mut w = BatchWriter::new(vec![], 7, 42);
        w.push(3, |b| b.extend_from_slice(b"abc"));
        w.push(9, |_| {});
        let sealed = w.seal(&key, DOWN);
        let b = open_batch(&key, DOWN, &sealed, 1 << 20).ok().unwrap();
        assert_eq!((b.seq, b.tick), (7, 42));
        let e: Vec<_> = b.entries().collect();
        assert_eq!(e, vec![Ok((3, &b"abc"[..])), Ok((9, &b""[..]))]);
        assert_eq!(
            open_batch(&key, UP, &sealed, 1 << 20).err(),
            Some(BadBatch::Unsealed)
        );
        let other = k.run_key("b", "r2", &c);
        assert_eq!(
            open_batch(&other, DOWN, &sealed, 1 << 20).err(),
            Some(BadBatch::Unsealed)
        );
        assert_eq!(
            open_batch(&key, DOWN, &sealed, 10).err(),
            Some(BadBatch::Unsealed)
        );
        // A sealed batch whose count lies: its entries end in an error, never a panic.
        let mut w = BatchWriter::new(vec![], 1, 1);
        w.push(3, |b| b.extend_from_slice(b"abc"));
        w.count = 5;
        let lying = w.seal(&key, DOWN);
        let b = open_batch(&key, DOWN, &lying, 1 << 20).ok().unwrap();
        let e: Vec<_> = b.entries().collect();
        assert_eq!(e.last(), Some(&Err(BadBatch::Malformed)));
    }
}
