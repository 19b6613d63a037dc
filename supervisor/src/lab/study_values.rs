//! A study's figures per value of its parameter: the runs of each value ([`groups`]), the
//! mean, minimum and maximum of a swarm metric over them ([`Point`]), the recovery from
//! their faults ([`RecoveryStats`]), and the per-value table `values.csv` / `values.md`
//! ([`ValueRecord`]).
//!
//! The values are on a numeric axis when every one is a number (ascending), else on a
//! categorical one in the order given (a loss model's text).

use super::recovery_stats::RecoveryStats;
use super::study_csv::Row;
use super::study_parameter::Parameter;
use crate::observe::output::Reason;
use crate::observe::table::{self, display, fixed};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// The runs of one value.
#[derive(Clone, Debug)]
pub struct Group<'a> {
    /// The value, as `study.csv` writes it.
    pub label: String,
    /// Where it is plotted: the number (timing fractions as percentages), or its index
    /// on a categorical axis.
    pub x: f64,
    /// Every run of it, started.
    pub runs: usize,
    /// Its completed runs, the ones its figures are over.
    pub completed: Vec<&'a Row>,
}

/// The values of `rows` in plotting order, and whether the axis is categorical.
pub fn groups<'a>(parameter: &Parameter, rows: &'a [Row]) -> (Vec<Group<'a>>, bool) {
    let mut out: Vec<Group> = Vec::new();
    for r in rows {
        let i = match out.iter().position(|g| g.label == r.value) {
            Some(i) => i,
            None => {
                out.push(Group {
                    label: r.value.clone(),
                    x: 0.0,
                    runs: 0,
                    completed: Vec::new(),
                });
                out.len() - 1
            }
        };
        out[i].runs += 1;
        if r.reason == Reason::Completed {
            out[i].completed.push(r);
        }
    }
    let numbers: Option<Vec<f64>> = out.iter().map(|g| parameter.number(&g.label)).collect();
    let categorical = numbers.is_none();
    match numbers {
        Some(xs) => {
            for (g, x) in out.iter_mut().zip(xs) {
                g.x = x;
            }
            out.sort_by(|a, b| a.x.total_cmp(&b.x));
        }
        None => {
            for (i, g) in out.iter_mut().enumerate() {
                g.x = i as f64;
            }
        }
    }
    (out, categorical)
}

/// A figure at one value: its middle (a mean, or a median), minimum and maximum.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    /// Where the value is plotted.
    pub x: f64,
    /// Mean (or median, as the figure says).
    pub mean: f64,
    /// Minimum.
    pub lo: f64,
    /// Maximum.
    pub hi: f64,
    /// Runs (or faults) it is over.
    pub runs: usize,
}

/// Per value with a completed run, the mean, minimum and maximum of `metric` over its
/// completed runs.
pub fn points(groups: &[Group], metric: impl Fn(&Row) -> f64) -> Vec<Point> {
    groups
        .iter()
        .filter(|g| !g.completed.is_empty())
        .map(|g| {
            let xs: Vec<f64> = g.completed.iter().map(|r| metric(r)).collect();
            Point {
                x: g.x,
                mean: xs.iter().sum::<f64>() / xs.len() as f64,
                lo: xs.iter().cloned().fold(f64::INFINITY, f64::min),
                hi: xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
                runs: xs.len(),
            }
        })
        .collect()
}

impl RecoveryStats {
    /// Over the faults of a value's completed runs.
    pub fn of_group(g: &Group) -> Self {
        Self::of(g.completed.iter().flat_map(|r| &r.recovery))
    }
}

/// Per value whose completed runs had a fault that healed, the median self-heal time
/// with the least and largest; and per value with a fault, the median robots lost with
/// the least and most.
pub fn recovery_points(groups: &[Group]) -> (Vec<Point>, Vec<Point>) {
    let (mut heal, mut lost) = (Vec::new(), Vec::new());
    for g in groups {
        let s = RecoveryStats::of_group(g);
        let point = |mid: Option<_>, lo: Option<_>, hi: Option<_>, n| {
            Some(Point {
                x: g.x,
                mean: mid?,
                lo: lo?,
                hi: hi?,
                runs: n,
            })
        };
        let f = |v: Option<u64>| v.map(|v| v as f64);
        let u = |v: Option<u32>| v.map(f64::from);
        heal.extend(point(
            f(s.heal_median),
            f(s.heal_min),
            f(s.heal_max),
            s.faults - s.never_healed,
        ));
        lost.extend(point(
            u(s.lost_median),
            u(s.lost_min),
            u(s.lost_max),
            s.faults,
        ));
    }
    (heal, lost)
}

/// One line of `values.csv`: one value of the study, over its completed runs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ValueRecord {
    /// The parameter.
    pub parameter: String,
    /// The value.
    pub value: String,
    /// Runs started.
    pub runs: usize,
    /// Runs completed (the figures are over these).
    pub completed: usize,
    /// Mean sub-swarms at the end.
    #[serde(serialize_with = "fixed::<3, _>")]
    pub subswarms_mean: f64,
    /// Mean connected robots at the end.
    #[serde(serialize_with = "fixed::<3, _>")]
    pub connected_mean: f64,
    /// Mean speed.
    #[serde(serialize_with = "fixed::<5, _>")]
    pub speed_mean: f64,
    /// Mean of the runs' median age of information, µs.
    #[serde(serialize_with = "display::serialize")]
    pub aoi_p50_us_mean: f64,
    /// Faults over the completed runs.
    pub faults: usize,
    /// Median self-heal time over those that healed, ticks.
    pub heal_ticks_median: Option<u64>,
    /// Longest self-heal time.
    pub heal_ticks_max: Option<u64>,
    /// Faults never healed from.
    pub never_healed: usize,
    /// Median of the fewest connected robots per fault.
    pub min_connected_median: Option<u32>,
    /// Median robots lost for good per fault.
    pub lost_median: Option<u32>,
}

/// The per-value table of `rows`.
pub fn value_records(parameter: &Parameter, rows: &[Row]) -> Vec<ValueRecord> {
    let (gs, _) = groups(parameter, rows);
    gs.iter()
        .map(|g| {
            let n = g.completed.len().max(1) as f64;
            let mean = |f: &dyn Fn(&Row) -> f64| g.completed.iter().map(|r| f(r)).sum::<f64>() / n;
            let s = RecoveryStats::of_group(g);
            ValueRecord {
                parameter: parameter.name.clone(),
                value: g.label.clone(),
                runs: g.runs,
                completed: g.completed.len(),
                subswarms_mean: mean(&|r| f64::from(r.final_subswarms)),
                connected_mean: mean(&|r| f64::from(r.final_connected)),
                speed_mean: mean(&Row::speed),
                aoi_p50_us_mean: (mean(&|r| r.aoi.0 as f64) * 10.0).round() / 10.0,
                faults: s.faults,
                heal_ticks_median: s.heal_median,
                heal_ticks_max: s.heal_max,
                never_healed: s.never_healed,
                min_connected_median: s.min_connected_median,
                lost_median: s.lost_median,
            }
        })
        .collect()
}

/// Writes `values.csv` and `values.md` (the same table in Markdown) into `dir`.
pub fn write_values(dir: &Path, parameter: &Parameter, rows: &[Row]) -> Result<()> {
    let records = value_records(parameter, rows);
    table::write(dir, super::BatchDir::VALUES_CSV, &records)?;
    let mut w = table::writer::<ValueRecord, _>(Vec::new()).context("writing values.md")?;
    for r in &records {
        w.serialize(r).context("writing values.md")?;
    }
    let text = String::from_utf8(w.into_inner().context("writing values.md")?)
        .context("writing values.md")?;
    let mut md = format!("# Study of `{}`, per value\n\n", parameter.key());
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(text.as_bytes());
    for (i, line) in r.records().enumerate() {
        let line = line.context("writing values.md")?;
        let cells: Vec<String> = line.iter().map(|c| c.replace('|', "\\|")).collect();
        let _ = writeln!(md, "| {} |", cells.join(" | "));
        if i == 0 {
            let _ = writeln!(md, "|{}", "---|".repeat(cells.len()));
        }
    }
    let tmp = dir.join(".values.md.tmp");
    std::fs::write(&tmp, md).context("writing values.md")?;
    std::fs::rename(&tmp, dir.join(super::BatchDir::VALUES_MD)).context("writing values.md")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::recovery::Recovery;

    fn fault(heal: Option<u64>, min: Option<u32>, lost: u32) -> Recovery {
        Recovery {
            kind: "kill".into(),
            cause: "chaos".into(),
            robots: vec![1],
            at: 3,
            heal_ticks: heal,
            min_connected: min,
            lost,
        }
    }

    #[test]
    fn recovery_statistics_count_the_unhealed_apart_and_take_lower_medians() {
        let fs = [
            fault(Some(4), Some(5), 0),
            fault(None, Some(2), 3),
            fault(Some(10), Some(4), 1),
            fault(Some(0), None, 0),
        ];
        let s = RecoveryStats::of(&fs);
        assert_eq!(
            s,
            RecoveryStats {
                faults: 4,
                heal_median: Some(4),
                heal_min: Some(0),
                heal_max: Some(10),
                never_healed: 1,
                min_connected_median: Some(4),
                min_connected_min: Some(2),
                lost_median: Some(0),
                lost_min: Some(0),
                lost_max: Some(3),
            }
        );
        assert_eq!(RecoveryStats::of(&[]), RecoveryStats::default());
    }

    #[test]
    fn values_are_numeric_ascending_or_categorical_in_the_order_given() {
        let row = |value: &str, reason| Row {
            value: value.into(),
            reason,
            ..Default::default()
        };
        let p = Parameter::named("asynchronous.radio_loss").unwrap();
        let rows = [
            row("0.5", Reason::Completed),
            row("0", Reason::Completed),
            row("0.5", Reason::Error),
        ];
        let (g, cat) = groups(&p, &rows);
        assert!(!cat);
        assert_eq!(
            g.iter()
                .map(|g| (g.x, g.runs, g.completed.len()))
                .collect::<Vec<_>>(),
            [(0.0, 1, 1), (0.5, 2, 1)]
        );
        let rows = [
            row("ge:0.1,0.3,0,1", Reason::Completed),
            row("0", Reason::Completed),
        ];
        let (g, cat) = groups(&p, &rows);
        assert!(cat);
        assert_eq!(
            g.iter()
                .map(|g| (g.label.as_str(), g.x))
                .collect::<Vec<_>>(),
            [("ge:0.1,0.3,0,1", 0.0), ("0", 1.0)]
        );
    }
}
