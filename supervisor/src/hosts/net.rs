//! The one Zenoh session of a process, configured for a run's hosts.
//!
//! QUIC only (TLS 1.3 inside), with mutual authentication: both sides present a
//! certificate of the keys folder's CA, so a process without one cannot open a session at
//! all, and everything of a run crosses the network encrypted. Not Zenoh's TLS-over-TCP
//! link: it shares one rustls connection between its reader and writer (zenoh#2557) and
//! dropped its link every second or so under load (see docs/hosts.md). On top, Zenoh's
//! access control admits only the expected peer by its certificate's common name
//! (`supervisor` at a host, `host-<name>` at a bridge) and, at a host, never lets a peer
//! declare a queryable, so nobody but the host answers the supervisor's queries. No
//! scouting of any kind, a bounded number of sessions and of pending links, a bounded
//! message size, and a short link lease so that a host whose link goes down is seen gone
//! within about a second.

use crate::hosts::keys::{host_identity, Credentials, SUPERVISOR};
use anyhow::{anyhow, Result};
use zenoh::Wait;

/// How long a silent link is kept, ms: a lost host is noticed within this.
pub const LEASE_MS: u64 = 1000;
/// Sessions a host agent keeps at once (a run's bridge, a second supervisor's bridge
/// being told "busy", one going away).
pub const MAX_SESSIONS: usize = 8;
/// Links past the QUIC handshake that may wait at once for their Zenoh handshake.
pub const ACCEPT_PENDING: usize = 16;
/// How long a new link may take to finish its Zenoh handshake, ms: an idle one is
/// dropped after this (Zenoh's default; shorter ones failed real handshakes on a loaded
/// 2-core machine).
pub const HANDSHAKE_MS: u64 = 10_000;
/// Largest message reassembled, bytes (a tick's frames for 2,000 robots fit).
pub const MAX_MESSAGE: usize = 64 << 20;

/// Zenoh's runtimes (RON, its `ZENOH_RUNTIME`): every one handed over to one
/// application runtime of two threads. By default Zenoh runs five (app, acceptor, tx,
/// rx, net), so a message crosses several threads on each side of the link; measured
/// here, one runtime cut the 64 B QUIC round trip from 270-382 µs to 149-218 µs p50
/// (docs/hosts.md, "Speed").
pub const RUNTIME: &str =
    "(rx: (handover: app), acc: (handover: app), tx: (handover: app), net: (handover: app), app: (worker_threads: 2))";

/// Sets [`RUNTIME`] for this process and its children unless `ZENOH_RUNTIME` is set
/// already (the user's own choice stands). Call before any thread starts: Zenoh reads it
/// once, at its first use.
pub fn use_one_runtime() {
    if std::env::var_os(RUNTIME_ENV).is_none() {
        std::env::set_var(RUNTIME_ENV, RUNTIME);
    }
}

/// The variable Zenoh reads its runtimes from.
const RUNTIME_ENV: &str = "ZENOH_RUNTIME";

/// Zenoh's error text without its source locations (` at /…/file.rs:12.`).
pub fn clean(e: impl std::fmt::Display) -> String {
    let s = e.to_string();
    let mut out = String::with_capacity(s.len());
    let mut rest = s.as_str();
    while let Some(i) = rest.find(" at /") {
        out.push_str(&rest[..i]);
        let tail = &rest[i + 5..];
        let end = tail.find(".rs:").map(|j| {
            let digits = tail[j + 4..]
                .find(|c: char| !c.is_ascii_digit())
                .unwrap_or(tail.len() - j - 4);
            j + 4 + digits
        });
        match end {
            Some(e) => rest = tail[e..].strip_prefix('.').unwrap_or(&tail[e..]),
            None => {
                out.push_str(" at /");
                rest = tail;
            }
        }
    }
    out.push_str(rest);
    out.trim_end().to_string()
}

fn set(c: &mut zenoh::Config, k: &str, v: &str) -> Result<()> {
    c.insert_json5(k, v)
        .map_err(|e| anyhow!("zenoh config {k}: {}", clean(e)))
}

fn path(p: &std::path::Path) -> Result<String> {
    Ok(serde_json::to_string(&p.display().to_string())?)
}

/// Access rules: only `peer` (a certificate's common name) may exchange anything, on the
/// project's keys only; `queryables` says whether it may declare queryables too.
fn acl(peer: &str, queryables: bool) -> Result<String> {
    let mut messages = vec![
        "put",
        "delete",
        "declare_subscriber",
        "query",
        "reply",
        "liveliness_token",
        "declare_liveliness_subscriber",
        "liveliness_query",
    ];
    if queryables {
        messages.push("declare_queryable");
    }
    Ok(serde_json::json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": [
            {"id": "run", "key_exprs": ["swarm/**"], "messages": messages,
             "flows": ["ingress", "egress"], "permission": "allow"},
            {"id": "announce", "key_exprs": ["swarm/**"], "messages": ["declare_queryable"],
             "flows": ["egress"], "permission": "allow"},
        ],
        "subjects": [{"id": "peer", "cert_common_names": [peer]}],
        "policies": [{"rules": ["run", "announce"], "subjects": ["peer"]}],
    })
    .to_string())
}

fn base(mode: &str, creds: &Credentials, peer: &str, queryables: bool) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", &format!("\"{mode}\""))?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "transport/link/tx/lease", &LEASE_MS.to_string())?;
    set(&mut c, "transport/link/tx/keep_alive", "4")?;
    set(
        &mut c,
        "transport/link/rx/max_message_size",
        &MAX_MESSAGE.to_string(),
    )?;
    set(&mut c, "transport/link/protocols", "[\"quic\"]")?;
    set(
        &mut c,
        "transport/unicast/max_sessions",
        &MAX_SESSIONS.to_string(),
    )?;
    set(
        &mut c,
        "transport/unicast/accept_pending",
        &ACCEPT_PENDING.to_string(),
    )?;
    set(
        &mut c,
        "transport/unicast/accept_timeout",
        &HANDSHAKE_MS.to_string(),
    )?;
    set(
        &mut c,
        "transport/link/tls/root_ca_certificate",
        &path(&creds.ca)?,
    )?;
    set(&mut c, "transport/link/tls/enable_mtls", "true")?;
    // The peer is checked by its certificate's name (the access rules), not by the
    // address it was reached at: hosts are named, not addressed, in their certificates.
    set(&mut c, "transport/link/tls/verify_name_on_connect", "false")?;
    set(
        &mut c,
        "transport/link/tls/close_link_on_expiration",
        "true",
    )?;
    set(&mut c, "timestamping/enabled", "false")?;
    set(&mut c, "access_control", &acl(peer, queryables)?)?;
    Ok(c)
}

/// Whether `endpoint` is `quic/ADDRESS:PORT` with a port Zenoh can listen on or reach.
pub fn check_endpoint(endpoint: &str) -> Result<(), String> {
    let ok = endpoint
        .strip_prefix("quic/")
        .and_then(|a| a.rsplit_once(':'))
        .is_some_and(|(addr, port)| !addr.is_empty() && port.parse::<u16>().is_ok_and(|p| p > 0));
    if ok {
        Ok(())
    } else {
        Err(format!(
            "{endpoint:?}: quic/ADDRESS:PORT with a port in 1..=65535, e.g. quic/10.0.0.2:7447"
        ))
    }
}

/// A host agent's session listening on `endpoint`: only the supervisor may talk to it.
pub fn listen(endpoint: &str, creds: &Credentials) -> Result<zenoh::Session> {
    let mut c = base("peer", creds, SUPERVISOR, false)?;
    set(
        &mut c,
        "transport/link/tls/listen_private_key",
        &path(&creds.key)?,
    )?;
    set(
        &mut c,
        "transport/link/tls/listen_certificate",
        &path(&creds.cert)?,
    )?;
    set(
        &mut c,
        "listen/endpoints",
        &serde_json::to_string(&[endpoint])?,
    )?;
    set(&mut c, "listen/exit_on_failure", "true")?;
    let session = zenoh::open(c).wait().map_err(|e| CannotListen {
        endpoint: endpoint.into(),
        why: clean(e),
    })?;
    Ok(session)
}

/// Why a host agent could not listen: its `--listen` names an address this machine
/// lacks or a port in use.
#[derive(Debug, thiserror::Error)]
#[error("cannot listen on {endpoint}: {why}")]
pub struct CannotListen {
    /// The endpoint.
    pub endpoint: String,
    /// What Zenoh said.
    pub why: String,
}

/// Why a host could not be reached.
#[derive(Debug, thiserror::Error)]
#[error("cannot reach host {host} at {endpoint}: {why}")]
pub struct Unreachable {
    /// The host.
    pub host: String,
    /// Its endpoint.
    pub endpoint: String,
    /// What Zenoh said.
    pub why: String,
}

/// A bridge's session to host `host` at `endpoint`: only that host may talk to it.
pub fn connect(endpoint: &str, host: &str, creds: &Credentials) -> Result<zenoh::Session> {
    let mut c = base("client", creds, &host_identity(host), true)?;
    set(
        &mut c,
        "transport/link/tls/connect_private_key",
        &path(&creds.key)?,
    )?;
    set(
        &mut c,
        "transport/link/tls/connect_certificate",
        &path(&creds.cert)?,
    )?;
    set(
        &mut c,
        "connect/endpoints",
        &serde_json::to_string(&[endpoint])?,
    )?;
    set(&mut c, "connect/timeout_ms", "10000")?;
    set(&mut c, "connect/exit_on_failure", "true")?;
    zenoh::open(c).wait().map_err(|e| {
        Unreachable {
            host: host.into(),
            endpoint: endpoint.into(),
            why: clean(e),
        }
        .into()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_errors_lose_their_source_paths() {
        let raw = "Unable to connect to any of [quic/1.2.3.4:7]. Timeout! at /root/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f/zenoh-1.10.2/src/net/runtime/orchestrator.rs:388.";
        assert_eq!(
            clean(raw),
            "Unable to connect to any of [quic/1.2.3.4:7]. Timeout!"
        );
        assert_eq!(
            clean("invalid port value at /x/lib.rs:62. then more"),
            "invalid port value then more"
        );
        assert_eq!(clean("plain"), "plain");
    }

    #[test]
    fn only_tls_endpoints_with_a_real_port_pass() {
        assert!(check_endpoint("quic/10.0.0.2:7447").is_ok());
        for bad in [
            "tcp/10.0.0.2:7447",
            "quic/10.0.0.2:99999",
            "quic/:7447",
            "quic/h:0",
            "quic/h",
        ] {
            assert!(check_endpoint(bad).is_err(), "{bad}");
        }
    }
}
