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

/// The scenario run `run` ran: its folder's scenario.toml, or its recording's.
fn original(run: &Path) -> Result<Scenario> {
    if run.is_dir() {
        let file = run.join("scenario.toml");
        let text = std::fs::read_to_string(&file).with_context(|| {
            format!(
                "--from: {} (a run folder holds the scenario it ran)",
                file.display()
            )
        })?;
        let s = Scenario::parse(&text, &file.to_string_lossy(), "forked")?;
        refuse_stand_ins(&run.join("summary.json"))?;
        return Ok(s);
    }
    let bytes = std::fs::read(run).with_context(|| format!("--from: reading {}", run.display()))?;
    crate::commands::replay::recorded_scenario(run, &bytes)
}

/// A run that went on without a participant (a stand-in took its place) left a state no
/// in-process run reaches.
fn refuse_stand_ins(summary: &Path) -> Result<()> {
    let Ok(text) = std::fs::read_to_string(summary) else {
        return Ok(());
    };
    let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    let faults = v["runtime"]["faults"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    if let Some(f) = faults.iter().find(|f| f["outcome"] == "went_on_without_it") {
        bail!(
            "--from: in {} {} was stood in for ({}) from tick {}: a fork starts from states a \
             run in process reaches, and a stand-in's are not (not done yet)",
            summary.display(),
            f["participant"].as_str().unwrap_or("a participant"),
            f["policy"].as_str().unwrap_or("a policy"),
            f["tick_detected"]
        );
    }
    Ok(())
}

/// The run of `s` from `from`: every participant in the state the run had when T began.
pub fn runner(from: &From, s: &Scenario, run_id: u64) -> Result<(Runner, u64)> {
    let was = original(&from.run)?;
    let k = from.tick(was.dt)?;
    if k == 0 || k >= was.ticks() {
        bail!(
            "--from …@{}: tick {k}, and {} has ticks 1 to {} to start from",
            from.at,
            from.run.display(),
            was.ticks() - 1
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
    fn a_run_with_a_stand_in_is_refused_naming_who_and_when() {
        let dir = std::env::temp_dir().join(format!("fmt-fork-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let summary = dir.join("summary.json");
        std::fs::write(
            &summary,
            r#"{"runtime": {"faults": [{"participant": "RF2", "policy": "brake",
                "outcome": "went_on_without_it", "tick_detected": 812}]}}"#,
        )
        .unwrap();
        let e = refuse_stand_ins(&summary).unwrap_err().to_string();
        assert!(
            e.contains("RF2") && e.contains("brake") && e.contains("812"),
            "{e}"
        );
        std::fs::write(
            &summary,
            r#"{"runtime": {"faults": [{"outcome": "recovered"}]}}"#,
        )
        .unwrap();
        assert!(refuse_stand_ins(&summary).is_ok());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
