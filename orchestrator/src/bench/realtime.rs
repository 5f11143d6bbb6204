//! Real-time mode: a run paced to 10 ms per tick, as `formation run --realtime` runs it, for
//! each wait strategy: how late ticks start, how many miss their slot, and how much CPU the
//! processes burn while they wait for the next slot.

use super::measure::Distributed;
use anyhow::Result;
use formation_runtime::ports::WaitStrategy;
use formation_runtime::transport::TransportKind;
use formation_tasks::scenario::Scenario;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Realtime {
    pub transport: String,
    pub wait: String,
    pub followers: usize,
    pub processes: usize,
    pub seconds: f64,
    pub ticks: u64,
    /// How late each tick was published after its slot.
    pub lateness_p50_ns: u64,
    pub lateness_p99_ns: u64,
    pub lateness_max_ns: u64,
    /// Ticks whose last ack came after the next tick's slot.
    pub deadline_misses: u64,
    /// The last ack of a tick after its Tick was published.
    pub tick_p50_ns: u64,
    pub tick_p99_ns: u64,
    /// CPU of every process (user + system) while ticking over the wall time, in % of one core.
    pub cpu_pct_of_core: f64,
    /// The same less the time spent in `step`: the CPU the run burnt waiting, % of one core.
    pub waiting_cpu_pct_of_core: f64,
    /// The host its followers and virtual robots ran on, for a run split over two hosts
    /// (`--split-host`); its CPU is then this host's only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split_host: Option<String>,
}

/// One paced run of `seconds` with `wait`, on this host.
pub fn measure(
    d: &Distributed<'_>,
    s: &Scenario,
    seconds: f64,
    wait: WaitStrategy,
) -> Result<Realtime> {
    measure_with(
        d,
        s,
        seconds,
        d.options(TransportKind::Iceoryx2, wait),
        None,
    )
}

/// One paced run of `seconds` run with `options` (iceoryx2, its wait, perhaps split over
/// hosts: then `split_host` names the other).
pub fn measure_with(
    d: &Distributed<'_>,
    s: &Scenario,
    seconds: f64,
    mut options: crate::run::distributed::Options,
    split_host: Option<String>,
) -> Result<Realtime> {
    let mut s = s.clone();
    s.duration = seconds;
    let wait = options.wait;
    options.realtime = Some(1.0);
    let (c, _, cpu_per_tick) = d.run(&s, &options, true)?;
    let wall = c.wall_time_s.max(1e-9);
    let cpu = cpu_per_tick.all().as_secs_f64() * c.ticks as f64;
    let compute_s: f64 = c
        .participants
        .values()
        .map(|p| p.compute_ns_mean * c.ticks as f64 / 1e9)
        .sum();
    let lateness = c.lateness.unwrap_or_default();
    let n = s.followers.len();
    Ok(Realtime {
        transport: TransportKind::Iceoryx2.name().into(),
        wait: wait.name().into(),
        followers: n,
        processes: 3 + 2 * n + 1,
        seconds: wall,
        ticks: c.ticks,
        lateness_p50_ns: lateness.p50_ns,
        lateness_p99_ns: lateness.p99_ns,
        lateness_max_ns: lateness.max_ns,
        deadline_misses: c.deadline_misses,
        tick_p50_ns: c.tick_latency.p50_ns,
        tick_p99_ns: c.tick_latency.p99_ns,
        cpu_pct_of_core: 100.0 * cpu / wall,
        waiting_cpu_pct_of_core: 100.0 * (cpu - compute_s).max(0.0) / wall,
        split_host,
    })
}
