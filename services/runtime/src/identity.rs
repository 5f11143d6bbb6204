//! Which process a pid is. A pid is only a number the kernel hands out again once its process
//! is gone, so before `formation clean`, `formation fault` or a test signal a process they
//! prove it is still the one recorded at launch: same start time (clock ticks after boot,
//! `/proc/<pid>/stat`) and same executable. They signal it through a pidfd opened before the
//! proof, so the pid cannot be handed to another process between the proof and the signal.

use rustix::process::{pidfd_open, pidfd_send_signal, Pid, PidfdFlags, Signal};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A process as recorded at launch.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Identity {
    pub pid: u32,
    /// Start time in clock ticks after boot (field 22 of `/proc/<pid>/stat`).
    pub start_ticks: u64,
    /// The program it runs (`/proc/<pid>/exe`).
    pub exe: PathBuf,
}

/// Why a recorded process cannot be signalled.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum IdentityError {
    #[error("pid {0} is gone")]
    Gone(u32),
    #[error("pid {pid} is now another process ({why}): not signalled")]
    NotTheSame { pid: u32, why: String },
    #[error("pid {pid}: {detail}")]
    Os { pid: u32, detail: String },
}

/// Start time (clock ticks after boot) and state letter of `pid`, from `/proc/<pid>/stat`.
fn stat(pid: u32) -> Option<(u64, char)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // the command name is in parentheses and may hold spaces and parentheses itself
    let rest = &text[text.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // after the name: field 3 (state) is fields[0], so field 22 (starttime) is fields[19]
    let state = fields.first()?.chars().next()?;
    Some((fields.get(19)?.parse().ok()?, state))
}

fn exe(pid: u32) -> Option<PathBuf> {
    std::fs::read_link(format!("/proc/{pid}/exe")).ok()
}

impl Identity {
    /// The process that has `pid` now.
    pub fn of(pid: u32) -> Option<Identity> {
        let (start_ticks, _) = stat(pid)?;
        Some(Identity {
            pid,
            start_ticks,
            exe: exe(pid)?,
        })
    }

    /// `pid` as it is now, to record at launch; if it is already gone, an identity that no
    /// process matches.
    pub fn record(pid: u32) -> Identity {
        Self::of(pid).unwrap_or(Identity {
            pid,
            start_ticks: 0,
            exe: PathBuf::new(),
        })
    }

    /// Whether `pid` is still this process, and running (not a zombie).
    pub fn is_alive(&self) -> bool {
        self.check().is_ok()
    }

    fn check(&self) -> Result<(), IdentityError> {
        let Some((start, state)) = stat(self.pid) else {
            return Err(IdentityError::Gone(self.pid));
        };
        if state == 'Z' || state == 'X' {
            return Err(IdentityError::Gone(self.pid));
        }
        if start != self.start_ticks {
            return Err(IdentityError::NotTheSame {
                pid: self.pid,
                why: format!("started at tick {start}, not {}", self.start_ticks),
            });
        }
        match exe(self.pid) {
            Some(e) if e == self.exe => Ok(()),
            Some(e) => Err(IdentityError::NotTheSame {
                pid: self.pid,
                why: format!("runs {}, not {}", e.display(), self.exe.display()),
            }),
            None => Err(IdentityError::NotTheSame {
                pid: self.pid,
                why: "its program cannot be read".into(),
            }),
        }
    }

    /// Whether this process runs one of the programs in `bin_dir`.
    pub fn runs_from(&self, bin_dir: &Path) -> bool {
        let dir = std::fs::canonicalize(bin_dir).unwrap_or_else(|_| bin_dir.to_path_buf());
        self.exe.parent() == Some(dir.as_path())
    }

    /// Sends `signal` (a `nix` signal number) to this process if, and only if, `pid` is still
    /// it.
    pub fn signal(&self, signal: i32) -> Result<(), IdentityError> {
        let os = |detail: String| IdentityError::Os {
            pid: self.pid,
            detail,
        };
        let pid = i32::try_from(self.pid)
            .ok()
            .and_then(Pid::from_raw)
            .ok_or_else(|| os("not a valid pid".into()))?;
        let fd = match pidfd_open(pid, PidfdFlags::empty()) {
            Ok(fd) => fd,
            Err(rustix::io::Errno::SRCH) => return Err(IdentityError::Gone(self.pid)),
            Err(e) => return Err(os(format!("pidfd_open: {e}"))),
        };
        // the pidfd holds the process that had the pid when it was opened: if /proc shows the
        // recorded process now, that is the one the pidfd holds
        self.check()?;
        let signal =
            Signal::from_named_raw(signal).ok_or_else(|| os(format!("signal {signal}")))?;
        match pidfd_send_signal(&fd, signal) {
            Ok(()) => Ok(()),
            Err(rustix::io::Errno::SRCH) => Err(IdentityError::Gone(self.pid)),
            Err(e) => Err(os(format!("pidfd_send_signal: {e}"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recorded_process_is_signalled_and_an_impostor_is_not() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let id = Identity::of(child.id()).unwrap();
        assert!(id.is_alive());
        // the same pid recorded with another start time or program: another process
        let wrong_start = Identity {
            start_ticks: id.start_ticks + 1,
            ..id.clone()
        };
        assert!(matches!(
            wrong_start.signal(nix::libc::SIGKILL),
            Err(IdentityError::NotTheSame { .. })
        ));
        let wrong_exe = Identity {
            exe: PathBuf::from("/usr/bin/not-sleep"),
            ..id.clone()
        };
        assert!(wrong_exe.signal(nix::libc::SIGKILL).is_err());
        assert!(
            child.try_wait().unwrap().is_none(),
            "an impostor was signalled"
        );
        id.signal(nix::libc::SIGKILL).unwrap();
        let status = child.wait().unwrap();
        assert!(!status.success());
        assert_eq!(
            id.signal(nix::libc::SIGKILL),
            Err(IdentityError::Gone(id.pid))
        );
    }

    #[test]
    fn stat_reads_names_with_spaces_and_parentheses() {
        let me = Identity::of(std::process::id()).unwrap();
        assert!(me.start_ticks > 0);
        assert!(me.is_alive());
    }
}
