//! Robots on other machines (`[[hosts]]`, `--host`): each host's share of the fleet,
//! which ids it runs, and the checks of the host list. The scenario's
//! [`host_shares`](super::Scenario::host_shares), [`host_ids`](super::Scenario::host_ids)
//! and its validator call these with its fields.

use super::error::{clip, err, shown, ScenarioError};
use super::options::Transport;
use crate::settings::{Parsed, Shown, Value};
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::path::Path;
use std::str::FromStr;

/// A machine running some of the robots (a `supervisor host` agent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteHost {
    /// The host's name, as its agent's `--name` says.
    pub name: String,
    /// Its agent's Zenoh endpoint, `quic/ADDRESS:PORT`.
    pub endpoint: String,
    /// How many robots it runs; with neither this nor `percent`, an equal share of the
    /// fleet among the local machine and every host.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robots: Option<u32>,
    /// Or: the percentage of the fleet it runs (rounded down).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub percent: Option<f64>,
}

/// How many robots each of `hosts` runs, in order, in a fleet of `robots`.
pub(super) fn shares(hosts: &[RemoteHost], robots: u32) -> Vec<u32> {
    let even = robots / (hosts.len() as u32 + 1);
    hosts
        .iter()
        .map(|h| match (h.robots, h.percent) {
            (Some(n), _) => n,
            (None, Some(p)) if p.is_finite() => {
                (f64::from(robots) * p.clamp(0.0, 100.0) / 100.0).floor() as u32
            }
            _ => even,
        })
        .collect()
}

/// The robot ids each of `hosts` runs: the last ids of a fleet of `robots`, hosts in order.
pub(super) fn ids(hosts: &[RemoteHost], robots: u32) -> Vec<Range<u32>> {
    let shares = shares(hosts, robots);
    let mut at = robots.saturating_sub(shares.iter().sum());
    shares
        .into_iter()
        .map(|n| {
            let r = at..at.saturating_add(n).min(robots);
            at = r.end;
            r
        })
        .collect()
}

/// Checks the host list of a scenario of `robots` with `transport` and the QUIC link's
/// `keys` folder.
pub(super) fn check(
    hosts: &[RemoteHost],
    robots: u32,
    transport: Transport,
    keys: Option<&Path>,
) -> Result<(), ScenarioError> {
    if hosts.is_empty() {
        return Ok(());
    }
    if transport != Transport::Iceoryx2 {
        return Err(err(
            "hosts",
            hosts.len(),
            "none with transport inproc (remote robots are processes)",
        ));
    }
    let plain = |n: &str| {
        !n.is_empty()
            && n.len() <= 64
            && n.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
    };
    let mut names = std::collections::BTreeSet::new();
    for h in hosts {
        if !plain(&h.name) {
            return Err(err(
                "hosts.name",
                format!("{:?}", clip(&h.name, 40)),
                "1 to 64 letters, digits, '-', '_' or '.'",
            ));
        }
        if !names.insert(h.name.as_str()) {
            return Err(err("hosts.name", &h.name, "each host once"));
        }
        let port_ok = h
            .endpoint
            .strip_prefix("quic/")
            .and_then(|a| a.rsplit_once(':'))
            .is_some_and(|(addr, port)| {
                !addr.is_empty() && port.parse::<u16>().is_ok_and(|p| p > 0)
            });
        if !port_ok {
            return Err(err(
                "hosts.endpoint",
                format!("{:?}", clip(&h.endpoint, 60)),
                "quic/ADDRESS:PORT, e.g. quic/10.0.0.2:7447",
            ));
        }
        match (h.robots, h.percent) {
            (Some(_), Some(_)) => {
                return Err(err("hosts.percent", &h.name, "either robots or percent"))
            }
            (None, Some(p)) if !(p.is_finite() && p > 0.0 && p <= 100.0) => {
                return Err(err("hosts.percent", shown(&p.to_string()), "(0, 100]"))
            }
            _ => {}
        }
    }
    if keys.is_none() {
        return Err(err(
            "keys",
            "none",
            "the folder `supervisor keys init` wrote (ca.pem, supervisor.pem and .key, seal.key)",
        ));
    }
    let shares = shares(hosts, robots);
    if let Some(i) = shares.iter().position(|&n| n == 0) {
        return Err(err(
            "hosts.robots",
            format!("0 for host {}", hosts[i].name),
            "at least 1 robot per host",
        ));
    }
    let total: u64 = shares.iter().map(|&n| u64::from(n)).sum();
    if total > u64::from(robots) {
        return Err(err(
            "hosts.robots",
            format!("{total} in all"),
            format!("at most the fleet's {robots}"),
        ));
    }
    Ok(())
}

/// `NAME=quic/ADDRESS:PORT[:SHARE]` (the `--host` flag): a third colon-separated part is
/// the share, a count or a percentage.
impl FromStr for RemoteHost {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (name, endpoint) = s
            .split_once('=')
            .ok_or_else(|| format!("{s:?}: NAME=quic/ADDRESS:PORT[:SHARE]"))?;
        let mut endpoint = endpoint.to_string();
        let (mut robots, mut percent) = (None, None);
        if endpoint.matches(':').count() >= 2 {
            let (e, share) = endpoint.rsplit_once(':').unwrap_or_default();
            let share = share.to_string();
            endpoint = e.to_string();
            let bad = || format!("share {share:?}: a count or a percentage");
            match share.strip_suffix('%') {
                Some(p) => percent = Some(p.parse::<f64>().map_err(|_| bad())?),
                None => robots = Some(share.parse::<u32>().map_err(|_| bad())?),
            }
        }
        Ok(RemoteHost {
            name: name.to_string(),
            endpoint,
            robots,
            percent,
        })
    }
}

impl Shown for RemoteHost {
    fn show(&self) -> String {
        format!("{}={}", self.name, self.endpoint)
    }
}

impl Value for RemoteHost {
    fn parse(text: &str) -> Parsed<Self> {
        super::values::parsed(text)
    }
}
