//! The largest run `formation` accepts. Every limit is checked when the scenario is loaded or
//! the flags are read, before any process starts, so no input can exhaust the machine's memory
//! or a message's room (README, "Limits").

/// Followers of one run (each brings a virtual robot: 2 processes per follower when
/// distributed). A distributed run at this count is soaked by
/// `cargo test -p formation-tests --test limits -- --ignored`.
pub const MAX_FOLLOWERS: usize = 100;

/// Obstacles of one scenario (each follower's sensor looks at every one each tick).
pub const MAX_OBSTACLES: usize = 256;

/// Points of a waypoint reference.
pub const MAX_WAYPOINTS: usize = 10_000;

/// The largest distance (m) a position, a length or a start error of a scenario may have: a
/// world ten thousand kilometres across, so that every sum and square of the maths stays a
/// finite number.
pub const MAX_METRES: f64 = 1e7;

/// The largest gain, mass, inertia, wheel limit or disturbance a scenario may give: far beyond
/// any robot (the paper's largest gain is 1100), small enough that the maths stays finite.
pub const MAX_MAGNITUDE: f64 = 1e9;

/// Bytes of a scenario file.
pub const MAX_SCENARIO_BYTES: u64 = 1 << 20;

/// Bytes of a scenario as a run sends it to its hosts' agents (`Scenario::to_bytes`): its file
/// resolved for the run (`--followers` adds followers, defaults are written out, strings are
/// escaped), so more than the file may have. The orchestrator refuses a larger one before any
/// host is asked, naming both sizes; an agent refuses it too.
pub const MAX_RESOLVED_SCENARIO_BYTES: u64 = 2 * MAX_SCENARIO_BYTES;

/// Ticks of one run (10^8 ticks of 10 ms is 11.6 days of simulated time).
pub const MAX_TICKS: u64 = 100_000_000;

/// Bytes of a participant's snapshot in a run with `followers` followers and `obstacles`
/// obstacles (see [`ipc_types::Snapshot::capacity`]).
pub const fn snapshot_capacity(followers: usize, obstacles: usize) -> usize {
    ipc_types::Snapshot::capacity(followers, obstacles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::participants::follower::FollowerState;
    use crate::participants::world::WorldState;
    use crate::state::encode;
    use formation_maths::avoid::{Maneuver, Path, PlannerState};
    use formation_maths::model::BodyState;
    use nalgebra::Vector2;

    #[test]
    fn snapshot_capacity_holds_the_largest_states() {
        let cap = snapshot_capacity(MAX_FOLLOWERS, MAX_OBSTACLES);
        let world = WorldState {
            bodies: vec![BodyState::default(); MAX_FOLLOWERS + 1],
            next_tick: u64::MAX,
        };
        let world_len = encode(&world).unwrap().len();
        assert!(world_len <= cap, "world: {world_len} > {cap}");
        let follower = FollowerState {
            planner: PlannerState {
                maneuver: Some(Maneuver {
                    obstacle: u32::MAX,
                    t0: 1.0,
                    duration: 2.0,
                    path: Path::Sides {
                        corners: [Vector2::new(1.0, 2.0); 4],
                        durations: [1.0; 3],
                    },
                }),
                passed: vec![u32::MAX; MAX_OBSTACLES],
                other_side: vec![u32::MAX; MAX_OBSTACLES],
                count: u32::MAX,
                turn_rate: Some(1.0),
            },
            ..FollowerState::default()
        };
        let follower_len = encode(&follower).unwrap().len();
        assert!(follower_len <= cap, "follower: {follower_len} > {cap}");
        // the bound is not loose by orders of magnitude either
        assert!(cap < 4 * world_len.max(follower_len) + 2048, "{cap}");
    }
}
