//! The transport of a run spread over hosts: iceoryx2 between participants that share a host,
//! Zenoh for what crosses to another. Every sink publishes on iceoryx2 as on one host, and also
//! under the stream's Zenoh key for its host when some consumer runs elsewhere
//! ([`Placement::leaves`]); every source reads iceoryx2 and the keys of the other hosts its
//! messages may come from ([`Placement::origins`]), so nothing arrives twice. A message that
//! comes over Zenoh wakes its consumer the way a local publisher would: a small thread notifies
//! the consumer's own wake-up event, and the tick loop is unchanged.

use super::iceoryx::{Iceoryx, ServiceLimits};
pub use super::remote::Remote;
use super::transport::{Block, Endpoint, Sink, Source, Transport};
use super::zenoh_link::data_key;
use super::{RunDir, RuntimeError};
use formation_tasks::graph::Stream;
use ipc_types::Message;
use std::cell::RefCell;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

pub struct Split {
    local: Iceoryx,
    remote: Remote,
    run: String,
    /// Wakes this participant when a message comes over Zenoh (none when nobody is woken).
    waker: Option<mpsc::SyncSender<()>>,
}

/// Starts the thread that notifies `me`'s wake-up event each time it is told to.
fn start_waker(
    dir: &RunDir,
    me: &str,
    limits: ServiceLimits,
) -> Result<mpsc::SyncSender<()>, RuntimeError> {
    let (tx, rx) = mpsc::sync_channel::<()>(1);
    let (ready_tx, ready_rx) = mpsc::channel();
    let dir = dir.clone();
    let me = me.to_string();
    std::thread::Builder::new()
        .name("zenoh-waker".into())
        .spawn(move || {
            let notifier = match super::iceoryx::wake_notifier(&dir, &me, limits) {
                Ok(n) => {
                    let _ = ready_tx.send(Ok(()));
                    n
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            // ends when the transport and its subscribers are gone
            while rx.recv().is_ok() {
                if let Err(e) = notifier.notify() {
                    crate::say_note(format_args!(
                        "warning: {me}: waking on a message from Zenoh: {e}"
                    ));
                }
            }
        })
        .map_err(|e| RuntimeError::Zenoh(format!("starting the waker: {e}")))?;
    ready_rx
        .recv()
        .map_err(|_| RuntimeError::Zenoh("the waker did not start".into()))??;
    Ok(tx)
}

impl Split {
    /// Opens the participant's iceoryx2 ports on its host, and its Zenoh subscriptions.
    pub fn open_remote(at: &Endpoint<'_>, remote: Remote) -> Result<Self, RuntimeError> {
        let local = Iceoryx::open(at)?;
        let waker = if at.notify {
            Some(start_waker(at.dir, at.me, local.limits)?)
        } else {
            None
        };
        Ok(Self {
            local,
            remote,
            run: at.dir.run.clone(),
            waker,
        })
    }
}

impl Transport for Split {
    fn open(at: &Endpoint<'_>) -> Result<Self, RuntimeError> {
        match at.remote {
            Some(r) => Self::open_remote(at, r.clone()),
            None => Err(RuntimeError::Zenoh(
                "a run over several hosts needs a placement and a session".into(),
            )),
        }
    }

    fn source(&self, stream: &Stream) -> Result<Box<dyn Source>, RuntimeError> {
        let local = self.local.source(stream)?;
        let service = stream.service(&self.run);
        let origins = self.remote.placement.origins(stream, &self.remote.here);
        let inbox = Arc::new(Inbox::default());
        let mut subscribers = Vec::new();
        for host in origins {
            let key = data_key(&service, &host);
            let inbox = Arc::clone(&inbox);
            let waker = self.waker.clone();
            let payload = stream.payload;
            let sub = self
                .remote
                .session
                .declare_subscriber(&key)
                .callback(move |sample| {
                    let bytes = sample.payload().to_bytes();
                    match Message::from_bytes(payload, &bytes) {
                        Some(m) => inbox.push(m),
                        None => {
                            inbox.bad.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    if let Some(w) = &waker {
                        // a wake-up already waiting will do
                        let _ = w.try_send(());
                    }
                })
                .wait()
                .map_err(|e| RuntimeError::Zenoh(format!("subscribing to {key}: {e}")))?;
            subscribers.push(sub);
        }
        Ok(Box::new(SplitSource {
            local,
            inbox,
            service,
            _subscribers: subscribers,
        }))
    }

    fn sink(&self, stream: &Stream) -> Result<Box<dyn Sink>, RuntimeError> {
        let local = self.local.sink(stream)?;
        let away = self.remote.placement.leaves(stream, &self.remote.here);
        let remote = if away && !self.remote.only_lost_elsewhere(stream) {
            let key = data_key(&stream.service(&self.run), &self.remote.here);
            Some(
                self.remote
                    .session
                    .declare_publisher(key.clone())
                    .congestion_control(zenoh::qos::CongestionControl::Block)
                    .express(true)
                    .wait()
                    .map_err(|e| RuntimeError::Zenoh(format!("publishing on {key}: {e}")))?,
            )
        } else {
            None
        };
        Ok(Box::new(SplitSink {
            local,
            remote,
            bytes: RefCell::new(Vec::new()),
            matched: std::cell::Cell::new(false),
            gone: {
                let (remote, stream) = (self.remote.clone(), stream.clone());
                Box::new(move || remote.only_lost_elsewhere(&stream))
            },
        }))
    }

    fn forget_dead(&self) -> usize {
        self.local.forget_dead()
    }

    fn lose_host(&self, host: &str) {
        if let Ok(mut lost) = self.remote.lost.lock() {
            lost.insert(host.to_string());
        }
    }

    fn with_block<R>(
        &self,
        f: impl FnOnce(&dyn Block) -> Result<R, RuntimeError>,
    ) -> Result<R, RuntimeError> {
        self.local.with_block(f)
    }
}

/// Messages that came over Zenoh for one source, oldest first.
#[derive(Default)]
struct Inbox {
    queue: Mutex<VecDeque<Message>>,
    /// Samples that were not a message of the stream's payload.
    bad: AtomicU64,
}

impl Inbox {
    fn push(&self, m: Message) {
        if let Ok(mut q) = self.queue.lock() {
            q.push_back(m);
        }
    }
}

struct SplitSource {
    local: Box<dyn Source>,
    inbox: Arc<Inbox>,
    service: String,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Source for SplitSource {
    fn next(&mut self) -> Result<Option<Message>, RuntimeError> {
        if let Some(m) = self.local.next()? {
            return Ok(Some(m));
        }
        let bad = self.inbox.bad.load(Ordering::Relaxed);
        if bad > 0 {
            return Err(RuntimeError::Zenoh(format!(
                "{}: {bad} messages from another host were not of this service's type (a \
                 different version of formation there?)",
                self.service
            )));
        }
        Ok(self
            .inbox
            .queue
            .lock()
            .map_err(|_| RuntimeError::Zenoh(format!("{}: inbox poisoned", self.service)))?
            .pop_front())
    }
}

struct SplitSink {
    local: Box<dyn Sink>,
    remote: Option<zenoh::pubsub::Publisher<'static>>,
    bytes: RefCell<Vec<u8>>,
    /// Whether the publisher has known of a subscriber on another host.
    matched: std::cell::Cell<bool>,
    /// Whether every consumer on another host is on a host the run has lost.
    gone: Box<dyn Fn() -> bool>,
}

/// How long a publisher's first message waits for the session to know of a subscriber on
/// another host, at most.
const FIRST_MATCH: Duration = Duration::from_secs(10);

impl SplitSink {
    /// Waits, before the publisher's first message, until its session knows of a subscriber
    /// on another host: a Zenoh client sends a message only where it knows one, and a
    /// consumer's subscription can reach the publisher's session after the consumer's READY
    /// has reached the clock (by another way through the routers), so the run's first messages
    /// would be lost. Every consumer subscribes before it says READY; one that never comes
    /// (gone under hold/brake/drop) is waited for `FIRST_MATCH` once.
    fn first_match(&self, p: &zenoh::pubsub::Publisher<'static>) -> Result<(), RuntimeError> {
        if self.matched.get() {
            return Ok(());
        }
        let start = Instant::now();
        loop {
            let status = p.matching_status().wait().map_err(|e| {
                RuntimeError::Zenoh(format!(
                    "subscribers of {}: {}",
                    p.key_expr(),
                    super::zenoh_link::plain(e)
                ))
            })?;
            // nobody is left to wait for on a lost host
            if status.matching() || (self.gone)() {
                break;
            }
            if start.elapsed() > FIRST_MATCH {
                crate::say_note(format_args!(
                    "warning: nobody on another host subscribed to {} within {FIRST_MATCH:?}; \
                     sending anyway",
                    p.key_expr()
                ));
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        self.matched.set(true);
        Ok(())
    }
}

impl Sink for SplitSink {
    fn send(&self, message: &Message) -> Result<(), RuntimeError> {
        self.local.send(message)?;
        if let Some(p) = &self.remote {
            self.first_match(p)?;
            let mut bytes = self.bytes.borrow_mut();
            bytes.clear();
            message.write_bytes(&mut bytes);
            p.put(bytes.as_slice())
                .wait()
                .map_err(|e| RuntimeError::Zenoh(format!("sending on {}: {e}", p.key_expr())))?;
        }
        Ok(())
    }
}
