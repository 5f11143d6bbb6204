//! The world: integrates every physical robot (RL, RF1 …) from t_{k−1} to t_k with the
//! commands of tick k−1, applies disturbances and the motors' wheel-speed limit, and gives each
//! follower its range-sensor reading.

use super::robot_state;
use super::task::{Inputs, Outputs, Task};
use crate::error::TaskError;
use crate::scenario::Scenario;
use crate::scenario::{Disturbance, Obstacle};
use crate::Role;
use formation_maths::model::{BodyState, Plant};
use ipc_types::{Command, Header, Message, RobotId, Scan, ScanHit, MAX_SCAN_HITS};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct WorldState {
    /// Plant state of every physical robot at the last tick stepped: RL first, then RF1 ….
    pub bodies: Vec<BodyState>,
    /// The next tick to step.
    pub next_tick: u64,
}

#[derive(Debug, Clone)]
pub struct World {
    run_id: u64,
    dt: f64,
    plant: Plant,
    robots: Vec<RobotId>,
    obstacles: Vec<Obstacle>,
    sensor_range: f64,
    disturbance: Option<Disturbance>,
    /// Which of `robots` the disturbance acts on.
    disturbed: Vec<bool>,
    state: WorldState,
}

impl World {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        run_id: u64,
        dt: f64,
        plant: Plant,
        robots: Vec<RobotId>,
        initial: Vec<BodyState>,
        obstacles: Vec<Obstacle>,
        sensor_range: f64,
        disturbance: Option<Disturbance>,
    ) -> Self {
        let disturbed = robots
            .iter()
            .map(|id| {
                disturbance
                    .as_ref()
                    .is_some_and(|d| d.robots.iter().any(|n| *n == id.name()))
            })
            .collect();
        Self {
            run_id,
            dt,
            plant,
            robots,
            obstacles,
            sensor_range,
            disturbance,
            disturbed,
            state: WorldState {
                bodies: initial,
                next_tick: 0,
            },
        }
    }

    /// The physical robots, in the order of states and commands: RL, RF1 ….
    pub fn robots(&self) -> &[RobotId] {
        &self.robots
    }

    /// Integrates every robot from t_{k−1} to t_k with `command(robot)`, its command of tick
    /// k − 1, asked in the order of [`World::robots`] (none at k = 0: nothing moves yet).
    pub fn advance(&mut self, tick: u64, mut command: impl FnMut(RobotId) -> Option<Command>) {
        if tick > 0 {
            let t0 = (tick - 1) as f64 * self.dt;
            for (i, (id, body)) in self.robots.iter().zip(&mut self.state.bodies).enumerate() {
                let tau = command(*id)
                    .map(|c| Vector2::new(c.tau_r, c.tau_l))
                    .unwrap_or_else(Vector2::zeros);
                match (&self.disturbance, self.disturbed[i]) {
                    (Some(d), true) => self.plant.advance(body, tau, t0, self.dt, |t| d.at(t)),
                    _ => self
                        .plant
                        .advance(body, tau, t0, self.dt, |_| Vector2::zeros()),
                }
            }
        }
        self.state.next_tick = tick + 1;
    }

    /// Publishes every robot's state at t_k, then each follower's scan.
    pub fn publish(&self, tick: u64, out: &mut Outputs) {
        let header = Header::new(self.run_id, tick);
        for (id, body) in self.robots.iter().zip(&self.state.bodies) {
            out.push(robot_state(header, *id, body));
        }
        let d = self.plant.params().d;
        for (id, body) in self.robots.iter().zip(&self.state.bodies) {
            if id.role == RobotId::FOLLOWER {
                out.push(self.scan(header, *id, body.pose.point_p(d)));
            }
        }
    }

    /// The range sensor: every obstacle whose edge is within `sensor_range` of P, nearest first.
    fn scan(&self, header: Header, robot: RobotId, p: Vector2<f64>) -> Scan {
        let mut hits = [ScanHit::default(); MAX_SCAN_HITS];
        let mut found: Vec<ScanHit> = self
            .obstacles
            .iter()
            .enumerate()
            .filter_map(|(i, o)| {
                let rel = Vector2::new(o.x, o.y) - p;
                let range = rel.norm();
                (range - o.radius <= self.sensor_range).then(|| ScanHit {
                    obstacle: i as u32,
                    _pad: 0,
                    range,
                    bearing: rel.y.atan2(rel.x),
                    radius: o.radius,
                })
            })
            .collect();
        found.sort_by(|a, b| (a.range - a.radius).total_cmp(&(b.range - b.radius)));
        let count = found.len().min(MAX_SCAN_HITS);
        hits[..count].copy_from_slice(&found[..count]);
        Scan {
            header,
            robot,
            count: count as u32,
            _pad: 0,
            hits,
        }
    }
}

impl Task for World {
    type State = WorldState;

    fn build(s: &Scenario, run_id: u64, _role: Role) -> Result<Self, TaskError> {
        Ok(super::team::build(s, run_id).world)
    }

    fn role(&self) -> Role {
        Role::World
    }

    /// The commands of tick k − 1 are the inputs (none at tick 0).
    fn step(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outputs) {
        // the graph gives the commands in robot order: each search starts after the last find
        let n = inputs.len();
        let mut next = 0;
        self.advance(k, |id| {
            let (j, c) = (next..n).chain(0..next).find_map(|j| match inputs.get(j) {
                Some(Message::Command(c)) if c.robot == id => Some((j, *c)),
                _ => None,
            })?;
            next = j + 1;
            Some(c)
        });
        self.publish(k, out);
    }

    fn state(&self) -> &WorldState {
        &self.state
    }

    fn resume(&mut self, state: WorldState) {
        self.state = state;
    }
}

#[cfg(test)]
mod tests {
    use crate::harness::{straight, Harness};
    use crate::participants::team;
    use crate::scenario::Obstacle;
    use crate::Role;
    use ipc_types::{Command, Header, Message, RobotId, RobotState, Scan};

    fn command(robot: RobotId, tau: f64) -> Command {
        Command {
            header: Header::new(0, 0),
            robot,
            tau_r: tau,
            tau_l: tau,
            diag: Default::default(),
        }
    }

    fn states(out: &[Message]) -> Vec<RobotState> {
        out.iter()
            .filter_map(|m| ipc_types::Carried::of(m).copied())
            .collect()
    }

    /// At tick 0 nothing has moved: every physical robot's state is its start, RL first, then
    /// a scan per follower.
    #[test]
    fn at_tick_0_the_world_publishes_every_start() {
        let s = straight();
        let mut world = Harness::build(&s, 0, Role::World).unwrap();
        let out = world.step(0).to_vec();
        let (rl, _, rf) = team::initial_states(&s);
        let got = states(&out);
        let want: Vec<(f64, f64)> = std::iter::once(&rl)
            .chain(&rf)
            .map(|b| (b.pose.x, b.pose.y))
            .collect();
        assert_eq!(got.iter().map(|s| (s.x, s.y)).collect::<Vec<_>>(), want);
        assert_eq!(
            out.iter().filter(|m| matches!(m, Message::Scan(_))).count(),
            2
        );
    }

    /// Without torque a robot at 8 rad/s on both wheels drives straight on: 0.2 m/s × 10 ms =
    /// 2 mm along x, wheels unchanged (RK4 integrates a constant speed exactly).
    #[test]
    fn without_torque_a_robot_keeps_its_speed() {
        let s = straight();
        let mut world = Harness::build(&s, 0, Role::World).unwrap();
        world.step(0);
        for robot in [
            RobotId::leader(),
            RobotId::follower(1),
            RobotId::follower(2),
        ] {
            world.give(command(robot, 0.0)).unwrap();
        }
        let after = states(world.step(1));
        let (rl, _, _) = team::initial_states(&s);
        assert!((after[0].x - rl.pose.x - 0.002).abs() < 1e-15, "{after:?}");
        assert_eq!((after[0].omega_r, after[0].omega_l), (8.0, 8.0));
        assert_eq!(after[0].theta, rl.pose.theta);
    }

    /// Equal torques τ on a robot at rest: θ̇ stays 0 so V̄ = 0, and M̄ η̇ = (τ, τ) gives
    /// η̇ = τ / (M̄11 + M̄12) on each wheel, M̄11 + M̄12 = I_w + r² m / 2 = 0.0005 +
    /// 0.025² · 3.02 / 2 = 0.00144375. After one tick of 10 ms with τ = 0.01 N·m: η = τ dt /
    /// 0.00144375 = 0.069264 rad/s, and x = r τ dt² / (2 · 0.00144375) = 8.658e-6 m.
    #[test]
    fn equal_torques_from_rest_drive_straight_as_worked_by_hand() {
        let mut s = straight();
        s.at_rest = true;
        let mut world = Harness::build(&s, 0, Role::World).unwrap();
        world.step(0);
        world.give(command(RobotId::leader(), 0.01)).unwrap();
        let rl = states(world.step(1))[0];
        let (tau, dt, r, m) = (0.01, 0.01, 0.025, 3.02);
        let inertia = 0.0005 + r * r * m / 2.0;
        let start = team::initial_states(&s).0;
        let eta = tau * dt / inertia;
        let x = r * tau * dt * dt / (2.0 * inertia);
        assert!((rl.omega_r - eta).abs() < 1e-12 && (rl.omega_l - eta).abs() < 1e-12);
        assert!(
            (rl.x - start.pose.x - x).abs() < 1e-15,
            "{} vs {x}",
            rl.x - start.pose.x
        );
        assert_eq!(rl.y, start.pose.y);
    }

    /// A torque that would spin a wheel past the limit: the motor clamps η at ±100 rad/s.
    #[test]
    fn no_wheel_turns_faster_than_the_wheel_limit() {
        let s = straight();
        let mut world = Harness::build(&s, 0, Role::World).unwrap();
        world.step(0);
        world.give(command(RobotId::leader(), 1e3)).unwrap();
        let rl = states(world.step(1))[0];
        assert_eq!((rl.omega_r, rl.omega_l), (100.0, 100.0));
    }

    /// The range sensor sees every obstacle whose edge is within 0.8 m of P, nearest first,
    /// with the range and world bearing from P to its centre; not one 5 m away.
    #[test]
    fn a_follower_sees_the_obstacles_within_range_of_its_point_p() {
        let mut s = straight();
        let p = {
            let rf1 = team::initial_states(&s).2[0];
            rf1.pose.point_p(s.robot.d)
        };
        s.obstacles = vec![
            Obstacle {
                x: p.x + 5.0,
                y: p.y,
                radius: 0.1,
            },
            Obstacle {
                x: p.x + 0.5,
                y: p.y,
                radius: 0.1,
            },
        ];
        let mut world = Harness::build(&s, 0, Role::World).unwrap();
        let out = world.step(0).to_vec();
        let scan = out
            .iter()
            .find_map(|m| match m {
                Message::Scan(sc) if sc.robot == RobotId::follower(1) => Some(*sc),
                _ => None,
            })
            .expect("RF1's scan");
        let hits = Scan::hits(&scan);
        assert_eq!(hits.len(), 1, "{hits:?}");
        assert_eq!(hits[0].obstacle, 1);
        assert!((hits[0].range - 0.5).abs() < 1e-12 && hits[0].bearing.abs() < 1e-12);
        assert_eq!(hits[0].radius, 0.1);
    }
}
