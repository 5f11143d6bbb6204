//! `formation run SCENARIO --from RUN@T`: a run that starts at T from exactly the state run RUN
//! had there, with the scenario given. RUN's own scenario (its folder's scenario.toml, or a
//! recording's metadata) is stepped in process to T, which, every participant being a pure
//! step, is the state the run had at T however it was run; each participant of SCENARIO is then
//! handed its counterpart's state (integrators, observer, planner: not its gains, which are
//! SCENARIO's) and the messages of the tick before. Unchanged, the fork's rows from T on are
//! the original's, byte for byte.

use anyhow::{bail, Context, Result};
use formation_tasks::inproc::Runner;
use formation_tasks::scenario::Scenario;
use std::path::{Path, PathBuf};

/// Where a fork starts: a run and a tick of it.
#[derive(Debug, Clone)]
pub struct From {
    pub run: PathBuf,
    /// As written: `12s`, `12.5`, `tick:1250`.
    pub at: String,
}

impl From {
    /// `RUN@T`.
    pub fn parse(text: &str) -> Result<Self> {
        let (run, at) = text.rsplit_once('@').with_context(|| {
            format!("--from {text}: write RUN@T, a run folder (or its recording) and a time: runs/circle@40s, runs/circle@tick:4000")
        })?;
        if run.is_empty() || at.is_empty() {
            bail!("--from {text}: write RUN@T (runs/circle@40s)");
        }
        Ok(Self {
            run: PathBuf::from(run),
            at: at.to_string(),
        })
    }

    /// The tick of T in a run ticking every `dt`.
    fn tick(&self, dt: f64) -> Result<u64> {
        let bad = || format!("--from …@{}: a time is 40s, 40.5 or tick:4000", self.at);
        if let Some(n) = self.at.strip_prefix("tick:") {
            return n.parse().ok().with_context(bad);
        }
        let seconds: f64 = self
            .at
            .strip_suffix('s')
            .unwrap_or(&self.at)
            .parse()
            .ok()
            .with_context(bad)?;
        let k = seconds / dt;
        if !(k.is_finite() && k >= 0.0) || (k - k.round()).abs() > 1e-6 {
            bail!(
                "--from …@{}: {seconds} s is not a tick of a run at dt = {dt} s",
                self.at
            );
        }
        Ok(k.round() as u64)
    }
}

/// The scenario run `run` ran (its folder's scenario.toml, or its recording's) and the last
/// tick it holds, refusing what a fork cannot start from: a run that is itself a fork, one
/// with a stand-in, one that did not end.
fn original(run: &Path) -> Result<(Scenario, u64)> {
    if run.is_dir() {
        let file = run.join("scenario.toml");
        let text = std::fs::read_to_string(&file).with_context(|| {
            format!(
                "--from: {} (a run folder holds the scenario it ran)",
                file.display()
            )
        })?;
        let s = Scenario::parse(&text, &file.to_string_lossy(), "forked")?;
        let summary = run.join("summary.json");
        let text = std::fs::read_to_string(&summary).with_context(|| {
            format!(
                "--from: {} (a run that ended writes it: was {} cut short?)",
                summary.display(),
                run.display()
            )
        })?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("--from: {} is not JSON", summary.display()))?;
        let faults = v["runtime"]["faults"]
            .as_array()
            .cloned()
            .unwrap_or_default();
        refuse_stand_ins(&faults, &summary)?;
        let (first, last) = ticks_of(&run.join("trajectory.csv"))?;
        refuse_fork(first, run)?;
        return Ok((s, last));
    }
    let bytes = std::fs::read(run).with_context(|| format!("--from: reading {}", run.display()))?;
    let (s, ticks, faults) = crate::run::recording::read::recorded_run(run, &bytes)?;
    refuse_stand_ins(&faults, run)?;
    if ticks != s.ticks() {
        bail!(
            "--from: {} holds {ticks} ticks of a run of {}: not a whole run (a fork's, or cut \
             short)",
            run.display(),
            s.ticks()
        );
    }
    Ok((s, ticks.saturating_sub(1)))
}

/// The first and last tick of a trajectory.csv.
fn ticks_of(file: &Path) -> Result<(u64, u64)> {
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("--from: {} (the run's rows)", file.display()))?;
    let tick = |line: Option<&str>| -> Option<u64> { line?.split(',').next()?.parse().ok() };
    let first = tick(text.lines().nth(1));
    let last = tick(text.lines().next_back());
    match (first, last) {
        (Some(f), Some(l)) => Ok((f, l)),
        _ => bail!("--from: {} has no rows to start from", file.display()),
    }
}

/// A fork's state at T is not its scenario's from tick 0.
fn refuse_fork(first: u64, run: &Path) -> Result<()> {
    if first != 0 {
        bail!(
            "--from: {} is itself a fork (its rows begin at tick {first}): fork the run it was \
             forked from",
            run.display()
        );
    }
    Ok(())
}

/// A run that went on without a participant (a stand-in took its place) left a state no
/// in-process run reaches.
fn refuse_stand_ins(faults: &[serde_json::Value], source: &Path) -> Result<()> {
    if let Some(f) = faults.iter().find(|f| f["outcome"] == "went_on_without_it") {
        bail!(
            "--from: in {} {} was stood in for ({}) from tick {}: a fork starts from states a \
             run in process reaches, and a stand-in's are not (not done yet)",
            source.display(),
            f["participant"].as_str().unwrap_or("a participant"),
            f["policy"].as_str().unwrap_or("a policy"),
            f["tick_detected"]
        );
    }
    Ok(())
}

/// The run of `s` from `from`: every participant in the state the run had when T began.
pub fn runner(from: &From, s: &Scenario, run_id: u64) -> Result<(Runner, u64)> {
    let (was, last) = original(&from.run)?;
    let k = from.tick(was.dt)?;
    if k == 0 || k > last {
        bail!(
            "--from …@{}: tick {k}, and {} has ticks 1 to {last} to start from",
            from.at,
            from.run.display(),
        );
    }
    if k >= s.ticks() {
        bail!(
            "--from …@{}: the scenario ends at tick {}, before the fork's first",
            from.at,
            s.ticks()
        );
    }
    let mut before = Runner::new(&was, run_id);
    before.advance_to(k);
    let fork = before
        .fork(s, run_id)
        .with_context(|| format!("--from {}", from.run.display()))?;
    Ok((fork, k))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_start_is_a_run_and_a_tick_of_it() {
        let f = From::parse("runs/a@b@40s").unwrap();
        assert_eq!((f.run.to_str(), f.at.as_str()), (Some("runs/a@b"), "40s"));
        assert_eq!(f.tick(0.01).unwrap(), 4000);
        assert_eq!(From::parse("r@40.5").unwrap().tick(0.01).unwrap(), 4050);
        assert_eq!(From::parse("r@tick:7").unwrap().tick(0.01).unwrap(), 7);
        for bad in ["r@40.005s", "r@-1s", "r@nan", "r@tick:x", "r@inf"] {
            let e = From::parse(bad)
                .unwrap()
                .tick(0.01)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("a time is") || e.contains("not a tick"),
                "{bad}: {e}"
            );
        }
        for bad in ["runs/a", "@40s", "runs/a@"] {
            assert!(From::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_run_with_a_stand_in_or_a_fork_is_refused_naming_why() {
        let dir = std::env::temp_dir().join(format!("fmt-fork-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let faults: Vec<serde_json::Value> = serde_json::from_str(
            r#"[{"participant": "RF2", "policy": "brake",
                "outcome": "went_on_without_it", "tick_detected": 812}]"#,
        )
        .unwrap();
        let e = refuse_stand_ins(&faults, &dir).unwrap_err().to_string();
        assert!(
            e.contains("RF2") && e.contains("brake") && e.contains("812"),
            "{e}"
        );
        let recovered = vec![serde_json::json!({"outcome": "recovered"})];
        assert!(refuse_stand_ins(&recovered, &dir).is_ok());
        // a fork's rows begin later, and a fork of it is refused
        let csv = dir.join("trajectory.csv");
        std::fs::write(&csv, "tick,t,robot\n400,4.0,RL\n401,4.01,RL\n").unwrap();
        assert_eq!(ticks_of(&csv).unwrap(), (400, 401));
        let e = refuse_fork(400, &dir).unwrap_err().to_string();
        assert!(e.contains("itself a fork"), "{e}");
        std::fs::write(&csv, "tick,t,robot\n").unwrap();
        assert!(ticks_of(&csv).unwrap_err().to_string().contains("no rows"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
