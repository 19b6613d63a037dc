//! The messages of a running run between a bridge and its host, one per host per tick
//! each way: `…/down` carries a tick's frames for the host's robots, `…/up` their actions,
//! `…/dead` a robot's death. Each is a [`Batch`]: a number (rising, per direction), a tick,
//! entries of (robot id, bytes), and a tag under the run's key over all of it; frames and
//! actions inside are a compact byte layout (header and valid entries only), decoded with
//! every length checked and then validated as shared memory is.

use crate::hosts::protocol::{RunKey, Tag};
use shared::wire::{Action, Broadcast, Frame, HeardNeighbour, Neighbour, MAX_NEIGHBOURS};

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

/// The longest encoded frame (every neighbour and broadcast entry).
pub fn max_frame_bytes() -> usize {
    40 + MAX_NEIGHBOURS * (4 + 1 + 1 + 8) + MAX_NEIGHBOURS * MAX_BROADCAST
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

/// Appends `f`'s header and valid entries to `out`.
pub fn encode_frame(f: &Frame, out: &mut Vec<u8>) {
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
        put_broadcast(x, out);
    }
}

/// Reads a frame written by [`encode_frame`] into `f` (entries past the counts are left
/// as they were); the caller still validates it.
pub fn decode_frame(bytes: &[u8], f: &mut Frame) -> Result<(), Malformed> {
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
        get_broadcast(&mut r, x)?;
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

    #[test]
    fn frames_and_actions_survive_the_codec_and_truncations_are_malformed() {
        let mut f = Frame::empty(5, 9);
        f.sent_at_ns = 123;
        f.compass = 1.5;
        f.neighbour_count = 2;
        f.neighbours[1].id = 7;
        f.neighbours[1].range = 0.25;
        f.broadcast_count = 1;
        f.broadcasts[0] = Broadcast::empty(7);
        f.broadcasts[0].len = 1;
        f.broadcasts[0].entries[0].id = 5;
        let mut bytes = vec![];
        encode_frame(&f, &mut bytes);
        let mut g = Frame::boxed_zeroed();
        decode_frame(&bytes, &mut g).unwrap();
        assert_eq!(*g, f);
        for cut in 0..bytes.len() {
            assert!(decode_frame(&bytes[..cut], &mut g).is_err(), "cut at {cut}");
        }
        bytes.push(0);
        assert!(decode_frame(&bytes, &mut g).is_err());

        let mut a = Action::new(5, 9, 2.0, RobotState::Forward);
        a.frame_sent_at_ns = 123;
        a.stand = 1;
        let mut bytes = vec![];
        encode_action(&a, &mut bytes);
        assert_eq!(decode_action(&bytes), Ok(a));
        assert!(decode_action(&bytes[..bytes.len() - 1]).is_err());
    }

    #[test]
    fn a_count_over_capacity_is_malformed_not_a_panic() {
        let mut bytes = vec![0u8; 32];
        bytes.extend_from_slice(&1000u32.to_le_bytes());
        bytes.extend_from_slice(&0u32.to_le_bytes());
        assert!(decode_frame(&bytes, &mut Frame::boxed_zeroed()).is_err());
    }

    #[test]
    fn the_bounds_hold_the_fullest_frame_and_action_and_stop_is_read_in_place() {
        let mut f = Frame::boxed_zeroed();
        f.neighbour_count = MAX_NEIGHBOURS as u32;
        f.broadcast_count = MAX_NEIGHBOURS as u32;
        for b in f.broadcasts.iter_mut() {
            b.len = MAX_NEIGHBOURS as u32;
        }
        let mut out = vec![];
        encode_frame(&f, &mut out);
        assert_eq!(out.len(), max_frame_bytes());
        assert!(!is_stop_frame(&out));
        f.flags = shared::wire::FRAME_STOP;
        out.clear();
        encode_frame(&f, &mut out);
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
