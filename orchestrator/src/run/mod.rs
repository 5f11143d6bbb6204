//! The machinery of a distributed run: starting the participants ([`launcher`]) and watching
//! them ([`supervisor`]), the run's folder ([`folder`]), its supervision between the recorder's
//! looks ([`supervision`]): faults injected ([`faults`], [`inject`], [`control`] for those asked
//! for now), deaths restarted or stood in for ([`recovery`], [`restart`]); participants left to
//! external programs ([`external`]); each process on its CPU ([`pinning`]); the MCAP recording
//! ([`recording`]). [`distributed`] puts it together.

pub mod control;
pub mod distributed;
pub mod external;
pub mod faults;
pub mod folder;
pub mod fork;
pub mod inject;
pub mod launcher;
pub mod pinning;
pub mod recording;
pub mod recovery;
pub mod restart;
pub mod supervision;
pub mod supervisor;
