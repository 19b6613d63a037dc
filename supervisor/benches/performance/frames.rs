//! Part 5: one frame medium → robot → medium, round trip, at 64 B, 4 KiB and 64 KiB: over
//! iceoryx2 pub-sub woken by events and a WaitSet, against a Unix domain socket, both
//! where the scheduler puts them and on one CPU; over the same pub-sub woken by the
//! doorbell (the system's path); and busy polling. Also the children's side of each.

use super::common::{
    child_env, child_node, node, retry, service_name, timed_round_trips, warm_up_round_trips,
    Children, Payload, SavedAffinity, CHILD_WAKE, PARENT_WAKE, PREFIX_ENV, SIZE_ENV, SOCK_ENV,
    STOP, TAG_ENV,
};
use super::plan::Plan;
use super::report::{human_size, percentiles, Figures, PartReport, Report, Stats, Targets};
use anyhow::{bail, Context, Result};
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{CallbackProgression, ServiceName, WaitSetBuilder};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::waitset::WaitSetRunResult;
use shared::doorbell::Doorbell;
use shared::ipc::Service;
use std::fmt::Write as _;
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use std::time::{Duration, Instant};

const FRAME_SIZES: [usize; 3] = [64, 4096, 65536];
/// User header of a frame sample.
const DATA: u64 = 0;
const HELLO: u64 = 1;
const QUIT: u64 = 2;

pub struct FrameRow {
    pub size: usize,
    pub iox: Stats,
    pub uds: Stats,
    /// Both processes on one CPU.
    pub iox_one: Stats,
    pub uds_one: Stats,
    pub spin: Stats,
    /// iceoryx2 pub-sub with the doorbell's futex wake-ups (the system's path).
    pub bell: Stats,
    pub bell_one: Stats,
    pub iox_timeouts: u64,
}

/// Part 5's rows, one per frame size.
#[derive(Default)]
pub struct FramesReport {
    pub frames: Vec<FrameRow>,
}

pub fn run(plan: &Plan, scratch: &Path, report: &mut Report) -> FramesReport {
    let mut out = FramesReport::default();
    for &size in &FRAME_SIZES {
        eprintln!("bench: frame exchange at {}", human_size(size));
        match frames(size, plan.frame_round_trips, scratch, report) {
            Ok(f) => out.frames.push(f),
            Err(e) => report.fail(format!("frames at {size} B"), e),
        }
    }
    // Part 8 shows the system's path beside its Zenoh round trips (the first row a size).
    for f in out.frames.iter().rev() {
        report.figures.bell_round_trip.insert(f.size, f.bell);
    }
    out
}

/// The names of the pub-sub (and event) pair `fx/<tag>/down`, `fx/<tag>/up`.
fn channel_names(tag: &str) -> Result<(ServiceName, ServiceName)> {
    Ok((
        service_name(&format!("fx/{tag}/down"))?,
        service_name(&format!("fx/{tag}/up"))?,
    ))
}

/// The medium's side of one iceoryx2 frame channel pair.
struct IoxSide {
    publisher: Publisher<Service, [u8], u64>,
    notifier: Notifier<Service>,
    subscriber: Subscriber<Service, [u8], u64>,
    listener: Listener<Service>,
}

fn iox_side(node: &iceoryx2::node::Node<Service>, tag: &str, size: usize) -> Result<IoxSide> {
    let (down, up) = channel_names(tag)?;
    let pubsub = |name: &ServiceName| {
        node.service_builder(name)
            .publish_subscribe::<[u8]>()
            .user_header::<u64>()
            .max_publishers(1)
            .max_subscribers(1)
            .max_nodes(2)
            .subscriber_max_buffer_size(2)
            .history_size(0)
            .create()
    };
    let event = |name: &ServiceName| {
        node.service_builder(name)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .max_nodes(2)
            .create()
    };
    let d = pubsub(&down)?;
    let de = event(&down)?;
    let u = pubsub(&up)?;
    let ue = event(&up)?;
    Ok(IoxSide {
        publisher: d.publisher_builder().initial_max_slice_len(size).create()?,
        notifier: de.notifier_builder().create()?,
        subscriber: u.subscriber_builder().create()?,
        listener: ue.listener_builder().create()?,
    })
}

/// Waits up to 30 s from `start` for the `who` child's hello sample on `side`, calling
/// `between` after each look.
fn await_hello(side: &IoxSide, start: Instant, who: &str, mut between: impl FnMut()) -> Result<()> {
    loop {
        if let Some(s) = side.subscriber.receive()? {
            if *s.user_header() == HELLO {
                return Ok(());
            }
        }
        if start.elapsed() > Duration::from_secs(30) {
            bail!("the {who} child did not say hello");
        }
        between();
    }
}

fn send_iox(p: &Publisher<Service, [u8], u64>, header: u64, data: &[u8]) -> Result<()> {
    let mut s = p.loan_slice_uninit(data.len())?;
    *s.user_header_mut() = header;
    s.write_from_slice(data).send()?;
    Ok(())
}

fn frames(
    size: usize,
    round_trips: usize,
    scratch: &Path,
    report: &mut Report,
) -> Result<FrameRow> {
    let mut kids = Children::new(report);
    let sock = scratch.join(format!("uds-{size}.sock"));
    let r = exchange(size, round_trips, &sock, &mut kids, report);
    kids.finish(report);
    let _ = std::fs::remove_file(&sock);
    r
}

fn exchange(
    size: usize,
    round_trips: usize,
    sock: &Path,
    kids: &mut Children,
    report: &mut Report,
) -> Result<FrameRow> {
    let node = node(&kids.prefix)?;
    let mut p = Payload::new(size);

    // Where the scheduler puts the two processes, then both on one CPU (children inherit
    // the affinity of the parent at fork).
    let (iox, uds, timeouts) = events_vs_uds(&node, "ev", round_trips, sock, &mut p, kids, report)?;
    let (iox_one, uds_one) = match SavedAffinity::pin_one() {
        Some(pin) => {
            let r = events_vs_uds(&node, "ev1", round_trips, sock, &mut p, kids, report);
            drop(pin);
            let (a, b, _) = r?;
            (a, b)
        }
        None => (Stats::default(), Stats::default()),
    };

    // The system's path: the same pub-sub, woken through a doorbell (one robot).
    let bell = Doorbell::create(&kids.prefix, 1)?;
    let bell_spread = bell_echo(&node, &bell, "bell", round_trips, &mut p, kids, report)?;
    let bell_one = match SavedAffinity::pin_one() {
        Some(pin) => {
            let r = bell_echo(&node, &bell, "bell1", round_trips, &mut p, kids, report);
            drop(pin);
            r?
        }
        None => Stats::default(),
    };

    let spin = busy_poll(&node, round_trips, &mut p, kids, report)?;
    Ok(FrameRow {
        size,
        iox,
        uds,
        iox_one,
        uds_one,
        spin,
        bell: bell_spread,
        bell_one,
        iox_timeouts: timeouts,
    })
}

/// Busy polling: both sides spin on `receive()`, no events. The child is stopped and
/// reaped before returning.
fn busy_poll(
    node: &iceoryx2::node::Node<Service>,
    round_trips: usize,
    p: &mut Payload,
    kids: &mut Children,
    report: &mut Report,
) -> Result<Stats> {
    let sp = iox_side(node, "spin", p.src.len())?;
    kids.spawn("frames-spin", 2, &[(SIZE_ENV, p.src.len().to_string())])?;
    await_hello(&sp, Instant::now(), "spinning", || {
        std::thread::sleep(Duration::from_micros(200))
    })?;
    let spin = timed_round_trips(round_trips, || {
        p.round_trip("busy-poll", |src, dst| {
            send_iox(&sp.publisher, DATA, src)?;
            let spin_start = Instant::now();
            loop {
                if let Some(s) = sp.subscriber.receive()? {
                    dst.copy_from_slice(s.payload());
                    return Ok(());
                }
                if spin_start.elapsed() > Duration::from_secs(10) {
                    bail!("the spinning child stopped answering");
                }
                std::hint::spin_loop();
            }
        })
    })?;
    send_iox(&sp.publisher, QUIT, &p.src[..1])?;
    kids.reap(report);
    Ok(spin)
}

/// Round trips medium → robot → medium over the pub-sub pair `fx/<tag>/…`, woken as the
/// system wakes: the parent rings the child's robot word after sending, the child posts
/// after answering. The child is stopped and reaped before returning.
fn bell_echo(
    node: &iceoryx2::node::Node<Service>,
    bell: &Doorbell,
    tag: &str,
    round_trips: usize,
    p: &mut Payload,
    kids: &mut Children,
    report: &mut Report,
) -> Result<Stats> {
    let side = iox_side(node, tag, p.src.len())?;
    let extra = [
        (SIZE_ENV, p.src.len().to_string()),
        (TAG_ENV, tag.to_string()),
    ];
    bell.expect(0);
    kids.spawn("frames-bell", 0, &extra)?;
    // Waits for the child's next sample: its header.
    let answer = |dst: &mut [u8]| -> Result<u64> {
        let start = Instant::now();
        loop {
            let seen = bell.medium_seq();
            bell.take_mail(|_| {});
            if let Some(s) = side.subscriber.receive()? {
                let n = s.payload().len().min(dst.len());
                dst[..n].copy_from_slice(&s.payload()[..n]);
                return Ok(*s.user_header());
            }
            if start.elapsed() > Duration::from_secs(30) {
                bail!("the doorbell child stopped answering");
            }
            bell.wait_medium(seen, PARENT_WAKE);
        }
    };
    if answer(&mut p.dst)? != HELLO {
        bail!("the doorbell child did not say hello first");
    }
    let st = timed_round_trips(round_trips, || {
        p.round_trip("doorbell", |src, dst| {
            send_iox(&side.publisher, DATA, src)?;
            bell.ring_robot(0);
            answer(dst).map(|_| ())
        })
    })?;
    send_iox(&side.publisher, QUIT, &p.src[..1])?;
    bell.ring_robot(0);
    kids.reap(report);
    Ok(st)
}

/// One iceoryx2 child (events and WaitSet) and one UDS child alive side by side, measured
/// in interleaved blocks so that a noisy neighbour hits both alike; both are stopped and
/// reaped before returning. Returns (iceoryx2, UDS, waits that timed out).
fn events_vs_uds(
    node: &iceoryx2::node::Node<Service>,
    tag: &str,
    round_trips: usize,
    sock: &Path,
    p: &mut Payload,
    kids: &mut Children,
    report: &mut Report,
) -> Result<(Stats, Stats, u64)> {
    let size = p.src.len();
    let ev = iox_side(node, tag, size)?;
    let waitset = WaitSetBuilder::new().create::<Service>()?;
    let _g = waitset.attach_notification(&ev.listener)?;
    let _ = std::fs::remove_file(sock);
    let uds_listener = UnixListener::bind(sock)?;
    kids.spawn(
        "frames-iox",
        0,
        &[(SIZE_ENV, size.to_string()), (TAG_ENV, tag.to_string())],
    )?;
    kids.spawn(
        "frames-uds",
        1,
        &[
            (SIZE_ENV, size.to_string()),
            (SOCK_ENV, sock.display().to_string()),
        ],
    )?;
    let start = Instant::now();
    await_hello(&ev, start, "iceoryx2", || {
        let _ = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, PARENT_WAKE);
        let _ = ev.listener.try_wait(|_| {});
    })?;
    uds_listener.set_nonblocking(true)?;
    let mut stream = loop {
        match uds_listener.accept() {
            Ok((s, _)) => break s,
            Err(e)
                if e.kind() == std::io::ErrorKind::WouldBlock
                    && start.elapsed() < Duration::from_secs(30) =>
            {
                std::thread::sleep(Duration::from_millis(2))
            }
            Err(e) => return Err(e).context("accepting the UDS child"),
        }
    };
    stream.set_nonblocking(false)?;
    drop(uds_listener);
    let _ = std::fs::remove_file(sock);

    let mut timeouts = 0u64;
    let mut iox_rt = |src: &[u8], dst: &mut [u8]| -> Result<()> {
        send_iox(&ev.publisher, DATA, src)?;
        ev.notifier.notify()?;
        loop {
            let r = waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, CHILD_WAKE);
            if matches!(r, Ok(WaitSetRunResult::TerminationRequest)) {
                bail!("interrupted");
            }
            let got = ev.listener.try_wait(|_| {})?;
            if let Some(s) = ev.subscriber.receive()? {
                dst.copy_from_slice(s.payload());
                return Ok(());
            }
            if got == 0 {
                timeouts += 1;
            }
        }
    };
    let mut uds_rt = |src: &[u8], dst: &mut [u8]| -> Result<()> {
        stream.write_all(src)?;
        stream.read_exact(dst)?;
        Ok(())
    };
    // Ten blocks of each after a first block of each, the warm-up.
    let blocks = 10;
    let per = warm_up_round_trips(round_trips);
    let (mut a, mut b) = (
        Vec::with_capacity(round_trips),
        Vec::with_capacity(round_trips),
    );
    for blk in 0..=blocks {
        for _ in 0..per {
            let ns = p.round_trip("iceoryx2", &mut iox_rt)?;
            if blk > 0 {
                a.push(ns);
            }
        }
        for _ in 0..per {
            let ns = p.round_trip("UDS", &mut uds_rt)?;
            if blk > 0 {
                b.push(ns);
            }
        }
    }
    if p.dst != p.src {
        bail!("echo mismatch");
    }
    send_iox(&ev.publisher, QUIT, &p.src[..1])?;
    ev.notifier
        .notify_with_custom_event_id(EventId::new(STOP))?;
    drop(stream);
    kids.reap(report);
    Ok((percentiles(&mut a), percentiles(&mut b), timeouts))
}

/// In a child: the pub-sub service `name` of a frame channel, once the parent created it.
fn open_channel(
    node: &iceoryx2::node::Node<Service>,
    name: &ServiceName,
) -> Result<PortFactory<Service, [u8], u64>> {
    retry(|| {
        Ok(node
            .service_builder(name)
            .publish_subscribe::<[u8]>()
            .user_header::<u64>()
            .open()?)
    })
}

/// The robot's side: echo every frame back; with `spin`, busy-poll instead of waiting.
pub fn child_iox(spin: bool) -> Result<()> {
    let size: usize = child_env(SIZE_ENV)?.parse()?;
    let node = child_node()?;
    let tag = if spin {
        "spin".to_string()
    } else {
        child_env(TAG_ENV)?
    };
    let (down, up) = channel_names(&tag)?;
    let d = open_channel(&node, &down)?;
    let u = open_channel(&node, &up)?;
    let de = retry(|| Ok(node.service_builder(&down).event().open()?))?;
    let ue = retry(|| Ok(node.service_builder(&up).event().open()?))?;
    let subscriber = d.subscriber_builder().create()?;
    let listener = de.listener_builder().create()?;
    let publisher = u.publisher_builder().initial_max_slice_len(size).create()?;
    let notifier = ue.notifier_builder().create()?;
    let waitset = WaitSetBuilder::new().create::<Service>()?;
    let _g = waitset.attach_notification(&listener)?;
    send_iox(&publisher, HELLO, &[0])?;
    notifier.notify()?;
    loop {
        if spin {
            match subscriber.receive()? {
                Some(s) => {
                    if *s.user_header() == QUIT {
                        return Ok(());
                    }
                    send_iox(&publisher, DATA, s.payload())?;
                }
                None => std::hint::spin_loop(),
            }
            continue;
        }
        match waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, CHILD_WAKE)
        {
            Ok(WaitSetRunResult::TerminationRequest) => return Ok(()),
            Ok(_) => {}
            Err(e) => bail!("waitset: {e:?}"),
        }
        listener.try_wait(|_| {})?;
        while let Some(s) = subscriber.receive()? {
            if *s.user_header() == QUIT {
                return Ok(());
            }
            send_iox(&publisher, DATA, s.payload())?;
            notifier.notify()?;
        }
    }
}

/// The robot's side woken by the doorbell: echo every frame, post, wait on its word.
pub fn child_bell() -> Result<()> {
    let tag = child_env(TAG_ENV)?;
    let size: usize = child_env(SIZE_ENV)?.parse()?;
    let node = child_node()?;
    let bell = retry(|| Ok(Doorbell::open(&child_env(PREFIX_ENV)?, 1)?))?;
    let (down, up) = channel_names(&tag)?;
    let subscriber = open_channel(&node, &down)?.subscriber_builder().create()?;
    let publisher = open_channel(&node, &up)?
        .publisher_builder()
        .initial_max_slice_len(size)
        .create()?;
    let mut seen = bell.robot_seq(0);
    send_iox(&publisher, HELLO, &[0])?;
    bell.post(0);
    loop {
        while let Some(s) = subscriber.receive()? {
            if *s.user_header() == QUIT {
                return Ok(());
            }
            send_iox(&publisher, DATA, s.payload())?;
            bell.post(0);
        }
        bell.wait_robot(0, seen, CHILD_WAKE);
        seen = bell.robot_seq(0);
    }
}

/// The robot's side over a Unix domain socket: blocking read, write back; EOF stops.
pub fn child_uds() -> Result<()> {
    let size: usize = child_env(SIZE_ENV)?.parse()?;
    let mut s = retry(|| Ok(UnixStream::connect(child_env(SOCK_ENV)?)?))?;
    let mut buf = vec![0u8; size];
    loop {
        match s.read_exact(&mut buf) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(e.into()),
        }
        s.write_all(&buf)?;
    }
}

impl PartReport for FramesReport {
    fn tables(&self, _: &Figures, o: &mut String) {
        if self.frames.is_empty() {
            return;
        }
        let _ = writeln!(
            o,
            "## 5. One frame medium → robot → medium (round trip, µs, p50 / p99)\n"
        );
        let _ = writeln!(o, "| payload | iceoryx2 events + WaitSet | Unix socket (blocking) | iceoryx2 / UDS (p50) | iceoryx2, both on one CPU | UDS, both on one CPU | iceoryx2 / UDS on one CPU (p50) | iceoryx2 + doorbell (the system's path) | doorbell / UDS (p50) | iceoryx2 + doorbell, one CPU | doorbell / UDS on one CPU (p50) | iceoryx2 busy-poll | round trips each |");
        let _ = writeln!(
            o,
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
        );
        let pq = |s: &Stats| {
            if s.n == 0 {
                "—".to_string()
            } else {
                format!("{:.1} / {:.1}", s.p50_us, s.p99_us)
            }
        };
        for f in &self.frames {
            let _ = writeln!(
                o,
                "| {} | {} | {} | {:.2} | {} | {} | {:.2} | {} | {:.2} | {} | {:.2} | {} | {} |",
                human_size(f.size),
                pq(&f.iox),
                pq(&f.uds),
                f.iox.p50_us / f.uds.p50_us,
                pq(&f.iox_one),
                pq(&f.uds_one),
                f.iox_one.p50_us / f.uds_one.p50_us,
                pq(&f.bell),
                f.bell.p50_us / f.uds.p50_us,
                pq(&f.bell_one),
                f.bell_one.p50_us / f.uds_one.p50_us,
                pq(&f.spin),
                f.iox.n
            );
        }
        let t: u64 = self.frames.iter().map(|f| f.iox_timeouts).sum();
        let _ = writeln!(o, "\nBoth sides copy the payload in and out (iceoryx2: into the loaned sample and out of the received one; UDS: write and read). iceoryx2 waits that hit the {} ms bound (lost wake-ups): {t}.\n", CHILD_WAKE.as_millis());
    }

    fn targets(&self, _: &Figures, t: &mut Targets) {
        let spread =
            |p: Vec<f64>| super::report::max(&p) / p.iter().copied().fold(f64::INFINITY, f64::min);
        // iceoryx2 events (the former path), then the system's path (pub-sub woken by the
        // doorbell), each against the socket, spread and on one CPU, and flat in size.
        type Path = fn(&FrameRow) -> (&Stats, &Stats);
        let paths: [(&str, Path); 2] = [
            ("iceoryx2 frame exchange", |f| (&f.iox, &f.iox_one)),
            ("iceoryx2 + doorbell (the system's path)", |f| {
                (&f.bell, &f.bell_one)
            }),
        ];
        let frames = &self.frames;
        for (name, path) in paths {
            let measured = !frames.is_empty() && frames.iter().all(|f| path(f).0.n > 0);
            let ratios = |one: bool| {
                frames
                    .iter()
                    .map(|f| {
                        let (s, s1) = path(f);
                        let r = if one {
                            s1.p50_us / f.uds_one.p50_us
                        } else {
                            s.p50_us / f.uds.p50_us
                        };
                        format!("{} {r:.2}×", human_size(f.size))
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let ok = measured.then(|| frames.iter().all(|f| path(f).0.p50_us <= f.uds.p50_us));
            let one_ok = frames.iter().all(|f| path(f).1.p50_us <= f.uds_one.p50_us);
            t.row(
                &format!("{name} no slower than UDS at any size (p50 ratio / UDS)"),
                ok.map(|_| {
                    format!(
                        "{}; both on one CPU: {} ({})",
                        ratios(false),
                        ratios(true),
                        if one_ok { "met" } else { "missed" }
                    )
                }),
                ok,
            );
            let flat = (measured && frames.len() >= 2)
                .then(|| spread(frames.iter().map(|f| path(f).0.p50_us).collect()));
            let flat_one = spread(frames.iter().map(|f| path(f).1.p50_us).collect());
            let flat_uds = spread(frames.iter().map(|f| f.uds.p50_us).collect());
            t.row(
                "… and flat in size (largest / smallest p50, ≤ 1.5)",
                flat.map(|r| format!("{r:.2} (one CPU {flat_one:.2}; UDS {flat_uds:.2})")),
                flat.map(|r| r <= 1.5),
            );
        }
    }
}
