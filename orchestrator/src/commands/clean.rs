//! `formation clean`: removes what dead runs left behind. A run is dead when no orchestrator
//! holds its lock (it was killed with SIGKILL, say); its participants died with it
//! (parent-death signal), but their iceoryx2 files and the run folder stay until this removes
//! them. A live or starting run is never touched, and a process is signalled only if it is
//! provably a participant this installation started for that run. It also removes the scratch
//! folders of benchmarks that were killed (`formation bench`'s, in the temporary folder).

use crate::commands::ps::run_info;
use crate::run::supervisor::bin_dir;
use anyhow::{Context, Result};
use clap::Args;
use formation_runtime::run_dir::{list_runs, stale_staging};
use std::path::Path;

#[derive(Args, Debug)]
pub struct CleanArgs {
    /// Only say what would be removed.
    #[arg(long)]
    pub dry_run: bool,
}

pub fn main(args: CleanArgs, runtime_dir: &Path) -> Result<()> {
    let scratch = crate::scratch::remove_dead_scratch(args.dry_run, &|line| crate::say!("{line}"));
    if remove_dead_runs(runtime_dir, args.dry_run)? + scratch == 0 && !args.dry_run {
        crate::say!(
            "nothing to clean in {} or {}",
            runtime_dir.display(),
            std::env::temp_dir().display()
        );
    }
    Ok(())
}

/// Removes (or with `dry_run` only names) what dead runs left in `runtime_dir`, saying so for
/// each; how many went. `formation agent` calls it as it starts, for what the runs of an agent
/// killed before it left on its host.
pub fn remove_dead_runs(runtime_dir: &Path, dry_run: bool) -> Result<usize> {
    let mut removed = 0;
    let bins = bin_dir()?;
    for dir in list_runs(runtime_dir) {
        // held while the run's files go, so no orchestrator can take the run meanwhile
        let Some(_lock) = dir.lock_if_dead() else {
            continue;
        };
        let shm = dir.shm_files().len();
        if dry_run {
            crate::say!("would remove run {} ({} shared-memory files)", dir.run, shm);
            continue;
        }
        // a participant can only outlive its orchestrator if it was started by hand
        for p in run_info(&dir).map(|i| i.participants).unwrap_or_default() {
            if p.identity.runs_from(&bins) && p.identity.is_alive() {
                match p.identity.signal(nix::libc::SIGKILL) {
                    Ok(()) => tracing::info!("killed {} (pid {})", p.name, p.identity.pid),
                    Err(e) => tracing::info!("left {}: {e}", p.name),
                }
            }
        }
        dir.remove()
            .with_context(|| format!("removing run {}", dir.run))?;
        crate::say!("removed run {} ({} shared-memory files)", dir.run, shm);
        removed += 1;
    }
    for staging in stale_staging(runtime_dir) {
        if !dry_run && std::fs::remove_dir_all(&staging).is_ok() {
            removed += 1;
        }
    }
    Ok(removed)
}
