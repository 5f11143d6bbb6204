//! A run's folder under the runtime directory, and its iceoryx2 configuration: every run has
//! its own root path and file prefix, so two runs (and parallel tests) never share a resource.

use super::RuntimeError;
use iceoryx2::prelude::{Config, FileName, Path as IoxPath, SemanticString};
use std::path::{Path, PathBuf};

/// Where runs keep their files unless `FORMATION_RUNTIME_DIR` says otherwise.
pub const DEFAULT_RUNTIME_DIR: &str = "/tmp/formation";

/// The runtime directory: `$FORMATION_RUNTIME_DIR` or [`DEFAULT_RUNTIME_DIR`].
pub fn runtime_dir() -> PathBuf {
    std::env::var_os("FORMATION_RUNTIME_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(DEFAULT_RUNTIME_DIR))
}

/// The longest path a Unix socket may have (sun_path less its terminating NUL).
pub const SOCKET_PATH_MAX: usize = 107;

/// One run's folder and names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    pub run_id: u64,
    /// The run id as 16 hex digits: the `<run>` of every service name.
    pub run: String,
    /// `<runtime dir>/<run>`
    pub path: PathBuf,
}

impl RunDir {
    pub fn new(runtime_dir: &Path, run_id: u64) -> Self {
        let run = format!("{run_id:016x}");
        Self {
            run_id,
            path: runtime_dir.join(&run),
            run,
        }
    }

    /// Parses a 16-hex-digit run id.
    pub fn parse_run(run: &str) -> Option<u64> {
        (run.len() == 16)
            .then(|| u64::from_str_radix(run, 16).ok())
            .flatten()
    }

    /// The resolved scenario, as bincode (`Scenario::to_bytes`).
    pub fn scenario_file(&self) -> PathBuf {
        self.path.join("scenario.bin")
    }
    /// Who runs, with pids (written by the orchestrator).
    pub fn run_file(&self) -> PathBuf {
        self.path.join("run.json")
    }
    /// Each participant's last acked tick (written by the clock while the run goes).
    pub fn status_file(&self) -> PathBuf {
        self.path.join("status.json")
    }
    /// Tick timing of the whole run (written by the clock at the end).
    pub fn clock_file(&self) -> PathBuf {
        self.path.join("clock.json")
    }
    /// The CPU time `participant` used while it ticked (written by each at its end, read by
    /// `formation bench`): "<ns> <ticks>".
    pub fn cpu_file(&self, participant: &str) -> PathBuf {
        self.path.join(format!("{participant}.cpu"))
    }
    /// Every participant's CPU time while ticking and the ticks it covers, summed over the
    /// files [`RunDir::cpu_file`] the participants left (none before they have finished).
    pub fn tick_cpu(&self) -> Option<(std::time::Duration, u64)> {
        let mut total = std::time::Duration::ZERO;
        let mut ticks = 0;
        let mut found = false;
        for e in std::fs::read_dir(&self.path).ok()?.flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "cpu") {
                let text = std::fs::read_to_string(&p).ok()?;
                let mut it = text.split_whitespace().map(|v| v.parse::<u64>().ok());
                let (Some(Some(ns)), Some(Some(t))) = (it.next(), it.next()) else {
                    continue;
                };
                total += std::time::Duration::from_nanos(ns);
                ticks = ticks.max(t);
                found = true;
            }
        }
        found.then_some((total, ticks))
    }
    /// iceoryx2's root path for this run: the run folder itself. iceoryx2 puts Unix sockets
    /// there, whose paths may not exceed 107 bytes, so the path is kept short.
    pub fn iceoryx_root(&self) -> PathBuf {
        self.path.clone()
    }
    /// The prefix of this run's shared-memory files in /dev/shm (and of its sockets).
    pub fn shm_prefix(&self) -> String {
        format!("f{}_", &self.run[..12])
    }

    /// iceoryx2 configuration of this run.
    pub fn iceoryx_config(&self) -> Result<Config, RuntimeError> {
        let mut config = Config::default();
        let prefix = self.shm_prefix();
        config.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| RuntimeError::ipc(format!("prefix {prefix}"), e))?;
        let mut root = self.iceoryx_root().display().to_string();
        root.push('/');
        // iceoryx2 names an event socket <root><prefix><up to 39 digits>.event
        let longest = root.len() + prefix.len() + 39 + ".event".len();
        if longest > SOCKET_PATH_MAX {
            return Err(RuntimeError::Other(format!(
                "the runtime folder {} is too long: this run's socket paths would reach {longest} \
                 bytes, over the {SOCKET_PATH_MAX} a Unix socket allows; set \
                 FORMATION_RUNTIME_DIR (or --runtime-dir) to a shorter folder",
                self.path
                    .parent()
                    .map(|p| p.display().to_string())
                    .unwrap_or_default()
            )));
        }
        let root_path = IoxPath::new(root.as_bytes())
            .map_err(|e| RuntimeError::ipc(format!("root path {root}"), e))?;
        config.global.set_root_path(&root_path);
        Ok(config)
    }

    /// Removes everything of this run: its folder and its shared-memory files.
    pub fn remove(&self) -> std::io::Result<()> {
        remove_shm(&self.shm_prefix())?;
        match std::fs::remove_dir_all(&self.path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    /// Shared-memory files of this run still in /dev/shm.
    pub fn shm_files(&self) -> Vec<PathBuf> {
        shm_files(&self.shm_prefix())
    }
}

fn shm_files(prefix: &str) -> Vec<PathBuf> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default()
}

fn remove_shm(prefix: &str) -> std::io::Result<()> {
    for f in shm_files(prefix) {
        match std::fs::remove_file(&f) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
    }
    Ok(())
}

/// Every run folder under `runtime_dir`.
pub fn list_runs(runtime_dir: &Path) -> Vec<RunDir> {
    let mut runs: Vec<RunDir> = std::fs::read_dir(runtime_dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter_map(|e| RunDir::parse_run(&e.file_name().to_string_lossy()))
                .map(|id| RunDir::new(runtime_dir, id))
                .collect()
        })
        .unwrap_or_default();
    runs.sort_by(|a, b| a.run.cmp(&b.run));
    runs
}

/// A fresh random run id.
pub fn new_run_id() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u32(std::process::id());
    if let Ok(t) = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH) {
        h.write_u128(t.as_nanos());
    }
    h.finish()
}
