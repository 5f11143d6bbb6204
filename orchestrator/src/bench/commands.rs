//! Whole `formation run` commands timed as a user times them: this very program started as a
//! child, from its start to its exit (process start, scenario, run, CSV, summary and folder
//! included). The in-process command of the scenario, and the start-up of a big team.

use super::report::{Startup, WholeRun};
use crate::scratch::Scratch;
use anyhow::{bail, Context, Result};
use formation_tasks::scenario::Scenario;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How often a start-up run's folder is looked at for the clock's first tick.
const LOOK_EVERY: Duration = Duration::from_millis(2);

/// `formation run SCENARIO --mode inproc --out …` of `scenario` (as given to `formation bench`)
/// `runs` times, each into a fresh folder of `scratch`.
pub fn whole_inproc(
    scenario: &str,
    s: &Scenario,
    scratch: &Scratch,
    runs: usize,
    stop: &AtomicBool,
) -> Result<WholeRun> {
    let mut wall_s = Vec::new();
    for i in 0..runs {
        let out = scratch.dir.join(format!("whole-{i}"));
        let args = ["run", "--mode", "inproc", "--out"].map(Into::into);
        let timed = timed(&args, &out, scenario, stop, |_| false);
        let _ = std::fs::remove_dir_all(&out);
        wall_s.push(timed?.0.as_secs_f64());
    }
    Ok(WholeRun {
        scenario: scenario.to_string(),
        robot_steps: s.ticks() * (1 + 2 * s.followers.len() as u64),
        wall_s,
        whole_command: true,
    })
}

/// `formation run` of 1 s of `s` with `followers` followers (its own defaults: iceoryx2, the
/// hybrid wait, the recorder), `runs` times: from the command to its first tick (the clock's
/// `started` file, written just before Tick{0}, in the run's folder in `runtime_dir`), and the
/// whole command.
pub fn startup(
    s: &Scenario,
    followers: usize,
    runtime_dir: &Path,
    scratch: &Scratch,
    runs: usize,
    stop: &AtomicBool,
) -> Result<Startup> {
    let mut short = s.clone();
    short.duration = 1.0;
    // every participant on this host: hosts the benchmark was not told of are not there
    short.placement.clear();
    let file = scratch.dir.join("startup.toml");
    std::fs::write(&file, toml::to_string(&short)?)
        .with_context(|| format!("writing {}", file.display()))?;
    let mut measured = Startup {
        followers,
        simulated_s: short.duration,
        startup_s: Vec::new(),
        whole_s: Vec::new(),
    };
    let scenario = file.display().to_string();
    for i in 0..runs {
        let out = scratch.dir.join(format!("startup-{i}"));
        let args: Vec<String> = vec![
            "run".into(),
            "--followers".into(),
            followers.to_string(),
            "--runtime-dir".into(),
            runtime_dir.display().to_string(),
            "--out".into(),
        ];
        let timed = timed(&args, &out, &scenario, stop, |pid| {
            has_started(runtime_dir, pid)
        });
        let _ = std::fs::remove_dir_all(&out);
        let (whole, first_tick) = timed?;
        let first_tick = first_tick
            .with_context(|| format!("run {i} of the start-up: no first tick was seen"))?;
        measured.startup_s.push(first_tick.as_secs_f64());
        measured.whole_s.push(whole.as_secs_f64());
    }
    Ok(measured)
}

/// Whether the run of orchestrator `pid` in runtime folder `rt` has begun ticking: a run
/// folder there whose run.json names `pid` as its orchestrator holds the clock's `started`.
fn has_started(rt: &Path, pid: u32) -> bool {
    let Ok(entries) = std::fs::read_dir(rt) else {
        return false;
    };
    entries.flatten().any(|e| {
        let dir = e.path();
        dir.join("started").exists()
            && std::fs::read(dir.join("run.json"))
                .ok()
                .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
                .is_some_and(|run| run["pid"] == pid)
    })
}

/// Runs this program with `args`, `out` and `-- scenario`, asking `seen` every [`LOOK_EVERY`]
/// with the child's pid: how long the command took, and when `seen` first held. Stopped
/// (Ctrl-C, or a signal to this process alone), it asks the child to stop too and waits for it.
fn timed(
    args: &[String],
    out: &Path,
    scenario: &str,
    stop: &AtomicBool,
    mut seen: impl FnMut(u32) -> bool,
) -> Result<(Duration, Option<Duration>)> {
    let exe = crate::run::supervisor::this_program()?;
    let start = Instant::now();
    // it dies with this benchmark (SIGKILL from the kernel): a run left going after the
    // benchmark was killed would write on into the scratch folder, even make it again after
    // `formation clean` removed it
    let mut child = Command::new(&exe)
        .env(
            formation_runtime::lifeline::DIE_WITH,
            std::process::id().to_string(),
        )
        .args(args)
        .arg(out)
        .arg("--")
        .arg(scenario)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting {}", exe.display()))?;
    // read as it comes, so that a full pipe never holds the child up
    let stderr = child.stderr.take().map(|mut e| {
        std::thread::spawn(move || {
            let mut text = String::new();
            let _ = std::io::Read::read_to_string(&mut e, &mut text);
            text
        })
    });
    let mut first = None;
    let mut asked_to_stop = false;
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if first.is_none() && seen(child.id()) {
            first = Some(start.elapsed());
        }
        if stop.load(Ordering::Relaxed) && !asked_to_stop {
            // our own child, not yet reaped: its pid is still its own
            if let Ok(pid) = i32::try_from(child.id()) {
                let _ = kill(Pid::from_raw(pid), Signal::SIGINT);
            }
            asked_to_stop = true;
        }
        std::thread::sleep(LOOK_EVERY);
    };
    let whole = start.elapsed();
    let err = stderr.and_then(|t| t.join().ok()).unwrap_or_default();
    if asked_to_stop {
        bail!("interrupted");
    }
    if !status.success() {
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        let tail = &lines[lines.len().saturating_sub(6)..];
        bail!(
            "`formation {} {} -- {scenario}` failed ({status}): {}",
            args.join(" "),
            out.display(),
            tail.join(" / ")
        );
    }
    Ok((whole, first))
}
