//! The scratch folder of a `formation bench`: its own folder in the system's temporary folder
//! for what its whole commands write, removed when it ends, and found and removed by the next
//! benchmark or `formation clean` when it was killed.

use anyhow::{bail, Context, Result};
use nix::fcntl::{renameat2, Flock, FlockArg, RenameFlags, AT_FDCWD};
use std::fs::File;
use std::path::{Path, PathBuf};

/// Scratch folders a bench tries before it gives up (one of an earlier bench with the same
/// pid, killed, may be in the way).
const SCRATCH_TRIES: u32 = 100;

/// A folder of this benchmark's own, in the system's temporary folder (on disk where users
/// keep their runs, not in the runtime folder's tmpfs), for the run folders its commands write
/// and the locks a run keeps beside its folder; removed with everything in it when dropped.
/// The benchmark holds [`SCRATCH_LOCK`] in it locked while it runs, so the folder of a
/// benchmark that was killed is known as such ([`remove_dead_scratch`]).
pub struct Scratch {
    pub dir: PathBuf,
    _lock: Flock<File>,
}

/// The file of a scratch folder its benchmark keeps locked.
const SCRATCH_LOCK: &str = ".formation-bench.lock";
/// How a scratch folder's name begins.
const SCRATCH_PREFIX: &str = "formation-bench-";

impl Scratch {
    /// Makes `formation-bench-<pid>-<n>` in the temporary folder, with the first free `n`,
    /// its lock held: made as `.formation-bench-<pid>-<n>.new` and named once locked, so that
    /// no folder of that name is ever without its lock held (and [`remove_dead_scratch`] never
    /// takes a starting benchmark's folder for a dead one's).
    pub fn new() -> Result<Self> {
        let parent = std::env::temp_dir();
        let pid = std::process::id();
        for n in 0..SCRATCH_TRIES {
            let name = format!("{SCRATCH_PREFIX}{pid}-{n}");
            let dir = parent.join(&name);
            let staging = parent.join(format!(".{name}.new"));
            match make_private_dir(&staging) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(e).with_context(|| format!("creating {}", staging.display())),
            }
            let lock = lock_new(&staging.join(SCRATCH_LOCK))
                .with_context(|| format!("locking {}", staging.display()));
            // never in place of what is there (rename would replace an empty folder)
            let named = lock.and_then(|lock| {
                match renameat2(
                    AT_FDCWD,
                    &staging,
                    AT_FDCWD,
                    &dir,
                    RenameFlags::RENAME_NOREPLACE,
                ) {
                    Ok(()) => Ok(Some(lock)),
                    Err(nix::errno::Errno::EEXIST) => Ok(None),
                    Err(e) => Err(e).with_context(|| format!("naming {}", dir.display())),
                }
            });
            match named {
                Ok(Some(lock)) => return Ok(Self { dir, _lock: lock }),
                Ok(None) => {
                    let _ = std::fs::remove_dir_all(&staging);
                }
                Err(e) => {
                    let _ = std::fs::remove_dir_all(&staging);
                    return Err(e);
                }
            }
        }
        bail!(
            "{}: {SCRATCH_PREFIX}{pid}-0 … -{} all exist (left by killed benchmarks: remove \
             them)",
            parent.display(),
            SCRATCH_TRIES - 1
        )
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Creates `path` (it must not exist) and locks it.
fn lock_new(path: &Path) -> std::io::Result<Flock<File>> {
    use std::os::unix::fs::OpenOptionsExt;
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(nix::libc::O_NOFOLLOW)
        .open(path)?;
    Flock::lock(file, FlockArg::LockExclusiveNonblock).map_err(|(_, e)| e.into())
}

/// Removes (with `dry_run`, only names) the scratch folders of benchmarks that were killed, in
/// the temporary folder; how many. A folder goes only if it is provably one: a folder (not a
/// link) of this user's, named as a scratch folder, whose lock file nobody holds. One without
/// a lock file (of an older version) is left alone.
pub fn remove_dead_scratch(dry_run: bool) -> usize {
    let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
        return 0;
    };
    let me = nix::unistd::geteuid().as_raw();
    let mut removed = 0;
    for dir in entries.flatten().map(|e| e.path()) {
        let named = dir
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with(SCRATCH_PREFIX));
        let ours = dir.symlink_metadata().is_ok_and(|m| {
            use std::os::unix::fs::MetadataExt;
            m.is_dir() && m.uid() == me
        });
        if !named || !ours {
            continue;
        }
        use std::os::unix::fs::OpenOptionsExt;
        let lock = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(nix::libc::O_NOFOLLOW)
            .open(dir.join(SCRATCH_LOCK))
            .ok()
            .and_then(|f| Flock::lock(f, FlockArg::LockExclusiveNonblock).ok());
        // held while the folder goes
        let Some(_lock) = lock else { continue };
        if dry_run {
            crate::say!("would remove {}, left by a killed benchmark", dir.display());
        } else if std::fs::remove_dir_all(&dir).is_ok() {
            crate::say!("removed {}, left by a killed benchmark", dir.display());
            removed += 1;
        }
    }
    removed
}

fn make_private_dir(dir: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::DirBuilderExt;
    std::fs::DirBuilder::new().mode(0o700).create(dir)
}
