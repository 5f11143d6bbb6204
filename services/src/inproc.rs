//! The in-process runner: every participant's `step` in the order of the tick protocol
//! (DESIGN §2), with no IPC in between.

use crate::participants::world::WorldOutput;
use crate::participants::{build, Team};
use crate::record::{Frame, RecordError, Recorder};
use crate::scenario::Scenario;
use ipc_types::{Command, VirtualState};
use std::sync::atomic::{AtomicBool, Ordering};

/// Runs `s` to the end, feeding every tick to `recorder`, unless `stop` is set (then it ends
/// with [`RecordError::Interrupted`]); `progress(k, ticks)` is called every `progress_every`
/// ticks.
pub fn run(
    s: &Scenario,
    run_id: u64,
    recorder: &mut Recorder<'_>,
    stop: &AtomicBool,
    progress_every: u64,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<(), RecordError> {
    let mut team = build(s, run_id);
    let mut lane = Lane::new(&team);
    let ticks = team.clock.ticks();
    while let Some(tick) = team.clock.step() {
        if stop.load(Ordering::Relaxed) {
            return Err(RecordError::Interrupted);
        }
        let k = tick.header.tick;
        lane.step(&mut team, k);
        recorder.record(&Frame {
            tick: k,
            states: &lane.world.states,
            virtuals: &lane.virtuals,
            commands: &lane.commands,
            clock: Some(&tick),
            scans: &lane.world.scans,
            acks: &[],
        })?;
        if progress_every > 0 && k % progress_every == 0 {
            progress(k, ticks);
        }
    }
    progress(ticks, ticks);
    Ok(())
}

/// The messages of one tick, reused from tick to tick.
#[derive(Debug, Clone)]
pub struct Lane {
    pub world: WorldOutput,
    pub virtuals: Vec<VirtualState>,
    pub commands: Vec<Command>,
}

impl Lane {
    pub fn new(team: &Team) -> Self {
        Self {
            world: WorldOutput::default(),
            virtuals: Vec::with_capacity(team.virtuals.len()),
            commands: Vec::with_capacity(team.followers.len() + 1),
        }
    }

    /// Tick k: world (with the commands of k − 1), virtual robots, leader, followers.
    pub fn step(&mut self, team: &mut Team, k: u64) {
        team.world.step(k, &self.commands, &mut self.world);
        let leader_state = &self.world.states[0];
        self.virtuals.clear();
        for rv in &mut team.virtuals {
            self.virtuals.push(rv.step(k, leader_state));
        }
        self.commands.clear();
        self.commands.push(team.leader.step(k, leader_state));
        for (i, f) in team.followers.iter_mut().enumerate() {
            let c = f.step(
                k,
                &self.world.states[i + 1],
                &self.virtuals[i],
                &self.world.scans[i],
            );
            self.commands.push(c);
        }
    }
}
