//! The one place that turns a scenario into participants, used by the in-process runner and
//! by every process alike.

use super::{Clock, Follower, Leader, Stepper, VirtualRobot, World};
use crate::error::TaskError;
use crate::scenario::{Scenario, StartError};
use crate::Role;
use formation_maths::avoid::PlannerConfig;
use formation_maths::control::ctc::CtcGains;
use formation_maths::control::drive::DriveConfig;
use formation_maths::control::iol;
use formation_maths::control::sbc::{self, Separation};
use formation_maths::model::{BodyState, Plant, Pose};
use ipc_types::RobotId;
use nalgebra::Vector2;

/// Every participant of a run, built from one scenario.
#[derive(Debug, Clone)]
pub struct Team {
    pub clock: Clock,
    pub world: World,
    pub leader: Leader,
    pub virtuals: Vec<VirtualRobot>,
    pub followers: Vec<Follower>,
}

impl Team {
    /// Every participant but the clock as a task, by role.
    pub fn into_steppers(self) -> std::collections::HashMap<Role, Box<dyn Stepper>> {
        let mut all: Vec<Box<dyn Stepper>> = vec![Box::new(self.world), Box::new(self.leader)];
        all.extend(
            self.virtuals
                .into_iter()
                .map(|v| Box::new(v) as Box<dyn Stepper>),
        );
        all.extend(
            self.followers
                .into_iter()
                .map(|f| Box::new(f) as Box<dyn Stepper>),
        );
        all.into_iter().map(|t| (t.role(), t)).collect()
    }

    /// Virtual robot RV`index` (1-based), or why there is none.
    pub fn take_virtual(self, index: u32) -> Result<VirtualRobot, TaskError> {
        let n = self.virtuals.len();
        nth(self.virtuals, index).ok_or_else(|| no_such(Role::Virtual(index), n))
    }

    /// Follower RF`index` (1-based), or why there is none.
    pub fn take_follower(self, index: u32) -> Result<Follower, TaskError> {
        let n = self.followers.len();
        nth(self.followers, index).ok_or_else(|| no_such(Role::Follower(index), n))
    }
}

fn nth<T>(v: Vec<T>, index: u32) -> Option<T> {
    v.into_iter().nth((index as usize).checked_sub(1)?)
}

fn no_such(role: Role, followers: usize) -> TaskError {
    TaskError::NoSuchParticipant {
        role: role.name(),
        followers,
    }
}

fn drive_config(s: &Scenario, gains: CtcGains, dob: bool, observer_gain: f64) -> DriveConfig {
    DriveConfig {
        params: s.robot,
        gains,
        derivative: s.ctc_derivative,
        wheel_limit: s.wheel_limit,
        observer: dob.then_some(observer_gain),
        dt: s.dt,
    }
}

/// The slot of follower `i` (0-based).
pub fn slot(s: &Scenario, i: usize) -> Separation {
    Separation {
        l: s.followers[i].l,
        phi: s.followers[i].phi,
    }
}

fn apply(p: Vector2<f64>, theta: f64, e: &StartError, d: f64) -> Pose {
    Pose::from_point_p(p + Vector2::new(e.x, e.y), theta + e.theta, d)
}

/// Start states: the leader's P on the reference at t = 0, heading along it; each virtual
/// robot in its slot with the leader's heading; each follower on its virtual robot; each then
/// moved by its `initial_error`. Wheels turn at the speeds that keep the error-free start on
/// its reference (or are at rest with `at_rest`).
pub fn initial_states(s: &Scenario) -> (BodyState, Vec<BodyState>, Vec<BodyState>) {
    let p = &s.robot;
    let d = p.d;
    let limit = s.wheel_limit;
    let wheels = |v: f64, w: f64| {
        if s.at_rest {
            Vector2::zeros()
        } else {
            p.wheel_speeds(v, w).map(|x| x.clamp(-limit, limit))
        }
    };
    let (p_ref, v_ref) = s.reference.at(0.0);
    let heading = if v_ref.norm() > 0.0 {
        v_ref.y.atan2(v_ref.x)
    } else {
        0.0
    };
    let (v_l, w_l) = iol::invert(heading, d, v_ref);
    let leader = BodyState {
        pose: apply(p_ref, heading, &s.leader.initial_error, d),
        eta: wheels(v_l, w_l),
    };
    let exact_leader = Pose::from_point_p(p_ref, heading, d);
    let mut virtuals = Vec::new();
    let mut followers = Vec::new();
    for (i, f) in s.followers.iter().enumerate() {
        let slot = slot(s, i);
        let p_slot = sbc::slot_point(&exact_leader, slot);
        let exact = Pose::from_point_p(p_slot, heading, d);
        let (v, w) = sbc::control(&exact_leader, v_l, w_l, &exact, d, slot, s.sbc);
        let rv = BodyState {
            pose: apply(p_slot, heading, &f.virtual_initial_error, d),
            eta: wheels(v, w),
        };
        let rf = BodyState {
            pose: apply(rv.pose.point_p(d), rv.pose.theta, &f.initial_error, d),
            eta: rv.eta,
        };
        virtuals.push(rv);
        followers.push(rf);
    }
    (leader, virtuals, followers)
}

/// Builds every participant of `s` for the run `run_id`.
pub fn build(s: &Scenario, run_id: u64) -> Team {
    let plant = Plant::new(s.robot, s.substeps, s.wheel_limit);
    let (leader0, virtuals0, followers0) = initial_states(s);
    let l = &s.leader;
    let leader = Leader::new(
        run_id,
        l.k,
        s.reference.clone(),
        drive_config(s, l.gains, l.dob, l.observer_gain),
    );
    let virtual_gains = s.virtual_gains();
    let virtuals = virtuals0
        .iter()
        .enumerate()
        .map(|(i, body)| {
            VirtualRobot::new(
                run_id,
                i as u32 + 1,
                slot(s, i),
                s.sbc,
                drive_config(s, virtual_gains, false, 1.0),
                plant,
                *body,
            )
        })
        .collect();
    let followers = s
        .followers
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let planner = PlannerConfig {
                kind: f.planner,
                side: s.follower_side(i),
                timing: s.planner,
                dt: s.dt,
                footprint: s.robot.footprint,
            };
            Follower::new(
                run_id,
                i as u32 + 1,
                f.k,
                drive_config(s, f.gains, f.dob, f.observer_gain),
                planner,
                super::robot_state(
                    ipc_types::Header::new(run_id, 0),
                    RobotId::virtual_robot(i as u32 + 1),
                    &virtuals0[i],
                ),
            )
        })
        .collect();
    let mut robots = vec![RobotId::leader()];
    robots.extend((1..=s.followers.len() as u32).map(RobotId::follower));
    let mut bodies = vec![leader0];
    bodies.extend(followers0);
    let world = World::new(
        run_id,
        s.dt,
        plant,
        robots,
        bodies,
        s.obstacles.clone(),
        s.sensor_range,
        s.disturbance.clone(),
    );
    Team {
        clock: Clock::new(run_id, s.dt, s.ticks()),
        world,
        leader,
        virtuals,
        followers,
    }
}

/// The stand-in for dead participant `role` under `policy` (hold, brake or drop), from the
/// last command or virtual state it published. A virtual robot that died before it published
/// stands still where it started.
pub fn stand_in(
    s: &Scenario,
    run_id: u64,
    role: Role,
    policy: crate::scenario::Policy,
    last_command: Option<ipc_types::Command>,
    last_virtual: Option<ipc_types::VirtualState>,
) -> super::StandIn {
    let last_virtual = last_virtual.or_else(|| match role {
        Role::Virtual(i) => {
            let state = virtual_start(s, run_id, i)?;
            Some(ipc_types::VirtualState {
                header: state.header,
                robot: state.robot,
                x: state.x,
                y: state.y,
                theta: state.theta,
                omega_r: 0.0,
                omega_l: 0.0,
                tau_r: 0.0,
                tau_l: 0.0,
                diag: ipc_types::Diagnostics::default(),
            })
        }
        _ => None,
    });
    let followed = match role {
        Role::Follower(i) => virtual_start(s, run_id, i),
        _ => None,
    };
    super::StandIn::new(s, run_id, role, policy, last_command, last_virtual)
        .with_virtual_start(followed)
}

/// The stand-in for `role` made at the first tick it did not publish, from what it published
/// the tick before (`published(payload)`: its message of that payload about its own robot): the
/// leader's or a follower's last command; a virtual robot stands still where it said it would
/// be next. The orchestrator makes it so in a distributed run, the in-process runner in a fork.
pub fn stand_in_after<'m>(
    s: &Scenario,
    run_id: u64,
    role: Role,
    policy: crate::scenario::Policy,
    published: &dyn Fn(ipc_types::Payload) -> Option<&'m ipc_types::Message>,
) -> super::StandIn {
    use ipc_types::{Carried, Command, Payload, RobotState, VirtualState};
    let (last_command, last_virtual) = match role {
        Role::Virtual(_) => {
            let v = published(Payload::VirtualState)
                .and_then(VirtualState::of)
                .copied();
            let next = published(Payload::RobotState).and_then(RobotState::of);
            let at_next = v.map(|v| match next {
                Some(n) => VirtualState {
                    x: n.x,
                    y: n.y,
                    theta: n.theta,
                    ..v
                },
                None => v,
            });
            (None, at_next)
        }
        _ => (
            published(Payload::Command).and_then(Command::of).copied(),
            None,
        ),
    };
    stand_in(s, run_id, role, policy, last_command, last_virtual)
}

/// Virtual robot RVi's state at t_0.
fn virtual_start(s: &Scenario, run_id: u64, i: u32) -> Option<ipc_types::RobotState> {
    let (_, virtuals, _) = initial_states(s);
    let body = virtuals.get((i as usize).checked_sub(1)?)?;
    Some(super::robot_state(
        ipc_types::Header::new(run_id, 0),
        RobotId::virtual_robot(i),
        body,
    ))
}
