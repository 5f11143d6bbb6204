//! The per-robot figures of `summary.json` (README, "A run folder holds").

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The formation slot of a robot at the end of the run, measured with eqs 5–6.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlotSummary {
    pub l_ref: f64,
    pub phi_ref: f64,
    pub l_final: f64,
    pub phi_final: f64,
}

/// Largest value and root mean square of one error over a set of ticks, with the tick of the
/// largest (none over no tick).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ErrorStats {
    pub max: f64,
    pub max_tick: Option<u64>,
    pub rms: f64,
}

/// How far a robot is from its formation slot over a set of ticks, from positions: the
/// distance of its point P from the slot point behind the leader's pose, and |l − l^r|,
/// |φ − φ^r| with l and φ measured by eqs 5–6.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SlotError {
    pub ticks: u64,
    /// |P − slot point| (m).
    pub distance: ErrorStats,
    /// |l − l^r| (m).
    pub l: ErrorStats,
    /// |φ − φ^r| wrapped to [0, π] (rad).
    pub phi: ErrorStats,
}

/// The slot error over the whole run, split into the ticks on which the planner's offset H is
/// not zero ("avoiding") and the others.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FormationError {
    pub all: SlotError,
    pub avoiding: SlotError,
    pub otherwise: SlotError,
    /// Largest |ω_R|, |ω_L| on the avoiding ticks (rad/s); null without any.
    pub max_abs_wheel_speed_avoiding: Option<f64>,
}

/// Mean squared errors over a part of the run: kinematic e_x, e_y (m²), wheel e_ωR, e_ωL
/// ((rad/s)²).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Mse {
    pub ticks: u64,
    pub ex: f64,
    pub ey: f64,
    pub ewr: f64,
    pub ewl: f64,
}

/// The kinematic error of a follower against its virtual robot's point P_V instead of the
/// planner's detour P_V + H: (e_x − x_H, e_y − y_H).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct VirtualError {
    pub mse_ex: f64,
    pub mse_ey: f64,
    pub max_abs_ex: f64,
    pub max_abs_ey: f64,
}

/// The smallest value of a distance over the run and the tick where it happened.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MinAt {
    pub value: f64,
    pub tick: u64,
}

impl MinAt {
    pub(super) fn keep(slot: &mut Option<MinAt>, value: f64, tick: u64) {
        if slot.is_none_or(|m| value < m.value) {
            *slot = Some(MinAt { value, tick });
        }
    }
}

/// A robot's smallest clearance from the obstacles' edges: from its body (the footprint disc
/// around the axle midpoint, `[robot] footprint`) and from its point P (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Clearance {
    pub body: MinAt,
    /// The obstacle (0-based index into `[[obstacles]]`) nearest the body at `body.tick`.
    pub body_obstacle: usize,
    pub point_p: MinAt,
}

/// The closest another physical robot came to this one: the gap between their bodies (centre
/// distance − two footprints, m), with its tick and the other robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotGap {
    pub body_gap: MinAt,
    pub robot: String,
}

/// The closest two physical robots came: the gap between their bodies (centre distance − two
/// footprints) and the distance between their points P (m), each with the two robots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Closest {
    pub body_gap: MinAt,
    pub body_gap_robots: [String; 2],
    pub point_p: MinAt,
    pub point_p_robots: [String; 2],
}

impl RobotSummary {
    /// The figures a summary table shows of the robot, by name.
    pub(super) fn figures(&self) -> [(&'static str, f64); 15] {
        let (a, b) = (&self.mse_first_second, &self.mse_rest);
        [
            ("mse_ex", self.mse_ex),
            ("mse_ey", self.mse_ey),
            ("mse_ewr", self.mse_ewr),
            ("mse_ewl", self.mse_ewl),
            ("max_abs_ex", self.max_abs_ex),
            ("max_abs_ey", self.max_abs_ey),
            ("max_abs_wheel_speed", self.max_abs_wheel_speed),
            ("mse_first_second.ex", a.ex),
            ("mse_first_second.ey", a.ey),
            ("mse_first_second.ewr", a.ewr),
            ("mse_first_second.ewl", a.ewl),
            ("mse_rest.ex", b.ex),
            ("mse_rest.ey", b.ey),
            ("mse_rest.ewr", b.ewr),
            ("mse_rest.ewl", b.ewl),
        ]
    }
}

/// Per-robot figures of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotSummary {
    /// Mean over all ticks of the squared kinematic error (m²).
    pub mse_ex: f64,
    pub mse_ey: f64,
    /// Mean over all ticks of the squared wheel-speed error η_r − η ((rad/s)²).
    pub mse_ewr: f64,
    pub mse_ewl: f64,
    pub max_abs_ex: f64,
    pub max_abs_ey: f64,
    /// The same means over the first second of the run and over the rest.
    pub mse_first_second: Mse,
    pub mse_rest: Mse,
    /// Largest |ω_R|, |ω_L| seen (rad/s).
    pub max_abs_wheel_speed: f64,
    /// Smallest distance from the axle midpoint to an obstacle's edge (m); null without obstacles.
    pub min_obstacle_clearance: Option<f64>,
    /// Smallest clearance from the body and from P, with its tick; null without obstacles.
    pub clearance: Option<Clearance>,
    /// For physical robots (RL, RFi): the closest another physical robot came to its body;
    /// null for virtual robots and when it is alone.
    pub closest_robot: Option<RobotGap>,
    /// For virtual robots and followers: the slot behind the leader at the last tick.
    pub slot: Option<SlotSummary>,
    /// For virtual robots and followers: the slot error over the run.
    pub formation: Option<FormationError>,
    /// For followers: the kinematic error against the virtual robot.
    pub against_virtual: Option<VirtualError>,
}

/// What the recorder measured over the whole run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub ticks: u64,
    pub robots: BTreeMap<String, RobotSummary>,
    /// Smallest distance between the axle midpoints of any two physical robots (m).
    pub min_robot_distance: Option<f64>,
    /// The closest any two physical robots came, from their bodies and from their points P.
    pub closest: Option<Closest>,
}
