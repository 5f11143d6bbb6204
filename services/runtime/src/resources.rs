//! What a distributed run needs of the host it runs on, worked out from the services the tick
//! graph makes (the same limits [`super::iceoryx`] creates them with): every publisher's
//! shared-memory segment, the address space and file descriptors of each process (a subscriber
//! maps the segment of every publisher it reads), and the processes. [`Host::refuse`] says
//! what a host lacks before anything starts: iceoryx2 does not survive every failed mapping
//! (it dereferences a failed allocation, or leaves a subscriber deaf with a warning), so a run
//! that would not fit must not begin.

use super::iceoryx::{service_buffer, ServiceLimits};
use formation_tasks::graph::{Graph, Stream};
use formation_tasks::Role;
use ipc_types::{Ack, Command, Header, Payload, RobotState, Scan, Tick, VirtualState};

/// Bytes of the header iceoryx2 puts before every sample.
const SAMPLE_HEADER: usize = 48;
/// Samples a publisher may hold on loan, and a subscriber borrowed (iceoryx2's defaults).
const MAX_LOANED: usize = 2;
const MAX_BORROWED: usize = 2;
/// Address space a process of the run takes before any segment: code, heap, thread stacks and
/// the allocator's arenas (measured: 20–25 MB for a participant, about 150 MB for the
/// orchestrator, whose threads each reserve an arena).
const PARTICIPANT_BASE: u64 = 32 << 20;
const ORCHESTRATOR_BASE: u64 = 192 << 20;
/// What a Zenoh session adds to a process of a run spread over hosts: its runtime's threads
/// (measured: 7 more in a participant, 8 in the orchestrator, on 2 cores) and the allocator's
/// arena and stack each of them reserves (measured: 462 MB more address space for a
/// participant, 529 MB for the orchestrator).
const ZENOH_BASE: u64 = 576 << 20;
const ZENOH_THREADS: u64 = 8;
/// Heap a subscriber takes per publisher it may read from, live or gone with samples unread
/// (iceoryx2 keeps a slot of about this size for each; measured from the mappings of a run
/// with 100 followers).
const CONNECTION_SLOT: u64 = 3584;
/// File descriptors a process holds: a base, and per service of the run (iceoryx2 keeps every
/// service's static configuration and port tags open in every process of the run), more for
/// the world and the recorder, which open most of them. Measured (`/proc/<pid>/fd` of a run of
/// 2 and of 30 followers: 21 and 217 services; the recorder held 199 and 1683, the world 198
/// and 1626, the others at most 142 and 786), with room to spare.
const BASE_FILES: u64 = 100;
const FILES_PER_SERVICE: u64 = 4;
const BUSY_BASE_FILES: u64 = 64;
const BUSY_FILES_PER_SERVICE: u64 = 8;
/// Threads the orchestrator runs beside its participants (the recorder's, the CSV writer, the
/// control socket, a restart's reader of the clock), with room to spare.
const ORCHESTRATOR_THREADS: u64 = 8;

const fn round8(n: usize) -> usize {
    n.div_ceil(8) * 8
}

/// Bytes of one sample of `payload` in a publisher's segment.
fn chunk_bytes(payload: Payload, snapshot_capacity: usize) -> usize {
    let (user_header, size) = match payload {
        Payload::Tick => (0, size_of::<Tick>()),
        Payload::RobotState => (0, size_of::<RobotState>()),
        Payload::VirtualState => (0, size_of::<VirtualState>()),
        Payload::Scan => (0, size_of::<Scan>()),
        Payload::Command => (0, size_of::<Command>()),
        Payload::Ack => (0, size_of::<Ack>()),
        Payload::Snapshot => (size_of::<Header>(), snapshot_capacity),
    };
    round8(SAMPLE_HEADER + user_header) + round8(size)
}

/// Bytes of the shared-memory segment of one publisher on `stream` (iceoryx2 makes room for
/// every subscriber the service allows to hold its whole buffer).
pub fn segment_bytes(
    stream: &Stream,
    limits: &ServiceLimits,
    passive: usize,
    snapshot_capacity: usize,
) -> u64 {
    let buffer = service_buffer(stream, limits, passive);
    let subscribers = limits.for_stream(stream).subscribers;
    let samples = subscribers * (buffer + MAX_BORROWED) + MAX_LOANED;
    (samples * chunk_bytes(stream.payload, snapshot_capacity)) as u64
}

/// What one process of a run needs.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessNeeds {
    pub role: Role,
    /// Address space (bytes): its base, its own segments and those of the publishers it reads.
    pub address_space: u64,
    pub files: u64,
}

/// What a run needs of one host.
#[derive(Debug, Clone, PartialEq)]
pub struct Needs {
    /// Every process that runs there (the orchestrator counted as the recorder).
    pub processes: Vec<ProcessNeeds>,
    /// Shared memory of every publisher there (bytes).
    pub shared_memory: u64,
    /// Whether its processes have Zenoh sessions (a run spread over hosts).
    pub zenoh: bool,
}

impl Needs {
    /// What the processes of `here` (roles for which `here(role)` holds) need, in a run of
    /// `graph` whose services allow a passive buffer of `passive` samples; with a Zenoh session
    /// each if `zenoh`.
    pub fn of(
        graph: &Graph,
        passive: usize,
        snapshot_capacity: usize,
        zenoh: bool,
        here: impl Fn(Role) -> bool,
    ) -> Self {
        let limits = ServiceLimits::of(graph);
        let segment = |s: &Stream| segment_bytes(s, &limits, passive, snapshot_capacity);
        let mut processes = Vec::new();
        let mut shared_memory = 0;
        for role in graph.roles().into_iter().filter(|r| here(*r)) {
            let mut address_space = match role {
                Role::Recorder => ORCHESTRATOR_BASE,
                _ => PARTICIPANT_BASE,
            } + if zenoh { ZENOH_BASE } else { 0 };
            let services = graph.streams.len() as u64 + graph.roles().len() as u64;
            let files = match role {
                Role::World | Role::Recorder => BUSY_BASE_FILES + BUSY_FILES_PER_SERVICE * services,
                _ => BASE_FILES + FILES_PER_SERVICE * services,
            };
            for s in &graph.streams {
                let publishes = s.publishers.contains(&role);
                let reads = s.consumer(role).is_some();
                if publishes {
                    address_space += segment(s);
                    shared_memory += segment(s);
                }
                if reads {
                    let others = s.publishers.iter().filter(|p| **p != role).count() as u64;
                    address_space += others * segment(s);
                    let slots = limits.for_stream(s).publishers + limits.expired_connections();
                    address_space += slots as u64 * CONNECTION_SLOT;
                }
            }
            processes.push(ProcessNeeds {
                role,
                address_space,
                files,
            });
        }
        Self {
            processes,
            shared_memory,
            zenoh,
        }
    }

    /// [`Needs::of`] a run of scenario `s` over `graph`: the passive buffer and the snapshot
    /// capacity its services are made with.
    pub fn of_scenario(
        graph: &Graph,
        s: &formation_tasks::scenario::Scenario,
        zenoh: bool,
        here: impl Fn(Role) -> bool,
    ) -> Self {
        let capacity =
            formation_tasks::limits::snapshot_capacity(s.followers.len(), s.obstacles.len());
        Self::of(
            graph,
            super::iceoryx::passive_buffer(s.dt),
            capacity,
            zenoh,
            here,
        )
    }

    /// The process that needs the most address space.
    pub fn largest(&self) -> Option<&ProcessNeeds> {
        self.processes.iter().max_by_key(|p| p.address_space)
    }
}

/// What a host offers a run: the limits its processes start with and its free shared memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Host {
    /// Soft limit of a process's address space (`ulimit -v`), bytes; `None`: unlimited.
    pub address_space: Option<u64>,
    /// Soft limit of a process's open files (`ulimit -n`).
    pub files: Option<u64>,
    /// Soft limit of this user's processes and threads (`ulimit -u`), and how many it has.
    pub processes: Option<(u64, u64)>,
    /// Free bytes in /dev/shm, where iceoryx2 keeps its segments.
    pub shared_memory_free: Option<u64>,
}

/// A number of bytes as a person reads it: `820 kB`, `37 MB`, `1.6 GB`.
pub fn bytes(n: u64) -> String {
    let n = n as f64;
    if n >= 1e9 {
        format!("{:.1} GB", n / 1e9)
    } else if n >= 1e6 {
        format!("{:.0} MB", n / 1e6)
    } else if n >= 1e3 {
        format!("{:.0} kB", n / 1e3)
    } else {
        format!("{n:.0} B")
    }
}

impl Host {
    /// This host as this process sees it, with this process's soft limit of open files raised
    /// to its hard limit first (as many programs do at start: the soft limit is often 1024, and
    /// a run of many followers holds more; the participants inherit it).
    pub fn here() -> Self {
        use nix::sys::resource::{getrlimit, setrlimit, Resource, RLIM_INFINITY};
        if let Ok((soft, hard)) = getrlimit(Resource::RLIMIT_NOFILE) {
            if soft < hard {
                let _ = setrlimit(Resource::RLIMIT_NOFILE, hard, hard);
            }
        }
        let soft = |r: Resource| {
            getrlimit(r)
                .ok()
                .map(|(soft, _)| soft)
                .filter(|s| *s != RLIM_INFINITY)
        };
        let shared_memory_free = nix::sys::statvfs::statvfs("/dev/shm")
            .ok()
            .map(|fs| fs.blocks_available().saturating_mul(fs.fragment_size()));
        Self {
            address_space: soft(Resource::RLIMIT_AS),
            files: soft(Resource::RLIMIT_NOFILE),
            processes: soft(Resource::RLIMIT_NPROC).map(|limit| (limit, threads_of_this_user())),
            shared_memory_free,
        }
    }

    /// What this host lacks for `needs` (a run with `followers` followers), if anything: the
    /// sentence names the limit, what the run needs of it and what to do.
    pub fn refuse(&self, needs: &Needs, followers: usize, name: &str) -> Option<String> {
        let fewer = "use fewer followers (--followers), or --mode inproc";
        if let (Some(limit), Some(p)) = (self.address_space, needs.largest()) {
            // a margin for what the model leaves out (the allocator's own growth)
            let want = p.address_space + p.address_space / 4;
            if want > limit {
                let why = match needs.zenoh {
                    true => {
                        "its Zenoh session's threads each reserve an arena, and it reads \
                             shared memory"
                    }
                    false => "it reads every participant's shared memory",
                };
                return Some(format!(
                    "{name}: a process may map at most {} (`ulimit -v`), but {} of a run with \
                     {followers} followers maps about {} ({why}): raise the limit (`ulimit -v \
                     unlimited`), or {fewer}",
                    bytes(limit),
                    p.role.name(),
                    bytes(want)
                ));
            }
        }
        if let (Some(limit), Some(p)) = (self.files, needs.processes.iter().max_by_key(|p| p.files))
        {
            if p.files > limit {
                return Some(format!(
                    "{name}: a process may open at most {limit} files (`ulimit -n`), but {} of \
                     a run with {followers} followers opens about {}: raise the limit \
                     (`ulimit -n {}`), or {fewer}",
                    p.role.name(),
                    p.files,
                    p.files.next_power_of_two()
                ));
            }
        }
        if let Some((limit, used)) = self.processes {
            let per_process = if needs.zenoh { 1 + ZENOH_THREADS } else { 1 };
            let want = needs.processes.len() as u64 * per_process + ORCHESTRATOR_THREADS;
            if used + want > limit {
                return Some(format!(
                    "{name}: this user may run {limit} processes and threads (`ulimit -u`) and \
                     runs {used}; the run needs {want} more (its processes and the \
                     orchestrator's threads): raise the limit, or {fewer}"
                ));
            }
        }
        if let Some(free) = self.shared_memory_free {
            if needs.shared_memory > free {
                return Some(format!(
                    "{name}: /dev/shm has {} free, and a run with {followers} followers keeps \
                     about {} there: free some (`formation clean` removes what dead runs \
                     left), or {fewer}",
                    bytes(free),
                    bytes(needs.shared_memory)
                ));
            }
        }
        None
    }
}

/// Threads this user runs now (what `ulimit -u` counts), from /proc.
fn threads_of_this_user() -> u64 {
    use std::os::unix::fs::MetadataExt;
    let me = nix::unistd::getuid().as_raw();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return 0;
    };
    entries
        .filter_map(|e| e.ok())
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .bytes()
                .all(|b| b.is_ascii_digit())
        })
        .filter(|e| e.metadata().is_ok_and(|m| m.uid() == me))
        .filter_map(|e| std::fs::read_dir(e.path().join("task")).ok())
        .map(|tasks| tasks.count() as u64)
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_tasks::Roster;

    fn needs(followers: usize) -> Needs {
        let graph = Graph::new(Roster::new(followers));
        Needs::of(
            &graph,
            super::super::iceoryx::passive_buffer(0.01),
            formation_tasks::limits::snapshot_capacity(followers, 8),
            false,
            |_| true,
        )
    }

    #[test]
    fn a_zenoh_session_is_counted_in_address_space_and_threads() {
        let graph = Graph::new(Roster::new(2));
        let follower = |zenoh| {
            Needs::of(
                &graph,
                super::super::iceoryx::passive_buffer(0.01),
                formation_tasks::limits::snapshot_capacity(2, 8),
                zenoh,
                |r| r == Role::Follower(2),
            )
        };
        // what a follower of a split run aborted under (`prlimit --as=300000000`)
        let host = Host {
            address_space: Some(300_000_000),
            files: None,
            processes: Some((20, 5)),
            shared_memory_free: None,
        };
        assert_eq!(host.refuse(&follower(false), 2, "host c"), None);
        let why = host.refuse(&follower(true), 2, "host c").expect("refused");
        assert!(
            why.contains("host c") && why.contains("RF2") && why.contains("Zenoh"),
            "{why}"
        );
        let roomy = Host {
            address_space: None,
            ..host
        };
        // 9 threads with a session against 1 without: 5 + 9 + 8 > 20
        let why = roomy.refuse(&follower(true), 2, "host c").expect("refused");
        assert!(why.contains("ulimit -u"), "{why}");
        assert_eq!(roomy.refuse(&follower(false), 2, "host c"), None);
    }

    #[test]
    fn the_recorder_needs_most_and_more_with_every_follower() {
        let two = needs(2);
        let many = needs(100);
        assert_eq!(two.largest().map(|p| p.role), Some(Role::Recorder));
        assert_eq!(many.largest().map(|p| p.role), Some(Role::Recorder));
        let (a, b) = (two.largest().unwrap(), many.largest().unwrap());
        assert!(b.address_space > 4 * a.address_space, "{a:?} {b:?}");
        assert_eq!(two.processes.len(), 2 * 2 + 4);
        assert!(many.shared_memory > two.shared_memory);
    }

    #[test]
    fn a_host_short_of_address_space_files_or_shared_memory_is_refused_naming_it() {
        let n = needs(100);
        let roomy = Host {
            address_space: None,
            files: Some(1 << 20),
            processes: Some((1 << 20, 10)),
            shared_memory_free: Some(1 << 40),
        };
        assert_eq!(roomy.refuse(&n, 100, "this host"), None);
        let cases = [
            (
                Host {
                    address_space: Some(600_000 << 10),
                    ..roomy.clone()
                },
                "ulimit -v",
            ),
            (
                Host {
                    files: Some(256),
                    ..roomy.clone()
                },
                "ulimit -n",
            ),
            (
                Host {
                    processes: Some((100, 90)),
                    ..roomy.clone()
                },
                "ulimit -u",
            ),
            (
                Host {
                    shared_memory_free: Some(1 << 20),
                    ..roomy.clone()
                },
                "/dev/shm",
            ),
        ];
        for (host, says) in cases {
            let why = host.refuse(&n, 100, "this host").expect("refused");
            assert!(why.contains(says) && why.contains("this host"), "{why}");
        }
    }

    #[test]
    fn bytes_are_given_in_units_that_fit() {
        assert_eq!(bytes(512), "512 B");
        assert_eq!(bytes(820_000), "820 kB");
        assert_eq!(bytes(37_000_000), "37 MB");
        assert_eq!(bytes(1_600_000_000), "1.6 GB");
    }
}
