//! Computed-torque PID wheel loop (eq 2; eq 3 adds the observer's estimate).

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// The wheel-loop gains K_r, K_p, K_d, K_i of eq 2 (scalars times I); in a scenario, the
/// keys `kr kp kd ki` of the leader, the virtual robots and each follower.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CtcGains {
    pub kp: f64,
    pub kd: f64,
    pub ki: f64,
    pub kr: f64,
}

/// How the derivative term K_d ė of eq 2 is discretised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DerivativeForm {
    /// ė = η̇_r − η̇ with η̇ the commanded acceleration, solved for in closed form (`docs/design.md` §1).
    #[default]
    Resolved,
    /// ė as a backward difference of e over one tick: the literal discretisation of eq 2, kept
    /// to show that it is unstable under a 10 ms zero-order hold once K_d > 1 − K_p·dt/2.
    BackwardDifference,
}

/// What the wheel loop carries from one tick to the next.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CtcState {
    /// η_r of the previous tick, for the backward difference η̇_r.
    pub eta_ref_prev: Vector2<f64>,
    /// ∫e dt as a running sum e_k·dt (including the current tick).
    pub integral: Vector2<f64>,
    /// e of the previous tick, for [`DerivativeForm::BackwardDifference`].
    pub e_prev: Vector2<f64>,
    /// False until the first tick: then η̇_r = 0 (and ė = 0).
    pub started: bool,
}

/// eq 2 with the algebraic loop of ė resolved as in the continuous design (`docs/design.md` §1):
/// τ = B̄⁻¹(M̄ [((K_r + K_d) η̇_r + K_p e + K_i ∫e)/(1 + K_d)] + V̄η − τ_es), e = η_r − η,
/// B̄ = I. η̇_r is a backward difference over one tick; `tau_es` is zero without the observer
/// (eq 2) and the observer's estimate with it (eq 3).
#[allow(clippy::too_many_arguments)]
pub fn torque(
    state: &mut CtcState,
    gains: &CtcGains,
    form: DerivativeForm,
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
    let accel = match form {
        DerivativeForm::Resolved => {
            ((gains.kr + gains.kd) * eta_ref_dot + gains.kp * e + gains.ki * state.integral)
                / (1.0 + gains.kd)
        }
        DerivativeForm::BackwardDifference => {
            let e_dot = if state.started {
                (e - state.e_prev) / dt
            } else {
                Vector2::zeros()
            };
            gains.kr * eta_ref_dot + gains.kp * e + gains.ki * state.integral + gains.kd * e_dot
        }
    };
    state.eta_ref_prev = eta_ref;
    state.e_prev = e;
    state.started = true;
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
            DerivativeForm::Resolved,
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
            DerivativeForm::Resolved,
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

    /// The wheel loop alone (M̄ = I, V̄ = 0, ZOH over dt, plant η̇ = τ) with the follower's
    /// circle gains: the resolved form settles, the backward difference diverges.
    #[test]
    fn backward_difference_is_unstable_with_kd_above_one() {
        let gains = CtcGains {
            kr: 0.4,
            kp: 80.0,
            kd: 1.1,
            ki: 100.0,
        };
        let run = |form| {
            let mut s = CtcState::default();
            let mut eta = Vector2::zeros();
            for _ in 0..1000 {
                let tau = torque(
                    &mut s,
                    &gains,
                    form,
                    &Matrix2::identity(),
                    &Matrix2::zeros(),
                    Vector2::new(1.0, 1.0),
                    eta,
                    Vector2::zeros(),
                    0.01,
                );
                eta += 0.01 * tau;
            }
            (Vector2::new(1.0, 1.0) - eta).norm()
        };
        assert!(run(DerivativeForm::Resolved) < 1e-3);
        // roots of z² − (1 − K_p·dt − K_d) z − K_d multiply to −K_d, so one has |z| ≥ √1.1
        assert!(run(DerivativeForm::BackwardDifference) > 1e6);
    }
}
