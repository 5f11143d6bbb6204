//! Why a task cannot be built or resumed.

/// Why a task cannot be built, frozen or thawed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TaskError {
    /// The run has no such participant (its scenario has fewer followers).
    #[error("{role}: the scenario has {followers} followers (1 to {followers})")]
    NoSuchParticipant { role: String, followers: usize },
    /// The task is not the one the role asks for.
    #[error("{role} is no {kind}")]
    WrongRole { role: String, kind: &'static str },
    /// A stand-in is made from what a participant published last, not built from a scenario.
    #[error("a stand-in for {role} is made by the orchestrator, not built")]
    StandIn { role: String },
    #[error("encoding the resumable state: {0}")]
    Encode(String),
    #[error("decoding the resumable state: {0}")]
    Decode(String),
    /// A fork of a run into a scenario its state cannot carry.
    #[error("a fork cannot carry the state of {what}")]
    Fork { what: String },
}

/// Why a placement of participants on hosts is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlacementError {
    #[error("host name {name:?}: use 1 to 32 letters, digits, '-' or '_'")]
    HostName { name: String },
    #[error("placement {pair:?}: write <participant>=<host>")]
    Pair { pair: String },
    #[error("placement {pair:?}: {what}")]
    Participant { pair: String, what: String },
}
