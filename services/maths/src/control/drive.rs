//! The chain every robot runs below its kinematic law: (v, ω) → wheel-speed reference η_r,
//! saturated at the wheel limit → CTC (eq 2), minus the observer's estimate when it is on
//! (eqs 3–4) → wheel torques τ. The leader, each virtual robot and each follower call this
//! one function; only the kinematic law above it differs.

use super::ctc::{self, CtcGains, CtcState, DerivativeForm};
use super::dob::{self, DobState};
use crate::model::RobotParams;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// Fixed settings of one robot's wheel loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DriveConfig {
    pub params: RobotParams,
    pub gains: CtcGains,
    pub derivative: DerivativeForm,
    /// Saturation of η_r (rad/s).
    pub wheel_limit: f64,
    /// Observer gain c_o when the observer is on.
    pub observer: Option<f64>,
    pub dt: f64,
}

/// Everything the wheel loop needs to resume.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DriveState {
    pub ctc: CtcState,
    pub dob: DobState,
}

/// What one wheel-loop step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveOutput {
    pub tau: Vector2<f64>,
    pub eta_ref: Vector2<f64>,
    pub tau_es: Vector2<f64>,
}

/// One tick of the wheel loop for body-velocity demand (v, ω) at wheel speeds η.
pub fn step(
    config: &DriveConfig,
    state: &mut DriveState,
    v: f64,
    omega: f64,
    eta: Vector2<f64>,
) -> DriveOutput {
    let limit = config.wheel_limit;
    let eta_ref = config
        .params
        .wheel_speeds(v, omega)
        .map(|w| w.clamp(-limit, limit));
    let m = config.params.mass_matrix();
    let (_, theta_dot) = config.params.body_velocity(eta);
    let coriolis = config.params.coriolis(theta_dot);
    let tau_es = match config.observer {
        Some(gain) => dob::estimate(&mut state.dob, gain, &m, eta),
        None => Vector2::zeros(),
    };
    let tau = ctc::torque(
        &mut state.ctc,
        &config.gains,
        config.derivative,
        &m,
        &coriolis,
        eta_ref,
        eta,
        tau_es,
        config.dt,
    );
    if let Some(gain) = config.observer {
        dob::update(&mut state.dob, gain, &coriolis, eta, tau, tau_es, config.dt);
    }
    DriveOutput {
        tau,
        eta_ref,
        tau_es,
    }
}
