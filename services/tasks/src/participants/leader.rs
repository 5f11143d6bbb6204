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

#[cfg(test)]
mod tests {
    use crate::harness::{straight, Harness};
    use crate::participants::{robot_state, team};
    use crate::Role;
    use ipc_types::{Command, Header, RobotId};

    fn rl_command(dx: f64) -> Command {
        let s = straight();
        let mut rl = Harness::build(&s, 7, Role::Leader).unwrap();
        let mut start = team::initial_states(&s).0;
        start.pose.x += dx;
        rl.give(robot_state(Header::new(7, 0), RobotId::leader(), &start))
            .unwrap();
        *Harness::first::<Command>(rl.step(0)).expect("a command")
    }

    /// On its reference, heading along it, wheels at its speed: no kinematic error, η_r = v/r
    /// on both wheels (0.2 / 0.025 = 8 rad/s), and no torque (e = 0, ∫e = 0, no feed-forward
    /// on the first tick, and V̄η = 0 driving straight).
    #[test]
    fn on_its_reference_the_leader_asks_for_its_speed_and_no_torque() {
        let c = rl_command(0.0);
        assert_eq!((c.header, c.robot), (Header::new(7, 0), RobotId::leader()));
        assert!(
            c.diag.e_x.abs() < 1e-12 && c.diag.e_y.abs() < 1e-12,
            "{c:?}"
        );
        assert!((c.diag.eta_ref_r - 8.0).abs() < 1e-9, "{c:?}");
        assert!((c.diag.eta_ref_l - 8.0).abs() < 1e-9, "{c:?}");
        assert!(c.tau_r.abs() < 1e-12 && c.tau_l.abs() < 1e-12, "{c:?}");
    }

    /// Half a metre behind its reference point it speeds up (eq 11): e = (0.5, 0), and
    /// v = v_ref + k·0.5 = 0.2 + 10·0.5 = 5.2 m/s, ω = 0, so η_r = 5.2 / 0.025 = 208 rad/s on
    /// both wheels, saturated at the wheel limit of 100.
    #[test]
    fn behind_its_reference_the_leader_asks_for_more_up_to_the_wheel_limit() {
        let c = rl_command(-0.5);
        assert!(
            (c.diag.e_x - 0.5).abs() < 1e-12 && c.diag.e_y.abs() < 1e-12,
            "{c:?}"
        );
        assert_eq!((c.diag.eta_ref_r, c.diag.eta_ref_l), (100.0, 100.0));
        assert!(c.tau_r > 0.0 && (c.tau_r - c.tau_l).abs() < 1e-12, "{c:?}");
    }
}
