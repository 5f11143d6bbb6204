//! The bridge: a Zenoh peer of the ROS 2 router (`rmw_zenohd`) that publishes what the
//! recorder sees, on a thread of its own. The recorder's sink only copies the tick's robots
//! and wakes the bridge; the bridge publishes at the pace of [`crate::view::pace`] (every tick
//! of a real-time run, the latest in a fast one), each sample a put that drops rather than
//! waits, so it never slows or changes the run. No router, or one that goes: a warning, and
//! the run goes on; the session keeps trying and publishes again once one answers.

use super::cdr::{self, PlanarPose, Time};
use super::wire::{self, Node, Topic};
use crate::view::draw::{sim_ns, WORLD};
use crate::view::mailbox::Mailbox;
use crate::view::pace::Pace;
use crate::view::seen::Seen;
use anyhow::{anyhow, Context as _, Result};
use formation_runtime::zenoh_link;
use formation_tasks::record::{Frame, FrameSink};
use formation_tasks::scenario::Scenario;
use ipc_types::{RobotId, RobotState};
use std::sync::mpsc::Receiver;
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Where `--ros2` connects when given no endpoint: where ROS 2's `rmw_zenohd` listens.
pub const DEFAULT_ENDPOINT: &str = "tcp/localhost:7447";
/// The ROS node the run's topics belong to.
pub const NODE: &str = "formation";
/// How often the bridge looks whether its router is there.
const LOOK_EVERY: Duration = Duration::from_millis(500);
/// How long a first connection may take before the bridge says there is no router.
const FIRST_CONNECTION: Duration = Duration::from_secs(2);

/// What `--ros2` and `--ros2-domain` ask for.
#[derive(Debug, Clone)]
pub struct Settings {
    pub endpoint: String,
    pub domain: u32,
}

impl Settings {
    /// `--ros2 ENDPOINT`: `tcp/HOST:PORT` (or a Unix socket, `unixsock-stream/PATH`), refused
    /// with the form to write otherwise.
    pub fn new(endpoint: &str, domain: u32) -> Result<Self> {
        if endpoint.starts_with("tls/") {
            anyhow::bail!(
                "--ros2 {endpoint}: TLS to ROS 2's router is not supported; give its tcp/ or \
                 unixsock-stream/ endpoint"
            );
        }
        zenoh_link::check_endpoint(endpoint).map_err(|e| {
            // `--ros2 circle`: the scenario taken for the endpoint
            let hint = if !endpoint.contains('/') || endpoint.ends_with(".toml") {
                format!(" (if {endpoint} is the scenario, write it before --ros2)")
            } else {
                String::new()
            };
            anyhow!(
                "--ros2 {endpoint}: {e}; ROS 2's router (`rmw_zenohd`) listens on \
                 {DEFAULT_ENDPOINT}{hint}"
            )
        })?;
        Ok(Self {
            endpoint: endpoint.to_string(),
            domain,
        })
    }
}

/// The topic of robot `name`'s pose.
pub fn pose_topic(name: &str) -> String {
    format!("/formation/{name}/pose")
}

/// Ticks kept for the bridge, at most: a burst of ticks (the recorder catching up) is published
/// whole in a real-time run; beyond, the oldest go.
const PENDING: usize = 64;

#[derive(Default)]
struct State {
    /// Ticks handed over and not published yet, oldest first.
    pending: std::collections::VecDeque<Seen>,
    /// Ticks handed over.
    handed: u64,
    over: bool,
}

type Shared = Mailbox<State>;

/// What the recorder hands the bridge its frames through.
#[derive(Clone)]
pub struct Feed(Arc<Shared>);

impl std::fmt::Debug for Feed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ros2::Feed")
    }
}

impl Feed {
    pub fn sink(&self) -> Box<dyn FrameSink> {
        Box::new(FeedSink(Arc::clone(&self.0)))
    }
}

struct FeedSink(Arc<Shared>);

impl FrameSink for FeedSink {
    fn frame(&mut self, frame: &Frame<'_>) -> std::io::Result<()> {
        let seen = Seen::of(frame);
        let mut st = self.0.lock();
        if st.pending.len() == PENDING {
            st.pending.pop_front();
        }
        st.pending.push_back(seen);
        st.handed += 1;
        drop(st);
        self.0.wake();
        Ok(())
    }

    fn wants_acks(&self) -> bool {
        false
    }

    fn finish(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// One topic's publisher: its key, GID and the next sequence number.
struct Outlet {
    publisher: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    sequence: i64,
    _token: zenoh::liveliness::LivelinessToken,
}

impl Outlet {
    fn put(&mut self, payload: Vec<u8>) {
        let sent_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX));
        let attachment = wire::attachment(self.sequence, sent_ns, &self.gid);
        self.sequence += 1;
        // a put that cannot go is dropped (congestion control DROP): nothing waits
        if let Err(e) = self.publisher.put(payload).attachment(attachment).wait() {
            tracing::debug!("ros2: a sample was not sent: {}", zenoh_link::plain(e));
        }
    }
}

/// The session, the node's token and a publisher per topic.
struct Outlets {
    session: zenoh::Session,
    _node: zenoh::liveliness::LivelinessToken,
    /// Each robot's pose, with its name, in the rows of trajectory.csv.
    poses: Vec<(RobotId, String, Outlet)>,
    tf: Outlet,
    clock: Outlet,
    dt: f64,
}

impl Outlets {
    fn open(settings: &Settings, s: &Scenario) -> Result<Self> {
        let session = zenoh_link::peer_of(&settings.endpoint)
            .map_err(|e| anyhow!("--ros2 {}: {e}", settings.endpoint))?;
        let node = Node {
            domain: settings.domain,
            zid: session.zid().to_string(),
            id: 0,
            namespace: "/".into(),
            name: NODE.into(),
        };
        let mut next_id = 1;
        let mut outlet = |topic: Topic| -> Result<Outlet> {
            let token = node.publisher_token(next_id, &topic);
            next_id += 1;
            let failed = |what: &str, e: zenoh::Error| {
                anyhow!("ros2: {what} {}: {}", topic.name, zenoh_link::plain(e))
            };
            let publisher = session
                .declare_publisher(topic.data_key(settings.domain))
                .wait()
                .map_err(|e| failed("publishing", e))?;
            let live = session
                .liveliness()
                .declare_token(token.clone())
                .wait()
                .map_err(|e| failed("announcing", e))?;
            Ok(Outlet {
                publisher,
                gid: wire::gid(&token),
                sequence: 1,
                _token: live,
            })
        };
        let mut poses = Vec::new();
        // RL, RV1 … RVn, RF1 … RFn: the roster's order of processes, as trajectory.csv's rows
        for robot in formation_tasks::Roster::new(s.followers.len())
            .processes()
            .into_iter()
            .filter_map(|r| r.robot())
        {
            let name = robot.name();
            if !wire::legal_token(&name) {
                return Err(anyhow!(
                    "--ros2: robot {name} has a name ROS cannot carry in a topic name"
                ));
            }
            let out = outlet(Topic {
                name: pose_topic(&name),
                kind: wire::POSE_STAMPED,
                qos: wire::DEFAULT_QOS,
            })?;
            poses.push((robot, name, out));
        }
        let tf = outlet(Topic {
            name: "/tf".into(),
            kind: wire::TF_MESSAGE,
            qos: wire::TF_QOS,
        })?;
        let clock = outlet(Topic {
            name: "/clock".into(),
            kind: wire::CLOCK,
            qos: wire::CLOCK_QOS,
        })?;
        let node_token = session
            .liveliness()
            .declare_token(node.token())
            .wait()
            .map_err(|e| anyhow!("ros2: announcing the node: {}", zenoh_link::plain(e)))?;
        Ok(Self {
            session,
            _node: node_token,
            poses,
            tf,
            clock,
            dt: s.dt,
        })
    }

    /// Tick `seen`: each robot's pose, their frames, the clock, all stamped t = tick·dt.
    fn publish(&mut self, seen: &Seen) {
        let t = Time::of_ns(sim_ns(seen.tick, self.dt));
        let pose = |s: &RobotState| PlanarPose {
            x: s.x,
            y: s.y,
            theta: s.theta,
        };
        let mut frames = Vec::with_capacity(seen.robots.len());
        for (i, r) in seen.robots.iter().enumerate() {
            let id = r.state.robot;
            // the same order, unless a robot is missing from the tick
            let at = match self.poses.get(i) {
                Some((robot, ..)) if *robot == id => Some(i),
                _ => self.poses.iter().position(|(robot, ..)| *robot == id),
            };
            if let Some(at) = at {
                self.poses[at]
                    .2
                    .put(cdr::pose_stamped(t, WORLD, &pose(&r.state)));
                frames.push((at, pose(&r.state)));
            }
        }
        let names = &self.poses;
        let frames = frames.iter().map(|(i, p)| (names[*i].1.as_str(), *p));
        self.tf.put(cdr::tf_message(t, WORLD, frames));
        self.clock.put(cdr::clock(t));
    }

    fn connected(&self) -> bool {
        self.session.info().routers_zid().wait().next().is_some()
    }
}

/// What the bridge knows of its router, and has said about it.
enum Link {
    /// Not connected yet (since the bridge started), or again; whether that was said.
    Waiting {
        warned: bool,
    },
    Connected,
}

impl Link {
    fn look(&mut self, connected: bool, started: Instant, endpoint: &str) {
        match (&*self, connected) {
            (Link::Waiting { warned }, true) => {
                if *warned {
                    tracing::warn!("ros2: connected to the router at {endpoint}: publishing again");
                }
                *self = Link::Connected;
            }
            (Link::Waiting { warned: false }, false) if started.elapsed() >= FIRST_CONNECTION => {
                tracing::warn!(
                    "ros2: no Zenoh router answers at {endpoint} (is ROS 2's `ros2 run \
                     rmw_zenoh_cpp rmw_zenohd` running there?): the run goes on, and reaches \
                     ROS 2 once a router does"
                );
                *self = Link::Waiting { warned: true };
            }
            (Link::Connected, false) => {
                tracing::warn!(
                    "ros2: lost the router at {endpoint}: the run goes on, and publishes again \
                     once it is back"
                );
                *self = Link::Waiting { warned: true };
            }
            _ => {}
        }
    }

    /// At the run's end: a short run may end before the bridge said it never reached a router.
    fn at_end(&self, endpoint: &str) {
        if matches!(self, Link::Waiting { warned: false }) {
            tracing::warn!(
                "ros2: no Zenoh router answered at {endpoint} during the run: nothing of it \
                 reached ROS 2"
            );
        }
    }
}

/// How many ticks a bridge published, of those it was handed.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Published {
    /// Published while a router was connected.
    pub published: u64,
    /// Published while none was (they reached nobody).
    pub unrouted: u64,
    pub handed: u64,
}

/// Until the run is over: waits for ticks and publishes them at the live pace (every one while
/// ticks come slower than [`crate::view::pace::MIN_PERIOD`], else the latest), and looks after
/// its router.
fn publish_loop(out: &mut Outlets, shared: &Shared, endpoint: &str) -> Published {
    let mut pace = Pace::default();
    let started = Instant::now();
    let mut link = Link::Waiting { warned: false };
    let mut count = Published::default();
    loop {
        let (pending, over, handed) = {
            let mut st = shared.wait(|st| st.pending.is_empty() && !st.over, LOOK_EVERY);
            (std::mem::take(&mut st.pending), st.over, st.handed)
        };
        let connected = out.connected();
        link.look(connected, started, endpoint);
        let tick = pending.back().map(|s| s.tick);
        // a fast run: the latest only
        let skip = match pace.fast() {
            true => pending.len().saturating_sub(1),
            false => 0,
        };
        for seen in pending.iter().skip(skip) {
            out.publish(seen);
            match connected {
                true => count.published += 1,
                false => count.unrouted += 1,
            }
        }
        if over {
            link.at_end(endpoint);
            count.handed = handed;
            return count;
        }
        pace.wait_after(tick);
    }
}

/// How long the end of a run waits for the bridge to leave the ROS graph, at most: a session
/// still trying a listener that never answers would hold it until that try gives up.
const CLOSE_GRACE: Duration = Duration::from_secs(1);

/// A run's bridge to ROS 2, until [`Bridge::finish`] (or drop).
pub struct Bridge {
    feed: Feed,
    /// What the bridge's thread published, once it is done, and then that it left the graph.
    done: Option<(Receiver<Published>, Receiver<()>)>,
}

impl Bridge {
    /// Joins the ROS 2 graph through the router at `settings.endpoint` (whether or not it is
    /// there yet) as node [`NODE`], announcing every topic a run of `s` publishes.
    pub fn start(settings: &Settings, s: &Scenario) -> Result<Self> {
        let mut outlets = Outlets::open(settings, s)?;
        let shared = Arc::new(Shared::new(State::default()));
        let (report, count) = std::sync::mpsc::channel();
        let (left, gone) = std::sync::mpsc::channel();
        {
            let shared = Arc::clone(&shared);
            let endpoint = settings.endpoint.clone();
            // not joined: closing the session may wait on a try to connect
            std::thread::Builder::new()
                .name("ros2".into())
                .spawn(move || {
                    let _ = report.send(publish_loop(&mut outlets, &shared, &endpoint));
                    drop(outlets);
                    let _ = left.send(());
                })
                .context("starting the ROS 2 bridge")?;
        }
        Ok(Self {
            feed: Feed(shared),
            done: Some((count, gone)),
        })
    }

    pub fn feed(&self) -> Feed {
        self.feed.clone()
    }

    /// Publishes the last tick, leaves the ROS graph and says how many ticks went out.
    pub fn finish(mut self) -> Published {
        self.close()
    }

    /// The count, once the bridge has published the last tick; then waits [`CLOSE_GRACE`] at
    /// most for it to leave the ROS graph (beyond, its thread is left to end with the process).
    fn close(&mut self) -> Published {
        self.feed.0.lock().over = true;
        self.feed.0.wake();
        let Some((count, gone)) = self.done.take() else {
            return Published::default();
        };
        let count = count.recv().unwrap_or_default();
        let _ = gone.recv_timeout(CLOSE_GRACE);
        count
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        self.close();
    }
}
