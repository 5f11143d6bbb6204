//! Reference trajectories (x_r, y_r) for the leader's point P, with their velocities.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// A reference trajectory. The paper gives the circle (with a typo, `docs/design.md` §1) and no formula
/// for the eight; the waypoint kind is for users' own cases.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Reference {
    /// x = c_x + radius·cos(rate·t), y = c_y + radius·sin(rate·t).
    Circle {
        radius: f64,
        /// Angular rate in rad/s (the paper's t/20 is 0.05).
        rate: f64,
        #[serde(default)]
        center: [f64; 2],
    },
    /// x = c_x + ax·sin(wx·t), y = c_y + ay·sin(wy·t); the eight is wy = 2·wx.
    Eight {
        ax: f64,
        ay: f64,
        wx: f64,
        wy: f64,
        #[serde(default)]
        center: [f64; 2],
    },
    /// Straight segments through `points`, at constant `speed`; it stops at the last point.
    Waypoints { points: Vec<[f64; 2]>, speed: f64 },
}

impl Reference {
    /// Position and velocity of the reference point at time t.
    pub fn at(&self, t: f64) -> (Vector2<f64>, Vector2<f64>) {
        match self {
            Reference::Circle {
                radius,
                rate,
                center,
            } => {
                let (s, c) = (rate * t).sin_cos();
                (
                    Vector2::new(center[0] + radius * c, center[1] + radius * s),
                    Vector2::new(-radius * rate * s, radius * rate * c),
                )
            }
            Reference::Eight {
                ax,
                ay,
                wx,
                wy,
                center,
            } => (
                Vector2::new(
                    center[0] + ax * (wx * t).sin(),
                    center[1] + ay * (wy * t).sin(),
                ),
                Vector2::new(ax * wx * (wx * t).cos(), ay * wy * (wy * t).cos()),
            ),
            Reference::Waypoints { points, speed } => waypoint_at(points, *speed, t),
        }
    }
}

fn waypoint_at(points: &[[f64; 2]], speed: f64, t: f64) -> (Vector2<f64>, Vector2<f64>) {
    let pt = |i: usize| Vector2::new(points[i][0], points[i][1]);
    let Some(first) = points.first() else {
        return (Vector2::zeros(), Vector2::zeros());
    };
    let mut left = speed * t.max(0.0);
    for i in 1..points.len() {
        let seg = pt(i) - pt(i - 1);
        let len = seg.norm();
        if len == 0.0 {
            continue;
        }
        if left <= len {
            let dir = seg / len;
            return (pt(i - 1) + dir * left, dir * speed);
        }
        left -= len;
    }
    let last = points.last().unwrap_or(first);
    (Vector2::new(last[0], last[1]), Vector2::zeros())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_starts_on_x_axis_moving_up() {
        let r = Reference::Circle {
            radius: 4.0,
            rate: 0.05,
            center: [0.0, 0.0],
        };
        let (p, v) = r.at(0.0);
        assert_eq!((p.x, p.y, v.x, v.y), (4.0, 0.0, 0.0, 0.2));
    }

    #[test]
    fn velocity_is_the_derivative_of_position() {
        let refs = [
            Reference::Eight {
                ax: 4.0,
                ay: 2.0,
                wx: 0.05,
                wy: 0.1,
                center: [0.0, 0.0],
            },
            Reference::Waypoints {
                points: vec![[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]],
                speed: 0.5,
            },
        ];
        for r in &refs {
            for t in [0.3, 7.1, 11.0, 40.0] {
                let h = 1e-6;
                let num = (r.at(t + h).0 - r.at(t - h).0) / (2.0 * h);
                assert!((num - r.at(t).1).norm() < 1e-6, "{r:?} at {t}");
            }
        }
    }

    #[test]
    fn waypoints_stop_at_the_end() {
        let r = Reference::Waypoints {
            points: vec![[0.0, 0.0], [1.0, 0.0]],
            speed: 1.0,
        };
        let (p, v) = r.at(5.0);
        assert_eq!((p.x, v.x), (1.0, 0.0));
    }
}
