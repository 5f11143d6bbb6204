//! What `formation bench` measured, as `docs/benchmarks.json` keeps it and the page
//! (`crate::pages::benchmarks`) draws it.

use super::cold_cache::ColdCache;
use super::criterion::Micro;
use super::measure::Config;
use super::pingpong::PingPong;
use super::realtime::Realtime;
use super::wake_floor::WakeFloor;
use serde::{Deserialize, Serialize};

#[derive(Debug, Serialize, Deserialize)]
pub struct Ratio {
    pub wait: String,
    pub followers: usize,
    /// iceoryx2 tick p50 ÷ UDS tick p50, same wait, both without the recorder.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iceoryx2_over_uds_p50: Option<f64>,
    /// iceoryx2 tick p50 ÷ blocking UDS tick p50.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iceoryx2_over_uds_block_p50: Option<f64>,
    /// iceoryx2 tick p50 (without the recorder) ÷ in-process tick p50.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iceoryx2_over_inproc_p50: Option<f64>,
    /// iceoryx2 tick p50 with the recorder ÷ without.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recorder_over_bare_p50: Option<f64>,
    /// iceoryx2 tick p50 with the recorder and a Foxglove viewer ÷ with the recorder only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viewer_over_recorder_p50: Option<f64>,
}

/// How tick latency grows with followers: p50 ∝ followers^exponent, fitted over the sweep.
#[derive(Debug, Serialize, Deserialize)]
pub struct Growth {
    pub label: String,
    pub exponent: f64,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct Machine {
    pub cores: usize,
    pub cpu: String,
    pub kernel: String,
    /// UTC, ISO 8601.
    pub date: String,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct Report {
    /// The command that measured these figures.
    #[serde(default)]
    pub command: String,
    /// The hybrid wait's spin budget (µs).
    #[serde(default)]
    pub spin_budget_us: u64,
    pub machine: Machine,
    pub scenario: String,
    pub ticks: u64,
    /// Rounds of each fast-mode configuration (`--rounds`), each row the median one.
    #[serde(default = "one_round")]
    pub rounds: u32,
    pub configs: Vec<Config>,
    pub ratios: Vec<Ratio>,
    pub growth: Vec<Growth>,
    pub pingpong: Vec<PingPong>,
    pub realtime: Vec<Realtime>,
    /// A small working set read hot and after a pause of one tick (with `--realtime-s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cold_cache: Option<ColdCache>,
    /// Two threads handing a turn to each other through a futex (with the ping-pongs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wake_floor: Option<WakeFloor>,
    /// The last criterion results of each participant's `step`, if `cargo bench -p formation-tasks
    /// --bench steps` has been run.
    #[serde(default)]
    pub micro: Vec<Micro>,
    /// The whole in-process run of the scenario, trajectory.csv included.
    #[serde(default)]
    pub whole_run: Option<WholeRun>,
    /// The start-up of a big team (`--startup-followers`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub startup: Option<Startup>,
}

fn one_round() -> u32 {
    1
}

/// `formation run <scenario> --mode inproc` timed from start to end, trajectory.csv written.
#[derive(Debug, Serialize, Deserialize)]
pub struct WholeRun {
    pub scenario: String,
    /// Ticks × robots (RL, RV1 … RVn, RF1 … RFn).
    pub robot_steps: u64,
    /// Wall time of each run (s), in the order measured.
    pub wall_s: Vec<f64>,
    /// Whether each run is the whole command as a user times it (this program started anew,
    /// its start and end included); an earlier benchmark timed the run inside its own process.
    #[serde(default)]
    pub whole_command: bool,
}

/// `formation run` of a big team for a short while: how long from the command to the first
/// tick, and the whole command.
#[derive(Debug, Serialize, Deserialize)]
pub struct Startup {
    pub followers: usize,
    /// Simulated seconds of each run.
    pub simulated_s: f64,
    /// From the command to its first tick (s), each run in the order measured.
    pub startup_s: Vec<f64>,
    /// The whole command (s), each run.
    pub whole_s: Vec<f64>,
}

/// The median of `v` (the lower middle one of an even count); none unless every time in it
/// is a real one (finite, above zero), as from a JSON someone may have edited.
pub fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() || v.iter().any(|x| !x.is_finite() || *x <= 0.0) {
        return None;
    }
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v.get((v.len() - 1) / 2).copied()
}

impl WholeRun {
    /// Robot-steps per second at the median wall time ([`median`]), and at the best.
    pub fn rates(&self) -> Option<(f64, f64)> {
        let m = median(&self.wall_s)?;
        let best = self.wall_s.iter().copied().fold(f64::INFINITY, f64::min);
        let steps = self.robot_steps as f64;
        Some((steps / m, steps / best))
    }
}

impl Report {
    /// The fastest configuration of `transport` (by tick p50) with `followers`, without the
    /// recorder.
    pub fn best_of(&self, transport: &str, followers: usize) -> Option<&Config> {
        ["block", "spin", "hybrid"]
            .iter()
            .filter_map(|w| self.find(transport, w, followers, false))
            .min_by_key(|c| c.p50_ns)
    }

    /// The fastest iceoryx2 configuration (by tick p50) with `followers`, without the recorder
    /// (and unpinned).
    pub fn best_iceoryx2(&self, followers: usize) -> Option<&Config> {
        self.best_of("iceoryx2", followers)
    }

    /// The configurations run split over two hosts (`--split-host`).
    pub fn split(&self) -> impl Iterator<Item = &Config> {
        self.configs
            .iter()
            .filter(|c| c.transport.starts_with("split"))
    }

    /// The same run as the split configuration `split` on one host (iceoryx2, its wait, with
    /// the recorder).
    pub fn on_one_host(&self, split: &Config) -> Option<&Config> {
        self.find("iceoryx2", &split.wait, split.followers, true)
    }

    /// The paced run with `wait` on this host alone.
    pub fn paced_here(&self, wait: &str) -> Option<&Realtime> {
        self.realtime
            .iter()
            .find(|x| x.wait == wait && x.split_host.is_none())
    }

    pub fn find(
        &self,
        transport: &str,
        wait: &str,
        followers: usize,
        recorder: bool,
    ) -> Option<&Config> {
        self.configs.iter().find(|c| {
            c.transport == transport
                && c.wait == wait
                && c.followers == followers
                && c.recorder == recorder
        })
    }
}
