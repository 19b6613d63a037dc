//! The machine's clock as the medium's processes read it.

/// `CLOCK_MONOTONIC`, ns: the time base every process of the run shares.
pub(crate) fn monotonic_ns() -> u64 {
    use nix::time::{clock_gettime, ClockId};
    clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
    })
}
