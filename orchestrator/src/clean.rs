//! `formation clean`: removes what dead runs left behind. A run is dead when its orchestrator
//! is gone (killed with SIGKILL, say); its participants died with it (parent-death signal), but
//! their iceoryx2 files and the run folder stay until this removes them.

use crate::ps::{alive, inspect};
use anyhow::{Context, Result};
use clap::Args;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use services::runtime::run_dir::list_runs;
use std::path::Path;

#[derive(Args, Debug)]
pub struct CleanArgs {
    /// Only say what would be removed.
    #[arg(long)]
    pub dry_run: bool,
}

pub fn main(args: CleanArgs, runtime_dir: &Path) -> Result<()> {
    let mut removed = 0;
    for dir in list_runs(runtime_dir) {
        let row = inspect(&dir);
        if row.alive {
            continue;
        }
        let shm = dir.shm_files().len();
        if args.dry_run {
            println!("would remove run {} ({} shared-memory files)", dir.run, shm);
            continue;
        }
        // a participant can only outlive its orchestrator if it was started by hand
        for p in &row.participants {
            if alive(p.pid, &p.role) {
                let _ = kill(Pid::from_raw(p.pid as i32), Signal::SIGKILL);
            }
        }
        dir.remove()
            .with_context(|| format!("removing run {}", dir.run))?;
        println!("removed run {} ({} shared-memory files)", dir.run, shm);
        removed += 1;
    }
    if removed == 0 && !args.dry_run {
        println!("nothing to clean in {}", runtime_dir.display());
    }
    Ok(())
}
