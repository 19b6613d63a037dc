//! Where a run's medium and robots run ([`shared::scenario::Affinity`]): on one CPU when
//! that is faster, or split over the CPUs by the blocks of robots woken together.

use nix::sched::sched_getcpu;
use radio_medium::cpus;
use radio_medium::process::ports::robots_per_worker;
use shared::scenario::{CpuLayout, Scenario};

/// The CPUs the run's children get.
#[derive(Debug)]
pub struct CpuPlan {
    kind: Kind,
}

#[derive(Debug)]
enum Kind {
    /// The scheduler decides.
    Any,
    /// Everything on this CPU.
    One(usize),
    /// Robot `i` on `cpus[(i / block) mod cpus.len()]` ([`radio_medium::cpus`]); the medium
    /// not pinned (it pins its port workers by the same rule).
    Split { cpus: Vec<usize>, block: u32 },
}

impl CpuPlan {
    /// The plan for `s`: one CPU — the one the supervisor runs on, if it may use it —,
    /// split, or none.
    pub fn for_scenario(s: &Scenario) -> Self {
        let kind = match s.affinity.layout(s.robots, s.timing) {
            CpuLayout::Any => Kind::Any,
            CpuLayout::One => one_cpu().map_or(Kind::Any, Kind::One),
            CpuLayout::Split => Kind::Split {
                cpus: cpus::allowed(),
                block: cpus::block(robots_per_worker(s.robots, s.robots_per_port_worker)),
            },
        };
        match &kind {
            Kind::One(c) => tracing::info!(cpu = c, "medium and robots on one CPU"),
            Kind::Split { cpus, block } => {
                tracing::info!(?cpus, block, "robots split over the CPUs by block")
            }
            Kind::Any => {}
        }
        Self { kind }
    }

    /// The CPU, when the whole run is pinned to one.
    pub fn cpu(&self) -> Option<usize> {
        match &self.kind {
            Kind::One(c) => Some(*c),
            Kind::Any | Kind::Split { .. } => None,
        }
    }

    /// The CPUs robots are split over (empty unless the plan splits).
    pub fn split_cpus(&self) -> &[usize] {
        match &self.kind {
            Kind::Split { cpus, .. } => cpus,
            Kind::Any | Kind::One(_) => &[],
        }
    }

    /// The CPU robot `id` goes on, if the plan pins it.
    pub fn cpu_of_robot(&self, id: u32) -> Option<usize> {
        match &self.kind {
            Kind::Any => None,
            Kind::One(c) => Some(*c),
            Kind::Split { cpus, block } => cpus::of_block(cpus, id / block),
        }
    }

    /// Puts a process of the run that is not a robot (the medium) where the plan says
    /// (a failure only costs speed).
    pub fn apply(&self, pid: u32) {
        if let Kind::One(c) = self.kind {
            cpus::pin(pid, c);
        }
    }

    /// Puts port worker `k`'s process `pid` where the plan says: with its robots (the
    /// medium pins its workers itself; this is for processes in their place).
    pub fn apply_port_worker(&self, pid: u32, k: u32) {
        let cpu = match &self.kind {
            Kind::Any => None,
            Kind::One(c) => Some(*c),
            Kind::Split { cpus, .. } => cpus::of_block(cpus, k),
        };
        if let Some(c) = cpu {
            cpus::pin(pid, c);
        }
    }

    /// Puts robot `id`'s process `pid` where the plan says.
    pub fn apply_robot(&self, pid: u32, id: u32) {
        if let Some(c) = self.cpu_of_robot(id) {
            cpus::pin(pid, c);
        }
    }
}

/// The CPU this process runs on if it may use it, else its first allowed one.
fn one_cpu() -> Option<usize> {
    let allowed = cpus::allowed();
    let here = sched_getcpu().ok().filter(|c| allowed.contains(c));
    here.or_else(|| allowed.first().copied())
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
        assert_eq!(
            CpuPlan::for_scenario(&s).cpu_of_robot(0),
            None,
            "spread between"
        );
        s.robots = Affinity::SPLIT_FROM;
        assert_eq!(
            CpuPlan::for_scenario(&s).cpu_of_robot(0),
            cpus::allowed().first().copied(),
            "a bigger lockstep fleet is split"
        );
        s.robots = 20;
        s.timing = Timing::Async;
        assert!(
            CpuPlan::for_scenario(&s).cpu().is_none(),
            "async keeps its timing"
        );
        assert_eq!(CpuPlan::for_scenario(&s).cpu_of_robot(0), None);
        s.affinity = Affinity::Single;
        let plan = CpuPlan::for_scenario(&s);
        let cpu = plan.cpu().expect("single always pins");
        let mut child = std::process::Command::new("sleep")
            .arg("5")
            .spawn()
            .unwrap();
        plan.apply(child.id());
        let on = cpus::of_process(child.id());
        let _ = child.kill();
        let _ = child.wait();
        assert_eq!(on, vec![cpu]);
        s.affinity = Affinity::Spread;
        s.timing = Timing::Lockstep;
        assert!(CpuPlan::for_scenario(&s).cpu().is_none());
        assert_eq!(CpuPlan::for_scenario(&s).cpu_of_robot(0), None);
    }

    #[test]
    fn split_deals_doorbell_groups_or_port_workers_round_the_cpus_and_pins_a_robot_there() {
        let allowed = cpus::allowed();
        let mut s = Scenario {
            robots: 200,
            affinity: Affinity::Split,
            ..Scenario::default()
        };
        let plan = CpuPlan::for_scenario(&s);
        let of = |b: usize| allowed[b % allowed.len()];
        // Without workers a block is a doorbell group of 32.
        assert_eq!(plan.cpu_of_robot(31), Some(of(0)));
        assert_eq!(plan.cpu_of_robot(32), Some(of(1)));
        assert_eq!(plan.cpu_of_robot(64), Some(of(2)));
        s.robots_per_port_worker = 64;
        let plan = CpuPlan::for_scenario(&s);
        assert_eq!(plan.cpu_of_robot(63), Some(of(0)));
        assert_eq!(plan.cpu_of_robot(64), Some(of(1)));
        let mut child = std::process::Command::new("sleep")
            .arg("5")
            .spawn()
            .unwrap();
        plan.apply(child.id());
        let medium = cpus::of_process(child.id());
        plan.apply_robot(child.id(), 64);
        let robot = cpus::of_process(child.id());
        let _ = child.kill();
        let _ = child.wait();
        assert_eq!(medium, allowed, "the medium of a split run is not pinned");
        assert_eq!(robot, vec![of(1)]);
    }
}
