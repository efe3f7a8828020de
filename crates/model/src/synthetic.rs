//! Deterministic synthetic models and windows (seeded PCG) for tests, benchmarks, load measurements and
//! smoke runs of the server: random LSTM weights of any hidden size (dense, or shaped like a committee), a
//! matching [`ModelMeta`] marked untrained, windows of plausible local states (mm errors, curvature radii
//! including `+inf` for straight segments), and [`write_random_model`] (`iart harness make-model`). These
//! are *not trained* models; they give the server real inference work of the right shape.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use std::path::Path;

use super::{write_onnx, LstmWeights, ModelError, ModelMeta, N_FEATURES};

/// Radius-of-curvature clamp used by [`synthetic_meta`] (mm).
pub const SYNTHETIC_RC_MAX: f32 = 200.0;

impl LstmWeights {
    /// Weights drawn uniformly from `[-scale, scale]` for hidden size `hidden` and 7 inputs.
    /// The same `(hidden, scale, seed)` always gives the same weights.
    pub fn random(hidden: usize, scale: f32, seed: u64) -> Self {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut draw =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-scale..=scale)).collect() };
        let mut w = LstmWeights::zeros(hidden, N_FEATURES);
        w.w = draw(w.w.len());
        w.r = draw(w.r.len());
        w.b = draw(w.b.len());
        w.w_out = draw(w.w_out.len());
        w.b_out = draw(1)[0];
        w
    }
}

/// A valid meta (window 30 at 30 Hz, threshold 0.5) with normalisation that suits
/// [`synthetic_windows`], and provenance `{"source": "synthetic", "seed": seed}`.
pub fn synthetic_meta(hidden: usize, seed: u64) -> ModelMeta {
    let mut meta = ModelMeta::paper_defaults(hidden, SYNTHETIC_RC_MAX);
    meta.mean = [0.0, 0.0, 0.0, 6.0, 80.0, 40.0, 0.8];
    meta.std = [4.0, 4.0, 4.0, 4.0, 60.0, 25.0, 0.4];
    meta.provenance.insert("source".into(), "synthetic".into());
    meta.provenance.insert("seed".into(), seed.into());
    meta
}

/// `n` windows of `window` samples, row-major `[n][t][f]`. Roughly one sample in six has
/// `rc = +inf` (a straight segment), so the graph's clamp is exercised.
pub fn synthetic_windows(n: usize, window: usize, seed: u64) -> Vec<f32> {
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let mut out = Vec::with_capacity(n * window * N_FEATURES);
    for _ in 0..n * window {
        let ex: f32 = rng.random_range(-8.0..8.0);
        let ey: f32 = rng.random_range(-8.0..8.0);
        let ez: f32 = rng.random_range(-8.0..8.0);
        let e = (ex * ex + ey * ey + ez * ez).sqrt();
        let rc = if rng.random_range(0..6) == 0 {
            f32::INFINITY
        } else {
            rng.random_range(5.0..400.0)
        };
        let v: f32 = rng.random_range(0.0..120.0);
        let is_track = if rng.random_range(0..5) == 0 {
            0.0
        } else {
            1.0
        };
        out.extend_from_slice(&[ex, ey, ez, e, rc, v, is_track]);
    }
    out
}

/// Weights of hidden size `hidden` drawn uniformly in ±1/√H with `seed` ([`LstmWeights::random`]).
pub fn random_weights(hidden: usize, seed: u64) -> LstmWeights {
    LstmWeights::random(hidden, 1.0 / (hidden.max(1) as f32).sqrt(), seed)
}

/// The metadata used for random models: the paper's defaults with `window`, rc_max 500 mm and a rough
/// normalisation for mm-scale errors and speeds, marked untrained in the provenance.
pub fn random_meta(hidden: usize, window: usize, seed: u64) -> ModelMeta {
    let mut meta = ModelMeta::paper_defaults(hidden, 500.0);
    meta.window = window;
    meta.mean = [0.0, 0.0, 0.0, 2.0, 100.0, 30.0, 0.5];
    meta.std = [2.0, 2.0, 2.0, 2.0, 100.0, 15.0, 0.5];
    meta.provenance.insert("trained".into(), false.into());
    meta.provenance.insert("seed".into(), seed.into());
    meta.provenance.insert(
        "note".into(),
        "seeded random weights (iart harness make-model): for tests and load measurement, not a trained model"
            .into(),
    );
    meta
}

/// Writes a random model to `path` and returns its weights and metadata.
pub fn write_random_model(
    path: &Path,
    hidden: usize,
    window: usize,
    seed: u64,
) -> Result<(LstmWeights, ModelMeta), ModelError> {
    let weights = random_weights(hidden, seed);
    let meta = random_meta(hidden, window, seed);
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| ModelError::Write {
            path: path.to_path_buf(),
            source,
        })?;
    }
    write_onnx(path, &weights, &meta)?;
    Ok((weights, meta))
}

/// Random weights shaped like a committee of `members` equal LSTMs folded into one (what `iart train`
/// writes): the recurrent matrix is zero outside the members' diagonal blocks. `members = 1` is dense.
pub fn random_committee_weights(hidden: usize, members: usize, seed: u64) -> LstmWeights {
    let mut w = random_weights(hidden, seed);
    let size = hidden.div_ceil(members.max(1));
    for row in 0..4 * hidden {
        for k in 0..hidden {
            if (row % hidden) / size != k / size {
                w.r[row * hidden + k] = 0.0;
            }
        }
    }
    w
}
