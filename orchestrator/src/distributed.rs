//! A distributed run: every participant its own process, exchanging state over iceoryx2 in
//! lockstep ticks. The orchestrator writes the run's folder, starts the clock and then the
//! others, and takes part itself as the recorder that writes trajectory.csv.

use crate::supervisor::{bin_dir, Supervisor};
use anyhow::{anyhow, Context, Result};
use ipc_types::{names, Command, RobotId, RobotState, VirtualState};
use serde::Serialize;
use services::record::{Frame, Metrics, Recorder};
use services::runtime::ports::WaitStrategy;
use services::runtime::report::ClockReport;
use services::runtime::run_dir::{new_run_id, RunDir};
use services::runtime::session::TickReport;
use services::runtime::{ParticipantArgs, Role, RuntimeError, Session};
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
    let mut recorder = Recorder::new(s, csv)?;
    let recorder_rejected =
        record(s, dir, stop, &args, &mut supervisor, &mut recorder).map_err(|e| match e {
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

/// The recorder's tick loop: every state, virtual state and command of each tick into the
/// recorder, then an ack. Returns the messages it rejected.
fn record(
    s: &Scenario,
    dir: &RunDir,
    stop: Arc<AtomicBool>,
    args: &ParticipantArgs,
    supervisor: &mut Supervisor,
    recorder: &mut Recorder<'_>,
) -> Result<u64, RuntimeError> {
    let session = Session::join(Role::Recorder, dir.clone(), s.clone(), stop.clone(), args)?;
    let run = &dir.run;
    let n = s.followers.len() as u32;
    let physical: Vec<RobotId> = std::iter::once(RobotId::leader())
        .chain((1..=n).map(RobotId::follower))
        .collect();
    let mut states = physical
        .iter()
        .map(|id| session.input::<RobotState>(&names::state(run, &id.name())))
        .collect::<Result<Vec<_>, _>>()?;
    let mut commands = physical
        .iter()
        .map(|id| session.input::<Command>(&names::command(run, &id.name())))
        .collect::<Result<Vec<_>, _>>()?;
    let mut virtuals = (1..=n)
        .map(|i| {
            session.input::<VirtualState>(&names::virtual_state(
                run,
                &RobotId::virtual_robot(i).name(),
            ))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut st: Vec<Option<RobotState>> = vec![None; physical.len()];
    let mut cm: Vec<Option<Command>> = vec![None; physical.len()];
    let mut vs: Vec<Option<VirtualState>> = vec![None; n as usize];
    let mut frame_states = Vec::with_capacity(physical.len());
    let mut frame_commands = Vec::with_capacity(physical.len());
    let mut frame_virtuals = Vec::with_capacity(n as usize);
    let mut io_error = None;
    let rejected = |a: &[services::runtime::Input<RobotState>],
                    b: &[services::runtime::Input<Command>],
                    c: &[services::runtime::Input<VirtualState>]| {
        a.iter().map(|i| i.rejected).sum::<u64>()
            + b.iter().map(|i| i.rejected).sum::<u64>()
            + c.iter().map(|i| i.rejected).sum::<u64>()
    };
    session
        .run_ticks(|k, waiter| {
            st.iter_mut().for_each(|x| *x = None);
            cm.iter_mut().for_each(|x| *x = None);
            vs.iter_mut().for_each(|x| *x = None);
            let wait = waiter.until(&|| format!("every state and command of tick {k}"), || {
                supervisor
                    .check()
                    .map_err(|e| RuntimeError::Other(e.to_string()))?;
                if stop.load(Ordering::Relaxed) {
                    return Err(RuntimeError::Stopped);
                }
                let mut all = true;
                for (slot, input) in st.iter_mut().zip(states.iter_mut()) {
                    all &= input.fill(slot, k)?;
                }
                for (slot, input) in cm.iter_mut().zip(commands.iter_mut()) {
                    all &= input.fill(slot, k)?;
                }
                for (slot, input) in vs.iter_mut().zip(virtuals.iter_mut()) {
                    all &= input.fill(slot, k)?;
                }
                Ok(all)
            })?;
            let start = Instant::now();
            frame_states.clear();
            frame_states.extend(st.iter().flatten());
            frame_commands.clear();
            frame_commands.extend(cm.iter().flatten());
            frame_virtuals.clear();
            frame_virtuals.extend(vs.iter().flatten());
            if let Err(e) = recorder.record(&Frame {
                tick: k,
                states: &frame_states,
                virtuals: &frame_virtuals,
                commands: &frame_commands,
            }) {
                io_error = Some(e);
                return Err(RuntimeError::Other("writing trajectory.csv failed".into()));
            }
            Ok(TickReport {
                wait,
                compute: start.elapsed(),
                rejected: rejected(&states, &commands, &virtuals),
            })
        })
        .map_err(|e| match io_error.take() {
            Some(io) => RuntimeError::Io(io),
            None => e,
        })?;
    Ok(rejected(&states, &commands, &virtuals))
}
