//! Drawing one frame of the live view from a [`ViewState`]: pure, so it can be tested on
//! ratatui's `TestBackend`.
//!
//! Screen layout: two status lines (tick, play mode, rates; alive, connected, sub-swarms,
//! distance), the map in a box, a line of recent events, and a line of keys and legend.
//!
//! The map shows the world rectangle [`ViewState::bounds`] (or the robots' bounding box)
//! at equal scale on both axes, centred, on the Braille grid of the box's inside (2 × 4
//! dots a cell, about square dots). Links between live robots within the radius are
//! Braille lines; each robot is one cell, at [`cell`]: an arrow by heading octant (→ East,
//! ↑ North, ...), coloured by state, or `×` when dead.

use crate::observe::metrics::TickMetrics;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as CanvasLine};
use ratatui::widgets::{Block, Borders, Paragraph};
use ratatui::Frame;
use shared::geometry::{distance, within_radius};
use shared::wire::{RobotState, RobotTruth};

/// A world rectangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// Left.
    pub x0: f64,
    /// Right.
    pub x1: f64,
    /// Bottom.
    pub y0: f64,
    /// Top.
    pub y1: f64,
}

impl Bounds {
    /// The robots' bounding box padded by `pad` on every side (`None` without robots).
    pub fn around(truth: &[RobotTruth], pad: f64) -> Option<Self> {
        let mut it = truth.iter().filter(|r| r.x.is_finite() && r.y.is_finite());
        let f = it.next()?;
        let mut b = Bounds {
            x0: f.x,
            x1: f.x,
            y0: f.y,
            y1: f.y,
        };
        for r in it {
            b.x0 = b.x0.min(r.x);
            b.x1 = b.x1.max(r.x);
            b.y0 = b.y0.min(r.y);
            b.y1 = b.y1.max(r.y);
        }
        Some(Bounds {
            x0: b.x0 - pad,
            x1: b.x1 + pad,
            y0: b.y0 - pad,
            y1: b.y1 + pad,
        })
    }

    /// Whether `inner` lies inside.
    pub fn contains(&self, inner: &Bounds) -> bool {
        inner.x0 >= self.x0 && inner.x1 <= self.x1 && inner.y0 >= self.y0 && inner.y1 <= self.y1
    }

    /// Width × height.
    pub fn area(&self) -> f64 {
        (self.x1 - self.x0) * (self.y1 - self.y0)
    }
}

/// Play mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Advancing at the playback speed.
    Playing,
    /// Standing still.
    Paused,
    /// Showing the newest tick of a recording being written.
    Following,
}

/// Everything a frame shows.
#[derive(Clone, Debug)]
pub struct ViewState {
    /// What is watched (file or run folder).
    pub source: String,
    /// The tick shown.
    pub tick: Option<u64>,
    /// The newest tick available.
    pub last_tick: Option<u64>,
    /// Steps the run was asked for.
    pub steps: u64,
    /// The robots at the tick shown.
    pub truth: Vec<RobotTruth>,
    /// Connectivity radius.
    pub radius: f64,
    /// Metrics of the tick shown.
    pub metrics: Option<TickMetrics>,
    /// Play mode.
    pub mode: Mode,
    /// Playback speed, ticks/s.
    pub speed: f64,
    /// How fast the run went around the tick shown, ticks/s (recorder's clock).
    pub run_rate: Option<f64>,
    /// State of the file (live, complete, damaged...).
    pub status: String,
    /// Recent events, newest last.
    pub events: Vec<String>,
    /// World rectangle to show; `None`: the robots' bounding box.
    pub bounds: Option<Bounds>,
}

impl Default for ViewState {
    fn default() -> Self {
        Self {
            source: String::new(),
            tick: None,
            last_tick: None,
            steps: 0,
            truth: vec![],
            radius: 1.0,
            metrics: None,
            mode: Mode::Paused,
            speed: 30.0,
            run_rate: None,
            status: String::new(),
            events: vec![],
            bounds: None,
        }
    }
}

/// The part of the world a map area shows: `bounds` at equal scale, centred.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Viewport {
    /// Left edge (world x of the first dot column).
    pub left: f64,
    /// Right edge (world x of the last dot column).
    pub right: f64,
    /// Bottom edge.
    pub bottom: f64,
    /// Top edge.
    pub top: f64,
}

impl Viewport {
    /// Fits `b` into `area` (cells), keeping world units square on the Braille dots.
    pub fn fit(b: &Bounds, area: Rect) -> Self {
        let (dw, dh) = dots(area);
        let (cx, cy) = ((b.x0 + b.x1) / 2.0, (b.y0 + b.y1) / 2.0);
        let span_x = (b.x1 - b.x0).max(1e-9);
        let span_y = (b.y1 - b.y0).max(1e-9);
        let s = (span_x / dw).max(span_y / dh);
        let s = if s.is_finite() && s > 0.0 { s } else { 1.0 };
        Viewport {
            left: cx - s * dw / 2.0,
            right: cx + s * dw / 2.0,
            bottom: cy - s * dh / 2.0,
            top: cy + s * dh / 2.0,
        }
    }
}

/// Dot columns and rows of an area, less one (the spans between the first and last dot).
fn dots(area: Rect) -> (f64, f64) {
    (
        (2.0 * f64::from(area.width) - 1.0).max(1.0),
        (4.0 * f64::from(area.height) - 1.0).max(1.0),
    )
}

/// The cell (column, row) that world point `(x, y)` falls in, if inside the viewport: the
/// Braille dot nearest to it (as the canvas draws lines), then that dot's cell.
pub fn cell(vp: &Viewport, area: Rect, x: f64, y: f64) -> Option<(u16, u16)> {
    if area.width == 0 || area.height == 0 {
        return None;
    }
    if !(x >= vp.left && x <= vp.right && y >= vp.bottom && y <= vp.top) {
        return None;
    }
    let (dw, dh) = dots(area);
    let w = vp.right - vp.left;
    let h = vp.top - vp.bottom;
    if w <= 0.0 || h <= 0.0 {
        return None;
    }
    let px = ((x - vp.left) * dw / w).round() as u32;
    let py = ((vp.top - y) * dh / h).round() as u32;
    let col = (px / 2).min(u32::from(area.width) - 1) as u16;
    let row = (py / 4).min(u32::from(area.height) - 1) as u16;
    Some((area.x + col, area.y + row))
}

/// The arrow for a heading (radians, East 0, counter-clockwise), by octant.
pub fn arrow(heading: f64) -> char {
    const A: [char; 8] = ['→', '↗', '↑', '↖', '←', '↙', '↓', '↘'];
    let o = (heading / std::f64::consts::FRAC_PI_4).round();
    let o = if o.is_finite() { o as i64 } else { 0 };
    A[o.rem_euclid(8) as usize]
}

/// The colour of a state byte.
pub fn state_color(state: u8) -> Color {
    match RobotState::from_u8(state) {
        Some(RobotState::Forward) => Color::Green,
        Some(RobotState::Coherence) => Color::Yellow,
        Some(RobotState::Avoidance) => Color::Red,
        Some(RobotState::BridgeAvoidance) => Color::Magenta,
        None => Color::White,
    }
}

/// The colour of dead robots.
pub const DEAD: Color = Color::DarkGray;
/// The glyph of dead robots.
pub const DEAD_GLYPH: &str = "×";

/// Links of the radius graph: pairs of live robots within `r`.
pub fn links(truth: &[RobotTruth], r: f64) -> Vec<(usize, usize)> {
    let reach = radio_medium::reach::Reach::build(
        truth
            .iter()
            .enumerate()
            .filter(|(_, t)| t.alive == 1 && t.x.is_finite() && t.y.is_finite())
            .map(|(i, t)| (i as u32, t.x, t.y)),
        r,
    );
    let mut out = vec![];
    for (i, t) in truth.iter().enumerate() {
        if t.alive != 1 || !t.x.is_finite() || !t.y.is_finite() {
            continue;
        }
        reach.within(t.x, t.y, r, |j| {
            let j = j as usize;
            if j > i
                && j < truth.len()
                && within_radius(distance(t.x, t.y, truth[j].x, truth[j].y), r)
            {
                out.push((i, j));
            }
        });
    }
    out
}

fn fmt_rate(r: f64) -> String {
    if r >= 100.0 {
        format!("{r:.0}")
    } else {
        format!("{r:.1}")
    }
}

/// The three parts of the screen below the status lines: map box, events line, keys line.
pub fn layout(area: Rect) -> [Rect; 5] {
    let [a, b, map, ev, keys] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(1),
        Constraint::Min(3),
        Constraint::Length(1),
        Constraint::Length(1),
    ])
    .areas(area);
    [a, b, map, ev, keys]
}

/// Draws one frame.
pub fn render(frame: &mut Frame, st: &ViewState) {
    let [l1, l2, map, ev, keys] = layout(frame.area());
    let bold = Style::default().add_modifier(Modifier::BOLD);
    let tick = st.tick.map_or_else(|| "-".to_string(), |t| t.to_string());
    let newest = st.last_tick.map_or_else(|| "-".into(), |t| t.to_string());
    let mode = match st.mode {
        Mode::Playing => format!("▶ playing {} t/s", fmt_rate(st.speed)),
        Mode::Paused => "⏸ paused".to_string(),
        Mode::Following => "● following".to_string(),
    };
    let rate = st
        .run_rate
        .map_or_else(String::new, |r| format!("   run {} ticks/s", fmt_rate(r)));
    frame.render_widget(
        Paragraph::new(Line::from(vec![
            Span::styled(format!("tick {tick}"), bold),
            Span::raw(format!(" / {} (newest {newest})   ", st.steps)),
            Span::raw(mode),
            Span::raw(rate),
        ])),
        l1,
    );
    let m = st.metrics.unwrap_or_default();
    let dead = st.truth.iter().filter(|r| r.alive != 1).count();
    frame.render_widget(
        Paragraph::new(Line::from(vec![
            Span::raw(format!(
                "alive {}/{}  connected {}  sub-swarms {}  distance {:.3}  dead {dead}   ",
                m.alive,
                st.truth.len(),
                m.connected,
                m.subswarms,
                m.distance
            )),
            Span::styled(st.status.clone(), Style::default().fg(Color::Cyan)),
        ])),
        l2,
    );
    let block = Block::default()
        .borders(Borders::ALL)
        .title(format!(" {} ", st.source));
    let inner = block.inner(map);
    frame.render_widget(block, map);
    let bounds = st
        .bounds
        .or_else(|| Bounds::around(&st.truth, st.radius * 0.5));
    if let (Some(b), true) = (bounds, inner.width > 0 && inner.height > 0) {
        let vp = Viewport::fit(&b, inner);
        let pairs = links(&st.truth, st.radius);
        let truth = &st.truth;
        frame.render_widget(
            Canvas::default()
                .x_bounds([vp.left, vp.right])
                .y_bounds([vp.bottom, vp.top])
                .paint(|ctx| {
                    for &(i, j) in &pairs {
                        ctx.draw(&CanvasLine {
                            x1: truth[i].x,
                            y1: truth[i].y,
                            x2: truth[j].x,
                            y2: truth[j].y,
                            color: Color::DarkGray,
                        });
                    }
                }),
            inner,
        );
        let buf = frame.buffer_mut();
        // Dead first, so the living are drawn over them.
        for pass in [false, true] {
            for r in st.truth.iter().filter(|r| (r.alive == 1) == pass) {
                let Some(pos) = cell(&vp, inner, r.x, r.y) else {
                    continue;
                };
                if let Some(c) = buf.cell_mut(pos) {
                    if pass {
                        c.set_char(arrow(r.heading)).set_fg(state_color(r.state));
                    } else {
                        c.set_symbol(DEAD_GLYPH).set_fg(DEAD);
                    }
                }
            }
        }
    }
    let events = if st.events.is_empty() {
        "events: none".to_string()
    } else {
        format!("events: {}", st.events.join(" · "))
    };
    frame.render_widget(Paragraph::new(events), ev);
    let mut legend = vec![Span::raw(
        "space play/pause  ←/→ step  home/end  +/- seek  </> speed  q quit   ",
    )];
    for (name, c) in [
        ("forward", Color::Green),
        ("coherence", Color::Yellow),
        ("avoidance", Color::Red),
        ("bridge", Color::Magenta),
    ] {
        legend.push(Span::styled(format!("→ {name} "), Style::default().fg(c)));
    }
    legend.push(Span::styled("× dead", Style::default().fg(DEAD)));
    frame.render_widget(Paragraph::new(Line::from(legend)), keys);
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;
    use std::f64::consts::PI;

    fn robot(x: f64, y: f64, heading: f64, state: u8, alive: u8) -> RobotTruth {
        RobotTruth {
            x,
            y,
            heading,
            state,
            alive,
            _pad: [0; 6],
        }
    }

    #[test]
    fn arrows_by_octant() {
        let want = ['→', '↗', '↑', '↖', '←', '↙', '↓', '↘', '→'];
        for (k, w) in want.iter().enumerate() {
            assert_eq!(arrow(k as f64 * PI / 4.0), *w);
            assert_eq!(arrow(k as f64 * PI / 4.0 + 0.3), *w, "within the octant");
        }
        assert_eq!(arrow(-PI / 2.0), '↓');
        assert_eq!(arrow(f64::NAN), '→');
    }

    #[test]
    fn a_hand_made_world_is_drawn_at_the_expected_cells() {
        // 40 × 20 terminal: rows 0-1 status, the map box rows 2-17 (inside: columns 1-38,
        // rows 3-16, i.e. 38 × 14 cells = 75 × 55 dot spans), row 18 events, row 19 keys.
        // Bounds 0..75 × 0..55 fit exactly: one world unit per dot, so world (x, y) is dot
        // (round(x), round(55 - y)) and cell (1 + round(x) / 2, 3 + round(55 - y) / 4).
        let st = ViewState {
            source: "test".into(),
            tick: Some(7),
            last_tick: Some(9),
            steps: 9,
            truth: vec![
                robot(0.0, 0.0, 0.0, 0, 1),              // → green, bottom-left corner
                robot(75.0, 55.0, PI / 2.0, 1, 1),       // ↑ yellow, top-right corner
                robot(37.5, 27.5, PI, 2, 1),             // ← red: dot (38, 28) → cell (20, 10)
                robot(10.0, 40.0, 5.0 * PI / 4.0, 3, 1), // ↙ magenta: dot (10, 15) → (6, 6)
                robot(60.0, 12.0, 7.0 * PI / 4.0, 0, 0), // × dead: dot (60, 43) → (31, 13)
                robot(61.0, 12.0, 0.0, 0, 1),            // → alive: dot (61, 43) → the same cell
            ],
            radius: 1.5,
            metrics: Some(TickMetrics {
                tick: 7,
                alive: 5,
                connected: 2,
                subswarms: 4,
                ..Default::default()
            }),
            mode: Mode::Paused,
            bounds: Some(Bounds {
                x0: 0.0,
                x1: 75.0,
                y0: 0.0,
                y1: 55.0,
            }),
            status: "complete".into(),
            ..Default::default()
        };
        let mut term = Terminal::new(TestBackend::new(40, 20)).unwrap();
        term.draw(|f| render(f, &st)).unwrap();
        let buf = term.backend().buffer().clone();
        let at = |x: u16, y: u16| (buf[(x, y)].symbol().to_string(), buf[(x, y)].fg);
        assert_eq!(at(1, 16), ("→".into(), Color::Green));
        assert_eq!(at(38, 3), ("↑".into(), Color::Yellow));
        assert_eq!(at(20, 10), ("←".into(), Color::Red));
        assert_eq!(at(6, 6), ("↙".into(), Color::Magenta));
        // The live robot at x 61 shares the dead one's cell and is drawn over it.
        assert_eq!(at(31, 13), ("→".into(), Color::Green));
        let row = |y: u16| {
            (0..40)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
        };
        assert!(row(0).contains("tick 7 / 9"), "{}", row(0));
        assert!(row(0).contains("paused"), "{}", row(0));
        assert!(row(1).contains("alive 5/6"), "{}", row(1));
        assert!(row(1).contains("sub-swarms 4"), "{}", row(1));
        // The mapping agrees with the hand arithmetic.
        let vp = Viewport::fit(&st.bounds.unwrap(), Rect::new(1, 3, 38, 14));
        assert_eq!(
            cell(&vp, Rect::new(1, 3, 38, 14), 60.0, 12.0),
            Some((31, 13))
        );
        assert_eq!(cell(&vp, Rect::new(1, 3, 38, 14), 76.0, 12.0), None);

        // Alone, the dead robot shows as ×.
        let mut st2 = st.clone();
        st2.truth.pop();
        term.draw(|f| render(f, &st2)).unwrap();
        let buf = term.backend().buffer();
        assert_eq!(buf[(31, 13)].symbol(), "×");
        assert_eq!(buf[(31, 13)].fg, DEAD);
    }

    #[test]
    fn links_join_robots_within_the_radius_as_braille_between_them() {
        // Two robots 20 units apart on one row, radius 25: the cells between them hold
        // Braille dots; a third robot far away is not linked.
        let st = ViewState {
            truth: vec![
                robot(10.0, 27.0, 0.0, 0, 1),
                robot(30.0, 27.0, PI, 0, 1),
                robot(70.0, 50.0, 0.0, 0, 1),
            ],
            radius: 25.0,
            bounds: Some(Bounds {
                x0: 0.0,
                x1: 75.0,
                y0: 0.0,
                y1: 55.0,
            }),
            ..Default::default()
        };
        assert_eq!(links(&st.truth, st.radius), vec![(0, 1)]);
        let mut term = Terminal::new(TestBackend::new(40, 20)).unwrap();
        term.draw(|f| render(f, &st)).unwrap();
        let buf = term.backend().buffer();
        // Row of y 27: dot 28 → cell row 3 + 7 = 10; x 10 → col 6, x 30 → col 16.
        assert_eq!(buf[(6, 10)].symbol(), "→");
        assert_eq!(buf[(16, 10)].symbol(), "←");
        for x in 8..15 {
            let c = buf[(x, 10)].symbol().chars().next().unwrap();
            assert!(('\u{2800}'..='\u{28ff}').contains(&c), "cell {x}: {c:?}");
        }
    }

    #[test]
    fn fitting_keeps_the_scale_equal_and_the_bounds_inside() {
        let area = Rect::new(0, 0, 50, 10);
        let b = Bounds {
            x0: -3.0,
            x1: 5.0,
            y0: 1.0,
            y1: 2.0,
        };
        let vp = Viewport::fit(&b, area);
        let (dw, dh) = dots(area);
        let sx = (vp.right - vp.left) / dw;
        let sy = (vp.top - vp.bottom) / dh;
        assert!((sx - sy).abs() < 1e-12);
        assert!(vp.left <= b.x0 && vp.right >= b.x1 && vp.bottom <= b.y0 && vp.top >= b.y1);
        // Degenerate: one robot, empty area.
        let one = Bounds::around(&[robot(1.0, 1.0, 0.0, 0, 1)], 0.0).unwrap();
        let vp = Viewport::fit(&one, area);
        assert!(cell(&vp, area, 1.0, 1.0).is_some());
        assert!(cell(&vp, Rect::new(0, 0, 0, 0), 1.0, 1.0).is_none());
        assert!(Bounds::around(&[], 1.0).is_none());
    }
}
