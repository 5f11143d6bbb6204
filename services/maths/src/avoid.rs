//! Obstacle avoidance for a follower: eq 13 (bearing of the robot from the obstacle), the
//! semicircle planner (eq 14), the half-square planner and the tangent planner (beyond the
//! paper), each giving the smooth offset (x_H, y_H) with continuous (ẋ_H, ẏ_H) that eq 12 adds
//! to the virtual robot's point. `docs/avoidance.md` defines the planners completely.
//!
//! The tangent planner ([`tangent`]) has no manoeuvre: every tick it lifts the virtual robot's
//! point sideways just enough to clear each obstacle in the scan. The paper's two plan a
//! manoeuvre, a path W(t) around the obstacle plus a blend weight σ(t):
//! the follower's reference is R = P_V + σ (W − P_V), so H = σ (W − P_V). σ rises from 0 to 1
//! (minimum-jerk) while W leaves the start, stays 1 along the path and falls back to 0 after
//! it, handing the follower back to its virtual robot. W itself moves with minimum-jerk timing,
//! so H is C² and the wheel loop sees no step in η̇_r.

mod tangent;

pub use tangent::lift_start;

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};

/// One obstacle the follower's range sensor sees: from its point P, the obstacle's centre at
/// `range` (m) in world direction `bearing` (rad), and its `radius` (m); `obstacle` is its index
/// in the scenario, which the planners remember it by.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sighting {
    pub obstacle: u32,
    pub range: f64,
    pub bearing: f64,
    pub radius: f64,
}

/// Which planner a follower uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlannerKind {
    /// No avoidance: the follower stays on its virtual robot.
    None,
    /// eq 14: an arc around the obstacle.
    Semicircle,
    /// Three sides of a square around the obstacle.
    Halfsquare,
    /// Beyond the paper: the virtual robot's point lifted sideways onto the shortest smooth
    /// detour that keeps `planner.margin` between the body and each obstacle.
    Tangent,
}

/// The side a follower passes an obstacle on. RF1 takes the + sign of eq 14 (right), RF2 the −.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Right,
    Left,
}

impl Side {
    /// The sign of θ_stl in eq 14: + turns the arc counter-clockwise around the obstacle,
    /// which, approaching it head-on, passes it on the robot's right.
    pub fn sign(self) -> f64 {
        match self {
            Side::Right => 1.0,
            Side::Left => -1.0,
        }
    }

    fn other(self) -> Side {
        match self {
            Side::Right => Side::Left,
            Side::Left => Side::Right,
        }
    }

    /// Unit vector to this side of heading h.
    fn normal(self, heading: f64) -> Vector2<f64> {
        let a = heading - self.sign() * FRAC_PI_2;
        Vector2::new(a.cos(), a.sin())
    }
}

/// How avoidance manoeuvres are timed (`[planner]` of a scenario; docs/avoidance.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerTiming {
    /// Blend-in time of σ (s).
    pub blend_in: f64,
    /// Blend-out time of σ after the path (s).
    pub blend_out: f64,
    /// Speed assumed for the virtual robot when it is slower than this (m/s).
    pub min_speed: f64,
    /// Extra clearance the half square keeps when it decides to cross in front; the clearance
    /// the tangent planner keeps between the robot's body and an obstacle (m).
    pub margin: f64,
    /// Time constant of the low-pass filter on the virtual robot's turn rate (s).
    pub turn_filter: f64,
}

impl Default for PlannerTiming {
    fn default() -> Self {
        Self {
            blend_in: 1.0,
            blend_out: 2.0,
            min_speed: 0.05,
            margin: 0.1,
            turn_filter: 1.0,
        }
    }
}

/// The least `planner.margin` (m) a scenario with the tangent planner may set.
pub const MIN_TANGENT_MARGIN: f64 = 0.1;

/// Fixed settings of one follower's planner.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlannerConfig {
    pub kind: PlannerKind,
    pub side: Side,
    pub timing: PlannerTiming,
    /// Tick period (s).
    pub dt: f64,
    /// The robot's footprint radius (m, `[robot] footprint`).
    pub footprint: f64,
}

/// The path of a manoeuvre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Path {
    /// W = c + r (cos a, sin a), a from `start` through `sweep` (signed).
    Arc {
        center: Vector2<f64>,
        radius: f64,
        start: f64,
        sweep: f64,
    },
    /// Three straight sides through four corners, each with its own duration.
    Sides {
        corners: [Vector2<f64>; 4],
        durations: [f64; 3],
    },
}

/// An avoidance manoeuvre under way.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Maneuver {
    /// Index of the obstacle being avoided.
    pub obstacle: u32,
    /// Time it started (s).
    pub t0: f64,
    /// Time W takes to traverse the path (s).
    pub duration: f64,
    pub path: Path,
}

/// Everything a planner needs to resume.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PlannerState {
    pub maneuver: Option<Maneuver>,
    /// Obstacles already avoided (semicircle, half square) or whose side is decided (tangent),
    /// and still in sensor range: they do not trigger again until they have left the range.
    pub passed: Vec<u32>,
    /// Tangent planner: the obstacles of `passed` it passes on the side opposite its own.
    #[serde(default)]
    pub other_side: Vec<u32>,
    /// How many manoeuvres this planner has started.
    pub count: u32,
    /// The virtual robot's turn rate, low-pass filtered: a disturbed leader makes the raw rate
    /// oscillate, and the arc's end is predicted from it.
    pub turn_rate: Option<f64>,
}

/// What the planner feeds eq 12.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Offset {
    /// (x_H, y_H)
    pub h: Vector2<f64>,
    /// (ẋ_H, ẏ_H)
    pub h_dot: Vector2<f64>,
}

/// eq 13: θ_ob = atan2(y_F − y_ob, x_F − x_ob), the direction from the obstacle to the robot.
pub fn obstacle_bearing(robot: Vector2<f64>, obstacle: Vector2<f64>) -> f64 {
    (robot.y - obstacle.y).atan2(robot.x - obstacle.x)
}

/// eq 14: the waypoints (x_ob + r_ob cos(θ_ob ± θ_stl), y_ob + r_ob sin(θ_ob ± θ_stl)) for
/// θ_stl = step, 2·step, … up to `sweep`. The paper prints 10°…90° for one quarter; the arc
/// planner continues to the exit direction. Its path passes through every one of them.
pub fn semicircle_waypoints(
    obstacle: Vector2<f64>,
    r_ob: f64,
    theta_ob: f64,
    side: Side,
    sweep: f64,
    step: f64,
) -> Vec<Vector2<f64>> {
    let n = (sweep.abs() / step).floor() as usize;
    (1..=n)
        .map(|i| {
            let a = theta_ob + side.sign() * step * i as f64;
            obstacle + r_ob * Vector2::new(a.cos(), a.sin())
        })
        .collect()
}

/// Minimum-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on [0, 1] and its derivative ds/dτ.
fn min_jerk(tau: f64) -> (f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let t2 = t * t;
    (
        t2 * t * (10.0 - 15.0 * t + 6.0 * t2),
        30.0 * t2 * (1.0 - 2.0 * t + t2),
    )
}

impl Path {
    /// W and Ẇ at `t` seconds into a path that takes `duration`.
    fn at(&self, t: f64, duration: f64) -> (Vector2<f64>, Vector2<f64>) {
        match *self {
            Path::Arc {
                center,
                radius,
                start,
                sweep,
            } => {
                let (s, ds) = min_jerk(t / duration);
                let a = start + sweep * s;
                let (sin, cos) = a.sin_cos();
                let rate = sweep * ds / duration;
                (
                    center + radius * Vector2::new(cos, sin),
                    radius * rate * Vector2::new(-sin, cos),
                )
            }
            Path::Sides { corners, durations } => {
                let mut t0 = 0.0;
                for i in 0..3 {
                    let d = durations[i];
                    if t < t0 + d || i == 2 {
                        let (s, ds) = min_jerk((t - t0) / d);
                        let seg = corners[i + 1] - corners[i];
                        return (corners[i] + seg * s, seg * (ds / d));
                    }
                    t0 += d;
                }
                (corners[3], Vector2::zeros())
            }
        }
    }
}

/// Where a point moving at `speed` along `heading`, turning at `turn_rate`, is after `t`.
fn predict(p: Vector2<f64>, heading: f64, speed: f64, turn_rate: f64, t: f64) -> Vector2<f64> {
    let turn = turn_rate * t;
    // chord of the arc: length v·t·sinc(turn/2), direction heading + turn/2
    let half = 0.5 * turn;
    let sinc = if half.abs() < 1e-9 {
        1.0
    } else {
        half.sin() / half
    };
    let chord = speed * t * sinc;
    let a = heading + half;
    p + chord * Vector2::new(a.cos(), a.sin())
}

/// When a point starting on the circle of radius `r0` around `obstacle` and moving as
/// [`predict`] says leaves that circle again; `None` if it never enters it (it passes clear).
fn circle_exit_time(
    start: Vector2<f64>,
    heading: f64,
    speed: f64,
    turn_rate: f64,
    obstacle: Vector2<f64>,
    r0: f64,
) -> Option<f64> {
    let step = r0 / (speed * 200.0);
    let mut entered = false;
    for i in 1..=1600 {
        let t = step * f64::from(i);
        let dist = (predict(start, heading, speed, turn_rate, t) - obstacle).norm();
        if dist < 0.99 * r0 {
            entered = true;
        } else if entered && dist >= r0 {
            return Some(t);
        }
    }
    None
}

/// Plans a manoeuvre around the obstacle at `obstacle` (radius `radius`) seen from the
/// follower at `p_follower`, starting from the current reference point `start` moving at
/// `start_velocity`.
#[allow(clippy::too_many_arguments)]
fn plan(
    config: &PlannerConfig,
    obstacle: Vector2<f64>,
    radius: f64,
    p_follower: Vector2<f64>,
    start: Vector2<f64>,
    start_velocity: Vector2<f64>,
    turn_rate: f64,
) -> Option<(Path, f64)> {
    let speed = start_velocity.norm().max(config.timing.min_speed);
    let heading = if start_velocity.norm() > 0.0 {
        start_velocity.y.atan2(start_velocity.x)
    } else {
        obstacle_bearing(obstacle, p_follower)
    };
    let r0 = (start - obstacle).norm();
    match config.kind {
        PlannerKind::None | PlannerKind::Tangent => None,
        PlannerKind::Semicircle => {
            // eq 13
            let theta_ob = obstacle_bearing(p_follower, obstacle);
            let sign = config.side.sign();
            // the arc runs from θ_ob around the side of eq 14's sign to where the virtual
            // robot's path leaves the circle of radius r0, and takes as long as the virtual
            // robot needs to get there, so the follower rejoins it at that point
            let exit_time = circle_exit_time(start, heading, speed, turn_rate, obstacle, r0)?;
            let exit = obstacle_bearing(
                predict(start, heading, speed, turn_rate, exit_time),
                obstacle,
            );
            let sweep = (sign * (exit - theta_ob))
                .rem_euclid(TAU)
                .clamp(FRAC_PI_4, 1.5 * PI);
            Some((
                Path::Arc {
                    center: obstacle,
                    radius: r0,
                    start: theta_ob,
                    sweep: sign * sweep,
                },
                exit_time.max(2.0 * config.timing.blend_in),
            ))
        }
        PlannerKind::Halfsquare => {
            let f = Vector2::new(heading.cos(), heading.sin());
            let rel = start - obstacle;
            let u0 = rel.dot(&f);
            // keep the follower's side unless the obstacle is on that side and too close
            // ahead to cross in front of it
            let mut side = config.side;
            if rel.dot(&side.normal(heading)) < 0.0 && u0.abs() < radius + config.timing.margin {
                side = side.other();
            }
            let n = side.normal(heading);
            let w0 = rel.dot(&n);
            let a = r0;
            let corners = [
                start,
                obstacle + u0 * f + a * n,
                obstacle + a * f + a * n,
                obstacle + a * f + w0 * n,
            ];
            let lengths = [
                (corners[1] - corners[0]).norm(),
                (corners[2] - corners[1]).norm(),
                (corners[3] - corners[2]).norm(),
            ];
            let total: f64 = lengths.iter().sum();
            // four half-sides are covered in the time the virtual robot needs for two
            let duration = (total / (2.0 * speed)).max(2.0 * config.timing.blend_in);
            let min_side = 0.05 * duration;
            let durations = lengths.map(|l| (duration * l / total).max(min_side));
            let duration = durations.iter().sum();
            Some((Path::Sides { corners, durations }, duration))
        }
    }
}

/// One planner tick at time `t`: `p_follower` is the follower's point P, `p_virtual` and
/// `v_virtual` its virtual robot's point and velocity, `turn_rate` the virtual robot's yaw
/// rate, `scan` the obstacles in sensor range.
#[allow(clippy::too_many_arguments)]
pub fn step(
    config: &PlannerConfig,
    state: &mut PlannerState,
    t: f64,
    p_follower: Vector2<f64>,
    p_virtual: Vector2<f64>,
    v_virtual: Vector2<f64>,
    turn_rate: f64,
    scan: &[Sighting],
) -> Offset {
    let zero = Offset {
        h: Vector2::zeros(),
        h_dot: Vector2::zeros(),
    };
    if config.kind == PlannerKind::None {
        return zero;
    }
    if config.kind == PlannerKind::Tangent {
        return tangent::step(
            config, state, p_follower, p_virtual, v_virtual, turn_rate, scan,
        );
    }
    let alpha = (config.dt / config.timing.turn_filter).min(1.0);
    let turn_rate = match state.turn_rate {
        Some(w) => w + alpha * (turn_rate - w),
        None => turn_rate,
    };
    state.turn_rate = Some(turn_rate);
    state
        .passed
        .retain(|id| scan.iter().any(|hit| hit.obstacle == *id));
    if let Some(m) = state.maneuver {
        if t - m.t0 >= m.duration + config.timing.blend_out {
            state.maneuver = None;
            if scan.iter().any(|hit| hit.obstacle == m.obstacle) {
                state.passed.push(m.obstacle);
            }
        }
    }
    if state.maneuver.is_none() {
        let nearest = scan
            .iter()
            .filter(|hit| !state.passed.contains(&hit.obstacle))
            .min_by(|a, b| (a.range - a.radius).total_cmp(&(b.range - b.radius)));
        if let Some(hit) = nearest {
            let obstacle =
                p_follower + hit.range * Vector2::new(hit.bearing.cos(), hit.bearing.sin());
            if let Some((path, duration)) = plan(
                config, obstacle, hit.radius, p_follower, p_virtual, v_virtual, turn_rate,
            ) {
                state.maneuver = Some(Maneuver {
                    obstacle: hit.obstacle,
                    t0: t,
                    duration,
                    path,
                });
                state.count += 1;
            }
        }
    }
    let Some(m) = state.maneuver else {
        return zero;
    };
    let tr = t - m.t0;
    let (w, w_dot) = m.path.at(tr, m.duration);
    let (sigma, sigma_dot) = if tr < config.timing.blend_in {
        let (s, ds) = min_jerk(tr / config.timing.blend_in);
        (s, ds / config.timing.blend_in)
    } else if tr < m.duration {
        (1.0, 0.0)
    } else {
        let (s, ds) = min_jerk((tr - m.duration) / config.timing.blend_out);
        (1.0 - s, -ds / config.timing.blend_out)
    };
    // H = σ (W − P_V), Ḣ = σ̇ (W − P_V) + σ (Ẇ − Ṗ_V)
    Offset {
        h: sigma * (w - p_virtual),
        h_dot: sigma_dot * (w - p_virtual) + sigma * (w_dot - v_virtual),
    }
}

/// Distance of a point from the nearest obstacle edge (negative inside an obstacle).
pub fn clearance(p: Vector2<f64>, obstacles: &[(Vector2<f64>, f64)]) -> Option<f64> {
    obstacles
        .iter()
        .map(|(c, r)| (p - c).norm() - r)
        .min_by(f64::total_cmp)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(kind: PlannerKind, side: Side) -> PlannerConfig {
        PlannerConfig {
            kind,
            side,
            timing: PlannerTiming::default(),
            dt: 0.01,
            footprint: crate::model::RobotParams::PAPER.footprint,
        }
    }

    fn hit(p: Vector2<f64>, o: Vector2<f64>, radius: f64) -> Sighting {
        let rel = o - p;
        Sighting {
            obstacle: 0,
            range: rel.norm(),
            bearing: rel.y.atan2(rel.x),
            radius,
        }
    }

    #[test]
    fn eq13_points_from_obstacle_to_robot() {
        let th = obstacle_bearing(Vector2::new(0.0, 1.0), Vector2::zeros());
        assert!((th - FRAC_PI_2).abs() < 1e-15);
    }

    #[test]
    fn eq14_waypoints_first_quarter() {
        let w = semicircle_waypoints(
            Vector2::zeros(),
            1.0,
            PI,
            Side::Right,
            FRAC_PI_2,
            10f64.to_radians(),
        );
        assert_eq!(w.len(), 9);
        // θ_stl = 90° on the + side from θ_ob = 180° is 270°: straight down, the right of a
        // robot approaching along +x
        assert!((w[8] - Vector2::new(0.0, -1.0)).norm() < 1e-12);
    }

    /// A virtual robot drives straight through an obstacle; each planner takes the follower
    /// around it on its side, smoothly, and hands it back.
    fn drive_through(kind: PlannerKind, side: Side) -> (f64, f64, f64, Vector2<f64>) {
        let cfg = config(kind, side);
        let mut st = PlannerState::default();
        let o = Vector2::new(5.0, 0.0);
        let radius = 0.15;
        let v = Vector2::new(0.2, 0.0);
        let dt = 0.01;
        let mut min_clear = f64::INFINITY;
        let mut max_jump: f64 = 0.0;
        let mut lateral: f64 = 0.0;
        let mut prev: Option<Offset> = None;
        for k in 0..6000 {
            let t = k as f64 * dt;
            let pv = Vector2::new(0.2 * t, 0.0);
            let r_prev = prev.map(|p| pv + p.h).unwrap_or(pv);
            let scan: Vec<Sighting> = if (r_prev - o).norm() - radius <= 0.8 {
                vec![hit(r_prev, o, radius)]
            } else {
                vec![]
            };
            let off = step(&cfg, &mut st, t, r_prev, pv, v, 0.0, &scan);
            let r = pv + off.h;
            min_clear = min_clear.min((r - o).norm() - radius);
            if r.y.abs() > lateral.abs() {
                lateral = r.y;
            }
            if let Some(p) = prev {
                // velocity continuity: the offset's velocity changes by a bounded amount per tick
                max_jump = max_jump.max((off.h_dot - p.h_dot).norm());
                // and position follows velocity
                let predicted = p.h + 0.5 * dt * (p.h_dot + off.h_dot);
                assert!((predicted - off.h).norm() < 1e-3, "{kind:?} at {t}");
            }
            prev = Some(off);
        }
        assert_eq!(st.count, 1, "one manoeuvre");
        assert!(st.maneuver.is_none());
        (min_clear, max_jump, lateral, prev.unwrap().h)
    }

    /// Drives through an obstacle on both sides and checks the manoeuvre: on its side by at
    /// least `min_lateral`, at least `min_clear` from the obstacle's edge, smooth (Ḣ changes by
    /// at most `max_jump` per tick) and back in the slot at the end.
    fn goes_around_and_returns(kind: PlannerKind, max_jump: f64, min_lateral: f64, min_clear: f64) {
        for side in [Side::Right, Side::Left] {
            let (clear, jump, lateral, h_end) = drive_through(kind, side);
            assert!(
                -side.sign() * lateral > min_lateral,
                "{side:?} passes on its side: {lateral}"
            );
            assert!(clear > min_clear, "clearance {clear}");
            assert!(jump < max_jump, "Ḣ jumped by {jump}");
            assert!(
                h_end.x.abs() < 1e-6 && h_end.y.abs() < 1e-3,
                "back in slot: {h_end:?}"
            );
        }
    }

    #[test]
    fn semicircle_goes_around_on_its_side_and_returns() {
        // a step in velocity would jump by the virtual robot's speed (0.2 m/s) in one tick;
        // 0.01 per tick is a smooth 1 m/s² acceleration
        goes_around_and_returns(PlannerKind::Semicircle, 0.01, 0.8, 0.5);
    }

    #[test]
    fn semicircle_side_decides_the_sense() {
        let cfg = config(PlannerKind::Semicircle, Side::Right);
        let p = Vector2::new(4.05, 0.0);
        let (path, _) = plan(
            &cfg,
            Vector2::new(5.0, 0.0),
            0.15,
            p,
            p,
            Vector2::new(0.2, 0.0),
            0.0,
        )
        .unwrap();
        let Path::Arc { sweep, .. } = path else {
            panic!()
        };
        assert!(
            (sweep - PI).abs() < 1e-12,
            "counter-clockwise half turn, got {sweep}"
        );
        // halfway along the arc the follower is to the right (−y) of the obstacle
        let (w, _) = path.at(0.5, 1.0);
        assert!(w.y < -0.9);
    }

    #[test]
    fn half_square_goes_around_and_returns() {
        // its corners turn faster than the arc: 3 m/s², still far from a 0.2 m/s step
        goes_around_and_returns(PlannerKind::Halfsquare, 0.03, 0.8, 0.5);
    }

    #[test]
    fn tangent_goes_around_at_its_margin_and_returns() {
        // the reference passes footprint + margin (0.25 m) from the edge, no further out than
        // ρ = 0.4 m from the centre beside it
        let (footprint, margin) = (crate::model::RobotParams::PAPER.footprint, 0.1);
        goes_around_and_returns(
            PlannerKind::Tangent,
            0.01,
            0.4 - 1e-9,
            footprint + margin - 1e-9,
        );
        for side in [Side::Right, Side::Left] {
            let (_, _, lateral, _) = drive_through(PlannerKind::Tangent, side);
            assert!(lateral.abs() < 0.4 + 1e-9, "{side:?}: {lateral}");
        }
    }

    #[test]
    fn half_square_switches_side_when_obstacle_is_beside() {
        let cfg = config(PlannerKind::Halfsquare, Side::Right);
        // obstacle 0.9 m to the right of the follower, level with it
        let p = Vector2::new(5.0, 0.9);
        let (path, _) = plan(
            &cfg,
            Vector2::new(5.0, 0.0),
            0.15,
            p,
            p,
            Vector2::new(0.2, 0.0),
            0.0,
        )
        .unwrap();
        let Path::Sides { corners, .. } = path else {
            panic!()
        };
        assert!(
            corners.iter().all(|c| c.y >= 0.9 - 1e-12) && corners[2].x > 5.8,
            "stays left of the obstacle and passes it: {corners:?}"
        );
    }
}
