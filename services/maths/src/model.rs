//! The differential-drive robot of eq 1, made explicit in `docs/design.md` §1 (Fukao 2000; Dhaouadi &
//! Hatab 2013), and the fixed-step RK4 plant that integrates it.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// Physical parameters of one robot (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotParams {
    /// Wheel radius r.
    pub r: f64,
    /// Half axle length b.
    pub b: f64,
    /// Distance d of the centre of mass (and of the controlled point P) ahead of the axle.
    pub d: f64,
    /// Mass of the body without wheels m_c.
    pub m_c: f64,
    /// Mass of one wheel with its motor m_w.
    pub m_w: f64,
    /// Body inertia about the centre of mass I_c.
    pub i_c: f64,
    /// Wheel inertia about its axle I_w.
    pub i_w: f64,
    /// Wheel inertia about a diameter I_m.
    pub i_m: f64,
    /// Radius of the disc around the axle midpoint that holds the whole robot (m): the body
    /// that obstacle clearances and robot-robot distances are measured from. Not in the paper;
    /// 0.15 m holds the wheels at ±b = ±0.1 m with their width and P at d = 0.05 m ahead.
    pub footprint: f64,
}

impl RobotParams {
    /// The paper's values (section III.A).
    pub const PAPER: Self = Self {
        r: 0.025,
        b: 0.1,
        d: 0.05,
        m_c: 3.0,
        m_w: 0.01,
        i_c: 1.5625,
        i_w: 0.0005,
        i_m: 0.00025,
        footprint: 0.15,
    };

    /// m = m_c + 2 m_w
    pub fn mass(&self) -> f64 {
        self.m_c + 2.0 * self.m_w
    }

    /// I = I_c + m_c d² + 2 m_w b² + 2 I_m
    pub fn inertia(&self) -> f64 {
        self.i_c + self.m_c * self.d * self.d + 2.0 * self.m_w * self.b * self.b + 2.0 * self.i_m
    }

    /// eq 1: M̄, the mass matrix in wheel coordinates.
    pub fn mass_matrix(&self) -> Matrix2<f64> {
        let m = self.mass();
        let i = self.inertia();
        let k = self.r * self.r / (4.0 * self.b * self.b);
        let diag = self.i_w + k * (m * self.b * self.b + i);
        let off = k * (m * self.b * self.b - i);
        Matrix2::new(diag, off, off, diag)
    }

    /// c = r² m_c d / (2b), the Coriolis coefficient of V̄.
    pub fn coriolis_coefficient(&self) -> f64 {
        self.r * self.r * self.m_c * self.d / (2.0 * self.b)
    }

    /// eq 1: V̄ = [[0, c θ̇], [−c θ̇, 0]].
    pub fn coriolis(&self, theta_dot: f64) -> Matrix2<f64> {
        let ct = self.coriolis_coefficient() * theta_dot;
        Matrix2::new(0.0, ct, -ct, 0.0)
    }

    /// Body velocities from wheel speeds: v = r(ω_R + ω_L)/2, ω = r(ω_R − ω_L)/(2b).
    pub fn body_velocity(&self, eta: Vector2<f64>) -> (f64, f64) {
        (
            self.r * (eta.x + eta.y) / 2.0,
            self.r * (eta.x - eta.y) / (2.0 * self.b),
        )
    }

    /// Wheel speeds from body velocities: η = ((v + bω)/r, (v − bω)/r).
    pub fn wheel_speeds(&self, v: f64, omega: f64) -> Vector2<f64> {
        Vector2::new((v + self.b * omega) / self.r, (v - self.b * omega) / self.r)
    }

    /// Kinetic energy ½ ηᵀ M̄ η (the Lagrangian the model is derived from).
    pub fn kinetic_energy(&self, eta: Vector2<f64>) -> f64 {
        0.5 * eta.dot(&(self.mass_matrix() * eta))
    }
}

impl Default for RobotParams {
    fn default() -> Self {
        Self::PAPER
    }
}

/// Planar pose of the axle midpoint.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose {
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }

    /// The controlled point P = (x + d cos θ, y + d sin θ).
    pub fn point_p(&self, d: f64) -> Vector2<f64> {
        Vector2::new(self.x + d * self.theta.cos(), self.y + d * self.theta.sin())
    }

    /// The pose whose point P is `p` with heading `theta`.
    pub fn from_point_p(p: Vector2<f64>, theta: f64, d: f64) -> Self {
        Self {
            x: p.x - d * theta.cos(),
            y: p.y - d * theta.sin(),
            theta,
        }
    }
}

/// Velocity of P for body velocities (v, ω): v(cos θ, sin θ) + dω(−sin θ, cos θ).
pub fn point_p_velocity(theta: f64, d: f64, v: f64, omega: f64) -> Vector2<f64> {
    let (s, c) = theta.sin_cos();
    Vector2::new(v * c - d * omega * s, v * s + d * omega * c)
}

/// Everything that evolves in the plant: pose q and wheel speeds η = (ω_R, ω_L).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BodyState {
    pub pose: Pose,
    pub eta: Vector2<f64>,
}

/// Fixed-step RK4 integrator of eq 1 with wheel-speed clamping, shared by the world (for the
/// physical robots) and by each virtual robot (for itself).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    params: RobotParams,
    mass_inverse: Matrix2<f64>,
    /// RK4 steps per tick.
    substeps: u32,
    /// |ω_R|, |ω_L| never exceed this (rad/s): the motor's limit.
    wheel_limit: f64,
}

impl Plant {
    /// `substeps` ≥ 1 and a positive-definite M̄ are checked by the scenario loader.
    pub fn new(params: RobotParams, substeps: u32, wheel_limit: f64) -> Self {
        let mass_inverse = params
            .mass_matrix()
            .try_inverse()
            .unwrap_or_else(Matrix2::zeros);
        Self {
            params,
            mass_inverse,
            substeps: substeps.max(1),
            wheel_limit,
        }
    }

    pub fn params(&self) -> &RobotParams {
        &self.params
    }

    pub fn wheel_limit(&self) -> f64 {
        self.wheel_limit
    }

    /// eq 1 solved for η̇ plus the kinematics: d/dt (x, y, θ, ω_R, ω_L).
    fn derivative(&self, s: &[f64; 5], tau: Vector2<f64>, tau_d: Vector2<f64>) -> [f64; 5] {
        let eta = Vector2::new(s[3], s[4]);
        let (v, omega) = self.params.body_velocity(eta);
        // eq 1: M̄ η̇ + V̄ η = B̄ τ + τ_d with B̄ = I
        let eta_dot = self.mass_inverse * (tau + tau_d - self.params.coriolis(omega) * eta);
        let (sin, cos) = s[2].sin_cos();
        [v * cos, v * sin, omega, eta_dot.x, eta_dot.y]
    }

    /// Integrates `state` over [t0, t0 + dt] with the torque τ held (zero-order hold) and the
    /// disturbance τ_d(t), clamping the wheel speeds after every sub-step as a motor would.
    pub fn advance(
        &self,
        state: &mut BodyState,
        tau: Vector2<f64>,
        t0: f64,
        dt: f64,
        tau_d: impl Fn(f64) -> Vector2<f64>,
    ) {
        let h = dt / f64::from(self.substeps);
        let mut s = [
            state.pose.x,
            state.pose.y,
            state.pose.theta,
            state.eta.x,
            state.eta.y,
        ];
        for i in 0..self.substeps {
            let t = t0 + f64::from(i) * h;
            let d_mid = tau_d(t + 0.5 * h);
            let k1 = self.derivative(&s, tau, tau_d(t));
            let k2 = self.derivative(&add(&s, &k1, 0.5 * h), tau, d_mid);
            let k3 = self.derivative(&add(&s, &k2, 0.5 * h), tau, d_mid);
            let k4 = self.derivative(&add(&s, &k3, h), tau, tau_d(t + h));
            for j in 0..5 {
                s[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
            s[3] = s[3].clamp(-self.wheel_limit, self.wheel_limit);
            s[4] = s[4].clamp(-self.wheel_limit, self.wheel_limit);
        }
        state.pose = Pose {
            x: s[0],
            y: s[1],
            theta: s[2],
        };
        state.eta = Vector2::new(s[3], s[4]);
    }
}

fn add(s: &[f64; 5], k: &[f64; 5], h: f64) -> [f64; 5] {
    let mut out = *s;
    for j in 0..5 {
        out[j] += h * k[j];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mass_matrix_and_coriolis_match_design_card() {
        let p = RobotParams::PAPER;
        let m = p.mass_matrix();
        assert!((m[(0, 0)] - 0.025514).abs() < 5e-7, "M11 = {}", m[(0, 0)]);
        assert!((m[(0, 1)] + 0.024070).abs() < 5e-7, "M12 = {}", m[(0, 1)]);
        assert_eq!(m[(0, 0)], m[(1, 1)]);
        assert_eq!(m[(0, 1)], m[(1, 0)]);
        assert!((p.coriolis_coefficient() - 4.6875e-4).abs() < 1e-15);
        // worked by hand: I = 1.5625 + 3·0.0025 + 2·0.01·0.01 + 2·0.00025 = 1.5707
        #[allow(clippy::approx_constant)] // the sum happens to be close to π/2
        let expected = 1.5707;
        assert!((p.inertia() - expected).abs() < 1e-12);
    }

    #[test]
    fn wheel_speeds_invert_body_velocity() {
        let p = RobotParams::PAPER;
        let eta = p.wheel_speeds(0.3, -0.7);
        let (v, w) = p.body_velocity(eta);
        assert!((v - 0.3).abs() < 1e-15 && (w + 0.7).abs() < 1e-15);
        // by hand: ((0.3 − 0.07)/0.025, (0.3 + 0.07)/0.025) = (9.2, 14.8)
        assert!((eta.x - 9.2).abs() < 1e-12 && (eta.y - 14.8).abs() < 1e-12);
    }

    #[test]
    fn zero_torque_conserves_kinetic_energy() {
        let p = RobotParams::PAPER;
        let plant = Plant::new(p, 4, 1e9);
        let mut s = BodyState {
            pose: Pose::default(),
            eta: Vector2::new(20.0, -5.0),
        };
        let e0 = p.kinetic_energy(s.eta);
        for k in 0..10_000 {
            plant.advance(&mut s, Vector2::zeros(), k as f64 * 0.01, 0.01, |_| {
                Vector2::zeros()
            });
        }
        let e1 = p.kinetic_energy(s.eta);
        assert!(
            ((e1 - e0) / e0).abs() < 1e-9,
            "energy drifted from {e0} to {e1}"
        );
        // the robot did move: the gyroscopic term rotates η, it does not damp it
        assert!(s.pose.position().norm() > 0.1);
    }

    #[test]
    fn wheel_speeds_never_exceed_the_limit() {
        let plant = Plant::new(RobotParams::PAPER, 4, 35.0);
        let mut s = BodyState::default();
        for k in 0..200 {
            plant.advance(
                &mut s,
                Vector2::new(1.0, -1.0),
                k as f64 * 0.01,
                0.01,
                |_| Vector2::zeros(),
            );
            assert!(s.eta.x.abs() <= 35.0 && s.eta.y.abs() <= 35.0);
        }
        assert_eq!(s.eta.x, 35.0);
    }

    #[test]
    fn point_p_round_trips() {
        let pose = Pose {
            x: 1.0,
            y: -2.0,
            theta: 0.7,
        };
        let back = Pose::from_point_p(pose.point_p(0.05), 0.7, 0.05);
        assert!((back.x - pose.x).abs() < 1e-15 && (back.y - pose.y).abs() < 1e-15);
    }
}
