//! iART's data layer: the session recording (CSV and JSON sidecar, the one dataset format every tool reads
//! and writes), the labelled training windows cut from recordings and the normalisation fitted on them, the
//! on-disk layout of `data/` and `models/` (patient ids, `current`, the default model, the atomic write),
//! and UTC timestamps. It knows the model format's metadata but links no inference engine.

pub mod dataset;
pub mod layout;
pub mod recording;
pub mod time;
