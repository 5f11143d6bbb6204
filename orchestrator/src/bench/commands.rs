//! Whole `formation run` commands timed as a user times them: this very program started as a
//! child, from its start to its exit (process start, scenario, run, CSV, summary and folder
//! included). The in-process command of the scenario, and the start-up of a big team.

use super::report::{Startup, WholeRun};
use anyhow::{bail, Context, Result};
use formation_tasks::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How often a start-up run's folder is looked at for the clock's first tick.
const LOOK_EVERY: Duration = Duration::from_millis(2);

/// A folder of this benchmark's own for the run folders its commands write (and the locks a
/// run keeps beside its folder), removed with everything in it when dropped.
pub struct Scratch(PathBuf);

impl Scratch {
    /// Makes `bench-<pid>` in `parent`.
    pub fn new(parent: &Path) -> Result<Self> {
        let dir = parent.join(format!("bench-{}", std::process::id()));
        make_private_dir(&dir)?;
        Ok(Self(dir))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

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
        let out = scratch.0.join(format!("whole-{i}"));
        let args = ["run", scenario, "--mode", "inproc", "--out"].map(Into::into);
        let timed = timed(&args, &out, stop, |_| false);
        let _ = std::fs::remove_dir_all(&out);
        wall_s.push(timed?.0.as_secs_f64());
    }
    Ok(WholeRun {
        scenario: s.name.clone(),
        robot_steps: s.ticks() * (1 + 2 * s.followers.len() as u64),
        wall_s,
        whole_command: true,
    })
}

/// `formation run` of 1 s of `s` with `followers` followers, `runs` times: from the command to
/// its first tick (the clock's `started` file, written just before Tick{0}), and the whole
/// command. Each run has a runtime folder of its own inside `runtime_dir`, made and removed
/// here, so that no other run's folder is taken for it.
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
    let file = scratch.0.join("startup.toml");
    std::fs::write(&file, toml::to_string(&short)?)
        .with_context(|| format!("writing {}", file.display()))?;
    let mut measured = Startup {
        followers,
        simulated_s: short.duration,
        startup_s: Vec::new(),
        whole_s: Vec::new(),
    };
    // short: a runtime folder holds at most 30 bytes
    let rt = runtime_dir.join(format!("s{}", std::process::id()));
    for i in 0..runs {
        make_private_dir(&rt)?;
        let out = scratch.0.join(format!("startup-{i}"));
        let args: Vec<String> = vec![
            "run".into(),
            file.display().to_string(),
            "--followers".into(),
            followers.to_string(),
            "--runtime-dir".into(),
            rt.display().to_string(),
            "--out".into(),
        ];
        let timed = timed(&args, &out, stop, |_| has_started(&rt));
        let _ = std::fs::remove_dir_all(&out);
        // empty once the run has ended: a run removes its own folder
        let _ = std::fs::remove_dir(&rt);
        let (whole, first_tick) = timed?;
        let first_tick = first_tick
            .with_context(|| format!("run {i} of the start-up: no first tick was seen"))?;
        measured.startup_s.push(first_tick.as_secs_f64());
        measured.whole_s.push(whole.as_secs_f64());
    }
    Ok(measured)
}

/// Makes `dir` for this user alone (it must not exist: it is removed after each run).
fn make_private_dir(dir: &Path) -> Result<()> {
    use std::os::unix::fs::DirBuilderExt;
    std::fs::DirBuilder::new()
        .mode(0o700)
        .create(dir)
        .with_context(|| format!("creating {}", dir.display()))
}

/// Whether a run in runtime folder `rt` has begun ticking.
fn has_started(rt: &Path) -> bool {
    std::fs::read_dir(rt)
        .is_ok_and(|entries| entries.flatten().any(|e| e.path().join("started").exists()))
}

/// Runs this program with `args` and `--out out`, watched every [`LOOK_EVERY`] by `seen`:
/// how long the command took, and when `seen` first held.
fn timed(
    args: &[String],
    out: &Path,
    stop: &AtomicBool,
    mut seen: impl FnMut(&Path) -> bool,
) -> Result<(Duration, Option<Duration>)> {
    let exe = std::env::current_exe().context("locating the formation executable")?;
    let start = Instant::now();
    let mut child = Command::new(&exe)
        .args(args)
        .arg(out)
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
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if first.is_none() && seen(out) {
            first = Some(start.elapsed());
        }
        if stop.load(Ordering::Relaxed) {
            // the child has had the same Ctrl-C: it ends by itself
            let _ = child.wait();
            bail!("interrupted");
        }
        std::thread::sleep(LOOK_EVERY);
    };
    let whole = start.elapsed();
    let err = stderr.and_then(|t| t.join().ok()).unwrap_or_default();
    if !status.success() {
        let last: Vec<&str> = err.lines().rev().take(3).collect();
        bail!(
            "`formation {} {}` failed ({status}): {}",
            args.join(" "),
            out.display(),
            last.into_iter().rev().collect::<Vec<_>>().join(" / ")
        );
    }
    Ok((whole, first))
}
