//! The tick graph: who publishes what, who consumes it and at which tick, for a run with N
//! followers. It is the one description of the tick protocol (`docs/design.md`): the services a run
//! makes and their sizes, which events wake whom, what each participant waits for, what the
//! recorder subscribes to, who holds a stalled tick, what a restarted participant is handed
//! again, and the order the in-process runner steps in are all read from it. A protocol change
//! is an edit of [`Graph::new`].

use crate::roster::{Role, Roster};
use ipc_types::{names, Payload, RobotId};

/// Which tick of its consumer a message belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lag {
    /// The message of tick k is an input of the consumer's tick k.
    Same,
    /// The message of tick k − 1 is an input of tick k (the world integrates with the commands
    /// of the tick before).
    Previous,
}

impl Lag {
    /// The tick whose message is the input of tick `k`, if there is one.
    pub fn source_tick(self, k: u64) -> Option<u64> {
        match self {
            Lag::Same => Some(k),
            Lag::Previous => k.checked_sub(1),
        }
    }
}

/// How a consumer takes a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Take {
    /// It waits for the message of its tick before it goes on.
    Wait,
    /// It reads whatever arrives and waits for none of it (the recorder's acks and snapshots).
    Drain,
}

/// One consumer of a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Consumer {
    pub role: Role,
    pub lag: Lag,
    pub take: Take,
    /// Whether the publisher wakes it after each send. The recorder, which trails the run, is
    /// woken by nobody: it looks at its inputs on its own.
    pub wake: bool,
}

impl Consumer {
    fn waits(role: Role) -> Self {
        Self {
            role,
            lag: Lag::Same,
            take: Take::Wait,
            wake: true,
        }
    }
    /// Waits for the message of the tick before, and is not woken by it: that message is
    /// published before its publisher acks that tick, so before the clock starts this one,
    /// and the consumer also waits for a message of this tick (the clock's or the world's),
    /// which wakes it once both are there. Over Zenoh every arrival wakes its consumer anyway.
    fn waits_previous(role: Role) -> Self {
        Self {
            lag: Lag::Previous,
            wake: false,
            ..Self::waits(role)
        }
    }
}

/// Which service a stream is, and so its name.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum StreamKind {
    Tick,
    State(RobotId),
    Virtual(RobotId),
    /// A virtual robot's state at t_{k+1}, published at tick k.
    Next(RobotId),
    Scan(RobotId),
    Command(RobotId),
    Ack,
    Snapshot(Role),
    /// A service outside the tick protocol (the benchmark's ping-pong).
    Named(&'static str),
}

/// One service of the run: what it carries, who publishes it and who consumes it.
#[derive(Debug, Clone)]
pub struct Stream {
    pub kind: StreamKind,
    pub payload: Payload,
    pub publishers: Vec<Role>,
    pub consumers: Vec<Consumer>,
}

impl Stream {
    /// The iceoryx2 service name in run `run` (`docs/ipc.md`).
    pub fn service(&self, run: &str) -> String {
        match &self.kind {
            StreamKind::Tick => names::tick(run),
            StreamKind::State(r) => names::state(run, &r.name()),
            StreamKind::Virtual(r) => names::virtual_state(run, &r.name()),
            StreamKind::Next(r) => names::next_state(run, &r.name()),
            StreamKind::Scan(r) => names::scan(run, &r.name()),
            StreamKind::Command(r) => names::command(run, &r.name()),
            StreamKind::Ack => names::ack(run),
            StreamKind::Snapshot(p) => names::snapshot(run, &p.name()),
            StreamKind::Named(n) => format!("formation/{run}/{n}"),
        }
    }

    /// The service name without the run: `tick`, `state/RL`, …
    pub fn short_name(&self) -> String {
        let full = self.service("");
        full.trim_start_matches("formation//").to_string()
    }

    /// A stream outside the tick graph, `formation/<run>/<name>`, carrying `payload` from
    /// `publisher` to `consumer`, which is woken.
    pub fn named(name: &'static str, payload: Payload, publisher: Role, consumer: Role) -> Self {
        Stream {
            kind: StreamKind::Named(name),
            payload,
            publishers: vec![publisher],
            consumers: vec![Consumer::waits(consumer)],
        }
    }

    /// The robot the stream is about, if any.
    pub fn robot(&self) -> Option<RobotId> {
        match &self.kind {
            StreamKind::State(r)
            | StreamKind::Virtual(r)
            | StreamKind::Next(r)
            | StreamKind::Scan(r)
            | StreamKind::Command(r) => Some(*r),
            _ => None,
        }
    }

    /// The consumers whoever publishes on it wakes after each send.
    pub fn woken(&self) -> impl Iterator<Item = Role> + '_ {
        self.consumers.iter().filter(|c| c.wake).map(|c| c.role)
    }

    /// The stream as a publisher outside the tick's order has it (the orchestrator handing a
    /// restarted participant its inputs again, or standing in for one that is gone): its
    /// message may be the last a participant waits for, so it wakes every participant that
    /// waits for it, those of the tick before too (the recorder still looks on its own).
    pub fn out_of_order(&self) -> Stream {
        let mut s = self.clone();
        for c in &mut s.consumers {
            c.wake |= c.take == Take::Wait && c.role != Role::Recorder;
        }
        s
    }

    /// How `role` consumes it, if it does.
    pub fn consumer(&self, role: Role) -> Option<&Consumer> {
        self.consumers.iter().find(|c| c.role == role)
    }
}

/// How many ticks the recorder may fall behind: the clock starts tick k once every participant
/// has acked k − 1 and the recorder k − 1 − `RECORDER_WINDOW`, so recording costs a run its
/// pace only when the recorder is that far behind. Subscriber buffers hold as many more
/// messages.
pub const RECORDER_WINDOW: u64 = 128;
/// The recorder acks every this many ticks (k with k + 1 a multiple of it), and the last tick
/// and each tick before a kill or stop: the clock needs its ack only of a tick the window
/// back (or of the tick before a fault), and each ack it sends costs it a publish and the
/// others a receive. Its window is in effect `RECORDER_WINDOW` − `RECORDER_ACK_EVERY` + 1.
pub const RECORDER_ACK_EVERY: u64 = 8;

/// Index of a stream in [`Graph::streams`].
pub type StreamId = usize;

/// Which stream a message goes on, by its payload and robot: a table, not a search.
#[derive(Debug, Clone)]
pub struct Router {
    followers: usize,
    table: Vec<Option<StreamId>>,
}

/// Payload kinds (`Snapshot` is the last).
const PAYLOADS: usize = Payload::Snapshot as usize + 1;

impl Router {
    /// 0 for no robot, then RL, RV1 … RVn, RF1 … RFn.
    #[inline]
    fn robot_slot(&self, robot: Option<RobotId>) -> Option<usize> {
        let n = self.followers;
        match robot {
            None => Some(0),
            Some(r) => {
                let i = r.index as usize;
                match r.role {
                    RobotId::LEADER => Some(1),
                    RobotId::VIRTUAL if (1..=n).contains(&i) => Some(1 + i),
                    RobotId::FOLLOWER if (1..=n).contains(&i) => Some(1 + n + i),
                    _ => None,
                }
            }
        }
    }

    #[inline]
    fn index(&self, payload: Payload, robot: Option<RobotId>) -> Option<usize> {
        Some(payload as usize * (2 + 2 * self.followers) + self.robot_slot(robot)?)
    }

    /// The stream of `payload` about `robot`, if the run has it.
    #[inline]
    pub fn stream(&self, payload: Payload, robot: Option<RobotId>) -> Option<StreamId> {
        self.table
            .get(self.index(payload, robot)?)
            .copied()
            .flatten()
    }
}

/// How the recorder takes a stream it records: it waits for the message of its tick, or it
/// reads whatever comes (acks, snapshots). Nobody wakes it: it trails the run by up to its
/// window and looks on its own.
const RECORDED: Option<Take> = Some(Take::Wait);
const DRAINED: Option<Take> = Some(Take::Drain);

/// The streams of a graph as it is made, one step of the tick after the other.
struct Builder {
    recorder: bool,
    streams: Vec<Stream>,
}

impl Builder {
    fn add(
        &mut self,
        kind: StreamKind,
        payload: Payload,
        publishers: Vec<Role>,
        mut consumers: Vec<Consumer>,
        record: Option<Take>,
    ) {
        if let (true, Some(take)) = (self.recorder, record) {
            consumers.push(Consumer {
                role: Role::Recorder,
                lag: Lag::Same,
                take,
                wake: false,
            });
        }
        self.streams.push(Stream {
            kind,
            payload,
            publishers,
            consumers,
        });
    }

    /// Steps 1 and 2 of a tick: the clock starts tick k; the world publishes every physical
    /// robot's state at t_k and each follower's scan.
    fn tick_and_world(&mut self, n: u32) {
        self.add(
            StreamKind::Tick,
            Payload::Tick,
            vec![Role::Clock],
            vec![Consumer::waits(Role::World)],
            RECORDED,
        );
        let mut leader_readers = vec![Consumer::waits(Role::Leader)];
        leader_readers.extend((1..=n).map(|i| Consumer::waits(Role::Virtual(i))));
        self.add(
            StreamKind::State(RobotId::leader()),
            Payload::RobotState,
            vec![Role::World],
            leader_readers,
            RECORDED,
        );
        for i in 1..=n {
            let rf = RobotId::follower(i);
            for (kind, payload) in [
                (StreamKind::State(rf), Payload::RobotState),
                (StreamKind::Scan(rf), Payload::Scan),
            ] {
                self.add(
                    kind,
                    payload,
                    vec![Role::World],
                    vec![Consumer::waits(Role::Follower(i))],
                    RECORDED,
                );
            }
        }
    }

    /// Step 3: each virtual robot publishes, for its follower's next tick, its state at
    /// t_{k+1} (which it knows once it has stepped tick k: the follower waits only for the
    /// world), then its state, control and diagnostics at t_k for the record.
    fn virtual_robots(&mut self, n: u32) {
        for i in 1..=n {
            let rv = RobotId::virtual_robot(i);
            self.add(
                StreamKind::Next(rv),
                Payload::RobotState,
                vec![Role::Virtual(i)],
                vec![Consumer::waits_previous(Role::Follower(i))],
                RECORDED,
            );
            self.add(
                StreamKind::Virtual(rv),
                Payload::VirtualState,
                vec![Role::Virtual(i)],
                vec![],
                RECORDED,
            );
        }
    }

    /// Step 4: the leader and each follower command their wheels; the world applies the
    /// commands of tick k over [t_k, t_k+1], so it takes them at tick k + 1.
    fn commands(&mut self, n: u32) {
        let leader = std::iter::once((RobotId::leader(), Role::Leader));
        let followers = (1..=n).map(|i| (RobotId::follower(i), Role::Follower(i)));
        for (robot, role) in leader.chain(followers) {
            self.add(
                StreamKind::Command(robot),
                Payload::Command,
                vec![role],
                vec![Consumer::waits_previous(Role::World)],
                RECORDED,
            );
        }
    }

    /// Step 5: everyone acks k, and the clock starts k + 1 once all acks are in; every process
    /// publishes its resumable state after each tick, for a restart.
    fn acks_and_snapshots(&mut self, roster: &Roster) {
        self.add(
            StreamKind::Ack,
            Payload::Ack,
            roster.ackers(),
            vec![Consumer::waits(Role::Clock)],
            DRAINED,
        );
        for p in roster.processes() {
            self.add(
                StreamKind::Snapshot(p),
                Payload::Snapshot,
                vec![p],
                vec![],
                DRAINED,
            );
        }
    }
}

/// The tick graph of one run.
#[derive(Debug, Clone)]
pub struct Graph {
    pub roster: Roster,
    pub streams: Vec<Stream>,
}

impl Graph {
    /// The graph of a run with `roster`'s participants (`docs/design.md`, "The lockstep
    /// tick"): each step of a tick adds its streams.
    pub fn new(roster: Roster) -> Self {
        let mut b = Builder {
            recorder: roster.recorder,
            streams: Vec::new(),
        };
        b.tick_and_world(roster.followers);
        b.virtual_robots(roster.followers);
        b.commands(roster.followers);
        b.acks_and_snapshots(&roster);
        Graph {
            roster,
            streams: b.streams,
        }
    }

    pub fn stream(&self, id: StreamId) -> &Stream {
        &self.streams[id]
    }

    /// Every participant: the clock, the world, RL, RV1 … RVn, RF1 … RFn, the recorder.
    pub fn roles(&self) -> Vec<Role> {
        let mut v = self.roster.processes();
        if self.roster.recorder {
            v.push(Role::Recorder);
        }
        v
    }

    /// Everyone that acks each tick, in ack-index order.
    pub fn ackers(&self) -> &[Role] {
        self.streams
            .iter()
            .find(|s| s.kind == StreamKind::Ack)
            .map_or(&[], |s| s.publishers.as_slice())
    }

    /// How many ticks behind the others `role` may ack: the recorder's window, 0 for the rest.
    pub fn ack_window(&self, role: Role) -> u64 {
        match role {
            Role::Recorder => RECORDER_WINDOW,
            _ => 0,
        }
    }

    /// Position of `role` in [`Graph::ackers`].
    pub fn ack_index(&self, role: Role) -> Option<u32> {
        self.ackers()
            .iter()
            .position(|r| *r == role)
            .map(|i| i as u32)
    }

    /// The streams `role` consumes, with how it takes each.
    pub fn inputs(&self, role: Role) -> Vec<(StreamId, Consumer)> {
        self.streams
            .iter()
            .enumerate()
            .filter_map(|(id, s)| s.consumer(role).map(|c| (id, *c)))
            .collect()
    }

    /// The streams `role` publishes on.
    pub fn outputs(&self, role: Role) -> Vec<StreamId> {
        self.streams
            .iter()
            .enumerate()
            .filter(|(_, s)| s.publishers.contains(&role))
            .map(|(id, _)| id)
            .collect()
    }

    /// Where each message goes, as a table (what the runners route by).
    pub fn router(&self) -> Router {
        let followers = self.roster.followers as usize;
        let mut r = Router {
            followers,
            table: vec![None; PAYLOADS * (2 + 2 * followers)],
        };
        for (id, st) in self.streams.iter().enumerate() {
            if let (StreamKind::Snapshot(_), _) | (_, Payload::Snapshot) = (&st.kind, st.payload) {
                continue;
            }
            if let Some(i) = r.index(st.payload, st.robot()) {
                r.table[i] = Some(id);
            }
        }
        r
    }

    /// The stream of `payload` about `robot`.
    pub fn find(&self, payload: Payload, robot: Option<RobotId>) -> Option<StreamId> {
        self.streams
            .iter()
            .position(|s| s.payload == payload && s.robot() == robot)
    }

    /// Hops from Tick{k} to the point where `role` can step tick k: 0 for the clock, one more
    /// than the deepest publisher of what it waits for within the same tick.
    pub fn depth(&self, role: Role) -> u32 {
        if role == Role::Clock {
            return 0;
        }
        self.inputs(role)
            .iter()
            .filter(|(_, c)| c.take == Take::Wait && c.lag == Lag::Same)
            .flat_map(|(id, _)| self.streams[*id].publishers.iter())
            .filter(|p| **p != role)
            .map(|p| self.depth(*p) + 1)
            .max()
            .unwrap_or(1)
    }

    /// The order in which a tick's participants can step one after the other (what the
    /// in-process runner does): a publisher before whoever takes its message in the same tick,
    /// a consumer of the tick before's message before its publisher steps again; among those
    /// free to go, by depth, then in roster order.
    pub fn step_order(&self) -> Vec<Role> {
        let roles: Vec<Role> = self
            .roster
            .processes()
            .into_iter()
            .filter(|r| *r != Role::Clock)
            .collect();
        // (before, after) pairs
        let mut edges = Vec::new();
        for s in &self.streams {
            for c in s.consumers.iter().filter(|c| c.take == Take::Wait) {
                for p in s.publishers.iter().filter(|p| **p != c.role) {
                    edges.push(match c.lag {
                        Lag::Same => (*p, c.role),
                        Lag::Previous => (c.role, *p),
                    });
                }
            }
        }
        let mut left = roles.clone();
        let mut order = Vec::with_capacity(roles.len());
        while !left.is_empty() {
            let free = |r: &Role| {
                !edges
                    .iter()
                    .any(|(before, after)| after == r && left.contains(before))
            };
            let next = left
                .iter()
                .enumerate()
                .filter(|(_, r)| free(r))
                .min_by_key(|(i, r)| (self.depth(**r), *i))
                .map(|(i, _)| i)
                // a cycle (no graph of ours has one): the rest in roster order
                .unwrap_or(0);
            order.push(left.remove(next));
        }
        order
    }

    /// The critical path of a tick: the longest chain of messages that must pass one after the
    /// other from Tick{k} to the last Ack{k} the clock waits for before Tick{k+1} (the
    /// recorder's is of an older tick), as (from, stream, to) hops.
    pub fn critical_path(&self) -> Vec<(Role, StreamId, Role)> {
        let Some(&deepest) = self
            .ackers()
            .iter()
            .filter(|r| self.ack_window(**r) == 0)
            .max_by_key(|r| self.depth(**r))
        else {
            return Vec::new();
        };
        let mut hops = Vec::new();
        let mut at = deepest;
        while at != Role::Clock {
            let d = self.depth(at);
            let step = self
                .inputs(at)
                .into_iter()
                .filter(|(_, c)| c.take == Take::Wait && c.lag == Lag::Same)
                .find_map(|(id, _)| {
                    self.streams[id]
                        .publishers
                        .iter()
                        .find(|p| self.depth(**p) + 1 == d)
                        .map(|p| (*p, id))
                });
            let Some((from, id)) = step else { break };
            hops.push((from, id, at));
            at = from;
        }
        hops.reverse();
        if let Some(ack) = self.find(Payload::Ack, None) {
            hops.push((deepest, ack, Role::Clock));
        }
        hops
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph(n: u32, recorder: bool) -> Graph {
        let mut r = Roster::new(n as usize);
        r.recorder = recorder;
        Graph::new(r)
    }

    #[test]
    fn every_service_has_one_stream_and_a_publisher() {
        let g = graph(3, true);
        let mut names: Vec<String> = g.streams.iter().map(|s| s.service("r")).collect();
        let n = names.len();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), n, "a service twice");
        // tick, 4 states, 3 scans, 3 next states, 3 virtual states, 4 commands, ack, 9 snapshots
        assert_eq!(n, 1 + 4 + 3 + 3 + 3 + 4 + 1 + 9);
        assert!(g.streams.iter().all(|s| !s.publishers.is_empty()));
    }

    #[test]
    fn a_follower_waits_for_its_state_and_scan_and_takes_its_virtual_robot_from_before() {
        let g = graph(2, true);
        let ins: Vec<String> = g
            .inputs(Role::Follower(2))
            .iter()
            .map(|(id, _)| g.stream(*id).short_name())
            .collect();
        assert_eq!(ins, ["state/RF2", "scan/RF2", "next/RV2"]);
        let lags: Vec<Lag> = g
            .inputs(Role::Follower(2))
            .iter()
            .map(|(_, c)| c.lag)
            .collect();
        assert_eq!(lags, [Lag::Same, Lag::Same, Lag::Previous]);
        // what the virtual robot reports of tick k is for the record only
        let virt = g.find(Payload::VirtualState, Some(RobotId::virtual_robot(2)));
        let readers: Vec<Role> = virt.map_or(vec![], |id| {
            g.stream(id).consumers.iter().map(|c| c.role).collect()
        });
        assert_eq!(readers, [Role::Recorder]);
        let world: Vec<(String, Lag)> = g
            .inputs(Role::World)
            .iter()
            .map(|(id, c)| (g.stream(*id).short_name(), c.lag))
            .collect();
        assert_eq!(world[0], ("tick".into(), Lag::Same));
        assert!(world[1..]
            .iter()
            .all(|(n, l)| n.starts_with("command/") && *l == Lag::Previous));
    }

    #[test]
    fn depths_and_the_critical_path_follow_the_data() {
        let g = graph(2, true);
        assert_eq!(g.depth(Role::World), 1);
        assert_eq!(g.depth(Role::Leader), 2);
        assert_eq!(g.depth(Role::Virtual(1)), 2);
        assert_eq!(g.depth(Role::Follower(1)), 2);
        assert_eq!(g.depth(Role::Recorder), 3);
        let path: Vec<String> = g
            .critical_path()
            .iter()
            .map(|(from, id, to)| {
                format!(
                    "{}-{}->{}",
                    from.name(),
                    g.stream(*id).short_name(),
                    to.name()
                )
            })
            .collect();
        assert_eq!(
            path,
            [
                "clock-tick->world",
                "world-state/RF2->RF2",
                "RF2-ack->clock"
            ]
        );
        // the recorder acks an older tick: it is off the path
        assert_eq!(g.ack_window(Role::Recorder), RECORDER_WINDOW);
        let bare = graph(2, false);
        assert_eq!(bare.critical_path(), g.critical_path());
        // a follower takes its virtual robot's message of the tick before: it steps first
        assert_eq!(
            bare.step_order(),
            [
                Role::World,
                Role::Leader,
                Role::Follower(1),
                Role::Virtual(1),
                Role::Follower(2),
                Role::Virtual(2)
            ]
        );
    }

    #[test]
    fn the_router_finds_the_stream_of_every_message() {
        let g = graph(3, true);
        let r = g.router();
        for (id, st) in g.streams.iter().enumerate() {
            if st.payload != Payload::Snapshot {
                assert_eq!(
                    r.stream(st.payload, st.robot()),
                    Some(id),
                    "{}",
                    st.short_name()
                );
            }
        }
        assert_eq!(
            r.stream(Payload::RobotState, Some(RobotId::follower(4))),
            None
        );
        assert_eq!(
            r.stream(Payload::Command, Some(RobotId::virtual_robot(1))),
            None
        );
    }

    #[test]
    fn a_participant_is_woken_only_by_its_inputs_of_the_tick_and_a_replay_by_all() {
        let g = graph(3, true);
        for role in g.roles() {
            if role == Role::Recorder {
                assert!(g.inputs(role).iter().all(|(_, c)| !c.wake));
                continue;
            }
            let waits: Vec<Consumer> = g
                .inputs(role)
                .into_iter()
                .map(|(_, c)| c)
                .filter(|c| c.take == Take::Wait)
                .collect();
            for c in &waits {
                assert_eq!(c.wake, c.lag == Lag::Same, "{role:?} {c:?}");
            }
            // what is not woken is there before what wakes it: one of this tick always comes
            assert!(waits.iter().any(|c| c.wake), "{role:?} is never woken");
        }
        let next = g
            .streams
            .iter()
            .find(|s| s.kind == StreamKind::Next(RobotId::virtual_robot(1)))
            .expect("next/RV1");
        assert_eq!(next.woken().count(), 0);
        assert_eq!(
            next.out_of_order().woken().collect::<Vec<_>>(),
            [Role::Follower(1)]
        );
    }

    #[test]
    fn without_a_recorder_nobody_waits_for_it() {
        let g = graph(2, false);
        assert!(g.inputs(Role::Recorder).is_empty());
        assert_eq!(g.ack_index(Role::Recorder), None);
        assert!(g
            .streams
            .iter()
            .all(|s| s.consumer(Role::Recorder).is_none()));
    }
}
