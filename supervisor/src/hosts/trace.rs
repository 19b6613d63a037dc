//! A traced run's marks from a host (`supervisor run --trace` with `--host`): the agent's
//! robots and its two relay loops record into files on the host as local processes do;
//! at the run's end the agent sends the files' records to the bridge, sealed, numbered
//! and in chunks of at most [`CHUNK`] bytes, on `…/trace` (one entry per file); the
//! bridge checks every record as the merge checks a file, moves its times onto this
//! machine's clock by the measured offset, and writes it to the file the merge reads.
//!
//! A record that is not a mark, or whose time would fall before this clock's zero, is
//! written as a zero record, which the merge counts and says as not a mark; bytes past a
//! file's cap, entries for another host's robots or an untraced one, and messages not
//! sealed for the run, out of order or past the budget are dropped and counted.

use crate::hosts::batch::{open_batch, BatchWriter};
use crate::hosts::protocol::{run_key, RunKey};
use crate::observe::timeline::relay_file;
use shared::timeline::{self, Kind, Mark, RECORD};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::PathBuf;
use std::sync::{Condvar, Mutex};
use std::time::Duration;
use zenoh::Wait;

/// The key label of the trace messages (host → bridge).
pub const TRACE: &str = "trace";
/// Bytes of records in one message at most (a multiple of [`RECORD`]).
pub const CHUNK: usize = 1 << 20;
/// The entry id of the agent's frame relay's file (other entries are robot ids).
pub const AGENT_FRAMES: u32 = u32::MAX;
/// The entry id of the agent's action relay's file.
pub const AGENT_ACTIONS: u32 = u32::MAX - 1;
/// How long the bridge waits for the messages the host said it sent.
pub const WAIT: Duration = Duration::from_secs(10);

/// Sends the files `(entry id, path)` (each read up to `cap` bytes) on `…/trace` of run
/// `run`; returns the messages sent.
pub fn send(
    session: &zenoh::Session,
    key: &RunKey,
    run: &str,
    files: &[(u32, PathBuf)],
    cap: u64,
) -> u64 {
    let mut seq = 0;
    for (id, path) in files {
        let mut bytes = Vec::new();
        let read = std::fs::File::open(path).and_then(|f| f.take(cap).read_to_end(&mut bytes));
        // Only a trace file's records cross: its header stays (the bridge writes its own).
        let Some(records) = read.ok().and_then(|_| timeline::body(&bytes)) else {
            continue;
        };
        for chunk in records.chunks(CHUNK) {
            let mut w = BatchWriter::new(Vec::with_capacity(chunk.len() + 64), seq, 0);
            w.push(*id, |b| b.extend_from_slice(chunk));
            let sent = session
                .put(run_key(run, TRACE), w.seal(key, TRACE))
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait();
            if sent.is_ok() {
                seq += 1;
            }
        }
    }
    seq
}

/// How a host's times are brought onto this machine's clock.
#[derive(Clone, Copy, Debug)]
pub struct Shift {
    /// The host's clock minus ours, ns.
    pub offset_ns: i64,
    /// The run clock's rate (its `time_scale`).
    pub time_scale: f64,
}

impl Shift {
    /// Host time `t` on our clock; `None` before our zero.
    fn time(&self, t: u64) -> Option<u64> {
        t.checked_add_signed(self.offset_ns.checked_neg()?)
    }

    /// A mark of the host on our clock, `None` if a time falls before our zero. A sense's
    /// value is the frame's stamp as the host's robot read it: our run-clock stamp, which
    /// its clock (epoch moved by the offset) turned into `stamp + offset × (1 − 1/scale)`;
    /// at scale 1 it is our own stamp, untouched.
    pub fn mark(&self, m: Mark) -> Option<Mark> {
        if m.kind == Kind::Full {
            return Some(m);
        }
        let value = match m.kind {
            Kind::Sense if m.value != 0 && self.time_scale != 1.0 => {
                let d = self.offset_ns as f64 * (1.0 - 1.0 / self.time_scale);
                m.value.checked_add_signed(-(d.round() as i64))?
            }
            _ => m.value,
        };
        Some(Mark {
            start: self.time(m.start)?,
            end: self.time(m.end)?,
            value,
            ..m
        })
    }
}

/// What the bridge received of a host's trace.
#[derive(Debug, Default)]
pub struct Received {
    /// Messages taken.
    pub messages: u64,
    /// Records written as zero records (not marks, or before our clock's zero).
    pub bad_records: u64,
    /// Messages and entries dropped (unsealed, out of order, not ours, past a cap).
    pub dropped: u64,
    last_seq: Option<u64>,
    /// Bytes written per file.
    written: BTreeMap<u32, u64>,
    bytes: u64,
}

/// The bridge's side: where the host's records go.
pub struct Inbox {
    /// The trace folder.
    pub dir: PathBuf,
    /// The host's name.
    pub host: String,
    /// The host's traced robots.
    pub traced: Vec<u32>,
    /// Bytes a file may hold.
    pub cap: u64,
    /// The run's key.
    pub key: RunKey,
    /// Onto our clock.
    pub shift: Shift,
    /// What came so far.
    pub got: Mutex<Received>,
    /// Rung on each message.
    pub rung: Condvar,
}

impl Inbox {
    /// The file of entry `id`, if it is one of ours.
    fn file(&self, id: u32) -> Option<PathBuf> {
        let name = match id {
            AGENT_FRAMES => relay_file("agent", &self.host, "frames"),
            AGENT_ACTIONS => relay_file("agent", &self.host, "actions"),
            id if self.traced.contains(&id) => format!("robot-{id}.trace"),
            _ => return None,
        };
        Some(self.dir.join(name))
    }

    /// Every file's cap, the budget of all the messages together.
    fn budget(&self) -> u64 {
        (self.traced.len() as u64 + 2).saturating_mul(self.cap)
    }

    /// One message's bytes: checked, shifted, appended to its file.
    pub fn take(&self, bytes: &[u8]) {
        let mut got = self.got.lock().unwrap_or_else(|e| e.into_inner());
        got.messages += 1;
        self.rung.notify_all();
        let max = crate::hosts::batch::max_batch(1, CHUNK);
        let batch = match open_batch(&self.key, TRACE, bytes, max) {
            Ok(b) if got.last_seq.is_none_or(|s| b.seq > s) => b,
            _ => {
                got.dropped += 1;
                return;
            }
        };
        got.last_seq = Some(batch.seq);
        for entry in batch.entries() {
            let file = entry.ok().and_then(|(id, b)| Some((id, self.file(id)?, b)));
            let Some((id, path, records)) = file else {
                got.dropped += 1;
                continue;
            };
            let written = got.written.get(&id).copied().unwrap_or(0);
            let room = self.cap.saturating_sub(written) as usize / RECORD * RECORD;
            let room = room.min(self.budget().saturating_sub(got.bytes) as usize);
            if records.len() > room {
                got.dropped += 1;
            }
            let mut out = Vec::with_capacity(records.len().min(room));
            for m in timeline::records(&records[..records.len().min(room)]) {
                match m.and_then(|m| self.shift.mark(m)) {
                    Some(m) => timeline::put(&m, &mut out),
                    None => {
                        got.bad_records += 1;
                        out.extend_from_slice(&[0; RECORD]);
                    }
                }
            }
            if timeline::append(&path, &out).is_ok() {
                *got.written.entry(id).or_default() += out.len() as u64;
                got.bytes += out.len() as u64;
            }
        }
    }

    /// Waits until `n` messages came, or [`WAIT`] passed; what came.
    pub fn wait_for(&self, n: u64) -> u64 {
        let got = self.got.lock().unwrap_or_else(|e| e.into_inner());
        let (got, _) = self
            .rung
            .wait_timeout_while(got, WAIT, |g| g.messages < n)
            .unwrap_or_else(|e| e.into_inner());
        got.messages
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mark(kind: Kind, start: u64, value: u64) -> Mark {
        Mark {
            kind,
            tick: 3,
            start,
            end: start + 10,
            value,
        }
    }

    #[test]
    fn a_host_ahead_is_moved_back_and_a_sense_keeps_our_own_stamp() {
        let s = Shift {
            offset_ns: 5_000,
            time_scale: 1.0,
        };
        let m = s.mark(mark(Kind::Sense, 9_000, 3_000)).unwrap();
        assert_eq!((m.start, m.end, m.value), (4_000, 4_010, 3_000));
        assert_eq!(s.mark(mark(Kind::Act, 4_000, 0)), None, "before our zero");
        let behind = Shift {
            offset_ns: -5_000,
            time_scale: 1.0,
        };
        assert_eq!(behind.mark(mark(Kind::Act, 1, 0)).unwrap().start, 5_001);
        // At scale 2 the host's robot read our stamp 3000 as 3000 + 5000 × ½.
        let fast = Shift {
            offset_ns: 5_000,
            time_scale: 2.0,
        };
        assert_eq!(
            fast.mark(mark(Kind::Sense, 9_000, 5_500)).unwrap().value,
            3_000
        );
    }

    fn key() -> RunKey {
        use crate::hosts::protocol::{Challenge, Secret};
        let c = Challenge {
            issued_ms: 0,
            nonce: [1; 16],
            tag: [2; 32],
        };
        Secret::from_bytes(b"a-test-secret-of-16").run_key("b", "r1", &c)
    }

    fn inbox(dir: &std::path::Path, cap: u64) -> Inbox {
        Inbox {
            dir: dir.into(),
            host: "b".into(),
            traced: vec![4],
            cap,
            key: key(),
            shift: Shift {
                offset_ns: 100,
                time_scale: 1.0,
            },
            got: Mutex::default(),
            rung: Condvar::new(),
        }
    }

    fn message(seq: u64, id: u32, records: &[u8]) -> Vec<u8> {
        let mut w = BatchWriter::new(vec![], seq, 0);
        w.push(id, |b| b.extend_from_slice(records));
        w.seal(&key(), TRACE)
    }

    #[test]
    fn bad_records_foreign_entries_and_replays_are_counted_and_never_written_as_marks() {
        let dir = std::env::temp_dir().join(format!("host-trace-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let ib = inbox(&dir, 10 * RECORD as u64);
        let mut records = Vec::new();
        timeline::put(&mark(Kind::Sense, 1_000, 500), &mut records);
        records.extend_from_slice(&[0xff; RECORD]);
        timeline::put(&mark(Kind::Act, 50, 0), &mut records);
        records.extend_from_slice(&[1, 2, 3]);
        ib.take(&message(0, 4, &records));
        ib.take(&message(0, 4, &records));
        ib.take(&message(1, 5, &records));
        ib.take(&message(2, AGENT_FRAMES, &[0xff; 20 * RECORD]));
        ib.take(b"garbage");
        let (marks, bad, full) = timeline::read(&dir.join("robot-4.trace"), u64::MAX).unwrap();
        assert_eq!(marks, [mark(Kind::Sense, 900, 500)]);
        assert_eq!((bad, full), (2, None));
        let (_, bad_relay, _) =
            timeline::read(&dir.join("agent-b-frames.trace"), u64::MAX).unwrap();
        assert_eq!(bad_relay, 10, "cut at the file's cap");
        let got = ib.got.lock().unwrap();
        assert_eq!((got.messages, got.bad_records), (5, 12));
        assert_eq!(
            got.dropped, 4,
            "the replay, the foreign robot, the cap, the garbage"
        );
        drop(got);
        assert!(!dir.join("robot-5.trace").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
