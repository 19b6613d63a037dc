//! A host's clock offset from request/response pairs (the minimum-RTT rule).
//!
//! A ping leaves at `t0` on our clock, the host reads its clock `th` when it answers, and
//! the answer is back at `t1`. If the two legs took equally long, the host's clock minus
//! ours is `th − (t0 + t1) / 2`; whatever the legs took, the true offset lies within
//! `± (t1 − t0) / 2` of that. The pair with the smallest round trip gives the tightest
//! bound, so it is the one used; its half round trip is the stated uncertainty.

use serde::Serialize;

/// An estimated clock offset.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Offset {
    /// The host's clock minus ours, ns.
    pub offset_ns: i64,
    /// The true offset is within ± this, ns (half the smallest round trip).
    pub uncertainty_ns: u64,
    /// Round trips measured.
    pub samples: u32,
}

/// The estimate from `(t0, th, t1)` triples; `None` without a usable one (a pair whose
/// answer came back before it left is dropped).
pub fn estimate(pairs: &[(u64, u64, u64)]) -> Option<Offset> {
    let usable = pairs.iter().filter(|(t0, _, t1)| t1 >= t0);
    let (t0, th, t1) = usable.clone().min_by_key(|(t0, _, t1)| t1 - t0)?;
    let mid = (i128::from(*t0) + i128::from(*t1)) / 2;
    Some(Offset {
        offset_ns: (i128::from(*th) - mid).clamp(i64::MIN.into(), i64::MAX.into()) as i64,
        uncertainty_ns: (t1 - t0).div_ceil(2),
        samples: usable.count() as u32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_smallest_round_trip_decides_and_bounds_the_offset() {
        // Host 1 s ahead; the second pair is symmetric and fastest.
        let off = 1_000_000_000u64;
        let pairs = [
            (100, 100 + off + 900, 1100),
            (2000, 2000 + off + 50, 2100),
            (5000, 5000 + off + 10, 9000),
        ];
        let e = estimate(&pairs).unwrap();
        assert_eq!(e.offset_ns, 1_000_000_000);
        assert_eq!(e.uncertainty_ns, 50);
        assert_eq!(e.samples, 3);
    }

    #[test]
    fn a_host_behind_gives_a_negative_offset_and_nonsense_pairs_are_dropped() {
        let e = estimate(&[(10_000, 4_000, 10_020), (50, 0, 10)]).unwrap();
        assert_eq!(e.offset_ns, -6_010);
        assert_eq!(e.samples, 1);
        assert_eq!(estimate(&[]), None);
    }
}
