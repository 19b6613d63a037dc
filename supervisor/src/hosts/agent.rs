//! `supervisor host`: the agent on each extra machine.
//!
//! It listens on QUIC (TLS 1.3 inside) and admits only the supervisor's certificate (see [`crate::hosts::net`]).
//! It starts nothing until a run asks: a start order must be sealed under the run's key,
//! which answers a challenge this agent gave that very requester less than
//! [`CHALLENGE_LIFE`] ago and never took before; later orders must be of that run and
//! numbered above the last. The scenario is validated as `run` validates one, and its
//! robot ids must be the run's. For the run it plays the medium's part on this machine
//! ([`relay`]): it creates the robots' `frame/<id>/0` and `action/<id>/0` services, a
//! doorbell and the lives segment under its own iceoryx2 prefix, starts the `robot-agent` (`robot-agent-python`
//! for a Python controller) next to its own executable for each of its robots (each dies
//! with it), relays frames in and actions out, reports each robot's death as it reaps it
//! (with the traceback when its controller raised), and obeys kill, pause, resume and
//! respawn orders. The run ends on an end order, when the supervisor's side disappears,
//! or when the agent is stopped; then every process and file of the run goes. It serves
//! one run at a time; everything it refuses is logged and counted.

mod relay;
pub use relay::recorder;
mod robots;

use crate::hosts::keys::{host_identity, Credentials};
use crate::hosts::net::{clean, CannotListen};
use crate::hosts::protocol::{
    host_key, open_order, own_cpu_seconds, plain_refusal, seal_challenge, seal_clock, seal_reply,
    valid_name, Challenger, Nonce, Opened, Order, Refusal, Reply, Secret, Start,
};
use anyhow::{anyhow, Context, Result};
use robots::HostRun;
use shared::clock::RobotTiming;
use shared::ipc;
use shared::scenario::Scenario;
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;

/// How long one wait may block before the loop looks at everything again.
const WAKE_BOUND: Duration = Duration::from_millis(20);
/// Orders held for the agent at most (oldest dropped past this).
const ORDER_QUEUE: usize = 16;

/// `CLOCK_MONOTONIC` now, ns.
pub fn monotonic_ns() -> u64 {
    use nix::time::{clock_gettime, ClockId};
    clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
    })
}

fn monotonic_ms() -> u64 {
    monotonic_ns() / 1_000_000
}

/// What `supervisor host` was given.
#[derive(Debug)]
pub struct HostConfig {
    /// The Zenoh endpoint to listen on.
    pub listen: String,
    /// This host's name, as the supervisor's `--host NAME=…` calls it.
    pub name: String,
    /// Its credentials (certificate, key, CA).
    pub creds: Credentials,
    /// The seal key (with `--secret-file` mixed in, when given).
    pub seal: Secret,
}

/// The agent's state between orders.
struct Agent<'a> {
    cfg: &'a HostConfig,
    session: zenoh::Session,
    robot_bin: PathBuf,
    challenger: Arc<Challenger>,
    run: Option<HostRun>,
    refused: u64,
}

/// Runs the agent until SIGTERM or SIGINT.
pub fn serve(cfg: &HostConfig) -> Result<()> {
    ipc::catch_termination();
    raise_open_file_limit();
    let robot_bin = std::env::current_exe()
        .context("locating this executable")?
        .with_file_name("robot-agent");
    if !robot_bin.is_file() {
        anyhow::bail!(
            "no robot-agent next to this executable ({})",
            robot_bin.display()
        );
    }
    let session = crate::hosts::net::listen(&cfg.listen, &cfg.creds)?;
    let challenger = Arc::new(Challenger::new());
    let _clock = clock_queryable(&session, cfg)?;
    let _challenge = challenge_queryable(&session, cfg, &challenger)?;
    let orders = session
        .declare_queryable(host_key(&cfg.name, "order"))
        .with(zenoh::handlers::RingChannel::new(ORDER_QUEUE))
        .wait()
        .map_err(|e| anyhow!("declaring the order queryable: {}", clean(e)))?;
    eprintln!(
        "host {}: listening on {}, waiting for a run",
        cfg.name, cfg.listen
    );
    let mut agent = Agent {
        cfg,
        session,
        robot_bin,
        challenger,
        run: None,
        refused: 0,
    };
    while !ipc::termination_requested() {
        if let Ok(Some(q)) = orders.recv_timeout(WAKE_BOUND) {
            let bytes = q
                .payload()
                .map(|p| p.to_bytes().to_vec())
                .unwrap_or_default();
            let reply = agent.answer(&bytes);
            let _ = q.reply(q.key_expr().clone(), reply).wait();
        }
        agent.watch_run();
    }
    if let Some(r) = agent.run.take() {
        eprintln!("host {}: stopped; ending run {}", cfg.name, r.run);
        r.end(false);
    }
    Ok(())
}

/// Sessions, links and the run's robots' logs each hold descriptors: allow as many as the
/// hard limit lets this process hold.
fn raise_open_file_limit() {
    use nix::sys::resource::{getrlimit, setrlimit, Resource};
    if let Ok((soft, hard)) = getrlimit(Resource::RLIMIT_NOFILE) {
        if soft < hard {
            let _ = setrlimit(Resource::RLIMIT_NOFILE, hard, hard);
        }
    }
}

/// Clock pings: the host's clock, sealed for the ping's nonce.
fn clock_queryable(
    session: &zenoh::Session,
    cfg: &HostConfig,
) -> Result<zenoh::query::Queryable<()>> {
    let (seal, name) = (cfg.seal.clone(), cfg.name.clone());
    session
        .declare_queryable(host_key(&cfg.name, "clock"))
        .callback(move |q| {
            let nonce = q
                .payload()
                .map(|p| p.to_bytes().to_vec())
                .unwrap_or_default();
            if nonce.len() != 16 {
                return;
            }
            let reply = seal_clock(&seal, &name, &nonce, monotonic_ns());
            let _ = q.reply(q.key_expr().clone(), reply).wait();
        })
        .wait()
        .map_err(|e| anyhow!("declaring the clock queryable: {}", clean(e)))
}

/// Challenges: one per query, for the requester's nonce; nothing is kept.
fn challenge_queryable(
    session: &zenoh::Session,
    cfg: &HostConfig,
    challenger: &Arc<Challenger>,
) -> Result<zenoh::query::Queryable<()>> {
    let (seal, name, ch) = (cfg.seal.clone(), cfg.name.clone(), Arc::clone(challenger));
    session
        .declare_queryable(host_key(&cfg.name, "challenge"))
        .callback(move |q| {
            let requester: Option<Nonce> = q
                .payload()
                .and_then(|p| p.to_bytes().as_ref().try_into().ok());
            let Some(requester) = requester else { return };
            let c = ch.issue(&requester, monotonic_ms());
            let _ = q
                .reply(
                    q.key_expr().clone(),
                    seal_challenge(&seal, &name, &requester, &c),
                )
                .wait();
        })
        .wait()
        .map_err(|e| anyhow!("declaring the challenge queryable: {}", clean(e)))
}

impl Agent<'_> {
    fn refuse(&mut self, why: &str) -> Reply {
        self.refused += 1;
        eprintln!(
            "host {}: order refused: {why} ({} refused so far); nothing done",
            self.cfg.name, self.refused
        );
        if let Some(r) = &self.run {
            r.relay.invalid.fetch_add(1, Ordering::Relaxed);
        }
        Reply::Refused(why.into())
    }

    /// The reply to one order's bytes.
    fn answer(&mut self, bytes: &[u8]) -> Vec<u8> {
        match open_order(&self.cfg.seal, &self.cfg.name, bytes) {
            Err(why) => {
                let r = self.refuse(&why.to_string());
                let Reply::Refused(w) = r else { unreachable!() };
                plain_refusal(&w)
            }
            Ok(o) => {
                let (key, run, seq) = (o.key.clone(), o.run.clone(), o.seq);
                let r = match self.obey(o) {
                    Ok(r) => r,
                    Err(why) => self.refuse(&why.to_string()),
                };
                seal_reply(&key, &run, seq, &r)
            }
        }
    }

    /// Carries out one sealed order, or says why not.
    fn obey(&mut self, o: Opened) -> Result<Reply, Refused> {
        if let Order::Start(start) = &o.order {
            return self.start(&o, start);
        }
        let Some(r) = self.run.as_mut() else {
            return Err(Refusal::OtherRun.into());
        };
        if o.run != r.run || o.challenge != r.challenge {
            return Err(Refusal::OtherRun.into());
        }
        if o.seq <= r.seq {
            return Err(Refusal::Replayed.into());
        }
        r.seq = o.seq;
        use nix::sys::signal::Signal;
        Ok(match o.order {
            Order::End => self.end_run(),
            Order::Kill(id) => r.signal(id, Signal::SIGKILL),
            Order::Pause(id) => r.signal(id, Signal::SIGSTOP),
            Order::Resume(id) => r.signal(id, Signal::SIGCONT),
            Order::Respawn(id) => r.respawn(id),
            Order::Start(_) => unreachable!("handled above"),
        })
    }

    fn start(&mut self, o: &Opened, start: &Start) -> Result<Reply, Refused> {
        if o.seq != 0 {
            return Err(Refused::NotFirst);
        }
        self.challenger
            .take(&o.requester, &o.challenge, monotonic_ms())?;
        if let Some(r) = &self.run {
            return Err(Refused::Busy(r.run.clone()));
        }
        let plan = check_start(start)?;
        let r = HostRun::start(
            &self.cfg.name,
            &self.session,
            &self.robot_bin,
            (&o.run, o.challenge.clone(), o.key.clone()),
            start,
            plan,
        )
        .map_err(|e| Refused::CannotStart(format!("{e:#}")))?;
        eprintln!(
            "host {}: run {}: started robots {:?}",
            self.cfg.name, o.run, start.ids
        );
        self.run = Some(r);
        Ok(Reply::Ok)
    }

    fn end_run(&mut self) -> Reply {
        let Some(r) = self.run.take() else {
            return Reply::Refused("no run".into());
        };
        let invalid = r.relay.invalid.load(Ordering::Relaxed);
        let cpu_seconds = own_cpu_seconds() - r.cpu_at_start;
        eprintln!(
            "host {}: run {} ended; {invalid} invalid messages dropped",
            self.cfg.name, r.run
        );
        let trace_messages = r.end(true);
        Reply::Ended {
            invalid,
            cpu_seconds,
            trace_messages,
        }
    }

    /// Reports deaths, and ends the run when the supervisor's side is gone.
    fn watch_run(&mut self) {
        let Some(r) = self.run.as_mut() else { return };
        r.reap_and_report();
        let drops = r.medium.drops();
        if drops > r.link_drops_said {
            r.link_drops_said = drops;
            eprintln!(
                "host {}: run {}: the link to the supervisor dropped and came back ({drops} so far)",
                self.cfg.name, r.run
            );
        }
        if r.medium.lost() {
            eprintln!(
                "host {}: run {}: the supervisor's side is gone; ending the run",
                self.cfg.name, r.run
            );
            if let Some(r) = self.run.take() {
                r.end(false);
            }
        }
    }
}

/// Why an order is refused, as the refusal the requester is told.
#[derive(Debug, thiserror::Error)]
enum Refused {
    /// The order itself is not valid here.
    #[error(transparent)]
    Order(#[from] Refusal),
    /// A start numbered after other orders.
    #[error("a start must be its run's first order")]
    NotFirst,
    /// A start while the named run is served.
    #[error("busy with run {0}")]
    Busy(String),
    /// The start's scenario does not parse or validate.
    #[error("scenario: {0}")]
    Scenario(String),
    /// The start's timing attribute is not readable.
    #[error("{0}")]
    Timing(String),
    /// The start names no robot.
    #[error("ids: empty")]
    NoIds,
    /// The start names a robot twice.
    #[error("ids: a robot named twice")]
    IdTwice,
    /// The start names a robot the run does not have.
    #[error("ids: robot {id} is outside the run's 0..{robots}")]
    IdOutside {
        /// The robot.
        id: u32,
        /// The run's robots.
        robots: u32,
    },
    /// Starting the robots failed.
    #[error("cannot start: {0}")]
    CannotStart(String),
}

/// The scenario and timing of a start order, checked as `run` checks them.
fn check_start(start: &Start) -> Result<(Scenario, RobotTiming), Refused> {
    let s: Scenario =
        serde_json::from_str(&start.scenario).map_err(|e| Refused::Scenario(e.to_string()))?;
    s.validate().map_err(|e| Refused::Scenario(e.to_string()))?;
    let mut timing = RobotTiming::from_attribute(&start.timing).map_err(Refused::Timing)?;
    timing.clock.epoch_ns = timing
        .clock
        .epoch_ns
        .saturating_add_signed(start.clock_offset_ns);
    if start.ids.is_empty() {
        return Err(Refused::NoIds);
    }
    let unique: BTreeSet<u32> = start.ids.iter().copied().collect();
    if unique.len() != start.ids.len() {
        return Err(Refused::IdTwice);
    }
    if let Some(&id) = start.ids.iter().find(|&&i| i >= s.robots) {
        return Err(Refused::IdOutside {
            id,
            robots: s.robots,
        });
    }
    Ok((s, timing))
}

/// `supervisor host`: serve runs on this machine.
#[derive(clap::Args, Debug)]
pub struct HostArgs {
    /// The Zenoh endpoint to listen on, quic/ADDRESS:PORT (open its TCP port to the supervisor's machine).
    #[arg(long, default_value = crate::hosts::protocol::DEFAULT_LISTEN)]
    pub listen: String,
    /// This host's name, as the supervisor's `--host NAME=…` calls it (default: the
    /// machine's hostname).
    #[arg(long)]
    pub name: Option<String>,
    /// The keys folder (from `supervisor keys init`): ca.pem, seal.key, host-NAME.pem and host-NAME.key. Required.
    #[arg(long, value_name = "DIR")]
    pub keys: Option<PathBuf>,
    /// An extra secret sealing orders, the same file as the supervisor's (mode 0600).
    #[arg(long)]
    pub secret_file: Option<PathBuf>,
}

/// Runs `supervisor host`: exit 0 when stopped, 2 on bad arguments.
pub fn main(a: &HostArgs) -> Result<u8> {
    use crate::usage::UsageError;
    let name = match &a.name {
        Some(n) => n.clone(),
        None => std::fs::read_to_string("/proc/sys/kernel/hostname")
            .unwrap_or_default()
            .trim()
            .to_string(),
    };
    if !valid_name(&name) {
        return Err(UsageError(format!(
            "--name {name:?}: letters, digits, '-', '_' and '.' only, 1 to 64 of them"
        ))
        .into());
    }
    crate::hosts::net::check_endpoint(&a.listen)
        .map_err(|e| UsageError(format!("--listen {e}")))?;
    let Some(dir) = &a.keys else {
        return Err(UsageError(
            "--keys: required (the folder `supervisor keys init` wrote, with this host's files)"
                .into(),
        )
        .into());
    };
    let creds = Credentials::load(dir, &host_identity(&name), "--keys")?;
    let extra = a
        .secret_file
        .as_ref()
        .map(|f| Secret::read(f, "--secret-file"))
        .transpose()?;
    let seal = creds.seal.with(extra.as_ref());
    serve(&HostConfig {
        listen: a.listen.clone(),
        name,
        creds,
        seal,
    })
    .map_err(|e| match e.is::<CannotListen>() {
        // The argument's fault.
        true => UsageError(format!("--listen {e:#}")).into(),
        false => e,
    })?;
    Ok(0)
}
