//! The pages `formation` writes from runs and measurements: `docs/results.md` ([`results`]),
//! a run's figures and `report.md` ([`report`], drawn by [`plot`], beside the paper's values
//! of [`paper`]), and `docs/benchmarks.md` ([`benchmarks`], with the goals of
//! [`bench_goals`]). Apart from the run machinery: a
//! page reads what runs left.

pub mod bench_goals;
pub mod bench_table;
pub mod benchmarks;
pub mod paper;
pub mod plot;
pub mod report;
pub mod results;
