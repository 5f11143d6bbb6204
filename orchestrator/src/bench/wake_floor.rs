//! The cheapest blocking wake-up this machine has: two threads that hand a turn to each other
//! through a futex, each sleeping in the kernel until the other wakes it. What one hand-over
//! costs in CPU is the least a blocking participant pays a tick for being woken, whatever its
//! transport (iceoryx2's event adds a Unix datagram and its drain on top: docs/tick-cpu.md).

use rustix::thread::futex;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Instant;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WakeFloor {
    /// Hand-overs there and back.
    pub round_trips: u64,
    /// Wall time of one hand-over there and back.
    pub round_trip_ns: f64,
    /// CPU (user + system, both threads) of one hand-over: one wake-up and one sleep.
    pub cpu_ns_per_wake: f64,
}

/// Waits until the turn is `mine`, sleeping on the futex while it is not.
fn await_turn(turn: &AtomicU32, mine: u32) {
    loop {
        let now = turn.load(Ordering::Acquire);
        if now == mine {
            return;
        }
        // returns at once if the turn moved on meanwhile; a signal or a spurious wake-up looks
        // again
        let _ = futex::wait(turn, futex::Flags::PRIVATE, now, None);
    }
}

fn hand_over(turn: &AtomicU32, to: u32) {
    turn.store(to, Ordering::Release);
    let _ = futex::wake(turn, futex::Flags::PRIVATE, 1);
}

/// `round_trips` hand-overs there and back between two threads.
pub fn measure(round_trips: u64) -> WakeFloor {
    let turn = AtomicU32::new(0);
    let before = super::measure::usage();
    let start = Instant::now();
    std::thread::scope(|s| {
        s.spawn(|| {
            for _ in 0..round_trips {
                await_turn(&turn, 1);
                hand_over(&turn, 0);
            }
        });
        for _ in 0..round_trips {
            hand_over(&turn, 1);
            await_turn(&turn, 0);
        }
    });
    let wall = start.elapsed();
    let cpu = super::measure::usage().cpu.saturating_sub(before.cpu);
    let n = round_trips.max(1) as f64;
    WakeFloor {
        round_trips,
        round_trip_ns: wall.as_nanos() as f64 / n,
        cpu_ns_per_wake: cpu.as_nanos() as f64 / (2.0 * n),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_hand_over_comes_back() {
        let f = super::measure(200);
        assert_eq!(f.round_trips, 200);
        assert!(f.round_trip_ns > 0.0);
    }
}
