//! The iceoryx2 transport, in the shape of iceoryx2's own examples: a sink is a publisher plus
//! the notifiers that wake its consumers, a source a subscriber, and a participant blocks on its
//! own wake-up listener in a WaitSet.

use super::transport::{Block, Endpoint, Message, Sink, Source, Transport};
use super::RuntimeError;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::{Header, Snapshot};
use std::cell::RefCell;
use std::collections::HashMap;
use std::fmt::Debug;
use std::rc::Rc;
use std::time::Duration;

/// Samples a subscriber of a data service holds per publisher: lockstep keeps every publisher
/// within two ticks of its consumers, and a replay after a restart adds two more.
pub const SUBSCRIBER_BUFFER: usize = 8;
/// Headroom for subscribers beyond the run's own (recorders, `formation ps`, other languages).
pub const EXTRA_SUBSCRIBERS: usize = 16;

/// Limits of every service of a run with `followers` followers.
#[derive(Debug, Clone, Copy)]
pub struct ServiceLimits {
    /// Processes that take part (clock, world, leader, 2 per follower, recorder).
    pub participants: usize,
    pub nodes: usize,
    /// Every participant publishes acks; room too for restarted processes.
    pub publishers: usize,
    /// Samples a subscriber of a data service holds per publisher.
    pub buffer: usize,
    /// Samples the clock's and the recorder's ack subscribers hold per publisher: a restarted
    /// clock is handed every ack of a tick at once by one publisher.
    pub ack_buffer: usize,
    /// Samples the recorder holds of each snapshot service (it keeps only the latest).
    pub snapshot_buffer: usize,
    pub subscribers: usize,
    pub notifiers: usize,
}

impl ServiceLimits {
    pub fn for_followers(followers: usize) -> Self {
        let participants = 4 + 2 * followers;
        Self {
            participants,
            nodes: participants + EXTRA_SUBSCRIBERS,
            publishers: 2 * participants,
            buffer: SUBSCRIBER_BUFFER,
            ack_buffer: participants + SUBSCRIBER_BUFFER,
            snapshot_buffer: 4,
            subscribers: participants + EXTRA_SUBSCRIBERS,
            notifiers: participants + EXTRA_SUBSCRIBERS,
        }
    }

    /// The subscriber buffer of a service carrying `T`.
    fn buffer_of<T: 'static>(&self) -> usize {
        if std::any::TypeId::of::<T>() == std::any::TypeId::of::<ipc_types::Ack>() {
            self.ack_buffer
        } else {
            self.buffer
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

/// Opens (or creates) the publish-subscribe service `name` for `T`.
pub fn open_pubsub<T: Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    limits: ServiceLimits,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    RuntimeError,
> {
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as O;
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError as E;
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .max_publishers(limits.publishers)
        .max_subscribers(limits.subscribers)
        .max_nodes(limits.nodes)
        .subscriber_max_buffer_size(limits.buffer_of::<T>())
        .history_size(0)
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
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], Header>,
    RuntimeError,
> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<[u8]>()
        .user_header::<Header>()
        .max_publishers(limits.publishers)
        .max_subscribers(limits.subscribers)
        .max_nodes(limits.nodes)
        .subscriber_max_buffer_size(limits.snapshot_buffer)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| RuntimeError::ipc(format!("open service {name}"), e))
}

/// Opens (or creates) the event service `name`.
pub fn open_event(
    node: &Node<ipc::Service>,
    name: &str,
    limits: ServiceLimits,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, RuntimeError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(limits.notifiers)
        .max_listeners(4)
        .max_nodes(limits.nodes)
        .open_or_create()
        .map_err(|e| RuntimeError::ipc(format!("open event {name}"), e))
}

/// Every service of a run, made by the orchestrator before any participant starts and held
/// until the run ends. A participant only opens services: one killed while it made a service
/// would leave it half made, and nobody could open it again (iceoryx2's `HangsInCreation`).
pub struct RunServices {
    _node: Node<ipc::Service>,
    _services: Vec<Box<dyn std::any::Any>>,
}

/// Makes every service of the run in `dir` with `roster`: ticks, states, virtual states,
/// scans, commands, acks, each participant's snapshots and wake-up event.
pub fn create_run_services(
    dir: &super::RunDir,
    roster: &super::Roster,
) -> Result<RunServices, RuntimeError> {
    use ipc_types::{names, Ack, Command, RobotId, RobotState, Scan, Tick, VirtualState};
    set_log_level(LogLevel::Error);
    let followers = roster.followers as usize;
    let limits = ServiceLimits::for_followers(followers);
    let node = NodeBuilder::new()
        .name(&NodeName::new("formation").map_err(|e| RuntimeError::ipc("node name", e))?)
        .config(&dir.iceoryx_config(limits.expired_connections())?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| RuntimeError::ipc("create node", e))?;
    let run = &dir.run;
    let mut held: Vec<Box<dyn std::any::Any>> = vec![
        Box::new(open_pubsub::<Tick>(&node, &names::tick(run), limits)?),
        Box::new(open_pubsub::<Ack>(&node, &names::ack(run), limits)?),
    ];
    let physical = std::iter::once(RobotId::leader())
        .chain((1..=roster.followers).map(RobotId::follower))
        .map(|id| id.name());
    for robot in physical {
        held.push(Box::new(open_pubsub::<RobotState>(
            &node,
            &names::state(run, &robot),
            limits,
        )?));
        held.push(Box::new(open_pubsub::<Command>(
            &node,
            &names::command(run, &robot),
            limits,
        )?));
    }
    for i in 1..=roster.followers {
        let rv = RobotId::virtual_robot(i).name();
        let rf = RobotId::follower(i).name();
        held.push(Box::new(open_pubsub::<VirtualState>(
            &node,
            &names::virtual_state(run, &rv),
            limits,
        )?));
        held.push(Box::new(open_pubsub::<Scan>(
            &node,
            &names::scan(run, &rf),
            limits,
        )?));
    }
    for p in roster.processes() {
        held.push(Box::new(open_snapshots(
            &node,
            &names::snapshot(run, &p.name()),
            limits,
        )?));
    }
    let mut woken = roster.processes();
    if roster.recorder {
        woken.push(super::Role::Recorder);
    }
    for p in woken {
        held.push(Box::new(open_event(
            &node,
            &names::wake(run, &p.name()),
            limits,
        )?));
    }
    Ok(RunServices {
        _node: node,
        _services: held,
    })
}

/// A participant's node in its run's iceoryx2 configuration, and its wake-up listener.
pub struct Iceoryx {
    pub node: Node<ipc::Service>,
    pub limits: ServiceLimits,
    run: String,
    notify: bool,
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
}

impl Transport for Iceoryx {
    type Source<T: Message> = Subscription<T>;
    type Sink<T: Message> = Output<T>;
    type SnapshotSource = SnapshotSubscription;
    type SnapshotSink = SnapshotOutput;

    fn open(at: &Endpoint<'_>) -> Result<Self, RuntimeError> {
        // iceoryx2 warns that it runs on its default configuration: that is intended
        set_log_level(LogLevel::Error);
        let limits = ServiceLimits::for_followers(at.followers);
        let config = at.dir.iceoryx_config(limits.expired_connections())?;
        let node_name = NodeName::new(at.me)
            .map_err(|e| RuntimeError::ipc(format!("node name {}", at.me), e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| RuntimeError::ipc("create node", e))?;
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
            wake,
            notifiers: RefCell::new(HashMap::new()),
        })
    }

    fn source<T: Message>(&self, service: &str) -> Result<Subscription<T>, RuntimeError> {
        let subscriber = open_pubsub::<T>(&self.node, service, self.limits)?
            .subscriber_builder()
            .buffer_size(self.limits.buffer_of::<T>())
            .create()
            .map_err(|e| RuntimeError::ipc(format!("subscribe to {service}"), e))?;
        Ok(Subscription {
            subscriber,
            service: service.to_string(),
        })
    }

    fn sink<T: Message>(
        &self,
        service: &str,
        consumers: &[String],
    ) -> Result<Output<T>, RuntimeError> {
        let consumers = if self.notify { consumers } else { &[] };
        let notifiers = consumers
            .iter()
            .map(|c| self.notifier(c))
            .collect::<Result<_, _>>()?;
        Output::open(&self.node, service, notifiers, self.limits)
    }

    fn snapshot_source(
        &self,
        service: &str,
        _capacity: usize,
    ) -> Result<SnapshotSubscription, RuntimeError> {
        let subscriber = open_snapshots(&self.node, service, self.limits)?
            .subscriber_builder()
            .buffer_size(self.limits.snapshot_buffer)
            .create()
            .map_err(|e| RuntimeError::ipc(format!("subscribe to {service}"), e))?;
        Ok(SnapshotSubscription {
            subscriber,
            service: service.to_string(),
        })
    }

    fn snapshot_sink(
        &self,
        service: &str,
        capacity: usize,
    ) -> Result<SnapshotOutput, RuntimeError> {
        let publisher = open_snapshots(&self.node, service, self.limits)?
            .publisher_builder()
            .initial_max_slice_len(capacity)
            .create()
            .map_err(|e| RuntimeError::ipc(format!("publish to {service}"), e))?;
        Ok(SnapshotOutput {
            publisher,
            capacity,
            service: service.to_string(),
        })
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

/// A subscriber of one service.
pub struct Subscription<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    service: String,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Source<T> for Subscription<T> {
    fn next(&mut self) -> Result<Option<T>, RuntimeError> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| RuntimeError::ipc(format!("receive from {}", self.service), e))?;
        Ok(sample.map(|s| *s.payload()))
    }
}

/// A publisher that notifies its consumers' wake-up events after each send.
pub struct Output<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifiers: Vec<Rc<Notifier<ipc::Service>>>,
    service: String,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Output<T> {
    /// A publisher on `service` that wakes its consumers through `notifiers` after each send.
    fn open(
        node: &Node<ipc::Service>,
        service: &str,
        notifiers: Vec<Rc<Notifier<ipc::Service>>>,
        limits: ServiceLimits,
    ) -> Result<Self, RuntimeError> {
        let publisher = open_pubsub::<T>(node, service, limits)?
            .publisher_builder()
            .create()
            .map_err(|e| RuntimeError::ipc(format!("publish to {service}"), e))?;
        Ok(Self {
            publisher,
            notifiers,
            service: service.to_string(),
        })
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Sink<T> for Output<T> {
    fn send(&self, message: T) -> Result<(), RuntimeError> {
        Output::send(self, message)
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Output<T> {
    /// Writes `message` into shared memory, sends it and wakes the consumers.
    pub fn send(&self, message: T) -> Result<(), RuntimeError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| RuntimeError::ipc(format!("loan on {}", self.service), e))?;
        sample
            .write_payload(message)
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
pub struct SnapshotSubscription {
    subscriber: Subscriber<ipc::Service, [u8], Header>,
    service: String,
}

impl Source<Snapshot> for SnapshotSubscription {
    fn next(&mut self) -> Result<Option<Snapshot>, RuntimeError> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| RuntimeError::ipc(format!("receive from {}", self.service), e))?;
        Ok(sample.map(|s| Snapshot {
            header: *s.user_header(),
            data: s.payload().to_vec(),
        }))
    }
}

/// A publisher of one participant's snapshots, each of up to `capacity` bytes.
pub struct SnapshotOutput {
    publisher: Publisher<ipc::Service, [u8], Header>,
    capacity: usize,
    service: String,
}

impl Sink<Snapshot> for SnapshotOutput {
    fn send(&self, snapshot: Snapshot) -> Result<(), RuntimeError> {
        if snapshot.data.len() > self.capacity {
            return Err(RuntimeError::Other(format!(
                "{}: a snapshot of {} bytes exceeds the run's {} (limits.rs)",
                self.service,
                snapshot.data.len(),
                self.capacity
            )));
        }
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

impl Block for WakeWait<'_> {
    fn block(&self, slice: Duration) -> Result<(), RuntimeError> {
        self.waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, slice)
            .map_err(|e| RuntimeError::ipc("wait", e))?;
        self.listener
            .try_wait(|_| {})
            .map_err(|e| RuntimeError::ipc("drain wake-up", e))?;
        Ok(())
    }
}
