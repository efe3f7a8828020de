//! The model layer: iART's self-describing ONNX LSTM format (writer, metadata and weight reader), the
//! [`Policy`] trait that every inference engine implements (the engines themselves are in `iart-infer`),
//! and an independent plain-f64 [`reference_forward`] that every engine is tested against. No inference
//! engine is linked here, so the trainer and the data tools build without tract or ONNX Runtime.
//!
//! # Layout
//! - [`proto`]: hand-written prost messages for the subset of `onnx.proto` iART uses.
//! - `onnx` (re-exported here): [`write_onnx`], [`onnx_bytes`], [`read_meta`], [`read_weights`] and
//!   the validation every loader runs.
//! - `reference` (re-exported here): [`reference_forward`], the pure LSTM forward pass in f64.
//! - `synthetic` (re-exported here): seeded random weights, meta and windows for tests and benches.
//!
//! # The file format (`iart-lstm-v1`, also in `models/FORMAT.md`)
//! Graph: input `x` float `[batch, window, 7]` (`batch` symbolic) → `Min` with a `[7]` constant
//! (`rc_max` at index 4, `f32::MAX` elsewhere, so `rc = +inf` on a straight line is clamped) →
//! `Sub` mean → `Div` std → `Transpose` perm `[1, 0, 2]` → `LSTM` (layout 0, forward, default
//! sigmoid/tanh/tanh, gate order i, o, f, c; only `Y_h` is used) → `Squeeze` axis 0 → `Gemm` with
//! `W_out [H, 1]` and `b_out [1]` → `Sigmoid` → output `p_assist` float `[batch, 1]`. Opset 17,
//! IR version 8. Metadata (`metadata_props`, all required):
//!
//! | key | value |
//! | --- | --- |
//! | `iart.format` | `iart-lstm-v1` |
//! | `iart.window` | samples per window, integer ≥ 1 (the paper: 30) |
//! | `iart.rate_hz` | sample rate, float > 0 (30) |
//! | `iart.threshold` | assist when P > threshold, float in (0, 1) (0.5) |
//! | `iart.rc_max` | clamp for the radius of curvature, float > 0 |
//! | `iart.features` | `ex,ey,ez,e,rc,v,is_track`, must equal [`FEATURES`] |
//! | `iart.mean` | JSON array of 7 finite numbers |
//! | `iart.std` | JSON array of 7 finite numbers > 0 |
//! | `iart.hidden` | LSTM hidden size H, integer ≥ 1, must match the graph |
//! | `iart.provenance` | JSON object (data, epochs, git revision, …), free-form |
//!
//! A loader refuses a file that is missing a key, has a bad value, a feature list other than
//! [`FEATURES`], or a graph whose input is not `[B, window, 7]` or whose output is not `[B, 1]`;
//! each [`ModelError`] names the file and what is wrong.

use std::path::{Path, PathBuf};

mod onnx;
pub mod proto;
mod reference;
mod synthetic;

pub use self::onnx::{
    keys, onnx_bytes, parse, read_file, read_meta, read_weights, read_weights_bytes, write_onnx,
    FORMAT, OPSET,
};
pub use self::reference::reference_forward;
pub use self::synthetic::{
    random_committee_weights, random_meta, random_weights, synthetic_meta, synthetic_windows,
    write_random_model, SYNTHETIC_RC_MAX,
};

/// The order of the local-state features in every window row.
pub const FEATURES: [&str; 7] = ["ex", "ey", "ez", "e", "rc", "v", "is_track"];
/// Number of features per sample.
pub const N_FEATURES: usize = 7;
/// Index of the radius of curvature in a sample (the one feature the graph clamps).
pub const RC_INDEX: usize = 4;

/// Everything a model file says about how it must be fed and read, besides its weights.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelMeta {
    /// Samples per window (the LSTM sequence length); the paper uses 30 (one second).
    pub window: usize,
    /// Sample rate the model was trained at, so the server can refuse a mismatched stream.
    pub rate_hz: f32,
    /// Assistance is on when P(assist) > threshold.
    pub threshold: f32,
    /// The graph clamps `rc` to this before normalising (straight segments have `rc = +inf`).
    pub rc_max: f32,
    /// Feature order of a sample; must equal [`FEATURES`].
    pub features: Vec<String>,
    /// Per-feature mean subtracted inside the graph.
    pub mean: [f32; 7],
    /// Per-feature standard deviation divided by inside the graph (all > 0).
    pub std: [f32; 7],
    /// LSTM hidden size H.
    pub hidden: usize,
    /// Where the model came from (data set, epochs, DAgger round, …); free-form JSON.
    pub provenance: serde_json::Map<String, serde_json::Value>,
}

impl ModelMeta {
    /// A meta with the paper's window (30 at 30 Hz), threshold 0.5, unit normalisation and
    /// [`FEATURES`]; callers set the rest.
    pub fn paper_defaults(hidden: usize, rc_max: f32) -> Self {
        ModelMeta {
            window: 30,
            rate_hz: 30.0,
            threshold: 0.5,
            rc_max,
            features: FEATURES.iter().map(|s| s.to_string()).collect(),
            mean: [0.0; 7],
            std: [1.0; 7],
            hidden,
            provenance: serde_json::Map::new(),
        }
    }

    /// Floats in one window (`window × 7`).
    pub fn window_len(&self) -> usize {
        self.window * N_FEATURES
    }
}

/// Weights of the one-layer LSTM and its sigmoid read-out, in ONNX layout.
///
/// ONNX gate order (i, o, f, c), as in the ONNX LSTM spec. `input` = 7.
#[derive(Debug, Clone, PartialEq)]
pub struct LstmWeights {
    /// Hidden size H.
    pub hidden: usize,
    /// Input size I (always [`N_FEATURES`] for iART models).
    pub input: usize,
    /// `[4H, I]` row-major (ONNX W without the num_directions axis).
    pub w: Vec<f32>,
    /// `[4H, H]` row-major.
    pub r: Vec<f32>,
    /// `[8H]` = Wb ++ Rb.
    pub b: Vec<f32>,
    /// `[H]` read-out weights.
    pub w_out: Vec<f32>,
    /// Read-out bias.
    pub b_out: f32,
}

impl LstmWeights {
    /// All-zero weights of the right sizes for hidden size `hidden` and `input` features.
    pub fn zeros(hidden: usize, input: usize) -> Self {
        LstmWeights {
            hidden,
            input,
            w: vec![0.0; 4 * hidden * input],
            r: vec![0.0; 4 * hidden * hidden],
            b: vec![0.0; 8 * hidden],
            w_out: vec![0.0; hidden],
            b_out: 0.0,
        }
    }

    /// `Err(reason)` when a vector's length does not match `hidden` / `input`.
    pub fn check_sizes(&self) -> Result<(), String> {
        let (h, i) = (self.hidden, self.input);
        let want = [
            ("w", self.w.len(), 4 * h * i, "4H×I"),
            ("r", self.r.len(), 4 * h * h, "4H×H"),
            ("b", self.b.len(), 8 * h, "8H"),
            ("w_out", self.w_out.len(), h, "H"),
        ];
        if h == 0 {
            return Err("hidden size is 0".into());
        }
        for (name, got, expected, formula) in want {
            if got != expected {
                return Err(format!(
                    "weights.{name} has {got} values, expected {formula} = {expected} (H = {h}, I = {i})"
                ));
            }
        }
        Ok(())
    }
}

/// Inference over windows of raw features; shared by every session of the server.
pub trait Policy: Send + Sync {
    /// The model's metadata.
    fn meta(&self) -> &ModelMeta;
    /// `"<file stem>@<first 12 hex of sha256 of the file>"`.
    fn id(&self) -> &str;
    /// The engine that runs it.
    fn backend(&self) -> Backend;
    /// `windows`: n × window × 7 raw features, row-major `[n][t][f]` (rc may be +inf; the graph
    /// clamps it). Returns n probabilities. Any n ≥ 1 (chunked/padded internally to the backend's
    /// batch sizes); an empty slice gives an empty vector.
    fn predict(&self, windows: &[f32]) -> Result<Vec<f32>, ModelError>;
    /// A session's own stream of windows, scored one new sample at a time from the state the engine
    /// kept (the native engine's [`WindowStream`]), for engines that have one; `None` for the others.
    /// Its probabilities are [`Policy::predict`]'s on the same windows.
    fn stream(self: std::sync::Arc<Self>) -> Option<Box<dyn WindowStream>> {
        None
    }
}

/// A session's sliding windows over one model, fed one sample at a time (see [`Policy::stream`]).
pub trait WindowStream: Send {
    /// Feeds one raw sample (`[ex, ey, ez, e, rc, v, is_track]`); once a whole window is in, returns
    /// P(assist) for the last `window` samples.
    fn push(&mut self, sample: &[f32; N_FEATURES]) -> Option<f32>;
}

/// Which inference engine runs a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// The native engine (`iart_infer::NativePolicy`: the trainer's kernels on the file's weights), checked
    /// against tract at load; the server's default.
    Native,
    /// tract (pure Rust, always available; the reference the native engine is checked against).
    Tract,
    /// ONNX Runtime via `ort` (cargo feature `ort`; library from `ORT_DYLIB_PATH`).
    Ort,
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Backend::Native => "native",
            Backend::Tract => "tract",
            Backend::Ort => "ort",
        })
    }
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "native" => Ok(Backend::Native),
            "tract" => Ok(Backend::Tract),
            "ort" => Ok(Backend::Ort),
            other => Err(format!(
                "unknown backend {other:?} (expected \"native\", \"tract\" or \"ort\")"
            )),
        }
    }
}

/// Errors of the model layer; every message names the file and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read.
    #[error("cannot read model {}: {source}", path.display())]
    Read {
        /// The model file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file could not be written.
    #[error("cannot write model {}: {source}", path.display())]
    Write {
        /// The model file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The bytes are not a protobuf ModelProto.
    #[error("{} is not an ONNX model (protobuf decode failed: {source})", path.display())]
    Decode {
        /// The model file.
        path: PathBuf,
        /// The protobuf error.
        source: prost::DecodeError,
    },
    /// A required metadata key is absent.
    #[error("{}: metadata key `{key}` is missing (not an iART model, or written by an older tool)", path.display())]
    MissingMeta {
        /// The model file.
        path: PathBuf,
        /// The missing key.
        key: &'static str,
    },
    /// A metadata value does not parse or is out of range.
    #[error("{}: metadata `{key}` = {value:?} is invalid: {reason}", path.display())]
    BadMeta {
        /// The model file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// The value found.
        value: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The feature list differs from [`FEATURES`].
    #[error("{}: features are {found:?}, this build expects {:?}", path.display(), FEATURES.join(","))]
    Features {
        /// The model file.
        path: PathBuf,
        /// The list found in the file.
        found: String,
    },
    /// The graph is not the iART graph (shapes, missing tensors, mismatched sizes).
    #[error("{}: {reason}", path.display())]
    Graph {
        /// The model file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A weight tensor holds NaN or an infinity, so every output would be NaN.
    #[error(
        "{}: weight tensor `{tensor}` contains NaN or infinity; the model cannot decide (retrain it)",
        path.display()
    )]
    NonFinite {
        /// The model file.
        path: PathBuf,
        /// `w`, `r`, `b`, `w_out` or `b_out` (the iART names of the ONNX `W`, `R`, `B`, `W_out`, `b_out`).
        tensor: &'static str,
    },
    /// Weights or metadata handed to the writer are inconsistent.
    #[error("refusing to write model {}: {reason}", path.display())]
    Invalid {
        /// The model file (`<in-memory>` for [`onnx_bytes`]).
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The inference engine failed to load or run the model.
    #[error("{backend} failed on model {}: {message}", path.display())]
    Backend {
        /// The model file.
        path: PathBuf,
        /// Which engine.
        backend: Backend,
        /// The engine's message (with its cause chain).
        message: String,
    },
    /// `predict` got a slice that is not a whole number of windows.
    #[error("model {}: predict got {len} floats, not a multiple of window × 7 = {window_len}", path.display())]
    Input {
        /// The model file.
        path: PathBuf,
        /// Floats received.
        len: usize,
        /// Floats per window.
        window_len: usize,
    },
    /// ONNX Runtime could not be found or loaded.
    #[error("cannot use ONNX Runtime for model {}: {reason}", path.display())]
    OrtLibrary {
        /// The model file.
        path: PathBuf,
        /// `ORT_DYLIB_PATH` missing, or which library path failed and why.
        reason: String,
    },
    /// The native engine's probabilities for this model differ from tract's by more than
    /// `iart_infer::NATIVE_TOLERANCE`.
    #[error("the native engine disagrees with tract on model {}: largest |Δp| {max_abs_diff:e} over {windows} windows ({flips} decisions flipped)", path.display())]
    Disagrees {
        /// The model file.
        path: PathBuf,
        /// Largest |p_native − p_tract|.
        max_abs_diff: f32,
        /// Windows decided differently.
        flips: usize,
        /// Windows compared.
        windows: usize,
    },
    /// `Backend::Ort` was asked for but this build has no `ort` feature.
    #[error("cannot load {} with ONNX Runtime: this build of iart has no `ort` feature (rebuild with --features ort)", path.display())]
    OrtNotCompiled {
        /// The model file.
        path: PathBuf,
    },
}

/// `"<file stem>@<first 12 hex of sha256(bytes)>"`.
pub fn policy_id(path: &Path, bytes: &[u8]) -> String {
    use sha2::Digest;
    let digest = sha2::Sha256::digest(bytes);
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    format!("{stem}@{}", &hex::encode(digest)[..12])
}

/// Number of windows in `windows`, or [`ModelError::Input`].
pub fn window_count(path: &Path, meta: &ModelMeta, windows: &[f32]) -> Result<usize, ModelError> {
    let window_len = meta.window_len();
    if !windows.len().is_multiple_of(window_len) {
        return Err(ModelError::Input {
            path: path.to_path_buf(),
            len: windows.len(),
            window_len,
        });
    }
    Ok(windows.len() / window_len)
}

#[cfg(test)]
mod tests;
