//! A scenario: TOML in `configs/`, the single source of truth of a run. This file is its
//! schema (every key and its default); [`load`] reads a file and says exactly where it is
//! wrong, [`validate`] holds the range checks and limits, [`wire`] the canonical form handed
//! to every participant (and its hash). Every participant is built from the resolved scenario
//! ([`crate::participants::build`]).

mod load;
mod validate;
mod wire;

pub use load::{config_dirs, resolve};
pub use validate::valid_name;

use crate::limits::MAX_FOLLOWERS;
use formation_maths::avoid::{PlannerKind, PlannerTiming, Side};
use formation_maths::control::ctc::CtcGains;
use formation_maths::control::sbc::SbcGains;
use formation_maths::model::RobotParams;
use formation_maths::reference::Reference;
use ipc_types::RobotId;
use serde::{Deserialize, Serialize};

/// A bad scenario: what is wrong, where, and what to do.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{file}: cannot read the scenario: {error}")]
    Read { file: String, error: std::io::Error },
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
    /// `kp kd ki kr`, written beside `k` in the file.
    #[serde(flatten)]
    pub gains: CtcGains,
    /// Disturbance observer (eq 4) on or off.
    #[serde(default)]
    pub dob: bool,
    #[serde(default = "default_observer_gain")]
    pub observer_gain: f64,
    #[serde(default)]
    pub initial_error: StartError,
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
    /// `kp kd ki kr`, written beside `k` in the file.
    #[serde(flatten)]
    pub gains: CtcGains,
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
    pub ctc_derivative: formation_maths::control::ctc::DerivativeForm,
    #[serde(default = "default_sbc")]
    pub sbc: SbcGains,
    pub reference: Reference,
    pub leader: LeaderSpec,
    /// CTC gains of every virtual robot (`[virtual]`; the leader's when absent, as in the
    /// paper).
    #[serde(default, rename = "virtual")]
    pub virtual_gains: Option<CtcGains>,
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
    /// Which host runs a participant, by participant (`RF2 = "b"`), for a run spread over hosts
    /// (each host named by `formation run --host b=…`); those not listed run with the
    /// orchestrator. `--place` overrides it; an in-process run ignores it.
    #[serde(default)]
    pub placement: std::collections::BTreeMap<String, String>,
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
    const ALL: [Policy; 4] = [Policy::Wait, Policy::Hold, Policy::Brake, Policy::Drop];

    pub fn parse(text: &str) -> Option<Policy> {
        Self::ALL.into_iter().find(|p| p.name() == text)
    }

    /// As written in a scenario, a `--policy` and a fault record: `wait`, `hold`, …
    pub fn name(self) -> &'static str {
        match self {
            Policy::Wait => "wait",
            Policy::Hold => "hold",
            Policy::Brake => "brake",
            Policy::Drop => "drop",
        }
    }

    /// The policy of participant `name` (clock, world, RL, RV1, RF1 …).
    pub fn of(policies: &std::collections::BTreeMap<String, Policy>, name: &str) -> Policy {
        policies.get(name).copied().unwrap_or_default()
    }
}

impl Scenario {
    /// Number of ticks: round(duration / dt).
    pub fn ticks(&self) -> u64 {
        (self.duration / self.dt).round() as u64
    }

    /// The CTC gains of the virtual robots.
    pub fn virtual_gains(&self) -> CtcGains {
        self.virtual_gains.unwrap_or(self.leader.gains)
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
    fn a_missing_required_key_or_table_is_named_as_missing() {
        let without = |key: &str| -> String {
            let mut out = String::new();
            let mut skipping = false;
            for line in MINIMAL.lines() {
                if line.starts_with('[') {
                    skipping = line == format!("[{key}]") || line == format!("[[{key}]]");
                }
                if !skipping && !line.starts_with(&format!("{key} =")) {
                    out.push_str(line);
                    out.push('\n');
                }
            }
            format!("description = \"a valid key first\"\n{out}")
        };
        for key in ["dt", "duration", "reference", "leader", "followers"] {
            let e = err(&without(key));
            assert!(
                e.starts_with("configs/x.toml:1: missing key `") && e.contains(key),
                "{key}: {e}"
            );
            assert!(!e.contains("description"), "{key}: {e}");
        }
        // a misspelt gain beside the others is still reported as the misspelling
        let e = err(&MINIMAL.replace("kp = 80.0", "kpp = 80.0"));
        assert!(e.contains("unknown key 'kpp'"), "{e}");
    }

    #[test]
    fn an_absurd_position_or_start_is_out_of_range_where_it_is_written() {
        let text = MINIMAL.replace("rate = 0.05", "rate = 0.05\ncenter = [1e308, 1e308]");
        let e = err(&text);
        assert!(
            e.starts_with("configs/x.toml:9:") && e.contains("reference.center"),
            "{e}"
        );
        let text = MINIMAL.replace(
            "kr = 0.4",
            "kr = 0.4\nvirtual_initial_error = { x = 1e300 }",
        );
        let e = err(&text);
        assert!(
            e.contains("followers[0].virtual_initial_error.x") && e.contains(":25:"),
            "{e}"
        );
    }

    #[test]
    fn the_observer_gain_is_checked_only_where_an_observer_is_on() {
        // the default gain 50 is unstable at dt = 0.05 (2/dt = 40), but nobody uses it
        let text = MINIMAL.replace("dt = 0.01", "dt = 0.05");
        assert!(Scenario::parse(&text, "x.toml", "x").is_ok());
        let e = err(&text.replace("kr = 0.4", "kr = 0.4\ndob = true"));
        assert!(
            e.contains("followers[0].observer_gain") && e.contains("not in the file"),
            "{e}"
        );
    }

    #[test]
    fn a_default_at_fault_is_said_to_be_one() {
        // a footprint that overlaps the start bodies, though the file sets none
        let text = MINIMAL.replace("l = 0.7745", "l = 0.2");
        let e = err(&text);
        assert!(
            e.contains("robot.footprint") && e.contains("not in the file"),
            "{e}"
        );
    }

    #[test]
    fn a_scenario_path_that_is_no_regular_file_is_refused_for_what_it_is() {
        let e = super::resolve("/dev/null").unwrap_err().to_string();
        assert!(
            e.contains("/dev/null") && e.contains("not a regular file"),
            "{e}"
        );
        let dir = std::env::temp_dir();
        let e = super::resolve(dir.to_str().unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("a folder"), "{e}");
    }

    #[test]
    fn tangent_margin_below_its_floor_names_key_and_line() {
        let text = MINIMAL.replace("kr = 0.4", "kr = 0.4\nplanner = \"tangent\"")
            + "\n[planner]\nmargin = 0.05\n";
        let e = err(&text);
        assert!(
            e.starts_with("configs/x.toml:28:")
                && e.contains("planner.margin")
                && e.contains("≥ 0.1"),
            "{e}"
        );
        // the half square alone may keep a smaller margin
        let text = MINIMAL.replace("kr = 0.4", "kr = 0.4\nplanner = \"halfsquare\"")
            + "\n[planner]\nmargin = 0.05\n";
        assert!(Scenario::parse(&text, "x.toml", "x").is_ok());
    }

    #[test]
    fn footprint_must_be_positive() {
        let e = err(&(MINIMAL.to_string() + "\n[robot]\nfootprint = 0.0\n"));
        assert!(
            e.starts_with("configs/x.toml:27:") && e.contains("robot.footprint"),
            "{e}"
        );
    }

    #[test]
    fn footprint_that_overlaps_two_start_bodies_or_reaches_the_sensor_range_is_refused() {
        // just over half the distance RL and RF1 start apart
        let s = Scenario::parse(MINIMAL, "x.toml", "x").unwrap();
        let (leader, _, followers) = crate::participants::team::initial_states(&s);
        let apart = (leader.pose.position() - followers[0].pose.position()).norm();
        let footprint = format!("{}", apart / 2.0 + 0.001);
        let e = err(&(MINIMAL.to_string() + "\n[robot]\nfootprint = " + &footprint + "\n"));
        assert!(
            e.starts_with("configs/x.toml:27:")
                && e.contains("robot.footprint")
                && e.contains("RL and RF1")
                && e.contains("overlap"),
            "{e}"
        );
        for big in ["0.8", "2.0", "1e6"] {
            let e = err(&(MINIMAL.to_string() + "\n[robot]\nfootprint = " + big + "\n"));
            assert!(
                e.starts_with("configs/x.toml:27:")
                    && e.contains("robot.footprint")
                    && e.contains("not below `sensor_range`"),
                "{e}"
            );
        }
        let footprint = format!("{}", apart / 2.0 - 0.001);
        let text = MINIMAL.to_string() + "\n[robot]\nfootprint = " + &footprint + "\n";
        assert!(Scenario::parse(&text, "x.toml", "x").is_ok());
    }

    #[test]
    fn obstacle_on_a_start_body_is_refused_naming_it_and_the_robot() {
        let s = Scenario::parse(MINIMAL, "x.toml", "x").unwrap();
        let (_, _, followers) = crate::participants::team::initial_states(&s);
        let at = followers[0].pose.position();
        // 0.2 m from RF1's axle midpoint: 0.15 m obstacle, 0.15 m footprint
        let obstacle = |dx: f64| {
            format!(
                "\n[[obstacles]]\nx = 0.0\ny = 0.0\nradius = 0.15\n\n[[obstacles]]\nx = {}\ny = {}\nradius = 0.15\n",
                at.x + dx,
                at.y
            )
        };
        let e = err(&(MINIMAL.to_string() + &obstacle(0.2)));
        assert!(
            e.starts_with("configs/x.toml:31:")
                && e.contains("obstacles[1]")
                && e.contains("RF1's body")
                && e.contains("0.100 m"),
            "{e}"
        );
        // 0.31 m away it clears the body
        assert!(Scenario::parse(&(MINIMAL.to_string() + &obstacle(0.31)), "x.toml", "x").is_ok());
    }

    #[test]
    fn tangent_keep_out_past_the_sensor_range_is_refused_naming_margin_and_obstacle() {
        let text = |margin: &str| {
            MINIMAL.replace("kr = 0.4", "kr = 0.4\nplanner = \"tangent\"")
                + "\n[planner]\nmargin = "
                + margin
                + "\n\n[[obstacles]]\nx = 0.0\ny = 0.0\nradius = 0.15\n"
        };
        for margin in ["0.4", "5.0"] {
            let e = err(&text(margin));
            assert!(
                e.starts_with("configs/x.toml:28:")
                    && e.contains("planner.margin")
                    && e.contains("obstacles[0]")
                    && e.contains("cannot start in time")
                    && e.contains("at most 0.301 m"),
                "{e}"
            );
        }
        assert!(Scenario::parse(&text("0.3"), "x.toml", "x").is_ok());
        // no margin fits a 0.9 m obstacle under a 0.8 m sensor
        let big = text("0.1").replace("radius = 0.15", "radius = 0.9");
        let e = err(&big);
        assert!(e.contains("no margin ≥ 0.1 m fits"), "{e}");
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
        b.followers[0].gains.kp = 81.0;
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
