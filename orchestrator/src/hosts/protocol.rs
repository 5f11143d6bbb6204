//! What an orchestrator and a `formation agent` say to each other over Zenoh: requests are
//! JSON in the payload of a query to the agent, each answered by one reply; exits of the
//! participants an agent started are published to the run's orchestrator. A request carries
//! typed fields only: the agent builds every command line itself, for its own programs. Who may
//! ask is settled underneath: with a token, no Zenoh session opens with an agent unless it
//! proves it has the token (Zenoh's user-password challenge, [`zenoh_link::router`]).

use anyhow::{anyhow, bail, Context, Result};
use formation_runtime::delays::Delay;
use formation_runtime::identity::Identity;
use formation_runtime::session::Resume;
use formation_runtime::zenoh_link;
use formation_runtime::ParticipantArgs;
use serde::{Deserialize, Serialize};
use std::time::Duration;
use zenoh::Wait;

/// How long an agent has to answer a request.
pub const ANSWER_WITHIN: Duration = Duration::from_secs(10);

/// The version of what crosses between hosts: the requests, replies and exits here, and what
/// the participants send each other (`ipc-types`, the bundles of `crossing.rs`). An agent
/// refuses a request of another, and an orchestrator asks each agent which it speaks
/// ([`Body::Hello`]) before it hands it a run; raise it with any change to them.
pub const PROTOCOL: u32 = 3;

/// What an agent answers to a request it cannot read (an agent from before [`PROTOCOL`] says
/// the same).
pub const NOT_OURS: &str = "not a request of this formation version";

/// The version a request says it speaks, read before the rest of it: a request of another
/// version may not parse as one of this version.
#[derive(Debug, Deserialize)]
pub struct Versioned {
    #[serde(default = "before_versions")]
    pub protocol: u32,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct Request {
    /// The [`PROTOCOL`] of the orchestrator that asks; 1 before requests carried it.
    #[serde(default = "before_versions")]
    pub protocol: u32,
    /// The run the request is about (16 hex digits).
    pub run: String,
    pub body: Body,
}

fn before_versions() -> u32 {
    1
}

impl Versioned {
    /// Why an agent named `agent` will not answer this request: it speaks another
    /// [`PROTOCOL`].
    pub fn unspoken(&self, agent: &str) -> Option<String> {
        (self.protocol != PROTOCOL).then(|| {
            format!(
                "agent {agent} speaks version {PROTOCOL} of formation's host protocol, the \
                 orchestrator version {}: run the same build of formation on every host",
                self.protocol
            )
        })
    }
}

/// Why the agent of `host` cannot take this orchestrator's runs, from its answer to a
/// [`Body::Hello`]: another version, or one from before versions that cannot read the request.
pub fn unspoken_by(host: &str, reply: &Reply) -> Option<String> {
    let same = "run the same build of formation on every host";
    match reply {
        Reply::Speaks { protocol } if *protocol == PROTOCOL => None,
        Reply::Speaks { protocol } => Some(format!(
            "host {host}: its agent speaks version {protocol} of formation's host protocol, \
             this orchestrator version {PROTOCOL}: {same}"
        )),
        Reply::Refused(why) if why == NOT_OURS => Some(format!(
            "host {host}: its agent cannot read this orchestrator's requests (it is of an \
             older formation, from before version {PROTOCOL} of the host protocol): {same}"
        )),
        _ => None,
    }
}

#[derive(Debug, Serialize, Deserialize)]
pub enum Body {
    /// Which version of the host protocol the agent speaks ([`Reply::Speaks`]).
    Hello,
    /// A piece of the run's scenario, which comes before its `Prepare` when it is too large
    /// for one request ([`zenoh_link::MAX_MESSAGE`]).
    /// `offset` is where its bytes start in the scenario: the agent checks it holds every
    /// byte before.
    ScenarioPart { offset: u64, bytes: Vec<u8> },
    /// Make the run's folder and iceoryx2 services on the agent's host, with the run's scenario
    /// (as `Scenario::to_bytes`: the `ScenarioPart`s before, then this, from `offset`) and the
    /// arguments its participants share.
    Prepare {
        offset: u64,
        scenario: Vec<u8>,
        args: Box<ParticipantArgs>,
    },
    /// Start one participant placed on the agent's host, with an injected step delay and from
    /// a snapshot when it is a restart.
    Start {
        participant: String,
        delay: Delay,
        resume: Option<Resume>,
    },
    /// Delay each step of a participant placed on the agent's host from now on (a live
    /// `delay` fault).
    Delay { participant: String, delay: Delay },
    /// Send `signal` to the participant's process (to its process group if `group`).
    Signal {
        participant: String,
        pid: u32,
        signal: i32,
        group: bool,
    },
    /// Clear the ports of dead participants from the host's services before a restart.
    ForgetDead,
    /// Stop every process of the run and remove its folder and shared memory.
    Finish,
}

#[derive(Debug, Serialize, Deserialize)]
pub enum Reply {
    Done,
    /// The agent's [`PROTOCOL`], the answer to [`Body::Hello`].
    Speaks {
        protocol: u32,
    },
    Started {
        identity: Identity,
    },
    /// The agent will not do it (wrong token, a participant not placed there, bad fields).
    Refused(String),
    /// It tried and failed.
    Failed(String),
}

/// A participant process that has exited, as its agent saw it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Exit {
    pub participant: String,
    pub pid: u32,
    /// The raw wait status (`ExitStatusExt::from_raw` makes it an `ExitStatus`).
    pub wait_status: i32,
}

/// Bytes of a scenario a request carries at most: in JSON a byte takes up to 4.
pub const SCENARIO_PART: usize = 12 * 1024;

/// Sends `request` to agent `name` through `session` and waits for its reply.
pub fn ask(session: &zenoh::Session, name: &str, request: &Request) -> Result<Reply> {
    let key = zenoh_link::agent::requests(name);
    let payload = serde_json::to_vec(request)?;
    if payload.len() > zenoh_link::MAX_MESSAGE {
        bail!(
            "host {name}: a request of {} bytes, more than a link carries ({} bytes)",
            payload.len(),
            zenoh_link::MAX_MESSAGE
        );
    }
    let replies = session
        .get(&key)
        .payload(payload)
        .timeout(ANSWER_WITHIN)
        .wait()
        .map_err(|e| anyhow!("zenoh: asking agent {name}: {e}"))?;
    let Ok(reply) = replies.recv() else {
        bail!(
            "host {name}: no agent named {name} answered within {ANSWER_WITHIN:?} (is \
             `formation agent --name {name}` running there, and reachable?)"
        );
    };
    let sample = reply
        .result()
        .map_err(|e| anyhow!("host {name}: the agent answered with an error: {e:?}"))?;
    serde_json::from_slice(&sample.payload().to_bytes())
        .with_context(|| format!("host {name}: an answer that is not one of ours"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The version `request` (JSON) says it speaks.
    fn version_of(request: &str) -> Versioned {
        serde_json::from_str(request).unwrap()
    }

    #[test]
    fn an_agent_answers_only_its_own_protocol_and_names_both() {
        let ours = Request {
            protocol: PROTOCOL,
            run: "0123456789abcdef".into(),
            body: Body::Finish,
        };
        let text = serde_json::to_string(&ours).unwrap();
        assert_eq!(version_of(&text).unspoken("b"), None);
        // what an orchestrator sent before requests carried a protocol
        let old = version_of(r#"{"run": "0123456789abcdef", "body": "Finish"}"#);
        assert_eq!(old.protocol, 1);
        let why = old.unspoken("b").unwrap();
        assert!(
            why.contains(&format!("agent b speaks version {PROTOCOL} "))
                && why.contains("the orchestrator version 1:")
                && why.contains("same build"),
            "{why}"
        );
        // a later version's request is refused by its version, even one this agent cannot
        // parse as a request
        let newer = format!(
            r#"{{"protocol": {}, "run": "x", "body": {{"Later": 1}}}}"#,
            PROTOCOL + 1
        );
        assert!(serde_json::from_str::<Request>(&newer).is_err());
        assert!(version_of(&newer).unspoken("b").is_some());
    }

    #[test]
    fn an_orchestrator_takes_only_an_agent_of_its_protocol() {
        assert_eq!(
            unspoken_by("b", &Reply::Speaks { protocol: PROTOCOL }),
            None
        );
        let other = unspoken_by(
            "b",
            &Reply::Speaks {
                protocol: PROTOCOL + 1,
            },
        )
        .unwrap();
        assert!(
            other.contains(&format!("speaks version {} ", PROTOCOL + 1))
                && other.contains(&format!("this orchestrator version {PROTOCOL}:")),
            "{other}"
        );
        // an agent from before versions cannot read a Hello
        let old = unspoken_by("b", &Reply::Refused(NOT_OURS.into())).unwrap();
        assert!(old.contains("host b: its agent cannot read"), "{old}");
        // another refusal is the agent's own to say
        assert_eq!(
            unspoken_by("b", &Reply::Refused("wrong token".into())),
            None
        );
    }
}
