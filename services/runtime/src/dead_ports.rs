//! Clearing what participants that died left in a run's iceoryx2 services, before their
//! successors start.
//!
//! iceoryx2 0.10's own cleanup (`Node::try_cleanup_dead_nodes`) opens every connection of a
//! dead port to close it. A process killed between creating a connection's shared memory and
//! sizing it leaves a segment of size zero, and an opener allowed to open it (root, as CI runs:
//! iceoryx2 makes it write-only until it is set up) retries the mapping for ever
//! (`posix_shared_memory::Builder::open_impl` has no deadline for a mapping of size zero). A kill
//! from outside while a restarted participant connects to its peers leaves such a segment. The
//! recorder's loop, which calls the cleanup, then hung in it until the clock and the world had
//! waited 30 s for the restarted one and given up (3 of 73 runs of bursts of kills). A segment
//! of size zero with a dead end stays unusable: its maker is gone, and an opener never sizes it.
//! So it is removed first, as iceoryx2 removes a connection whose set-up never finished.

use iceoryx2::node::{Node, NodeState, NodeView};
use iceoryx2::prelude::{ipc, CallbackProgression, Config, SemanticString};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::run_dir::SHM_DIR;

/// What a clearing removed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Cleared {
    /// Dead nodes whose ports left the services.
    pub nodes: usize,
    /// Connection segments of size zero that dead ports had left.
    pub unsized_connections: usize,
}

impl std::fmt::Display for Cleared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} dead participants, {} connection segments they left unsized",
            self.nodes, self.unsized_connections
        )
    }
}

/// Clears every dead node of `node`'s run (its configuration says where the run's files are):
/// first the connection segments of size zero at their ports, then, node by node, their ports.
/// The nodes are listed once, so that a process that dies meanwhile is cleared at the next
/// call, never by iceoryx2 without the look at its segments.
pub fn clear(node: &Node<ipc::Service>) -> Cleared {
    let layout = Layout::of(node.config());
    let mut dead = Vec::new();
    // a run whose nodes cannot be listed has none to clear here
    let _ = Node::<ipc::Service>::list(node.config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    let mut cleared = Cleared::default();
    let ports: HashSet<u128> = dead
        .iter()
        .flat_map(|view| ports_of(&layout.nodes.join(view.id().value().to_string()), &layout))
        .collect();
    for path in unsized_connections_of(Path::new(SHM_DIR), &layout, &ports) {
        // a segment gone meanwhile (its other end cleared it) is as good as removed
        if std::fs::remove_file(&path).is_ok() {
            cleared.unsized_connections += 1;
        }
    }
    for view in dead {
        // as `Node::try_cleanup_dead_nodes` does, node by node
        if view.blocking_remove_stale_resources(Duration::ZERO).is_ok() {
            cleared.nodes += 1;
        }
    }
    cleared
}

/// Where iceoryx2 keeps a run's nodes and connections, and how it names them.
struct Layout {
    /// The folder of every node's details (`<root>/nodes`).
    nodes: PathBuf,
    /// The run's prefix of every file name.
    prefix: String,
    port_tag_suffix: String,
    connection_suffix: String,
}

impl Layout {
    fn of(config: &Config) -> Self {
        let text = |bytes: &[u8]| String::from_utf8_lossy(bytes).into_owned();
        Self {
            nodes: PathBuf::from(text(config.global.node_dir().as_bytes())),
            prefix: text(config.global.prefix.as_bytes()),
            port_tag_suffix: text(config.global.node.port_tag_suffix.as_bytes()),
            connection_suffix: text(config.global.service.connection_suffix.as_bytes()),
        }
    }
}

/// The port ids tagged in one node's folder: iceoryx2 tags each port of a node with a file
/// `<prefix><port id><port tag suffix>` there.
fn ports_of(folder: &Path, layout: &Layout) -> Vec<u128> {
    let Ok(entries) = std::fs::read_dir(folder) else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            name.strip_prefix(&layout.prefix)?
                .strip_suffix(&layout.port_tag_suffix)?
                .parse()
                .ok()
        })
        .collect()
}

/// The run's connection segments in `shm` of size zero with an end among `dead`: iceoryx2
/// names a connection `<prefix><hash of its storage type>_<sender port>_<receiver port><suffix>`.
fn unsized_connections_of(shm: &Path, layout: &Layout, dead: &HashSet<u128>) -> Vec<PathBuf> {
    if dead.is_empty() {
        return Vec::new();
    }
    let Ok(entries) = std::fs::read_dir(shm) else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok())
        .filter(|e| {
            let name = e.file_name();
            let Some(ends) = name
                .to_str()
                .and_then(|n| n.strip_prefix(&layout.prefix))
                .and_then(|n| n.strip_suffix(&layout.connection_suffix))
                .and_then(connection_ends)
            else {
                return false;
            };
            (dead.contains(&ends.0) || dead.contains(&ends.1))
                && e.metadata().is_ok_and(|m| m.is_file() && m.len() == 0)
        })
        .map(|e| e.path())
        .collect()
}

/// The sender and receiver ports of a connection named `<hash>_<sender>_<receiver>`.
fn connection_ends(name: &str) -> Option<(u128, u128)> {
    let mut parts = name.rsplitn(3, '_');
    let receiver = parts.next()?.parse().ok()?;
    let sender = parts.next()?.parse().ok()?;
    parts.next()?;
    Some((sender, receiver))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout(nodes: PathBuf) -> Layout {
        Layout {
            nodes,
            prefix: "fabc_".into(),
            port_tag_suffix: ".port_tag".into(),
            connection_suffix: ".connection".into(),
        }
    }

    #[test]
    fn a_connection_name_gives_its_two_ends() {
        assert_eq!(connection_ends("b9fc73e5_17_42"), Some((17, 42)));
        assert_eq!(connection_ends("17_42"), None);
        assert_eq!(connection_ends("b9fc_x_42"), None);
    }

    /// Only this run's segments of size zero with a dead end go; a sized one, a live pair's,
    /// another run's and other kinds of files stay.
    #[test]
    fn only_unsized_connections_with_a_dead_end_are_chosen() {
        let dir = std::env::temp_dir().join(format!("dead-ports-{}", std::process::id()));
        let (shm, nodes) = (dir.join("shm"), dir.join("nodes"));
        let node = nodes.join("99");
        std::fs::create_dir_all(&shm).unwrap();
        std::fs::create_dir_all(&node).unwrap();
        let l = layout(nodes);
        for port in ["7", "8"] {
            std::fs::write(node.join(format!("fabc_{port}.port_tag")), "").unwrap();
        }
        std::fs::write(node.join("fabc_node.details"), "name = \"RF1\"").unwrap();
        let mut ports = ports_of(&node, &l);
        ports.sort_unstable();
        assert_eq!(ports, [7, 8]);
        let dead: HashSet<u128> = ports.into_iter().collect();
        let files = [
            ("fabc_h_7_1.connection", 0),  // dead sender
            ("fabc_h_1_8.connection", 0),  // dead receiver
            ("fabc_h_7_2.connection", 64), // sized: iceoryx2 clears it
            ("fabc_h_1_2.connection", 0),  // both ends alive
            ("fxyz_h_7_1.connection", 0),  // another run's
            ("fabc_h_7_3.data", 0),        // not a connection
        ];
        for (name, len) in files {
            std::fs::write(shm.join(name), vec![0u8; len]).unwrap();
        }
        let mut chosen: Vec<String> = unsized_connections_of(&shm, &l, &dead)
            .iter()
            .filter_map(|p| p.file_name()?.to_str().map(str::to_string))
            .collect();
        chosen.sort();
        assert_eq!(chosen, ["fabc_h_1_8.connection", "fabc_h_7_1.connection"]);
        assert!(unsized_connections_of(&shm, &l, &HashSet::new()).is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
