//! The in-process runner: every participant's task stepped in the tick graph's order
//! ([`Graph::step_order`]), each message put in its stream's slot and handed to the tasks that
//! consume it, with no IPC in between. A distributed run goes through the same tasks and the
//! same graph, so both give the same bytes.

use crate::participants::{build, Inputs, Outputs, Stepper};
use crate::record::{Frame, FrameLayout, RecordError, Recorder};
use crate::runtime::graph::{Graph, Lag, StreamId, Take};
use crate::runtime::{Role, Roster};
use crate::scenario::Scenario;
use ipc_types::{Message, Payload, RobotId, Tick};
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
    let mut runner = Runner::new(s, run_id);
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

/// One participant and where its inputs and outputs lie among the streams.
#[derive(Clone)]
struct Wired {
    task: Box<dyn Stepper>,
    inputs: Vec<(StreamId, Lag)>,
}

/// Every participant of a run in one process, and the messages of the tick last stepped.
#[derive(Clone)]
pub struct Runner {
    graph: Graph,
    layout: FrameLayout,
    clock: crate::participants::Clock,
    tasks: Vec<Wired>,
    /// The stream each (payload, robot) is published on.
    routes: HashMap<(Payload, Option<RobotId>), StreamId>,
    tick_stream: StreamId,
    /// The messages of this tick and of the one before, by stream.
    now: Vec<Option<Message>>,
    before: Vec<Option<Message>>,
    inputs: Vec<Option<Message>>,
    out: Outputs,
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
        let tasks = graph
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
                Some(Wired { task, inputs })
            })
            .collect();
        let routes = graph
            .streams
            .iter()
            .enumerate()
            .map(|(id, st)| ((st.payload, st.robot()), id))
            .collect();
        let tick_stream = graph.find(Payload::Tick, None).unwrap_or(0);
        let n = graph.streams.len();
        Self {
            layout: FrameLayout::new(&graph),
            graph,
            clock,
            tasks,
            routes,
            tick_stream,
            now: vec![None; n],
            before: vec![None; n],
            inputs: Vec::new(),
            out: Outputs::default(),
        }
    }

    pub fn ticks(&self) -> u64 {
        self.clock.ticks()
    }

    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// Steps the next tick; returns it, or `None` when the run is complete.
    pub fn step(&mut self) -> Option<u64> {
        let tick: Tick = self.clock.step()?;
        let k = tick.header.tick;
        std::mem::swap(&mut self.now, &mut self.before);
        self.now.iter_mut().for_each(|m| *m = None);
        self.now[self.tick_stream] = Some(Message::Tick(tick));
        for wired in &mut self.tasks {
            self.inputs.clear();
            for (id, lag) in &wired.inputs {
                let slot = match lag {
                    Lag::Same => &self.now[*id],
                    Lag::Previous => &self.before[*id],
                };
                self.inputs.push(slot.clone());
            }
            self.out.messages.clear();
            wired
                .task
                .step(k, &Inputs::new(&self.inputs), &mut self.out);
            for m in self.out.messages.drain(..) {
                if let Some(id) = self.routes.get(&(m.payload(), m.robot())) {
                    self.now[*id] = Some(m);
                }
            }
        }
        Some(k)
    }

    /// The messages of tick `k`, the one last stepped.
    pub fn frame(&self, k: u64) -> Frame<'_> {
        Frame {
            tick: k,
            layout: &self.layout,
            slots: &self.now,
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
