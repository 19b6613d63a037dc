//! Which robots' processes are gone, checked for just the robots asked about.
//!
//! A robot's process is known from its hello (the process that bound its life, see
//! [`super::life`]); it is gone when that process ended. A robot is also gone when its
//! node `robot-<id>` is: the bridge that stands in for another host's robots says hello
//! for all of them from one process, and ends a robot's stand-in process (which holds
//! that node) when the robot dies there.
//!
//! iceoryx2's node list deserialises every node's details (its whole config, as TOML) on
//! each call: a few ms per node, most of a second at 200 robots, and a lockstep tick with
//! a death paid it. So the list is read only to learn which process owns each robot's
//! node (pid and start time: a recycled pid has another start time), and a check then
//! reads `/proc/<pid>/stat` of the robots in question. A zombie counts as gone.
//!
//! Removing a dead node's resources lists every node again and then walks each service
//! the node used (over 100 ms at 200 robots): the [`Cleaner`] does it on its own thread,
//! off the tick. Nothing waits for it but a respawned robot, which retries opening its
//! ports until its predecessor's are gone.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use shared::ipc::Service;
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Instant;

/// A process, as the kernel tells it apart from any later one with the same pid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Identity {
    pid: u32,
    start: u64,
}

/// The process owning each robot's node, once learned, with the robot's revival count
/// then (a revived robot is a new process, to be learned again), and the process that
/// said its last hello.
pub(crate) struct Liveness {
    known: Vec<Option<(Identity, u32)>>,
    bound: Vec<Option<Identity>>,
    /// Only the nodes of this process's kin count ([`super::life::kin`]).
    root: u32,
}

impl Liveness {
    pub(crate) fn new(robots: usize, root: u32) -> Self {
        Self {
            known: vec![None; robots],
            bound: vec![None; robots],
            root,
        }
    }

    /// Robot `i`'s hello came from process `pid`.
    pub(crate) fn bind(&mut self, i: usize, pid: u32) {
        if let Some(b) = self.bound.get_mut(i) {
            *b = start_time(pid).map(|start| Identity { pid, start });
        }
    }

    /// Of `candidates`, the robots whose node is dead or gone; `lives(i)` is robot `i`'s
    /// revival count. A robot whose learned process runs is alive and one whose learned
    /// process ended is gone, both without a listing; only a robot not learned yet (new,
    /// or revived since) costs one, which learns every robot listed.
    pub(crate) fn gone(
        &mut self,
        config: &iceoryx2::config::Config,
        candidates: &[usize],
        lives: impl Fn(usize) -> u32,
    ) -> Vec<usize> {
        let learned = |k: &Option<(Identity, u32)>, i: usize| match k {
            Some((p, l)) if *l == lives(i) => Some(*p),
            _ => None,
        };
        if candidates
            .iter()
            .any(|&i| learned(&self.known[i], i).is_none())
        {
            // Nothing readable says nothing about who died.
            let Some(listed) = listed_robot_processes(config, self.known.len(), self.root) else {
                return Vec::new();
            };
            for (i, p) in listed.into_iter().enumerate() {
                if learned(&self.known[i], i).is_none() {
                    self.known[i] = p.map(|p| (p, lives(i)));
                }
            }
        }
        candidates
            .iter()
            .copied()
            .filter(|&i| {
                learned(&self.known[i], i).is_none_or(|p| !running(p))
                    || self.bound[i].is_some_and(|p| !running(p))
            })
            .collect()
    }
}

/// The process of every robot node that is alive, or `None` when the list cannot be
/// read whole (then nobody may be declared dead on its account).
fn listed_robot_processes(
    config: &iceoryx2::config::Config,
    robots: usize,
    root: u32,
) -> Option<Vec<Option<Identity>>> {
    let mut found = vec![None; robots];
    let mut readable = true;
    let listed = Node::<Service>::list(config, |state| {
        let details = match &state {
            NodeState::Alive(v) => v.details().clone(),
            NodeState::Dead(_) => None,
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {
                readable = false;
                return CallbackProgression::Stop;
            }
        };
        if let Some(d) = details {
            let id = d
                .name()
                .as_str()
                .strip_prefix("robot-")
                .and_then(|s| s.parse::<usize>().ok());
            if let Some(id) = id.filter(|&id| id < robots) {
                let pid = d.process_id().value() as u32;
                // A node whose process has already ended (a zombie's) is left out: gone;
                // so is one of a process that is not the run's (anyone may name a node).
                let kin = super::life::kin(pid, root) == super::life::Kin::Robot;
                if let Some(start) = start_time(pid).filter(|_| kin) {
                    found[id] = Some(Identity { pid, start });
                }
            }
        }
        CallbackProgression::Continue
    });
    if listed.is_err() || !readable {
        tracing::warn!("node listing failed; no robot declared dead this time");
        return None;
    }
    Some(found)
}

/// Whether the process is still the one learned and has not ended (zombies have).
fn running(p: Identity) -> bool {
    match stat(p.pid) {
        Some((state, start)) => start == p.start && state != 'Z' && state != 'X',
        None => false,
    }
}

fn start_time(pid: u32) -> Option<u64> {
    stat(pid).and_then(|(state, start)| (state != 'Z' && state != 'X').then_some(start))
}

/// State letter and start time (clock ticks since boot) from `/proc/<pid>/stat`.
fn stat(pid: u32) -> Option<(char, u64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_stat(&text)
}

/// The command name may hold spaces and parentheses: fields are counted after the last
/// `)`. There, field 3 (state) is first and field 22 (starttime) is the 20th.
fn parse_stat(text: &str) -> Option<(char, u64)> {
    let rest = &text[text.rfind(')')? + 1..];
    let mut fields = rest.split_whitespace();
    let state = fields.next()?.chars().next()?;
    let start = fields.nth(18)?.parse().ok()?;
    Some((state, start))
}

/// Removes dead nodes' resources on a thread of its own, once per request (requests
/// that arrive while it works are served by one more pass).
pub(crate) struct Cleaner {
    requests: Option<mpsc::Sender<()>>,
    worker: Option<JoinHandle<()>>,
    config: iceoryx2::config::Config,
}

impl Cleaner {
    pub(crate) fn new(config: &iceoryx2::config::Config) -> Self {
        let (tx, rx) = mpsc::channel::<()>();
        let cfg = config.clone();
        let worker = std::thread::Builder::new()
            .name("dead-node-cleanup".into())
            .spawn(move || {
                while rx.recv().is_ok() {
                    while rx.try_recv().is_ok() {}
                    remove_dead_nodes(&cfg);
                }
            })
            .map_err(|e| tracing::warn!(%e, "no cleanup thread; cleaning up on the tick"))
            .ok();
        Self {
            requests: worker.as_ref().map(|_| tx),
            worker,
            config: config.clone(),
        }
    }

    /// Asks for a pass over the dead nodes.
    pub(crate) fn request(&self) {
        match &self.requests {
            Some(tx) if tx.send(()).is_ok() => {}
            _ => remove_dead_nodes(&self.config),
        }
    }
}

impl Drop for Cleaner {
    /// Ends the worker after its last pass, before the run's files are removed.
    fn drop(&mut self) {
        drop(self.requests.take());
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

/// What `Node::try_cleanup_dead_nodes` does, without needing the node (not `Send`).
fn remove_dead_nodes(config: &iceoryx2::config::Config) {
    let t0 = Instant::now();
    let (mut cleaned, mut failed) = (0u32, 0u32);
    let listed = Node::<Service>::list(config, |state| {
        if let NodeState::Dead(dead) = state {
            match dead.try_remove_stale_resources() {
                Ok(()) => cleaned += 1,
                Err(_) => failed += 1,
            }
        }
        CallbackProgression::Continue
    });
    tracing::info!(cleaned, failed, ok = listed.is_ok(), took = ?t0.elapsed(), "dead-node cleanup");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_is_read_after_the_last_parenthesis() {
        let line = "4242 (robot (a) b) S 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 987654 0 0\n";
        assert_eq!(parse_stat(line), Some(('S', 987654)));
        assert_eq!(parse_stat("garbage"), None);
        assert_eq!(parse_stat("1 (x) R 1 2"), None);
    }

    #[test]
    fn this_process_runs_and_a_changed_start_time_does_not() {
        let pid = std::process::id();
        let start = start_time(pid).expect("own stat");
        assert!(running(Identity { pid, start }));
        assert!(!running(Identity {
            pid,
            start: start + 1
        }));
    }

    #[test]
    fn a_killed_child_is_gone_as_a_zombie_and_after_reaping() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .expect("spawn sleep");
        let pid = child.id();
        let p = Identity {
            pid,
            start: start_time(pid).expect("a running child has a start time"),
        };
        assert!(running(p));
        child.kill().expect("kill");
        // Unreaped, it is a zombie, which counts as gone (bounded poll: SIGKILL lands fast).
        let ended = (0..1_000_000).any(|_| !running(p));
        assert!(ended, "a killed child still runs");
        assert_eq!(stat(pid).map(|(s, _)| s), Some('Z'));
        child.wait().expect("reap");
        assert!(!running(p));
    }
}
