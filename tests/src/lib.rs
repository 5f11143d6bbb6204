//! Helpers for end-to-end tests: the built programs, a private runtime folder per test that is
//! emptied (processes killed, iceoryx2 files removed) even when the test fails, and the
//! comparisons the tests make.

pub mod netns;

use formation_runtime::identity::Identity;
use formation_runtime::run_dir::{list_runs, RunDir};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

/// How long a test waits for something that should take seconds before it calls it a hang:
/// minutes, so that a busy machine (CI runs beside other work) never fails a test that would
/// have passed; a deadline only stops a hang.
pub const HANG: Duration = Duration::from_secs(300);

/// The folder of the workspace's built programs (next to this test's `deps/`), or
/// `$FORMATION_TEST_BIN_DIR` (to run these tests against another build, such as an older one).
pub fn bin_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("FORMATION_TEST_BIN_DIR") {
        return PathBuf::from(d);
    }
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
        let child = self.start_paced("circle", Some(speedup), name);
        let run = self.wait_for_tick(min_tick, HANG);
        (child, run)
    }

    /// Starts `formation run <scenario> --realtime [speedup] --quiet` into out/`name`.
    pub fn start_paced(&self, scenario: &str, speedup: Option<&str>, name: &str) -> Child {
        self.formation()
            .args(["run", scenario, "--realtime"])
            .args(speedup)
            .args(["--quiet", "--out"])
            .arg(self.out(name))
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap()
    }

    /// Starts `c`, its output going to out/`name`.stdout and .stderr.
    pub fn spawn(&self, name: &str, mut c: Command) -> Started {
        let out = self.out(&format!("{name}.stdout"));
        let err = self.out(&format!("{name}.stderr"));
        let child = c
            .stdout(std::fs::File::create(&out).unwrap())
            .stderr(std::fs::File::create(&err).unwrap())
            .spawn()
            .unwrap();
        Started {
            child: Some(child),
            out,
            err,
        }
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
            // only processes still provably the ones the run started
            for id in identities(&r) {
                let _ = id.signal(nix::libc::SIGKILL);
            }
            let _ = r.remove();
        }
        let _ = std::fs::remove_dir_all(self.runtime.parent().unwrap_or(&self.runtime));
    }
}

/// A program a test started, its output going to files (a pipe nobody reads would stall it),
/// killed if the test ends before it does.
pub struct Started {
    child: Option<Child>,
    pub out: PathBuf,
    pub err: PathBuf,
}

/// How a [`Started`] program ended, and what it printed.
pub struct Ended {
    pub status: std::process::ExitStatus,
    pub stdout: String,
    pub stderr: String,
}

impl Ended {
    pub fn output(&self) -> Output {
        Output {
            status: self.status,
            stdout: self.stdout.clone().into_bytes(),
            stderr: self.stderr.clone().into_bytes(),
        }
    }
}

impl Started {
    /// Waits up to `limit` for it to end; kills it and fails the test if it does not.
    pub fn wait(mut self, limit: Duration, what: &str) -> Ended {
        let Some(mut child) = self.child.take() else {
            panic!("{what} was waited for twice");
        };
        let end = Instant::now() + limit;
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if Instant::now() > end {
                let _ = child.kill();
                let _ = child.wait();
                panic!(
                    "{what} did not end within {limit:?}:\n{}",
                    std::fs::read_to_string(&self.err).unwrap_or_default()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        Ended {
            status,
            stdout: std::fs::read_to_string(&self.out).unwrap_or_default(),
            stderr: std::fs::read_to_string(&self.err).unwrap_or_default(),
        }
    }

    /// What it has written to stderr so far.
    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, |c| c.id())
    }

    pub fn stderr_so_far(&self) -> String {
        std::fs::read_to_string(&self.err).unwrap_or_default()
    }
}

impl Drop for Started {
    fn drop(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The processes in a run's run.json as recorded at launch (orchestrator first).
pub fn identities(r: &RunDir) -> Vec<Identity> {
    let Ok(text) = std::fs::read_to_string(r.run_file()) else {
        return vec![];
    };
    let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    let one = |p: &serde_json::Value| serde_json::from_value::<Identity>(p.clone()).ok();
    let mut ids: Vec<Identity> = one(&v).into_iter().collect();
    ids.extend(
        v["participants"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(one),
    );
    ids
}

/// The process run.json names for participant `name` now (a restart writes the new one).
pub fn identity_of(r: &RunDir, name: &str) -> Option<Identity> {
    let text = std::fs::read_to_string(r.run_file()).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let p = v["participants"]
        .as_array()?
        .iter()
        .find(|p| p["name"] == name)?;
    serde_json::from_value(p.clone()).ok()
}

/// The pids in a run's run.json (orchestrator first).
pub fn participant_pids(r: &RunDir) -> Vec<u32> {
    identities(r).iter().map(|i| i.pid).collect()
}

/// A JSON document parsed strictly: a key twice in one object is an error (serde_json keeps
/// the last one silently).
pub fn strict_json(text: &str) -> Result<serde_json::Value, String> {
    use serde::de::{Deserialize, Deserializer, Error, MapAccess, SeqAccess, Visitor};
    struct Strict(serde_json::Value);
    struct V;
    impl<'de> Visitor<'de> for V {
        type Value = Strict;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("JSON")
        }
        fn visit_bool<E>(self, v: bool) -> Result<Strict, E> {
            Ok(Strict(v.into()))
        }
        fn visit_i64<E>(self, v: i64) -> Result<Strict, E> {
            Ok(Strict(v.into()))
        }
        fn visit_u64<E>(self, v: u64) -> Result<Strict, E> {
            Ok(Strict(v.into()))
        }
        fn visit_f64<E>(self, v: f64) -> Result<Strict, E> {
            Ok(Strict(v.into()))
        }
        fn visit_str<E>(self, v: &str) -> Result<Strict, E> {
            Ok(Strict(v.into()))
        }
        fn visit_unit<E>(self) -> Result<Strict, E> {
            Ok(Strict(serde_json::Value::Null))
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Strict, A::Error> {
            let mut v = Vec::new();
            while let Some(Strict(x)) = seq.next_element()? {
                v.push(x);
            }
            Ok(Strict(v.into()))
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Strict, A::Error> {
            let mut m = serde_json::Map::new();
            while let Some(k) = map.next_key::<String>()? {
                let Strict(v) = map.next_value()?;
                if m.insert(k.clone(), v).is_some() {
                    return Err(A::Error::custom(format!("the key `{k}` appears twice")));
                }
            }
            Ok(Strict(m.into()))
        }
    }
    impl<'de> Deserialize<'de> for Strict {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Strict, D::Error> {
            d.deserialize_any(V)
        }
    }
    serde_json::from_str::<Strict>(text)
        .map(|s| s.0)
        .map_err(|e| e.to_string())
}

/// A run folder's summary.json, parsed strictly ([`strict_json`]).
pub fn summary(dir: &Path) -> serde_json::Value {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    strict_json(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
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
        let mut v = summary(p);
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
