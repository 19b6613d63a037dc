//! **hosts** — robots on other machines, over Eclipse Zenoh: the host agent each extra
//! machine runs ([`agent`], `supervisor host`), the bridge that stands in for one host's
//! robots on the medium's machine ([`bridge`]), what travels between them and how it is
//! sealed and checked ([`protocol`]), the one Zenoh session of a process ([`net`]) and a
//! host's clock offset ([`clock`]). Inside a machine iceoryx2 and the doorbell stay the
//! transport; the medium never knows which robots are remote.
//!
//! May use: `observe`, `scenario`, `usage`.

pub mod agent;
pub mod bridge;
pub mod clock;
pub mod net;
pub mod protocol;
pub mod remote;
