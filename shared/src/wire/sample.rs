//! What every message family shares: the neighbour capacity, the robot's state code, and
//! why a sample read from shared memory is dropped ([`InvalidSample`], with the checks
//! each family's `validate` runs).

/// How many neighbours one frame (and one broadcast) can carry. A robot with more
/// neighbours in range gets the nearest ones; the medium counts the truncations.
pub const MAX_NEIGHBOURS: usize = 32;

/// A robot's behavioural state, as reported in its action and recorded in the truth.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum RobotState {
    /// Moving forward, connected.
    Forward = 0,
    /// Lost connection; turned back toward the swarm.
    Coherence = 1,
    /// Collision avoidance fired this tick.
    Avoidance = 2,
    /// Adopted a bridge robot's heading (Follow signal).
    BridgeAvoidance = 3,
}

impl RobotState {
    /// Decodes a wire byte.
    pub fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => Self::Forward,
            1 => Self::Coherence,
            2 => Self::Avoidance,
            3 => Self::BridgeAvoidance,
            _ => return None,
        })
    }

    /// The short name used in CSV files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Forward => "forward",
            Self::Coherence => "coherence",
            Self::Avoidance => "avoidance",
            Self::BridgeAvoidance => "bridge",
        }
    }
}

/// Why a sample read from shared memory was dropped.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum InvalidSample {
    /// A field that must be a finite number was NaN or infinite.
    #[error("field `{0}` is not a finite number")]
    NotFinite(&'static str),
    /// A robot id outside the fleet.
    #[error("field `{field}` holds robot id {id}, outside 0..{robots}")]
    IdOutOfRange {
        /// The offending field.
        field: &'static str,
        /// The id found.
        id: u32,
        /// The fleet size.
        robots: u32,
    },
    /// The sample speaks for a robot other than the one bound to this service.
    #[error("sample claims robot {claimed} on the service of robot {bound}")]
    WrongSender {
        /// The id in the sample.
        claimed: u32,
        /// The robot this service belongs to.
        bound: u32,
    },
    /// A count larger than the fixed capacity.
    #[error("field `{field}` is {count}, over the capacity {capacity}")]
    OverCapacity {
        /// The offending count.
        field: &'static str,
        /// The count found.
        count: u32,
        /// The capacity.
        capacity: usize,
    },
    /// A tick other than the expected one.
    #[error("tick {got}, expected {expected}")]
    WrongTick {
        /// The tick found.
        got: u64,
        /// The tick expected.
        expected: u64,
    },
    /// A finite number outside its documented range.
    #[error("field `{0}` is outside its range")]
    OutOfRange(&'static str),
    /// A Follow chain that cannot exist: hops 0 for a root other than the sender, a
    /// root equal to the sender with hops, or more hops than robots.
    #[error("broadcast chain root {root} with {hops} hops is impossible")]
    BadChain {
        /// The root found.
        root: u32,
        /// The hop count found.
        hops: u32,
    },
    /// An enum byte with no meaning.
    #[error("field `{field}` has unknown code {code}")]
    UnknownCode {
        /// The offending field.
        field: &'static str,
        /// The code found.
        code: u8,
    },
}

pub(crate) fn check_finite(v: f64, field: &'static str) -> Result<(), InvalidSample> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(InvalidSample::NotFinite(field))
    }
}

pub(crate) fn check_id(id: u32, robots: u32, field: &'static str) -> Result<(), InvalidSample> {
    if id < robots {
        Ok(())
    } else {
        Err(InvalidSample::IdOutOfRange { field, id, robots })
    }
}

pub(crate) fn check_count(count: u32, field: &'static str) -> Result<(), InvalidSample> {
    if (count as usize) <= MAX_NEIGHBOURS {
        Ok(())
    } else {
        Err(InvalidSample::OverCapacity {
            field,
            count,
            capacity: MAX_NEIGHBOURS,
        })
    }
}
