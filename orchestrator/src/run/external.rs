//! Participants left to an external program (`formation run --external RF2`): nobody here
//! starts them. Where a process would be started, the run writes `<run dir>/external-<name>.wanted`
//! instead (empty, or naming the resume file to continue from); a program (the Python client's
//! `Participant`) claims it by renaming it away, opens the run's services, writes its pid to
//! `<run dir>/external-<name>.pid` and says READY; the run treats it as one of its own from
//! then on. When that process is gone the participant has died, and the run
//! applies its policy: under `wait` it waits for a new program to attach, which resumes from
//! `resume-<name>.bin` (the last snapshot), as a restarted process would. A program that is
//! done (it has acked the run's last tick) writes `<pid> done` into its pid file before it
//! leaves: that is no death.

use formation_runtime::identity::Identity;
use formation_runtime::RunDir;
use formation_tasks::Role;
use std::path::{Path, PathBuf};

/// The file in the run folder of a replay played by an external program (`formation replay
/// --external`, commands/replay/external.rs) that says it is one: the recording it replays.
pub const REPLAY_FILE: &str = "replay-of";

/// Says the run waits for a program to play `role`, resuming from `resume` if given.
pub fn want(dir: &RunDir, role: Role, resume: Option<&Path>) -> std::io::Result<()> {
    let path = dir.path.join(format!("external-{}.wanted", role.name()));
    let tmp = path.with_extension("wanted.tmp");
    let text = resume.map(|p| p.display().to_string()).unwrap_or_default();
    std::fs::write(&tmp, text + "\n")?;
    std::fs::rename(&tmp, &path)
}

/// The pid file an external participant `role` writes in run `dir`.
pub fn pid_file(dir: &RunDir, role: Role) -> PathBuf {
    dir.path.join(format!("external-{}.pid", role.name()))
}

/// One external participant, as far as this orchestrator can see it.
pub struct External {
    pub role: Role,
    pid_file: PathBuf,
    /// The process attached now, recorded when its pid file was first seen.
    attached: Option<Identity>,
    /// The pid of the last one that died (its pid file stays until the next one writes it).
    dead: Option<u32>,
}

impl External {
    pub fn new(dir: &RunDir, role: Role) -> Self {
        Self {
            role,
            pid_file: pid_file(dir, role),
            attached: None,
            dead: None,
        }
    }

    /// The pid its pid file names, and whether that program said it is done.
    fn read_pid_file(&self) -> Option<(u32, bool)> {
        let text = std::fs::read_to_string(&self.pid_file).ok()?;
        let mut words = text.split_whitespace();
        let pid = words.next()?.parse::<u32>().ok()?;
        Some((pid, words.next() == Some("done")))
    }

    /// Whether a program plays it now (as of the last [`External::died`]).
    pub fn attached(&self) -> bool {
        self.attached.is_some()
    }

    /// Looks at its pid file and process; true if the process attached before is gone without
    /// saying it was done.
    pub fn died(&mut self) -> bool {
        if let Some(id) = &self.attached {
            if id.is_alive() {
                return false;
            }
            let pid = id.pid;
            self.dead = Some(pid);
            self.attached = None;
            if self.read_pid_file() == Some((pid, true)) {
                tracing::info!(
                    "{} (external, pid {pid}) is done and left",
                    self.role.name()
                );
                return false;
            }
            return true;
        }
        let pid = self
            .read_pid_file()
            .filter(|(_, done)| !done)
            .map(|(p, _)| p);
        if let Some(pid) = pid.filter(|p| Some(*p) != self.dead) {
            match Identity::of(pid) {
                Some(id) => {
                    tracing::info!("{} attached: pid {pid}", self.role.name());
                    self.attached = Some(id);
                }
                // it wrote its pid and died before we looked
                None => {
                    self.dead = Some(pid);
                    return true;
                }
            }
        }
        false
    }
}

/// The program of this repository that can play `role`, as a command line: the Python
/// follower, for a follower.
pub fn example_program(role: Role) -> Option<String> {
    match role {
        Role::Follower(_) => Some(format!(
            "python3 clients/python/examples/follower.py {}",
            role.name()
        )),
        _ => None,
    }
}

/// Why a run that gave up waiting may have: the external participants no program plays, named
/// with what to do, if there are any.
pub fn unplayed(externals: &[External], give_up_s: u64) -> Option<String> {
    let names: Vec<String> = externals
        .iter()
        .filter(|e| !e.attached())
        .map(|e| e.role.name())
        .collect();
    let first = externals.iter().find(|e| !e.attached())?.role;
    let example = example_program(first)
        .map(|p| format!("for a follower, `{p}`; "))
        .unwrap_or_default();
    Some(format!(
        "{} {} --external, and no program took {} place within {give_up_s} s: start one \
         ({example}clients/python/README.md), or give it longer with --give-up",
        names.join(", "),
        if names.len() == 1 { "is" } else { "are" },
        if names.len() == 1 { "its" } else { "their" },
    ))
}
