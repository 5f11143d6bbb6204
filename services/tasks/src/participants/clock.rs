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
