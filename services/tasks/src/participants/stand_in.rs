//! What stands in for a dead participant when its policy says the run goes on without it
//! (`hold`, `brake`, `drop`; docs/faults.md). It is a task like any other, with the inputs and
//! outputs of the participant it replaces, so the orchestrator only steps it.

use super::body_of;
use super::task::{Inputs, Outputs, Task};
use crate::error::TaskError;
use crate::scenario::{Policy, Scenario};
use crate::Role;
use formation_maths::control::sbc::Separation;
use formation_maths::model::RobotParams;
use formation_maths::reference::Reference;
use ipc_types::{Command, Diagnostics, Header, RobotId, RobotState, VirtualState};
use nalgebra::Vector2;

/// A stand-in for the leader, a follower or a virtual robot.
#[derive(Debug, Clone)]
pub struct StandIn {
    role: Role,
    policy: Policy,
    run_id: u64,
    params: RobotParams,
    dt: f64,
    reference: Reference,
    /// The dead robot's last command (hold keeps applying it).
    last_command: Option<Command>,
    /// A dead virtual robot's last state (it stands still there).
    last_virtual: Option<VirtualState>,
    /// A dead follower's virtual robot at t_0 (what it follows at tick 0).
    virtual_start: Option<RobotState>,
    /// Each follower's slot behind the leader (l, φ), RV1 first.
    slots: Vec<Separation>,
}

impl StandIn {
    /// The stand-in for `role` under `policy`, from the last command or virtual state the
    /// dead participant published.
    pub fn new(
        s: &Scenario,
        run_id: u64,
        role: Role,
        policy: Policy,
        last_command: Option<Command>,
        last_virtual: Option<VirtualState>,
    ) -> Self {
        Self {
            role,
            policy,
            run_id,
            params: s.robot,
            dt: s.dt,
            reference: s.reference.clone(),
            last_command,
            last_virtual,
            virtual_start: None,
            slots: (0..s.followers.len())
                .map(|i| super::team::slot(s, i))
                .collect(),
        }
    }

    fn slot(&self, virtual_index: u32) -> Option<Separation> {
        self.slots
            .get((virtual_index as usize).checked_sub(1)?)
            .copied()
    }

    /// For a follower's stand-in: its virtual robot's state at t_0.
    pub fn with_virtual_start(mut self, start: Option<RobotState>) -> Self {
        self.virtual_start = start;
        self
    }

    /// The torque the policy applies to a robot at wheel speeds `eta`.
    fn torque(&self, eta: Vector2<f64>) -> Vector2<f64> {
        let p = &self.params;
        match self.policy {
            Policy::Hold => self
                .last_command
                .map_or(Vector2::zeros(), |c| Vector2::new(c.tau_r, c.tau_l)),
            // M̄η̇ + V̄η = τ with η̇ = −η/dt: the wheels stop within a few ticks
            Policy::Brake => {
                let (_, w) = p.body_velocity(eta);
                p.coriolis(w) * eta - p.mass_matrix() * eta / self.dt
            }
            Policy::Drop | Policy::Wait => Vector2::zeros(),
        }
    }
}

impl Task for StandIn {
    type State = ();

    fn build(_s: &Scenario, _run_id: u64, role: Role) -> Result<Self, TaskError> {
        Err(TaskError::StandIn { role: role.name() })
    }

    fn role(&self) -> Role {
        self.role
    }

    /// The substitute output of tick k, once what it needs has come.
    fn step(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outputs) {
        let header = Header::new(self.run_id, k);
        let robot = match self.role {
            Role::Leader => RobotId::leader(),
            Role::Follower(i) => RobotId::follower(i),
            Role::Virtual(_) => {
                // a dead virtual robot stands still where it was: there at the next tick too
                if let Some(last) = self.last_virtual {
                    let next = last.robot_state();
                    // its error against the slot it should hold behind the leader (eqs 5–6), so
                    // its MSE shows what its absence cost
                    let mut diag = last.diag;
                    if let (Role::Virtual(i), Some(leader)) =
                        (self.role, inputs.state(RobotId::leader()))
                    {
                        if let Some(slot) = self.slot(i) {
                            let p_ref = formation_maths::control::sbc::slot_point(
                                &body_of(leader).pose,
                                slot,
                            );
                            let p = body_of(&next).pose.point_p(self.params.d);
                            diag = Diagnostics {
                                ref_x: p_ref.x,
                                ref_y: p_ref.y,
                                e_x: p_ref.x - p.x,
                                e_y: p_ref.y - p.y,
                                eta_ref_r: 0.0,
                                eta_ref_l: 0.0,
                                ..Diagnostics::default()
                            };
                        }
                    }
                    out.push(RobotState {
                        header,
                        omega_r: 0.0,
                        omega_l: 0.0,
                        ..next
                    });
                    out.push(VirtualState {
                        header,
                        omega_r: 0.0,
                        omega_l: 0.0,
                        tau_r: 0.0,
                        tau_l: 0.0,
                        diag,
                        ..last
                    });
                }
                return;
            }
            _ => return,
        };
        let Some(state) = inputs.state(robot) else {
            return;
        };
        // the point it should be at: the reference, or its virtual robot's point
        let p_ref = match self.role {
            Role::Follower(i) => match super::followed(k, inputs, i, self.virtual_start.as_ref()) {
                Some(v) => body_of(&v).pose.point_p(self.params.d),
                None => return,
            },
            _ => self.reference.at(k as f64 * self.dt).0,
        };
        let body = body_of(state);
        let tau = self.torque(body.eta);
        let p = body.pose.point_p(self.params.d);
        out.push(Command {
            header,
            robot,
            tau_r: tau.x,
            tau_l: tau.y,
            diag: Diagnostics {
                ref_x: p_ref.x,
                ref_y: p_ref.y,
                e_x: p_ref.x - p.x,
                e_y: p_ref.y - p.y,
                // no controller: no wheel reference to miss
                eta_ref_r: state.omega_r,
                eta_ref_l: state.omega_l,
                ..Diagnostics::default()
            },
        });
    }

    fn state(&self) -> &() {
        &()
    }

    fn resume(&mut self, _: ()) {}
}

#[cfg(test)]
mod tests {
    use super::StandIn;
    use crate::harness::{straight, Harness};
    use crate::participants::robot_state;
    use crate::scenario::Policy;
    use crate::Role;
    use formation_maths::model::{BodyState, Pose};
    use ipc_types::{Command, Header, RobotId};
    use nalgebra::Vector2;

    /// The leader's stand-in at wheel speeds (1, 1) rad/s, driving straight (θ̇ = 0, V̄ = 0),
    /// under each policy. `brake` asks for η̇ = −η/dt: τ = M̄(−η/dt) = −(M̄11 + M̄12)/dt on each
    /// wheel = −0.00144375 / 0.01 = −0.144375 N·m; `hold` repeats the last command; `drop`
    /// applies nothing.
    #[test]
    fn each_policy_applies_its_torque_as_worked_by_hand() {
        let s = straight();
        let last = Command {
            header: Header::new(0, 41),
            robot: RobotId::leader(),
            tau_r: 0.3,
            tau_l: -0.2,
            diag: Default::default(),
        };
        let body = BodyState {
            pose: Pose {
                x: 1.0,
                y: 0.0,
                theta: 0.0,
            },
            eta: Vector2::new(1.0, 1.0),
        };
        let torque = |policy| {
            let stand_in = StandIn::new(&s, 0, Role::Leader, policy, Some(last), None);
            let mut h = Harness::of(Box::new(stand_in), s.followers.len());
            h.give(robot_state(Header::new(0, 42), RobotId::leader(), &body))
                .unwrap();
            let c = *Harness::first::<Command>(h.step(42)).expect("a command");
            assert_eq!(c.header.tick, 42);
            (c.tau_r, c.tau_l)
        };
        let (r, l) = torque(Policy::Brake);
        assert!(
            (r + 0.144375).abs() < 1e-12 && (l + 0.144375).abs() < 1e-12,
            "{r} {l}"
        );
        assert_eq!(torque(Policy::Hold), (0.3, -0.2));
        assert_eq!(torque(Policy::Drop), (0.0, 0.0));
    }
}
