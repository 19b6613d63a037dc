//! How a swarm recovered from a set of faults: counts, medians and extremes of the
//! self-heal times, connected robots and robots lost of `summary.json`'s recovery
//! entries (one run's, or all of a study value's runs').

use crate::observe::recovery::Recovery;

/// How a swarm recovered from a set of faults (one run's, or all of a value's runs').
/// Medians are the lower middle value of an even count (a tick count that happened).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RecoveryStats {
    /// Faults.
    pub faults: usize,
    /// Median self-heal time over the faults that healed, ticks.
    pub heal_median: Option<u64>,
    /// Least of those.
    pub heal_min: Option<u64>,
    /// Largest of those.
    pub heal_max: Option<u64>,
    /// Faults the swarm never healed from.
    pub never_healed: usize,
    /// Median of the fewest connected robots over the faults (that a tick followed).
    pub min_connected_median: Option<u32>,
    /// Least of those.
    pub min_connected_min: Option<u32>,
    /// Median robots lost for good.
    pub lost_median: Option<u32>,
    /// Least robots lost for good.
    pub lost_min: Option<u32>,
    /// Most robots lost for good.
    pub lost_max: Option<u32>,
}

fn lower_median<T: Copy + Ord>(mut v: Vec<T>) -> Option<T> {
    v.sort_unstable();
    v.get(v.len().checked_sub(1)? / 2).copied()
}

impl RecoveryStats {
    /// Over `faults`.
    pub fn of<'a>(faults: impl IntoIterator<Item = &'a Recovery>) -> Self {
        let fs: Vec<&Recovery> = faults.into_iter().collect();
        let heal: Vec<u64> = fs.iter().filter_map(|f| f.heal_ticks).collect();
        let lost: Vec<u32> = fs.iter().map(|f| f.lost).collect();
        Self {
            faults: fs.len(),
            heal_min: heal.iter().min().copied(),
            heal_max: heal.iter().max().copied(),
            never_healed: fs.len() - heal.len(),
            heal_median: lower_median(heal),
            min_connected_min: fs.iter().filter_map(|f| f.min_connected).min(),
            min_connected_median: lower_median(fs.iter().filter_map(|f| f.min_connected).collect()),
            lost_min: lost.iter().min().copied(),
            lost_max: lost.iter().max().copied(),
            lost_median: lower_median(lost),
        }
    }
}
