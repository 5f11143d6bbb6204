//! A follower RFi: its planner's offset (eqs 13–14) on its virtual robot's point → IOL
//! (eq 12) → the same wheel loop, with the observer when it is on (eq 3).

use super::task::{Inputs, Outputs, Task};
use super::{body_of, diagnostics};
use crate::error::TaskError;
use crate::scenario::Scenario;
use crate::Role;
use formation_maths::avoid::{self, PlannerConfig, PlannerState};
use formation_maths::control::drive::{self, DriveConfig, DriveState};
use formation_maths::control::iol;
use formation_maths::model::point_p_velocity;
use ipc_types::{Command, Header, RobotId, RobotState, Scan};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FollowerState {
    pub drive: DriveState,
    pub planner: PlannerState,
}

#[derive(Debug, Clone)]
pub struct Follower {
    run_id: u64,
    id: RobotId,
    /// Kinematic gain k_F of eq 12.
    k: f64,
    drive: DriveConfig,
    planner: PlannerConfig,
    /// Its virtual robot's state at t_0 (from tick 1 on its virtual robot publishes the state
    /// at the tick to come).
    rv_start: RobotState,
    state: FollowerState,
}

impl Follower {
    pub fn new(
        run_id: u64,
        index: u32,
        k: f64,
        drive: DriveConfig,
        planner: PlannerConfig,
        rv_start: RobotState,
    ) -> Self {
        Self {
            run_id,
            id: RobotId::follower(index),
            k,
            drive,
            planner,
            rv_start,
            state: FollowerState::default(),
        }
    }

    pub fn id(&self) -> RobotId {
        self.id
    }

    /// Tick k: torque from its own state, its virtual robot's state and its scan at t_k.
    /// The virtual robot's state at t_k is the one it published at tick k − 1 (eqs 12–14 need
    /// its pose and wheel speeds only).
    pub fn command(
        &mut self,
        tick: u64,
        own: &RobotState,
        rv: &RobotState,
        scan: &Scan,
    ) -> Command {
        let t = tick as f64 * self.drive.dt;
        let params = &self.drive.params;
        let d = params.d;
        let body = body_of(own);
        let p = body.pose.point_p(d);
        let p_v = body_of(rv).pose.point_p(d);
        let (v_v, omega_v) = params.body_velocity(nalgebra::Vector2::new(rv.omega_r, rv.omega_l));
        let p_v_dot = point_p_velocity(rv.theta, d, v_v, omega_v);
        let mut seen = [avoid::Sighting::default(); ipc_types::MAX_SCAN_HITS];
        let hits = scan.hits();
        for (s, h) in seen.iter_mut().zip(hits) {
            *s = avoid::Sighting {
                obstacle: h.obstacle,
                range: h.range,
                bearing: h.bearing,
                radius: h.radius,
            };
        }
        let offset = avoid::step(
            &self.planner,
            &mut self.state.planner,
            t,
            p,
            p_v,
            p_v_dot,
            omega_v,
            &seen[..hits.len()],
        );
        let p_ref = p_v + offset.h;
        // eq 12
        let (v, omega) = iol::track(body.pose.theta, d, self.k, p, p_ref, p_v_dot + offset.h_dot);
        let out = drive::step(&self.drive, &mut self.state.drive, v, omega, body.eta);
        Command {
            header: Header::new(self.run_id, tick),
            robot: self.id,
            tau_r: out.tau.x,
            tau_l: out.tau.y,
            diag: diagnostics(p_ref, p, &out, offset.h),
        }
    }
}

impl Task for Follower {
    type State = FollowerState;

    fn build(s: &Scenario, run_id: u64, role: Role) -> Result<Self, TaskError> {
        let Role::Follower(i) = role else {
            return Err(TaskError::WrongRole {
                role: role.name(),
                kind: "follower",
            });
        };
        super::team::build(s, run_id).take_follower(i)
    }

    fn role(&self) -> Role {
        Role::Follower(self.id.index)
    }

    fn step(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outputs) {
        let rv = super::followed(k, inputs, self.id.index, Some(&self.rv_start));
        if let (Some(own), Some(rv), Some(scan)) = (inputs.state(self.id), rv, inputs.scan(self.id))
        {
            out.push(self.command(k, own, &rv, scan));
        }
    }

    fn state(&self) -> &FollowerState {
        &self.state
    }

    fn resume(&mut self, state: FollowerState) {
        self.state = state;
    }
}

#[cfg(test)]
mod tests {
    use crate::harness::{straight, Harness};
    use crate::participants::{robot_state, team};
    use crate::Role;
    use ipc_types::{Command, Header, RobotId, Scan, ScanHit, MAX_SCAN_HITS};

    fn empty_scan(robot: RobotId) -> Scan {
        Scan {
            header: Header::new(0, 0),
            robot,
            count: 0,
            _pad: 0,
            hits: [ScanHit::default(); MAX_SCAN_HITS],
        }
    }

    /// On its virtual robot's point, with its heading and wheel speeds, and nothing in sight
    /// (eq 12): P_ref = P_V, the feed-forward Ṗ_V = 0.2 m/s along x, so v = 0.2, ω = 0:
    /// η_r = 8 rad/s on both wheels, no offset, no torque. At tick 0 its virtual robot's state
    /// is the start it was built with.
    #[test]
    fn on_its_virtual_robot_with_nothing_in_sight_it_follows_at_its_speed() {
        let s = straight();
        let rf = team::initial_states(&s).2;
        let mut rf1 = Harness::build(&s, 0, Role::Follower(1)).unwrap();
        rf1.give(robot_state(Header::new(0, 0), RobotId::follower(1), &rf[0]))
            .unwrap()
            .give(empty_scan(RobotId::follower(1)))
            .unwrap();
        let c = *Harness::first::<Command>(rf1.step(0)).expect("a command");
        assert_eq!(c.robot, RobotId::follower(1));
        assert!((c.diag.eta_ref_r - 8.0).abs() < 1e-9, "{c:?}");
        assert!((c.diag.eta_ref_l - 8.0).abs() < 1e-9, "{c:?}");
        assert_eq!((c.diag.offset_x, c.diag.offset_y), (0.0, 0.0));
        assert!(c.tau_r.abs() < 1e-9 && c.tau_l.abs() < 1e-9, "{c:?}");
    }

    /// From tick 1 on it steps on its virtual robot's state of the tick before (`next/RV1`):
    /// without it, it publishes nothing.
    #[test]
    fn from_tick_1_it_waits_for_its_virtual_robot() {
        let s = straight();
        let rf = team::initial_states(&s).2;
        let mut rf1 = Harness::build(&s, 0, Role::Follower(1)).unwrap();
        assert_eq!(rf1.takes(), ["state/RF1", "scan/RF1", "next/RV1"]);
        assert!(rf1.takes_previous(2) && !rf1.takes_previous(0));
        rf1.give(robot_state(Header::new(0, 1), RobotId::follower(1), &rf[0]))
            .unwrap()
            .give(empty_scan(RobotId::follower(1)))
            .unwrap();
        assert!(rf1.step(1).is_empty());
    }
}
