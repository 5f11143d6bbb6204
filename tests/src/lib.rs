//! Helpers for end-to-end tests: the built programs, a private runtime folder per test that is
//! emptied (processes killed, iceoryx2 files removed) even when the test fails, and the
//! comparisons the tests make.

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use services::runtime::run_dir::{list_runs, RunDir};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

/// The folder of the workspace's built programs (next to this test's `deps/`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target folder")
        .to_path_buf();
    assert!(
        dir.join("formation").is_file() && dir.join("world").is_file(),
        "{} lacks the formation programs: run the tests with `cargo test --workspace`",
        dir.display()
    );
    dir
}

pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A private runtime folder and output folder for one test.
pub struct Sandbox {
    pub runtime: PathBuf,
    pub out: PathBuf,
}

impl Sandbox {
    pub fn new(name: &str) -> Self {
        // short: iceoryx2's socket paths under it must stay within 107 bytes
        let base = std::env::temp_dir().join(format!("fmt{}{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let s = Self {
            runtime: base.join("rt"),
            out: base.join("out"),
        };
        std::fs::create_dir_all(&s.runtime).unwrap();
        std::fs::create_dir_all(&s.out).unwrap();
        s
    }

    /// `formation` with this sandbox's runtime folder, run from the repository.
    pub fn formation(&self) -> Command {
        let mut c = Command::new(bin_dir().join("formation"));
        c.current_dir(repo())
            .env("FORMATION_RUNTIME_DIR", &self.runtime)
            .env("FORMATION_BIN_DIR", bin_dir());
        c
    }

    pub fn out(&self, name: &str) -> PathBuf {
        self.out.join(name)
    }

    /// Runs `formation run <args> --out <out/name>` and returns its output folder.
    pub fn run(&self, name: &str, args: &[&str]) -> PathBuf {
        let out = self.out(name);
        let o = self
            .formation()
            .arg("run")
            .args(args)
            .arg("--quiet")
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert_success(&o, &format!("formation run {args:?}"));
        out
    }

    /// Starts `formation run circle --realtime <speedup>` into out/`name` and waits until it
    /// has reached `min_tick`.
    pub fn start_circle(&self, speedup: &str, name: &str, min_tick: u64) -> (Child, RunDir) {
        let child = self
            .formation()
            .args(["run", "circle", "--realtime", speedup, "--quiet", "--out"])
            .arg(self.out(name))
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let run = self.wait_for_tick(min_tick, Duration::from_secs(30));
        (child, run)
    }

    /// The run folders currently in the runtime folder.
    pub fn runs(&self) -> Vec<RunDir> {
        list_runs(&self.runtime)
    }

    /// Waits until a run folder with a status file shows `tick` ≥ `min_tick`.
    pub fn wait_for_tick(&self, min_tick: u64, timeout: Duration) -> RunDir {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            for r in self.runs() {
                if let Ok(t) = std::fs::read_to_string(r.status_file()) {
                    if let Ok(v) = serde_json::from_str::<serde_json::Value>(&t) {
                        if v["tick"].as_u64().is_some_and(|t| t >= min_tick) {
                            return r;
                        }
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!("no run reached tick {min_tick} within {timeout:?}");
    }
}

impl Drop for Sandbox {
    fn drop(&mut self) {
        for r in self.runs() {
            for pid in participant_pids(&r) {
                let _ = kill(Pid::from_raw(pid as i32), Signal::SIGKILL);
            }
            let _ = r.remove();
        }
        let _ = std::fs::remove_dir_all(self.runtime.parent().unwrap_or(&self.runtime));
    }
}

/// The pids in a run's run.json (orchestrator first).
pub fn participant_pids(r: &RunDir) -> Vec<u32> {
    let Ok(text) = std::fs::read_to_string(r.run_file()) else {
        return vec![];
    };
    let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    let mut pids: Vec<u32> = v["participants"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|p| p["pid"].as_u64())
                .map(|p| p as u32)
                .collect()
        })
        .unwrap_or_default();
    if let Some(p) = v["pid"].as_u64() {
        pids.insert(0, p as u32);
    }
    pids
}

/// Whether `pid` is still a process (not a zombie).
pub fn pid_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| s.split(' ').nth(2).is_none_or(|state| state != "Z"))
        .unwrap_or(false)
}

pub fn assert_success(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what} failed with {}:\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Asserts two run folders hold byte-identical trajectories and summaries that differ only in
/// mode, wall time and runtime measurements.
pub fn assert_same_run(a: &Path, b: &Path) {
    let ta = std::fs::read(a.join("trajectory.csv")).unwrap();
    let tb = std::fs::read(b.join("trajectory.csv")).unwrap();
    assert!(ta.len() > 1000, "{} is nearly empty", a.display());
    if ta != tb {
        let la = String::from_utf8_lossy(&ta);
        let lb = String::from_utf8_lossy(&tb);
        let first = la
            .lines()
            .zip(lb.lines())
            .position(|(x, y)| x != y)
            .unwrap_or(0);
        panic!(
            "trajectories differ from line {}:\n{}\n{}",
            first + 1,
            la.lines().nth(first).unwrap_or(""),
            lb.lines().nth(first).unwrap_or("")
        );
    }
    let strip = |p: &Path| {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p.join("summary.json")).unwrap())
                .unwrap();
        let m = v.as_object_mut().unwrap();
        for k in ["mode", "wall_time_s", "runtime"] {
            m.remove(k);
        }
        v
    };
    assert_eq!(
        strip(a),
        strip(b),
        "summaries differ beyond mode and timing"
    );
}

/// Waits for a child with a timeout; kills it if it does not end.
pub fn wait_timeout(child: &mut Child, timeout: Duration) -> Option<std::process::ExitStatus> {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if let Ok(Some(s)) = child.try_wait() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

/// A copy of a shipped scenario with `from` replaced by `to`, written into `dir`.
pub fn scenario_variant(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let text =
        std::fs::read_to_string(repo().join("configs").join(format!("{name}.toml"))).unwrap();
    assert!(text.contains(from), "{name}.toml has no {from:?}");
    let path = dir.join(format!("{name}-variant.toml"));
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    path
}
