//! Who takes part in a run, and in which order they ack; what flows between them is the tick
//! graph's ([`crate::graph`]).

use ipc_types::RobotId;

/// One participant of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    Clock,
    World,
    Leader,
    /// RVi, 1-based.
    Virtual(u32),
    /// RFi, 1-based.
    Follower(u32),
    /// The orchestrator's collector, which writes trajectory.csv.
    Recorder,
}

impl Role {
    /// Name in logs, `formation ps` and service names: `clock`, `world`, `RL`, `RV1`, `RF1`,
    /// `recorder`.
    pub fn name(&self) -> String {
        match self {
            Role::Clock => "clock".into(),
            Role::World => "world".into(),
            Role::Leader => RobotId::leader().name(),
            Role::Virtual(i) => RobotId::virtual_robot(*i).name(),
            Role::Follower(i) => RobotId::follower(*i).name(),
            Role::Recorder => "recorder".into(),
        }
    }

    /// The program that runs it (`None` for the recorder, which lives in the orchestrator).
    pub fn binary(&self) -> Option<&'static str> {
        match self {
            Role::Clock => Some("clock"),
            Role::World => Some("world"),
            Role::Leader => Some("leader"),
            Role::Virtual(_) => Some("virtual"),
            Role::Follower(_) => Some("follower"),
            Role::Recorder => None,
        }
    }

    /// The robot it moves, if any.
    pub fn robot(&self) -> Option<RobotId> {
        match self {
            Role::Leader => Some(RobotId::leader()),
            Role::Virtual(i) => Some(RobotId::virtual_robot(*i)),
            Role::Follower(i) => Some(RobotId::follower(*i)),
            _ => None,
        }
    }

    /// Parses a name as printed by [`Role::name`].
    pub fn parse(name: &str) -> Option<Role> {
        match name {
            "clock" => Some(Role::Clock),
            "world" => Some(Role::World),
            "recorder" => Some(Role::Recorder),
            _ => {
                let id = RobotId::parse(name)?;
                Some(match id.role {
                    RobotId::LEADER => Role::Leader,
                    RobotId::VIRTUAL => Role::Virtual(id.index),
                    _ => Role::Follower(id.index),
                })
            }
        }
    }
}

/// The participants of a run with `followers` followers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roster {
    pub followers: u32,
    /// Whether the orchestrator's recorder takes part (every run but a benchmark's).
    pub recorder: bool,
}

impl Roster {
    pub fn new(followers: usize) -> Self {
        Self {
            followers: followers as u32,
            recorder: true,
        }
    }

    /// Whether `role` takes part in the run.
    pub fn has(&self, role: Role) -> bool {
        match role {
            Role::Clock | Role::World | Role::Leader => true,
            Role::Virtual(i) | Role::Follower(i) => (1..=self.followers).contains(&i),
            Role::Recorder => self.recorder,
        }
    }

    /// Everyone that acks each tick, in ack-index order: world, RL, RV1 … RVn, RF1 … RFn,
    /// recorder (if the run has one).
    pub fn ackers(&self) -> Vec<Role> {
        let n = self.followers;
        let mut v = vec![Role::World, Role::Leader];
        v.extend((1..=n).map(Role::Virtual));
        v.extend((1..=n).map(Role::Follower));
        if self.recorder {
            v.push(Role::Recorder);
        }
        v
    }

    /// Every process the orchestrator starts: the clock, then the ackers but the recorder.
    pub fn processes(&self) -> Vec<Role> {
        let mut v = vec![Role::Clock];
        v.extend(self.ackers().into_iter().filter(|r| r.binary().is_some()));
        v
    }
}
