//! Part 2b's floor: what iceoryx2 0.10 alone costs to bring N robots up, the way the
//! system does it and with nothing else. A child of the bench stands in for the medium
//! (above 1,024 robots, workers of 1,024 each, as the medium's port workers): it makes
//! each robot's two services and its ports on them
//! ([`radio_medium::process::life`]'s own builders) and, as each robot's are made, asks
//! a forker (forked from it before it made anything, as the fork server is) for the
//! robot; each forked robot makes its node and opens its frame subscriber and action
//! publisher ([`robot_agent::port`]'s own), says so on a pipe and holds them until the
//! stand-in lets go. Up: the stand-in's start → every robot's ports open. No sandbox,
//! doorbell, lives, hello, supervisor or log: the system's start-up minus this floor is
//! what the system adds.

use super::common::{child_env, cpu_seconds, wait_timeout, PREFIX_ENV, SIZE_ENV};
use super::report::Report;
use anyhow::{bail, Context, Result};
use nix::sys::resource::UsageWho;
use nix::unistd::{fork, ForkResult};
use radio_medium::process::ports::DIRECT_UP_TO;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::fd::OwnedFd;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The child role of the stand-in medium.
pub const ROLE: &str = "spawn-floor";

/// One floor run.
pub struct FloorStart {
    /// The stand-in's start → every robot's ports open.
    pub up_s: f64,
    /// CPU of the whole run: the stand-in, the forker and every robot.
    pub cpu_s: f64,
    /// Of it, the stand-in's (the medium's side).
    pub medium_cpu_s: f64,
}

/// Brings `n` robots up once, in a fresh iceoryx2 prefix recorded for the final check.
pub fn run(n: u32, report: &mut Report) -> Result<FloorStart> {
    let prefix = shared::ipc::run_prefix(std::process::id(), rand::random::<u32>());
    report.prefixes.push(prefix.clone());
    let before = children_cpu()?;
    let mut child = Command::new(std::env::current_exe()?)
        .env(super::common::CHILD_ENV, ROLE)
        .env(PREFIX_ENV, &prefix)
        .env(SIZE_ENV, n.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting the start-up floor")?;
    let out = child.stdout.take().context("the floor's stdout")?;
    let limit = Duration::from_secs(60) + Duration::from_millis(20 * u64::from(n));
    let status = wait_timeout(&mut child, limit)?;
    let result = (|| {
        let Some(status) = status else {
            let _ = child.kill();
            let _ = child.wait();
            bail!("the start-up floor of {n} overran {limit:?}");
        };
        let mut line = String::new();
        BufReader::new(out).read_line(&mut line)?;
        if !status.success() {
            bail!("the start-up floor of {n} exited with {status}");
        }
        let mut f = line.split_whitespace().skip(1).map(str::parse::<f64>);
        let (Some(Ok(up_s)), Some(Ok(medium_cpu_s))) = (f.next(), f.next()) else {
            bail!("the start-up floor said {line:?}");
        };
        Ok(FloorStart {
            up_s,
            cpu_s: children_cpu()? - before,
            medium_cpu_s,
        })
    })();
    radio_medium::cleanup::remove_run_files(&prefix);
    result
}

/// User + system CPU s of this process's reaped children.
fn children_cpu() -> Result<f64> {
    Ok(cpu_seconds(UsageWho::RUSAGE_CHILDREN)?)
}

/// The stand-in medium (a child of the bench, one thread): prints `UP <s> <CPU s of the
/// medium's side>`. Its services are made by workers of up to [`DIRECT_UP_TO`] robots
/// each, as the medium's port workers make them above that (one process cannot hold the
/// descriptors of more).
pub fn child() -> Result<()> {
    let t0 = Instant::now();
    let prefix = child_env(PREFIX_ENV)?;
    let n: u32 = child_env(SIZE_ENV)?.parse()?;
    let (ask_r, ask_w) = nix::unistd::pipe()?;
    let (ready_r, ready_w) = nix::unistd::pipe()?;
    let (go_r, go_w) = nix::unistd::pipe()?;
    // SAFETY: this process has one thread; the forker ends with `exit`.
    let ForkResult::Parent { child: forker_pid } = (unsafe { fork() })? else {
        drop((ask_w, ready_r, go_w));
        std::process::exit(forker(&prefix, n, ask_r, &ready_w, &go_r));
    };
    drop((ask_r, ready_w));
    let mut workers = Vec::new();
    for first in (0..n).step_by(DIRECT_UP_TO as usize) {
        let count = DIRECT_UP_TO.min(n - first);
        // SAFETY: as above; a worker ends with `exit`.
        match unsafe { fork() }? {
            ForkResult::Child => {
                drop((ready_r, go_w));
                std::process::exit(worker(&prefix, first..first + count, ask_w, &go_r));
            }
            ForkResult::Parent { child } => workers.push(child),
        }
    }
    drop((ask_w, go_r));
    let mut ready = std::fs::File::from(ready_r);
    let mut said = vec![0u8; n as usize];
    ready
        .read_exact(&mut said)
        .context("a robot ended before opening its ports")?;
    let up_s = t0.elapsed().as_secs_f64();
    // Every robot and worker lets go once this end closes; the forker reaps the robots.
    drop(go_w);
    let mut failed = Vec::new();
    for w in workers {
        let s = nix::sys::wait::waitpid(w, None)?;
        if s != nix::sys::wait::WaitStatus::Exited(w, 0) {
            failed.push(format!("a worker ended with {s:?}"));
        }
    }
    let medium_cpu = children_cpu()?;
    let s = nix::sys::wait::waitpid(forker_pid, None)?;
    if s != nix::sys::wait::WaitStatus::Exited(forker_pid, 0) {
        failed.push(format!("the forker ended with {s:?}"));
    }
    if !failed.is_empty() {
        bail!("{}", failed.join("; "));
    }
    println!("UP {up_s} {medium_cpu}");
    Ok(())
}

/// The medium's side of robots `ids`: each robot's services and ports, the robot asked
/// for as soon as its are made; then held until `go` closes.
fn worker(prefix: &str, ids: std::ops::Range<u32>, ask: OwnedFd, go: &OwnedFd) -> i32 {
    let _ = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL);
    let made = (|| -> Result<_> {
        let node = robot_agent::port::node(prefix, &format!("floor-medium-{}", ids.start))?;
        let timing = shared::clock::RobotTiming::plain_lockstep().to_attribute();
        let mut ask = std::fs::File::from(ask);
        let mut ports = Vec::with_capacity(ids.len());
        for id in ids {
            let frames = radio_medium::process::life::frame_service(&node, id, 0, &timing)?;
            let actions = radio_medium::process::life::action_service(&node, id, 0)?;
            ports.push((
                frames.publisher_builder().create()?,
                actions.subscriber_builder().create()?,
                frames,
                actions,
            ));
            ask.write_all(&id.to_le_bytes())?;
        }
        Ok((node, ports))
    })();
    let held = match made {
        Ok(h) => h,
        Err(e) => {
            eprintln!("start-up floor: {e:#}");
            return 1;
        }
    };
    wait_closed(go);
    drop(held);
    0
}

/// Blocks until every write end of `fd` is closed.
fn wait_closed(fd: &OwnedFd) {
    let mut b = [0u8];
    while matches!(nix::unistd::read(fd, &mut b), Ok(n) if n > 0) {}
}

/// The fork server's stand-in: a robot for each id asked, then every robot reaped.
fn forker(prefix: &str, n: u32, ask: OwnedFd, ready: &OwnedFd, go: &OwnedFd) -> i32 {
    // A stand-in killed on overrun takes the forker and (theirs) the robots with it.
    let _ = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL);
    let mut ask = std::fs::File::from(ask);
    let mut id = [0u8; 4];
    let mut forked = 0;
    while forked < n && ask.read_exact(&mut id).is_ok() {
        // SAFETY: one thread here too; the robot ends with `exit`.
        match unsafe { fork() } {
            Ok(ForkResult::Child) => {
                std::process::exit(robot(prefix, n, u32::from_le_bytes(id), ready, go))
            }
            Ok(ForkResult::Parent { .. }) => forked += 1,
            Err(e) => {
                eprintln!("start-up floor: fork: {e}");
                return 1;
            }
        }
    }
    let mut code = i32::from(forked < n);
    while let Ok(s) = nix::sys::wait::wait() {
        if !matches!(s, nix::sys::wait::WaitStatus::Exited(_, 0)) {
            code = 1;
        }
    }
    code
}

/// One robot: its node and ports, a byte on `ready`, held until `go` closes.
fn robot(prefix: &str, n: u32, id: u32, ready: &OwnedFd, go: &OwnedFd) -> i32 {
    let _ = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL);
    let opened = (|| -> Result<_> {
        let node = robot_agent::port::node(prefix, &format!("floor-robot-{id}"))?;
        let frames = robot_agent::port::FrameInbox::try_open(&node, id, n, 0)?;
        let actions = robot_agent::port::ActionOutbox::try_open(&node, id, 0)?;
        Ok((node, frames, actions))
    })();
    let held = match opened {
        Ok(h) => h,
        Err(e) => {
            eprintln!("start-up floor: robot {id}: {e:#}");
            return 1;
        }
    };
    if nix::unistd::write(ready, &[1u8]) != Ok(1) {
        return 1;
    }
    wait_closed(go);
    drop(held);
    0
}
