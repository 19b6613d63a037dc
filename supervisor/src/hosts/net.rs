//! The one Zenoh session of a process, configured for a run's hosts.
//!
//! No scouting of any kind (a host agent answers only who connects to it on purpose),
//! TCP only, and a short link lease so that a host whose link goes down is seen gone
//! within about a second rather than Zenoh's default ten.

use anyhow::{anyhow, Result};
use zenoh::Wait;

/// How long a silent link is kept, ms: a lost host is noticed within this.
pub const LEASE_MS: u64 = 1000;

fn base(mode: &str) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v)
            .map_err(|e| anyhow!("zenoh config {k}: {e}"))
    };
    set(&mut c, "mode", &format!("\"{mode}\""))?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "transport/link/tx/lease", &LEASE_MS.to_string())?;
    set(&mut c, "transport/link/tx/keep_alive", "4")?;
    set(&mut c, "timestamping/enabled", "false")?;
    Ok(c)
}

/// A session listening on `endpoint` (a host agent).
pub fn listen(endpoint: &str) -> Result<zenoh::Session> {
    let mut c = base("peer")?;
    c.insert_json5("listen/endpoints", &serde_json::to_string(&[endpoint])?)
        .map_err(|e| anyhow!("--listen {endpoint}: {e}"))?;
    c.insert_json5("listen/exit_on_failure", "true")
        .map_err(|e| anyhow!("zenoh config: {e}"))?;
    zenoh::open(c)
        .wait()
        .map_err(|e| anyhow!("cannot listen on {endpoint}: {e}"))
}

/// A session connected to `endpoint` (the supervisor's bridge to one host); fails when
/// the host cannot be reached.
pub fn connect(endpoint: &str) -> Result<zenoh::Session> {
    let mut c = base("client")?;
    c.insert_json5("connect/endpoints", &serde_json::to_string(&[endpoint])?)
        .map_err(|e| anyhow!("host endpoint {endpoint}: {e}"))?;
    c.insert_json5("connect/timeout_ms", "5000")
        .map_err(|e| anyhow!("zenoh config: {e}"))?;
    c.insert_json5("connect/exit_on_failure", "true")
        .map_err(|e| anyhow!("zenoh config: {e}"))?;
    zenoh::open(c)
        .wait()
        .map_err(|e| anyhow!("cannot reach the host at {endpoint}: {e}"))
}
