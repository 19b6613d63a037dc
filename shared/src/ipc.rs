//! iceoryx2 settings and service names for one isolated run.
//!
//! Every run has its own `prefix` (see [`run_prefix`]), so two runs never see each other's
//! files. The config is built in code so no process looks for a config file, and automatic
//! dead-node cleanup is off: the medium cleans up from one place (it would otherwise make
//! fleet start-up O(N²)).

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, SemanticString};
use std::time::Duration;

/// All run prefixes start with this, so stale runs can be found and swept.
pub const PREFIX_STEM: &str = "swarm_";

/// The prefix of a run started by process `pid` with a random `nonce`:
/// `swarm_<pid>_<nonce>_`. The pid lets a later run tell whether the owner is still alive.
pub fn run_prefix(pid: u32, nonce: u32) -> String {
    format!("{PREFIX_STEM}{pid}_{nonce:08x}_")
}

/// The owner pid encoded in a run prefix or in a file name starting with one.
pub fn prefix_owner(name: &str) -> Option<u32> {
    let rest = name.strip_prefix(PREFIX_STEM)?;
    rest.split('_').next()?.parse().ok()
}

/// iceoryx2's root path (service and node records, event sockets): on tmpfs, because on
/// a disk every record is written with `fsync` (about 12 per robot; at 100 robots 2.6 s
/// of a 5 s start-up in `/tmp/iceoryx2` on ext4).
pub const ROOT_PATH: &str = "/dev/shm/iceoryx2-swarm/";

/// Builds the iceoryx2 config of a run.
pub fn config(prefix: &str) -> Result<Config, String> {
    let mut c = Config::default();
    let root = iceoryx2::prelude::Path::new(ROOT_PATH.as_bytes())
        .map_err(|e| format!("invalid iceoryx2 root path {ROOT_PATH:?}: {e:?}"))?;
    c.global.set_root_path(&root);
    c.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| format!("invalid iceoryx2 prefix {prefix:?}: {e:?}"))?;
    c.global.node.cleanup_dead_nodes_on_creation = false;
    c.global.node.cleanup_dead_nodes_on_destruction = false;
    c.global.service.cleanup_dead_nodes_on_open = false;
    c.global.creation_timeout = Duration::from_secs(5);
    // Every subscriber allocates (and touches) room for this many connections of
    // publishers that left with samples unread: 128 by default, 460 KiB per subscriber
    // (measured: one anonymous mapping of 471,040 bytes per robot in the medium and in each
    // robot). Our services have one publisher each, which leaves only when its process
    // ends; two (the borrowed samples' bound, below which iceoryx2 warns) are plenty.
    c.defaults
        .publish_subscribe
        .subscriber_expired_connection_buffer =
        c.defaults.publish_subscribe.subscriber_max_borrowed_samples;
    Ok(c)
}

static TERMINATION: std::sync::OnceLock<std::sync::Arc<std::sync::atomic::AtomicBool>> =
    std::sync::OnceLock::new();

/// From now on SIGTERM, SIGINT and SIGHUP only set a flag the loops read at their next
/// bounded wait ([`termination_requested`]), so they can end in order. A plain load per
/// loop: iceoryx2's own signal flag takes a mutex on every read. SIGHUP too: the kernel
/// sends it (and SIGCONT) to a stopped process whose group its parent's death orphans,
/// and a medium that died of it would leave the run's files.
pub fn catch_termination() {
    TERMINATION.get_or_init(|| {
        let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        for sig in [
            signal_hook::consts::SIGTERM,
            signal_hook::consts::SIGINT,
            signal_hook::consts::SIGHUP,
        ] {
            if let Err(e) = signal_hook::flag::register(sig, std::sync::Arc::clone(&flag)) {
                eprintln!("cannot catch signal {sig}: {e}");
            }
        }
        flag
    });
}

/// Whether SIGTERM, SIGINT or SIGHUP arrived since [`catch_termination`].
pub fn termination_requested() -> bool {
    TERMINATION
        .get()
        .is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed))
}

/// Service name of robot `id`'s frames in its life `life` (pub-sub; wake-ups go through
/// the doorbell; lives: [`crate::lives`]).
pub fn frame_service(id: u32, life: u32) -> String {
    format!("frame/{id}/{life}")
}

/// Service name of robot `id`'s actions in its life `life` (pub-sub; wake-ups go through
/// the doorbell).
pub fn action_service(id: u32, life: u32) -> String {
    format!("action/{id}/{life}")
}

/// Service name of the truth snapshots (pub-sub and its paired event).
pub const SNAPSHOT_SERVICE: &str = "snapshot";
/// Service name of the supervisor's acknowledgements of snapshots (flow control).
pub const ACK_SERVICE: &str = "snapshot-ack";

/// Node name of robot `id`.
pub fn robot_node_name(id: u32) -> String {
    format!("robot-{id}")
}

/// Node name of the medium.
pub const MEDIUM_NODE: &str = "radio-medium";
/// Node name of the supervisor.
pub const SUPERVISOR_NODE: &str = "supervisor";

/// The iceoryx2 service type every process of a run uses.
pub type Service = iceoryx2::service::ipc::Service;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_owner_pid_is_recovered_from_a_prefix_and_from_a_file_name() {
        let p = run_prefix(4242, 0xabc);
        assert_eq!(prefix_owner(&p), Some(4242));
        assert_eq!(prefix_owner(&format!("{p}frame_3.dynamic")), Some(4242));
        assert_eq!(prefix_owner("iox2_x"), None);
        assert!(config(&p).is_ok());
    }
}
