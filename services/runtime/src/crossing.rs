//! What crosses to another host in a run spread over hosts, besides the stream keys of
//! [`super::split`]: the *bundles*. What a participant sends in one step to the participants of
//! another host goes as one Zenoh message, every message of that step any of them consumes
//! (their inputs, the recorder's records, the clock's ack) in the order sent, each once however
//! many of them read it. A message per stream cost a put and a delivery each, each a wake-up of
//! a router's and a session's thread; a bundle per consumer still cost a put and a crossing per
//! consumer (a follower sent three to the orchestrator's host: to the world, the recorder and the
//! clock); a bundle costs one put and one crossing per host a step, and one delivery per
//! consumer there, which reads the entries of its streams and passes over the rest. A message sent
//! outside a step (a replay, a stand-in, the run's first READY) goes on its stream's own key, as
//! before.
//!
//! A bundle is a sequence of entries: the stream's short name (`command/RF1`, as a `u16` length
//! and its bytes), then the message (a `u32` length and the bytes of `docs/ipc.md`), all little
//! endian.

use super::iceoryx::WakeNotifier;
use super::RuntimeError;
use ipc_types::Message;
use ipc_types::Payload;
use std::cell::{Cell, RefCell};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The key of the bundles participant `from` sends to the participants on host `host` in run
/// `run`.
pub fn key(run: &str, from: &str, host: &str) -> String {
    format!("formation/{run}/bundle/{from}/to/{host}")
}

/// Appends the entry of `message` on stream `stream` to `out`.
fn append(out: &mut Vec<u8>, stream: &str, message: &Message) {
    out.extend_from_slice(&(stream.len() as u16).to_le_bytes());
    out.extend_from_slice(stream.as_bytes());
    let at = out.len();
    out.extend_from_slice(&[0; 4]);
    message.write_bytes(out);
    let len = (out.len() - at - 4) as u32;
    out[at..at + 4].copy_from_slice(&len.to_le_bytes());
}

/// The entries of a bundle, each its stream's short name and its message's bytes; `None` for
/// bytes that are not a bundle (the rest is not read).
fn entries(mut bytes: &[u8]) -> impl Iterator<Item = Option<(&str, &[u8])>> {
    std::iter::from_fn(move || {
        if bytes.is_empty() {
            return None;
        }
        let entry = (|| {
            let (n, rest) = bytes.split_first_chunk::<2>()?;
            let (name, rest) = rest.split_at_checked(u16::from_le_bytes(*n) as usize)?;
            let (n, rest) = rest.split_first_chunk::<4>()?;
            let (body, rest) = rest.split_at_checked(u32::from_le_bytes(*n) as usize)?;
            Some((std::str::from_utf8(name).ok()?, body, rest))
        })();
        match entry {
            Some((name, body, rest)) => {
                bytes = rest;
                Some(Some((name, body)))
            }
            None => {
                bytes = &[];
                Some(None)
            }
        }
    })
}

/// Messages that came over Zenoh for one source, oldest first.
#[derive(Default)]
pub struct Inbox {
    queue: Mutex<VecDeque<Message>>,
    /// Samples that were not a message of the stream's payload.
    pub bad: AtomicU64,
}

impl Inbox {
    pub fn push(&self, m: Message) {
        if let Ok(mut q) = self.queue.lock() {
            q.push_back(m);
        }
    }

    /// Takes in what came as `payload`'s bytes (counting what is not).
    pub fn take(&self, payload: Payload, bytes: &[u8]) {
        match Message::from_bytes(payload, bytes) {
            Some(m) => self.push(m),
            None => {
                self.bad.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// The oldest message waiting for source `service`; an error once something came that was
    /// not a message of its payload.
    pub fn next(&self, service: &str) -> Result<Option<Message>, RuntimeError> {
        let bad = self.bad.load(Ordering::Relaxed);
        if bad > 0 {
            return Err(RuntimeError::Zenoh(format!(
                "{service}: {bad} messages from another host were not of this service's type (a \
                 different version of formation there?)"
            )));
        }
        self.queue
            .lock()
            .map(|mut q| q.pop_front())
            .map_err(|_| RuntimeError::Zenoh(format!("{service}: inbox poisoned")))
    }
}

/// How long a publisher's first message waits for the session to know of a subscriber on
/// another host, at most.
const FIRST_MATCH: Duration = Duration::from_secs(10);

/// Waits, before publisher `p`'s first message (`matched` not yet set), until its session
/// knows of a subscriber on another host: a Zenoh client sends a message only where it knows
/// one, and a consumer's subscription can reach the publisher's session after the consumer's
/// READY has reached the clock (by another way through the routers), so the run's first
/// messages would be lost. Every consumer subscribes before it says READY, and its subscription
/// passes the routers between it and the clock before its READY does (the same links, in
/// order): once the session knows of one subscriber to a key, the routers route the key to
/// every consumer of it that is ready, so one match is enough for a host's bundles. One that
/// never comes (gone under hold/brake/drop, or on a host the run has lost: `gone`) is waited
/// for `FIRST_MATCH` once.
pub fn first_match(
    p: &zenoh::pubsub::Publisher<'static>,
    matched: &Cell<bool>,
    gone: &dyn Fn() -> bool,
) -> Result<(), RuntimeError> {
    if matched.get() {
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
        if status.matching() || gone() {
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
    matched.set(true);
    Ok(())
}

/// The bundles of one participant's step, one for each other host it sends to.
#[derive(Default)]
pub struct Outgoing {
    /// Whether a step is under way ([`super::transport::Transport::batch`]).
    open: Cell<bool>,
    /// The publisher of the bundles to each host.
    to: RefCell<BTreeMap<String, Pending>>,
    filling: RefCell<Filling>,
}

struct Pending {
    publisher: zenoh::pubsub::Publisher<'static>,
    matched: Cell<bool>,
}

/// A bundle part is closed once it holds this many bytes, so that every part (with one
/// message more, a snapshot at most) stays below [`super::zenoh_link::MAX_MESSAGE`].
const PART: usize = 16 * 1024;

/// The bundles a step is filling, by host: each in parts of about [`PART`] bytes (the last one
/// being filled), when its last entry came, and whether an entry is for the clock.
#[derive(Default)]
struct Filling {
    bundles: BTreeMap<String, Bundle>,
    entries: u64,
}

#[derive(Default)]
struct Bundle {
    parts: Vec<Vec<u8>>,
    last: u64,
    to_clock: bool,
}

impl Filling {
    /// Adds the entry of `message` on `stream` to the bundle for `host` (`to_clock`: the clock,
    /// there, reads it).
    fn add(&mut self, host: &str, to_clock: bool, stream: &str, message: &Message) {
        self.entries += 1;
        let bundle = self.bundles.entry(host.to_string()).or_default();
        bundle.last = self.entries;
        bundle.to_clock |= to_clock;
        if bundle.parts.last().is_none_or(|b| b.len() >= PART) {
            bundle.parts.push(Vec::new());
        }
        if let Some(b) = bundle.parts.last_mut() {
            append(b, stream, message);
        }
    }

    /// Every bundle filled, by host, in the order of its last entry, the clock's host's last of
    /// all: an ack never reaches the clock before the messages of its step reach their
    /// consumers (the recorder's too, which the same ack reaches). The clock would otherwise
    /// start the next tick while a consumer on another host still waits for them, and, when a
    /// link is down, blame that consumer for the stall rather than the participant behind the
    /// link. On the clock's host one bundle carries the ack and the messages beside it.
    fn take(&mut self) -> Vec<(String, Vec<Vec<u8>>)> {
        let mut all: Vec<_> = std::mem::take(&mut self.bundles).into_iter().collect();
        all.sort_by_key(|(_, b)| (b.to_clock, b.last));
        all.into_iter().map(|(h, b)| (h, b.parts)).collect()
    }
}

/// A consumer on another host: its host, and whether it is the clock.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Away {
    pub host: String,
    pub clock: bool,
}

/// The hosts of `consumers`, each once, in the order of its first consumer, with `clock` set
/// where the clock is among its consumers: what a sink's messages are added to, worked out once
/// when the sink is opened.
pub fn hosts(consumers: &[Away]) -> Vec<Away> {
    let mut hosts: Vec<Away> = Vec::new();
    for c in consumers {
        match hosts.iter_mut().find(|h| h.host == c.host) {
            Some(h) => h.clock |= c.clock,
            None => hosts.push(c.clone()),
        }
    }
    hosts
}

impl Outgoing {
    /// Declares the publisher of the bundles from `me` to the participants on `host`, once.
    pub fn declare(
        &self,
        session: &zenoh::Session,
        run: &str,
        me: &str,
        host: &str,
    ) -> Result<(), RuntimeError> {
        if self.to.borrow().contains_key(host) {
            return Ok(());
        }
        let key = key(run, me, host);
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(|e| RuntimeError::Zenoh(format!("publishing on {key}: {e}")))?;
        self.to.borrow_mut().insert(
            host.to_string(),
            Pending {
                publisher,
                matched: Cell::new(false),
            },
        );
        Ok(())
    }

    /// Whether a step is under way: what is sent now waits for its end.
    pub fn is_open(&self) -> bool {
        self.open.get()
    }

    /// Adds `message` on stream `stream` to the bundle for each of `hosts` (each once, as
    /// [`hosts`] gives them).
    pub fn add(&self, hosts: &[Away], stream: &str, message: &Message) {
        let to = self.to.borrow();
        let mut filling = self.filling.borrow_mut();
        for h in hosts.iter().filter(|h| to.contains_key(&h.host)) {
            filling.add(&h.host, h.clock, stream, message);
        }
    }

    /// Runs `f` (a step) with sends held back, then sends each bundle it filled, but to hosts
    /// `lost` says the run has lost; after a failure, sends nothing.
    pub fn step<R>(
        &self,
        lost: &dyn Fn(&str) -> bool,
        f: impl FnOnce() -> Result<R, RuntimeError>,
    ) -> Result<R, RuntimeError> {
        if self.open.replace(true) {
            return f();
        }
        let result = f();
        self.open.set(false);
        let bundles = self.filling.borrow_mut().take();
        let to = self.to.borrow();
        for (host, parts) in bundles {
            let Some(p) = to.get(&host) else { continue };
            if result.is_err() || lost(&host) {
                continue;
            }
            first_match(&p.publisher, &p.matched, &|| lost(&host))?;
            for bytes in parts {
                p.publisher.put(bytes).wait().map_err(|e| {
                    RuntimeError::Zenoh(format!("sending on {}: {e}", p.publisher.key_expr()))
                })?;
            }
        }
        result
    }
}

/// Where the entries of bundles from participants on other hosts go: for each such publisher,
/// the inbox of each of its streams this participant reads.
#[derive(Default)]
pub struct Incoming {
    routes: RefCell<HashMap<String, Arc<Mutex<Routes>>>>,
    subscribers: RefCell<Vec<zenoh::pubsub::Subscriber<()>>>,
}

type Routes = HashMap<String, (Payload, Arc<Inbox>)>;

impl Incoming {
    /// Puts the entries of stream `stream` (its short name) in the bundles from `from` to this
    /// host (`here`) into `inbox`, subscribing to those bundles the first time; each bundle
    /// wakes `waker` once.
    #[allow(clippy::too_many_arguments)]
    pub fn route(
        &self,
        session: &zenoh::Session,
        run: &str,
        (from, here): (&str, &str),
        stream: &str,
        payload: Payload,
        inbox: Arc<Inbox>,
        waker: Option<Arc<WakeNotifier>>,
    ) -> Result<(), RuntimeError> {
        if let Some(routes) = self.routes.borrow().get(from) {
            if let Ok(mut r) = routes.lock() {
                r.insert(stream.to_string(), (payload, inbox));
            }
            return Ok(());
        }
        let routes = Arc::new(Mutex::new(Routes::from([(
            stream.to_string(),
            (payload, inbox),
        )])));
        let sink = Arc::clone(&routes);
        let subscriber = subscribe(session, &key(run, from, here), waker, move |bytes| {
            deliver(bytes, &sink)
        })?;
        self.subscribers.borrow_mut().push(subscriber);
        self.routes.borrow_mut().insert(from.to_string(), routes);
        Ok(())
    }
}

/// Subscribes `session` to `key`: each sample's bytes go to `take`, then wake `waker` once
/// (from the Zenoh thread that received it).
pub fn subscribe(
    session: &zenoh::Session,
    key: &str,
    waker: Option<Arc<WakeNotifier>>,
    take: impl Fn(&[u8]) + Send + Sync + 'static,
) -> Result<zenoh::pubsub::Subscriber<()>, RuntimeError> {
    session
        .declare_subscriber(key)
        .callback(move |sample| {
            take(&sample.payload().to_bytes());
            if let Some(w) = &waker {
                if let Err(e) = w.notify() {
                    crate::say_note(format_args!("warning: waking on a message from Zenoh: {e}"));
                }
            }
        })
        .wait()
        .map_err(|e| RuntimeError::Zenoh(format!("subscribing to {key}: {e}")))
}

/// Puts each entry of a bundle into the inbox of its stream (entries of streams read by
/// nobody here are passed over); bytes that are not a bundle count as bad in every inbox.
fn deliver(bytes: &[u8], routes: &Mutex<Routes>) {
    let Ok(routes) = routes.lock() else { return };
    for entry in entries(bytes) {
        match entry {
            Some((name, body)) => {
                if let Some((payload, inbox)) = routes.get(name) {
                    inbox.take(*payload, body);
                }
            }
            None => {
                for (_, inbox) in routes.values() {
                    inbox.bad.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{Header, Tick};

    fn tick(k: u64) -> Message {
        Message::Tick(Tick {
            header: Header::new(7, k),
            t: k as f64,
            last: 0,
            _pad: 0,
        })
    }

    #[test]
    fn a_bundle_part_stays_below_what_a_link_carries() {
        use formation_tasks::limits::{snapshot_capacity, MAX_FOLLOWERS, MAX_OBSTACLES};
        // the part is closed at PART bytes, after which one more entry may come: at most a
        // snapshot (its header and data) with its stream's name and the entry's lengths
        let largest_entry = 2 + 64 + 4 + 64 + snapshot_capacity(MAX_FOLLOWERS, MAX_OBSTACLES);
        assert!(PART + largest_entry < crate::zenoh_link::MAX_MESSAGE);
    }

    #[test]
    fn bundles_leave_in_the_order_of_their_last_entry_the_clocks_host_last() {
        let mut filling = Filling::default();
        // a follower's step on host b, with the world and the clock on host a and the recorder
        // on host r: its command to the world and the recorder, its scan to the recorder
        filling.add("a", false, "command/RF2", &tick(1));
        filling.add("r", false, "command/RF2", &tick(1));
        filling.add("r", false, "scan/RF2", &tick(1));
        // its ack goes to the clock (on a), then to the recorder
        filling.add("a", true, "ack", &tick(1));
        filling.add("r", false, "ack", &tick(1));
        let order: Vec<String> = filling.take().into_iter().map(|(h, _)| h).collect();
        assert_eq!(
            order,
            ["r", "a"],
            "the recorder's host's bundle came last, yet a has the ack"
        );
        assert!(filling.take().is_empty(), "a step's bundles are taken once");
    }

    #[test]
    fn a_host_gets_each_message_of_a_step_once() {
        let away = |host: &str, clock| Away {
            host: host.to_string(),
            clock,
        };
        // the world's state of RL, read by RV1 and RV2 on b and by RL and the clock on a
        let readers = [
            away("b", false),
            away("a", false),
            away("b", false),
            away("a", true),
        ];
        let to = hosts(&readers);
        assert_eq!(to, [away("b", false), away("a", true)]);
        let mut filling = Filling::default();
        for h in &to {
            filling.add(&h.host, h.clock, "state/RL", &tick(4));
        }
        for h in hosts(&[away("b", false)]) {
            filling.add(&h.host, h.clock, "scan/RF1", &tick(4));
        }
        let bundles = filling.take();
        let names = |parts: &[Vec<u8>]| -> Vec<String> {
            let entries = parts.iter().flat_map(|p| entries(p).flatten());
            entries.map(|(n, _)| n.to_string()).collect()
        };
        let got: Vec<(&str, Vec<String>)> = bundles
            .iter()
            .map(|(h, parts)| (h.as_str(), names(parts)))
            .collect();
        assert_eq!(
            got,
            [
                ("b", vec!["state/RL".to_string(), "scan/RF1".to_string()]),
                ("a", vec!["state/RL".to_string()]),
            ],
            "one bundle a host, each message in it once, the clock's host's last"
        );
    }

    #[test]
    fn a_bundle_gives_back_its_entries_in_order() {
        let mut bytes = Vec::new();
        append(&mut bytes, "tick", &tick(1));
        append(&mut bytes, "other", &tick(2));
        append(&mut bytes, "tick", &tick(3));
        let inbox = Arc::new(Inbox::default());
        let routes = Mutex::new(Routes::from([(
            "tick".to_string(),
            (Payload::Tick, Arc::clone(&inbox)),
        )]));
        deliver(&bytes, &routes);
        let got: Vec<u64> = std::iter::from_fn(|| inbox.next("tick").ok().flatten())
            .map(|m| m.header().tick)
            .collect();
        assert_eq!(got, [1, 3]);
        assert_eq!(inbox.bad.load(Ordering::Relaxed), 0);
    }

    #[test]
    fn bytes_that_are_not_a_bundle_count_as_bad() {
        let mut bytes = Vec::new();
        append(&mut bytes, "tick", &tick(1));
        bytes.extend_from_slice(&[4, 0, b't']);
        let inbox = Arc::new(Inbox::default());
        let routes = Mutex::new(Routes::from([(
            "tick".to_string(),
            (Payload::Tick, Arc::clone(&inbox)),
        )]));
        deliver(&bytes, &routes);
        assert_eq!(inbox.bad.load(Ordering::Relaxed), 1);
        assert!(
            inbox.next("tick").is_err(),
            "a bad bundle is not passed over"
        );
        // a message of another payload's size is bad too
        let mut wrong = Vec::new();
        wrong.extend_from_slice(&4u16.to_le_bytes());
        wrong.extend_from_slice(b"tick");
        wrong.extend_from_slice(&3u32.to_le_bytes());
        wrong.extend_from_slice(&[1, 2, 3]);
        deliver(&wrong, &routes);
        assert_eq!(inbox.bad.load(Ordering::Relaxed), 2);
    }
}
