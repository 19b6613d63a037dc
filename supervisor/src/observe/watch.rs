//! `supervisor watch (--recording FILE | --run DIR)`: the live terminal view.
//!
//! It reads a recording file — a finished one, or the one a run is writing (`--run DIR`
//! reads `DIR/recording.swarm`) — and never talks to the run: the run does not wait for
//! it, and when the run goes faster than the view, the view shows the newest tick and
//! skips the rest. Keys: space play/pause, ←/→ step one tick, Home/End first/newest tick
//! (End follows a file that is still growing), +/- (and PageDown/PageUp) seek by a
//! twentieth of the ticks, </> halve/double the playback speed, q (or Esc, Ctrl-C) quits.
//! So do SIGINT, SIGTERM and SIGHUP, and the terminal going away (end of file or a hangup
//! on it, [`keys`]): the quit flags are checked between two bounded waits of the loop.
//!
//! [`view::render`] draws a frame from a [`view::ViewState`] and nothing else; [`App`]
//! turns the file, the clock and the keys into that state; [`main`] and [`LiveView`] run
//! the terminal loop.

pub mod keys;
pub mod view;

use crate::observe::metrics::{centroid, compute, MetricParams, TickMetrics};
use crate::observe::record::Source;
use crate::observe::run_dir::RunDir;
use crate::observe::scene::{Scene, TRAIL};
use crate::usage::UsageError;
use anyhow::{bail, Result};
use clap::Args;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use keys::{Input, Keyboard};
use std::collections::VecDeque;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use view::{Mode, ViewState};

/// `supervisor watch` flags.
#[derive(Args, Debug)]
#[command(group(clap::ArgGroup::new("what").required(true).args(["recording", "run"])))]
pub struct WatchArgs {
    /// Play a recording file (one still being written is followed as it grows).
    #[arg(long, value_name = "FILE")]
    pub recording: Option<PathBuf>,
    /// Follow a run by its output folder (reads DIR/recording.swarm as the run writes it).
    #[arg(long, value_name = "DIR")]
    pub run: Option<PathBuf>,
    /// Playback speed, ticks per second.
    #[arg(long, value_name = "TPS", default_value_t = 30.0)]
    pub speed: f64,
}

/// Opens the live view; returns the exit code. `quit` is set by SIGINT, SIGTERM and
/// SIGHUP (`main.rs`).
pub fn main(args: &WatchArgs, quit: &AtomicBool) -> Result<u8> {
    if !(args.speed.is_finite() && args.speed > 0.0) {
        return Err(UsageError(format!("--speed {}: must be a number > 0", args.speed)).into());
    }
    let (path, label, follow) = match (&args.recording, &args.run) {
        (Some(f), _) => {
            if !f.is_file() {
                let why = if f.exists() {
                    "not a file"
                } else {
                    "no such file"
                };
                return Err(UsageError(format!("--recording {}: {why}", f.display())).into());
            }
            // Refused before the view opens: a file that is not a recording (or cannot be
            // read) is bad input.
            match crate::observe::record::reader::Reader::open(f) {
                Err(e) => {
                    return Err(UsageError(format!("--recording {}: {e}", f.display())).into())
                }
                Ok(Err(e)) => {
                    return Err(UsageError(format!(
                        "--recording {} is not a readable recording: {e}",
                        f.display()
                    ))
                    .into())
                }
                Ok(Ok(_)) => {}
            }
            (f.clone(), f.display().to_string(), false)
        }
        (None, Some(d)) => {
            if !d.is_dir() {
                return Err(UsageError(format!("--run {}: no such folder", d.display())).into());
            }
            if !d.join(RunDir::RECORDING).exists() {
                return follow_metrics(d, quit);
            }
            (
                d.join(RunDir::RECORDING),
                format!("run {}", d.display()),
                true,
            )
        }
        (None, None) => return Err(UsageError("give --recording FILE or --run DIR".into()).into()),
    };
    if !std::io::stdout().is_terminal() {
        // As `run --watch`: bad input, exit 2.
        return Err(
            UsageError("watch needs a terminal (standard output is not one)".into()).into(),
        );
    }
    let mut app = App::new(Source::new(&path), label, follow, args.speed);
    let mut keys = Keyboard::open()?;
    let mut term = ratatui::try_init()?;
    let r = run_loop(&mut app, &mut term, &mut keys, quit, &|| {});
    ratatui::restore();
    r.map(|_| 0)
}

/// A run folder without a recording: what its `metrics.csv` says, one line whenever it
/// grows (checked every 200 ms), until `summary.json` appears (then its reason), a
/// signal, or 10 s without a new row from a run that never wrote its summary. Works in
/// any terminal, or none.
fn follow_metrics(dir: &Path, quit: &AtomicBool) -> Result<u8> {
    let mut out = std::io::stdout();
    writeln!(
        out,
        "{}: no recording (run with --record FILE or --watch to see the robots); following metrics.csv",
        dir.display()
    )?;
    let (mut shown, mut changed) = (None::<u64>, Instant::now());
    loop {
        let run = crate::observe::run_dir::RunDir::new(dir);
        let finished = run.summary().exists();
        if let Some(m) = last_metrics_row(&run.metrics()) {
            if shown != Some(m.tick) {
                shown = Some(m.tick);
                changed = Instant::now();
                writeln!(
                    out,
                    "tick {}: alive {}, connected {}, sub-swarms {}, distance {:.3}",
                    m.tick, m.alive, m.connected, m.subswarms, m.distance
                )?;
            }
        }
        if finished {
            #[derive(serde::Deserialize)]
            struct End {
                reason: crate::observe::output::Reason,
            }
            // A damaged summary, or one from another build, says so, and the follow ends.
            match std::fs::read_to_string(run.summary())
                .map_err(|e| e.to_string())
                .and_then(|t| serde_json::from_str::<End>(&t).map_err(|e| e.to_string()))
            {
                Ok(end) => writeln!(out, "run ended: {}", end.reason)?,
                Err(e) => writeln!(out, "run ended; its summary.json cannot be read: {e}")?,
            }
            return Ok(0);
        }
        if quit.load(Ordering::Relaxed) {
            return Ok(0);
        }
        if changed.elapsed() > Duration::from_secs(10) {
            writeln!(
                out,
                "no new tick for 10 s and no summary.json: the run stopped without ending (killed?)"
            )?;
            return Ok(1);
        }
        std::thread::park_timeout(Duration::from_millis(200));
    }
}

/// The last whole row of a `metrics.csv` (a row being written is skipped). Only the header
/// and the file's last 8 KiB are read: the follower asks five times a second, and a long
/// run's file holds millions of rows.
fn last_metrics_row(path: &Path) -> Option<TickMetrics> {
    use std::io::{BufRead, Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).ok()?;
    let mut header = String::new();
    std::io::BufReader::new(&mut f)
        .read_line(&mut header)
        .ok()?;
    let start = header.len() as u64;
    let from = f.metadata().ok()?.len().saturating_sub(8192).max(start);
    f.seek(SeekFrom::Start(from)).ok()?;
    let mut tail = Vec::new();
    f.read_to_end(&mut tail).ok()?;
    let tail = String::from_utf8_lossy(&tail);
    let whole = &tail[..tail.rfind('\n')?];
    // Read from inside the file, the first line may be cut: only a line after a newline.
    let line = match whole.rfind('\n') {
        Some(i) => &whole[i + 1..],
        None if from == start => whole,
        None => return None,
    };
    let names: Vec<&str> = header.trim_end().split(',').collect();
    let cells: Vec<&str> = line.split(',').collect();
    let num = |n: &str| -> Option<f64> {
        let i = names.iter().position(|c| *c == n)?;
        cells.get(i)?.parse().ok()
    };
    Some(TickMetrics {
        tick: num("tick")? as u64,
        alive: num("alive")? as u32,
        connected: num("connected")? as u32,
        subswarms: num("subswarms")? as u32,
        distance: num("distance")?,
        ..TickMetrics::default()
    })
}

/// The live view of `supervisor run --watch`, on its own thread: it reads the run's
/// recording like `supervisor watch --run` does. Ctrl-C in the view interrupts the run
/// (SIGINT to this process), and so does the terminal going away (SIGHUP); q closes the
/// view, restores the terminal and lets the run go on, printing its progress on one line
/// of standard error until it ends.
pub struct LiveView {
    handle: std::thread::JoinHandle<Result<()>>,
    quit: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
}

impl LiveView {
    /// Opens the view on the recording at `path` (which the run is about to write).
    pub fn start(path: &Path, label: String) -> Result<Self> {
        if !std::io::stdout().is_terminal() {
            bail!("--watch needs a terminal (standard output is not one)");
        }
        let mut keys = Keyboard::open()?;
        let path = path.to_path_buf();
        let quit = Arc::new(AtomicBool::new(false));
        let done = Arc::new(AtomicBool::new(false));
        let (q, d) = (Arc::clone(&quit), Arc::clone(&done));
        let handle = std::thread::Builder::new()
            .name("watch".into())
            .spawn(move || {
                let mut app = App::new(Source::new(&path), label, true, 30.0);
                let mut term = ratatui::try_init()?;
                let signal = |sig| {
                    let _ = nix::sys::signal::kill(nix::unistd::Pid::this(), sig);
                };
                let r = run_loop(&mut app, &mut term, &mut keys, &q, &|| {
                    signal(nix::sys::signal::SIGINT)
                });
                ratatui::restore();
                match r? {
                    Closed::Terminal => signal(nix::sys::signal::SIGHUP),
                    Closed::Key if !q.load(Ordering::Relaxed) => progress(&mut app, &d),
                    Closed::Key | Closed::Interrupt | Closed::Flag => {}
                }
                Ok(())
            })?;
        Ok(Self { handle, quit, done })
    }

    /// Closes the view now (the run was stopped by a signal: nobody waits for a q).
    pub fn close(&self) {
        self.quit.store(true, Ordering::Relaxed);
    }

    /// Tells the view the run is over and waits until the user closes it.
    pub fn wait(self) -> Result<()> {
        self.done.store(true, Ordering::Relaxed);
        match self.handle.join() {
            Ok(r) => r,
            Err(_) => bail!("the watch view panicked"),
        }
    }
}

/// After q in `run --watch`: one line on standard error, rewritten twice a second, with
/// the tick the run has reached, until the run is over (`done`) or standard error fails.
fn progress(app: &mut App, done: &AtomicBool) {
    use std::io::Write;
    let mut err = std::io::stderr();
    let steps = app.source.scenario().map_or(0, |s| s.steps);
    let _ = writeln!(
        err,
        "supervisor: view closed; the run goes on (Ctrl-C stops it), the summary follows when it ends"
    );
    while !done.load(Ordering::Relaxed) {
        app.source.poll(Duration::from_millis(25));
        let tick = app
            .source
            .last_tick()
            .map_or("no tick yet".to_string(), |t| {
                format!("tick {t} of {steps}")
            });
        if write!(err, "\r  {tick}   ")
            .and_then(|()| err.flush())
            .is_err()
        {
            return;
        }
        let until = Instant::now() + Duration::from_millis(500);
        while !done.load(Ordering::Relaxed) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    let _ = writeln!(err);
}

/// Why the loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Closed {
    /// q or Esc.
    Key,
    /// Ctrl-C.
    Interrupt,
    /// The quit flag (a signal, or the caller).
    Flag,
    /// The terminal went away.
    Terminal,
}

fn run_loop(
    app: &mut App,
    term: &mut ratatui::DefaultTerminal,
    keys: &mut Keyboard,
    quit: &AtomicBool,
    on_ctrl_c: &dyn Fn(),
) -> Result<Closed> {
    let mut prev = Instant::now();
    loop {
        if quit.load(Ordering::Relaxed) {
            return Ok(Closed::Flag);
        }
        let now = Instant::now();
        app.step(now - prev);
        prev = now;
        if let Err(e) = term.draw(|f| view::render(f, app.view())) {
            if keys.hung_up() {
                return Ok(Closed::Terminal);
            }
            return Err(e.into());
        }
        let pressed = match keys.wait(Duration::from_millis(33)) {
            Input::Gone => return Ok(Closed::Terminal),
            Input::Keys(k) => k,
        };
        for k in pressed {
            if k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL) {
                on_ctrl_c();
                return Ok(Closed::Interrupt);
            }
            if app.key(k) {
                return Ok(Closed::Key);
            }
        }
    }
}

/// The view's logic: what tick to show, when, and the state to draw it from.
pub struct App {
    source: Source,
    mode: Mode,
    speed: f64,
    pos: f64,
    shown: Option<u64>,
    view: ViewState,
    rates: VecDeque<(u64, u64)>,
    start: Option<Option<(f64, f64)>>,
}

impl App {
    /// An app on `source`; `follow` starts at the newest tick, else it plays from tick 0
    /// at `speed` ticks/s.
    pub fn new(source: Source, label: String, follow: bool, speed: f64) -> Self {
        Self {
            source,
            mode: if follow {
                Mode::Following
            } else {
                Mode::Playing
            },
            speed,
            pos: 0.0,
            shown: None,
            view: ViewState {
                source: label,
                speed,
                ..Default::default()
            },
            rates: VecDeque::new(),
            start: None,
        }
    }

    /// The state to draw.
    pub fn view(&self) -> &ViewState {
        &self.view
    }

    /// The tick shown.
    pub fn shown(&self) -> Option<u64> {
        self.shown
    }

    /// Reads what the file gained, moves the play position by `dt`, loads the tick to show.
    pub fn step(&mut self, dt: Duration) {
        self.source.poll(Duration::from_millis(25));
        let last = self.source.last_tick();
        if let Some(l) = last {
            match self.mode {
                Mode::Following => {
                    self.pos = l as f64;
                    if self.source.finished() {
                        self.mode = Mode::Paused;
                    }
                }
                Mode::Playing => {
                    self.pos += self.speed * dt.as_secs_f64();
                    if self.pos >= l as f64 {
                        self.pos = l as f64;
                        if self.source.finished() {
                            self.mode = Mode::Paused;
                        }
                    }
                }
                Mode::Paused => self.pos = self.pos.min(l as f64),
            }
            self.pos = self.pos.max(0.0);
            let target = self.pos.floor() as u64;
            if self.shown != Some(target) {
                self.show(target);
            }
        }
        self.refresh();
    }

    fn show(&mut self, t: u64) {
        if self.start.is_none() {
            self.start = self.source.load(0).ok().map(|r| centroid(&r.truth));
        }
        let params = self.source.scenario().map_or(
            MetricParams::of(&shared::scenario::Scenario::default()),
            MetricParams::of,
        );
        let start = self.start.flatten();
        // The scene first: it loads the trail's ticks up to `t`, so `t` is then cached.
        let scene = Scene::recorded(&mut self.source, t, TRAIL);
        let (scene, tick, wall_ns, m) = match scene.and_then(|sc| {
            let r = self.source.load(t)?;
            let m = compute(r.header.tick, &r.truth, params, start);
            Ok((sc, r.header.tick, r.wall_ns, m))
        }) {
            Ok(v) => v,
            Err(e) => {
                self.view.status = format!("tick {t}: {e}");
                return;
            }
        };
        match self.rates.back() {
            Some(&(bt, _)) if bt < tick => {}
            _ => self.rates.clear(),
        }
        self.rates.push_back((tick, wall_ns));
        while self.rates.len() > 2 && wall_ns - self.rates[0].1 > 2_000_000_000 {
            self.rates.pop_front();
        }
        let (t0, w0) = self.rates[0];
        self.view.run_rate = if wall_ns > w0 {
            Some((tick - t0) as f64 / ((wall_ns - w0) as f64 / 1e9))
        } else if wall_ns > 0 {
            Some(tick as f64 / (wall_ns as f64 / 1e9))
        } else {
            None
        };
        self.view.scene = Some(scene);
        self.view.tick = Some(tick);
        self.view.metrics = Some(m);
        self.shown = Some(tick);
    }

    fn refresh(&mut self) {
        let v = &mut self.view;
        v.last_tick = self.source.last_tick();
        v.steps = self.source.scenario().map_or(0, |s| s.steps);
        v.mode = self.mode;
        v.speed = self.speed;
        let mut status = self.source.status();
        if self.source.end().is_some() && self.mode != Mode::Playing && self.shown == v.last_tick {
            status.push_str(" — end; q quits");
        }
        v.status = status;
        let upto = self.shown.unwrap_or(0);
        let seen: Vec<&crate::observe::events::Event> = self
            .source
            .events()
            .iter()
            .filter(|e| e.tick <= upto)
            .collect();
        v.events = seen[seen.len().saturating_sub(3)..]
            .iter()
            .map(|e| {
                let who = e.robot.map_or_else(String::new, |r| format!(" robot {r}"));
                format!("{} {}{who} ({})", e.tick, e.kind.name(), e.cause)
            })
            .collect();
    }

    /// Handles a key; `true` to quit.
    pub fn key(&mut self, k: KeyEvent) -> bool {
        let last = self.source.last_tick().unwrap_or(0) as f64;
        let jump = (last / 20.0).max(10.0).floor();
        match k.code {
            KeyCode::Char('q') | KeyCode::Esc => return true,
            KeyCode::Char(' ') => {
                self.mode = match self.mode {
                    Mode::Paused => {
                        if self.pos >= last && self.source.finished() {
                            self.pos = 0.0;
                        }
                        Mode::Playing
                    }
                    Mode::Playing | Mode::Following => Mode::Paused,
                };
            }
            KeyCode::Right => {
                self.mode = Mode::Paused;
                self.pos = (self.pos.floor() + 1.0).min(last);
            }
            KeyCode::Left => {
                self.mode = Mode::Paused;
                self.pos = (self.pos.floor() - 1.0).max(0.0);
            }
            KeyCode::Home => {
                if self.mode == Mode::Following {
                    self.mode = Mode::Paused;
                }
                self.pos = 0.0;
            }
            KeyCode::End => {
                self.pos = last;
                self.mode = if self.source.finished() {
                    Mode::Paused
                } else {
                    Mode::Following
                };
            }
            KeyCode::Char('+') | KeyCode::Char('=') | KeyCode::PageDown => {
                if self.mode == Mode::Following {
                    self.mode = Mode::Paused;
                }
                self.pos = (self.pos.floor() + jump).min(last);
            }
            KeyCode::Char('-') | KeyCode::PageUp => {
                if self.mode == Mode::Following {
                    self.mode = Mode::Paused;
                }
                self.pos = (self.pos.floor() - jump).max(0.0);
            }
            KeyCode::Char('>') | KeyCode::Char('.') => self.speed = (self.speed * 2.0).min(1e6),
            KeyCode::Char('<') | KeyCode::Char(',') => self.speed = (self.speed / 2.0).max(0.25),
            _ => {}
        }
        self.step(Duration::ZERO);
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::record::tests::{summary_for, synthetic, tempdir};
    use crate::observe::record::Recording;
    use crate::observe::sink::TickSink;
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;
    use shared::scenario::Scenario;

    fn press(app: &mut App, code: KeyCode) -> bool {
        app.key(KeyEvent::new(code, KeyModifiers::NONE))
    }

    #[test]
    fn keys_play_pause_step_and_seek_a_recording() {
        let dir = tempdir("app");
        let path = dir.join("r.swarm");
        let s = Scenario {
            robots: 6,
            steps: 199,
            ..Default::default()
        };
        let world = synthetic(6, 200, 2);
        let mut rec = Recording::create(&path, &s).unwrap();
        for (h, t) in &world {
            rec.tick(h, t).unwrap();
        }
        rec.finish(&summary_for(&s, 200)).unwrap();
        let mut app = App::new(Source::new(&path), "r".into(), false, 10.0);
        app.step(Duration::ZERO);
        assert_eq!(app.shown(), Some(0));
        app.step(Duration::from_millis(500));
        assert_eq!(app.shown(), Some(5), "10 ticks/s for half a second");
        press(&mut app, KeyCode::Char(' '));
        app.step(Duration::from_secs(3));
        assert_eq!(app.shown(), Some(5), "paused");
        press(&mut app, KeyCode::Right);
        assert_eq!(app.shown(), Some(6));
        press(&mut app, KeyCode::Left);
        press(&mut app, KeyCode::Left);
        assert_eq!(app.shown(), Some(4));
        press(&mut app, KeyCode::End);
        assert_eq!(app.shown(), Some(199));
        assert!(
            app.view().status.contains("q quits"),
            "{}",
            app.view().status
        );
        press(&mut app, KeyCode::Char('-'));
        assert_eq!(app.shown(), Some(189));
        press(&mut app, KeyCode::Home);
        assert_eq!(app.shown(), Some(0));
        press(&mut app, KeyCode::Char('+'));
        assert_eq!(app.shown(), Some(10));
        press(&mut app, KeyCode::Char('>'));
        press(&mut app, KeyCode::Char(' '));
        app.step(Duration::from_secs(1));
        assert_eq!(app.shown(), Some(30), "20 ticks/s now");
        app.step(Duration::from_secs(100));
        assert_eq!(app.shown(), Some(199), "stops at the end");
        assert_eq!(app.view().mode, Mode::Paused);
        assert_eq!(app.view().metrics.unwrap().tick, 199);
        // It renders.
        let mut term = Terminal::new(TestBackend::new(80, 24)).unwrap();
        term.draw(|f| view::render(f, app.view())).unwrap();
        let top: String = (0..80)
            .map(|x| term.backend().buffer()[(x, 0)].symbol().to_string())
            .collect();
        assert!(top.contains("tick 199 / 199"), "{top}");
        assert!(press(&mut app, KeyCode::Char('q')));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn following_shows_the_newest_tick_of_a_growing_file_and_skips_the_rest() {
        let dir = tempdir("follow");
        let path = dir.join("r.swarm");
        let s = Scenario {
            robots: 4,
            ..Default::default()
        };
        let world = synthetic(4, 500, 4);
        let mut app = App::new(Source::new(&path), "run".into(), true, 30.0);
        app.step(Duration::ZERO);
        assert_eq!(app.shown(), None);
        assert!(app.view().status.starts_with("waiting"));
        let mut rec = Recording::create(&path, &s).unwrap();
        for (h, t) in &world[..100] {
            rec.tick(h, t).unwrap();
        }
        app.step(Duration::from_millis(10));
        assert_eq!(app.shown(), Some(99));
        for (h, t) in &world[100..400] {
            rec.tick(h, t).unwrap();
        }
        app.step(Duration::from_millis(10));
        assert_eq!(app.shown(), Some(399), "jumps to the newest");
        press(&mut app, KeyCode::Char(' '));
        for (h, t) in &world[400..] {
            rec.tick(h, t).unwrap();
        }
        app.step(Duration::from_millis(10));
        assert_eq!(app.shown(), Some(399), "paused");
        press(&mut app, KeyCode::End);
        assert_eq!(app.shown(), Some(499));
        assert_eq!(app.view().mode, Mode::Following);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[cfg(test)]
mod metrics_tail_tests {
    use super::*;

    #[test]
    fn the_last_whole_row_is_found_in_short_and_long_files() {
        let dir = std::env::temp_dir().join(format!("metrics-tail-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("metrics.csv");
        let header = "tick,alive,connected,subswarms,distance\n";
        std::fs::write(&p, header).unwrap();
        assert_eq!(last_metrics_row(&p), None);
        std::fs::write(&p, format!("{header}0,3,3,1,0\n1,3,2,2,0.5\n2,3")).unwrap();
        let m = last_metrics_row(&p).unwrap();
        assert_eq!(
            (m.tick, m.connected, m.subswarms, m.distance),
            (1, 2, 2, 0.5)
        );
        let rows: String = (0..100_000)
            .map(|t| format!("{t},3,3,1,{t}.25\n"))
            .collect();
        std::fs::write(&p, format!("{header}{rows}")).unwrap();
        let m = last_metrics_row(&p).unwrap();
        assert_eq!((m.tick, m.distance), (99_999, 99_999.25));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
