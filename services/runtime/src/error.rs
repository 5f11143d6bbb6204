//! Why a participant process cannot go on, and the exit code that says so.

use super::run_dir;
use std::time::Duration;

/// Why a participant process cannot go on.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error("iceoryx2: {what}: {detail}")]
    Ipc { what: String, detail: String },
    #[error(
        "service {service} exists with another message type or layout (this build speaks {expected}): \
         is a participant of another protocol version running in this run?"
    )]
    IncompatibleType { service: String, expected: String },
    #[error(
        "scenario hash mismatch: the run expects {expected}, but {file} has {found}; refusing to join"
    )]
    ScenarioMismatch {
        expected: String,
        found: String,
        file: String,
    },
    #[error(transparent)]
    Scenario(#[from] formation_tasks::scenario::ScenarioError),
    #[error(transparent)]
    Task(#[from] formation_tasks::TaskError),
    #[error(transparent)]
    Placement(#[from] formation_tasks::error::PlacementError),
    #[error(
        "runtime folder {path}: {problem}; choose another with FORMATION_RUNTIME_DIR or \
         --runtime-dir (at most {} bytes)",
        run_dir::MAX_RUNTIME_DIR_BYTES
    )]
    RuntimeDir { path: String, problem: String },
    #[error("gave up waiting for {what} after {after:?}")]
    Timeout { what: String, after: Duration },
    #[error("stopped by a signal")]
    Stopped,
    #[error("{role} made a {payload} of {robot:?}, which it does not publish")]
    NotPublished {
        role: String,
        payload: &'static str,
        robot: Option<String>,
    },
    #[error("{role}: the run has {followers} followers")]
    NotInRun { role: String, followers: u32 },
    #[error(transparent)]
    Record(#[from] formation_tasks::record::RecordError),
    #[error("participants still running {after:?} after the last tick")]
    StillRunning { after: Duration },
    /// What the run's supervision (the orchestrator, [`crate::record_loop::Watch`]) met.
    #[error(transparent)]
    Watch(Box<dyn std::error::Error + Send + Sync>),
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// Zenoh, between the hosts of a run, refused or failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The benchmark's socket baseline failed.
    #[error("uds: {0}")]
    Uds(String),
    /// A file of the run could not be made, read or mapped.
    #[error("{path}: {problem}")]
    File { path: String, problem: String },
    /// An argument of the participant's command line that cannot be.
    #[error("{0}")]
    Argument(String),
    /// A message sent on a service of another payload.
    #[error("{service}: a {payload} sent on a service of {carries}")]
    WrongPayload {
        service: String,
        payload: &'static str,
        carries: String,
    },
    #[error("{service}: a snapshot of {bytes} bytes exceeds the run's {capacity} (limits.rs)")]
    SnapshotTooLarge {
        service: String,
        bytes: usize,
        capacity: usize,
    },
    #[error("the run has no {0} stream")]
    NoStream(String),
    #[error("writing the clock's report: {0}")]
    Report(String),
}

impl RuntimeError {
    pub(crate) fn ipc(what: impl Into<String>, detail: impl std::fmt::Debug) -> Self {
        RuntimeError::Ipc {
            what: what.into(),
            detail: format!("{detail:?}"),
        }
    }
}

/// The exit code of a participant process for a result.
pub fn exit_code(name: &str, result: Result<(), RuntimeError>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(RuntimeError::Stopped) => std::process::ExitCode::from(130),
        Err(e) => {
            crate::say_line(format_args!("{name}: error: {e}"));
            std::process::ExitCode::FAILURE
        }
    }
}
