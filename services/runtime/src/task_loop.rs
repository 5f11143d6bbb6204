//! The one loop every participant process but the clock runs, over any transport: wait for
//! the inputs the tick graph names for this tick, step the task, publish what it made on its
//! streams, then snapshot and ack (in [`Session::run_ticks`]).

use super::ports::{rejected, Input};
use super::session::{ParticipantArgs, Program, TickReport};
use super::transport::{Sink, Transport};
use super::{RuntimeError, Session};
use formation_tasks::graph::{Lag, Take};
use formation_tasks::participants::{Inputs, Outputs, Task};
use formation_tasks::state::{decode, encode};
use formation_tasks::Role;
use ipc_types::{Message, Payload};
use std::cell::RefCell;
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

/// What one input the task waits for is: its stream's name and the tick it belongs to.
struct Wanted {
    lag: Lag,
    name: String,
}

/// Runs task `T` as the session's participant until the run's last tick.
pub fn serve<T: Task, Tr: Transport>(session: Session<Tr>) -> Result<(), RuntimeError> {
    let role = session.role;
    if !session.graph.roster.has(role) {
        return Err(RuntimeError::Other(format!(
            "{}: the run has {} followers",
            role.name(),
            session.graph.roster.followers
        )));
    }
    let mut task = T::build(&session.scenario, session.dir.run_id, role)?;
    if let Some(r) = &session.resume {
        task.resume(decode(&r.state)?);
    }
    let graph = &session.graph;
    let waits: Vec<_> = graph
        .inputs(role)
        .into_iter()
        .filter(|(_, c)| c.take == Take::Wait)
        .collect();
    let wanted: Vec<Wanted> = waits
        .iter()
        .map(|(id, c)| Wanted {
            lag: c.lag,
            name: graph.stream(*id).short_name(),
        })
        .collect();
    let mut inputs: Vec<Input> = waits
        .iter()
        .map(|(id, _)| session.input(*id))
        .collect::<Result<_, _>>()?;
    // its data streams, by stream (the session publishes its acks and snapshots)
    let router = graph.router();
    let mut outputs: Vec<Option<Box<dyn Sink>>> = (0..graph.streams.len()).map(|_| None).collect();
    for id in graph.outputs(role) {
        if !matches!(graph.stream(id).payload, Payload::Ack | Payload::Snapshot) {
            outputs[id] = Some(session.output(id)?);
        }
    }
    let slots: RefCell<Vec<Option<Message>>> = RefCell::new(vec![None; wanted.len()]);
    let mut out = Outputs::default();
    session.run_ticks(|k, waiter| {
        slots.borrow_mut().iter_mut().for_each(|s| *s = None);
        let missing = || {
            let slots = slots.borrow();
            let names: Vec<&str> = wanted
                .iter()
                .zip(slots.iter())
                .filter(|(w, s)| s.is_none() && w.lag.source_tick(k).is_some())
                .map(|(w, _)| w.name.as_str())
                .collect();
            format!("{} of tick {k}", names.join(", "))
        };
        let ready = || {
            let mut slots = slots.borrow_mut();
            let mut all = true;
            for ((w, input), slot) in wanted.iter().zip(inputs.iter_mut()).zip(slots.iter_mut()) {
                if let Some(t) = w.lag.source_tick(k) {
                    all &= input.fill(slot, t)?;
                }
            }
            Ok(all)
        };
        let wait = match k == 0 {
            true => waiter.until_started(&missing, ready)?,
            false => waiter.until(&missing, ready)?,
        };
        let start = Instant::now();
        out.clear();
        Inputs::of(&slots.borrow(), |inputs| task.step(k, inputs, &mut out));
        for m in out.messages() {
            let sink = router
                .stream(m.payload(), m.robot())
                .and_then(|id| outputs.get(id)?.as_ref());
            match sink {
                Some(sink) => sink.send(m)?,
                None => {
                    return Err(RuntimeError::Other(format!(
                        "{} made a {} of {:?}, which it does not publish",
                        role.name(),
                        m.payload().name(),
                        m.robot().map(|r| r.name())
                    )))
                }
            }
        }
        Ok(TickReport {
            wait,
            compute: start.elapsed(),
            rejected: rejected(&inputs),
            state: encode(task.state())?,
            defer_ack: false,
        })
    })
}
