//! The cheapest blocking wake-up this machine has: two threads that hand a turn to each other
//! through a futex, each sleeping in the kernel until the other wakes it. What one hand-over
//! costs in CPU is the least a blocking participant pays a tick for being woken, whatever its
//! transport (iceoryx2's event adds a Unix datagram and its drain on top: docs/tick-cpu.md).

use nix::sys::resource::UsageWho;
use rustix::thread::futex;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// Round trips at least and at most, whatever the ping-pongs' count: fewer, and starting the
/// threads weighs on the figure; more, and it takes minutes.
pub const ROUND_TRIPS: std::ops::RangeInclusive<u64> = 1_000..=100_000;
/// Batches the round trips are measured in (the spread between them is the figure's).
const BATCHES: u64 = 5;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WakeFloor {
    /// Hand-overs there and back, in all.
    pub round_trips: u64,
    /// Wall time of one hand-over there and back.
    pub round_trip_ns: f64,
    /// CPU of one hand-over (user + system of the two threads): one wake-up and one sleep; the
    /// median batch's.
    pub cpu_ns_per_wake: f64,
    /// The same, for each batch.
    #[serde(default)]
    pub batches_cpu_ns_per_wake: Vec<f64>,
}

impl WakeFloor {
    /// The least and the most of the batches (the median alone for a JSON without them).
    pub fn spread(&self) -> (f64, f64) {
        self.batches_cpu_ns_per_wake
            .iter()
            .fold(None, |m: Option<(f64, f64)>, v| {
                Some(m.map_or((*v, *v), |(a, b)| (a.min(*v), b.max(*v))))
            })
            .unwrap_or((self.cpu_ns_per_wake, self.cpu_ns_per_wake))
    }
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

/// The CPU this thread has used.
fn thread_cpu() -> Duration {
    super::measure::usage_of(UsageWho::RUSAGE_THREAD).cpu
}

/// `n` hand-overs there and back; the CPU both threads used for them.
fn batch(n: u64) -> Duration {
    let turn = AtomicU32::new(0);
    std::thread::scope(|s| {
        let other = s.spawn(|| {
            let before = thread_cpu();
            for _ in 0..n {
                await_turn(&turn, 1);
                hand_over(&turn, 0);
            }
            thread_cpu().saturating_sub(before)
        });
        let before = thread_cpu();
        for _ in 0..n {
            hand_over(&turn, 1);
            await_turn(&turn, 0);
        }
        let mine = thread_cpu().saturating_sub(before);
        mine + other.join().unwrap_or_default()
    })
}

/// About `round_trips` hand-overs there and back between two threads (within
/// [`ROUND_TRIPS`]), in batches; none once `stop` is set.
pub fn measure(round_trips: u64, stop: &AtomicBool) -> Option<WakeFloor> {
    let per_batch = round_trips.clamp(*ROUND_TRIPS.start(), *ROUND_TRIPS.end()) / BATCHES;
    let start = Instant::now();
    let mut batches = Vec::new();
    for _ in 0..BATCHES {
        if stop.load(Ordering::Relaxed) {
            return None;
        }
        batches.push(batch(per_batch).as_nanos() as f64 / (2 * per_batch) as f64);
    }
    let wall = start.elapsed();
    let done = per_batch * BATCHES;
    let mut sorted = batches.clone();
    sorted.sort_by(f64::total_cmp);
    Some(WakeFloor {
        round_trips: done,
        round_trip_ns: wall.as_nanos() as f64 / done as f64,
        cpu_ns_per_wake: sorted[sorted.len() / 2],
        batches_cpu_ns_per_wake: batches,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_hand_over_comes_back_and_a_stop_ends_it() {
        let f = measure(1, &AtomicBool::new(false)).unwrap();
        assert_eq!(f.round_trips, *ROUND_TRIPS.start());
        assert_eq!(f.batches_cpu_ns_per_wake.len(), BATCHES as usize);
        let (least, most) = f.spread();
        assert!(least <= f.cpu_ns_per_wake && f.cpu_ns_per_wake <= most);
        assert!(f.round_trip_ns > 0.0);
        assert!(measure(1_000, &AtomicBool::new(true)).is_none());
    }
}
