//! iceoryx2 service names of a run. Every name starts with `formation/<run>/` so runs never
//! share a service.

/// Clock → everyone: [`crate::Tick`].
pub fn tick(run: &str) -> String {
    format!("formation/{run}/tick")
}

/// World → everyone: [`crate::RobotState`] of one physical robot (`RL`, `RF1`, ...).
pub fn state(run: &str, robot: &str) -> String {
    format!("formation/{run}/state/{robot}")
}

/// Virtual robot → its follower and the recorder: [`crate::VirtualState`] (`RV1`, ...).
pub fn virtual_state(run: &str, robot: &str) -> String {
    format!("formation/{run}/virtual/{robot}")
}

/// Virtual robot → its follower: its [`crate::RobotState`] at the next tick (`RV1`, ...),
/// published at the end of the tick before, so the follower need not wait for it.
pub fn next_state(run: &str, robot: &str) -> String {
    format!("formation/{run}/next/{robot}")
}

/// World → follower: [`crate::Scan`] (`RF1`, ...).
pub fn scan(run: &str, robot: &str) -> String {
    format!("formation/{run}/scan/{robot}")
}

/// Controller → world: [`crate::Command`] (`RL`, `RF1`, ...).
pub fn command(run: &str, robot: &str) -> String {
    format!("formation/{run}/command/{robot}")
}

/// Everyone → clock: [`crate::Ack`].
pub fn ack(run: &str) -> String {
    format!("formation/{run}/ack")
}

/// The wake-up event of one participant (`world`, `RL`, `RV1`, `RF1`, `recorder`, `clock`):
/// whoever publishes something that participant waits for notifies this event after sending.
pub fn wake(run: &str, participant: &str) -> String {
    format!("formation/{run}/wake/{participant}")
}

/// A participant's resumable state after each tick: [`crate::Snapshot`].
pub fn snapshot(run: &str, participant: &str) -> String {
    format!("formation/{run}/snapshot/{participant}")
}
