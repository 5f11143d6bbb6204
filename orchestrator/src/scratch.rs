//! The scratch folder of a `formation bench`: its own folder in the system's temporary folder
//! for what its whole commands write, removed when it ends, and found and removed by the next
//! benchmark or `formation clean` when it was killed.

use anyhow::{bail, Context, Result};
use formation_runtime::run_dir::{create_lock, take_lock, STAGING_STALE_AFTER};
use nix::fcntl::{renameat2, Flock, RenameFlags, AT_FDCWD};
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
            let lock = create_lock(&staging.join(SCRATCH_LOCK))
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
            "{}: no scratch folder could be made: {SCRATCH_PREFIX}{pid}-0 … -{} (or their staging \
             names) are all taken; `formation clean` removes those that killed benchmarks left",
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

/// Whether `name` is a scratch folder's, `formation-bench-<pid>-<n>` (`Some(false)`), or its
/// staging name, `.formation-bench-<pid>-<n>.new` (`Some(true)`: left by a benchmark killed
/// while it made its folder).
fn scratch_name(name: &str) -> Option<bool> {
    let numbered = |rest: &str| {
        rest.split_once('-').is_some_and(|(pid, n)| {
            [pid, n]
                .iter()
                .all(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()))
        })
    };
    let (staged, rest) = match name.strip_prefix('.').and_then(|n| n.strip_suffix(".new")) {
        Some(staged) => (true, staged),
        None => (false, name),
    };
    rest.strip_prefix(SCRATCH_PREFIX)
        .is_some_and(numbered)
        .then_some(staged)
}

/// Removes (with `dry_run`, only names) the scratch folders of benchmarks that were killed, in
/// the temporary folder, saying so through `say`; how many went. A folder goes only if it is
/// provably one: a folder (not a link) of this user's, named as a scratch folder or its staging
/// name (then older than [`STAGING_STALE_AFTER`], as a run's), whose lock file is a plain file
/// nobody holds. One without a lock file (of an older version, or not a benchmark's) is left
/// alone.
pub fn remove_dead_scratch(dry_run: bool, say: &dyn Fn(&str)) -> usize {
    let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
        return 0;
    };
    let me = nix::unistd::geteuid().as_raw();
    let mut removed = 0;
    for dir in entries.flatten().map(|e| e.path()) {
        let Some(staged) = dir
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(scratch_name)
        else {
            continue;
        };
        let ours = dir.symlink_metadata().is_ok_and(|m| {
            use std::os::unix::fs::MetadataExt;
            let old = || {
                m.modified()
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|age| age > STAGING_STALE_AFTER)
            };
            m.is_dir() && m.uid() == me && (!staged || old())
        });
        if !ours {
            continue;
        }
        // held while the folder goes
        let Ok(Some(_lock)) = take_lock(&dir.join(SCRATCH_LOCK)) else {
            continue;
        };
        let shown = dir.display();
        if dry_run {
            say(&format!("would remove {shown}, left by a killed benchmark"));
            continue;
        }
        match std::fs::remove_dir_all(&dir) {
            Ok(()) => {
                say(&format!("removed {shown}, left by a killed benchmark"));
                removed += 1;
            }
            Err(e) => say(&format!(
                "could not remove {shown}, left by a killed benchmark: {e}"
            )),
        }
    }
    removed
}

/// Makes `dir` for this user alone (it must not exist).
fn make_private_dir(dir: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::DirBuilderExt;
    std::fs::DirBuilder::new().mode(0o700).create(dir)
}

#[cfg(test)]
mod tests {
    use super::scratch_name;

    #[test]
    fn only_a_scratch_folders_names_are_taken_for_one() {
        assert_eq!(scratch_name("formation-bench-12-0"), Some(false));
        assert_eq!(scratch_name(".formation-bench-12-3.new"), Some(true));
        for name in [
            "formation-bench-",
            "formation-bench-fifo-0",
            "formation-bench-12",
            "formation-bench-12-",
            "formation-bench-12-0x",
            ".formation-bench-12-0",
            "formation-bench-12-0.new",
            "my-formation-bench-12-0",
        ] {
            assert_eq!(scratch_name(name), None, "{name}");
        }
    }
}
