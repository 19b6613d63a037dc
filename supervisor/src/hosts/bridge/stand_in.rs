//! The stand-ins: one tiny process per remote robot on the medium's machine, holding the
//! robot's iceoryx2 node so the medium tells its death as it does a local robot's (the
//! bridge kills the stand-in when the supervisor orders the robot killed, when the host
//! reports it dead, or when the host is lost).

use anyhow::{bail, Context, Result};
use shared::ipc;
use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// `supervisor stand-in`: holds robot `id`'s node for the medium until killed or until
/// stdin closes.
pub fn stand_in(prefix: &str, id: u32) -> Result<()> {
    let _node = robot_agent::port::node(prefix, &ipc::robot_node_name(id))?;
    println!("up");
    std::io::stdout().flush()?;
    let mut sink = Vec::new();
    let _ = std::io::Read::read_to_end(&mut std::io::stdin(), &mut sink);
    Ok(())
}

/// The stand-in processes, by robot id.
pub struct StandIns {
    /// The medium's iceoryx2 prefix.
    pub prefix: String,
    /// This executable (`supervisor stand-in`).
    pub exe: std::path::PathBuf,
    /// The live stand-ins by robot id.
    pub live: BTreeMap<u32, Child>,
}

impl StandIns {
    /// Robot `id`'s stand-in, started if it has none, once its node exists.
    pub fn ensure(&mut self, id: u32) -> Result<()> {
        if let Some(c) = self.live.get_mut(&id) {
            if matches!(c.try_wait(), Ok(None)) {
                return Ok(());
            }
        }
        let mut c = Command::new(&self.exe);
        c.args([
            "stand-in",
            "--prefix",
            &self.prefix,
            "--id",
            &id.to_string(),
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .process_group(0);
        // SAFETY: only an async-signal-safe prctl between fork and exec.
        unsafe {
            c.pre_exec(|| {
                nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL)
                    .map_err(std::io::Error::from)
            });
        }
        let mut child = c.spawn().context("starting a stand-in")?;
        let mut line = String::new();
        let out = child.stdout.take().context("stand-in stdout")?;
        std::io::BufReader::new(out).read_line(&mut line)?;
        if line.trim() != "up" {
            let _ = child.kill();
            let _ = child.wait();
            bail!("robot {id}'s stand-in did not come up");
        }
        self.live.insert(id, child);
        Ok(())
    }

    /// Kills robot `id`'s stand-in: the medium then finds the robot's node gone.
    pub fn kill(&mut self, id: u32) -> bool {
        match self.live.remove(&id) {
            Some(mut c) => {
                let _ = c.kill();
                let _ = c.wait();
                true
            }
            None => false,
        }
    }

    /// Ends every stand-in in order (stdin closed: each removes its node).
    pub fn close(&mut self) {
        for (_, mut c) in std::mem::take(&mut self.live) {
            drop(c.stdin.take());
            let t0 = Instant::now();
            while matches!(c.try_wait(), Ok(None)) && t0.elapsed() < Duration::from_secs(1) {
                std::thread::sleep(Duration::from_millis(2));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// `supervisor stand-in` (internal): its arguments.
#[derive(clap::Args, Debug)]
pub struct StandInArgs {
    /// The medium's iceoryx2 prefix.
    #[arg(long)]
    pub prefix: String,
    /// The robot it stands for.
    #[arg(long)]
    pub id: u32,
}

/// `supervisor stand-in` (internal).
pub fn stand_in_main(a: &StandInArgs) -> Result<u8> {
    stand_in(&a.prefix, a.id)?;
    Ok(0)
}
