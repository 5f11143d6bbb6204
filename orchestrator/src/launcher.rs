//! Starts a run's participant programs with the right arguments, at the beginning or again
//! after a crash (with `--resume`), and keeps `run.json` (who runs, with pids) up to date.

use crate::faults::FaultSpec;
use crate::supervisor::{bin_dir, Supervisor};
use anyhow::{anyhow, Context, Result};
use serde::{Deserialize, Serialize};
use services::runtime::identity::Identity;
use services::runtime::{Role, RunDir};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// How long the clock may take to open its ports.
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
}

/// One participant process, as it was started: nobody signals the pid unless it is still this
/// process ([`Identity::signal`]).
#[derive(Debug, Serialize, Deserialize)]
pub struct ProcessInfo {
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
    common: Vec<String>,
    realtime: Option<f64>,
    faults: Vec<FaultSpec>,
    dt: f64,
    started: u64,
}

impl Launcher {
    pub fn new(
        dir: RunDir,
        scenario: &str,
        common: Vec<String>,
        realtime: Option<f64>,
        faults: Vec<FaultSpec>,
        dt: f64,
    ) -> Result<Self> {
        Ok(Self {
            dir,
            scenario: scenario.to_string(),
            bins: bin_dir()?,
            common,
            realtime,
            faults,
            dt,
            started: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0),
        })
    }

    /// Starts `role` (resuming from `resume` if given) and, for the clock, waits until its
    /// ports are open.
    pub fn spawn(
        &self,
        supervisor: &mut Supervisor,
        role: Role,
        resume: Option<&Path>,
    ) -> Result<()> {
        let Some(program) = role.binary() else {
            return Ok(());
        };
        let mut args = self.common.clone();
        match role {
            Role::Virtual(i) | Role::Follower(i) => {
                args.extend(["--index".to_string(), i.to_string()])
            }
            Role::Clock => {
                if let Some(speedup) = self.realtime {
                    args.extend(["--realtime".to_string(), speedup.to_string()]);
                }
            }
            _ => {}
        }
        for f in self.faults.iter().filter(|f| f.target == role) {
            args.extend(f.delay_args(self.dt));
        }
        if let Some(path) = resume {
            args.extend(["--resume".to_string(), path.display().to_string()]);
        }
        let is_clock = role == Role::Clock;
        let stdout = if is_clock {
            Stdio::piped()
        } else {
            Stdio::null()
        };
        let p = supervisor.spawn(role, &self.bins.join(program), &args, stdout)?;
        if is_clock {
            let stdout = p.child.stdout.take().context("clock stdout")?;
            wait_for_ready(stdout, supervisor)?;
        }
        self.write_run_info(supervisor)
    }

    /// Rewrites run.json with the processes now running.
    pub fn write_run_info(&self, supervisor: &Supervisor) -> Result<()> {
        let info = RunInfo {
            run: self.dir.run.clone(),
            scenario: self.scenario.clone(),
            orchestrator: Identity::record(std::process::id()),
            started_unix_s: self.started,
            participants: supervisor
                .children
                .iter()
                .map(|p| ProcessInfo {
                    name: p.role.name(),
                    program: p.role.binary().unwrap_or("formation").to_string(),
                    robot: p.role.robot().map(|r| r.name()),
                    identity: p.identity.clone(),
                })
                .collect(),
        };
        let tmp = self.dir.run_file().with_extension("json.tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(&info)?)?;
        std::fs::rename(&tmp, self.dir.run_file())?;
        Ok(())
    }
}

/// An error if the clock being started has exited (others may die meanwhile: that is the
/// recovery's business, not the clock's start).
fn clock_alive(supervisor: &mut Supervisor) -> Result<()> {
    match supervisor.exit_status(Role::Clock) {
        Some(status) => Err(anyhow!("the clock exited with {status} while starting")),
        None => Ok(()),
    }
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
        match rx.recv_timeout(Duration::from_millis(20)) {
            Ok(line) if line.trim() == "ready" => return Ok(()),
            Ok(line) => {
                clock_alive(supervisor)?;
                return Err(anyhow!(
                    "the clock did not start (it said {:?})",
                    line.trim()
                ));
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                clock_alive(supervisor)?;
                if start.elapsed() > CLOCK_START {
                    return Err(anyhow!(
                        "the clock did not open its ports within {CLOCK_START:?}"
                    ));
                }
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                clock_alive(supervisor)?;
                return Err(anyhow!("the clock closed its output before it was ready"));
            }
        }
    }
}
