//! `formation run … --foxglove [ADDR]`: the run served live over the Foxglove WebSocket
//! protocol, by a server beside the recorder.
//!
//! The recorder hands each frame to a [`LiveSink`], which only copies the tick's robots, adds
//! them to the paths and contacts ([`Track`]) and wakes the publisher: the tick never waits
//! for a viewer. The publisher, a thread of its own, draws the latest tick and logs it to the
//! server at the pace of [`super::pace`]: every tick of a real-time run, the latest at a
//! display's rate in a fast one, with the paths whole. The recorder may hand several ticks at
//! once (it trails the run): in real time each one's errors are published, the robots drawn at
//! the latest. The server queues at most [`BACKLOG`]
//! messages per viewer and drops the oldest of a viewer that does not keep up, never blocking.
//!
//! A viewer that connects late is sent, on subscribing, the errors and log lines published
//! before it came; the paths it gets whole with the next update.

use super::draw::{sim_ns, Drawing};
use super::errors::RobotErrors;
use super::mailbox::Mailbox;
use super::pace::Pace;
use super::seen::Seen;
use super::steer::{parameters_of, FaultRoute, ReadOnly};
use super::tap::Listener;
use super::track::{Level, Note, Track};
use super::{log_of, LOG, PATHS, SCENE, TRANSFORMS};
use anyhow::{bail, Context as _, Result};
use formation_runtime::report::Stall;
use formation_tasks::record::{Frame, FrameSink};
use formation_tasks::scenario::Scenario;
use foxglove::messages::{FrameTransforms, Log, SceneUpdate};
use foxglove::websocket::{Capability, ChannelView, Client, ServerListener};
use foxglove::{Channel, Context, PartialMetadata, SinkId, WebSocketServer, WebSocketServerHandle};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, MutexGuard};
use std::time::{Duration, Instant};

/// Where `--foxglove` listens when given no address.
pub const DEFAULT_ADDRESS: &str = "127.0.0.1:8765";
/// How often the paths are sent (wall time), at most.
const PATHS_EVERY: Duration = Duration::from_millis(100);
/// How often the stalls the clock writes are looked for.
const STALLS_EVERY: Duration = Duration::from_millis(200);
/// How long the end of a run waits for its viewers to be told it is over, at most.
const CLOSE_GRACE: Duration = Duration::from_secs(1);
/// Messages queued per viewer, at most (the oldest are dropped first).
pub const BACKLOG: usize = 1 << 16;
/// A robot's errors kept for late viewers, at most (thinned to every other beyond).
const MAX_HISTORY: usize = 1 << 14;
/// Ticks handed over and not yet published that are kept for their errors, at most (the oldest
/// are dropped first): the recorder may hand several at once, and in real time each tick's
/// errors are published, not only the latest's.
const MAX_BETWEEN: usize = 1 << 10;

/// What the recorder's sink and the publisher share.
struct Shared {
    mailbox: Mailbox<State>,
    route: FaultRoute,
}

#[derive(Default)]
struct State {
    track: Option<Track>,
    latest: Option<Seen>,
    /// `latest` is not published yet.
    fresh: bool,
    /// The ticks before `latest` handed over since the publisher last looked, oldest first.
    between: std::collections::VecDeque<Seen>,
    notes: Vec<Note>,
    /// Viewers that subscribed since the last look, and to what.
    late: Vec<(SinkId, String)>,
    /// The run's stalls file, once a distributed run has one.
    stalls: Option<PathBuf>,
    over: bool,
}

impl State {
    /// A new tick to publish: the latest, with the one before kept for its errors if it was
    /// not published yet.
    fn hand(&mut self, seen: Seen) {
        if let Some(before) = self.latest.take().filter(|_| self.fresh) {
            if self.between.len() == MAX_BETWEEN {
                self.between.pop_front();
            }
            self.between.push_back(before);
        }
        self.latest = Some(seen);
        self.fresh = true;
    }

    /// Nothing for the publisher to do.
    fn idle(&self) -> bool {
        !self.fresh && !self.over && self.notes.is_empty() && self.late.is_empty()
    }
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.mailbox.lock()
    }
}

impl Listener for Shared {
    fn note(&self, level: Level, text: String) {
        let mut st = self.lock();
        let tick = st.latest.as_ref().map_or(0, |s| s.tick);
        st.notes.push(Note { tick, level, text });
        drop(st);
        self.mailbox.wake();
    }
}

/// A handle on the live view: what a run hands its frames, faults and stalls to.
#[derive(Clone)]
pub struct Viewer(Arc<Shared>);

impl std::fmt::Debug for Viewer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Viewer")
    }
}

impl Viewer {
    /// The recorder's sink for this view.
    pub fn sink(&self) -> Box<dyn FrameSink> {
        Box::new(LiveSink(Arc::clone(&self.0)))
    }

    /// Where the viewers' faults go.
    pub fn faults(&self) -> &FaultRoute {
        &self.0.route
    }

    /// The run's stalls are written to `path` as they happen ([`formation_runtime::RunDir::stalls_file`]).
    pub fn watch_stalls(&self, path: PathBuf) {
        self.0.lock().stalls = Some(path);
    }
}

/// The recorder's side: each frame in, at once.
pub struct LiveSink(Arc<Shared>);

impl FrameSink for LiveSink {
    fn frame(&mut self, frame: &Frame<'_>) -> std::io::Result<()> {
        let seen = Seen::of(frame);
        let mut st = self.0.lock();
        if let Some(track) = st.track.as_mut() {
            let notes = track.add(&seen);
            st.notes.extend(notes);
        }
        st.hand(seen);
        drop(st);
        self.0.mailbox.wake();
        Ok(())
    }

    fn wants_acks(&self) -> bool {
        false
    }

    fn finish(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Tells the publisher who subscribed to what, so that a late viewer gets what came before.
struct Subscriptions(Arc<Shared>);

impl ServerListener for Subscriptions {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if let Some(sink) = client.sink_id() {
            self.0.lock().late.push((sink, channel.topic().to_string()));
            self.0.mailbox.wake();
        }
    }
}

/// The live view of a run: its server and its publisher, until [`LiveView::finish`] (or drop).
pub struct LiveView {
    viewer: Viewer,
    server: Option<Arc<WebSocketServerHandle>>,
    publisher: Option<std::thread::JoinHandle<()>>,
    /// Where it listens, as a viewer connects to it.
    pub url: String,
}

/// `host:port` of `--foxglove`.
fn parse_address(address: &str) -> Result<(String, u16)> {
    let form = || {
        format!(
            "--foxglove {address}: write HOST:PORT, e.g. {DEFAULT_ADDRESS} or [::1]:8765 \
             (port 0: any free one)"
        )
    };
    let (host, port) = address.rsplit_once(':').with_context(form)?;
    let port: u16 = port.parse().ok().with_context(form)?;
    // an IPv6 address is written in brackets, so that its colons are not the port's
    let bracketed = host.starts_with('[') && host.ends_with(']');
    if host.is_empty() || (host.contains(':') && !bracketed) {
        bail!(form());
    }
    Ok((host.to_string(), port))
}

impl LiveView {
    /// Listens on `address` for viewers of a run of `s`; refuses an address it cannot bind.
    pub fn start(address: &str, s: &Scenario) -> Result<Self> {
        let (host, port) = parse_address(address)?;
        let shared = Arc::new(Shared {
            mailbox: Mailbox::new(State {
                track: Some(Track::new(s)),
                ..State::default()
            }),
            route: FaultRoute::default(),
        });
        let ctx = Context::new();
        let server = WebSocketServer::new()
            .name(format!("formation: {}", s.name))
            .context(&ctx)
            .bind(host.clone(), port)
            .capabilities([Capability::Time])
            .services([shared.route.service()])
            .parameter_handler(Arc::new(ReadOnly(parameters_of(s))))
            .listener(Arc::new(Subscriptions(Arc::clone(&shared))))
            .message_backlog_size(BACKLOG)
            .start_blocking()
            .map_err(|e| match e {
                foxglove::FoxgloveError::Bind(e) if e.kind() == std::io::ErrorKind::AddrInUse => {
                    anyhow::anyhow!(
                        "--foxglove {address}: cannot listen there: {e} (another run or a \
                         Foxglove bridge is on it: pick another port, or port 0 for any free one)"
                    )
                }
                foxglove::FoxgloveError::Bind(e) => anyhow::anyhow!(
                    "--foxglove {address}: cannot listen there: {e} (give an address of this \
                     host: 127.0.0.1, 0.0.0.0 for every interface, [::1])"
                ),
                e => anyhow::anyhow!("--foxglove {address}: {e}"),
            })?;
        // listening on every interface, it is reached on this host through loopback
        let reach = match host.as_str() {
            "0.0.0.0" => "127.0.0.1",
            "[::]" => "[::1]",
            h => h,
        };
        let url = format!("ws://{reach}:{}", server.port());
        let server = Arc::new(server);
        let publisher = {
            let (shared, server) = (Arc::clone(&shared), Arc::clone(&server));
            let publisher = Publisher::new(s, ctx, server);
            std::thread::Builder::new()
                .name("foxglove".into())
                .spawn(move || publisher.run(&shared))
                .context("starting the Foxglove publisher")?
        };
        let weak: std::sync::Weak<dyn Listener> = Arc::downgrade(&shared) as _;
        super::tap::listen(weak);
        Ok(Self {
            viewer: Viewer(shared),
            server: Some(server),
            publisher: Some(publisher),
            url,
        })
    }

    pub fn viewer(&self) -> Viewer {
        self.viewer.clone()
    }

    /// Publishes the last tick, refuses faults from now on and closes the server.
    pub fn finish(mut self) {
        self.close();
    }

    fn close(&mut self) {
        self.viewer.0.route.close();
        self.viewer.0.lock().over = true;
        self.viewer.0.mailbox.wake();
        if let Some(p) = self.publisher.take() {
            let _ = p.join();
        }
        if let Some(server) = self.server.take().and_then(|s| Arc::try_unwrap(s).ok()) {
            // every viewer is sent a close; one that reads nothing would hold the wait until
            // its socket gives up (tens of seconds): the run's end waits CLOSE_GRACE at most,
            // and such a viewer is cut off when the process ends
            let stopped = server.stop();
            let (done, wait) = std::sync::mpsc::channel();
            let waiter = std::thread::Builder::new()
                .name("foxglove-stop".into())
                .spawn(move || {
                    stopped.wait_blocking();
                    let _ = done.send(());
                });
            if waiter.is_ok() {
                let _ = wait.recv_timeout(CLOSE_GRACE);
            }
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.close();
    }
}

/// A robot's errors kept for late viewers: every one, thinned to every other past the limit.
#[derive(Default)]
struct History {
    errors: BTreeMap<String, Vec<RobotErrors>>,
    logs: Vec<Log>,
}

impl History {
    fn keep(&mut self, e: &RobotErrors) {
        let kept = self.errors.entry(e.robot.clone()).or_default();
        kept.push(e.clone());
        if kept.len() > MAX_HISTORY {
            *kept = kept.iter().step_by(2).cloned().collect();
        }
    }
}

/// What is taken from the shared state at one look.
struct Take {
    /// The latest tick, and whether it is not published yet.
    seen: Option<Seen>,
    fresh: bool,
    /// The ticks before it not published yet, oldest first.
    between: Vec<Seen>,
    notes: Vec<Note>,
    paths: Option<Track>,
    late: Vec<(SinkId, String)>,
    stalls: Option<PathBuf>,
    over: bool,
}

/// Draws and logs what the sink hands over, on its own thread.
struct Publisher {
    drawing: Drawing,
    /// Kept alive for the channels, which hold it weakly.
    ctx: Arc<Context>,
    server: Arc<WebSocketServerHandle>,
    transforms: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    paths: Channel<SceneUpdate>,
    log: Channel<Log>,
    errors: BTreeMap<String, Channel<RobotErrors>>,
    history: History,
    paths_sent: Option<Instant>,
    /// Bytes of the stalls file read so far, and when it was read last.
    stalls_read: (u64, Option<Instant>),
}

impl Publisher {
    fn new(s: &Scenario, ctx: Arc<Context>, server: Arc<WebSocketServerHandle>) -> Self {
        Self {
            drawing: Drawing::new(s),
            transforms: ctx.channel_builder(TRANSFORMS).build(),
            scene: ctx.channel_builder(SCENE).build(),
            paths: ctx.channel_builder(PATHS).build(),
            log: ctx.channel_builder(LOG).build(),
            ctx,
            server,
            errors: BTreeMap::new(),
            history: History::default(),
            paths_sent: None,
            stalls_read: (0, None),
        }
    }

    /// Until the run is over: waits for something new, takes it and publishes it.
    fn run(mut self, shared: &Shared) {
        let mut pace = Pace::default();
        loop {
            let take = self.take(shared);
            let over = take.over;
            let tick = take.seen.as_ref().filter(|_| take.fresh).map(|s| s.tick);
            self.publish(take, pace.fast());
            if over {
                return;
            }
            pace.wait_after(tick);
        }
    }

    fn take(&mut self, shared: &Shared) -> Take {
        let mut st = shared.mailbox.wait(State::idle, STALLS_EVERY);
        let paths_due = st.over
            || st.late.iter().any(|(_, t)| t == PATHS)
            || self.paths_sent.is_none_or(|t| t.elapsed() >= PATHS_EVERY);
        Take {
            fresh: std::mem::take(&mut st.fresh),
            seen: st.latest.clone(),
            between: st.between.drain(..).collect(),
            notes: std::mem::take(&mut st.notes),
            paths: if paths_due && st.latest.is_some() {
                st.track.clone()
            } else {
                None
            },
            late: std::mem::take(&mut st.late),
            stalls: st.stalls.clone(),
            over: st.over,
        }
    }

    /// Publishes what `take` holds: of the ticks since the last look, the latest drawn whole,
    /// and each one's errors, unless the run is `fast` (then only the latest's).
    fn publish(&mut self, take: Take, fast: bool) {
        let dt = self.drawing.dt;
        // what came before, to those who just subscribed
        for (sink, topic) in &take.late {
            self.send_history(*sink, topic);
        }
        let mut notes = take.notes;
        if let Some(path) = &take.stalls {
            notes.extend(self.new_stalls(path, take.over));
        }
        for n in &notes {
            let line = log_of(n, dt);
            self.log.log_with_meta(&line, at(sim_ns(n.tick, dt)));
            self.history.logs.push(line);
        }
        let Some(seen) = take.seen else { return };
        let time = at(sim_ns(seen.tick, dt));
        if let Some(track) = &take.paths {
            self.paths
                .log_with_meta(&self.drawing.paths(track, &seen), time);
            self.paths_sent = Some(Instant::now());
        }
        if !take.fresh {
            return;
        }
        let skipped = if fast { &[][..] } else { &take.between[..] };
        for s in skipped.iter().chain([&seen]) {
            self.publish_errors(s);
        }
        if self.server.client_count() > 0 {
            self.transforms
                .log_with_meta(&self.drawing.transforms(&seen), time);
            self.scene.log_with_meta(&self.drawing.scene(&seen), time);
        }
        self.server.broadcast_time(sim_ns(seen.tick, dt));
    }

    /// Each robot's errors at the tick of `seen`, kept for viewers to come.
    fn publish_errors(&mut self, seen: &Seen) {
        let time = at(sim_ns(seen.tick, self.drawing.dt));
        for e in self.drawing.errors(seen) {
            let topic = RobotErrors::topic(&e.robot);
            let ctx = &self.ctx;
            let channel = self
                .errors
                .entry(e.robot.clone())
                .or_insert_with(|| ctx.channel_builder(topic).build());
            channel.log_with_meta(&e, time);
            self.history.keep(&e);
        }
    }

    /// The errors and log lines so far, to the viewer of `sink` that subscribed to `topic`.
    fn send_history(&self, sink: SinkId, topic: &str) {
        let dt = self.drawing.dt;
        if topic == LOG {
            for line in &self.history.logs {
                let ns = line.timestamp.map_or(0, |t| t.total_nanos());
                self.log.log_with_meta_to_sink(line, at(ns), Some(sink));
            }
        }
        let robot = topic.strip_prefix("/errors/").unwrap_or_default();
        if let (Some(kept), Some(channel)) =
            (self.history.errors.get(robot), self.errors.get(robot))
        {
            for e in kept {
                channel.log_with_meta_to_sink(e, at(sim_ns(e.tick, dt)), Some(sink));
            }
        }
    }

    /// The stalls the clock wrote to `path` since the last read, as notes (every
    /// [`STALLS_EVERY`], and at the end).
    fn new_stalls(&mut self, path: &std::path::Path, over: bool) -> Vec<Note> {
        let (read, when) = self.stalls_read;
        if !over && when.is_some_and(|t| t.elapsed() < STALLS_EVERY) {
            return Vec::new();
        }
        let text = std::fs::read(path).unwrap_or_default();
        let start = (read as usize).min(text.len());
        // whole lines only: one being written is read next time
        let end = text[start..]
            .iter()
            .rposition(|b| *b == b'\n')
            .map_or(start, |i| start + i + 1);
        self.stalls_read = (end as u64, Some(Instant::now()));
        Stall::parse_lines(&String::from_utf8_lossy(&text[start..end]))
            .into_iter()
            .map(|s| Note::of_stall(&s))
            .collect()
    }
}

fn at(ns: u64) -> PartialMetadata {
    PartialMetadata::with_log_time(ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_address_is_host_and_port() {
        assert_eq!(
            parse_address("127.0.0.1:8765").unwrap(),
            ("127.0.0.1".into(), 8765)
        );
        assert_eq!(parse_address("[::1]:0").unwrap(), ("[::1]".into(), 0));
        for bad in [
            "8765",
            ":8765",
            "localhost:",
            "localhost:99999",
            "h:x",
            "::1",
            "fe80::1:0",
        ] {
            let e = parse_address(bad).unwrap_err().to_string();
            assert!(e.contains("HOST:PORT"), "{bad}: {e}");
        }
    }

    /// Two ticks handed before the publisher looks: the first is kept for its errors (a
    /// real-time run publishes every tick's), the second is the latest; a tick already
    /// published is not kept again, and at most [`MAX_BETWEEN`] are.
    #[test]
    fn ticks_handed_at_once_are_each_kept_until_the_publisher_looks() {
        let seen = |tick| Seen {
            tick,
            robots: Vec::new(),
        };
        let ticks =
            |v: &std::collections::VecDeque<Seen>| v.iter().map(|s| s.tick).collect::<Vec<_>>();
        let mut st = State::default();
        st.hand(seen(0));
        st.hand(seen(1));
        assert_eq!(ticks(&st.between), [0]);
        assert_eq!(st.latest.as_ref().map(|s| s.tick), Some(1));
        // the publisher looks: it takes them, and tick 1 is published
        st.between.clear();
        st.fresh = false;
        st.hand(seen(2));
        assert!(st.between.is_empty(), "{:?}", ticks(&st.between));
        for k in 3..3 + MAX_BETWEEN as u64 + 5 {
            st.hand(seen(k));
        }
        assert_eq!(st.between.len(), MAX_BETWEEN);
        assert_eq!(
            st.between.back().map(|s| s.tick),
            Some(MAX_BETWEEN as u64 + 6)
        );
    }

    #[test]
    fn an_address_in_use_is_refused_naming_it() {
        let (s, _) = crate::commands::run::load("circle", None).unwrap();
        let first = LiveView::start("127.0.0.1:0", &s).unwrap();
        let taken = first.url.trim_start_matches("ws://").to_string();
        let e = LiveView::start(&taken, &s)
            .err()
            .expect("refused")
            .to_string();
        assert!(e.contains(&taken) && e.contains("cannot listen"), "{e}");
        first.finish();
    }
}
