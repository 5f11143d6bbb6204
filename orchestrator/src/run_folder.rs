//! Run folders that do not lie. A run writes into a staging folder beside its output folder
//! (`.<name>.partial`) and moves it into place only once summary.json is written, so an output
//! folder holds one complete run or an earlier one, never a mix. A lock beside it
//! (`.<name>.lock`, kept for the next run) refuses a second run into the same folder while one
//! runs. An existing folder that is not a run folder is never replaced, and files are written
//! so that a symbolic link planted in a folder is replaced, never followed.

use anyhow::{bail, Context, Result};
use nix::fcntl::{Flock, FlockArg};
use std::fs::{File, OpenOptions};
use std::io::Read;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// The files that make a folder a run folder (`formation run` writes both).
const RUN_MARKERS: [&str; 2] = ["summary.json", "scenario.toml"];

/// A run being written: its staging folder, and the lock on its output folder.
pub struct Staging {
    out: PathBuf,
    staging: PathBuf,
    /// Files written elsewhere (a recording), moved into place with the folder.
    extra: Vec<(PathBuf, PathBuf)>,
    committed: bool,
    _lock: Flock<File>,
}

/// `<parent>/.<name>.<what>` beside `out`.
fn beside(out: &Path, what: &str) -> Result<PathBuf> {
    let name = out
        .file_name()
        .with_context(|| format!("{}: an output folder needs a name", out.display()))?;
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok(parent.join(format!(".{}.{what}", name.to_string_lossy())))
}

/// Whether `dir` may be replaced by a run: missing, empty, or a run folder (not a link).
fn replaceable(dir: &Path) -> Result<()> {
    let meta = match std::fs::symlink_metadata(dir) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e).with_context(|| format!("looking at {}", dir.display())),
    };
    if meta.file_type().is_symlink() {
        bail!(
            "{} is a symbolic link: give the folder itself as --out",
            dir.display()
        );
    }
    if !meta.is_dir() {
        bail!("{} exists and is not a folder", dir.display());
    }
    let empty = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .next()
        .is_none();
    let run = RUN_MARKERS.iter().all(|m| dir.join(m).is_file());
    if !(empty || run) {
        bail!(
            "{} holds files but is not a run folder (no {}): refusing to replace it; choose \
             another --out",
            dir.display(),
            RUN_MARKERS.join(" and ")
        );
    }
    Ok(())
}

impl Staging {
    /// Claims `out` for a run.
    pub fn begin(out: &Path) -> Result<Staging> {
        replaceable(out)?;
        let lock_path = beside(out, "lock")?;
        if let Some(parent) = lock_path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
        let file = OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .mode(0o600)
            .custom_flags(nix::libc::O_NOFOLLOW)
            .open(&lock_path)
            .with_context(|| format!("opening {}", lock_path.display()))?;
        let lock = match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
            Ok(l) => l,
            Err((_, nix::errno::Errno::EWOULDBLOCK)) => bail!(
                "another `formation run` is writing {} right now: wait for it, or choose another \
                 --out",
                out.display()
            ),
            Err((_, e)) => bail!("locking {}: {e}", lock_path.display()),
        };
        let staging = beside(out, "partial")?;
        // a run that was killed left it; we hold the lock, so nobody else is writing it
        if std::fs::symlink_metadata(&staging).is_ok() {
            remove(&staging)?;
        }
        std::fs::create_dir(&staging).with_context(|| format!("creating {}", staging.display()))?;
        Ok(Staging {
            out: out.to_path_buf(),
            staging,
            extra: Vec::new(),
            committed: false,
            _lock: lock,
        })
    }

    /// Where the run writes its files until it is complete.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// A file the run writes outside its folder (`--record`): it is written at the path
    /// returned and moved to `target` with the folder. An existing `target` must be an MCAP
    /// recording (it is replaced), not any other file.
    pub fn file_beside(&mut self, target: &Path, magic: &[u8]) -> Result<PathBuf> {
        match std::fs::symlink_metadata(target) {
            Ok(m) if m.file_type().is_symlink() || !m.is_file() => bail!(
                "{} exists and is not a plain file: refusing to replace it",
                target.display()
            ),
            Ok(_) => {
                let mut head = vec![0u8; magic.len()];
                let same = File::open(target)
                    .and_then(|mut f| f.read_exact(&mut head))
                    .is_ok()
                    && head == magic;
                if !same {
                    bail!(
                        "{} exists and is not a recording: refusing to replace it",
                        target.display()
                    );
                }
            }
            Err(_) => {}
        }
        let partial = beside(target, "partial")?;
        if std::fs::symlink_metadata(&partial).is_ok() {
            remove(&partial)?;
        }
        self.extra.push((partial.clone(), target.to_path_buf()));
        Ok(partial)
    }

    /// Moves the complete run into place, replacing an earlier run in the output folder.
    pub fn commit(mut self) -> Result<()> {
        replaceable(&self.out)?;
        for (partial, target) in &self.extra {
            std::fs::rename(partial, target)
                .with_context(|| format!("moving the recording to {}", target.display()))?;
        }
        let old = beside(&self.out, "old")?;
        if std::fs::symlink_metadata(&old).is_ok() {
            remove(&old)?;
        }
        let had_old = std::fs::symlink_metadata(&self.out).is_ok();
        if had_old {
            std::fs::rename(&self.out, &old)
                .with_context(|| format!("moving the earlier run out of {}", self.out.display()))?;
        }
        std::fs::rename(&self.staging, &self.out)
            .with_context(|| format!("moving the run into {}", self.out.display()))?;
        self.committed = true;
        if had_old {
            remove(&old)?;
        }
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.committed {
            let _ = remove(&self.staging);
            for (partial, _) in &self.extra {
                let _ = std::fs::remove_file(partial);
            }
        }
    }
}

/// Removes a folder or file of ours (never following a link: the link itself goes).
fn remove(path: &Path) -> Result<()> {
    let meta = std::fs::symlink_metadata(path)?;
    if meta.is_dir() {
        std::fs::remove_dir_all(path)
    } else {
        std::fs::remove_file(path)
    }
    .with_context(|| format!("removing {}", path.display()))
}

/// Has `make` write the file `path` at a temporary path in a fresh private folder beside it,
/// then renames it over `path`: a symbolic link at `path` is replaced, not followed, and a
/// reader never sees half a file.
pub fn write_with(path: &Path, make: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    use std::os::unix::fs::DirBuilderExt;
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .with_context(|| format!("{}: no file name", path.display()))?;
    // a folder name nobody can have planted: mkdir fails on anything that exists
    let mut n = 0u32;
    let tmp_dir = loop {
        let candidate = parent.join(format!(".formation-{}-{n}.tmp", std::process::id()));
        match std::fs::DirBuilder::new().mode(0o700).create(&candidate) {
            Ok(()) => break candidate,
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && n < 1000 => n += 1,
            Err(e) => return Err(e).with_context(|| format!("creating {}", candidate.display())),
        }
    };
    let tmp = tmp_dir.join(name);
    let result = make(&tmp).and_then(|()| {
        std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))
    });
    let _ = std::fs::remove_dir_all(&tmp_dir);
    result
}

/// Writes `bytes` to `path` (see [`write_with`]).
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    write_with(path, |tmp| {
        std::fs::write(tmp, bytes).with_context(|| format!("writing {}", tmp.display()))
    })
}

/// Opens a file of a run folder for reading, refusing a symbolic link.
pub fn open_file(path: &Path) -> Result<File> {
    OpenOptions::new()
        .read(true)
        .custom_flags(nix::libc::O_NOFOLLOW)
        .open(path)
        .with_context(|| match std::fs::symlink_metadata(path) {
            Ok(m) if m.file_type().is_symlink() => {
                format!("{} is a symbolic link: not followed", path.display())
            }
            _ => format!("reading {}", path.display()),
        })
}

/// Reads a file of a run folder as text, refusing a symbolic link.
pub fn read_text(path: &Path) -> Result<String> {
    let mut text = String::new();
    open_file(path)?
        .read_to_string(&mut text)
        .with_context(|| format!("reading {}", path.display()))?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("fmt-rf-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    struct Gone(PathBuf);
    impl Drop for Gone {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn a_run_replaces_a_run_folder_only_when_complete() {
        let base = temp("commit");
        let _g = Gone(base.clone());
        let out = base.join("run");
        std::fs::create_dir(&out).unwrap();
        for m in RUN_MARKERS {
            std::fs::write(out.join(m), "old").unwrap();
        }
        let s = Staging::begin(&out).unwrap();
        std::fs::write(s.path().join("summary.json"), "new").unwrap();
        // a second run into the same folder is refused while the first runs
        let e = Staging::begin(&out).err().unwrap().to_string();
        assert!(e.contains("another `formation run`"), "{e}");
        // an interrupted run leaves the earlier one as it was
        drop(s);
        assert_eq!(
            std::fs::read_to_string(out.join("summary.json")).unwrap(),
            "old"
        );
        let s = Staging::begin(&out).unwrap();
        for m in RUN_MARKERS {
            std::fs::write(s.path().join(m), "new").unwrap();
        }
        s.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(out.join("summary.json")).unwrap(),
            "new"
        );
        assert!(!beside(&out, "partial").unwrap().exists());
        assert!(!beside(&out, "old").unwrap().exists());
    }

    #[test]
    fn a_folder_that_is_not_a_run_is_never_replaced() {
        let base = temp("foreign");
        let _g = Gone(base.clone());
        let out = base.join("notes");
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("thesis.tex"), "mine").unwrap();
        let e = Staging::begin(&out).err().unwrap().to_string();
        assert!(e.contains("not a run folder"), "{e}");
        assert_eq!(
            std::fs::read_to_string(out.join("thesis.tex")).unwrap(),
            "mine"
        );
        let link = base.join("link");
        std::os::unix::fs::symlink(&out, &link).unwrap();
        assert!(Staging::begin(&link).is_err());
    }

    #[test]
    fn writing_replaces_a_planted_link_instead_of_following_it() {
        let base = temp("link");
        let _g = Gone(base.clone());
        let victim = base.join("victim");
        std::fs::write(&victim, "precious").unwrap();
        let planted = base.join("paths.png");
        std::os::unix::fs::symlink(&victim, &planted).unwrap();
        assert!(read_text(&planted).is_err());
        write_file(&planted, b"figure").unwrap();
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
        assert_eq!(std::fs::read_to_string(&planted).unwrap(), "figure");
    }
}
