//! What turns a task (`formation_tasks`) into a process: the run's folder and iceoryx2
//! configuration ([`run_dir`]), the wire ([`transport`]: [`iceoryx`], [`split`] over Zenoh
//! between hosts, or the benchmark's Unix-socket baseline [`uds`]), typed ports that can be
//! waited on ([`ports`]), the start-up every participant process shares ([`session`]), and the
//! three loops a run is made of: every participant's ([`task_loop`]), the clock's
//! ([`clock_loop`]) and the recorder's. The tasks know none of this: each program wires its
//! task's `step` to these ports.

pub mod clock_loop;
pub mod crossing;
pub mod dead_ports;
pub mod delays;
pub mod error;
pub mod iceoryx;
pub mod identity;
pub mod lifeline;
pub mod memory;
pub mod ports;
pub mod record_loop;
pub mod remote;
pub mod report;
pub mod resources;
pub mod run_dir;
pub mod session;
pub mod split;
pub mod task_loop;
pub mod transport;
pub mod uds;
pub mod zenoh_link;

pub use error::{exit_code, RuntimeError};
pub use iceoryx::Iceoryx;
pub use ports::{Input, Waiter};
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
