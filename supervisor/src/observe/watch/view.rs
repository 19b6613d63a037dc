//! Drawing one frame of the terminal view from a [`ViewState`]: pure, so it can be tested on
//! ratatui's `TestBackend`.
//!
//! Screen layout: two status lines (tick, play mode, rates; alive, connected, sub-swarms,
//! distance), the map in a box, a line of recent events, and a line of keys and legend.
//!
//! The map draws the tick's [`Scene`], the display list the browser view and the video draw,
//! through a [`CellCamera`]: the scene's [`Camera`] fitted to the scene's bounds padded by
//! [`PAD`], as theirs is, but over the Braille dots of the box's inside (2 × 4 dots a cell,
//! about square) instead of pixels. On their white [`GROUND`], in the scene's order:
//! trails in their robot's colour [`faded`], links in [`LINK`] (Braille lines), then each
//! robot as one bold cell: an arrow by heading octant (→ East, ↑ North, ...) in its
//! sub-swarm's colour, or `×` in [`DEAD`] grey when dead. A cell holds one robot: the dead
//! are drawn first, so a live robot that shares a cell with a dead one shows.

use crate::observe::metrics::TickMetrics;
use crate::observe::scene::{faded, Camera, Scene, DEAD, GROUND, LINK, PAD};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as CanvasLine};
use ratatui::widgets::{Block, Borders, Paragraph};
use ratatui::Frame;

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
    /// The scene of the tick shown.
    pub scene: Option<Scene>,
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
}

impl Default for ViewState {
    fn default() -> Self {
        Self {
            source: String::new(),
            tick: None,
            last_tick: None,
            steps: 0,
            scene: None,
            metrics: None,
            mode: Mode::Paused,
            speed: 30.0,
            run_rate: None,
            status: String::new(),
            events: vec![],
        }
    }
}

/// A character-cell camera: the scene's [`Camera`] with Braille dots for pixels (x right,
/// y down, dot 0 at the area's top-left), and the cell each dot lies in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellCamera {
    /// World → dots.
    pub camera: Camera,
    /// The cells drawn on.
    pub area: Rect,
}

impl CellCamera {
    /// The camera that fits `bounds` (`[x0, y0, x1, y1]`, padded by [`PAD`]) into `area`,
    /// centred, with equal scale on both axes; `None` for an empty area or a bounds box
    /// that is not finite.
    pub fn fit(bounds: [f64; 4], area: Rect) -> Option<Self> {
        if area.width == 0 || area.height == 0 || !bounds.iter().all(|b| b.is_finite()) {
            return None;
        }
        let (dw, dh) = dots(area);
        let camera = Camera::fit(bounds, PAD, dw, dh);
        (camera.scale.is_finite() && camera.scale > 0.0).then_some(Self { camera, area })
    }

    /// The world rectangle the dot grid spans, `([left, right], [bottom, top])`: the bounds
    /// that make ratatui's canvas put a point on the same dot as [`CellCamera::cell`].
    pub fn canvas_bounds(&self) -> ([f64; 2], [f64; 2]) {
        let (dw, dh) = dots(self.area);
        let c = &self.camera;
        (
            [-c.ox / c.scale, (dw - c.ox) / c.scale],
            [(c.oy - dh) / c.scale, c.oy / c.scale],
        )
    }

    /// The cell (column, row) that world point `(x, y)` falls in, if inside: the Braille
    /// dot nearest to it (as the canvas draws lines), then that dot's cell.
    pub fn cell(&self, x: f64, y: f64) -> Option<(u16, u16)> {
        let (dw, dh) = dots(self.area);
        let (px, py) = self.camera.to_px(x, y);
        // The canvas's own test, on its bounds: a hair of rounding either side is inside.
        let eps = 1e-9 * dw.max(dh);
        if !(px >= -eps && px <= dw + eps && py >= -eps && py <= dh + eps) {
            return None;
        }
        let col = ((px.max(0.0).round() as u32) / 2).min(u32::from(self.area.width) - 1) as u16;
        let row = ((py.max(0.0).round() as u32) / 4).min(u32::from(self.area.height) - 1) as u16;
        Some((self.area.x + col, self.area.y + row))
    }
}

/// Dot columns and rows of an area, less one (the spans between the first and last dot).
fn dots(area: Rect) -> (f64, f64) {
    (
        (2.0 * f64::from(area.width) - 1.0).max(1.0),
        (4.0 * f64::from(area.height) - 1.0).max(1.0),
    )
}

/// The arrow for a heading (radians, East 0, counter-clockwise), by octant.
pub fn arrow(heading: f64) -> char {
    const A: [char; 8] = ['→', '↗', '↑', '↖', '←', '↙', '↓', '↘'];
    let o = (heading / std::f64::consts::FRAC_PI_4).round();
    let o = if o.is_finite() { o as i64 } else { 0 };
    A[o.rem_euclid(8) as usize]
}

/// A scene colour as a terminal colour (24-bit).
pub fn rgb(c: [u8; 3]) -> Color {
    Color::Rgb(c[0], c[1], c[2])
}

/// The glyph of dead robots.
pub const DEAD_GLYPH: &str = "×";

fn fmt_rate(r: f64) -> String {
    if r >= 100.0 {
        format!("{r:.0}")
    } else {
        format!("{r:.1}")
    }
}

/// The parts of the screen: two status lines, map box, events line, keys line.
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

/// Draws `scene` into `area` of `frame` (see the module header).
pub fn draw_scene(frame: &mut Frame, scene: &Scene, area: Rect) {
    let Some(cam) = CellCamera::fit(scene.bounds, area) else {
        return;
    };
    let (xb, yb) = cam.canvas_bounds();
    frame.render_widget(
        Canvas::default()
            .background_color(rgb(GROUND))
            .x_bounds(xb)
            .y_bounds(yb)
            .paint(|ctx| {
                for (i, t) in scene.trails.iter().enumerate() {
                    let colour = scene.robots.get(i).map_or(LINK, |r| r.colour);
                    for w in t.windows(2) {
                        ctx.draw(&CanvasLine {
                            x1: w[0][0],
                            y1: w[0][1],
                            x2: w[1][0],
                            y2: w[1][1],
                            color: rgb(faded(colour)),
                        });
                    }
                }
                for &[a, b] in &scene.links {
                    let (Some(p), Some(q)) =
                        (scene.robots.get(a as usize), scene.robots.get(b as usize))
                    else {
                        continue;
                    };
                    ctx.draw(&CanvasLine {
                        x1: p.x,
                        y1: p.y,
                        x2: q.x,
                        y2: q.y,
                        color: rgb(LINK),
                    });
                }
            }),
        area,
    );
    let buf = frame.buffer_mut();
    for pass in [false, true] {
        for m in scene.robots.iter().filter(|m| m.alive == pass) {
            let Some(pos) = cam.cell(m.x, m.y) else {
                continue;
            };
            if let Some(c) = buf.cell_mut(pos) {
                if m.alive {
                    c.set_char(arrow(m.heading));
                } else {
                    c.set_symbol(DEAD_GLYPH);
                }
                c.set_fg(rgb(m.colour)).modifier.insert(Modifier::BOLD);
            }
        }
    }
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
    let robots = st.scene.as_ref().map_or(&[][..], |s| &s.robots[..]);
    let dead = robots.iter().filter(|r| !r.alive).count();
    frame.render_widget(
        Paragraph::new(Line::from(vec![
            Span::raw(format!(
                "alive {}/{}  connected {}  sub-swarms {}  distance {:.3}  dead {dead}   ",
                m.alive,
                robots.len(),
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
    if let Some(scene) = &st.scene {
        draw_scene(frame, scene, inner);
    }
    let events = if st.events.is_empty() {
        "events: none".to_string()
    } else {
        format!("events: {}", st.events.join(" · "))
    };
    frame.render_widget(Paragraph::new(events), ev);
    let legend = vec![
        Span::raw("space play/pause  ←/→ step  home/end  +/- seek  </> speed  q quit   "),
        Span::raw("→ colour: sub-swarm  "),
        Span::styled(
            format!("{DEAD_GLYPH} dead  "),
            Style::default().fg(rgb(DEAD)),
        ),
        Span::styled("⠤ links", Style::default().fg(rgb(LINK))),
    ];
    frame.render_widget(Paragraph::new(Line::from(legend)), keys);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::scene::PALETTE;
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;
    use shared::wire::RobotTruth;
    use std::f64::consts::PI;

    fn robot(x: f64, y: f64, heading: f64, alive: u8) -> RobotTruth {
        RobotTruth {
            x,
            y,
            heading,
            state: 0,
            alive,
            _pad: [0; 6],
        }
    }

    fn draw(st: &ViewState) -> ratatui::buffer::Buffer {
        let mut term = Terminal::new(TestBackend::new(40, 20)).unwrap();
        term.draw(|f| render(f, st)).unwrap();
        term.backend().buffer().clone()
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

    /// The world of the cell tests: robots at the corners of 0.6..74.4 × 0.6..54.4, so
    /// that with the padding the box is 0..75 × 0..55. A 40 × 20 terminal has rows 0-1
    /// status, the map box rows 2-17 (inside: columns 1-38, rows 3-16, i.e. 38 × 14 cells
    /// = 75 × 55 dot spans), row 18 events, row 19 keys: one world unit per dot, so world
    /// (x, y) is dot (round(x), round(55 - y)) and cell (1 + round(x) / 2,
    /// 3 + round(55 - y) / 4).
    fn corners(mut more: Vec<RobotTruth>) -> Vec<RobotTruth> {
        let mut t = vec![robot(0.6, 0.6, 0.0, 1), robot(74.4, 54.4, PI / 2.0, 1)];
        t.append(&mut more);
        t
    }

    #[test]
    fn a_hand_made_scene_is_drawn_at_the_expected_cells_in_its_sub_swarm_colours() {
        let truth = corners(vec![
            robot(37.5, 27.5, PI, 1),             // ← dot (38, 28) → cell (20, 10)
            robot(10.0, 40.0, 5.0 * PI / 4.0, 1), // ↙ dot (10, 15) → cell (6, 6)
            robot(60.0, 12.0, 7.0 * PI / 4.0, 0), // × dead: dot (60, 43) → cell (31, 13)
            robot(61.0, 12.0, 0.0, 1),            // → alive: dot (61, 43), the same cell
        ]);
        let scene = Scene::new(7, &truth, 1.5, vec![]);
        let st = ViewState {
            source: "test".into(),
            tick: Some(7),
            last_tick: Some(9),
            steps: 9,
            scene: Some(scene.clone()),
            metrics: Some(TickMetrics {
                tick: 7,
                alive: 5,
                connected: 2,
                subswarms: 5,
                ..Default::default()
            }),
            status: "complete".into(),
            ..Default::default()
        };
        let buf = draw(&st);
        let at = |x: u16, y: u16| (buf[(x, y)].symbol().to_string(), buf[(x, y)].fg);
        // Each robot alone is its own sub-swarm, numbered by smallest id: the palette in
        // order, the colours the browser and the video use.
        let c = |g: usize| rgb(PALETTE[g]);
        assert_eq!(at(1, 16), ("→".into(), c(0)));
        assert_eq!(at(38, 3), ("↑".into(), c(1)));
        assert_eq!(at(20, 10), ("←".into(), c(2)));
        assert_eq!(at(6, 6), ("↙".into(), c(3)));
        // The live robot at x 61 shares the dead one's cell and is drawn over it.
        assert_eq!(at(31, 13), ("→".into(), c(4)));
        // On the scene's ground, inside the map box only.
        assert_eq!(buf[(2, 4)].bg, rgb(GROUND));
        assert_eq!(buf[(31, 13)].bg, rgb(GROUND));
        assert_ne!(buf[(0, 0)].bg, rgb(GROUND));
        let colours: Vec<Color> = scene.robots.iter().map(|m| rgb(m.colour)).collect();
        assert_eq!(colours, [c(0), c(1), c(2), c(3), rgb(DEAD), c(4)]);
        let row = |y: u16| {
            (0..40)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
        };
        assert!(row(0).contains("tick 7 / 9"), "{}", row(0));
        assert!(row(0).contains("paused"), "{}", row(0));
        assert!(row(1).contains("alive 5/6"), "{}", row(1));
        // The camera agrees with the hand arithmetic.
        let cam = CellCamera::fit(scene.bounds, Rect::new(1, 3, 38, 14)).unwrap();
        assert_eq!(cam.cell(60.0, 12.0), Some((31, 13)));
        assert_eq!(cam.cell(76.0, 12.0), None);
        let ([l, r], [b, t]) = cam.canvas_bounds();
        for (got, want) in [(l, 0.0), (r, 75.0), (b, 0.0), (t, 55.0)] {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }

        // Alone, the dead robot shows as a grey ×.
        let mut alone = truth.clone();
        alone.pop();
        let st2 = ViewState {
            scene: Some(Scene::new(7, &alone, 1.5, vec![])),
            ..st
        };
        let buf = draw(&st2);
        assert_eq!(buf[(31, 13)].symbol(), "×");
        assert_eq!(buf[(31, 13)].fg, rgb(DEAD));
    }

    fn braille(buf: &ratatui::buffer::Buffer, x: u16, y: u16) -> bool {
        let c = buf[(x, y)].symbol().chars().next().unwrap();
        ('\u{2801}'..='\u{28ff}').contains(&c)
    }

    #[test]
    fn links_and_trails_are_braille_in_the_scene_s_colours() {
        // Robots 2 and 3, 20 units apart on the row of y 27 within radius 25, are linked:
        // dot row 28 → cell row 10; x 10 → column 6, x 30 → column 16. Robot 2 has a trail
        // along y 47 (dot row 8 → cell row 5) from x 10 to x 30.
        let truth = corners(vec![robot(10.0, 27.0, 0.0, 1), robot(30.0, 27.0, PI, 1)]);
        let mut trails = vec![vec![]; 4];
        trails[2] = vec![[10.0, 47.0], [20.0, 47.0], [30.0, 47.0]];
        let scene = Scene::new(3, &truth, 25.0, trails);
        assert!(scene.links.contains(&[2, 3]), "{:?}", scene.links);
        let colour = scene.robots[2].colour;
        let st = ViewState {
            scene: Some(scene),
            ..Default::default()
        };
        let buf = draw(&st);
        assert_eq!(buf[(6, 10)].symbol(), "→");
        assert_eq!(buf[(16, 10)].symbol(), "←");
        for x in 8..15 {
            assert!(braille(&buf, x, 10), "link, cell {x}: {:?}", buf[(x, 10)]);
            assert_eq!(buf[(x, 10)].fg, rgb(LINK), "cell {x}");
            assert!(braille(&buf, x, 5), "trail, cell {x}: {:?}", buf[(x, 5)]);
            assert_eq!(buf[(x, 5)].fg, rgb(faded(colour)), "cell {x}");
        }
    }

    #[test]
    fn the_fit_keeps_the_scale_equal_and_the_padded_bounds_inside() {
        let area = Rect::new(0, 0, 50, 10);
        let b = [-3.0, 1.0, 5.0, 2.0];
        let cam = CellCamera::fit(b, area).unwrap();
        let ([l, r], [bot, top]) = cam.canvas_bounds();
        let (dw, dh) = dots(area);
        assert!(
            ((r - l) / dw - (top - bot) / dh).abs() < 1e-12,
            "equal scale"
        );
        let e = 1e-9;
        assert!(l <= b[0] - PAD + e && r >= b[2] + PAD - e, "{l} {r}");
        assert!(
            bot <= b[1] - PAD + e && top >= b[3] + PAD - e,
            "{bot} {top}"
        );
        // Degenerate: one robot, an empty area, bounds that are not finite.
        let cam = CellCamera::fit([1.0, 1.0, 1.0, 1.0], area).unwrap();
        assert!(cam.cell(1.0, 1.0).is_some());
        assert!(CellCamera::fit([1.0; 4], Rect::new(0, 0, 0, 0)).is_none());
        assert!(CellCamera::fit([f64::NAN, 0.0, 1.0, 1.0], area).is_none());
    }
}
