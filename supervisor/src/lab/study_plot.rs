//! The figures of a study: per value of its parameter, the mean, minimum and maximum of
//! each metric over the completed runs ([`points`]), drawn as SVG and PNG ([`draw`]) and
//! said in one line per value (`summary_lines`).

use super::plot::{draw_header, house_grid, register_font, write_svg_and_png, FONT};
use super::study_csv::Row;
use super::study_parameter::Parameter;
use super::BatchDir;
use crate::observe::output::Reason;
use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Mean, minimum and maximum of one metric at one value, over completed runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// The value, as plotted.
    pub x: f64,
    /// Mean.
    pub mean: f64,
    /// Minimum.
    pub lo: f64,
    /// Maximum.
    pub hi: f64,
    /// Runs.
    pub runs: usize,
}

/// Per value (ascending), the statistics of `metric` over the completed runs.
pub fn points(parameter: Parameter, rows: &[Row], metric: impl Fn(&Row) -> f64) -> Vec<Point> {
    let mut by: BTreeMap<u64, (f64, Vec<f64>)> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.reason == Reason::Completed) {
        // Order by value; the key is the value's bits made monotonic.
        let bits = r.value.to_bits();
        let key = if r.value >= 0.0 {
            bits | (1 << 63)
        } else {
            !bits
        };
        by.entry(key)
            .or_insert((r.value, Vec::new()))
            .1
            .push(metric(r));
    }
    by.values()
        .map(|(v, xs)| Point {
            x: parameter.shown(*v),
            mean: xs.iter().sum::<f64>() / xs.len() as f64,
            lo: xs.iter().cloned().fold(f64::INFINITY, f64::min),
            hi: xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            runs: xs.len(),
        })
        .collect()
}

pub(crate) fn summary_lines(parameter: Parameter, rows: &[Row]) -> Vec<String> {
    let sub = points(parameter, rows, |r| f64::from(r.final_subswarms));
    let con = points(parameter, rows, |r| f64::from(r.final_connected));
    let spd = points(parameter, rows, Row::speed);
    let aoi = points(parameter, rows, |r| r.aoi.0 as f64 / 1000.0);
    sub.iter()
        .zip(&con)
        .zip(&spd)
        .zip(&aoi)
        .map(|(((s, c), v), a)| {
            format!(
                "{} {}: sub-swarms {:.2} [{}-{}], connected {:.1} [{}-{}], speed {:.4} [{:.4}-{:.4}], AoI p50 {:.1} ms ({} runs)",
                parameter.name(),
                label_number(&s.x),
                s.mean,
                s.lo,
                s.hi,
                c.mean,
                c.lo,
                c.hi,
                v.mean,
                v.lo,
                v.hi,
                a.mean,
                s.runs
            )
        })
        .collect()
}

const WIDTH: u32 = 1000;
const HEIGHT: u32 = 560;

fn label_number(v: &f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        format!("{}", v.round() as i64)
    } else {
        let s = if v.abs() >= 10.0 {
            format!("{v:.1}")
        } else {
            format!("{v:.2}")
        };
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

struct Figure<'a> {
    title: String,
    subtitle: String,
    x_label: &'a str,
    y_label: &'a str,
    points: Vec<Point>,
    y_floor: f64,
}

fn render<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, f: &Figure) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let (top, plot) = draw_header(root, &f.title, &f.subtitle)?;
    let (x0, x1) = f
        .points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.x), b.max(p.x))
        });
    let pad = if x1 > x0 { (x1 - x0) * 0.05 } else { 1.0 };
    let y_hi = f.points.iter().map(|p| p.hi).fold(f.y_floor, f64::max) * 1.1;
    let y_hi = if y_hi > 0.0 { y_hi } else { 1.0 };
    let mut chart = ChartBuilder::on(&plot)
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d((x0 - pad)..(x1 + pad), 0f64..y_hi)
        .map_err(e)?;
    house_grid(chart.configure_mesh().x_desc(f.x_label).y_desc(f.y_label))
        .draw()
        .map_err(e)?;
    let blue = RGBColor(0x1f, 0x77, 0xb4);
    let band: Vec<(f64, f64)> = f
        .points
        .iter()
        .map(|p| (p.x, p.hi))
        .chain(f.points.iter().rev().map(|p| (p.x, p.lo)))
        .collect();
    chart
        .draw_series(std::iter::once(Polygon::new(band, blue.mix(0.18).filled())))
        .map_err(e)?;
    for p in &f.points {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(p.x, p.lo), (p.x, p.hi)],
                blue.mix(0.5).stroke_width(1),
            )))
            .map_err(e)?;
    }
    chart
        .draw_series(LineSeries::new(
            f.points.iter().map(|p| (p.x, p.mean)),
            blue.stroke_width(2),
        ))
        .map_err(e)?;
    chart
        .draw_series(
            f.points
                .iter()
                .map(|p| Circle::new((p.x, p.mean), 4, blue.filled())),
        )
        .map_err(e)?;
    // The legend sits in the header, where it can hide no data.
    let text = (FONT, 14)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let x = WIDTH as i32 - 200;
    top.draw(&PathElement::new(
        vec![(x, 16), (x + 28, 16)],
        blue.stroke_width(2),
    ))
    .map_err(e)?;
    top.draw(&Circle::new((x + 14, 16), 4, blue.filled()))
        .map_err(e)?;
    top.draw_text("mean over runs", &text, (x + 36, 16))
        .map_err(e)?;
    top.draw(&Rectangle::new(
        [(x, 32), (x + 28, 44)],
        blue.mix(0.18).filled(),
    ))
    .map_err(e)?;
    top.draw_text("min–max over runs", &text, (x + 36, 38))
        .map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

fn draw_figure(stem: &Path, f: &Figure) -> Result<Vec<PathBuf>> {
    write_svg_and_png(
        stem,
        (WIDTH, HEIGHT),
        |root| render(root, f),
        |root| render(root, f),
    )
}

/// Draws the study's figures into `dir/plots/`; returns the files.
pub fn draw(dir: &Path, parameter: Parameter, rows: &[Row]) -> Result<Vec<PathBuf>> {
    register_font()?;
    let out = dir.join(BatchDir::PLOTS);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let Some(first) = rows.iter().find(|r| r.reason == Reason::Completed) else {
        return Ok(Vec::new());
    };
    let s = &first.scenario;
    let a = &s.asynchronous;
    let reps = points(parameter, rows, |_| 0.0)
        .iter()
        .map(|p| p.runs)
        .max()
        .unwrap_or(0);
    let fixed = match parameter {
        Parameter::Jitter => format!(
            "control {} Hz, delay {} ms, loss {}",
            a.control_hz,
            String::from(a.radio_delay),
            a.radio_loss
        ),
        Parameter::Delay => format!(
            "control {} Hz, jitter {}, loss {}",
            a.control_hz, a.jitter, a.radio_loss
        ),
        Parameter::Loss => format!(
            "control {} Hz, jitter {}, delay {} ms",
            a.control_hz,
            a.jitter,
            String::from(a.radio_delay)
        ),
        Parameter::ControlHz => format!(
            "jitter {}, delay {} ms, loss {}",
            a.jitter,
            String::from(a.radio_delay),
            a.radio_loss
        ),
    };
    let subtitle = format!(
        "async, physics {} Hz, sense {} Hz, {fixed}; {} steps; {} runs per value (seeds {}..)",
        a.physics_hz,
        a.sense_hz,
        s.steps,
        reps,
        rows.iter().map(|r| r.scenario.seed).min().unwrap_or(0)
    );
    let who = format!("{}, {} robots", s.algorithm, s.robots);
    let p = parameter.name();
    let figures = [
        (
            "subswarms",
            format!("Sub-swarms against {p} — {who}"),
            "sub-swarms at the end (count)",
            points(parameter, rows, |r| f64::from(r.final_subswarms)),
            1.0,
        ),
        (
            "connected",
            format!("Connected robots against {p} — {who}"),
            "connected robots at the end (robots)",
            points(parameter, rows, |r| f64::from(r.final_connected)),
            f64::from(s.robots),
        ),
        (
            "speed",
            format!("Speed against {p} — {who}"),
            "final distance / run time (units per s)",
            points(parameter, rows, Row::speed),
            0.0,
        ),
        (
            "aoi",
            format!("Age of information against {p} — {who}"),
            "age of information, median (ms)",
            points(parameter, rows, |r| r.aoi.0 as f64 / 1000.0),
            0.0,
        ),
    ];
    let mut files = Vec::new();
    for (stem, title, y_label, pts, floor) in figures {
        let f = Figure {
            title,
            subtitle: subtitle.clone(),
            x_label: parameter.axis(),
            y_label,
            points: pts,
            y_floor: floor,
        };
        files.extend(draw_figure(
            &out.join(format!("{stem}_vs_{}", p.replace('-', "_"))),
            &f,
        )?);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_are_per_value_in_order_over_completed_runs_and_speed_is_distance_per_second() {
        let row = |value: f64, sub: u32, reason: Reason| Row {
            value,
            final_subswarms: sub,
            reason,
            ..Default::default()
        };
        let rows = [
            row(0.5, 2, Reason::Completed),
            row(0.0, 1, Reason::Completed),
            row(0.5, 4, Reason::Completed),
            row(0.5, 9, Reason::Error),
        ];
        let p = points(Parameter::Jitter, &rows, |r| f64::from(r.final_subswarms));
        assert_eq!(p.len(), 2);
        assert_eq!((p[0].x, p[0].mean, p[0].runs), (0.0, 1.0, 1));
        assert_eq!(
            (p[1].x, p[1].mean, p[1].lo, p[1].hi, p[1].runs),
            (50.0, 3.0, 2.0, 4.0, 2)
        );
        let mut r = row(0.0, 1, Reason::Completed);
        r.final_tick = 100;
        r.final_distance = 4.0;
        assert_eq!(r.run_seconds(), 2.0, "100 steps at the default 50 Hz");
        assert_eq!(r.speed(), 2.0);
    }
}
