//! The paper's controllers, each law in its own module.
//!
//! - [`iol`]: input-output linearisation of the point P (eqs 11, 12)
//! - [`sbc`]: separation-bearing l-φ control of a virtual robot (eqs 5–10)
//! - [`ctc`]: computed-torque PID wheel loop (eq 2, eq 3 with the observer)
//! - [`dob`]: nonlinear disturbance observer (eq 4)
//! - [`drive`]: (v, ω) → saturated η_r → CTC (+ DOB) → τ, the chain every robot shares

pub mod ctc;
pub mod dob;
pub mod drive;
pub mod iol;
pub mod sbc;

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut w = a.rem_euclid(two_pi);
    if w > std::f64::consts::PI {
        w -= two_pi;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::wrap_angle;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_lands_in_half_open_interval() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_angle(2.0 * PI + 0.25) - 0.25).abs() < 1e-12);
        assert!(wrap_angle(-PI) > 0.0);
    }
}
