//! The maths of *Obstacle Avoidance Using CTC and Virtual Structure for Leader-Follower
//! Formation on Mobile Robot*, with nothing of a runtime: no IPC, no processes, no command line.
//! Each equation of the paper is a function whose doc line cites its number; every one is one
//! hop from here:
//! - eq 1 (the differential-drive dynamics, made explicit in `docs/design.md`): [`model`]
//! - eq 2 (computed-torque control) and eq 3 (minus the observer's estimate): [`control::ctc`];
//!   eq 4 (the disturbance observer): [`control::dob`]; the chain below every kinematic law,
//!   (v, ω) → η_r → τ: [`control::drive`]
//! - eqs 5–10 (separation-bearing l-φ control of a virtual robot): [`control::sbc`]
//! - eqs 11, 12 (input-output linearisation of the leader and of a follower): [`control::iol`]
//! - eqs 13, 14 (the obstacle's bearing, the semicircle) and the half-square and tangent
//!   planners: [`avoid`] (`docs/avoidance.md` defines them)
//! - the reference trajectories (circle, eight, waypoints): [`reference`]
//!
//! Everything is `f64` on nalgebra's fixed-size types, with serde on the states so that a
//! controller's integrators can be frozen and thawed.

pub mod avoid;
pub mod control;
pub mod model;
pub mod reference;
