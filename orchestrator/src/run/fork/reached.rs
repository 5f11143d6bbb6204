//! Whether the state a fork starts from is the one its run had: the run's own scenario stepped
//! to T must give, at the tick before T, every robot's position, heading and torques exactly as
//! the run wrote them (trajectory.csv, or the recording's messages). Anything else (rows or
//! fault records changed by hand, a run of another formation) is refused, naming where they
//! part: a fork from a state the run never had would be no fork of it.

use anyhow::{bail, Context, Result};
use formation_tasks::record::Frame;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// Each robot's x, y, θ, τ_r and τ_l at one tick.
pub type Poses = BTreeMap<String, [f64; 5]>;

const FIELDS: [&str; 5] = ["x", "y", "theta", "tau_r", "tau_l"];

/// The robots of `frame`, as its rows have them.
pub fn of_frame(frame: &Frame<'_>) -> Poses {
    let mut poses: Poses = frame
        .physical()
        .map(|(_, s, c)| (s.robot.name(), [s.x, s.y, s.theta, c.tau_r, c.tau_l]))
        .collect();
    poses.extend(
        frame
            .virtuals()
            .map(|v| (v.robot.name(), [v.x, v.y, v.theta, v.tau_r, v.tau_l])),
    );
    poses
}

/// The robots at `tick` in a run folder's trajectory.csv.
pub fn of_rows(file: &Path, tick: u64) -> Result<Poses> {
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("--from: {} (the run's rows)", file.display()))?;
    let mut lines = text.lines().enumerate();
    let head: Vec<&str> = lines
        .next()
        .map(|(_, l)| l.split(',').collect())
        .unwrap_or_default();
    let column = |name: &str| head.iter().position(|h| *h == name);
    let (Some(robot), Some(cols)) = (
        column("robot"),
        FIELDS
            .iter()
            .map(|f| column(f))
            .collect::<Option<Vec<usize>>>(),
    ) else {
        bail!(
            "--from: {} has no robot, x, y, theta, tau_r, tau_l columns",
            file.display()
        );
    };
    let prefix = format!("{tick},");
    let mut poses = Poses::new();
    for (n, line) in lines.filter(|(_, l)| l.starts_with(&prefix)) {
        let cells: Vec<&str> = line.split(',').collect();
        let value = |i: usize| cells.get(i).and_then(|c| c.parse::<f64>().ok());
        let values: Option<Vec<f64>> = cols.iter().map(|i| value(*i)).collect();
        let (Some(name), Some(values)) = (cells.get(robot), values) else {
            bail!(
                "--from: {} line {}: not a row of numbers",
                file.display(),
                n + 1
            );
        };
        poses.insert(
            name.to_string(),
            [values[0], values[1], values[2], values[3], values[4]],
        );
    }
    Ok(poses)
}

/// Takes into `poses` what a recording's message on `topic` says of its robot at `tick`: a
/// state, a virtual state or a command (others are not a robot's row).
pub fn take(poses: &mut Poses, topic: &str, data: &[u8], tick: u64, path: &Path) -> Result<()> {
    let fields: &[usize] = if topic.starts_with("/state/") {
        &[0, 1, 2]
    } else if topic.starts_with("/command/") {
        &[3, 4]
    } else if topic.starts_with("/virtual/") {
        &[0, 1, 2, 3, 4]
    } else {
        return Ok(());
    };
    let v: Value = serde_json::from_slice(data)
        .with_context(|| format!("{}: {topic} is not JSON", path.display()))?;
    let robot = v["robot"]
        .as_str()
        .filter(|_| v["tick"].as_u64() == Some(tick));
    if let Some(robot) = robot {
        let pose = poses.entry(robot.to_string()).or_insert([f64::NAN; 5]);
        for i in fields {
            pose[*i] = v[FIELDS[*i]].as_f64().unwrap_or(f64::NAN);
        }
    }
    Ok(())
}

/// Refuses a fork whose state at the tick before T (`reached`) is not what run `run` had there
/// (`had`), naming the first robot and quantity that differ.
pub fn check(had: &Poses, reached: &Poses, run: &Path, tick: u64) -> Result<()> {
    for (robot, here) in reached {
        let Some(there) = had.get(robot) else {
            bail!(
                "--from: {} has no row of {robot} at tick {tick}: its rows were changed, or it \
                 is not a run of its scenario",
                run.display()
            );
        };
        for (i, (a, b)) in there.iter().zip(here).enumerate() {
            if a.to_bits() != b.to_bits() {
                bail!(
                    "--from: {}'s scenario, stepped to tick {tick} as it ran (with the stand-ins \
                     its fault records name), does not give the state it recorded: {robot} {} is \
                     {a} there, {b} here. Its rows or fault records were changed, or another \
                     formation ran it: a fork from there would be no fork of it",
                    run.display(),
                    FIELDS[i]
                );
            }
        }
    }
    Ok(())
}
