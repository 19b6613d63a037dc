//! The bridge: on the medium's machine, one process per remote host that stands in for
//! that host's robots.
//!
//! For each of them it is the one subscriber of `frame/<id>/<life>` and the one publisher
//! of `action/<id>/<life>`, following each robot's life as the medium moves it on (a
//! respawned robot's hello goes out on the new life's services), and it posts to the
//! run's doorbell as a `robot-agent` would, so the medium and the lockstep protocol do not
//! know the robot is elsewhere ([`relay`]). The
//! medium tells a robot's death from its node `robot-<id>`'s process; the bridge keeps one
//! tiny stand-in process per remote robot holding that node ([`stand_in`]), and kills it
//! when the host reports the robot dead or at once when the supervisor orders a kill
//! (so a remote kill is seen on the tick a local one is). So the medium stays the single
//! owner of truth.
//!
//! The run with the host goes: a QUIC session (the supervisor's certificate), the host's
//! clock from sealed pings, a challenge for this bridge's own nonce, the run's key from
//! it, and the start order sealed under that key; later orders are numbered.
//!
//! The supervisor talks to it over pipes: one JSON [`BridgeInput`] line on stdin, then
//! order lines (`kill 3`, `pause 3`, `resume 3`, `respawn 3`); on stdout it answers
//! `READY …`, `UNREACHABLE <why>`, `REFUSED <why>`, `dead <id>`, `failed <id>` (its
//! controller raised; the traceback is in the run's logs), `lost`, and at the end
//! `ended …` (invalid messages each side dropped, CPU, frames). Closing stdin or SIGTERM
//! ends the run on the host too.

mod input;
mod relay;
pub mod stand_in;

pub use input::BridgeInput;
pub use stand_in::{stand_in_main, StandInArgs};

use crate::hosts::batch::{open_batch, CONTROLLER_ERROR, DEAD, MAX_TRACEBACK};
use crate::hosts::clock::{estimate, Offset};
use crate::hosts::keys::{Credentials, SUPERVISOR};
use crate::hosts::net::{clean, Unreachable};
use crate::hosts::presence::Presence;
use crate::hosts::protocol::{
    host_key, open_challenge, open_clock, own_cpu_seconds, run_key, Nonce, Order, Reply, RunSeal,
    Secret, Start,
};
use anyhow::{anyhow, Context, Result};
use relay::Link;
use shared::ipc;
use shared::scenario::Timing;
use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;
use zenoh::Wait;

/// How long one wait may block before the loop looks at everything again.
const WAKE_BOUND: Duration = Duration::from_millis(20);
/// Clock pings per estimate.
const PINGS: usize = 16;
/// How long a query to the host may take.
const QUERY_TIMEOUT: Duration = Duration::from_secs(5);
/// Death notices held at most.
const DEATH_QUEUE: usize = 256;

fn say(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

/// One query to a host agent: the first reply's payload.
pub fn ask(session: &zenoh::Session, key: &str, payload: Vec<u8>) -> Result<Vec<u8>> {
    ask_within(session, key, payload, QUERY_TIMEOUT)
}

/// [`ask`], waiting up to `timeout`.
fn ask_within(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    timeout: Duration,
) -> Result<Vec<u8>> {
    let replies = session
        .get(key)
        .payload(payload)
        .timeout(timeout)
        .wait()
        .map_err(|e| anyhow!("query {key}: {}", clean(e)))?;
    match replies.recv() {
        Ok(r) => match r.result() {
            Ok(sample) => Ok(sample.payload().to_bytes().to_vec()),
            Err(e) => anyhow::bail!("query {key}: {:?}", e.payload().to_bytes()),
        },
        Err(_) => anyhow::bail!("no answer from the host agent to {key} within {timeout:?}"),
    }
}

/// The host's clock offset from sealed pings (a reply that does not open is dropped and
/// counted).
fn clock_offset(
    session: &zenoh::Session,
    host: &str,
    seal: &Secret,
    invalid: &AtomicU64,
) -> Option<Offset> {
    let mut pairs = Vec::with_capacity(PINGS);
    for _ in 0..PINGS {
        let nonce: Nonce = rand::random();
        let t0 = crate::hosts::agent::monotonic_ns();
        let reply = ask(session, &host_key(host, "clock"), nonce.to_vec());
        let t1 = crate::hosts::agent::monotonic_ns();
        match reply.ok().map(|b| open_clock(seal, host, &nonce, &b)) {
            Some(Some(th)) => pairs.push((t0, th, t1)),
            Some(None) => {
                invalid.fetch_add(1, Ordering::Relaxed);
            }
            None => {}
        }
    }
    estimate(&pairs)
}

/// The run's seal from a fresh challenge for a fresh nonce of ours.
fn challenge(session: &zenoh::Session, host: &str, run: &str, seal: &Secret) -> Result<RunSeal> {
    let requester: Nonce = rand::random();
    let b = ask(session, &host_key(host, "challenge"), requester.to_vec())?;
    let c = open_challenge(seal, host, &requester, &b)
        .context("the host's challenge is not sealed with this keys folder's seal key")?;
    Ok(RunSeal::new(seal, host, run, requester, c))
}

/// Sends sealed orders to the host, each numbered above the last.
struct Orders {
    session: zenoh::Session,
    seal: RunSeal,
    seq: u64,
}

impl Orders {
    fn send(&mut self, order: &Order) -> Result<Reply> {
        self.send_within(order, QUERY_TIMEOUT)
    }

    fn send_within(&mut self, order: &Order, timeout: Duration) -> Result<Reply> {
        let seq = self.seq;
        self.seq += 1;
        let b = ask_within(
            &self.session,
            &host_key(&self.seal.host, "order"),
            self.seal.order(seq, order),
            timeout,
        )?;
        self.seal
            .reply(seq, &b)
            .ok_or_else(|| anyhow!("the host's reply is not sealed for this order"))
    }
}

/// Why a run could not start with the host, as the supervisor is told.
enum NoStart {
    Unreachable(String),
    Refused(String),
}

/// Runs the bridge (the hidden `supervisor bridge`); its own errors go to stderr.
pub fn run() -> Result<()> {
    ipc::catch_termination();
    let mut line = String::new();
    std::io::stdin()
        .lock()
        .read_line(&mut line)
        .context("reading the bridge's input")?;
    let input: BridgeInput = serde_json::from_str(&line).context("the bridge's input")?;
    let creds = Credentials::load(&input.keys, SUPERVISOR, "--keys")?;
    let extra = input
        .secret_file
        .as_ref()
        .map(|f| Secret::read(f, "--secret-file"))
        .transpose()?;
    let seal = creds.seal.with(extra.as_ref());
    let link = Arc::new(Link {
        bell: robot_agent::port::doorbell(&input.prefix, input.robots)?,
        stand_ins: Mutex::new(stand_in::StandIns {
            prefix: input.prefix.clone(),
            exe: std::env::current_exe()?,
            live: BTreeMap::new(),
        }),
        input,
        stop: AtomicBool::new(false),
        invalid: AtomicU64::new(0),
        offset_ns: AtomicU64::new(0),
        relayed: AtomicU64::new(0),
        sent_tick: AtomicU64::new(0),
        sent_batches: AtomicU64::new(0),
        received_batches: AtomicU64::new(0),
    });
    // The frames side first: it learns the run's timing from the medium's services.
    let (timing_tx, timing_rx) = mpsc::channel();
    let (start_tx, start_rx) = mpsc::channel();
    let frames = relay::spawn(&link, move |l| {
        if let Err(e) = relay::frames_out(l, &timing_tx, &start_rx) {
            let _ = timing_tx.send(Err(e));
        }
    });
    let (attribute, timing) = timing_rx
        .recv()
        .map_err(|_| anyhow!("the frame relay ended"))??;
    let time_scale =
        shared::clock::RobotTiming::from_attribute(&attribute).map_or(1.0, |t| t.clock.time_scale);
    let started = start_with_host(&link, &creds, &seal, attribute, timing);
    let mut st = match started {
        Ok(s) => s,
        Err(NoStart::Unreachable(why)) => {
            say(&format!("UNREACHABLE {why}"));
            return stop_early(&link, frames);
        }
        Err(NoStart::Refused(why)) => {
            say(&format!("REFUSED {why}"));
            return stop_early(&link, frames);
        }
    };
    let _ = start_tx.send((st.session.clone(), st.orders.seal.key.clone()));
    let (host, host_watch) = Presence::watch(&st.session, run_key(&link.input.run, "host"), true)
        .map_err(|e| anyhow!("watching the host: {e}"))?;
    let o = link.offset_ns.load(Ordering::Relaxed) as i64;
    say(&format!("READY {o} {}", st.clock));
    let host_gone = serve_orders(&link, &mut st.orders, &st.deaths, &host);
    let (host_invalid, host_cpu) = if host_gone {
        (0, 0.0)
    } else {
        let trace = trace_inbox(&link, &st, time_scale);
        // A traced run's end order is answered once its trace is sent.
        let within = QUERY_TIMEOUT + u32::from(trace.is_some()) * crate::hosts::trace::WAIT;
        match st.orders.send_within(&Order::End, within) {
            Ok(Reply::Ended {
                invalid,
                cpu_seconds,
                trace_messages,
            }) => {
                if let Some((inbox, _sub)) = trace {
                    take_trace(&link, &inbox, trace_messages);
                }
                (invalid, cpu_seconds)
            }
            _ => (0, 0.0),
        }
    };
    link.stop.store(true, Ordering::Relaxed);
    let _ = frames.join();
    let _ = st.actions.join();
    drop(host_watch);
    link.stand_ins
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .close();
    let n = |a: &AtomicU64| a.load(Ordering::Relaxed);
    say(&format!(
        "ended {host_invalid} {} {host_cpu} {} {} {} {} {}",
        n(&link.invalid),
        own_cpu_seconds(),
        n(&link.relayed),
        n(&link.sent_batches),
        n(&link.received_batches),
        host.drops(),
    ));
    let _ = st.session.close().wait();
    Ok(())
}

type TraceSub = zenoh::pubsub::Subscriber<()>;

/// Where the host's trace goes, listening before the end order (the host sends it
/// before it replies), when the run is traced.
fn trace_inbox(
    link: &Link,
    st: &Started,
    time_scale: f64,
) -> Option<(Arc<crate::hosts::trace::Inbox>, TraceSub)> {
    use crate::hosts::trace::{Inbox, Shift, TRACE};
    let input = &link.input;
    let inbox = Arc::new(Inbox {
        dir: input.trace_dir.clone()?,
        host: input.host.clone(),
        traced: input.traced.clone(),
        cap: input.trace_cap,
        key: st.orders.seal.key.clone(),
        shift: Shift {
            offset_ns: link.offset_ns.load(Ordering::Relaxed) as i64,
            time_scale,
        },
        got: Mutex::default(),
        rung: std::sync::Condvar::new(),
    });
    let ib = Arc::clone(&inbox);
    let sub = st
        .session
        .declare_subscriber(run_key(&input.run, TRACE))
        .callback(move |s| ib.take(&s.payload().to_bytes()))
        .wait();
    match sub {
        Ok(sub) => Some((inbox, sub)),
        Err(e) => {
            eprintln!(
                "bridge {}: no trace from the host: {}",
                input.host,
                clean(e)
            );
            None
        }
    }
}

/// Waits for the `n` trace messages the host sent; what was dropped counts as invalid.
fn take_trace(link: &Link, inbox: &crate::hosts::trace::Inbox, n: u64) {
    let came = inbox.wait_for(n);
    let got = inbox.got.lock().unwrap_or_else(|e| e.into_inner());
    if came < n || got.bad_records > 0 || got.dropped > 0 {
        eprintln!(
            "bridge {}: trace: {came} of {n} messages came; {} records were not marks, {} messages or entries dropped",
            link.input.host, got.bad_records, got.dropped
        );
    }
    link.invalid.fetch_add(got.dropped, Ordering::Relaxed);
}

fn stop_early(link: &Link, frames: std::thread::JoinHandle<()>) -> Result<()> {
    link.stop.store(true, Ordering::Relaxed);
    drop(frames);
    Ok(())
}

type Deaths = zenoh::pubsub::Subscriber<zenoh::handlers::RingChannelHandler<zenoh::sample::Sample>>;

/// A run the host accepted.
struct Started {
    session: zenoh::Session,
    orders: Orders,
    deaths: Deaths,
    actions: std::thread::JoinHandle<()>,
    /// `UNCERTAINTY SAMPLES` of the clock estimate.
    clock: String,
    _token: zenoh::liveliness::LivelinessToken,
}

/// Connects, measures the clock, opens the run's seal, starts the action relay and
/// sends the start order.
fn start_with_host(
    link: &Arc<Link>,
    creds: &Credentials,
    seal: &Secret,
    attribute: String,
    timing: Timing,
) -> Result<Started, NoStart> {
    let input = &link.input;
    let session = crate::hosts::net::connect(&input.endpoint, &input.host, creds).map_err(|e| {
        match e.downcast_ref::<Unreachable>() {
            Some(u) => NoStart::Unreachable(u.to_string()),
            None => NoStart::Unreachable(format!("{e:#}")),
        }
    })?;
    let offset = clock_offset(&session, &input.host, seal, &link.invalid);
    if let Some(o) = offset {
        link.offset_ns.store(o.offset_ns as u64, Ordering::Relaxed);
    }
    let run_seal = challenge(&session, &input.host, &input.run, seal).map_err(|e| {
        NoStart::Unreachable(format!(
            "host {} at {}: {e:#} (is `supervisor host --name {}` running there, with this run's keys?)",
            input.host, input.endpoint, input.host
        ))
    })?;
    let key = run_seal.key.clone();
    // Listening before the start order: the robots' hellos follow it at once.
    let (ready_tx, ready_rx) = mpsc::channel();
    let (s, k) = (session.clone(), key.clone());
    let actions = relay::spawn(link, move |l| {
        if let Err(e) = relay::actions_in(l, &s, &k, timing, &ready_tx) {
            eprintln!("bridge {}: action relay: {e:#}", l.input.host);
            let _ = ready_tx.send(Err(e));
        }
    });
    let relay_up = ready_rx
        .recv()
        .map_err(|_| anyhow!("the action relay ended"));
    if let Err(e) = relay_up.and_then(|r| r) {
        return Err(NoStart::Refused(format!("{e:#}")));
    }
    let deaths = session
        .declare_subscriber(run_key(&input.run, DEAD))
        .with(zenoh::handlers::RingChannel::new(DEATH_QUEUE))
        .wait()
        .map_err(|e| NoStart::Refused(format!("subscribing to deaths: {}", clean(e))))?;
    let token = session
        .liveliness()
        .declare_token(run_key(&input.run, "medium"))
        .wait()
        .map_err(|e| NoStart::Refused(format!("declaring the run's presence: {}", clean(e))))?;
    let mut orders = Orders {
        session: session.clone(),
        seal: run_seal,
        seq: 0,
    };
    let start = Order::Start(Start {
        scenario: input.scenario.clone(),
        ids: input.ids.clone(),
        timing: attribute,
        clock_offset_ns: offset.map_or(0, |o| o.offset_ns),
    });
    match orders.send(&start) {
        Ok(Reply::Ok) => {}
        Ok(Reply::Refused(why)) => return Err(NoStart::Refused(why)),
        Ok(other) => return Err(NoStart::Refused(format!("unexpected reply {other:?}"))),
        Err(e) => return Err(NoStart::Unreachable(format!("{e:#}"))),
    }
    let (o_unc, n) = offset.map_or((0, 0), |o| (o.uncertainty_ns, o.samples));
    Ok(Started {
        session,
        orders,
        deaths,
        actions,
        clock: format!("{o_unc} {n}"),
        _token: token,
    })
}

/// Orders from the supervisor until stdin closes; deaths and the host's loss as they
/// come. True when the host was lost.
fn serve_orders(link: &Link, orders: &mut Orders, deaths: &Deaths, host: &Presence) -> bool {
    let (order_tx, order_rx) = mpsc::channel::<Option<String>>();
    std::thread::spawn(move || {
        for l in std::io::stdin().lock().lines() {
            let Ok(l) = l else { break };
            if order_tx.send(Some(l)).is_err() {
                return;
            }
        }
        let _ = order_tx.send(None);
    });
    let mut host_gone = false;
    let mut dead_seq = None;
    let mut drops_said = 0;
    while !ipc::termination_requested() {
        match order_rx.recv_timeout(WAKE_BOUND) {
            Ok(Some(l)) if !host_gone => pass_order(link, orders, &l),
            Ok(None) | Err(mpsc::RecvTimeoutError::Disconnected) => break,
            _ => {}
        }
        while let Ok(Some(s)) = deaths.try_recv() {
            death(
                link,
                &orders.seal.key,
                &s.payload().to_bytes(),
                &mut dead_seq,
            );
        }
        if host.drops() > drops_said {
            drops_said = host.drops();
            tracing::warn!(host = %link.input.host, "the link to the host dropped and came back ({drops_said} so far)");
        }
        if !host_gone && host.lost() {
            host_gone = true;
            // Said first, so the supervisor knows the cause before the medium sees deaths.
            say("lost");
            let mut s = link.stand_ins.lock().unwrap_or_else(|e| e.into_inner());
            let ids: Vec<u32> = s.live.keys().copied().collect();
            for id in ids {
                s.kill(id);
            }
        }
    }
    host_gone
}

fn pass_order(link: &Link, orders: &mut Orders, l: &str) {
    let mut w = l.split_whitespace();
    let order = match (w.next(), w.next().and_then(|v| v.parse::<u32>().ok())) {
        (Some("kill"), Some(id)) => Order::Kill(id),
        (Some("pause"), Some(id)) => Order::Pause(id),
        (Some("resume"), Some(id)) => Order::Resume(id),
        (Some("respawn"), Some(id)) => Order::Respawn(id),
        _ => return,
    };
    if let Order::Kill(id) = order {
        // Dead here at once, as a local robot is at SIGKILL: the medium finds its node
        // gone on the tick it would find a local one's, whatever the link's delay.
        link.stand_ins
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .kill(id);
    }
    match orders.send(&order) {
        Ok(Reply::Ok) => {}
        r => eprintln!("bridge {}: order {l:?}: {r:?}", link.input.host),
    }
}

/// One death notice: checked, then the stand-in goes and the supervisor is told.
fn death(link: &Link, key: &crate::hosts::protocol::RunKey, bytes: &[u8], last: &mut Option<u64>) {
    let input = &link.input;
    let max = crate::hosts::batch::max_batch(1, 1 + MAX_TRACEBACK);
    let batch = match open_batch(key, DEAD, bytes, max) {
        Ok(b) if last.is_none_or(|s| b.seq > s) => b,
        _ => {
            link.invalid.fetch_add(1, Ordering::Relaxed);
            return;
        }
    };
    *last = Some(batch.seq);
    for entry in batch.entries() {
        let Some((id, body)) = entry
            .ok()
            .filter(|(id, b)| input.ids.contains(id) && !b.is_empty())
        else {
            link.invalid.fetch_add(1, Ordering::Relaxed);
            continue;
        };
        let failed = body[0] == CONTROLLER_ERROR;
        if failed {
            if let Some(dir) = &input.log_dir {
                let _ = std::fs::create_dir_all(dir);
                let _ = std::fs::write(robot_agent::process::traceback_path(dir, id), &body[1..]);
            }
        }
        let mut stand_ins = link.stand_ins.lock().unwrap_or_else(|e| e.into_inner());
        if stand_ins.live.contains_key(&id) {
            // Said first, so the supervisor knows the cause before the medium sees the death.
            say(&format!("{} {id}", if failed { "failed" } else { "dead" }));
            stand_ins.kill(id);
        }
    }
}

/// `supervisor bridge` (internal): exit 0 when the run ended, 1 on an error.
pub fn main() -> Result<u8> {
    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL)
        .context("parent-death signal")?;
    run()?;
    Ok(0)
}
