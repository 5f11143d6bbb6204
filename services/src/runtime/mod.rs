//! What turns a participant into a process: the run's folder and iceoryx2 configuration
//! ([`run_dir`]), who takes part ([`roster`]), the wire ([`transport`]: [`iceoryx`], or the
//! benchmark's Unix-socket baseline [`uds`]), typed ports that can be waited on ([`ports`]),
//! and the start-up every participant process shares ([`session`]). The participants
//! themselves know none of this: each bin wires its participant's `step` to these ports.

pub mod clock_loop;
pub mod delays;
pub mod error;
pub mod graph;
pub mod graph_doc;
pub mod iceoryx;
pub mod identity;
pub mod placement;
pub mod ports;
pub mod report;
pub mod resources;
pub mod roster;
pub mod run_dir;
pub mod session;
pub mod split;
pub mod task_loop;
pub mod transport;
pub mod uds;
pub mod zenoh_link;

pub use error::{exit_code, RuntimeError};
pub use graph::Graph;
pub use iceoryx::Iceoryx;
pub use ports::{Input, Waiter};
pub use roster::{Role, Roster};
pub use run_dir::RunDir;
pub use session::{ParticipantArgs, Session};

/// Writes one line to stderr in a single write: the participants of a run share their
/// orchestrator's stderr, and a line written in pieces (as `eprintln!` does) can be cut by
/// another process's line. For errors; what is not one goes through [`say_note`].
pub fn say_line(args: std::fmt::Arguments<'_>) {
    use std::io::Write;
    let mut line = args.to_string();
    line.push('\n');
    let _ = std::io::stderr().lock().write_all(line.as_bytes());
}

/// Set once in a process whose run prints nothing but errors (`formation run --quiet`).
static QUIET: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// From now on this process prints nothing but errors.
pub fn be_quiet() {
    QUIET.store(true, std::sync::atomic::Ordering::Relaxed);
}

/// [`say_line`] for what is not an error (a long wait, a stalled tick, a warning), which a
/// quiet run leaves out.
pub fn say_note(args: std::fmt::Arguments<'_>) {
    if !QUIET.load(std::sync::atomic::Ordering::Relaxed) {
        say_line(args);
    }
}
