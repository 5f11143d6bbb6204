//! The run as a viewer sees it, on Foxglove's own schemas (protobuf), live (`--foxglove`,
//! [`live`]) and in a recording (`--record`, `crate::run::recording`): both draw each tick
//! with the same [`draw::Drawing`], so a recording shows what the live view showed.
//!
//! Channels: [`TRANSFORMS`] (a frame per robot, parent `world`), [`SCENE`] (bodies, headings,
//! slots, sensor ranges, detours, obstacles), [`PATHS`] (each robot's path so far),
//! `/errors/<robot>` ([`errors::RobotErrors`], for Plot panels) and [`LOG`] (faults, stalls,
//! collisions, warnings). Every log time and stamp is the simulated time t = tick·dt from 0.

pub mod draw;
pub mod errors;
pub mod live;
pub mod steer;
pub mod tap;
pub mod track;

use foxglove::messages::{log, Log};

pub const TRANSFORMS: &str = "/tf";
pub const SCENE: &str = "/scene";
pub const PATHS: &str = "/paths";
pub const LOG: &str = "/log";
/// What a view's log lines are named.
const LOG_NAME: &str = "formation";

/// Note `n` as a Foxglove log line, stamped with its tick's simulated time.
pub fn log_of(n: &track::Note, dt: f64) -> Log {
    let ns = draw::sim_ns(n.tick, dt);
    Log {
        timestamp: Some(draw::stamp(ns)),
        level: match n.level {
            track::Level::Info => log::Level::Info,
            track::Level::Warning => log::Level::Warning,
        } as i32,
        message: n.text.clone(),
        name: LOG_NAME.into(),
        ..Default::default()
    }
}
