//! Part 2: fleet start-up over iceoryx2, medium spawn → first snapshot with every robot
//! registered (`startup_seconds` of the part-1 runs' summaries), beside the start-up of
//! the part-4 event floor (creating the services, starting the processes, every hello).

use super::report::{max, median, no_valid_run, Figures, Targets};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Table 2 (printed with part 1's, whose runs it reads): the start-up of each iceoryx2
/// run, s, per fleet size.
pub fn table(startups: &BTreeMap<u32, Vec<f64>>, figures: &Figures, o: &mut String) {
    let _ = writeln!(
        o,
        "\n## 2. Fleet start-up over iceoryx2 (medium spawn → first snapshot, s)\n"
    );
    let _ = writeln!(
        o,
        "| N | median | min | max | floor start-up (part 4: create services, start processes, every hello) |"
    );
    let _ = writeln!(o, "|---:|---:|---:|---:|---:|");
    for (n, v) in startups {
        let fl = figures
            .floor_startup_s
            .get(n)
            .map_or("—".into(), |s| format!("{s:.3}"));
        let _ = writeln!(
            o,
            "| {n} | {:.3} | {:.3} | {:.3} | {fl} |",
            median(v),
            v.iter().copied().fold(f64::INFINITY, f64::min),
            max(v)
        );
    }
    let _ = writeln!(o);
}

/// `median_1k`: the median start-up at 1,000 robots; `tried_iox_1k`: such runs were
/// tried and none was valid.
pub fn targets(median_1k: Option<f64>, tried_iox_1k: bool, t: &mut Targets) {
    t.row(
        "1,000 robots up and registered ≤ 5 s",
        median_1k
            .map(|v| format!("{v:.2} s"))
            .or_else(|| no_valid_run(tried_iox_1k)),
        median_1k
            .map(|v| v <= 5.0)
            .or(tried_iox_1k.then_some(false)),
    );
}
