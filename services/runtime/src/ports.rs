//! The tick protocol's ports over any [`super::transport::Transport`]: an [`Input`] checks run
//! id and tick of what its source hands out, and a [`Waiter`] polls, spins or blocks (as the
//! [`WaitStrategy`] says) until what a participant needs has arrived, with a deadline on every
//! wait.

use super::transport::{Block, Source};
use super::RuntimeError;
use ipc_types::Message;
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long a participant waits for a silent peer before it gives up, by default (s).
pub const GIVE_UP_S: u64 = 30;
/// The longest a participant may be told to wait for a peer (s).
pub const MAX_GIVE_UP_S: u64 = 3600;
/// A wait this long is reported on stderr, by default (ms).
pub const WARN_MS: u64 = 2000;

/// A hybrid wait whose inputs are due more than this many spin budgets away blocks at once.
pub const IDLE_BUDGETS: u32 = 10;

/// How long one blocking wait lasts before the stop flag and the deadline are looked at again.
pub const WAIT_SLICE: Duration = Duration::from_millis(20);
/// How often the recorder looks at its inputs: nobody wakes it (it is off the tick's path), so
/// it sleeps this long, short against its window of ticks in a fast run, and twice as long
/// after each look that found it still waiting, up to [`RECORDER_POLL_MAX`]; in a paced run it
/// first sleeps until the next tick is due ([`Waiter::until_next`]).
pub const RECORDER_POLL: Duration = Duration::from_micros(500);
pub const RECORDER_POLL_MAX: Duration = Duration::from_millis(16);

/// How a participant waits for its inputs. Results are byte-identical whichever is chosen.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum WaitStrategy {
    /// Block on iceoryx2 events in a WaitSet (publishers notify after each send).
    #[default]
    Block,
    /// Poll the subscribers, yielding the core in between: no event, no syscall on the data
    /// path; burns a core per waiting participant.
    Spin,
    /// Poll for at most the spin budget, then block on events; but block at once when the
    /// inputs are due much later than the budget (between the ticks of a paced run): fast
    /// inside a tick, idle between ticks.
    Hybrid,
}

impl WaitStrategy {
    /// Whether publishers must notify: anything but pure spinning may be blocked.
    pub fn notifies(self) -> bool {
        self != WaitStrategy::Spin
    }

    pub fn name(self) -> &'static str {
        match self {
            WaitStrategy::Block => "block",
            WaitStrategy::Spin => "spin",
            WaitStrategy::Hybrid => "hybrid",
        }
    }
}

/// A source that hands out only messages of this run and of the tick asked for.
pub struct Input {
    source: Box<dyn Source>,
    run_id: u64,
    /// Messages of later ticks, oldest first, kept for when their tick is asked for (the
    /// recorder may be several ticks behind).
    early: std::collections::VecDeque<Message>,
    /// Messages thrown away: another run's, or of a tick already past.
    pub rejected: u64,
}

impl Input {
    pub fn new(source: Box<dyn Source>, run_id: u64) -> Self {
        Self {
            source,
            run_id,
            early: std::collections::VecDeque::new(),
            rejected: 0,
        }
    }

    /// Every message of this run waiting in the queue, oldest first; another run's are counted
    /// and dropped.
    pub fn drain(&mut self, mut each: impl FnMut(&Message)) -> Result<(), RuntimeError> {
        while let Some(m) = self.early.pop_front() {
            each(&m);
        }
        let mut m = None;
        while self.next_of_run(&mut m)? {
            if let Some(m) = &m {
                each(m);
            }
        }
        Ok(())
    }

    /// Takes every message of this run waiting in the transport into this input, for their
    /// ticks: what a publisher that died had sent is then kept, before its ports leave the
    /// transport and with them the messages not yet taken.
    pub fn take_in(&mut self) -> Result<(), RuntimeError> {
        let mut m = None;
        while self.next_of_run(&mut m)? {
            self.early.extend(m.take());
        }
        Ok(())
    }

    /// The next message of this run from the transport, into `slot` (`None` when there is
    /// none); another run's are counted and dropped.
    fn next_of_run(&mut self, slot: &mut Option<Message>) -> Result<bool, RuntimeError> {
        while self.source.next_into(slot)? {
            if slot
                .as_ref()
                .is_some_and(|m| m.header().run_id == self.run_id)
            {
                return Ok(true);
            }
            self.rejected += 1;
        }
        Ok(false)
    }

    /// Fills `slot` with the message for `tick` if it is still empty and the message has
    /// arrived; says whether `slot` is filled. Older ticks are counted and dropped; later
    /// ones are kept for their turn. It reads no further than the message it looks for, so a
    /// consumer that trails (the recorder) leaves the rest in the transport's buffer. The
    /// message is received straight into `slot`.
    pub fn fill(&mut self, slot: &mut Option<Message>, tick: u64) -> Result<bool, RuntimeError> {
        if slot.is_some() {
            return Ok(true);
        }
        if let Some(i) = self.early.iter().position(|m| m.header().tick == tick) {
            *slot = self.early.remove(i);
            return Ok(slot.is_some());
        }
        let before = self.early.len();
        self.early.retain(|m| m.header().tick > tick);
        self.rejected += (before - self.early.len()) as u64;
        while self.next_of_run(slot)? {
            let Some(t) = slot.as_ref().map(|m| m.header().tick) else {
                break;
            };
            match t.cmp(&tick) {
                std::cmp::Ordering::Equal => return Ok(true),
                std::cmp::Ordering::Less => self.rejected += 1,
                // another publisher's (a stand-in's) may come first: read on
                std::cmp::Ordering::Greater => self.early.extend(slot.take()),
            }
        }
        Ok(false)
    }
}

/// Messages a set of inputs rejected.
pub fn rejected<'a>(inputs: impl IntoIterator<Item = &'a Input>) -> u64 {
    inputs.into_iter().map(|i| i.rejected).sum()
}

/// What a wait waits for: looked at until it is ready, and named in the reports of a long wait.
pub trait Awaited {
    /// Takes in what has arrived; whether all that is waited for is there.
    fn ready(&mut self) -> Result<bool, RuntimeError>;
    /// What is still missing, for the messages.
    fn missing(&self) -> String;
}

/// A wait for `ready` to say yes, with what it waits for said by `what` (for waits whose
/// description needs nothing of what `ready` changes).
pub struct Until<W, R> {
    pub what: W,
    pub ready: R,
}

impl<W: Fn() -> String, R: FnMut() -> Result<bool, RuntimeError>> Awaited for Until<W, R> {
    fn ready(&mut self) -> Result<bool, RuntimeError> {
        (self.ready)()
    }
    fn missing(&self) -> String {
        (self.what)()
    }
}

/// How long a wait may last.
#[derive(Debug, Clone, Copy)]
pub struct WaitLimits {
    /// A wait this long is reported on stderr (and again each time as long again passes).
    pub warn_after: Duration,
    /// A wait this long is an error: the peer is taken to be gone.
    pub give_up: Duration,
    pub strategy: WaitStrategy,
    /// With [`WaitStrategy::Hybrid`]: how long to poll before blocking.
    pub spin_budget: Duration,
    /// The longest a block lasts before the inputs are looked at again ([`WAIT_SLICE`]; shorter
    /// for a waiter nobody notifies).
    pub slice: Duration,
}

/// Blocks until what a participant needs has arrived.
pub struct Waiter<'a> {
    who: &'a str,
    block: &'a dyn Block,
    stop: &'a AtomicBool,
    limits: WaitLimits,
    /// When the last wait ended, and how long before that the one before ended: with
    /// [`WaitStrategy::Hybrid`], inputs due far beyond the spin budget are waited for blocking
    /// (between the ticks of a paced run), sooner ones spinning first (a fast run).
    last_ready: Cell<Option<Instant>>,
    gap: Cell<Option<Duration>>,
}

impl<'a> Waiter<'a> {
    pub fn new(
        who: &'a str,
        block: &'a dyn Block,
        stop: &'a AtomicBool,
        limits: WaitLimits,
    ) -> Self {
        Self {
            who,
            block,
            stop,
            limits,
            last_ready: Cell::new(None),
            gap: Cell::new(None),
        }
    }

    /// Whether a hybrid wait that started at `start` should spin first: not when the inputs,
    /// due one gap after the last ones, are further off than [`IDLE_BUDGETS`] spin budgets (a
    /// paced run between its ticks). Nearer, the tick is under way or the run is fast: spinning
    /// the budget may catch them.
    fn due_soon(&self, start: Instant) -> bool {
        match (self.last_ready.get(), self.gap.get()) {
            (Some(last), Some(gap)) => last + gap <= start + self.limits.spin_budget * IDLE_BUDGETS,
            _ => true,
        }
    }

    /// How long from `now` until inputs due one gap after the last ones (zero when they are
    /// due, or nothing has come yet).
    fn due_in(&self, now: Instant) -> Duration {
        match (self.last_ready.get(), self.gap.get()) {
            (Some(last), Some(gap)) => (last + gap).saturating_duration_since(now),
            _ => Duration::ZERO,
        }
    }

    fn ready_at(&self, now: Instant) {
        if let Some(last) = self.last_ready.get() {
            self.gap.set(Some(now - last));
        }
        self.last_ready.set(Some(now));
    }

    /// Looks at `awaited` until it is ready, blocking on the wake-up event in between. Returns
    /// how long it waited.
    pub fn until(&self, awaited: &mut dyn Awaited) -> Result<Duration, RuntimeError> {
        self.wait(awaited, false, true)
    }

    /// [`Waiter::until`] without the reports of a long wait, for the first tick of a run: it
    /// comes once every participant has started, which takes a big team a while, and the clock
    /// names whoever has not said READY. The give-up time still applies.
    pub fn until_started(&self, awaited: &mut dyn Awaited) -> Result<Duration, RuntimeError> {
        self.wait(awaited, false, false)
    }

    /// [`Waiter::until`] for the inputs of the next tick: with `due`, a poller nobody wakes
    /// (the recorder) first sleeps until they are due, one gap after the last ones came (a
    /// paced run's next tick), instead of looking every [`RECORDER_POLL`] or so from now on.
    /// Only for a poller that nobody waits for meanwhile (the recorder: while it stands in for
    /// nobody and brings nobody back).
    pub fn until_next(
        &self,
        awaited: &mut dyn Awaited,
        due: bool,
    ) -> Result<Duration, RuntimeError> {
        self.wait(awaited, due, true)
    }

    fn wait(
        &self,
        awaited: &mut dyn Awaited,
        mut due: bool,
        warn: bool,
    ) -> Result<Duration, RuntimeError> {
        let start = Instant::now();
        let mut next_warning = self.limits.warn_after;
        let mut slice = self.limits.slice;
        let may_spin = match self.limits.strategy {
            WaitStrategy::Spin => true,
            WaitStrategy::Hybrid => self.due_soon(start),
            WaitStrategy::Block => false,
        };
        loop {
            if awaited.ready()? {
                let now = Instant::now();
                self.ready_at(now);
                return Ok(now - start);
            }
            if self.stop.load(Ordering::Relaxed) {
                return Err(RuntimeError::Stopped);
            }
            let waited = start.elapsed();
            if waited >= self.limits.give_up {
                return Err(RuntimeError::Timeout {
                    what: awaited.missing(),
                    after: waited,
                });
            }
            if warn && waited >= next_warning {
                crate::say_note(format_args!(
                    "{}: still waiting for {} after {:.1?}",
                    self.who,
                    awaited.missing(),
                    waited
                ));
                next_warning += self.limits.warn_after;
            }
            let spin = may_spin
                && (self.limits.strategy == WaitStrategy::Spin || waited < self.limits.spin_budget);
            if spin {
                std::thread::yield_now();
                continue;
            }
            if slice < WAIT_SLICE {
                // a poller nobody wakes: a plain sleep (an event wait counts in whole
                // milliseconds), longer each time nothing has come; for the next tick's
                // inputs, at first until they are due
                let nap = if std::mem::take(&mut due) {
                    self.due_in(Instant::now()).clamp(slice, RECORDER_POLL_MAX)
                } else {
                    slice
                };
                std::thread::sleep(nap);
                slice = (slice * 2).min(RECORDER_POLL_MAX);
            } else {
                self.block.block(slice.min(self.limits.give_up - waited))?;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{Ack, Header};

    /// Hands out its queue; `in_place` writes a payload over one of the same type in the slot,
    /// as the iceoryx2 subscription does.
    struct Queue {
        queue: std::collections::VecDeque<Message>,
        in_place: bool,
    }

    impl Source for Queue {
        fn next(&mut self) -> Result<Option<Message>, RuntimeError> {
            Ok(self.queue.pop_front())
        }

        fn next_into(&mut self, slot: &mut Option<Message>) -> Result<bool, RuntimeError> {
            match (self.queue.pop_front(), self.in_place) {
                (Some(m), true) => m.copy_into(slot),
                (m, _) => *slot = m,
            }
            Ok(slot.is_some())
        }
    }

    const RUN: u64 = 7;

    fn ack(run_id: u64, tick: u64, participant: u32) -> Message {
        Message::Ack(Ack {
            header: Header::new(run_id, tick),
            participant,
            rejected: 0,
            compute_ns: 0,
            wait_ns: 0,
        })
    }

    fn input(messages: Vec<Message>, in_place: bool) -> Input {
        let queue = messages.into();
        Input::new(Box::new(Queue { queue, in_place }), RUN)
    }

    fn who(slot: &Option<Message>) -> Option<(u64, u32)> {
        match slot {
            Some(Message::Ack(a)) => Some((a.header.tick, a.participant)),
            _ => None,
        }
    }

    #[test]
    fn an_input_fills_a_slot_with_its_tick_only_and_keeps_later_ticks() {
        for in_place in [false, true] {
            let mut i = input(
                vec![
                    ack(RUN + 1, 5, 0),
                    ack(RUN, 3, 1),
                    ack(RUN, 6, 2),
                    ack(RUN, 5, 3),
                ],
                in_place,
            );
            let mut slot = None;
            assert!(i.fill(&mut slot, 5).unwrap());
            assert_eq!(who(&slot), Some((5, 3)), "in place: {in_place}");
            // another run's and tick 3's are thrown away
            assert_eq!(i.rejected, 2);
            // a filled slot is left as it is
            assert!(i.fill(&mut slot, 6).unwrap());
            assert_eq!(who(&slot), Some((5, 3)));
            // tick 6 was kept for its turn
            let mut slot = None;
            assert!(i.fill(&mut slot, 6).unwrap());
            assert_eq!(who(&slot), Some((6, 2)));
            // nothing of tick 7 yet: the slot stays empty, whatever was read on the way
            let mut i = input(vec![ack(RUN, 2, 0), ack(RUN + 1, 7, 1)], in_place);
            let mut slot = None;
            assert!(!i.fill(&mut slot, 7).unwrap());
            assert_eq!(slot, None);
            assert_eq!(i.rejected, 2);
        }
    }

    #[test]
    fn an_input_drains_what_it_took_in_first_then_the_transport() {
        for in_place in [false, true] {
            let mut i = input(vec![ack(RUN, 1, 0), ack(RUN + 1, 1, 1)], in_place);
            i.take_in().unwrap();
            assert_eq!(i.rejected, 1);
            let mut i2 = input(vec![ack(RUN, 2, 2), ack(RUN, 3, 3)], in_place);
            std::mem::swap(&mut i.source, &mut i2.source);
            let mut seen = Vec::new();
            i.drain(|m| seen.push(who(&Some(m.clone())))).unwrap();
            assert_eq!(seen, [Some((1, 0)), Some((2, 2)), Some((3, 3))]);
            let mut slot = None;
            assert!(!i.fill(&mut slot, 1).unwrap());
        }
    }

    struct NoWakeUps;

    impl Block for NoWakeUps {
        fn block(&self, _: Duration) -> Result<(), RuntimeError> {
            panic!("a poller nobody wakes blocked on its event")
        }
    }

    #[test]
    fn a_poller_nobody_wakes_sleeps_until_the_next_tick_is_due() {
        let stop = AtomicBool::new(false);
        let limits = WaitLimits {
            warn_after: Duration::from_secs(60),
            give_up: Duration::from_secs(60),
            strategy: WaitStrategy::Block,
            spin_budget: Duration::ZERO,
            slice: RECORDER_POLL,
        };
        let waiter = Waiter::new("recorder", &NoWakeUps, &stop, limits);
        let gap = Duration::from_millis(12);
        // two ticks one gap apart, as in a paced run
        let now = || Until {
            what: String::new,
            ready: || Ok(true),
        };
        waiter.until(&mut now()).unwrap();
        std::thread::sleep(gap);
        waiter.until(&mut now()).unwrap();
        let due = Instant::now() + gap - Duration::from_millis(1);
        let mut looks = 0;
        let mut at_due = Until {
            what: String::new,
            ready: || {
                looks += 1;
                Ok(Instant::now() >= due)
            },
        };
        waiter.until_next(&mut at_due, true).unwrap();
        // it looked, slept until the tick was due, and looked again (every RECORDER_POLL,
        // twice as long each time, it would have looked 5 times or more)
        assert!(looks <= 3, "{looks} looks");
    }
}
