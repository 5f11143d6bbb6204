//! `formation diff RUN_A RUN_B`: whether two runs are the same to the bit, and if not where
//! they part: the first tick and robot, the quantities that part there, and per robot the first
//! tick it differs and its largest deviation after (position, heading, wheel speeds).
//!
//! trajectory.csv writes every float in its shortest round-trip form, so two fields are the
//! same float exactly when they are the same text.

use anyhow::{bail, Context, Result};
use std::collections::BTreeMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Compare two runs: identical (exit 0), or where they part (exit 1); 2 on an error.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Exit status: 0 identical, 1 the runs differ, 2 the runs could not be read."
)]
pub struct DiffArgs {
    /// A run folder (as `formation run --out` writes it) or its trajectory.csv.
    pub run_a: PathBuf,
    /// The run to compare it with.
    pub run_b: PathBuf,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The columns a row is keyed by, not compared.
const KEY: [&str; 3] = ["tick", "t", "robot"];

/// One run's trajectory, row by row.
struct Trajectory {
    path: PathBuf,
    lines: std::io::Lines<std::io::BufReader<std::fs::File>>,
    columns: Vec<String>,
    line: u64,
}

/// A row: tick, robot, and every other field as written.
struct Row {
    tick: u64,
    robot: String,
    fields: Vec<String>,
}

impl Trajectory {
    fn open(run: &Path) -> Result<Self> {
        let path = if run.is_dir() {
            run.join("trajectory.csv")
        } else {
            run.to_path_buf()
        };
        let file = std::fs::File::open(&path).with_context(|| {
            format!(
                "{}: cannot read it (give a run folder, which holds trajectory.csv, or the file)",
                path.display()
            )
        })?;
        let mut lines = std::io::BufReader::new(file).lines();
        let header = match lines.next() {
            Some(h) => h.with_context(|| format!("{}: line 1", path.display()))?,
            None => bail!(
                "{}: empty (a run that ended before its first row?)",
                path.display()
            ),
        };
        let columns: Vec<String> = header.split(',').map(str::to_string).collect();
        if columns.len() < KEY.len() || columns[..KEY.len()] != KEY {
            bail!(
                "{}: line 1 is not trajectory.csv's header (it begins tick,t,robot)",
                path.display()
            );
        }
        Ok(Self {
            path,
            lines,
            columns,
            line: 1,
        })
    }

    fn next(&mut self) -> Result<Option<Row>> {
        let Some(line) = self.lines.next() else {
            return Ok(None);
        };
        self.line += 1;
        let at = || format!("{}: line {}", self.path.display(), self.line);
        let line = line.with_context(at)?;
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != self.columns.len() {
            bail!(
                "{}: {} fields, the header has {}",
                at(),
                fields.len(),
                self.columns.len()
            );
        }
        let tick = fields[0]
            .parse()
            .with_context(|| format!("{}: tick {:?}", at(), fields[0]))?;
        for (i, f) in fields.iter().enumerate().skip(KEY.len()) {
            if f.parse::<f64>().is_err() {
                bail!(
                    "{}: column {} is {f:?}, not a number",
                    at(),
                    self.columns[i]
                );
            }
        }
        Ok(Some(Row {
            tick,
            robot: fields[2].to_string(),
            fields: fields[KEY.len()..].iter().map(|f| f.to_string()).collect(),
        }))
    }
}

/// One quantity of one row that differs.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Parted {
    pub quantity: String,
    pub a: String,
    pub b: String,
}

/// Where one robot parts, and how far it goes.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RobotDiff {
    pub first_tick: u64,
    pub first_quantities: Vec<String>,
    /// Largest |P_a − P_b| (m) and its tick.
    pub max_position: (f64, u64),
    /// Largest |θ_a − θ_b| (rad, wrapped) and its tick.
    pub max_heading: (f64, u64),
    /// Largest |Δω| of either wheel (rad/s) and its tick.
    pub max_wheel_speed: (f64, u64),
    pub rows: u64,
}

/// The comparison of two runs.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Diff {
    pub rows: u64,
    /// The first row that differs: tick, robot, each quantity that differs there.
    pub first: Option<(u64, String, Vec<Parted>)>,
    pub robots: BTreeMap<String, RobotDiff>,
    /// Where one run has rows the other lacks (it ended sooner, or has other robots).
    pub unmatched: Option<String>,
    /// Columns one run has and the other does not (not compared).
    pub other_columns: Vec<String>,
    /// The tick both runs are compared from, when one starts later (a fork, `run --from`).
    pub from_tick: Option<u64>,
}

impl Diff {
    pub fn identical(&self) -> bool {
        self.first.is_none() && self.unmatched.is_none()
    }
}

fn value(fields: &[String], i: Option<usize>) -> f64 {
    i.and_then(|i| fields.get(i))
        .and_then(|f| f.parse().ok())
        .unwrap_or(f64::NAN)
}

/// The first rows of `ta` and `tb` at the same tick: a run that starts later (a fork) is
/// compared from its first tick on, which is returned.
fn first_common_rows(
    ta: &mut Trajectory,
    tb: &mut Trajectory,
) -> Result<(Option<Row>, Option<Row>, Option<u64>)> {
    let (mut first_a, mut first_b) = (ta.next()?, tb.next()?);
    let (Some(a), Some(b)) = (&first_a, &first_b) else {
        return Ok((first_a, first_b, None));
    };
    if a.tick == b.tick {
        return Ok((first_a, first_b, None));
    }
    let later = a.tick.max(b.tick);
    let (earlier, rows) = if a.tick > b.tick {
        (&mut first_b, tb)
    } else {
        (&mut first_a, ta)
    };
    while earlier.as_ref().is_some_and(|r| r.tick < later) {
        *earlier = rows.next()?;
    }
    Ok((first_a, first_b, Some(later)))
}

/// Compares the trajectories of runs `a` and `b`.
pub fn compare(a: &Path, b: &Path) -> Result<Diff> {
    let (mut ta, mut tb) = (Trajectory::open(a)?, Trajectory::open(b)?);
    let names = |t: &Trajectory| t.columns[KEY.len()..].to_vec();
    let (ca, cb) = (names(&ta), names(&tb));
    let shared: Vec<(String, usize, usize)> = ca
        .iter()
        .enumerate()
        .filter_map(|(i, c)| Some((c.clone(), i, cb.iter().position(|d| d == c)?)))
        .collect();
    let mut diff = Diff {
        other_columns: ca
            .iter()
            .chain(&cb)
            .filter(|c| !(ca.contains(c) && cb.contains(c)))
            .cloned()
            .collect(),
        ..Diff::default()
    };
    let col = |name: &str| shared.iter().find(|(c, _, _)| c == name);
    let (x, y, th, wr, wl) = (
        col("x"),
        col("y"),
        col("theta"),
        col("omega_r"),
        col("omega_l"),
    );
    let (first_a, first_b, from_tick) = first_common_rows(&mut ta, &mut tb)?;
    diff.from_tick = from_tick;
    let mut pending = Some((first_a, first_b));
    loop {
        let (ra, rb) = match pending.take() {
            Some(p) => p,
            None => (ta.next()?, tb.next()?),
        };
        let (ra, rb) = match (ra, rb) {
            (None, None) => break,
            (Some(ra), Some(rb)) => (ra, rb),
            (ra, rb) => {
                // the run that has no row here is the one that ends
                let (shorter, r) = match (ra, rb) {
                    (Some(r), _) => (&tb.path, r),
                    (None, Some(r)) => (&ta.path, r),
                    (None, None) => break,
                };
                diff.unmatched = Some(format!(
                    "{} ends before tick {} ({})",
                    shorter.display(),
                    r.tick,
                    r.robot
                ));
                break;
            }
        };
        if (ra.tick, &ra.robot) != (rb.tick, &rb.robot) {
            diff.unmatched = Some(format!(
                "the rows part at line {}: tick {} {} against tick {} {} (other robots, or a run cut short)",
                ta.line, ra.tick, ra.robot, rb.tick, rb.robot
            ));
            break;
        }
        diff.rows += 1;
        let parted: Vec<Parted> = shared
            .iter()
            .filter(|(_, i, j)| ra.fields[*i] != rb.fields[*j])
            .map(|(c, i, j)| Parted {
                quantity: c.clone(),
                a: ra.fields[*i].clone(),
                b: rb.fields[*j].clone(),
            })
            .collect();
        let robot = diff.robots.get_mut(&ra.robot);
        match (robot, parted.is_empty()) {
            (None, true) => continue,
            (None, false) => {
                if diff.first.is_none() {
                    diff.first = Some((ra.tick, ra.robot.clone(), parted.clone()));
                }
                let r = RobotDiff {
                    first_tick: ra.tick,
                    first_quantities: parted.iter().map(|p| p.quantity.clone()).collect(),
                    ..RobotDiff::default()
                };
                diff.robots.insert(ra.robot.clone(), r);
            }
            (Some(_), _) => {}
        }
        let Some(r) = diff.robots.get_mut(&ra.robot) else {
            continue;
        };
        let d = |c: Option<&(String, usize, usize)>| match c {
            Some((_, i, j)) => value(&ra.fields, Some(*i)) - value(&rb.fields, Some(*j)),
            None => 0.0,
        };
        r.add(ra.tick, [d(x), d(y), d(th), d(wr), d(wl)]);
    }
    Ok(diff)
}

impl RobotDiff {
    /// A row at `tick` whose x, y, θ, ω_R, ω_L differ from the other run's by `d`.
    fn add(&mut self, tick: u64, d: [f64; 5]) {
        self.rows += 1;
        let keep = |best: &mut (f64, u64), v: f64| {
            if v.abs() > best.0 || (v.is_nan() && !best.0.is_nan()) {
                *best = (v.abs(), tick);
            }
        };
        keep(&mut self.max_position, d[0].hypot(d[1]));
        keep(&mut self.max_heading, d[2].sin().atan2(d[2].cos()));
        keep(&mut self.max_wheel_speed, d[3].abs().max(d[4].abs()));
    }
}

fn print(d: &Diff, a: &Path, b: &Path, dt: Option<f64>) {
    let time = |k: u64| dt.map_or(String::new(), |dt| format!(" (t = {:.2} s)", k as f64 * dt));
    if let Some(k) = d.from_tick {
        println!(
            "compared from tick {k}{}, where the later run starts",
            time(k)
        );
    }
    if d.identical() {
        println!(
            "identical: {} rows, every field the same to the bit",
            d.rows
        );
    } else {
        println!("{} and {} differ", a.display(), b.display());
        if let Some((tick, robot, parted)) = &d.first {
            println!(
                "first difference: tick {tick}{}, robot {robot}",
                time(*tick)
            );
            for p in parted {
                println!("  {:<10} {} vs {}", p.quantity, p.a, p.b);
            }
            println!("robot  first tick   largest |ΔP| (m)    at tick   largest |Δθ| (rad)  at tick   largest |Δω| (rad/s) at tick");
            for (name, r) in &d.robots {
                println!(
                    "{name:<6} {:>10}   {:>16.6e}   {:>7}   {:>18.6e}   {:>7}   {:>19.6e}  {:>7}",
                    r.first_tick,
                    r.max_position.0,
                    r.max_position.1,
                    r.max_heading.0,
                    r.max_heading.1,
                    r.max_wheel_speed.0,
                    r.max_wheel_speed.1
                );
            }
        }
        if let Some(u) = &d.unmatched {
            println!("{u}");
        }
    }
    if !d.other_columns.is_empty() {
        println!(
            "columns only one run has (not compared): {}",
            d.other_columns.join(", ")
        );
    }
}

/// The run's dt, from the summary.json beside its trajectory.
fn dt_of(run: &Path) -> Option<f64> {
    let dir = if run.is_dir() { run } else { run.parent()? };
    let text = std::fs::read_to_string(dir.join("summary.json")).ok()?;
    serde_json::from_str::<serde_json::Value>(&text).ok()?["dt"].as_f64()
}

pub fn main(args: DiffArgs) -> ExitCode {
    match compare(&args.run_a, &args.run_b) {
        Ok(d) => {
            if args.json {
                match serde_json::to_string_pretty(&d) {
                    Ok(j) => println!("{j}"),
                    Err(e) => {
                        eprintln!("formation diff: error: {e}");
                        return ExitCode::from(2);
                    }
                }
            } else {
                print(&d, &args.run_a, &args.run_b, dt_of(&args.run_a));
            }
            match d.identical() {
                true => ExitCode::SUCCESS,
                false => ExitCode::from(1),
            }
        }
        Err(e) => {
            eprintln!("formation diff: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(dir: &Path, name: &str, rows: &[&str]) -> PathBuf {
        let d = dir.join(name);
        std::fs::create_dir_all(&d).unwrap();
        let mut text = String::from("tick,t,robot,x,y,theta,omega_r,omega_l\n");
        for r in rows {
            text.push_str(r);
            text.push('\n');
        }
        std::fs::write(d.join("trajectory.csv"), text).unwrap();
        d
    }

    #[test]
    fn two_runs_part_at_the_first_row_that_differs_and_each_robot_is_followed_after() {
        let dir = std::env::temp_dir().join(format!("fmt-diff-{}", std::process::id()));
        let a = run(
            &dir,
            "a",
            &[
                "0,0.0,RL,0.0,0.0,0.0,1.0,1.0",
                "0,0.0,RF1,1.0,0.0,0.0,1.0,1.0",
                "1,0.01,RL,0.1,0.0,0.0,1.0,1.0",
                "1,0.01,RF1,1.1,0.0,0.0,1.0,1.0",
                "2,0.02,RL,0.2,0.0,0.0,1.0,1.0",
                "2,0.02,RF1,1.2,0.0,0.0,1.0,1.0",
            ],
        );
        let b = run(
            &dir,
            "b",
            &[
                "0,0.0,RL,0.0,0.0,0.0,1.0,1.0",
                "0,0.0,RF1,1.0,0.0,0.0,1.0,1.0",
                "1,0.01,RL,0.1,0.0,0.0,1.0,1.0",
                "1,0.01,RF1,1.1,0.0,0.0,1.5,1.0",
                "2,0.02,RL,0.2,0.0,0.0,1.0,1.0",
                "2,0.02,RF1,1.2,0.3,0.0,1.0,1.0",
            ],
        );
        assert!(compare(&a, &a).unwrap().identical());
        let d = compare(&a, &b).unwrap();
        assert!(!d.identical());
        let (tick, robot, parted) = d.first.clone().unwrap();
        assert_eq!((tick, robot.as_str()), (1, "RF1"));
        assert_eq!(parted.len(), 1);
        assert_eq!(
            (
                parted[0].quantity.as_str(),
                parted[0].a.as_str(),
                parted[0].b.as_str()
            ),
            ("omega_r", "1.0", "1.5")
        );
        let rf1 = &d.robots["RF1"];
        assert_eq!(rf1.first_tick, 1);
        assert_eq!(rf1.max_position, (0.3, 2));
        assert_eq!(rf1.max_wheel_speed, (0.5, 1));
        assert!(!d.robots.contains_key("RL"));
        // a run that starts later (a fork) is compared from its first tick
        let f = run(
            &dir,
            "f",
            &[
                "1,0.01,RL,0.1,0.0,0.0,1.0,1.0",
                "1,0.01,RF1,1.1,0.0,0.0,1.0,1.0",
                "2,0.02,RL,0.2,0.0,0.0,1.0,1.0",
                "2,0.02,RF1,1.2,0.0,0.0,1.0,1.0",
            ],
        );
        let d = compare(&a, &f).unwrap();
        assert!(
            d.identical() && d.from_tick == Some(1) && d.rows == 4,
            "{d:?}"
        );
        let d = compare(&f, &b).unwrap();
        assert_eq!(d.first.unwrap().0, 1);
        // a run cut short is not identical, and says where it ends
        let c = run(
            &dir,
            "c",
            &[
                "0,0.0,RL,0.0,0.0,0.0,1.0,1.0",
                "0,0.0,RF1,1.0,0.0,0.0,1.0,1.0",
            ],
        );
        let d = compare(&a, &c).unwrap();
        assert!(!d.identical());
        assert!(d.unmatched.unwrap().contains("ends before tick 1"));
        // a file that is not a trajectory is refused naming it and the line
        std::fs::write(dir.join("c/trajectory.csv"), "tick,t,robot,x\n0,0.0,RL\n").unwrap();
        let e = compare(&a, &c).unwrap_err().to_string();
        assert!(e.contains("c/trajectory.csv: line 2"), "{e}");
        let e = compare(&a, &dir.join("nowhere")).unwrap_err().to_string();
        assert!(e.contains("nowhere"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
