//! The flags of the subcommands whose logic lives in a library crate: `iart serve` ([`serve`], over
//! `iart-server`) and `iart train` ([`train`], over `iart-train`).

pub mod serve;
pub mod train;
