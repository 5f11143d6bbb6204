//! The other hosts of a run: what the orchestrator keeps of each ([`links`]), what it and an
//! agent say to each other ([`protocol`]), and `formation agent`, which lends a host
//! ([`agent`]), and what a link between them must show ([`access`]).

pub mod access;
pub mod agent;
pub mod links;
pub mod protocol;

pub use links::{EstablishmentWatch, Hosts, ESTABLISHMENT_TARGET};
