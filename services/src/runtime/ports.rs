//! Typed ports of the tick protocol, in the shape of iceoryx2's own examples: an [`Output`] is a
//! publisher plus the notifiers that wake its consumers, an [`Input`] a subscriber that checks
//! run id and tick, and a [`Waiter`] blocks on the participant's wake-up listener in a WaitSet
//! until what it needs has arrived, with a deadline on every wait.

use super::roster::Role;
use super::RuntimeError;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::Stamped;
use std::fmt::Debug;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Samples a subscriber holds per publisher, beyond one per participant, before the oldest is
/// overwritten (a restarted clock is handed every ack of a tick at once by one publisher).
pub const SUBSCRIBER_BUFFER: usize = 8;
/// Headroom for subscribers beyond the run's own (recorders, `formation ps`, other languages).
pub const EXTRA_SUBSCRIBERS: usize = 16;
/// How long one blocking wait lasts before the stop flag and the deadline are looked at again.
pub const WAIT_SLICE: Duration = Duration::from_millis(20);

/// How a participant waits for its inputs. Results are byte-identical whichever is chosen.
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
pub enum WaitStrategy {
    /// Block on iceoryx2 events in a WaitSet (publishers notify after each send).
    #[default]
    Block,
    /// Poll the subscribers, yielding the core in between: no event, no syscall on the data
    /// path; burns a core per waiting participant.
    Spin,
    /// Poll for a bounded budget, then block on events: fast inside a tick, idle between ticks.
    Hybrid,
}

impl WaitStrategy {
    /// Whether publishers must notify: anything but pure spinning may be blocked.
    pub fn notifies(self) -> bool {
        self != WaitStrategy::Spin
    }

    pub fn name(self) -> &'static str {
        match self {
            WaitStrategy::Block => "block",
            WaitStrategy::Spin => "spin",
            WaitStrategy::Hybrid => "hybrid",
        }
    }
}

/// Limits of every service of a run with `followers` followers.
#[derive(Debug, Clone, Copy)]
pub struct ServiceLimits {
    pub nodes: usize,
    /// Every participant publishes acks; room too for restarted processes.
    pub publishers: usize,
    /// Samples a subscriber holds per publisher.
    pub buffer: usize,
    pub subscribers: usize,
    pub notifiers: usize,
}

impl ServiceLimits {
    pub fn for_followers(followers: usize) -> Self {
        let participants = 4 + 2 * followers;
        Self {
            nodes: participants + EXTRA_SUBSCRIBERS,
            publishers: 2 * participants,
            buffer: participants + SUBSCRIBER_BUFFER,
            subscribers: participants + EXTRA_SUBSCRIBERS,
            notifiers: participants + EXTRA_SUBSCRIBERS,
        }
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
        .subscriber_max_buffer_size(limits.buffer)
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

/// A subscriber that hands out only messages of this run and of the tick asked for.
pub struct Input<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    service: String,
    run_id: u64,
    /// A message of a later tick, kept for when that tick is asked for.
    early: Option<T>,
    /// Messages thrown away: another run's, or of a tick already past.
    pub rejected: u64,
}

impl<T: Debug + ZeroCopySend + Copy + Stamped + 'static> Input<T> {
    pub fn open(
        node: &Node<ipc::Service>,
        service: &str,
        run_id: u64,
        limits: ServiceLimits,
    ) -> Result<Self, RuntimeError> {
        let subscriber = open_pubsub::<T>(node, service, limits)?
            .subscriber_builder()
            .buffer_size(limits.buffer)
            .create()
            .map_err(|e| RuntimeError::ipc(format!("subscribe to {service}"), e))?;
        Ok(Self {
            subscriber,
            service: service.to_string(),
            run_id,
            early: None,
            rejected: 0,
        })
    }

    /// Every message of this run waiting in the queue, oldest first; another run's are counted
    /// and dropped.
    pub fn drain(&mut self, mut each: impl FnMut(T)) -> Result<(), RuntimeError> {
        if let Some(m) = self.early.take() {
            each(m);
        }
        loop {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| RuntimeError::ipc(format!("receive from {}", self.service), e))?;
            let Some(sample) = sample else {
                return Ok(());
            };
            let m = *sample.payload();
            if m.header().run_id == self.run_id {
                each(m);
            } else {
                self.rejected += 1;
            }
        }
    }

    /// Fills `slot` with the message for `tick` if it is still empty and the message has
    /// arrived; says whether `slot` is filled.
    pub fn fill(&mut self, slot: &mut Option<T>, tick: u64) -> Result<bool, RuntimeError> {
        if slot.is_none() {
            *slot = self.poll(tick)?;
        }
        Ok(slot.is_some())
    }

    /// The message for `tick` if it has arrived. Older ticks are counted and dropped; a later
    /// one is kept for its turn.
    pub fn poll(&mut self, tick: u64) -> Result<Option<T>, RuntimeError> {
        let mut found = None;
        let mut stale = 0;
        let mut early = None;
        self.drain(|m| match m.header().tick.cmp(&tick) {
            std::cmp::Ordering::Equal => found = Some(m),
            std::cmp::Ordering::Less => stale += 1,
            std::cmp::Ordering::Greater => early = Some(m),
        })?;
        self.rejected += stale;
        if early.is_some() {
            self.early = early;
        }
        Ok(found)
    }
}

/// Fills every empty slot whose message for `tick` has arrived; says whether all are filled.
pub fn fill_all<T: Debug + ZeroCopySend + Copy + Stamped + 'static>(
    slots: &mut [Option<T>],
    inputs: &mut [Input<T>],
    tick: u64,
) -> Result<bool, RuntimeError> {
    let mut all = true;
    for (slot, input) in slots.iter_mut().zip(inputs) {
        all &= input.fill(slot, tick)?;
    }
    Ok(all)
}

/// Messages a set of inputs rejected.
pub fn rejected<T: Debug + ZeroCopySend + Copy + 'static>(inputs: &[Input<T>]) -> u64 {
    inputs.iter().map(|i| i.rejected).sum()
}

/// A publisher that notifies its consumers' wake-up events after each send.
pub struct Output<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifiers: Vec<Notifier<ipc::Service>>,
    service: String,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Output<T> {
    /// A publisher on `service` that wakes `consumers` after each send (none with `notify`
    /// false, for runs whose participants all spin).
    pub fn open(
        node: &Node<ipc::Service>,
        run: &str,
        service: &str,
        consumers: &[Role],
        notify: bool,
        limits: ServiceLimits,
    ) -> Result<Self, RuntimeError> {
        let publisher = open_pubsub::<T>(node, service, limits)?
            .publisher_builder()
            .create()
            .map_err(|e| RuntimeError::ipc(format!("publish to {service}"), e))?;
        let consumers = if notify { consumers } else { &[] };
        let notifiers = consumers
            .iter()
            .map(|c| {
                let wake = ipc_types::names::wake(run, &c.name());
                open_event(node, &wake, limits)?
                    .notifier_builder()
                    .create()
                    .map_err(|e| RuntimeError::ipc(format!("notifier for {wake}"), e))
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            publisher,
            notifiers,
            service: service.to_string(),
        })
    }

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

/// A participant's own wake-up event.
pub struct Wake {
    listener: Listener<ipc::Service>,
}

impl Wake {
    pub fn open(
        node: &Node<ipc::Service>,
        run: &str,
        role: Role,
        limits: ServiceLimits,
    ) -> Result<Self, RuntimeError> {
        let name = ipc_types::names::wake(run, &role.name());
        let listener = open_event(node, &name, limits)?
            .listener_builder()
            .create()
            .map_err(|e| RuntimeError::ipc(format!("listen on {name}"), e))?;
        Ok(Self { listener })
    }

    /// Runs `f` with a [`Waiter`] blocking on this event in a WaitSet.
    pub fn with_waiter<R>(
        &self,
        who: &str,
        stop: &AtomicBool,
        limits: WaitLimits,
        f: impl FnOnce(&Waiter<'_>) -> Result<R, RuntimeError>,
    ) -> Result<R, RuntimeError> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| RuntimeError::ipc("create waitset", e))?;
        let _guard = waitset
            .attach_notification(&self.listener)
            .map_err(|e| RuntimeError::ipc("attach to waitset", e))?;
        f(&Waiter {
            who,
            waitset: &waitset,
            listener: &self.listener,
            stop,
            limits,
        })
    }
}

/// How long a wait may last.
#[derive(Debug, Clone, Copy)]
pub struct WaitLimits {
    /// A wait this long is reported on stderr (and again each time as long again passes).
    pub warn_after: Duration,
    /// A wait this long is an error: the peer is taken to be gone.
    pub give_up: Duration,
    pub strategy: WaitStrategy,
    /// With [`WaitStrategy::Hybrid`]: how long to poll before blocking.
    pub spin_budget: Duration,
}

/// Blocks until what a participant needs has arrived.
pub struct Waiter<'a> {
    who: &'a str,
    waitset: &'a WaitSet<ipc::Service>,
    listener: &'a Listener<ipc::Service>,
    stop: &'a AtomicBool,
    limits: WaitLimits,
}

impl Waiter<'_> {
    /// Calls `ready` until it says yes, blocking on the wake-up event in between. Returns how
    /// long it waited. `what` names what is awaited, for the messages.
    pub fn until(
        &self,
        what: &dyn Fn() -> String,
        mut ready: impl FnMut() -> Result<bool, RuntimeError>,
    ) -> Result<Duration, RuntimeError> {
        let start = Instant::now();
        let mut next_warning = self.limits.warn_after;
        loop {
            if ready()? {
                return Ok(start.elapsed());
            }
            if self.stop.load(Ordering::Relaxed) {
                return Err(RuntimeError::Stopped);
            }
            let waited = start.elapsed();
            if waited >= self.limits.give_up {
                return Err(RuntimeError::Timeout {
                    what: what(),
                    after: waited,
                });
            }
            if waited >= next_warning {
                eprintln!(
                    "{}: still waiting for {} after {:.1?}",
                    self.who,
                    what(),
                    waited
                );
                next_warning += self.limits.warn_after;
            }
            let spin = match self.limits.strategy {
                WaitStrategy::Spin => true,
                WaitStrategy::Hybrid => waited < self.limits.spin_budget,
                WaitStrategy::Block => false,
            };
            if spin {
                std::thread::yield_now();
                continue;
            }
            let slice = WAIT_SLICE.min(self.limits.give_up - waited);
            self.waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, slice)
                .map_err(|e| RuntimeError::ipc("wait", e))?;
            self.listener
                .try_wait(|_| {})
                .map_err(|e| RuntimeError::ipc("drain wake-up", e))?;
        }
    }
}
