//! The scenario loader: TOML in `configs/`, the single source of truth of a run.
//!
//! [`Scenario::load`] reads a file, rejects unknown keys, non-finite and out-of-range numbers
//! with an error that names the file, the line and the key, and returns the resolved scenario
//! that every participant is built from ([`crate::participants::build`]).

use crate::avoid::{PlannerKind, Side};
use crate::control::sbc::SbcGains;
use crate::limits::{MAX_FOLLOWERS, MAX_OBSTACLES, MAX_SCENARIO_BYTES, MAX_TICKS, MAX_WAYPOINTS};
use crate::model::RobotParams;
use crate::reference::Reference;
use ipc_types::RobotId;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// A bad scenario: what is wrong, where, and what to do.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{file}: cannot read the scenario: {source}")]
    Read {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}:{line}: {message}")]
    Invalid {
        file: String,
        line: usize,
        key: String,
        message: String,
    },
    #[error("unknown scenario '{name}': no such file, and no {tried} (known scenarios: {known})")]
    UnknownName {
        name: String,
        tried: String,
        known: String,
    },
    #[error("{file}: the scenario is larger than {max} bytes (limits.rs)")]
    TooLarge { file: String, max: u64 },
    #[error("{0}")]
    Override(String),
}

fn default_wheel_limit() -> f64 {
    100.0
}
fn default_substeps() -> u32 {
    4
}
fn default_sensor_range() -> f64 {
    0.8
}
fn default_observer_gain() -> f64 {
    50.0
}
fn default_sbc() -> SbcGains {
    SbcGains { k1: 5.0, k2: 5.0 }
}

/// A start offset (m, m, rad) from where a robot would sit exactly on its reference or slot.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartError {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// Kinematic gain k (eqs 11, 12) and CTC gains (eq 2) of one robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeaderSpec {
    pub k: f64,
    pub kp: f64,
    pub kd: f64,
    pub ki: f64,
    pub kr: f64,
    /// Disturbance observer (eq 4) on or off.
    #[serde(default)]
    pub dob: bool,
    #[serde(default = "default_observer_gain")]
    pub observer_gain: f64,
    #[serde(default)]
    pub initial_error: StartError,
}

/// CTC gains of every virtual robot (defaults to the leader's, as in the paper).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualSpec {
    pub kp: f64,
    pub kd: f64,
    pub ki: f64,
    pub kr: f64,
}

/// One follower, its virtual robot's slot and its planner.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FollowerSpec {
    /// Slot distance l (m) and bearing φ (rad) of its virtual robot behind the leader.
    pub l: f64,
    pub phi: f64,
    #[serde(default = "planner_none")]
    pub planner: PlannerKind,
    /// Side it passes obstacles on; default right for odd followers, left for even.
    #[serde(default)]
    pub side: Option<Side>,
    pub k: f64,
    pub kp: f64,
    pub kd: f64,
    pub ki: f64,
    pub kr: f64,
    #[serde(default)]
    pub dob: bool,
    #[serde(default = "default_observer_gain")]
    pub observer_gain: f64,
    /// The follower's start relative to its virtual robot's start.
    #[serde(default)]
    pub initial_error: StartError,
    /// The virtual robot's start relative to its slot (heading relative to the leader's).
    #[serde(default)]
    pub virtual_initial_error: StartError,
}

fn planner_none() -> PlannerKind {
    PlannerKind::None
}

/// A round obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    pub x: f64,
    pub y: f64,
    pub radius: f64,
}

/// τ_d(t) = amplitude·(sin 2πft, cos 2πft) + step·(1, 1) for t ≥ step_time, on the listed
/// physical robots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    pub robots: Vec<String>,
    pub amplitude: f64,
    pub frequency: f64,
    #[serde(default)]
    pub step: f64,
    #[serde(default)]
    pub step_time: f64,
}

impl Disturbance {
    pub fn at(&self, t: f64) -> nalgebra::Vector2<f64> {
        let (s, c) = (std::f64::consts::TAU * self.frequency * t).sin_cos();
        let step = if t >= self.step_time { self.step } else { 0.0 };
        nalgebra::Vector2::new(self.amplitude * s + step, self.amplitude * c + step)
    }
}

/// How avoidance manoeuvres are timed (docs/avoidance.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerTiming {
    pub blend_in: f64,
    pub blend_out: f64,
    pub min_speed: f64,
    pub margin: f64,
    pub turn_filter: f64,
}

impl Default for PlannerTiming {
    fn default() -> Self {
        Self {
            blend_in: 1.0,
            blend_out: 2.0,
            min_speed: 0.05,
            margin: 0.1,
            turn_filter: 1.0,
        }
    }
}

/// A resolved scenario, exactly as in its file plus its name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Tick period (s).
    pub dt: f64,
    /// Simulated length (s); the run has round(duration/dt) ticks.
    pub duration: f64,
    /// Wheel-speed limit (rad/s), for η_r and for the motors.
    #[serde(default = "default_wheel_limit")]
    pub wheel_limit: f64,
    /// RK4 sub-steps of the plant per tick.
    #[serde(default = "default_substeps")]
    pub substeps: u32,
    /// Range-sensor radius (m) from a follower's point P to an obstacle's edge.
    #[serde(default = "default_sensor_range")]
    pub sensor_range: f64,
    /// Robots start at rest instead of moving with their reference.
    #[serde(default)]
    pub at_rest: bool,
    #[serde(default)]
    pub robot: RobotParams,
    /// Discretisation of eq 2's K_d ė: "resolved" (default) or "backward-difference".
    #[serde(default)]
    pub ctc_derivative: crate::control::ctc::DerivativeForm,
    #[serde(default = "default_sbc")]
    pub sbc: SbcGains,
    pub reference: Reference,
    pub leader: LeaderSpec,
    #[serde(default, rename = "virtual")]
    pub virtual_gains: Option<VirtualSpec>,
    pub followers: Vec<FollowerSpec>,
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    #[serde(default)]
    pub disturbance: Option<Disturbance>,
    #[serde(default)]
    pub planner: PlannerTiming,
    /// What happens when a participant dies, by participant (`RF1 = "brake"`); `wait` for any
    /// not listed.
    #[serde(default)]
    pub policies: std::collections::BTreeMap<String, Policy>,
}

/// What the run does when a participant dies (docs/faults.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Policy {
    /// Restart it from its last snapshot and wait for it: the run stays bit-identical.
    #[default]
    Wait,
    /// Go on without it: the world keeps applying its last command.
    Hold,
    /// Go on without it: its wheels are braked to zero.
    Brake,
    /// Go on without it: no torque, the robot coasts.
    Drop,
}

impl Policy {
    pub fn parse(text: &str) -> Option<Policy> {
        match text {
            "wait" => Some(Policy::Wait),
            "hold" => Some(Policy::Hold),
            "brake" => Some(Policy::Brake),
            "drop" => Some(Policy::Drop),
            _ => None,
        }
    }

    /// The policy of participant `name` (clock, world, RL, RV1, RF1 …).
    pub fn of(policies: &std::collections::BTreeMap<String, Policy>, name: &str) -> Policy {
        policies.get(name).copied().unwrap_or_default()
    }
}

/// Where a problem is: a key path like `followers[1].phi`.
#[derive(Debug, Clone)]
enum Seg {
    Key(&'static str),
    Index(usize),
}

struct Problem {
    path: Vec<Seg>,
    message: String,
}

fn path_string(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// Collects range problems with their key paths.
struct Checker {
    problems: Vec<Problem>,
}

impl Checker {
    fn check(&mut self, path: &[Seg], value: f64, ok: bool, expect: &str) {
        let message = if !value.is_finite() {
            format!(
                "`{}` must be a finite number, got {value}",
                path_string(path)
            )
        } else if !ok {
            format!(
                "`{}` = {value} is out of range: {expect}",
                path_string(path)
            )
        } else {
            return;
        };
        self.problems.push(Problem {
            path: path.to_vec(),
            message,
        });
    }
    fn positive(&mut self, path: &[Seg], v: f64) {
        self.check(path, v, v > 0.0, "it must be > 0");
    }
    fn non_negative(&mut self, path: &[Seg], v: f64) {
        self.check(path, v, v >= 0.0, "it must be ≥ 0");
    }
    fn finite(&mut self, path: &[Seg], v: f64) {
        self.check(path, v, true, "");
    }
    fn fail(&mut self, path: &[Seg], message: String) {
        self.problems.push(Problem {
            path: path.to_vec(),
            message,
        });
    }
}

fn k(name: &'static str) -> Seg {
    Seg::Key(name)
}

impl Scenario {
    /// Loads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        use std::io::Read as _;
        let file = path.display().to_string();
        let read = |source| ScenarioError::Read {
            file: file.clone(),
            source,
        };
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .map_err(read)?
            .take(MAX_SCENARIO_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(read)?;
        if bytes.len() as u64 > MAX_SCENARIO_BYTES {
            return Err(ScenarioError::TooLarge {
                file,
                max: MAX_SCENARIO_BYTES,
            });
        }
        let text = String::from_utf8(bytes).map_err(|e| ScenarioError::Invalid {
            file: file.clone(),
            line: line_of_bytes(e.as_bytes(), e.utf8_error().valid_up_to()),
            key: String::new(),
            message: "the file is not UTF-8 text".into(),
        })?;
        let stem = path
            .file_stem()
            .map(|s| name_from_stem(&s.to_string_lossy()))
            .unwrap_or_default();
        Self::parse(&text, &file, &stem)
    }

    /// Parses and validates scenario text; `file` names it in errors, `default_name` is used
    /// when the file has no `name`.
    pub fn parse(text: &str, file: &str, default_name: &str) -> Result<Scenario, ScenarioError> {
        let mut scenario: Scenario = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| line_of(text, s.start)).unwrap_or(1);
            ScenarioError::Invalid {
                file: file.to_string(),
                line,
                key: String::new(),
                message: with_suggestion(e.message()),
            }
        })?;
        if scenario.name.is_empty() {
            scenario.name = default_name.to_string();
        }
        let problems = scenario.problems();
        if let Some(p) = problems.into_iter().next() {
            return Err(ScenarioError::Invalid {
                file: file.to_string(),
                line: locate(text, &p.path),
                key: path_string(&p.path),
                message: p.message,
            });
        }
        Ok(scenario)
    }

    /// Every range problem, in file order of the checks.
    fn problems(&self) -> Vec<Problem> {
        let mut c = Checker {
            problems: Vec::new(),
        };
        if !valid_name(&self.name) {
            c.fail(
                &[k("name")],
                format!(
                    "`name` = {:?}: a scenario name names its run folder, so it is 1 to 64 \
                     letters, digits, '-', '_' or '.', not starting with '.'",
                    self.name
                ),
            );
        }
        c.positive(&[k("dt")], self.dt);
        c.positive(&[k("duration")], self.duration);
        if self.dt > 0.0 && self.duration > 0.0 && self.duration.is_finite() {
            let ticks = (self.duration / self.dt).round();
            if ticks < 1.0 {
                c.fail(
                    &[k("duration")],
                    format!(
                        "`duration` = {} is shorter than half a tick of dt = {}: the run would \
                         have no tick",
                        self.duration, self.dt
                    ),
                );
            } else if ticks > MAX_TICKS as f64 {
                c.fail(
                    &[k("duration")],
                    format!(
                        "`duration` = {} is {ticks} ticks of dt = {}: more than {MAX_TICKS}",
                        self.duration, self.dt
                    ),
                );
            }
        }
        c.positive(&[k("wheel_limit")], self.wheel_limit);
        if !(1..=1000).contains(&self.substeps) {
            c.fail(
                &[k("substeps")],
                format!("`substeps` = {} is out of range: 1 to 1000", self.substeps),
            );
        }
        c.positive(&[k("sensor_range")], self.sensor_range);
        let p = &self.robot;
        for (name, v) in [
            ("r", p.r),
            ("b", p.b),
            ("d", p.d),
            ("m_c", p.m_c),
            ("i_c", p.i_c),
            ("i_w", p.i_w),
        ] {
            c.positive(&[k("robot"), k(name)], v);
        }
        c.non_negative(&[k("robot"), k("m_w")], p.m_w);
        c.non_negative(&[k("robot"), k("i_m")], p.i_m);
        c.positive(&[k("sbc"), k("k1")], self.sbc.k1);
        c.positive(&[k("sbc"), k("k2")], self.sbc.k2);
        self.check_reference(&mut c);
        let l = &self.leader;
        self.check_gains(
            &mut c,
            &[k("leader")],
            [l.k, l.kp, l.kd, l.ki, l.kr],
            l.observer_gain,
        );
        check_start(&mut c, &[k("leader"), k("initial_error")], &l.initial_error);
        if let Some(v) = &self.virtual_gains {
            self.check_gains(&mut c, &[k("virtual")], [1.0, v.kp, v.kd, v.ki, v.kr], 1.0);
        }
        if self.followers.is_empty() {
            c.fail(
                &[k("followers")],
                "a scenario needs at least one [[followers]] table".into(),
            );
        }
        if self.followers.len() > MAX_FOLLOWERS {
            c.fail(
                &[k("followers")],
                format!(
                    "{} [[followers]]: at most {MAX_FOLLOWERS} (limits.rs)",
                    self.followers.len()
                ),
            );
        }
        for (i, f) in self.followers.iter().enumerate() {
            let at = [k("followers"), Seg::Index(i)];
            c.positive(&[at[0].clone(), at[1].clone(), k("l")], f.l);
            c.finite(&[at[0].clone(), at[1].clone(), k("phi")], f.phi);
            self.check_gains(&mut c, &at, [f.k, f.kp, f.kd, f.ki, f.kr], f.observer_gain);
            check_start(
                &mut c,
                &[at[0].clone(), at[1].clone(), k("initial_error")],
                &f.initial_error,
            );
            check_start(
                &mut c,
                &[at[0].clone(), at[1].clone(), k("virtual_initial_error")],
                &f.virtual_initial_error,
            );
        }
        if self.obstacles.len() > MAX_OBSTACLES {
            c.fail(
                &[k("obstacles")],
                format!(
                    "{} [[obstacles]]: at most {MAX_OBSTACLES} (limits.rs)",
                    self.obstacles.len()
                ),
            );
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let at = |key| [k("obstacles"), Seg::Index(i), k(key)];
            c.finite(&at("x"), o.x);
            c.finite(&at("y"), o.y);
            c.positive(&at("radius"), o.radius);
        }
        if let Some(d) = &self.disturbance {
            let at = |key| [k("disturbance"), k(key)];
            c.finite(&at("amplitude"), d.amplitude);
            c.non_negative(&at("frequency"), d.frequency);
            c.finite(&at("step"), d.step);
            c.non_negative(&at("step_time"), d.step_time);
            for name in &d.robots {
                let known = RobotId::parse(name).is_some_and(|id| match id.role {
                    RobotId::LEADER => true,
                    RobotId::FOLLOWER => (id.index as usize) <= self.followers.len(),
                    _ => false,
                });
                if !known {
                    c.fail(
                        &at("robots"),
                        format!(
                            "`disturbance.robots` names '{name}', which is not a physical robot of \
                             this scenario (RL, RF1 … RF{})",
                            self.followers.len()
                        ),
                    );
                }
            }
        }
        for message in self.policy_problems() {
            c.fail(&[k("policies")], message);
        }
        let t = &self.planner;
        c.positive(&[k("planner"), k("blend_in")], t.blend_in);
        c.positive(&[k("planner"), k("blend_out")], t.blend_out);
        c.positive(&[k("planner"), k("min_speed")], t.min_speed);
        c.non_negative(&[k("planner"), k("margin")], t.margin);
        c.positive(&[k("planner"), k("turn_filter")], t.turn_filter);
        c.problems
    }

    /// What is wrong with `policies`: a name that is no participant of this scenario, or a
    /// policy other than `wait` for the clock or the world. Also checked after `--policy`.
    pub fn policy_problems(&self) -> Vec<String> {
        let mut problems = Vec::new();
        for (name, policy) in &self.policies {
            let known = RobotId::parse(name).is_some_and(|id| match id.role {
                RobotId::LEADER => true,
                _ => (id.index as usize) <= self.followers.len(),
            });
            let fixed = name == "clock" || name == "world";
            if fixed && *policy != Policy::Wait {
                problems.push(format!(
                    "`policies.{name}`: the run cannot go on without the {name}; only \"wait\" applies"
                ));
            } else if !known && !fixed {
                problems.push(format!(
                    "`policies` names '{name}', which is no participant of this scenario \
                     (clock, world, RL, RV1 … RV{n}, RF1 … RF{n})",
                    n = self.followers.len()
                ));
            }
        }
        problems
    }

    fn check_reference(&self, c: &mut Checker) {
        let at = |key| [k("reference"), k(key)];
        match &self.reference {
            Reference::Circle {
                radius,
                rate,
                center,
            } => {
                c.positive(&at("radius"), *radius);
                c.finite(&at("rate"), *rate);
                c.finite(&at("center"), center[0]);
                c.finite(&at("center"), center[1]);
            }
            Reference::Eight {
                ax,
                ay,
                wx,
                wy,
                center,
            } => {
                for (name, v) in [("ax", ax), ("ay", ay), ("wx", wx), ("wy", wy)] {
                    c.finite(&at(name), *v);
                }
                c.finite(&at("center"), center[0]);
                c.finite(&at("center"), center[1]);
            }
            Reference::Waypoints { points, speed } => {
                c.positive(&at("speed"), *speed);
                if points.len() > MAX_WAYPOINTS {
                    c.fail(
                        &at("points"),
                        format!(
                            "`reference.points` has {} points: at most {MAX_WAYPOINTS}",
                            points.len()
                        ),
                    );
                }
                if points.len() < 2 {
                    c.fail(
                        &at("points"),
                        "`reference.points` needs at least two [x, y] points".into(),
                    );
                }
                for p in points {
                    c.finite(&at("points"), p[0]);
                    c.finite(&at("points"), p[1]);
                }
            }
        }
    }

    fn check_gains(&self, c: &mut Checker, at: &[Seg], gains: [f64; 5], observer_gain: f64) {
        let key = |name| {
            let mut p = at.to_vec();
            p.push(k(name));
            p
        };
        c.positive(&key("k"), gains[0]);
        c.non_negative(&key("kp"), gains[1]);
        c.non_negative(&key("kd"), gains[2]);
        c.non_negative(&key("ki"), gains[3]);
        c.non_negative(&key("kr"), gains[4]);
        let ok = observer_gain > 0.0 && observer_gain * self.dt < 2.0;
        c.check(
            &key("observer_gain"),
            observer_gain,
            ok,
            &format!(
                "it must be > 0 and below 2/dt = {} for the explicit observer to be stable",
                2.0 / self.dt
            ),
        );
    }

    /// Number of ticks: round(duration / dt).
    pub fn ticks(&self) -> u64 {
        (self.duration / self.dt).round() as u64
    }

    /// The CTC gains of the virtual robots.
    pub fn virtual_spec(&self) -> VirtualSpec {
        self.virtual_gains.unwrap_or(VirtualSpec {
            kp: self.leader.kp,
            kd: self.leader.kd,
            ki: self.leader.ki,
            kr: self.leader.kr,
        })
    }

    /// The side follower `i` (0-based) passes obstacles on.
    pub fn follower_side(&self, i: usize) -> Side {
        self.followers[i].side.unwrap_or(if i.is_multiple_of(2) {
            Side::Right
        } else {
            Side::Left
        })
    }

    /// This scenario with `n` followers. Fewer than in the file keeps the first `n`; more
    /// repeats the file's followers one slot distance further back each round: with the
    /// paper's two, RF3 and RF4 take RF1's and RF2's bearing, gains and side at 2l, and so on.
    pub fn with_followers(&self, n: usize) -> Result<Scenario, ScenarioError> {
        if n == 0 || n > MAX_FOLLOWERS {
            return Err(ScenarioError::Override(format!(
                "--followers {n}: a run has 1 to {MAX_FOLLOWERS} followers (limits.rs)"
            )));
        }
        let mut s = self.clone();
        if n <= s.followers.len() {
            s.followers.truncate(n);
        } else {
            let base = self.followers.len();
            for i in base..n {
                let mut f = self.followers[i % base];
                f.l *= (i / base + 1) as f64;
                f.side = Some(self.follower_side(i % base));
                s.followers.push(f);
            }
            s.name = format!("{}-{}f", self.name, n);
        }
        if let Some(d) = &mut s.disturbance {
            d.robots.retain(|r| {
                RobotId::parse(r)
                    .is_some_and(|id| id.role != RobotId::FOLLOWER || (id.index as usize) <= n)
            });
        }
        Ok(s)
    }

    /// SHA-256 of the scenario's canonical binary form: a participant built from a scenario
    /// with another hash refuses to join the run.
    pub fn hash(&self) -> String {
        let bytes = self.to_bytes();
        let digest = Sha256::digest(&bytes);
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// The canonical binary form handed to every participant: a bincode string holding the
    /// resolved scenario as TOML (the reference's `kind` tag needs a self-describing format;
    /// TOML writes every f64 so that it reads back to the same bits).
    pub fn to_bytes(&self) -> Vec<u8> {
        // a validated scenario holds only finite numbers, strings and tables: both steps succeed
        let text = toml::to_string(self).unwrap_or_default();
        bincode::encode_to_vec(text, bincode::config::standard()).unwrap_or_default()
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Scenario, ScenarioError> {
        let (text, _): (String, usize) =
            bincode::decode_from_slice(bytes, bincode::config::standard())
                .map_err(|e| ScenarioError::Override(format!("bad scenario blob: {e}")))?;
        toml::from_str(&text)
            .map_err(|e| ScenarioError::Override(format!("bad scenario blob: {e}")))
    }
}

fn check_start(c: &mut Checker, at: &[Seg], s: &StartError) {
    for (name, v) in [("x", s.x), ("y", s.y), ("theta", s.theta)] {
        let mut p = at.to_vec();
        p.push(k(name));
        c.finite(&p, v);
    }
}

/// Whether `name` can name a run folder: 1 to 64 of `[A-Za-z0-9._-]`, not starting with `.`.
pub fn valid_name(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && !name.starts_with('.')
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
}

/// A scenario name from a file name: characters a run folder's name may not have become `_`.
fn name_from_stem(stem: &str) -> String {
    let mut name: String = stem
        .chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if name.starts_with('.') {
        name.replace_range(..1, "_");
    }
    name
}

/// 1-based line of a byte offset in bytes that may not be UTF-8.
fn line_of_bytes(bytes: &[u8], offset: usize) -> usize {
    bytes[..offset.min(bytes.len())]
        .iter()
        .filter(|b| **b == b'\n')
        .count()
        + 1
}

/// 1-based line of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The line of the deepest part of `path` present in the document (1 if none is).
fn locate(text: &str, path: &[Seg]) -> usize {
    let Ok(doc) = toml_edit::Document::parse(text) else {
        return 1;
    };
    let mut item = doc.as_item();
    let mut line = 1;
    for seg in path {
        let next = match seg {
            Seg::Key(key) => item.get(*key),
            Seg::Index(i) => item.get(*i),
        };
        let Some(next) = next else { break };
        item = next;
        if let Some(span) = item.span() {
            line = line_of(text, span.start);
        } else if let Some(span) = item.as_table().and_then(|t| t.span()) {
            line = line_of(text, span.start);
        }
    }
    line
}

/// Adds "did you mean" to serde's "unknown field `x`, expected one of `a`, `b`" messages.
fn with_suggestion(message: &str) -> String {
    let message = message.trim().to_string();
    let Some(rest) = message.strip_prefix("unknown field `") else {
        return message;
    };
    let Some((bad, expected)) = rest.split_once('`') else {
        return message;
    };
    let best = expected
        .split('`')
        .skip(1)
        .step_by(2)
        .map(|cand| (strsim::jaro_winkler(bad, cand), cand))
        .max_by(|a, b| a.0.total_cmp(&b.0));
    match best {
        Some((score, cand)) if score > 0.8 => {
            format!("unknown key '{bad}' (did you mean '{cand}'?); {message}")
        }
        _ => message,
    }
}

/// Resolves a scenario argument: an existing file, or a name looked up as `<name>.toml` in
/// `$FORMATION_CONFIGS`, `./configs` and the `configs/` of the source tree this was built from.
pub fn resolve(arg: &str) -> Result<PathBuf, ScenarioError> {
    let as_path = Path::new(arg);
    if as_path.is_file() {
        return Ok(as_path.to_path_buf());
    }
    let dirs = config_dirs();
    let file = format!("{}.toml", arg.trim_end_matches(".toml"));
    for dir in &dirs {
        let candidate = dir.join(&file);
        if candidate.is_file() {
            return Ok(candidate);
        }
    }
    let mut known: Vec<String> = dirs
        .iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flatten()
        .filter_map(|e| {
            let p = e.ok()?.path();
            if p.extension()? != "toml" {
                return None;
            }
            Some(p.file_stem()?.to_string_lossy().into_owned())
        })
        .collect();
    known.sort();
    known.dedup();
    Err(ScenarioError::UnknownName {
        name: arg.to_string(),
        tried: dirs
            .iter()
            .map(|d| d.join(&file).display().to_string())
            .collect::<Vec<_>>()
            .join(" or "),
        known: if known.is_empty() {
            "none found".into()
        } else {
            known.join(", ")
        },
    })
}

/// Folders searched for scenario names.
pub fn config_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(d) = std::env::var_os("FORMATION_CONFIGS") {
        dirs.push(PathBuf::from(d));
    }
    dirs.push(PathBuf::from("configs"));
    dirs.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs"));
    dirs
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
dt = 0.01
duration = 1.0

[reference]
kind = "circle"
radius = 4.0
rate = 0.05

[leader]
k = 10.0
kp = 30.0
kd = 0.47
ki = 1100.0
kr = 0.7

[[followers]]
l = 0.7745
phi = 3.926
k = 60.0
kp = 80.0
kd = 1.1
ki = 100.0
kr = 0.4
"#;

    fn err(text: &str) -> String {
        Scenario::parse(text, "configs/x.toml", "x")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn minimal_scenario_loads_with_defaults() {
        let s = Scenario::parse(MINIMAL, "x.toml", "x").unwrap();
        assert_eq!(s.name, "x");
        assert_eq!(s.ticks(), 100);
        assert_eq!(s.wheel_limit, 100.0);
        assert_eq!(s.robot, RobotParams::PAPER);
        assert_eq!(s.follower_side(0), Side::Right);
    }

    #[test]
    fn unknown_key_names_line_and_suggests() {
        let text = MINIMAL.replace("kr = 0.4", "kr = 0.4\nobsever_gain = 3.0");
        let e = err(&text);
        assert!(e.starts_with("configs/x.toml:25:"), "{e}");
        assert!(e.contains("did you mean 'observer_gain'"), "{e}");
    }

    #[test]
    fn non_finite_number_names_key_and_line() {
        let text = MINIMAL.replace("phi = 3.926", "phi = nan");
        let e = err(&text);
        assert!(e.starts_with("configs/x.toml:19:"), "{e}");
        assert!(e.contains("followers[0].phi"), "{e}");
    }

    #[test]
    fn out_of_range_number_names_key_and_line() {
        let text = MINIMAL.replace("dt = 0.01", "dt = -0.01");
        let e = err(&text);
        assert!(
            e.starts_with("configs/x.toml:2:") && e.contains("`dt`"),
            "{e}"
        );
        let text = MINIMAL.replace("kr = 0.4", "kr = 0.4\ndob = true\nobserver_gain = 500.0");
        let e = err(&text);
        assert!(
            e.contains("followers[0].observer_gain") && e.contains(":26:"),
            "{e}"
        );
    }

    #[test]
    fn bad_reference_kind_is_an_error() {
        let e = err(&MINIMAL.replace("kind = \"circle\"", "kind = \"square\""));
        assert!(e.contains(":6:") && e.contains("square"), "{e}");
    }

    #[test]
    fn followers_override_extends_the_chevron() {
        let s = Scenario::parse(MINIMAL, "x.toml", "x").unwrap();
        let s8 = s.with_followers(8).unwrap();
        assert_eq!(s8.followers.len(), 8);
        assert!((s8.followers[7].l - 8.0 * 0.7745).abs() < 1e-12);
        assert_eq!(s8.follower_side(7), Side::Right);
        assert!(s.with_followers(0).is_err());
    }

    #[test]
    fn hash_changes_with_content() {
        let a = Scenario::parse(MINIMAL, "x.toml", "x").unwrap();
        let mut b = a.clone();
        b.followers[0].kp = 81.0;
        assert_ne!(a.hash(), b.hash());
        assert_eq!(a, Scenario::from_bytes(&a.to_bytes()).unwrap());
    }

    #[test]
    fn unknown_name_lists_known_scenarios() {
        let e = resolve("no-such-scenario").unwrap_err().to_string();
        assert!(e.contains("unknown scenario 'no-such-scenario'"), "{e}");
    }
}

/// No text, however malformed, panics the loader, nor a scenario it accepts the participants
/// built from it (run briefly in CI: `PROPTEST_CASES` raises the count).
#[cfg(test)]
mod no_panic {
    use super::*;
    use proptest::prelude::*;

    fn paper_scenarios() -> Vec<String> {
        config_dirs()
            .iter()
            .filter_map(|d| std::fs::read_dir(d).ok())
            .flatten()
            .flatten()
            .filter(|e| e.path().extension().is_some_and(|x| x == "toml"))
            .filter_map(|e| std::fs::read_to_string(e.path()).ok())
            .collect()
    }

    /// A loaded scenario must build and step without panicking, whatever its numbers.
    fn exercise(s: &Scenario) {
        let _ = s.ticks();
        let _ = s.hash();
        let _ = Scenario::from_bytes(&s.to_bytes());
        let mut short = s.clone();
        short.duration = (3.0 * s.dt).min(s.duration);
        let mut rec = crate::record::Recorder::new(&short, None).unwrap();
        let stop = std::sync::atomic::AtomicBool::new(false);
        let _ = crate::inproc::run(&short, 1, &mut rec, &stop, 0, &mut |_, _| {});
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        #[test]
        fn any_text_is_a_scenario_or_a_clear_error(text in "\\PC{0,300}") {
            if let Ok(s) = Scenario::parse(&text, "x.toml", "x") {
                exercise(&s);
            }
        }

        #[test]
        fn a_paper_scenario_with_any_edits_loads_or_fails_cleanly(
            which in 0usize..16,
            edits in proptest::collection::vec((any::<proptest::sample::Index>(), "\\PC{0,6}"), 1..6),
        ) {
            let all = paper_scenarios();
            prop_assume!(!all.is_empty());
            let mut text = all[which % all.len()].clone();
            for (at, insert) in edits {
                let mut i = at.index(text.len() + 1);
                while !text.is_char_boundary(i) {
                    i -= 1;
                }
                // replace the next few characters by the insert
                let end = (i + insert.len()).min(text.len());
                let mut end = end;
                while !text.is_char_boundary(end) {
                    end += 1;
                }
                text.replace_range(i..end, &insert);
            }
            match Scenario::parse(&text, "x.toml", "x") {
                Ok(s) => exercise(&s),
                Err(e) => prop_assert!(e.to_string().starts_with("x.toml:"), "{e}"),
            }
        }

        #[test]
        fn any_number_in_any_field_loads_or_fails_cleanly(
            field in 0usize..64,
            value in prop_oneof![
                any::<f64>().prop_map(|v| format!("{v:e}")),
                Just("nan".to_string()),
                Just("-inf".to_string()),
                Just("1e308".to_string()),
                Just("-0.0".to_string()),
                any::<i64>().prop_map(|v| v.to_string()),
            ],
            followers in 1usize..200,
        ) {
            let all = paper_scenarios();
            prop_assume!(!all.is_empty());
            let text = &all[field % all.len()];
            // the field-th `key = number` line gets the value
            let mut n = 0;
            let edited: String = text
                .lines()
                .map(|l| {
                    let number = l.split_once(" = ").filter(|(_, v)| v.parse::<f64>().is_ok());
                    match number {
                        Some((k, _)) => {
                            n += 1;
                            if n == field / all.len().max(1) + 1 {
                                format!("{k} = {value}\n")
                            } else {
                                format!("{l}\n")
                            }
                        }
                        None => format!("{l}\n"),
                    }
                })
                .collect();
            if let Ok(s) = Scenario::parse(&edited, "x.toml", "x") {
                if let Ok(s) = s.with_followers(followers) {
                    exercise(&s);
                }
            }
        }
    }
}
