//! `formation agent`: lends this host to runs whose orchestrator is on another. It listens on
//! a Zenoh endpoint, and on a request of an orchestrator that proved it has its token (Zenoh's
//! authentication, before any request can be made) it prepares a run's folder and
//! services here, starts this installation's own participant programs with arguments it builds
//! itself, signals them, and reports their exits. Its participants die with it (process group,
//! parent-death signal), and a run whose orchestrator goes is ended here too.

use crate::hosts::access::AccessArgs;
use crate::hosts::links::certificate_hint;
use crate::hosts::protocol::{Body, Exit, Reply, Request, Versioned, NOT_OURS, PROTOCOL};
use crate::run::launcher::{command_line, write_run_info};
use crate::run::supervisor::{bin_dir, Supervisor};
use anyhow::{anyhow, Context, Result};
use formation_runtime::delays::{slot_of, Delay, DelayTable};
use formation_runtime::iceoryx::{create_run_services, passive_buffer, RunServices};
use formation_runtime::ports::MAX_GIVE_UP_S;
use formation_runtime::resources::{Host, Needs};
use formation_runtime::run_dir::{checked_runtime_dir, RunDir, RunLock};
use formation_runtime::transport::TransportKind;
use formation_runtime::{zenoh_link, ParticipantArgs};
use formation_tasks::placement::{check_host_name, Placement};
use formation_tasks::scenario::Scenario;
use formation_tasks::{Graph, Role, Roster};
use nix::sys::signal::Signal;
use std::collections::BTreeMap;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;

#[derive(clap::Args, Debug)]
pub struct AgentArgs {
    /// Zenoh endpoint to listen on for orchestrators: tls/ADDRESS:PORT (e.g.
    /// tls/192.168.1.20:7447, with --tls-cert, --tls-key and --tls-ca), or tcp/ADDRESS:PORT
    /// with --plain-tcp.
    #[arg(long)]
    pub listen: String,
    /// This host's name in `--host NAME=…` and `--place …=NAME` [default: the host name].
    #[arg(long)]
    pub name: Option<String>,
    /// The token and TLS files an orchestrator's link must match. Without a token, any
    /// orchestrator that reaches the endpoint (with a certificate of the authority, over
    /// TLS) may use this host: a warning says so.
    #[command(flatten)]
    pub access: AccessArgs,
}

/// Sets `participant`'s step delay in run `r`'s table on host `here`, where it must be placed.
fn set_delay(r: &AgentRun, here: &str, participant: &str, delay: Delay) -> Result<()> {
    let role = Role::parse(participant)
        .filter(|role| r.placement.host(*role) == here)
        .ok_or_else(|| anyhow!("{participant} is not placed on {here}"))?;
    if delay.ms > 60_000 {
        anyhow::bail!("a delay of {} ms per step is over a minute", delay.ms);
    }
    let (table, roles) = &r.delays;
    let slot = slot_of(roles, role).ok_or_else(|| anyhow!("no participant {participant}"))?;
    table.set(slot, delay);
    Ok(())
}

/// Says on stderr when Zenoh refuses a session that did not prove it has this agent's token,
/// or a TLS link fails (Zenoh reports them only among its debug lines or with a misleading
/// hint, without the peer's address).
pub struct RefusalWatch;

/// The targets of the lines [`RefusalWatch`] reads: the session's establishment (debug) and
/// the TLS listener's accept loop (warnings).
pub const REFUSAL_TARGETS: [(&str, tracing::Level); 2] = [
    (
        "zenoh_transport::unicast::establishment",
        tracing::Level::DEBUG,
    ),
    ("zenoh_link_tls::unicast", tracing::Level::WARN),
];

/// What the agent says of a Zenoh line `text`, if it is a refusal.
fn refusal(text: &str) -> Option<String> {
    let tls = |marker: &str| {
        text.split(marker)
            .nth(1)
            .map(|r| r.split(". Hint:").next().unwrap_or(r).to_string())
    };
    if text.contains("UsrPwd") && text.contains("Recv OpenSyn") {
        Some(
            "refused a connection: it did not prove it has this agent's token (--token-file)"
                .into(),
        )
    } else if let Some(why) = tls("invalid peer certificate: ") {
        Some(format!(
            "refused a TLS connection: its certificate is not one the authority of --tls-ca \
             signed, or is outside its dates ({why}): {}",
            certificate_hint(&why, "the orchestrator's --tls-cert")
        ))
    } else if let Some(alert) = tls("received fatal alert: ") {
        Some(format!(
            "a connecting orchestrator refused this agent's certificate (TLS alert {alert}): \
             {}, and name the address it connects to",
            certificate_hint(&alert, "this --tls-cert")
        ))
    } else if text.contains("tls handshake eof") {
        // the other side gave up during the handshake: said by whichever refusal came before
        None
    } else if text.contains("received corrupt message") {
        Some(
            "refused a connection that does not speak TLS (an orchestrator linking in clear, \
             --host …=tcp/…?)"
                .into(),
        )
    } else {
        // another failure of the accept loop (such as too many open files), without the hint
        text.split_once(". Hint:")
            .map(|(e, _)| format!("a TLS connection failed: {e}"))
    }
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for RefusalWatch {
    fn on_event(&self, event: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        if let Some(said) = refusal(&crate::hosts::links::event_text(event)) {
            eprintln!("formation agent: {said}");
        }
    }
}

fn host_name() -> String {
    nix::unistd::gethostname()
        .ok()
        .and_then(|h| h.into_string().ok())
        .map(|h| {
            h.chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
                .take(32)
                .collect()
        })
        .unwrap_or_else(|| "agent".into())
}

/// One run this agent takes part in.
struct AgentRun {
    dir: RunDir,
    _lock: RunLock,
    services: RunServices,
    /// The run's step delays here, and every process of the run in slot order.
    delays: (DelayTable, Vec<Role>),
    args: ParticipantArgs,
    placement: Placement,
    supervisor: Supervisor,
    /// The scenario's name and when the run came here (Unix seconds), for run.json.
    scenario: String,
    started: u64,
    /// pids whose exit has been published
    reported: Vec<u32>,
    orchestrator_alive: Arc<AtomicBool>,
    _orchestrator: zenoh::pubsub::Subscriber<()>,
}

impl AgentRun {
    /// Exits not yet reported, marked as reported.
    fn new_exits(&mut self) -> Vec<Exit> {
        let mut exits = Vec::new();
        for p in &mut self.supervisor.children {
            if p.exited.is_none() {
                p.exited = p.try_wait();
            }
            if let Some(status) = p.exited {
                if !self.reported.contains(&p.pid()) {
                    self.reported.push(p.pid());
                    exits.push(Exit {
                        participant: p.role.name(),
                        pid: p.pid(),
                        wait_status: status.into_raw(),
                    });
                }
            }
        }
        exits
    }
}

/// How long the pieces of a scenario wait for the next piece or their run's `Prepare`.
const SCENARIO_PARTS_KEPT: std::time::Duration = std::time::Duration::from_secs(60);
/// How many runs' scenarios may be arriving in pieces at once.
const SCENARIOS_UNDER_WAY: usize = 8;

/// Whether a piece of `len` bytes at `offset` goes on the `held` bytes of a scenario, and the
/// whole stays within what a run sends.
fn follows(held: &[u8], offset: u64, len: usize) -> Result<()> {
    if offset != held.len() as u64 {
        anyhow::bail!(
            "a piece of the run's scenario at byte {offset}, but {} bytes of it are here: the \
             pieces before were lost, or dropped after {} s without a piece",
            held.len(),
            SCENARIO_PARTS_KEPT.as_secs()
        );
    }
    let max = formation_tasks::limits::MAX_RESOLVED_SCENARIO_BYTES;
    let size = offset.saturating_add(len as u64);
    if size > max {
        anyhow::bail!(
            "the run's scenario is more than {max} bytes (at least {size}), more than a run may \
             send (limits.rs)"
        );
    }
    Ok(())
}

struct Agent {
    name: String,
    /// The credentials file of a token, for the participants started here.
    credentials: Option<PathBuf>,
    runtime: PathBuf,
    endpoint: String,
    session: zenoh::Session,
    runs: BTreeMap<String, AgentRun>,
    /// The pieces of a scenario that came before its run's `Prepare`, and when the last came.
    scenario_parts: BTreeMap<String, (std::time::Instant, Vec<u8>)>,
}

pub fn run(args: AgentArgs, runtime: PathBuf, stop: Arc<AtomicBool>) -> Result<()> {
    let name = args.name.clone().unwrap_or_else(host_name);
    check_host_name(&name)?;
    zenoh_link::check_endpoint(&args.listen)?;
    let access = args
        .access
        .resolve(&[(format!("--listen {}", args.listen), &args.listen)])?;
    if access.token.is_none() {
        tracing::warn!(
            "no --token-file: any orchestrator that reaches {} may start participants here",
            args.listen
        );
    }
    let token = access.token;
    if args.listen.ends_with(":0") {
        anyhow::bail!(
            "--listen {}: give the port to listen on (e.g. :7447)",
            args.listen
        );
    }
    checked_runtime_dir(&runtime, true)?;
    let socket = runtime.join(format!("agent-{name}.sock"));
    remove_stale_socket(&socket)?;
    let endpoint = format!("unixsock-stream/{}", socket.display());
    // with a token, every Zenoh session here (orchestrators and our own participants) proves
    // it has it
    let credentials = match &token {
        Some(t) => {
            let path = runtime.join(format!("agent-{name}.credentials"));
            zenoh_link::write_credentials(&path, t)?;
            Some(path)
        }
        None => None,
    };
    let session = zenoh_link::router(
        &[args.listen.clone(), endpoint.clone()],
        &[],
        Duration::from_secs(5),
        credentials.as_deref(),
        access.tls.as_ref(),
    )?;
    let _alive = session
        .liveliness()
        .declare_token(zenoh_link::agent::alive(&name))
        .wait()
        .map_err(|e| anyhow!("zenoh: declaring this agent alive: {e}"))?;
    let queries = session
        .declare_queryable(zenoh_link::agent::requests(&name))
        .wait()
        .map_err(|e| anyhow!("zenoh: listening for requests: {e}"))?;
    println!("agent {name} listening on {}", args.listen);
    // what the runs of an agent killed here before left (their folders, their shared memory)
    if let Err(e) = crate::commands::clean::remove_dead_runs(&runtime, false) {
        tracing::warn!("{e:#}");
    }
    let mut agent = Agent {
        name,
        credentials: credentials.clone(),
        runtime,
        endpoint,
        session,
        runs: BTreeMap::new(),
        scenario_parts: BTreeMap::new(),
    };
    while !stop.load(Ordering::Relaxed) {
        if let Ok(Some(query)) = queries.recv_timeout(Duration::from_millis(20)) {
            let reply = agent.answer(query.payload().map(|p| p.to_bytes().to_vec()));
            let bytes = serde_json::to_vec(&reply)?;
            if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
                tracing::warn!("replying to a request: {e}");
            }
        }
        agent.look_after_runs();
    }
    for run in std::mem::take(&mut agent.runs).into_keys() {
        agent.finish(&run, "this agent is stopping");
    }
    let _ = std::fs::remove_file(&socket);
    if let Some(c) = &credentials {
        let _ = std::fs::remove_file(c);
    }
    Ok(())
}

/// A socket left at `path` by an agent of ours that died (the runtime folder is private).
fn remove_stale_socket(path: &Path) -> Result<()> {
    use std::os::unix::fs::FileTypeExt;
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_socket() => {
            if std::os::unix::net::UnixStream::connect(path).is_ok() {
                anyhow::bail!("{}: another agent listens there", path.display());
            }
            std::fs::remove_file(path).with_context(|| format!("removing {}", path.display()))
        }
        Ok(_) => anyhow::bail!("{}: exists and is not a socket", path.display()),
        Err(_) => Ok(()),
    }
}

impl Agent {
    fn answer(&mut self, payload: Option<Vec<u8>>) -> Reply {
        let payload = payload.unwrap_or_default();
        // its version first: a request of another may not parse as one of ours
        if let Ok(v) = serde_json::from_slice::<Versioned>(&payload) {
            if let Some(why) = v.unspoken(&self.name) {
                return Reply::Refused(why);
            }
        }
        let request: Request = match serde_json::from_slice(&payload) {
            Ok(r) => r,
            Err(_) => return Reply::Refused(NOT_OURS.into()),
        };
        let run = request.run.clone();
        let result = match request.body {
            Body::Hello => Ok(Reply::Speaks { protocol: PROTOCOL }),
            Body::ScenarioPart { offset, bytes } => self.scenario_part(&run, offset, &bytes),
            Body::Prepare {
                offset,
                scenario,
                args,
            } => self
                .whole_scenario(&run, offset, &scenario)
                .and_then(|whole| self.prepare(&run, &whole, *args)),
            Body::Start {
                participant,
                delay,
                resume,
            } => self.start(&run, &participant, delay, resume),
            Body::Delay { participant, delay } => self.delay(&run, &participant, delay),
            Body::Signal {
                participant,
                pid,
                signal,
                group,
            } => self.signal(&run, &participant, pid, signal, group),
            Body::ForgetDead => self.with_run(&run, |r| {
                let cleaned = r.services.forget_dead();
                tracing::debug!("run {run}: cleared {cleaned}");
                Ok(Reply::Done)
            }),
            Body::Finish => {
                self.finish(&run, "finished by its orchestrator");
                Ok(Reply::Done)
            }
        };
        result.unwrap_or_else(|e| Reply::Refused(format!("agent {}: {e:#}", self.name)))
    }

    fn with_run(
        &mut self,
        run: &str,
        f: impl FnOnce(&mut AgentRun) -> Result<Reply>,
    ) -> Result<Reply> {
        let r = self
            .runs
            .get_mut(run)
            .ok_or_else(|| anyhow!("no run {run} here"))?;
        f(r)
    }

    /// Keeps a piece of run `run`'s scenario, which starts at byte `offset`, for its
    /// `Prepare`, up to the largest scenario a run sends.
    fn scenario_part(&mut self, run: &str, offset: u64, bytes: &[u8]) -> Result<Reply> {
        RunDir::parse_run(run).ok_or_else(|| anyhow!("run {run:?}: not a run id"))?;
        if self.runs.contains_key(run) {
            anyhow::bail!("run {run} is already prepared here");
        }
        // the pieces of a run whose orchestrator went before its `Prepare` are dropped
        self.scenario_parts
            .retain(|_, (last, _)| last.elapsed() < SCENARIO_PARTS_KEPT);
        if !self.scenario_parts.contains_key(run)
            && self.scenario_parts.len() >= SCENARIOS_UNDER_WAY
        {
            anyhow::bail!("{SCENARIOS_UNDER_WAY} other runs are being prepared here");
        }
        let whole = self.whole_scenario(run, offset, bytes)?;
        self.scenario_parts
            .insert(run.to_string(), (std::time::Instant::now(), whole));
        Ok(Reply::Done)
    }

    /// Run `run`'s scenario so far, taken from those kept here: its pieces, then `next`, which
    /// starts at `offset`.
    fn whole_scenario(&mut self, run: &str, offset: u64, next: &[u8]) -> Result<Vec<u8>> {
        let mut whole = self
            .scenario_parts
            .remove(run)
            .map(|(_, bytes)| bytes)
            .unwrap_or_default();
        follows(&whole, offset, next.len())?;
        whole.extend_from_slice(next);
        Ok(whole)
    }

    fn prepare(&mut self, run: &str, scenario: &[u8], args: ParticipantArgs) -> Result<Reply> {
        let run_id = RunDir::parse_run(run).ok_or_else(|| anyhow!("run {run:?}: not a run id"))?;
        if self.runs.contains_key(run) {
            anyhow::bail!("run {run} is already prepared here");
        }
        if args.run != run {
            anyhow::bail!("the arguments are for run {}, not {run}", args.run);
        }
        let s = Scenario::from_bytes(scenario).context("the run's scenario")?;
        if s.hash() != args.scenario_hash {
            anyhow::bail!("the scenario does not hash to the run's --scenario-hash");
        }
        if !(1..=MAX_GIVE_UP_S).contains(&args.give_up_s) || args.spin_budget_us > 1_000_000 {
            anyhow::bail!("give-up time or spin budget out of range");
        }
        if !matches!(args.transport, TransportKind::Iceoryx2) {
            anyhow::bail!("a run spread over hosts speaks iceoryx2 and Zenoh");
        }
        let placement = Placement::from_arg(&args.home, &args.placement)?;
        if !placement.away.values().any(|h| h == &self.name) {
            anyhow::bail!("nobody is placed on {}", self.name);
        }
        let mut roster = Roster::new(s.followers.len());
        roster.recorder = !args.no_recorder;
        let graph = Graph::new(roster);
        // what the participants placed here need of this host, checked before anything is made
        let needs = Needs::of_scenario(&graph, &s, true, |r| placement.host(r) == self.name);
        if let Some(why) = Host::here().refuse(&needs, s.followers.len(), "it cannot hold the run")
        {
            anyhow::bail!(why);
        }
        let (dir, lock) = RunDir::create_with_id(&self.runtime, run_id)?;
        if !dir.shm_files().is_empty() {
            drop(lock);
            let _ = std::fs::remove_dir_all(&dir.path);
            anyhow::bail!(
                "this host already has run {run}'s shared memory: it shares /dev/shm with the \
                 orchestrator's host (the same machine?); an agent lends another host, or a \
                 network namespace with a /dev/shm of its own (docs/multihost.md)"
            );
        }
        std::fs::write(dir.scenario_file(), s.to_bytes())?;
        let services = create_run_services(&dir, &graph, passive_buffer(s.dt))?;
        let delays = (
            DelayTable::create(&dir, graph.roles().len())?,
            graph.roles(),
        );
        let alive = Arc::new(AtomicBool::new(true));
        let flag = Arc::clone(&alive);
        let watch = self
            .session
            .liveliness()
            .declare_subscriber(zenoh_link::agent::orchestrator(run))
            .history(true)
            .callback(move |sample| {
                if sample.kind() == zenoh::sample::SampleKind::Delete {
                    flag.store(false, Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(|e| anyhow!("zenoh: watching the orchestrator: {e}"))?;
        let args = ParticipantArgs {
            runtime_dir: Some(self.runtime.clone()),
            zenoh: Some(self.endpoint.clone()),
            here: Some(self.name.clone()),
            zenoh_credentials: self.credentials.clone(),
            resume: None,
            ..args
        };
        tracing::info!("run {run}: prepared ({})", s.name);
        self.runs.insert(
            run.to_string(),
            AgentRun {
                dir,
                _lock: lock,
                services,
                delays,
                args,
                placement,
                supervisor: Supervisor::default(),
                scenario: s.name.clone(),
                started: std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_secs())
                    .unwrap_or(0),
                reported: Vec::new(),
                orchestrator_alive: alive,
                _orchestrator: watch,
            },
        );
        Ok(Reply::Done)
    }

    /// Sets the step delay of `participant`, placed here, in run `run`'s table.
    fn delay(&mut self, run: &str, participant: &str, delay: Delay) -> Result<Reply> {
        let name = self.name.clone();
        self.with_run(run, |r| {
            set_delay(r, &name, participant, delay)?;
            Ok(Reply::Done)
        })
    }

    fn start(
        &mut self,
        run: &str,
        participant: &str,
        delay: Delay,
        resume: Option<formation_runtime::session::Resume>,
    ) -> Result<Reply> {
        let name = self.name.clone();
        let bins = bin_dir()?;
        self.with_run(run, |r| {
            let role = Role::parse(participant)
                .filter(|role| r.placement.host(*role) == name)
                .ok_or_else(|| anyhow!("{participant} is not placed on {name}"))?;
            let program = role
                .binary()
                .filter(|_| role != Role::Clock)
                .ok_or_else(|| anyhow!("{participant} runs with the orchestrator"))?;
            set_delay(r, &name, participant, delay)?;
            let line = command_line(&r.dir, &r.args, role, resume)?;
            // their stderr is ours: the agent's log says what they say
            let p = r
                .supervisor
                .spawn(role, &bins.join(program), &line, Stdio::null(), None)?;
            tracing::info!("run {run}: started {participant} (pid {})", p.pid());
            let identity = p.identity.clone();
            // `formation ps` on this host shows the run's participants here
            write_run_info(&r.dir, &r.scenario, r.started, &r.supervisor, &[])?;
            Ok(Reply::Started { identity })
        })
    }

    fn signal(
        &mut self,
        run: &str,
        participant: &str,
        pid: u32,
        signal: i32,
        group: bool,
    ) -> Result<Reply> {
        let signal = Signal::try_from(signal).map_err(|e| anyhow!("signal {signal}: {e}"))?;
        self.with_run(run, |r| {
            let p = r
                .supervisor
                .children
                .iter_mut()
                .find(|p| p.pid() == pid && p.role.name() == participant)
                .ok_or_else(|| anyhow!("{participant} pid {pid} is not one of run {run}'s"))?;
            Ok(if p.send(signal, group) {
                Reply::Done
            } else {
                Reply::Failed(format!("{participant} pid {pid} has exited"))
            })
        })
    }

    /// Publishes the exits of the runs' participants, and ends runs whose orchestrator went.
    fn look_after_runs(&mut self) {
        let mut ended = Vec::new();
        for (run, r) in &mut self.runs {
            let exits = r.new_exits();
            publish(&self.session, &self.name, run, &exits);
            if !r.orchestrator_alive.load(Ordering::Relaxed) {
                ended.push(run.clone());
            }
        }
        for run in ended {
            tracing::warn!("run {run}: its orchestrator is gone; ending its processes here");
            self.finish(&run, "its orchestrator is gone");
        }
    }

    /// Ends run `run` here (`why`): every process stopped and its exit reported, the folder
    /// and shared memory removed.
    fn finish(&mut self, run: &str, why: &str) {
        let Some(mut r) = self.runs.remove(run) else {
            return;
        };
        tracing::info!("run {run}: {why}");
        r.supervisor.shutdown();
        let exits = r.new_exits();
        publish(&self.session, &self.name, run, &exits);
        drop(r.services);
        if let Err(e) = r.dir.remove() {
            tracing::warn!("removing {}: {e}", r.dir.path.display());
        }
    }
}

/// Tells run `run`'s orchestrator of `exits`.
fn publish(session: &zenoh::Session, agent: &str, run: &str, exits: &[Exit]) {
    for exit in exits {
        if let Ok(bytes) = serde_json::to_vec(exit) {
            let key = zenoh_link::agent::exits(agent, run);
            if let Err(e) = session.put(key, bytes).wait() {
                tracing::warn!("reporting an exit: {}", zenoh_link::plain(e));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::follows;
    use formation_tasks::limits::MAX_RESOLVED_SCENARIO_BYTES;

    #[test]
    fn a_scenario_piece_must_follow_the_bytes_held() {
        assert!(follows(&[], 0, 10).is_ok());
        assert!(follows(&[1, 2, 3], 3, 10).is_ok());
        // a piece after pieces that were dropped, or one sent twice
        let e = follows(&[], 12288, 10).unwrap_err().to_string();
        assert!(e.contains("at byte 12288, but 0 bytes"), "{e}");
        assert!(follows(&[1, 2, 3], 0, 10).is_err());
        let max = MAX_RESOLVED_SCENARIO_BYTES as usize;
        assert!(follows(&[], 0, max).is_ok());
        let e = follows(&[], 0, max + 1).unwrap_err().to_string();
        assert!(e.contains(&format!("at least {}", max + 1)), "{e}");
    }
}
