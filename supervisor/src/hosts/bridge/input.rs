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
}
