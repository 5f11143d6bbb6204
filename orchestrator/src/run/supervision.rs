//! The orchestrator's part in the recorder's loop (`formation_runtime::record_loop`): its
//! supervision of the run, looked at between the recorder's looks at its inputs. It answers the
//! faults asked for now ([`crate::run::control`]), injects the `--fault`s whose tick has come, and
//! deals with participants that died ([`crate::run::recovery`]); at the end it ends the run.

use crate::run::control::Control;
use crate::run::launcher::Launcher;
use crate::run::recovery::{Death, Recovery};
use crate::run::supervisor::Supervisor;
use formation_runtime::memory::Memory;
use formation_runtime::record_loop::Watch;
use formation_runtime::transport::Transport;
use formation_runtime::{RuntimeError, Session};
use formation_tasks::Role;
use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The run's processes and what keeps it going, as the recorder's loop sees them.
pub struct Supervision<'a> {
    pub supervisor: &'a mut Supervisor,
    pub launcher: &'a Launcher,
    pub recovery: &'a mut Recovery,
    /// Faults asked for while the run goes.
    pub control: Option<&'a Control>,
    /// Set by Ctrl-C, SIGTERM or SIGHUP of `formation`.
    pub stop: Arc<AtomicBool>,
    /// Who died since the last look, and how.
    crashed: Vec<(Role, Death)>,
    /// Faults asked for since the last look.
    requests: Vec<crate::run::control::Request>,
}

impl<'a> Supervision<'a> {
    pub fn new(
        supervisor: &'a mut Supervisor,
        launcher: &'a Launcher,
        recovery: &'a mut Recovery,
        control: Option<&'a Control>,
        stop: Arc<AtomicBool>,
    ) -> Self {
        Self {
            supervisor,
            launcher,
            recovery,
            control,
            stop,
            crashed: Vec::new(),
            requests: Vec::new(),
        }
    }
}

/// An error of the supervision, as the recorder's loop carries it.
fn watch_error(e: anyhow::Error) -> RuntimeError {
    RuntimeError::Watch(e.into())
}

impl<Tr: Transport> Watch<Tr> for Supervision<'_> {
    fn someone_died(&mut self) -> bool {
        self.crashed = crate::run::recovery::dead(self.supervisor);
        !self.crashed.is_empty()
    }

    fn wants_acks(&mut self) -> bool {
        if let Some(control) = self.control {
            self.requests.extend(control.take_requests());
        }
        !self.requests.is_empty()
    }

    fn look(&mut self, k: u64, memory: &Memory, session: &Session<Tr>) -> Result<(), RuntimeError> {
        if self.stop.load(Ordering::Relaxed) {
            return Err(RuntimeError::Stopped);
        }
        // a fault asked for now goes out at the tick the run is at
        for request in std::mem::take(&mut self.requests) {
            let answer = self
                .recovery
                .live(&request.fault, self.supervisor, self.launcher, memory);
            let _ = request.answer.send(answer);
        }
        let crashed = std::mem::take(&mut self.crashed);
        let deaths = self
            .recovery
            .deaths(k, crashed, self.supervisor, self.launcher, memory);
        self.recovery
            .service(deaths, self.supervisor, self.launcher, memory, session)
            .map_err(watch_error)
    }

    fn at_rest(&self) -> bool {
        self.recovery.at_rest()
    }

    fn due(&self, k: u64) -> bool {
        self.recovery.due(k)
    }

    fn sync_ticks(&self) -> BTreeSet<u64> {
        self.launcher.sync_ticks()
    }

    fn over(&mut self) -> Result<bool, RuntimeError> {
        Ok(self.recovery.idle()
            && self.supervisor.end_run()
            && self.supervisor.wait_all(Duration::ZERO))
    }
}
