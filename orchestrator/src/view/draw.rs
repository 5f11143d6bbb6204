//! One tick of a run drawn on Foxglove's schemas: a frame per robot ([`FrameTransforms`]), the
//! scene of bodies, headings, slots, sensor ranges, detours and obstacles ([`SceneUpdate`]),
//! each robot's errors ([`RobotErrors`]) and, every few ticks, the paths so far. Pure: the same
//! ticks give the same messages, live or recorded.

use super::errors::RobotErrors;
use super::seen::{pose_of, Kind, Robot, Seen};
use super::track::Track;
use formation_maths::control::sbc::{self, Separation};
use formation_maths::model::Pose as BodyPose;
use formation_tasks::participants::team::slot;
use formation_tasks::record::tracking_errors;
use formation_tasks::scenario::Scenario;
use foxglove::messages::{
    line_primitive, ArrowPrimitive, Color, CylinderPrimitive, FrameTransform, FrameTransforms,
    LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive,
    TextPrimitive, Timestamp, Vector3,
};

/// The parent frame of every robot's.
pub const WORLD: &str = "world";
/// Height of a robot's drawn body (m).
const BODY_HEIGHT: f64 = 0.08;

/// The simulated time of tick `k`, in nanoseconds from 0: every message's log time and stamp.
pub fn sim_ns(k: u64, dt: f64) -> u64 {
    (k as f64 * dt * 1e9).round() as u64
}

/// A stamp of `ns` nanoseconds.
pub fn stamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// The rotation by `theta` about z.
pub fn heading(theta: f64) -> Quaternion {
    let (s, c) = (theta / 2.0).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

fn at(x: f64, y: f64, z: f64, theta: f64) -> Pose {
    Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: Some(heading(theta)),
    }
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

impl Kind {
    fn color(self, alpha: f64) -> Option<Color> {
        match self {
            Kind::Leader => rgba(0.86, 0.24, 0.2, alpha),
            Kind::Virtual => rgba(0.25, 0.72, 0.35, alpha * 0.45),
            Kind::Follower => rgba(0.2, 0.45, 0.9, alpha),
        }
    }
}

/// What a scene is drawn with: the scenario's robots, slots and obstacles.
#[derive(Debug, Clone)]
pub struct Drawing {
    pub dt: f64,
    d: f64,
    footprint: f64,
    sensor_range: f64,
    /// (x, y, radius)
    obstacles: Vec<(f64, f64, f64)>,
    /// Follower i's slot behind the leader.
    slots: Vec<Separation>,
}

impl Drawing {
    pub fn new(s: &Scenario) -> Self {
        Self {
            dt: s.dt,
            d: s.robot.d,
            footprint: s.robot.footprint,
            sensor_range: s.sensor_range,
            obstacles: s.obstacles.iter().map(|o| (o.x, o.y, o.radius)).collect(),
            slots: (0..s.followers.len()).map(|i| slot(s, i)).collect(),
        }
    }

    /// A frame per robot, its translation the axle midpoint of trajectory.csv.
    pub fn transforms(&self, seen: &Seen) -> FrameTransforms {
        let timestamp = Some(stamp(sim_ns(seen.tick, self.dt)));
        FrameTransforms {
            transforms: seen
                .robots
                .iter()
                .map(|r| FrameTransform {
                    timestamp,
                    parent_frame_id: WORLD.into(),
                    child_frame_id: r.state.robot.name(),
                    translation: Some(Vector3 {
                        x: r.state.x,
                        y: r.state.y,
                        z: 0.0,
                    }),
                    rotation: Some(heading(r.state.theta)),
                })
                .collect(),
        }
    }

    /// Each robot's errors, named as in summary.json.
    pub fn errors(&self, seen: &Seen) -> Vec<RobotErrors> {
        let leader = seen.leader();
        seen.robots
            .iter()
            .map(|r| {
                let [ex, ey, ewr, ewl] = tracking_errors(&r.diag, r.state.omega_r, r.state.omega_l);
                let slot = match (r.kind, leader) {
                    (Kind::Leader, _) | (_, None) => None,
                    (_, Some(leader)) => {
                        // RV1 … then RF1 …: each has the slot of its index
                        let i = (r.state.robot.index as usize).saturating_sub(1);
                        self.slots
                            .get(i)
                            .map(|s| sbc::slot_error(&leader, &pose_of(&r.state), *s, self.d))
                    }
                };
                RobotErrors::new(
                    seen.tick,
                    seen.tick as f64 * self.dt,
                    r,
                    [ex, ey, ewr, ewl],
                    slot,
                )
            })
            .collect()
    }

    /// The scene of one tick: every robot's body, heading, name and point P, the followers'
    /// slots (with the line from P to the slot), sensor ranges and detours, and the
    /// obstacles. Every entity is in the world frame and replaced at each tick.
    pub fn scene(&self, seen: &Seen) -> SceneUpdate {
        let timestamp = Some(stamp(sim_ns(seen.tick, self.dt)));
        let leader = seen.leader();
        let mut entities: Vec<SceneEntity> = seen
            .robots
            .iter()
            .map(|r| {
                let mut e = self.body(r);
                if r.kind == Kind::Follower {
                    self.follower_extras(r, leader, &mut e);
                }
                e.timestamp = timestamp;
                e
            })
            .collect();
        entities.push(SceneEntity {
            timestamp,
            frame_id: WORLD.into(),
            id: "obstacles".into(),
            cylinders: self
                .obstacles
                .iter()
                .map(|&(x, y, r)| CylinderPrimitive {
                    pose: Some(at(x, y, 0.15, 0.0)),
                    size: Some(Vector3 {
                        x: 2.0 * r,
                        y: 2.0 * r,
                        z: 0.3,
                    }),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: rgba(0.45, 0.45, 0.48, 0.85),
                })
                .collect(),
            ..Default::default()
        });
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    /// A robot's body (its footprint), heading arrow, name and point P.
    fn body(&self, r: &Robot) -> SceneEntity {
        let s = &r.state;
        let name = s.robot.name();
        let p = pose_of(s).point_p(self.d);
        SceneEntity {
            frame_id: WORLD.into(),
            id: format!("robot/{name}"),
            metadata: vec![foxglove::messages::KeyValuePair {
                key: "kind".into(),
                value: format!("{:?}", r.kind).to_lowercase(),
            }],
            cylinders: vec![CylinderPrimitive {
                pose: Some(at(s.x, s.y, BODY_HEIGHT / 2.0, s.theta)),
                size: Some(Vector3 {
                    x: 2.0 * self.footprint,
                    y: 2.0 * self.footprint,
                    z: BODY_HEIGHT,
                }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: r.kind.color(0.9),
            }],
            arrows: vec![ArrowPrimitive {
                pose: Some(at(s.x, s.y, BODY_HEIGHT + 0.01, s.theta)),
                shaft_length: self.footprint,
                shaft_diameter: self.footprint * 0.15,
                head_length: self.footprint * 0.4,
                head_diameter: self.footprint * 0.35,
                color: rgba(1.0, 1.0, 1.0, 0.9),
            }],
            spheres: vec![sphere(p.x, p.y, self.footprint * 0.25, r.kind.color(1.0))],
            texts: vec![TextPrimitive {
                pose: Some(at(s.x, s.y, BODY_HEIGHT + 0.25, 0.0)),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: rgba(1.0, 1.0, 1.0, 1.0),
                text: name,
            }],
            ..Default::default()
        }
    }

    /// A follower's slot (and the line from its P to it), its sensor's reach around P and, while
    /// it avoids an obstacle, its detour: the arrow from its virtual robot's P to P_V + H.
    fn follower_extras(&self, r: &Robot, leader: Option<BodyPose>, e: &mut SceneEntity) {
        let s = &r.state;
        let p = pose_of(s).point_p(self.d);
        let i = (s.robot.index as usize).saturating_sub(1);
        if let (Some(leader), Some(target)) = (leader, self.slots.get(i)) {
            let q = sbc::slot_point(&leader, *target);
            e.spheres.push(sphere(
                q.x,
                q.y,
                self.footprint * 0.3,
                rgba(0.95, 0.8, 0.2, 0.9),
            ));
            e.lines.push(line(
                line_primitive::Type::LineStrip,
                vec![point(p.x, p.y), point(q.x, q.y)],
                rgba(0.95, 0.8, 0.2, 0.9),
            ));
        }
        // the range sensor's reach around P, a faint disc
        e.cylinders.push(CylinderPrimitive {
            pose: Some(at(p.x, p.y, 0.002, 0.0)),
            size: Some(Vector3 {
                x: 2.0 * self.sensor_range,
                y: 2.0 * self.sensor_range,
                z: 0.004,
            }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: rgba(0.3, 0.85, 0.95, 0.12),
        });
        let d = &r.diag;
        if d.offset_x != 0.0 || d.offset_y != 0.0 {
            let (from_x, from_y) = (d.ref_x - d.offset_x, d.ref_y - d.offset_y);
            let length = d.offset_x.hypot(d.offset_y);
            e.arrows.push(ArrowPrimitive {
                pose: Some(at(from_x, from_y, 0.02, d.offset_y.atan2(d.offset_x))),
                shaft_length: length * 0.8,
                shaft_diameter: 0.02,
                head_length: length * 0.2,
                head_diameter: 0.06,
                color: rgba(1.0, 0.55, 0.1, 0.95),
            });
        }
    }

    /// Every robot's path so far, as `track` keeps them, ending where each is at `seen`.
    pub fn paths(&self, track: &Track, seen: &Seen) -> SceneUpdate {
        let timestamp = Some(stamp(sim_ns(seen.tick, self.dt)));
        SceneUpdate {
            deletions: Vec::new(),
            entities: seen
                .robots
                .iter()
                .zip(track.paths())
                .map(|(r, path)| {
                    let mut points: Vec<Point3> = path.iter().map(|&(x, y)| point(x, y)).collect();
                    points.push(point(r.state.x, r.state.y));
                    SceneEntity {
                        timestamp,
                        frame_id: WORLD.into(),
                        id: format!("path/{}", r.state.robot.name()),
                        lines: vec![line(
                            line_primitive::Type::LineStrip,
                            points,
                            r.kind.color(0.8),
                        )],
                        ..Default::default()
                    }
                })
                .collect(),
        }
    }
}

fn point(x: f64, y: f64) -> Point3 {
    Point3 { x, y, z: 0.01 }
}

fn sphere(x: f64, y: f64, radius: f64, color: Option<Color>) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(at(x, y, BODY_HEIGHT, 0.0)),
        size: Some(Vector3 {
            x: 2.0 * radius,
            y: 2.0 * radius,
            z: 2.0 * radius,
        }),
        color,
    }
}

fn line(kind: line_primitive::Type, points: Vec<Point3>, color: Option<Color>) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: Some(at(0.0, 0.0, 0.0, 0.0)),
        thickness: 2.0,
        scale_invariant: true,
        points,
        color,
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heading_is_a_rotation_about_z_by_theta() {
        let q = heading(std::f64::consts::FRAC_PI_2);
        // (0, 0, sin 45°, cos 45°)
        assert!((q.z - 0.5f64.sqrt()).abs() < 1e-15 && (q.w - 0.5f64.sqrt()).abs() < 1e-15);
        assert_eq!((q.x, q.y), (0.0, 0.0));
        let q = heading(0.0);
        assert_eq!((q.z, q.w), (0.0, 1.0));
    }

    #[test]
    fn simulated_time_starts_at_zero_and_steps_by_dt() {
        assert_eq!(sim_ns(0, 0.01), 0);
        assert_eq!(sim_ns(1, 0.01), 10_000_000);
        assert_eq!(sim_ns(12_599, 0.01), 125_990_000_000);
        let t = stamp(sim_ns(250, 0.01));
        assert_eq!((t.sec(), t.nsec()), (2, 500_000_000));
    }
}
