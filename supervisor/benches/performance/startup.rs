//! Part 2: fleet start-up over iceoryx2, medium spawn → first snapshot with every robot
//! registered (`startup_seconds` of the part-1 runs' summaries), beside the start-up of
//! the part-4 event floor (creating the services, starting the processes, every hello).

use super::report::{max, median, Report, Targets};
use super::system::no_valid_run;
use std::fmt::Write as _;

impl Report {
    /// The median start-up of the iceoryx2 runs of `n` robots.
    pub fn startup(&self, n: u32) -> Option<f64> {
        self.median_of(n, |r| &r.iox, |x| x.startup)
    }
}

/// Table 2 (printed with part 1's, whose runs it reads).
pub fn table(report: &Report, o: &mut String) {
    let _ = writeln!(
        o,
        "\n## 2. Fleet start-up over iceoryx2 (medium spawn → first snapshot, s)\n"
    );
    let _ = writeln!(
        o,
        "| N | median | min | max | floor start-up (part 4: create services, start processes, every hello) |"
    );
    let _ = writeln!(o, "|---:|---:|---:|---:|---:|");
    for (n, r) in &report.system {
        if r.iox.is_empty() {
            continue;
        }
        let v: Vec<f64> = r.iox.iter().map(|x| x.startup).collect();
        let fl = report
            .floor
            .iter()
            .find(|f| f.n == *n)
            .map_or("—".into(), |f| format!("{:.3}", f.startup_s));
        let _ = writeln!(
            o,
            "| {n} | {:.3} | {:.3} | {:.3} | {fl} |",
            median(&v),
            v.iter().copied().fold(f64::INFINITY, f64::min),
            max(&v)
        );
    }
    let _ = writeln!(o);
}

pub fn targets(report: &Report, t: &mut Targets) {
    let tried_iox_1k = report.tried_iox_1k();
    let s1k = report.startup(1000);
    t.row(
        "1,000 robots up and registered ≤ 5 s",
        s1k.map(|v| format!("{v:.2} s"))
            .or_else(|| no_valid_run(tried_iox_1k)),
        s1k.map(|v| v <= 5.0).or(tried_iox_1k.then_some(false)),
    );
}
