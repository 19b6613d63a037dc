//! `supervisor plot DIR`: the thesis's figures (Figs 13-22) from a sweep folder, without
//! rerunning anything. It reads `DIR/sweep.csv` and each completed run's `metrics.csv`
//! and writes SVG and PNG files into `DIR/plots/`.
//!
//! The runs are grouped by (algorithm, swarm size, noise, collision avoidance); in each
//! group there is one line per α (per β for beta) and four figures:
//!
//! | file | shows | thesis |
//! |---|---|---|
//! | `connected_<group>` | connected robots vs time | Figs 13, 16 |
//! | `subswarms_<group>` | sub-swarms (1-connected swarms) vs time | Figs 14, 17 |
//! | `dual_<group>` | connected (solid, left axis) and sub-swarms (dashed, right axis) | Figs 15, 18, 19, 20 |
//! | `distance_<group>` | distance travelled (centroid displacement) vs time | Figs 21, 22 |
//!
//! `<group>` is `<algorithm>_n<size>_ca-<on|off>_noise-<model>` (e.g.
//! `dual_improved_n20_ca-on_noise-thesis25.svg`), so figures of sweeps run with other
//! switches are told apart by name. Each line is the mean, tick by tick, over the group's
//! completed runs with that parameter (all placements and repetitions); the shaded band
//! around it spans their minimum to maximum. When the runs have different lengths only
//! the ticks all of them recorded are drawn. Runs longer than 1000 ticks are drawn with
//! one point per window of `⌈ticks / 1000⌉` ticks: the window's mean of the means, and its
//! lowest minimum and highest maximum, so the band still covers every run.
//!
//! Text is drawn with DejaVu Sans (`supervisor/assets/`, Bitstream Vera licence), built
//! into the binary, so no system font library is needed. Drawing is deterministic: the
//! same folder gives byte-identical files.

use super::sweep_csv::{read_sweep_csv, Row};
use super::BatchDir;
pub(crate) use crate::observe::font::{register_font, FONT};
use crate::observe::output::Reason;
use crate::observe::run_dir::RunDir;
use crate::observe::table::read_progress;
use crate::usage::UsageError;
use anyhow::{anyhow, Context, Result};
use clap::Args;
use plotters::chart::MeshStyle;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `supervisor plot` flags.
#[derive(Args, Debug)]
pub struct PlotArgs {
    /// A sweep's results folder (the one holding sweep.csv); plots go to DIR/plots/.
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
}

/// Redraws plots; returns the exit code.
pub fn main(args: &PlotArgs) -> anyhow::Result<u8> {
    if !args.dir.join(BatchDir::SWEEP_CSV).is_file() {
        return Err(UsageError(format!(
            "DIR {}: no sweep.csv there (give the folder a `supervisor sweep` wrote)",
            args.dir.display()
        ))
        .into());
    }
    // A sweep.csv that does not read is the caller's file: exit 2, naming it.
    let rows = read_sweep(&args.dir).map_err(|e| UsageError(format!("{e:#}")))?;
    let files = draw_rows(&args.dir, &rows)?;
    say!(
        "{} plot files in {}",
        files.len(),
        args.dir.join(BatchDir::PLOTS).display()
    );
    Ok(0)
}

const WIDTH: u32 = 1100;
const HEIGHT: u32 = 640;
const LEGEND_WIDTH: u32 = 210;
const MAX_POINTS: usize = 1000;
/// The runs `dir/sweep.csv` lists.
fn read_sweep(dir: &Path) -> Result<Vec<Row>> {
    read_sweep_csv(&dir.join(BatchDir::SWEEP_CSV), false)
}

/// Mean, minimum and maximum over runs, tick by tick (possibly windowed).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Band {
    /// Tick of each point.
    pub ticks: Vec<f64>,
    /// Mean over runs.
    pub mean: Vec<f64>,
    /// Minimum over runs.
    pub lo: Vec<f64>,
    /// Maximum over runs.
    pub hi: Vec<f64>,
}

/// Aggregates equal-indexed samples of several runs (`runs[r][i]` is run `r` at tick
/// `ticks[i]`) over the ticks all runs have, then windows to at most `max_points`.
pub fn band(ticks: &[u64], runs: &[Vec<f64>], max_points: usize) -> Band {
    let len = runs
        .iter()
        .map(Vec::len)
        .min()
        .unwrap_or(0)
        .min(ticks.len());
    let mut b = Band::default();
    if len == 0 {
        return b;
    }
    let n = runs.len() as f64;
    let window = len.div_ceil(max_points.max(1));
    let mut i = 0;
    while i < len {
        let end = (i + window).min(len);
        let (mut sum, mut lo, mut hi) = (0.0, f64::INFINITY, f64::NEG_INFINITY);
        for t in i..end {
            for r in runs {
                sum += r[t];
                lo = lo.min(r[t]);
                hi = hi.max(r[t]);
            }
        }
        b.ticks.push(ticks[i] as f64);
        b.mean.push(sum / (n * (end - i) as f64));
        b.lo.push(lo);
        b.hi.push(hi);
        i = end;
    }
    b
}

struct Line {
    label: String,
    color: RGBColor,
    band: Band,
    runs: usize,
}

struct Axis {
    label: String,
    max: f64,
    lines: Vec<Line>,
}

struct Spec {
    title: String,
    subtitle: String,
    x_max: f64,
    left: Axis,
    right: Option<Axis>,
}

const PALETTE: [(u8, u8, u8); 15] = [
    (0x1f, 0x77, 0xb4),
    (0xff, 0x7f, 0x0e),
    (0x2c, 0xa0, 0x2c),
    (0xd6, 0x27, 0x28),
    (0x94, 0x67, 0xbd),
    (0x8c, 0x56, 0x4b),
    (0xe3, 0x77, 0xc2),
    (0x7f, 0x7f, 0x7f),
    (0xbc, 0xbd, 0x22),
    (0x17, 0xbe, 0xcf),
    (0x39, 0x3b, 0x79),
    (0x63, 0x79, 0x39),
    (0x8c, 0x6d, 0x31),
    (0x84, 0x3c, 0x39),
    (0x7b, 0x41, 0x73),
];

fn color(i: usize) -> RGBColor {
    let (r, g, b) = PALETTE[i % PALETTE.len()];
    RGBColor(r, g, b)
}

fn label_number(v: &f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        format!("{}", v.round() as i64)
    } else {
        format!("{v:.1}")
    }
}

fn render<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, spec: &Spec) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let (_, rest) = draw_header(root, &spec.title, &spec.subtitle)?;
    let (plot, legend) = rest.split_horizontally(WIDTH - LEGEND_WIDTH);
    let right_area = if spec.right.is_some() { 60 } else { 10 };
    let mut chart = ChartBuilder::on(&plot)
        .margin(10)
        .x_label_area_size(50)
        .y_label_area_size(65)
        .right_y_label_area_size(right_area)
        .build_cartesian_2d(0f64..spec.x_max.max(1.0), 0f64..spec.left.max.max(1.0))
        .map_err(e)?
        .set_secondary_coord(
            0f64..spec.x_max.max(1.0),
            0f64..spec.right.as_ref().map_or(1.0, |a| a.max.max(1.0)),
        );
    house_grid(
        chart
            .configure_mesh()
            .x_desc("time (ticks)")
            .y_desc(spec.left.label.as_str()),
    )
    .draw()
    .map_err(e)?;
    if let Some(r) = &spec.right {
        chart
            .configure_secondary_axes()
            .y_desc(r.label.as_str())
            .y_label_formatter(&label_number)
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .draw()
            .map_err(e)?;
    }
    // Many overlapping bands add up: the more lines, the lighter each band.
    let lines = spec.left.lines.len() + spec.right.as_ref().map_or(0, |r| r.lines.len());
    let opacity = (0.3 / lines.max(1) as f64).clamp(0.04, 0.15);
    let polygon = |l: &Line| {
        let b = &l.band;
        let pts: Vec<(f64, f64)> = b
            .ticks
            .iter()
            .zip(&b.hi)
            .map(|(&t, &v)| (t, v))
            .chain(b.ticks.iter().zip(&b.lo).rev().map(|(&t, &v)| (t, v)))
            .collect();
        Polygon::new(pts, l.color.mix(opacity).filled())
    };
    let points = |l: &Line| -> Vec<(f64, f64)> {
        l.band
            .ticks
            .iter()
            .cloned()
            .zip(l.band.mean.iter().cloned())
            .collect()
    };
    // Bands first, so that no band hides a line.
    for l in spec.left.lines.iter().filter(|l| l.runs > 1) {
        chart.draw_series(std::iter::once(polygon(l))).map_err(e)?;
    }
    if let Some(r) = &spec.right {
        for l in r.lines.iter().filter(|l| l.runs > 1) {
            chart
                .draw_secondary_series(std::iter::once(polygon(l)))
                .map_err(e)?;
        }
    }
    for l in &spec.left.lines {
        chart
            .draw_series(LineSeries::new(points(l), l.color.stroke_width(2)))
            .map_err(e)?;
    }
    if let Some(r) = &spec.right {
        for l in &r.lines {
            chart
                .draw_secondary_series(DashedLineSeries::new(
                    points(l),
                    7,
                    5,
                    l.color.stroke_width(2),
                ))
                .map_err(e)?;
        }
    }
    // The legend, beside the chart.
    let text = (FONT, 14)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let mut y = 24;
    legend
        .draw_text(
            "legend",
            &(FONT, 15).into_font().color(&BLACK),
            (10, y - 18),
        )
        .map_err(e)?;
    for l in &spec.left.lines {
        legend
            .draw(&PathElement::new(
                vec![(10, y), (44, y)],
                l.color.stroke_width(3),
            ))
            .map_err(e)?;
        legend.draw_text(&l.label, &text, (52, y)).map_err(e)?;
        y += 22;
    }
    y += 10;
    let grey = RGBColor(60, 60, 60);
    if let Some(r) = &spec.right {
        legend
            .draw(&PathElement::new(
                vec![(10, y), (44, y)],
                grey.stroke_width(2),
            ))
            .map_err(e)?;
        legend
            .draw_text(
                &format!("{} (left)", spec.left.label_short()),
                &text,
                (52, y),
            )
            .map_err(e)?;
        y += 22;
        for x in [10, 22, 34] {
            legend
                .draw(&PathElement::new(
                    vec![(x, y), (x + 7, y)],
                    grey.stroke_width(2),
                ))
                .map_err(e)?;
        }
        legend
            .draw_text(&format!("{} (right)", r.label_short()), &text, (52, y))
            .map_err(e)?;
        y += 22;
    }
    legend
        .draw(&Rectangle::new(
            [(10, y - 6), (44, y + 6)],
            grey.mix(0.15).filled(),
        ))
        .map_err(e)?;
    legend
        .draw_text("min–max over runs", &text, (52, y))
        .map_err(e)?;
    y += 22;
    legend
        .draw_text("lines: mean over runs", &text, (10, y))
        .map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

impl Axis {
    fn label_short(&self) -> &str {
        self.label.split(" (").next().unwrap_or(&self.label)
    }
}

/// Writes `stem.svg` and `stem.png`.
fn draw(stem: &Path, spec: &Spec) -> Result<Vec<PathBuf>> {
    register_font()?;
    write_svg_and_png(
        stem,
        (WIDTH, HEIGHT),
        |root| render(root, spec),
        |root| render(root, spec),
    )
}

/// Draws one figure twice, as `stem.svg` and `stem.png` of `size`; returns the files.
pub(crate) fn write_svg_and_png(
    stem: &Path,
    size: (u32, u32),
    svg_figure: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> Result<(), String>,
    png_figure: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> Result<(), String>,
) -> Result<Vec<PathBuf>> {
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, size).into_drawing_area();
        svg_figure(&root).map_err(|e| anyhow!("drawing {}: {e}", svg.display()))?;
    }
    std::fs::write(&svg, buf).with_context(|| format!("writing {}", svg.display()))?;
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        png_figure(&root).map_err(|e| anyhow!("drawing {}: {e}", png.display()))?;
    }
    Ok(vec![svg, png])
}

/// The grid, labels and fonts every figure shares.
pub(crate) fn house_grid<'m, 'a, 'b, DB: DrawingBackend>(
    m: &'m mut MeshStyle<'a, 'b, RangedCoordf64, RangedCoordf64, DB>,
) -> &'m mut MeshStyle<'a, 'b, RangedCoordf64, RangedCoordf64, DB> {
    m.x_label_formatter(&label_number)
        .y_label_formatter(&label_number)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .max_light_lines(1)
        .light_line_style(RGBColor(242, 242, 242))
        .bold_line_style(RGBColor(215, 215, 215))
}

/// A figure split in two: (header, the rest).
pub(crate) type HeaderAndBody<DB> = (DrawingArea<DB, Shift>, DrawingArea<DB, Shift>);

/// Fills `root` white and writes the title and subtitle into its top 60 pixels; returns
/// (that header, the rest).
pub(crate) fn draw_header<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    subtitle: &str,
) -> Result<HeaderAndBody<DB>, String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (top, rest) = root.split_vertically(60);
    top.draw_text(title, &(FONT, 22).into_font().color(&BLACK), (14, 8))
        .map_err(e)?;
    top.draw_text(
        subtitle,
        &(FONT, 14).into_font().color(&RGBColor(60, 60, 60)),
        (14, 36),
    )
    .map_err(e)?;
    Ok((top, rest))
}

fn algorithm_title(a: &str) -> &str {
    match a {
        "alpha" => "alpha (grid)",
        "alpha-continuous" => "alpha (continuous headings)",
        other => other,
    }
}

fn noise_tag(noise: &str) -> String {
    noise.replace(':', "")
}

fn count_distinct<T: Ord>(it: impl Iterator<Item = T>) -> usize {
    let mut v: Vec<T> = it.collect();
    v.sort();
    v.dedup();
    v.len()
}

/// Draws every figure of the sweep folder `dir` into `dir/plots/`; returns the files.
pub fn draw_folder(dir: &Path) -> Result<Vec<PathBuf>> {
    draw_rows(dir, &read_sweep(dir)?)
}

/// Draws the figures of the completed runs among a sweep's `rows` (those of
/// `dir/sweep.csv`) into `dir/plots/`; returns the files.
pub fn draw_rows(dir: &Path, rows: &[Row]) -> Result<Vec<PathBuf>> {
    let runs = rows.iter().filter(|r| r.reason == Reason::Completed);
    let out = dir.join(BatchDir::PLOTS);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    // Groups in the order sweep.csv lists them; series by parameter value.
    type GroupKey = (String, u32, String, String);
    let mut order: Vec<GroupKey> = Vec::new();
    let mut groups: BTreeMap<GroupKey, BTreeMap<u32, Vec<&Row>>> = BTreeMap::new();
    for r in runs {
        let k = (
            r.algorithm.clone(),
            r.robots,
            r.noise.clone(),
            r.collision_avoidance.clone(),
        );
        if !groups.contains_key(&k) {
            order.push(k.clone());
        }
        let p = if r.algorithm == "beta" {
            r.beta
        } else {
            r.alpha
        };
        groups.entry(k).or_default().entry(p).or_default().push(r);
    }
    let mut files = Vec::new();
    for k in order {
        let (alg, n, noise, ca) = &k;
        let series = &groups[&k];
        let mut per_metric: [Vec<Line>; 3] = [vec![], vec![], vec![]];
        let mut x_max = 0f64;
        let mut max_sub = 1f64;
        let mut max_dist = 0f64;
        let mut all: Vec<&Row> = Vec::new();
        for (i, (&p, rs)) in series.iter().enumerate() {
            all.extend(rs.iter().copied());
            let mut ticks: Vec<u64> = Vec::new();
            let mut cols: [Vec<Vec<f64>>; 3] = [vec![], vec![], vec![]];
            for r in rs {
                let m = read_progress(&RunDir::new(dir.join(&r.dir)).metrics())?;
                if m.len() > ticks.len() {
                    ticks = m.iter().map(|x| x.tick).collect();
                }
                cols[0].push(m.iter().map(|x| f64::from(x.connected)).collect());
                cols[1].push(m.iter().map(|x| f64::from(x.subswarms)).collect());
                cols[2].push(m.iter().map(|x| x.distance).collect());
            }
            let label = if alg == "beta" {
                format!("β = {p} (α = 1)")
            } else {
                format!("α = {p}")
            };
            for (m, c) in cols.iter().enumerate() {
                let b = band(&ticks, c, MAX_POINTS);
                if let Some(&t) = b.ticks.last() {
                    x_max = x_max.max(t);
                }
                if m == 1 {
                    max_sub = b.hi.iter().cloned().fold(max_sub, f64::max);
                }
                if m == 2 {
                    max_dist = b.hi.iter().cloned().fold(max_dist, f64::max);
                }
                per_metric[m].push(Line {
                    label: label.clone(),
                    color: color(i),
                    band: b,
                    runs: rs.len(),
                });
            }
        }
        let (places, reps) = (
            count_distinct(all.iter().map(|r| &r.placement)),
            count_distinct(all.iter().map(|r| &r.repetition)),
        );
        let per_line = series.values().map(Vec::len).max().unwrap_or(0);
        let plural = |n: usize, what: &str| format!("{n} {what}{}", if n == 1 { "" } else { "s" });
        let subtitle = format!(
            "collision avoidance {ca}, noise {noise}; lines: mean of {} ({} × {}), bands: min–max",
            plural(per_line, "run"),
            plural(places, "placement"),
            plural(reps, "repetition"),
        );
        let who = format!("{}, {n} robots", algorithm_title(alg));
        let group = format!("{alg}_n{n}_ca-{ca}_noise-{}", noise_tag(noise));
        let [connected, subswarms, distance] = per_metric;
        let nmax = f64::from(*n);
        let conn_axis = |lines| Axis {
            label: "connected robots (robots)".into(),
            max: nmax,
            lines,
        };
        let sub_axis = |lines| Axis {
            label: "sub-swarms (count)".into(),
            max: max_sub.ceil(),
            lines,
        };
        let clone_lines = |v: &Vec<Line>| -> Vec<Line> {
            v.iter()
                .map(|l| Line {
                    label: l.label.clone(),
                    color: l.color,
                    band: l.band.clone(),
                    runs: l.runs,
                })
                .collect()
        };
        let specs = [
            (
                "dual",
                Spec {
                    title: format!(
                        "Connected robots (solid, left) and sub-swarms (dashed, right): {who}"
                    ),
                    subtitle: subtitle.clone(),
                    x_max,
                    left: conn_axis(clone_lines(&connected)),
                    right: Some(sub_axis(clone_lines(&subswarms))),
                },
            ),
            (
                "connected",
                Spec {
                    title: format!("Connected robots vs time: {who}"),
                    subtitle: subtitle.clone(),
                    x_max,
                    left: conn_axis(connected),
                    right: None,
                },
            ),
            (
                "subswarms",
                Spec {
                    title: format!("Sub-swarms (1-connected swarms) vs time: {who}"),
                    subtitle: subtitle.clone(),
                    x_max,
                    left: sub_axis(subswarms),
                    right: None,
                },
            ),
            (
                "distance",
                Spec {
                    title: format!("Distance travelled (centroid) vs time: {who}"),
                    subtitle,
                    x_max,
                    left: Axis {
                        label: "distance travelled (distance units)".into(),
                        max: (max_dist * 1.05).max(1.0),
                        lines: distance,
                    },
                    right: None,
                },
            ),
        ];
        for (kind, spec) in specs {
            files.extend(draw(&out.join(format!("{kind}_{group}")), &spec)?);
        }
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_are_mean_min_max_over_the_ticks_every_run_has() {
        let ticks = [0, 1, 2];
        let b = band(&ticks, &[vec![1.0, 2.0, 3.0], vec![3.0, 4.0]], 1000);
        assert_eq!(b.ticks, vec![0.0, 1.0]);
        assert_eq!(b.mean, vec![2.0, 3.0]);
        assert_eq!(b.lo, vec![1.0, 2.0]);
        assert_eq!(b.hi, vec![3.0, 4.0]);
        // Windows of 2 ticks: mean of means, lowest low, highest high.
        let b = band(
            &[0, 1, 2, 3, 4],
            &[vec![0.0, 2.0, 4.0, 6.0, 8.0], vec![2.0, 2.0, 2.0, 2.0, 2.0]],
            3,
        );
        assert_eq!(b.ticks, vec![0.0, 2.0, 4.0]);
        assert_eq!(b.mean, vec![1.5, 3.5, 5.0]);
        assert_eq!(b.lo, vec![0.0, 2.0, 2.0]);
        assert_eq!(b.hi, vec![2.0, 6.0, 8.0]);
        assert_eq!(band(&[], &[], 10), Band::default());
    }

    #[test]
    fn the_built_in_font_loads() {
        register_font().unwrap();
    }
}
