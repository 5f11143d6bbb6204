//! `formation run`: one scenario, one run folder.

use crate::hosts::access::Access;
use crate::progress::Progress;
use crate::run::folder::{write_file, Staging};
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use formation_runtime::ports::{self, WaitStrategy};
use formation_runtime::transport::TransportKind;
use formation_runtime::zenoh_link;
use formation_tasks::placement::{check_host_name, Placement, HOME};
use formation_tasks::record::{Metrics, Recorder};
use formation_tasks::scenario::{self, Scenario};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Instant;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Every participant its own process, exchanging state over iceoryx2 in lockstep ticks.
    Distributed,
    /// Every participant in this process, no IPC.
    Inproc,
}

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Scenario file, or the name of one in ./configs (eight, circle, obstacles,
    /// obstacles-halfsquare, obstacles-tangent, obstacles-tangent-pair, disturbance,
    /// disturbance-nodob).
    #[arg(default_value = "eight")]
    pub scenario: String,
    /// How to run the participants.
    #[arg(long, value_enum, default_value_t = Mode::Distributed)]
    pub mode: Mode,
    /// Pace ticks to the wall clock (10 ms per tick); `--realtime 10` runs ten times faster
    /// than real time. Without it ticks run as fast as the chain allows. Distributed only.
    #[arg(long, num_args = 0..=1, default_missing_value = "1", value_name = "SPEEDUP")]
    pub realtime: Option<f64>,
    /// Seconds a participant waits for a silent peer before the run fails (1 to 3600).
    #[arg(long, default_value_t = ports::GIVE_UP_S, value_parser = clap::value_parser!(u64).range(1..=ports::MAX_GIVE_UP_S))]
    pub give_up: u64,
    /// How every participant waits for its inputs: block on events, spin (poll and yield, no
    /// syscalls on the data path), or hybrid (poll briefly, then block; block at once between
    /// the ticks of a paced run). Distributed only; results are identical whichever is chosen.
    #[arg(long, value_enum, default_value_t = WaitStrategy::Hybrid)]
    pub wait: WaitStrategy,
    /// With `--wait hybrid`: microseconds to poll before blocking (at most 1 s).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
    pub spin_budget_us: u64,
    /// Run folder for summary.json and trajectory.csv [default: runs/<scenario>]. The run
    /// writes beside it and moves its folder into place when complete, replacing an earlier
    /// run there; a folder that is not a run folder is refused.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Number of followers (overrides the scenario; extra ones extend the chevron).
    #[arg(long)]
    pub followers: Option<usize>,
    /// Inject a fault (repeatable): kill:RF1@12s, stop:RL@5s+2s (SIGSTOP, SIGCONT 2 s of wall
    /// time later), delay:RV2@3s+1s=30ms (30 ms added to each step for 1 s); times in
    /// simulated seconds, or a tick (kill:world@1200). A killed participant is restarted from
    /// its last snapshot and the run stays bit-identical. Distributed only.
    #[arg(long = "fault", value_name = "FAULT")]
    pub faults: Vec<String>,
    /// What the run does when a participant dies (repeatable): RF1=wait (restart it and wait,
    /// the default), RF1=hold (the world keeps its last command), RF1=brake (its wheels are
    /// braked to zero) or RF1=drop (no torque, it coasts); overrides the scenario's [policies].
    #[arg(long = "policy", value_name = "PARTICIPANT=POLICY")]
    pub policies: Vec<String>,
    /// Also record every message of the run to this MCAP file (Foxglove, Python `mcap`); an
    /// existing file is replaced only if it is an MCAP recording.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Serve the run live to Foxglove (or Lichtblick) over the Foxglove WebSocket protocol, at
    /// ADDR (default 127.0.0.1:8765; port 0: any free one): the robots, their paths, slots and
    /// obstacles in 3D, their errors to plot, a log of faults and stalls, the scenario as
    /// read-only parameters, and a service (/formation/fault) that injects a fault now. It never
    /// slows or changes the run: a viewer that does not keep up loses messages, and a fast run
    /// is shown at its latest tick (docs/foxglove.md).
    #[arg(long, num_args = 0..=1, default_missing_value = crate::view::live::DEFAULT_ADDRESS, value_name = "ADDR")]
    pub foxglove: Option<String>,
    /// Publish the run to ROS 2 over rmw_zenoh through the Zenoh router at ENDPOINT (default
    /// tcp/localhost:7447, where ROS 2's `rmw_zenohd` listens): every robot's
    /// geometry_msgs/PoseStamped on /formation/<ROBOT>/pose, their frames on /tf, the simulated
    /// time on /clock (for use_sim_time), as node /formation; no ROS install is needed. It never
    /// slows or changes the run, and a router that is not there or goes is a warning
    /// (docs/ros2.md).
    #[arg(long, num_args = 0..=1, default_missing_value = crate::ros2::bridge::DEFAULT_ENDPOINT, value_name = "ENDPOINT")]
    pub ros2: Option<String>,
    /// The ROS domain of --ros2 (ROS_DOMAIN_ID, 0 to 232 as ROS 2 allows).
    #[arg(long, default_value_t = 0, requires = "ros2", value_name = "N",
          value_parser = clap::value_parser!(u32).range(0..=232))]
    pub ros2_domain: u32,
    /// Start every participant but this one (repeatable: RL, RVi, RFi or world) and wait for
    /// an external program to take its place, such as the Python client's `Participant`
    /// (clients/python). Its policy applies if it dies: `wait` waits for a new one to attach.
    /// Distributed only.
    #[arg(long = "external", value_name = "PARTICIPANT")]
    pub external: Vec<String>,
    /// Start at T from exactly the state run RUN had there (RUN a run folder or its
    /// recording; T as 40s, 40.5 or tick:4000), with this scenario: unchanged, the rows from T
    /// on are the original's byte for byte; with other gains, planner, obstacles or duration,
    /// what would have happened. Another follower count or dt is refused. In process or as
    /// processes, where --fault, --external, --record and the rest apply from T on.
    #[arg(long, value_name = "RUN@T")]
    pub from: Option<String>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
    /// Another host that lends itself to the run (repeatable): NAME=tls/ADDRESS:PORT, where
    /// `formation agent --name NAME --listen tls/ADDRESS:PORT` runs (docs/multihost.md); or
    /// NAME=tcp/ADDRESS:PORT with --plain-tcp.
    #[arg(long = "host", value_name = "NAME=ENDPOINT")]
    pub hosts: Vec<String>,
    /// Run a participant on one of the `--host`s (repeatable): RF2=NAME. Unplaced ones, the
    /// clock and the recorder run here. Distributed only.
    #[arg(long = "place", value_name = "PARTICIPANT=NAME")]
    pub place: Vec<String>,
    /// The token and TLS files the `--host`s' agents want.
    #[command(flatten)]
    pub access: crate::hosts::access::AccessArgs,
    /// The wire between participants: iceoryx2 (between hosts Zenoh, where some are placed
    /// elsewhere), or zenoh for every hop even on one host (to measure what a hop between
    /// hosts costs).
    #[arg(long, value_enum, default_value_t = Wire::Iceoryx2)]
    pub transport: Wire,
    /// Pin each process of the run to one CPU of those this command may use, dealt out in the
    /// order a tick passes through them (clock, world, RL, then each follower and its virtual
    /// robot on different CPUs, the recorder last). With fewer cores than processes this keeps
    /// a tick's hops from queueing on one core (docs/benchmarks.md has the figures); off by
    /// default, since a pinned process cannot move off a core other work keeps busy. The
    /// processes of other hosts are not pinned. Distributed only.
    #[arg(long)]
    pub pin: bool,
}

/// The wires a run with a recorder can use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Wire {
    Iceoryx2,
    Zenoh,
}

/// The placement and hosts of `--place` and `--host`, checked against each other and the
/// scenario's participants.
pub fn placement(
    args: &RunArgs,
    s: &Scenario,
) -> Result<(Placement, BTreeMap<String, String>, Access)> {
    let mut hosts = BTreeMap::new();
    for h in &args.hosts {
        let (name, endpoint) = h
            .split_once('=')
            .with_context(|| format!("--host {h}: write NAME=tls/ADDRESS:PORT"))?;
        check_host_name(name).with_context(|| format!("--host {h}"))?;
        zenoh_link::check_endpoint(endpoint).with_context(|| format!("--host {h}"))?;
        if name == HOME {
            bail!("--host {h}: `{HOME}` is this host's name");
        }
        if let Some((other, _)) = hosts.iter().find(|(_, e)| *e == endpoint) {
            bail!("--host {name} and --host {other} name the same endpoint {endpoint}");
        }
        if hosts
            .insert(name.to_string(), endpoint.to_string())
            .is_some()
        {
            bail!("--host {name} is given twice");
        }
    }
    let mut placement = Placement::at_home(HOME);
    placement.away = s.placement.clone();
    let mut placed = BTreeMap::new();
    for p in &args.place {
        let one = Placement::from_arg(HOME, p).map_err(|e| anyhow::anyhow!("--place: {e}"))?;
        for (who, host) in one.away {
            if let Some(before) = placed.insert(who.clone(), host.clone()) {
                if before != host {
                    bail!("--place {who}={before} and --place {who}={host}: {who} is placed twice");
                }
            }
        }
    }
    placement.away.extend(placed);
    if !placement.away.is_empty() && args.transport == Wire::Zenoh {
        bail!(
            "--transport zenoh puts every participant on a host of its own, here: it is not for \
             a run placed over hosts (which uses Zenoh between hosts anyway)"
        );
    }
    let roster = formation_tasks::Roster::new(s.followers.len());
    for (p, host) in &placement.away {
        let role = formation_tasks::Role::parse(p)
            .filter(|r| roster.has(*r))
            .with_context(|| {
                format!("--place {p}={host}: {p} is no participant of this scenario")
            })?;
        if matches!(
            role,
            formation_tasks::Role::Clock | formation_tasks::Role::Recorder
        ) {
            bail!("--place {p}={host}: the {p} runs with the orchestrator");
        }
        if !hosts.contains_key(host) {
            bail!(
                "{p} is placed on host {host} (--place or the scenario's [placement]), but no \
                 --host {host}=<endpoint> says where that host is"
            );
        }
    }
    if let Some(unused) = hosts
        .keys()
        .find(|h| !placement.away.values().any(|v| v == *h))
    {
        bail!("--host {unused}: nobody is placed there (--place PARTICIPANT={unused})");
    }
    let flags: Vec<(String, &str)> = hosts
        .iter()
        .map(|(name, e)| (format!("--host {name}={e}"), e.as_str()))
        .collect();
    let access = args.access.resolve(&flags)?;
    Ok((placement, hosts, access))
}

/// `summary.json`.
#[derive(Debug, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub scenario_file: String,
    pub scenario_hash: String,
    pub mode: Mode,
    pub dt: f64,
    pub duration: f64,
    pub followers: usize,
    pub wall_time_s: f64,
    #[serde(flatten)]
    pub metrics: Metrics,
    /// Distributed runs: the run id, tick timing and rejected messages.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub runtime: Option<crate::run::distributed::Outcome>,
    /// A fork (`--from`): the run it began from, its first tick, and whom it went on without.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fork: Option<crate::run::fork::Origin>,
}

/// Loads a scenario by name or path and applies the command-line overrides.
pub fn load(arg: &str, followers: Option<usize>) -> Result<(Scenario, PathBuf)> {
    let path = scenario::resolve(arg)?;
    let mut s = Scenario::load(&path)?;
    if let Some(n) = followers {
        s = s.with_followers(n)?;
    }
    Ok((s, path))
}

/// Runs `s` in this process; with `out`, writes trajectory.csv there.
pub fn run_inproc(s: &Scenario, out: Option<&Path>, stop: &AtomicBool) -> Result<(Metrics, f64)> {
    run_inproc_recorded(s, None, out, Vec::new(), true, stop)
}

/// [`run_inproc`], also handing every frame to each of `sinks`.
pub fn run_inproc_recorded(
    s: &Scenario,
    from: Option<formation_tasks::inproc::Runner>,
    out: Option<&Path>,
    sinks: Vec<Box<dyn formation_tasks::record::FrameSink>>,
    quiet: bool,
    stop: &AtomicBool,
) -> Result<(Metrics, f64)> {
    let csv = match out {
        Some(dir) => Some(formation_tasks::record::trajectory_writer(dir)?),
        None => None,
    };
    let start = Instant::now();
    let mut recorder = sinks
        .into_iter()
        .fold(Recorder::new(s, csv)?, |r, sink| r.with_sink(Some(sink)));
    let mut progress = Progress::new(&s.name, s.ticks(), quiet);
    let runner = from.unwrap_or_else(|| formation_tasks::inproc::Runner::new(s, 0));
    formation_tasks::inproc::run_from(runner, &mut recorder, stop, 100, &mut |k, _| {
        progress.set(k)
    })?;
    progress.finish();
    let metrics = recorder.finish()?;
    Ok((metrics, start.elapsed().as_secs_f64()))
}

/// Applies the `--policy` flags to `s`, refusing one for a participant it does not have.
fn apply_policies(s: &mut Scenario, policies: &[String]) -> Result<()> {
    for p in policies {
        let (who, what) = p
            .split_once('=')
            .with_context(|| format!("--policy {p}: write PARTICIPANT=POLICY, e.g. RF1=brake"))?;
        let policy = formation_tasks::scenario::Policy::parse(what).with_context(|| {
            format!("--policy {p}: '{what}' is none of wait, hold, brake, drop")
        })?;
        s.policies.insert(who.to_string(), policy);
        if let Some(problem) = s.policy_problems().into_iter().next() {
            bail!("--policy {p}: {problem}");
        }
    }
    Ok(())
}

/// The participants named by `--external`: each a participant program of the run (not the
/// clock, which starts the run), once.
fn external_roles(
    names: &[String],
    roster: &formation_tasks::Roster,
) -> Result<Vec<formation_tasks::Role>> {
    use formation_tasks::Role;
    let mut roles = Vec::new();
    for name in names {
        let role = Role::parse(name)
            .filter(|r| roster.has(*r) && r.binary().is_some())
            .with_context(|| {
                format!(
                    "--external {name}: no such participant of this run (world, RL, RV1…RV{n}, RF1…RF{n})",
                    n = roster.followers
                )
            })?;
        if role == Role::Clock {
            bail!("--external clock: the clock starts the run and cannot be external");
        }
        if roles.contains(&role) {
            bail!("--external {name}: given twice");
        }
        roles.push(role);
    }
    Ok(roles)
}

/// Bytes a row of trajectory.csv takes, about (290 measured on the paper's scenarios), and a
/// robot's messages of one tick in a recording.
const CSV_ROW_BYTES: u64 = 300;
const RECORDING_ROW_BYTES: u64 = 1500;

/// Refuses a run whose files would not fit on the disk that holds `out`.
fn check_disk(s: &Scenario, out: &Path, record: bool) -> Result<()> {
    let rows = s.ticks().saturating_mul(1 + 2 * s.followers.len() as u64);
    let per_row = CSV_ROW_BYTES + if record { RECORDING_ROW_BYTES } else { 0 };
    let need = rows.saturating_mul(per_row);
    let mut at = std::path::absolute(out).unwrap_or_else(|_| out.to_path_buf());
    while !at.exists() && at.pop() {}
    let Ok(fs) = nix::sys::statvfs::statvfs(&at) else {
        return Ok(());
    };
    let free = fs.blocks_available().saturating_mul(fs.fragment_size());
    if need > free {
        use formation_runtime::resources::bytes;
        bail!(
            "this run's files would take about {} ({rows} rows of trajectory{}), and {} has {} \
             free: shorten `duration`, use fewer followers, or choose another --out",
            bytes(need),
            if record { " and a recording" } else { "" },
            at.display(),
            bytes(free)
        );
    }
    Ok(())
}

/// The first bytes of an MCAP file.
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// What `formation run` checks before it starts anything: the scenario with its overrides, and
/// the faults it will inject.
pub struct Prepared {
    pub scenario: Scenario,
    pub path: PathBuf,
    pub faults: Vec<crate::run::faults::FaultSpec>,
    /// Participants left to an external program.
    pub external: Vec<formation_tasks::Role>,
}

/// Loads and checks everything a run needs, refusing bad input before anything starts.
pub fn prepare(args: &RunArgs) -> Result<Prepared> {
    let (mut s, path) = load(&args.scenario, args.followers)?;
    apply_policies(&mut s, &args.policies)?;
    if let Some(speedup) = args.realtime {
        if !(speedup.is_finite() && speedup > 0.0) {
            bail!("--realtime {speedup}: the speed-up must be a positive number");
        }
        if args.mode == Mode::Inproc {
            bail!("--realtime paces the distributed clock; it does not apply to --mode inproc");
        }
    }
    let roster = formation_tasks::Roster::new(s.followers.len());
    let faults = args
        .faults
        .iter()
        .map(|f| {
            let spec = crate::run::faults::FaultSpec::parse(f, s.dt)?;
            spec.check(f, &roster, s.ticks(), args.give_up)?;
            Ok(spec)
        })
        .collect::<Result<Vec<_>>>()?;
    // the same fault twice is one fault (its second copy would never be resolved)
    for (i, f) in faults.iter().enumerate() {
        if faults[..i]
            .iter()
            .any(|g| (g.kind, g.target, g.tick) == (f.kind, f.target, f.tick))
        {
            bail!(
                "--fault {}: given twice (same kind, participant and tick)",
                args.faults[i]
            );
        }
    }
    if !faults.is_empty() && args.mode == Mode::Inproc {
        bail!("--fault needs processes to kill; it does not apply to --mode inproc");
    }
    if args.pin && args.mode == Mode::Inproc {
        bail!("--pin places the run's processes on CPUs; it does not apply to --mode inproc");
    }
    let external = external_roles(&args.external, &roster)?;
    if !external.is_empty() && args.mode == Mode::Inproc {
        bail!("--external leaves a process to another program; it does not apply to --mode inproc");
    }
    if let Some(f) = faults.iter().find(|f| external.contains(&f.target)) {
        bail!(
            "--fault on {}: it is --external, a program this run did not start",
            f.target.name()
        );
    }
    Ok(Prepared {
        scenario: s,
        path,
        faults,
        external,
    })
}

pub fn main(args: RunArgs, runtime_dir: &Path, stop: Arc<AtomicBool>) -> Result<()> {
    let Prepared {
        scenario: s,
        path,
        faults,
        external,
    } = prepare(&args)?;
    let options = match args.mode {
        Mode::Inproc => None,
        Mode::Distributed => Some(distributed_options(
            &args,
            &s,
            runtime_dir,
            faults,
            external,
        )?),
    };
    check_mode(&args)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&s.name));
    check_disk(&s, &out, args.record.is_some())?;
    // both before the folder is claimed: a refusal leaves nothing behind
    let (from, options, origin) = fork_setup(&args, &s, &out, options)?;
    let ros2 = ros2_settings(&args)?;
    let live = start_view(&args, &s)?;
    let ros2 = start_ros2(ros2, &args, &s)?;
    let mut staging = Staging::begin(&out)?;
    let record = match &args.record {
        Some(target) => Some(staging.file_beside(target, MCAP_MAGIC)?),
        None => None,
    };
    let dir = staging.path().to_path_buf();
    // the resolved scenario, so the folder says exactly what ran (and `formation report` can draw it)
    write_file(&dir.join("scenario.toml"), toml::to_string(&s)?.as_bytes())?;
    let viewer = live.as_ref().map(|l| l.viewer());
    let ros2_feed = ros2.as_ref().map(|b| b.feed());
    let start = Instant::now();
    let (metrics, runtime) = match options {
        None => {
            let sinks = crate::run::recording::open(record.as_deref(), &s)?
                .into_iter()
                .chain(viewer.map(|v| v.sink()))
                .chain(ros2_feed.map(|f| f.sink()))
                .collect();
            let (m, _) = run_inproc_recorded(&s, from, Some(&dir), sinks, args.quiet, &stop)?;
            (m, None)
        }
        Some(options) => {
            let options = crate::run::distributed::Options {
                record,
                viewer,
                ros2: ros2_feed,
                ..options
            };
            let (m, outcome) = crate::run::distributed::run(&s, &dir, &options, stop)?;
            (m, Some(outcome))
        }
    };
    // the run's wall time, not the views' goodbyes
    let wall_time_s = start.elapsed().as_secs_f64();
    if let Some(live) = live {
        live.finish();
    }
    if let Some(bridge) = ros2 {
        finish_ros2(bridge, args.quiet);
    }
    let summary = Summary {
        scenario: s.name.clone(),
        scenario_file: path.display().to_string(),
        scenario_hash: s.hash(),
        mode: args.mode,
        dt: s.dt,
        duration: s.duration,
        followers: s.followers.len(),
        wall_time_s,
        metrics,
        runtime,
        fork: origin,
    };
    write_file(
        &dir.join("summary.json"),
        (serde_json::to_string_pretty(&summary)? + "\n").as_bytes(),
    )?;
    staging.commit()?;
    if !args.quiet {
        print_table(&summary, s.robot.footprint);
        crate::say!("wrote {}", out.display());
    }
    for line in safety_warnings(&s, &summary.metrics) {
        formation_runtime::say_note(format_args!("{line}"));
    }
    Ok(())
}

/// The live view `--foxglove` asks for, listening.
fn start_view(args: &RunArgs, s: &Scenario) -> Result<Option<crate::view::live::LiveView>> {
    let Some(address) = &args.foxglove else {
        return Ok(None);
    };
    let live = crate::view::live::LiveView::start(address, s)?;
    // said even with --quiet: with port 0 nothing else tells where the run is
    formation_runtime::say_line(format_args!(
        "foxglove: serving the run at {} (in Foxglove: Open connection, Foxglove WebSocket)",
        live.url
    ));
    Ok(Some(live))
}

/// The flags that only one mode has.
fn check_mode(args: &RunArgs) -> Result<()> {
    if args.mode == Mode::Inproc
        && (!args.place.is_empty() || !args.hosts.is_empty() || args.transport != Wire::Iceoryx2)
    {
        bail!("--place, --host and --transport are for a distributed run (not --mode inproc)");
    }
    Ok(())
}

/// What `--ros2` asks for, checked (before anything starts).
fn ros2_settings(args: &RunArgs) -> Result<Option<crate::ros2::bridge::Settings>> {
    args.ros2
        .as_deref()
        .map(|endpoint| crate::ros2::bridge::Settings::new(endpoint, args.ros2_domain))
        .transpose()
}

/// The bridge `--ros2` asks for, joining the ROS 2 graph.
fn start_ros2(
    settings: Option<crate::ros2::bridge::Settings>,
    args: &RunArgs,
    s: &Scenario,
) -> Result<Option<crate::ros2::bridge::Bridge>> {
    let Some(settings) = settings else {
        return Ok(None);
    };
    let endpoint = &settings.endpoint;
    let bridge = crate::ros2::bridge::Bridge::start(&settings, s)?;
    if args.quiet {
        return Ok(Some(bridge));
    }
    crate::say!(
        "ros2: publishing to ROS 2 domain {} through the router at {endpoint} (ros2 topic \
         echo /formation/RL/pose)",
        settings.domain
    );
    Ok(Some(bridge))
}

/// Ends the bridge, saying how many ticks it published.
fn finish_ros2(bridge: crate::ros2::bridge::Bridge, quiet: bool) {
    let p = bridge.finish();
    if quiet {
        return;
    }
    let mut why = Vec::new();
    if p.unrouted > 0 {
        why.push(format!("{} went out while no router answered", p.unrouted));
    }
    if p.published + p.unrouted < p.handed {
        why.push(
            "a run faster than real time is published at its latest tick, about 60 times a second"
                .to_string(),
        );
    }
    let why = match why.is_empty() {
        true => String::new(),
        false => format!(" ({})", why.join("; ")),
    };
    crate::say!(
        "ros2: published {} of {} ticks to the router{why}",
        p.published,
        p.handed
    );
}

/// A fork's start in the run's mode (`--from`): stepped there in process, and for a
/// distributed run the processes' start ([`crate::run::distributed::Options::from`]); what its
/// summary says of where it began.
#[allow(clippy::type_complexity)]
fn fork_setup(
    args: &RunArgs,
    s: &Scenario,
    out: &Path,
    options: Option<crate::run::distributed::Options>,
) -> Result<(
    Option<formation_tasks::inproc::Runner>,
    Option<crate::run::distributed::Options>,
    Option<crate::run::fork::Origin>,
)> {
    let Some(text) = &args.from else {
        return Ok((None, options, None));
    };
    let from = crate::run::fork::From::parse(text)?;
    crate::run::fork::refuse_overwrite(&from, out, args.record.as_deref())?;
    let (runner, k) = crate::run::fork::runner(&from, s, 0)?;
    let start = runner.start()?;
    let origin = crate::run::fork::Origin::of(&from, &start);
    let Some(options) = options else {
        return Ok((Some(runner), None, Some(origin)));
    };
    if let Some(r) = options.external.first() {
        bail!(
            "--external {} with --from: a program of its own resumes from its own snapshots, \
             and a fork has only our tasks' states to give it",
            r.name()
        );
    }
    if let Some(f) = options.faults.iter().find(|f| f.tick < k) {
        bail!(
            "--fault on {} at tick {}: before the fork's first tick ({k})",
            f.target.name(),
            f.tick
        );
    }
    let options = crate::run::distributed::Options {
        from: Some(start),
        ..options
    };
    Ok((None, Some(options), Some(origin)))
}

/// The settings of a distributed run of `s` as `args` ask for it, checked against each other:
/// the hosts and placement, the external participants, the wire.
fn distributed_options(
    args: &RunArgs,
    s: &Scenario,
    runtime_dir: &Path,
    faults: Vec<crate::run::faults::FaultSpec>,
    external: Vec<formation_tasks::Role>,
) -> Result<crate::run::distributed::Options> {
    let (placement, hosts, access) = placement(args, s)?;
    // an external program attaches to this host's iceoryx2 services
    if let Some(r) = external
        .iter()
        .find(|r| placement.away.contains_key(&r.name()))
    {
        bail!(
            "--external {0} and --place {0}=…: an external participant attaches on this host",
            r.name()
        );
    }
    if !external.is_empty() && args.transport != Wire::Iceoryx2 {
        bail!("--external needs --transport iceoryx2: its program attaches over iceoryx2");
    }
    Ok(crate::run::distributed::Options {
        runtime_dir: runtime_dir.to_path_buf(),
        realtime: args.realtime,
        give_up_s: args.give_up,
        wait: args.wait,
        spin_budget_us: args.spin_budget_us,
        trajectory: true,
        record: None,
        viewer: None,
        ros2: None,
        quiet: args.quiet,
        faults,
        transport: match args.transport {
            Wire::Iceoryx2 => TransportKind::Iceoryx2,
            Wire::Zenoh => TransportKind::Zenoh,
        },
        placement,
        hosts,
        access,
        external,
        pin: args.pin,
        from: None,
    })
}

/// What a run's bodies did that nothing else would say: a warning for every physical robot
/// whose body touched an obstacle or another robot's body (clearance or gap ≤ 0), with the
/// tick of the deepest overlap and what it overlapped, and a note for every tangent follower
/// whose body came more than a millimetre inside `planner.margin` without touching.
pub fn safety_warnings(s: &Scenario, m: &Metrics) -> Vec<String> {
    use formation_maths::avoid::PlannerKind;
    let at = |tick: u64| format!("tick {tick} (t = {:.2} s)", tick as f64 * s.dt);
    let mut lines = Vec::new();
    let physical = std::iter::once(("RL".to_string(), None)).chain(
        s.followers
            .iter()
            .enumerate()
            .map(|(i, f)| (format!("RF{}", i + 1), Some(f.planner))),
    );
    for (name, planner) in physical {
        let Some(r) = m.robots.get(&name) else {
            continue;
        };
        if let Some(c) = &r.clearance {
            let obstacle = s.obstacles.get(c.body_obstacle).map_or_else(
                || format!("obstacles[{}]", c.body_obstacle),
                |o| {
                    format!(
                        "obstacles[{}] (x = {}, y = {}, radius = {})",
                        c.body_obstacle, o.x, o.y, o.radius
                    )
                },
            );
            let body = c.body.value;
            if body <= 0.0 {
                lines.push(format!(
                    "warning: collision: {name}'s body (footprint {} m) overlapped {obstacle} by \
                     {:.3} m at {}",
                    s.robot.footprint,
                    -body,
                    at(c.body.tick)
                ));
            } else if planner == Some(PlannerKind::Tangent) && body < s.planner.margin - 1e-3 {
                lines.push(format!(
                    "note: {name}'s body came {:.3} m from {obstacle} at {}, {:.3} m inside \
                     planner.margin = {} m (the tangent planner keeps the margin for the reference, \
                     not for the body; docs/avoidance.md)",
                    body,
                    at(c.body.tick),
                    s.planner.margin - body,
                    s.planner.margin
                ));
            }
        }
        if let Some(g) = r.closest_robot.as_ref().filter(|g| g.body_gap.value <= 0.0) {
            lines.push(format!(
                "warning: collision: {name}'s body overlapped {}'s by {:.3} m at {}",
                g.robot,
                -g.body_gap.value,
                at(g.body_gap.tick)
            ));
        }
    }
    lines
}

fn print_table(s: &Summary, footprint: f64) {
    crate::say!(
        "{} ({:?}, {} ticks of {} s, {:.3} s wall)",
        s.scenario,
        s.mode,
        s.metrics.ticks,
        s.dt,
        s.wall_time_s
    );
    if let Some(r) = &s.runtime {
        let c = &r.clock;
        crate::say!(
            "run {}: tick latency p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs{}",
            r.run,
            c.tick_latency.p50_ns as f64 / 1e3,
            c.tick_latency.p99_ns as f64 / 1e3,
            c.tick_latency.max_ns as f64 / 1e3,
            c.lateness.map_or(String::new(), |l| format!(
                "; lateness p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; {} deadline misses",
                l.p50_ns as f64 / 1e3,
                l.p99_ns as f64 / 1e3,
                l.max_ns as f64 / 1e3,
                c.deadline_misses
            ))
        );
    }
    crate::say!(
        "{:<6} {:>11} {:>11} {:>11} {:>11} {:>9} {:>9} {:>8} {:>9}",
        "robot",
        "mse_ex",
        "mse_ey",
        "mse_ewr",
        "mse_ewl",
        "max|ω|",
        "body_clr",
        "at_s",
        "body_gap"
    );
    for (name, r) in &s.metrics.robots {
        let (clear, at) = r.clearance.map_or(("-".to_string(), "-".to_string()), |c| {
            (
                format!("{:.3}", c.body.value),
                format!("{:.2}", c.body.tick as f64 * s.dt),
            )
        });
        crate::say!(
            "{:<6} {:>11.4e} {:>11.4e} {:>11.4e} {:>11.4e} {:>9.3} {:>9} {:>8} {:>9}",
            name,
            r.mse_ex,
            r.mse_ey,
            r.mse_ewr,
            r.mse_ewl,
            r.max_abs_wheel_speed,
            clear,
            at,
            r.closest_robot
                .as_ref()
                .map_or("-".to_string(), |g| format!("{:.3}", g.body_gap.value))
        );
    }
    crate::say!(
        "body_clr: least distance (m) from the body (a {footprint} m footprint disc around the \
         axle midpoint) to an obstacle's edge, at time at_s; body_gap: least gap (m) between its \
         body and another robot's; ≤ 0 is a collision. RV are virtual: they drive through \
         obstacles and have no body gap."
    );
}
