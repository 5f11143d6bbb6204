//! What the clock measured over a run (`clock.json` in the run folder), read back by the
//! orchestrator for `summary.json`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Percentiles of a latency distribution, in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Percentiles {
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

impl Percentiles {
    pub fn of(h: &hdrhistogram::Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        Self {
            p50_ns: h.value_at_quantile(0.5),
            p90_ns: h.value_at_quantile(0.9),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            max_ns: h.max(),
        }
    }
}

/// One participant's share of the run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ParticipantReport {
    /// Mean time in `step` per tick (ns).
    pub compute_ns_mean: f64,
    /// Mean time waiting for inputs per tick (ns).
    pub wait_ns_mean: f64,
    /// Messages it rejected (another run, or a tick already past).
    pub rejected: u64,
    /// Ticks on which its ack came last.
    pub last_to_ack: u64,
    /// Real-time ticks that missed their deadline with this participant the last to ack.
    pub late_ticks: u64,
    /// Ticks slower than 50 ms that this participant held (the others waited for it).
    pub held_ticks: u64,
    /// Their total length (ms).
    pub held_ms: f64,
}

/// A tick slower than 50 ms, and who held it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stall {
    pub tick: u64,
    pub participant: String,
    pub ms: f64,
}

impl Stall {
    /// The stalls of a stalls file, one JSON object a line ([`crate::RunDir::stalls_file`]); a
    /// line cut short by a death is not a stall.
    pub fn parse_lines(text: &str) -> Vec<Stall> {
        text.lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    }
}

impl std::fmt::Display for Stall {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "tick {} held {:.0} ms by {}",
            self.tick, self.ms, self.participant
        )
    }
}

/// `clock.json`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ClockReport {
    pub ticks: u64,
    /// `fast` or `realtime`.
    pub pacing: String,
    /// Simulated seconds per wall second in real-time mode.
    pub speedup: Option<f64>,
    pub wall_time_s: f64,
    /// From Tick{k} published to the last Ack{k} received.
    pub tick_latency: Percentiles,
    /// Real time only: how late each Tick{k} was published against t0 + k·period.
    pub lateness: Option<Percentiles>,
    /// Real time only: ticks whose last ack came after the next tick's slot.
    pub deadline_misses: u64,
    pub participants: BTreeMap<String, ParticipantReport>,
    /// Every stalled tick (up to 1000), with the participant that held it.
    pub stalls: Vec<Stall>,
}
