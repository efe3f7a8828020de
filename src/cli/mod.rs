//! The flags of the subcommands whose logic lives elsewhere: `iart serve` ([`serve`], over
//! `iart-server`), `iart train` ([`train`], over `iart-train`) and `iart experiment` ([`experiment`],
//! over [`crate::experiments`]).

pub mod experiment;
pub mod serve;
pub mod train;
