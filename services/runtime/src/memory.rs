//! What the recorder remembers of a run that a restart may need: the messages of the last
//! ticks by stream of the tick graph, the acks of the last ticks, who said READY, who acked
//! which tick last, and every participant's latest snapshot.

use formation_tasks::graph::StreamId;
use formation_tasks::Role;
use ipc_types::{Ack, Message, READY};
use std::collections::{BTreeMap, HashMap, VecDeque};

/// How many ticks of messages are kept for replay.
const KEEP: usize = 3;

#[derive(Default)]
pub struct Memory {
    /// The last ticks gathered, oldest first, each by stream; the last entry is the tick being
    /// gathered.
    ticks: VecDeque<(u64, Vec<Option<Message>>)>,
    /// Acks by tick (the last few ticks).
    pub acks: BTreeMap<u64, Vec<Ack>>,
    /// READY acks seen, by ack index.
    pub ready: HashMap<u32, u32>,
    /// The last tick acked, by ack index.
    pub last_ack: HashMap<u32, u64>,
    /// Latest snapshot (tick, state) by participant.
    pub snapshots: HashMap<Role, (u64, Vec<u8>)>,
    /// The tables of acks of ticks no longer kept, for the next ticks.
    spare: Vec<Vec<Ack>>,
}

impl Memory {
    pub fn note_ack(&mut self, a: Ack) {
        if a.header.tick == READY {
            *self.ready.entry(a.participant).or_insert(0) += 1;
            return;
        }
        let last = self.last_ack.entry(a.participant).or_insert(0);
        *last = (*last).max(a.header.tick);
        match self.acks.get_mut(&a.header.tick) {
            Some(acks) => acks.push(a),
            None => {
                let mut acks = self.spare.pop().unwrap_or_default();
                acks.push(a);
                self.acks.insert(a.header.tick, acks);
            }
        }
        while self.acks.len() > KEEP + 1 {
            if let Some((_, mut acks)) = self.acks.pop_first() {
                acks.clear();
                self.spare.push(acks);
            }
        }
    }

    /// Remembers tick `k` as if it had gathered it: its `messages` (by stream, of `streams`),
    /// each of `ackers` (by ack index) having acked it and each of `snapshots` taken after it.
    /// How a fork starts a run of processes at k + 1: each is started as a restarted one is,
    /// from what it remembers.
    pub fn seed(
        &mut self,
        k: u64,
        streams: usize,
        messages: impl IntoIterator<Item = (StreamId, Message)>,
        ackers: &[u32],
        snapshots: impl IntoIterator<Item = (Role, Vec<u8>)>,
    ) {
        self.begin(k, streams);
        if let Some(table) = self.gathering_mut(k) {
            for (id, m) in messages {
                if let Some(slot) = table.get_mut(id) {
                    *slot = Some(m);
                }
            }
        }
        for ix in ackers {
            self.last_ack.insert(*ix, k);
        }
        for (role, state) in snapshots {
            self.snapshots.insert(role, (k, state));
        }
    }

    /// Starts keeping tick `k` (of `streams` streams), if it is not the one being kept.
    pub fn begin(&mut self, k: u64, streams: usize) {
        if self.ticks.back().is_some_and(|(t, _)| *t == k) {
            return;
        }
        // the oldest tick's table is reused for the new one
        let mut table = if self.ticks.len() >= KEEP {
            self.ticks.pop_front().map(|(_, m)| m).unwrap_or_default()
        } else {
            Vec::new()
        };
        table.clear();
        table.resize(streams, None);
        self.ticks.push_back((k, table));
    }

    /// The messages of tick `k` by stream, to be gathered into, if it is the one begun last.
    pub fn gathering_mut(&mut self, k: u64) -> Option<&mut [Option<Message>]> {
        match self.ticks.back_mut() {
            Some((t, table)) if *t == k => Some(table.as_mut_slice()),
            _ => None,
        }
    }

    /// The messages of tick `k`, by stream, if it is still remembered.
    pub fn at(&self, k: u64) -> Option<&[Option<Message>]> {
        self.ticks
            .iter()
            .find(|(t, _)| *t == k)
            .map(|(_, m)| m.as_slice())
    }

    /// The message of tick `k` on stream `id`.
    pub fn message(&self, k: u64, id: StreamId) -> Option<&Message> {
        self.at(k)?.get(id)?.as_ref()
    }

    /// The latest message remembered on stream `id`.
    pub fn latest(&self, id: StreamId) -> Option<&Message> {
        self.ticks
            .iter()
            .rev()
            .find_map(|(_, m)| m.get(id)?.as_ref())
    }

    /// The tick the recorder is gathering.
    pub fn gathering(&self) -> Option<u64> {
        self.ticks.back().map(|(t, _)| *t)
    }

    /// The tick the run is at: the one after the last that all of `ackers` (the participants
    /// in lockstep, by ack index) have acked; the recorder may trail it by its window.
    pub fn frontier(&self, ackers: &[u32]) -> u64 {
        ackers
            .iter()
            .map(|ix| self.last_ack.get(ix).map_or(0, |t| t.saturating_add(1)))
            .min()
            .unwrap_or(0)
    }

    /// The ticks remembered, oldest first.
    pub fn ticks(&self) -> impl Iterator<Item = u64> + '_ {
        self.ticks.iter().map(|(t, _)| *t)
    }
}
