//! The recorder: each tick's frame into every robot's figures, into `trajectory.csv`, and to
//! the sinks that want every frame (a recording, a viewer).

use super::accumulate::{Accumulator, Clear, FormationAcc, SlotSample};
use super::csv::CsvWriter;
use super::finite::{check_finite, first_non_finite, RecordError};
use super::frame::Frame;
use super::summary::*;
use crate::participants::body_of;
use crate::participants::team::slot;
use crate::scenario::Scenario;
use formation_maths::control::sbc::{self, Separation};
use formation_maths::model::Pose;
use ipc_types::{RobotState, VirtualState};
use nalgebra::Vector2;
use std::collections::BTreeMap;
use std::io::Write;

/// `trajectory.csv` in `dir`, buffered; a new file (a run folder is written once).
pub fn trajectory_writer(dir: &std::path::Path) -> std::io::Result<Box<dyn Write + Send>> {
    let path = dir.join("trajectory.csv");
    let f = std::fs::File::create_new(&path)
        .map_err(|e| std::io::Error::new(e.kind(), format!("creating {}: {e}", path.display())))?;
    Ok(Box::new(std::io::BufWriter::with_capacity(1 << 20, f)))
}

/// Something else that wants every frame: a recording, a viewer.
pub trait FrameSink {
    fn frame(&mut self, frame: &Frame<'_>) -> std::io::Result<()>;
    /// Whether it wants every ack as it comes in [`Frame::acks`] (a recording logs them; a
    /// distributed recorder then reads them at each look).
    fn wants_acks(&self) -> bool {
        true
    }
    /// Something that happened to the run at `tick` and is no message of it (a fault), as
    /// JSON on `channel`, for sinks that keep such things.
    fn event(
        &mut self,
        _channel: &str,
        _tick: u64,
        _value: &serde_json::Value,
    ) -> std::io::Result<()> {
        Ok(())
    }
    /// A line of the run's log at `tick` (a fault, a stall), for sinks that keep one.
    fn note(&mut self, _tick: u64, _warning: bool, _text: &str) -> std::io::Result<()> {
        Ok(())
    }
    fn finish(&mut self) -> std::io::Result<()>;
}

/// Keeps `value` at `tick` for robots `pair` if it is the smallest yet.
fn keep_pair(slot: &mut Option<(MinAt, [usize; 2])>, value: f64, tick: u64, pair: [usize; 2]) {
    if slot.is_none_or(|(m, _)| value < m.value) {
        *slot = Some((MinAt { value, tick }, pair));
    }
}

/// Accumulates metrics and, optionally, writes `trajectory.csv`.
pub struct Recorder<'w> {
    dt: f64,
    d: f64,
    footprint: f64,
    /// RL, RF1 …: the robot names of `closest`.
    physical_names: Vec<String>,
    obstacles: Vec<(Vector2<f64>, f64)>,
    slots: Vec<Separation>,
    /// RL, RF1 …
    physical: Vec<Accumulator>,
    /// RV1 …
    virtuals: Vec<Accumulator>,
    last_states: Vec<RobotState>,
    last_virtuals: Vec<VirtualState>,
    min_robot_distance: Option<f64>,
    /// Smallest body gap and P distance, each with its pair of robots (indices into
    /// `physical_names`).
    min_body_gap: Option<(MinAt, [usize; 2])>,
    min_p_distance: Option<(MinAt, [usize; 2])>,
    ticks: u64,
    csv: Option<CsvWriter>,
    sinks: Vec<Box<dyn FrameSink + 'w>>,
}

impl<'w> Recorder<'w> {
    /// A recorder for scenario `s`; with `csv`, it writes `trajectory.csv` there.
    pub fn new(s: &Scenario, csv: Option<Box<dyn Write + Send>>) -> std::io::Result<Self> {
        let n = s.followers.len();
        // the robot column, by row index: RL, RV1 … RVn, RF1 … RFn
        let names = std::iter::once("RL".to_string())
            .chain((1..=n).map(|i| format!("RV{i}")))
            .chain((1..=n).map(|i| format!("RF{i}")))
            .collect();
        let csv = csv.map(|w| CsvWriter::spawn(w, names, s.dt)).transpose()?;
        let mut physical = vec![Accumulator::default(); n + 1];
        let mut virtuals = vec![Accumulator::default(); n];
        for acc in physical.iter_mut().skip(1).chain(&mut virtuals) {
            acc.formation = Some(FormationAcc::default());
        }
        Ok(Self {
            dt: s.dt,
            d: s.robot.d,
            footprint: s.robot.footprint,
            physical_names: std::iter::once("RL".to_string())
                .chain((1..=n).map(|i| format!("RF{i}")))
                .collect(),
            obstacles: s
                .obstacles
                .iter()
                .map(|o| (Vector2::new(o.x, o.y), o.radius))
                .collect(),
            slots: (0..n).map(|i| slot(s, i)).collect(),
            physical,
            virtuals,
            last_states: Vec::new(),
            last_virtuals: Vec::new(),
            min_robot_distance: None,
            min_body_gap: None,
            min_p_distance: None,
            ticks: 0,
            csv,
            sinks: Vec::new(),
        })
    }

    /// Also hands every frame to `sink`, if there is one (after the sinks given before).
    pub fn with_sink(mut self, sink: Option<Box<dyn FrameSink + 'w>>) -> Self {
        self.sinks.extend(sink);
        self
    }

    /// Whether a sink wants every ack as it comes (a recording).
    pub fn wants_acks(&self) -> bool {
        self.sinks.iter().any(|s| s.wants_acks())
    }

    /// Hands an event of the run to every sink ([`FrameSink::event`]).
    pub fn event(
        &mut self,
        channel: &str,
        tick: u64,
        value: &serde_json::Value,
    ) -> std::io::Result<()> {
        self.sinks
            .iter_mut()
            .try_for_each(|sink| sink.event(channel, tick, value))
    }

    /// Hands a line of the run's log to every sink ([`FrameSink::note`]).
    pub fn note(&mut self, tick: u64, warning: bool, text: &str) -> std::io::Result<()> {
        self.sinks
            .iter_mut()
            .try_for_each(|sink| sink.note(tick, warning, text))
    }

    /// Clearances of a robot at pose (x, y, θ) from the nearest obstacle's edge.
    fn clearance(&self, x: f64, y: f64, theta: f64) -> Option<Clear> {
        let at = Vector2::new(x, y);
        let axle = formation_maths::avoid::clearance(at, &self.obstacles)?;
        // the same distances as `clearance`'s, so the first of the nearest is the one it took
        let obstacle = self
            .obstacles
            .iter()
            .position(|(c, r)| (at - c).norm() - r == axle)
            .unwrap_or(0);
        let p = Pose { x, y, theta }.point_p(self.d);
        Some(Clear {
            axle,
            body: axle - self.footprint,
            obstacle,
            point_p: formation_maths::avoid::clearance(p, &self.obstacles)?,
        })
    }

    /// The slot error of a robot at pose (x, y, θ) in slot `i` behind `leader`.
    fn slot_error(&self, leader: &Pose, i: usize, x: f64, y: f64, theta: f64) -> [f64; 3] {
        sbc::slot_error(leader, &Pose { x, y, theta }, self.slots[i], self.d)
    }

    /// Adds one tick. Rows go RL, RV1 … RVn, RF1 … RFn. A frame with a value that is not
    /// finite is refused ([`RecordError::Diverged`]): nothing of it is written.
    pub fn record(&mut self, frame: &Frame<'_>) -> Result<(), RecordError> {
        let t = frame.tick as f64 * self.dt;
        // the frame is read as few times as can be: states and virtual states are kept
        self.last_states.clear();
        self.last_states.extend(frame.states().copied());
        self.last_virtuals.clear();
        self.last_virtuals.extend(frame.virtuals().copied());
        check_finite(
            frame.tick,
            t,
            &self.last_states,
            &self.last_virtuals,
            frame.commands(),
        )?;
        for sink in &mut self.sinks {
            sink.frame(frame)?;
        }
        self.ticks += 1;
        let tick = frame.tick;
        let first_second = t < 1.0;
        let leader = self.last_states.first().map(|s| body_of(s).pose);
        for (i, s, c) in frame.physical() {
            let clear = self.clearance(s.x, s.y, s.theta);
            let wheel = s.omega_r.abs().max(s.omega_l.abs());
            let sample = match (i, leader) {
                (1.., Some(leader)) => Some(SlotSample {
                    error: self.slot_error(&leader, i - 1, s.x, s.y, s.theta),
                    avoiding: c.diag.offset_x != 0.0 || c.diag.offset_y != 0.0,
                    wheel,
                }),
                _ => None,
            };
            let acc = &mut self.physical[i];
            acc.add(tick, first_second, &c.diag, s.omega_r, s.omega_l, clear);
            if let (Some(f), Some(sample)) = (acc.formation.as_mut(), sample) {
                f.add(&sample, tick);
                acc.add_virtual_error(&c.diag);
            }
        }
        for i in 0..self.last_virtuals.len() {
            let v = self.last_virtuals[i];
            let clear = self.clearance(v.x, v.y, v.theta);
            let sample = leader.map(|leader| SlotSample {
                error: self.slot_error(&leader, i, v.x, v.y, v.theta),
                avoiding: false,
                wheel: v.omega_r.abs().max(v.omega_l.abs()),
            });
            let acc = &mut self.virtuals[i];
            acc.add(tick, first_second, &v.diag, v.omega_r, v.omega_l, clear);
            if let (Some(f), Some(sample)) = (acc.formation.as_mut(), sample) {
                f.add(&sample, tick);
            }
        }
        for (i, a) in self.last_states.iter().enumerate() {
            for (j, b) in self.last_states.iter().enumerate().skip(i + 1) {
                let dist = (a.x - b.x).hypot(a.y - b.y);
                self.min_robot_distance =
                    Some(self.min_robot_distance.map_or(dist, |m| m.min(dist)));
                let (pa, pb) = (
                    body_of(a).pose.point_p(self.d),
                    body_of(b).pose.point_p(self.d),
                );
                let gap = dist - 2.0 * self.footprint;
                keep_pair(&mut self.min_body_gap, gap, tick, [i, j]);
                for (me, other) in [(i, j), (j, i)] {
                    let acc = &mut self.physical[me];
                    if acc.min_gap.is_none_or(|(m, _)| gap < m.value) {
                        acc.min_gap = Some((MinAt { value: gap, tick }, other));
                    }
                }
                keep_pair(&mut self.min_p_distance, (pa - pb).norm(), tick, [i, j]);
            }
        }
        if let Some(csv) = self.csv.as_mut() {
            // rows RL, RV1 … RVn, RF1 … RFn
            let n = self.last_virtuals.len() as u32;
            let mut physical = frame.physical();
            if let Some((_, leader, lc)) = physical.next() {
                csv.row(frame.tick, 0, leader, (lc.tau_r, lc.tau_l), &lc.diag)?;
            }
            for (i, v) in (1..).zip(&self.last_virtuals) {
                csv.row(frame.tick, i, &v.robot_state(), (v.tau_r, v.tau_l), &v.diag)?;
            }
            for (i, (_, s, c)) in (n + 1..).zip(physical) {
                csv.row(frame.tick, i, s, (c.tau_r, c.tau_l), &c.diag)?;
            }
        }
        Ok(())
    }

    /// Flushes the CSV and returns the metrics; a figure that is not a finite number fails the
    /// run ([`RecordError::NotFinite`]), as a state that is not does.
    pub fn finish(self) -> Result<Metrics, RecordError> {
        let metrics = self.summarise()?;
        for (robot, r) in &metrics.robots {
            if let Some((figure, value)) = first_non_finite(&r.figures()) {
                return Err(RecordError::NotFinite {
                    robot: robot.clone(),
                    figure,
                    value,
                });
            }
        }
        Ok(metrics)
    }

    fn summarise(mut self) -> std::io::Result<Metrics> {
        if let Some(w) = self.csv.as_mut() {
            w.finish()?;
        }
        for sink in &mut self.sinks {
            sink.finish()?;
        }
        let leader_pose = self.last_states.first().map(|s| body_of(s).pose);
        let slot_of = |i: usize, x: f64, y: f64, theta: f64| {
            leader_pose.map(|lp| {
                let m = sbc::measure(&lp, &Pose { x, y, theta }, self.d);
                SlotSummary {
                    l_ref: self.slots[i].l,
                    phi_ref: self.slots[i].phi,
                    l_final: m.l,
                    phi_final: m.phi,
                }
            })
        };
        let mut robots = BTreeMap::new();
        let names = &self.physical_names;
        robots.insert(
            "RL".to_string(),
            self.physical[0].summary(None, false, names),
        );
        for (i, acc) in self.virtuals.iter().enumerate() {
            let slot = self
                .last_virtuals
                .get(i)
                .and_then(|v| slot_of(i, v.x, v.y, v.theta));
            robots.insert(format!("RV{}", i + 1), acc.summary(slot, false, names));
        }
        for (i, acc) in self.physical.iter().enumerate().skip(1) {
            let slot = self
                .last_states
                .get(i)
                .and_then(|s| slot_of(i - 1, s.x, s.y, s.theta));
            robots.insert(format!("RF{i}"), acc.summary(slot, true, names));
        }
        let names = |[a, b]: [usize; 2]| {
            [
                self.physical_names[a].clone(),
                self.physical_names[b].clone(),
            ]
        };
        let closest = self.min_body_gap.zip(self.min_p_distance).map(
            |((body_gap, body_pair), (point_p, p_pair))| Closest {
                body_gap,
                body_gap_robots: names(body_pair),
                point_p,
                point_p_robots: names(p_pair),
            },
        );
        Ok(Metrics {
            ticks: self.ticks,
            robots,
            min_robot_distance: self.min_robot_distance,
            closest,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inproc::Runner;
    use ipc_types::Message;

    /// Tick 0 of the straight scenario with the leader's command changed by `edit`.
    fn record_tick_0_with(edit: impl Fn(&mut ipc_types::Command)) -> Result<(), RecordError> {
        let s = crate::harness::straight();
        let mut runner = Runner::new(&s, 0);
        let mut recorder = Recorder::new(&s, None)?;
        let k = runner.step().expect("tick 0");
        let frame = runner.frame(k);
        let mut slots = frame.slots.to_vec();
        for slot in slots.iter_mut().flatten() {
            if let Message::Command(c) = slot {
                if c.robot == ipc_types::RobotId::leader() {
                    edit(c);
                }
            }
        }
        let bad = Frame {
            slots: &slots,
            ..frame
        };
        recorder.record(&bad)?;
        recorder.finish().map(|_| ())
    }

    /// A value that is not a finite number stops the run, naming the robot, the tick and the
    /// quantity (no scenario within the bounds of its checks makes one: the torques are
    /// clamped; this is the guard for the day one does).
    #[test]
    fn a_value_that_is_not_finite_is_refused_naming_robot_tick_and_quantity() {
        let e = record_tick_0_with(|c| c.tau_l = f64::NAN).expect_err("refused");
        assert!(
            matches!(&e, RecordError::Diverged { robot, tick: 0, quantity, value, .. }
                if robot == "RL" && *quantity == "torque τ_L" && value.is_nan()),
            "{e}"
        );
        let shown = e.to_string();
        assert!(
            shown.starts_with("RL diverged at tick 0 (t = 0 s): its torque τ_L is NaN"),
            "{shown}"
        );
        record_tick_0_with(|_| {}).expect("the same tick, untouched, is recorded");
    }

    /// Every state finite, but an error so large its square overflows: the figure is not a
    /// finite number, and the run fails naming the robot and the figure, as a diverged one does.
    #[test]
    fn a_figure_that_is_not_a_finite_number_fails_the_run() {
        let e = record_tick_0_with(|c| c.diag.e_x = 1e200).expect_err("refused");
        assert!(
            matches!(&e, RecordError::NotFinite { robot, figure, .. } if robot == "RL" && *figure == "mse_ex"),
            "{e}"
        );
    }
}
