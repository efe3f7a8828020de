//! iART: learning *when* a therapist would assist a stroke patient during 3D trajectory tracking, after
//! Pareek & Kesavadas (IEEE RA-L 2020), and then giving that assistance.
//!
//! This crate is the top of the dependency graph: the command line and what only it needs. The layers below
//! are their own crates (see the README's crate graph): `iart-server` (the tokio assist server),
//! `iart-train` (the LSTM trainer), `iart-infer` (the inference engines), `iart-data` (recordings, training
//! windows, the `data/` and `models/` layout), `iart-model` (the ONNX model format), and `iart-core` /
//! `iart-protocol` beneath them all.
//!
//! # Layout
//! - `cli`: `iart serve` and `iart train`, the flags of the subcommands whose logic is a library crate's.
//! - `harness`: the headless socket client that stands in for the Unity task.
//! - `eval`: offline evaluation, baselines and experiments.
//! - `plot`: the loss-curve PNG and the font every figure uses.
//! - `sim_cli`: curves and simulated demonstrations written as recordings (`iart curves`, `iart simulate`).
//! - `demo`: `iart demo`, the closed loop on one machine: assist server, haptic bridge on the simulated
//!   device, and the harness playing the Unity task, with a summary and a path plot.
//! - `registry`: versioned per-patient models, `current`, `iart models`.
//! - `dagger`: DAgger retraining with β-weighted overrides (`iart retrain`).
//! - `report`: realtime evaluation of assist sessions (`iart report`) and the t-tests.
//! - `experiments`: the DAgger, assist-on-stop and realtime experiments (`iart experiment dagger|special|realtime`).
//!
//! Pure logic shared with the haptic bridge (curves, local-state features, the ER law, the simulated patient
//! and therapists) lives in the `iart-core` crate, and the wire format in `iart-protocol`.

pub mod cli;
pub mod dagger;
pub mod demo;
pub mod eval;
pub mod experiments;
pub mod harness;
pub mod plot;
pub mod registry;
pub mod report;
pub mod sim_cli;
