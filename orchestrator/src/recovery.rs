//! Keeps a run going through faults with the `wait` policy: injects the `--fault`s when their
//! tick comes, notices a participant that died (whoever killed it), restarts it from its last
//! published snapshot, and hands it again the inputs of the tick it resumes at, which its
//! predecessor had consumed. Every participant is deterministic, so the run's bytes are those
//! of a run without faults.

use crate::faults::{FaultKind, FaultRecord, FaultSpec, Outcome};
use crate::launcher::Launcher;
use crate::supervisor::Supervisor;
use anyhow::{Context, Result};
use ipc_types::{names, Ack, Command, Diagnostics, Header, RobotState, Scan, Tick, VirtualState};
use nix::sys::signal::Signal;
use services::runtime::ports::Output;
use services::runtime::session::Resume;
use services::runtime::transport::Message;
use services::runtime::{Role, RuntimeError, Session};
use services::scenario::{Policy, Scenario};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::time::Instant;

/// One tick's messages, as the recorder gathered them.
#[derive(Debug, Clone, Default)]
pub struct TickMessages {
    /// RL, RF1 …
    pub states: Vec<Option<RobotState>>,
    pub commands: Vec<Option<Command>>,
    /// RV1 …
    pub virtuals: Vec<Option<VirtualState>>,
    /// RF1 …
    pub scans: Vec<Option<Scan>>,
    pub tick: Option<Tick>,
}

/// What the recorder has seen that a restart may need.
#[derive(Default)]
pub struct Memory {
    /// The last ticks gathered, oldest first; the last entry is the tick being gathered.
    pub ticks: VecDeque<(u64, TickMessages)>,
    /// Acks by tick (the last few ticks).
    pub acks: BTreeMap<u64, Vec<Ack>>,
    /// READY acks seen, by ack index (with those the recorder replayed itself, see
    /// [`Replayer::replayed_ready`]).
    pub ready: HashMap<u32, u32>,
    /// The last tick acked, by ack index.
    pub last_ack: HashMap<u32, u64>,
    /// Latest snapshot (tick, state) by participant name.
    pub snapshots: HashMap<String, (u64, Vec<u8>)>,
}

/// How many ticks of messages are kept for replay.
const KEEP: usize = 3;

impl Memory {
    pub fn note_ack(&mut self, a: Ack) {
        if a.header.tick == ipc_types::READY {
            *self.ready.entry(a.participant).or_insert(0) += 1;
            return;
        }
        let last = self.last_ack.entry(a.participant).or_insert(0);
        *last = (*last).max(a.header.tick);
        self.acks.entry(a.header.tick).or_default().push(a);
        while self.acks.len() > KEEP + 1 {
            self.acks.pop_first();
        }
    }

    /// Keeps the messages of tick `k` (called as they are gathered).
    pub fn keep(&mut self, k: u64, got: &TickMessages) {
        match self.ticks.back_mut() {
            Some((t, m)) if *t == k => *m = got.clone(),
            _ => self.ticks.push_back((k, got.clone())),
        }
        while self.ticks.len() > KEEP {
            self.ticks.pop_front();
        }
    }

    fn at(&self, k: u64) -> Option<&TickMessages> {
        self.ticks.iter().find(|(t, _)| *t == k).map(|(_, m)| m)
    }
}

/// A restarted participant on its way back.
struct Pending {
    role: Role,
    /// The first tick it steps.
    resume_tick: u64,
    detected: Instant,
    ready_before: i64,
    replayed: bool,
    record: usize,
    /// Times `progress` has looked at it.
    looks: u32,
}

/// Publishers the recorder uses to hand messages again to a restarted participant.
#[derive(Default)]
struct Replayer {
    states: HashMap<String, Output<RobotState>>,
    virtuals: HashMap<String, Output<VirtualState>>,
    scans: HashMap<String, Output<Scan>>,
    commands: HashMap<String, Output<Command>>,
    ticks: HashMap<String, Output<Tick>>,
    acks: HashMap<String, Output<Ack>>,
    /// READY acks replayed to a restarted clock, by ack index: the recorder reads them back
    /// too, and they do not mean that participant has started again.
    replayed_ready: HashMap<u32, i64>,
}

impl Replayer {
    /// READYs of participant `ix` that came from the participant itself.
    fn ready_count(&self, memory: &Memory, ix: u32) -> i64 {
        i64::from(memory.ready.get(&ix).copied().unwrap_or(0))
            - self.replayed_ready.get(&ix).copied().unwrap_or(0)
    }
}

fn send<T: Message>(
    outputs: &mut HashMap<String, Output<T>>,
    session: &Session,
    service: String,
    to: Role,
    message: T,
) -> Result<(), RuntimeError> {
    send_to(outputs, session, service, &[to], message)
}

fn send_to<T: Message>(
    outputs: &mut HashMap<String, Output<T>>,
    session: &Session,
    service: String,
    to: &[Role],
    message: T,
) -> Result<(), RuntimeError> {
    tracing::debug!(
        "replaying {service} tick {} to {:?}",
        message.header().tick,
        to
    );
    if !outputs.contains_key(&service) {
        let o = session.output::<T>(&service, to)?;
        outputs.insert(service.clone(), o);
    }
    match outputs.get(&service) {
        Some(o) => o.send(message),
        None => Ok(()),
    }
}

/// A participant the run goes on without (policy hold, brake or drop): the recorder stands in
/// for it, publishing a substitute output and its ack each tick.
struct Gone {
    role: Role,
    policy: Policy,
    record: usize,
    last_command: Option<Command>,
    last_virtual: Option<VirtualState>,
    /// The last tick stood in for.
    done: Option<u64>,
}

/// Acks `tick` on behalf of participant `ix` (one that died or is stood in for).
fn ack_for(out: &mut Replayer, session: &Session, ix: u32, tick: u64) -> Result<(), RuntimeError> {
    let ack = Ack {
        header: Header::new(session.dir.run_id, tick),
        participant: ix,
        rejected: 0,
        compute_ns: 0,
        wait_ns: 0,
    };
    send(
        &mut out.acks,
        session,
        names::ack(&session.dir.run),
        Role::Clock,
        ack,
    )
}

pub struct Recovery {
    roster: services::runtime::Roster,
    scenario: Scenario,
    gone: Vec<Gone>,
    faults: Vec<(FaultSpec, bool)>,
    /// Stopped participants: when to continue them, and their fault record.
    conts: Vec<(Role, Instant, usize)>,
    kills: HashMap<Role, (Instant, usize)>,
    pending: Vec<Pending>,
    replayer: Replayer,
    pub records: Vec<FaultRecord>,
}

impl Recovery {
    pub fn new(
        roster: services::runtime::Roster,
        scenario: &Scenario,
        faults: Vec<FaultSpec>,
    ) -> Self {
        let mut records = Vec::new();
        for f in faults.iter().filter(|f| f.kind == FaultKind::Delay) {
            let mut r = FaultRecord::new(FaultKind::Delay, f.target, true, Some(f.tick));
            r.outcome = Outcome::Delayed;
            records.push(r);
        }
        Self {
            roster,
            scenario: scenario.clone(),
            gone: Vec::new(),
            faults: faults
                .into_iter()
                .filter(|f| f.kind != FaultKind::Delay)
                .map(|f| (f, false))
                .collect(),
            conts: Vec::new(),
            kills: HashMap::new(),
            pending: Vec::new(),
            replayer: Replayer::default(),
            records,
        }
    }

    /// Whether nothing is under way: no restart waiting to catch up, no stop to end.
    pub fn idle(&self) -> bool {
        self.pending.is_empty() && self.conts.is_empty()
    }

    /// Faults still under way when the run ended keep the outcome `pending`.
    pub fn finish(&mut self) -> Vec<FaultRecord> {
        std::mem::take(&mut self.records)
    }

    /// Called whenever the recorder looks around while gathering tick `k`.
    pub fn service(
        &mut self,
        k: u64,
        supervisor: &mut Supervisor,
        launcher: &Launcher,
        memory: &Memory,
        session: &Session,
    ) -> Result<()> {
        self.inject(k, supervisor);
        let now = Instant::now();
        let records = &mut self.records;
        self.conts.retain(|(role, at, record)| {
            if now >= *at {
                supervisor.signal(*role, Signal::SIGCONT);
                // a stopped participant is slow, not dead: the run waited and goes on at the
                // tick it stopped in (the clock's stalls say for how long)
                records[*record].tick_detected = Some(k);
                records[*record].tick_recovered = Some(k);
                records[*record].outcome = Outcome::Continued;
                false
            } else {
                true
            }
        });
        let crashed = supervisor.take_crashed();
        if !crashed.is_empty() {
            // their nodes' ports leave the services before anyone starts again
            let cleaned = session.transport.node.try_cleanup_dead_nodes();
            tracing::debug!("cleaned up dead nodes: {cleaned:?}");
        }
        for (role, status) in crashed {
            match Policy::of(&self.scenario.policies, &role.name()) {
                Policy::Wait => self.restart(k, role, status, supervisor, launcher, memory)?,
                policy => self.give_up_on(k, role, policy, memory),
            }
        }
        self.progress(session, memory)?;
        self.stand_in(k, session, memory)?;
        Ok(())
    }

    /// `role` died and its policy says go on without it.
    fn give_up_on(&mut self, k: u64, role: Role, policy: Policy, memory: &Memory) {
        tracing::warn!(
            "{} died at tick {k}; going on without it ({policy:?})",
            role.name()
        );
        let record = match self.kills.remove(&role) {
            Some((at, i)) => {
                self.records[i].detect_ms = Some(at.elapsed().as_secs_f64() * 1e3);
                i
            }
            None => {
                self.records
                    .push(FaultRecord::new(FaultKind::Kill, role, false, None));
                self.records.len() - 1
            }
        };
        self.records[record].tick_detected = Some(k);
        self.records[record].policy = policy;
        self.records[record].outcome = Outcome::WentOnWithoutIt;
        let latest = |f: &dyn Fn(&TickMessages) -> Option<Command>| {
            memory.ticks.iter().rev().find_map(|(_, m)| f(m))
        };
        let (last_command, last_virtual) = match role {
            Role::Leader => (latest(&|m| m.commands.first().copied().flatten()), None),
            Role::Follower(i) => (
                latest(&|m| m.commands.get(i as usize).copied().flatten()),
                None,
            ),
            Role::Virtual(i) => (
                None,
                memory
                    .ticks
                    .iter()
                    .rev()
                    .find_map(|(_, m)| m.virtuals.get(i as usize - 1).copied().flatten()),
            ),
            _ => (None, None),
        };
        self.gone.push(Gone {
            role,
            policy,
            record,
            last_command,
            last_virtual,
            done: None,
        });
    }

    /// Publishes, for each participant the run goes on without, a substitute output for tick
    /// `k` and its ack, once what the substitute needs has arrived.
    fn stand_in(&mut self, k: u64, session: &Session, memory: &Memory) -> Result<(), RuntimeError> {
        let run = session.dir.run.clone();
        let Some(now) = memory.at(k) else {
            return Ok(());
        };
        let params = self.scenario.robot;
        for g in &mut self.gone {
            if g.done.is_some_and(|d| d >= k) {
                continue;
            }
            let ack_index = self.roster.ack_index(g.role);
            if let (None, Some(ix), Some(before)) = (g.done, ack_index, k.checked_sub(1)) {
                // it may have died after its output of the tick before and before that tick's
                // ack: ack it on its behalf (the clock ignores an ack for a tick it is past)
                ack_for(&mut self.replayer, session, ix, before)?;
            }
            let header = Header::new(session.dir.run_id, k);
            match g.role {
                Role::Leader | Role::Follower(_) => {
                    let ix = match g.role {
                        Role::Follower(i) => i as usize,
                        _ => 0,
                    };
                    let Some(state) = now.states.get(ix).copied().flatten() else {
                        continue;
                    };
                    // the point it should be at: the reference, or its virtual robot's point
                    let p_ref = if ix == 0 {
                        Some(self.scenario.reference.at(k as f64 * self.scenario.dt).0)
                    } else {
                        now.virtuals.get(ix - 1).copied().flatten().map(|v| {
                            services::model::Pose {
                                x: v.x,
                                y: v.y,
                                theta: v.theta,
                            }
                            .point_p(params.d)
                        })
                    };
                    let Some(p_ref) = p_ref else { continue };
                    let body = services::participants::body_of(&state);
                    let tau = match g.policy {
                        Policy::Hold => g.last_command.map_or(nalgebra::Vector2::zeros(), |c| {
                            nalgebra::Vector2::new(c.tau_r, c.tau_l)
                        }),
                        // M̄η̇ + V̄η = τ with η̇ = −η/dt: the wheels stop within a few ticks
                        Policy::Brake => {
                            let (_, w) = params.body_velocity(body.eta);
                            params.coriolis(w) * body.eta
                                - params.mass_matrix() * body.eta / self.scenario.dt
                        }
                        _ => nalgebra::Vector2::zeros(),
                    };
                    let p = body.pose.point_p(params.d);
                    let command = Command {
                        header,
                        robot: state.robot,
                        tau_r: tau.x,
                        tau_l: tau.y,
                        diag: Diagnostics {
                            ref_x: p_ref.x,
                            ref_y: p_ref.y,
                            e_x: p_ref.x - p.x,
                            e_y: p_ref.y - p.y,
                            // no controller: no wheel reference to miss
                            eta_ref_r: state.omega_r,
                            eta_ref_l: state.omega_l,
                            ..Diagnostics::default()
                        },
                    };
                    send_to(
                        &mut self.replayer.commands,
                        session,
                        names::command(&run, &state.robot.name()),
                        &[Role::World, Role::Recorder],
                        command,
                    )?;
                }
                Role::Virtual(i) => {
                    let Some(last) = g.last_virtual else { continue };
                    // a dead virtual robot stands still where it was
                    let v = VirtualState {
                        header,
                        omega_r: 0.0,
                        omega_l: 0.0,
                        tau_r: 0.0,
                        tau_l: 0.0,
                        ..last
                    };
                    send_to(
                        &mut self.replayer.virtuals,
                        session,
                        names::virtual_state(&run, &Role::Virtual(i).name()),
                        &[Role::Follower(i), Role::Recorder],
                        v,
                    )?;
                }
                _ => continue,
            }
            if let Some(ix) = ack_index {
                ack_for(&mut self.replayer, session, ix, k)?;
            }
            g.done = Some(k);
            self.records[g.record].ticks_lost =
                k + 1 - self.records[g.record].tick_detected.unwrap_or(k);
        }
        Ok(())
    }

    fn inject(&mut self, k: u64, supervisor: &mut Supervisor) {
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
                        self.kills
                            .insert(f.target, (Instant::now(), self.records.len()));
                    } else {
                        record.outcome = Outcome::FinishedBeforeIt;
                    }
                }
                FaultKind::Stop => {
                    tracing::info!("injecting SIGSTOP into {} at tick {k}", f.target.name());
                    if supervisor.signal(f.target, Signal::SIGSTOP) {
                        // checked at parse time: finite and at most an hour
                        let length =
                            std::time::Duration::try_from_secs_f64(f.length_s.unwrap_or(0.0))
                                .unwrap_or_default();
                        self.conts
                            .push((f.target, Instant::now() + length, self.records.len()));
                    } else {
                        record.outcome = Outcome::FinishedBeforeIt;
                    }
                }
                FaultKind::Delay => {}
            }
            self.records.push(record);
        }
    }

    fn restart(
        &mut self,
        k: u64,
        role: Role,
        status: std::process::ExitStatus,
        supervisor: &mut Supervisor,
        launcher: &Launcher,
        memory: &Memory,
    ) -> Result<()> {
        let detected = Instant::now();
        let record = match self.kills.remove(&role) {
            Some((at, i)) => {
                self.records[i].tick_detected = Some(k);
                self.records[i].detect_ms = Some(at.elapsed().as_secs_f64() * 1e3);
                i
            }
            None => {
                let mut r = FaultRecord::new(FaultKind::Kill, role, false, None);
                r.tick_detected = Some(k);
                self.records.push(r);
                self.records.len() - 1
            }
        };
        tracing::warn!(
            "{} died ({status}) at tick {k}; restarting it from its last snapshot",
            role.name()
        );
        let snapshot = memory.snapshots.get(&role.name());
        let resume_tick = snapshot.map_or(0, |(t, _)| t + 1);
        self.records[record].ticks_lost = k.saturating_sub(resume_tick) + 1;
        let resume_file = match snapshot {
            Some((tick, state)) => {
                let path = launcher
                    .dir
                    .path
                    .join(format!("resume-{}.bin", role.name()));
                Resume {
                    tick: *tick,
                    state: state.clone(),
                }
                .write(&path)
                .with_context(|| format!("writing {}", path.display()))?;
                Some(path)
            }
            None => None,
        };
        let index = self.roster.ack_index(role);
        let ready_before = index.map_or(0, |i| self.replayer.ready_count(memory, i));
        launcher.spawn(supervisor, role, resume_file.as_deref())?;
        self.pending.push(Pending {
            role,
            resume_tick,
            detected,
            ready_before,
            replayed: false,
            record,
            looks: 0,
        });
        Ok(())
    }

    /// Replays inputs to restarted participants once they are ready, and notes when they are
    /// back.
    fn progress(&mut self, session: &Session, memory: &Memory) -> Result<()> {
        let roster = self.roster;
        let ticks = self.scenario.ticks();
        let mut i = 0;
        while i < self.pending.len() {
            let p = &mut self.pending[i];
            let index = roster.ack_index(p.role);
            // the clock has no READY: it was ready when `spawn` returned, but the acks sent
            // while it was down reach the recorder's memory only at the next look
            let ready = match index {
                Some(ix) => self.replayer.ready_count(memory, ix) > p.ready_before,
                None => p.looks > 0,
            };
            p.looks += 1;
            if ready && !p.replayed {
                p.replayed = true;
                tracing::debug!(
                    "{} is ready: replaying its inputs from tick {} (memory holds ticks {:?})",
                    p.role.name(),
                    p.resume_tick,
                    memory.ticks.iter().map(|(t, _)| *t).collect::<Vec<_>>()
                );
                replay(&mut self.replayer, session, memory, p.role, p.resume_tick)?;
                // it may have died after its snapshot of the tick before and before that tick's
                // ack: ack it on its behalf (the clock ignores an ack for a tick it is past)
                if let (Some(ix), Some(before)) = (index, p.resume_tick.checked_sub(1)) {
                    ack_for(&mut self.replayer, session, ix, before)?;
                }
            }
            // a process restarted after its last tick has nothing to step: it is back once ready
            let back = match index {
                Some(ix) => {
                    p.replayed
                        && (p.resume_tick >= ticks
                            || memory
                                .last_ack
                                .get(&ix)
                                .is_some_and(|t| *t >= p.resume_tick))
                }
                None => p.replayed,
            };
            if back {
                let r = &mut self.records[p.record];
                r.tick_recovered = Some(p.resume_tick.min(ticks));
                r.outcome = Outcome::Recovered;
                r.restart_ms = Some(p.detected.elapsed().as_secs_f64() * 1e3);
                tracing::info!("{} is back at tick {}", p.role.name(), p.resume_tick);
                self.pending.remove(i);
            } else {
                i += 1;
            }
        }
        Ok(())
    }
}

/// Publishes again the inputs `role` needs from tick `r` on: those of tick r and, where they
/// were already published before the restarted process subscribed, of tick r + 1 (lockstep
/// keeps everyone within one tick of the recorder, and an input keeps one early message).
fn replay(
    out: &mut Replayer,
    session: &Session,
    memory: &Memory,
    role: Role,
    r: u64,
) -> Result<(), RuntimeError> {
    let run = &session.dir.run;
    for t in [r, r + 1] {
        let at = memory.at(t);
        match role {
            Role::Clock => {
                // a clock restarted before its first snapshot waits for READY again: from
                // everyone that said it (the others say it themselves when they are ready)
                if t == r {
                    for ix in memory.ready.keys() {
                        *out.replayed_ready.entry(*ix).or_insert(0) += 1;
                        let ready = Ack {
                            header: Header::new(session.dir.run_id, ipc_types::READY),
                            participant: *ix,
                            rejected: 0,
                            compute_ns: 0,
                            wait_ns: 0,
                        };
                        send(&mut out.acks, session, names::ack(run), role, ready)?;
                    }
                }
                for a in memory.acks.get(&t).into_iter().flatten() {
                    send(&mut out.acks, session, names::ack(run), role, *a)?;
                }
            }
            Role::World => {
                if let Some(tick) = at.and_then(|m| m.tick) {
                    send(&mut out.ticks, session, names::tick(run), role, tick)?;
                }
                // the commands of t − 1 are the world's input at tick t
                let before = t.checked_sub(1).and_then(|p| memory.at(p));
                for c in before.into_iter().flat_map(|m| m.commands.iter().flatten()) {
                    send(
                        &mut out.commands,
                        session,
                        names::command(run, &c.robot.name()),
                        role,
                        *c,
                    )?;
                }
            }
            Role::Leader | Role::Virtual(_) => {
                if let Some(s) = at.and_then(|m| m.states.first().copied().flatten()) {
                    send(
                        &mut out.states,
                        session,
                        names::state(run, &s.robot.name()),
                        role,
                        s,
                    )?;
                }
            }
            Role::Follower(i) => {
                let ix = i as usize;
                if let Some(m) = at {
                    if let Some(s) = m.states.get(ix).copied().flatten() {
                        send(
                            &mut out.states,
                            session,
                            names::state(run, &s.robot.name()),
                            role,
                            s,
                        )?;
                    }
                    if let Some(v) = m.virtuals.get(ix - 1).copied().flatten() {
                        send(
                            &mut out.virtuals,
                            session,
                            names::virtual_state(run, &v.robot.name()),
                            role,
                            v,
                        )?;
                    }
                    if let Some(s) = m.scans.get(ix - 1).copied().flatten() {
                        send(
                            &mut out.scans,
                            session,
                            names::scan(run, &s.robot.name()),
                            role,
                            s,
                        )?;
                    }
                }
            }
            Role::Recorder => {}
        }
    }
    Ok(())
}
