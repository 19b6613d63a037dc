//! What travels between a run's supervisor side and a host agent over Zenoh.
//!
//! Keys: `swarm/host/<name>/challenge` and `swarm/host/<name>/order` (queries to the host
//! agent), `swarm/host/<name>/clock` (clock pings); per run `swarm/run/<run>/f/<id>`
//! (frames to robot `id`), `swarm/run/<run>/a/<id>` (its actions), `…/dead/<id>` (a
//! robot's death), and liveliness tokens `…/host` and `…/medium` (each side's presence).
//!
//! Orders are bincode, sealed with an HMAC-SHA3-256 of the shared secret over the host's
//! name, a counter and the body: a start must carry the host's latest challenge, later
//! orders of the run a counter above the last one, so nothing recorded can be replayed.
//! Frames and actions are a compact byte layout (header and valid entries only), decoded
//! with every length checked and then validated as shared memory is.

use crate::usage::UsageError;
use hmac::{Hmac, Mac};
use serde::{Deserialize, Serialize};
use shared::wire::{Action, Broadcast, Frame, HeardNeighbour, Neighbour, MAX_NEIGHBOURS};

/// The host agent's default listening endpoint; open this TCP port on a host's firewall.
pub const DEFAULT_LISTEN: &str = "tcp/0.0.0.0:7447";

/// Longest secret file read.
const MAX_SECRET: u64 = 4096;
/// Longest order accepted (a scenario is a few KB of JSON).
pub const MAX_ORDER: usize = 1 << 20;

/// A host-level key: `swarm/host/<name>/<what>`.
pub fn host_key(name: &str, what: &str) -> String {
    format!("swarm/host/{name}/{what}")
}

/// A run-level key: `swarm/run/<run>/<what>`.
pub fn run_key(run: &str, what: &str) -> String {
    format!("swarm/run/{run}/{what}")
}

/// The robot id at the end of a key `…/<id>`.
pub fn id_of_key(key: &str) -> Option<u32> {
    key.rsplit('/').next()?.parse().ok()
}

/// Whether `s` is a name usable in a key (host names, run ids): no wildcards or slashes.
pub fn valid_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
}

/// The shared secret of the supervisor and its hosts.
#[derive(Clone)]
pub struct Secret(Vec<u8>);

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(..)")
    }
}

impl Secret {
    /// Reads a secret file: it must be a regular file readable and writable by its owner
    /// only (mode 0600 or stricter) and hold 16 bytes or more (surrounding whitespace is
    /// not part of it).
    pub fn read(path: &std::path::Path, flag: &str) -> Result<Self, UsageError> {
        use std::io::Read;
        use std::os::unix::fs::PermissionsExt;
        let bad = |why: String| UsageError(format!("{flag} {}: {why}", path.display()));
        let meta = std::fs::metadata(path).map_err(|e| bad(e.to_string()))?;
        if !meta.is_file() {
            return Err(bad("not a regular file".into()));
        }
        let mode = meta.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(bad(format!(
                "mode {mode:04o}: the secret must be readable by its owner only (chmod 600)"
            )));
        }
        let mut text = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(MAX_SECRET + 1).read_to_end(&mut text))
            .map_err(|e| bad(e.to_string()))?;
        if text.len() as u64 > MAX_SECRET {
            return Err(bad(format!("longer than {MAX_SECRET} bytes")));
        }
        let trimmed = text.trim_ascii();
        if trimmed.len() < 16 {
            return Err(bad("shorter than 16 bytes".into()));
        }
        Ok(Self(trimmed.to_vec()))
    }

    #[cfg(test)]
    pub(crate) fn from_bytes(b: &[u8]) -> Self {
        Self(b.to_vec())
    }

    fn mac(&self, host: &str, counter: u64, body: &[u8]) -> Hmac<sha3::Sha3_256> {
        let mut m = Hmac::<sha3::Sha3_256>::new_from_slice(&self.0).expect("HMAC takes any key");
        m.update(&(host.len() as u64).to_le_bytes());
        m.update(host.as_bytes());
        m.update(&counter.to_le_bytes());
        m.update(body);
        m
    }
}

/// An order to a host agent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Order {
    /// Start a run's robots on this host.
    Start(Start),
    /// Kill robot `id` (SIGKILL).
    Kill(u32),
    /// Pause robot `id` (SIGSTOP).
    Pause(u32),
    /// Resume robot `id` (SIGCONT).
    Resume(u32),
    /// Replace robot `id` by a fresh process.
    Respawn(u32),
    /// The run is over: stop and remove everything of it.
    End,
}

/// What a host needs to run its share of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Start {
    /// The run's id (a key segment).
    pub run: String,
    /// The resolved scenario, as JSON; the host validates it as `run` does.
    pub scenario: String,
    /// The robots this host runs.
    pub ids: Vec<u32>,
    /// The robots' timing as the medium set it (the `frame/<id>` attribute, JSON).
    pub timing: String,
    /// The host's clock minus the medium's, as estimated: the host moves the run clock's
    /// epoch by it, so its robots' stamps differ from the medium's time by exactly this.
    pub clock_offset_ns: i64,
}

/// A sealed order: who it is for is in the MAC, not in the message.
#[derive(Debug, Serialize, Deserialize)]
struct Sealed {
    counter: u64,
    body: Vec<u8>,
    mac: Vec<u8>,
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_ORDER>()
}

/// `order` for host `host`, sealed with `secret` and `counter`.
pub fn seal(secret: &Secret, host: &str, counter: u64, order: &Order) -> Vec<u8> {
    let body = bincode::serde::encode_to_vec(order, config()).unwrap_or_default();
    let mac = secret
        .mac(host, counter, &body)
        .finalize()
        .into_bytes()
        .to_vec();
    bincode::serde::encode_to_vec(&Sealed { counter, body, mac }, config()).unwrap_or_default()
}

/// Why an order was refused.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// Not an order at all.
    #[error("not a sealed order")]
    Garbage,
    /// The MAC does not match: a wrong or missing secret.
    #[error("wrong secret")]
    WrongSecret,
}

/// The counter and order in `bytes`, if they were sealed with `secret` for `host`.
pub fn unseal(secret: &Secret, host: &str, bytes: &[u8]) -> Result<(u64, Order), Refusal> {
    if bytes.len() > MAX_ORDER {
        return Err(Refusal::Garbage);
    }
    let (s, used): (Sealed, usize) =
        bincode::serde::decode_from_slice(bytes, config()).map_err(|_| Refusal::Garbage)?;
    if used != bytes.len() {
        return Err(Refusal::Garbage);
    }
    secret
        .mac(host, s.counter, &s.body)
        .verify_slice(&s.mac)
        .map_err(|_| Refusal::WrongSecret)?;
    let (order, used): (Order, usize) =
        bincode::serde::decode_from_slice(&s.body, config()).map_err(|_| Refusal::Garbage)?;
    if used != s.body.len() {
        return Err(Refusal::Garbage);
    }
    Ok((s.counter, order))
}

/// A host agent's answer to an order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Reply {
    /// Done.
    Ok,
    /// Refused, and why.
    Refused(String),
    /// The run ended; messages of the run the host dropped as invalid.
    Ended {
        /// Frames, orders and other messages dropped.
        invalid: u64,
        /// CPU time the agent spent during the run (its own, not its robots'), s.
        cpu_seconds: f64,
    },
}

/// A reply as bytes.
pub fn encode_reply(r: &Reply) -> Vec<u8> {
    bincode::serde::encode_to_vec(r, config()).unwrap_or_default()
}

/// A reply from bytes (`None`: garbage).
pub fn decode_reply(b: &[u8]) -> Option<Reply> {
    bincode::serde::decode_from_slice(b, config())
        .ok()
        .filter(|(_, used)| *used == b.len())
        .map(|(r, _)| r)
}

/// Why received bytes are no frame or action.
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
    a.heading = r.f64()?;
    get_broadcast(&mut r, &mut a.broadcast)?;
    r.end()?;
    Ok(a)
}

/// CPU time (user + system) this process has used so far, s.
pub fn own_cpu_seconds() -> f64 {
    nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_SELF).map_or(0.0, |u| {
        let t = |v: nix::sys::time::TimeVal| v.tv_sec() as f64 + v.tv_usec() as f64 * 1e-6;
        t(u.user_time()) + t(u.system_time())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::wire::RobotState;

    fn start() -> Order {
        Order::Start(Start {
            run: "r1".into(),
            scenario: "{}".into(),
            ids: vec![3, 4],
            timing: "{}".into(),
            clock_offset_ns: -5,
        })
    }

    #[test]
    fn a_sealed_order_opens_only_with_its_secret_and_host() {
        let s = Secret::from_bytes(b"0123456789abcdef");
        let sealed = seal(&s, "b", 42, &start());
        assert_eq!(unseal(&s, "b", &sealed), Ok((42, start())));
        let other = Secret::from_bytes(b"0123456789abcdeX");
        assert_eq!(unseal(&other, "b", &sealed), Err(Refusal::WrongSecret));
        assert_eq!(unseal(&s, "c", &sealed), Err(Refusal::WrongSecret));
        let mut flipped = sealed.clone();
        let last = flipped.len() - 40;
        flipped[last] ^= 1;
        assert!(unseal(&s, "b", &flipped).is_err());
        assert_eq!(unseal(&s, "b", b"\xff\xff\xff"), Err(Refusal::Garbage));
    }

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
    fn a_secret_file_open_to_others_or_short_is_refused_naming_the_flag() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("secret-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("s");
        std::fs::write(&p, "a-long-enough-secret\n").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = Secret::read(&p, "--secret-file").unwrap_err().0;
        assert!(e.contains("--secret-file") && e.contains("0644"), "{e}");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert!(Secret::read(&p, "--secret-file").is_ok());
        std::fs::write(&p, "short").unwrap();
        assert!(Secret::read(&p, "--secret-file")
            .unwrap_err()
            .0
            .contains("shorter"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
