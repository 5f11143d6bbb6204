//! `formation fault <run> <kill|stop|cont> <participant>`: a fault against a live run. The
//! run's orchestrator notices a killed participant and restarts it, as for `--fault`.

use crate::launcher::RunInfo;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use nix::sys::signal::Signal;
use services::runtime::run_dir::{list_runs, RunDir};
use std::path::Path;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Action {
    /// SIGKILL: the supervisor restarts it from its last snapshot.
    Kill,
    /// SIGSTOP: the run waits for it.
    Stop,
    /// SIGCONT after a stop.
    Cont,
}

#[derive(Args, Debug)]
pub struct FaultArgs {
    /// Run id (see `formation ps`); a unique prefix is enough.
    pub run: String,
    pub action: Action,
    /// clock, world, RL, RV1, RF1, …
    pub participant: String,
}

pub fn main(args: FaultArgs, runtime_dir: &Path) -> Result<()> {
    let runs: Vec<RunDir> = list_runs(runtime_dir)
        .into_iter()
        .filter(|r| r.run.starts_with(&args.run))
        .collect();
    let dir = match runs.as_slice() {
        [one] => one,
        [] => bail!(
            "no run {} in {} (see `formation ps`)",
            args.run,
            runtime_dir.display()
        ),
        _ => bail!(
            "{} matches {} runs: give more of the id",
            args.run,
            runs.len()
        ),
    };
    if !dir.is_live() {
        bail!(
            "run {} is not live (its orchestrator is gone): nothing to inject; `formation clean` \
             removes what it left",
            dir.run
        );
    }
    let info: RunInfo = serde_json::from_str(
        &std::fs::read_to_string(dir.run_file())
            .with_context(|| format!("reading {}", dir.run_file().display()))?,
    )?;
    let Some(p) = info
        .participants
        .iter()
        .find(|p| p.name == args.participant)
    else {
        let names: Vec<&str> = info.participants.iter().map(|p| p.name.as_str()).collect();
        bail!(
            "run {} has no participant {} ({})",
            dir.run,
            args.participant,
            names.join(", ")
        );
    };
    if let Some(host) = &p.host {
        bail!(
            "{} of run {} runs on host {host}: inject a fault there with `formation run … \
             --fault`, or signal its pid {} on that host",
            p.name,
            dir.run,
            p.identity.pid
        );
    }
    let signal = match args.action {
        Action::Kill => Signal::SIGKILL,
        Action::Stop => Signal::SIGSTOP,
        Action::Cont => Signal::SIGCONT,
    };
    p.identity
        .signal(signal as i32)
        .with_context(|| format!("signalling {} of run {}", p.name, dir.run))?;
    crate::say!(
        "sent {signal} to {} (pid {}) of run {}",
        p.name,
        p.identity.pid,
        dir.run
    );
    Ok(())
}
