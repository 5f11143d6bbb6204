//! The start-up and tick loop every participant process shares: read the run's scenario and
//! check its hash, open an iceoryx2 node in the run's configuration, catch SIGINT and SIGTERM,
//! say READY, then ack each tick.

use super::iceoryx::Iceoryx;
use super::ports::{
    Input, WaitLimits, WaitStrategy, Waiter, GIVE_UP_S, MAX_GIVE_UP_S, RECORDER_POLL, WAIT_SLICE,
    WARN_MS,
};
use super::run_dir::{runtime_dir, RunDir};
use super::split::{Remote, Split};
use super::transport::{Endpoint, Sink, Transport, TransportKind};
use super::uds::Uds;
use super::RuntimeError;
use formation_tasks::graph::{Graph, StreamId, StreamKind};
use formation_tasks::placement::Placement;
use formation_tasks::roster::{Role, Roster};
use formation_tasks::scenario::Scenario;
use ipc_types::{Ack, Header, Message, Snapshot, READY};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

/// Command-line arguments every participant process takes.
#[derive(clap::Args, Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ParticipantArgs {
    /// The run to join: its id, 16 hex digits, as `formation ps` shows it.
    #[arg(long)]
    pub run: String,
    /// Folder that holds the run's folder [default: $FORMATION_RUNTIME_DIR, else
    /// $XDG_RUNTIME_DIR/formation, else formation-<uid> in $TMPDIR, else in /dev/shm if it is
    /// tmpfs, else in /tmp].
    #[arg(long)]
    pub runtime_dir: Option<PathBuf>,
    /// SHA-256 of the run's scenario; the process refuses to join if the run's scenario.bin
    /// hashes to anything else.
    #[arg(long)]
    pub scenario_hash: String,
    /// Report on stderr any wait longer than this many milliseconds.
    #[arg(long, default_value_t = WARN_MS)]
    pub warn_ms: u64,
    /// Give up (exit with an error) after waiting this many seconds for a peer (1 to 3600).
    #[arg(long, default_value_t = GIVE_UP_S, value_parser = clap::value_parser!(u64).range(1..=MAX_GIVE_UP_S))]
    pub give_up_s: u64,
    /// How to wait for inputs; every participant of a run must use the same.
    #[arg(long, value_enum, default_value_t = WaitStrategy::Block)]
    pub wait: WaitStrategy,
    /// The wire: iceoryx2, or Unix datagram sockets (a benchmark baseline: needs
    /// `--no-recorder`, and has no fault recovery).
    #[arg(long, value_enum, default_value_t = TransportKind::Iceoryx2)]
    pub transport: TransportKind,
    /// The run has no recorder: nobody but the clock waits for acks, nobody records (a benchmark
    /// of the participants' own loop).
    #[arg(long)]
    pub no_recorder: bool,
    /// With `--wait hybrid`: microseconds to poll before blocking (at most 1 s).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
    pub spin_budget_us: u64,
    /// Resume from this snapshot file (written by the supervisor from the participant's last
    /// published state) instead of starting at tick 0.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// A run spread over hosts: the Zenoh router of this host to connect to
    /// (`unixsock-stream/PATH` or `tcp/ADDR:PORT`).
    #[arg(long, requires = "here")]
    pub zenoh: Option<String>,
    /// A run spread over hosts: the host this participant runs on.
    #[arg(long, requires = "zenoh")]
    pub here: Option<String>,
    /// A run spread over hosts with a token: the credentials file its Zenoh sessions
    /// authenticate with.
    #[arg(long, requires = "zenoh")]
    pub zenoh_credentials: Option<PathBuf>,
    /// A run spread over hosts: the orchestrator's host.
    #[arg(long, default_value = formation_tasks::placement::HOME)]
    pub home: String,
    /// A run spread over hosts: the participants away from home, `RF1=b,RV1=b,…`.
    #[arg(long, default_value = "")]
    pub placement: String,
    /// Print nothing but errors (no long waits, no stalled ticks).
    #[arg(long)]
    pub quiet: bool,
}

impl ParticipantArgs {
    /// The arguments of a participant of run `run` (in `runtime_dir`, of the scenario hashing to
    /// `scenario_hash`) on one host, with every other one at its default.
    pub fn new(run: String, runtime_dir: PathBuf, scenario_hash: String) -> Self {
        Self {
            run,
            runtime_dir: Some(runtime_dir),
            scenario_hash,
            warn_ms: WARN_MS,
            give_up_s: GIVE_UP_S,
            wait: WaitStrategy::Block,
            transport: TransportKind::Iceoryx2,
            no_recorder: false,
            spin_budget_us: 200,
            resume: None,
            zenoh: None,
            here: None,
            zenoh_credentials: None,
            home: formation_tasks::placement::HOME.to_string(),
            placement: String::new(),
            quiet: false,
        }
    }

    /// The command line that parses back into these arguments (how the orchestrator and an
    /// agent start a participant: from typed fields, never from a command line they were sent).
    pub fn to_args(&self) -> Vec<String> {
        command_line_of(self)
    }

    /// Where the others run, and this process's Zenoh session, for a run spread over hosts
    /// (or every hop over Zenoh); `None` on one host.
    pub fn remote(&self, role: Role, roles: &[Role]) -> Result<Option<Remote>, RuntimeError> {
        let Some(endpoint) = &self.zenoh else {
            if self.transport == TransportKind::Zenoh {
                return Err(RuntimeError::Argument(
                    "--transport zenoh needs --zenoh (the orchestrator's router)".into(),
                ));
            }
            return Ok(None);
        };
        super::zenoh_link::check_endpoint(endpoint)?;
        let placement = match self.transport {
            TransportKind::Zenoh => Placement::apart(roles),
            _ => Placement::from_arg(&self.home, &self.placement)?,
        };
        let here = match (&self.here, self.transport) {
            (_, TransportKind::Zenoh) => placement.host(role).to_string(),
            (Some(h), _) => h.clone(),
            (None, _) => placement.home.clone(),
        };
        formation_tasks::placement::check_host_name(&here)?;
        if placement.host(role) != here {
            return Err(RuntimeError::Argument(format!(
                "{} is placed on host {}, not on {here}",
                role.name(),
                placement.host(role)
            )));
        }
        let session = super::zenoh_link::client(endpoint, self.zenoh_credentials.as_deref())?;
        Ok(Some(Remote::new(placement, here, session)))
    }
}

/// The command line that parses back into `args`: each flag as clap defines it (its long name
/// and whether it takes a value), with the value serde gives its field, so that the flags are
/// said once, in the struct. A flag whose value is `None` or `false` is left out.
pub fn command_line_of<A: clap::Args + serde::Serialize>(args: &A) -> Vec<String> {
    use serde_json::Value;
    let command = A::augment_args(clap::Command::new("participant"));
    let values = serde_json::to_value(args).unwrap_or(Value::Null);
    let mut line = Vec::new();
    for arg in command.get_arguments() {
        let Some(long) = arg.get_long() else {
            continue;
        };
        let flag = format!("--{long}");
        match values.get(arg.get_id().as_str()) {
            None | Some(Value::Null) | Some(Value::Bool(false)) => {}
            Some(Value::Bool(true)) => line.push(flag),
            Some(Value::String(text)) => line.extend([flag, text.clone()]),
            Some(other) => line.extend([flag, other.to_string()]),
        }
    }
    line
}

/// The arguments of a participant that is one of several (a virtual robot, a follower).
#[derive(clap::Args, Debug, Clone)]
pub struct IndexedArgs {
    #[command(flatten)]
    pub common: ParticipantArgs,
    /// Which one, 1-based (RV1, RF1, …).
    #[arg(long)]
    pub index: u32,
}

/// Where a restarted participant continues: its state after `tick`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Resume {
    pub tick: u64,
    pub state: Vec<u8>,
}

impl Resume {
    /// Writes a resume file: the tick (8 bytes, little-endian), then the state.
    pub fn write(&self, path: &std::path::Path) -> std::io::Result<()> {
        let mut bytes = self.tick.to_le_bytes().to_vec();
        bytes.extend_from_slice(&self.state);
        std::fs::write(path, bytes)
    }

    pub fn read(path: &std::path::Path) -> Result<Self, RuntimeError> {
        let bytes = std::fs::read(path).map_err(|e| RuntimeError::File {
            path: path.display().to_string(),
            problem: format!("cannot read the resume file: {e}"),
        })?;
        if bytes.len() < 8 {
            return Err(RuntimeError::File {
                path: path.display().to_string(),
                problem: "a resume file starts with an 8-byte tick".into(),
            });
        }
        let mut tick = [0u8; 8];
        tick.copy_from_slice(&bytes[..8]);
        Ok(Self {
            tick: u64::from_le_bytes(tick),
            state: bytes[8..].to_vec(),
        })
    }
}

/// What one tick of a participant reports in its ack.
#[derive(Debug, Clone, Default)]
pub struct TickReport {
    pub wait: Duration,
    pub compute: Duration,
    /// Messages rejected so far by this participant's inputs.
    pub rejected: u64,
    /// The participant's resumable state after this tick ([`encode`]).
    pub state: Vec<u8>,
    /// Leave this tick's ack to a later tick's, which then carries this one's wait and compute
    /// time too (an acker with a window, the recorder; the last tick is always acked).
    pub defer_ack: bool,
}

/// CPU time of this process from the end of its first tick on, so start-up (and, when
/// spinning, the wait for the others to start) is not counted.
#[derive(Debug, Default)]
pub struct CpuMeter {
    since: Option<(Duration, u64)>,
}

fn process_cpu() -> Duration {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_PROCESS_CPUTIME_ID)
        .map(Duration::from)
        .unwrap_or_default()
}

impl CpuMeter {
    /// Call after each tick `k`; the first call starts the meter.
    pub fn ticked(&mut self, k: u64) {
        if self.since.is_none() {
            self.since = Some((process_cpu(), k));
        }
    }

    /// Writes the CPU time since the first tick, and the ticks it covers, for `formation bench`.
    pub fn write(&self, dir: &RunDir, participant: &str, last_tick: u64) {
        if let Some((cpu0, k0)) = self.since {
            let used = process_cpu().saturating_sub(cpu0);
            let _ = std::fs::write(
                dir.cpu_file(participant),
                format!("{} {}", used.as_nanos(), last_tick.saturating_sub(k0)),
            );
        }
    }
}

/// A participant process joined to a run over the transport `Tr`.
pub struct Session<Tr: Transport = Iceoryx> {
    pub role: Role,
    pub dir: RunDir,
    pub scenario: Scenario,
    /// The run's tick graph: what this participant reads and publishes.
    pub graph: Graph,
    pub transport: Tr,
    pub stop: Arc<AtomicBool>,
    wait_limits: WaitLimits,
    ack: Box<dyn Sink>,
    snapshot: Option<Box<dyn Sink>>,
    ack_index: u32,
    /// Set when this process was restarted from a snapshot.
    pub resume: Option<Resume>,
    /// The run's table of step delays (`delay` faults), and this participant's slot in it.
    delays: Option<(super::delays::DelayTable, usize)>,
    /// Readable once SIGINT or SIGTERM has come (a process of its own only).
    signalled: Option<std::os::unix::net::UnixStream>,
    /// Where the others run, for a run spread over hosts.
    pub remote: Option<Remote>,
}

/// The ticks of a participant's run, as its loop steps them: `for k in ticks.range() { wait
/// for the inputs with ticks.waiter; step; ticks.done(k, report) }`.
pub struct Ticks<'a, Tr: Transport> {
    session: &'a Session<Tr>,
    waiter: &'a Waiter<'a>,
    cpu: CpuMeter,
    /// Wait and compute time of the ticks whose acks were deferred.
    owed: (Duration, Duration),
    last: &'a mut Option<u64>,
}

impl<Tr: Transport> Ticks<'_, Tr> {
    /// The ticks to step: from the first ([`Session::first_tick`]) to the run's last.
    pub fn range(&self) -> std::ops::Range<u64> {
        self.session.first_tick()..self.session.scenario.ticks()
    }

    /// What the participant waits with.
    pub fn waiter(&self) -> &Waiter<'_> {
        self.waiter
    }

    /// Tick `k` is stepped: the delay a fault injects into it, then its snapshot, then its ack
    /// (or, deferred, with a later one's).
    pub fn done(&mut self, k: u64, mut report: TickReport) -> Result<(), RuntimeError> {
        let s = self.session;
        report.compute += s.injected_delay(k);
        s.send_snapshot(k, &report.state)?;
        if report.defer_ack && k + 1 < s.scenario.ticks() {
            self.owed.0 += report.wait;
            self.owed.1 += report.compute;
        } else {
            report.wait += std::mem::take(&mut self.owed.0);
            report.compute += std::mem::take(&mut self.owed.1);
            s.send_ack(k, report)?;
        }
        self.cpu.ticked(k);
        *self.last = Some(k);
        Ok(())
    }
}

/// The process that sent this participant its last SIGINT or SIGTERM (0: none yet).
static SIGNALLED_BY: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(0);

/// What a participant process runs once joined, over whichever transport the run names.
pub trait Program {
    fn serve<Tr: Transport>(self, session: Session<Tr>) -> Result<(), RuntimeError>;
}

/// Joins the run named in `args` as `role` over the transport it names, and runs `p`.
pub fn serve(role: Role, args: &ParticipantArgs, p: impl Program) -> Result<(), RuntimeError> {
    super::lifeline::die_with_parent();
    match args.transport {
        TransportKind::Iceoryx2 if args.zenoh.is_some() => {
            p.serve(Session::<Split>::start(role, args)?)
        }
        TransportKind::Zenoh => p.serve(Session::<Split>::start(role, args)?),
        TransportKind::Iceoryx2 => p.serve(Session::<Iceoryx>::start(role, args)?),
        TransportKind::Uds => p.serve(Session::<Uds>::start(role, args)?),
    }
}

/// The stream of `kind`, which every run's graph has.
fn stream_of(graph: &Graph, kind: &StreamKind) -> Result<StreamId, RuntimeError> {
    graph
        .streams
        .iter()
        .position(|s| s.kind == *kind)
        .ok_or_else(|| RuntimeError::NoStream(format!("{kind:?}")))
}

impl<Tr: Transport> Session<Tr> {
    /// Joins the run named in `args` as `role`.
    pub fn start(role: Role, args: &ParticipantArgs) -> Result<Self, RuntimeError> {
        let run_id = RunDir::parse_run(&args.run).ok_or_else(|| {
            RuntimeError::Argument(format!(
                "--run {}: a run id is 16 hex digits (see `formation ps`)",
                args.run
            ))
        })?;
        if args.quiet {
            super::be_quiet();
        }
        let runtime = args.runtime_dir.clone().unwrap_or_else(runtime_dir);
        super::run_dir::checked_runtime_dir(&runtime, false)?;
        let dir = RunDir::new(&runtime, run_id);
        let file = dir.scenario_file();
        let bytes = std::fs::read(&file).map_err(|e| RuntimeError::File {
            path: file.display().to_string(),
            problem: format!("cannot read the run's scenario: {e}"),
        })?;
        let scenario = Scenario::from_bytes(&bytes)?;
        let found = scenario.hash();
        if found != args.scenario_hash {
            return Err(RuntimeError::ScenarioMismatch {
                expected: args.scenario_hash.clone(),
                found,
                file: file.display().to_string(),
            });
        }
        let stop = Arc::new(AtomicBool::new(false));
        let (wake, signalled) = std::os::unix::net::UnixStream::pair()?;
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(signal, Arc::clone(&stop))?;
            signal_hook::low_level::pipe::register(signal, wake.try_clone()?)?;
            // SAFETY: the action reads the signal's sender and stores it in an atomic, both
            // async-signal-safe
            unsafe {
                signal_hook_registry::register_sigaction(signal, |info| {
                    SIGNALLED_BY.store(info.si_pid(), std::sync::atomic::Ordering::Relaxed)
                })
            }?;
        }
        let mut roster = Roster::new(scenario.followers.len());
        roster.recorder = !args.no_recorder;
        let remote = args.remote(role, &Graph::new(roster).roles())?;
        let mut session = Self::join(role, dir, scenario, stop, args, remote)?;
        session.signalled = Some(signalled);
        Ok(session)
    }

    /// Joins with an already loaded scenario (the orchestrator's recorder), and for a run
    /// spread over hosts the Zenoh session to use.
    pub fn join(
        role: Role,
        dir: RunDir,
        scenario: Scenario,
        stop: Arc<AtomicBool>,
        args: &ParticipantArgs,
        remote: Option<Remote>,
    ) -> Result<Self, RuntimeError> {
        let mut roster = Roster::new(scenario.followers.len());
        roster.recorder = !args.no_recorder;
        if args.transport == TransportKind::Uds && roster.recorder {
            return Err(RuntimeError::Argument(
                "--transport uds is a benchmark baseline without a recorder: add --no-recorder"
                    .into(),
            ));
        }
        let graph = Graph::new(roster);
        let transport = Tr::open(&Endpoint {
            dir: &dir,
            me: &role.name(),
            participants: graph.roles().len(),
            snapshot_capacity: formation_tasks::limits::snapshot_capacity(
                scenario.followers.len(),
                scenario.obstacles.len(),
            ),
            notify: args.wait.notifies(),
            remote: remote.as_ref(),
            ticks: Some(scenario.ticks()),
        })?;
        let ack = transport.sink(graph.stream(stream_of(&graph, &StreamKind::Ack)?))?;
        let snapshot = match stream_of(&graph, &StreamKind::Snapshot(role)) {
            Ok(id) => Some(transport.sink(graph.stream(id))?),
            Err(_) => None,
        };
        let resume = match &args.resume {
            Some(path) => Some(Resume::read(path)?),
            None => None,
        };
        let ack_index = graph.ack_index(role).unwrap_or(u32::MAX);
        let delays = super::delays::DelayTable::open(&dir)?
            .zip(super::delays::slot_of(&graph.roles(), role));
        // one that may trail the run (the recorder) is woken by nobody and never spins: it
        // sleeps between looks (RECORDER_POLL and longer while nothing comes)
        let (strategy, slice) = if graph.ack_window(role) > 0 {
            (WaitStrategy::Block, RECORDER_POLL)
        } else {
            (args.wait, WAIT_SLICE)
        };
        Ok(Self {
            role,
            wait_limits: WaitLimits {
                warn_after: Duration::from_millis(args.warn_ms.max(1)),
                give_up: Duration::from_secs(args.give_up_s.max(1)),
                strategy,
                spin_budget: Duration::from_micros(args.spin_budget_us),
                slice,
            },
            dir,
            scenario,
            graph,
            transport,
            stop,
            ack,
            snapshot,
            ack_index,
            resume,
            delays,
            signalled: None,
            remote,
        })
    }

    /// The messages of stream `id` for this run.
    pub fn input(&self, id: StreamId) -> Result<Input, RuntimeError> {
        Ok(Input::new(
            self.transport.source(self.graph.stream(id))?,
            self.dir.run_id,
        ))
    }

    /// A publisher on stream `id` that wakes its waiting consumers.
    pub fn output(&self, id: StreamId) -> Result<Box<dyn Sink>, RuntimeError> {
        self.transport.sink(self.graph.stream(id))
    }

    /// A publisher on stream `id` for messages sent outside the tick's order (replays and
    /// stand-ins): it wakes every participant waiting for them ([`formation_tasks::graph::Stream::out_of_order`]).
    pub fn replay_output(&self, id: StreamId) -> Result<Box<dyn Sink>, RuntimeError> {
        self.transport.sink(&self.graph.stream(id).out_of_order())
    }

    /// Runs `f` with this participant's [`Waiter`]. A process of its own that a signal stops
    /// meanwhile leaves at once ([`Session::leave_as_killed`]).
    pub fn with_waiter<R>(
        &self,
        f: impl FnOnce(&Waiter<'_>) -> Result<R, RuntimeError>,
    ) -> Result<R, RuntimeError> {
        let who = self.role.name();
        let result = self
            .transport
            .with_block(|block| f(&Waiter::new(&who, block, &self.stop, self.wait_limits)));
        if matches!(result, Err(RuntimeError::Stopped)) {
            self.leave_as_killed(130);
        }
        result
    }

    /// Ends a participant process that a signal (SIGINT, SIGTERM) stopped without taking down
    /// its ports, as a SIGKILL would: a publisher that closes takes with it what its consumers
    /// have not read yet (its last snapshot, the messages of the ticks the recorder trails by),
    /// and a participant stopped by someone other than the supervisor is restarted from them.
    /// The run's folder and shared memory are removed by whoever made them, once the run ends.
    /// Only for a process of its own (the orchestrator's recorder returns the error).
    fn leave_as_killed(&self, code: i32) {
        if self.signalled.is_some() {
            std::process::exit(code);
        }
    }

    fn send_ack(&self, tick: u64, report: TickReport) -> Result<(), RuntimeError> {
        self.ack.send(&Message::Ack(Ack {
            header: Header::new(self.dir.run_id, tick),
            participant: self.ack_index,
            rejected: report.rejected.min(u64::from(u32::MAX)) as u32,
            compute_ns: report.compute.as_nanos() as u64,
            wait_ns: report.wait.as_nanos() as u64,
        }))
    }

    /// Publishes the resumable state after `tick` (a participant without a snapshot stream,
    /// the recorder, has none).
    pub fn send_snapshot(&self, tick: u64, state: &[u8]) -> Result<(), RuntimeError> {
        match &self.snapshot {
            Some(sink) => sink.send(&Message::Snapshot(Snapshot {
                header: Header::new(self.dir.run_id, tick),
                data: state.to_vec(),
            })),
            None => Ok(()),
        }
    }

    /// The first tick to step: 0, or the one after the resumed snapshot.
    pub fn first_tick(&self) -> u64 {
        self.resume.as_ref().map_or(0, |r| r.tick + 1)
    }

    /// Says READY, then runs `body` with the run's [`Ticks`]: it steps each of them and says
    /// it is done. Then stays until the run ends ([`Session::linger`]).
    pub fn run(
        &self,
        body: impl FnOnce(&mut Ticks<'_, Tr>) -> Result<(), RuntimeError>,
    ) -> Result<(), RuntimeError> {
        self.send_ack(READY, TickReport::default())?;
        let mut last = None;
        let cpu = self.with_waiter(|waiter| {
            let mut ticks = Ticks {
                session: self,
                waiter,
                cpu: CpuMeter::default(),
                owed: (Duration::ZERO, Duration::ZERO),
                last: &mut last,
            };
            body(&mut ticks)?;
            Ok(ticks.cpu)
        })?;
        cpu.write(&self.dir, &self.role.name(), last.unwrap_or(0));
        self.linger();
        // its last messages stay readable until the run's files are removed; ended by its
        // supervisor (its parent: the orchestrator, or the agent of its host) it is done, ended
        // by someone else before its supervisor did it died, as a participant stopped by a
        // signal mid-run does
        let by = SIGNALLED_BY.load(std::sync::atomic::Ordering::Relaxed);
        let by_supervisor = by == 0 || by == nix::unistd::getppid().as_raw();
        self.leave_as_killed(if by_supervisor { 0 } else { 130 });
        Ok(())
    }

    /// Sleeps for the delay a `delay` fault injects into tick `k` ([`super::delays`]), if any;
    /// returns it.
    pub fn injected_delay(&self, k: u64) -> Duration {
        let delay = self
            .delays
            .as_ref()
            .map_or(Duration::ZERO, |(table, slot)| table.get(*slot).at(k));
        if delay > Duration::ZERO {
            std::thread::sleep(delay);
        }
        delay
    }

    /// After the last tick a participant stays until the supervisor ends the run (SIGTERM,
    /// once the clock has every ack of the last tick): a publisher that left earlier would take
    /// with it the messages its consumers have not read yet (a consumer that never read from
    /// it, such as the recorder after a restart, could not read them at all). Without a
    /// supervisor it leaves after the give-up time.
    fn linger(&self) {
        if self.stop.load(std::sync::atomic::Ordering::Relaxed) {
            return;
        }
        let Some(wake) = &self.signalled else {
            return;
        };
        // blocks until SIGINT or SIGTERM writes to the pipe, or the give-up time passes
        use std::os::fd::AsFd;
        let mut fds = [nix::poll::PollFd::new(
            wake.as_fd(),
            nix::poll::PollFlags::POLLIN,
        )];
        let ms = self.wait_limits.give_up.as_millis().min(i32::MAX as u128) as i32;
        let _ = nix::poll::poll(
            &mut fds,
            nix::poll::PollTimeout::try_from(ms).unwrap_or(nix::poll::PollTimeout::MAX),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: ParticipantArgs,
    }

    #[test]
    fn a_command_line_parses_back_into_the_arguments_it_was_made_from() {
        let mut args =
            Cli::parse_from(["p", "--run", "00000000000000ab", "--scenario-hash", "h"]).args;
        let plain = Cli::parse_from(std::iter::once("p".to_string()).chain(args.to_args())).args;
        assert_eq!(plain, args);
        args.runtime_dir = Some("/tmp/x".into());
        args.no_recorder = true;
        args.resume = Some("/tmp/x/r.bin".into());
        args.zenoh = Some("unixsock-stream//tmp/x/z.sock".into());
        args.here = Some("b".into());
        args.zenoh_credentials = Some("/tmp/x/c".into());
        args.placement = "RF1=b".into();
        args.wait = WaitStrategy::Spin;
        args.quiet = true;
        let back = Cli::parse_from(std::iter::once("p".to_string()).chain(args.to_args())).args;
        assert_eq!(back, args);
    }
}
