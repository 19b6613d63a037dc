//! Part 8: robots on another machine. A network namespace with its own `/dev/shm` stands
//! for the second host (veth link, no added delay), its `supervisor host` reached over
//! Zenoh QUIC with the credentials of `supervisor keys init`. Side by side in one run:
//! lockstep ticks/s of N robots on one host and of N/2 + N/2 split over the two; the CPU
//! the bridge and the host agent spend per relayed frame; and one payload's round trip
//! bench → echo in the namespace → bench over Zenoh QUIC at 64 B, 4 KiB and a full frame
//! (as the bridge encodes it), next to part 5's iceoryx2 + doorbell round trip of the same
//! size when part 4 ran. Both runs again with `--cpu-latency-us 0` (idle CPUs poll
//! instead of halting, on both "machines"), side by side.

use super::common::{stop_child, wait_timeout, CHILD_ENV};
use super::leftovers;
use super::plan::Plan;
use super::report::{median, percentiles, Figures, PartReport, Report, Stats, Targets};
use super::setup::Ctx;
use super::system::SupervisorRun;
use anyhow::{bail, Context, Result};
use std::fmt::Write as _;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use zenoh::Wait;

const PORT: u16 = 7447;
const ECHO_PORT: u16 = 7448;

pub struct HostRow {
    pub n: u32,
    pub one: Vec<f64>,
    pub split: Vec<f64>,
    /// The same with `--cpu-latency-us 0`.
    pub one_held: Vec<f64>,
    pub split_held: Vec<f64>,
    /// µs of CPU per relayed frame: bridge, host agent.
    pub bridge_us: Vec<f64>,
    pub agent_us: Vec<f64>,
    /// Zenoh messages per tick, to the host and back.
    pub per_tick: Vec<(f64, f64)>,
}

pub struct EchoRow {
    pub size: usize,
    /// Measured with the CPU wake-up latency target held at 0 (as `--cpu-latency-us 0`).
    pub held: bool,
    pub zenoh: Stats,
    /// The same payload as one UDP datagram each way over the same link: the kernel's
    /// round trip, under any transport.
    pub udp: Stats,
}

/// A network namespace linked to this one, deleted on drop.
struct Machine {
    ns: String,
    link: String,
    addr: String,
    agent: Option<Child>,
}

fn ip(args: &[&str]) -> Result<()> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .context("running ip (iproute2)")?;
    if !out.status.success() {
        bail!(
            "ip {}: {} (part 8 needs root for network namespaces)",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(())
}

impl Machine {
    fn new() -> Result<Self> {
        let pid = std::process::id();
        let (ns, link, peer) = (
            format!("swb{pid}n"),
            format!("swb{pid}v"),
            format!("swb{pid}p"),
        );
        let net = free_subnet()?;
        let m = Self {
            ns: ns.clone(),
            link: link.clone(),
            addr: format!("10.{net}.2"),
            agent: None,
        };
        ip(&["netns", "add", &ns])?;
        ip(&["link", "add", &link, "type", "veth", "peer", "name", &peer])?;
        ip(&["link", "set", &peer, "netns", &ns])?;
        ip(&["addr", "add", &format!("10.{net}.1/24"), "dev", &link])?;
        ip(&["link", "set", &link, "up"])?;
        ip(&[
            "-n",
            &ns,
            "addr",
            "add",
            &format!("{}/24", m.addr),
            "dev",
            &peer,
        ])?;
        ip(&["-n", &ns, "link", "set", &peer, "up"])?;
        ip(&["-n", &ns, "link", "set", "lo", "up"])?;
        Ok(m)
    }

    /// `cmd` inside, with a private `/dev/shm`.
    fn command(&self, script: &str) -> Command {
        let mut c = Command::new("ip");
        c.args([
            "netns",
            "exec",
            &self.ns,
            "unshare",
            "--mount",
            "--propagation",
            "private",
        ])
        .args([
            "sh",
            "-c",
            &format!("mount -t tmpfs tmpfs /dev/shm && exec {script}"),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null());
        c
    }
}

/// `X.Y` of a 10.X.Y.0/24 no interface here has, from this process's id (the tests take
/// theirs from 10.20 to 10.219; this takes 10.230 and up).
fn free_subnet() -> Result<String> {
    let out = Command::new("ip").args(["-o", "-4", "addr"]).output()?;
    let used = String::from_utf8_lossy(&out.stdout).to_string();
    let start = std::process::id() % (20 * 256);
    (0..20 * 256)
        .map(|k| (start + k) % (20 * 256))
        .map(|i| format!("{}.{}", 230 + i / 256, i % 256))
        .find(|n| !used.contains(&format!(" 10.{n}.")))
        .context("no free 10.x.y.0/24 for the host")
}

impl Drop for Machine {
    fn drop(&mut self) {
        if let Some(mut a) = self.agent.take() {
            let _ = a.kill();
            let _ = a.wait();
        }
        let _ = Command::new("ip")
            .args(["link", "del", &self.link])
            .stderr(Stdio::null())
            .status();
        let _ = Command::new("ip")
            .args(["netns", "del", &self.ns])
            .stderr(Stdio::null())
            .status();
    }
}

/// Part 8's rows: one host against two, and the Zenoh round trips.
#[derive(Default)]
pub struct HostsReport {
    pub hosts: Vec<HostRow>,
    pub host_echo: Vec<EchoRow>,
}

pub fn run(plan: &Plan, ctx: &Ctx, report: &mut Report) -> HostsReport {
    let mut out = HostsReport::default();
    if let Err(e) = measure(plan, ctx, report, &mut out) {
        report.fail("hosts part".into(), e);
    }
    out
}

fn measure(plan: &Plan, ctx: &Ctx, report: &mut Report, out: &mut HostsReport) -> Result<()> {
    let mut m = Machine::new()?;
    let keys = ctx.scratch.join("host-keys");
    let _ = std::fs::remove_dir_all(&keys);
    supervisor::hosts::keys::init(&keys, &["b".into()], 1)?;
    let log = ctx.scratch.join("host-agent.log");
    let mut c = m.command(&format!(
        "'{}' host --listen quic/{}:{PORT} --name b --keys '{}'",
        ctx.bins.join("supervisor").display(),
        m.addr,
        keys.display()
    ));
    c.stderr(std::fs::File::create(&log)?);
    m.agent = Some(c.spawn().context("starting the host agent")?);
    let t0 = Instant::now();
    while !std::fs::read_to_string(&log)?.contains("waiting for a run") {
        if t0.elapsed() > Duration::from_secs(20) {
            bail!(
                "the host agent did not come up: {}",
                std::fs::read_to_string(&log)?
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    for &n in &plan.hosts {
        eprintln!("bench: {n} robots on one host and split over two");
        let mut row = HostRow {
            n,
            one: vec![],
            split: vec![],
            one_held: vec![],
            split_held: vec![],
            bridge_us: vec![],
            agent_us: vec![],
            per_tick: vec![],
        };
        let host = format!("b=quic/{}:{PORT}:{}", m.addr, n / 2);
        for _ in 0..plan.reps {
            match lockstep(ctx, n, plan.hosts_steps, None, false, report) {
                Ok((tps, _)) => row.one.push(tps),
                Err(e) => report.fail(format!("hosts part, one host, N = {n}"), e),
            }
            match lockstep(
                ctx,
                n,
                plan.hosts_steps,
                Some((&host, &keys)),
                false,
                report,
            ) {
                Ok((tps, h)) => {
                    row.split.push(tps);
                    let ticks = (plan.hosts_steps + 1) as f64;
                    let count = |k: &str| h[k].as_f64().unwrap_or(f64::NAN) / ticks;
                    row.per_tick
                        .push((count("messages_to_host"), count("messages_from_host")));
                    let frames = h["frames_relayed"].as_f64().unwrap_or(0.0).max(1.0);
                    row.bridge_us
                        .push(h["bridge_cpu_seconds"].as_f64().unwrap_or(f64::NAN) * 1e6 / frames);
                    row.agent_us
                        .push(h["host_cpu_seconds"].as_f64().unwrap_or(f64::NAN) * 1e6 / frames);
                }
                Err(e) => report.fail(format!("hosts part, split, N = {n}"), e),
            }
            match lockstep(ctx, n, plan.hosts_steps, None, true, report) {
                Ok((tps, _)) => row.one_held.push(tps),
                Err(e) => report.fail(format!("hosts part, one host held, N = {n}"), e),
            }
            match lockstep(ctx, n, plan.hosts_steps, Some((&host, &keys)), true, report) {
                Ok((tps, _)) => row.split_held.push(tps),
                Err(e) => report.fail(format!("hosts part, split held, N = {n}"), e),
            }
        }
        out.hosts.push(row);
    }
    echo(plan, ctx, &m, &keys, &mut out.host_echo)
}

/// ticks/s of one lockstep run, and its `hosts[0]` when split.
fn lockstep(
    ctx: &Ctx,
    n: u32,
    steps: u64,
    host: Option<(&str, &std::path::Path)>,
    held: bool,
    report: &mut Report,
) -> Result<(f64, serde_json::Value)> {
    let mut run = SupervisorRun::start(
        ctx,
        n,
        steps,
        "iceoryx2",
        &format!("hosts-{n}"),
        report,
        |c| {
            if let Some((h, k)) = host {
                c.args(["--host", h, "--keys"]).arg(k);
            }
            if held {
                c.args(["--cpu-latency-us", "0"]);
            }
        },
    )?;
    let limit = Duration::from_secs(300);
    let Some(status) = wait_timeout(&mut run.child, limit)? else {
        stop_child(&mut run.child, Duration::from_secs(10));
        bail!("supervisor overran {limit:?}");
    };
    leftovers::check_run(run.pid, report);
    if !status.success() {
        bail!("supervisor exited with {status}: {}", run.stderr());
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.out.join("summary.json"))?)?;
    run.remove_files();
    if s["reason"] != "completed" || s["deadline_misses"] != 0 {
        bail!(
            "run ended with reason {} and {} deadline misses",
            s["reason"],
            s["deadline_misses"]
        );
    }
    Ok((
        s["ticks_per_second"].as_f64().context("ticks_per_second")?,
        s["hosts"][0].clone(),
    ))
}

/// The size of the largest one-frame batch the bridge sends: every neighbour, every
/// broadcast entry, each broadcast from another sender.
fn full_frame_bytes() -> usize {
    supervisor::hosts::batch::max_frame_batch(1)
}

fn echo(
    plan: &Plan,
    ctx: &Ctx,
    m: &Machine,
    keys: &std::path::Path,
    out: &mut Vec<EchoRow>,
) -> Result<()> {
    use supervisor::hosts::keys::{Credentials, SUPERVISOR};
    let exe = std::env::current_exe()?;
    let mut c = m.command(&format!("'{}'", exe.display()));
    let endpoint = format!("quic/{}:{ECHO_PORT}", m.addr);
    c.env(CHILD_ENV, "hosts-echo")
        .env("SWARM_BENCH_ECHO", &endpoint)
        .env("SWARM_BENCH_ECHO_KEYS", keys)
        .stderr(Stdio::inherit());
    let mut child = c.spawn().context("starting the echo")?;
    let creds = Credentials::load(keys, SUPERVISOR, "keys")?;
    let r = (|| -> Result<()> {
        let session = supervisor::hosts::net::connect(&endpoint, "b", &creds).or_else(|_| {
            std::thread::sleep(Duration::from_millis(500));
            supervisor::hosts::net::connect(&endpoint, "b", &creds)
        })?;
        let pong = session
            .declare_subscriber("swarm/bench/pong")
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        // Express, as the link's frames and actions go.
        let ping = session
            .declare_publisher("swarm/bench/ping")
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        // A put goes only where a subscriber is known: until the two sides' declarations
        // have crossed, pings are dropped, so ping until the first pong comes back.
        let first = Instant::now();
        loop {
            ping.put(vec![0x5au8; 64])
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            if let Ok(Some(_)) = pong.recv_timeout(Duration::from_millis(100)) {
                break;
            }
            if first.elapsed() > Duration::from_secs(10) {
                bail!("no echo within 10 s of connecting");
            }
        }
        while let Ok(Some(_)) = pong.try_recv() {}
        for (held, size) in [false, true]
            .into_iter()
            .flat_map(|h| [64, 4096, full_frame_bytes()].map(|s| (h, s)))
        {
            // The whole machine's target, so the echo's side too, as a run's would be.
            let _latency = held
                .then(|| shared::cpu_latency::CpuLatency::hold(0))
                .transpose()
                .context("holding the CPU wake-up latency target at 0")?;
            let payload = vec![0x5au8; size];
            let mut times = Vec::with_capacity(plan.frame_round_trips);
            let warm = plan.frame_round_trips / 10 + 1;
            for k in 0..plan.frame_round_trips + warm {
                let t0 = Instant::now();
                ping.put(payload.clone())
                    .wait()
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
                match pong.recv_timeout(Duration::from_secs(2)) {
                    Ok(Some(_)) => {}
                    _ => bail!("no echo within 2 s at {size} B"),
                }
                if k >= warm {
                    times.push(t0.elapsed().as_nanos() as u64);
                }
            }
            out.push(EchoRow {
                size,
                held,
                zenoh: percentiles(&mut times),
                udp: udp_echo(&m.addr, size, plan.frame_round_trips)?,
            });
        }
        let _ = session.close().wait();
        Ok(())
    })();
    let _ = child.kill();
    let _ = child.wait();
    let _ = ctx;
    r
}

/// Round trips of one `size`-byte datagram to the echo's UDP port at `addr`.
fn udp_echo(addr: &str, size: usize, n: usize) -> Result<Stats> {
    let sock = std::net::UdpSocket::bind("0.0.0.0:0")?;
    sock.connect((addr, ECHO_PORT + 1))?;
    sock.set_read_timeout(Some(Duration::from_millis(200)))?;
    let payload = vec![0x5au8; size];
    let mut back = vec![0u8; size + 1];
    let mut times = Vec::with_capacity(n);
    let warm = n / 10 + 1;
    let (mut lost, mut answered) = (0, 0);
    while times.len() < n {
        let t0 = Instant::now();
        sock.send(&payload)?;
        if sock.recv(&mut back).is_err() {
            lost += 1;
            if lost > 100 {
                bail!("UDP echo at {size} B: over 100 datagrams lost");
            }
            continue;
        }
        answered += 1;
        if answered > warm {
            times.push(t0.elapsed().as_nanos() as u64);
        }
    }
    Ok(percentiles(&mut times))
}

/// The echo in the namespace: every `bench/ping` back as `bench/pong`, and every
/// datagram to its UDP port back to its sender.
pub fn child_echo() -> Result<()> {
    use supervisor::hosts::keys::{host_identity, Credentials};
    let endpoint = std::env::var("SWARM_BENCH_ECHO")?;
    let keys = std::env::var("SWARM_BENCH_ECHO_KEYS")?;
    let creds = Credentials::load(keys.as_ref(), &host_identity("b"), "keys")?;
    let udp = std::net::UdpSocket::bind(("0.0.0.0", ECHO_PORT + 1))?;
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 65536];
        while let Ok((n, from)) = udp.recv_from(&mut buf) {
            let _ = udp.send_to(&buf[..n], from);
        }
    });
    let session = supervisor::hosts::net::listen(&endpoint, &creds)?;
    let publisher = session
        .declare_publisher("swarm/bench/pong")
        .express(true)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let sub = session
        .declare_subscriber("swarm/bench/ping")
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    while let Ok(s) = sub.recv() {
        publisher
            .put(s.payload().clone())
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(())
}

impl PartReport for HostsReport {
    fn tables(&self, figures: &Figures, o: &mut String) {
        if self.hosts.is_empty() && self.host_echo.is_empty() {
            return;
        }
        let _ = writeln!(o, "## 8. Robots on another host (Zenoh QUIC over a veth link to a network namespace, no added delay)\n");
        let _ = writeln!(o, "| N | one host, ticks/s | N/2 + N/2, ticks/s | split wall / one wall | round-trip floor | bridge CPU µs per frame | host agent CPU µs per frame | messages per tick to / from the host | `--cpu-latency-us 0`: one host, ticks/s | … N/2 + N/2, ticks/s | … split wall / one wall | … round-trip floor |");
        let _ = writeln!(
            o,
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
        );
        for r in &self.hosts {
            let (a, b) = (median(&r.one), median(&r.split));
            let to: Vec<f64> = r.per_tick.iter().map(|p| p.0).collect();
            let from: Vec<f64> = r.per_tick.iter().map(|p| p.1).collect();
            let floor = |held| {
                self.round_trip_floor(r, held)
                    .map_or("—".into(), |f| format!("{f:.2}×"))
            };
            let (floor, floor_held) = (floor(false), floor(true));
            let (c, d) = (median(&r.one_held), median(&r.split_held));
            let _ = writeln!(
                o,
                "| {} | {a:.0} | {b:.0} | {:.2}× | {floor} | {:.1} | {:.1} | {:.2} / {:.2} | {c:.0} | {d:.0} | {:.2}× | {floor_held} |",
                r.n,
                a / b,
                median(&r.bridge_us),
                median(&r.agent_us),
                median(&to),
                median(&from),
                c / d
            );
        }
        let _ = writeln!(o, "\nLockstep, improved, the run's own `ticks_per_second` (its tick loop's wall time is steps over it, so the ratio of the two is the ratio of wall times), medians over the repetitions (the four alternating: one host, split, then both with `--cpu-latency-us 0`, which holds the kernel's CPU wake-up latency target at 0 in the supervisor and the host agent for the run, so idle CPUs poll instead of halting). CPU per frame: the bridge's whole CPU time and the host agent's during the run, over the frames the bridge relayed (each frame's action comes back through both too).\n");
        let _ = writeln!(o, "Round-trip floor: what the split run's wall time would be over one host's if the link cost nothing but one Zenoh round trip a tick on the critical path (frames there, actions back), one host's tick + the 64 B Zenoh p50 below, over one host's tick (held: both measured with `--cpu-latency-us 0`).\n");
        let _ = writeln!(o, "| payload | CPU latency target | Zenoh QUIC round trip p50 µs | p99 µs | UDP datagram round trip p50 µs | p99 µs | iceoryx2 + doorbell (part 5) p50 µs | p99 µs |");
        let _ = writeln!(o, "|---:|---|---:|---:|---:|---:|---:|---:|");
        for e in &self.host_echo {
            let local = figures.bell_round_trip.get(&e.size);
            let (l50, l99) = local.map_or(("—".into(), "—".into()), |s| {
                (format!("{:.1}", s.p50_us), format!("{:.1}", s.p99_us))
            });
            let _ = writeln!(
                o,
                "| {} B | {} | {:.1} | {:.1} | {:.1} | {:.1} | {l50} | {l99} |",
                e.size,
                if e.held { "held at 0" } else { "the kernel's" },
                e.zenoh.p50_us,
                e.zenoh.p99_us,
                e.udp.p50_us,
                e.udp.p99_us
            );
        }
        let _ = writeln!(o, "\nOne payload at a time, bench → echo process in the namespace → bench, {} round trips after a warm-up; the full frame is the largest one-frame batch the bridge sends (every neighbour and broadcast entry, each broadcast from another sender, sealed).\n", self.host_echo.first().map_or(0, |e| e.zenoh.n));
    }

    fn targets(&self, _: &Figures, t: &mut Targets) {
        for n in [40, 200] {
            let r = self.hosts.iter().find(|r| r.n == n);
            let ratio = r.map(|r| median(&r.one) / median(&r.split));
            let floor = r.and_then(|r| self.round_trip_floor(r, false));
            t.row(
                &format!(
                    "two-host lockstep (QUIC) within 1.5× of one host's wall time at {n} robots"
                ),
                ratio.map(|x| match floor {
                    Some(f) => format!("{x:.2}× (round-trip floor {f:.2}×)"),
                    None => format!("{x:.2}×"),
                }),
                ratio.map(|x| x <= 1.5),
            );
            let held = r.map(|r| median(&r.one_held) / median(&r.split_held));
            let floor = r.and_then(|r| self.round_trip_floor(r, true));
            t.row(
                &format!("… with `--cpu-latency-us 0` on both hosts, at {n} robots"),
                held.map(|x| match floor {
                    Some(f) => format!("{x:.2}× (round-trip floor {f:.2}×)"),
                    None => format!("{x:.2}×"),
                }),
                held.map(|x| x <= 1.5),
            );
        }
    }
}

impl HostsReport {
    /// One host's tick plus one 64 B Zenoh round trip, over one host's tick; both with the
    /// CPU latency target `held` at 0 or not.
    fn round_trip_floor(&self, r: &HostRow, held: bool) -> Option<f64> {
        let rtt = self
            .host_echo
            .iter()
            .find(|e| e.size == 64 && e.held == held)?
            .zenoh
            .p50_us
            * 1e-6;
        let tick = 1.0 / median(if held { &r.one_held } else { &r.one });
        (tick.is_finite() && rtt > 0.0).then(|| (tick + rtt) / tick)
    }
}
