//! `formation ps`: the live runs, each participant's role, robot, pid and last acked tick.

use crate::run::launcher::RunInfo;
use anyhow::Result;
use clap::Args;
use formation_runtime::run_dir::{list_runs, RunDir};
use formation_tasks::placement::HOME;
use serde::Serialize;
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
    /// While a tick stalls: the participants whose acks the clock waits for.
    pub waiting_for: Vec<String>,
    pub participants: Vec<ParticipantRow>,
    /// What a client in another program needs to attach (`docs/ipc.md`); `None` until the
    /// run's services exist (`run.json` is written once they do).
    #[serde(flatten)]
    pub attach: Option<Attach>,
}

/// How to reach a run's services from another program (the Python client reads this).
#[derive(Debug, Serialize)]
pub struct Attach {
    /// The run id as a number: `Header.run_id` of every message of the run.
    pub run_id: u64,
    pub runtime_dir: String,
    /// The run's folder, holding `scenario.json` (the resolved scenario) among others.
    pub run_dir: String,
    /// iceoryx2 `global.root-path`, with its trailing `/`.
    pub root_path: String,
    /// iceoryx2 `global.prefix`.
    pub prefix: String,
    pub iceoryx2_version: &'static str,
    /// iceoryx2 service type (`ipc::Service`; Python `ServiceType.Ipc`).
    pub service_type: &'static str,
    pub protocol_version: u32,
    pub dt: f64,
    /// The run's last tick (ticks − 1): its `Tick` has `last` = 1.
    pub last_tick: u64,
    pub followers: usize,
    /// Every robot of the run in trajectory.csv's order: RL, RV1 … RVn, RF1 … RFn.
    pub robots: Vec<String>,
    /// Ack index of every participant that acks (`Ack.participant`).
    pub ack_index: std::collections::BTreeMap<String, u32>,
    /// Participants this run leaves to an external program (`formation run --external`).
    pub external: Vec<String>,
    /// Samples a passive subscriber may ask for on the services marked `passive`.
    pub passive_buffer: usize,
    pub services: Vec<ServiceRow>,
}

/// One iceoryx2 service of a run.
#[derive(Debug, Serialize)]
pub struct ServiceRow {
    pub name: String,
    /// Payload type (`Tick`, `RobotState`, …; `Snapshot` is a `[u8]` slice, type name `u8`,
    /// with a `Header` user header).
    pub payload: &'static str,
    pub type_name: &'static str,
    /// The robot it is about, if any.
    pub robot: Option<String>,
    pub publishers: Vec<String>,
    pub consumers: Vec<ConsumerRow>,
    /// Whether passive subscribers may buffer `passive_buffer` samples of it.
    pub passive: bool,
    /// The subscriber buffer the run's own consumers use.
    pub buffer: usize,
    /// Wake-up events its publisher notifies after each send.
    pub notifies: Vec<String>,
}

#[derive(Debug, Serialize)]
pub struct ConsumerRow {
    pub participant: String,
    /// `k`: the message of tick k is an input of the consumer's tick k; `k-1`: of tick k + 1.
    pub lag: &'static str,
    /// Whether it waits for the message (or only drains what comes).
    pub waits: bool,
}

/// The client's view of run `dir`, from its scenario and `run.json`.
fn attach(dir: &RunDir, info: Option<&RunInfo>) -> Option<Attach> {
    use formation_tasks::graph::{Lag, Take};
    let info = info?;
    use formation_runtime::iceoryx::{is_watched, passive_buffer, ServiceLimits};
    use formation_tasks::{Graph, Roster};
    let bytes = std::fs::read(dir.scenario_file()).ok()?;
    let s = formation_tasks::scenario::Scenario::from_bytes(&bytes).ok()?;
    let graph = Graph::new(Roster::new(s.followers.len()));
    let limits = ServiceLimits::of(&graph);
    let type_name = |payload: ipc_types::Payload| -> &'static str {
        if payload == ipc_types::Payload::Snapshot {
            return "u8";
        }
        ipc_types::layouts()
            .into_iter()
            .find(|l| l.name == payload.name())
            .map_or("?", |l| l.type_name)
    };
    let n = s.followers.len() as u32;
    let mut robots = vec![ipc_types::RobotId::leader().name()];
    robots.extend((1..=n).map(|i| ipc_types::RobotId::virtual_robot(i).name()));
    robots.extend((1..=n).map(|i| ipc_types::RobotId::follower(i).name()));
    Some(Attach {
        run_id: dir.run_id,
        runtime_dir: dir
            .path
            .parent()
            .map(|p| p.display().to_string())
            .unwrap_or_default(),
        run_dir: dir.path.display().to_string(),
        root_path: format!("{}/", dir.iceoryx_root().display()),
        prefix: dir.shm_prefix(),
        iceoryx2_version: formation_runtime::iceoryx::ICEORYX2_VERSION,
        service_type: "ipc",
        protocol_version: ipc_types::PROTOCOL_VERSION,
        dt: s.dt,
        last_tick: s.ticks().saturating_sub(1),
        followers: s.followers.len(),
        robots,
        ack_index: graph
            .ackers()
            .iter()
            .filter_map(|r| Some((r.name(), graph.ack_index(*r)?)))
            .collect(),
        external: info.external.clone(),
        passive_buffer: passive_buffer(s.dt),
        services: graph
            .streams
            .iter()
            .map(|st| ServiceRow {
                name: st.service(&dir.run),
                payload: st.payload.name(),
                type_name: type_name(st.payload),
                robot: st.robot().map(|r| r.name()),
                publishers: st.publishers.iter().map(|r| r.name()).collect(),
                consumers: st
                    .consumers
                    .iter()
                    .map(|c| ConsumerRow {
                        participant: c.role.name(),
                        lag: match c.lag {
                            Lag::Same => "k",
                            Lag::Previous => "k-1",
                        },
                        waits: c.take == Take::Wait,
                    })
                    .collect(),
                passive: is_watched(st.payload),
                buffer: limits.buffer(st.payload),
                notifies: st
                    .woken()
                    .map(|r| ipc_types::names::wake(&dir.run, &r.name()))
                    .collect(),
            })
            .collect(),
    })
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
        waiting_for: status
            .as_ref()
            .and_then(|s| s["waiting_for"].as_array().cloned())
            .unwrap_or_default()
            .iter()
            .filter_map(|v| v.as_str().map(str::to_string))
            .collect(),
        participants,
        attach: attach(dir, info.as_ref()),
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
        let waiting = match r.waiting_for.is_empty() {
            true => String::new(),
            false => format!("  (waiting for {})", r.waiting_for.join(", ")),
        };
        crate::say!(
            "run {}  {}  pid {}  {}  tick {}/{}{waiting}",
            r.run,
            r.scenario.as_deref().unwrap_or("?"),
            opt(r.pid.map(u64::from)),
            if r.alive { "live" } else { "dead" },
            opt(r.tick),
            opt(r.ticks)
        );
        crate::say!(
            "  {:<9} {:<9} {:<9} {:<6} {:>8} {:>6} {:>8} {:>11} {:>10} {:>5}",
            "name",
            "host",
            "role",
            "robot",
            "pid",
            "alive",
            "tick",
            "compute_us",
            "wait_us",
            "late"
        );
        let us = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
        for p in &r.participants {
            crate::say!(
                "  {:<9} {:<9} {:<9} {:<6} {:>8} {:>6} {:>8} {:>11} {:>10} {:>5}",
                p.name,
                p.host,
                p.role,
                p.robot.as_deref().unwrap_or("-"),
                p.pid,
                if p.alive { "yes" } else { "no" },
                opt(p.tick),
                us(p.compute_us),
                us(p.wait_us),
                opt(p.late_ticks)
            );
        }
        crate::say!(
            "  compute_us, wait_us: mean time a tick in its step and waiting for its inputs so \
             far; late: paced ticks that missed their slot with it the last to ack"
        );
    }
    Ok(())
}
