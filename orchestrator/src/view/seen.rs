//! What the view sees of one tick: its robots, copied out of the recorder's frame in the rows
//! of trajectory.csv (RL, RV1 … RVn, RF1 … RFn), which the drawing, the errors and the paths
//! are made from.

use formation_maths::model::Pose as BodyPose;
use formation_tasks::record::Frame;
use ipc_types::{Command, Diagnostics, RobotState, VirtualState};

/// What kind of robot a row is, which is how it is coloured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    Leader,
    Virtual,
    Follower,
}

/// One robot at one tick, as drawn: RL, RV1 … RVn, RF1 … RFn (the rows of trajectory.csv).
#[derive(Debug, Clone, Copy)]
pub struct Robot {
    pub kind: Kind,
    pub state: RobotState,
    pub torques: (f64, f64),
    pub diag: Diagnostics,
}

/// The robots of one tick: what a viewer is sent, copied out of a frame.
#[derive(Debug, Clone)]
pub struct Seen {
    pub tick: u64,
    pub robots: Vec<Robot>,
}

impl Seen {
    /// The robots of `frame`, in the rows of trajectory.csv.
    pub fn of(frame: &Frame<'_>) -> Self {
        let mut robots = Vec::new();
        let physical: Vec<(usize, &RobotState, &Command)> = frame.physical().collect();
        let robot = |kind, state: RobotState, c: &Command| Robot {
            kind,
            state,
            torques: (c.tau_r, c.tau_l),
            diag: c.diag,
        };
        if let Some((_, s, c)) = physical.first() {
            robots.push(robot(Kind::Leader, **s, c));
        }
        robots.extend(frame.virtuals().map(|v: &VirtualState| Robot {
            kind: Kind::Virtual,
            state: v.robot_state(),
            torques: (v.tau_r, v.tau_l),
            diag: v.diag,
        }));
        for (_, s, c) in physical.iter().skip(1) {
            robots.push(robot(Kind::Follower, **s, c));
        }
        Self {
            tick: frame.tick,
            robots,
        }
    }

    pub(super) fn leader(&self) -> Option<BodyPose> {
        self.robots
            .iter()
            .find(|r| r.kind == Kind::Leader)
            .map(|r| pose_of(&r.state))
    }
}

pub(super) fn pose_of(s: &RobotState) -> BodyPose {
    BodyPose {
        x: s.x,
        y: s.y,
        theta: s.theta,
    }
}
