//! A harness that steps one task with the inputs it is given, as the tick graph would hand them
//! to it, and gives back what it published: how a participant is tested by hand (each
//! participant's unit tests) and how it is replayed against a recording (`formation replay`).
//! In the shape of dora's `init_testing` and copper's task tests: no IPC, no clock, no other
//! participant.
//!
//! ```
//! # use formation_tasks::harness::Harness;
//! # use formation_tasks::scenario::Scenario;
//! # use formation_tasks::Role;
//! # let s = Scenario::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/circle.toml"))).unwrap();
//! let mut rl = Harness::build(&s, 0, Role::Leader).unwrap();
//! let start = formation_tasks::participants::team::initial_states(&s).0;
//! rl.give(formation_tasks::participants::robot_state(
//!     ipc_types::Header::new(0, 0),
//!     ipc_types::RobotId::leader(),
//!     &start,
//! ))
//! .unwrap();
//! let out = rl.step(0);
//! assert_eq!(out.len(), 1, "a command");
//! ```

use crate::error::TaskError;
use crate::graph::{Graph, Lag, Router, StreamId, Take};
use crate::participants::{team, Inputs, Outputs, Stepper};
use crate::scenario::Scenario;
use crate::{Role, Roster};
use ipc_types::{Carried, Message};

/// One task of a run of `followers` followers, the inputs the tick graph gives it, and what
/// it was given for its next step.
pub struct Harness {
    task: Box<dyn Stepper>,
    graph: Graph,
    router: Router,
    /// The streams it waits for, in the graph's order, with the tick each belongs to.
    inputs: Vec<(StreamId, Lag)>,
    /// What it was given for its next step, one per input.
    given: Vec<Option<Message>>,
    out: Outputs,
}

/// Why a message cannot be given to a task.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GiveError {
    #[error("{role} takes no {payload} of {robot:?} (it takes {takes})")]
    NotAnInput {
        role: String,
        payload: &'static str,
        robot: Option<String>,
        takes: String,
    },
}

impl Harness {
    /// The participant `role` of scenario `s`, built as a run would build it.
    pub fn build(s: &Scenario, run_id: u64, role: Role) -> Result<Self, TaskError> {
        let task = team::build(s, run_id)
            .into_steppers()
            .remove(&role)
            .ok_or_else(|| TaskError::NoSuchParticipant {
                role: role.name(),
                followers: s.followers.len(),
            })?;
        Ok(Self::of(task, s.followers.len()))
    }

    /// `task` in a run of `followers` followers.
    pub fn of(task: Box<dyn Stepper>, followers: usize) -> Self {
        let mut roster = Roster::new(followers);
        roster.recorder = false;
        let graph = Graph::new(roster);
        let inputs: Vec<(StreamId, Lag)> = graph
            .inputs(task.role())
            .into_iter()
            .filter(|(_, c)| c.take == Take::Wait)
            .map(|(id, c)| (id, c.lag))
            .collect();
        Self {
            router: graph.router(),
            given: vec![None; inputs.len()],
            inputs,
            graph,
            task,
            out: Outputs::default(),
        }
    }

    /// The names of the streams the task waits for, in the graph's order (`state/RF1`, …).
    pub fn takes(&self) -> Vec<String> {
        self.inputs
            .iter()
            .map(|(id, _)| self.graph.stream(*id).short_name())
            .collect()
    }

    /// What the task waits for to step tick `k`: each input's stream name and the tick its
    /// message belongs to (none before the first tick, for an input of the tick before).
    pub fn wants(&self, k: u64) -> Vec<(String, Option<u64>)> {
        self.inputs
            .iter()
            .map(|(id, lag)| {
                let tick = match lag {
                    Lag::Previous => k.checked_sub(1),
                    _ => Some(k),
                };
                (self.graph.stream(*id).short_name(), tick)
            })
            .collect()
    }

    /// The names of the streams the task publishes on (`command/RF1`, …).
    pub fn publishes(&self) -> Vec<String> {
        let me = self.task.role();
        self.graph
            .streams
            .iter()
            .filter(|s| s.publishers.contains(&me))
            .map(|s| s.short_name())
            .collect()
    }

    /// The payload of the stream named `name` (`state/RF1`), if the graph has it.
    pub fn payload_of(&self, name: &str) -> Option<ipc_types::Payload> {
        self.graph
            .streams
            .iter()
            .find(|s| s.short_name() == name)
            .map(|s| s.payload)
    }

    /// The name of the stream `m` goes on, if the graph has one.
    pub fn stream_of(&self, m: &Message) -> Option<String> {
        let id = self.router.stream(m.payload(), m.robot())?;
        Some(self.graph.stream(id).short_name())
    }

    /// The input of the stream `m` goes on, if the task takes that stream.
    fn input_of(&self, m: &Message) -> Result<usize, GiveError> {
        let stream = self.router.stream(m.payload(), m.robot());
        stream
            .and_then(|id| self.inputs.iter().position(|(i, _)| *i == id))
            .ok_or_else(|| GiveError::NotAnInput {
                role: self.task.role().name(),
                payload: m.payload().name(),
                robot: m.robot().map(|r| r.name()),
                takes: self.takes().join(", "),
            })
    }

    /// Gives `m` to the task for its next step, on the stream it goes on.
    pub fn give(&mut self, m: impl Carried) -> Result<&mut Self, GiveError> {
        self.give_message(m.into_message())
    }

    /// [`Harness::give`] for a message of any type.
    pub fn give_message(&mut self, m: Message) -> Result<&mut Self, GiveError> {
        let i = self.input_of(&m)?;
        self.given[i] = Some(m);
        Ok(self)
    }

    /// Steps tick `k` on what it was given (each given message used once), and returns what the
    /// task published, in order.
    pub fn step(&mut self, k: u64) -> &[Message] {
        self.out.clear();
        let (task, out) = (&mut self.task, &mut self.out);
        Inputs::of(&self.given, |inputs| task.step(k, inputs, out));
        self.given.iter_mut().for_each(|g| *g = None);
        self.out.messages()
    }

    /// Whether input `i` of the task belongs to the tick before the one it steps.
    pub fn takes_previous(&self, i: usize) -> bool {
        self.inputs
            .get(i)
            .is_some_and(|(_, lag)| *lag == Lag::Previous)
    }

    /// The task, its state and all.
    pub fn task(&self) -> &dyn Stepper {
        self.task.as_ref()
    }

    /// The task, to freeze or thaw it.
    pub fn task_mut(&mut self) -> &mut dyn Stepper {
        self.task.as_mut()
    }

    /// The first message `out` has of type `T`.
    pub fn first<T: Carried>(out: &[Message]) -> Option<&T> {
        out.iter().find_map(|m| T::of(m))
    }
}

/// A scenario whose every start is worked by hand: the leader drives straight along x at
/// 0.2 m/s from the origin (wheels at 0.2 / r = 8 rad/s), its two followers' virtual robots in
/// their slots with the leader's heading and wheel speeds, each follower on its virtual robot,
/// no obstacle, no disturbance, no observer, the paper's robot.
#[cfg(test)]
pub(crate) fn straight() -> Scenario {
    let text = r#"
dt = 0.01
duration = 1.0
[reference]
kind = "waypoints"
points = [[0.0, 0.0], [100.0, 0.0]]
speed = 0.2
[leader]
k = 10.0
kp = 30.0
kd = 0.47
ki = 1100.0
kr = 0.7
[[followers]]
l = 0.7745
phi = 3.926
k = 60.0
kp = 80.0
kd = 1.1
ki = 100.0
kr = 0.4
planner = "semicircle"
[[followers]]
l = 0.7745
phi = 2.356
k = 60.0
kp = 80.0
kd = 1.1
ki = 100.0
kr = 0.4
"#;
    Scenario::parse(text, "straight.toml", "straight").expect("the straight scenario")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::participants::robot_state;
    use ipc_types::{Command, Header, RobotId, RobotState};

    fn circle() -> Scenario {
        Scenario::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/circle.toml"
        )))
        .expect("circle.toml")
    }

    #[test]
    fn a_task_takes_the_inputs_the_tick_graph_gives_it_and_no_other() {
        let s = circle();
        let mut rf2 = Harness::build(&s, 0, Role::Follower(2)).unwrap();
        assert_eq!(rf2.takes(), ["state/RF2", "scan/RF2", "next/RV2"]);
        let command = Command {
            header: Header::new(0, 0),
            robot: RobotId::follower(1),
            tau_r: 0.0,
            tau_l: 0.0,
            diag: Default::default(),
        };
        let e = rf2.give(command).err().expect("refused");
        assert!(e.to_string().contains("takes no Command"), "{e}");
        assert!(Harness::build(&s, 0, Role::Follower(3)).is_err());
    }

    /// A task frozen after some ticks and thawed into a new one steps the next tick exactly as
    /// the first would: what a restart after a kill relies on.
    #[test]
    fn a_task_thawed_from_its_snapshot_steps_as_the_one_it_was_frozen_from() {
        let s = circle();
        let mut world = Harness::build(&s, 0, Role::World).unwrap();
        let command = |k| Command {
            header: Header::new(0, k),
            robot: RobotId::leader(),
            tau_r: 0.01 * k as f64,
            tau_l: -0.005,
            diag: Default::default(),
        };
        for k in 0..5 {
            if k > 0 {
                world.give(command(k - 1)).unwrap();
            }
            world.step(k);
        }
        let frozen = world.task().snapshot().unwrap();
        let mut thawed = Harness::build(&s, 0, Role::World).unwrap();
        thawed.task_mut().restore(&frozen).unwrap();
        world.give(command(4)).unwrap();
        thawed.give(command(4)).unwrap();
        let a = world.step(5).to_vec();
        assert_eq!(a, thawed.step(5));
        assert!(!a.is_empty());
    }

    #[test]
    fn a_given_message_is_used_for_one_step() {
        let s = circle();
        let mut rl = Harness::build(&s, 0, Role::Leader).unwrap();
        let start = team::initial_states(&s).0;
        let state = robot_state(Header::new(0, 0), RobotId::leader(), &start);
        rl.give(state).unwrap();
        assert_eq!(rl.step(0).len(), 1);
        // nothing given: the leader publishes nothing
        assert!(rl.step(1).is_empty());
        assert!(Harness::first::<Command>(&[state.into_message()]).is_none());
        assert!(Harness::first::<RobotState>(&[state.into_message()]).is_some());
    }
}
