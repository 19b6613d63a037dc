//! What one steady in-process tick costs, piece by piece: the floor under
//! `--transport inproc` at a given fleet size.
//!
//! `cargo run --release -p supervisor --example inproc_floor -- [ROBOTS] [WARM] [REPS]`
//! places ROBOTS robots (default 100,000) as `supervisor run` does (improved, defaults),
//! runs WARM ticks (default 2) of the real medium and controllers so that broadcasts are
//! in flight, then times passes over that one world on the rayon pool, robots in the
//! engine's place order, each REPS times (default 3): the radius queries alone, sensing
//! the neighbours as the engine does (broadcasts left in place), sensing every frame
//! filled as a robot process gets it, sensing frames and deciding every robot on them,
//! and one step of the world. It prints
//! the median CPU seconds (user + system of this process) and wall seconds per pass.

use anyhow::{Context, Result};
use nix::sys::resource::UsageWho;
use radio_medium::{initial_truth, Medium, MediumParams, SenseScratch};
use rayon::prelude::*;
use robot_agent::{Controller, Recall};
use shared::controller_config::ControllerConfig;
use shared::scenario::Scenario;
use shared::wire::{Action, Frame, Neighbour, MAX_NEIGHBOURS};
use std::sync::Mutex;
use std::time::Instant;
use supervisor::scenario::placement::place;

/// No previous frame: only a robot that senses no one asks, and none does here.
struct Forgotten;

impl Recall for Forgotten {
    fn previous(&mut self) -> Option<&Frame> {
        None
    }
}

fn cpu_seconds() -> Result<f64> {
    supervisor::children::process::cpu_seconds(UsageWho::RUSAGE_SELF).context("getrusage")
}

/// Median (CPU s, wall s) of `reps` runs of `pass`.
fn timed(reps: usize, mut pass: impl FnMut()) -> Result<(f64, f64)> {
    let mut runs = Vec::new();
    for _ in 0..reps {
        let (c0, t0) = (cpu_seconds()?, Instant::now());
        pass();
        runs.push((cpu_seconds()? - c0, t0.elapsed().as_secs_f64()));
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Ok((
        median(runs.iter().map(|r| r.0).collect()),
        median(runs.iter().map(|r| r.1).collect()),
    ))
}

fn arg(k: usize, default: u64) -> Result<u64> {
    match std::env::args().nth(k) {
        Some(a) => a
            .parse()
            .with_context(|| format!("argument {k}: {a:?} is not a count")),
        None => Ok(default),
    }
}

fn main() -> Result<()> {
    let s = Scenario {
        robots: arg(1, 100_000)? as u32,
        ..Scenario::default()
    };
    let (warm, reps) = (arg(2, 2)?, arg(3, 3)? as usize);
    let mut medium = Medium::new(MediumParams::from_scenario(&s), initial_truth(&place(&s)));
    let controllers: Vec<Mutex<Box<dyn Controller>>> = (0..s.robots)
        .map(|id| robot_agent::build(&ControllerConfig::for_robot(&s, id)).map(Mutex::new))
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("building a controller: {}", e.last_line))?;
    let decide = |medium: &Medium, tick: u64, order: &[u32]| -> Vec<(u32, Option<Action>)> {
        order
            .par_iter()
            .with_min_len(256)
            .map_init(
                || (Frame::boxed_zeroed(), SenseScratch::default()),
                |(frame, scratch), &id| {
                    medium.sense_with(tick, id, frame, scratch);
                    let mut c = controllers[id as usize].lock().expect("one user per robot");
                    (id, c.try_step_recalling(frame, &mut Forgotten).ok())
                },
            )
            .collect()
    };
    let step = |medium: &mut Medium, decided: Vec<(u32, Option<Action>)>| {
        let mut actions = vec![None; s.robots as usize];
        for (id, a) in decided {
            actions[id as usize] = a;
        }
        medium.step(&actions);
    };
    for tick in 0..warm {
        let order: Vec<u32> = medium.live_by_place().collect();
        let decided = decide(&medium, tick, &order);
        step(&mut medium, decided);
    }
    let order: Vec<u32> = medium.live_by_place().collect();
    let (tick, n) = (warm, order.len() as f64);
    let (mut neighbours, mut heard, mut entries) = (0u64, 0u64, 0u64);
    let mut frame = Frame::boxed_zeroed();
    let mut scratch = SenseScratch::default();
    for &id in &order {
        medium.sense_with(tick, id, &mut frame, &mut scratch);
        neighbours += u64::from(frame.neighbour_count);
        heard += u64::from(frame.broadcast_count);
        entries += frame.broadcasts().iter().map(|b| b.len as u64).sum::<u64>();
    }
    println!(
        "{} live robots, tick {tick}: per frame {:.1} neighbours, {:.1} broadcasts heard, {:.1} heard entries",
        order.len(),
        neighbours as f64 / n,
        heard as f64 / n,
        entries as f64 / n
    );
    let robots = &medium.world().robots;
    let radius = s.radius;
    let report = |what: &str, (cpu, wall): (f64, f64)| {
        println!(
            "{what:<28} {cpu:>7.3} CPU s  {wall:>7.3} wall s  {:>6.2} µs CPU per robot",
            cpu / n * 1e6
        );
    };
    let index = radio_medium::reach::Reach::build(
        order
            .iter()
            .map(|&i| (i, robots[i as usize].x, robots[i as usize].y)),
        radius,
    );
    report(
        "radius queries only",
        timed(reps, || {
            let found: u64 = order
                .par_iter()
                .with_min_len(256)
                .map(|&i| {
                    let me = robots[i as usize];
                    let mut k = 0u64;
                    index.within(me.x, me.y, radius, |j| {
                        let o = robots[j as usize];
                        k += u64::from(
                            j != i && shared::geometry::distance(me.x, me.y, o.x, o.y) <= radius,
                        );
                    });
                    k
                })
                .sum();
            std::hint::black_box(found);
        })?,
    );
    report(
        "sense neighbours (in place)",
        timed(reps, || {
            order.par_iter().with_min_len(256).for_each_init(
                || ([Neighbour::EMPTY; MAX_NEIGHBOURS], SenseScratch::default()),
                |(ns, scratch), &id| {
                    let (kept, _) = medium.sense_neighbours(tick, id, ns, scratch);
                    let heard = ns[..kept]
                        .iter()
                        .filter_map(|n| medium.in_flight(n.id))
                        .count();
                    std::hint::black_box(heard);
                },
            );
        })?,
    );
    report(
        "sense (frames filled)",
        timed(reps, || {
            order.par_iter().with_min_len(256).for_each_init(
                || (Frame::boxed_zeroed(), SenseScratch::default()),
                |(frame, scratch), &id| {
                    medium.sense_with(tick, id, frame, scratch);
                    std::hint::black_box(&frame);
                },
            );
        })?,
    );
    let mut last = Vec::new();
    report(
        "sense + decide",
        timed(reps, || last = decide(&medium, tick, &order))?,
    );
    report(
        "step (move, reindex)",
        timed(1, || step(&mut medium, std::mem::take(&mut last)))?,
    );
    Ok(())
}
