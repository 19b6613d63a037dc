//! The figures of a study: per value of its parameter, the mean, minimum and maximum of
//! each swarm metric over the completed runs, and the recovery figure (median self-heal
//! time and robots lost over the faults, with their least and largest), drawn as SVG and
//! PNG ([`draw`]) and said in one line per value (`summary_lines`). A parameter whose
//! values are not all numbers is drawn on a categorical axis, in the order given.

use super::plot::{draw_header, house_grid, register_font, write_svg_and_png, FONT};
use super::recovery_stats::RecoveryStats;
use super::study_csv::Row;
use super::study_parameter::Parameter;
use super::study_values::{groups, points, recovery_points, Group, Point};
use super::BatchDir;
use crate::observe::output::Reason;
use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};

pub(crate) fn summary_lines(parameter: &Parameter, rows: &[Row]) -> Vec<String> {
    let (gs, _) = groups(parameter, rows);
    gs.iter()
        .filter(|g| !g.completed.is_empty())
        .map(|g| {
            let one = std::slice::from_ref(g);
            let (s, c, v) = (
                &points(one, |r| f64::from(r.final_subswarms))[0],
                &points(one, |r| f64::from(r.final_connected))[0],
                &points(one, Row::speed)[0],
            );
            let a = &points(one, |r| r.aoi.0 as f64 / 1000.0)[0];
            let r = RecoveryStats::of_group(g);
            let opt = |v: Option<u64>| v.map_or("-".to_string(), |v| v.to_string());
            format!(
                "{} {}: sub-swarms {:.2} [{}-{}], connected {:.1} [{}-{}], speed {:.4} [{:.4}-{:.4}], AoI p50 {:.1} ms, {}: heal {} ticks (median; max {}, {} never), lost {} ({} runs)",
                parameter.name,
                g.label,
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
                crate::lab::count(r.faults, "fault", "faults"),
                opt(r.heal_median),
                opt(r.heal_max),
                r.never_healed,
                r.lost_median.map_or("-".to_string(), |v| v.to_string()),
                s.runs
            )
        })
        .collect()
}

const WIDTH: u32 = 1000;
const HEIGHT: u32 = 560;

/// An axis number with three significant digits (a kill rate of 0.001 is not `0.0`).
fn tick_label(v: &f64) -> String {
    if *v == 0.0 || !v.is_finite() {
        return "0".into();
    }
    let decimals = (2 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// One chart of a figure: its points and the y axis.
struct Panel<'a> {
    y_label: &'a str,
    points: Vec<Point>,
    y_floor: f64,
}

struct Figure<'a> {
    title: String,
    subtitle: String,
    x_label: &'a str,
    /// The values' labels on a categorical axis (x is their index); `None`: numeric.
    categories: Option<Vec<String>>,
    /// Every value's x, so that each panel spans the same axis.
    xs: Vec<f64>,
    /// One chart, or several stacked (they share the x axis).
    panels: Vec<Panel<'a>>,
    /// What the line and the band are.
    legend: (&'a str, &'a str),
}

const BLUE: RGBColor = RGBColor(0x1f, 0x77, 0xb4);

fn render_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    f: &Figure,
    p: &Panel,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let (x0, x1) =
        f.xs.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
    let (x0, x1) = if x0.is_finite() { (x0, x1) } else { (0.0, 0.0) };
    let pad = match &f.categories {
        Some(_) => 0.5,
        None if x1 > x0 => (x1 - x0) * 0.05,
        None => 1.0,
    };
    let y_hi = p.points.iter().map(|p| p.hi).fold(p.y_floor, f64::max) * 1.1;
    let y_hi = if y_hi > 0.0 { y_hi } else { 1.0 };
    let mut chart = ChartBuilder::on(area)
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d((x0 - pad)..(x1 + pad), 0f64..y_hi)
        .map_err(e)?;
    let category = |x: &f64| -> String {
        let i = x.round();
        match &f.categories {
            Some(c) if (x - i).abs() < 1e-6 && i >= 0.0 => {
                c.get(i as usize).cloned().unwrap_or_default()
            }
            _ => String::new(),
        }
    };
    let mut mesh = chart.configure_mesh();
    house_grid(mesh.x_desc(f.x_label).y_desc(p.y_label));
    match &f.categories {
        Some(c) => mesh.x_labels(c.len() + 1).x_label_formatter(&category),
        None => mesh.x_label_formatter(&tick_label),
    };
    mesh.draw().map_err(e)?;
    let band: Vec<(f64, f64)> = p
        .points
        .iter()
        .map(|p| (p.x, p.hi))
        .chain(p.points.iter().rev().map(|p| (p.x, p.lo)))
        .collect();
    // A categorical axis has no order to join the values by: a box per value.
    if f.categories.is_none() {
        chart
            .draw_series(std::iter::once(Polygon::new(band, BLUE.mix(0.18).filled())))
            .map_err(e)?;
    } else {
        chart
            .draw_series(p.points.iter().map(|q| {
                Rectangle::new(
                    [(q.x - 0.15, q.lo), (q.x + 0.15, q.hi)],
                    BLUE.mix(0.18).filled(),
                )
            }))
            .map_err(e)?;
    }
    for q in &p.points {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(q.x, q.lo), (q.x, q.hi)],
                BLUE.mix(0.5).stroke_width(1),
            )))
            .map_err(e)?;
    }
    if f.categories.is_none() {
        chart
            .draw_series(LineSeries::new(
                p.points.iter().map(|q| (q.x, q.mean)),
                BLUE.stroke_width(2),
            ))
            .map_err(e)?;
    }
    chart
        .draw_series(
            p.points
                .iter()
                .map(|q| Circle::new((q.x, q.mean), 4, BLUE.filled())),
        )
        .map_err(e)?;
    Ok(())
}

fn render<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, f: &Figure) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let (top, plot) = draw_header(root, &f.title, &f.subtitle)?;
    let areas = plot.split_evenly((f.panels.len().max(1), 1));
    for (area, p) in areas.iter().zip(&f.panels) {
        render_panel(area, f, p)?;
    }
    // The legend sits in the header, where it can hide no data.
    let text = (FONT, 14)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let x = WIDTH as i32 - 200;
    top.draw(&PathElement::new(
        vec![(x, 16), (x + 28, 16)],
        BLUE.stroke_width(2),
    ))
    .map_err(e)?;
    top.draw(&Circle::new((x + 14, 16), 4, BLUE.filled()))
        .map_err(e)?;
    top.draw_text(f.legend.0, &text, (x + 36, 16)).map_err(e)?;
    top.draw(&Rectangle::new(
        [(x, 32), (x + 28, 44)],
        BLUE.mix(0.18).filled(),
    ))
    .map_err(e)?;
    top.draw_text(f.legend.1, &text, (x + 36, 38)).map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

fn draw_figure(stem: &Path, f: &Figure) -> Result<Vec<PathBuf>> {
    let height = HEIGHT + (f.panels.len().max(1) as u32 - 1) * (HEIGHT - 60);
    write_svg_and_png(
        stem,
        (WIDTH, height),
        |root| render(root, f),
        |root| render(root, f),
    )
}

/// The settings of the runs that the study holds fixed, for a subtitle.
fn held(parameter: &Parameter, s: &shared::scenario::Scenario) -> String {
    let a = &s.asynchronous;
    let mut parts = vec![format!("{} {}", s.timing, s.transport)];
    if s.timing == shared::scenario::Timing::Async {
        parts.push(format!(
            "physics {} Hz, sense {} Hz",
            a.physics_hz, a.sense_hz
        ));
    }
    for (key, what, unit) in [
        ("asynchronous.control_hz", "control", " Hz"),
        ("asynchronous.jitter", "jitter", ""),
        ("asynchronous.radio_delay", "delay", " ms"),
        ("asynchronous.radio_loss", "loss", ""),
        ("faults.chaos_kill_rate", "chaos kill rate", ""),
    ] {
        let Some(row) = shared::scenario::settings::setting(key) else {
            continue;
        };
        let v = row.shown(s);
        let shown = key != parameter.key()
            && (v != row.default || key.starts_with("asynchronous."))
            && (s.timing == shared::scenario::Timing::Async || !row.async_only);
        if shown {
            parts.push(format!("{what} {v}{unit}"));
        }
    }
    parts.join(", ")
}

/// Draws the study's figures into `dir/plots/`; returns the files.
pub fn draw(dir: &Path, parameter: &Parameter, rows: &[Row]) -> Result<Vec<PathBuf>> {
    register_font()?;
    let out = dir.join(BatchDir::PLOTS);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let Some(first) = rows.iter().find(|r| r.reason == Reason::Completed) else {
        return Ok(Vec::new());
    };
    let s = &first.scenario;
    let (gs, categorical): (Vec<Group>, bool) = groups(parameter, rows);
    let reps = gs.iter().map(|g| g.completed.len()).max().unwrap_or(0);
    let subtitle = format!(
        "{}; {} steps; {} runs per value (seeds {}..)",
        held(parameter, s),
        s.steps,
        reps,
        rows.iter().map(|r| r.scenario.seed).min().unwrap_or(0)
    );
    let who = format!("{}, {} robots", s.algorithm, s.robots);
    let p = &parameter.name;
    let axis = parameter.axis();
    let categories = categorical.then(|| gs.iter().map(|g| g.label.clone()).collect());
    let xs: Vec<f64> = gs.iter().map(|g| g.x).collect();
    let one = |y_label, points, y_floor| {
        vec![Panel {
            y_label,
            points,
            y_floor,
        }]
    };
    let (heal, lost) = recovery_points(&gs);
    let figures = [
        (
            "subswarms",
            format!("Sub-swarms against {p} — {who}"),
            one(
                "sub-swarms at the end (count)",
                points(&gs, |r| f64::from(r.final_subswarms)),
                1.0,
            ),
        ),
        (
            "connected",
            format!("Connected robots against {p} — {who}"),
            one(
                "connected robots at the end (robots)",
                points(&gs, |r| f64::from(r.final_connected)),
                f64::from(s.robots),
            ),
        ),
        (
            "speed",
            format!("Speed against {p} — {who}"),
            one(
                "final distance / run time (units per s)",
                points(&gs, Row::speed),
                0.0,
            ),
        ),
        (
            "aoi",
            format!("Age of information against {p} — {who}"),
            one(
                "age of information, median (ms)",
                points(&gs, |r| r.aoi.0 as f64 / 1000.0),
                0.0,
            ),
        ),
        (
            "recovery",
            format!("Recovery from faults against {p} — {who}"),
            vec![
                Panel {
                    y_label: "self-heal time of the faults healed (ticks)",
                    points: heal,
                    y_floor: 1.0,
                },
                Panel {
                    y_label: "robots lost for good per fault",
                    points: lost,
                    y_floor: 1.0,
                },
            ],
        ),
    ];
    let mut files = Vec::new();
    for (stem, title, panels) in figures {
        let recovery = stem == "recovery";
        let f = Figure {
            title,
            subtitle: subtitle.clone(),
            x_label: &axis,
            categories: categories.clone(),
            xs: xs.clone(),
            panels,
            legend: if recovery {
                ("median over faults", "min–max over faults")
            } else {
                ("mean over runs", "min–max over runs")
            },
        };
        files.extend(draw_figure(
            &out.join(format!("{stem}_vs_{}", parameter.file_tag())),
            &f,
        )?);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lab::study_parameter::TimingName;

    #[test]
    fn points_are_per_value_in_order_over_completed_runs_and_speed_is_distance_per_second() {
        let row = |value: &str, sub: u32, reason: Reason| Row {
            value: value.into(),
            final_subswarms: sub,
            reason,
            ..Default::default()
        };
        let rows = [
            row("0.5", 2, Reason::Completed),
            row("0", 1, Reason::Completed),
            row("0.5", 4, Reason::Completed),
            row("0.5", 9, Reason::Error),
        ];
        let (gs, categorical) = groups(&Parameter::timing(TimingName::Jitter), &rows);
        assert!(!categorical);
        let p = points(&gs, |r| f64::from(r.final_subswarms));
        assert_eq!(p.len(), 2);
        assert_eq!((p[0].x, p[0].mean, p[0].runs), (0.0, 1.0, 1));
        assert_eq!(
            (p[1].x, p[1].mean, p[1].lo, p[1].hi, p[1].runs),
            (50.0, 3.0, 2.0, 4.0, 2)
        );
        assert_eq!(
            [0.001, 0.0045, 12.5, 100.0, 0.0].map(|v| tick_label(&v)),
            ["0.001", "0.0045", "12.5", "100", "0"]
        );
        let mut r = row("0", 1, Reason::Completed);
        r.final_tick = 100;
        r.final_distance = 4.0;
        assert_eq!(r.run_seconds(), 2.0, "100 steps at the default 50 Hz");
        assert_eq!(r.speed(), 2.0);
    }
}
