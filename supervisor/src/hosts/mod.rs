//! **hosts** — robots on other machines, over Eclipse Zenoh on QUIC (TLS 1.3 inside): the credentials
//! (`supervisor keys init`, [`keys`]), the host agent each extra machine runs ([`agent`],
//! `supervisor host`), the bridge that stands in for one host's robots on the medium's
//! machine ([`bridge`]), how orders, replies and clock readings are sealed ([`protocol`]),
//! the per-run messages, one a tick each way ([`batch`]), the one Zenoh session of a
//! process ([`net`]), a peer's presence through a dropping link ([`presence`]), a host's clock offset ([`clock`]), a traced run's marks from a host ([`trace`]) and the supervisor's handle on a
//! host ([`remote`]). Inside a machine iceoryx2 and the doorbell stay the transport; the
//! medium never knows which robots are remote.
//!
//! May use: `children`, `observe`, `scenario`, `usage`.

pub mod agent;
pub mod batch;
pub mod bridge;
pub mod clock;
pub mod keys;
pub mod net;
pub mod presence;
pub mod protocol;
pub mod remote;
pub mod trace;
