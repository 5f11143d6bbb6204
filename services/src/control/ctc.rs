//! Computed-torque PID wheel loop (eq 2; eq 3 adds the observer's estimate).

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// The wheel-loop gains K_r, K_p, K_d, K_i of eq 2 (scalars times I).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CtcGains {
    pub kr: f64,
    pub kp: f64,
    pub kd: f64,
    pub ki: f64,
}

/// What the wheel loop carries from one tick to the next.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CtcState {
    /// η_r of the previous tick, for the backward difference η̇_r.
    pub eta_ref_prev: Vector2<f64>,
    /// ∫e dt as a running sum e_k·dt (including the current tick).
    pub integral: Vector2<f64>,
    /// False until the first tick: then η̇_r = 0.
    pub started: bool,
}

/// eq 2 with the algebraic loop of ė resolved as in the continuous design (DESIGN §1):
/// τ = B̄⁻¹(M̄ [((K_r + K_d) η̇_r + K_p e + K_i ∫e)/(1 + K_d)] + V̄η − τ_es), e = η_r − η,
/// B̄ = I. η̇_r is a backward difference over one tick; `tau_es` is zero without the observer
/// (eq 2) and the observer's estimate with it (eq 3).
#[allow(clippy::too_many_arguments)]
pub fn torque(
    state: &mut CtcState,
    gains: &CtcGains,
    mass_matrix: &Matrix2<f64>,
    coriolis: &Matrix2<f64>,
    eta_ref: Vector2<f64>,
    eta: Vector2<f64>,
    tau_es: Vector2<f64>,
    dt: f64,
) -> Vector2<f64> {
    let eta_ref_dot = if state.started {
        (eta_ref - state.eta_ref_prev) / dt
    } else {
        Vector2::zeros()
    };
    let e = eta_ref - eta;
    state.integral += e * dt;
    state.eta_ref_prev = eta_ref;
    state.started = true;
    let accel = ((gains.kr + gains.kd) * eta_ref_dot + gains.kp * e + gains.ki * state.integral)
        / (1.0 + gains.kd);
    mass_matrix * accel + coriolis * eta - tau_es
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_tick_worked_by_hand() {
        // M̄ = I, V̄ = 0, e = (1, −2), dt = 0.01, no feed-forward on the first tick:
        // ∫e = (0.01, −0.02); accel = (Kp e + Ki ∫e)/(1 + Kd) = (10 + 1, −20 − 2)/2
        let gains = CtcGains {
            kr: 0.5,
            kp: 10.0,
            kd: 1.0,
            ki: 100.0,
        };
        let mut s = CtcState::default();
        let tau = torque(
            &mut s,
            &gains,
            &Matrix2::identity(),
            &Matrix2::zeros(),
            Vector2::new(1.0, -2.0),
            Vector2::zeros(),
            Vector2::zeros(),
            0.01,
        );
        assert!((tau.x - 5.5).abs() < 1e-12 && (tau.y + 11.0).abs() < 1e-12);
        // second tick, η_r steps by 0.01 → η̇_r = 1 on the right wheel; e as before
        let tau = torque(
            &mut s,
            &gains,
            &Matrix2::identity(),
            &Matrix2::zeros(),
            Vector2::new(1.01, -2.0),
            Vector2::new(0.01, 0.0),
            Vector2::new(0.5, 0.0),
            0.01,
        );
        // accel_R = (1.5·1 + 10·1 + 100·0.02)/2 = 6.75, minus τ_es 0.5
        assert!((tau.x - 6.25).abs() < 1e-9, "{}", tau.x);
    }
}
