//! Which host each participant of a run runs on. A run on one host has no placement; a run
//! spread over hosts gives every participant the same one, so each knows which of its streams
//! cross to another host (those go over Zenoh, the runtime's `split.rs`) and which stay on its own
//! (iceoryx2). The orchestrator's host is `home`: the clock and the recorder live there, and so
//! does every participant nobody placed.

use crate::error::PlacementError;
use crate::graph::Stream;
use crate::roster::Role;
use std::collections::BTreeMap;

/// The name the orchestrator's own host goes by when nobody names it.
pub const HOME: &str = "local";

/// Where every participant of a run runs.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Placement {
    /// The orchestrator's host.
    pub home: String,
    /// Participants placed on another host, by participant name.
    pub away: BTreeMap<String, String>,
}

/// Checks a host name: letters, digits, `-` and `_`, 1 to 32 of them (it is part of Zenoh key
/// expressions and of file names).
pub fn check_host_name(name: &str) -> Result<(), PlacementError> {
    let ok = !name.is_empty()
        && name.len() <= 32
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(PlacementError::HostName {
            name: name.to_string(),
        })
    }
}

impl Placement {
    /// Everyone on `home`.
    pub fn at_home(home: &str) -> Self {
        Self {
            home: home.to_string(),
            away: BTreeMap::new(),
        }
    }

    /// Every participant on a host of its own, named after it: every hop crosses Zenoh (the
    /// benchmark's `--transport zenoh` on one machine).
    pub fn apart(roles: &[Role]) -> Self {
        Self {
            home: Role::Recorder.name(),
            away: roles
                .iter()
                .filter(|r| **r != Role::Recorder)
                .map(|r| (r.name(), r.name()))
                .collect(),
        }
    }

    /// The host `role` runs on.
    pub fn host(&self, role: Role) -> &str {
        self.away
            .get(&role.name())
            .map(String::as_str)
            .unwrap_or(&self.home)
    }

    /// Every host of the run, home first.
    pub fn hosts(&self) -> Vec<&str> {
        let mut hosts = vec![self.home.as_str()];
        for h in self.away.values() {
            if !hosts.contains(&h.as_str()) {
                hosts.push(h);
            }
        }
        hosts
    }

    /// Whether some consumer of `stream` runs on another host than `here`.
    pub fn leaves(&self, stream: &Stream, here: &str) -> bool {
        stream.consumers.iter().any(|c| self.host(c.role) != here)
    }

    /// The other hosts that messages of `stream` may come from to `here`: its publishers', and
    /// home's (the orchestrator hands messages again after a restart and stands in for
    /// participants it goes on without).
    pub fn origins(&self, stream: &Stream, here: &str) -> Vec<String> {
        let mut from: Vec<String> = Vec::new();
        let publishers = stream.publishers.iter().map(|r| self.host(*r));
        for h in publishers.chain([self.home.as_str()]) {
            if h != here && !from.iter().any(|f| f == h) {
                from.push(h.to_string());
            }
        }
        from
    }

    /// As a command-line argument: `name=host,…` for the participants away from home.
    pub fn to_arg(&self) -> String {
        self.away
            .iter()
            .map(|(p, h)| format!("{p}={h}"))
            .collect::<Vec<_>>()
            .join(",")
    }

    /// From [`Placement::to_arg`]'s form.
    pub fn from_arg(home: &str, arg: &str) -> Result<Self, PlacementError> {
        check_host_name(home)?;
        let mut away = BTreeMap::new();
        for pair in arg.split(',').filter(|p| !p.is_empty()) {
            let (p, h) = pair.split_once('=').ok_or_else(|| PlacementError::Pair {
                pair: pair.to_string(),
            })?;
            check_host_name(h)?;
            if Role::parse(p).is_none() {
                return Err(PlacementError::Participant {
                    pair: pair.to_string(),
                    what: format!("{p} is not a participant (world, RL, RV1, RF1, …)"),
                });
            }
            away.insert(p.to_string(), h.to_string());
        }
        Ok(Self {
            home: home.to_string(),
            away,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Graph, Roster};

    #[test]
    fn only_streams_with_a_consumer_elsewhere_leave_a_host() {
        let graph = Graph::new(Roster::new(2));
        let p = Placement::from_arg("o", "RV2=b,RF2=b").unwrap();
        let state = |name: &str| {
            graph
                .streams
                .iter()
                .find(|s| s.short_name() == name)
                .unwrap()
        };
        // RF2's command goes to the world (home) and the recorder
        assert!(p.leaves(state("command/RF2"), "b"));
        // RV2's next state goes to RF2 (b) and the recorder (home)
        assert!(p.leaves(state("next/RV2"), "b"));
        // on home, RF2 hears from b (its virtual robot) and from home's replays
        assert_eq!(p.origins(state("next/RV2"), "b"), vec!["o".to_string()]);
        assert_eq!(p.origins(state("next/RV2"), "o"), vec!["b".to_string()]);
        assert_eq!(p.to_arg(), "RF2=b,RV2=b");
        assert_eq!(Placement::from_arg("o", &p.to_arg()).unwrap(), p);
        assert!(Placement::from_arg("o", "RF9x=b").is_err());
        assert!(Placement::from_arg("o", "RF1=b/c").is_err());
    }
}
