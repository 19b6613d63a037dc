//! What the supervisor tells its bridge (one JSON line on stdin), apart from the bridge
//! so that its relay loops can hold it without naming the bridge.

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// What the supervisor tells its bridge to one host.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BridgeInput {
    /// The medium's iceoryx2 prefix.
    pub prefix: String,
    /// The run id (a Zenoh key segment).
    pub run: String,
    /// The host's name.
    pub host: String,
    /// Its Zenoh endpoint.
    pub endpoint: String,
    /// The keys folder.
    pub keys: PathBuf,
    /// An extra secret on orders.
    pub secret_file: Option<PathBuf>,
    /// Where robot tracebacks go (the run's `logs/`).
    pub log_dir: Option<PathBuf>,
    /// The resolved scenario, JSON.
    pub scenario: String,
    /// Fleet size.
    pub robots: u32,
    /// The robots on that host.
    pub ids: Vec<u32>,
    /// The run's trace folder, when the run is traced.
    pub trace_dir: Option<PathBuf>,
    /// Bytes each trace file may hold.
    pub trace_cap: u64,
    /// The host's robots that are traced.
    pub traced: Vec<u32>,
}

impl BridgeInput {
    /// Where the bridge's relay loop `what` (`frames`, `actions`) writes its marks.
    pub fn relay_trace(&self, what: &str) -> Option<shared::timeline::TraceOut> {
        Some(shared::timeline::TraceOut {
            path: self
                .trace_dir
                .as_ref()?
                .join(crate::observe::timeline::relay_file(
                    "bridge", &self.host, what,
                )),
            cap: self.trace_cap,
        })
    }
}
