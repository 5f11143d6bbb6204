//! What keeps a run going after a participant died. Under `wait` it is restarted from its last
//! snapshot and handed again the inputs of the tick it resumes at, which its predecessor had
//! consumed: the tick graph says which streams those are and at which tick. Every task is
//! deterministic, so the run's bytes are those of a run without faults. Under `hold`, `brake`
//! or `drop` a stand-in task takes its place for the rest of the run.

use crate::run::faults::{FaultRecord, Outcome};
use crate::run::launcher::Launcher;
use crate::run::supervisor::Supervisor;
use anyhow::Result;
use formation_runtime::memory::Memory;
use formation_runtime::session::Resume;
use formation_runtime::transport::{Sink, Transport};
use formation_runtime::{RuntimeError, Session};
use formation_tasks::graph::{Graph, StreamId, Take};
use formation_tasks::participants::{team, Inputs, Outputs, StandIn, Stepper};
use formation_tasks::scenario::{Policy, Scenario};
use formation_tasks::Role;
use ipc_types::{Ack, Header, Message, Payload, READY};
use std::collections::HashMap;
use std::time::Instant;

/// Publishers the recorder hands messages again with (or stands in with), by stream.
#[derive(Default)]
struct Replayer {
    sinks: HashMap<StreamId, Box<dyn Sink>>,
    /// READY acks replayed to a restarted clock, by ack index: the recorder reads them back
    /// too, and they do not mean that participant has started again.
    replayed_ready: HashMap<u32, i64>,
}

impl Replayer {
    fn send<Tr: Transport>(
        &mut self,
        session: &Session<Tr>,
        id: StreamId,
        m: &Message,
    ) -> Result<(), RuntimeError> {
        tracing::debug!(
            "replaying {} tick {}",
            session.graph.stream(id).short_name(),
            m.header().tick
        );
        let sink = match self.sinks.entry(id) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => e.insert(session.replay_output(id)?),
        };
        sink.send(m)
    }

    /// Acks `tick` on behalf of participant `ix` (one that died or is stood in for; the clock
    /// ignores an ack of a tick it is past).
    fn ack_for<Tr: Transport>(
        &mut self,
        session: &Session<Tr>,
        ix: u32,
        tick: u64,
    ) -> Result<(), RuntimeError> {
        let Some(id) = session.graph.find(Payload::Ack, None) else {
            return Ok(());
        };
        let ack = Ack {
            header: Header::new(session.dir.run_id, tick),
            participant: ix,
            rejected: 0,
            compute_ns: 0,
            wait_ns: 0,
        };
        self.send(session, id, &Message::Ack(ack))
    }

    /// Says READY on behalf of participant `ix` (which the recorder will read back).
    fn ready_for<Tr: Transport>(
        &mut self,
        session: &Session<Tr>,
        ix: u32,
    ) -> Result<(), RuntimeError> {
        *self.replayed_ready.entry(ix).or_insert(0) += 1;
        self.ack_for(session, ix, READY)
    }

    /// READYs of participant `ix` that came from the participant itself.
    fn ready_count(&self, memory: &Memory, ix: u32) -> i64 {
        i64::from(memory.ready.get(&ix).copied().unwrap_or(0))
            - self.replayed_ready.get(&ix).copied().unwrap_or(0)
    }
}

/// A restarted participant on its way back.
struct Pending {
    role: Role,
    /// The first tick it steps.
    resume_tick: u64,
    detected: Instant,
    ready_before: i64,
    replayed: bool,
    /// Its fault record (none for a fork's start: [`crate::run::recovery::Recovery::start_from`]).
    record: Option<usize>,
    /// Times [`Restarts::progress`] has looked at it.
    looks: u32,
}

/// A participant the run goes on without, and the stand-in that publishes in its place (made
/// at the first tick it did not publish, from what it published last).
struct Gone {
    role: Role,
    policy: Policy,
    stand_in: Option<Box<dyn Stepper>>,
    /// The data streams it published on (a tick with all of them needs no stand-in).
    own: Vec<StreamId>,
    /// Its fault record (none for one a fork starts without).
    record: Option<usize>,
    /// The last tick stood in for.
    done: Option<u64>,
    /// Whether the stand-in has said READY for it (if it died before it did).
    readied: bool,
}

pub struct Restarts {
    graph: Graph,
    scenario: Scenario,
    pending: Vec<Pending>,
    gone: Vec<Gone>,
    replayer: Replayer,
    /// A fork's first tick held: the recorder's ack (by ack index) of the tick before, sent
    /// once every process the fork started has been handed its inputs.
    gate: Option<(u32, u64)>,
}

impl Restarts {
    pub fn new(graph: Graph, scenario: &Scenario) -> Self {
        Self {
            graph,
            scenario: scenario.clone(),
            pending: Vec::new(),
            gone: Vec::new(),
            replayer: Replayer::default(),
            gate: None,
        }
    }

    /// Holds a fork's first tick (`tick` + 1, which its clock starts only once everyone has
    /// acked `tick`, the recorder too, ack index `recorder`) until every process started with
    /// it has been handed the inputs it takes from `tick`: no participant waits at the first
    /// tick for what the orchestrator has yet to hand it.
    pub fn gate_first_tick(&mut self, recorder: u32, tick: u64) {
        self.gate = Some((recorder, tick));
    }

    /// Acks `tick` on behalf of each of `ackers` (by ack index): a fork's clock, resumed after
    /// it, takes it as everyone's last ack.
    pub fn ack_for_all<Tr: Transport>(
        &mut self,
        session: &Session<Tr>,
        ackers: &[u32],
        tick: u64,
    ) -> Result<(), RuntimeError> {
        for ix in ackers {
            self.replayer.ack_for(session, *ix, tick)?;
        }
        Ok(())
    }

    /// Whether `role` was restarted and is not back yet.
    pub fn restarting(&self, role: Role) -> bool {
        self.pending.iter().any(|p| p.role == role)
    }

    /// Whether the run goes on without `role` (a stand-in publishes in its place).
    pub fn gone(&self, role: Role) -> bool {
        self.gone.iter().any(|g| g.role == role)
    }

    /// Whether a restarted participant is still catching up.
    pub fn catching_up(&self) -> bool {
        !self.pending.is_empty()
    }

    /// Whether the run goes on without someone, whose stand-in publishes at the looks.
    pub fn standing_in(&self) -> bool {
        !self.gone.is_empty()
    }

    /// Starts `role` again from its last snapshot; returns the first tick it will step. Its
    /// fault record is `record`.
    pub fn restart(
        &mut self,
        role: Role,
        record: Option<usize>,
        supervisor: &mut Supervisor,
        launcher: &Launcher,
        memory: &Memory,
    ) -> Result<u64> {
        let detected = Instant::now();
        let snapshot = memory.snapshots.get(&role);
        let resume_tick = snapshot.map_or(0, |(t, _)| t + 1);
        let resume = snapshot.map(|(tick, state)| Resume {
            tick: *tick,
            state: state.clone(),
        });
        let ready_before = self
            .graph
            .ack_index(role)
            .map_or(0, |i| self.replayer.ready_count(memory, i));
        launcher.spawn(supervisor, role, resume)?;
        tracing::debug!(
            "{} started again (pid {:?}) to resume at tick {resume_tick}; {} restart(s) of it \
             already under way; READYs it said before: {ready_before}",
            role.name(),
            supervisor.pid_of(role),
            self.pending.iter().filter(|p| p.role == role).count()
        );
        self.pending.push(Pending {
            role,
            resume_tick,
            detected,
            ready_before,
            replayed: false,
            record,
            looks: 0,
        });
        Ok(resume_tick)
    }

    /// Goes on without `role` under `policy`: a stand-in publishes in its place from the first
    /// tick it did not publish.
    pub fn give_up_on(&mut self, role: Role, policy: Policy, record: Option<usize>) {
        let own = self
            .graph
            .outputs(role)
            .into_iter()
            .filter(|id| {
                !matches!(
                    self.graph.stream(*id).payload,
                    Payload::Ack | Payload::Snapshot
                )
            })
            .collect();
        self.gone.push(Gone {
            role,
            policy,
            stand_in: None,
            own,
            record,
            done: None,
            readied: false,
        });
    }

    /// The stand-in for `role`, made at tick `k` (the first it did not publish), from what it
    /// published the tick before.
    fn make_stand_in(
        &self,
        role: Role,
        policy: Policy,
        memory: &Memory,
        run_id: u64,
        k: u64,
    ) -> StandIn {
        let published = |p: Payload| {
            let id = self.graph.find(p, role.robot())?;
            k.checked_sub(1)
                .and_then(|before| memory.message(before, id))
                .or_else(|| memory.latest(id))
        };
        team::stand_in_after(&self.scenario, run_id, role, policy, &published)
    }

    /// Replays inputs to restarted participants once they are ready, and notes when they are
    /// back.
    pub fn progress<Tr: Transport>(
        &mut self,
        session: &Session<Tr>,
        memory: &Memory,
        records: &mut [FaultRecord],
    ) -> Result<()> {
        let ticks = self.scenario.ticks();
        let mut i = 0;
        while i < self.pending.len() {
            let p = &mut self.pending[i];
            let index = self.graph.ack_index(p.role);
            // the clock has no READY: it was ready when `spawn` returned, but the acks sent
            // while it was down reach the recorder's memory only at the next look
            let ready = match index {
                Some(ix) => self.replayer.ready_count(memory, ix) > p.ready_before,
                None => p.looks > 0,
            };
            p.looks += 1;
            // what it missed is replayed from the recorder's memory, so the recorder must have
            // reached its resume tick (it may trail the run by its window; the run waits for
            // the restarted one meanwhile). The clock's inputs, the acks, are kept as they come.
            let caught_up = p.role == Role::Clock
                || memory
                    .gathering()
                    .is_some_and(|g| g >= p.resume_tick.min(ticks.saturating_sub(1)));
            if ready && caught_up && !p.replayed {
                p.replayed = true;
                tracing::debug!(
                    "{} is ready: replaying its inputs from tick {} (memory holds ticks {:?})",
                    p.role.name(),
                    p.resume_tick,
                    memory.ticks().collect::<Vec<_>>()
                );
                replay(
                    &self.graph,
                    &mut self.replayer,
                    session,
                    memory,
                    p.role,
                    p.resume_tick,
                )?;
                // it may have died after its snapshot of the tick before and before that tick's
                // ack: ack it on its behalf
                if let (Some(ix), Some(before)) = (index, p.resume_tick.checked_sub(1)) {
                    self.replayer.ack_for(session, ix, before)?;
                }
            }
            // a process restarted after its last tick has nothing to step: it is back once ready
            let back = p.replayed
                && index.is_none_or(|ix| {
                    p.resume_tick >= ticks
                        || memory
                            .last_ack
                            .get(&ix)
                            .is_some_and(|t| *t >= p.resume_tick)
                });
            if back {
                if let Some(r) = p.record.map(|i| &mut records[i]) {
                    r.tick_recovered = Some(p.resume_tick.min(ticks));
                    r.restart_ms = Some(p.detected.elapsed().as_secs_f64() * 1e3);
                    r.outcome = if p.resume_tick >= ticks {
                        Outcome::FinishedBeforeIt
                    } else {
                        Outcome::Recovered
                    };
                }
                tracing::info!("{} is back at tick {}", p.role.name(), p.resume_tick);
                self.pending.remove(i);
            } else {
                i += 1;
            }
        }
        // the processes a fork started are the restarts without a fault record
        let mut started = self.pending.iter().filter(|p| p.record.is_none());
        if let (Some((ix, tick)), true) = (self.gate, started.all(|p| p.replayed)) {
            self.gate = None;
            self.replayer.ack_for(session, ix, tick)?;
        }
        Ok(())
    }

    /// Publishes, for each participant the run goes on without, its stand-in's output of tick
    /// `k` and its ack, once the stand-in's inputs of that tick have come.
    pub fn stand_in<Tr: Transport>(
        &mut self,
        k: u64,
        session: &Session<Tr>,
        memory: &Memory,
        records: &mut [FaultRecord],
    ) -> Result<(), RuntimeError> {
        let Some(now) = memory.at(k) else {
            return Ok(());
        };
        for gi in 0..self.gone.len() {
            let g = &self.gone[gi];
            if g.done.is_some_and(|d| d >= k) {
                continue;
            }
            // what it published itself before it died needs no stand-in (the recorder may be
            // ticks behind the run)
            if g.stand_in.is_none()
                && !g.own.is_empty()
                && g.own.iter().all(|id| now[*id].is_some())
            {
                // it may have died before its ack of that tick
                if let Some(ix) = self.graph.ack_index(g.role) {
                    self.replayer.ack_for(session, ix, k)?;
                }
                self.gone[gi].done = Some(k);
                continue;
            }
            if g.stand_in.is_none() {
                let made = self.make_stand_in(g.role, g.policy, memory, session.dir.run_id, k);
                if let Some(r) = g.record.map(|i| &mut records[i]) {
                    r.tick_stood_in = Some(k);
                }
                self.gone[gi].stand_in = Some(Box::new(made));
            }
            let g = &mut self.gone[gi];
            let ack_index = self.graph.ack_index(g.role);
            if let (false, Some(ix)) = (g.readied, ack_index) {
                // it died before it said READY (the clock would wait for it): say it for it
                g.readied = true;
                if self.replayer.ready_count(memory, ix) <= 0 {
                    self.replayer.ready_for(session, ix)?;
                }
            }
            if let (None, Some(ix), Some(before)) = (g.done, ack_index, k.checked_sub(1)) {
                // it may have died after its output of the tick before and before that tick's
                // ack: ack it on its behalf
                self.replayer.ack_for(session, ix, before)?;
            }
            // its inputs of tick k: each of the tick its lag says (none before tick 0)
            let mut inputs: Vec<Option<Message>> = Vec::new();
            let mut complete = true;
            for (id, c) in self.graph.inputs(g.role) {
                if c.take != Take::Wait {
                    continue;
                }
                match c.lag.source_tick(k) {
                    None => inputs.push(None),
                    Some(t) => {
                        let m = if t == k {
                            now[id].as_ref()
                        } else {
                            memory.message(t, id)
                        };
                        complete &= m.is_some();
                        inputs.push(m.cloned());
                    }
                }
            }
            if !complete {
                continue;
            }
            let mut out = Outputs::default();
            if let Some(stand_in) = g.stand_in.as_mut() {
                Inputs::of(&inputs, |inputs| stand_in.step(k, inputs, &mut out));
            }
            for m in out.messages() {
                if let Some(id) = self.graph.find(m.payload(), m.robot()) {
                    self.replayer.send(session, id, m)?;
                }
            }
            if let Some(ix) = ack_index {
                self.replayer.ack_for(session, ix, k)?;
            }
            g.done = Some(k);
            if let Some(r) = g.record.map(|i| &mut records[i]) {
                r.ticks_lost = (k + 1).saturating_sub(r.tick_detected.unwrap_or(k));
            }
        }
        Ok(())
    }
}

/// Publishes again the inputs `role` needs from tick `r` on: those of tick r and, where they
/// were already published before the restarted process subscribed, of tick r + 1 (lockstep
/// keeps everyone within one tick of the recorder, and an input keeps one early message).
fn replay<Tr: Transport>(
    graph: &Graph,
    out: &mut Replayer,
    session: &Session<Tr>,
    memory: &Memory,
    role: Role,
    r: u64,
) -> Result<(), RuntimeError> {
    for (id, consumer) in graph.inputs(role) {
        if consumer.take != Take::Wait {
            continue;
        }
        for t in [r, r + 1] {
            let Some(source) = consumer.lag.source_tick(t) else {
                continue;
            };
            if graph.stream(id).payload == Payload::Ack {
                // a clock restarted before its first snapshot waits for READY again: from
                // everyone that said it (the others say it themselves when they are ready). One
                // resumed from a snapshot waits for none, and a READY replayed to it would be
                // read back as the READY of someone restarted meanwhile
                if t == r && r == 0 {
                    for ix in memory.ready.keys() {
                        out.ready_for(session, *ix)?;
                    }
                }
                for a in memory.acks.get(&source).into_iter().flatten() {
                    out.send(session, id, &Message::Ack(*a))?;
                }
                // and how far each has acked: the recorder's ack it waits for is of an older
                // tick than any kept
                if t == r {
                    for (ix, tick) in &memory.last_ack {
                        out.ack_for(session, *ix, *tick)?;
                    }
                }
            } else if let Some(m) = memory.message(source, id) {
                let m = m.clone();
                out.send(session, id, &m)?;
            } else {
                tracing::debug!(
                    "{}: no {} of tick {source} in the memory to replay",
                    role.name(),
                    graph.stream(id).short_name()
                );
            }
        }
    }
    Ok(())
}
