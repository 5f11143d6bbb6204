//! `--pin`: every process of a run on one CPU of those this command may use. With fewer cores
//! than processes, the scheduler otherwise moves the processes of a tick about and lets them
//! queue behind one another on one core; pinned round-robin in the order a tick passes through
//! them (the clock, the world, RL, then each follower beside its virtual robot on the next CPU,
//! the recorder last), the hops of a tick alternate between the cores and the robots of one
//! hop step side by side (measured in docs/benchmarks.md). Off by default: a pinned process
//! cannot move away from a core that other work keeps busy.

use anyhow::{bail, Context, Result};
use formation_tasks::{Role, Roster};
use nix::sched::{sched_getaffinity, sched_setaffinity, CpuSet};
use nix::unistd::Pid;
use std::collections::BTreeMap;

/// The CPUs this thread may run on, lowest first.
pub fn allowed_cpus() -> Result<Vec<usize>> {
    let set = sched_getaffinity(Pid::from_raw(0)).context("reading this process's CPUs")?;
    Ok((0..CpuSet::count())
        .filter(|&c| set.is_set(c).unwrap_or(false))
        .collect())
}

/// A set of one CPU.
pub fn only(cpu: usize) -> Result<CpuSet> {
    let mut set = CpuSet::new();
    set.set(cpu)
        .with_context(|| format!("CPU {cpu} is beyond what this system can pin to"))?;
    Ok(set)
}

/// Which CPU each process of a run is pinned to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CorePlan {
    cpus: Vec<(Role, usize)>,
}

impl CorePlan {
    /// Deals `cpus` out round-robin in the order a tick passes through the processes of a run
    /// with `roster`'s participants: the clock, the world, RL, then RF1 and RV1, RF2 and RV2 …
    /// (a follower and its virtual robot step at the same hop, each on its own CPU when there
    /// are two), the recorder (this process) last.
    pub fn new(roster: &Roster, cpus: &[usize]) -> Result<Self> {
        if cpus.is_empty() {
            bail!("this process may run on no CPU: nothing to pin to");
        }
        let mut order = vec![Role::Clock, Role::World, Role::Leader];
        for i in 1..=roster.followers {
            order.extend([Role::Follower(i), Role::Virtual(i)]);
        }
        order.push(Role::Recorder);
        Ok(Self {
            cpus: order
                .into_iter()
                .enumerate()
                .map(|(i, r)| (r, cpus[i % cpus.len()]))
                .collect(),
        })
    }

    /// The CPU of `role` (the recorder's is the orchestrator's).
    pub fn cpu(&self, role: Role) -> Option<usize> {
        self.cpus.iter().find(|(r, _)| *r == role).map(|(_, c)| *c)
    }

    /// One line for the log: who is on which CPU.
    pub fn describe(&self) -> String {
        let mut by_cpu: BTreeMap<usize, Vec<String>> = BTreeMap::new();
        for (r, c) in &self.cpus {
            by_cpu.entry(*c).or_default().push(r.name());
        }
        by_cpu
            .iter()
            .map(|(c, rs)| format!("CPU {c}: {}", rs.join(" ")))
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// This thread (and every thread it starts from now on) on one CPU until dropped; then on the
/// CPUs it had before.
pub struct PinnedHere {
    before: CpuSet,
}

impl PinnedHere {
    pub fn to(cpu: usize) -> Result<Self> {
        let before = sched_getaffinity(Pid::from_raw(0)).context("reading this thread's CPUs")?;
        sched_setaffinity(Pid::from_raw(0), &only(cpu)?)
            .with_context(|| format!("pinning the orchestrator to CPU {cpu}"))?;
        Ok(Self { before })
    }
}

impl Drop for PinnedHere {
    fn drop(&mut self) {
        if let Err(e) = sched_setaffinity(Pid::from_raw(0), &self.before) {
            tracing::warn!("could not give the orchestrator its CPUs back: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_cores_alternate_along_the_tick_and_a_follower_is_apart_from_its_virtual_robot() {
        let plan = CorePlan::new(&Roster::new(2), &[0, 1]).expect("plan");
        let on = |r| plan.cpu(r).expect("pinned");
        assert_ne!(on(Role::Clock), on(Role::World));
        for i in 1..=2 {
            assert_ne!(on(Role::Follower(i)), on(Role::Virtual(i)));
        }
        assert_eq!(on(Role::Leader), on(Role::Clock));
        assert_eq!(
            plan.describe(),
            "CPU 0: clock RL RV1 RV2; CPU 1: world RF1 RF2 recorder"
        );
    }

    #[test]
    fn enough_cores_give_everyone_its_own_and_none_is_refused() {
        let cpus: Vec<usize> = (4..12).collect();
        let plan = CorePlan::new(&Roster::new(2), &cpus).expect("plan");
        let mut used: Vec<usize> = [
            Role::Clock,
            Role::World,
            Role::Leader,
            Role::Virtual(1),
            Role::Virtual(2),
            Role::Follower(1),
            Role::Follower(2),
            Role::Recorder,
        ]
        .iter()
        .map(|r| plan.cpu(*r).expect("pinned"))
        .collect();
        used.sort();
        assert_eq!(used, cpus);
        assert!(CorePlan::new(&Roster::new(2), &[]).is_err());
    }

    #[test]
    fn this_thread_gets_its_cpus_back() {
        let before = allowed_cpus().expect("cpus");
        let first = before[0];
        {
            let _pinned = PinnedHere::to(first).expect("pin");
            assert_eq!(allowed_cpus().expect("cpus"), [first]);
        }
        assert_eq!(allowed_cpus().expect("cpus"), before);
    }
}
