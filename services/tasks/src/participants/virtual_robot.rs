//! A virtual robot RVi: SBC l-φ law against the leader (eqs 5–10) → the same wheel loop →
//! integrated with the same dynamics, without disturbance and without obstacles.

use super::task::{Inputs, Outputs, Task};
use super::{body_of, diagnostics, robot_state};
use crate::error::TaskError;
use crate::scenario::Scenario;
use crate::Role;
use formation_maths::control::drive::{self, DriveConfig, DriveState};
use formation_maths::control::sbc::{self, SbcGains, Separation};
use formation_maths::model::{BodyState, Plant};
use ipc_types::{Header, RobotId, RobotState, VirtualState};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct VirtualRobotState {
    /// Its own plant state at the next tick to step.
    pub body: BodyState,
    pub drive: DriveState,
}

#[derive(Debug, Clone)]
pub struct VirtualRobot {
    run_id: u64,
    id: RobotId,
    slot: Separation,
    sbc: SbcGains,
    drive: DriveConfig,
    plant: Plant,
    state: VirtualRobotState,
}

impl VirtualRobot {
    pub fn new(
        run_id: u64,
        index: u32,
        slot: Separation,
        sbc: SbcGains,
        drive: DriveConfig,
        plant: Plant,
        initial: BodyState,
    ) -> Self {
        Self {
            run_id,
            id: RobotId::virtual_robot(index),
            slot,
            sbc,
            drive,
            plant,
            state: VirtualRobotState {
                body: initial,
                drive: DriveState::default(),
            },
        }
    }

    pub fn id(&self) -> RobotId {
        self.id
    }

    /// Tick k: returns its state at t_k with the control it computed from the leader's state
    /// at t_k, and integrates itself to t_{k+1}.
    pub fn advance(&mut self, tick: u64, leader: &RobotState) -> VirtualState {
        let dt = self.drive.dt;
        let d = self.drive.params.d;
        let leader_body = body_of(leader);
        let (v_l, omega_l) = self.drive.params.body_velocity(leader_body.eta);
        let body = self.state.body;
        // eq 10
        let (v, omega) = sbc::control(
            &leader_body.pose,
            v_l,
            omega_l,
            &body.pose,
            d,
            self.slot,
            self.sbc,
        );
        let out = drive::step(&self.drive, &mut self.state.drive, v, omega, body.eta);
        let p_ref = sbc::slot_point(&leader_body.pose, self.slot);
        let header = Header::new(self.run_id, tick);
        let own = robot_state(header, self.id, &body);
        self.plant
            .advance(&mut self.state.body, out.tau, tick as f64 * dt, dt, |_| {
                Vector2::zeros()
            });
        VirtualState {
            header,
            robot: self.id,
            x: own.x,
            y: own.y,
            theta: own.theta,
            omega_r: own.omega_r,
            omega_l: own.omega_l,
            tau_r: out.tau.x,
            tau_l: out.tau.y,
            diag: diagnostics(p_ref, body.pose.point_p(d), &out, Vector2::zeros()),
        }
    }
}

impl Task for VirtualRobot {
    type State = VirtualRobotState;

    fn build(s: &Scenario, run_id: u64, role: Role) -> Result<Self, TaskError> {
        let Role::Virtual(i) = role else {
            return Err(TaskError::WrongRole {
                role: role.name(),
                kind: "virtual robot",
            });
        };
        super::team::build(s, run_id).take_virtual(i)
    }

    fn role(&self) -> Role {
        Role::Virtual(self.id.index)
    }

    /// Its state at t_{k+1} for its follower's next tick, then its record of tick k.
    fn step(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outputs) {
        if let Some(leader) = inputs.state(RobotId::leader()) {
            let record = self.advance(k, leader);
            out.push(robot_state(
                Header::new(self.run_id, k),
                self.id,
                &self.state.body,
            ));
            out.push(record);
        }
    }

    fn state(&self) -> &VirtualRobotState {
        &self.state
    }

    fn resume(&mut self, state: VirtualRobotState) {
        self.state = state;
    }
}

#[cfg(test)]
mod tests {
    use crate::harness::{straight, Harness};
    use crate::participants::{robot_state, team};
    use crate::Role;
    use ipc_types::{Header, RobotId, RobotState, VirtualState};

    /// In its slot exactly, with the leader driving straight at v_L = 0.2 m/s (eqs 5–10):
    /// l = l^r and φ = φ^r, so u1 = v_L cos φ and q = −v_L sin φ; with γ = φ, v_V =
    /// v_L (cos²φ + sin²φ) = v_L and d ω_V = v_L (cos φ sin φ − sin φ cos φ) = 0. The virtual
    /// robot asks for 8 rad/s on both wheels, needs no torque, and its state for its follower's
    /// next tick is 2 mm further along x.
    #[test]
    fn in_its_slot_behind_a_straight_leader_it_drives_as_the_leader_does() {
        let s = straight();
        let (rl, rv, _) = team::initial_states(&s);
        let mut rv1 = Harness::build(&s, 0, Role::Virtual(1)).unwrap();
        rv1.give(robot_state(Header::new(0, 0), RobotId::leader(), &rl))
            .unwrap();
        let out = rv1.step(0).to_vec();
        let record = *Harness::first::<VirtualState>(&out).expect("its record");
        let next = *Harness::first::<RobotState>(&out).expect("its next state");
        assert!((record.diag.eta_ref_r - 8.0).abs() < 1e-9, "{record:?}");
        assert!((record.diag.eta_ref_l - 8.0).abs() < 1e-9, "{record:?}");
        assert!(
            record.tau_r.abs() < 1e-9 && record.tau_l.abs() < 1e-9,
            "{record:?}"
        );
        assert!(record.diag.e_x.abs() < 1e-9 && record.diag.e_y.abs() < 1e-9);
        assert!((next.x - rv[0].pose.x - 0.002).abs() < 1e-12, "{next:?}");
        assert!((next.y - rv[0].pose.y).abs() < 1e-12, "{next:?}");
        // the record is of t_0, where it was
        assert_eq!((record.x, record.y), (rv[0].pose.x, rv[0].pose.y));
    }

    /// Without the leader's state it has nothing to step on, and publishes nothing.
    #[test]
    fn without_the_leader_it_publishes_nothing() {
        let s = straight();
        let mut rv2 = Harness::build(&s, 0, Role::Virtual(2)).unwrap();
        assert_eq!(rv2.takes(), ["state/RL"]);
        assert!(rv2.step(0).is_empty());
    }
}
