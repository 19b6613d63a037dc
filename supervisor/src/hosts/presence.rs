//! Whether the peer's liveliness token is there, with a grace for a link that drops and
//! comes back at once.
//!
//! When a link drops and Zenoh reconnects, the session declares its tokens again, but the
//! peer first sees them deleted. Zenoh 1.10's TLS link did so every second or so under
//! load (a write racing its reader; the reason the hosts moved to QUIC); a real network
//! blips too. So a token that is gone for longer than [`GRACE`] is a lost peer, and one
//! that comes back within it is a link that dropped (counted, and said once).

use crate::hosts::net::{clean, LEASE_MS};
use anyhow::{anyhow, Result};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::sample::SampleKind;
use zenoh::Wait;

/// How long a token may be gone before its peer counts as lost: two leases, so that a
/// peer whose link is down for good is still seen lost within three.
pub const GRACE: Duration = Duration::from_millis(2 * LEASE_MS);

/// The presence of one peer's token.
#[derive(Debug)]
pub struct Presence {
    epoch: Instant,
    /// Nanoseconds after `epoch` at which the token went, plus one; 0 while it is there.
    gone_since: AtomicU64,
    /// Times the token went and came back within the grace.
    drops: AtomicU64,
}

impl Presence {
    /// A peer whose token is there.
    pub fn new() -> Arc<Self> {
        Arc::new(Self {
            epoch: Instant::now(),
            gone_since: AtomicU64::new(0),
            drops: AtomicU64::new(0),
        })
    }

    /// What the liveliness subscriber saw.
    pub fn observe(&self, kind: SampleKind) {
        match kind {
            SampleKind::Delete => {
                let at = self.epoch.elapsed().as_nanos() as u64 + 1;
                let _ =
                    self.gone_since
                        .compare_exchange(0, at, Ordering::Relaxed, Ordering::Relaxed);
            }
            SampleKind::Put => {
                if self.gone_since.swap(0, Ordering::Relaxed) != 0 {
                    self.drops.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }

    /// Whether the token has been gone for longer than the grace.
    pub fn lost(&self) -> bool {
        match self.gone_since.load(Ordering::Relaxed) {
            0 => false,
            at => self.epoch.elapsed().as_nanos() as u64 + 1 - at > GRACE.as_nanos() as u64,
        }
    }

    /// Times the link dropped and came back within the grace.
    pub fn drops(&self) -> u64 {
        self.drops.load(Ordering::Relaxed)
    }

    /// Watches the token at `key` on `session` (`history`: also one declared before).
    pub fn watch(
        session: &zenoh::Session,
        key: String,
        history: bool,
    ) -> Result<(Arc<Self>, zenoh::pubsub::Subscriber<()>)> {
        let presence = Self::new();
        let seen = Arc::clone(&presence);
        let sub = session
            .liveliness()
            .declare_subscriber(key)
            .history(history)
            .callback(move |s| seen.observe(s.kind()))
            .wait()
            .map_err(|e| anyhow!("{}", clean(e)))?;
        Ok((presence, sub))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_back_within_the_grace_is_a_drop_and_one_gone_longer_is_lost() {
        let p = Presence::new();
        assert!(!p.lost());
        p.observe(SampleKind::Delete);
        assert!(!p.lost(), "lost at once");
        p.observe(SampleKind::Put);
        assert_eq!(p.drops(), 1);
        p.observe(SampleKind::Delete);
        let start = Instant::now();
        while !p.lost() {
            assert!(start.elapsed() < GRACE * 10, "never lost");
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(start.elapsed() >= GRACE - Duration::from_millis(5));
        assert_eq!(p.drops(), 1);
    }
}
