//! The measured configurations of `formation bench`: the in-process runner (no IPC), and the
//! real participant programs over iceoryx2 or the Unix-socket baseline, each in fast mode.

use crate::distributed::{self, Options};
use anyhow::{Context, Result};
use hdrhistogram::Histogram;
use nix::sys::resource::{getrusage, UsageWho};
use serde::Serialize;
use services::record::Recorder;
use services::runtime::ports::WaitStrategy;
use services::runtime::report::{ClockReport, ParticipantReport, Percentiles};
use services::runtime::transport::TransportKind;
use services::scenario::Scenario;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One measured configuration.
#[derive(Debug, Clone, Serialize)]
pub struct Config {
    /// `iceoryx2`, `uds` or `inproc`.
    pub transport: String,
    /// `block`, `spin`, `hybrid`, or `none` in process.
    pub wait: String,
    pub followers: usize,
    /// Whether the orchestrator's recorder took part, as in `formation run` (it acks every
    /// tick, so it sits on the critical path). The transport comparison runs without it.
    pub recorder: bool,
    pub processes: usize,
    pub ticks: u64,
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    pub ticks_per_s: f64,
    /// CPU time (user + system, every process) per tick.
    pub cpu_ns_per_tick: f64,
    /// Per participant: mean compute and wait time per tick.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub participants: BTreeMap<String, ParticipantReport>,
}

impl Config {
    /// Who measured it, as the tables and the plot name it.
    pub fn label(&self) -> String {
        if self.transport == "inproc" {
            "in-process".into()
        } else if self.recorder {
            format!("{} {} + recorder", self.transport, self.wait)
        } else {
            format!("{} {}", self.transport, self.wait)
        }
    }
}

fn cpu_time(who: UsageWho) -> Duration {
    getrusage(who)
        .map(|u| {
            let t = |tv: nix::sys::time::TimeVal| {
                Duration::new(tv.tv_sec() as u64, tv.tv_usec() as u32 * 1000)
            };
            t(u.user_time()) + t(u.system_time())
        })
        .unwrap_or_default()
}

/// CPU time of this process and of every child it has reaped.
pub fn cpu_all() -> Duration {
    cpu_time(UsageWho::RUSAGE_SELF) + cpu_time(UsageWho::RUSAGE_CHILDREN)
}

/// `s` with `followers` followers, cut to `ticks` ticks.
pub fn shortened(s: &Scenario, ticks: u64, followers: usize) -> Result<Scenario> {
    let mut s = s.with_followers(followers)?;
    s.duration = ticks as f64 * s.dt;
    Ok(s)
}

/// The in-process baseline: each tick timed from the end of the previous one.
pub fn inproc(s: &Scenario) -> Result<Config> {
    let mut h = Histogram::<u64>::new(3).context("histogram")?;
    let mut rec = Recorder::new(s, None)?;
    let cpu0 = cpu_all();
    let start = Instant::now();
    let mut last = start;
    services::inproc::run(s, 0, &mut rec, 1, &mut |k, ticks| {
        if k < ticks {
            let now = Instant::now();
            let _ = h.record((now - last).as_nanos() as u64);
            last = now;
        }
    })?;
    let wall = start.elapsed().as_secs_f64();
    let cpu = cpu_all() - cpu0;
    let p = Percentiles::of(&h);
    let ticks = s.ticks();
    Ok(Config {
        transport: "inproc".into(),
        wait: "none".into(),
        followers: s.followers.len(),
        recorder: false,
        processes: 1,
        ticks,
        p50_ns: p.p50_ns,
        p90_ns: p.p90_ns,
        p99_ns: p.p99_ns,
        p999_ns: p.p999_ns,
        max_ns: p.max_ns,
        ticks_per_s: ticks as f64 / wall,
        cpu_ns_per_tick: cpu.as_nanos() as f64 / ticks as f64,
        participants: BTreeMap::new(),
    })
}

/// How a distributed configuration is run.
pub struct Distributed<'a> {
    pub runtime_dir: &'a Path,
    pub stop: &'a Arc<AtomicBool>,
    pub spin_budget_us: u64,
}

impl Distributed<'_> {
    pub fn options(&self, transport: TransportKind, wait: WaitStrategy) -> Options {
        Options {
            runtime_dir: self.runtime_dir.to_path_buf(),
            realtime: None,
            give_up_s: 30,
            wait,
            spin_budget_us: self.spin_budget_us,
            trajectory: false,
            record: None,
            quiet: true,
            faults: Vec::new(),
            transport,
        }
    }

    /// The clock's report of one run of `s` and the CPU time every process used. With
    /// `recorder`, as `formation run` runs it; without, only the participant programs.
    pub fn run(
        &self,
        s: &Scenario,
        options: &Options,
        recorder: bool,
    ) -> Result<(ClockReport, Duration)> {
        let cpu0 = cpu_all();
        let clock = if recorder {
            distributed::run(s, &PathBuf::from("."), options, Arc::clone(self.stop))?
                .1
                .clock
        } else {
            distributed::run_bare(s, options, Arc::clone(self.stop))?.clock
        };
        Ok((clock, cpu_all() - cpu0))
    }

    /// One fast-mode configuration.
    pub fn measure(
        &self,
        s: &Scenario,
        transport: TransportKind,
        wait: WaitStrategy,
        recorder: bool,
    ) -> Result<Config> {
        let (c, cpu) = self.run(s, &self.options(transport, wait), recorder)?;
        let n = s.followers.len();
        Ok(Config {
            transport: transport.name().into(),
            wait: wait.name().into(),
            followers: n,
            recorder,
            // the clock, the world, RL, the virtual robots and followers, the orchestrator
            processes: 3 + 2 * n + 1,
            ticks: c.ticks,
            p50_ns: c.tick_latency.p50_ns,
            p90_ns: c.tick_latency.p90_ns,
            p99_ns: c.tick_latency.p99_ns,
            p999_ns: c.tick_latency.p999_ns,
            max_ns: c.tick_latency.max_ns,
            ticks_per_s: c.ticks as f64 / c.wall_time_s.max(1e-9),
            cpu_ns_per_tick: cpu.as_nanos() as f64 / c.ticks.max(1) as f64,
            participants: c.participants,
        })
    }
}
