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

/// Every file `formation run` writes into its folder: no recording may take their names.
const RUN_FILES: [&str; 3] = ["summary.json", "scenario.toml", "trajectory.csv"];

/// The file that marks a staging folder as a run's own: only such a folder is ever removed.
const STAGING_MARKER: &str = ".formation-staging";

/// `out` made absolute, its last part a plain name (`d/.` is `d`, `d/..` its parent's name).
fn normalized(out: &Path) -> Result<PathBuf> {
    let abs = std::path::absolute(out).with_context(|| format!("resolving {}", out.display()))?;
    let mut clean = PathBuf::new();
    for c in abs.components() {
        match c {
            std::path::Component::ParentDir => {
                clean.pop();
            }
            std::path::Component::CurDir => {}
            c => clean.push(c),
        }
    }
    if clean.file_name().is_none() {
        bail!("{}: an output folder needs a name", out.display());
    }
    Ok(clean)
}

/// A name beside `path` that nothing has: `.<name>.<what>-<pid>-<n>`, made with `make` (which
/// fails if it exists).
fn fresh_beside<T>(
    path: &Path,
    what: &str,
    make: impl Fn(&Path) -> std::io::Result<T>,
) -> Result<(PathBuf, T)> {
    for n in 0..1000 {
        let candidate = beside(path, &format!("{what}-{}-{n}", std::process::id()))?;
        match make(&candidate) {
            Ok(t) => return Ok((candidate, t)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e).with_context(|| format!("creating {}", candidate.display())),
        }
    }
    bail!("no free name beside {}", path.display())
}

/// A run being written: its staging folder, and the lock on its output folder.
pub struct Staging {
    out: PathBuf,
    staging: PathBuf,
    /// Files written elsewhere (a recording), moved into place with the folder.
    extra: Vec<(PathBuf, PathBuf)>,
    committed: bool,
    /// The locks beside the output folder and beside each file written elsewhere.
    locks: Vec<Flock<File>>,
}

/// Takes the lock beside `out` (`.<name>.lock`, made if missing and kept): no other run writes
/// `out` while it is held.
fn lock_beside(out: &Path) -> Result<Flock<File>> {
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
    match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
        Ok(l) => Ok(l),
        Err((_, nix::errno::Errno::EWOULDBLOCK)) => bail!(
            "another `formation run` is writing {} right now: wait for it, or choose another \
             path",
            out.display()
        ),
        Err((_, e)) => bail!("locking {}: {e}", lock_path.display()),
    }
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
        let out = &normalized(out)?;
        replaceable(out)?;
        let lock = lock_beside(out)?;
        let staging = beside(out, "partial")?;
        if let Ok(meta) = std::fs::symlink_metadata(&staging) {
            // a run that was killed left it (we hold the lock, so nobody is writing it); but a
            // folder of that name that a run did not make is not ours to remove
            let ours = meta.is_dir()
                && std::fs::symlink_metadata(staging.join(STAGING_MARKER))
                    .is_ok_and(|m| m.is_file());
            if !ours {
                bail!(
                    "{} is in the way: a run writes there before it moves into {}; it is not a \
                     run's own, so it stays: move it, or choose another --out",
                    staging.display(),
                    out.display()
                );
            }
            remove(&staging)?;
        }
        std::fs::create_dir(&staging).with_context(|| format!("creating {}", staging.display()))?;
        File::create_new(staging.join(STAGING_MARKER))
            .with_context(|| format!("creating {}", staging.display()))?;
        Ok(Staging {
            out: out.clone(),
            staging,
            extra: Vec::new(),
            committed: false,
            locks: vec![lock],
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
        let target = &normalized(target)?;
        if *target == self.out {
            bail!("{} is the run's own folder", target.display());
        }
        // inside the run's folder: written in the staging folder, it moves in with the rest
        if let Ok(inside) = target.strip_prefix(&self.out) {
            if RUN_FILES.iter().any(|f| inside == Path::new(f)) {
                bail!(
                    "{} is a file the run writes itself: record to another name (run.mcap)",
                    target.display()
                );
            }
            let path = self.staging.join(inside);
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent)
                    .with_context(|| format!("creating {}", parent.display()))?;
            }
            return Ok(path);
        }
        // nobody else writes there meanwhile (another run's folder or recording)
        self.locks.push(lock_beside(target)?);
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
        // a name of its own, so no other run's staging (nor anything else) is touched
        let (partial, _) = fresh_beside(target, "recording", |p| {
            OpenOptions::new()
                .write(true)
                .create_new(true)
                .mode(0o644)
                .open(p)
        })?;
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
        // the earlier run goes to a name nothing had, then away
        let old = match std::fs::symlink_metadata(&self.out) {
            Ok(_) => {
                let (old, ()) = fresh_beside(&self.out, "old", |p| {
                    if std::fs::symlink_metadata(p).is_ok() {
                        return Err(std::io::ErrorKind::AlreadyExists.into());
                    }
                    std::fs::rename(&self.out, p)
                })?;
                Some(old)
            }
            Err(_) => None,
        };
        std::fs::rename(&self.staging, &self.out)
            .with_context(|| format!("moving the run into {}", self.out.display()))?;
        self.committed = true;
        let _ = std::fs::remove_file(self.out.join(STAGING_MARKER));
        if let Some(old) = old {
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

/// Opens a file of a run folder for reading, refusing a symbolic link and anything but a
/// plain file (a FIFO would block the open, and the reader with it, for ever).
pub fn open_file(path: &Path) -> Result<File> {
    let f = OpenOptions::new()
        .read(true)
        .custom_flags(nix::libc::O_NOFOLLOW | nix::libc::O_NONBLOCK)
        .open(path)
        .with_context(|| match std::fs::symlink_metadata(path) {
            Ok(m) if m.file_type().is_symlink() => {
                format!("{} is a symbolic link: not followed", path.display())
            }
            _ => format!("reading {}", path.display()),
        })?;
    let meta = f
        .metadata()
        .with_context(|| format!("reading {}", path.display()))?;
    if !meta.is_file() {
        bail!("{} is not a plain file", path.display());
    }
    Ok(f)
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
        let left: Vec<_> = std::fs::read_dir(&base)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains("partial") || n.contains("old"))
            .collect();
        assert!(left.is_empty(), "{left:?}");
        assert!(!out.join(STAGING_MARKER).exists());
    }

    #[test]
    fn a_recording_inside_the_run_folder_moves_in_with_it() {
        let base = temp("inside");
        let _g = Gone(base.clone());
        let out = base.join("run");
        let mut s = Staging::begin(&out).unwrap();
        let partial = s
            .file_beside(&out.join("rec/run.mcap"), b"\x89MCAP0\r\n")
            .unwrap();
        assert!(partial.starts_with(s.path()), "{}", partial.display());
        std::fs::write(&partial, "recording").unwrap();
        for m in RUN_MARKERS {
            std::fs::write(s.path().join(m), "new").unwrap();
        }
        s.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(out.join("rec/run.mcap")).unwrap(),
            "recording"
        );
        // nothing of the run's own machinery is left in the folder, so the next run may replace it
        let names: Vec<_> = std::fs::read_dir(&out)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
        Staging::begin(&out).unwrap();
        // but not in place of a file the run writes itself
        let mut s = Staging::begin(&base.join("other")).unwrap();
        for name in RUN_FILES {
            let e = s
                .file_beside(&base.join("other").join(name), b"x")
                .unwrap_err();
            assert!(
                e.to_string().contains("a file the run writes itself"),
                "{e}"
            );
        }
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
        // nor is a folder of the staging folder's name that no run made
        let run = base.join("run");
        let squatter = beside(&run, "partial").unwrap();
        std::fs::create_dir(&squatter).unwrap();
        std::fs::write(squatter.join("draft.tex"), "mine").unwrap();
        let e = Staging::begin(&run).err().unwrap().to_string();
        assert!(e.contains("in the way"), "{e}");
        assert_eq!(
            std::fs::read_to_string(squatter.join("draft.tex")).unwrap(),
            "mine"
        );
        // and a recording beside a folder touches neither that folder's staging nor anything else
        let other = base.join("other");
        let mut s = Staging::begin(&other).unwrap();
        let partial = s.file_beside(&run, b"\x89MCAP0\r\n").unwrap();
        assert_ne!(partial, squatter);
        assert!(squatter.join("draft.tex").exists());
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
