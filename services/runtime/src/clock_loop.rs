//! The clock's side of the lockstep: it publishes Tick{k}, waits at a [`Barrier`] until every
//! participant has acked k, and in real-time mode paces ticks to the wall clock. The barrier
//! also says who held a stalled tick: of those still missing when it stalled, the one furthest
//! upstream in the tick graph ([`formation_tasks::graph::Graph::depth`]), since the others waited for it.

use super::ports::{Awaited, Input, Waiter};
use super::report::{ClockReport, ParticipantReport, Percentiles, Stall};
use super::session::CpuMeter;
use super::transport::Transport;
use super::{RuntimeError, Session};
use formation_tasks::participants::Clock;
use formation_tasks::state::{decode, encode};
use formation_tasks::Role;
use hdrhistogram::Histogram;
use ipc_types::{Ack, Header, Message, Payload, Tick, READY};
use std::io::Write;
use std::time::{Duration, Instant};

/// A tick slower than this is a stall: the clock logs which participant held it.
pub const STALL: Duration = Duration::from_millis(50);
/// How many stalls clock.json lists one by one.
const MAX_STALLS: usize = 1000;
/// How often status.json is written for `formation ps`.
const STATUS_EVERY: Duration = Duration::from_millis(250);

/// The acks the clock waits for before the next tick: who has acked how far, when the ack that
/// counts for this tick came, and who came last. An acker with a window (the recorder) need
/// only have acked that many ticks before.
#[derive(Debug)]
pub struct Barrier {
    /// Depth of each acker in the tick graph, by ack index.
    depth: Vec<u32>,
    /// Ticks each acker may be behind.
    window: Vec<u64>,
    /// The tick each acker must have acked (none: nothing yet).
    need: Vec<Option<u64>>,
    /// The last tick each acker acked.
    acked: Vec<Option<u64>>,
    arrived: Vec<Option<Instant>>,
    last: usize,
}

impl Barrier {
    /// A barrier for ackers of these depths and windows.
    pub fn new(depth: Vec<u32>, window: Vec<u64>) -> Self {
        let n = depth.len();
        Self {
            depth,
            window,
            need: vec![None; n],
            acked: vec![None; n],
            arrived: vec![None; n],
            last: 0,
        }
    }

    fn satisfied(&self, i: usize) -> bool {
        match self.need[i] {
            None => true,
            Some(t) => self.acked[i].is_some_and(|a| a >= t),
        }
    }

    /// Waits, from now on, until every acker has acked `tick` less its window.
    pub fn begin(&mut self, tick: u64) {
        for i in 0..self.need.len() {
            let w = self.window.get(i).copied().unwrap_or(0);
            self.need[i] = tick.checked_sub(w);
        }
        self.reset();
    }

    /// Waits until every acker has acked `tick`, the recorder too (before a tick it must be
    /// in step for, and after the last).
    pub fn begin_all(&mut self, tick: u64) {
        self.need.iter_mut().for_each(|n| *n = Some(tick));
        self.reset();
    }

    fn reset(&mut self) {
        let now = Instant::now();
        for i in 0..self.arrived.len() {
            // who is already far enough counts as there from the start
            self.arrived[i] = self.satisfied(i).then_some(now);
        }
    }

    /// Takes an ack that arrived `at`; says whether it is new (a tick its participant had not
    /// acked yet). Acks come in tick order from each participant.
    pub fn take(&mut self, a: Ack, at: Instant) -> bool {
        let i = a.participant as usize;
        let k = a.header.tick;
        if k == READY || i >= self.acked.len() || self.acked[i].is_some_and(|t| t >= k) {
            return false;
        }
        self.acked[i] = Some(k);
        if self.arrived[i].is_none() && self.satisfied(i) {
            self.arrived[i] = Some(at);
            self.last = i;
        }
        true
    }

    pub fn complete(&self) -> bool {
        self.arrived.iter().all(Option::is_some)
    }

    /// Ack indices still missing.
    pub fn missing(&self) -> impl Iterator<Item = usize> + '_ {
        self.arrived
            .iter()
            .enumerate()
            .filter(|(_, a)| a.is_none())
            .map(|(i, _)| i)
    }

    /// The ack index that came last.
    pub fn last(&self) -> usize {
        self.last
    }

    /// Who held a tick published at `sent` that took longer than `stall`: of the acks that
    /// came after the stall began, the one furthest upstream (then the earliest); the last to
    /// ack if none did.
    pub fn holder(&self, sent: Instant, stall: Duration) -> usize {
        self.arrived
            .iter()
            .enumerate()
            .filter_map(|(i, a)| {
                a.filter(|t| *t >= sent + stall)
                    .map(|t| (self.depth.get(i).copied().unwrap_or(u32::MAX), t, i))
            })
            .min()
            .map_or(self.last, |(_, _, i)| i)
    }
}

/// Sleeps to shortly before `slot`, then yields until it.
fn pace_to(slot: Instant, spin: Duration) {
    let now = Instant::now();
    if slot > now + spin {
        std::thread::sleep(slot - now - spin);
    }
    while Instant::now() < slot {
        std::thread::yield_now();
    }
}

fn histogram() -> Result<Histogram<u64>, RuntimeError> {
    Histogram::new(3).map_err(|e| RuntimeError::Report(format!("histogram: {e}")))
}

/// How the clock paces: as fast as the chain allows, or `speedup` times real time spinning
/// the last `spin` before each slot.
#[derive(Debug, Clone)]
pub struct Pacing {
    pub speedup: Option<f64>,
    pub spin: Duration,
    /// Ticks that start only once every acker, the recorder too, has acked the tick before.
    pub sync_at: std::collections::BTreeSet<u64>,
    /// Resumed, it still waits for everyone's READY before its first tick: a fork's clock,
    /// started with the others (a clock restarted mid-run finds everyone long since ready).
    pub await_ready: bool,
}

/// What the clock measures over the run, per participant and per tick.
struct Measures {
    names: Vec<String>,
    latency: Histogram<u64>,
    lateness: Histogram<u64>,
    report: ClockReport,
    per: Vec<ParticipantReport>,
    last_tick: Vec<Option<u64>>,
    /// Where each stall is written as it happens ([`RunDir::stalls_file`](super::RunDir)).
    stalls_file: Option<std::fs::File>,
}

impl Measures {
    fn ack(&mut self, a: &Ack) {
        let i = a.participant as usize;
        if let Some(p) = self.per.get_mut(i) {
            p.compute_ns_mean += a.compute_ns as f64;
            p.wait_ns_mean += a.wait_ns as f64;
            p.rejected = u64::from(a.rejected);
            self.last_tick[i] = Some(a.header.tick);
        }
    }

    /// A tick complete `done` after it was `sent`, `slot` its real-time slot.
    fn tick(
        &mut self,
        k: u64,
        barrier: &Barrier,
        sent: Instant,
        done: Instant,
        slot: Option<(Instant, Duration)>,
    ) {
        let _ = self.latency.record((done - sent).as_nanos() as u64);
        let last = barrier.last();
        self.per[last].last_to_ack += 1;
        if done - sent > STALL {
            let holder = barrier.holder(sent, STALL);
            let stall = Stall {
                tick: k,
                participant: self.names[holder].clone(),
                ms: (done - sent).as_secs_f64() * 1e3,
            };
            crate::say_note(format_args!("clock: {stall}"));
            if let Some(file) = &mut self.stalls_file {
                // one line in one write; a clock restarted after this reads it back
                if let Ok(mut line) = serde_json::to_string(&stall) {
                    line.push('\n');
                    let _ = file.write_all(line.as_bytes());
                }
            }
            self.stall(stall);
        }
        if let Some((slot, period)) = slot {
            if done > slot + period {
                self.report.deadline_misses += 1;
                self.per[last].late_ticks += 1;
            }
        }
    }

    /// Counts a stall against the participant that held it.
    fn stall(&mut self, stall: Stall) {
        if let Some(i) = self.names.iter().position(|n| *n == stall.participant) {
            self.per[i].held_ticks += 1;
            self.per[i].held_ms += stall.ms;
        }
        if self.report.stalls.len() < MAX_STALLS {
            self.report.stalls.push(stall);
        }
    }

    /// Takes in the stalls an earlier clock of this run wrote before it died, and from now on
    /// writes each new one to `path` too.
    fn keep_stalls_in(&mut self, path: &std::path::Path, resumed: bool) {
        if resumed {
            let earlier = std::fs::read_to_string(path).unwrap_or_default();
            for stall in Stall::parse_lines(&earlier) {
                self.stall(stall);
            }
        }
        self.stalls_file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .ok();
    }

    fn finish(mut self, paced: bool) -> ClockReport {
        let ticks = self.report.ticks.max(1) as f64;
        for (name, mut p) in self.names.iter().zip(self.per) {
            p.compute_ns_mean /= ticks;
            p.wait_ns_mean /= ticks;
            self.report.participants.insert(name.clone(), p);
        }
        self.report.tick_latency = Percentiles::of(&self.latency);
        self.report.lateness = paced.then(|| Percentiles::of(&self.lateness));
        self.report
    }
}

/// Every acker's READY, as they come (an ack of a tick goes to the barrier).
struct Readies<'a> {
    acks: &'a mut Input,
    barrier: &'a mut Barrier,
    names: &'a [String],
    ready: Vec<bool>,
}

impl Awaited for Readies<'_> {
    fn ready(&mut self) -> Result<bool, RuntimeError> {
        let (barrier, ready) = (&mut *self.barrier, &mut self.ready);
        self.acks.drain(|msg| {
            if let Message::Ack(a) = msg {
                if a.header.tick != READY {
                    barrier.take(*a, Instant::now());
                } else if let Some(r) = ready.get_mut(a.participant as usize) {
                    *r = true;
                }
            }
        })?;
        Ok(ready.iter().all(|r| *r))
    }

    fn missing(&self) -> String {
        let who: Vec<&str> = self
            .names
            .iter()
            .zip(&self.ready)
            .filter(|(_, r)| !**r)
            .map(|(n, _)| n.as_str())
            .collect();
        format!("READY from {}", who.join(", "))
    }
}

/// The acks of tick `k` at the barrier, as they come, and those that were new.
struct TickAcks<'a> {
    acks: &'a mut Input,
    barrier: &'a mut Barrier,
    names: &'a [String],
    k: u64,
    taken: Vec<Ack>,
    /// Called while the barrier stays shut, every [`STATUS_EVERY`] (status.json says who the
    /// run waits for).
    slow: Option<&'a mut dyn FnMut(&Barrier)>,
    since: Instant,
}

impl Awaited for TickAcks<'_> {
    fn ready(&mut self) -> Result<bool, RuntimeError> {
        let (barrier, taken) = (&mut *self.barrier, &mut self.taken);
        self.acks.drain(|msg| {
            if let Message::Ack(a) = msg {
                if barrier.take(*a, Instant::now()) {
                    taken.push(*a);
                }
            }
        })?;
        let complete = barrier.complete();
        if let (false, Some(slow)) = (complete, self.slow.as_mut()) {
            if self.since.elapsed() > STATUS_EVERY {
                self.since = Instant::now();
                slow(barrier);
            }
        }
        Ok(complete)
    }

    fn missing(&self) -> String {
        let who: Vec<&str> = self
            .barrier
            .missing()
            .map(|i| self.names[i].as_str())
            .collect();
        format!("the acks of tick {} from {}", self.k, who.join(", "))
    }
}

/// Waits until every acker has said READY (an ack of a tick already goes to the barrier).
fn wait_ready(
    waiter: &Waiter<'_>,
    acks: &mut Input,
    barrier: &mut Barrier,
    names: &[String],
) -> Result<(), RuntimeError> {
    let ready = vec![false; names.len()];
    waiter.until(&mut Readies {
        acks,
        barrier,
        names,
        ready,
    })?;
    Ok(())
}

/// Waits at the barrier (begun for tick `k`) until it opens, calling `slow` now and then while
/// it stays shut; returns the new acks.
fn await_acks<'a>(
    waiter: &Waiter<'_>,
    acks: &'a mut Input,
    barrier: &'a mut Barrier,
    names: &'a [String],
    k: u64,
    slow: Option<&'a mut dyn FnMut(&Barrier)>,
) -> Result<Vec<Ack>, RuntimeError> {
    let mut awaited = TickAcks {
        acks,
        barrier,
        names,
        k,
        taken: Vec::new(),
        slow,
        since: Instant::now(),
    };
    waiter.until(&mut awaited)?;
    Ok(awaited.taken)
}

/// The clock of the session's run: every tick, then clock.json.
pub fn serve<Tr: Transport>(session: Session<Tr>, pacing: Pacing) -> Result<(), RuntimeError> {
    let mut run = ClockRun::open(&session, pacing)?;
    // the orchestrator starts the others once this line is out: our subscriber now exists
    // (an orchestrator that is gone has nobody to start)
    let mut stdout = std::io::stdout();
    let _ = writeln!(stdout, "ready").and_then(|_| stdout.flush());
    let mut cpu = CpuMeter::default();
    session.with_waiter(|waiter| run.all_ticks(waiter, &mut cpu))?;
    cpu.write(&session.dir, "clock", run.last.unwrap_or(0));
    let report = run.measures.finish(run.period.is_some());
    let json =
        serde_json::to_string_pretty(&report).map_err(|e| RuntimeError::Report(e.to_string()))?;
    std::fs::write(session.dir.clock_file(), json)?;
    Ok(())
}

/// The clock as it ticks: its task, its ports, its barrier and what it measures.
struct ClockRun<'s, Tr: Transport> {
    session: &'s Session<Tr>,
    clock: Clock,
    acks: Input,
    tick_out: Box<dyn super::transport::Sink>,
    barrier: Barrier,
    measures: Measures,
    pacing: Pacing,
    /// The wall time between two ticks, in a paced run.
    period: Option<Duration>,
    last_status: Instant,
    /// The last tick it completed.
    last: Option<u64>,
}

impl<'s, Tr: Transport> ClockRun<'s, Tr> {
    fn open(session: &'s Session<Tr>, pacing: Pacing) -> Result<Self, RuntimeError> {
        let graph = &session.graph;
        let ackers = graph.ackers().to_vec();
        let stream = |p, what: &str| {
            graph
                .find(p, None)
                .ok_or_else(|| RuntimeError::NoStream(what.into()))
        };
        let acks = session.input(stream(Payload::Ack, "ack")?)?;
        let tick_out = session.output(stream(Payload::Tick, "tick")?)?;
        let s = &session.scenario;
        let mut clock = Clock::new(session.dir.run_id, s.dt, s.ticks());
        // restarted: continue with the tick after the last one completed
        if let Some(r) = &session.resume {
            clock.resume(decode(&r.state)?);
        }
        let period = pacing
            .speedup
            .map(|speedup| Duration::from_secs_f64(s.dt / speedup.max(1e-6)));
        if period.is_some() {
            // the default slack of 50 µs would make every sleep overshoot by as much
            let _ = nix::sys::prctl::set_timerslack(1);
        }
        let mut measures = Measures {
            latency: histogram()?,
            lateness: histogram()?,
            report: ClockReport {
                ticks: clock.ticks(),
                pacing: if period.is_some() { "realtime" } else { "fast" }.into(),
                speedup: pacing.speedup,
                ..Default::default()
            },
            per: vec![ParticipantReport::default(); ackers.len()],
            last_tick: vec![None; ackers.len()],
            names: ackers.iter().map(Role::name).collect(),
            stalls_file: None,
        };
        measures.keep_stalls_in(&session.dir.stalls_file(), session.resume.is_some());
        let barrier = Barrier::new(
            ackers.iter().map(|r| graph.depth(*r)).collect(),
            ackers.iter().map(|r| graph.ack_window(*r)).collect(),
        );
        Ok(Self {
            session,
            clock,
            acks,
            tick_out,
            barrier,
            measures,
            pacing,
            period,
            last_status: Instant::now(),
            last: None,
        })
    }

    /// Every tick of the run (from the one after a restart's snapshot), then the recorder's
    /// last acks.
    fn all_ticks(&mut self, waiter: &Waiter<'_>, cpu: &mut CpuMeter) -> Result<(), RuntimeError> {
        let session = self.session;
        // a restarted clock finds everyone long since ready (a fork's does not)
        if session.resume.is_none() || self.pacing.await_ready {
            let names = &self.measures.names;
            wait_ready(waiter, &mut self.acks, &mut self.barrier, names)?;
            // a fork's first tick goes out once every participant has been handed what it takes
            // from the tick before: the orchestrator acks that tick for the recorder then (and
            // for the others at once), and the wait is the start's, no stall of the first tick
            if let (true, Some(before)) =
                (self.pacing.await_ready, session.first_tick().checked_sub(1))
            {
                self.barrier.begin_all(before);
                self.await_acks(waiter, before)?;
            }
            // before Tick{0}: a passive subscriber that finds no such file once it has
            // subscribed is owed every tick from 0 (docs/ipc.md)
            std::fs::write(session.dir.started_file(), b"")?;
        }
        // tick k's slot is t0 + k·period: a restarted clock's first tick is due now
        let first = session.first_tick();
        let now = Instant::now();
        let t0 = self
            .period
            .and_then(|p| now.checked_sub(p.mul_f64(first as f64)))
            .unwrap_or(now);
        while let Some(tick) = self.clock.step() {
            self.tick(waiter, tick, t0)?;
            cpu.ticked(tick.header.tick);
        }
        self.measures.report.wall_time_s = t0.elapsed().as_secs_f64();
        // the recorder's last acks, for its figures in clock.json (a clock restarted after
        // the last tick has none to wait for)
        if let Some(last) = self.last {
            self.barrier.begin_all(last);
            self.await_acks(waiter, last)?;
        }
        Ok(())
    }

    /// Tick `tick`: paced to its slot, published, every ack of it awaited, measured.
    fn tick(&mut self, waiter: &Waiter<'_>, tick: Tick, t0: Instant) -> Result<(), RuntimeError> {
        let session = self.session;
        let k = tick.header.tick;
        let _ = session.injected_delay(k);
        let slot = self.period.map(|p| t0 + p.mul_f64(k as f64));
        if let Some(slot) = slot {
            pace_to(slot, self.pacing.spin);
            let late = Instant::now().saturating_duration_since(slot);
            let _ = self.measures.lateness.record(late.as_nanos() as u64);
        }
        let sent = Instant::now();
        self.tick_out.send(&Message::Tick(Tick {
            header: Header::new(session.dir.run_id, k),
            ..tick
        }))?;
        if self.pacing.sync_at.contains(&(k + 1)) {
            self.barrier.begin_all(k);
        } else {
            self.barrier.begin(k);
        }
        self.await_acks(waiter, k)?;
        session.send_snapshot(k, &encode(self.clock.state())?)?;
        let done = Instant::now();
        let paced = slot.zip(self.period);
        self.measures.tick(k, &self.barrier, sent, done, paced);
        if self.last_status.elapsed() > STATUS_EVERY || tick.last == 1 {
            self.last_status = Instant::now();
            write_status(session, &self.measures, k, &[]);
        }
        self.last = Some(k);
        Ok(())
    }

    /// Waits at the barrier (begun for tick `k`) and counts the acks that were new; while it
    /// stays shut, status.json says who the run waits for.
    fn await_acks(&mut self, waiter: &Waiter<'_>, k: u64) -> Result<(), RuntimeError> {
        let (session, measures) = (self.session, &self.measures);
        let mut slow = |b: &Barrier| {
            let waiting: Vec<&str> = b.missing().map(|i| measures.names[i].as_str()).collect();
            write_status(session, measures, k.saturating_sub(1), &waiting);
        };
        let names = &self.measures.names;
        let taken = await_acks(
            waiter,
            &mut self.acks,
            &mut self.barrier,
            names,
            k,
            Some(&mut slow),
        )?;
        for a in &taken {
            self.measures.ack(a);
        }
        Ok(())
    }
}

/// status.json: each participant's last acked tick, mean compute and wait time so far, and
/// late ticks, for `formation ps`; and while a tick stalls, whose acks it waits for.
fn write_status<Tr: Transport>(session: &Session<Tr>, m: &Measures, tick: u64, waiting: &[&str]) {
    let n = (tick + 1) as f64;
    let participants: serde_json::Map<String, serde_json::Value> = m
        .names
        .iter()
        .zip(&m.last_tick)
        .zip(&m.per)
        .map(|((name, t), p)| {
            let v = serde_json::json!({
                "tick": t,
                "compute_ns_mean": p.compute_ns_mean / n,
                "wait_ns_mean": p.wait_ns_mean / n,
                "late_ticks": p.late_ticks,
                "rejected": p.rejected,
            });
            (name.clone(), v)
        })
        .collect();
    let status = serde_json::json!({
        "tick": tick,
        "ticks": session.scenario.ticks(),
        "participants": participants,
        "waiting_for": waiting,
    });
    let path = session.dir.status_file();
    let tmp = path.with_extension("json.tmp");
    if std::fs::write(&tmp, status.to_string()).is_ok() {
        let _ = std::fs::rename(&tmp, &path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ack(participant: u32, tick: u64) -> Ack {
        Ack {
            header: Header::new(1, tick),
            participant,
            rejected: 0,
            compute_ns: 0,
            wait_ns: 0,
        }
    }

    #[test]
    fn a_barrier_opens_when_every_ack_of_its_tick_is_in() {
        let mut b = Barrier::new(vec![1, 2, 3], vec![0, 0, 0]);
        b.begin(5);
        let now = Instant::now();
        assert!(b.take(ack(0, 5), now));
        assert!(!b.take(ack(0, 5), now), "twice");
        assert!(b.take(ack(1, 4), now), "a tick past is new, but not enough");
        assert!(!b.take(ack(1, 3), now), "older than one already in");
        // an ack of a later tick counts for this one (a participant acks in order)
        assert!(b.take(ack(2, 6), now));
        assert!(!b.complete());
        assert_eq!(b.missing().collect::<Vec<_>>(), [1]);
        assert!(b.take(ack(1, 5), now));
        assert!(b.complete());
        assert_eq!(b.last(), 1);
        b.begin(6);
        assert_eq!(
            b.missing().collect::<Vec<_>>(),
            [0, 1],
            "tick 6 keeps participant 2's early ack"
        );
    }

    #[test]
    fn the_recorder_may_be_its_window_behind() {
        // world and RL ack every tick; the recorder (window 8) tick k − 8
        let mut b = Barrier::new(vec![1, 2, 3], vec![0, 0, 8]);
        let now = Instant::now();
        for k in 0..8 {
            b.begin(k);
            assert!(b.take(ack(0, k), now) && b.take(ack(1, k), now));
            assert!(b.complete(), "tick {k} needs nothing of the recorder yet");
        }
        b.begin(8);
        b.take(ack(0, 8), now);
        b.take(ack(1, 8), now);
        assert_eq!(
            b.missing().collect::<Vec<_>>(),
            [2],
            "tick 8 needs its ack of 0"
        );
        b.take(ack(2, 0), now);
        assert!(b.complete());
        b.begin(12);
        b.take(ack(0, 12), now);
        b.take(ack(1, 12), now);
        b.take(ack(2, 3), now);
        assert!(!b.complete());
        b.take(ack(2, 4), now);
        assert!(b.complete());
        // at the end everyone, the recorder too, must have acked the last tick
        b.begin_all(12);
        assert_eq!(b.missing().collect::<Vec<_>>(), [2]);
        b.take(ack(2, 12), now);
        assert!(b.complete());
    }

    #[test]
    fn the_holder_of_a_stall_is_the_missing_one_furthest_upstream() {
        // world (depth 1), RL (2), RF1 (3): RL was stopped; RF1, waiting for it, came after
        let mut b = Barrier::new(vec![1, 2, 3], vec![0, 0, 0]);
        b.begin(0);
        let sent = Instant::now();
        b.take(ack(0, 0), sent);
        b.take(ack(1, 0), sent + Duration::from_millis(2000));
        b.take(ack(2, 0), sent + Duration::from_millis(2001));
        assert_eq!(b.last(), 2);
        assert_eq!(b.holder(sent, STALL), 1);
    }
}
