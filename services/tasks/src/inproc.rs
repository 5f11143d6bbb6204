//! The in-process runner: every participant's task stepped in the tick graph's order
//! ([`Graph::step_order`]) over one table holding the last message of each stream, with no IPC
//! in between. A distributed run goes through the same tasks and the same graph, so both give
//! the same bytes.

use crate::error::TaskError;
use crate::graph::{Graph, Lag, Router, StreamId, Take};
use crate::participants::{build, team, Inputs, Outputs, Stepper};
use crate::record::{Frame, FrameLayout, RecordError, Recorder};
use crate::scenario::{Policy, Scenario};
use crate::{Role, Roster};
use ipc_types::{Message, Payload};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};

/// Runs `s` to the end, feeding every tick to `recorder`, unless `stop` is set (then it ends
/// with [`RecordError::Interrupted`]); `progress(k, ticks)` is called every `progress_every`
/// ticks.
pub fn run(
    s: &Scenario,
    run_id: u64,
    recorder: &mut Recorder<'_>,
    stop: &AtomicBool,
    progress_every: u64,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<(), RecordError> {
    run_from(
        Runner::new(s, run_id),
        recorder,
        stop,
        progress_every,
        progress,
    )
}

/// [`run`] from where `runner` is (a fork: [`Runner::fork`]).
pub fn run_from(
    mut runner: Runner,
    recorder: &mut Recorder<'_>,
    stop: &AtomicBool,
    progress_every: u64,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<(), RecordError> {
    let ticks = runner.ticks();
    while let Some(k) = runner.step() {
        if stop.load(Ordering::Relaxed) {
            return Err(RecordError::Interrupted);
        }
        recorder.record(&runner.frame(k))?;
        if progress_every > 0 && k % progress_every == 0 {
            progress(k, ticks);
        }
    }
    progress(ticks, ticks);
    Ok(())
}

/// One participant, the streams it waits for, and what it published last (its own buffer, so
/// each message is overwritten in place from tick to tick).
#[derive(Clone)]
struct Wired {
    task: Box<dyn Stepper>,
    inputs: Vec<(StreamId, Lag)>,
    out: Outputs,
    /// The policy `task` stands in for the participant under, if it is a stand-in
    /// ([`Runner::with_stand_ins`]).
    stood_in: Option<Policy>,
}

/// A participant a run went on without: from tick `from` on, a stand-in under `policy`
/// published in its place (a distributed run's fault record says so).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoodIn {
    pub role: Role,
    pub policy: Policy,
    pub from: u64,
}

/// Where a run of processes goes on from a runner's state: what each process would resume from
/// after a restart at `tick` (the state after tick − 1, the clock's included), the messages of
/// tick − 1 (those of them a participant takes at `tick`), and the participants stood in for.
#[derive(Debug, Clone)]
pub struct Start {
    pub tick: u64,
    pub snapshots: Vec<(Role, Vec<u8>)>,
    pub before: Vec<Message>,
    pub stood_in: Vec<(Role, Policy)>,
}

/// Every participant of a run in one process, and the messages of the tick last stepped.
#[derive(Clone)]
pub struct Runner {
    graph: Graph,
    layout: FrameLayout,
    clock: crate::participants::Clock,
    /// In the graph's order of steps.
    tasks: Vec<Wired>,
    router: Router,
    tick_stream: StreamId,
    /// The last message of each stream: while a tick is stepped, this tick's for the streams
    /// whose publisher has stepped (`fresh`), the tick before's for the others.
    table: Vec<Option<Message>>,
    fresh: Vec<bool>,
    /// What stand-ins are made from.
    scenario: Scenario,
    run_id: u64,
    /// Stand-ins still to take a participant's place.
    stand_ins: Vec<StoodIn>,
}

impl Runner {
    /// The participants of `s` for run `run_id`, before tick 0.
    pub fn new(s: &Scenario, run_id: u64) -> Self {
        let mut roster = Roster::new(s.followers.len());
        roster.recorder = false;
        let graph = Graph::new(roster);
        let team = build(s, run_id);
        let clock = team.clock.clone();
        let mut by_role: HashMap<Role, Box<dyn Stepper>> = team.into_steppers();
        let tasks: Vec<Wired> = graph
            .step_order()
            .into_iter()
            .filter_map(|role| {
                let task = by_role.remove(&role)?;
                let inputs = graph
                    .inputs(role)
                    .into_iter()
                    .filter(|(_, c)| c.take == Take::Wait)
                    .map(|(id, c)| (id, c.lag))
                    .collect();
                Some(Wired {
                    task,
                    inputs,
                    out: Outputs::default(),
                    stood_in: None,
                })
            })
            .collect();
        let n = graph.streams.len();
        Self {
            layout: FrameLayout::new(&graph),
            router: graph.router(),
            tick_stream: graph.find(Payload::Tick, None).unwrap_or(0),
            graph,
            clock,
            tasks,
            table: vec![None; n],
            fresh: vec![false; n],
            scenario: s.clone(),
            run_id,
            stand_ins: Vec::new(),
        }
    }

    /// This run as one that went on without some participants, each replaced by its stand-in
    /// from the tick its record names, as the orchestrator of a distributed run replaces it
    /// (from what it published the tick before: [`team::stand_in_after`]).
    pub fn with_stand_ins(mut self, stand_ins: &[StoodIn]) -> Result<Self, TaskError> {
        for g in stand_ins {
            let known = self.tasks.iter().any(|w| w.task.role() == g.role);
            if !known || g.policy == Policy::Wait || g.role.robot().is_none() {
                return Err(TaskError::Fork {
                    what: format!(
                        "a stand-in for {} under {}: a run stands in for the leader, a \
                         virtual robot or a follower under hold, brake or drop",
                        g.role.name(),
                        g.policy.name()
                    ),
                });
            }
        }
        self.stand_ins = stand_ins.to_vec();
        Ok(self)
    }

    pub fn ticks(&self) -> u64 {
        self.clock.ticks()
    }

    /// The next tick it would step.
    pub fn next_tick(&self) -> u64 {
        self.clock.state().next_tick
    }

    /// Steps every tick before `tick` (none past the run's last), recording nothing: the state
    /// the run had when `tick` began.
    pub fn advance_to(&mut self, tick: u64) {
        while self.next_tick() < tick && self.step().is_some() {}
    }

    /// The participants of `s` (other gains, planner, observer, obstacles, duration), each in
    /// the state this runner's has, with the messages of the tick last stepped: a run of `s`
    /// that goes on from here. Refused where the state cannot be carried: another follower
    /// count, another dt.
    pub fn fork(&self, s: &Scenario, run_id: u64) -> Result<Runner, TaskError> {
        let had = self.graph.streams.len();
        let mut next = Runner::new(s, run_id);
        if next.graph.streams.len() != had || next.tasks.len() != self.tasks.len() {
            return Err(TaskError::Fork {
                what: format!(
                    "a run of {} followers in one of {}: the follower count must stay",
                    self.graph.roster.followers, next.graph.roster.followers
                ),
            });
        }
        if next.clock.dt() != self.clock.dt() {
            return Err(TaskError::Fork {
                what: format!(
                    "a run at dt = {} s in one at dt = {} s: dt must stay",
                    self.clock.dt(),
                    next.clock.dt()
                ),
            });
        }
        for (to, from) in next.tasks.iter_mut().zip(&self.tasks) {
            if from.stood_in.is_some() {
                // the run goes on without it, as the original did
                to.task = from.task.clone();
                to.stood_in = from.stood_in;
            } else {
                to.task.restore(&from.task.snapshot()?)?;
            }
            to.out = from.out.clone();
        }
        // one due as the fork begins takes its place as the first tick begins, as here
        let k = self.next_tick();
        next.stand_ins = self
            .stand_ins
            .iter()
            .filter(|g| g.from == k)
            .copied()
            .collect();
        next.clock.resume(*self.clock.state());
        next.table = self.table.clone();
        next.fresh = self.fresh.clone();
        Ok(next)
    }

    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// Where a run of processes goes on from here ([`Start`]).
    pub fn start(&self) -> Result<Start, TaskError> {
        let mut snapshots = vec![(Role::Clock, crate::state::encode(self.clock.state())?)];
        let mut stood_in = Vec::new();
        let k = self.next_tick();
        for w in &self.tasks {
            let role = w.task.role();
            // stood in for already, or from the tick it starts at
            let due = self
                .stand_ins
                .iter()
                .find(|g| g.role == role && g.from == k);
            match w.stood_in.or(due.map(|g| g.policy)) {
                Some(policy) => stood_in.push((role, policy)),
                None => snapshots.push((role, w.task.snapshot()?)),
            }
        }
        Ok(Start {
            tick: k,
            snapshots,
            before: self.table.iter().flatten().cloned().collect(),
            stood_in,
        })
    }

    /// Steps the next tick; returns it, or `None` when the run is complete.
    pub fn step(&mut self) -> Option<u64> {
        let tick = self.clock.step()?;
        let k = tick.header.tick;
        self.fresh.iter_mut().for_each(|f| *f = false);
        Message::Tick(tick).copy_into(&mut self.table[self.tick_stream]);
        self.fresh[self.tick_stream] = true;
        for task in &mut self.tasks {
            let role = task.task.role();
            if let Some(g) = self
                .stand_ins
                .iter()
                .find(|g| g.role == role && g.from == k)
            {
                // its outputs of the tick before are still in `out`
                let published = |p: Payload| {
                    task.out
                        .messages()
                        .iter()
                        .find(|m| m.payload() == p && m.robot() == role.robot())
                };
                let made =
                    team::stand_in_after(&self.scenario, self.run_id, role, g.policy, &published);
                task.task = Box::new(made);
                task.stood_in = Some(g.policy);
            }
            // an input of this tick is there once its publisher has stepped; one of the tick
            // before until then (the graph's order steps a consumer of k − 1 first)
            let find = |(id, lag): &(StreamId, Lag)| {
                let due = match lag {
                    Lag::Same => self.fresh[*id],
                    Lag::Previous => !self.fresh[*id],
                };
                self.table[*id].as_ref().filter(|_| due)
            };
            task.out.clear();
            let (inputs, out) = (&task.inputs, &mut task.out);
            Inputs::gather(
                inputs.len(),
                |i| find(&inputs[i]),
                |inputs| task.task.step(k, inputs, out),
            );
            for m in task.out.messages() {
                if let Some(id) = self.router.stream(m.payload(), m.robot()) {
                    m.copy_into(&mut self.table[id]);
                    self.fresh[id] = true;
                }
            }
        }
        // what was not published this tick is not in its frame
        for (slot, fresh) in self.table.iter_mut().zip(&self.fresh) {
            if !fresh {
                *slot = None;
            }
        }
        Some(k)
    }

    /// The messages of tick `k`, the one last stepped.
    pub fn frame(&self, k: u64) -> Frame<'_> {
        Frame {
            tick: k,
            layout: &self.layout,
            slots: &self.table,
            acks: &[],
        }
    }

    /// The task of `role`.
    pub fn task(&self, role: Role) -> Option<&dyn Stepper> {
        self.tasks
            .iter()
            .find(|w| w.task.role() == role)
            .map(|w| w.task.as_ref())
    }
}
