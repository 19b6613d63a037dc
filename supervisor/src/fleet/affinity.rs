//! Keeping a run's medium and robots on one CPU when that is faster
//! ([`shared::scenario::Affinity`]).

use nix::sched::{sched_getaffinity, sched_getcpu, sched_setaffinity, CpuSet};
use nix::unistd::Pid;
use shared::scenario::Scenario;

/// The CPU set every child of the run gets, if any.
#[derive(Debug)]
pub struct CpuPlan {
    set: Option<(usize, CpuSet)>,
}

impl CpuPlan {
    /// The plan for `s`: one CPU — the one the supervisor runs on, if it may use it — or
    /// none (the scheduler decides).
    pub fn for_scenario(s: &Scenario) -> Self {
        if !s.affinity.single_cpu(s.robots, s.timing) {
            return Self { set: None };
        }
        let Ok(allowed) = sched_getaffinity(Pid::from_raw(0)) else {
            return Self { set: None };
        };
        let here = sched_getcpu()
            .ok()
            .filter(|&c| allowed.is_set(c).unwrap_or(false));
        let cpu =
            here.or_else(|| (0..CpuSet::count()).find(|&c| allowed.is_set(c).unwrap_or(false)));
        let set = cpu.and_then(|c| {
            let mut one = CpuSet::new();
            one.set(c).ok()?;
            Some((c, one))
        });
        if let Some((c, _)) = &set {
            tracing::info!(cpu = c, "medium and robots on one CPU");
        }
        Self { set }
    }

    /// The CPU, when the run is pinned.
    pub fn cpu(&self) -> Option<usize> {
        self.set.as_ref().map(|(c, _)| *c)
    }

    /// Puts process `pid` on the plan's CPU (a failure only costs speed).
    pub fn apply(&self, pid: u32) {
        if let Some((c, set)) = &self.set {
            if let Err(e) = sched_setaffinity(Pid::from_raw(pid as i32), set) {
                tracing::warn!(pid, cpu = c, error = %e, "could not pin process");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::scenario::{Affinity, Timing};

    #[test]
    fn auto_pins_small_lockstep_fleets_only_and_the_pin_holds() {
        let mut s = Scenario::default();
        assert!(
            CpuPlan::for_scenario(&s).cpu().is_some(),
            "20 robots, lockstep"
        );
        s.robots = Affinity::SINGLE_UP_TO + 1;
        assert!(CpuPlan::for_scenario(&s).cpu().is_none());
        s.robots = 20;
        s.timing = Timing::Async;
        assert!(
            CpuPlan::for_scenario(&s).cpu().is_none(),
            "async keeps its timing"
        );
        s.affinity = Affinity::Single;
        let plan = CpuPlan::for_scenario(&s);
        let cpu = plan.cpu().expect("single always pins");
        let mut child = std::process::Command::new("sleep")
            .arg("5")
            .spawn()
            .unwrap();
        plan.apply(child.id());
        let got = sched_getaffinity(Pid::from_raw(child.id() as i32)).unwrap();
        let _ = child.kill();
        let _ = child.wait();
        let on: Vec<usize> = (0..CpuSet::count())
            .filter(|&c| got.is_set(c).unwrap_or(false))
            .collect();
        assert_eq!(on, vec![cpu]);
        s.affinity = Affinity::Spread;
        s.timing = Timing::Lockstep;
        assert!(CpuPlan::for_scenario(&s).cpu().is_none());
    }
}
