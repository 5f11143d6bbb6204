//! The one interface every participant implements, in the shape of copper-rs's tasks: built
//! from the scenario, stepped once per tick on the inputs the tick graph gives it
//! (`runtime::graph`), and frozen into / thawed from one serde state. It knows nothing of
//! IPC or of the wall clock: the same task runs in the in-process runner, in its own process
//! over any transport, and as a stand-in inside the orchestrator.

use crate::error::TaskError;
use crate::scenario::Scenario;
use crate::state::{decode, encode};
use crate::Role;
use ipc_types::{Carried, Command, Message, RobotId, RobotState, Scan, Tick, VirtualState};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// The messages a task steps on at one tick: those of its inputs in the graph that have come,
/// where they lie (nothing is copied).
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    slots: &'a [Option<&'a Message>],
}

/// Inputs a task may have before they are gathered on the heap (only the world of a run with
/// more than 14 followers has more).
const FEW: usize = 16;

impl<'a> Inputs<'a> {
    /// Calls `f` with the inputs `input(0)`, …, `input(n − 1)` (one message or none each),
    /// gathered on the stack when there are few.
    pub fn gather<R>(
        n: usize,
        input: impl Fn(usize) -> Option<&'a Message>,
        f: impl FnOnce(&Inputs<'_>) -> R,
    ) -> R {
        let mut few: [Option<&Message>; FEW] = [None; FEW];
        let many: Vec<Option<&Message>>;
        let slots: &[Option<&Message>] = if n <= FEW {
            for (i, slot) in few.iter_mut().take(n).enumerate() {
                *slot = input(i);
            }
            &few[..n]
        } else {
            many = (0..n).map(input).collect();
            &many
        };
        f(&Inputs { slots })
    }

    /// Calls `f` with one message (or none) per input.
    pub fn of<R>(messages: &'a [Option<Message>], f: impl FnOnce(&Inputs<'_>) -> R) -> R {
        Self::gather(messages.len(), |i| messages[i].as_ref(), f)
    }

    /// How many inputs the task has in the graph.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Input `i` of the task's inputs in the graph, if it has come.
    #[inline]
    pub fn get(&self, i: usize) -> Option<&'a Message> {
        *self.slots.get(i)?
    }

    /// The first input that is a `T`, and about `robot` if one is given.
    #[inline]
    fn find<T: Carried>(&self, robot: Option<RobotId>) -> Option<&'a T> {
        self.slots
            .iter()
            .flatten()
            .filter(|m| robot.is_none_or(|r| m.robot() == Some(r)))
            .find_map(|m| T::of(m))
    }

    #[inline]
    pub fn tick(&self) -> Option<&'a Tick> {
        self.find(None)
    }

    /// The state of physical robot `robot`.
    #[inline]
    pub fn state(&self, robot: RobotId) -> Option<&'a RobotState> {
        self.find(Some(robot))
    }

    /// The state of virtual robot `robot`.
    #[inline]
    pub fn virtual_state(&self, robot: RobotId) -> Option<&'a VirtualState> {
        self.find(Some(robot))
    }

    /// The scan of follower `robot`.
    #[inline]
    pub fn scan(&self, robot: RobotId) -> Option<&'a Scan> {
        self.find(Some(robot))
    }

    /// The command of robot `robot`.
    #[inline]
    pub fn command(&self, robot: RobotId) -> Option<&'a Command> {
        self.find(Some(robot))
    }
}

/// What a task publishes at one tick; the runtime puts each message on its stream.
///
/// The buffer keeps the messages of the tick before: a message of the same type in the same
/// place is overwritten where it lies, so a tick moves each payload once, not a whole
/// [`Message`] (whose size is that of its largest variant, the scan).
#[derive(Debug, Clone, Default)]
pub struct Outputs {
    messages: Vec<Message>,
    len: usize,
}

impl Outputs {
    /// Empties it for the next tick.
    #[inline]
    pub fn clear(&mut self) {
        self.len = 0;
    }

    #[inline]
    pub fn push<T: Carried>(&mut self, m: T) {
        match self.messages.get_mut(self.len).and_then(T::in_message) {
            Some(slot) => *slot = m,
            None => {
                self.messages.truncate(self.len);
                self.messages.push(m.into_message());
            }
        }
        self.len += 1;
    }

    /// What was published since the last [`Outputs::clear`], in order.
    #[inline]
    pub fn messages(&self) -> &[Message] {
        &self.messages[..self.len]
    }
}

/// A participant of a run.
pub trait Task {
    /// Everything it needs to resume after a restart.
    type State: Serialize + DeserializeOwned;

    /// The participant `role` of scenario `s` in run `run_id`.
    fn build(s: &Scenario, run_id: u64, role: Role) -> Result<Self, TaskError>
    where
        Self: Sized;

    fn role(&self) -> Role;

    /// Tick k: what it publishes, from its inputs for tick k.
    fn step(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outputs);

    fn state(&self) -> &Self::State;

    fn resume(&mut self, state: Self::State);
}

/// A task behind a pointer: what the in-process runner and the orchestrator's stand-ins hold.
pub trait Stepper {
    fn role(&self) -> Role;
    fn step(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outputs);
    /// Its state as snapshot bytes.
    fn snapshot(&self) -> Result<Vec<u8>, TaskError>;
    /// Continues from snapshot bytes.
    fn restore(&mut self, bytes: &[u8]) -> Result<(), TaskError>;
    /// A copy, state and all.
    fn clone_box(&self) -> Box<dyn Stepper>;
}

impl<T: Task + Clone + 'static> Stepper for T {
    fn role(&self) -> Role {
        Task::role(self)
    }
    fn step(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outputs) {
        Task::step(self, k, inputs, out)
    }
    fn snapshot(&self) -> Result<Vec<u8>, TaskError> {
        encode(self.state())
    }
    fn restore(&mut self, bytes: &[u8]) -> Result<(), TaskError> {
        self.resume(decode(bytes)?);
        Ok(())
    }
    fn clone_box(&self) -> Box<dyn Stepper> {
        Box::new(self.clone())
    }
}

impl Clone for Box<dyn Stepper> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}
