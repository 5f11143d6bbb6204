//! The clock: it numbers the ticks. Pacing and waiting for acks belong to its runtime.

use ipc_types::{Header, Tick};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ClockState {
    /// The next tick to publish.
    pub next_tick: u64,
}

#[derive(Debug, Clone)]
pub struct Clock {
    run_id: u64,
    dt: f64,
    ticks: u64,
    state: ClockState,
}

impl Clock {
    pub fn new(run_id: u64, dt: f64, ticks: u64) -> Self {
        Self {
            run_id,
            dt,
            ticks,
            state: ClockState::default(),
        }
    }

    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The next tick, or `None` when the run is complete.
    pub fn step(&mut self) -> Option<Tick> {
        let k = self.state.next_tick;
        if k >= self.ticks {
            return None;
        }
        self.state.next_tick += 1;
        Some(Tick {
            header: Header::new(self.run_id, k),
            t: k as f64 * self.dt,
            last: u32::from(k + 1 == self.ticks),
            _pad: 0,
        })
    }

    pub fn state(&self) -> &ClockState {
        &self.state
    }

    pub fn resume(&mut self, state: ClockState) {
        self.state = state;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The clock numbers the ticks from 0, each at t = k·dt, marks the last, then stops; a
    /// clock resumed from another's state goes on from where that one was.
    #[test]
    fn the_clock_numbers_the_ticks_and_marks_the_last() {
        let mut clock = Clock::new(9, 0.01, 3);
        let ticks: Vec<(u64, f64, u32)> = std::iter::from_fn(|| clock.step())
            .map(|t| (t.header.tick, t.t, t.last))
            .collect();
        assert_eq!(ticks, [(0, 0.0, 0), (1, 0.01, 0), (2, 0.02, 1)]);
        let mut resumed = Clock::new(9, 0.01, 3);
        resumed.resume(ClockState { next_tick: 2 });
        let t = resumed.step().expect("tick 2");
        assert_eq!((t.header.tick, t.last), (2, 1));
        assert!(resumed.step().is_none());
    }
}
