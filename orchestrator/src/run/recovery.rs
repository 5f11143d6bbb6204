//! Keeps a run going through faults: each time the recorder looks around it injects the
//! `--fault`s whose tick has come ([`crate::run::inject`]), notices participants that died (whoever
//! killed them) and restarts them or stands in for them ([`crate::run::restart`]), and keeps one
//! record per fault for `summary.json`.

use crate::run::faults::{FaultKind, FaultRecord, FaultSpec, LiveFault, Outcome};
use crate::run::inject::Injector;
use crate::run::launcher::Launcher;
use crate::run::restart::Restarts;
use crate::run::supervisor::Supervisor;
use anyhow::{Context, Result};
use formation_runtime::memory::Memory;
use formation_runtime::transport::Transport;
use formation_runtime::Session;
use formation_tasks::scenario::{Policy, Scenario};
use formation_tasks::{Graph, Role};

/// Times in a row a participant may fail by itself at one tick, each time restarted, before
/// the run stops: a failure that comes back at the same tick is the participant's, not a fault
/// to ride out.
pub const FAILURES_IN_A_ROW: u32 = 3;
/// Times in a row a participant may die at one tick, whatever ended it (a kill by the kernel's
/// OOM killer comes back as surely as a crash), each time restarted, before the run stops.
pub const DEATHS_IN_A_ROW: u32 = 10;

/// How a participant died: its exit status, or none when its external program is gone.
pub struct Death(Option<std::process::ExitStatus>);

impl Death {
    /// Whether it ended by itself ([`crate::run::supervisor::failed_by_itself`]).
    fn own(&self) -> bool {
        self.0.is_some_and(crate::run::supervisor::failed_by_itself)
    }

    /// What ended it, for the messages, and a guess at who, when it keeps dying.
    fn why(&self) -> (String, &'static str) {
        use std::os::unix::process::ExitStatusExt;
        let Some(status) = self.0 else {
            let why = "its external program is gone";
            return (why.to_string(), "something ends it there each time");
        };
        let who = match (status.code(), status.signal()) {
            (Some(130), _) => "it answered a SIGINT or SIGTERM each time: someone stops it",
            (_, Some(s)) if s == nix::sys::signal::Signal::SIGKILL as i32 => {
                "it was killed each time: by someone, or by the kernel's OOM killer (see `dmesg`)"
            }
            _ => "something ends it there each time",
        };
        (status.to_string(), who)
    }
}

/// The participants that died since the last look, and how: those the supervisor started
/// that failed, and the outside ones that are gone.
pub fn dead(supervisor: &mut Supervisor) -> Vec<(Role, Death)> {
    let mut crashed: Vec<(Role, Death)> = supervisor
        .take_crashed()
        .into_iter()
        .map(|(r, status)| (r, Death(Some(status))))
        .collect();
    for role in supervisor.take_gone_externals() {
        crashed.push((role, Death(None)));
    }
    crashed
}

/// What the first half of a look found ([`Recovery::deaths`]).
pub struct Deaths {
    /// The tick the recorder gathers.
    gathered: u64,
    /// The tick the run is at.
    at: u64,
    /// Who died, and how.
    crashed: Vec<(Role, Death)>,
}

pub struct Recovery {
    scenario: Scenario,
    injector: Injector,
    restarts: Restarts,
    records: Vec<FaultRecord>,
    /// Ack indices of the participants in lockstep (all but the recorder).
    lockstep: Vec<u32>,
    /// Each participant's deaths in a row at one tick: the tick, how many, how many of them
    /// failures by itself.
    failures: std::collections::HashMap<Role, (u64, u32, u32)>,
}

impl Recovery {
    pub fn new(graph: Graph, scenario: &Scenario, faults: Vec<FaultSpec>) -> Self {
        let mut records = Vec::new();
        let lockstep = graph
            .ackers()
            .iter()
            .filter(|r| graph.ack_window(**r) == 0)
            .filter_map(|r| graph.ack_index(*r))
            .collect();
        Self {
            lockstep,
            scenario: scenario.clone(),
            injector: Injector::new(faults, &mut records),
            restarts: Restarts::new(graph, scenario),
            records,
            failures: Default::default(),
        }
    }

    /// Whether a kill or stop of tick `k` (or before) has yet to go out.
    pub fn due(&self, k: u64) -> bool {
        self.injector.due(k)
    }

    /// Whether nothing is under way: no restart waiting to catch up, no stop to end.
    pub fn idle(&self) -> bool {
        !self.restarts.catching_up() && !self.injector.stopping()
    }

    /// Whether the run needs nothing of the recorder's looks: nothing under way, and nobody
    /// stood in for (a stand-in's messages go out at the looks).
    pub fn at_rest(&self) -> bool {
        self.idle() && !self.restarts.standing_in()
    }

    /// Sends `fault` now (`formation fault`, a viewer): at the tick the run is at, through the
    /// same path as a `--fault` of that tick. Its record as it stands once it went out, as
    /// JSON, or why it cannot go out.
    pub fn live(
        &mut self,
        fault: &str,
        supervisor: &mut Supervisor,
        launcher: &Launcher,
        memory: &Memory,
    ) -> Result<serde_json::Value, String> {
        let roster = formation_tasks::Roster::new(self.scenario.followers.len());
        let live = LiveFault::parse(fault, self.scenario.dt, &roster, launcher.give_up_s())
            .map_err(|e| format!("{e:#}"))?;
        let k = memory.frontier(&self.lockstep);
        if k >= self.scenario.ticks() {
            return Err(format!(
                "the run is over (its last tick, {}, is done)",
                k - 1
            ));
        }
        if let Some(why) = self.busy(&live) {
            return Err(why);
        }
        let record = match live {
            LiveFault::Cont(role) => self
                .injector
                .continue_now(role, k, supervisor, &mut self.records)
                .ok_or_else(|| format!("{} is not stopped", role.name()))?,
            LiveFault::Now(spec) => {
                let delay = spec.delay(self.scenario.dt);
                let target = spec.target;
                let i = self
                    .injector
                    .inject_now(spec, k, supervisor, &mut self.records);
                if let Some(d) = delay {
                    let d = formation_runtime::delays::Delay { from: k, ..d };
                    launcher
                        .set_delay(target, d)
                        .map_err(|e| format!("{e:#}"))?;
                }
                i
            }
        };
        tracing::info!("{fault} at tick {k}, as asked");
        serde_json::to_value(&self.records[record]).map_err(|e| e.to_string())
    }

    /// Why `live` cannot go out now, if it cannot: its participant is on its way back from a
    /// kill, gone for good, or (for a stop) stopped already.
    fn busy(&self, live: &LiveFault) -> Option<String> {
        let (role, stop) = match live {
            LiveFault::Now(f) => (f.target, f.kind == FaultKind::Stop),
            LiveFault::Cont(_) => return None,
        };
        let name = role.name();
        if self.injector.killing(role) || self.restarts.restarting(role) {
            Some(format!(
                "{name} is being restarted after a kill: ask again once it is back \
                 (`formation ps` shows it acking)"
            ))
        } else if self.restarts.gone(role) {
            Some(format!("{name} is gone: the run goes on without it"))
        } else if stop && self.injector.stopped(role) {
            Some(format!(
                "{name} is stopped already: cont:{name} ends the stop"
            ))
        } else {
            None
        }
    }

    /// Starts a fork ([`formation_tasks::inproc::Start`]), with `memory` seeded with what the
    /// recorder would remember of the tick before ([`crate::run::fork::seed`]). The clock
    /// first, from its snapshot but waiting for everyone's READY as a fresh clock does (they
    /// start after it), and told that everyone but the recorder has acked the tick before the
    /// fork's first (the recorder's ack follows once every process has had its inputs); then
    /// every other process as a restarted one is, from the snapshot `memory` holds for it, and
    /// handed the inputs it takes from the tick before; the participants stood in for are gone
    /// from the start. None of it is a fault.
    pub fn start_from<Tr: Transport>(
        &mut self,
        start: &formation_tasks::inproc::Start,
        (supervisor, launcher): (&mut Supervisor, &Launcher),
        memory: &mut Memory,
        session: &Session<Tr>,
    ) -> Result<()> {
        let graph = &session.graph;
        let ackers: Vec<u32> = graph
            .ackers()
            .iter()
            .filter_map(|r| graph.ack_index(*r))
            .collect();
        crate::run::fork::seed(memory, graph, start, session.dir.run_id, &ackers);
        let before = start.tick.saturating_sub(1);
        let clock = start
            .snapshots
            .iter()
            .find(|(r, _)| *r == Role::Clock)
            .context("a fork's start has no state for the clock")?;
        let resume = formation_runtime::session::Resume {
            tick: before,
            state: clock.1.clone(),
        };
        launcher.spawn_fork_clock(supervisor, resume)?;
        // everyone has acked the tick before, but the recorder: its ack lets the clock start
        // the fork's first tick (`--await-ready`), once every process has had its inputs
        let recorder = graph.ack_index(Role::Recorder);
        let others: Vec<u32> = ackers
            .into_iter()
            .filter(|ix| Some(*ix) != recorder)
            .collect();
        self.restarts.ack_for_all(session, &others, before)?;
        if let Some(ix) = recorder {
            self.restarts.gate_first_tick(ix, before);
        }
        for (role, policy) in &start.stood_in {
            self.restarts.give_up_on(*role, *policy, None);
        }
        for (role, _) in start.snapshots.iter().filter(|(r, _)| *r != Role::Clock) {
            self.restarts
                .restart(*role, None, supervisor, launcher, memory)?;
        }
        Ok(())
    }

    /// Every fault's record; those still under way when the run ended say `pending`.
    pub fn finish(&mut self) -> Vec<FaultRecord> {
        std::mem::take(&mut self.records)
    }

    /// The first half of a look while the recorder gathers tick `k`: the faults whose tick
    /// has come go out, and `crashed`, those that died since the last look ([`dead`]), are
    /// taken in (the recorder has read their last snapshots, and every ack, before it calls
    /// this and [`Recovery::service`] deals with them). Faults go out, and deaths are dated, at
    /// the tick the run is at (which the recorder may trail).
    pub fn deaths(
        &mut self,
        k: u64,
        crashed: Vec<(Role, Death)>,
        supervisor: &mut Supervisor,
        launcher: &Launcher,
        memory: &Memory,
    ) -> Deaths {
        let gathered = k;
        // a fault of tick k goes out once everyone has acked k − 1 (the recorder can be a
        // step ahead of that: it has a participant's last message before its ack)
        let frontier = memory.frontier(&self.lockstep);
        self.injector
            .inject(frontier, supervisor, &mut self.records);
        let k = frontier.max(gathered);
        self.injector
            .continue_stopped(k, supervisor, &mut self.records);
        // killed while they started, and started again already
        for (role, status) in launcher.take_start_kills() {
            let record = self.record_death(k, role);
            let r = &mut self.records[record];
            r.tick_recovered = Some(k);
            r.outcome = Outcome::Recovered;
            r.exit = Some(status.to_string());
        }
        Deaths {
            gathered,
            at: k,
            crashed,
        }
    }

    /// The second half of the look: the participants of `deaths` are restarted or stood in
    /// for, and those under way are brought along.
    pub fn service<Tr: Transport>(
        &mut self,
        deaths: Deaths,
        supervisor: &mut Supervisor,
        launcher: &Launcher,
        memory: &Memory,
        session: &Session<Tr>,
    ) -> Result<()> {
        let Deaths {
            gathered,
            at: k,
            crashed,
        } = deaths;
        if k == 0 && crashed.iter().any(|(_, d)| d.own()) {
            // one that gave up waiting before the first tick, for a program that never came
            if let Some(why) =
                crate::run::external::unplayed(&supervisor.externals, launcher.give_up_s())
            {
                anyhow::bail!(why);
            }
        }
        if !crashed.is_empty() {
            forget_dead(&crashed, launcher, session)?;
        }
        for (role, death) in crashed {
            // a kill this run sent is no failure of the participant's, however often it comes
            if !self.injector.killing(role) {
                self.give_up_on_failing(role, &death, k)?;
            }
            let (status, _) = death.why();
            self.injector.died(role, k, &mut self.records);
            let record = self.record_death(k, role);
            self.records[record].exit = death.0.map(|s| s.to_string());
            // not killed: gone with the host it ran on
            let lost = launcher.hosts.as_ref().and_then(|h| h.lost(role));
            if lost.is_some() {
                let host = launcher
                    .hosts
                    .as_ref()
                    .and_then(|h| h.away(role).map(str::to_string));
                if let Some(host) = &host {
                    // nothing goes there any more, and nobody there is waited for
                    session.transport.lose_host(host);
                }
                self.records[record].lost_with_host = host;
            }
            match (Policy::of(&self.scenario.policies, &role.name()), &lost) {
                (Policy::Wait, Some(lost)) => {
                    anyhow::bail!(
                        "{lost}: the run cannot wait for {} there (at tick {k}; under \
                         --policy {}=hold, brake or drop it would go on without it)",
                        role.name(),
                        role.name()
                    );
                }
                (Policy::Wait, None) => {
                    tracing::warn!(
                        "{} died ({status}) at tick {k}; restarting it from its last snapshot",
                        role.name()
                    );
                    let resume =
                        self.restarts
                            .restart(role, Some(record), supervisor, launcher, memory)?;
                    self.records[record].ticks_lost = k.saturating_sub(resume) + 1;
                }
                (policy, _) => {
                    let how = match &lost {
                        Some(lost) => format!("was lost with {lost}"),
                        None => "died".to_string(),
                    };
                    tracing::warn!(
                        "{} {how} at tick {k}; going on without it ({policy:?})",
                        role.name()
                    );
                    let r = &mut self.records[record];
                    r.policy = policy;
                    r.outcome = Outcome::WentOnWithoutIt;
                    self.restarts.give_up_on(role, policy, Some(record));
                }
            }
        }
        self.restarts.progress(session, memory, &mut self.records)?;
        self.restarts
            .stand_in(gathered, session, memory, &mut self.records)?;
        Ok(())
    }

    /// Counts `role`'s death at tick `k`; an error once it has failed by itself there
    /// [`FAILURES_IN_A_ROW`] times, or died there [`DEATHS_IN_A_ROW`] times, in a row (a death
    /// at another tick starts the counts again).
    fn give_up_on_failing(&mut self, role: Role, death: &Death, k: u64) -> Result<()> {
        let (at, deaths, own) = self.failures.entry(role).or_insert((k, 0, 0));
        if *at != k {
            (*at, *deaths, *own) = (k, 0, 0);
        }
        *deaths += 1;
        *own += u32::from(death.own());
        let name = role.name();
        let (status, who) = death.why();
        if *own >= FAILURES_IN_A_ROW {
            anyhow::bail!(
                "{name} failed by itself ({status}) at tick {k}, {own} times in a row, restarted \
                 after each: it fails there again, so the run stops (its own messages are above)"
            );
        }
        if *deaths >= DEATHS_IN_A_ROW {
            anyhow::bail!(
                "{name} died at tick {k} {deaths} times in a row, restarted after each (the last \
                 time: {status}); {who}, so the run stops"
            );
        }
        Ok(())
    }

    /// The record of `role`'s death at tick `k`: the injected kill's, or a new one for a death
    /// nobody here caused.
    fn record_death(&mut self, k: u64, role: Role) -> usize {
        let record = match self.injector.take_kill(role) {
            Some((since, i)) => {
                self.records[i].detect_ms = Some(since.as_secs_f64() * 1e3);
                i
            }
            None => {
                self.records
                    .push(FaultRecord::new(FaultKind::Kill, role, false, None));
                self.records.len() - 1
            }
        };
        self.records[record].tick_detected = Some(k);
        record
    }
}

/// The ports of the `crashed` leave the services, here and on the other hosts still there,
/// before anyone starts again.
fn forget_dead<Tr: Transport>(
    crashed: &[(Role, Death)],
    launcher: &Launcher,
    session: &Session<Tr>,
) -> Result<()> {
    let cleaned = session.transport.forget_dead();
    tracing::debug!("cleared from the transport: {cleaned}");
    if let Some(hosts) = &launcher.hosts {
        let mut away: Vec<&str> = crashed
            .iter()
            .filter(|(r, _)| hosts.lost(*r).is_none())
            .filter_map(|(r, _)| hosts.away(*r))
            .collect();
        away.sort_unstable();
        away.dedup();
        for host in away {
            hosts.forget_dead(host)?;
        }
    }
    Ok(())
}
