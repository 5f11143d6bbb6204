//! The orchestrator's side of a run spread over hosts: its Zenoh router (connected to every
//! agent named by `--host`, and listening on a Unix socket for the participants of its own
//! host), its liveliness for the run (agents end the run's processes when it goes), and one
//! link per agent that starts, signals and hears of the exits of the participants placed there.

use crate::hosts::access::Access;
use crate::hosts::protocol::{self, ask, Body, Exit, Reply, Request};
use anyhow::{anyhow, bail, Result};
use formation_runtime::identity::Identity;
use formation_runtime::session::Resume;
use formation_runtime::split::Remote;
use formation_runtime::{zenoh_link, ParticipantArgs, RunDir};
use formation_tasks::placement::Placement;
use formation_tasks::Role;
use std::collections::{BTreeMap, HashMap};
use std::os::unix::process::ExitStatusExt;
use std::process::ExitStatus;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long an agent named by `--host` has to show it is there.
const AGENT_WITHIN: Duration = Duration::from_secs(5);
/// The raw wait status of a process killed by SIGKILL: what a participant of a host whose
/// agent is gone counts as.
const KILLED: i32 = 9;

/// How a session this orchestrator opened to an agent failed, as Zenoh tells it among its
/// debug lines ([`EstablishmentWatch`]).
#[derive(Debug, Clone, PartialEq, Eq)]
enum Refusal {
    /// Its answer lacked the user-password exchange: the agent runs without a token.
    AgentHasNone,
    /// It closed the session after our proof: the tokens differ.
    Differs,
    /// It closed the session at our first message: it wants a token we did not give.
    WantsOne,
    /// We refused the agent's certificate, for this reason (rustls's).
    TheirCertificate(String),
    /// The agent refused ours, with this TLS alert.
    OurCertificate(String),
    /// A `tcp/` link closed at once: the agent may speak TLS there.
    ClosedAtOnce,
}

/// The last refusal seen, by the endpoint that refused.
static REFUSALS: std::sync::Mutex<BTreeMap<String, Refusal>> =
    std::sync::Mutex::new(BTreeMap::new());

/// What follows `marker` in `text`, without Zenoh's source location and what it adds after
/// (`. Retry in 1s`).
fn after(text: &str, marker: &str) -> Option<String> {
    let rest = zenoh_link::plain(text.split(marker).nth(1)?);
    Some(rest.split(". Retry").next().unwrap_or(&rest).to_string())
}

/// What to do about a certificate refused for `why` (rustls's reason or alert).
pub fn certificate_hint(why: &str, whose: &str) -> String {
    let why = why.to_ascii_lowercase();
    if why.contains("expired") || why.contains("notvalidyet") || why.contains("not valid yet") {
        format!(
            "{whose} is outside its dates: make a new one (`formation certs`), or set the clock \
             right"
        )
    } else {
        format!("{whose} must be signed by the authority of the other side's --tls-ca")
    }
}

/// Notes why Zenoh could not open a session to a configured peer (an agent), for
/// [`unreached`]: Zenoh says so only in a debug line of its own.
pub struct EstablishmentWatch;

/// The target of Zenoh's "Unable to connect to configured peer" lines.
pub const ESTABLISHMENT_TARGET: &str = "zenoh::net::runtime::orchestrator";

/// A tracing event's fields as one line of text.
pub fn event_text(event: &tracing::Event<'_>) -> String {
    struct Text(String);
    impl tracing::field::Visit for Text {
        fn record_debug(&mut self, _: &tracing::field::Field, value: &dyn std::fmt::Debug) {
            self.0.push_str(&format!("{value:?}"));
        }
    }
    let mut text = Text(String::new());
    event.record(&mut text);
    text.0
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for EstablishmentWatch {
    fn on_event(&self, event: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        let text = event_text(event);
        let Some(rest) = text.split("Unable to connect to configured peer ").nth(1) else {
            return;
        };
        let endpoint = rest.split('!').next().unwrap_or_default().to_string();
        let refusal = if rest.contains("UsrPwd extension - Recv InitSyn") {
            Refusal::AgentHasNone
        } else if rest.contains("in response to an OpenSyn") {
            Refusal::Differs
        } else if rest.contains("in response to an InitSyn") {
            Refusal::WantsOne
        } else if let Some(why) = after(rest, "invalid peer certificate: ") {
            Refusal::TheirCertificate(why)
        } else if let Some(alert) = after(rest, "received fatal alert: ") {
            Refusal::OurCertificate(alert)
        } else if endpoint.starts_with("tcp/") && rest.contains("early eof") {
            Refusal::ClosedAtOnce
        } else {
            return;
        };
        if let Ok(mut seen) = REFUSALS.lock() {
            seen.insert(endpoint, refusal);
        }
    }
}

/// Why the router could not reach every agent: for each host, whether anything answers at its
/// address at all (an agent that refuses our credentials closes the connection it accepted),
/// and if it does, how it refused.
fn unreached(
    e: formation_runtime::RuntimeError,
    endpoints: &BTreeMap<String, String>,
    token: bool,
) -> anyhow::Error {
    let mut why = Vec::new();
    let refusals = REFUSALS.lock().map(|r| r.clone()).unwrap_or_default();
    for (name, endpoint) in endpoints {
        let answers = zenoh_link::network_address(endpoint)
            .and_then(|a| a.parse::<std::net::SocketAddr>().ok())
            .map(|a| std::net::TcpStream::connect_timeout(&a, Duration::from_secs(2)).is_ok());
        why.push(match (answers, refusals.get(endpoint)) {
            (Some(false), _) => format!(
                "host {name} ({endpoint}): nothing answers there (is `formation agent --listen \
                 {endpoint}` running, and the address reachable?)"
            ),
            (_, Some(Refusal::TheirCertificate(why))) => format!(
                "host {name} ({endpoint}): this orchestrator refused its agent's certificate \
                 ({why}): {}, and name the address of --host {name}",
                certificate_hint(why, "the agent's --tls-cert")
            ),
            (_, Some(Refusal::OurCertificate(alert))) => format!(
                "host {name} ({endpoint}): its agent refused this orchestrator's certificate \
                 (TLS alert {alert}): {}",
                certificate_hint(alert, "this --tls-cert")
            ),
            (_, Some(Refusal::ClosedAtOnce)) => format!(
                "host {name} ({endpoint}): its agent closed the link in clear at once: does it \
                 listen on tls/ (then write --host {name}=tls/{})?",
                zenoh_link::network_address(endpoint).unwrap_or_default()
            ),
            (_, None) if endpoint.starts_with("tls/") => format!(
                "host {name} ({endpoint}): it answers but no TLS session came of it: does its \
                 agent listen on tcp/ (then write --host {name}=tcp/… with --plain-tcp)?"
            ),
            (_, Some(Refusal::AgentHasNone)) => format!(
                "host {name} ({endpoint}): its agent has no token (it was started without \
                 --token-file) and this run gives one: start the agent with the same \
                 --token-file, or run without"
            ),
            (_, Some(Refusal::WantsOne)) if !token => format!(
                "host {name} ({endpoint}): it answers but refused this orchestrator: its agent \
                 wants a token (--token-file)"
            ),
            _ if token => format!(
                "host {name} ({endpoint}): it answers but refused this orchestrator's \
                 credentials: the --token-file must hold the agent's token"
            ),
            _ => format!(
                "host {name} ({endpoint}): it answers but refused this orchestrator: its agent \
                 wants a token (--token-file)"
            ),
        });
    }
    anyhow!(
        "cannot reach every host of the run: {}\n  ({e})",
        why.join("; ")
    )
}

/// One agent of the run.
struct Link {
    endpoint: String,
    alive: Arc<AtomicBool>,
    /// Exits heard of, by (participant, pid): raw wait status.
    exits: Arc<Mutex<HashMap<(String, u32), i32>>>,
    _alive: zenoh::pubsub::Subscriber<()>,
    _exits: zenoh::pubsub::Subscriber<()>,
}

pub struct Hosts {
    pub placement: Placement,
    pub session: zenoh::Session,
    /// Where the participants on this host reach the router.
    pub local_endpoint: String,
    /// The credentials of the token, for the participants on this host.
    pub credentials: Option<std::path::PathBuf>,
    run: String,
    links: BTreeMap<String, Link>,
    _orchestrator: zenoh::liveliness::LivelinessToken,
}

/// Whether `scenario` (as `Scenario::to_bytes`) is small enough to send to other hosts.
pub fn sendable(scenario: &[u8]) -> Result<()> {
    let max = formation_tasks::limits::MAX_RESOLVED_SCENARIO_BYTES;
    if scenario.len() as u64 > max {
        bail!(
            "the scenario as this run resolved it (its file with --followers and every default \
             written out) is {} bytes, more than a run sends to other hosts ({max} bytes, \
             limits.rs): shorten its description or strings, or run it on one host",
            scenario.len()
        );
    }
    Ok(())
}

impl Hosts {
    /// Opens the router of run `dir` and reaches every agent of `endpoints` (name → endpoint);
    /// fails naming any host that does not answer.
    pub fn connect(
        dir: &RunDir,
        placement: Placement,
        endpoints: &BTreeMap<String, String>,
        access: &Access,
    ) -> Result<Self> {
        let local_endpoint = zenoh_link::local_endpoint(&dir.path);
        let credentials = match &access.token {
            Some(t) => {
                let path = dir.path.join("zenoh.credentials");
                zenoh_link::write_credentials(&path, t)?;
                Some(path)
            }
            None => None,
        };
        let connect: Vec<String> = endpoints.values().cloned().collect();
        let session = zenoh_link::router(
            std::slice::from_ref(&local_endpoint),
            &connect,
            AGENT_WITHIN,
            credentials.as_deref(),
            access.tls.as_ref(),
        )
        .map_err(|e| unreached(e, endpoints, access.token.is_some()))?;
        let orchestrator = session
            .liveliness()
            .declare_token(zenoh_link::agent::orchestrator(&dir.run))
            .wait()
            .map_err(|e| anyhow!("zenoh: declaring the run alive: {e}"))?;
        let mut links = BTreeMap::new();
        for (name, endpoint) in endpoints {
            links.insert(
                name.clone(),
                Self::link(&session, &dir.run, name, endpoint)?,
            );
        }
        Ok(Self {
            placement,
            session,
            local_endpoint,
            credentials,
            run: dir.run.clone(),
            links,
            _orchestrator: orchestrator,
        })
    }

    fn link(session: &zenoh::Session, run: &str, name: &str, endpoint: &str) -> Result<Link> {
        let alive = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&alive);
        let alive_sub = session
            .liveliness()
            .declare_subscriber(zenoh_link::agent::alive(name))
            .history(true)
            .callback(move |s| {
                flag.store(
                    s.kind() == zenoh::sample::SampleKind::Put,
                    Ordering::Relaxed,
                )
            })
            .wait()
            .map_err(|e| anyhow!("zenoh: watching agent {name}: {e}"))?;
        let exits = Arc::new(Mutex::new(HashMap::new()));
        let heard = Arc::clone(&exits);
        let exits_sub = session
            .declare_subscriber(zenoh_link::agent::exits(name, run))
            .callback(move |s| {
                if let Ok(e) = serde_json::from_slice::<Exit>(&s.payload().to_bytes()) {
                    if let Ok(mut m) = heard.lock() {
                        m.insert((e.participant, e.pid), e.wait_status);
                    }
                }
            })
            .wait()
            .map_err(|e| anyhow!("zenoh: listening to agent {name}: {e}"))?;
        let start = Instant::now();
        while !alive.load(Ordering::Relaxed) {
            if start.elapsed() > AGENT_WITHIN {
                bail!(
                    "host {name} ({endpoint}): no agent named {name} answered within \
                     {AGENT_WITHIN:?} (is `formation agent --name {name} --listen {endpoint}` \
                     running there?)"
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(Link {
            endpoint: endpoint.to_string(),
            alive,
            exits,
            _alive: alive_sub,
            _exits: exits_sub,
        })
    }

    /// What a participant on this host needs to reach the others.
    pub fn remote(&self) -> Remote {
        Remote::new(
            self.placement.clone(),
            self.placement.home.clone(),
            self.session.clone(),
        )
    }

    /// The host whose agent runs `role`, if not this one (under `--transport zenoh` every
    /// participant is a host of its own, all of them here).
    pub fn away(&self, role: Role) -> Option<&str> {
        let h = self.placement.host(role);
        self.links.contains_key(h).then_some(h)
    }

    /// What `host`'s agent answers to `body`, as it says it.
    fn answer(&self, host: &str, body: Body) -> Result<Reply> {
        let link = self
            .links
            .get(host)
            .ok_or_else(|| anyhow!("no --host {host}=<endpoint> for this placement"))?;
        if !link.alive.load(Ordering::Relaxed) {
            bail!("host {host} ({}): its agent is gone", link.endpoint);
        }
        ask(
            &self.session,
            host,
            &Request {
                protocol: protocol::PROTOCOL,
                run: self.run.clone(),
                body,
            },
        )
    }

    fn ask(&self, host: &str, body: Body) -> Result<Reply> {
        match self.answer(host, body)? {
            Reply::Refused(why) => bail!("host {host} refused: {why}"),
            Reply::Failed(why) => bail!("host {host}: {why}"),
            r => Ok(r),
        }
    }

    /// Hands every agent the run's scenario (one that is [`sendable`], checked before the
    /// hosts were reached) and the arguments its participants share; stops between two pieces
    /// of the scenario once `stop` is set.
    pub fn prepare(
        &self,
        scenario: &[u8],
        args: &ParticipantArgs,
        stop: &AtomicBool,
    ) -> Result<()> {
        // a large scenario goes in pieces, the last one with the arguments
        let mut parts: Vec<&[u8]> = scenario.chunks(protocol::SCENARIO_PART).collect();
        let last = parts.pop().unwrap_or_default();
        let offset = |i: usize| (i * protocol::SCENARIO_PART) as u64;
        for host in self.links.keys() {
            // an agent of another version is refused before it is handed anything
            let hello = self.answer(host, Body::Hello)?;
            if let Some(why) = protocol::unspoken_by(host, &hello) {
                bail!("{why}");
            }
            for (i, part) in parts.iter().enumerate() {
                if stop.load(Ordering::Relaxed) {
                    bail!("stopped while sending the scenario to host {host}");
                }
                self.ask(
                    host,
                    Body::ScenarioPart {
                        offset: offset(i),
                        bytes: part.to_vec(),
                    },
                )?;
            }
            self.ask(
                host,
                Body::Prepare {
                    offset: offset(parts.len()),
                    scenario: last.to_vec(),
                    args: Box::new(args.clone()),
                },
            )?;
        }
        Ok(())
    }

    /// Starts `role` on its host; the process as the agent recorded it.
    pub fn start(
        &self,
        role: Role,
        delay: formation_runtime::delays::Delay,
        resume: Option<Resume>,
    ) -> Result<Identity> {
        let host = self
            .away(role)
            .ok_or_else(|| anyhow!("{} runs here", role.name()))?;
        match self.ask(
            host,
            Body::Start {
                participant: role.name(),
                delay,
                resume,
            },
        )? {
            Reply::Started { identity } => Ok(identity),
            r => bail!("host {host}: unexpected answer {r:?}"),
        }
    }

    /// Delays each step of `role`, on its host, as `delay` says from now on.
    pub fn delay(&self, role: Role, delay: formation_runtime::delays::Delay) -> Result<()> {
        let host = self
            .away(role)
            .ok_or_else(|| anyhow!("{} runs here", role.name()))?;
        match self.ask(
            host,
            Body::Delay {
                participant: role.name(),
                delay,
            },
        )? {
            Reply::Done => Ok(()),
            r => bail!("host {host}: unexpected answer {r:?}"),
        }
    }

    /// Sends `signal` to `role`'s process `pid` on `host`; false if it is gone.
    pub fn signal(&self, host: &str, role: Role, pid: u32, signal: i32, group: bool) -> bool {
        self.ask(
            host,
            Body::Signal {
                participant: role.name(),
                pid,
                signal,
                group,
            },
        )
        .is_ok()
    }

    /// How `role`'s process `pid` on `host` exited, if it has: as its agent reported, or as
    /// killed when the agent itself is gone.
    pub fn exit_status(&self, host: &str, role: Role, pid: u32) -> Option<ExitStatus> {
        let link = self.links.get(host)?;
        let heard = link
            .exits
            .lock()
            .ok()
            .and_then(|m| m.get(&(role.name(), pid)).copied());
        match heard {
            Some(raw) => Some(ExitStatus::from_raw(raw)),
            None if !link.alive.load(Ordering::Relaxed) => Some(ExitStatus::from_raw(KILLED)),
            None => None,
        }
    }

    /// If `role` ran on a host whose agent is gone: what became of that host, for a message.
    pub fn lost(&self, role: Role) -> Option<String> {
        let host = self.away(role)?;
        let link = self.links.get(host)?;
        (!link.alive.load(Ordering::Relaxed)).then(|| {
            format!(
                "lost host {host} ({}): its agent, the host or the link to it is gone (its \
                 connection closed, or nothing came for {} s)",
                link.endpoint,
                zenoh_link::LEASE_MS / 1000
            )
        })
    }

    /// Clears dead participants' ports on `host` before a restart there.
    pub fn forget_dead(&self, host: &str) -> Result<()> {
        self.ask(host, Body::ForgetDead).map(|_| ())
    }

    /// Ends the run on every agent still there.
    pub fn finish(&self) {
        for (host, link) in &self.links {
            if link.alive.load(Ordering::Relaxed) {
                if let Err(e) = self.ask(host, Body::Finish) {
                    tracing::debug!("ending the run on {host}: {e:#}");
                }
            }
        }
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use formation_tasks::limits::MAX_RESOLVED_SCENARIO_BYTES;

    #[test]
    fn a_scenario_larger_than_a_run_sends_is_refused_naming_both_sizes() {
        let max = MAX_RESOLVED_SCENARIO_BYTES as usize;
        assert!(super::sendable(&vec![0; max]).is_ok());
        let e = super::sendable(&vec![0; max + 1]).unwrap_err().to_string();
        assert!(
            e.contains(&format!("is {} bytes", max + 1)) && e.contains(&format!("({max} bytes")),
            "{e}"
        );
    }
}
