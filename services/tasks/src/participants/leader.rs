//! The leader RL: kinematic IOL on the reference (eq 11) → wheel loop (eq 2, observer optional).

use super::task::{Inputs, Outputs, Task};
use super::{body_of, diagnostics};
use crate::error::TaskError;
use crate::scenario::Scenario;
use crate::Role;
use formation_maths::control::drive::{self, DriveConfig, DriveState};
use formation_maths::control::iol;
use formation_maths::reference::Reference;
use ipc_types::{Command, Header, RobotId, RobotState};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LeaderState {
    pub drive: DriveState,
}

#[derive(Debug, Clone)]
pub struct Leader {
    run_id: u64,
    /// Kinematic gain k_L of eq 11.
    k: f64,
    reference: Reference,
    drive: DriveConfig,
    state: LeaderState,
}

impl Leader {
    pub fn new(run_id: u64, k: f64, reference: Reference, drive: DriveConfig) -> Self {
        Self {
            run_id,
            k,
            reference,
            drive,
            state: LeaderState::default(),
        }
    }

    /// Tick k: torque from the leader's own state at t_k.
    pub fn command(&mut self, tick: u64, own: &RobotState) -> Command {
        let t = tick as f64 * self.drive.dt;
        let d = self.drive.params.d;
        let body = body_of(own);
        let (p_ref, v_ref) = self.reference.at(t);
        let p = body.pose.point_p(d);
        // eq 11
        let (v, omega) = iol::track(body.pose.theta, d, self.k, p, p_ref, v_ref);
        let out = drive::step(&self.drive, &mut self.state.drive, v, omega, body.eta);
        Command {
            header: Header::new(self.run_id, tick),
            robot: RobotId::leader(),
            tau_r: out.tau.x,
            tau_l: out.tau.y,
            diag: diagnostics(p_ref, p, &out, Vector2::zeros()),
        }
    }
}

impl Task for Leader {
    type State = LeaderState;

    fn build(s: &Scenario, run_id: u64, _role: Role) -> Result<Self, TaskError> {
        Ok(super::team::build(s, run_id).leader)
    }

    fn role(&self) -> Role {
        Role::Leader
    }

    fn step(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outputs) {
        if let Some(own) = inputs.state(RobotId::leader()) {
            out.push(self.command(k, own));
        }
    }

    fn state(&self) -> &LeaderState {
        &self.state
    }

    fn resume(&mut self, state: LeaderState) {
        self.state = state;
    }
}
