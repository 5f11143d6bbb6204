//! What a view keeps of every tick, even of those it does not draw: each robot's path (a point
//! every few ticks, thinned to a bounded length) and the contacts of bodies, each logged when
//! it begins and when it ends.

use super::seen::{Kind, Seen};
use formation_tasks::scenario::Scenario;

/// A path gets a point every this many ticks at first.
pub const PATH_EVERY: u64 = 10;
/// A path longer than this loses every other point (and takes one half as often).
pub const MAX_PATH_POINTS: usize = 2000;

/// How much a note matters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Info,
    Warning,
}

/// A line of the run's log, at tick `tick`.
#[derive(Debug, Clone, PartialEq)]
pub struct Note {
    pub tick: u64,
    pub level: Level,
    pub text: String,
}

impl Note {
    /// A tick the clock saw held, and by whom.
    pub fn of_stall(s: &formation_runtime::report::Stall) -> Self {
        Self {
            tick: s.tick,
            level: Level::Warning,
            text: format!("stall: {s}"),
        }
    }
}

/// Two bodies that touch: robots `a` and `b` (indices into the tick's robots), or robot `a`
/// and obstacle `b`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Contact {
    Robots(usize, usize),
    Obstacle(usize, usize),
}

/// Paths and contacts over the run.
#[derive(Debug, Clone)]
pub struct Track {
    footprint: f64,
    obstacles: Vec<(f64, f64, f64)>,
    every: u64,
    /// (x, y) of each robot, in the rows of trajectory.csv.
    paths: Vec<Vec<(f64, f64)>>,
    touching: Vec<Contact>,
}

impl Track {
    pub fn new(s: &Scenario) -> Self {
        Self {
            footprint: s.robot.footprint,
            obstacles: s.obstacles.iter().map(|o| (o.x, o.y, o.radius)).collect(),
            every: PATH_EVERY,
            paths: Vec::new(),
            touching: Vec::new(),
        }
    }

    /// Each robot's path so far.
    pub fn paths(&self) -> &[Vec<(f64, f64)>] {
        &self.paths
    }

    /// Takes in one tick; the contacts that began or ended at it.
    pub fn add(&mut self, seen: &Seen) -> Vec<Note> {
        if seen.tick.is_multiple_of(self.every) {
            self.paths.resize(seen.robots.len(), Vec::new());
            for (path, r) in self.paths.iter_mut().zip(&seen.robots) {
                path.push((r.state.x, r.state.y));
            }
            if self.paths.iter().any(|p| p.len() > MAX_PATH_POINTS) {
                for path in &mut self.paths {
                    *path = path.iter().copied().step_by(2).collect();
                }
                self.every *= 2;
            }
        }
        let now = self.contacts(seen);
        let mut notes = Vec::new();
        let name = |i: usize| {
            seen.robots
                .get(i)
                .map_or(String::new(), |r| r.state.robot.name())
        };
        for c in now.iter().filter(|c| !self.touching.contains(c)) {
            let text = match *c {
                Contact::Robots(a, b) => format!("{} and {} touch", name(a), name(b)),
                Contact::Obstacle(a, o) => format!("{} touches obstacle {o}", name(a)),
            };
            notes.push(Note {
                tick: seen.tick,
                level: Level::Warning,
                text: format!("collision: {text}"),
            });
        }
        for c in self.touching.iter().filter(|c| !now.contains(c)) {
            let text = match *c {
                Contact::Robots(a, b) => format!("{} and {} apart again", name(a), name(b)),
                Contact::Obstacle(a, o) => format!("{} clear of obstacle {o} again", name(a)),
            };
            notes.push(Note {
                tick: seen.tick,
                level: Level::Info,
                text,
            });
        }
        self.touching = now;
        notes
    }

    /// The bodies of physical robots that overlap each other or an obstacle at `seen`.
    fn contacts(&self, seen: &Seen) -> Vec<Contact> {
        let physical: Vec<(usize, f64, f64)> = seen
            .robots
            .iter()
            .enumerate()
            .filter(|(_, r)| r.kind != Kind::Virtual)
            .map(|(i, r)| (i, r.state.x, r.state.y))
            .collect();
        let mut found = Vec::new();
        for (k, &(i, x, y)) in physical.iter().enumerate() {
            for &(j, u, v) in &physical[k + 1..] {
                if (x - u).hypot(y - v) - 2.0 * self.footprint <= 0.0 {
                    found.push(Contact::Robots(i, j));
                }
            }
            for (o, &(ox, oy, r)) in self.obstacles.iter().enumerate() {
                if (x - ox).hypot(y - oy) - r - self.footprint <= 0.0 {
                    found.push(Contact::Obstacle(i, o));
                }
            }
        }
        found
    }
}
