//! What a participant needs of the wire, so the same tick loop runs over iceoryx2 (every run)
//! or over Unix datagram sockets (the benchmark's baseline): a source of one stream's messages,
//! a sink that publishes on a stream and wakes its waiting consumers, and a way to sleep until
//! something arrives. Ports are opened from a [`Stream`] of the tick graph; each transport turns
//! its payload into what it needs (iceoryx2 zero-copy types, plain bytes for a socket).

use super::RuntimeError;
use formation_tasks::graph::Stream;
use ipc_types::Message;
use std::time::Duration;

/// Where messages of one stream arrive, oldest first.
pub trait Source {
    /// The next message waiting, without blocking.
    fn next(&mut self) -> Result<Option<Message>, RuntimeError>;

    /// The next message waiting, without blocking, written into `slot` (`None` when nothing
    /// waits); says whether one came. A source that can overwrites the payload in place: a
    /// `Message` is as large as its largest payload (a scan), and moving a returned one from
    /// layer to layer costs more than the receive.
    fn next_into(&mut self, slot: &mut Option<Message>) -> Result<bool, RuntimeError> {
        *slot = self.next()?;
        Ok(slot.is_some())
    }
}

/// Where a participant sends messages of one stream.
pub trait Sink {
    fn send(&self, message: &Message) -> Result<(), RuntimeError>;
}

/// Refuses a snapshot larger than the run's `capacity` (which sizes its service).
pub fn check_snapshot(
    service: &str,
    message: &Message,
    capacity: usize,
) -> Result<(), RuntimeError> {
    match message {
        Message::Snapshot(s) if s.data.len() > capacity => Err(RuntimeError::SnapshotTooLarge {
            service: service.to_string(),
            bytes: s.data.len(),
            capacity,
        }),
        _ => Ok(()),
    }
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
    /// Every hop over Zenoh, even on one host (each participant as if on a host of its own):
    /// what a hop between hosts costs, for the benchmark.
    Zenoh,
}

impl TransportKind {
    pub fn name(self) -> &'static str {
        match self {
            TransportKind::Iceoryx2 => "iceoryx2",
            TransportKind::Uds => "uds",
            TransportKind::Zenoh => "zenoh",
        }
    }
}

/// What opening a participant's transport needs to know.
#[derive(Debug, Clone)]
pub struct Endpoint<'a> {
    pub dir: &'a super::RunDir,
    /// The participant's own name ([`formation_tasks::Role::name`], or any name for a benchmark peer).
    pub me: &'a str,
    /// Participants of the run (sizes iceoryx2's services).
    pub participants: usize,
    /// Bytes a snapshot of this run may need.
    pub snapshot_capacity: usize,
    /// Whether senders must wake blocked consumers (false when every participant spins).
    pub notify: bool,
    /// Where the others run, for a run spread over hosts ([`super::split::Split`]).
    pub remote: Option<&'a super::remote::Remote>,
    /// Ticks of the run (none for a benchmark's ping-pong): a message of its last tick for a
    /// consumer of the tick before is never read.
    pub ticks: Option<u64>,
}

/// One participant's connection to the others.
pub trait Transport: Sized {
    fn open(at: &Endpoint<'_>) -> Result<Self, RuntimeError>;

    /// The messages published on `stream`.
    fn source(&self, stream: &Stream) -> Result<Box<dyn Source>, RuntimeError>;

    /// Publishes on `stream`; after each send it wakes the stream's waiting consumers (those
    /// the run has).
    fn sink(&self, stream: &Stream) -> Result<Box<dyn Sink>, RuntimeError>;

    /// Clears what participants that died left in the transport (iceoryx2: their nodes'
    /// ports, [`super::dead_ports`]), so that their successors start clean; says what it
    /// cleared.
    fn forget_dead(&self) -> super::dead_ports::Cleared {
        super::dead_ports::Cleared::default()
    }

    /// The run goes on without `host` (its agent, the host or the link is gone): sends nothing
    /// there from now on, and waits for nobody there (a run spread over hosts only).
    fn lose_host(&self, _host: &str) {}

    /// Runs `f`, the sends of one step: a transport may hold back what crosses to another host
    /// until `f` ends, and send it together ([`super::crossing`]).
    fn batch<R>(&self, f: impl FnOnce() -> Result<R, RuntimeError>) -> Result<R, RuntimeError> {
        f()
    }

    /// Runs `f` with a [`Block`] that sleeps until this participant may have input.
    fn with_block<R>(
        &self,
        f: impl FnOnce(&dyn Block) -> Result<R, RuntimeError>,
    ) -> Result<R, RuntimeError>;
}
