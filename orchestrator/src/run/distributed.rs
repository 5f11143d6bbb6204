//! A distributed run: every participant its own process, exchanging state over iceoryx2 in
//! lockstep ticks. The orchestrator writes the run's folder, starts the clock and then the
//! others, and takes part itself as the recorder that writes trajectory.csv; while it gathers
//! each tick it injects faults and restarts participants that die ([`crate::run::recovery`]).

use crate::hosts::Hosts;
use crate::run::faults::{FaultRecord, FaultSpec};
use crate::run::launcher::Launcher;
use crate::run::pinning::CorePlan;
use crate::run::recovery::Recovery;
use crate::run::supervision::Supervision;
use crate::run::supervisor::Supervisor;
use anyhow::{anyhow, Context, Result};
use formation_runtime::iceoryx::{create_run_services, passive_buffer, RunServices};
use formation_runtime::ports::WaitStrategy;
use formation_runtime::record_loop::RecordLoop;
use formation_runtime::report::{ClockReport, Stall};
use formation_runtime::run_dir::{RunDir, RunLock};
use formation_runtime::split::{Remote, Split};
use formation_runtime::transport::{Transport, TransportKind};
use formation_runtime::Iceoryx;
use formation_runtime::{ParticipantArgs, RuntimeError, Session};
use formation_tasks::placement::Placement;
use formation_tasks::record::{trajectory_writer, Metrics, Recorder};
use formation_tasks::scenario::Scenario;
use formation_tasks::{Graph, Role, Roster};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Settings of a distributed run.
#[derive(Debug, Clone)]
pub struct Options {
    pub runtime_dir: PathBuf,
    /// Real-time pacing: simulated seconds per wall second.
    pub realtime: Option<f64>,
    /// Seconds a participant waits for a peer before it gives up.
    pub give_up_s: u64,
    pub wait: WaitStrategy,
    pub spin_budget_us: u64,
    /// Write trajectory.csv (a benchmark does without).
    pub trajectory: bool,
    /// Record every message to this MCAP file.
    pub record: Option<PathBuf>,
    /// Serve the run live (`--foxglove`).
    pub viewer: Option<crate::view::live::Viewer>,
    /// The ROS 2 bridge's feed (`--ros2`).
    pub ros2: Option<crate::ros2::bridge::Feed>,
    /// No progress bar.
    pub quiet: bool,
    /// Faults to inject.
    pub faults: Vec<FaultSpec>,
    /// The wire between participants ([`TransportKind::Uds`] only in [`run_bare`]).
    pub transport: TransportKind,
    /// Participants placed on other hosts, and the agents of those hosts (name → endpoint).
    pub placement: Placement,
    pub hosts: BTreeMap<String, String>,
    /// The token and TLS files the agents want.
    pub access: crate::hosts::access::Access,
    /// Participants left to an external program (`--external`, [`crate::run::external`]).
    pub external: Vec<Role>,
    /// Each process here on one CPU ([`crate::run::pinning`]).
    pub pin: bool,
    /// A fork: where the run starts from (`--from`, [`crate::run::fork`]).
    pub from: Option<formation_tasks::inproc::Start>,
}

impl Options {
    /// Whether the run's participants speak Zenoh to some others.
    fn spread(&self) -> bool {
        self.transport == TransportKind::Zenoh || !self.placement.away.is_empty()
    }
}

/// What a distributed run adds to the summary.
#[derive(Debug, Serialize)]
pub struct Outcome {
    pub run: String,
    pub clock: ClockReport,
    /// Messages rejected by every participant: another run's, or of a tick already past.
    pub rejected_messages: u64,
    /// Every fault injected or observed, with its detection and recovery.
    pub faults: Vec<FaultRecord>,
    /// CPU time of each process from the end of its first tick to its last, and the ticks
    /// that covers (start-up and shutdown left out), by participant.
    #[serde(skip)]
    pub tick_cpu: BTreeMap<String, (Duration, u64)>,
}

/// The resolved scenario as JSON in the run's folder, for clients in other languages.
pub const SCENARIO_JSON: &str = "scenario.json";

/// Runs `s` as one process per participant; writes trajectory.csv into `out`.
pub fn run(
    s: &Scenario,
    out: &Path,
    options: &Options,
    stop: Arc<AtomicBool>,
) -> Result<(Metrics, Outcome)> {
    if options.transport == TransportKind::Uds {
        return Err(anyhow!(
            "a run with a recorder speaks iceoryx2 (or Zenoh); {} is for `formation bench` only",
            options.transport.name()
        ));
    }
    check_this_host(s, options, true)?;
    let (dir, lock) = RunDir::create(&options.runtime_dir)?;
    in_run_dir(&dir, lock, || run_in(s, out, options, stop, &dir))
}

/// Refuses a run whose processes on this host would not fit in its limits (address space,
/// open files, processes, shared memory), before anything is made: iceoryx2 does not survive
/// every failed mapping.
fn check_this_host(s: &Scenario, options: &Options, recorder: bool) -> Result<()> {
    use formation_runtime::resources::{Host, Needs};
    if options.transport == TransportKind::Uds {
        return Ok(());
    }
    let mut roster = Roster::new(s.followers.len());
    roster.recorder = recorder;
    let graph = Graph::new(roster);
    let away = &options.placement.away;
    let needs = Needs::of_scenario(&graph, s, options.spread(), |r| {
        !away.contains_key(&r.name())
    });
    match Host::here().refuse(&needs, s.followers.len(), "this host") {
        Some(why) => Err(anyhow!(why)),
        None => Ok(()),
    }
}

/// Runs `s` as one process per participant without the recorder: the orchestrator only starts
/// and watches the processes. Nothing is written but the clock's report; faults are not
/// handled (a participant that dies fails the run). What `formation bench` measures.
pub fn run_bare(s: &Scenario, options: &Options, stop: Arc<AtomicBool>) -> Result<Outcome> {
    check_this_host(s, options, false)?;
    let (dir, lock) = RunDir::create(&options.runtime_dir)?;
    in_run_dir(&dir, lock, || {
        let (launcher, mut supervisor, _, _services) = launch(s, options, &dir, false, &stop)?;
        let _hosts = launcher.hosts.clone();
        start_participants(s, &launcher, &mut supervisor)?;
        loop {
            if stop.load(Ordering::Relaxed) {
                return Err(anyhow!("interrupted"));
            }
            let all_exited = supervisor.wait_all(Duration::from_millis(20));
            supervisor.end_run();
            if let Some((role, status)) = supervisor.failed() {
                return Err(anyhow!("{} exited with {status}", role.name()));
            }
            if all_exited {
                break;
            }
        }
        Outcome::read(&dir, None, Vec::new())
    })
}

impl Outcome {
    /// The outcome of the finished run in `dir`, from the clock's report and the participants'
    /// CPU files. `recorder_rejected` replaces the recorder's count in the clock's report (its
    /// last ack went out before its final count).
    fn read(
        dir: &RunDir,
        recorder_rejected: Option<u64>,
        faults: Vec<FaultRecord>,
    ) -> Result<Self> {
        let mut clock: ClockReport = serde_json::from_str(
            &std::fs::read_to_string(dir.clock_file()).context("reading the clock's report")?,
        )?;
        if let (Some(r), Some(n)) = (clock.participants.get_mut("recorder"), recorder_rejected) {
            r.rejected = n;
        }
        Ok(Self {
            run: dir.run.clone(),
            rejected_messages: clock.participants.values().map(|p| p.rejected).sum(),
            clock,
            faults,
            tick_cpu: dir.tick_cpu(),
        })
    }
}

/// Writes the scenario of run `dir` into its folder: scenario.bin for its processes, and the
/// same as JSON for clients in other languages (the Python client reads it).
pub(crate) fn write_scenario(dir: &RunDir, s: &Scenario) -> Result<()> {
    std::fs::write(dir.scenario_file(), s.to_bytes())?;
    std::fs::write(
        dir.path.join(SCENARIO_JSON),
        serde_json::to_string_pretty(s)?,
    )?;
    Ok(())
}

/// Calls `f` in the run's (locked) folder, then removes the folder and the run's shared memory
/// whatever happened, and only then lets go of the lock.
pub(crate) fn in_run_dir<R>(
    dir: &RunDir,
    lock: RunLock,
    f: impl FnOnce() -> Result<R>,
) -> Result<R> {
    let result = f();
    let cleanup = dir.remove();
    drop(lock);
    let r = result?;
    cleanup.with_context(|| format!("removing {}", dir.path.display()))?;
    Ok(r)
}

/// Writes the run's scenario, reaches the other hosts of a run spread over several, and starts
/// the clock; returns how to start participants, who runs, and the arguments a participant of
/// this run takes.
fn launch(
    s: &Scenario,
    options: &Options,
    dir: &RunDir,
    recorder: bool,
    stop: &AtomicBool,
) -> Result<(Launcher, Supervisor, ParticipantArgs, Option<RunServices>)> {
    write_scenario(dir, s)?;
    let mut roster = Roster::new(s.followers.len());
    roster.recorder = recorder;
    let graph = Graph::new(roster);
    // every service exists before any participant starts (see `create_run_services`)
    let services = match options.transport {
        TransportKind::Iceoryx2 | TransportKind::Zenoh => {
            Some(create_run_services(dir, &graph, passive_buffer(s.dt))?)
        }
        TransportKind::Uds => None,
    };
    let mut args = ParticipantArgs {
        give_up_s: options.give_up_s,
        wait: options.wait,
        spin_budget_us: options.spin_budget_us,
        transport: options.transport,
        no_recorder: !recorder,
        home: options.placement.home.clone(),
        placement: options.placement.to_arg(),
        quiet: options.quiet,
        ..ParticipantArgs::new(dir.run.clone(), options.runtime_dir.clone(), s.hash())
    };
    let hosts = if options.spread() {
        let placement = match options.transport {
            TransportKind::Zenoh => Placement::apart(&graph.roles()),
            _ => options.placement.clone(),
        };
        let scenario = s.to_bytes();
        if !options.hosts.is_empty() {
            // refused before any host is reached
            crate::hosts::links::sendable(&scenario)?;
        }
        let hosts = Hosts::connect(dir, placement.clone(), &options.hosts, &options.access)?;
        args.zenoh = Some(hosts.local_endpoint.clone());
        args.zenoh_credentials = hosts.credentials.clone();
        args.home = placement.home.clone();
        args.here = Some(placement.home.clone());
        hosts.prepare(&scenario, &args, stop)?;
        Some(Rc::new(hosts))
    } else {
        None
    };
    let launcher = Launcher::new(
        dir.clone(),
        &s.name,
        args.clone(),
        hosts,
        options.realtime,
        options.faults.clone(),
        s.dt,
        Duration::from_secs(options.give_up_s),
    )?
    .with_external(options.external.clone())
    .with_delays(
        formation_runtime::delays::DelayTable::create(dir, graph.roles().len())?,
        graph.roles(),
    );
    let launcher = if options.pin {
        let plan = CorePlan::new(&graph.roster, &crate::run::pinning::allowed_cpus()?)?;
        launcher.with_pinning(plan)?
    } else {
        launcher
    };
    let mut supervisor = Supervisor::default();
    supervisor.externals = options
        .external
        .iter()
        .map(|r| crate::run::external::External::new(dir, *r))
        .collect();
    // the clock first: once it is ready its ack subscriber exists, and the others may start
    // (a fork starts it with the others: [`Recovery::start_from`])
    if options.from.is_none() {
        launcher.spawn(&mut supervisor, Role::Clock, None)?;
    }
    Ok((launcher, supervisor, args, services))
}

/// Starts every participant but the clock (started by [`launch`]).
fn start_participants(
    s: &Scenario,
    launcher: &Launcher,
    supervisor: &mut Supervisor,
) -> Result<()> {
    for role in Roster::new(s.followers.len()).processes() {
        if role != Role::Clock {
            launcher.spawn(supervisor, role, None)?;
        }
    }
    tracing::info!(
        "run {} of {}: {} processes started ({})",
        launcher.dir.run,
        s.name,
        supervisor.children.len(),
        supervisor
            .children
            .iter()
            .map(|p| format!("{} pid {}", p.role.name(), p.pid()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

fn run_in(
    s: &Scenario,
    out: &Path,
    options: &Options,
    stop: Arc<AtomicBool>,
    dir: &RunDir,
) -> Result<(Metrics, Outcome)> {
    let (launcher, mut supervisor, args, _services) = launch(s, options, dir, true, &stop)?;
    match launcher.hosts.clone() {
        Some(hosts) => record::<Split>(
            s,
            out,
            options,
            stop,
            (dir, &args, Some(hosts.remote())),
            &launcher,
            &mut supervisor,
        ),
        None => record::<Iceoryx>(
            s,
            out,
            options,
            stop,
            (dir, &args, None),
            &launcher,
            &mut supervisor,
        ),
    }
}

/// Joins run `dir` as its recorder over transport `Tr` (with `remote`, for a run spread over
/// hosts) and records it until its last tick, recovering from faults.
fn record<Tr: Transport>(
    s: &Scenario,
    out: &Path,
    options: &Options,
    stop: Arc<AtomicBool>,
    (dir, args, remote): (&RunDir, &ParticipantArgs, Option<Remote>),
    launcher: &Launcher,
    supervisor: &mut Supervisor,
) -> Result<(Metrics, Outcome)> {
    let mut session = Session::<Tr>::join(
        Role::Recorder,
        dir.clone(),
        s.clone(),
        stop.clone(),
        args,
        remote,
    )?;
    if let Some(start) = &options.from {
        // its first tick is the fork's
        session.resume = Some(formation_runtime::session::Resume {
            tick: start.tick.saturating_sub(1),
            state: Vec::new(),
        });
    }
    let session = &session;
    let csv = if options.trajectory {
        Some(trajectory_writer(out)?)
    } else {
        None
    };
    let mut recorder = Recorder::new(s, csv)?
        .with_sink(crate::run::recording::open(options.record.as_deref(), s)?)
        .with_sink(options.viewer.as_ref().map(|v| v.sink()))
        .with_sink(options.ros2.as_ref().map(|f| f.sink()));
    let mut recovery = Recovery::new(session.graph.clone(), s, options.faults.clone());
    let control = crate::run::control::Control::serve(dir)?;
    if let Some(v) = &options.viewer {
        v.faults().open(control.sender());
        v.watch_stalls(dir.stalls_file());
    }
    // subscribed to everything before the others start
    let mut record_loop = RecordLoop::open(session)?;
    match &options.from {
        None => start_participants(s, launcher, supervisor)?,
        Some(start) => {
            let memory = record_loop.memory_mut();
            recovery.start_from(start, (supervisor, launcher), memory, session)?;
            // a passive subscriber is owed the ticks from the fork's first
            std::fs::write(dir.started_file(), b"")?;
        }
    }
    let mut progress = crate::progress::Progress::new(&s.name, s.ticks(), options.quiet);
    let mut watch = Supervision::new(supervisor, launcher, &mut recovery, Some(&control), stop);
    let recorded = record_loop.run(
        session,
        &mut recorder,
        &mut watch,
        options.realtime.is_some(),
        &mut |k| progress.set(k),
    );
    let recorder_rejected = recorded.map_err(|e| match e {
        RuntimeError::Stopped => anyhow!("interrupted"),
        // a wait that gave up may have waited for a program that never came
        e @ RuntimeError::Timeout { .. } => {
            match crate::run::external::unplayed(&watch.supervisor.externals, launcher.give_up_s())
            {
                Some(why) => anyhow!(why),
                None => anyhow!(e),
            }
        }
        e => anyhow!(e),
    })?;
    let faults = recovery.finish();
    crate::run::recording::write_faults(&mut recorder, &faults)?;
    let stalls = std::fs::read_to_string(dir.stalls_file()).unwrap_or_default();
    crate::run::recording::write_stalls(&mut recorder, &Stall::parse_lines(&stalls))?;
    let metrics = recorder.finish()?;
    supervisor.check()?;
    let outcome = Outcome::read(dir, Some(recorder_rejected), faults)?;
    Ok((metrics, outcome))
}
