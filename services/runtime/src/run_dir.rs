//! A run's folder under the runtime folder, and its iceoryx2 configuration: every run has
//! its own root path and file prefix, so two runs (and parallel tests) never share a resource.
//!
//! The runtime folder is the user's own: [`checked_runtime_dir`] refuses one that is a
//! symbolic link, belongs to another user or can be written by anyone else, and one whose path
//! is too long for the Unix sockets iceoryx2 puts there. Each run's folder is locked by its
//! orchestrator from before it has its name ([`RunDir::create`]) until the run is over, so
//! `formation clean` can tell a live or starting run from a dead one ([`RunDir::lock_if_dead`]).

use super::RuntimeError;
use nix::fcntl::{Flock, FlockArg};
use std::fs::{DirBuilder, File, OpenOptions};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

/// The runtime folder: `$FORMATION_RUNTIME_DIR`; else `$XDG_RUNTIME_DIR/formation` (the
/// user's private runtime folder, where the system provides one); else `formation-<uid>` in
/// `$TMPDIR` if set; else in `/dev/shm` where that is in memory (tmpfs), as `$XDG_RUNTIME_DIR`
/// is: iceoryx2 makes a few files per service in it, and a big team starts about 2.6 times
/// faster from memory than from a disk; else in `/tmp`. (The Python client's
/// `default_runtime_dir` says the same.)
pub fn runtime_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("FORMATION_RUNTIME_DIR").filter(|d| !d.is_empty()) {
        return PathBuf::from(d);
    }
    if let Some(x) = std::env::var_os("XDG_RUNTIME_DIR").filter(|x| Path::new(x).is_absolute()) {
        return Path::new(&x).join("formation");
    }
    let own = format!("formation-{}", nix::unistd::geteuid());
    let shm = Path::new(SHM_DIR);
    let tmpdir = std::env::var_os("TMPDIR").filter(|t| Path::new(t).is_absolute());
    match tmpdir {
        Some(t) => Path::new(&t).join(own),
        None if in_memory(shm) => shm.join(own),
        None => std::env::temp_dir().join(own),
    }
}

/// Whether `dir` is a folder of a file system in memory (tmpfs).
fn in_memory(dir: &Path) -> bool {
    nix::sys::statfs::statfs(dir)
        .is_ok_and(|s| s.filesystem_type() == nix::sys::statfs::TMPFS_MAGIC)
}

/// The longest path a Unix socket may have (sun_path less its terminating NUL).
pub const SOCKET_PATH_MAX: usize = 107;

/// The prefix of a run's shared-memory files: `f`, 12 hex digits of the run id, `_`.
const PREFIX_BYTES: usize = 14;

/// The longest runtime folder path, in bytes: iceoryx2 names an event socket
/// `<runtime dir>/<16 hex digits>/<prefix><up to 39 digits>.event`, which may not exceed
/// [`SOCKET_PATH_MAX`].
pub const MAX_RUNTIME_DIR_BYTES: usize =
    SOCKET_PATH_MAX - (1 + 16 + 1) - PREFIX_BYTES - 39 - ".event".len();

/// Checks that `path` is a runtime folder this user can trust, and makes it (mode 0700) if it
/// is missing and `create` is set. Refused: a path longer than [`MAX_RUNTIME_DIR_BYTES`], a
/// symbolic link, anything but a folder, a folder of another user, one that the group or
/// others may write.
pub fn checked_runtime_dir(path: &Path, create: bool) -> Result<(), RuntimeError> {
    let refuse = |problem: String| RuntimeError::RuntimeDir {
        path: path.display().to_string(),
        problem,
    };
    let len = path.as_os_str().len();
    if len > MAX_RUNTIME_DIR_BYTES {
        return Err(refuse(format!(
            "its path has {len} bytes, over the {MAX_RUNTIME_DIR_BYTES} that leave room for \
             iceoryx2's socket paths (at most {SOCKET_PATH_MAX} bytes)"
        )));
    }
    if !path.is_absolute() {
        return Err(refuse("it must be an absolute path".into()));
    }
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && create => {
            DirBuilder::new()
                .recursive(true)
                .mode(0o700)
                .create(path)
                .map_err(|e| refuse(format!("cannot create it: {e}")))?;
            std::fs::symlink_metadata(path).map_err(|e| refuse(e.to_string()))?
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(refuse("it does not exist".into()))
        }
        Err(e) => return Err(refuse(e.to_string())),
    };
    if meta.file_type().is_symlink() {
        return Err(refuse(
            "it is a symbolic link; give the folder it points to".into(),
        ));
    }
    if !meta.is_dir() {
        return Err(refuse("it is not a folder".into()));
    }
    let me = nix::unistd::geteuid().as_raw();
    if meta.uid() != me {
        return Err(refuse(format!(
            "it belongs to user {}, not to you (user {me})",
            meta.uid()
        )));
    }
    if meta.mode() & 0o022 != 0 {
        return Err(refuse(format!(
            "its mode {:o} lets others write into it (chmod go-w, or remove it)",
            meta.mode() & 0o7777
        )));
    }
    Ok(())
}

/// The name of the lock file in a run's folder.
const LOCK_FILE: &str = "lock";

/// How old a staging folder (made, locked, then named) must be before it counts as left by a
/// process that died: one being made has its lock file a moment before it holds the lock.
pub const STAGING_STALE_AFTER: std::time::Duration = std::time::Duration::from_secs(60);

/// Creates lock file `path` for this user alone (it must not exist; no link is followed) and
/// locks it.
pub fn create_lock(path: &Path) -> std::io::Result<Flock<File>> {
    let file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(nix::libc::O_NOFOLLOW)
        .open(path)?;
    Flock::lock(file, FlockArg::LockExclusiveNonblock).map_err(|(_, e)| e.into())
}

/// The lock of lock file `path` if nobody holds it; `None` if somebody does, or if it is not
/// a plain file (opened without following a link and without waiting: a FIFO there would
/// wait for a writer for ever); the error if it cannot be opened.
pub fn take_lock(path: &Path) -> std::io::Result<Option<Flock<File>>> {
    let file = OpenOptions::new()
        .read(true)
        .custom_flags(nix::libc::O_NOFOLLOW | nix::libc::O_NONBLOCK)
        .open(path)?;
    if !file.metadata().is_ok_and(|m| m.is_file()) {
        return Ok(None);
    }
    Ok(Flock::lock(file, FlockArg::LockExclusiveNonblock).ok())
}

/// The orchestrator's hold on its run: while it lives, the run is live.
#[derive(Debug)]
pub struct RunLock {
    _lock: Option<Flock<File>>,
}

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

    /// Makes the folder of a fresh run under `runtime_dir` (a checked one) and locks it. The
    /// folder is made under a temporary name, locked, and only then renamed into place, so no
    /// run folder is ever without its lock while its orchestrator lives.
    pub fn create(runtime_dir: &Path) -> Result<(RunDir, RunLock), RuntimeError> {
        Self::create_with_id(runtime_dir, new_run_id())
    }

    /// As [`RunDir::create`], for run `run_id` (an agent's share of a run spread over hosts);
    /// fails if this host has a folder of that run already.
    pub fn create_with_id(
        runtime_dir: &Path,
        run_id: u64,
    ) -> Result<(RunDir, RunLock), RuntimeError> {
        let dir = RunDir::new(runtime_dir, run_id);
        if dir.path.exists() {
            return Err(RuntimeError::File {
                path: dir.path.display().to_string(),
                problem: "this run has a folder here already".into(),
            });
        }
        let staging = runtime_dir.join(format!(".{}.new", dir.run));
        DirBuilder::new()
            .mode(0o700)
            .create(&staging)
            .map_err(|e| file_error(&staging, "creating it", e))?;
        let lock = create_lock(&staging.join(LOCK_FILE))
            .map_err(|e| file_error(&staging, "locking the run folder", e))?;
        std::fs::rename(&staging, &dir.path)
            .map_err(|e| file_error(&dir.path, "naming the run folder", e))?;
        Ok((dir, RunLock { _lock: Some(lock) }))
    }

    /// Whether the run's orchestrator is alive (it holds the run's lock).
    pub fn is_live(&self) -> bool {
        self.lock_if_dead().is_none()
    }

    /// The run's lock if no orchestrator holds it, to keep while its files are removed. A
    /// folder without a lock file was not made by a live orchestrator of this version.
    pub fn lock_if_dead(&self) -> Option<RunLock> {
        match take_lock(&self.path.join(LOCK_FILE)) {
            Ok(lock) => lock.map(|l| RunLock { _lock: Some(l) }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Some(RunLock { _lock: None }),
            // a lock file we cannot open (a symbolic link, say) proves nothing: leave the run
            Err(_) => None,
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
    /// Made by the clock just before it publishes Tick{0}: a subscriber that did not find it
    /// after subscribing receives every tick of the run.
    pub fn started_file(&self) -> PathBuf {
        self.path.join("started")
    }
    /// Tick timing of the whole run (written by the clock at the end).
    pub fn clock_file(&self) -> PathBuf {
        self.path.join("clock.json")
    }
    /// The step delays of the run's `delay` faults ([`super::delays`]).
    pub fn delays_file(&self) -> PathBuf {
        self.path.join("delays")
    }
    /// Every stalled tick so far, one JSON line each, written by the clock as they happen: a
    /// restarted clock reads them back, so clock.json lists the stalls of the whole run.
    pub fn stalls_file(&self) -> PathBuf {
        self.path.join("stalls.jsonl")
    }
    /// The CPU time `participant` used while it ticked (written by each at its end, read by
    /// `formation bench`): "<ns> <ticks>".
    pub fn cpu_file(&self, participant: &str) -> PathBuf {
        self.path.join(format!("{participant}.cpu"))
    }
    /// Each participant's CPU time while ticking and the ticks it covers, from the files
    /// [`RunDir::cpu_file`] the participants left (none before they have finished), by name.
    pub fn tick_cpu(&self) -> std::collections::BTreeMap<String, (std::time::Duration, u64)> {
        let mut by = std::collections::BTreeMap::new();
        let Ok(entries) = std::fs::read_dir(&self.path) else {
            return by;
        };
        for p in entries.flatten().map(|e| e.path()) {
            let (Some(name), true) = (
                p.file_stem().and_then(|n| n.to_str()),
                p.extension().is_some_and(|x| x == "cpu"),
            ) else {
                continue;
            };
            let Ok(text) = std::fs::read_to_string(&p) else {
                continue;
            };
            let mut it = text.split_whitespace().map(|v| v.parse::<u64>().ok());
            if let (Some(Some(ns)), Some(Some(ticks))) = (it.next(), it.next()) {
                by.insert(
                    name.to_string(),
                    (std::time::Duration::from_nanos(ns), ticks),
                );
            }
        }
        by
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

/// Where POSIX shared memory lives (Linux): iceoryx2 keeps a run's segments there.
pub const SHM_DIR: &str = "/dev/shm";

fn shm_files(prefix: &str) -> Vec<PathBuf> {
    std::fs::read_dir(SHM_DIR)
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

/// What went wrong with file `path` while `what`.
fn file_error(path: &Path, what: &str, e: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::File {
        path: path.display().to_string(),
        problem: format!("{what}: {e}"),
    }
}

/// Every run folder under `runtime_dir`: folders (not symbolic links) named by a run id and
/// owned by this user.
pub fn list_runs(runtime_dir: &Path) -> Vec<RunDir> {
    let me = nix::unistd::geteuid().as_raw();
    let mut runs: Vec<RunDir> = std::fs::read_dir(runtime_dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| {
                    std::fs::symlink_metadata(e.path()).is_ok_and(|m| m.is_dir() && m.uid() == me)
                })
                .filter_map(|e| RunDir::parse_run(&e.file_name().to_string_lossy()))
                .map(|id| RunDir::new(runtime_dir, id))
                .collect()
        })
        .unwrap_or_default();
    runs.sort_by(|a, b| a.run.cmp(&b.run));
    runs
}

/// Folders of runs whose orchestrator died while making them (`.<run>.new`, see
/// [`RunDir::create`]): older than a minute, and no orchestrator holds their lock or they never
/// got one.
pub fn stale_staging(runtime_dir: &Path) -> Vec<PathBuf> {
    let me = nix::unistd::geteuid().as_raw();
    let Ok(entries) = std::fs::read_dir(runtime_dir) else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok())
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_prefix('.')
                .and_then(|n| n.strip_suffix(".new"))
                .and_then(RunDir::parse_run)
                .is_some()
        })
        .filter(|e| {
            let Ok(meta) = std::fs::symlink_metadata(e.path()) else {
                return false;
            };
            if !meta.is_dir() || meta.uid() != me {
                return false;
            }
            let old = meta
                .modified()
                .ok()
                .and_then(|m| m.elapsed().ok())
                .is_some_and(|age| age > STAGING_STALE_AFTER);
            old && take_lock(&e.path().join(LOCK_FILE)).map_or(true, |lock| lock.is_some())
        })
        .map(|e| e.path())
        .collect()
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

/// A run folder of a test, in a runtime folder of its own, removed with the run's shared
/// memory when the test ends, pass or fail.
#[cfg(test)]
pub struct TestRun {
    root: PathBuf,
    pub dir: RunDir,
}

#[cfg(test)]
impl TestRun {
    /// `name` tells the tests of one process apart (the runtime folder is
    /// `<temp>/ft<pid><name>`, short for socket paths).
    pub fn new(name: &str) -> Self {
        let root = std::env::temp_dir().join(format!("ft{}{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        DirBuilder::new()
            .mode(0o700)
            .create(&root)
            .expect("runtime folder");
        let (dir, _lock) = RunDir::create(&root).expect("run folder");
        Self { root, dir }
    }
}

#[cfg(test)]
impl Drop for TestRun {
    fn drop(&mut self) {
        let _ = self.dir.remove();
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lock_file_that_is_not_a_plain_file_proves_no_run_dead_and_is_not_waited_on() {
        let root = std::env::temp_dir().join(format!("fr-fifo-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        DirBuilder::new().mode(0o700).create(&root).unwrap();
        let dir = RunDir::new(&root, 0x0123_4567_89ab_cdef);
        DirBuilder::new().mode(0o700).create(&dir.path).unwrap();
        // a FIFO: opening it to read would wait for a writer for ever
        nix::unistd::mkfifo(&dir.path.join(LOCK_FILE), nix::sys::stat::Mode::S_IRWXU).unwrap();
        assert!(dir.lock_if_dead().is_none() && dir.is_live());
        std::fs::remove_file(dir.path.join(LOCK_FILE)).unwrap();
        DirBuilder::new().create(dir.path.join(LOCK_FILE)).unwrap();
        assert!(dir.lock_if_dead().is_none(), "a folder is no lock file");
        std::fs::remove_dir(dir.path.join(LOCK_FILE)).unwrap();
        std::fs::write(dir.path.join(LOCK_FILE), b"").unwrap();
        assert!(dir.lock_if_dead().is_some(), "a free lock file");
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_staging_folder_is_stale_only_once_it_is_a_minute_old() {
        let root = std::env::temp_dir().join(format!("fr-stage-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        DirBuilder::new().mode(0o700).create(&root).unwrap();
        // as a run leaves it between making its lock file and locking it
        let staging = root.join(format!(".{:016x}.new", 0x1234_5678_9abc_def0u64));
        DirBuilder::new().mode(0o700).create(&staging).unwrap();
        std::fs::write(staging.join(LOCK_FILE), b"").unwrap();
        assert!(
            stale_staging(&root).is_empty(),
            "a run being made is not stale"
        );
        let old = std::time::SystemTime::now() - std::time::Duration::from_secs(120);
        std::fs::File::open(&staging)
            .and_then(|d| d.set_modified(old))
            .unwrap();
        assert_eq!(stale_staging(&root), std::slice::from_ref(&staging));
        // one whose orchestrator holds the lock is never stale
        let held = Flock::lock(
            std::fs::File::open(staging.join(LOCK_FILE)).unwrap(),
            FlockArg::LockExclusiveNonblock,
        )
        .map_err(|(_, e)| e)
        .unwrap();
        assert!(stale_staging(&root).is_empty());
        drop(held);
        let _ = std::fs::remove_dir_all(&root);
    }
}
