//! `formation run SCENARIO --from RUN@T`: a run that starts at T from exactly the state run RUN
//! had there, with the scenario given. RUN's own scenario (its folder's scenario.toml, or a
//! recording's metadata) is stepped in process to T, which, every participant being a pure
//! step, is the state the run had at T however it was run; each participant of SCENARIO is then
//! handed its counterpart's state (integrators, observer, planner: not its gains, which are
//! SCENARIO's) and the messages of the tick before. Unchanged, the fork's rows from T on are
//! the original's, byte for byte. A run that went on without a participant (hold, brake, drop)
//! is stepped with that participant's stand-in from the tick its fault record names, as the
//! distributed run was; the fork goes on with the stand-in.

use anyhow::{bail, Context, Result};
use formation_runtime::memory::Memory;
use formation_tasks::inproc::{Runner, Start, StoodIn};
use formation_tasks::scenario::{Policy, Scenario};
use formation_tasks::Graph;
use formation_tasks::Role;
use std::path::{Path, PathBuf};

mod reached;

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

    /// The tick of T in a run ticking every `dt` whose last tick is `last`: one to start from.
    fn within(&self, dt: f64, last: u64) -> Result<u64> {
        let k = self.tick(dt)?;
        if k == 0 || k > last {
            bail!(
                "--from …@{}: tick {k}, and {} has ticks 1 to {last} to start from",
                self.at,
                self.run.display(),
            );
        }
        Ok(k)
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

/// What a fork starts from: the scenario run `run` ran (its folder's scenario.toml, or its
/// recording's), the participants it went on without, the tick and what the run had there.
struct Original {
    scenario: Scenario,
    stand_ins: Vec<StoodIn>,
    /// The fork's first tick, and each robot as the run had it at the tick before.
    tick: u64,
    had: reached::Poses,
}

/// The run `from.run` was, refusing what a fork cannot start from: a run that is itself a
/// fork, one that did not end, a tick it does not have.
fn original(from: &From) -> Result<Original> {
    let run = from.run.as_path();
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
        let stand_ins = stand_ins(&faults, &summary)?;
        let rows = run.join("trajectory.csv");
        let (first, last) = ticks_of(&rows)?;
        refuse_fork(first, run)?;
        let tick = from.within(s.dt, last)?;
        return Ok(Original {
            had: reached::of_rows(&rows, tick - 1)?,
            scenario: s,
            stand_ins,
            tick,
        });
    }
    use crate::run::recording::read::{each_message, message_counts, metadata};
    let bytes = std::fs::read(run).with_context(|| format!("--from: reading {}", run.display()))?;
    let (summary, s) = metadata(run, &bytes)?;
    let ticks = message_counts(&summary).get("/tick").copied().unwrap_or(0);
    if ticks != s.ticks() {
        bail!(
            "--from: {} holds {ticks} ticks of a run of {}: not a whole run (a fork's, or cut \
             short)",
            run.display(),
            s.ticks()
        );
    }
    let last = ticks.saturating_sub(1);
    let tick = from.within(s.dt, last)?;
    let (mut faults, mut had) = (Vec::new(), reached::Poses::new());
    each_message(run, &bytes, |topic, data| match topic {
        "/faults" => {
            faults.push(serde_json::from_slice(data).unwrap_or_default());
            Ok(())
        }
        _ => reached::take(&mut had, topic, data, tick - 1, run),
    })?;
    Ok(Original {
        stand_ins: stand_ins(&faults, run)?,
        scenario: s,
        tick,
        had,
    })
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

/// The participants a run went on without, from its fault records (summary.json's
/// `runtime.faults`, or a recording's /faults): who, under which policy, from which tick.
fn stand_ins(faults: &[serde_json::Value], source: &Path) -> Result<Vec<StoodIn>> {
    let mut out = Vec::new();
    for f in faults
        .iter()
        .filter(|f| f["outcome"] == "went_on_without_it")
    {
        let name = f["participant"].as_str().unwrap_or("a participant");
        let role = Role::parse(name);
        let policy = f["policy"].as_str().and_then(Policy::parse);
        let (Some(role), Some(policy)) = (role, policy) else {
            bail!(
                "--from: {} has a fault record of {name} this formation cannot read: {f}",
                source.display()
            );
        };
        let from = &f["tick_stood_in"];
        if !from.is_null() && from.as_u64().is_none() {
            bail!(
                "--from: {} has a fault record of {name} whose tick_stood_in, {from}, is not a \
                 tick",
                source.display()
            );
        }
        let Some(from) = from.as_u64() else {
            bail!(
                "--from: in {} {name} was stood in for ({}) from tick {}, and the record does not \
                 say from which tick its stand-in published (a run of an older formation): run \
                 it again to fork it",
                source.display(),
                f["policy"].as_str().unwrap_or("a policy"),
                f["tick_detected"]
            );
        };
        out.push(StoodIn { role, policy, from });
    }
    Ok(out)
}

/// What a fork's summary.json says of where it began.
#[derive(Debug, serde::Serialize)]
pub struct Origin {
    /// The run folder or recording it started from, as given.
    pub run: String,
    /// Its first tick.
    pub tick: u64,
    /// The participants it went on without from there, as that run did (`hold`, `brake`,
    /// `drop`).
    pub stood_in: Vec<OriginStandIn>,
}

#[derive(Debug, serde::Serialize)]
pub struct OriginStandIn {
    pub participant: String,
    pub policy: &'static str,
}

impl Origin {
    pub fn of(from: &From, start: &Start) -> Self {
        Self {
            run: from.run.display().to_string(),
            tick: start.tick,
            stood_in: start
                .stood_in
                .iter()
                .map(|(role, policy)| OriginStandIn {
                    participant: role.name(),
                    policy: policy.name(),
                })
                .collect(),
        }
    }
}

/// Refuses a fork that would write over the run it starts from: its `--out` the run folder,
/// or its `--record` the recording.
pub fn refuse_overwrite(from: &From, out: &Path, record: Option<&Path>) -> Result<()> {
    let same = |p: &Path| match (std::fs::canonicalize(p), std::fs::canonicalize(&from.run)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    let flag = match (same(out), record.is_some_and(same)) {
        (true, _) => "--out",
        (false, true) => "--record",
        (false, false) => return Ok(()),
    };
    bail!(
        "--from {}: the fork would be written over the run it starts from: give it another {flag}",
        from.run.display()
    )
}

/// The run of `s` from `from`: every participant in the state the run had when T began.
pub fn runner(from: &From, s: &Scenario, run_id: u64) -> Result<(Runner, u64)> {
    let Original {
        scenario: was,
        stand_ins,
        tick: k,
        had,
    } = original(from)?;
    if k >= s.ticks() {
        bail!(
            "--from …@{}: the scenario ends at tick {}, before the fork's first",
            from.at,
            s.ticks()
        );
    }
    let mut before = Runner::new(&was, run_id)
        .with_stand_ins(&stand_ins)
        .with_context(|| format!("--from {}", from.run.display()))?;
    for g in &stand_ins {
        let (name, policy) = (g.role.name(), g.policy.name());
        if g.from <= k {
            eprintln!(
                "--from: {} went on without {name} ({policy}) from tick {}: so does the fork",
                from.run.display(),
                g.from
            );
            if let Some(other) = s.policies.get(&name).filter(|p| **p != g.policy) {
                eprintln!(
                    "--from: {name} is stood in for already, under {policy}: its policy {} \
                     here does not change that",
                    other.name()
                );
            }
        } else {
            eprintln!(
                "--from: {} went on without {name} ({policy}) from tick {}, after the fork \
                 begins: the fork has no such fault",
                from.run.display(),
                g.from
            );
        }
    }
    before.advance_to(k);
    reached::check(
        &had,
        &reached::of_frame(&before.frame(k - 1)),
        &from.run,
        k - 1,
    )?;
    let fork = before
        .fork(s, run_id)
        .with_context(|| format!("--from {}", from.run.display()))?;
    Ok((fork, k))
}

/// What the recorder of a distributed fork remembers as it starts: the messages of the tick
/// before the fork's first, every participant having acked it, and every process's snapshot
/// after it, from which each is started as a restarted one is (run/recovery.rs). The messages
/// are stamped with the fork's run id `run_id`; `ackers` are every acker's ack index.
pub fn seed(memory: &mut Memory, graph: &Graph, start: &Start, run_id: u64, ackers: &[u32]) {
    let before = start.tick.saturating_sub(1);
    let messages = start.before.iter().filter_map(|m| {
        let mut m = m.clone();
        m.header_mut().run_id = run_id;
        Some((graph.find(m.payload(), m.robot())?, m))
    });
    memory.seed(
        before,
        graph.streams.len(),
        messages,
        ackers,
        start.snapshots.iter().cloned(),
    );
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
    fn stand_ins_are_read_from_the_records_and_a_fork_of_a_fork_is_refused() {
        let dir = std::env::temp_dir().join(format!("fmt-fork-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let faults: Vec<serde_json::Value> = serde_json::from_str(
            r#"[{"participant": "RF2", "policy": "brake", "outcome": "went_on_without_it",
                 "tick_detected": 812, "tick_stood_in": 813},
                {"participant": "RF1", "policy": "wait", "outcome": "recovered"}]"#,
        )
        .unwrap();
        assert_eq!(
            stand_ins(&faults, &dir).unwrap(),
            vec![StoodIn {
                role: Role::Follower(2),
                policy: Policy::Brake,
                from: 813
            }]
        );
        // an older record does not say from which tick
        let old: Vec<serde_json::Value> = serde_json::from_str(
            r#"[{"participant": "RF2", "policy": "brake",
                "outcome": "went_on_without_it", "tick_detected": 812}]"#,
        )
        .unwrap();
        let e = stand_ins(&old, &dir).unwrap_err().to_string();
        assert!(
            e.contains("RF2") && e.contains("brake") && e.contains("812"),
            "{e}"
        );
        let recovered = vec![serde_json::json!({"outcome": "recovered"})];
        assert!(stand_ins(&recovered, &dir).unwrap().is_empty());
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
