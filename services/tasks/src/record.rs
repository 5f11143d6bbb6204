//! What a run leaves behind: per-robot metrics for `summary.json` and one `trajectory.csv` row
//! per robot per tick. The in-process runner and the distributed collector feed the same
//! [`Recorder`] the same messages, so both write the same bytes.

use crate::graph::{Graph, StreamId};
use crate::participants::body_of;
use crate::participants::team::slot;
use crate::scenario::Scenario;
use formation_maths::control::sbc::{self, Separation};
use formation_maths::control::wrap_angle;
use formation_maths::model::Pose;
use ipc_types::{
    Ack, Command, Diagnostics, Message, Payload, RobotId, RobotState, Scan, Tick, VirtualState,
};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;

/// `trajectory.csv` in `dir`, buffered; a new file (a run folder is written once).
pub fn trajectory_writer(dir: &std::path::Path) -> std::io::Result<Box<dyn Write + Send>> {
    let path = dir.join("trajectory.csv");
    let f = std::fs::File::create_new(&path)
        .map_err(|e| std::io::Error::new(e.kind(), format!("creating {}: {e}", path.display())))?;
    Ok(Box::new(std::io::BufWriter::with_capacity(1 << 20, f)))
}

use crate::trajectory_csv::CsvWriter;
pub use crate::trajectory_csv::CSV_HEADER;

/// Where each message of a tick lies among the tick graph's streams: what a frame is read by.
#[derive(Debug, Clone)]
pub struct FrameLayout {
    tick: Option<StreamId>,
    /// State and command of each physical robot: RL, RF1 ….
    physical: Vec<(StreamId, StreamId)>,
    /// RV1 ….
    virtuals: Vec<StreamId>,
    /// One per follower.
    scans: Vec<StreamId>,
    /// Streams of the graph.
    streams: usize,
}

impl FrameLayout {
    pub fn new(graph: &Graph) -> Self {
        let n = graph.roster.followers;
        let find = |p, r| graph.find(p, Some(r));
        let physical = std::iter::once(RobotId::leader())
            .chain((1..=n).map(RobotId::follower))
            .filter_map(|r| Some((find(Payload::RobotState, r)?, find(Payload::Command, r)?)))
            .collect();
        Self {
            tick: graph.find(Payload::Tick, None),
            physical,
            virtuals: (1..=n)
                .filter_map(|i| find(Payload::VirtualState, RobotId::virtual_robot(i)))
                .collect(),
            scans: (1..=n)
                .filter_map(|i| find(Payload::Scan, RobotId::follower(i)))
                .collect(),
            streams: graph.streams.len(),
        }
    }
}

/// Everything the participants published at one tick, by stream of the tick graph.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    pub tick: u64,
    pub layout: &'a FrameLayout,
    /// The tick's message of each stream of the graph.
    pub slots: &'a [Option<Message>],
    /// Acks received since the previous frame (distributed runs only).
    pub acks: &'a [Ack],
}

impl<'a> Frame<'a> {
    fn slot(&self, id: StreamId) -> Option<&'a Message> {
        self.slots.get(id)?.as_ref()
    }

    /// Every message of the tick, in the graph's order of streams.
    pub fn messages(&self) -> impl Iterator<Item = &'a Message> + '_ {
        (0..self.layout.streams).filter_map(|id| self.slot(id))
    }

    /// The clock's tick message.
    pub fn clock(&self) -> Option<&'a Tick> {
        match self.slot(self.layout.tick?) {
            Some(Message::Tick(t)) => Some(t),
            _ => None,
        }
    }

    /// Index (RL 0, RF1 1 …), state and command of each physical robot that has both.
    pub fn physical(&self) -> impl Iterator<Item = (usize, &'a RobotState, &'a Command)> + '_ {
        self.layout
            .physical
            .iter()
            .enumerate()
            .filter_map(|(i, (s, c))| match (self.slot(*s), self.slot(*c)) {
                (Some(Message::State(s)), Some(Message::Command(c))) => Some((i, s, c)),
                _ => None,
            })
    }

    /// Every physical robot's state, RL first.
    pub fn states(&self) -> impl Iterator<Item = &'a RobotState> + '_ {
        self.layout
            .physical
            .iter()
            .filter_map(|(s, _)| match self.slot(*s) {
                Some(Message::State(s)) => Some(s),
                _ => None,
            })
    }

    /// Every physical robot's command, RL first.
    pub fn commands(&self) -> impl Iterator<Item = &'a Command> + '_ {
        self.layout
            .physical
            .iter()
            .filter_map(|(_, c)| match self.slot(*c) {
                Some(Message::Command(c)) => Some(c),
                _ => None,
            })
    }

    /// RV1 ….
    pub fn virtuals(&self) -> impl Iterator<Item = &'a VirtualState> + '_ {
        self.layout
            .virtuals
            .iter()
            .filter_map(|id| match self.slot(*id) {
                Some(Message::Virtual(v)) => Some(v),
                _ => None,
            })
    }

    /// One per follower.
    pub fn scans(&self) -> impl Iterator<Item = &'a Scan> + '_ {
        self.layout
            .scans
            .iter()
            .filter_map(|id| match self.slot(*id) {
                Some(Message::Scan(s)) => Some(s),
                _ => None,
            })
    }
}

/// Why a run could not be recorded.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// A value of the run is not a finite number: the simulation has diverged.
    #[error(
        "{robot} diverged at tick {tick} (t = {t} s): its {quantity} is {value}; the run is \
         stopped (are the gains or the time step unstable?)"
    )]
    Diverged {
        robot: String,
        tick: u64,
        t: f64,
        quantity: &'static str,
        value: f64,
    },
    /// A figure of the summary is not a finite number, though every state was (the squares of
    /// errors of huge but finite values overflow).
    #[error(
        "{robot}'s {figure} over the run is {value}: the run's errors are too large to measure \
         (is a start, an offset or a gain of the scenario absurdly large?)"
    )]
    NotFinite {
        robot: String,
        figure: &'static str,
        value: f64,
    },
    #[error("interrupted")]
    Interrupted,
}

/// The first value of a robot's message that is not finite, with its name.
#[inline]
fn first_non_finite(values: &[(&'static str, f64)]) -> Option<(&'static str, f64)> {
    values.iter().copied().find(|(_, v)| !v.is_finite())
}

#[inline]
fn diag_values(d: &Diagnostics) -> [(&'static str, f64); 10] {
    [
        ("reference x", d.ref_x),
        ("reference y", d.ref_y),
        ("kinematic error e_x", d.e_x),
        ("kinematic error e_y", d.e_y),
        ("wheel reference η_r,R", d.eta_ref_r),
        ("wheel reference η_r,L", d.eta_ref_l),
        ("avoidance offset x_H", d.offset_x),
        ("avoidance offset y_H", d.offset_y),
        ("observer estimate τ_es,R", d.tau_es_r),
        ("observer estimate τ_es,L", d.tau_es_l),
    ]
}

#[inline]
fn state_values(
    x: f64,
    y: f64,
    theta: f64,
    omega_r: f64,
    omega_l: f64,
) -> [(&'static str, f64); 5] {
    [
        ("x", x),
        ("y", y),
        ("heading θ", theta),
        ("wheel speed ω_R", omega_r),
        ("wheel speed ω_L", omega_l),
    ]
}

/// Refuses a frame holding a value that is not finite, naming the robot and the quantity.
/// The states, virtual states and commands of one tick (`tick`, time `t`).
#[inline]
fn check_finite<'a>(
    tick: u64,
    t: f64,
    states: &[RobotState],
    virtuals: &[VirtualState],
    commands: impl Iterator<Item = &'a Command>,
) -> Result<(), RecordError> {
    let diverged = |robot: String, (quantity, value): (&'static str, f64)| RecordError::Diverged {
        robot,
        tick,
        t,
        quantity,
        value,
    };
    for s in states {
        if let Some(bad) = first_non_finite(&state_values(s.x, s.y, s.theta, s.omega_r, s.omega_l))
        {
            return Err(diverged(s.robot.name(), bad));
        }
    }
    for v in virtuals {
        let torques = [("torque τ_R", v.tau_r), ("torque τ_L", v.tau_l)];
        if let Some(bad) = first_non_finite(&state_values(v.x, v.y, v.theta, v.omega_r, v.omega_l))
            .or_else(|| first_non_finite(&torques))
            .or_else(|| first_non_finite(&diag_values(&v.diag)))
        {
            return Err(diverged(v.robot.name(), bad));
        }
    }
    for c in commands {
        let torques = [("torque τ_R", c.tau_r), ("torque τ_L", c.tau_l)];
        if let Some(bad) =
            first_non_finite(&torques).or_else(|| first_non_finite(&diag_values(&c.diag)))
        {
            return Err(diverged(c.robot.name(), bad));
        }
    }
    Ok(())
}

/// Something else that wants every frame: a recording.
pub trait FrameSink {
    fn frame(&mut self, frame: &Frame<'_>) -> std::io::Result<()>;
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
    fn finish(&mut self) -> std::io::Result<()>;
}

/// The formation slot of a robot at the end of the run, measured with eqs 5–6.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlotSummary {
    pub l_ref: f64,
    pub phi_ref: f64,
    pub l_final: f64,
    pub phi_final: f64,
}

/// Largest value and root mean square of one error over a set of ticks, with the tick of the
/// largest (none over no tick).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ErrorStats {
    pub max: f64,
    pub max_tick: Option<u64>,
    pub rms: f64,
}

/// How far a robot is from its formation slot over a set of ticks, from positions: the
/// distance of its point P from the slot point behind the leader's pose, and |l − l^r|,
/// |φ − φ^r| with l and φ measured by eqs 5–6.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SlotError {
    pub ticks: u64,
    /// |P − slot point| (m).
    pub distance: ErrorStats,
    /// |l − l^r| (m).
    pub l: ErrorStats,
    /// |φ − φ^r| wrapped to [0, π] (rad).
    pub phi: ErrorStats,
}

/// The slot error over the whole run, split into the ticks on which the planner's offset H is
/// not zero ("avoiding") and the others.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FormationError {
    pub all: SlotError,
    pub avoiding: SlotError,
    pub otherwise: SlotError,
    /// Largest |ω_R|, |ω_L| on the avoiding ticks (rad/s); null without any.
    pub max_abs_wheel_speed_avoiding: Option<f64>,
}

/// Mean squared errors over a part of the run: kinematic e_x, e_y (m²), wheel e_ωR, e_ωL
/// ((rad/s)²).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Mse {
    pub ticks: u64,
    pub ex: f64,
    pub ey: f64,
    pub ewr: f64,
    pub ewl: f64,
}

/// The kinematic error of a follower against its virtual robot's point P_V instead of the
/// planner's detour P_V + H: (e_x − x_H, e_y − y_H).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct VirtualError {
    pub mse_ex: f64,
    pub mse_ey: f64,
    pub max_abs_ex: f64,
    pub max_abs_ey: f64,
}

/// The smallest value of a distance over the run and the tick where it happened.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MinAt {
    pub value: f64,
    pub tick: u64,
}

impl MinAt {
    fn keep(slot: &mut Option<MinAt>, value: f64, tick: u64) {
        if slot.is_none_or(|m| value < m.value) {
            *slot = Some(MinAt { value, tick });
        }
    }
}

/// A robot's smallest clearance from the obstacles' edges: from its body (the footprint disc
/// around the axle midpoint, `[robot] footprint`) and from its point P (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Clearance {
    pub body: MinAt,
    /// The obstacle (0-based index into `[[obstacles]]`) nearest the body at `body.tick`.
    pub body_obstacle: usize,
    pub point_p: MinAt,
}

/// The closest another physical robot came to this one: the gap between their bodies (centre
/// distance − two footprints, m), with its tick and the other robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotGap {
    pub body_gap: MinAt,
    pub robot: String,
}

/// The closest two physical robots came: the gap between their bodies (centre distance − two
/// footprints) and the distance between their points P (m), each with the two robots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Closest {
    pub body_gap: MinAt,
    pub body_gap_robots: [String; 2],
    pub point_p: MinAt,
    pub point_p_robots: [String; 2],
}

impl RobotSummary {
    /// The figures a summary table shows of the robot, by name.
    fn figures(&self) -> [(&'static str, f64); 15] {
        let (a, b) = (&self.mse_first_second, &self.mse_rest);
        [
            ("mse_ex", self.mse_ex),
            ("mse_ey", self.mse_ey),
            ("mse_ewr", self.mse_ewr),
            ("mse_ewl", self.mse_ewl),
            ("max_abs_ex", self.max_abs_ex),
            ("max_abs_ey", self.max_abs_ey),
            ("max_abs_wheel_speed", self.max_abs_wheel_speed),
            ("mse_first_second.ex", a.ex),
            ("mse_first_second.ey", a.ey),
            ("mse_first_second.ewr", a.ewr),
            ("mse_first_second.ewl", a.ewl),
            ("mse_rest.ex", b.ex),
            ("mse_rest.ey", b.ey),
            ("mse_rest.ewr", b.ewr),
            ("mse_rest.ewl", b.ewl),
        ]
    }
}

/// Per-robot figures of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotSummary {
    /// Mean over all ticks of the squared kinematic error (m²).
    pub mse_ex: f64,
    pub mse_ey: f64,
    /// Mean over all ticks of the squared wheel-speed error η_r − η ((rad/s)²).
    pub mse_ewr: f64,
    pub mse_ewl: f64,
    pub max_abs_ex: f64,
    pub max_abs_ey: f64,
    /// The same means over the first second of the run and over the rest.
    pub mse_first_second: Mse,
    pub mse_rest: Mse,
    /// Largest |ω_R|, |ω_L| seen (rad/s).
    pub max_abs_wheel_speed: f64,
    /// Smallest distance from the axle midpoint to an obstacle's edge (m); null without obstacles.
    pub min_obstacle_clearance: Option<f64>,
    /// Smallest clearance from the body and from P, with its tick; null without obstacles.
    pub clearance: Option<Clearance>,
    /// For physical robots (RL, RFi): the closest another physical robot came to its body;
    /// null for virtual robots and when it is alone.
    pub closest_robot: Option<RobotGap>,
    /// For virtual robots and followers: the slot behind the leader at the last tick.
    pub slot: Option<SlotSummary>,
    /// For virtual robots and followers: the slot error over the run.
    pub formation: Option<FormationError>,
    /// For followers: the kinematic error against the virtual robot.
    pub against_virtual: Option<VirtualError>,
}

#[derive(Debug, Clone, Copy, Default)]
struct StatsAcc {
    sum_sq: f64,
    max: f64,
    max_tick: Option<u64>,
}

impl StatsAcc {
    fn add(&mut self, e: f64, tick: u64) {
        self.sum_sq += e * e;
        if self.max_tick.is_none() || e > self.max {
            self.max = e;
            self.max_tick = Some(tick);
        }
    }

    fn stats(&self, n: u64) -> ErrorStats {
        ErrorStats {
            max: self.max,
            max_tick: self.max_tick,
            rms: (self.sum_sq / n.max(1) as f64).sqrt(),
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct SlotAcc {
    n: u64,
    /// distance, |Δl|, |Δφ|
    e: [StatsAcc; 3],
}

impl SlotAcc {
    fn add(&mut self, e: [f64; 3], tick: u64) {
        self.n += 1;
        for (acc, e) in self.e.iter_mut().zip(e) {
            acc.add(e, tick);
        }
    }

    fn summary(&self) -> SlotError {
        SlotError {
            ticks: self.n,
            distance: self.e[0].stats(self.n),
            l: self.e[1].stats(self.n),
            phi: self.e[2].stats(self.n),
        }
    }
}

/// What the recorder knows of a robot's slot at one tick.
struct SlotSample {
    /// distance, |Δl|, |Δφ|
    error: [f64; 3],
    avoiding: bool,
    wheel: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct FormationAcc {
    all: SlotAcc,
    avoiding: SlotAcc,
    otherwise: SlotAcc,
    max_wheel_avoiding: Option<f64>,
}

impl FormationAcc {
    fn add(&mut self, sample: &SlotSample, tick: u64) {
        self.all.add(sample.error, tick);
        if sample.avoiding {
            self.avoiding.add(sample.error, tick);
            self.max_wheel_avoiding = Some(
                self.max_wheel_avoiding
                    .map_or(sample.wheel, |m| m.max(sample.wheel)),
            );
        } else {
            self.otherwise.add(sample.error, tick);
        }
    }

    fn summary(&self) -> FormationError {
        FormationError {
            all: self.all.summary(),
            avoiding: self.avoiding.summary(),
            otherwise: self.otherwise.summary(),
            max_abs_wheel_speed_avoiding: self.max_wheel_avoiding,
        }
    }
}

#[derive(Debug, Clone, Default)]
struct Accumulator {
    /// Sums of squared errors e_x, e_y, e_ωR, e_ωL: over the run, over the first second and
    /// over the rest.
    se: [Mse; 3],
    max_e: [f64; 2],
    max_wheel: f64,
    min_clear: Option<f64>,
    min_body: Option<MinAt>,
    /// The obstacle nearest the body at `min_body`'s tick.
    min_body_obstacle: usize,
    min_p: Option<MinAt>,
    /// Smallest body gap to another physical robot, with that robot (index into
    /// `physical_names`).
    min_gap: Option<(MinAt, usize)>,
    formation: Option<FormationAcc>,
    /// Sums of squares and largest |e_x − x_H|, |e_y − y_H| (followers only).
    virtual_se: [f64; 2],
    virtual_max: [f64; 2],
}

/// A robot's distances at one tick: from the axle midpoint, body and P to the nearest
/// obstacle's edge.
struct Clear {
    axle: f64,
    body: f64,
    /// The obstacle nearest the axle midpoint (and so the body).
    obstacle: usize,
    point_p: f64,
}

impl Accumulator {
    fn add(
        &mut self,
        tick: u64,
        first_second: bool,
        diag: &Diagnostics,
        omega_r: f64,
        omega_l: f64,
        clear: Option<Clear>,
    ) {
        let e = [
            diag.e_x,
            diag.e_y,
            diag.eta_ref_r - omega_r,
            diag.eta_ref_l - omega_l,
        ];
        for part in [0, if first_second { 1 } else { 2 }] {
            let part = &mut self.se[part];
            part.ticks += 1;
            for (s, e) in [&mut part.ex, &mut part.ey, &mut part.ewr, &mut part.ewl]
                .into_iter()
                .zip(e)
            {
                *s += e * e;
            }
        }
        self.max_e[0] = self.max_e[0].max(diag.e_x.abs());
        self.max_e[1] = self.max_e[1].max(diag.e_y.abs());
        self.max_wheel = self.max_wheel.max(omega_r.abs()).max(omega_l.abs());
        if let Some(c) = clear {
            self.min_clear = Some(self.min_clear.map_or(c.axle, |m: f64| m.min(c.axle)));
            if self.min_body.is_none_or(|m| c.body < m.value) {
                self.min_body = Some(MinAt {
                    value: c.body,
                    tick,
                });
                self.min_body_obstacle = c.obstacle;
            }
            MinAt::keep(&mut self.min_p, c.point_p, tick);
        }
    }

    /// A follower's kinematic error against its virtual robot, e − H.
    fn add_virtual_error(&mut self, diag: &Diagnostics) {
        let e = [diag.e_x - diag.offset_x, diag.e_y - diag.offset_y];
        for ((se, max), e) in self.virtual_se.iter_mut().zip(&mut self.virtual_max).zip(e) {
            *se += e * e;
            *max = max.max(e.abs());
        }
    }

    fn summary(&self, slot: Option<SlotSummary>, follower: bool, names: &[String]) -> RobotSummary {
        let mean = |m: &Mse| {
            let n = m.ticks.max(1) as f64;
            Mse {
                ticks: m.ticks,
                ex: m.ex / n,
                ey: m.ey / n,
                ewr: m.ewr / n,
                ewl: m.ewl / n,
            }
        };
        let all = mean(&self.se[0]);
        let n = self.se[0].ticks.max(1) as f64;
        RobotSummary {
            mse_ex: all.ex,
            mse_ey: all.ey,
            mse_ewr: all.ewr,
            mse_ewl: all.ewl,
            max_abs_ex: self.max_e[0],
            max_abs_ey: self.max_e[1],
            mse_first_second: mean(&self.se[1]),
            mse_rest: mean(&self.se[2]),
            max_abs_wheel_speed: self.max_wheel,
            min_obstacle_clearance: self.min_clear,
            clearance: self
                .min_body
                .zip(self.min_p)
                .map(|(body, point_p)| Clearance {
                    body,
                    body_obstacle: self.min_body_obstacle,
                    point_p,
                }),
            closest_robot: self.min_gap.map(|(body_gap, j)| RobotGap {
                body_gap,
                robot: names[j].clone(),
            }),
            slot,
            formation: self.formation.as_ref().map(FormationAcc::summary),
            against_virtual: follower.then(|| VirtualError {
                mse_ex: self.virtual_se[0] / n,
                mse_ey: self.virtual_se[1] / n,
                max_abs_ex: self.virtual_max[0],
                max_abs_ey: self.virtual_max[1],
            }),
        }
    }
}

/// What the recorder measured over the whole run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub ticks: u64,
    pub robots: BTreeMap<String, RobotSummary>,
    /// Smallest distance between the axle midpoints of any two physical robots (m).
    pub min_robot_distance: Option<f64>,
    /// The closest any two physical robots came, from their bodies and from their points P.
    pub closest: Option<Closest>,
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
    sink: Option<Box<dyn FrameSink + 'w>>,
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
            sink: None,
        })
    }

    /// Also hands every frame to `sink`.
    pub fn with_sink(mut self, sink: Option<Box<dyn FrameSink + 'w>>) -> Self {
        self.sink = sink;
        self
    }

    /// Whether frames go to a sink too (a recording), which may want every ack.
    pub fn has_sink(&self) -> bool {
        self.sink.is_some()
    }

    /// Hands an event of the run to the sink ([`FrameSink::event`]), if there is one.
    pub fn event(
        &mut self,
        channel: &str,
        tick: u64,
        value: &serde_json::Value,
    ) -> std::io::Result<()> {
        match self.sink.as_mut() {
            Some(sink) => sink.event(channel, tick, value),
            None => Ok(()),
        }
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
        let robot = Pose { x, y, theta };
        let target = self.slots[i];
        let m = sbc::measure(leader, &robot, self.d);
        [
            (robot.point_p(self.d) - sbc::slot_point(leader, target)).norm(),
            (m.l - target.l).abs(),
            wrap_angle(m.phi - target.phi).abs(),
        ]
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
        if let Some(sink) = self.sink.as_mut() {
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
        if let Some(sink) = self.sink.as_mut() {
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
