//! One tick of a run as the recorder sees it: every message the participants published, by
//! stream of the tick graph, and where each robot's lie ([`FrameLayout`]).

use crate::graph::{Graph, StreamId};
use ipc_types::{
    Ack, Carried, Command, Message, Payload, RobotId, RobotState, Scan, Tick, VirtualState,
};

/// Where each message of a tick lies among the tick graph's streams: what a frame is read by.
#[derive(Debug, Clone)]
pub struct FrameLayout {
    tick: Option<StreamId>,
    /// State and command of each physical robot: RL, RF1 ….
    physical: Vec<(StreamId, StreamId)>,
    /// RV1 ….
    virtuals: Vec<StreamId>,
    /// One per follower.
    scans: Vec<StreamId>,
    /// Streams of the graph.
    streams: usize,
}

impl FrameLayout {
    pub fn new(graph: &Graph) -> Self {
        let n = graph.roster.followers;
        let find = |p, r| graph.find(p, Some(r));
        let physical = std::iter::once(RobotId::leader())
            .chain((1..=n).map(RobotId::follower))
            .filter_map(|r| Some((find(Payload::RobotState, r)?, find(Payload::Command, r)?)))
            .collect();
        Self {
            tick: graph.find(Payload::Tick, None),
            physical,
            virtuals: (1..=n)
                .filter_map(|i| find(Payload::VirtualState, RobotId::virtual_robot(i)))
                .collect(),
            scans: (1..=n)
                .filter_map(|i| find(Payload::Scan, RobotId::follower(i)))
                .collect(),
            streams: graph.streams.len(),
        }
    }
}

/// Everything the participants published at one tick, by stream of the tick graph.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    pub tick: u64,
    pub layout: &'a FrameLayout,
    /// The tick's message of each stream of the graph.
    pub slots: &'a [Option<Message>],
    /// Acks received since the previous frame (distributed runs only).
    pub acks: &'a [Ack],
}

impl<'a> Frame<'a> {
    /// The message of stream `id` as a `T`, if the tick has one.
    fn get<T: Carried>(&self, id: StreamId) -> Option<&'a T> {
        T::of(self.slots.get(id)?.as_ref()?)
    }

    /// The messages of streams `ids` that are there, as `T`s.
    fn each<T: Carried>(
        &self,
        ids: impl Iterator<Item = StreamId> + 'a,
    ) -> impl Iterator<Item = &'a T> + 'a {
        let frame = *self;
        ids.filter_map(move |id| frame.get(id))
    }

    /// Every message of the tick, in the graph's order of streams.
    pub fn messages(&self) -> impl Iterator<Item = &'a Message> + '_ {
        (0..self.layout.streams).filter_map(|id| self.slots.get(id)?.as_ref())
    }

    /// The clock's tick message.
    pub fn clock(&self) -> Option<&'a Tick> {
        self.get(self.layout.tick?)
    }

    /// Index (RL 0, RF1 1 …), state and command of each physical robot that has both.
    pub fn physical(&self) -> impl Iterator<Item = (usize, &'a RobotState, &'a Command)> + '_ {
        let frame = *self;
        self.layout
            .physical
            .iter()
            .enumerate()
            .filter_map(move |(i, (s, c))| Some((i, frame.get(*s)?, frame.get(*c)?)))
    }

    /// Every physical robot's state, RL first.
    pub fn states(&self) -> impl Iterator<Item = &'a RobotState> + 'a {
        self.each(self.layout.physical.iter().map(|(s, _)| *s))
    }

    /// Every physical robot's command, RL first.
    pub fn commands(&self) -> impl Iterator<Item = &'a Command> + 'a {
        self.each(self.layout.physical.iter().map(|(_, c)| *c))
    }

    /// RV1 ….
    pub fn virtuals(&self) -> impl Iterator<Item = &'a VirtualState> + 'a {
        self.each(self.layout.virtuals.iter().copied())
    }

    /// One per follower.
    pub fn scans(&self) -> impl Iterator<Item = &'a Scan> + 'a {
        self.each(self.layout.scans.iter().copied())
    }
}
