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
