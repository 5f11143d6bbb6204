//! The participants of a run as pure state machines: `step(&mut self, tick, inputs) -> outputs`,
//! no IPC and no clock inside. The in-process runner and the processes call the same `step`s
//! in the same order, so both give bit-identical results.
//!
//! Each participant's resumable state is one serde struct (`state()` / `resume()`): with it a
//! restarted process continues exactly where the killed one stopped.

pub mod clock;
pub mod follower;
pub mod leader;
pub mod stand_in;
pub mod task;
pub mod team;
pub mod virtual_robot;
pub mod world;

pub use clock::Clock;
pub use follower::Follower;
pub use leader::Leader;
pub use stand_in::StandIn;
pub use task::{Inputs, Outputs, Stepper, Task};
pub use team::{build, Team};
pub use virtual_robot::VirtualRobot;
pub use world::World;

use formation_maths::control::drive::DriveOutput;
use formation_maths::model::{BodyState, Pose};
use ipc_types::{Diagnostics, Header, RobotId, RobotState};
use nalgebra::Vector2;

/// The plant state carried by a [`RobotState`] message.
pub fn body_of(s: &RobotState) -> BodyState {
    BodyState {
        pose: Pose {
            x: s.x,
            y: s.y,
            theta: s.theta,
        },
        eta: Vector2::new(s.omega_r, s.omega_l),
    }
}

/// Virtual robot RVi's state at t_k as its follower has it: what RVi published at tick k − 1
/// (`next/RVi`), or at tick 0 its start.
pub fn followed(
    k: u64,
    inputs: &task::Inputs<'_>,
    i: u32,
    start: Option<&RobotState>,
) -> Option<RobotState> {
    if k == 0 {
        start.copied()
    } else {
        inputs.state(RobotId::virtual_robot(i)).copied()
    }
}

/// A [`RobotState`] message for a plant state.
pub fn robot_state(header: Header, robot: RobotId, body: &BodyState) -> RobotState {
    RobotState {
        header,
        robot,
        x: body.pose.x,
        y: body.pose.y,
        theta: body.pose.theta,
        omega_r: body.eta.x,
        omega_l: body.eta.y,
    }
}

/// What a controller reports with its command: reference point, kinematic error, η_r, offset
/// and the observer's estimate.
pub fn diagnostics(
    p_ref: Vector2<f64>,
    p: Vector2<f64>,
    drive: &DriveOutput,
    offset: Vector2<f64>,
) -> Diagnostics {
    Diagnostics {
        ref_x: p_ref.x,
        ref_y: p_ref.y,
        e_x: p_ref.x - p.x,
        e_y: p_ref.y - p.y,
        eta_ref_r: drive.eta_ref.x,
        eta_ref_l: drive.eta_ref.y,
        offset_x: offset.x,
        offset_y: offset.y,
        tau_es_r: drive.tau_es.x,
        tau_es_l: drive.tau_es.y,
    }
}
