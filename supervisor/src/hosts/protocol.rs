//! What travels between a run's supervisor side and a host agent over Zenoh, and how each
//! piece is sealed.
//!
//! Keys: `swarm/host/<name>/challenge`, `…/order` and `…/clock` (queries to the agent);
//! per run `swarm/run/<run>/down` (a tick's frames for the host, one message), `…/up`
//! (its robots' actions, one message a tick), `…/dead` (a robot's death), and liveliness
//! tokens `…/host` and `…/medium` (each side's presence). See [`crate::hosts::batch`] for
//! the per-run messages.
//!
//! Everything is sealed with HMAC-SHA-256 (ring's, the TLS link's own crypto) under the seal key every machine holds
//! (`seal.key`, mixed with `--secret-file` when one is given). A run's key is derived from
//! the host, the run id and the challenge the host gave this run's bridge, so an order,
//! a reply, a frame or an action of one run never opens in another. Challenges are
//! stateless on the host (a tag under a key only the host process knows, over the
//! requester's nonce and the time), live [`CHALLENGE_LIFE`], and are used once: a flood of
//! challenge queries changes nothing.

use crate::usage::UsageError;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// The host agent's default listening endpoint; open this TCP port on a host's firewall.
pub const DEFAULT_LISTEN: &str = "quic/0.0.0.0:7447";
/// Longest order accepted (a scenario is a few KB of JSON).
pub const MAX_ORDER: usize = 1 << 20;
/// How long a challenge may be answered.
pub const CHALLENGE_LIFE: Duration = Duration::from_secs(30);
/// Longest secret file read.
const MAX_SECRET: u64 = 4096;

/// A host-level key: `swarm/host/<name>/<what>`.
pub fn host_key(name: &str, what: &str) -> String {
    format!("swarm/host/{name}/{what}")
}

/// A run-level key: `swarm/run/<run>/<what>`.
pub fn run_key(run: &str, what: &str) -> String {
    format!("swarm/run/{run}/{what}")
}

/// Whether `s` is a name usable in a key (host names, run ids): no wildcards or slashes.
pub fn valid_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
}

/// A MAC: HMAC-SHA-256.
pub type Tag = [u8; 32];

fn mac(key: &[u8], label: &str, parts: &[&[u8]]) -> Tag {
    let mut m = ring::hmac::Context::with_key(&ring::hmac::Key::new(ring::hmac::HMAC_SHA256, key));
    for p in std::iter::once(label.as_bytes()).chain(parts.iter().copied()) {
        m.update(&(p.len() as u64).to_le_bytes());
        m.update(p);
    }
    let mut t = [0u8; 32];
    t.copy_from_slice(m.sign().as_ref());
    t
}

/// Compares in time independent of where the bytes differ.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

/// A key shared by the supervisor and its hosts (`seal.key`, or a `--secret-file`).
#[derive(Clone)]
pub struct Secret(Vec<u8>);

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(..)")
    }
}

impl Secret {
    /// Reads a key file: it must be a regular file readable and writable by its owner
    /// only (mode 0600 or stricter) and hold 16 bytes or more (surrounding whitespace is
    /// not part of it).
    pub fn read(path: &std::path::Path, flag: &str) -> Result<Self, UsageError> {
        use std::io::Read;
        use std::os::unix::fs::PermissionsExt;
        let bad = |why: String| UsageError(format!("{flag}: {}: {why}", path.display()));
        let meta = std::fs::metadata(path).map_err(|e| bad(e.to_string()))?;
        if !meta.is_file() {
            return Err(bad("not a regular file".into()));
        }
        let mode = meta.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(bad(format!(
                "mode {mode:04o}: the key must be readable by its owner only (chmod 600)"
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

    /// A secret of these bytes (tests, benches).
    pub fn from_bytes(b: &[u8]) -> Self {
        Self(b.to_vec())
    }

    /// This key with `extra` mixed in (`--secret-file` on top of `seal.key`).
    pub fn with(&self, extra: Option<&Secret>) -> Self {
        match extra {
            None => self.clone(),
            Some(e) => Self(mac(&self.0, "with-secret-file", &[&e.0]).to_vec()),
        }
    }

    fn tag(&self, label: &str, parts: &[&[u8]]) -> Tag {
        mac(&self.0, label, parts)
    }

    /// The key of run `run` on host `host`, opened by `challenge`.
    pub fn run_key(&self, host: &str, run: &str, challenge: &Challenge) -> RunKey {
        RunKey(self.tag(
            "run",
            &[host.as_bytes(), run.as_bytes(), &challenge.bytes()],
        ))
    }
}

/// The key of one run on one host: frames, actions, deaths, orders and replies of the run
/// are sealed with it.
#[derive(Clone)]
pub struct RunKey(Tag);

impl RunKey {
    /// The tag of `parts` under `label`.
    pub fn tag(&self, label: &str, parts: &[&[u8]]) -> Tag {
        mac(&self.0, label, parts)
    }
    /// Whether `tag` is that of `parts` under `label`.
    pub fn check(&self, label: &str, parts: &[&[u8]], tag: &[u8]) -> bool {
        same(&self.tag(label, parts), tag)
    }
}

/// A requester's nonce (each query of a bridge carries a fresh one).
pub type Nonce = [u8; 16];

/// A host's challenge to one requester.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Challenge {
    /// When the host issued it, ms on the host's monotonic clock.
    pub issued_ms: u64,
    /// Random.
    pub nonce: Nonce,
    /// The host's tag over the requester's nonce, the time and `nonce`.
    pub tag: Tag,
}

impl Challenge {
    fn bytes(&self) -> Vec<u8> {
        let mut b = self.issued_ms.to_le_bytes().to_vec();
        b.extend_from_slice(&self.nonce);
        b.extend_from_slice(&self.tag);
        b
    }
}

/// The host's side of challenges: issues them without keeping any, and takes each once.
pub struct Challenger {
    key: Tag,
    used: std::sync::Mutex<Vec<(u64, Nonce)>>,
}

impl Default for Challenger {
    fn default() -> Self {
        Self::new()
    }
}

impl Challenger {
    /// A challenger with a fresh key known only to this process.
    pub fn new() -> Self {
        Self {
            key: rand::random(),
            used: std::sync::Mutex::new(Vec::new()),
        }
    }

    fn tag(&self, requester: &Nonce, issued_ms: u64, nonce: &Nonce) -> Tag {
        mac(
            &self.key,
            "challenge",
            &[requester, &issued_ms.to_le_bytes(), nonce],
        )
    }

    /// A challenge for `requester`, at `now_ms`.
    pub fn issue(&self, requester: &Nonce, now_ms: u64) -> Challenge {
        let nonce: Nonce = rand::random();
        Challenge {
            issued_ms: now_ms,
            nonce,
            tag: self.tag(requester, now_ms, &nonce),
        }
    }

    /// Takes `c` for `requester` at `now_ms`: it must be this process's, for this
    /// requester, at most [`CHALLENGE_LIFE`] old and not taken before.
    pub fn take(&self, requester: &Nonce, c: &Challenge, now_ms: u64) -> Result<(), Refusal> {
        if !same(&self.tag(requester, c.issued_ms, &c.nonce), &c.tag) {
            return Err(Refusal::NotOurChallenge);
        }
        let life = CHALLENGE_LIFE.as_millis() as u64;
        if now_ms < c.issued_ms || now_ms - c.issued_ms > life {
            return Err(Refusal::StaleChallenge);
        }
        let mut used = self.used.lock().unwrap_or_else(|e| e.into_inner());
        // Only sealed starts get here, so this list stays as short as the runs of a minute.
        used.retain(|(t, _)| now_ms.saturating_sub(*t) <= life);
        if used.iter().any(|(_, n)| *n == c.nonce) {
            return Err(Refusal::Replayed);
        }
        used.push((c.issued_ms, c.nonce));
        Ok(())
    }
}

/// A challenge reply as bytes, sealed with the shared key for `host` and `requester`.
pub fn seal_challenge(key: &Secret, host: &str, requester: &Nonce, c: &Challenge) -> Vec<u8> {
    let mut b = c.bytes();
    b.extend_from_slice(&key.tag("challenge-reply", &[host.as_bytes(), requester, &c.bytes()]));
    b
}

/// The challenge in a reply, if `host` sealed it for `requester`.
pub fn open_challenge(key: &Secret, host: &str, requester: &Nonce, b: &[u8]) -> Option<Challenge> {
    if b.len() != 8 + 16 + 32 + 32 {
        return None;
    }
    let c = Challenge {
        issued_ms: u64::from_le_bytes(b[..8].try_into().ok()?),
        nonce: b[8..24].try_into().ok()?,
        tag: b[24..56].try_into().ok()?,
    };
    let t = key.tag("challenge-reply", &[host.as_bytes(), requester, &c.bytes()]);
    same(&t, &b[56..]).then_some(c)
}

/// A clock reply: the host's clock `now_ns` for ping `nonce`, sealed.
pub fn seal_clock(key: &Secret, host: &str, nonce: &[u8], now_ns: u64) -> Vec<u8> {
    let mut b = now_ns.to_le_bytes().to_vec();
    b.extend_from_slice(&key.tag("clock", &[host.as_bytes(), nonce, &b]));
    b
}

/// The host's clock in a reply to ping `nonce`, if `host` sealed it.
pub fn open_clock(key: &Secret, host: &str, nonce: &[u8], b: &[u8]) -> Option<u64> {
    if b.len() != 8 + 32 {
        return None;
    }
    let t = key.tag("clock", &[host.as_bytes(), nonce, &b[..8]]);
    same(&t, &b[8..]).then(|| u64::from_le_bytes(b[..8].try_into().unwrap_or_default()))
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

/// A sealed order: the run and challenge it belongs to, its place in the run, and the
/// order, under the run's key.
#[derive(Debug, Serialize, Deserialize)]
struct Sealed {
    run: String,
    requester: Nonce,
    challenge: Challenge,
    seq: u64,
    body: Vec<u8>,
    mac: Vec<u8>,
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_ORDER>()
}

fn decode_all<T: serde::de::DeserializeOwned>(b: &[u8]) -> Option<T> {
    if b.len() > MAX_ORDER {
        return None;
    }
    bincode::serde::decode_from_slice(b, config())
        .ok()
        .filter(|(_, used)| *used == b.len())
        .map(|(v, _)| v)
}

/// Where a bridge's orders belong: its run on one host.
#[derive(Clone)]
pub struct RunSeal {
    /// The host.
    pub host: String,
    /// The run id.
    pub run: String,
    /// The bridge's nonce the challenge was issued to.
    pub requester: Nonce,
    /// The host's challenge.
    pub challenge: Challenge,
    /// The run's key.
    pub key: RunKey,
}

impl RunSeal {
    /// The seal of run `run` on `host`, opened by `challenge` issued to `requester`.
    pub fn new(
        shared: &Secret,
        host: &str,
        run: &str,
        requester: Nonce,
        challenge: Challenge,
    ) -> Self {
        Self {
            key: shared.run_key(host, run, &challenge),
            host: host.into(),
            run: run.into(),
            requester,
            challenge,
        }
    }

    /// Order number `seq` of the run, sealed.
    pub fn order(&self, seq: u64, order: &Order) -> Vec<u8> {
        let body = bincode::serde::encode_to_vec(order, config()).unwrap_or_default();
        let mac = self
            .key
            .tag("order", &[self.run.as_bytes(), &seq.to_le_bytes(), &body])
            .to_vec();
        let s = Sealed {
            run: self.run.clone(),
            requester: self.requester,
            challenge: self.challenge.clone(),
            seq,
            body,
            mac,
        };
        bincode::serde::encode_to_vec(&s, config()).unwrap_or_default()
    }

    /// The reply to order `seq`, if sealed by the host for it (a refusal may come
    /// unsealed: the host refuses what it cannot open).
    pub fn reply(&self, seq: u64, b: &[u8]) -> Option<Reply> {
        match decode_all::<WireReply>(b)? {
            WireReply::Plain(why) => Some(Reply::Refused(why)),
            WireReply::Sealed { body, mac } => {
                let ok = self.key.check(
                    "reply",
                    &[self.run.as_bytes(), &seq.to_le_bytes(), &body],
                    &mac,
                );
                ok.then(|| decode_all(&body)).flatten()
            }
        }
    }
}

/// Why an order was refused.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// Not an order at all.
    #[error("not a sealed order")]
    Garbage,
    /// The MAC does not match: other keys, or a changed order.
    #[error("wrong seal (another keys folder or secret?)")]
    WrongSeal,
    /// A challenge this host did not issue, or not to this requester.
    #[error("not a challenge of this host")]
    NotOurChallenge,
    /// A challenge older than its life.
    #[error("a stale challenge")]
    StaleChallenge,
    /// An order already obeyed, or a challenge already used.
    #[error("a replayed order")]
    Replayed,
    /// An order of a run this host is not serving.
    #[error("an order of another run")]
    OtherRun,
}

/// An order opened: what it is, where it belongs, and the run's key it opened with.
pub struct Opened {
    /// Its run.
    pub run: String,
    /// The requester the run's challenge was issued to.
    pub requester: Nonce,
    /// The run's challenge.
    pub challenge: Challenge,
    /// Its number in the run.
    pub seq: u64,
    /// The order.
    pub order: Order,
    /// The run's key.
    pub key: RunKey,
}

/// The order in `bytes`, if sealed for `host` with `shared` (its challenge, freshness and
/// number are the agent's to check).
pub fn open_order(shared: &Secret, host: &str, bytes: &[u8]) -> Result<Opened, Refusal> {
    let s: Sealed = decode_all(bytes).ok_or(Refusal::Garbage)?;
    if !valid_name(&s.run) {
        return Err(Refusal::Garbage);
    }
    let key = shared.run_key(host, &s.run, &s.challenge);
    if !key.check(
        "order",
        &[s.run.as_bytes(), &s.seq.to_le_bytes(), &s.body],
        &s.mac,
    ) {
        return Err(Refusal::WrongSeal);
    }
    let order = decode_all(&s.body).ok_or(Refusal::Garbage)?;
    Ok(Opened {
        run: s.run,
        requester: s.requester,
        challenge: s.challenge,
        seq: s.seq,
        order,
        key,
    })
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
        /// Messages of the run's trace sent before this reply (`…/trace`).
        trace_messages: u64,
    },
}

#[derive(Serialize, Deserialize)]
enum WireReply {
    Plain(String),
    Sealed { body: Vec<u8>, mac: Vec<u8> },
}

/// A refusal of something that could not be opened, as bytes (unsealed).
pub fn plain_refusal(why: &str) -> Vec<u8> {
    bincode::serde::encode_to_vec(WireReply::Plain(why.into()), config()).unwrap_or_default()
}

/// The reply to order `seq` of run `run`, sealed with the run's key.
pub fn seal_reply(key: &RunKey, run: &str, seq: u64, r: &Reply) -> Vec<u8> {
    let body = bincode::serde::encode_to_vec(r, config()).unwrap_or_default();
    let mac = key
        .tag("reply", &[run.as_bytes(), &seq.to_le_bytes(), &body])
        .to_vec();
    bincode::serde::encode_to_vec(WireReply::Sealed { body, mac }, config()).unwrap_or_default()
}

/// CPU time (user + system) this process has used so far, s (0 if unreadable).
pub fn own_cpu_seconds() -> f64 {
    crate::children::process::cpu_seconds(nix::sys::resource::UsageWho::RUSAGE_SELF).unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn start() -> Order {
        Order::Start(Start {
            scenario: "{}".into(),
            ids: vec![3, 4],
            timing: "{}".into(),
            clock_offset_ns: -5,
        })
    }

    #[test]
    fn an_order_opens_only_with_its_key_host_and_run() {
        let k = Secret::from_bytes(b"0123456789abcdef");
        let host = Challenger::new();
        let req: Nonce = [7; 16];
        let c = host.issue(&req, 1000);
        let seal = RunSeal::new(&k, "b", "r1", req, c.clone());
        let sealed = seal.order(0, &start());
        let o = open_order(&k, "b", &sealed).ok().unwrap();
        assert_eq!((o.run.as_str(), o.seq, &o.order), ("r1", 0, &start()));
        assert_eq!(host.take(&o.requester, &o.challenge, 2000), Ok(()));
        // Used once only, and only for its requester.
        assert_eq!(
            host.take(&o.requester, &o.challenge, 2000),
            Err(Refusal::Replayed)
        );
        assert_eq!(host.take(&[8; 16], &c, 2000), Err(Refusal::NotOurChallenge));
        let other = Secret::from_bytes(b"0123456789abcdeX");
        assert!(matches!(
            open_order(&other, "b", &sealed),
            Err(Refusal::WrongSeal)
        ));
        assert!(matches!(
            open_order(&k, "c", &sealed),
            Err(Refusal::WrongSeal)
        ));
        let mut flipped = sealed.clone();
        let at = flipped.len() - 40;
        flipped[at] ^= 1;
        assert!(open_order(&k, "b", &flipped).is_err());
        assert!(matches!(
            open_order(&k, "b", b"\xff\xff\xff"),
            Err(Refusal::Garbage)
        ));
        // A stale challenge, and one of another host process.
        let late = host.issue(&req, 0);
        let life = CHALLENGE_LIFE.as_millis() as u64;
        assert_eq!(
            host.take(&req, &late, life + 1),
            Err(Refusal::StaleChallenge)
        );
        assert_eq!(
            Challenger::new().take(&req, &host.issue(&req, 5), 5),
            Err(Refusal::NotOurChallenge)
        );
    }

    #[test]
    fn replies_challenges_and_clock_readings_open_only_where_sealed() {
        let k = Secret::from_bytes(b"0123456789abcdef");
        let host = Challenger::new();
        let c = host.issue(&[1; 16], 9);
        let b = seal_challenge(&k, "b", &[1; 16], &c);
        assert_eq!(open_challenge(&k, "b", &[1; 16], &b), Some(c.clone()));
        assert_eq!(open_challenge(&k, "b", &[2; 16], &b), None);
        let seal = RunSeal::new(&k, "b", "r1", [1; 16], c.clone());
        let r = Reply::Ended {
            invalid: 3,
            cpu_seconds: 1.0,
            trace_messages: 2,
        };
        let sealed = seal_reply(&seal.key, "r1", 4, &r);
        assert_eq!(seal.reply(4, &sealed), Some(r.clone()));
        assert_eq!(seal.reply(5, &sealed), None, "another order's reply");
        let other = RunSeal::new(&k, "b", "r2", [1; 16], c);
        assert_eq!(other.reply(4, &sealed), None, "another run's reply");
        assert_eq!(
            seal.reply(4, &plain_refusal("busy")),
            Some(Reply::Refused("busy".into()))
        );
        let clock = seal_clock(&k, "b", b"ping-1", 42);
        assert_eq!(open_clock(&k, "b", b"ping-1", &clock), Some(42));
        assert_eq!(open_clock(&k, "b", b"ping-2", &clock), None);
        assert_eq!(open_clock(&k, "b", b"ping-1", &0u64.to_le_bytes()), None);
        let with = k.with(Some(&Secret::from_bytes(b"another-secret-16")));
        assert_eq!(open_clock(&with, "b", b"ping-1", &clock), None);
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
