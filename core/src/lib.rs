//! `iart-core`: the pure logic shared by the assist server, the trainer and the haptic bridge. It has no
//! sockets, clocks, files or inference back-ends (the bridge must not pull in tract or ort), only values
//! in and values out. Units throughout: mm, s, N (gains in N/mm and N·s/mm).
//!
//! # Layout
//!
//! - [`auth`]: the shared secret's text form, its constant-time check and the backoff after wrong ones.
//! - [`curves`]: reference curves — a 3D polyline resampled to uniform arc length, its CSV form, and a
//!   library of named curves sized for the Touch workspace.
//! - [`features`]: the local state `[ex, ey, ez, e, rc, v, is_track]` — closest point on the curve,
//!   radius of curvature there, and the branch-keeping [`features::Tracker`].
//! - [`control`]: the error-reduction law `Kp (x_d - x) - Kd xdot` and the choice of its target `x_d`.
//! - [`sim`]: the simulated patient, therapists, override rule and the world that runs them together.
//! - [`stats`]: the nearest-rank percentile and the interpolated quantile, for every figure.
//! - [`V3`]: a point or vector, nalgebra's stack `Vector3<f64>`.
//! - [`kernels`], [`approx`] and [`fastmath`]: the LSTM's packed GEMM microkernels (AVX-512, AVX2+FMA,
//!   portable), its cell step (with FMA and reciprocal-estimate fast paths) and vectorisable
//!   `exp`/`sigmoid`/`tanh`, shared by the trainer and the native inference engine.

pub mod approx;
pub mod auth;
pub mod control;
pub mod curves;
pub mod fastmath;
pub mod features;
pub mod kernels;
pub mod sim;
pub mod stats;

pub use control::{er_force, target_point, ErParams, Phase, Target};
pub use curves::{Curve, CurveError, CurveInfo};
pub use features::{Closest, LocalState, Tracker, TrackerConfig};

/// A point or vector in the device frame (mm, mm/s or N, by use): nalgebra's `Vector3<f64>`, a `Copy`
/// value on the stack, so the servo computes with it without allocating. The wire protocol keeps plain
/// arrays; convert at the boundary (`V3::from(array)`, `.into()`).
pub type V3 = nalgebra::Vector3<f64>;
