//! Nonlinear disturbance observer (eq 4) with C = c_o M̄, so L = C M̄⁻¹ = c_o I.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// The observer's internal state α.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DobState {
    pub alpha: Vector2<f64>,
    /// False until the first tick, where α(0) = −Cη(0) makes τ_es(0) = 0.
    pub started: bool,
}

/// eq 4: τ_es = α + β, β = Cη, with C = c_o M̄.
pub fn estimate(
    state: &mut DobState,
    gain: f64,
    mass_matrix: &Matrix2<f64>,
    eta: Vector2<f64>,
) -> Vector2<f64> {
    let beta = gain * (mass_matrix * eta);
    if !state.started {
        state.alpha = -beta;
        state.started = true;
    }
    state.alpha + beta
}

/// eq 4, explicit Euler over one tick: α̇ = L(V̄η − B̄τ − τ_es), L = c_o I, B̄ = I. Stable for
/// c_o·dt < 2. `tau` is the torque applied over the tick, `tau_es` this tick's estimate.
pub fn update(
    state: &mut DobState,
    gain: f64,
    coriolis: &Matrix2<f64>,
    eta: Vector2<f64>,
    tau: Vector2<f64>,
    tau_es: Vector2<f64>,
    dt: f64,
) {
    state.alpha += dt * gain * (coriolis * eta - tau - tau_es);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{BodyState, Plant, RobotParams};

    /// A robot held by a PD torque against a constant disturbance: the estimate converges to it.
    #[test]
    fn converges_to_a_constant_disturbance() {
        let params = RobotParams::PAPER;
        let plant = Plant::new(params, 4, 1e9);
        let m = params.mass_matrix();
        let tau_d = Vector2::new(0.05, -0.02);
        let mut body = BodyState {
            eta: Vector2::new(3.0, 1.0),
            ..Default::default()
        };
        let mut dob = DobState::default();
        let (gain, dt) = (50.0, 0.01);
        let mut est = Vector2::zeros();
        for k in 0..500 {
            let (_, w) = params.body_velocity(body.eta);
            let v = params.coriolis(w);
            est = estimate(&mut dob, gain, &m, body.eta);
            let tau = -0.01 * body.eta;
            update(&mut dob, gain, &v, body.eta, tau, est, dt);
            plant.advance(&mut body, tau, k as f64 * dt, dt, |_| tau_d);
        }
        let err = (est - tau_d).norm();
        assert!(err < 1e-4 * tau_d.norm(), "estimate {est:?} vs {tau_d:?}");
    }

    #[test]
    fn starts_at_zero() {
        let m = RobotParams::PAPER.mass_matrix();
        let mut s = DobState::default();
        let est = estimate(&mut s, 50.0, &m, Vector2::new(10.0, 12.0));
        assert_eq!(est, Vector2::zeros());
    }
}
