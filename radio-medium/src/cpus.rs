//! Which CPU a process of a `split` run goes on ([`shared::scenario::Affinity::Split`]).
//!
//! The supervisor pins each robot, the medium each port worker, by the same rule: the
//! robots woken together — a port worker's, else a doorbell group — form a block, and
//! block `b` goes on the `b mod k`-th of the `k` CPUs this process may use (ascending).
//! The medium of a split run is not pinned, so it sees the supervisor's CPUs.

use nix::sched::{sched_getaffinity, sched_setaffinity, CpuSet};
use nix::unistd::Pid;
use shared::doorbell::GROUP;

/// The CPUs this process may run on, ascending.
pub fn allowed() -> Vec<usize> {
    of_process(0)
}

/// The CPUs process `pid` may run on, ascending (0: this process; none when unknown).
pub fn of_process(pid: u32) -> Vec<usize> {
    let Ok(set) = sched_getaffinity(Pid::from_raw(pid as i32)) else {
        return vec![];
    };
    (0..CpuSet::count())
        .filter(|&c| set.is_set(c).unwrap_or(false))
        .collect()
}

/// Robots per block: a port worker's (`per_worker` > 0), else a doorbell group.
pub fn block(per_worker: u32) -> u32 {
    if per_worker > 0 {
        per_worker
    } else {
        GROUP
    }
}

/// The CPU of block `b` among `cpus` (none when there are none).
pub fn of_block(cpus: &[usize], b: u32) -> Option<usize> {
    (!cpus.is_empty()).then(|| cpus[b as usize % cpus.len()])
}

/// Puts process `pid` on `cpu` alone (a failure only costs speed).
pub fn pin(pid: u32, cpu: usize) {
    let mut one = CpuSet::new();
    let set = one.set(cpu);
    if let Err(e) = set.and_then(|_| sched_setaffinity(Pid::from_raw(pid as i32), &one)) {
        tracing::warn!(pid, cpu, error = %e, "could not pin process");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_are_dealt_round_the_cpus_and_a_worker_s_robots_share_its_cpu() {
        let cpus = [1, 3];
        assert_eq!(of_block(&cpus, 0), Some(1));
        assert_eq!(of_block(&cpus, 1), Some(3));
        assert_eq!(of_block(&cpus, 2), Some(1));
        assert_eq!(of_block(&[], 0), None);
        assert_eq!(block(0), GROUP);
        // Robot 1,100 of workers of 1,024 is worker 1's, on worker 1's CPU.
        assert_eq!(of_block(&cpus, 1_100 / block(1_024)), of_block(&cpus, 1));
    }
}
