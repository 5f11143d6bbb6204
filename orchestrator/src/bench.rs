//! `formation bench`: what one lockstep tick costs. Runs the real participant programs (the
//! same as `formation run`) in fast mode for each wait strategy and follower count, and the
//! in-process runner as the no-IPC baseline, all in the same invocation so the ratios hold on a
//! noisy machine.

use crate::distributed::{self, Options};
use crate::run::load;
use anyhow::{Context, Result};
use clap::Args;
use hdrhistogram::Histogram;
use nix::sys::resource::{getrusage, UsageWho};
use serde::Serialize;
use services::record::Recorder;
use services::runtime::ports::WaitStrategy;
use services::runtime::report::{ParticipantReport, Percentiles};
use services::scenario::Scenario;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Scenario to tick (its physics do not change the IPC cost much).
    #[arg(default_value = "eight")]
    pub scenario: String,
    /// Ticks per configuration.
    #[arg(long, default_value_t = 3000)]
    pub ticks: u64,
    /// Follower counts to sweep, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub followers: Vec<usize>,
    /// Wait strategies to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "block,spin,hybrid")]
    pub wait: Vec<WaitStrategy>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One measured configuration.
#[derive(Debug, Clone, Serialize)]
pub struct Config {
    /// `iceoryx2` or `inproc`.
    pub transport: String,
    /// `block`, `spin`, `hybrid`, or `none` in process.
    pub wait: String,
    pub followers: usize,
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

#[derive(Debug, Serialize)]
pub struct Ratio {
    pub wait: String,
    pub followers: usize,
    /// iceoryx2 tick p50 ÷ in-process tick p50.
    pub iceoryx2_over_inproc_p50: f64,
}

#[derive(Debug, Serialize)]
pub struct Report {
    pub machine: Machine,
    pub scenario: String,
    pub configs: Vec<Config>,
    pub ratios: Vec<Ratio>,
}

#[derive(Debug, Serialize)]
pub struct Machine {
    pub cores: usize,
    pub kernel: String,
    pub date_unix_s: u64,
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

fn cpu_all() -> Duration {
    cpu_time(UsageWho::RUSAGE_SELF) + cpu_time(UsageWho::RUSAGE_CHILDREN)
}

fn shortened(s: &Scenario, ticks: u64, followers: usize) -> Result<Scenario> {
    let mut s = s.with_followers(followers)?;
    s.duration = ticks as f64 * s.dt;
    Ok(s)
}

/// The in-process baseline: each tick timed from the end of the previous one.
fn inproc(s: &Scenario) -> Result<Config> {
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

fn iceoryx2(
    s: &Scenario,
    wait: WaitStrategy,
    runtime_dir: &Path,
    stop: &Arc<AtomicBool>,
) -> Result<Config> {
    let options = Options {
        runtime_dir: runtime_dir.to_path_buf(),
        realtime: None,
        give_up_s: 30,
        wait,
        spin_budget_us: 200,
        trajectory: false,
        record: None,
        quiet: true,
        faults: Vec::new(),
    };
    let cpu0 = cpu_all();
    let (_, outcome) = distributed::run(s, Path::new("."), &options, Arc::clone(stop))?;
    let cpu = cpu_all() - cpu0;
    let c = outcome.clock;
    Ok(Config {
        transport: "iceoryx2".into(),
        wait: wait.name().into(),
        followers: s.followers.len(),
        processes: 3 + 2 * s.followers.len() + 1,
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

pub fn main(args: BenchArgs, runtime_dir: &Path, stop: Arc<AtomicBool>) -> Result<()> {
    let (base, _) = load(&args.scenario, None)?;
    let mut configs = Vec::new();
    let mut ratios = Vec::new();
    for &n in &args.followers {
        let s = shortened(&base, args.ticks, n)?;
        if !args.json {
            eprintln!("{} followers: in process …", n);
        }
        let baseline = inproc(&s)?;
        for &wait in &args.wait {
            if !args.json {
                eprintln!("{} followers: iceoryx2, {} …", n, wait.name());
            }
            let c = iceoryx2(&s, wait, runtime_dir, &stop)?;
            ratios.push(Ratio {
                wait: wait.name().into(),
                followers: n,
                iceoryx2_over_inproc_p50: c.p50_ns as f64 / baseline.p50_ns.max(1) as f64,
            });
            configs.push(c);
        }
        configs.push(baseline);
    }
    let report = Report {
        machine: Machine {
            cores: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1),
            kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease")
                .unwrap_or_default()
                .trim()
                .to_string(),
            date_unix_s: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0),
        },
        scenario: base.name.clone(),
        configs,
        ratios,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{} ticks of {} per configuration, {} cores, kernel {}",
        args.ticks, report.scenario, report.machine.cores, report.machine.kernel
    );
    println!(
        "{:<9} {:<7} {:>4} {:>10} {:>10} {:>10} {:>10} {:>11} {:>12}",
        "transport",
        "wait",
        "fol",
        "p50 µs",
        "p99 µs",
        "p99.9 µs",
        "max µs",
        "ticks/s",
        "CPU µs/tick"
    );
    for c in &report.configs {
        println!(
            "{:<9} {:<7} {:>4} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>11.0} {:>12.1}",
            c.transport,
            c.wait,
            c.followers,
            c.p50_ns as f64 / 1e3,
            c.p99_ns as f64 / 1e3,
            c.p999_ns as f64 / 1e3,
            c.max_ns as f64 / 1e3,
            c.ticks_per_s,
            c.cpu_ns_per_tick / 1e3
        );
    }
    for r in &report.ratios {
        println!(
            "iceoryx2 ({}) / in-process, {} followers: p50 × {:.1}",
            r.wait, r.followers, r.iceoryx2_over_inproc_p50
        );
    }
    Ok(())
}
