//! What a run leaves behind: per-robot metrics for `summary.json` and one `trajectory.csv` row
//! per robot per tick. The in-process runner and the distributed collector feed the same
//! [`Recorder`] the same messages, so both write the same bytes.
//!
//! [`frame`]: one tick's messages; [`finite`]: a diverged run is refused; [`accumulate`]: the
//! sums of each robot; [`summary`]: the figures of `summary.json`; [`recorder`]: the one that
//! takes each frame; [`csv`]: `trajectory.csv`, its numbers written by [`shortest`].

pub mod accumulate;
pub mod csv;
pub mod finite;
pub mod frame;
pub mod recorder;
pub mod shortest;
pub mod summary;

pub use accumulate::tracking_errors;
pub use csv::CSV_HEADER;
pub use finite::RecordError;
pub use frame::{Frame, FrameLayout};
pub use recorder::{trajectory_writer, FrameSink, Recorder};
pub use summary::*;
