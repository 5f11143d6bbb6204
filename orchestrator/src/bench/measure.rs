//! The measured configurations of `formation bench`: the in-process runner (no IPC), and the
//! real participant programs over iceoryx2 or the Unix-socket baseline, each in fast mode.

use crate::run::distributed::{self, Options};
use anyhow::{Context, Result};
use formation_runtime::ports::WaitStrategy;
use formation_runtime::report::{ClockReport, ParticipantReport, Percentiles};
use formation_runtime::transport::TransportKind;
use formation_tasks::record::Recorder;
use formation_tasks::scenario::Scenario;
use formation_tasks::Role;
use hdrhistogram::Histogram;
use nix::sys::resource::{getrusage, UsageWho};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The transport of an iceoryx2 configuration measured pinned (`formation run --pin`).
pub const ICEORYX2_PINNED: &str = "iceoryx2 pinned";
/// The transport column of a run with the recorder and a Foxglove viewer attached.
pub const ICEORYX2_VIEWED: &str = "iceoryx2 + Foxglove viewer";

/// One measured configuration.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Config {
    /// `iceoryx2`, `uds` or `inproc`.
    pub transport: String,
    /// `block`, `spin`, `hybrid`, or `none` in process.
    pub wait: String,
    pub followers: usize,
    /// Whether the orchestrator's recorder took part, as in `formation run` (off the tick's
    /// path, but on the same cores). The transport comparison runs without it.
    pub recorder: bool,
    pub processes: usize,
    pub ticks: u64,
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    pub ticks_per_s: f64,
    /// CPU time (user + system) of every process per tick, while ticking (start-up and
    /// shutdown left out).
    pub cpu_ns_per_tick: f64,
    /// Of that, the recorder's process (its thread and the CSV writer's), when it took part.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recorder_cpu_ns_per_tick: Option<f64>,
    /// Each process's CPU time per tick while ticking, by participant (`clock`, `world`, `RL`
    /// …, `recorder`): what the issue on the CPU of a tick holds against the in-process tick.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub cpu_ns_per_tick_by: BTreeMap<String, f64>,
    /// Context switches (voluntary and not, every process, start-up included) per tick: each
    /// hop of a tick that finds its consumer asleep or off-core costs at least one.
    pub switches_per_tick: f64,
    /// Per participant: mean compute and wait time per tick.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub participants: BTreeMap<String, ParticipantReport>,
    /// With `--rounds` above 1: the p50 of every round, in the order measured; the row's
    /// figures are those of the round with the median p50 ([`median_round`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rounds_p50_ns: Vec<u64>,
}

/// The round with the median p50 of `rounds` (the lower middle one of an even count), with
/// every round's p50 noted in it; `None` for no rounds.
pub fn median_round(mut rounds: Vec<Config>) -> Option<Config> {
    let all: Vec<u64> = rounds.iter().map(|c| c.p50_ns).collect();
    rounds.sort_by_key(|c| c.p50_ns);
    let mut median = rounds.into_iter().nth((all.len().max(1) - 1) / 2)?;
    if all.len() > 1 {
        median.rounds_p50_ns = all;
    }
    Some(median)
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

/// CPU time while ticking, of each process, over the run's ticks: per tick of every process,
/// of the recorder's, and of each.
#[derive(Debug, Clone)]
pub struct TickCpu {
    ticks: u32,
    total_by: BTreeMap<String, Duration>,
}

impl TickCpu {
    fn per_tick(&self, cpu: Duration) -> Duration {
        cpu / self.ticks.max(1)
    }

    pub fn all(&self) -> Duration {
        self.per_tick(self.total_by.values().sum())
    }

    pub fn recorder(&self) -> Option<Duration> {
        self.total_by
            .get(&Role::Recorder.name())
            .map(|c| self.per_tick(*c))
    }

    pub fn by(&self) -> impl Iterator<Item = (&String, Duration)> {
        self.total_by
            .iter()
            .map(|(who, c)| (who, self.per_tick(*c)))
    }
}

/// CPU time and context switches, of this process and every child it has reaped.
#[derive(Debug, Clone, Copy, Default)]
pub struct Usage {
    pub cpu: Duration,
    pub switches: u64,
}

impl std::ops::Sub for Usage {
    type Output = Usage;
    fn sub(self, o: Usage) -> Usage {
        Usage {
            cpu: self.cpu.saturating_sub(o.cpu),
            switches: self.switches.saturating_sub(o.switches),
        }
    }
}

/// What `who` (this process, its reaped children, or this thread) used so far.
pub fn usage_of(who: UsageWho) -> Usage {
    getrusage(who)
        .map(|u| {
            let t = |tv: nix::sys::time::TimeVal| {
                Duration::new(tv.tv_sec() as u64, tv.tv_usec() as u32 * 1000)
            };
            Usage {
                cpu: t(u.user_time()) + t(u.system_time()),
                switches: (u.voluntary_context_switches() + u.involuntary_context_switches())
                    as u64,
            }
        })
        .unwrap_or_default()
}

/// What this process and every child it has reaped used so far.
pub fn usage() -> Usage {
    let (a, b) = (
        usage_of(UsageWho::RUSAGE_SELF),
        usage_of(UsageWho::RUSAGE_CHILDREN),
    );
    Usage {
        cpu: a.cpu + b.cpu,
        switches: a.switches + b.switches,
    }
}

/// `s` with `followers` followers, cut to `ticks` ticks.
pub fn shortened(s: &Scenario, ticks: u64, followers: usize) -> Result<Scenario> {
    let mut s = s.with_followers(followers)?;
    s.duration = ticks as f64 * s.dt;
    Ok(s)
}

/// The in-process baseline: each tick timed from the end of the previous one.
pub fn inproc(s: &Scenario, stop: &std::sync::atomic::AtomicBool) -> Result<Config> {
    let mut h = Histogram::<u64>::new(3).context("histogram")?;
    let mut rec = Recorder::new(s, None)?;
    let u0 = usage();
    let start = Instant::now();
    let mut last = start;
    formation_tasks::inproc::run(s, 0, &mut rec, stop, 1, &mut |k, ticks| {
        if k < ticks {
            let now = Instant::now();
            let _ = h.record((now - last).as_nanos() as u64);
            last = now;
        }
    })?;
    let wall = start.elapsed().as_secs_f64();
    let u = usage() - u0;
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
        cpu_ns_per_tick: u.cpu.as_nanos() as f64 / ticks as f64,
        recorder_cpu_ns_per_tick: None,
        cpu_ns_per_tick_by: BTreeMap::new(),
        switches_per_tick: u.switches as f64 / ticks as f64,
        participants: BTreeMap::new(),
        rounds_p50_ns: Vec::new(),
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
            viewer: None,
            ros2: None,
            quiet: true,
            faults: Vec::new(),
            transport,
            placement: formation_tasks::placement::Placement::at_home(
                formation_tasks::placement::HOME,
            ),
            hosts: Default::default(),
            access: Default::default(),
            external: Vec::new(),
            pin: false,
            from: None,
        }
    }

    /// The clock's report of one run of `s`, what every process used over the whole run, and
    /// the CPU per tick while ticking, of every process and of the recorder's. With
    /// `recorder`, as `formation run` runs it; without, only the participant programs.
    pub fn run(
        &self,
        s: &Scenario,
        options: &Options,
        recorder: bool,
    ) -> Result<(ClockReport, Usage, TickCpu)> {
        let u0 = usage();
        let outcome = if recorder {
            distributed::run(s, &PathBuf::from("."), options, Arc::clone(self.stop))?.1
        } else {
            distributed::run_bare(s, options, Arc::clone(self.stop))?
        };
        let by = &outcome.tick_cpu;
        let ticks = by.values().map(|(_, t)| *t).max();
        let ticks = ticks.context("no participant reported its CPU time")?;
        let cpu = TickCpu {
            ticks: u32::try_from(ticks).unwrap_or(u32::MAX),
            total_by: by.iter().map(|(who, (c, _))| (who.clone(), *c)).collect(),
        };
        Ok((outcome.clock, usage() - u0, cpu))
    }

    /// One fast-mode configuration with the recorder whose followers and virtual robots run
    /// on `host` (NAME=ENDPOINT, where `formation agent` runs).
    pub fn measure_split(
        &self,
        s: &Scenario,
        host: &str,
        access: &crate::hosts::access::Access,
        wait: WaitStrategy,
    ) -> Result<Config> {
        let (options, name) = self.split_options(s, host, access, wait)?;
        let mut c = self.config(s, &options, true)?;
        // CPU and context switches are this host's processes' only
        c.transport = format!("split: followers on {name} (CPU of this host only)");
        Ok(c)
    }

    /// How a run of `s` with `wait` runs its followers and virtual robots on `host`
    /// (NAME=ENDPOINT, where `formation agent` runs), and the name of that host.
    pub fn split_options(
        &self,
        s: &Scenario,
        host: &str,
        access: &crate::hosts::access::Access,
        wait: WaitStrategy,
    ) -> Result<(Options, String)> {
        let (name, endpoint) = host
            .split_once('=')
            .with_context(|| format!("--split-host {host}: write NAME=tls/ADDRESS:PORT"))?;
        formation_tasks::placement::check_host_name(name)?;
        formation_runtime::zenoh_link::check_endpoint(endpoint)?;
        let mut options = self.options(TransportKind::Iceoryx2, wait);
        let away: Vec<String> = formation_tasks::Roster::new(s.followers.len())
            .processes()
            .into_iter()
            .filter(|r| matches!(r, Role::Virtual(_) | Role::Follower(_)))
            .map(|r| format!("{}={name}", r.name()))
            .collect();
        options.placement = formation_tasks::placement::Placement::from_arg(
            formation_tasks::placement::HOME,
            &away.join(","),
        )?;
        options.hosts = [(name.to_string(), endpoint.to_string())].into();
        options.access = access.clone();
        Ok((options, name.to_string()))
    }

    /// One fast-mode configuration; `pin`ned as `formation run --pin` runs it.
    pub fn measure(
        &self,
        s: &Scenario,
        transport: TransportKind,
        wait: WaitStrategy,
        recorder: bool,
        pin: bool,
    ) -> Result<Config> {
        if pin && transport != TransportKind::Iceoryx2 {
            anyhow::bail!("only iceoryx2 runs are measured pinned");
        }
        let options = Options {
            pin,
            ..self.options(transport, wait)
        };
        let mut c = self.config(s, &options, recorder)?;
        if pin {
            c.transport = ICEORYX2_PINNED.into();
        }
        Ok(c)
    }

    /// One fast-mode configuration with the recorder and the live Foxglove view, which one
    /// viewer reads throughout (subscribed to every channel before the first tick), as
    /// `formation run --foxglove` runs with the app attached.
    pub fn measure_viewed(&self, s: &Scenario, wait: WaitStrategy) -> Result<Config> {
        let live = crate::view::live::LiveView::start("127.0.0.1:0", s)?;
        let viewer = super::viewer::Attached::connect(&live.url)?;
        let options = Options {
            viewer: Some(live.viewer()),
            ..self.options(TransportKind::Iceoryx2, wait)
        };
        let measured = self.config(s, &options, true);
        live.finish();
        let seen = viewer.finish()?;
        let mut c = measured?;
        // a fast run is shown about 60 times a second: a short one is a few pictures
        if seen.messages < 10 {
            anyhow::bail!(
                "the benchmark's viewer read {} messages of a run of {} ticks",
                seen.messages,
                c.ticks
            );
        }
        c.transport = ICEORYX2_VIEWED.into();
        Ok(c)
    }

    /// One fast-mode configuration run with `options`.
    fn config(&self, s: &Scenario, options: &Options, recorder: bool) -> Result<Config> {
        let (c, u, cpu) = self.run(s, options, recorder)?;
        let n = s.followers.len();
        Ok(Config {
            transport: options.transport.name().into(),
            wait: options.wait.name().into(),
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
            cpu_ns_per_tick: cpu.all().as_nanos() as f64,
            recorder_cpu_ns_per_tick: cpu.recorder().map(|c| c.as_nanos() as f64),
            cpu_ns_per_tick_by: cpu
                .by()
                .map(|(who, c)| (who.clone(), c.as_nanos() as f64))
                .collect(),
            switches_per_tick: u.switches as f64 / c.ticks.max(1) as f64,
            participants: c.participants,
            rounds_p50_ns: Vec::new(),
        })
    }
}
