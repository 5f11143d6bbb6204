//! The transport's own floor: one message to a second process and its answer back, over
//! iceoryx2 or Unix datagram sockets, with each wait strategy, through the same ports the
//! participants use. `formation bench` starts the answering side as `formation bench-peer`.

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use formation_runtime::iceoryx::Iceoryx;
use formation_runtime::ports::{Input, Until, WaitLimits, WaitStrategy, Waiter};
use formation_runtime::report::Percentiles;
use formation_runtime::run_dir::RunDir;
use formation_runtime::split::{Remote, Split};
use formation_runtime::transport::{Block, Endpoint, Transport, TransportKind};
use formation_runtime::uds::Uds;
use formation_runtime::zenoh_link;
use formation_runtime::RuntimeError;
use formation_tasks::graph::Stream;
use formation_tasks::placement::Placement;
use formation_tasks::Role;
use hdrhistogram::Histogram;
use ipc_types::{Ack, Header, Message, Payload, Tick, READY};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Rounds left out of the figures while caches and page tables warm up.
const WARM_UP: u64 = 100;

/// The answering side of the ping-pong (started by `formation bench`).
#[derive(Args, Debug, Clone)]
pub struct PeerArgs {
    #[arg(long)]
    pub run: String,
    #[arg(long, value_enum)]
    pub transport: TransportKind,
    #[arg(long, value_enum)]
    pub wait: WaitStrategy,
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
    pub spin_budget_us: u64,
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=10_000_000))]
    pub rounds: u64,
}

/// One transport and wait: the round trip of one 32-byte message and its 40-byte answer.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PingPong {
    pub transport: String,
    pub wait: String,
    pub rounds: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

/// The pinging side takes the clock's place, the answering side the world's.
const PING: Role = Role::Clock;
const PONG: Role = Role::World;

fn ping_stream() -> Stream {
    Stream::named("bench/ping", Payload::Tick, PING, PONG)
}
fn pong_stream() -> Stream {
    Stream::named("bench/pong", Payload::Ack, PONG, PING)
}

fn limits(wait: WaitStrategy, spin_budget_us: u64) -> WaitLimits {
    WaitLimits {
        warn_after: Duration::from_millis(formation_runtime::ports::WARN_MS),
        give_up: Duration::from_secs(10),
        strategy: wait,
        spin_budget: Duration::from_micros(spin_budget_us),
        slice: formation_runtime::ports::WAIT_SLICE,
    }
}

fn open<Tr: Transport>(
    dir: &RunDir,
    me: Role,
    wait: WaitStrategy,
    remote: Option<&Remote>,
) -> Result<Tr, RuntimeError> {
    Tr::open(&Endpoint {
        dir,
        me: &me.name(),
        participants: 2,
        snapshot_capacity: 0,
        notify: wait.notifies(),
        remote,
        ticks: None,
    })
}

/// Over Zenoh the pinging side is the router (on a Unix socket in the run's folder) and the
/// answering side its client, each as if on a host of its own.
fn zenoh_remote(dir: &RunDir, me: Role) -> Result<Remote, RuntimeError> {
    let endpoint = zenoh_link::local_endpoint(&dir.path);
    let session = if me == PING {
        zenoh_link::router(
            std::slice::from_ref(&endpoint),
            &[],
            Duration::from_secs(5),
            None,
            None,
        )?
    } else {
        zenoh_link::client(&endpoint, None)?
    };
    Ok(Remote::new(
        Placement::apart(&[PING, PONG]),
        me.name(),
        session,
    ))
}

/// Kills the peer if the measurement ends early.
struct PeerProcess(Child);

impl Drop for PeerProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

fn spawn_peer(runtime_dir: &Path, run: &str, args: &[String]) -> Result<PeerProcess> {
    let exe = crate::run::supervisor::this_program()?;
    let mut cmd = std::process::Command::new(exe);
    cmd.arg("--runtime-dir")
        .arg(runtime_dir)
        .args(["bench-peer", "--run", run])
        .args(args)
        .stdin(Stdio::null());
    crate::run::supervisor::own_group_dying_with_us(&mut cmd);
    Ok(PeerProcess(
        cmd.spawn().context("starting formation bench-peer")?,
    ))
}

#[allow(clippy::too_many_arguments)]
fn ping<Tr: Transport>(
    dir: &RunDir,
    peer: impl FnOnce() -> Result<PeerProcess>,
    wait: WaitStrategy,
    spin_budget_us: u64,
    rounds: u64,
    stop: &AtomicBool,
    remote: Option<&Remote>,
) -> Result<Histogram<u64>> {
    let tr: Tr = open(dir, PING, wait, remote)?;
    let mut answers = Input::new(tr.source(&pong_stream())?, dir.run_id);
    let out = tr.sink(&ping_stream())?;
    let mut peer = peer()?;
    let mut h = Histogram::<u64>::new(3).context("histogram")?;
    tr.with_block(|block: &dyn Block| {
        let waiter = Waiter::new("ping", block, stop, limits(wait, spin_budget_us));
        let mut ready = None;
        waiter.until(&mut Until {
            what: || "the peer's READY".into(),
            ready: || answers.fill(&mut ready, READY),
        })?;
        for k in 0..WARM_UP.saturating_add(rounds) {
            let sent = Instant::now();
            out.send(&Message::Tick(Tick {
                header: Header::new(dir.run_id, k),
                t: 0.0,
                last: u32::from(k + 1 == WARM_UP.saturating_add(rounds)),
                _pad: 0,
            }))?;
            let mut answer = None;
            waiter.until(&mut Until {
                what: || format!("the answer to ping {k}"),
                ready: || answers.fill(&mut answer, k),
            })?;
            if k >= WARM_UP {
                let _ = h.record(sent.elapsed().as_nanos() as u64);
            }
        }
        Ok(())
    })
    .map_err(|e| anyhow!(e))?;
    let status = peer.0.wait()?;
    if !status.success() {
        bail!("bench-peer exited with {status}");
    }
    Ok(h)
}

fn pong<Tr: Transport>(
    dir: &RunDir,
    args: &PeerArgs,
    stop: &AtomicBool,
    remote: Option<&Remote>,
) -> Result<()> {
    let tr: Tr = open(dir, PONG, args.wait, remote)?;
    let mut pings = Input::new(tr.source(&ping_stream())?, dir.run_id);
    let out = tr.sink(&pong_stream())?;
    let answer = |tick| {
        Message::Ack(Ack {
            header: Header::new(dir.run_id, tick),
            participant: 0,
            rejected: 0,
            compute_ns: 0,
            wait_ns: 0,
        })
    };
    out.send(&answer(READY))?;
    tr.with_block(|block: &dyn Block| {
        let waiter = Waiter::new(
            "bench-peer",
            block,
            stop,
            limits(args.wait, args.spin_budget_us),
        );
        for k in 0..WARM_UP.saturating_add(args.rounds) {
            let mut p = None;
            waiter.until(&mut Until {
                what: || format!("ping {k}"),
                ready: || pings.fill(&mut p, k),
            })?;
            out.send(&answer(k))?;
        }
        Ok(())
    })
    .map_err(|e| anyhow!(e))
}

/// `formation bench-peer`: answers every ping of the run.
pub fn peer_main(args: PeerArgs, runtime_dir: &Path, stop: Arc<AtomicBool>) -> Result<()> {
    let run_id = RunDir::parse_run(&args.run)
        .ok_or_else(|| anyhow!("--run {}: a run id is 16 hex digits", args.run))?;
    let dir = RunDir::new(runtime_dir, run_id);
    match args.transport {
        TransportKind::Iceoryx2 => pong::<Iceoryx>(&dir, &args, &stop, None),
        TransportKind::Uds => pong::<Uds>(&dir, &args, &stop, None),
        TransportKind::Zenoh => {
            let remote = zenoh_remote(&dir, PONG)?;
            pong::<Split>(&dir, &args, &stop, Some(&remote))
        }
    }
}

/// Measures `rounds` round trips over `transport` with `wait`.
pub fn measure(
    runtime_dir: &Path,
    transport: TransportKind,
    wait: WaitStrategy,
    spin_budget_us: u64,
    rounds: u64,
    stop: &AtomicBool,
) -> Result<PingPong> {
    // locked like a run's, so `formation clean` leaves it alone while it is measured
    let (dir, lock) = RunDir::create(runtime_dir)?;
    let peer_args: Vec<String> = vec![
        "--transport".into(),
        transport.name().into(),
        "--wait".into(),
        wait.name().into(),
        "--spin-budget-us".into(),
        spin_budget_us.to_string(),
        "--rounds".into(),
        rounds.to_string(),
    ];
    let rd: PathBuf = runtime_dir.to_path_buf();
    let peer = || spawn_peer(&rd, &dir.run, &peer_args);
    let result = match transport {
        TransportKind::Iceoryx2 => {
            ping::<Iceoryx>(&dir, peer, wait, spin_budget_us, rounds, stop, None)
        }
        TransportKind::Uds => ping::<Uds>(&dir, peer, wait, spin_budget_us, rounds, stop, None),
        TransportKind::Zenoh => {
            zenoh_remote(&dir, PING)
                .map_err(|e| anyhow!(e))
                .and_then(|remote| {
                    ping::<Split>(
                        &dir,
                        peer,
                        wait,
                        spin_budget_us,
                        rounds,
                        stop,
                        Some(&remote),
                    )
                })
        }
    };
    let cleanup = dir.remove();
    drop(lock);
    let h = result?;
    cleanup.with_context(|| format!("removing {}", dir.path.display()))?;
    let p = Percentiles::of(&h);
    Ok(PingPong {
        transport: transport.name().into(),
        wait: wait.name().into(),
        rounds,
        p50_ns: p.p50_ns,
        p99_ns: p.p99_ns,
        max_ns: p.max_ns,
    })
}
