//! The one interface every participant implements, in the shape of copper-rs's tasks: built
//! from the scenario, stepped once per tick on the inputs the tick graph gives it
//! (`runtime::graph`), and frozen into / thawed from one serde state. It knows nothing of
//! IPC or of the wall clock: the same task runs in the in-process runner, in its own process
//! over any transport, and as a stand-in inside the orchestrator.

use crate::runtime::session::{decode, encode};
use crate::runtime::{Role, RuntimeError};
use crate::scenario::Scenario;
use ipc_types::{Command, Message, RobotId, RobotState, Scan, Tick, VirtualState};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// The messages a task steps on at one tick: those of its inputs in the graph that have come.
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    messages: &'a [Option<Message>],
}

impl<'a> Inputs<'a> {
    pub fn new(messages: &'a [Option<Message>]) -> Self {
        Self { messages }
    }

    fn all(&self) -> impl Iterator<Item = &'a Message> {
        self.messages.iter().flatten()
    }

    pub fn tick(&self) -> Option<&'a Tick> {
        self.all().find_map(|m| match m {
            Message::Tick(t) => Some(t),
            _ => None,
        })
    }

    /// The state of physical robot `robot`.
    pub fn state(&self, robot: RobotId) -> Option<&'a RobotState> {
        self.all().find_map(|m| match m {
            Message::State(s) if s.robot == robot => Some(s),
            _ => None,
        })
    }

    /// The state of virtual robot `robot`.
    pub fn virtual_state(&self, robot: RobotId) -> Option<&'a VirtualState> {
        self.all().find_map(|m| match m {
            Message::Virtual(v) if v.robot == robot => Some(v),
            _ => None,
        })
    }

    /// The scan of follower `robot`.
    pub fn scan(&self, robot: RobotId) -> Option<&'a Scan> {
        self.all().find_map(|m| match m {
            Message::Scan(s) if s.robot == robot => Some(s),
            _ => None,
        })
    }

    /// Every command among the inputs, in the graph's order (RL, RF1 …).
    pub fn commands(&self) -> impl Iterator<Item = &'a Command> {
        self.all().filter_map(|m| match m {
            Message::Command(c) => Some(c),
            _ => None,
        })
    }
}

/// What a task publishes at one tick; the runtime puts each message on its stream.
#[derive(Debug, Clone, Default)]
pub struct Outputs {
    pub messages: Vec<Message>,
}

impl Outputs {
    pub fn push(&mut self, m: impl Into<Message>) {
        self.messages.push(m.into());
    }
}

/// A participant of a run.
pub trait Task {
    /// Everything it needs to resume after a restart.
    type State: Serialize + DeserializeOwned;

    /// The participant `role` of scenario `s` in run `run_id`.
    fn build(s: &Scenario, run_id: u64, role: Role) -> Result<Self, String>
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
    fn snapshot(&self) -> Result<Vec<u8>, RuntimeError>;
    /// Continues from snapshot bytes.
    fn restore(&mut self, bytes: &[u8]) -> Result<(), RuntimeError>;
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
    fn snapshot(&self) -> Result<Vec<u8>, RuntimeError> {
        encode(self.state())
    }
    fn restore(&mut self, bytes: &[u8]) -> Result<(), RuntimeError> {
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
