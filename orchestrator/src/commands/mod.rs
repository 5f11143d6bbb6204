//! One module per `formation` command that is neither a page nor a measurement: `run`,
//! `fault`, `ps`, `clean`, `graph`, `layout`, `certs`, ….

pub mod certs;
pub mod clean;
pub mod diff;
pub mod fault;
pub mod graph;
pub mod layout;
pub mod ps;
pub mod replay;
pub mod run;
