//! The transport of a run spread over hosts: iceoryx2 between participants that share a host,
//! Zenoh for what crosses to another. Every sink publishes on iceoryx2 as on one host; what a
//! step sends to consumers elsewhere goes in the bundle to their host ([`super::crossing`]), and
//! what is sent outside a step under the stream's Zenoh key for its host
//! ([`Placement::leaves`]). Every source reads iceoryx2, the bundles of its publishers
//! elsewhere, and the keys of the other hosts its messages may come from
//! ([`Placement::origins`]), so nothing arrives twice. A message that
//! comes over Zenoh wakes its consumer the way a local publisher would: the Zenoh thread that
//! received it notifies the consumer's own wake-up event, and the tick loop is unchanged.

use super::crossing::{first_match, hosts, subscribe, Away, Inbox, Incoming, Outgoing};
use super::iceoryx::{wake_notifier, Iceoryx, WakeNotifier};
pub use super::remote::Remote;
use super::transport::{Block, Endpoint, Sink, Source, Transport};
use super::zenoh_link::data_key;
use super::RuntimeError;
use formation_tasks::graph::Stream;
use formation_tasks::Role;
use ipc_types::Message;
use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::sync::Arc;
use zenoh::Wait;

pub struct Split {
    local: Iceoryx,
    remote: Remote,
    run: String,
    /// This participant's name.
    me: String,
    /// Wakes this participant when a message comes over Zenoh (none when nobody is woken),
    /// from the Zenoh thread that received it.
    waker: Option<Arc<WakeNotifier>>,
    /// What this participant's step sends to each participant on another host.
    outgoing: Rc<Outgoing>,
    /// Where what the others' steps send it goes.
    incoming: Incoming,
}

impl Split {
    /// Opens the participant's iceoryx2 ports on its host, and its Zenoh subscriptions.
    pub fn open_remote(at: &Endpoint<'_>, remote: Remote) -> Result<Self, RuntimeError> {
        let local = Iceoryx::open(at)?;
        let waker = if at.notify {
            Some(Arc::new(wake_notifier(at.dir, at.me, local.limits)?))
        } else {
            None
        };
        Ok(Self {
            local,
            remote,
            run: at.dir.run.clone(),
            me: at.me.to_string(),
            waker,
            outgoing: Rc::default(),
            incoming: Incoming::default(),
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
        let placement = &self.remote.placement;
        let origins = placement.origins(stream, &self.remote.here);
        let inbox = Arc::new(Inbox::default());
        let short = stream.short_name();
        for p in &stream.publishers {
            if placement.host(*p) != self.remote.here {
                self.incoming.route(
                    &self.remote.session,
                    &self.run,
                    (&p.name(), &self.remote.here),
                    &short,
                    stream.payload,
                    Arc::clone(&inbox),
                    self.waker.clone(),
                )?;
            }
        }
        let mut subscribers = Vec::new();
        for host in origins {
            let key = data_key(&service, &host);
            let (inbox, payload) = (Arc::clone(&inbox), stream.payload);
            let waker = self.waker.clone();
            subscribers.push(subscribe(
                &self.remote.session,
                &key,
                waker,
                move |bytes| inbox.take(payload, bytes),
            )?);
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
        // what this participant's steps send goes in bundles to each other host it reaches
        let mut bundled_to: Vec<Away> = Vec::new();
        if stream.publishers.iter().any(|r| r.name() == self.me) {
            for c in &stream.consumers {
                let host = self.remote.placement.host(c.role);
                if host != self.remote.here {
                    let session = &self.remote.session;
                    self.outgoing.declare(session, &self.run, &self.me, host)?;
                    bundled_to.push(Away {
                        host: host.to_string(),
                        clock: c.role == Role::Clock,
                    });
                }
            }
        }
        Ok(Box::new(SplitSink {
            local,
            remote,
            bundle: (!bundled_to.is_empty()).then(|| Bundled {
                outgoing: Rc::clone(&self.outgoing),
                hosts: hosts(&bundled_to),
                stream: stream.short_name(),
            }),
            bytes: RefCell::new(Vec::new()),
            matched: Cell::new(false),
            gone: {
                let (remote, stream) = (self.remote.clone(), stream.clone());
                Box::new(move || remote.only_lost_elsewhere(&stream))
            },
        }))
    }

    fn forget_dead(&self) -> super::dead_ports::Cleared {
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

    fn batch<R>(&self, f: impl FnOnce() -> Result<R, RuntimeError>) -> Result<R, RuntimeError> {
        let lost = |host: &str| self.remote.lost.lock().is_ok_and(|l| l.contains(host));
        self.outgoing.step(&lost, f)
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
        self.inbox.next(&self.service)
    }
}

struct SplitSink {
    local: Box<dyn Sink>,
    /// The stream's own key, for what is sent outside a step.
    remote: Option<zenoh::pubsub::Publisher<'static>>,
    /// The bundles what a step sends goes in.
    bundle: Option<Bundled>,
    bytes: RefCell<Vec<u8>>,
    /// Whether the publisher has known of a subscriber on another host.
    matched: Cell<bool>,
    /// Whether every consumer on another host is on a host the run has lost.
    gone: Box<dyn Fn() -> bool>,
}

/// Where a sink's messages sent during a step go: the bundles to the hosts of the stream's
/// consumers on other hosts, each host once.
struct Bundled {
    outgoing: Rc<Outgoing>,
    hosts: Vec<Away>,
    /// The stream's short name, as in the bundles.
    stream: String,
}

impl Sink for SplitSink {
    fn send(&self, message: &Message) -> Result<(), RuntimeError> {
        self.local.send(message)?;
        if let Some(b) = self.bundle.as_ref().filter(|b| b.outgoing.is_open()) {
            b.outgoing.add(&b.hosts, &b.stream, message);
            return Ok(());
        }
        if let Some(p) = &self.remote {
            first_match(p, &self.matched, &*self.gone)?;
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
