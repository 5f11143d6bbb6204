//! Input-output linearisation of the point P = (x + d cos θ, y + d sin θ) (eqs 11, 12).

use nalgebra::{Matrix2, Vector2};

/// The decoupling matrix A(θ) = [[cos θ, −d sin θ], [sin θ, d cos θ]] of eqs 11 and 12,
/// with Ṗ = A(θ) (v, ω).
pub fn decoupling_matrix(theta: f64, d: f64) -> Matrix2<f64> {
    let (s, c) = theta.sin_cos();
    Matrix2::new(c, -d * s, s, d * c)
}

/// (v, ω) = A(θ)⁻¹ u in closed form (det A = d): v = u_x cos θ + u_y sin θ,
/// ω = (−u_x sin θ + u_y cos θ)/d.
pub fn invert(theta: f64, d: f64, u: Vector2<f64>) -> (f64, f64) {
    let (s, c) = theta.sin_cos();
    (u.x * c + u.y * s, (-u.x * s + u.y * c) / d)
}

/// eq 11 (leader) and eq 12 (follower, with p_ref = P_V + H and v_ref = Ṗ_V + Ḣ):
/// (v, ω) = A(θ)⁻¹ (ṗ_ref + k (p_ref − P)).
pub fn track(
    theta: f64,
    d: f64,
    k: f64,
    p: Vector2<f64>,
    p_ref: Vector2<f64>,
    v_ref: Vector2<f64>,
) -> (f64, f64) {
    invert(theta, d, v_ref + k * (p_ref - p))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_matches_nalgebra_inverse() {
        for (theta, ux, uy) in [(0.3, 1.0, -2.0), (-2.9, 0.25, 0.4), (1.57, -3.0, 0.0)] {
            let u = Vector2::new(ux, uy);
            let a = decoupling_matrix(theta, 0.05);
            let numeric = a.try_inverse().unwrap() * u;
            let (v, w) = invert(theta, 0.05, u);
            assert!((v - numeric.x).abs() < 1e-12, "v {v} vs {}", numeric.x);
            assert!((w - numeric.y).abs() < 1e-10, "ω {w} vs {}", numeric.y);
            assert!((a.determinant() - 0.05).abs() < 1e-15);
        }
    }

    #[test]
    fn on_reference_it_feeds_forward_only() {
        // θ = 0, P on the reference moving at (0.2, 0): v = 0.2, ω = 0, worked by hand
        let p = Vector2::new(1.0, 2.0);
        let (v, w) = track(0.0, 0.05, 120.0, p, p, Vector2::new(0.2, 0.0));
        assert_eq!((v, w), (0.2, 0.0));
        // 1 cm to the left of P at θ = 0 with k = 10: u = (0, 0.1) → ω = 0.1/0.05 = 2
        let (v, w) = track(
            0.0,
            0.05,
            10.0,
            p,
            p + Vector2::new(0.0, 0.01),
            Vector2::zeros(),
        );
        assert!(v.abs() < 1e-15 && (w - 2.0).abs() < 1e-12);
    }
}
