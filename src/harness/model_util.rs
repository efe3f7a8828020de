//! Seeded random-weight models for tests and load measurements: an iART ONNX file written through
//! [`crate::model::write_onnx`] from weights drawn uniformly in ±1/√H by a seeded PCG generator. These are
//! *not trained* models — the file's provenance says so — they only give the server real inference work of
//! the right shape and let tests compare the server's decisions with [`crate::model::reference_forward`].

use std::path::Path;

use crate::model::{write_onnx, LstmWeights, ModelMeta};
use anyhow::Context;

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
) -> anyhow::Result<(LstmWeights, ModelMeta)> {
    let weights = random_weights(hidden, seed);
    let meta = random_meta(hidden, window, seed);
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    write_onnx(path, &weights, &meta)
        .with_context(|| format!("cannot write model {}", path.display()))?;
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

/// Registers a random model (a committee of `members`, see [`random_committee_weights`]) as the next
/// version of `patient` in `models_dir` and makes it current.
pub fn register_random_model(
    models_dir: &Path,
    patient: &str,
    hidden: usize,
    members: usize,
    window: usize,
    seed: u64,
) -> anyhow::Result<crate::registry::Entry> {
    let reg = crate::registry::Registry::open(models_dir, patient)?;
    let weights = random_committee_weights(hidden, members, seed);
    let meta = random_meta(hidden, window, seed);
    let entry = reg.add(
        &weights,
        &meta,
        "random",
        None,
        serde_json::json!({ "seed": seed, "members": members, "trained": false }),
    )?;
    Ok(reg.promote(entry.version)?)
}
