//! Fault injection: the `--fault`s of a run go out when the recorder reaches their tick, and
//! a stopped participant is continued when its stop has lasted as long as asked.

use crate::run::faults::{FaultKind, FaultRecord, FaultSpec, Outcome};
use crate::run::supervisor::Supervisor;
use formation_tasks::Role;
use nix::sys::signal::Signal;
use std::collections::HashMap;
use std::time::{Duration, Instant};

pub struct Injector {
    /// Kills and stops, each with whether it went out.
    faults: Vec<(FaultSpec, bool)>,
    /// Stopped participants: when to continue them, and their fault record.
    conts: Vec<(Role, Instant, usize)>,
    /// Injected kills not yet seen: when they went out, and their fault record.
    kills: HashMap<Role, (Instant, usize)>,
}

impl Injector {
    /// The injector of `faults`; each delay (which its participant applies itself) gets its
    /// record in `records` at once.
    pub fn new(faults: Vec<FaultSpec>, records: &mut Vec<FaultRecord>) -> Self {
        for f in faults.iter().filter(|f| !f.is_signal()) {
            let mut r = FaultRecord::new(FaultKind::Delay, f.target, true, Some(f.tick));
            r.outcome = Outcome::Delayed;
            records.push(r);
        }
        Self {
            faults: faults
                .into_iter()
                .filter(FaultSpec::is_signal)
                .map(|f| (f, false))
                .collect(),
            conts: Vec::new(),
            kills: HashMap::new(),
        }
    }

    /// Whether a kill or stop of tick `k` or before has not gone out yet.
    pub fn due(&self, k: u64) -> bool {
        self.faults.iter().any(|(f, done)| !*done && f.tick <= k)
    }

    /// Whether a stop is still to end.
    pub fn stopping(&self) -> bool {
        !self.conts.is_empty()
    }

    /// Sends the faults of ticks up to `k` that have not gone out yet.
    pub fn inject(&mut self, k: u64, supervisor: &mut Supervisor, records: &mut Vec<FaultRecord>) {
        for (f, done) in &mut self.faults {
            if *done || f.tick > k {
                continue;
            }
            *done = true;
            let mut record = FaultRecord::new(f.kind, f.target, true, Some(k));
            match f.kind {
                FaultKind::Kill => {
                    tracing::info!("injecting SIGKILL into {} at tick {k}", f.target.name());
                    if supervisor.signal(f.target, Signal::SIGKILL) {
                        self.kills.insert(f.target, (Instant::now(), records.len()));
                    } else {
                        record.outcome = Outcome::FinishedBeforeIt;
                    }
                }
                FaultKind::Stop => {
                    tracing::info!("injecting SIGSTOP into {} at tick {k}", f.target.name());
                    if supervisor.signal(f.target, Signal::SIGSTOP) {
                        // checked at parse time: finite and at most an hour
                        let length = Duration::try_from_secs_f64(f.length_s.unwrap_or(0.0))
                            .unwrap_or_default();
                        self.conts
                            .push((f.target, Instant::now() + length, records.len()));
                    } else {
                        record.outcome = Outcome::FinishedBeforeIt;
                    }
                }
                FaultKind::Delay => {}
            }
            records.push(record);
        }
    }

    /// Sends `fault` now, at tick `k` (a live fault): a kill or stop as a `--fault` of tick `k`
    /// would go out; a delay is handed back to its caller to set (ms, from `k`, ticks), with
    /// its record. The index of its record.
    pub fn inject_now(
        &mut self,
        mut fault: FaultSpec,
        k: u64,
        supervisor: &mut Supervisor,
        records: &mut Vec<FaultRecord>,
    ) -> usize {
        fault.tick = k;
        if fault.is_signal() {
            self.faults.push((fault, false));
            self.inject(k, supervisor, records);
        } else {
            let mut r = FaultRecord::new(FaultKind::Delay, fault.target, true, Some(k));
            r.outcome = Outcome::Delayed;
            records.push(r);
        }
        records.len() - 1
    }

    /// Ends `role`'s stop now, at tick `k`; the index of the stop's record, or `None` if it is
    /// not stopped.
    pub fn continue_now(
        &mut self,
        role: Role,
        k: u64,
        supervisor: &mut Supervisor,
        records: &mut [FaultRecord],
    ) -> Option<usize> {
        let i = self.conts.iter().position(|(r, _, _)| *r == role)?;
        let (_, _, record) = self.conts.remove(i);
        supervisor.signal(role, Signal::SIGCONT);
        records[record].tick_detected = Some(k);
        records[record].tick_recovered = Some(k);
        records[record].outcome = Outcome::Continued;
        Some(record)
    }

    /// Continues the stopped participants whose time has come. A stopped participant is slow,
    /// not dead: the run waited and goes on at the tick it stopped in (the clock's stalls say
    /// for how long).
    pub fn continue_stopped(
        &mut self,
        k: u64,
        supervisor: &mut Supervisor,
        records: &mut [FaultRecord],
    ) {
        let now = Instant::now();
        self.conts.retain(|(role, at, record)| {
            if now < *at {
                return true;
            }
            supervisor.signal(*role, Signal::SIGCONT);
            records[*record].tick_detected = Some(k);
            records[*record].tick_recovered = Some(k);
            records[*record].outcome = Outcome::Continued;
            false
        });
    }

    /// `role` died at tick `k`: a stop of it still to end has nothing left to continue (the run
    /// need not wait for its time).
    pub fn died(&mut self, role: Role, k: u64, records: &mut [FaultRecord]) {
        self.conts.retain(|(r, _, record)| {
            if *r != role {
                return true;
            }
            records[*record].tick_detected = Some(k);
            records[*record].outcome = Outcome::DiedWhileStopped;
            false
        });
    }

    /// Whether a kill of `role` this injector sent has not been seen to land yet.
    pub fn killing(&self, role: Role) -> bool {
        self.kills.contains_key(&role)
    }

    /// Whether `role` is stopped by a stop this injector sent.
    pub fn stopped(&self, role: Role) -> bool {
        self.conts.iter().any(|(r, _, _)| *r == role)
    }

    /// The record of a kill of `role` this injector sent, with how long ago it went out.
    pub fn take_kill(&mut self, role: Role) -> Option<(Duration, usize)> {
        self.kills
            .remove(&role)
            .map(|(at, record)| (at.elapsed(), record))
    }
}
