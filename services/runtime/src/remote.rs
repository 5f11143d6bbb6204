//! What a participant of a run spread over hosts knows of the others: where everyone runs, the
//! host it is on, its Zenoh session, and the hosts the run has lost. The transport of such a
//! run is [`super::split`].

use formation_tasks::graph::Stream;
use formation_tasks::placement::Placement;
use std::sync::{Arc, Mutex};

/// What a participant of a run spread over hosts knows of the others.
#[derive(Clone)]
pub struct Remote {
    pub placement: Placement,
    /// The host this participant runs on.
    pub here: String,
    /// Its session with its host's router.
    pub session: zenoh::Session,
    /// Hosts the run has lost (their agent, the host or the link gone) and goes on without:
    /// nothing is sent there any more, and nobody there is waited for.
    pub lost: Arc<Mutex<std::collections::BTreeSet<String>>>,
}

impl Remote {
    /// What a participant on `here` of a run placed by `placement` knows of the others.
    pub fn new(placement: Placement, here: String, session: zenoh::Session) -> Self {
        Self {
            placement,
            here,
            session,
            lost: Arc::default(),
        }
    }

    /// Whether every consumer of `stream` on another host is on a lost one.
    pub fn only_lost_elsewhere(&self, stream: &Stream) -> bool {
        let lost = self.lost.lock().map(|l| l.clone()).unwrap_or_default();
        stream
            .consumers
            .iter()
            .map(|c| self.placement.host(c.role))
            .filter(|h| *h != self.here)
            .all(|h| lost.contains(h))
    }
}

impl std::fmt::Debug for Remote {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Remote")
            .field("placement", &self.placement)
            .field("here", &self.here)
            .finish()
    }
}
