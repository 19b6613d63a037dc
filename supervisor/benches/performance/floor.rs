//! Part 4: the floor, a bare wake-up ping from the bench to N child processes and back,
//! with nothing else done per round: through the run's doorbell (the system's wake-up
//! path and CPU rule, the target) and through one iceoryx2 event service pair per child
//! (the former path, for reference). Also the children's side of both.

use super::common::{
    child_env, child_node, collect_until_all, count_fds, hello_limit, node, retry, service_name,
    warm_then_timed, BellRow, Children, SavedAffinity, CHILD_WAKE, ID_ENV, PARENT_WAKE, PING,
    PREFIX_ENV, SIZE_ENV, STOP,
};
use super::payload_floor::PayloadRow;
use super::plan::Plan;
use super::report::{fmt_rate, verdict, Figures, PartReport, Report, Stats, Targets};
use anyhow::{bail, Context, Result};
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::{CallbackProgression, WaitSetAttachmentId, WaitSetBuilder};
use iceoryx2::waitset::WaitSetRunResult;
use radio_medium::process::ports::DIRECT_UP_TO;
use shared::doorbell::Doorbell;
use shared::ipc::Service;
use shared::scenario::{Affinity, CpuLayout, Scenario, Timing};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;
use std::time::{Duration, Instant};
use supervisor::fleet::affinity::CpuPlan;

/// The iceoryx2-event floor at one N.
pub struct FloorRow {
    pub n: u32,
    pub rounds_per_s: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub startup_s: f64,
    pub recovered: u64,
    pub parent_fds: usize,
}

/// Part 4's rows: the doorbell, payload and iceoryx2-event floors.
#[derive(Default)]
pub struct FloorReport {
    pub floor: Vec<FloorRow>,
    pub bell: Vec<BellRow>,
    /// The payload floor (doorbell + one frame and one action per child per round).
    pub payload: Vec<PayloadRow>,
}

pub fn run(plan: &Plan, report: &mut Report) -> FloorReport {
    let mut out = FloorReport::default();
    for &n in &plan.floor {
        eprintln!("bench: doorbell floor at N = {n}");
        match doorbell_floor(n, plan.floor_secs, report) {
            Ok(b) => {
                eprintln!(
                    "bench:   {} rounds/s, cpu {:?}",
                    fmt_rate(b.rounds_per_s),
                    b.cpu
                );
                out.bell.push(b)
            }
            Err(e) => report.fail(format!("doorbell floor at N = {n}"), e),
        }
        payload_floor(n, plan.sharding, plan, report, &mut out.payload);
        // Its one parent holds 8 fds per child: 2,000 reach the hard limit of 20,000.
        if n > DIRECT_UP_TO {
            eprintln!("bench: iceoryx2-event floor at N = {n}: not run (above {DIRECT_UP_TO})");
            continue;
        }
        eprintln!("bench: iceoryx2-event floor at N = {n}");
        match event_floor(n, plan.floor_secs, report) {
            Ok(f) => {
                eprintln!(
                    "bench:   {} rounds/s, start-up {:.3} s",
                    fmt_rate(f.rounds_per_s),
                    f.startup_s
                );
                out.floor.push(f)
            }
            Err(e) => report.fail(format!("iceoryx2-event floor at N = {n}"), e),
        }
    }
    for &(n, sharding) in &plan.payload_only {
        payload_floor(n, sharding, plan, report, &mut out.payload);
    }
    if let Some(f) = out.floor.iter().max_by_key(|f| f.n) {
        let _ = write!(report.nofile, " The iceoryx2-event floor parent held {} fds at N = {} (one listener socket per child, plus notifier sockets and the epoll fd).", f.parent_fds, f.n);
    }
    // Table 2 shows the event floor's start-up beside the system's (the first row at N).
    for f in out.floor.iter().rev() {
        report.figures.floor_startup_s.insert(f.n, f.startup_s);
    }
    out
}

fn payload_floor(
    n: u32,
    sharding: (u32, u32),
    plan: &Plan,
    report: &mut Report,
    out: &mut Vec<PayloadRow>,
) {
    eprintln!("bench: payload floor at N = {n}");
    match super::payload_floor::payload_floor(n, sharding, plan.floor_secs, report) {
        Ok(p) => {
            eprintln!(
                "bench:   {} rounds/s, {} shards",
                fmt_rate(p.floor.rounds_per_s),
                p.shards
            );
            out.push(p)
        }
        Err(e) => report.fail(format!("payload floor at N = {n}"), e),
    }
}

fn event_floor(n: u32, secs: f64, report: &mut Report) -> Result<FloorRow> {
    let mut kids = Children::new(report);
    let r = event_rounds(n, secs, &mut kids, report);
    kids.finish(report);
    r
}

fn event_rounds(n: u32, secs: f64, kids: &mut Children, report: &mut Report) -> Result<FloorRow> {
    // Start-up as for the real fleet: creating every service, starting every process,
    // every child's hello.
    let t_start = Instant::now();
    let node = node(&kids.prefix)?;
    let mut notifiers: Vec<Notifier<Service>> = Vec::with_capacity(n as usize);
    let mut listeners: Vec<Listener<Service>> = Vec::with_capacity(n as usize);
    for i in 0..n {
        let ping = node
            .service_builder(&service_name(&format!("floor/ping/{i}"))?)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .max_nodes(2)
            .create()?;
        let pong = node
            .service_builder(&service_name(&format!("floor/pong/{i}"))?)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .max_nodes(2)
            .create()?;
        notifiers.push(ping.notifier_builder().create()?);
        listeners.push(pong.listener_builder().create()?);
    }
    let waitset = WaitSetBuilder::new().create::<Service>()?;
    let mut ids = BTreeMap::new();
    let mut guards = Vec::with_capacity(n as usize);
    for (i, l) in listeners.iter().enumerate() {
        let g = waitset.attach_notification(l)?;
        ids.insert(WaitSetAttachmentId::from_guard(&g), i);
        guards.push(g);
    }
    for i in 0..n {
        kids.spawn("floor", i, &[])?;
    }
    let mut answered = vec![false; n as usize];
    // One round: wait until every child with `answered == false` notified.
    let collect = |answered: &mut [bool], limit: Duration, recovered: &mut u64| -> Result<()> {
        let mut pending = answered.iter().filter(|a| !**a).count();
        let start = Instant::now();
        let mut fired = Vec::with_capacity(answered.len());
        while pending > 0 {
            if start.elapsed() > limit {
                bail!(
                    "{pending} of {} children did not answer within {limit:?}",
                    answered.len()
                );
            }
            fired.clear();
            let r = waitset.wait_and_process_once_with_timeout(
                |id| {
                    if let Some(&i) = ids.get(&id) {
                        fired.push(i);
                    }
                    CallbackProgression::Continue
                },
                PARENT_WAKE,
            );
            match r {
                Ok(WaitSetRunResult::TerminationRequest) => bail!("interrupted"),
                Ok(_) => {}
                Err(e) => bail!("waitset: {e:?}"),
            }
            if fired.is_empty() {
                // A timeout: look at everyone still pending (a wake-up can be lost).
                *recovered += 1;
                fired.extend((0..answered.len()).filter(|&i| !answered[i]));
            }
            for &i in &fired {
                let got = listeners[i].try_wait(|_| {})?;
                if got > 0 && !answered[i] {
                    answered[i] = true;
                    pending -= 1;
                }
            }
        }
        Ok(())
    };
    // Hellos: every child up and connected.
    collect(&mut answered, hello_limit(n), &mut 0)?;
    let startup_s = t_start.elapsed().as_secs_f64();
    let parent_fds = count_fds();
    let round = |answered: &mut [bool], recovered: &mut u64| -> Result<()> {
        answered.iter_mut().for_each(|a| *a = false);
        for nt in &notifiers {
            nt.notify_with_custom_event_id(EventId::new(PING))?;
        }
        collect(answered, Duration::from_secs(30), recovered)
    };
    let (rounds_per_s, st, recovered) =
        warm_then_timed(secs, |recovered| round(&mut answered, recovered))?;
    for nt in &notifiers {
        let _ = nt.notify_with_custom_event_id(EventId::new(STOP));
    }
    kids.reap(report);
    drop(guards);
    Ok(FloorRow {
        n,
        rounds_per_s,
        p50_us: st.p50_us,
        p99_us: st.p99_us,
        startup_s,
        recovered,
        parent_fds,
    })
}

/// The doorbell floor: the system's wake-up path and CPU rule without payload or
/// controller. Children are stopped, reaped, the bench's affinity restored and the
/// segment removed whatever happened.
pub fn doorbell_floor(n: u32, secs: f64, report: &mut Report) -> Result<BellRow> {
    let mut kids = Children::new(report);
    // What `affinity = auto` does for a lockstep run of N robots.
    let plan = CpuPlan::for_scenario(&Scenario {
        robots: n,
        ..Scenario::default()
    });
    let restore = SavedAffinity::save().context("reading the bench's CPU affinity")?;
    plan.apply(std::process::id());
    let r = Doorbell::create(&kids.prefix, n)
        .map_err(anyhow::Error::from)
        .and_then(|bell| {
            let r = bell_rounds(n, secs, &bell, &plan, &mut kids);
            // Stop: every child's own word moves, then one ring makes every waiter look.
            for i in 0..n {
                bell.ring_robot(i);
            }
            bell.ring_everyone();
            r
        });
    let prefix = kids.prefix.clone();
    kids.finish(report);
    drop(restore);
    // The run's cleanup must take the doorbell too (its name starts with the prefix).
    let seg = Path::new("/dev/shm").join(shared::doorbell::name(&prefix).trim_start_matches('/'));
    if seg.exists() {
        report.leftovers.push(format!(
            "remove_run_files left the doorbell {}",
            seg.display()
        ));
        let _ = std::fs::remove_file(&seg);
    }
    let (rounds_per_s, st, timeouts) = r?;
    Ok(BellRow {
        n,
        rounds_per_s,
        p50_us: st.p50_us,
        p99_us: st.p99_us,
        timeouts,
        cpu: plan.cpu(),
    })
}

/// Starts the children, waits for their hellos, then times rounds. Returns (rounds/s,
/// round times, parent waits that timed out while measuring).
fn bell_rounds(
    n: u32,
    secs: f64,
    bell: &Doorbell,
    plan: &CpuPlan,
    kids: &mut Children,
) -> Result<(f64, Stats, u64)> {
    let mut answered = vec![false; n as usize];
    // Hellos: each child posts once it has the doorbell open.
    bell.expect(n);
    kids.spawn_robots("bell", n, plan, &mut Vec::new())?;
    collect_posts(bell, &mut answered, hello_limit(n), &mut 0)?;
    let round = |answered: &mut [bool], timeouts: &mut u64| -> Result<()> {
        answered.fill(false);
        bell.expect(n);
        // As the lockstep medium: one ring per group of robots.
        for first in (0..n).step_by(shared::doorbell::GROUP as usize) {
            bell.ring_group_of(first);
        }
        collect_posts(bell, answered, Duration::from_secs(30), timeouts)
    };
    warm_then_timed(secs, |timeouts| round(&mut answered, timeouts))
}

/// The medium's wait: drain the mail, then wait on the medium's word (20 ms bound) until
/// every child not yet `answered` posted; a timeout drains again, like a ring.
fn collect_posts(
    bell: &Doorbell,
    answered: &mut [bool],
    limit: Duration,
    timeouts: &mut u64,
) -> Result<()> {
    collect_until_all(bell, answered, limit, timeouts, |answered| {
        let mut newly = 0;
        bell.take_mail(|id| {
            if let Some(a) = answered.get_mut(id as usize) {
                if !*a {
                    *a = true;
                    newly += 1;
                }
            }
        });
        Ok(newly)
    })
}

/// An iceoryx2-event floor child: one notify per ping; STOP (or a termination request)
/// stops it.
pub fn child_events() -> Result<()> {
    let id: u32 = child_env(ID_ENV)?.parse()?;
    let node = child_node()?;
    let ping_name = service_name(&format!("floor/ping/{id}"))?;
    let pong_name = service_name(&format!("floor/pong/{id}"))?;
    let ping = retry(|| Ok(node.service_builder(&ping_name).event().open()?))?;
    let pong = retry(|| Ok(node.service_builder(&pong_name).event().open()?))?;
    let listener = ping.listener_builder().create()?;
    let notifier = pong.notifier_builder().create()?;
    let waitset = WaitSetBuilder::new().create::<Service>()?;
    let _g = waitset.attach_notification(&listener)?;
    notifier.notify()?; // hello
    loop {
        match waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, CHILD_WAKE)
        {
            Ok(WaitSetRunResult::TerminationRequest) => return Ok(()),
            Ok(_) => {}
            Err(e) => bail!("waitset: {e:?}"),
        }
        let (mut ping, mut stop) = (false, false);
        listener.try_wait(|a| {
            if a.id == EventId::new(STOP) {
                stop = true
            } else {
                ping = true
            }
        })?;
        if stop {
            return Ok(());
        }
        if ping {
            notifier.notify()?;
        }
    }
}

/// A doorbell floor child: one post per move of its group's word (as a lockstep
/// robot); its own word moving (from 0, as created) means stop.
pub fn child_bell() -> Result<()> {
    let id: u32 = child_env(ID_ENV)?.parse()?;
    let n: u32 = child_env(SIZE_ENV)?.parse()?;
    let bell = Doorbell::open(&child_env(PREFIX_ENV)?, n)?;
    // Read before the hello: the parent rings only after every hello.
    let mut seen = bell.group_seq(id);
    bell.post(id); // hello
    loop {
        bell.wait_group(id, seen, robot_agent::process::LOCKSTEP_WAKE_BOUND);
        if bell.robot_seq(id) != 0 {
            return Ok(());
        }
        let now = bell.group_seq(id);
        if now != seen {
            seen = now;
            bell.post(id);
        }
    }
}

impl PartReport for FloorReport {
    fn tables(&self, figures: &Figures, o: &mut String) {
        if self.floor.is_empty() && self.bell.is_empty() {
            return;
        }
        let _ = writeln!(
        o,
        "## 4. The floor: bare wake-up ping 1 → N processes → 1, and the full system against it\n"
    );
        let _ = writeln!(o, "Doorbell floor: one futex segment, `expect(N)` + one ring per group of 32 (`ring_group_of`, as the lockstep medium), each child `post(id)`; parent and children on one CPU when `affinity = auto` pins a lockstep run of N (as the system). The system wakes up this way: its ratio to this floor is the target. Payload floor: the doorbell floor plus one header-only `Frame` sample per child per round on its own `frame/<id>` and one `Action` back on its own `action/<id>` (the medium's port functions, the robot's `RobotPort`, both sides validating), pinned the same way: the transport a tick cannot do without, no sensing, controller, world step or snapshot; it bounds the system when the target is out of reach. Above 1,024 children its parent holds no port: shard processes of 1,024 children each (as the medium's port workers) hold them, the parent publishes each round's tick to every shard and rings its port word, each shard sends its children's frames, rings their groups, takes and validates their actions and counts them in the parent's `arrived` (`post_forwarded`); no action reaches the parent. iceoryx2-event floor: one event service pair per child, WaitSets, no pinning (the former wake-up path), for reference; not run above 1,024 children (its one parent holds 8 fds per child and reached the hard limit of 20,000 at 2,000).\n");
        let _ = writeln!(o, "| N | doorbell floor rounds/s | round p50 µs | round p99 µs | 20 ms timeouts | doorbell floor CPU | system ticks/s | system pinned | doorbell floor / system | ≤ 1.5× | payload floor rounds/s | payload floor shards | payload round p50 µs | payload round p99 µs | payload floor / system | iceoryx2-event floor rounds/s | event round p50 µs | event round p99 µs | lost wake-ups recovered | parent fds | event floor / system |");
        let _ = writeln!(
        o,
        "|---:|---:|---:|---:|---:|---|---:|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
        let mut ns: Vec<u32> = self
            .bell
            .iter()
            .map(|b| b.n)
            .chain(self.payload.iter().map(|p| p.floor.n))
            .chain(self.floor.iter().map(|f| f.n))
            .collect();
        ns.sort_unstable();
        ns.dedup();
        let dash = || "—".to_string();
        for n in ns {
            let sys = figures.iox_tps(n);
            let b = self.bell.iter().find(|b| b.n == n);
            let f = self.floor.iter().find(|f| f.n == n);
            let p = self.payload.iter().find(|p| p.floor.n == n);
            let shards = p.map(|p| p.shards);
            let p = p.map(|p| &p.floor);
            let p_ratio = p.zip(sys).map(|(p, s)| p.rounds_per_s / s);
            let b_ratio = b.zip(sys).map(|(b, s)| b.rounds_per_s / s);
            let f_ratio = f.zip(sys).map(|(f, s)| f.rounds_per_s / s);
            let _ =
            writeln!(
            o,
            "| {n} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            b.map_or(dash(), |b| fmt_rate(b.rounds_per_s)),
            b.map_or(dash(), |b| format!("{:.1}", b.p50_us)),
            b.map_or(dash(), |b| format!("{:.1}", b.p99_us)),
            b.map_or(dash(), |b| b.timeouts.to_string()),
            b.map_or(dash(), |b| cpu_label(b.n, b.cpu)),
            sys.map_or(dash(), fmt_rate),
            figures.system.get(&n).map_or(dash(), |s| s.pinned.clone()),
            b_ratio.map_or(dash(), |r| format!("{r:.1}×")),
            b_ratio.map_or("—", |r| verdict(r <= 1.5)),
            p.map_or(dash(), |p| fmt_rate(p.rounds_per_s)),
            shards.map_or(dash(), |s| if s == 0 { "none (parent)".into() } else { s.to_string() }),
            p.map_or(dash(), |p| format!("{:.1}", p.p50_us)),
            p.map_or(dash(), |p| format!("{:.1}", p.p99_us)),
            p_ratio.map_or(dash(), |r| format!("{r:.1}×")),
            f.map_or(dash(), |f| fmt_rate(f.rounds_per_s)),
            f.map_or(dash(), |f| format!("{:.1}", f.p50_us)),
            f.map_or(dash(), |f| format!("{:.1}", f.p99_us)),
            f.map_or(dash(), |f| f.recovered.to_string()),
            f.map_or(dash(), |f| f.parent_fds.to_string()),
            f_ratio.map_or(dash(), |r| format!("{r:.1}×")),
        );
        }
        let _ = writeln!(o);
    }

    fn targets(&self, figures: &Figures, t: &mut Targets) {
        let worst_floor = self
            .bell
            .iter()
            .filter_map(|f| figures.iox_tps(f.n).map(|s| (f.n, f.rounds_per_s / s)))
            .fold(None, |a: Option<(u32, f64)>, b| {
                if a.is_none_or(|a| b.1 > a.1) {
                    Some(b)
                } else {
                    a
                }
            });
        t.row(
            "full system within 1.5× of the doorbell floor at every N",
            worst_floor.map(|(n, r)| format!("worst {r:.1}× at N = {n}")),
            worst_floor.map(|(_, r)| r <= 1.5),
        );
        let worst_payload = self
            .payload
            .iter()
            .map(|p| &p.floor)
            .filter_map(|p| figures.iox_tps(p.n).map(|s| (p.n, p.rounds_per_s / s)))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        t.row(
        "(bound) full system against the payload floor (doorbell + one frame and one action per robot)",
        worst_payload.map(|(n, r)| format!("worst {r:.1}× at N = {n}")),
        None,
    );
        let worst_event = self
            .floor
            .iter()
            .filter_map(|f| figures.iox_tps(f.n).map(|s| (f.n, f.rounds_per_s / s)))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        t.row(
            "(reference) full system against the iceoryx2-event floor",
            worst_event.map(|(n, r)| format!("worst {r:.1}× at N = {n}")),
            None,
        );
    }
}

/// Where a floor of `n` children ran: its CPU, split by block (`affinity = auto` from
/// [`Affinity::SPLIT_FROM`]), or wherever the scheduler put it.
fn cpu_label(n: u32, cpu: Option<usize>) -> String {
    match (cpu, Affinity::Auto.layout(n, Timing::Lockstep)) {
        (Some(c), _) => format!("CPU {c}"),
        (None, CpuLayout::Split) => "split".into(),
        (None, _) => "not pinned".into(),
    }
}
