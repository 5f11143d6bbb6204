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
