//! The headless socket harness (`iart harness`): a real protocol-v1 client that stands in for the Unity
//! task. It replays recordings against a live assist server and scores the decisions, generates many
//! concurrent synthetic 30 Hz sessions to measure STATE→DECISION latency, and writes seeded random-weight
//! (untrained) models so the server has real inference work to do in tests and measurements.
//!
//! # Layout
//! - [`client`]: connect, HELLO/WELCOME, send/receive frames with the protocol crate's codec.
//! - [`mod@replay`]: `iart harness replay` — [`replay::replay`], [`replay::replay_file`].
//! - [`mod@load`]: `iart harness load` — [`load::load`], [`load::synthetic_state`].
//! - [`model_util`]: [`model_util::register_random_model`] (`iart harness make-model`).
//! - [`cli`]: flags and [`cli::run_harness`].

pub mod cli;
pub mod client;
pub mod load;
pub mod model_util;
pub mod replay;

pub use client::{Client, ClientError};
pub use load::{load, LoadOptions, LoadReport};
pub use replay::{replay, replay_file, ReplayOptions, ReplayReport, Speed};
