//! Starts participant processes and makes sure none outlives the run: each child gets its own
//! process group and a parent-death signal (SIGKILL), and [`Supervisor::shutdown`] stops them
//! SIGINT → SIGTERM → SIGKILL with grace periods.

use crate::hosts::Hosts;
use anyhow::{bail, Context, Result};
use formation_runtime::identity::Identity;
use formation_runtime::session::Resume;
use formation_tasks::Role;
use nix::sys::signal::{killpg, pthread_sigmask, SigSet, SigmaskHow, Signal};
use nix::unistd::Pid;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::rc::Rc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Grace period after SIGINT, then after SIGTERM, before SIGKILL.
pub const GRACE: Duration = Duration::from_millis(1500);

/// Where the participant programs are: `$FORMATION_BIN_DIR`, or beside this executable.
pub fn bin_dir() -> Result<PathBuf> {
    if let Some(d) = std::env::var_os("FORMATION_BIN_DIR") {
        return Ok(PathBuf::from(d));
    }
    let exe = std::env::current_exe().context("locating the formation executable")?;
    Ok(exe
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".")))
}

/// This program, to start again: the file it runs from even if it has since been replaced on
/// disk (a rebuild during a benchmark), else where it was started from.
pub fn this_program() -> Result<PathBuf> {
    let proc_exe = PathBuf::from("/proc/self/exe");
    if proc_exe.exists() {
        return Ok(proc_exe);
    }
    std::env::current_exe().context("locating the formation executable")
}

/// Where a participant's process runs.
pub enum Proc {
    /// A child of this process.
    Local(Child),
    /// On another host, started by its agent.
    Away { host: String, hosts: Rc<Hosts> },
}

/// A running participant.
pub struct Participant {
    pub role: Role,
    pub proc: Proc,
    pub exited: Option<ExitStatus>,
    /// Its pid, start time and program, read when it was started (on its host).
    pub identity: Identity,
}

impl Participant {
    pub fn pid(&self) -> u32 {
        match &self.proc {
            Proc::Local(c) => c.id(),
            Proc::Away { .. } => self.identity.pid,
        }
    }

    /// The host it runs on, if not this one.
    pub fn host(&self) -> Option<&str> {
        match &self.proc {
            Proc::Local(_) => None,
            Proc::Away { host, .. } => Some(host),
        }
    }

    /// How it exited, if it has (without waiting).
    pub fn try_wait(&mut self) -> Option<ExitStatus> {
        match &mut self.proc {
            Proc::Local(c) => c.try_wait().ok().flatten(),
            Proc::Away { host, hosts } => hosts.exit_status(host, self.role, self.identity.pid),
        }
    }

    /// Sends `signal` to it (to its process group if `group`); false if that failed.
    pub fn send(&mut self, signal: Signal, group: bool) -> bool {
        if self.exited.is_none() {
            self.exited = self.try_wait();
        }
        if self.exited.is_some() {
            return false;
        }
        let pid = self.pid();
        match &self.proc {
            Proc::Local(_) if group => killpg(Pid::from_raw(pid as i32), signal).is_ok(),
            Proc::Local(_) => nix::sys::signal::kill(Pid::from_raw(pid as i32), signal).is_ok(),
            Proc::Away { host, hosts } => hosts.signal(host, self.role, pid, signal as i32, group),
        }
    }

    /// Its standard output, if it is a child of ours started with a pipe there.
    pub fn take_stdout(&mut self) -> Option<std::process::ChildStdout> {
        match &mut self.proc {
            Proc::Local(c) => c.stdout.take(),
            Proc::Away { .. } => None,
        }
    }
}

/// Starts `cmd` in a process group of its own (a Ctrl-C at the terminal reaches only us, and we
/// stop it in order) that is killed if this process dies.
pub fn own_group_dying_with_us(cmd: &mut Command) {
    let parent = nix::unistd::getpid();
    cmd.process_group(0);
    // SAFETY: only async-signal-safe calls between fork and exec
    unsafe {
        cmd.pre_exec(move || {
            nix::sys::prctl::set_pdeathsig(Signal::SIGKILL).map_err(std::io::Error::from)?;
            if nix::unistd::getppid() != parent {
                // the orchestrator died before prctl took effect
                nix::libc::_exit(1);
            }
            Ok(())
        });
    }
}

/// SIGCHLDs this process has had, counted once [`child_signals`] has been called.
static CHILD_SIGNALS: AtomicU64 = AtomicU64::new(0);

/// The local children are asked this often whatever the SIGCHLD count says (a signal that
/// never comes, blocked in a thread started before the count began, costs at most this).
const ASK_ANYWAY: Duration = Duration::from_millis(100);

/// Whether `status` is a participant's own failure: an error exit (but 130, how it answers a
/// SIGINT or SIGTERM), or a signal a process brings on itself (an abort, a bad memory access
/// …). The status cannot tell such a signal from one sent by someone else; SIGKILL, SIGTERM,
/// SIGINT and the like are taken as sent.
pub fn failed_by_itself(status: std::process::ExitStatus) -> bool {
    use nix::sys::signal::Signal::{SIGABRT, SIGBUS, SIGFPE, SIGILL, SIGSEGV, SIGSYS, SIGTRAP};
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => code != 0 && code != 130,
        (None, Some(signal)) => [SIGABRT, SIGBUS, SIGFPE, SIGILL, SIGSEGV, SIGSYS, SIGTRAP]
            .iter()
            .any(|s| *s as i32 == signal),
        _ => false,
    }
}

/// How many SIGCHLDs have come since the count began (its first call), or `None` if they
/// cannot be counted here (every look must then ask every child). The count begins with
/// SIGCHLD unblocked in this thread: a parent's mask that blocks it is inherited through exec.
fn child_signals() -> Option<u64> {
    static COUNTING: OnceLock<bool> = OnceLock::new();
    let counting = *COUNTING.get_or_init(|| {
        // SAFETY: the action only adds to an atomic, which is async-signal-safe
        let registered = unsafe {
            signal_hook::low_level::register(signal_hook::consts::SIGCHLD, || {
                CHILD_SIGNALS.fetch_add(1, Ordering::Relaxed);
            })
        }
        .is_ok();
        let chld = SigSet::from(Signal::SIGCHLD);
        registered && pthread_sigmask(SigmaskHow::SIG_UNBLOCK, Some(&chld), None).is_ok()
    });
    counting.then(|| CHILD_SIGNALS.load(Ordering::Relaxed))
}

#[derive(Default)]
pub struct Supervisor {
    pub children: Vec<Participant>,
    /// Participants an external program plays (`--external`): watched, never signalled.
    pub externals: Vec<crate::run::external::External>,
    /// The SIGCHLD count when the local children were last asked how they are: the recorder
    /// looks for deaths at every look it takes, and a wait4 per child each time cost it a fifth
    /// of its time, so they are asked again only once a child has changed state (or
    /// [`ASK_ANYWAY`] after they were last asked).
    asked_at: Option<(u64, Instant)>,
}

impl Supervisor {
    /// Starts `program args…` for `role`, in its own process group, killed if we die; on `cpu`
    /// alone if one is given (`--pin`).
    pub fn spawn(
        &mut self,
        role: Role,
        program: &Path,
        args: &[String],
        stdout: Stdio,
        cpu: Option<usize>,
    ) -> Result<&mut Participant> {
        if !program.is_file() {
            bail!(
                "cannot find the `{}` program at {}: build the whole workspace (`cargo build`) \
                 or point FORMATION_BIN_DIR at the folder that holds it",
                program
                    .file_name()
                    .map(|f| f.to_string_lossy())
                    .unwrap_or_default(),
                program.display()
            );
        }
        let mut cmd = Command::new(program);
        // in a process group of its own, dying with us (services/runtime/src/lifeline.rs): no
        // hook between fork and exec, so that the start is a posix_spawn, not a fork of this
        // process and all it has mapped
        cmd.args(args)
            .stdin(Stdio::null())
            .stdout(stdout)
            .process_group(0)
            .env(
                formation_runtime::lifeline::DIE_WITH,
                std::process::id().to_string(),
            );
        let only = cpu.map(crate::run::pinning::only).transpose()?;
        // SIGCHLDs are counted from before the first child can exit
        let _ = child_signals();
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {} ({})", role.name(), program.display()))?;
        let pid = child.id();
        self.children.push(Participant {
            role,
            proc: Proc::Local(child),
            exited: None,
            // spawn returns once the program is exec'd, so /proc shows the participant's
            identity: Identity::record(pid),
        });
        if let Some(only) = only {
            // as it starts (a child of ours, watched from here on: stopped with the run if this
            // fails)
            nix::sched::sched_setaffinity(Pid::from_raw(pid as i32), &only)
                .with_context(|| format!("pinning {} (pid {pid}) to its CPU", role.name()))?;
        }
        let last = self.children.len() - 1;
        Ok(&mut self.children[last])
    }

    /// Starts `role` on its host through its agent (from `resume` if given).
    pub fn spawn_away(
        &mut self,
        role: Role,
        hosts: &Rc<Hosts>,
        delay: formation_runtime::delays::Delay,
        resume: Option<Resume>,
    ) -> Result<&mut Participant> {
        let host = hosts
            .away(role)
            .map(str::to_string)
            .with_context(|| format!("{} is not placed on another host", role.name()))?;
        let identity = hosts.start(role, delay, resume)?;
        self.children.push(Participant {
            role,
            proc: Proc::Away {
                host,
                hosts: Rc::clone(hosts),
            },
            exited: None,
            identity,
        });
        let last = self.children.len() - 1;
        Ok(&mut self.children[last])
    }

    /// Reaps children that have exited; an error names one that failed.
    pub fn check(&mut self) -> Result<()> {
        for p in &mut self.children {
            if p.exited.is_none() {
                p.exited = p.try_wait();
            }
            if let Some(status) = p.exited.filter(|s| !s.success()) {
                match p.host() {
                    Some(h) => bail!(
                        "{} (pid {} on host {h}) exited with {status}",
                        p.role.name(),
                        p.pid()
                    ),
                    None => bail!("{} (pid {}) exited with {status}", p.role.name(), p.pid()),
                }
            }
        }
        Ok(())
    }

    /// Children that died (killed, or exited with an error) since the last call; they are
    /// removed from the list, so each is reported once and can be started again.
    pub fn take_crashed(&mut self) -> Vec<(Role, ExitStatus)> {
        // the count before the children are asked: one that exits meanwhile counts anew
        let signals = child_signals();
        let ask_local = match (signals, self.asked_at) {
            (Some(now), Some((then, when))) => now != then || when.elapsed() >= ASK_ANYWAY,
            _ => true,
        };
        if ask_local {
            self.asked_at = signals.map(|n| (n, Instant::now()));
        }
        let mut crashed = Vec::new();
        let mut i = 0;
        while i < self.children.len() {
            let p = &mut self.children[i];
            if p.exited.is_none() && (ask_local || matches!(p.proc, Proc::Away { .. })) {
                p.exited = p.try_wait();
            }
            // whoever reaped it, a failed child still listed has not been reported yet
            match p.exited {
                Some(status) if !status.success() => {
                    crashed.push((p.role, status));
                    self.children.remove(i);
                }
                _ => i += 1,
            }
        }
        crashed
    }

    /// External participants whose program has gone since the last call.
    pub fn take_gone_externals(&mut self) -> Vec<Role> {
        self.externals
            .iter_mut()
            .filter_map(|e| e.died().then_some(e.role))
            .collect()
    }

    /// Once the clock has finished the run (every ack of the last tick is in), ends the
    /// participants waiting after their last tick (SIGTERM; they exit with success). Says
    /// whether the clock has finished.
    pub fn end_run(&mut self) -> bool {
        if !self.exit_status(Role::Clock).is_some_and(|s| s.success()) {
            return false;
        }
        for p in &mut self.children {
            p.send(Signal::SIGTERM, false);
        }
        true
    }

    /// Waits up to `timeout` for the latest process of `role` to exit; how it exited.
    pub fn wait_exit(&mut self, role: Role, timeout: Duration) -> Option<ExitStatus> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(status) = self.exit_status(role) {
                return Some(status);
            }
            if Instant::now() > end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Forgets the latest process of `role`, which has exited (it is not reported as crashed).
    pub fn forget(&mut self, role: Role) {
        if let Some(i) = self
            .children
            .iter()
            .rposition(|p| p.role == role && p.exited.is_some())
        {
            self.children.remove(i);
        }
    }

    /// The pid of the latest process of `role`.
    pub fn pid_of(&self, role: Role) -> Option<u32> {
        self.children
            .iter()
            .rev()
            .find(|p| p.role == role)
            .map(Participant::pid)
    }

    /// How the latest process of `role` exited, if it has.
    pub fn exit_status(&mut self, role: Role) -> Option<ExitStatus> {
        let p = self.children.iter_mut().rev().find(|p| p.role == role)?;
        if p.exited.is_none() {
            p.exited = p.try_wait();
        }
        p.exited
    }

    /// The first child known to have exited with an error or by a signal.
    pub fn failed(&self) -> Option<(Role, ExitStatus)> {
        self.children
            .iter()
            .find_map(|p| p.exited.filter(|s| !s.success()).map(|s| (p.role, s)))
    }

    /// Sends `signal` to the running process of `role`; false if it has exited (a child is
    /// ours until we reap it, so its pid cannot belong to anyone else).
    pub fn signal(&mut self, role: Role, signal: Signal) -> bool {
        self.children
            .iter_mut()
            .filter(|p| p.role == role)
            .any(|p| p.send(signal, false))
    }

    fn all_exited(&mut self) -> bool {
        for p in &mut self.children {
            if p.exited.is_none() {
                p.exited = p.try_wait();
            }
        }
        self.children.iter().all(|p| p.exited.is_some())
    }

    /// Waits up to `timeout` for every child to exit by itself.
    pub fn wait_all(&mut self, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if self.all_exited() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        self.all_exited()
    }

    fn signal_all(&mut self, signal: Signal) {
        for p in &mut self.children {
            p.send(signal, true);
        }
    }

    /// Stops every child still running: SIGINT, then SIGTERM, then SIGKILL.
    pub fn shutdown(&mut self) {
        for signal in [Signal::SIGINT, Signal::SIGTERM] {
            if self.all_exited() {
                return;
            }
            self.signal_all(signal);
            if self.wait_all(GRACE) {
                return;
            }
        }
        self.signal_all(Signal::SIGKILL);
        self.wait_all(GRACE);
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.shutdown();
    }
}
