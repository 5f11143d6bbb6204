//! The iceoryx2 transport, in the shape of iceoryx2's own examples: a sink is a publisher plus
//! the notifiers that wake its consumers, a source a subscriber, and a participant blocks on its
//! own wake-up listener in a WaitSet. Every port is opened from a stream of the tick graph
//! ([`super::graph`]); its payload picks the zero-copy type (`#[repr(C)]` structs of
//! `ipc-types`, or a byte slice with a [`Header`] for snapshots).

use super::run_dir::{RunDir, SOCKET_PATH_MAX};
use super::transport::{check_snapshot, Block, Endpoint, Sink, Source, Transport};
use super::RuntimeError;
use formation_tasks::graph::{Graph, Stream, RECORDER_WINDOW};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::prelude::{Config, FileName, Path as IoxPath, SemanticString};
use ipc_types::{
    Ack, Carried, Command, Header, Message, Payload, RobotState, Scan, Snapshot, Tick, VirtualState,
};
use std::cell::RefCell;
use std::collections::HashMap;
use std::fmt::Debug;
use std::rc::Rc;
use std::time::Duration;

/// Samples a subscriber of a data service holds per publisher: lockstep keeps every publisher
/// within two ticks of its consumers, and a replay after a restart adds two more; the
/// recorder may be [`RECORDER_WINDOW`] ticks behind on top.
pub const SUBSCRIBER_BUFFER: usize = 8 + RECORDER_WINDOW as usize;
/// Headroom for subscribers beyond the run's own (recorders, `formation ps`, other languages).
pub const EXTRA_SUBSCRIBERS: usize = 16;
/// How often the orchestrator starts the clock, which is started again at once when it is
/// killed before it is ready. An attempt killed after it opened its ports leaves them in the
/// services until the next death clears the dead ports, so the services have room for them.
/// (Clearing them before each attempt can block for seconds on a process killed while it made
/// its node, and leaves the participants already running deaf to the next clock's ticks.)
pub const CLOCK_START_ATTEMPTS: usize = 10;
/// Listeners a participant's wake-up event has room for: its own, and those left by processes
/// of its role killed while they started ([`CLOCK_START_ATTEMPTS`]).
pub const WAKE_LISTENERS: usize = 16;
/// Samples the recorder holds of each snapshot service (it keeps only the latest).
pub const SNAPSHOT_BUFFER: usize = 4;
/// The iceoryx2 release this build speaks (`Cargo.lock`; checked by
/// `iceoryx2_version_is_the_locked_one`): a client must use the same one.
pub const ICEORYX2_VERSION: &str = "0.10.0";
/// Seconds of ticks a passive subscriber (a logger, a plot, the Python client) may fall behind
/// on the tick, state, virtual-state and command services before it loses a sample: the
/// services allow its subscriber a buffer of that many ticks ([`passive_buffer`]). The run's
/// own subscribers keep their [`ServiceLimits::buffer`].
pub const PASSIVE_WINDOW_S: f64 = 2.5;
/// The passive buffer of a run is at most this many samples (a run with a tiny `dt`).
pub const MAX_PASSIVE_BUFFER: usize = 4096;

/// Samples a passive subscriber may hold per publisher of a run ticking every `dt` seconds:
/// [`PASSIVE_WINDOW_S`] of ticks, at least [`SUBSCRIBER_BUFFER`], at most [`MAX_PASSIVE_BUFFER`]
/// (256 at dt = 10 ms).
pub fn passive_buffer(dt: f64) -> usize {
    let ticks = (PASSIVE_WINDOW_S / dt).ceil();
    if ticks.is_finite() && ticks > 0.0 {
        (ticks as usize).clamp(SUBSCRIBER_BUFFER, MAX_PASSIVE_BUFFER)
    } else {
        SUBSCRIBER_BUFFER
    }
}

/// Whether passive subscribers read a service of `payload` (and so get [`passive_buffer`]).
pub fn is_watched(payload: Payload) -> bool {
    matches!(
        payload,
        Payload::Tick | Payload::RobotState | Payload::VirtualState | Payload::Command
    )
}

/// Samples each subscriber of `stream`'s service may hold per publisher, as the service is
/// created: the run's own buffer, or a passive subscriber's where one may read it.
pub fn service_buffer(stream: &Stream, limits: &ServiceLimits, passive: usize) -> usize {
    let own = limits.buffer(stream.payload);
    match is_watched(stream.payload) {
        true => own.max(passive),
        false => own,
    }
}

/// Limits of every service of a run, from how many participants it has.
#[derive(Debug, Clone, Copy)]
pub struct ServiceLimits {
    /// Processes that take part (clock, world, leader, 2 per follower, recorder).
    pub participants: usize,
    pub nodes: usize,
    /// Every participant publishes acks; room too for restarted processes.
    pub publishers: usize,
    pub subscribers: usize,
    pub notifiers: usize,
}

impl ServiceLimits {
    /// The limits of the services of run `graph`.
    pub fn of(graph: &Graph) -> Self {
        Self::for_participants(graph.roles().len())
    }

    /// The limits of one stream's service: room for its publishers twice over (a restarted one
    /// beside the dead one) and the orchestrator's (replays, stand-ins), and for its consumers
    /// twice over and passive subscribers; a stream of the clock's has room for the
    /// publishers of every clock killed while it started too ([`CLOCK_START_ATTEMPTS`]). Every
    /// receive walks the service's publisher slots, so they are as few as the stream needs,
    /// not one per participant.
    pub fn for_stream(&self, stream: &Stream) -> Self {
        let dead_clocks = if stream.publishers.contains(&formation_tasks::Role::Clock) {
            CLOCK_START_ATTEMPTS - 1
        } else {
            0
        };
        Self {
            publishers: 2 * stream.publishers.len() + 2 + dead_clocks,
            subscribers: 2 * stream.consumers.len() + EXTRA_SUBSCRIBERS,
            ..*self
        }
    }

    /// The limits of the services of a run with `participants` participants.
    pub fn for_participants(participants: usize) -> Self {
        Self {
            participants,
            nodes: participants + EXTRA_SUBSCRIBERS,
            publishers: 2 * participants,
            subscribers: participants + EXTRA_SUBSCRIBERS,
            notifiers: participants + EXTRA_SUBSCRIBERS,
        }
    }

    /// Samples a subscriber of a service carrying `payload` holds per publisher. The ack
    /// service holds a whole tick's acks per publisher: a restarted clock is handed every ack
    /// of a tick at once by one publisher.
    pub fn buffer(&self, payload: Payload) -> usize {
        match payload {
            Payload::Ack => self.participants + SUBSCRIBER_BUFFER,
            Payload::Snapshot => SNAPSHOT_BUFFER,
            _ => SUBSCRIBER_BUFFER,
        }
    }

    /// How many publishers that left with samples still unread a subscriber keeps reading
    /// from: every publisher of a service may leave at the end of a run before its last
    /// messages are read (iceoryx2's default of 128 lost the last acks at 100 followers).
    pub fn expired_connections(&self) -> usize {
        self.publishers.max(128)
    }
}

fn service_name(name: &str) -> Result<ServiceName, RuntimeError> {
    ServiceName::new(name).map_err(|e| RuntimeError::ipc(format!("service name {name}"), e))
}

fn type_name<T: ZeroCopySend>() -> String {
    // SAFETY: type_name only reads the name given by the derive macro
    unsafe { <T as ZeroCopySend>::type_name() }.to_string()
}

type PubSub<T, H = ()> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, H>;

/// Opens (or creates) the publish-subscribe service `name` for `T`, whose subscribers hold
/// `buffer` samples per publisher.
pub fn open_pubsub<T: Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    limits: ServiceLimits,
    buffer: usize,
) -> Result<PubSub<T>, RuntimeError> {
    open_pubsub_with_history(node, name, limits, buffer, 0)
}

/// [`open_pubsub`], and a service created here hands each new subscriber the last `history`
/// samples of each publisher (opening asks for no history, and so takes any).
fn open_pubsub_with_history<T: Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    limits: ServiceLimits,
    buffer: usize,
    history: usize,
) -> Result<PubSub<T>, RuntimeError> {
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as O;
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError as E;
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .max_publishers(limits.publishers)
        .max_subscribers(limits.subscribers)
        .max_nodes(limits.nodes)
        .subscriber_max_buffer_size(buffer)
        .history_size(history)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| match e {
            E::PublishSubscribeOpenError(O::IncompatibleTypes) => RuntimeError::IncompatibleType {
                service: name.to_string(),
                expected: type_name::<T>(),
            },
            e => RuntimeError::ipc(format!("open service {name}"), e),
        })
}

/// Opens (or creates) the snapshot service `name`: slices of bytes with a [`Header`].
pub fn open_snapshots(
    node: &Node<ipc::Service>,
    name: &str,
    limits: ServiceLimits,
) -> Result<PubSub<[u8], Header>, RuntimeError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<[u8]>()
        .user_header::<Header>()
        .max_publishers(limits.publishers)
        .max_subscribers(limits.subscribers)
        .max_nodes(limits.nodes)
        .subscriber_max_buffer_size(limits.buffer(Payload::Snapshot))
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| RuntimeError::ipc(format!("open service {name}"), e))
}

/// Opens (or creates) the event service `name`.
pub fn open_event<S: iceoryx2::service::Service>(
    node: &Node<S>,
    name: &str,
    limits: ServiceLimits,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, RuntimeError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(limits.notifiers)
        .max_listeners(WAKE_LISTENERS)
        .max_nodes(limits.nodes)
        .open_or_create()
        .map_err(|e| RuntimeError::ipc(format!("open event {name}"), e))
}

/// iceoryx2 configuration of this run; a subscriber keeps reading from up to
/// `expired_connections` publishers that left with messages unread.
pub fn config(dir: &RunDir, expired_connections: usize) -> Result<Config, RuntimeError> {
    let mut config = Config::default();
    config
        .defaults
        .publish_subscribe
        .subscriber_expired_connection_buffer = expired_connections;
    // dead participants are cleaned up by the orchestrator, once, before their restart
    // (participants cleaning up the same dead node while its successor opens its ports
    // left the successor's subscribers deaf)
    config.global.node.cleanup_dead_nodes_on_creation = false;
    config.global.node.cleanup_dead_nodes_on_destruction = false;
    config.global.service.cleanup_dead_nodes_on_open = false;
    let prefix = dir.shm_prefix();
    config.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| RuntimeError::ipc(format!("prefix {prefix}"), e))?;
    let mut root = dir.iceoryx_root().display().to_string();
    root.push('/');
    // iceoryx2 names an event socket <root><prefix><up to 39 digits>.event
    let longest = root.len() + prefix.len() + 39 + ".event".len();
    if longest > SOCKET_PATH_MAX {
        return Err(RuntimeError::File {
            path: dir
                .path
                .parent()
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
            problem: format!(
                "the runtime folder is too long: this run's socket paths would reach {longest} \
                 bytes, over the {SOCKET_PATH_MAX} a Unix socket allows; set \
                 FORMATION_RUNTIME_DIR (or --runtime-dir) to a shorter folder"
            ),
        });
    }
    let root_path = IoxPath::new(root.as_bytes())
        .map_err(|e| RuntimeError::ipc(format!("root path {root}"), e))?;
    config.global.set_root_path(&root_path);
    Ok(config)
}

/// A node of run `dir` with `limits`, named `name`.
fn node<S: iceoryx2::service::Service>(
    dir: &super::RunDir,
    name: &str,
    limits: ServiceLimits,
) -> Result<Node<S>, RuntimeError> {
    // iceoryx2 warns that it runs on its default configuration: that is intended
    set_log_level(LogLevel::Error);
    let node_name =
        NodeName::new(name).map_err(|e| RuntimeError::ipc(format!("node name {name}"), e))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&config(dir, limits.expired_connections())?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| RuntimeError::ipc("create node", e))
}

/// Every service of a run, made by the orchestrator before any participant starts and held
/// until the run ends. A participant only opens services: one killed while it made a service
/// would leave it half made, and nobody could open it again (iceoryx2's `HangsInCreation`).
pub struct RunServices {
    _node: Node<ipc::Service>,
    _services: Vec<Box<dyn std::any::Any>>,
}

impl RunServices {
    /// Clears the ports of participants that died from the run's services, so that their
    /// successors start clean; says what it cleared.
    pub fn forget_dead(&self) -> super::dead_ports::Cleared {
        super::dead_ports::clear(&self._node)
    }
}

/// Makes every service of the run in `dir`: each stream of `graph` and each participant's
/// wake-up event. The services a passive subscriber reads ([`is_watched`]) allow it
/// `passive` samples per publisher ([`passive_buffer`]) and keep that many as history, so a
/// viewer that subscribes while the run goes gets the last `passive` ticks (the run's own
/// inputs drop what is older than the tick they wait for).
pub fn create_run_services(
    dir: &super::RunDir,
    graph: &Graph,
    passive: usize,
) -> Result<RunServices, RuntimeError> {
    let limits = ServiceLimits::of(graph);
    let node = node(dir, "formation", limits)?;
    let mut held: Vec<Box<dyn std::any::Any>> = Vec::new();
    for stream in &graph.streams {
        let name = stream.service(&dir.run);
        let buffer = service_buffer(stream, &limits, passive);
        let history = if is_watched(stream.payload) {
            passive
        } else {
            0
        };
        let limits = limits.for_stream(stream);
        let (n, b, h) = (&node, buffer, history);
        held.push(match stream.payload {
            Payload::Tick => Box::new(open_pubsub_with_history::<Tick>(n, &name, limits, b, h)?),
            Payload::RobotState => Box::new(open_pubsub_with_history::<RobotState>(
                n, &name, limits, b, h,
            )?),
            Payload::VirtualState => Box::new(open_pubsub_with_history::<VirtualState>(
                n, &name, limits, b, h,
            )?),
            Payload::Scan => Box::new(open_pubsub::<Scan>(n, &name, limits, b)?),
            Payload::Command => {
                Box::new(open_pubsub_with_history::<Command>(n, &name, limits, b, h)?)
            }
            Payload::Ack => Box::new(open_pubsub::<Ack>(n, &name, limits, b)?),
            Payload::Snapshot => Box::new(open_snapshots(&node, &name, limits)?),
        });
    }
    for role in graph.roles() {
        let name = ipc_types::names::wake(&dir.run, &role.name());
        held.push(Box::new(open_event(&node, &name, limits)?));
    }
    Ok(RunServices {
        _node: node,
        _services: held,
    })
}

/// A notifier of participant `me`'s wake-up event, on a node of its own, that any thread may
/// use (for what wakes `me` when something arrives by another way than iceoryx2). The same
/// event as the participant's listener, opened through iceoryx2's thread-safe flavour of its
/// services (the same shared memory and datagrams, its ports behind a mutex).
pub struct WakeNotifier {
    notifier: Notifier<ipc_threadsafe::Service>,
    _node: Node<ipc_threadsafe::Service>,
}

impl WakeNotifier {
    pub fn notify(&self) -> Result<(), RuntimeError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| RuntimeError::ipc("notify", e))
    }
}

/// Opens a [`WakeNotifier`] of `me` in run `dir`.
pub fn wake_notifier(
    dir: &RunDir,
    me: &str,
    limits: ServiceLimits,
) -> Result<WakeNotifier, RuntimeError> {
    let node = node(dir, &format!("{me}-waker"), limits)?;
    let name = ipc_types::names::wake(&dir.run, me);
    let notifier = open_event(&node, &name, limits)?
        .notifier_builder()
        .create()
        .map_err(|e| RuntimeError::ipc(format!("notifier for {name}"), e))?;
    Ok(WakeNotifier {
        notifier,
        _node: node,
    })
}

/// A participant's node in its run's iceoryx2 configuration, and its wake-up listener.
pub struct Iceoryx {
    pub node: Node<ipc::Service>,
    pub limits: ServiceLimits,
    run: String,
    notify: bool,
    snapshot_capacity: usize,
    wake: Listener<ipc::Service>,
    /// One notifier per consumer's wake-up event, shared by every output to it (the world
    /// alone has two outputs per follower for the recorder).
    notifiers: RefCell<HashMap<String, Rc<Notifier<ipc::Service>>>>,
}

impl Iceoryx {
    fn notifier(&self, consumer: &str) -> Result<Rc<Notifier<ipc::Service>>, RuntimeError> {
        if let Some(n) = self.notifiers.borrow().get(consumer) {
            return Ok(Rc::clone(n));
        }
        let wake = ipc_types::names::wake(&self.run, consumer);
        let n = Rc::new(
            open_event(&self.node, &wake, self.limits)?
                .notifier_builder()
                .create()
                .map_err(|e| RuntimeError::ipc(format!("notifier for {wake}"), e))?,
        );
        self.notifiers
            .borrow_mut()
            .insert(consumer.to_string(), Rc::clone(&n));
        Ok(n)
    }

    fn typed_source<T: Carried + Debug + ZeroCopySend + 'static>(
        &self,
        service: &str,
        limits: ServiceLimits,
    ) -> Result<Box<dyn Source>, RuntimeError> {
        let subscriber =
            open_pubsub::<T>(&self.node, service, limits, self.limits.buffer(T::PAYLOAD))?
                .subscriber_builder()
                .buffer_size(self.limits.buffer(T::PAYLOAD))
                .create()
                .map_err(|e| RuntimeError::ipc(format!("subscribe to {service}"), e))?;
        Ok(Box::new(Subscription {
            subscriber,
            service: service.to_string(),
        }))
    }

    fn typed_sink<T: Carried + Debug + ZeroCopySend + 'static>(
        &self,
        service: &str,
        limits: ServiceLimits,
        notifiers: Vec<Rc<Notifier<ipc::Service>>>,
    ) -> Result<Box<dyn Sink>, RuntimeError> {
        let publisher =
            open_pubsub::<T>(&self.node, service, limits, self.limits.buffer(T::PAYLOAD))?
                .publisher_builder()
                .create()
                .map_err(|e| RuntimeError::ipc(format!("publish to {service}"), e))?;
        Ok(Box::new(Output {
            publisher,
            notifiers,
            service: service.to_string(),
        }))
    }
}

impl Transport for Iceoryx {
    fn open(at: &Endpoint<'_>) -> Result<Self, RuntimeError> {
        let limits = ServiceLimits::for_participants(at.participants);
        let node = node(at.dir, at.me, limits)?;
        let name = ipc_types::names::wake(&at.dir.run, at.me);
        let wake = open_event(&node, &name, limits)?
            .listener_builder()
            .create()
            .map_err(|e| RuntimeError::ipc(format!("listen on {name}"), e))?;
        Ok(Self {
            node,
            limits,
            run: at.dir.run.clone(),
            notify: at.notify,
            snapshot_capacity: at.snapshot_capacity,
            wake,
            notifiers: RefCell::new(HashMap::new()),
        })
    }

    fn source(&self, stream: &Stream) -> Result<Box<dyn Source>, RuntimeError> {
        let service = stream.service(&self.run);
        let limits = self.limits.for_stream(stream);
        match stream.payload {
            Payload::Tick => self.typed_source::<Tick>(&service, limits),
            Payload::RobotState => self.typed_source::<RobotState>(&service, limits),
            Payload::VirtualState => self.typed_source::<VirtualState>(&service, limits),
            Payload::Scan => self.typed_source::<Scan>(&service, limits),
            Payload::Command => self.typed_source::<Command>(&service, limits),
            Payload::Ack => self.typed_source::<Ack>(&service, limits),
            Payload::Snapshot => {
                let subscriber = open_snapshots(&self.node, &service, limits)?
                    .subscriber_builder()
                    .buffer_size(self.limits.buffer(Payload::Snapshot))
                    .create()
                    .map_err(|e| RuntimeError::ipc(format!("subscribe to {service}"), e))?;
                Ok(Box::new(SnapshotSubscription {
                    subscriber,
                    service,
                }))
            }
        }
    }

    fn sink(&self, stream: &Stream) -> Result<Box<dyn Sink>, RuntimeError> {
        let service = stream.service(&self.run);
        let limits = self.limits.for_stream(stream);
        let notifiers = if self.notify {
            stream
                .woken()
                .map(|r| self.notifier(&r.name()))
                .collect::<Result<_, _>>()?
        } else {
            Vec::new()
        };
        match stream.payload {
            Payload::Tick => self.typed_sink::<Tick>(&service, limits, notifiers),
            Payload::RobotState => self.typed_sink::<RobotState>(&service, limits, notifiers),
            Payload::VirtualState => self.typed_sink::<VirtualState>(&service, limits, notifiers),
            Payload::Scan => self.typed_sink::<Scan>(&service, limits, notifiers),
            Payload::Command => self.typed_sink::<Command>(&service, limits, notifiers),
            Payload::Ack => self.typed_sink::<Ack>(&service, limits, notifiers),
            Payload::Snapshot => {
                let publisher = open_snapshots(&self.node, &service, limits)?
                    .publisher_builder()
                    .initial_max_slice_len(self.snapshot_capacity)
                    .create()
                    .map_err(|e| RuntimeError::ipc(format!("publish to {service}"), e))?;
                Ok(Box::new(SnapshotOutput {
                    publisher,
                    capacity: self.snapshot_capacity,
                    service,
                }))
            }
        }
    }

    fn forget_dead(&self) -> super::dead_ports::Cleared {
        super::dead_ports::clear(&self.node)
    }

    fn with_block<R>(
        &self,
        f: impl FnOnce(&dyn Block) -> Result<R, RuntimeError>,
    ) -> Result<R, RuntimeError> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| RuntimeError::ipc("create waitset", e))?;
        let _guard = waitset
            .attach_notification(&self.wake)
            .map_err(|e| RuntimeError::ipc("attach to waitset", e))?;
        f(&WakeWait {
            waitset: &waitset,
            listener: &self.wake,
        })
    }
}

/// A subscriber of one service of fixed-size messages.
struct Subscription<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    service: String,
}

impl<T: Carried + Debug + ZeroCopySend + 'static> Source for Subscription<T> {
    fn next(&mut self) -> Result<Option<Message>, RuntimeError> {
        let mut slot = None;
        self.next_into(&mut slot)?;
        Ok(slot)
    }

    fn next_into(&mut self, slot: &mut Option<Message>) -> Result<bool, RuntimeError> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| RuntimeError::ipc(format!("receive from {}", self.service), e))?;
        let Some(s) = sample else {
            *slot = None;
            return Ok(false);
        };
        match slot.as_mut().and_then(T::in_message) {
            Some(payload) => *payload = *s.payload(),
            None => *slot = Some(s.payload().into_message()),
        }
        Ok(true)
    }
}

/// A publisher that notifies its consumers' wake-up events after each send.
struct Output<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifiers: Vec<Rc<Notifier<ipc::Service>>>,
    service: String,
}

impl<T: Carried + Debug + ZeroCopySend + 'static> Sink for Output<T> {
    /// Writes the message into shared memory, sends it and wakes the consumers.
    fn send(&self, message: &Message) -> Result<(), RuntimeError> {
        let Some(m) = T::from_message(message) else {
            return Err(RuntimeError::WrongPayload {
                service: self.service.clone(),
                payload: message.payload().name(),
                carries: T::PAYLOAD.name().into(),
            });
        };
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| RuntimeError::ipc(format!("loan on {}", self.service), e))?;
        sample
            .write_payload(m)
            .send()
            .map_err(|e| RuntimeError::ipc(format!("send on {}", self.service), e))?;
        for n in &self.notifiers {
            n.notify()
                .map_err(|e| RuntimeError::ipc(format!("notify after {}", self.service), e))?;
        }
        Ok(())
    }
}

/// A subscriber of one participant's snapshots.
struct SnapshotSubscription {
    subscriber: Subscriber<ipc::Service, [u8], Header>,
    service: String,
}

impl Source for SnapshotSubscription {
    fn next(&mut self) -> Result<Option<Message>, RuntimeError> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| RuntimeError::ipc(format!("receive from {}", self.service), e))?;
        Ok(sample.map(|s| {
            Message::Snapshot(Snapshot {
                header: *s.user_header(),
                data: s.payload().to_vec(),
            })
        }))
    }
}

/// A publisher of one participant's snapshots, each of up to `capacity` bytes.
struct SnapshotOutput {
    publisher: Publisher<ipc::Service, [u8], Header>,
    capacity: usize,
    service: String,
}

impl Sink for SnapshotOutput {
    fn send(&self, message: &Message) -> Result<(), RuntimeError> {
        let Message::Snapshot(snapshot) = message else {
            return Err(RuntimeError::WrongPayload {
                service: self.service.clone(),
                payload: message.payload().name(),
                carries: "Snapshot".into(),
            });
        };
        check_snapshot(&self.service, message, self.capacity)?;
        let mut sample = self
            .publisher
            .loan_slice_uninit(snapshot.data.len())
            .map_err(|e| RuntimeError::ipc(format!("loan on {}", self.service), e))?;
        *sample.user_header_mut() = snapshot.header;
        sample
            .write_from_slice(&snapshot.data)
            .send()
            .map_err(|e| RuntimeError::ipc(format!("send on {}", self.service), e))?;
        Ok(())
    }
}

/// Blocks on the participant's wake-up listener in a WaitSet.
struct WakeWait<'a> {
    waitset: &'a WaitSet<ipc::Service>,
    listener: &'a Listener<ipc::Service>,
}

impl WakeWait<'_> {
    /// Takes in the wake-ups that have come; returns how many.
    fn drain(&self) -> Result<u64, RuntimeError> {
        self.listener
            .try_wait(|_| {})
            .map_err(|e| RuntimeError::ipc("drain wake-up", e))
    }
}

impl Block for WakeWait<'_> {
    /// Returns at once if a wake-up is already in, else waits for one (or `slice`). iceoryx2
    /// 0.10 can leave a listener marked as notified with no datagram left on its socket (a
    /// notifier that sent its datagram, was preempted, and marked the listener notified only
    /// after the listener had drained and another notifier had begun): every later notifier
    /// then sends nothing, and a wait on the socket alone sleeps the whole slice with the
    /// wake-ups in (the clock held 20 ms about once every 10000 ticks with 4 followers,
    /// block). The drain before the wait clears that mark, and what it takes in is looked at
    /// by the caller before it waits again.
    fn block(&self, slice: Duration) -> Result<(), RuntimeError> {
        if self.drain()? > 0 {
            return Ok(());
        }
        self.waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, slice)
            .map_err(|e| RuntimeError::ipc("wait", e))?;
        self.drain()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iceoryx2_version_is_the_locked_one() {
        let lock =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../Cargo.lock"))
                .expect("Cargo.lock");
        let entry = format!("name = \"iceoryx2\"\nversion = \"{ICEORYX2_VERSION}\"");
        assert!(lock.contains(&entry), "Cargo.lock has no {entry:?}");
    }

    #[test]
    fn a_wait_returns_at_once_when_a_wake_up_is_in_without_its_datagram() {
        let run = crate::run_dir::TestRun::new("wake");
        let limits = ServiceLimits::for_participants(2);
        let node = node(&run.dir, "t", limits).expect("node");
        let event = open_event(&node, "wake-test", limits).expect("event");
        let listener = event.listener_builder().create().expect("listener");
        let notifier = event.notifier_builder().create().expect("notifier");
        let fd = unsafe { listener.file_descriptor().native_handle() };
        let readable = || {
            use std::os::fd::BorrowedFd;
            let fd = unsafe { BorrowedFd::borrow_raw(fd) };
            let mut fds = [nix::poll::PollFd::new(fd, nix::poll::PollFlags::POLLIN)];
            nix::poll::poll(&mut fds, nix::poll::PollTimeout::ZERO).expect("poll") > 0
        };
        // the state a lost race leaves: marked notified, its datagram gone (here read off
        // the socket by hand), so the next notifier sends none
        notifier.notify().expect("notify");
        let mut byte = [0u8; 32];
        let got = nix::sys::socket::recv(fd, &mut byte, nix::sys::socket::MsgFlags::MSG_DONTWAIT)
            .expect("the first notification's datagram");
        assert_eq!(got, 1);
        notifier.notify().expect("notify");
        assert!(
            !readable(),
            "iceoryx2 sent a datagram for a listener marked notified: the race WakeWait::block \
             works around may be gone"
        );
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .expect("waitset");
        let _guard = waitset.attach_notification(&listener).expect("attach");
        let wait = WakeWait {
            waitset: &waitset,
            listener: &listener,
        };
        let start = std::time::Instant::now();
        wait.block(Duration::from_secs(5)).expect("block");
        let took = start.elapsed();
        assert!(
            took < Duration::from_secs(1),
            "the wake-ups were in, yet it slept {took:?}"
        );
        // and the mark is cleared: the next notification wakes a wait again
        notifier.notify().expect("notify");
        assert!(
            readable(),
            "a notification after the drain sent no datagram"
        );
        let start = std::time::Instant::now();
        wait.block(Duration::from_secs(5)).expect("block");
        assert!(start.elapsed() < Duration::from_secs(1));
    }

    #[test]
    fn passive_subscribers_may_hold_two_seconds_of_ticks() {
        assert!((250..=251).contains(&passive_buffer(0.01)));
        assert!(passive_buffer(0.01) as f64 * 0.01 >= 2.0);
        assert_eq!(passive_buffer(1.0), SUBSCRIBER_BUFFER);
        assert_eq!(passive_buffer(1e-6), MAX_PASSIVE_BUFFER);
    }
}
