//! The browser view and video export, on the real binaries: `supervisor serve` on an
//! ephemeral loopback port, a real Chromium driven over WebDriver (`chromedriver`), and
//! `supervisor render` to a GIF whose pixels are checked.

use crate::common::*;
use base64::Engine as _;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use supervisor::observe::record::Source;
use supervisor::view::draw::camera_for;
use supervisor::view::runs::scene_of;

/// A child whose first stdout line holds `http://ADDR/`; killed and reaped when dropped.
pub(crate) struct Served {
    pub(crate) child: Child,
    pub(crate) base: String,
}

impl Served {
    pub(crate) fn start(mut c: Command) -> Self {
        c.stderr(Stdio::inherit());
        Self::spawn(c)
    }

    /// [`Served::start`] leaving standard error as `c` has it.
    pub(crate) fn spawn(mut c: Command) -> Self {
        let mut child = c.stdout(Stdio::piped()).spawn().expect("start");
        let out = child.stdout.take().expect("stdout");
        let (tx, rx) = std::sync::mpsc::channel();
        // The rest of stdout is drained by this thread until the child exits.
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if let Some(i) = line.find("http://") {
                    let rest = &line[i..];
                    let end = rest[7..].find('/').map_or(rest.len(), |j| j + 7);
                    let _ = tx.send(rest[..end].to_string());
                }
            }
        });
        let base = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("the server printed its address");
        Self { child, base }
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        // Reaped already: its pid may be another process's now.
        if let Ok(Some(_)) = self.child.try_wait() {
            return;
        }
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(self.child.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        );
        let start = Instant::now();
        while self.child.try_wait().ok().flatten().is_none() {
            if start.elapsed() > Duration::from_secs(20) {
                let _ = self.child.kill();
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

pub(crate) fn http(method: &str, url: &str, body: Option<&Value>) -> (u16, String) {
    let req = ureq::request(method, url).timeout(Duration::from_secs(30));
    let res = match body {
        Some(b) => req.send_json(b.clone()),
        None => req.call(),
    };
    match res {
        Ok(r) => (r.status(), r.into_string().unwrap_or_default()),
        Err(ureq::Error::Status(code, r)) => (code, r.into_string().unwrap_or_default()),
        Err(e) => panic!("{method} {url}: {e}"),
    }
}

pub(crate) fn get_json(url: &str) -> Value {
    let (status, body) = http("GET", url, None);
    assert_eq!(status, 200, "GET {url}: {body}");
    serde_json::from_str(&body).expect("json")
}

/// A recorded inproc run of grid alpha under `root/runs/<id>` (it splits into several
/// sub-swarms, which the colour checks need).
pub(crate) fn recorded_run(root: &Path, id: &str, steps: &str) -> PathBuf {
    let runs = root.join("runs");
    std::fs::create_dir_all(&runs).unwrap();
    let out = runs.join(id);
    let rec = root.join(format!("{id}.swarm"));
    let o = run(&[
        "run",
        "--robots",
        "20",
        "--steps",
        steps,
        "--algorithm",
        "alpha",
        "--transport",
        "inproc",
        "--poses",
        "--record",
        rec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    rec
}

pub(crate) fn serve(runs: &Path) -> Served {
    let mut c = supervisor();
    c.args([
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--runs",
        runs.to_str().unwrap(),
    ]);
    Served::start(c)
}

pub(crate) fn listing(dir: &Path) -> Vec<(PathBuf, u64)> {
    let mut v: Vec<(PathBuf, u64)> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .flat_map(|e| {
            let p = e.path();
            if p.is_dir() {
                listing(&p)
            } else {
                vec![(
                    p.clone(),
                    std::fs::symlink_metadata(&p).map_or(0, |m| m.len()),
                )]
            }
        })
        .collect();
    v.sort();
    v
}

#[test]
fn serve_lists_runs_gives_ticks_as_recorded_and_refuses_bad_requests() {
    let dir = scratch("serve-api");
    recorded_run(&dir, "r1", "60");
    let runs = dir.join("runs");
    let before = listing(&runs);
    let s = serve(&runs);
    let index = get_json(&format!("{}/api/runs", s.base));
    let r1 = &index.as_array().unwrap()[0];
    assert_eq!(r1["id"], "r1");
    assert_eq!(r1["recording"], true);
    assert_eq!(r1["live"], false);
    assert_eq!(r1["reason"], "completed");
    assert_eq!(r1["scenario"]["algorithm"], "alpha");
    assert_eq!(r1["scenario"]["robots"], 20);
    assert_eq!(r1["final"]["tick"], 60);

    // Ticks 10..=12 are the poses the run wrote.
    let ticks = get_json(&format!("{}/api/runs/r1/ticks?from=10&to=12", s.base));
    let ticks = ticks.as_array().unwrap();
    assert_eq!(ticks.len(), 3);
    let poses = csv_rows(&runs.join("r1/poses.csv"));
    for t in ticks {
        let tick = t["tick"].as_u64().unwrap();
        for (i, r) in t["robots"].as_array().unwrap().iter().enumerate() {
            let row = poses
                .iter()
                .find(|p| p[0] == tick.to_string() && p[1] == i.to_string())
                .expect("pose row");
            assert_eq!(r["x"].as_f64().unwrap(), row[2].parse::<f64>().unwrap());
            assert_eq!(r["y"].as_f64().unwrap(), row[3].parse::<f64>().unwrap());
        }
    }
    let scene = get_json(&format!("{}/api/runs/r1/scene?tick=60&trail=5", s.base));
    let final_subswarms = summary(&runs.join("r1"))["final"]["subswarms"].clone();
    assert_eq!(scene["subswarms"], final_subswarms);
    assert_eq!(scene["robots"].as_array().unwrap().len(), 20);
    let metrics = get_json(&format!("{}/api/runs/r1/metrics", s.base));
    assert_eq!(metrics["rows"].as_array().unwrap().len(), 61);

    for (path, status) in [
        ("/api/runs/nope", 404),
        ("/api/runs/nope/ticks?from=0&to=1", 404),
        ("/api/runs/..%2F..%2Fetc", 400),
        ("/api/runs/r1/ticks?from=5&to=2", 400),
        ("/api/runs/r1/ticks?from=0&to=100000", 400),
        ("/api/runs/r1/ticks?from=61&to=61", 416),
        ("/api/runs/r1/scene?tick=1000", 416),
        ("/api/runs/r1/ticks?from=x", 400),
        ("/runs/../../etc/passwd", 404),
        ("/nothing-here", 404),
    ] {
        let (got, body) = http("GET", &format!("{}{path}", s.base), None);
        assert_eq!(got, status, "{path}: {body}");
        if path.starts_with("/api/runs/") && status != 400 || status == 416 {
            let v: Value = serde_json::from_str(&body).expect("an error is JSON");
            assert!(v["error"].as_str().is_some_and(|m| !m.is_empty()), "{path}");
        }
    }
    let (status, page) = http("GET", &format!("{}/runs/r1", s.base), None);
    assert_eq!(status, 200);
    assert!(page.contains("/assets/view.js"));
    drop(s);
    assert_eq!(listing(&runs), before, "the server wrote under --runs");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `chromedriver` and one headless Chromium session; ended and reaped when dropped.
struct Browser {
    driver: Child,
    base: String,
    session: String,
}

impl Browser {
    fn start() -> Self {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let driver = Command::new("chromedriver")
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver (Debian's chromium-driver; .ci/run installs it)");
        let base = format!("http://127.0.0.1:{port}");
        let mut b = Self {
            driver,
            base,
            session: String::new(),
        };
        eventually("chromedriver answers", Duration::from_secs(30), || {
            ureq::get(&format!("{}/status", b.base)).call().is_ok()
        });
        let caps = json!({"capabilities": {"alwaysMatch": {"goog:chromeOptions": {
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                     "--window-size=1100,1000", "--force-device-scale-factor=1"]}}}});
        let (status, body) = http("POST", &format!("{}/session", b.base), Some(&caps));
        assert_eq!(status, 200, "new session: {body}");
        let v: Value = serde_json::from_str(&body).unwrap();
        b.session = v["value"]["sessionId"].as_str().unwrap().to_string();
        b
    }

    fn cmd(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        let url = format!("{}/session/{}{path}", self.base, self.session);
        let (status, text) = http(method, &url, body.as_ref());
        assert_eq!(status, 200, "{method} {path}: {text}");
        serde_json::from_str::<Value>(&text).unwrap()["value"].clone()
    }

    fn open(&self, url: &str) {
        self.cmd("POST", "/url", Some(json!({"url": url})));
    }

    fn js(&self, script: &str) -> Value {
        self.cmd(
            "POST",
            "/execute/sync",
            Some(json!({"script": script, "args": []})),
        )
    }

    fn screenshot(&self) -> (u32, u32, Vec<u8>) {
        let b64 = self.cmd("GET", "/screenshot", None);
        let png = base64::engine::general_purpose::STANDARD
            .decode(b64.as_str().unwrap())
            .unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(png));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        let rgba: Vec<u8> = match info.color_type {
            png::ColorType::Rgba => buf[..info.buffer_size()].to_vec(),
            png::ColorType::Rgb => buf[..info.buffer_size()]
                .chunks(3)
                .flat_map(|c| [c[0], c[1], c[2], 255])
                .collect(),
            other => panic!("screenshot colour type {other:?}"),
        };
        (info.width, info.height, rgba)
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        if !self.session.is_empty() {
            let _ = ureq::delete(&format!("{}/session/{}", self.base, self.session)).call();
        }
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

fn pixel(img: &(u32, u32, Vec<u8>), x: f64, y: f64) -> [u8; 3] {
    let (w, h, data) = img;
    let (x, y) = (
        x.round().clamp(0.0, f64::from(*w - 1)) as u32,
        y.round().clamp(0.0, f64::from(*h - 1)) as u32,
    );
    let i = ((y * w + x) * 4) as usize;
    [data[i], data[i + 1], data[i + 2]]
}

/// The colour of the scene's palette (sub-swarms, dead, links, white, outline) nearest to `p`.
fn nearest_colour(p: [u8; 3]) -> [u8; 3] {
    use supervisor::observe::scene::{DEAD, LINK, PALETTE};
    let d = |c: &[u8; 3]| -> u32 {
        c.iter()
            .zip(p)
            .map(|(a, b)| u32::from(a.abs_diff(b)).pow(2))
            .sum()
    };
    PALETTE
        .iter()
        .chain([DEAD, LINK, [255, 255, 255], [40, 40, 40]].iter())
        .copied()
        .min_by_key(d)
        .unwrap()
}

/// Of the live robots whose marker is not overlapped, the share whose own colour is at
/// their pixel, and the distinct colours found.
fn markers_found(scene: &Value, at: impl Fn(f64, f64) -> [u8; 3]) -> (f64, usize) {
    let robots = scene["robots"].as_array().unwrap();
    let pos = |r: &Value| (r["x"].as_f64().unwrap(), r["y"].as_f64().unwrap());
    let (mut hit, mut total) = (0, 0);
    let mut colours = std::collections::BTreeSet::new();
    for r in robots.iter().filter(|r| r["alive"] == true) {
        let (x, y) = pos(r);
        let crowded = robots
            .iter()
            .any(|o| o["id"] != r["id"] && (pos(o).0 - x).hypot(pos(o).1 - y) < 0.5);
        if crowded {
            continue;
        }
        total += 1;
        let c: Vec<u8> = r["colour"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u8)
            .collect();
        // The nearest of the picture's colours, so a GIF's palette rounding does not count.
        if nearest_colour(at(x, y)) == [c[0], c[1], c[2]] {
            hit += 1;
            colours.insert(c);
        }
    }
    assert!(total >= 4, "too few separate robots to check ({total})");
    (f64::from(hit) / f64::from(total), colours.len())
}

#[test]
fn the_replay_page_draws_each_robot_where_the_recording_puts_it_in_its_sub_swarms_colour() {
    let dir = scratch("serve-browser");
    recorded_run(&dir, "r1", "120");
    let s = serve(&dir.join("runs"));
    let tick = 120;
    let scene = get_json(&format!("{}/api/runs/r1/scene?tick={tick}", s.base));
    assert!(
        scene["subswarms"].as_u64().unwrap() >= 2,
        "the check needs two sub-swarms"
    );
    let b = Browser::start();
    b.open(&format!("{}/runs/r1?tick={tick}", s.base));
    eventually("the page shows the tick", Duration::from_secs(30), || {
        b.js("return window.swarmView && window.swarmView.ready && window.swarmView.tick")
            == json!(tick)
    });
    let view = b.js(
        "const r = document.getElementById('arena').getBoundingClientRect();\
         const c = document.getElementById('chart').getBoundingClientRect();\
         return {cam: window.swarmView.camera, left: r.left, top: r.top,\
                 chart: [c.left, c.top, c.width, c.height], dpr: window.devicePixelRatio,\
                 subswarms: window.swarmView.subswarms};",
    );
    assert_eq!(view["dpr"], 1);
    assert_eq!(view["subswarms"], scene["subswarms"]);
    let img = b.screenshot();
    let cam = &view["cam"];
    let (scale, ox, oy) = (
        cam["scale"].as_f64().unwrap(),
        cam["ox"].as_f64().unwrap(),
        cam["oy"].as_f64().unwrap(),
    );
    let (left, top) = (
        view["left"].as_f64().unwrap(),
        view["top"].as_f64().unwrap(),
    );
    let (share, colours) = markers_found(&scene, |x, y| {
        pixel(&img, left + ox + scale * x, top + oy - scale * y)
    });
    assert!(
        share >= 0.9,
        "only {share:.2} of the robots are drawn in their colour at their place"
    );
    assert!(colours >= 2, "{colours} sub-swarm colour(s) seen");
    // The chart: its 'connected' line (#1f77b4) is drawn.
    let c: Vec<f64> = view["chart"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let mut blue = 0;
    for yy in (c[1] as u32)..((c[1] + c[3]) as u32) {
        for xx in (c[0] as u32..(c[0] + c[2]) as u32).step_by(3) {
            if pixel(&img, f64::from(xx), f64::from(yy)) == [0x1f, 0x77, 0xb4] {
                blue += 1;
            }
        }
    }
    assert!(
        blue > 50,
        "the chart's connected line is missing ({blue} pixels)"
    );
    drop(b);
    drop(s);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The lasting faults of `events.csv`, each start paired with its `fault-end`:
/// (kind, robot, from, to).
fn fault_spans_of(events_csv: &Path) -> Vec<(String, Option<u64>, u64, u64)> {
    let mut r = csv::Reader::from_path(events_csv).unwrap();
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    let mut out = Vec::new();
    for (k, row) in rows.iter().enumerate() {
        if !matches!(&row[3], "partition" | "mute") {
            continue;
        }
        let end = rows[k..]
            .iter()
            .find(|e| &e[3] == "fault-end" && e[4] == row[3] && e[2] == row[2])
            .expect("each fault of the run ends");
        out.push((
            row[3].to_string(),
            row[2].parse().ok(),
            row[0].parse().unwrap(),
            end[0].parse().unwrap(),
        ));
    }
    out
}

#[test]
fn the_run_page_marks_fault_spans_and_radio_drops_on_its_timeline_and_chart() {
    let dir = scratch("serve-faults");
    let runs = dir.join("runs");
    std::fs::create_dir_all(&runs).unwrap();
    let config = dir.join("faults.toml");
    std::fs::write(
        &config,
        "[[faults.schedule]]\nkind = \"partition\"\nline = { x = 0.0 }\nat = 10\nfor = 30\n\
         [[faults.schedule]]\nkind = \"mute\"\nrobots = [3]\nat = 50\nfor = 20\n",
    )
    .unwrap();
    let out = runs.join("f1");
    let o = run(&[
        "run",
        "--robots",
        "20",
        "--steps",
        "80",
        "--transport",
        "inproc",
        "--config",
        config.to_str().unwrap(),
        "--record",
        dir.join("f1.swarm").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let spans = fault_spans_of(&out.join("events.csv"));
    assert_eq!(spans.len(), 2, "{spans:?}");
    let s = serve(&runs);
    let meta = get_json(&format!("{}/api/runs/f1", s.base));
    let served: Vec<(String, Option<u64>, u64, u64)> = meta["faults"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["kind"].as_str().unwrap().to_string(),
                f["robot"].as_u64(),
                f["from"].as_u64().unwrap(),
                f["to"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        served, spans,
        "the run's JSON pairs each fault with its end"
    );
    // Drops per tick, from metrics.csv: the partition loses the broadcasts that cross x = 0.
    let mut m = csv::Reader::from_path(out.join("metrics.csv")).unwrap();
    let h = m.headers().unwrap().clone();
    let col = |n: &str| h.iter().position(|c| c == n).unwrap();
    let (ti, df, db) = (
        col("tick"),
        col("dropped_frames"),
        col("dropped_broadcasts"),
    );
    let drops: Vec<(u64, u64)> = m
        .records()
        .map(|r| {
            let r = r.unwrap();
            let n = |i: usize| r[i].parse::<u64>().unwrap();
            (n(ti), n(df) + n(db))
        })
        .collect();
    let dropped = |t: u64| drops.iter().find(|d| d.0 == t).map_or(0, |d| d.1);
    let (p_from, p_to) = (spans[0].2, spans[0].3);
    let lossy = (p_from + 1..=p_to)
        .find(|&t| dropped(t) > 0)
        .expect("the partition cuts some links");
    let quiet = (1..p_from)
        .find(|&t| (t.saturating_sub(1)..=t + 1).all(|u| dropped(u) == 0))
        .expect("a tick before any fault loses nothing");

    let b = Browser::start();
    b.open(&format!("{}/runs/f1?tick=60", s.base));
    eventually("the page draws its chart", Duration::from_secs(30), || {
        b.js("return !!(window.swarmView && window.swarmView.ready && window.swarmView.chartDrawn && window.swarmView.timeline)")
            == json!(true)
    });
    let g = b.js(
        "const t = document.getElementById('timeline').getBoundingClientRect();\
         const c = document.getElementById('chart').getBoundingClientRect();\
         return {tl: window.swarmView.timeline, t: [t.left, t.top], c: [c.left, c.top, c.height]};",
    );
    let img = b.screenshot();
    let f = |v: &Value| v.as_f64().unwrap();
    let tl = &g["tl"];
    let (left, right, width, t_max) = (
        f(&tl["left"]),
        f(&tl["right"]),
        f(&tl["width"]),
        f(&tl["tMax"]),
    );
    let x_of = |t: u64| left + (width - left - right) * t as f64 / t_max;
    let lane = |name: &str| -> (f64, f64) {
        let l = tl["lanes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|l| l["name"] == name)
            .unwrap_or_else(|| panic!("no {name} lane: {tl}"));
        (f(&l["y"]), f(&l["h"]))
    };
    let (tx, ty) = (f(&g["t"][0]), f(&g["t"][1]));
    let at = |name: &str, t: u64, bottom: bool| {
        let (y, h) = lane(name);
        let yy = if bottom { y + h - 1.0 } else { y + h / 2.0 };
        pixel(&img, tx + x_of(t) + 2.0, ty + yy)
    };
    const BACK: [u8; 3] = [0xf4, 0xf4, 0xf4];
    let (m_from, m_to) = (spans[1].2, spans[1].3);
    assert_eq!(
        at("partition", (p_from + p_to) / 2, false),
        [0x8c, 0x56, 0x4b]
    );
    assert_eq!(at("partition", p_to + 5, false), BACK);
    assert_eq!(at("partition", p_from.saturating_sub(3), false), BACK);
    assert_eq!(at("mute", (m_from + m_to) / 2, false), [0xff, 0x7f, 0x0e]);
    assert_eq!(at("mute", m_from - 3, false), BACK);
    assert_eq!(
        at("drops", lossy, true),
        [0xa0, 0xa0, 0xa0],
        "tick {lossy} lost messages"
    );
    assert_eq!(at("drops", quiet, true), BACK, "tick {quiet} lost none");
    // The chart: the partition's band (its colour at 18 % over white) fills the column of a
    // tick inside it and none outside.
    let band = |t: u64| {
        let (cx, cy, ch) = (f(&g["c"][0]), f(&g["c"][1]), f(&g["c"][2]));
        (0..ch as u32)
            .filter(|&y| {
                let p = pixel(&img, cx + x_of(t) + 2.0, cy + f64::from(y));
                p.iter()
                    .zip([234u8, 225, 223])
                    .all(|(a, b)| a.abs_diff(b) <= 3)
            })
            .count()
    };
    let inside = band((p_from + p_to) / 2);
    assert!(
        inside > 100,
        "the partition's band covers {inside} px of its column"
    );
    assert_eq!(band(p_to + 5), 0, "no band after the partition");
    drop(b);
    drop(s);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_live_view_advances_while_a_run_goes_and_does_not_change_it() {
    let dir = scratch("serve-live");
    let runs = dir.join("runs");
    std::fs::create_dir_all(&runs).unwrap();
    let common = [
        "run",
        "--robots",
        "20",
        "--steps",
        "300",
        "--tick-period-ms",
        "20",
        "--poses",
    ];
    let watched = runs.join("watched");
    // The browser first: on a loaded machine its start can outlast the 6 s run.
    let b = Browser::start();
    let mut c = supervisor();
    c.args(common)
        .args(["--serve", "127.0.0.1:0", "--out", watched.to_str().unwrap()]);
    let served = Served::start(c);
    b.open(&format!("{}/runs/watched", served.base));
    let shown = || {
        b.js("return window.swarmView && window.swarmView.ready ? window.swarmView.tick : null")
            .as_u64()
    };
    let mut first = None;
    eventually(
        "the live page shows a tick",
        Duration::from_secs(60),
        || {
            first = shown();
            first.is_some()
        },
    );
    let first = first.unwrap();
    eventually("the live page advances", Duration::from_secs(60), || {
        shown().is_some_and(|t| t > first + 5)
    });
    drop(b);
    let mut served = served;
    let start = Instant::now();
    let status = loop {
        if let Some(s) = served.child.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the run did not end"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success());
    assert_nothing_left(served.child.id());
    let alone = runs.join("alone");
    assert!(
        run(&[&common[..], &["--out", alone.to_str().unwrap()]].concat())
            .status
            .success()
    );
    assert_eq!(
        std::fs::read(watched.join("poses.csv")).unwrap(),
        std::fs::read(alone.join("poses.csv")).unwrap(),
        "the viewer changed the run"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn render_writes_a_gif_whose_frames_are_the_scenes_of_the_chosen_ticks() {
    let dir = scratch("render");
    let rec = recorded_run(&dir, "r1", "80");
    let gif_path = dir.join("r1.gif");
    let o = run(&[
        "render",
        rec.to_str().unwrap(),
        "--out",
        gif_path.to_str().unwrap(),
        "--from",
        "20",
        "--to",
        "80",
        "--every",
        "20",
        "--size",
        "400x300",
        "--trail",
        "10",
    ]);
    assert!(o.status.success());
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut d = opts
        .read_info(std::fs::File::open(&gif_path).unwrap())
        .unwrap();
    let mut frames = Vec::new();
    while let Some(f) = d.read_next_frame().unwrap() {
        frames.push((f.width, f.height, f.buffer.to_vec()));
    }
    assert_eq!(frames.len(), 4, "ticks 20, 40, 60, 80");
    assert!(frames.iter().all(|f| (f.0, f.1) == (400, 300)));
    // Frame 3 is tick 80: each robot is in its sub-swarm's colour where the scene (the
    // page's drawing) puts it, through render's camera.
    let mut src = Source::new(&rec);
    src.poll(Duration::from_secs(5));
    let scene = scene_of(&mut src, Some(80), 10).unwrap();
    let cam = camera_for(&scene, 400, 300);
    let v = serde_json::to_value(&scene).unwrap();
    let img = (400u32, 300u32, frames[3].2.clone());
    let (share, colours) = markers_found(&v, |x, y| {
        let (px, py) = cam.to_px(x, y);
        pixel(&img, px, py)
    });
    assert!(share >= 0.9, "only {share:.2} of the robots drawn in place");
    assert!(colours >= 2, "{colours} colour(s)");
    // MP4 without ffmpeg on the PATH: refused up front, naming the program.
    let mp4 = dir.join("r1.mp4");
    let o = supervisor()
        .env("PATH", "")
        .args([
            "render",
            rec.to_str().unwrap(),
            "--out",
            mp4.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("`ffmpeg`"));
    assert!(!mp4.exists());
    let missing = run(&[
        "render",
        "nope.swarm",
        "--out",
        dir.join("x.gif").to_str().unwrap(),
    ]);
    assert_eq!(missing.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn render_writes_an_mp4_through_ffmpeg_whose_frames_are_the_scenes_of_the_chosen_ticks() {
    let dir = scratch("render-mp4");
    let rec = recorded_run(&dir, "r1", "80");
    let mp4 = dir.join("r1.mp4");
    let o = run(&[
        "render",
        rec.to_str().unwrap(),
        "--out",
        mp4.to_str().unwrap(),
        "--from",
        "20",
        "--to",
        "80",
        "--every",
        "20",
        "--size",
        "400x300",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Read back by ffmpeg's own prober: one H.264 stream, 400 × 300, ticks 20-80.
    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args([
            "-show_entries",
            "stream=codec_name,width,height,nb_read_frames",
        ])
        .args(["-of", "csv=p=0"])
        .arg(&mp4)
        .output()
        .expect("ffprobe (Debian's ffmpeg; .ci/provision installs it)");
    assert!(probe.status.success(), "{probe:?}");
    assert_eq!(
        String::from_utf8_lossy(&probe.stdout).trim(),
        "h264,400,300,4"
    );
    // The last frame (tick 80) decoded to RGB: the robots in their sub-swarms' colours
    // where the scene puts them (the nearest palette colour, so compression does not count).
    let raw = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(&mp4)
        .args(["-vf", "select=eq(n\\,3)", "-frames:v", "1"])
        .args(["-f", "rawvideo", "-pix_fmt", "rgba", "-"])
        .output()
        .unwrap();
    assert!(raw.status.success(), "{raw:?}");
    assert_eq!(raw.stdout.len(), 400 * 300 * 4);
    let mut src = Source::new(&rec);
    src.poll(Duration::from_secs(5));
    let scene = scene_of(&mut src, Some(80), 20).unwrap();
    let cam = camera_for(&scene, 400, 300);
    let v = serde_json::to_value(&scene).unwrap();
    let img = (400u32, 300u32, raw.stdout);
    let (share, _) = markers_found(&v, |x, y| {
        let (px, py) = cam.to_px(x, y);
        pixel(&img, px, py)
    });
    assert!(share >= 0.9, "only {share:.2} of the robots drawn in place");
    let _ = std::fs::remove_dir_all(&dir);
}
