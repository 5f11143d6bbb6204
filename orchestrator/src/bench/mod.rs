//! `formation bench`: what one lockstep tick costs. Runs the real participant programs (the
//! same as `formation run`) in fast mode over iceoryx2 and over the Unix-socket baseline, for
//! each wait strategy and follower count, with the in-process runner as the no-IPC baseline;
//! then a two-process ping-pong (the transport's floor), paced real-time runs, and two floors
//! of the machine beneath them (a futex wake-up, the caches after a pause of one tick).
//! Everything is measured in one invocation, so the ratios hold on a noisy machine.

mod cold_cache;
mod commands;
mod criterion;
pub mod measure;
mod pingpong;
mod realtime;
pub mod report;
mod viewer;
mod wake_floor;

pub use pingpong::{peer_main, PeerArgs};

use anyhow::{Context, Result};
use clap::Args;
use formation_runtime::ports::WaitStrategy;
use formation_runtime::transport::TransportKind;
pub use measure::Config;
use measure::Distributed;
use pingpong::PingPong;
pub use report::{Growth, Machine, Ratio, Report};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The flags of what to measure and of how to reach the host it measures, which `--from-json`
/// (measuring nothing) refuses.
const MEASURING: [&str; 19] = [
    "scenario",
    "ticks",
    "followers",
    "wait",
    "transport",
    "split_host",
    "no_recorder",
    "no_viewer",
    "pin",
    "pingpong_rounds",
    "realtime_s",
    "startup_followers",
    "rounds",
    "spin_budget_us",
    "token_file",
    "tls_cert",
    "tls_key",
    "tls_ca",
    "plain_tcp",
];

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Scenario to tick (its physics do not change the IPC cost much).
    #[arg(default_value = "eight")]
    pub scenario: String,
    /// Ticks per fast-mode configuration.
    #[arg(long, default_value_t = 3000, value_parser = clap::value_parser!(u64).range(1..=formation_tasks::limits::MAX_TICKS))]
    pub ticks: u64,
    /// Follower counts to sweep, comma-separated (a run has 2 processes per follower).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32")]
    pub followers: Vec<usize>,
    /// Wait strategies to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "block,spin,hybrid")]
    pub wait: Vec<WaitStrategy>,
    /// Transports to measure, comma-separated; `uds` is the Unix-datagram-socket baseline.
    #[arg(long, value_delimiter = ',', default_value = "iceoryx2,uds")]
    pub transport: Vec<TransportKind>,
    /// Also measure a run split over two hosts: 2 followers and their virtual robots on the
    /// host whose `formation agent` answers at NAME=tls/ADDRESS:PORT (or tcp/ with
    /// --plain-tcp), with the recorder, for each wait; its ticks cross the network twice
    /// (docs/multihost.md).
    #[arg(long, value_name = "NAME=ENDPOINT")]
    pub split_host: Option<String>,
    /// The token and TLS files of the `--split-host`'s agent.
    #[command(flatten)]
    pub access: crate::hosts::access::AccessArgs,
    /// Skip the iceoryx2 runs with the recorder (as `formation run` has it); only the
    /// participants' own loop is then measured.
    #[arg(long)]
    pub no_recorder: bool,
    /// Skip the iceoryx2 runs with the recorder and a Foxglove viewer attached (`formation run
    /// --foxglove` with the app reading every channel; rows `iceoryx2 + Foxglove viewer`).
    #[arg(long)]
    pub no_viewer: bool,
    /// Also measure every iceoryx2 configuration with each process pinned to a CPU, as
    /// `formation run --pin` runs it (rows `iceoryx2 pinned`).
    #[arg(long)]
    pub pin: bool,
    /// Round trips of the two-process ping-pong per transport and wait (0: skip; at most
    /// 10^7), and of two threads through a futex, the cheapest blocking wake-up (1000 to
    /// 100000 of them).
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(0..=10_000_000))]
    pub pingpong_rounds: u64,
    /// Seconds of real-time (10 ms) ticking per wait strategy, with 2 followers (0: skip; at
    /// most a day); with --split-host, also split over the two hosts. Beside them, what a pause
    /// of one tick costs this machine's caches (a small working set read hot and after it).
    #[arg(long, default_value_t = 0.0, value_parser = seconds_up_to_a_day)]
    pub realtime_s: f64,
    /// Also time the start-up of a team this big: `formation run --followers N` of 1 s
    /// simulated (at most 100; as `formation run` runs by default: iceoryx2, hybrid, the
    /// recorder), three times, from the command to its first tick and to its end (0: skip).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=formation_tasks::limits::MAX_FOLLOWERS as u64))]
    pub startup_followers: u64,
    /// Rounds of every fast-mode configuration: one round of each configuration of a follower
    /// count in turn, then the next round, and each row is the round with the median p50. On a
    /// shared machine one run's figures vary by tens of percent from run to run; the medians
    /// of a few rounds are what to compare (at most 99).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=99))]
    pub rounds: u32,
    /// With `--wait hybrid`: microseconds to poll before blocking (at most 1 s).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
    pub spin_budget_us: u64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also write the results as Markdown to this file (e.g. docs/benchmarks.md), with the
    /// plot of latency against followers in figures/ beside it.
    #[arg(long)]
    pub doc: Option<PathBuf>,
    /// Measure nothing: take the figures from this JSON of an earlier `formation bench --json`
    /// (to write `--doc` again); the flags of what to measure are refused beside it.
    #[arg(long, conflicts_with_all = MEASURING)]
    pub from_json: Option<PathBuf>,
    /// criterion's folder, where the last `cargo bench -p formation-tasks --bench steps` left its
    /// results (shown beside the tick figures when present).
    #[arg(long, default_value = "target/criterion")]
    pub criterion: PathBuf,
}

/// "1 follower", "2 followers".
fn followers(n: u64) -> String {
    match n {
        1 => "1 follower".into(),
        n => format!("{n} followers"),
    }
}

/// A number of seconds from 0 to 86,400.
fn seconds_up_to_a_day(text: &str) -> Result<f64, String> {
    let v: f64 = text
        .parse()
        .map_err(|_| format!("'{text}' is not a number of seconds"))?;
    if (0.0..=86_400.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{text}: give 0 to 86400 seconds"))
    }
}

/// Civil date of a Unix day (Howard Hinnant's algorithm).
fn civil(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

fn machine() -> Machine {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let (y, m, d) = civil(secs.div_euclid(86_400));
    let t = secs.rem_euclid(86_400);
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|| "unknown".into());
    Machine {
        cores: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        cpu,
        kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease")
            .unwrap_or_default()
            .trim()
            .to_string(),
        date: format!(
            "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
            t / 3600,
            t / 60 % 60,
            t % 60
        ),
    }
}

fn ratios(r: &Report, followers: &[usize], waits: &[WaitStrategy]) -> Vec<Ratio> {
    let p50 = |c: Option<&Config>| c.map(|c| c.p50_ns.max(1) as f64);
    let over = |a: Option<f64>, b: Option<f64>| a.zip(b).map(|(a, b)| a / b);
    let mut out = Vec::new();
    for &n in followers {
        let inproc = p50(r.find("inproc", "none", n, false));
        let uds_block = p50(r.find("uds", "block", n, false));
        for w in waits {
            let ice = p50(r.find("iceoryx2", w.name(), n, false));
            let ratio = Ratio {
                wait: w.name().into(),
                followers: n,
                iceoryx2_over_uds_p50: over(ice, p50(r.find("uds", w.name(), n, false))),
                iceoryx2_over_uds_block_p50: over(ice, uds_block),
                iceoryx2_over_inproc_p50: over(ice, inproc),
                recorder_over_bare_p50: over(p50(r.find("iceoryx2", w.name(), n, true)), ice),
                viewer_over_recorder_p50: over(
                    p50(r.find(measure::ICEORYX2_VIEWED, w.name(), n, true)),
                    p50(r.find("iceoryx2", w.name(), n, true)),
                ),
            };
            if ice.is_some() {
                out.push(ratio);
            }
        }
    }
    out
}

/// Least-squares slope of log p50 against log followers, per series.
fn growth(configs: &[Config]) -> Vec<Growth> {
    let mut labels: Vec<String> = configs.iter().map(Config::label).collect();
    labels.dedup();
    labels.sort();
    labels.dedup();
    labels
        .into_iter()
        .filter_map(|label| {
            let pts: Vec<(f64, f64)> = configs
                .iter()
                .filter(|c| c.label() == label && c.followers > 0)
                .map(|c| ((c.followers as f64).ln(), (c.p50_ns.max(1) as f64).ln()))
                .collect();
            if pts.len() < 2 {
                return None;
            }
            let n = pts.len() as f64;
            let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
            let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
            let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
            let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
            (sxx > 0.0).then(|| Growth {
                label,
                exponent: sxy / sxx,
            })
        })
        .collect()
}

pub fn main(args: BenchArgs, runtime_dir: &Path, stop: Arc<AtomicBool>) -> Result<()> {
    let mut report = match &args.from_json {
        Some(path) => serde_json::from_str(
            &std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?,
        )
        .with_context(|| {
            format!(
                "{}: not the JSON of `formation bench --json`",
                path.display()
            )
        })?,
        None => {
            let report = measure_all(&args, runtime_dir, &stop)?;
            // a Ctrl-C in the last moments writes no page of what it cut short
            if stop.load(Ordering::Relaxed) {
                anyhow::bail!("interrupted");
            }
            report
        }
    };
    let micro = criterion::steps(&args.criterion);
    if !micro.is_empty() {
        report.micro = micro;
    }
    if let Some(path) = &args.doc {
        let written = crate::pages::benchmarks::write(&report, path)?;
        if !args.json {
            for p in written {
                eprintln!("wrote {}", p.display());
            }
        }
    }
    if args.json {
        crate::say!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        crate::say_part!("{}", crate::pages::benchmarks::tables(&report));
    }
    Ok(())
}

/// Fewer ticks a configuration than this, and its start and end weigh on every figure.
const FEW_TICKS: u64 = 1000;

/// One fast-mode configuration of a follower count.
enum Plan {
    InProcess,
    /// Transport, wait, with the recorder, pinned.
    Run(TransportKind, WaitStrategy, bool, bool),
    /// iceoryx2 with the recorder and a Foxglove viewer attached.
    Viewed(WaitStrategy),
}

impl Plan {
    fn name(&self) -> String {
        match *self {
            Plan::InProcess => "in process".into(),
            Plan::Run(t, wait, recorder, pin) => format!(
                "{}, {}{}{}",
                t.name(),
                wait.name(),
                if pin { ", pinned" } else { "" },
                if recorder { ", with the recorder" } else { "" }
            ),
            Plan::Viewed(wait) => format!(
                "iceoryx2, {}, with the recorder and a Foxglove viewer",
                wait.name()
            ),
        }
    }
}

/// Each of `plans` measured `rounds` times, one round of every plan after another (`measure`
/// is told the round, as " (round 2 of 3)" when there are several), each plan's row the round
/// with the median p50.
fn in_rounds<P>(
    plans: &[P],
    rounds: u32,
    mut measure: impl FnMut(&P, &str) -> Result<Config>,
) -> Result<Vec<Config>> {
    let mut runs: Vec<Vec<Config>> = plans.iter().map(|_| Vec::new()).collect();
    for round in 1..=rounds {
        let of = if rounds > 1 {
            format!(" (round {round} of {rounds})")
        } else {
            String::new()
        };
        for (plan, runs) in plans.iter().zip(&mut runs) {
            runs.push(measure(plan, &of)?);
        }
    }
    Ok(runs.into_iter().filter_map(measure::median_round).collect())
}

/// Every fast-mode configuration `args` asks for, of each follower count: in process, then
/// for each wait every transport, and iceoryx2 as `formation run` has it (with the recorder),
/// then pinned as `formation run --pin`.
fn fast_configs(
    args: &BenchArgs,
    base: &formation_tasks::scenario::Scenario,
    d: &Distributed<'_>,
    say: &dyn Fn(&str),
) -> Result<Vec<Config>> {
    let interrupted = || d.stop.load(Ordering::Relaxed);
    let mut configs = Vec::new();
    for &n in &args.followers {
        let s = measure::shortened(base, args.ticks, n)?;
        let mut plans = vec![Plan::InProcess];
        let iceoryx2 = args.transport.contains(&TransportKind::Iceoryx2);
        for &wait in &args.wait {
            plans.extend(
                args.transport
                    .iter()
                    .map(|&t| Plan::Run(t, wait, false, false)),
            );
            for (recorder, pin) in [(true, false), (false, true), (true, true)] {
                if iceoryx2 && !(recorder && args.no_recorder) && (!pin || args.pin) {
                    plans.push(Plan::Run(TransportKind::Iceoryx2, wait, recorder, pin));
                }
            }
            if iceoryx2 && !args.no_recorder && !args.no_viewer {
                plans.push(Plan::Viewed(wait));
            }
        }
        let measured = in_rounds(&plans, args.rounds, |plan, of| {
            say(&format!("{}: {}{of}", followers(n as u64), plan.name()));
            let c = match *plan {
                Plan::InProcess => measure::inproc(&s, d.stop)?,
                Plan::Run(t, wait, recorder, pin) => d.measure(&s, t, wait, recorder, pin)?,
                Plan::Viewed(wait) => d.measure_viewed(&s, wait)?,
            };
            if interrupted() {
                anyhow::bail!("interrupted");
            }
            Ok(c)
        })?;
        configs.extend(measured);
    }
    Ok(configs)
}

/// A ping-pong of each transport and wait `args` asks for.
fn pingpongs(
    args: &BenchArgs,
    runtime_dir: &Path,
    stop: &Arc<AtomicBool>,
    say: &dyn Fn(&str),
) -> Result<Vec<PingPong>> {
    let mut pingpong = Vec::new();
    if args.pingpong_rounds > 0 {
        for &t in &args.transport {
            for &wait in &args.wait {
                say(&format!("ping-pong: {}, {}", t.name(), wait.name()));
                pingpong.push(pingpong::measure(
                    runtime_dir,
                    t,
                    wait,
                    args.spin_budget_us,
                    args.pingpong_rounds,
                    stop,
                )?);
            }
        }
    }
    Ok(pingpong)
}

/// The paced runs: 2 followers on this host, and split over the two with `--split-host`.
fn paced_runs(
    args: &BenchArgs,
    base: &formation_tasks::scenario::Scenario,
    d: &Distributed<'_>,
    split: Option<(&String, &crate::hosts::access::Access)>,
    say: &dyn Fn(&str),
) -> Result<Vec<realtime::Realtime>> {
    let mut paced = Vec::new();
    if args.realtime_s <= 0.0 {
        return Ok(paced);
    }
    let s = base.with_followers(2)?;
    for &wait in &args.wait {
        say(&format!(
            "real time: {} s, 2 followers, {}",
            args.realtime_s,
            wait.name()
        ));
        paced.push(realtime::measure(d, &s, args.realtime_s, wait)?);
    }
    if let Some((host, access)) = split {
        for &wait in &args.wait {
            say(&format!(
                "real time: {} s, 2 followers on {host}, {}",
                args.realtime_s,
                wait.name()
            ));
            let (options, name) = d.split_options(&s, host, access, wait)?;
            paced.push(realtime::measure_with(
                d,
                &s,
                args.realtime_s,
                options,
                Some(name),
            )?);
        }
    }
    Ok(paced)
}

/// The token and TLS files `args` gives for `--split-host host`, checked.
fn split_access(args: &BenchArgs, host: &str) -> Result<crate::hosts::access::Access> {
    let endpoint = host.split_once('=').map_or(host, |(_, e)| e);
    args.access
        .resolve(&[(format!("--split-host {host}"), endpoint)])
}

/// The link flags are for `--split-host`'s host: refused without one.
fn refuse_link_flags_alone(args: &BenchArgs) -> Result<()> {
    let a = &args.access;
    let link_flags = a.token_file.is_some() || a.tls_cert.is_some() || a.plain_tcp;
    if args.split_host.is_none() && link_flags {
        anyhow::bail!(
            "--token-file, --tls-cert, --tls-key, --tls-ca and --plain-tcp are for the host of \
             --split-host, and there is none"
        );
    }
    Ok(())
}

/// The machine's floors under the runs: the least a blocking wake-up costs (beside the
/// ping-pongs) and what a pause of one tick of `dt` s costs the caches (beside the paced runs
/// it explains).
fn floors(
    args: &BenchArgs,
    dt: f64,
    stop: &AtomicBool,
    say: &dyn Fn(&str),
) -> Result<(Option<wake_floor::WakeFloor>, Option<cold_cache::ColdCache>)> {
    let wake = match args.pingpong_rounds {
        0 => None,
        n => {
            say("ping-pong: two threads through a futex");
            Some(wake_floor::measure(n, stop).context("interrupted")?)
        }
    };
    let caches = match args.realtime_s > 0.0 {
        false => None,
        true => {
            say("the caches after a pause of one tick");
            // a scenario's dt is checked when it is read; a longer pause is cut to the longest
            let tick =
                std::time::Duration::try_from_secs_f64(dt).unwrap_or(cold_cache::LONGEST_PAUSE);
            Some(cold_cache::measure(tick, 200, stop).context("interrupted")?)
        }
    };
    Ok((wake, caches))
}

/// Every measurement `args` asks for, in one run.
fn measure_all(args: &BenchArgs, runtime_dir: &Path, stop: &Arc<AtomicBool>) -> Result<Report> {
    let (base, _) = crate::commands::run::load(&args.scenario, None)?;
    if args.ticks < FEW_TICKS {
        eprintln!(
            "formation bench: --ticks {} is short: a run's start and end weigh on its CPU, \
             context switches and ticks/s (the ratios of a run with {FEW_TICKS} ticks or more \
             are the ones to compare)",
            args.ticks
        );
    }
    let d = Distributed {
        runtime_dir,
        stop,
        spin_budget_us: args.spin_budget_us,
    };
    let say = |what: &str| {
        if !args.json {
            eprintln!("{what} …");
        }
    };
    refuse_link_flags_alone(args)?;
    // the other host's files are checked, and the whole commands run, before the long
    // measurements: what could stop them is found first
    let split_access = args
        .split_host
        .as_ref()
        .map(|host| split_access(args, host).map(|a| (host, a)))
        .transpose()?;
    crate::scratch::remove_dead_scratch(false, &|line| eprintln!("{line}"));
    let scratch = crate::scratch::Scratch::new()?;
    say(&format!(
        "`formation run {} --mode inproc`, 5 times",
        args.scenario
    ));
    let whole = commands::whole_inproc(&args.scenario, &base, &scratch, 5, stop)?;
    let startup = match args.startup_followers {
        0 => None,
        n => {
            say(&format!("the start-up of {}, 3 times", followers(n)));
            Some(commands::startup(
                &base,
                n as usize,
                runtime_dir,
                &scratch,
                3,
                stop,
            )?)
        }
    };
    drop(scratch);
    let mut configs = fast_configs(args, &base, &d, &say)?;
    if let Some((host, access)) = &split_access {
        let s = measure::shortened(&base, args.ticks, 2)?;
        let measured = in_rounds(&args.wait, args.rounds, |&wait, of| {
            say(&format!(
                "2 followers on {host}: {}, with the recorder{of}",
                wait.name()
            ));
            d.measure_split(&s, host, access, wait)
        })?;
        configs.extend(measured);
    }
    let pingpong = pingpongs(args, runtime_dir, stop, &say)?;
    let split = split_access.as_ref().map(|(host, access)| (*host, access));
    let paced = paced_runs(args, &base, &d, split, &say)?;
    let (wake_floor, cold_cache) = floors(args, base.dt, stop, &say)?;
    let mut report = Report {
        whole_run: Some(whole),
        startup,
        command: command_line(),
        spin_budget_us: args.spin_budget_us,
        machine: machine(),
        scenario: base.name.clone(),
        ticks: args.ticks,
        rounds: args.rounds,
        growth: growth(&configs),
        configs,
        ratios: Vec::new(),
        pingpong,
        realtime: paced,
        cold_cache,
        wake_floor,
        micro: Vec::new(),
    };
    report.ratios = ratios(&report, &args.followers, &args.wait);
    Ok(report)
}

/// How this benchmark was started, for the document to say, without the paths of the machine
/// it ran on ([`portable`]).
fn command_line() -> String {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let here = std::env::current_dir().unwrap_or_default();
    std::iter::once("formation".to_string())
        .chain(portable(&args, &here))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `args` as a page may show them: a path inside `here` (the checkout) relative to it, any
/// other absolute path as a placeholder named for its flag (`--token-file TOKEN_FILE`).
fn portable(args: &[String], here: &std::path::Path) -> Vec<String> {
    let mut out = Vec::with_capacity(args.len());
    let mut flag: Option<&str> = None;
    for arg in args {
        let path = std::path::Path::new(arg);
        if path.is_absolute() {
            out.push(match path.strip_prefix(here) {
                Ok(inside) => inside.display().to_string(),
                Err(_) => flag
                    .map(|f| f.trim_start_matches('-').replace('-', "_").to_uppercase())
                    .unwrap_or_else(|| "PATH".into()),
            });
        } else {
            out.push(arg.clone());
        }
        flag = arg.starts_with("--").then_some(arg.as_str());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_command_line_names_no_path_of_the_machine() {
        let args: Vec<String> = [
            "bench",
            "--token-file",
            "/work/main/target/btok.txt",
            "--doc",
            "/work/main/docs/benchmarks.md",
            "--followers",
            "1,2",
            "--json",
            "/tmp/x.json",
        ]
        .map(String::from)
        .to_vec();
        let shown = portable(&args, std::path::Path::new("/work/main")).join(" ");
        assert_eq!(
            shown,
            "bench --token-file target/btok.txt --doc docs/benchmarks.md --followers 1,2 --json JSON"
        );
        let outside = portable(&args[..3], std::path::Path::new("/elsewhere")).join(" ");
        assert_eq!(outside, "bench --token-file TOKEN_FILE");
    }

    #[test]
    fn civil_dates() {
        assert_eq!(civil(0), (1970, 1, 1));
        assert_eq!(civil(20_800), (2026, 12, 13));
        assert_eq!(civil(11_016), (2000, 2, 29));
    }

    fn config(label_wait: &str, followers: usize, p50: u64) -> Config {
        Config {
            transport: "iceoryx2".into(),
            wait: label_wait.into(),
            followers,
            recorder: false,
            processes: 0,
            ticks: 1,
            p50_ns: p50,
            p90_ns: p50,
            p99_ns: p50,
            p999_ns: p50,
            max_ns: p50,
            ticks_per_s: 1.0,
            cpu_ns_per_tick: 1.0,
            recorder_cpu_ns_per_tick: None,
            cpu_ns_per_tick_by: Default::default(),
            switches_per_tick: 1.0,
            participants: Default::default(),
            rounds_p50_ns: Vec::new(),
        }
    }

    #[test]
    fn a_row_is_the_round_with_the_median_p50() {
        let rounds = |p50s: &[u64]| p50s.iter().map(|&p| config("spin", 2, p)).collect();
        let m = measure::median_round(rounds(&[30, 10, 20])).unwrap();
        assert_eq!((m.p50_ns, m.rounds_p50_ns.clone()), (20, vec![30, 10, 20]));
        assert_eq!(measure::median_round(rounds(&[40, 10])).unwrap().p50_ns, 10);
        let one = measure::median_round(rounds(&[7])).unwrap();
        assert_eq!((one.p50_ns, one.rounds_p50_ns.len()), (7, 0));
        assert!(measure::median_round(Vec::new()).is_none());
    }

    #[test]
    fn growth_fits_the_exponent() {
        let linear: Vec<Config> = [1, 2, 4, 8]
            .iter()
            .map(|&n| config("spin", n, 100 * n as u64))
            .collect();
        let g = growth(&linear);
        assert_eq!(g.len(), 1);
        assert!((g[0].exponent - 1.0).abs() < 1e-9, "{}", g[0].exponent);
        let square: Vec<Config> = [1, 2, 4]
            .iter()
            .map(|&n| config("block", n, 10 * (n * n) as u64))
            .collect();
        assert!((growth(&square)[0].exponent - 2.0).abs() < 1e-9);
    }
}
