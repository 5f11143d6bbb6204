//! The recorder's loop, beside every participant's ([`super::task_loop`]) and the clock's
//! ([`super::clock_loop`]): for each tick, gather every message the tick graph gives the
//! recorder into its [`Memory`], record the frame (metrics, trajectory.csv and the sinks of
//! `formation_tasks::record`), and ack every few ticks. It trails the run by up to its window
//! and nobody waits for it within a tick.
//!
//! Between looks at its inputs it lets a [`Watch`] look after the run: the orchestrator's
//! supervision, which injects faults, notices deaths, restarts participants and stands in for
//! them. The watch sees the memory (what a restart is handed again) but does not own it.

use super::memory::Memory;
use super::ports::{rejected, Awaited, Input};
use super::session::{Session, TickReport};
use super::transport::Transport;
use super::RuntimeError;
use formation_tasks::graph::{StreamId, StreamKind, Take, RECORDER_ACK_EVERY};
use formation_tasks::record::{Frame, FrameLayout, Recorder};
use formation_tasks::Role;
use ipc_types::{Ack, Message};
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

/// How long participants may take to exit after the last tick.
pub const FINISH: Duration = Duration::from_secs(10);

/// How many ticks the recorder gathers between two reads of the acks when nothing needs
/// them sooner (as many as between its own acks, which `formation graph` says). Between two
/// reads the run goes at most this and the recorder's window ahead, which the ack service's
/// buffer holds ([`super::iceoryx::ServiceLimits::buffer`]).
pub const READ_ACKS_EVERY: u64 = RECORDER_ACK_EVERY;

/// What looks after a run while the recorder records it (the orchestrator's supervision).
pub trait Watch<Tr: Transport> {
    /// Whether a participant has died since the last look: the recorder then takes in all it
    /// had sent before its ports leave the transport, and the watch deals with it at [`Watch::look`].
    fn someone_died(&mut self) -> bool;
    /// Whether this look needs every ack read first (a fault asked for now goes out at the
    /// tick the acks say the run is at).
    fn wants_acks(&mut self) -> bool;
    /// One look while the recorder gathers tick `k`: faults, deaths, restarts, stand-ins.
    fn look(&mut self, k: u64, memory: &Memory, session: &Session<Tr>) -> Result<(), RuntimeError>;
    /// Whether nothing is under way and nobody is stood in for: the recorder's looks are then
    /// needed by nobody but itself.
    fn at_rest(&self) -> bool;
    /// Whether a kill or stop of tick `k` (or before) has yet to go out.
    fn due(&self, k: u64) -> bool;
    /// The ticks the clock starts only once the recorder has acked the tick before (those of
    /// kills and stops, which go out between two ticks).
    fn sync_ticks(&self) -> BTreeSet<u64>;
    /// After the last tick: whether the run is over (nothing under way, every participant
    /// gone); looked at until it is.
    fn over(&mut self) -> Result<bool, RuntimeError>;
}

/// Every input of the recorder, and what it has gathered.
pub struct Feeds {
    /// The streams it waits for each tick.
    waits: Vec<(StreamId, Input)>,
    acks: Input,
    snapshots: Vec<(Role, Input)>,
    /// Streams of the tick graph.
    streams: usize,
    layout: FrameLayout,
    /// Acks received since the last frame, for the recording.
    new_acks: Vec<Ack>,
    /// The tick gathered when the acks were last read.
    acks_read_at: Option<u64>,
    /// The messages of the last ticks (the tick gathered among them), what a restart needs.
    pub memory: Memory,
}

impl Feeds {
    /// Subscribes to every stream the recorder consumes.
    fn open<Tr: Transport>(session: &Session<Tr>) -> Result<Self, RuntimeError> {
        let g = &session.graph;
        let mut waits = Vec::new();
        let mut acks = None;
        let mut snapshots = Vec::new();
        for (id, c) in g.inputs(Role::Recorder) {
            let input = session.input(id)?;
            match (&g.stream(id).kind, c.take) {
                (_, Take::Wait) => waits.push((id, input)),
                (StreamKind::Ack, Take::Drain) => acks = Some(input),
                (StreamKind::Snapshot(p), Take::Drain) => snapshots.push((*p, input)),
                _ => {}
            }
        }
        Ok(Self {
            waits,
            acks: acks.ok_or_else(|| RuntimeError::NoStream("ack".into()))?,
            snapshots,
            streams: g.streams.len(),
            layout: FrameLayout::new(g),
            new_acks: Vec::new(),
            acks_read_at: None,
            memory: Memory::default(),
        })
    }

    /// Takes in the acks that have arrived.
    fn drain_acks(&mut self) -> Result<(), RuntimeError> {
        let (memory, new_acks) = (&mut self.memory, &mut self.new_acks);
        self.acks.drain(|m| {
            if let Message::Ack(a) = m {
                memory.note_ack(*a);
                new_acks.push(*a);
            }
        })
    }

    /// Takes in everything the dead had sent before their ports leave the transport: their
    /// last snapshots (the snapshot streams are read only now: their subscribers hold the
    /// latest few, overwriting the oldest), every ack (so that the deaths are dated at the
    /// tick the run is at), and the messages of ticks the recorder has not reached (of a
    /// process that died before the recorder ever read from it they would be lost, and a
    /// restart is handed them again).
    fn take_in_all(&mut self) -> Result<(), RuntimeError> {
        let latest = &mut self.memory.snapshots;
        for (role, input) in &mut self.snapshots {
            input.drain(|m| {
                if let Message::Snapshot(s) = m {
                    latest.insert(*role, (s.header.tick, s.data.clone()));
                }
            })?;
        }
        self.drain_acks()?;
        for (_, input) in &mut self.waits {
            input.take_in()?;
        }
        Ok(())
    }

    /// Takes in whatever has arrived, straight into the memory's table of tick `k`; the first
    /// stream whose message of tick `k` is not there yet, if any. The acks are read at each
    /// look when `every_ack` (a recording logs them, or a fault is under way), else every
    /// [`READ_ACKS_EVERY`] ticks: at rest, only a death or a fault needs them, and both read
    /// them first.
    fn fill(&mut self, k: u64, every_ack: bool) -> Result<Option<StreamId>, RuntimeError> {
        if reads_acks(self.acks_read_at, k, every_ack) {
            self.drain_acks()?;
            self.acks_read_at = Some(k);
        }
        self.memory.begin(k, self.streams);
        let Some(slots) = self.memory.gathering_mut(k) else {
            return Ok(self.waits.first().map(|(id, _)| *id));
        };
        let mut missing = None;
        for (id, input) in &mut self.waits {
            if let Some(slot) = slots.get_mut(*id) {
                if !input.fill(slot, k)? && missing.is_none() {
                    missing = Some(*id);
                }
            }
        }
        Ok(missing)
    }

    pub fn rejected(&self) -> u64 {
        rejected(self.waits.iter().map(|(_, i)| i)) + self.acks.rejected
    }
}

/// Whether the recorder reads the acks at a look while it gathers tick `k`, having read them
/// last at `read_at`.
fn reads_acks(read_at: Option<u64>, k: u64, every_ack: bool) -> bool {
    every_ack || read_at.is_none_or(|t| k >= t + READ_ACKS_EVERY)
}

/// Whether the recorder acks tick `k` itself (the last tick it always does): every
/// [`RECORDER_ACK_EVERY`] ticks, since the clock needs its ack only of a tick its window back,
/// and the tick before a kill or stop of `sync`, which the clock starts only once the recorder
/// has acked the tick before.
fn recorder_acks(k: u64, sync: &BTreeSet<u64>) -> bool {
    (k + 1).is_multiple_of(RECORDER_ACK_EVERY) || sync.contains(&(k + 1))
}

/// One look of the recorder while it gathers tick `k`: the watch first, then its inputs.
struct Look<'a, Tr: Transport, W: Watch<Tr>> {
    feeds: &'a mut Feeds,
    watch: &'a mut W,
    session: &'a Session<Tr>,
    k: u64,
    /// Read every ack at each look (a recording logs them).
    every_ack: bool,
    /// The stream of tick `k` the last look found missing.
    missing: Option<StreamId>,
}

impl<Tr: Transport, W: Watch<Tr>> Look<'_, Tr, W> {
    /// The watch's look after the run, with what it needs of the feeds taken in first.
    fn watch(&mut self) -> Result<(), RuntimeError> {
        let died = self.watch.someone_died();
        let wants_acks = self.watch.wants_acks();
        if died {
            self.feeds.take_in_all()?;
        } else if wants_acks {
            self.feeds.drain_acks()?;
        }
        self.watch.look(self.k, &self.feeds.memory, self.session)
    }
}

impl<Tr: Transport, W: Watch<Tr>> Awaited for Look<'_, Tr, W> {
    fn ready(&mut self) -> Result<bool, RuntimeError> {
        let every_ack = self.every_ack || !self.watch.at_rest();
        self.missing = self.feeds.fill(self.k, every_ack)?;
        self.watch()?;
        Ok(self.missing.is_none())
    }

    fn missing(&self) -> String {
        let name = self.missing.map_or(String::new(), |id| {
            format!(
                " ({} among them)",
                self.session.graph.stream(id).short_name()
            )
        });
        format!("every message of tick {}{name}", self.k)
    }
}

/// The faults of tick `k + 1` going out, between the ticks: once everyone has acked `k`.
struct FaultsOut<'a, Tr: Transport, W: Watch<Tr>>(Look<'a, Tr, W>);

impl<Tr: Transport, W: Watch<Tr>> Awaited for FaultsOut<'_, Tr, W> {
    fn ready(&mut self) -> Result<bool, RuntimeError> {
        self.0.feeds.drain_acks()?;
        self.0.watch()?;
        Ok(!self.0.watch.due(self.0.k + 1))
    }

    fn missing(&self) -> String {
        format!(
            "every ack of tick {}, for the faults of {}",
            self.0.k,
            self.0.k + 1
        )
    }
}

/// The recorder of a run, subscribed to everything it records.
pub struct RecordLoop {
    feeds: Feeds,
}

impl RecordLoop {
    /// Subscribes to every stream the recorder takes, before the participants start, so that
    /// every READY they say is seen (and can be handed again to a clock restarted before its
    /// first snapshot).
    pub fn open<Tr: Transport>(session: &Session<Tr>) -> Result<Self, RuntimeError> {
        Ok(Self {
            feeds: Feeds::open(session)?,
        })
    }

    /// What it remembers of the run, to start from (a fork: [`Memory::seed`]).
    pub fn memory_mut(&mut self) -> &mut Memory {
        &mut self.feeds.memory
    }

    /// Records every tick of the run into `recorder`, with `watch` looking after the run
    /// between looks, then waits until the run is over; `paced`: the run's ticks come a period
    /// apart (`--realtime`); `progress(k)` after each tick. Returns the messages it rejected.
    pub fn run<Tr: Transport, W: Watch<Tr>>(
        mut self,
        session: &Session<Tr>,
        recorder: &mut Recorder<'_>,
        watch: &mut W,
        paced: bool,
        progress: &mut dyn FnMut(u64),
    ) -> Result<u64, RuntimeError> {
        let sync = watch.sync_ticks();
        // a recording logs every ack as it comes
        let every_ack = recorder.wants_acks();
        let feeds = &mut self.feeds;
        session.run(|ticks| {
            let first = ticks.range().start;
            for k in ticks.range() {
                // in a paced run where nobody needs the recorder's looks, it sleeps until the
                // next tick is due
                let due = paced && watch.at_rest();
                let mut look = Look {
                    feeds: &mut *feeds,
                    watch: &mut *watch,
                    session,
                    k,
                    every_ack,
                    missing: None,
                };
                let wait = match k == first {
                    // the first tick comes once everyone has started
                    true => ticks.waiter().until_started(&mut look)?,
                    false => ticks.waiter().until_next(&mut look, due)?,
                };
                let start = Instant::now();
                let frame = Frame {
                    tick: k,
                    layout: &look.feeds.layout,
                    slots: look.feeds.memory.at(k).unwrap_or_default(),
                    acks: &look.feeds.new_acks,
                };
                recorder.record(&frame)?;
                look.feeds.new_acks.clear();
                progress(k + 1);
                // the recorder catches up on a dozen ticks at each look: between two it lets
                // the participants that share its core have it, so no tick waits for the batch
                std::thread::yield_now();
                // a kill or stop of tick k + 1 goes out between the ticks: once everyone has
                // acked k, and before this ack lets the clock start k + 1 (it waits for it)
                if look.watch.due(k + 1) {
                    ticks.waiter().until(&mut FaultsOut(look))?;
                }
                let report = TickReport {
                    wait,
                    compute: start.elapsed(),
                    rejected: feeds.rejected(),
                    state: Vec::new(),
                    defer_ack: !recorder_acks(k, &sync),
                };
                ticks.done(k, report)?;
            }
            Ok(())
        })?;
        self.finish(session, watch)?;
        Ok(self.feeds.rejected())
    }

    /// After the last tick: faults of the last tick still under way (restarts catching up,
    /// stops to end), then the end of the run once the clock has every last ack.
    fn finish<Tr: Transport, W: Watch<Tr>>(
        &mut self,
        session: &Session<Tr>,
        watch: &mut W,
    ) -> Result<(), RuntimeError> {
        let last = session.scenario.ticks().saturating_sub(1);
        let end = Instant::now() + FINISH;
        loop {
            let _ = self.feeds.fill(last, true)?;
            Look {
                feeds: &mut self.feeds,
                watch: &mut *watch,
                session,
                k: last,
                every_ack: true,
                missing: None,
            }
            .watch()?;
            if watch.over()? {
                return Ok(());
            }
            if Instant::now() > end {
                return Err(RuntimeError::StillRunning { after: FINISH });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recorder_acks_every_few_ticks_and_before_each_kill_or_stop() {
        let sync = BTreeSet::from([5, 300]);
        let acked: Vec<u64> = (0..320).filter(|k| recorder_acks(*k, &sync)).collect();
        let every = RECORDER_ACK_EVERY;
        let mut want: Vec<u64> = (1..=320 / every).map(|i| i * every - 1).collect();
        want.extend([4, 299]);
        want.sort();
        assert_eq!(acked, want);
        // the clock never waits for more than its window: an ack at least every few ticks
        assert!(every < formation_tasks::graph::RECORDER_WINDOW);
    }

    #[test]
    fn the_recorder_reads_the_acks_every_few_ticks_unless_it_needs_each() {
        let mut read_at = None;
        let mut reads = Vec::new();
        for k in 0..40 {
            // a few looks at each tick
            for _ in 0..3 {
                if reads_acks(read_at, k, false) {
                    read_at = Some(k);
                    reads.push(k);
                }
            }
        }
        let want: Vec<u64> = (0..40).step_by(READ_ACKS_EVERY as usize).collect();
        assert_eq!(reads, want);
        assert!((0..40).all(|k| reads_acks(Some(k), k, true)));
        // the ack service's buffer holds what the run sends between two reads
        let limits = super::super::iceoryx::ServiceLimits::for_participants(4);
        let between = READ_ACKS_EVERY + formation_tasks::graph::RECORDER_WINDOW;
        assert!(limits.buffer(ipc_types::Payload::Ack) as u64 > between);
    }
}
