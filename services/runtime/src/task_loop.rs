//! The one loop every participant process but the clock runs, over any transport: for each
//! tick, wait for the inputs the tick graph names for it, step the task, publish what it made
//! on its streams, then snapshot and ack.

use super::ports::{rejected, Awaited, Input};
use super::session::{ParticipantArgs, Program, Session, TickReport};
use super::transport::{Sink, Transport};
use super::RuntimeError;
use formation_tasks::graph::{Lag, Router, Take};
use formation_tasks::participants::{Inputs, Outputs, Task};
use formation_tasks::state::{decode, encode};
use formation_tasks::Role;
use ipc_types::{Message, Payload};
use std::time::Instant;

/// Joins the run named in `args` as `role` over the transport it names and runs task `T`
/// to the end of the run; the exit code says how it went.
pub fn program<T: Task>(role: Role, args: &ParticipantArgs) -> std::process::ExitCode {
    struct Runs<T>(std::marker::PhantomData<T>);
    impl<T: Task> Program for Runs<T> {
        fn serve<Tr: Transport>(self, session: Session<Tr>) -> Result<(), RuntimeError> {
            serve::<T, Tr>(session)
        }
    }
    super::exit_code(
        &role.name(),
        super::session::serve(role, args, Runs::<T>(std::marker::PhantomData)),
    )
}

/// One input the task waits for: where its messages come from, the tick of its consumer it
/// belongs to, and its stream's name (for the messages).
struct Wanted {
    input: Input,
    lag: Lag,
    name: String,
}

/// Everything a task waits for at one tick, and what of it has come.
struct Gathering {
    wanted: Vec<Wanted>,
    /// One message (or none yet) per input, for the tick `k`.
    slots: Vec<Option<Message>>,
    k: u64,
}

impl Gathering {
    fn open<Tr: Transport>(session: &Session<Tr>) -> Result<Self, RuntimeError> {
        let graph = &session.graph;
        let wanted = graph
            .inputs(session.role)
            .into_iter()
            .filter(|(_, c)| c.take == Take::Wait)
            .map(|(id, c)| {
                Ok(Wanted {
                    input: session.input(id)?,
                    lag: c.lag,
                    name: graph.stream(id).short_name(),
                })
            })
            .collect::<Result<Vec<_>, RuntimeError>>()?;
        let slots = vec![None; wanted.len()];
        Ok(Self {
            wanted,
            slots,
            k: 0,
        })
    }

    /// Starts gathering the inputs of tick `k`.
    fn begin(&mut self, k: u64) {
        self.k = k;
        self.slots.iter_mut().for_each(|s| *s = None);
    }

    fn rejected(&self) -> u64 {
        rejected(self.wanted.iter().map(|w| &w.input))
    }
}

impl Awaited for Gathering {
    fn ready(&mut self) -> Result<bool, RuntimeError> {
        let mut all = true;
        for (w, slot) in self.wanted.iter_mut().zip(&mut self.slots) {
            // an input of the tick before has none at tick 0
            if let Some(t) = w.lag.source_tick(self.k) {
                all &= w.input.fill(slot, t)?;
            }
        }
        Ok(all)
    }

    fn missing(&self) -> String {
        let names: Vec<&str> = self
            .wanted
            .iter()
            .zip(&self.slots)
            .filter(|(w, s)| s.is_none() && w.lag.source_tick(self.k).is_some())
            .map(|(w, _)| w.name.as_str())
            .collect();
        format!("{} of tick {}", names.join(", "), self.k)
    }
}

/// The task's data streams (its acks and snapshots are the session's), found by the messages
/// it makes.
struct Publishing {
    router: Router,
    sinks: Vec<Option<Box<dyn Sink>>>,
    role: Role,
}

impl Publishing {
    fn open<Tr: Transport>(session: &Session<Tr>) -> Result<Self, RuntimeError> {
        let graph = &session.graph;
        let mut sinks: Vec<Option<Box<dyn Sink>>> =
            (0..graph.streams.len()).map(|_| None).collect();
        for id in graph.outputs(session.role) {
            if !matches!(graph.stream(id).payload, Payload::Ack | Payload::Snapshot) {
                sinks[id] = Some(session.output(id)?);
            }
        }
        Ok(Self {
            router: graph.router(),
            sinks,
            role: session.role,
        })
    }

    fn publish(&self, out: &Outputs) -> Result<(), RuntimeError> {
        for m in out.messages() {
            let sink = self
                .router
                .stream(m.payload(), m.robot())
                .and_then(|id| self.sinks.get(id)?.as_ref())
                .ok_or_else(|| RuntimeError::NotPublished {
                    role: self.role.name(),
                    payload: m.payload().name(),
                    robot: m.robot().map(|r| r.name()),
                })?;
            sink.send(m)?;
        }
        Ok(())
    }
}

/// Runs task `T` as the session's participant until the run's last tick.
pub fn serve<T: Task, Tr: Transport>(session: Session<Tr>) -> Result<(), RuntimeError> {
    let role = session.role;
    if !session.graph.roster.has(role) {
        return Err(RuntimeError::NotInRun {
            role: role.name(),
            followers: session.graph.roster.followers,
        });
    }
    let mut task = T::build(&session.scenario, session.dir.run_id, role)?;
    if let Some(r) = &session.resume {
        task.resume(decode(&r.state)?);
    }
    let mut inputs = Gathering::open(&session)?;
    let outputs = Publishing::open(&session)?;
    let mut out = Outputs::default();
    session.run(|ticks| {
        for k in ticks.range() {
            inputs.begin(k);
            let wait = match k {
                // the first tick comes once every participant has started
                0 => ticks.waiter().until_started(&mut inputs)?,
                _ => ticks.waiter().until(&mut inputs)?,
            };
            let start = Instant::now();
            out.clear();
            Inputs::of(&inputs.slots, |i| task.step(k, i, &mut out));
            session.transport.batch(|| {
                outputs.publish(&out)?;
                let report = TickReport {
                    wait,
                    compute: start.elapsed(),
                    rejected: inputs.rejected(),
                    state: encode(task.state())?,
                    defer_ack: false,
                };
                ticks.done(k, report)
            })?;
        }
        Ok(())
    })
}
