//! `formation ps`: the live runs, each participant's role, robot, pid and last acked tick.

use crate::launcher::RunInfo;
use anyhow::Result;
use clap::Args;
use serde::Serialize;
use services::runtime::placement::HOME;
use services::runtime::run_dir::{list_runs, RunDir};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Args, Debug)]
pub struct PsArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also list dead runs that `formation clean` would remove.
    #[arg(long, short)]
    pub all: bool,
    /// Refresh the table every second until Ctrl-C.
    #[arg(long, short)]
    pub watch: bool,
}

#[derive(Debug, Serialize)]
pub struct RunRow {
    pub run: String,
    pub scenario: Option<String>,
    pub pid: Option<u32>,
    pub alive: bool,
    pub tick: Option<u64>,
    pub ticks: Option<u64>,
    pub participants: Vec<ParticipantRow>,
}

#[derive(Debug, Serialize)]
pub struct ParticipantRow {
    pub name: String,
    /// The host it runs on: `local` (the orchestrator's) or the name of another; the pid is
    /// that host's.
    pub host: String,
    pub role: String,
    pub robot: Option<String>,
    pub pid: u32,
    pub alive: bool,
    pub tick: Option<u64>,
    /// Mean time in `step` per tick so far (µs).
    pub compute_us: Option<f64>,
    /// Mean time waiting for inputs per tick so far (µs).
    pub wait_us: Option<f64>,
    /// Real-time ticks that missed their deadline with this participant last to ack.
    pub late_ticks: Option<u64>,
}

/// `run.json` of a run folder, if it can be read.
pub fn run_info(dir: &RunDir) -> Option<RunInfo> {
    std::fs::read_to_string(dir.run_file())
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
}

/// What is known of one run folder. A run is live while its orchestrator holds its lock; a
/// participant while its pid is still the process started for it.
pub fn inspect(dir: &RunDir) -> RunRow {
    let info = run_info(dir);
    let status: Option<serde_json::Value> = std::fs::read_to_string(dir.status_file())
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let field = |name: &str, key: &str| {
        status
            .as_ref()
            .map(|s| s["participants"][name][key].clone())
    };
    let participants = info
        .as_ref()
        .map(|i| {
            i.participants
                .iter()
                .map(|p| ParticipantRow {
                    name: p.name.clone(),
                    host: p.host.clone().unwrap_or_else(|| HOME.to_string()),
                    role: p.program.clone(),
                    robot: p.robot.clone(),
                    pid: p.identity.pid,
                    // one on another host is as alive as this host can tell: its run is
                    alive: match p.host {
                        Some(_) => dir.is_live(),
                        None => p.identity.is_alive(),
                    },
                    tick: field(&p.name, "tick").and_then(|v| v.as_u64()),
                    compute_us: field(&p.name, "compute_ns_mean")
                        .and_then(|v| v.as_f64())
                        .map(|x| x / 1e3),
                    wait_us: field(&p.name, "wait_ns_mean")
                        .and_then(|v| v.as_f64())
                        .map(|x| x / 1e3),
                    late_ticks: field(&p.name, "late_ticks").and_then(|v| v.as_u64()),
                })
                .collect()
        })
        .unwrap_or_default();
    RunRow {
        run: dir.run.clone(),
        scenario: info.as_ref().map(|i| i.scenario.clone()),
        pid: info.as_ref().map(|i| i.orchestrator.pid),
        alive: dir.is_live(),
        tick: status.as_ref().and_then(|s| s["tick"].as_u64()),
        ticks: status.as_ref().and_then(|s| s["ticks"].as_u64()),
        participants,
    }
}

pub fn main(args: PsArgs, runtime_dir: &Path, stop: &AtomicBool) -> Result<()> {
    if !args.watch {
        return show(&args, runtime_dir);
    }
    while !stop.load(Ordering::Relaxed) && !crate::output::reader_gone() {
        // clear the screen and go home, as `watch` does
        crate::say_part!("\x1b[2J\x1b[H");
        show(&args, runtime_dir)?;
        let until = std::time::Instant::now() + std::time::Duration::from_secs(1);
        while std::time::Instant::now() < until && !stop.load(Ordering::Relaxed) {
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }
    Ok(())
}

fn show(args: &PsArgs, runtime_dir: &Path) -> Result<()> {
    let rows: Vec<RunRow> = list_runs(runtime_dir)
        .iter()
        .map(inspect)
        .filter(|r| args.all || r.alive)
        .collect();
    if args.json {
        crate::say!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    if rows.is_empty() {
        crate::say!("no live runs in {}", runtime_dir.display());
        return Ok(());
    }
    let opt = |t: Option<u64>| t.map_or("-".to_string(), |t| t.to_string());
    for r in &rows {
        crate::say!(
            "run {}  {}  pid {}  {}  tick {}/{}",
            r.run,
            r.scenario.as_deref().unwrap_or("?"),
            opt(r.pid.map(u64::from)),
            if r.alive { "live" } else { "dead" },
            opt(r.tick),
            opt(r.ticks)
        );
        crate::say!(
            "  {:<9} {:<9} {:<9} {:<6} {:>8} {:>6} {:>8}",
            "name",
            "host",
            "role",
            "robot",
            "pid",
            "alive",
            "tick"
        );
        for p in &r.participants {
            crate::say!(
                "  {:<9} {:<9} {:<9} {:<6} {:>8} {:>6} {:>8}",
                p.name,
                p.host,
                p.role,
                p.robot.as_deref().unwrap_or("-"),
                p.pid,
                if p.alive { "yes" } else { "no" },
                opt(p.tick)
            );
        }
    }
    Ok(())
}
