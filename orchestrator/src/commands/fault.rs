//! `formation fault <run> <fault>`: a fault against a live run, now. The run's orchestrator
//! injects it through its control socket ([`crate::run::control`]) at the tick the run is at, as it
//! would a `--fault` of that tick: it is recorded in the run's summary, and a killed
//! participant is restarted, the run's bytes unchanged. This command signals nothing itself.

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use formation_runtime::run_dir::{list_runs, RunDir};
use std::path::Path;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Action {
    /// SIGKILL: the supervisor restarts it from its last snapshot.
    Kill,
    /// SIGSTOP until `cont`: the run waits for it (its peers give up after --give-up).
    Stop,
    /// SIGCONT after a stop.
    Cont,
}

#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  formation fault 3f2a kill:RF1\n  formation fault 3f2a \
                        stop:RL+2s\n  formation fault 3f2a delay:RV2+1s=30ms\n  formation fault \
                        3f2a stop RL   (then: formation fault 3f2a cont RL)"
)]
pub struct FaultArgs {
    /// Run id (see `formation ps`); a unique prefix is enough.
    pub run: String,
    /// The fault: `kill:RF1`, `stop:RL+2s`, `delay:RV2+1s=30ms`, `cont:RL` (the `--fault`
    /// syntax without the time), or an action (kill, stop, cont) followed by the participant.
    pub fault: String,
    /// With an action: the participant (clock, world, RL, RV1, RF1, …).
    pub participant: Option<String>,
}

/// The fault `args` ask for, in the `--fault` syntax without the time.
fn spec(args: &FaultArgs) -> Result<String> {
    match (&args.participant, Action::from_str(&args.fault, true)) {
        (Some(who), Ok(action)) => {
            let kind = format!("{action:?}").to_lowercase();
            Ok(format!("{kind}:{who}"))
        }
        (Some(who), Err(_)) => bail!(
            "`{} {who}`: an action is kill, stop or cont (or give one fault like kill:RF1)",
            args.fault
        ),
        (None, _) => Ok(args.fault.clone()),
    }
}

pub fn main(args: FaultArgs, runtime_dir: &Path) -> Result<()> {
    if args.run.is_empty() {
        bail!("give the run's id (or a unique prefix of it): `formation ps` lists them");
    }
    let fault = spec(&args)?;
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
    let record = crate::run::control::request(dir, &fault)
        .map_err(|e| anyhow::anyhow!("run {}: {e:#}", dir.run))?;
    // a cont answers with the record of the stop it ended
    let tick = match fault.starts_with("cont:") {
        true => &record["tick_recovered"],
        false => &record["tick_injected"],
    };
    crate::say!("{fault} went out at tick {tick} of run {}", dir.run);
    Ok(())
}
