//! Participants left to an external program (`formation run --external RF2`): nobody here
//! starts them. Such a program (the Python client's `Participant`) opens the run's services,
//! writes its pid to `<run dir>/external-<name>.pid` and says READY; the run treats it as one
//! of its own from then on. When that process is gone the participant has died, and the run
//! applies its policy: under `wait` it waits for a new program to attach, which resumes from
//! `resume-<name>.bin` (the last snapshot), as a restarted process would.

use services::runtime::identity::Identity;
use services::runtime::{Role, RunDir};
use std::path::PathBuf;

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

    /// Looks at its pid file and process; true if the process attached before is gone.
    pub fn died(&mut self) -> bool {
        if let Some(id) = &self.attached {
            if id.is_alive() {
                return false;
            }
            self.dead = Some(id.pid);
            self.attached = None;
            return true;
        }
        let pid = std::fs::read_to_string(&self.pid_file)
            .ok()
            .and_then(|t| t.trim().parse::<u32>().ok());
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
