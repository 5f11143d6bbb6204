//! What a participant needs of the wire, so the same tick loop runs over iceoryx2 (every run)
//! or over Unix datagram sockets (the benchmark's baseline): sources to read messages from,
//! sinks to send them to named consumers, and a way to sleep until something arrives.

use super::RuntimeError;
use iceoryx2::prelude::ZeroCopySend;
use ipc_types::{Plain, Snapshot, Stamped};
use std::fmt::Debug;
use std::time::Duration;

/// A wire message: zero-copy for iceoryx2, plain bytes for a socket, stamped with run and tick.
pub trait Message: Debug + ZeroCopySend + Plain + Stamped {}
impl<T: Debug + ZeroCopySend + Plain + Stamped> Message for T {}

/// Where messages of one service arrive, oldest first.
pub trait Source<T> {
    /// The next message waiting, without blocking.
    fn next(&mut self) -> Result<Option<T>, RuntimeError>;
}

/// Where a participant sends messages of one service.
pub trait Sink<T> {
    fn send(&self, message: T) -> Result<(), RuntimeError>;
}

/// Sleeps until a message may have arrived, or for at most `slice`.
pub trait Block {
    fn block(&self, slice: Duration) -> Result<(), RuntimeError>;
}

/// Which wire a run uses.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum TransportKind {
    /// iceoryx2 zero-copy publish-subscribe with events: the product.
    #[default]
    Iceoryx2,
    /// Unix datagram sockets, one per participant: the benchmark's baseline only (no recorder,
    /// no fault recovery).
    Uds,
}

impl TransportKind {
    pub fn name(self) -> &'static str {
        match self {
            TransportKind::Iceoryx2 => "iceoryx2",
            TransportKind::Uds => "uds",
        }
    }
}

/// What opening a participant's transport needs to know.
#[derive(Debug, Clone)]
pub struct Endpoint<'a> {
    pub dir: &'a super::RunDir,
    /// The participant's own name ([`super::Role::name`], or any name for a benchmark peer).
    pub me: &'a str,
    /// Followers of the run (sizes iceoryx2's services).
    pub followers: usize,
    /// Whether senders must wake blocked consumers (false when every participant spins).
    pub notify: bool,
}

/// One participant's connection to the others.
pub trait Transport: Sized {
    type Source<T: Message>: Source<T>;
    type Sink<T: Message>: Sink<T>;
    type SnapshotSource: Source<Snapshot>;
    type SnapshotSink: Sink<Snapshot>;

    fn open(at: &Endpoint<'_>) -> Result<Self, RuntimeError>;

    /// Messages published on `service`.
    fn source<T: Message>(&self, service: &str) -> Result<Self::Source<T>, RuntimeError>;

    /// Publishes on `service`; `consumers` are the participants that wait for it.
    fn sink<T: Message>(
        &self,
        service: &str,
        consumers: &[String],
    ) -> Result<Self::Sink<T>, RuntimeError>;

    /// Snapshots published on `service`, each of up to `capacity` bytes.
    fn snapshot_source(
        &self,
        service: &str,
        capacity: usize,
    ) -> Result<Self::SnapshotSource, RuntimeError>;

    /// Publishes snapshots of up to `capacity` bytes on `service` (nobody waits for them).
    fn snapshot_sink(
        &self,
        service: &str,
        capacity: usize,
    ) -> Result<Self::SnapshotSink, RuntimeError>;

    /// Runs `f` with a [`Block`] that sleeps until this participant may have input.
    fn with_block<R>(
        &self,
        f: impl FnOnce(&dyn Block) -> Result<R, RuntimeError>,
    ) -> Result<R, RuntimeError>;
}
