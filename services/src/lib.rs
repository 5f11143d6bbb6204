//! formation: the paper's robots, controllers and planners, and the participants that run them.
//!
//! Where to find each equation of the paper:
//! - eq 1 (dynamics): [`model`]
//! - eq 2, 3 (CTC): [`control::ctc`]; eq 4 (observer): [`control::dob`]
//! - eqs 5–10 (SBC l-φ): [`control::sbc`]
//! - eqs 11, 12 (IOL): [`control::iol`]
//! - eqs 13, 14 (avoidance) and the half square: [`avoid`]
//! - the reference trajectories: [`reference`]
//!
//! The participants ([`participants`]) are pure `step` state machines built from a
//! [`scenario::Scenario`]; [`inproc`] runs them in one process, the bins run each as its own
//! process, and [`record`] turns what they publish into `summary.json` and `trajectory.csv`.

pub mod avoid;
pub mod control;
pub mod inproc;
pub mod limits;
pub mod model;
pub mod participants;
pub mod record;
pub mod reference;
pub mod runtime;
pub mod scenario;
pub mod shortest;
pub mod trajectory_csv;
