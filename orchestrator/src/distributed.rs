//! A distributed run: every participant its own process, exchanging state over iceoryx2 in
//! lockstep ticks. The orchestrator writes the run's folder, starts the clock and then the
//! others, and takes part itself as the recorder that writes trajectory.csv.

use crate::supervisor::{bin_dir, Supervisor};
use anyhow::{anyhow, Context, Result};
use ipc_types::{names, Ack, Command, RobotId, RobotState, Scan, Tick, VirtualState};
use serde::Serialize;
use services::record::{Frame, Metrics, Recorder};
use services::runtime::ports::WaitStrategy;
use services::runtime::ports::{fill_all, rejected};
use services::runtime::report::ClockReport;
use services::runtime::run_dir::{new_run_id, RunDir};
use services::runtime::session::TickReport;
use services::runtime::{Input, ParticipantArgs, Role, RuntimeError, Session};
use services::scenario::Scenario;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

/// How long the clock may take to open its ports.
const CLOCK_START: Duration = Duration::from_secs(10);
/// How long participants may take to exit after the last tick.
const FINISH: Duration = Duration::from_secs(10);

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
    /// No progress bar.
    pub quiet: bool,
}

/// `run.json` in the run folder.
#[derive(Debug, Serialize, serde::Deserialize)]
pub struct RunInfo {
    pub run: String,
    pub scenario: String,
    pub pid: u32,
    pub started_unix_s: u64,
    pub participants: Vec<ProcessInfo>,
}

#[derive(Debug, Serialize, serde::Deserialize)]
pub struct ProcessInfo {
    pub name: String,
    pub program: String,
    pub robot: Option<String>,
    pub pid: u32,
}

/// What a distributed run adds to the summary.
#[derive(Debug, Serialize)]
pub struct Outcome {
    pub run: String,
    pub clock: ClockReport,
    /// Messages rejected by every participant: another run's, or of a tick already past.
    pub rejected_messages: u64,
}

/// Runs `s` as one process per participant; writes trajectory.csv into `out`.
pub fn run(
    s: &Scenario,
    out: &Path,
    options: &Options,
    stop: Arc<AtomicBool>,
) -> Result<(Metrics, Outcome)> {
    let dir = RunDir::new(&options.runtime_dir, new_run_id());
    std::fs::create_dir_all(&dir.path)
        .with_context(|| format!("creating {}", dir.path.display()))?;
    let result = run_in(s, out, options, stop, &dir);
    // whatever happened, nothing of the run stays behind
    let cleanup = dir.remove();
    let (metrics, outcome) = result?;
    cleanup.with_context(|| format!("removing {}", dir.path.display()))?;
    Ok((metrics, outcome))
}

fn run_in(
    s: &Scenario,
    out: &Path,
    options: &Options,
    stop: Arc<AtomicBool>,
    dir: &RunDir,
) -> Result<(Metrics, Outcome)> {
    std::fs::write(dir.scenario_file(), s.to_bytes())?;
    let hash = s.hash();
    let common = vec![
        "--run".to_string(),
        dir.run.clone(),
        "--runtime-dir".to_string(),
        options.runtime_dir.display().to_string(),
        "--scenario-hash".to_string(),
        hash.clone(),
        "--give-up-s".to_string(),
        options.give_up_s.to_string(),
        "--wait".to_string(),
        options.wait.name().to_string(),
        "--spin-budget-us".to_string(),
        options.spin_budget_us.to_string(),
    ];
    let bins = bin_dir()?;
    let mut supervisor = Supervisor::default();
    let roster = services::runtime::Roster::new(s.followers.len());
    for role in roster.processes() {
        let Some(program) = role.binary() else {
            continue;
        };
        let mut args = common.clone();
        match role {
            Role::Virtual(i) | Role::Follower(i) => {
                args.extend(["--index".to_string(), i.to_string()]);
            }
            Role::Clock => {
                if let Some(speedup) = options.realtime {
                    args.extend(["--realtime".to_string(), speedup.to_string()]);
                }
            }
            _ => {}
        }
        let is_clock = role == Role::Clock;
        let stdout = if is_clock {
            Stdio::piped()
        } else {
            Stdio::null()
        };
        let p = supervisor.spawn(role, &bins.join(program), &args, stdout)?;
        if is_clock {
            let stdout = p.child.stdout.take().context("clock stdout")?;
            wait_for_ready(stdout, &mut supervisor)?;
        }
    }
    write_run_info(dir, s, &supervisor)?;
    tracing::info!(
        "run {} of {}: {} processes started ({})",
        dir.run,
        s.name,
        supervisor.children.len(),
        supervisor
            .children
            .iter()
            .map(|p| format!("{} pid {}", p.role.name(), p.pid()))
            .collect::<Vec<_>>()
            .join(", ")
    );

    let args = ParticipantArgs {
        run: dir.run.clone(),
        runtime_dir: Some(options.runtime_dir.clone()),
        scenario_hash: hash,
        warn_ms: 2000,
        give_up_s: options.give_up_s,
        wait: options.wait,
        spin_budget_us: options.spin_budget_us,
    };
    let csv: Option<Box<dyn std::io::Write>> = if options.trajectory {
        let path = out.join("trajectory.csv");
        let f =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        Some(Box::new(std::io::BufWriter::with_capacity(1 << 20, f)))
    } else {
        None
    };
    let mut recorder =
        Recorder::new(s, csv)?.with_sink(crate::run::recording(options.record.as_deref(), s)?);
    let recorder_rejected = record(
        s,
        dir,
        stop,
        &args,
        &mut supervisor,
        &mut recorder,
        options.quiet,
    )
    .map_err(|e| match e {
        RuntimeError::Stopped => anyhow!("interrupted"),
        e => anyhow!(e),
    })?;
    let metrics = recorder.finish()?;
    if !supervisor.wait_all(FINISH) {
        return Err(anyhow!(
            "participants still running {FINISH:?} after the last tick"
        ));
    }
    supervisor.check()?;
    let mut clock: ClockReport = serde_json::from_str(
        &std::fs::read_to_string(dir.clock_file()).context("reading the clock's report")?,
    )?;
    // the recorder's last ack went out before its final count
    if let Some(r) = clock.participants.get_mut("recorder") {
        r.rejected = recorder_rejected;
    }
    let rejected_messages = clock.participants.values().map(|p| p.rejected).sum();
    Ok((
        metrics,
        Outcome {
            run: dir.run.clone(),
            clock,
            rejected_messages,
        },
    ))
}

/// Waits for the clock's "ready" line: from then on its subscribers exist.
fn wait_for_ready(stdout: std::process::ChildStdout, supervisor: &mut Supervisor) -> Result<()> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let start = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(line) if line.trim() == "ready" => return Ok(()),
            Ok(line) => {
                supervisor.check()?;
                return Err(anyhow!(
                    "the clock did not start (it said {:?})",
                    line.trim()
                ));
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                supervisor.check()?;
                if start.elapsed() > CLOCK_START {
                    return Err(anyhow!(
                        "the clock did not open its ports within {CLOCK_START:?}"
                    ));
                }
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                supervisor.check()?;
                return Err(anyhow!("the clock closed its output before it was ready"));
            }
        }
    }
}

fn write_run_info(dir: &RunDir, s: &Scenario, supervisor: &Supervisor) -> Result<()> {
    let info = RunInfo {
        run: dir.run.clone(),
        scenario: s.name.clone(),
        pid: std::process::id(),
        started_unix_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        participants: supervisor
            .children
            .iter()
            .map(|p| ProcessInfo {
                name: p.role.name(),
                program: p.role.binary().unwrap_or("formation").to_string(),
                robot: p.role.robot().map(|r| r.name()),
                pid: p.pid(),
            })
            .collect(),
    };
    std::fs::write(dir.run_file(), serde_json::to_string_pretty(&info)?)?;
    Ok(())
}

/// Every input of the recorder, and the slots for one tick's messages.
struct Feeds {
    states: Vec<Input<RobotState>>,
    commands: Vec<Input<Command>>,
    virtuals: Vec<Input<VirtualState>>,
    scans: Vec<Input<Scan>>,
    tick: Input<Tick>,
    acks: Input<Ack>,
    got: TickMessages,
}

/// One tick's messages, in [`Frame`] order.
#[derive(Default)]
struct TickMessages {
    states: Vec<Option<RobotState>>,
    commands: Vec<Option<Command>>,
    virtuals: Vec<Option<VirtualState>>,
    scans: Vec<Option<Scan>>,
    tick: Option<Tick>,
}

impl Feeds {
    fn open(session: &Session, followers: u32) -> Result<Self, RuntimeError> {
        let run = &session.dir.run;
        let physical: Vec<String> = std::iter::once(RobotId::leader())
            .chain((1..=followers).map(RobotId::follower))
            .map(|id| id.name())
            .collect();
        let virtuals: Vec<String> = (1..=followers)
            .map(|i| RobotId::virtual_robot(i).name())
            .collect();
        let n = followers as usize;
        Ok(Self {
            states: physical
                .iter()
                .map(|r| session.input(&names::state(run, r)))
                .collect::<Result<_, _>>()?,
            commands: physical
                .iter()
                .map(|r| session.input(&names::command(run, r)))
                .collect::<Result<_, _>>()?,
            virtuals: virtuals
                .iter()
                .map(|r| session.input(&names::virtual_state(run, r)))
                .collect::<Result<_, _>>()?,
            scans: physical[1..]
                .iter()
                .map(|r| session.input(&names::scan(run, r)))
                .collect::<Result<_, _>>()?,
            tick: session.input(&names::tick(run))?,
            acks: session.input(&names::ack(run))?,
            got: TickMessages {
                states: vec![None; n + 1],
                commands: vec![None; n + 1],
                virtuals: vec![None; n],
                scans: vec![None; n],
                tick: None,
            },
        })
    }

    fn clear(&mut self) {
        let g = &mut self.got;
        g.states.iter_mut().for_each(|x| *x = None);
        g.commands.iter_mut().for_each(|x| *x = None);
        g.virtuals.iter_mut().for_each(|x| *x = None);
        g.scans.iter_mut().for_each(|x| *x = None);
        g.tick = None;
    }

    fn fill(&mut self, k: u64) -> Result<bool, RuntimeError> {
        let g = &mut self.got;
        Ok(fill_all(&mut g.states, &mut self.states, k)?
            & fill_all(&mut g.commands, &mut self.commands, k)?
            & fill_all(&mut g.virtuals, &mut self.virtuals, k)?
            & fill_all(&mut g.scans, &mut self.scans, k)?
            & self.tick.fill(&mut g.tick, k)?)
    }

    fn rejected(&self) -> u64 {
        rejected(&self.states)
            + rejected(&self.commands)
            + rejected(&self.virtuals)
            + rejected(&self.scans)
            + self.tick.rejected
            + self.acks.rejected
    }
}

/// The recorder's tick loop: every message of each tick into the recorder, then an ack.
/// Returns the messages it rejected.
fn record(
    s: &Scenario,
    dir: &RunDir,
    stop: Arc<AtomicBool>,
    args: &ParticipantArgs,
    supervisor: &mut Supervisor,
    recorder: &mut Recorder<'_>,
    quiet: bool,
) -> Result<u64, RuntimeError> {
    let session = Session::join(Role::Recorder, dir.clone(), s.clone(), stop.clone(), args)?;
    let mut feeds = Feeds::open(&session, s.followers.len() as u32)?;
    let mut progress = crate::progress::Progress::new(&s.name, s.ticks(), quiet);
    let mut acks = Vec::new();
    let mut io_error = None;
    session
        .run_ticks(|k, waiter| {
            feeds.clear();
            let wait = waiter.until(&|| format!("every message of tick {k}"), || {
                supervisor
                    .check()
                    .map_err(|e| RuntimeError::Other(e.to_string()))?;
                if stop.load(Ordering::Relaxed) {
                    return Err(RuntimeError::Stopped);
                }
                feeds.fill(k)
            })?;
            let start = Instant::now();
            acks.clear();
            feeds.acks.drain(|a| acks.push(a))?;
            let g = &feeds.got;
            let states: Vec<RobotState> = g.states.iter().flatten().copied().collect();
            let commands: Vec<Command> = g.commands.iter().flatten().copied().collect();
            let virtuals: Vec<VirtualState> = g.virtuals.iter().flatten().copied().collect();
            let scans: Vec<Scan> = g.scans.iter().flatten().copied().collect();
            if let Err(e) = recorder.record(&Frame {
                tick: k,
                states: &states,
                virtuals: &virtuals,
                commands: &commands,
                clock: g.tick.as_ref(),
                scans: &scans,
                acks: &acks,
            }) {
                io_error = Some(e);
                return Err(RuntimeError::Other("writing the run's files failed".into()));
            }
            progress.set(k + 1);
            Ok(TickReport {
                wait,
                compute: start.elapsed(),
                rejected: feeds.rejected(),
            })
        })
        .map_err(|e| match io_error.take() {
            Some(io) => RuntimeError::Io(io),
            None => e,
        })?;
    Ok(feeds.rejected())
}
