//! Registers seeded random-weight models ([`iart_model::random_committee_weights`], not trained) as a
//! patient's versions, for `iart harness make-models` and the tests that need a registry to serve.

use std::path::Path;

use iart_model::{random_committee_weights, random_meta};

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
