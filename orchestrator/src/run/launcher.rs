//! Starts a run's participant programs with the right arguments, at the beginning or again
//! after a crash (with `--resume`), and keeps `run.json` (who runs, with pids) up to date.

use crate::hosts::Hosts;
use crate::run::faults::FaultSpec;
use crate::run::pinning::{CorePlan, PinnedHere};
use crate::run::supervisor::{bin_dir, Supervisor};
use anyhow::{anyhow, bail, Context, Result};
use formation_runtime::delays::{slot_of, Delay, DelayTable};
use formation_runtime::iceoryx::CLOCK_START_ATTEMPTS;
use formation_runtime::identity::Identity;
use formation_runtime::session::Resume;
use formation_runtime::{ParticipantArgs, RunDir};
use formation_tasks::Role;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::Stdio;
use std::rc::Rc;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// How long the clock may take to open its ports, at least (a stopped clock is waited for as
/// long as its peers wait, `--give-up`).
const CLOCK_START: Duration = Duration::from_secs(10);

/// `run.json` in the run folder.
#[derive(Debug, Serialize, Deserialize)]
pub struct RunInfo {
    pub run: String,
    pub scenario: String,
    /// The orchestrator: pid, start time and program.
    #[serde(flatten)]
    pub orchestrator: Identity,
    pub started_unix_s: u64,
    pub participants: Vec<ProcessInfo>,
    /// Participants left to an external program (`--external`): started by nobody here.
    #[serde(default)]
    pub external: Vec<String>,
}

/// One participant process, as it was started: nobody signals the pid unless it is still this
/// process ([`Identity::signal`]).
#[derive(Debug, Serialize, Deserialize)]
pub struct ProcessInfo {
    /// The host it runs on, when not the orchestrator's (its pid is that host's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host: Option<String>,
    pub name: String,
    pub program: String,
    pub robot: Option<String>,
    #[serde(flatten)]
    pub identity: Identity,
}

/// Everything needed to start a participant of one run.
pub struct Launcher {
    pub dir: RunDir,
    scenario: String,
    bins: PathBuf,
    /// The arguments every participant of the run shares.
    base: ParticipantArgs,
    /// The other hosts of a run spread over several.
    pub hosts: Option<Rc<Hosts>>,
    realtime: Option<f64>,
    faults: Vec<FaultSpec>,
    dt: f64,
    started: u64,
    /// How long the clock may take to be ready.
    clock_start: Duration,
    /// Participants killed while they started, for the fault records.
    start_kills: std::cell::RefCell<Vec<(Role, std::process::ExitStatus)>>,
    /// Participants an external program plays: never started here.
    external: Vec<Role>,
    /// Who runs on which CPU (`--pin`), and the orchestrator pinned to its own until the run
    /// ends.
    pinning: Option<(CorePlan, PinnedHere)>,
    /// The run's step delays on this host, and every process of the run in slot order.
    delays: Option<(DelayTable, Vec<Role>)>,
}

impl Launcher {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        dir: RunDir,
        scenario: &str,
        base: ParticipantArgs,
        hosts: Option<Rc<Hosts>>,
        realtime: Option<f64>,
        faults: Vec<FaultSpec>,
        dt: f64,
        give_up: Duration,
    ) -> Result<Self> {
        Ok(Self {
            dir,
            scenario: scenario.to_string(),
            bins: bin_dir()?,
            base,
            hosts,
            realtime,
            faults,
            dt,
            started: unix_now_s(),
            clock_start: CLOCK_START.max(give_up),
            start_kills: std::cell::RefCell::new(Vec::new()),
            external: Vec::new(),
            pinning: None,
            delays: None,
        })
    }

    /// Keeps the run's step delays in `table` (slots in the order of `roles`), with the
    /// delays of the run's `delay` faults for the participants on this host set now.
    pub fn with_delays(mut self, table: DelayTable, roles: Vec<Role>) -> Self {
        for role in &roles {
            let d = self.delay(*role);
            let home = self.hosts.as_ref().is_none_or(|h| h.away(*role).is_none());
            if d.ms > 0 && home {
                if let Some(slot) = slot_of(&roles, *role) {
                    table.set(slot, d);
                }
            }
        }
        self.delays = Some((table, roles));
        self
    }

    /// Delays each step of `role` from now on as `d` says (a live `delay` fault), on its host.
    pub fn set_delay(&self, role: Role, d: Delay) -> Result<()> {
        if let Some(hosts) = self.hosts.as_ref().filter(|h| h.away(role).is_some()) {
            return hosts.delay(role, d);
        }
        let (table, roles) = self
            .delays
            .as_ref()
            .context("this run has no table of delays")?;
        let slot =
            slot_of(roles, role).with_context(|| format!("no participant {}", role.name()))?;
        table.set(slot, d);
        Ok(())
    }

    /// Seconds a participant of the run waits for a silent peer (`--give-up`).
    pub fn give_up_s(&self) -> u64 {
        self.base.give_up_s
    }

    /// Pins every process this launcher starts here to its CPU in `plan`, and this thread (the
    /// recorder, and the threads it starts) to the recorder's until the launcher is dropped.
    pub fn with_pinning(mut self, plan: CorePlan) -> Result<Self> {
        let here = plan
            .cpu(Role::Recorder)
            .context("the plan has no CPU for the recorder")?;
        tracing::info!("pinned: {}", plan.describe());
        self.pinning = Some((plan, PinnedHere::to(here)?));
        Ok(self)
    }

    fn cpu(&self, role: Role) -> Option<usize> {
        self.pinning.as_ref().and_then(|(plan, _)| plan.cpu(role))
    }

    /// Leaves `external` to an external program: [`Launcher::spawn`] starts none of them.
    pub fn with_external(mut self, external: Vec<Role>) -> Self {
        self.external = external;
        self
    }

    /// The ticks of the run's kills and stops (after the first): each goes out between its
    /// tick and the one before, so the clock starts it only once the recorder has acked the
    /// tick before (`--sync-at`).
    pub fn sync_ticks(&self) -> std::collections::BTreeSet<u64> {
        self.faults
            .iter()
            .filter(|f| f.is_signal() && f.tick > 0)
            .map(|f| f.tick)
            .collect()
    }

    /// The step delay the run's faults inject into `role`.
    fn delay(&self, role: Role) -> Delay {
        self.faults
            .iter()
            .filter(|f| f.target == role)
            .find_map(|f| f.delay(self.dt))
            .unwrap_or_default()
    }

    /// Starts `role` (resuming from `resume` if given) on its host and, for the clock, waits
    /// until its ports are open.
    pub fn spawn(
        &self,
        supervisor: &mut Supervisor,
        role: Role,
        resume: Option<Resume>,
    ) -> Result<()> {
        self.spawn_with(supervisor, role, resume, false)
    }

    /// [`Launcher::spawn`] of the clock of a fork: resumed, it still waits for everyone's
    /// READY before its first tick, since they start after it.
    pub fn spawn_fork_clock(&self, supervisor: &mut Supervisor, resume: Resume) -> Result<()> {
        self.spawn_with(supervisor, Role::Clock, Some(resume), true)
    }

    fn spawn_with(
        &self,
        supervisor: &mut Supervisor,
        role: Role,
        resume: Option<Resume>,
        await_ready: bool,
    ) -> Result<()> {
        let Some(program) = role.binary() else {
            return Ok(());
        };
        if self.external.contains(&role) {
            // an external program attaches by itself, and resumes from the resume file
            let path = resume
                .map(|r| write_resume(&self.dir, role, &r))
                .transpose()?;
            tracing::info!(
                "{} is external: waiting for a program to attach",
                role.name()
            );
            crate::run::external::want(&self.dir, role, path.as_deref())
                .with_context(|| format!("asking for a program to play {}", role.name()))?;
            return self.write_run_info(supervisor);
        }
        if let Some(hosts) = self.hosts.as_ref().filter(|h| h.away(role).is_some()) {
            supervisor.spawn_away(role, hosts, self.delay(role), resume)?;
            return self.write_run_info(supervisor);
        }
        let mut args = command_line(&self.dir, &self.base, role, resume)?;
        if role == Role::Clock {
            if let Some(speedup) = self.realtime {
                args.extend(["--realtime".to_string(), speedup.to_string()]);
            }
            // the recorder injects a kill or stop between its tick and the one before
            let sync: Vec<String> = self.sync_ticks().iter().map(u64::to_string).collect();
            if !sync.is_empty() {
                args.extend(["--sync-at".to_string(), sync.join(",")]);
            }
            if await_ready {
                args.push("--await-ready".to_string());
            }
        }
        if role != Role::Clock {
            supervisor.spawn(
                role,
                &self.bins.join(program),
                &args,
                Stdio::null(),
                self.cpu(role),
            )?;
            return self.write_run_info(supervisor);
        }
        // the clock: started again if it is killed before it is ready
        let mut last = None;
        for _ in 0..CLOCK_START_ATTEMPTS {
            let p = supervisor.spawn(
                role,
                &self.bins.join(program),
                &args,
                Stdio::piped(),
                self.cpu(role),
            )?;
            let stdout = p.take_stdout().context("clock stdout")?;
            self.write_run_info(supervisor)?;
            match wait_for_ready(stdout, supervisor, self.clock_start)? {
                ClockStart::Ready => return Ok(()),
                ClockStart::Killed(status) => {
                    tracing::warn!(
                        "the clock was killed while it started ({status}); starting it again"
                    );
                    supervisor.forget(role);
                    self.start_kills.borrow_mut().push((role, status));
                    last = Some(status);
                }
            }
        }
        let last = last.map_or(String::new(), |s| format!(" (the last time: {s})"));
        bail!("the clock was killed {CLOCK_START_ATTEMPTS} times while it started{last}")
    }

    /// Participants killed while they started, and started again, since the last call.
    pub fn take_start_kills(&self) -> Vec<(Role, std::process::ExitStatus)> {
        std::mem::take(&mut self.start_kills.borrow_mut())
    }

    /// Rewrites run.json with the processes now running.
    pub fn write_run_info(&self, supervisor: &Supervisor) -> Result<()> {
        write_run_info(
            &self.dir,
            &self.scenario,
            self.started,
            supervisor,
            &self.external,
        )
    }
}

/// Writes `resume` into run `dir` for `role` to start from; the file's path.
fn write_resume(dir: &RunDir, role: Role, resume: &Resume) -> Result<PathBuf> {
    let path = dir.path.join(format!("resume-{}.bin", role.name()));
    resume
        .write(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The arguments `role` of run `dir` starts with (the clock's own come on top): the run's
/// shared `base`, the snapshot to `resume` from (written into the run's folder), and its index.
pub fn command_line(
    dir: &RunDir,
    base: &ParticipantArgs,
    role: Role,
    resume: Option<Resume>,
) -> Result<Vec<String>> {
    let args = ParticipantArgs {
        resume: resume.map(|r| write_resume(dir, role, &r)).transpose()?,
        ..base.clone()
    };
    let mut line = args.to_args();
    if let Role::Virtual(i) | Role::Follower(i) = role {
        line.extend(["--index".to_string(), i.to_string()]);
    }
    Ok(line)
}

/// Seconds since the Unix epoch (a run's start in run.json).
pub fn unix_now_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// Writes run.json of run `dir` (of scenario `scenario`, started at `started` Unix seconds):
/// this process, the processes of `supervisor` as they were started, and the participants
/// `external` programs take the place of.
pub fn write_run_info(
    dir: &RunDir,
    scenario: &str,
    started: u64,
    supervisor: &Supervisor,
    external: &[Role],
) -> Result<()> {
    let info = RunInfo {
        run: dir.run.clone(),
        scenario: scenario.to_string(),
        orchestrator: Identity::record(std::process::id()),
        started_unix_s: started,
        participants: supervisor
            .children
            .iter()
            .map(|p| ProcessInfo {
                host: p.host().map(str::to_string),
                name: p.role.name(),
                program: p.role.binary().unwrap_or("formation").to_string(),
                robot: p.role.robot().map(|r| r.name()),
                identity: p.identity.clone(),
            })
            .collect(),
        external: external.iter().map(|r| r.name()).collect(),
    };
    let tmp = dir.run_file().with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&info)?)?;
    std::fs::rename(&tmp, dir.run_file())?;
    Ok(())
}

/// How a start of the clock went.
enum ClockStart {
    Ready,
    /// Killed by a signal before it was ready (by a fault, or anyone else).
    Killed(std::process::ExitStatus),
}

/// How the clock's exit while it started is taken: a signal someone sent is a kill to recover
/// from, an exit code or a crash ([`crate::run::supervisor::failed_by_itself`]) the clock's own
/// error.
fn exited(status: std::process::ExitStatus) -> Result<ClockStart> {
    if status.code().is_some() {
        Err(anyhow!("the clock exited with {status} while it started"))
    } else if crate::run::supervisor::failed_by_itself(status) {
        Err(anyhow!(
            "the clock failed by itself ({status}) while it started"
        ))
    } else {
        Ok(ClockStart::Killed(status))
    }
}

/// Waits for the clock's "ready" line (from then on its subscribers exist), at most `limit`.
fn wait_for_ready(
    stdout: std::process::ChildStdout,
    supervisor: &mut Supervisor,
    limit: Duration,
) -> Result<ClockStart> {
    let (tx, rx) = mpsc::channel();
    std::thread::Builder::new()
        .name("clock-ready".into())
        .spawn(move || {
            let mut line = String::new();
            let _ = BufReader::new(stdout).read_line(&mut line);
            let _ = tx.send(line);
        })
        .context("starting a thread to read the clock's output (the user's process limit?)")?;
    let start = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_millis(20)) {
            Ok(line) if line.trim() == "ready" => return Ok(ClockStart::Ready),
            // its output ended: it is exiting; how it exits says what to do
            Ok(_) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                return match supervisor.wait_exit(Role::Clock, Duration::from_secs(2)) {
                    Some(status) => exited(status),
                    None => Err(anyhow!("the clock closed its output before it was ready")),
                };
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if let Some(status) = supervisor.exit_status(Role::Clock) {
                    return exited(status);
                }
                if start.elapsed() > limit {
                    return Err(anyhow!("the clock did not open its ports within {limit:?}"));
                }
            }
        }
    }
}
