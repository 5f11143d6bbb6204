//! What a Plot panel reads of each robot, one message per robot per tick on `/errors/<robot>`:
//! the errors of summary.json at that tick (`ex`, `ey`, `ewr`, `ewl`, the slot's
//! `distance`, `l`, `phi`), the wheel speeds, torques and the observer's estimate.

use super::seen::Robot;

/// One robot's errors at one tick (protobuf, schema `roboterrors.RobotErrors`). Fields are
/// only ever appended: a recording is read by the numbers of its fields.
#[derive(foxglove::Encode, Debug, Clone, PartialEq)]
pub struct RobotErrors {
    pub tick: u64,
    /// Simulated time (s).
    pub t: f64,
    pub robot: String,
    /// Kinematic error e_x, e_y (m): summary.json's `ex`, `ey`.
    pub ex: f64,
    pub ey: f64,
    /// Wheel-speed error η_r − ω (rad/s): its `ewr`, `ewl`.
    pub ewr: f64,
    pub ewl: f64,
    /// The slot error (virtual robots and followers; 0 for the leader, which has none):
    /// |P − slot point| (m), |l − l^r| (m), |φ − φ^r| (rad), its `formation.*.distance`, `l`,
    /// `phi`.
    pub slot_distance: f64,
    pub slot_l: f64,
    pub slot_phi: f64,
    pub omega_r: f64,
    pub omega_l: f64,
    pub tau_r: f64,
    pub tau_l: f64,
    /// The observer's torque estimate τ_es (0 without one).
    pub tau_es_r: f64,
    pub tau_es_l: f64,
    /// The avoidance offset H (m); `avoiding` while it is not zero.
    pub offset_x: f64,
    pub offset_y: f64,
    pub avoiding: bool,
}

impl RobotErrors {
    /// Robot `r` at tick `tick` (time `t`), its tracking errors `e` = (e_x, e_y, e_ωR, e_ωL)
    /// and slot error, if it has a slot.
    pub fn new(tick: u64, t: f64, r: &Robot, e: [f64; 4], slot: Option<[f64; 3]>) -> Self {
        let [slot_distance, slot_l, slot_phi] = slot.unwrap_or_default();
        let d = &r.diag;
        Self {
            tick,
            t,
            robot: r.state.robot.name(),
            ex: e[0],
            ey: e[1],
            ewr: e[2],
            ewl: e[3],
            slot_distance,
            slot_l,
            slot_phi,
            omega_r: r.state.omega_r,
            omega_l: r.state.omega_l,
            tau_r: r.torques.0,
            tau_l: r.torques.1,
            tau_es_r: d.tau_es_r,
            tau_es_l: d.tau_es_l,
            offset_x: d.offset_x,
            offset_y: d.offset_y,
            avoiding: d.offset_x != 0.0 || d.offset_y != 0.0,
        }
    }

    /// The channel of robot `name`'s errors.
    pub fn topic(name: &str) -> String {
        format!("/errors/{name}")
    }
}
