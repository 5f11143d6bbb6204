//! Separation-bearing (l-φ) control of a virtual robot against the leader (eqs 5–10, Desai).
//!
//! l is the distance from the leader's axle midpoint to the virtual robot's point P and φ the
//! bearing of that point in the leader's frame, so the slot is
//! P_V = p_L + l (cos(θ_L + φ), sin(θ_L + φ)).

use super::wrap_angle;
use crate::model::Pose;
use serde::{Deserialize, Serialize};

/// A formation slot (l, φ) behind the leader.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Separation {
    pub l: f64,
    pub phi: f64,
}

/// eqs 5–6: l and φ of `robot` (its point P) seen from `leader` (its axle midpoint). Eq 5 in
/// the paper drops d sin θ_V from the y term; it is restored here.
pub fn measure(leader: &Pose, robot: &Pose, d: f64) -> Separation {
    let p = robot.point_p(d);
    let dx = p.x - leader.x;
    let dy = p.y - leader.y;
    // eq 5
    let l = dx.hypot(dy);
    // eq 6: π − atan2(y_V + d sin θ_V − y_L, x_L − x_V − d cos θ_V) − θ_L
    let phi = wrap_angle(std::f64::consts::PI - dy.atan2(-dx) - leader.theta);
    Separation { l, phi }
}

/// The point P of a robot sitting exactly in `slot`.
pub fn slot_point(leader: &Pose, slot: Separation) -> nalgebra::Vector2<f64> {
    let a = leader.theta + slot.phi;
    nalgebra::Vector2::new(leader.x + slot.l * a.cos(), leader.y + slot.l * a.sin())
}

/// How far `robot` is from `slot` behind `leader`: |P − slot point|, |l − l^r| and
/// |φ − φ^r| wrapped to [0, π], with l and φ measured by eqs 5–6.
pub fn slot_error(leader: &Pose, robot: &Pose, slot: Separation, d: f64) -> [f64; 3] {
    let m = measure(leader, robot, d);
    [
        (robot.point_p(d) - slot_point(leader, slot)).norm(),
        (m.l - slot.l).abs(),
        wrap_angle(m.phi - slot.phi).abs(),
    ]
}

/// Gains k1 (separation) and k2 (bearing) of eq 10.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SbcGains {
    pub k1: f64,
    pub k2: f64,
}

/// eq 10 in Desai's closed form, with γ = θ_L − θ_V + φ (eq 9):
/// u1 = k1(l^r − l) + v_L cos φ, q = k2 l(φ^r − φ) − v_L sin φ + l ω_L,
/// v_V = u1 cos γ − q sin γ, d ω_V = u1 sin γ + q cos γ.
/// (v_L, ω_L) are the leader's actual velocities. Returns (v_V, ω_V).
pub fn control(
    leader: &Pose,
    v_leader: f64,
    omega_leader: f64,
    robot: &Pose,
    d: f64,
    target: Separation,
    gains: SbcGains,
) -> (f64, f64) {
    let Separation { l, phi } = measure(leader, robot, d);
    // eq 9
    let gamma = leader.theta - robot.theta + phi;
    let u1 = gains.k1 * (target.l - l) + v_leader * phi.cos();
    let q = gains.k2 * l * wrap_angle(target.phi - phi) - v_leader * phi.sin() + l * omega_leader;
    let (sg, cg) = gamma.sin_cos();
    (u1 * cg - q * sg, (u1 * sg + q * cg) / d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    #[test]
    fn measure_recovers_a_placed_slot() {
        let leader = Pose {
            x: 1.0,
            y: 2.0,
            theta: 0.4,
        };
        let slot = Separation {
            l: 0.7745,
            phi: 3.926 - std::f64::consts::TAU,
        };
        let robot = Pose::from_point_p(slot_point(&leader, slot), -1.0, 0.05);
        let m = measure(&leader, &robot, 0.05);
        assert!((m.l - slot.l).abs() < 1e-12);
        assert!(
            (m.phi - slot.phi).abs() < 1e-12,
            "{} vs {}",
            m.phi,
            slot.phi
        );
    }

    #[test]
    fn slot_behind_right_is_behind_and_right() {
        let leader = Pose::default();
        let p = slot_point(
            &leader,
            Separation {
                l: 1.0,
                phi: 5.0 * std::f64::consts::FRAC_PI_4,
            },
        );
        assert!(p.x < 0.0 && p.y < 0.0);
    }

    /// The closed form is eq 10's matrix inverse: compare with nalgebra's numeric inverse.
    #[test]
    fn closed_form_matches_eq10_numeric_inverse() {
        let d = 0.05;
        let gains = SbcGains { k1: 5.0, k2: 5.0 };
        let target = Separation {
            l: 0.7745,
            phi: 2.356,
        };
        let leader = Pose {
            x: 0.3,
            y: -0.2,
            theta: 0.9,
        };
        let robot = Pose {
            x: -0.4,
            y: 0.1,
            theta: 1.6,
        };
        let (v_l, w_l) = (0.21, -0.13);
        let (v, w) = control(&leader, v_l, w_l, &robot, d, target, gains);

        let Separation { l, phi } = measure(&leader, &robot, d);
        let gamma = leader.theta - robot.theta + phi;
        let g = Matrix2::new(
            gamma.cos(),
            d * gamma.sin(),
            -gamma.sin() / l,
            d * gamma.cos() / l,
        );
        let f = Matrix2::new(-phi.cos(), 0.0, phi.sin() / l, -1.0);
        let rhs = Vector2::new(
            gains.k1 * (target.l - l),
            gains.k2 * wrap_angle(target.phi - phi),
        ) - f * Vector2::new(v_l, w_l);
        let numeric = g.try_inverse().unwrap() * rhs;
        assert!((v - numeric.x).abs() < 1e-12, "v {v} vs {}", numeric.x);
        assert!((w - numeric.y).abs() < 1e-9, "ω {w} vs {}", numeric.y);
    }
}
