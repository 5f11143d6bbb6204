//! `formation replay RUN.mcap --participant NAME --external`: the replay of NAME played by an
//! external program (the Python client's `Participant`, clients/python) in place of our own
//! task, so that a controller written in another language is checked against a recorded run.
//!
//! The replay is a run of its own, with the folder, services and run.json any run has
//! (`formation ps` and the Python client find it as they find any run), NAME left to an
//! external program as `formation run --external NAME` leaves it (run/external.rs), and nobody
//! else running: this process publishes, tick by tick, what the recording holds of every
//! stream that the rest of the run published (the clock's ticks, the world's states and scans,
//! the virtual robots' states, the other robots' commands), waits for NAME's ack of the tick and
//! compares what NAME published with the recorded messages ([`super::compare`]). The program
//! is fed one tick at a time: it can never run ahead of the recording.

use super::{compare, Outcome, Parting, Recorded};
use crate::run::distributed::{in_run_dir, write_scenario};
use crate::run::external::{example_program, want, External, REPLAY_FILE};
use crate::run::launcher::{unix_now_s, write_run_info};
use crate::run::supervisor::Supervisor;
use anyhow::{anyhow, bail, Context, Result};
use formation_runtime::iceoryx::{create_run_services, passive_buffer, RunServices};
use formation_runtime::ports::Until;
use formation_runtime::transport::Sink;
use formation_runtime::{Iceoryx, Input, ParticipantArgs, RunDir, RuntimeError, Session};
use formation_tasks::harness::Harness;
use formation_tasks::scenario::Scenario;
use formation_tasks::{Graph, Role, Roster};
use ipc_types::{Message, Payload, READY};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

/// Every data stream of a run of `s` (acks and snapshots are the runtime's), by name, with its
/// payload.
pub(super) fn streams(s: &Scenario) -> BTreeMap<String, Payload> {
    Graph::new(Roster::new(s.followers.len()))
        .streams
        .iter()
        .filter(|st| !matches!(st.payload, Payload::Ack | Payload::Snapshot))
        .map(|st| (st.short_name(), st.payload))
        .collect()
}

/// Replays `role` of `recorded`, played by an external program, in a run made in
/// `runtime_dir`; `wait` is how long the program may take to attach, and each tick after.
pub(super) fn replay(
    recording: &Path,
    recorded: &Recorded,
    harness: &Harness,
    role: Role,
    runtime_dir: &Path,
    wait: Duration,
    stop: &Arc<AtomicBool>,
) -> Result<Outcome> {
    let (dir, lock) = RunDir::create(runtime_dir)?;
    in_run_dir(&dir, lock, || {
        let (session, _services) = open(recorded, &dir, runtime_dir, wait, stop)?;
        // `formation fault` tells a user why this run takes none
        std::fs::write(dir.path.join(REPLAY_FILE), recording.display().to_string())?;
        Drive::new(recorded, harness, role, &session, wait)?.run()
    })
}

/// The replay's run: its scenario and services (which last as long as what is returned with
/// the session holds them), and this process in it as the recorder is in a run (it publishes
/// and reads on every stream).
fn open(
    recorded: &Recorded,
    dir: &RunDir,
    runtime_dir: &Path,
    wait: Duration,
    stop: &Arc<AtomicBool>,
) -> Result<(Session<Iceoryx>, RunServices)> {
    let s = &recorded.scenario;
    write_scenario(dir, s)?;
    let graph = Graph::new(Roster::new(s.followers.len()));
    let services = create_run_services(dir, &graph, passive_buffer(s.dt))?;
    let args = ParticipantArgs {
        give_up_s: wait.as_secs().max(1),
        quiet: true,
        ..ParticipantArgs::new(dir.run.clone(), runtime_dir.to_path_buf(), s.hash())
    };
    let session = Session::<Iceoryx>::join(
        Role::Recorder,
        dir.clone(),
        s.clone(),
        stop.clone(),
        &args,
        None,
    )?;
    Ok((session, services))
}

/// One replay under way.
struct Drive<'a> {
    recorded: &'a Recorded,
    role: Role,
    session: &'a Session<Iceoryx>,
    /// What the rest of the run published, sent again: by stream name.
    feeds: Vec<(String, Box<dyn Sink>)>,
    /// What the program publishes, read back: by stream name.
    outputs: Vec<(String, Input)>,
    acks: Input,
    ack_index: u32,
    program: External,
    wait: Duration,
    messages: u64,
}

impl<'a> Drive<'a> {
    fn new(
        recorded: &'a Recorded,
        harness: &Harness,
        role: Role,
        session: &'a Session<Iceoryx>,
        wait: Duration,
    ) -> Result<Self> {
        let graph = &session.graph;
        let publishes = harness.publishes();
        let mut feeds = Vec::new();
        let mut outputs = Vec::new();
        for (id, stream) in graph.streams.iter().enumerate() {
            if matches!(stream.payload, Payload::Ack | Payload::Snapshot) {
                continue;
            }
            let name = stream.short_name();
            match publishes.contains(&name) {
                true => outputs.push((name, session.input(id)?)),
                false => feeds.push((name, session.replay_output(id)?)),
            }
        }
        let acks = graph
            .find(Payload::Ack, None)
            .context("the replay's run has no acks")?;
        let ack_index = graph
            .ack_index(role)
            .with_context(|| format!("{} does not ack in a run", role.name()))?;
        let dir = &session.dir;
        let acks = session.input(acks)?;
        write_run_info(
            dir,
            &recorded.scenario.name,
            unix_now_s(),
            &Supervisor::default(),
            &[role],
        )?;
        want(dir, role, None).with_context(|| format!("writing into {}", dir.path.display()))?;
        Ok(Self {
            recorded,
            role,
            session,
            feeds,
            outputs,
            acks,
            ack_index,
            program: External::new(dir, role),
            wait,
            messages: 0,
        })
    }

    fn run(mut self) -> Result<Outcome> {
        let (name, run) = (self.role.name(), self.session.dir.run.clone());
        let example = example_program(self.role)
            .unwrap_or_else(|| "a program with the Python client's Participant".to_string());
        eprintln!(
            "replay: run {run} waits up to {} s for a program to play {name}, e.g. `{example} \
             --run {run}`",
            self.wait.as_secs()
        );
        self.ack_of(READY)?;
        eprintln!(
            "replay: {name} attached; feeding it {} ticks",
            self.recorded.ticks
        );
        for k in 0..self.recorded.ticks {
            self.feed(k)?;
            self.ack_of(k)?;
            if let Some(p) = self.check(k)? {
                return Ok(Outcome::Parted(p));
            }
        }
        Ok(Outcome::Identical {
            ticks: self.recorded.ticks,
            messages: self.messages,
            stood_in: self.recorded.stood_in,
        })
    }

    /// Publishes what the recording holds of tick `k` on every stream the program does not
    /// publish, stamped with the replay's run id.
    fn feed(&self, k: u64) -> Result<()> {
        let run_id = self.session.dir.run_id;
        for (name, sink) in &self.feeds {
            if let Some(m) = self.recorded.inputs.get(&(name.clone(), k)) {
                let mut m = m.clone();
                m.header_mut().run_id = run_id;
                sink.send(&m)?;
            }
        }
        Ok(())
    }

    /// Waits for the program's ack of `tick` (READY: that it has attached), giving up when it
    /// has died or after the wait.
    fn ack_of(&mut self, tick: u64) -> Result<()> {
        let (ix, name) = (self.ack_index, self.role.name());
        let mut slot: Option<Message> = None;
        let mut died = false;
        let (acks, program) = (&mut self.acks, &mut self.program);
        let waited = self.session.with_waiter(|w| {
            w.until_started(&mut Until {
                what: || format!("{name}'s ack of tick {tick}"),
                ready: || {
                    if program.died() {
                        died = true;
                        return Ok(true);
                    }
                    while acks.fill(&mut slot, tick)? {
                        match slot.take() {
                            Some(Message::Ack(a)) if a.participant == ix => return Ok(true),
                            // nobody else acks here
                            _ => continue,
                        }
                    }
                    Ok(false)
                },
            })
        });
        match waited {
            Err(RuntimeError::Timeout { .. }) if tick == READY => bail!(
                "no program took {name}'s place within {} s (--give-up gives it longer)",
                self.wait.as_secs()
            ),
            Err(RuntimeError::Timeout { .. }) => bail!(
                "{name} did not ack tick {tick} within {} s of its inputs",
                self.wait.as_secs()
            ),
            Err(e) => return Err(anyhow!(e)),
            Ok(_) if died => {
                bail!("{name}'s program died before it acked tick {tick}")
            }
            Ok(_) => {}
        }
        Ok(())
    }

    /// Compares what the program published of tick `k` with the recording: every message it
    /// sent, and every recorded one it did not send.
    fn check(&mut self, k: u64) -> Result<Option<Parting>> {
        for (name, input) in &mut self.outputs {
            let mut got = Vec::new();
            // it acked k after it published: what it sent of k is there
            input.drain(|m| got.push(m.clone()))?;
            let mut sent = false;
            for m in &got {
                // one message of this tick on each stream, as the recorded run had
                let tick = m.header().tick;
                if tick != k || sent {
                    return Ok(Some(Parting {
                        tick: k,
                        stream: name.clone(),
                        field: "(the message's tick)".into(),
                        recorded: format!("one message, of tick {k}"),
                        replayed: match sent {
                            true => format!("a second one, of tick {tick}"),
                            false => format!("one of tick {tick}"),
                        },
                    }));
                }
                sent = true;
                match compare(self.recorded, k, name.clone(), m) {
                    Ok(compared) => self.messages += u64::from(compared),
                    Err(p) => return Ok(Some(p)),
                }
            }
            if let (false, Some(recorded)) = (sent, self.recorded.outputs.get(&(name.clone(), k))) {
                return Ok(Some(Parting {
                    tick: k,
                    stream: name.clone(),
                    field: "(the message)".into(),
                    recorded: recorded.to_string(),
                    replayed: "nothing".into(),
                }));
            }
        }
        Ok(None)
    }
}
