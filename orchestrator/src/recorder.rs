//! The orchestrator's part in a distributed run: the recorder. It subscribes to every stream
//! the tick graph gives it, gathers each tick's messages into one frame for `trajectory.csv`
//! (and the recording), acks the tick, and meanwhile keeps the memory a restart needs and lets
//! [`crate::recovery`] inject faults and bring back participants that died.

use crate::launcher::Launcher;
use crate::memory::Memory;
use crate::recovery::Recovery;
use crate::supervisor::Supervisor;
use formation_runtime::ports::rejected;
use formation_runtime::session::TickReport;
use formation_runtime::transport::Transport;
use formation_runtime::{Input, RuntimeError, Session};
use formation_tasks::graph::{StreamId, StreamKind, Take, RECORDER_ACK_EVERY};
use formation_tasks::record::{Frame, FrameLayout, Recorder};
use formation_tasks::scenario::Scenario;
use formation_tasks::Role;
use ipc_types::{Ack, Message};
use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long participants may take to exit after the last tick.
pub const FINISH: Duration = Duration::from_secs(10);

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
    pub fn open<Tr: Transport>(session: &Session<Tr>) -> Result<Self, RuntimeError> {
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
        let acks = acks.ok_or_else(|| RuntimeError::Other("the recorder reads no acks".into()))?;
        Ok(Self {
            waits,
            acks,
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
        let memory = &mut self.memory;
        let new_acks = &mut self.new_acks;
        self.acks.drain(|m| {
            if let Message::Ack(a) = m {
                memory.note_ack(*a);
                new_acks.push(*a);
            }
        })
    }

    /// Takes in the snapshots that have arrived, keeping each participant's latest.
    fn drain_snapshots(&mut self) -> Result<(), RuntimeError> {
        let latest = &mut self.memory.snapshots;
        for (role, input) in &mut self.snapshots {
            input.drain(|m| {
                if let Message::Snapshot(s) = m {
                    latest.insert(*role, (s.header.tick, s.data.clone()));
                }
            })?;
        }
        Ok(())
    }

    /// Takes in whatever has arrived, straight into the memory's table of tick `k`; the first
    /// stream whose message of tick `k` is not there yet, if any.
    ///
    /// Only the restart of a participant that died reads its snapshot, so the snapshot streams
    /// are read only when someone dies ([`RecorderRun::look_around`]): their subscribers hold
    /// the latest [`SNAPSHOT_BUFFER`](formation_runtime::iceoryx::SNAPSHOT_BUFFER), overwriting
    /// the oldest. The acks are read at each look when `every_ack` (a recording logs them, or
    /// a fault is under way), else every [`READ_ACKS_EVERY`] ticks: at rest, only a death or a
    /// fault needs them, and both read them first.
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

/// How many ticks the recorder gathers between two reads of the acks when nothing needs
/// them sooner (as many as between its own acks, which `formation graph` says). Between two
/// reads the run goes at most this and the recorder's window ahead, which the ack service's
/// buffer holds ([`formation_runtime::iceoryx::ServiceLimits::buffer`]).
const READ_ACKS_EVERY: u64 = RECORDER_ACK_EVERY;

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

/// The recorder while the run ticks, with the processes it watches.
pub struct RecorderRun<'a> {
    pub supervisor: &'a mut Supervisor,
    pub launcher: &'a Launcher,
    pub recovery: &'a mut Recovery,
    pub stop: Arc<AtomicBool>,
    pub quiet: bool,
    /// A run paced to the wall clock (`--realtime`): its next tick is due a period on.
    pub paced: bool,
    /// Faults asked for while the run goes ([`crate::control`]).
    pub control: Option<&'a crate::control::Control>,
}

impl RecorderRun<'_> {
    /// The recorder's tick loop: every message of each tick into `recorder`, then an ack;
    /// `start_others` is called once it listens, before its first tick. Returns the messages
    /// it rejected.
    pub fn record<Tr: Transport>(
        &mut self,
        s: &Scenario,
        session: &Session<Tr>,
        recorder: &mut Recorder<'_>,
        start_others: impl FnOnce(&mut Supervisor) -> anyhow::Result<()>,
    ) -> Result<u64, RuntimeError> {
        // subscribed before the others start, so every READY they say is seen (and can be
        // replayed to a clock restarted before its first snapshot)
        let mut feeds = Feeds::open(session)?;
        start_others(self.supervisor).map_err(|e| RuntimeError::Other(format!("{e:#}")))?;
        let mut progress = crate::progress::Progress::new(&s.name, s.ticks(), self.quiet);
        let mut failure = None;
        let sync = self.launcher.sync_ticks();
        // a recording logs every ack as it comes
        let every_ack = recorder.has_sink();
        // what a long wait names
        let missing = std::cell::Cell::new(None);
        let name = |id: Option<StreamId>| {
            id.map_or(String::new(), |id| {
                format!(" ({} among them)", session.graph.stream(id).short_name())
            })
        };
        session
            .run_ticks(|k, waiter| {
                // in a paced run where nobody waits for the recorder's looks, it sleeps until
                // the next tick is due
                let due = self.paced && self.recovery.at_rest();
                let what = || format!("every message of tick {k}{}", name(missing.get()));
                let ready = || {
                    missing.set(feeds.fill(k, every_ack || !self.recovery.at_rest())?);
                    self.look_around(k, &mut feeds, session)?;
                    Ok(missing.get().is_none())
                };
                // the first tick comes once everyone has started: no long wait to report
                let wait = match k == 0 {
                    true => waiter.until_started(&what, ready)?,
                    false => waiter.until_next(&what, due, ready)?,
                };
                let start = Instant::now();
                let frame = Frame {
                    tick: k,
                    layout: &feeds.layout,
                    slots: feeds.memory.at(k).unwrap_or_default(),
                    acks: &feeds.new_acks,
                };
                let recorded = recorder.record(&frame);
                feeds.new_acks.clear();
                if let Err(e) = recorded {
                    failure = Some(e);
                    return Err(RuntimeError::Other("recording the run failed".into()));
                }
                progress.set(k + 1);
                // the recorder catches up on a dozen ticks at each look: between two it lets
                // the participants that share its core have it, so no tick waits for the batch
                std::thread::yield_now();
                let ack = recorder_acks(k, &sync);
                // a kill or stop of tick k + 1 goes out between the ticks: once everyone has
                // acked k, and before this ack lets the clock start k + 1 (it waits for it)
                if self.recovery.due(k + 1) {
                    waiter.until(
                        &|| format!("every ack of tick {k}, for the faults of {}", k + 1),
                        || {
                            feeds.drain_acks()?;
                            self.look_around(k, &mut feeds, session)?;
                            Ok(!self.recovery.due(k + 1))
                        },
                    )?;
                }
                Ok(TickReport {
                    wait,
                    compute: start.elapsed(),
                    rejected: feeds.rejected(),
                    state: Vec::new(),
                    defer_ack: !ack,
                })
            })
            .map_err(|e| match (failure.take(), e) {
                (Some(record), _) => RuntimeError::Other(record.to_string()),
                // a wait that gave up may have waited for a program that never came
                (None, e @ RuntimeError::Timeout { .. }) => {
                    crate::external::unplayed(&self.supervisor.externals, self.launcher.give_up_s())
                        .map_or(e, RuntimeError::Other)
                }
                (None, e) => e,
            })?;
        self.finish(s, session, &mut feeds)?;
        Ok(feeds.rejected())
    }

    /// One look around while the recorder is at tick `k`: Ctrl-C, then faults to send, deaths,
    /// restarts and stand-ins ([`Recovery::service`]). The last snapshots of those that died
    /// are read before their ports leave the transport, and before a restart needs them.
    fn look_around<Tr: Transport>(
        &mut self,
        k: u64,
        feeds: &mut Feeds,
        session: &Session<Tr>,
    ) -> Result<(), RuntimeError> {
        if self.stop.load(Ordering::Relaxed) {
            return Err(RuntimeError::Stopped);
        }
        if let Some(control) = self.control {
            // a fault asked for now goes out at the tick the run is at: the acks say which
            let mut requests = control.requests.try_iter().peekable();
            if requests.peek().is_some() {
                feeds.drain_acks()?;
            }
            for request in requests {
                let answer = self.recovery.live(
                    &request.fault,
                    self.supervisor,
                    self.launcher,
                    &feeds.memory,
                );
                let _ = request.answer.send(answer);
            }
        }
        let crashed = crate::recovery::dead(self.supervisor);
        if !crashed.is_empty() {
            // all the dead sent is taken in before their ports go: their last snapshots, and
            // the messages of ticks the recorder has not reached (of a process that died before
            // the recorder ever read from it they would be lost, and a restart replays them);
            // and every ack, so the deaths are dated at the tick the run is at
            feeds.drain_snapshots()?;
            feeds.drain_acks()?;
            for (_, input) in &mut feeds.waits {
                input.take_in()?;
            }
        }
        let deaths =
            self.recovery
                .deaths(k, crashed, self.supervisor, self.launcher, &feeds.memory);
        self.recovery
            .service(
                deaths,
                self.supervisor,
                self.launcher,
                &feeds.memory,
                session,
            )
            .map_err(|e| RuntimeError::Other(format!("{e:#}")))
    }

    /// After the last tick: faults of the last tick still under way (restarts catching up,
    /// stops to end), then the end of the run once the clock has every last ack.
    fn finish<Tr: Transport>(
        &mut self,
        s: &Scenario,
        session: &Session<Tr>,
        feeds: &mut Feeds,
    ) -> Result<(), RuntimeError> {
        let last = s.ticks().saturating_sub(1);
        let end = Instant::now() + FINISH;
        loop {
            let _ = feeds.fill(last, true)?;
            self.look_around(last, feeds, session)?;
            if self.recovery.idle()
                && self.supervisor.end_run()
                && self.supervisor.wait_all(Duration::ZERO)
            {
                return Ok(());
            }
            if Instant::now() > end {
                return Err(RuntimeError::Other(format!(
                    "participants still running {FINISH:?} after the last tick"
                )));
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
        let limits = formation_runtime::iceoryx::ServiceLimits::for_participants(4);
        let between = READ_ACKS_EVERY + formation_tasks::graph::RECORDER_WINDOW;
        assert!(limits.buffer(ipc_types::Payload::Ack) as u64 > between);
    }
}
