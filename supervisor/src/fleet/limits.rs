//! What a fleet of N robot processes needs from the machine, checked before anything
//! starts: file descriptors, memory, process ids.
//!
//! The figures are measured, not guessed (release build, 300 to 2,000 robots, `ls
//! /proc/<pid>/fd`, `/proc/<pid>/smaps_rollup`, `MemAvailable` before and during a run):
//!
//! - the process holding a robot's iceoryx2 ports holds 10 descriptors for it (per robot
//!   a publisher and a subscriber with their data and connection segments, and the
//!   service and node records; iceoryx2 keeps each segment's descriptor open). Up to
//!   1,024 robots that is the `radio-medium` (24 + 10·N); above, port workers of 1,024
//!   robots each (10,263 descriptors each), and the medium holds 45 at 2,000 robots (10
//!   per worker). A robot holds 19, the supervisor 9, its relay 24;
//! - a robot with a Rust controller (`robot-agent`, no libpython) costs 772-835 KiB of
//!   `MemAvailable` (2,000 robots: 1,508-1,631 MiB): 560 KiB private, its page tables,
//!   its share of the run's shared memory (~60 KiB), and ~50 KiB in the medium and its
//!   port workers. A robot with a Python controller (`robot-agent-python`) holds 5.7 MiB
//!   private (its interpreter; 20-100 robots), the rest as a Rust one's. (When every
//!   robot linked libpython a Rust robot cost 1,775-2,149 KiB: its 1.17 MiB of relocated
//!   data was written in every process);
//! - one pid per robot, one per port worker, plus the medium, the relay and the supervisor.
//!
//! So on this machine (hard `RLIMIT_NOFILE` 20,000, `kernel.pid_max` 32,768,
//! `vm.max_map_count` 65,530, 24 GiB) memory is the first limit: ~25,000 robots with Rust
//! controllers (10,000 need ~9 GiB), ~3,500 with Python ones. Then pids (~32,700 minus
//! what else runs), then the map count of one port worker (~3.5 maps per robot: 1,024
//! robots use ~3,600 of 65,530). Past the hard
//! `RLIMIT_NOFILE` in one process its iceoryx2 ports fail one by one (at 2,100 robots in
//! the medium alone: 1,024 robots never served); past the others, processes fail to
//! start. So [`check`] refuses such a fleet with the numbers and what to change.

use crate::usage::UsageError;
use shared::scenario::{Scenario, Transport};

/// Descriptors of the medium, fixed part (measured: 24) and margin for the transient ones
/// (node listings, the cleanup thread, a respawn's ports while the old ones go).
const MEDIUM_FDS_BASE: u64 = 24 + 100;
/// Descriptors per robot in the process holding its ports (measured: 10).
const MEDIUM_FDS_PER_ROBOT: u64 = 10;
/// Descriptors of the medium per port worker (two services: measured 10).
const MEDIUM_FDS_PER_WORKER: u64 = 10;
/// Memory per robot with a Rust controller (robot process and its page tables, medium and
/// port workers, shared memory), KiB (measured: 772-835).
const KIB_PER_ROBOT: u64 = 900;
/// Memory per robot with a Python controller: its 5.7 MiB private (measured) and the rest
/// as a Rust robot's, KiB.
const KIB_PER_PYTHON_ROBOT: u64 = 6_200;
/// Processes besides the robots: medium, relay, supervisor.
const OTHER_PROCESSES: u64 = 3;

/// What a fleet of `robots` needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Needs {
    /// Open files in the process holding the most robots' ports: the medium, or one
    /// port worker.
    pub medium_fds: u64,
    /// Port worker processes (0: the medium holds every robot's ports).
    pub port_workers: u64,
    /// Memory, KiB.
    pub memory_kib: u64,
    /// Process ids.
    pub pids: u64,
}

impl Needs {
    /// The needs of a fleet of `robots`, `python` of them with a Python controller, whose
    /// port workers hold `per_worker` robots each (0: none; see
    /// `radio_medium::process::ports::robots_per_worker`), the one formula (see the
    /// module's measurements).
    pub fn of(robots: u32, python: u32, per_worker: u32) -> Self {
        let n = u64::from(robots);
        let py = u64::from(python.min(robots));
        let (workers, most) = match per_worker {
            0 => (0, n),
            k => (n.div_ceil(u64::from(k)), n.min(u64::from(k))),
        };
        let busiest =
            MEDIUM_FDS_BASE + (MEDIUM_FDS_PER_ROBOT * most).max(MEDIUM_FDS_PER_WORKER * workers);
        Self {
            medium_fds: busiest,
            port_workers: workers,
            memory_kib: KIB_PER_ROBOT * (n - py) + KIB_PER_PYTHON_ROBOT * py,
            pids: n + workers + OTHER_PROCESSES,
        }
    }

    /// The needs of scenario `s`'s fleet.
    pub fn of_scenario(s: &Scenario) -> Self {
        let python = if s.has_python() {
            (0..s.robots)
                .filter(|&id| s.algorithm_of(id).python().is_some())
                .count() as u32
        } else {
            0
        };
        Self::of(
            s.robots,
            python,
            radio_medium::process::ports::robots_per_worker(s.robots, s.robots_per_port_worker),
        )
    }
}

/// What the machine allows now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Hard `RLIMIT_NOFILE` (the soft one is raised to what the fleet needs).
    pub nofile_hard: u64,
    /// `MemAvailable`, KiB.
    pub memory_kib: Option<u64>,
    /// Pids left: `kernel/pid_max` minus the processes running.
    pub pids: Option<u64>,
}

impl Limits {
    /// This machine's, now.
    pub fn here() -> Self {
        use nix::sys::resource::{getrlimit, Resource};
        let nofile_hard = getrlimit(Resource::RLIMIT_NOFILE).map_or(u64::MAX, |(_, h)| h);
        let memory_kib = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| {
            t.lines()
                .find_map(|l| l.strip_prefix("MemAvailable:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        });
        let pid_max: Option<u64> = std::fs::read_to_string("/proc/sys/kernel/pid_max")
            .ok()
            .and_then(|t| t.trim().parse().ok());
        let running = std::fs::read_dir("/proc").ok().map(|d| {
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().parse::<u32>().is_ok())
                .count() as u64
        });
        Self {
            nofile_hard,
            memory_kib,
            pids: pid_max.zip(running).map(|(m, r)| m.saturating_sub(r)),
        }
    }
}

/// Refuses an iceoryx2 fleet the machine cannot hold, naming the numbers and what to
/// change; other transports start no processes.
pub fn check(s: &Scenario, limits: &Limits) -> Result<(), UsageError> {
    if s.transport != Transport::Iceoryx2 {
        return Ok(());
    }
    let need = Needs::of_scenario(s);
    let most = |per: u64, base: u64, have: u64| have.saturating_sub(base) / per;
    let mut problems = vec![];
    if need.medium_fds > limits.nofile_hard {
        let holder = if need.port_workers == 0 {
            "the radio-medium"
        } else {
            "each port worker"
        };
        problems.push(format!(
            "{holder} needs {} open files ({MEDIUM_FDS_PER_ROBOT} per robot + {MEDIUM_FDS_BASE}) and the hard limit is {} (`ulimit -Hn`): use at most {} robots per process (`robots_per_port_worker`), or raise the hard limit (`ulimit -Hn`, `nofile` in /etc/security/limits.conf, `LimitNOFILE=` for a service)",
            need.medium_fds,
            limits.nofile_hard,
            most(MEDIUM_FDS_PER_ROBOT, MEDIUM_FDS_BASE, limits.nofile_hard)
        ));
    }
    if let Some(have) = limits.memory_kib.filter(|&m| need.memory_kib > m) {
        problems.push(format!(
            "the fleet needs about {} MiB of memory ({:.1} MiB per robot, {:.1} per Python robot) and {} MiB are available: use at most {} robots, or free memory",
            need.memory_kib / 1024,
            KIB_PER_ROBOT as f64 / 1024.0,
            KIB_PER_PYTHON_ROBOT as f64 / 1024.0,
            have / 1024,
            most(need.memory_kib.div_ceil(u64::from(s.robots.max(1))), 0, have)
        ));
    }
    if let Some(have) = limits.pids.filter(|&p| need.pids > p) {
        problems.push(format!(
            "the fleet needs {} processes and only {have} more pids are free (kernel.pid_max): use at most {} robots, or raise kernel.pid_max",
            need.pids,
            most(1, OTHER_PROCESSES + need.port_workers, have)
        ));
    }
    if problems.is_empty() {
        return Ok(());
    }
    Err(UsageError(format!(
        "robots: {} robot processes do not fit on this machine: {} (or use --transport inproc)",
        s.robots,
        problems.join("; ")
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fleet_past_the_file_limit_is_refused_with_the_numbers_and_the_remedy() {
        let roomy = Limits {
            nofile_hard: 20_000,
            memory_kib: Some(u64::MAX),
            pids: Some(u64::MAX),
        };
        let s = |robots| Scenario {
            robots,
            ..Scenario::default()
        };
        assert!(check(&s(1_980), &roomy).is_ok());
        // Above 1,024 robots port workers of 1,024 hold the ports: 10,000 fit.
        assert!(check(&s(10_000), &roomy).is_ok());
        let need = Needs::of_scenario(&s(10_000));
        assert_eq!(need.port_workers, 10);
        assert_eq!(need.pids, 10_000 + 10 + 3);
        let one_big_worker = Scenario {
            robots_per_port_worker: 2_048,
            ..s(2_100)
        };
        let e = check(&one_big_worker, &roomy).unwrap_err().0;
        assert!(e.contains("each port worker needs 20604 open files"), "{e}");
        assert!(e.contains("hard limit is 20000"), "{e}");
        assert!(e.contains("at most 1987 robots per process"), "{e}");
        let inproc = Scenario {
            transport: Transport::Inproc,
            ..s(100_000)
        };
        assert!(check(&inproc, &roomy).is_ok());
        let tight = Limits {
            nofile_hard: u64::MAX,
            memory_kib: Some(30 * 1024),
            pids: Some(8),
        };
        let e = check(&s(40), &tight).unwrap_err().0;
        assert!(e.contains("at most 34 robots, or free memory"), "{e}");
        assert!(
            e.contains("at most 5 robots, or raise kernel.pid_max"),
            "{e}"
        );
        // Python robots count their interpreter: 4 of 40 bring the most down to 21.
        let mixed = Scenario {
            overrides: vec![shared::scenario::Override {
                robots: vec![1, 2, 3, 4],
                algorithm: shared::scenario::Algorithm::Python(
                    shared::scenario::PythonController {
                        path: "c.py".into(),
                        class: None,
                        grid: false,
                    },
                ),
            }],
            ..s(40)
        };
        assert_eq!(
            Needs::of_scenario(&mixed).memory_kib,
            36 * KIB_PER_ROBOT + 4 * KIB_PER_PYTHON_ROBOT
        );
        let e = check(&mixed, &tight).unwrap_err().0;
        assert!(e.contains("at most 21 robots, or free memory"), "{e}");
    }
}
