//! The participants of a run as pure tasks, and everything that is pure about a run: the
//! scenario that builds them ([`scenario`]), the tick graph that says who feeds whom
//! ([`graph`]), what the recorder measures and writes ([`record`]), the in-process runner that
//! steps them all ([`inproc`]) and a harness that steps one ([`harness`]). The paper's maths is
//! below, in `formation_maths`; the runtime that turns a task into a process is above, in
//! `formation_runtime`.
//!
//! Every participant is `step(&mut self, k, inputs, outputs)` with no IPC and no clock inside
//! ([`participants::Task`]); its resumable state is one serde type ([`state`]). The in-process
//! runner and the processes call the same steps in the same order, so a distributed run is
//! bit-identical to an in-process run of the same scenario.

pub mod error;
pub mod graph;
pub mod graph_doc;
pub mod harness;
pub mod inproc;
pub mod limits;
pub mod participants;
pub mod placement;
pub mod record;
pub mod roster;
pub mod scenario;
pub mod state;

pub use error::TaskError;
pub use graph::Graph;
pub use roster::{Role, Roster};
