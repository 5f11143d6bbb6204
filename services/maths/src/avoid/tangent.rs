//! The tangent planner (beyond the paper; docs/avoidance.md): every tick the virtual robot's
//! point P_V is lifted sideways, across its direction of travel, just enough that the
//! follower's reference keeps ρ = radius + footprint + `planner.margin` from the centre of each
//! obstacle in the scan. Along the path the lift follows the shortest detour whose straight
//! parts meet the path at [`APPROACH`]: a tangent in, the arc of radius ρ, a tangent out, so
//! the follower rejoins its slot as soon as the obstacle is behind. No manoeuvre is planned
//! ahead: the offset is a function of P_V, its velocity and the scan.

use super::{Offset, PlannerConfig, PlannerState, Sighting};
use nalgebra::Vector2;
use std::f64::consts::FRAC_PI_4;

/// Angle between the detour's straight parts and the virtual robot's path: steeper is shorter
/// and asks for more sideways speed (at 45° as much as the virtual robot's own).
const APPROACH: f64 = FRAC_PI_4;
/// Width (m) over which a lift rises from zero and two lifts blend ([`smooth_max`]).
const BLEND: f64 = 0.1;

/// How far ahead of an obstacle's centre, along the path, the lift for an obstacle standing on
/// the path begins to rise: the tangent in meets the path at ρ/sin α, and the smooth max starts
/// [`BLEND`] earlier in lift, BLEND/tan α earlier along the path. The scan must see the
/// obstacle by then, or the lift jumps when it does.
pub fn lift_start(rho: f64) -> f64 {
    rho / APPROACH.sin() + BLEND / APPROACH.tan()
}

/// A value and its rate of change.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rated {
    value: f64,
    rate: f64,
}

const NO_LIFT: Rated = Rated {
    value: 0.0,
    rate: 0.0,
};

/// C² smooth maximum: max(a, b) + k g³/6 with g = max(k − |a − b|, 0)/k. It equals max(a, b)
/// once |a − b| ≥ k and exceeds it by at most k/6; ∂/∂a = [a > b] − ½ g² sgn(a − b).
fn smooth_max(a: Rated, b: Rated, k: f64) -> Rated {
    let diff = a.value - b.value;
    let g = ((k - diff.abs()) / k).max(0.0);
    let da = if diff > 0.0 {
        1.0 - 0.5 * g * g
    } else {
        0.5 * g * g
    };
    Rated {
        value: a.value.max(b.value) + k * g * g * g / 6.0,
        rate: da * a.rate + (1.0 - da) * b.rate,
    }
}

/// The detour's lateral position c(s) on the passing side, s along the path from the
/// obstacle's centre, and dc/ds: the circle of radius ρ between the tangent points
/// s = ±ρ sin α, the tangents at α beyond them (α = [`APPROACH`]).
fn profile(s: f64, rho: f64) -> (f64, f64) {
    let (sin, cos) = APPROACH.sin_cos();
    let s_t = rho * sin;
    if s.abs() <= s_t {
        let c = (rho * rho - s * s).sqrt();
        (c, -s / c)
    } else {
        let tan = sin / cos;
        (rho * cos - tan * (s.abs() - s_t), -tan * s.signum())
    }
}

/// The signed distance (left of the path positive) of a point at `ahead` = (along, left) in the
/// frame of a path that turns with curvature `kappa` (left positive) from the path's circle:
/// q = (2l − κ(s² + l²)) / (1 + √(1 − κ(2l − κ(s² + l²)))), which is l on a straight path and
/// has no 1/κ to lose digits to.
fn offset_from_arc(ahead: Vector2<f64>, kappa: f64) -> f64 {
    let (s, l) = (ahead.x, ahead.y);
    let num = 2.0 * l - kappa * (s * s + l * l);
    num / (1.0 + (1.0 - kappa * num).max(0.0).sqrt())
}

/// One tick: `p_follower` the follower's point P (the scan's origin), `p_virtual` and
/// `v_virtual` its virtual robot's point and velocity, `turn_rate` the virtual robot's yaw rate
/// (taken as the rate at which its direction of travel turns).
pub(super) fn step(
    config: &PlannerConfig,
    state: &mut PlannerState,
    p_follower: Vector2<f64>,
    p_virtual: Vector2<f64>,
    v_virtual: Vector2<f64>,
    turn_rate: f64,
    scan: &[Sighting],
) -> Offset {
    state
        .passed
        .retain(|id| scan.iter().any(|hit| hit.obstacle == *id));
    let passed = &state.passed;
    state.other_side.retain(|id| passed.contains(id));
    let speed = v_virtual.norm();
    if speed <= 0.0 || !speed.is_finite() {
        // no direction of travel: nothing to lift across
        return Offset {
            h: Vector2::zeros(),
            h_dot: Vector2::zeros(),
        };
    }
    // frame: f along the path, e its left normal, n = λe the follower's own side
    let f = v_virtual / speed;
    let e = Vector2::new(-f.y, f.x);
    let n = config.side.normal(f.y.atan2(f.x));
    let lambda = n.dot(&e).signum();
    // ḟ = Ω e and ṅ = −λΩ f
    let omega = turn_rate;
    // lifts towards the own side and towards the other
    let mut lift = [NO_LIFT; 2];
    for hit in scan {
        // the obstacle's centre from range and bearing (the scan of eq 13)
        let o = p_follower + hit.range * Vector2::new(hit.bearing.cos(), hit.bearing.sin());
        let rel = p_virtual - o;
        if !state.passed.contains(&hit.obstacle) {
            // first seen: the own side, unless the virtual robot's path (an arc of its
            // present curvature) already passes the other side by more than the margin
            state.passed.push(hit.obstacle);
            state.count += 1;
            let ahead = Vector2::new(-rel.dot(&f), -rel.dot(&e));
            if -lambda * offset_from_arc(ahead, omega / speed) < -config.timing.margin {
                state.other_side.push(hit.obstacle);
            }
        }
        let other = state.other_side.contains(&hit.obstacle);
        let mu = if other { -1.0 } else { 1.0 };
        let rho = hit.radius + config.footprint + config.timing.margin;
        let s = rel.dot(&f);
        let w = mu * rel.dot(&n);
        let s_dot = speed + omega * rel.dot(&e);
        let w_dot = -mu * lambda * omega * s;
        let (c, dc) = profile(s, rho);
        let need = Rated {
            value: c - w,
            rate: dc * s_dot - w_dot,
        };
        let side = usize::from(other);
        lift[side] = smooth_max(lift[side], need, BLEND);
    }
    let h = lift[0].value - lift[1].value;
    let h_rate = lift[0].rate - lift[1].rate;
    // H = h n, Ḣ = ḣ n + h ṅ
    Offset {
        h: h * n,
        h_dot: h_rate * n - h * lambda * omega * f,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_max_is_max_away_from_the_tie_and_continuous_at_it() {
        let r = |value, rate| Rated { value, rate };
        assert_eq!(smooth_max(r(1.0, 2.0), r(0.5, 7.0), 0.1), r(1.0, 2.0));
        let tie = smooth_max(r(0.3, 1.0), r(0.3, 3.0), 0.1);
        assert!((tie.value - (0.3 + 0.1 / 6.0)).abs() < 1e-15);
        assert!((tie.rate - 2.0).abs() < 1e-15);
        // the derivative is continuous across the tie
        let above = smooth_max(r(0.3 + 1e-9, 1.0), r(0.3, 3.0), 0.1);
        assert!((above.rate - tie.rate).abs() < 1e-6);
    }

    #[test]
    fn offset_from_arc_is_the_distance_from_the_turning_path() {
        // straight path: the lateral coordinate
        assert_eq!(offset_from_arc(Vector2::new(3.0, -0.2), 0.0), -0.2);
        // left turn of radius 2 (centre at (0, 2)): the point (2, 2) is on the path, (0, 1)
        // half way to the centre, 1 m inside (left), (0, -1) 1 m outside (right)
        assert!(offset_from_arc(Vector2::new(2.0, 2.0), 0.5).abs() < 1e-15);
        assert!((offset_from_arc(Vector2::new(0.0, 1.0), 0.5) - 1.0).abs() < 1e-15);
        assert!((offset_from_arc(Vector2::new(0.0, -1.0), 0.5) + 1.0).abs() < 1e-15);
        // right turn, mirrored
        assert!((offset_from_arc(Vector2::new(0.0, -1.0), -0.5) + 1.0).abs() < 1e-15);
    }

    #[test]
    fn profile_is_the_circle_between_tangents_and_c1_at_the_tangent_points() {
        let rho = 0.4;
        assert_eq!(profile(0.0, rho), (rho, 0.0));
        let s_t = rho * APPROACH.sin();
        let (inside, d_in) = profile(s_t - 1e-9, rho);
        let (outside, d_out) = profile(s_t + 1e-9, rho);
        assert!((inside - outside).abs() < 1e-8);
        assert!((d_in - d_out).abs() < 1e-6 && (d_out + 1.0).abs() < 1e-12);
        // every point of the profile is at least ρ from the centre
        for i in -100..=100 {
            let s = f64::from(i) * 0.01;
            let (c, _) = profile(s, rho);
            assert!(s.hypot(c) >= rho - 1e-12, "s = {s}");
        }
    }
}
