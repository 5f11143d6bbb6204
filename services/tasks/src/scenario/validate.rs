//! The checks a scenario must pass beyond its schema: finite numbers in range, the limits of
//! `limits.rs`, at least one tick, known robots in the disturbance and the policies, a name fit
//! for a folder. Each problem carries the key path it is about, for the error's line.

use super::{Policy, Reference, Scenario, StartError};
use crate::limits::{
    MAX_FOLLOWERS, MAX_MAGNITUDE, MAX_METRES, MAX_OBSTACLES, MAX_TICKS, MAX_WAYPOINTS,
};
use formation_maths::avoid::{lift_start, PlannerKind, MIN_TANGENT_MARGIN};
use formation_maths::control::ctc::CtcGains;
use ipc_types::RobotId;

/// Where a problem is: a key path like `followers[1].phi`.
#[derive(Debug, Clone)]
pub(super) enum Seg {
    Key(&'static str),
    Index(usize),
}

pub(super) struct Problem {
    pub(super) path: Vec<Seg>,
    pub(super) message: String,
}

pub(super) fn path_string(path: &[Seg]) -> String {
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

/// A number as an error shows it: plainly, or in scientific notation when it is very large or
/// very small (1e300 is not worth 301 digits).
pub(super) fn show(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e7).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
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
                "`{}` = {} is out of range: {expect}",
                path_string(path),
                show(value)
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
    /// A number > 0 and at most `max`.
    fn bounded(&mut self, path: &[Seg], v: f64, max: f64) {
        self.check(
            path,
            v,
            v > 0.0 && v <= max,
            &format!("it must be > 0 and at most {}", show(max)),
        );
    }
    /// A position or offset in metres: finite, and within [`MAX_METRES`] of the origin.
    fn metres(&mut self, path: &[Seg], v: f64) {
        self.check(
            path,
            v,
            v.abs() <= MAX_METRES,
            &format!(
                "a position or length is at most {} m (limits.rs)",
                show(MAX_METRES)
            ),
        );
    }
    /// A length in metres: > 0 and at most [`MAX_METRES`].
    fn length(&mut self, path: &[Seg], v: f64) {
        self.check(
            path,
            v,
            v > 0.0 && v <= MAX_METRES,
            &format!(
                "it must be > 0 and at most {} m (limits.rs)",
                show(MAX_METRES)
            ),
        );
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
    /// Every range problem, in file order of the checks.
    pub(super) fn problems(&self) -> Vec<Problem> {
        let mut c = Checker {
            problems: Vec::new(),
        };
        self.check_run(&mut c);
        self.check_robot(&mut c);
        self.check_reference(&mut c);
        self.check_team(&mut c);
        self.check_obstacles(&mut c);
        self.check_disturbance(&mut c);
        for message in self.policy_problems() {
            c.fail(&[k("policies")], message);
        }
        self.check_placement(&mut c);
        self.check_planner(&mut c);
        // the geometry needs every number in range first (the start poses are computed)
        if c.problems.is_empty() {
            self.check_geometry(&mut c);
        }
        c.problems
    }

    /// The run's name, tick, length and wheel limit.
    fn check_run(&self, c: &mut Checker) {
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
                        show(self.duration),
                        show(self.dt)
                    ),
                );
            } else if ticks > MAX_TICKS as f64 {
                c.fail(
                    &[k("duration")],
                    format!(
                        "`duration` = {} is {} ticks of dt = {}: more than {MAX_TICKS}",
                        show(self.duration),
                        show(ticks),
                        show(self.dt)
                    ),
                );
            }
        }
        c.bounded(&[k("wheel_limit")], self.wheel_limit, MAX_MAGNITUDE);
        if !(1..=1000).contains(&self.substeps) {
            c.fail(
                &[k("substeps")],
                format!("`substeps` = {} is out of range: 1 to 1000", self.substeps),
            );
        }
        c.length(&[k("sensor_range")], self.sensor_range);
    }

    /// The robot's dimensions, masses and inertias (eq 1), and the SBC gains (eq 10).
    fn check_robot(&self, c: &mut Checker) {
        let p = &self.robot;
        for (name, v) in [
            ("r", p.r),
            ("b", p.b),
            ("d", p.d),
            ("footprint", p.footprint),
        ] {
            c.length(&[k("robot"), k(name)], v);
        }
        for (name, v) in [("m_c", p.m_c), ("i_c", p.i_c), ("i_w", p.i_w)] {
            c.bounded(&[k("robot"), k(name)], v, MAX_MAGNITUDE);
        }
        for (name, v) in [("m_w", p.m_w), ("i_m", p.i_m)] {
            c.non_negative(&[k("robot"), k(name)], v);
            c.check(
                &[k("robot"), k(name)],
                v,
                v <= MAX_MAGNITUDE,
                "it is at most 1e9",
            );
        }
        c.bounded(&[k("sbc"), k("k1")], self.sbc.k1, MAX_MAGNITUDE);
        c.bounded(&[k("sbc"), k("k2")], self.sbc.k2, MAX_MAGNITUDE);
    }

    /// The leader's, the virtual robots' and each follower's gains, slots and starts.
    fn check_team(&self, c: &mut Checker) {
        let l = &self.leader;
        self.check_gains(
            c,
            &[k("leader")],
            l.k,
            &l.gains,
            l.dob.then_some(l.observer_gain),
        );
        check_start(c, &[k("leader"), k("initial_error")], &l.initial_error);
        if let Some(v) = &self.virtual_gains {
            self.check_gains(c, &[k("virtual")], 1.0, v, None);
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
            let at = |key| [k("followers"), Seg::Index(i), k(key)];
            c.length(&at("l"), f.l);
            c.finite(&at("phi"), f.phi);
            let gains = [k("followers"), Seg::Index(i)];
            self.check_gains(c, &gains, f.k, &f.gains, f.dob.then_some(f.observer_gain));
            check_start(c, &at("initial_error"), &f.initial_error);
            check_start(c, &at("virtual_initial_error"), &f.virtual_initial_error);
        }
    }

    fn check_obstacles(&self, c: &mut Checker) {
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
            c.metres(&at("x"), o.x);
            c.metres(&at("y"), o.y);
            c.length(&at("radius"), o.radius);
        }
    }

    fn check_disturbance(&self, c: &mut Checker) {
        let Some(d) = &self.disturbance else {
            return;
        };
        let at = |key| [k("disturbance"), k(key)];
        for (key, v) in [("amplitude", d.amplitude), ("step", d.step)] {
            c.check(
                &at(key),
                v,
                v.abs() <= MAX_MAGNITUDE,
                "a torque is at most 1e9 N·m in size",
            );
        }
        c.non_negative(&at("frequency"), d.frequency);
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

    /// Which host each participant placed away from home runs on.
    fn check_placement(&self, c: &mut Checker) {
        for (name, host) in &self.placement {
            let participant = crate::Role::parse(name)
                .filter(|r| crate::Roster::new(self.followers.len()).has(*r));
            let message = match participant {
                None => Some(format!(
                    "`placement` names '{name}', which is no participant of this scenario \
                     (world, RL, RV1 … RV{n}, RF1 … RF{n})",
                    n = self.followers.len()
                )),
                Some(r @ (crate::Role::Clock | crate::Role::Recorder)) => Some(format!(
                    "`placement.{}`: it runs with the orchestrator",
                    r.name()
                )),
                Some(_) => crate::placement::check_host_name(host)
                    .err()
                    .map(|e| format!("`placement.{name}`: {e}")),
            };
            if let Some(m) = message {
                c.fail(&[k("placement")], m);
            }
        }
    }

    /// The planners' timing and margin.
    fn check_planner(&self, c: &mut Checker) {
        let t = &self.planner;
        c.positive(&[k("planner"), k("blend_in")], t.blend_in);
        c.positive(&[k("planner"), k("blend_out")], t.blend_out);
        c.positive(&[k("planner"), k("min_speed")], t.min_speed);
        c.non_negative(&[k("planner"), k("margin")], t.margin);
        if t.margin.is_finite()
            && self
                .followers
                .iter()
                .any(|f| f.planner == PlannerKind::Tangent)
        {
            c.check(
                &[k("planner"), k("margin")],
                t.margin,
                t.margin >= MIN_TANGENT_MARGIN,
                &format!(
                    "the tangent planner keeps it between body and obstacle, so it must be ≥ \
                     {MIN_TANGENT_MARGIN} m"
                ),
            );
        }
        c.positive(&[k("planner"), k("turn_filter")], t.turn_filter);
    }

    /// Where the robots' bodies (`[robot] footprint` discs around the axle midpoints) stand at
    /// the start and what the tangent planner's keep-out asks of the sensor: no body overlaps
    /// another or an obstacle at its start pose, the footprint is below the sensor range, and
    /// the tangent detour around each obstacle begins inside the range the obstacle is seen
    /// from.
    fn check_geometry(&self, c: &mut Checker) {
        let footprint = self.robot.footprint;
        let fp = [k("robot"), k("footprint")];
        if footprint >= self.sensor_range {
            c.fail(
                &fp,
                format!(
                    "`robot.footprint` = {} m is not below `sensor_range` = {} m: the body would \
                     reach past what the range sensor sees",
                    show(footprint),
                    show(self.sensor_range)
                ),
            );
            return;
        }
        self.check_start_bodies(c);
        self.check_tangent_reach(c);
    }

    /// No body overlaps another or an obstacle at its start pose.
    fn check_start_bodies(&self, c: &mut Checker) {
        let footprint = self.robot.footprint;
        let fp = [k("robot"), k("footprint")];
        let (leader, _, followers) = crate::participants::team::initial_states(self);
        let bodies: Vec<(String, nalgebra::Vector2<f64>)> = std::iter::once(&leader)
            .chain(&followers)
            .enumerate()
            .map(|(i, b)| {
                let name = if i == 0 {
                    "RL".to_string()
                } else {
                    format!("RF{i}")
                };
                (name, b.pose.position())
            })
            .collect();
        // the closest two bodies at the start
        let mut closest: Option<(f64, usize, usize)> = None;
        for (i, (_, a)) in bodies.iter().enumerate() {
            for (j, (_, b)) in bodies.iter().enumerate().skip(i + 1) {
                let dist = (a - b).norm();
                if closest.is_none_or(|(m, _, _)| dist < m) {
                    closest = Some((dist, i, j));
                }
            }
        }
        if let Some((dist, i, j)) = closest.filter(|(dist, _, _)| dist - 2.0 * footprint <= 0.0) {
            c.fail(
                &fp,
                format!(
                    "`robot.footprint` = {} m: {} and {} start {:.3} m apart (axle midpoints), so \
                     their bodies overlap at their start poses; it must be below half that, {:.3} m",
                    show(footprint),
                    bodies[i].0,
                    bodies[j].0,
                    dist,
                    dist / 2.0
                ),
            );
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let centre = nalgebra::Vector2::new(o.x, o.y);
            let hit = bodies
                .iter()
                .map(|(name, p)| (name, (p - centre).norm() - o.radius - footprint))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .filter(|(_, clear)| *clear <= 0.0);
            if let Some((name, clear)) = hit {
                c.fail(
                    &[k("obstacles"), Seg::Index(i)],
                    format!(
                        "`obstacles[{i}]` (x = {}, y = {}, radius = {}) overlaps {name}'s body \
                         (footprint {} m) at its start pose by {:.3} m: move it or the start",
                        show(o.x),
                        show(o.y),
                        show(o.radius),
                        show(footprint),
                        -clear
                    ),
                );
            }
        }
    }

    /// The tangent detour around each obstacle begins inside the range it is seen from.
    fn check_tangent_reach(&self, c: &mut Checker) {
        let footprint = self.robot.footprint;
        if self
            .followers
            .iter()
            .any(|f| f.planner == PlannerKind::Tangent)
        {
            let margin = self.planner.margin;
            // lift_start is affine in ρ: the largest ρ whose lift starts inside `seen`
            let (a, b) = (lift_start(1.0) - lift_start(0.0), lift_start(0.0));
            for (i, o) in self.obstacles.iter().enumerate() {
                let rho = o.radius + footprint + margin;
                let start = lift_start(rho);
                let seen = o.radius + self.sensor_range;
                if start > seen {
                    let max_margin = (seen - b) / a - o.radius - footprint;
                    let fix = if max_margin >= MIN_TANGENT_MARGIN {
                        format!("the margin must be at most {max_margin:.3} m")
                    } else {
                        format!(
                            "no margin ≥ {MIN_TANGENT_MARGIN} m fits (at most {max_margin:.3} m \
                             would): make the obstacle smaller or `sensor_range` longer"
                        )
                    };
                    c.fail(
                        &[k("planner"), k("margin")],
                        format!(
                            "`planner.margin` = {} m: the tangent planner keeps `obstacles[{i}]` \
                             (radius {} m) ρ = radius + footprint + margin = {:.3} m away, so its \
                             detour begins {:.3} m ahead of the obstacle's centre, but the sensor \
                             sees it only from {:.3} m (radius + sensor_range): the detour cannot \
                             start in time. With this obstacle and footprint {fix}",
                            show(margin),
                            show(o.radius),
                            rho,
                            start,
                            seen,
                        ),
                    );
                    break;
                }
            }
        }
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
                c.length(&at("radius"), *radius);
                c.finite(&at("rate"), *rate);
                c.metres(&at("center"), center[0]);
                c.metres(&at("center"), center[1]);
            }
            Reference::Eight {
                ax,
                ay,
                wx,
                wy,
                center,
            } => {
                c.metres(&at("ax"), *ax);
                c.metres(&at("ay"), *ay);
                c.finite(&at("wx"), *wx);
                c.finite(&at("wy"), *wy);
                c.metres(&at("center"), center[0]);
                c.metres(&at("center"), center[1]);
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
                    c.metres(&at("points"), p[0]);
                    c.metres(&at("points"), p[1]);
                }
            }
        }
    }

    fn check_gains(
        &self,
        c: &mut Checker,
        at: &[Seg],
        kinematic: f64,
        gains: &CtcGains,
        observer_gain: Option<f64>,
    ) {
        let key = |name| {
            let mut p = at.to_vec();
            p.push(k(name));
            p
        };
        c.bounded(&key("k"), kinematic, MAX_MAGNITUDE);
        for (name, v) in [
            ("kp", gains.kp),
            ("kd", gains.kd),
            ("ki", gains.ki),
            ("kr", gains.kr),
        ] {
            c.non_negative(&key(name), v);
            c.check(&key(name), v, v <= MAX_MAGNITUDE, "a gain is at most 1e9");
        }
        // only an observer that is on must be stable (one that is off is never stepped)
        if let Some(gain) = observer_gain {
            c.check(
                &key("observer_gain"),
                gain,
                gain > 0.0 && gain * self.dt < 2.0,
                &format!(
                    "it must be > 0 and below 2/dt = {} for the explicit observer (`dob = true`) \
                     to be stable",
                    show(2.0 / self.dt)
                ),
            );
        }
    }
}

fn check_start(c: &mut Checker, at: &[Seg], s: &StartError) {
    for (name, v) in [("x", s.x), ("y", s.y)] {
        let mut p = at.to_vec();
        p.push(k(name));
        c.metres(&p, v);
    }
    let mut p = at.to_vec();
    p.push(k("theta"));
    c.finite(&p, s.theta);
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
pub(super) fn name_from_stem(stem: &str) -> String {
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
