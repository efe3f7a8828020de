//! The reference forward pass: the `iart-lstm-v1` graph (clamp, normalise, ONNX LSTM with gate
//! order i, o, f, c, sigmoid read-out) written as plain f64 loops with no shared code with either
//! backend, so that tract and ONNX Runtime can be checked against it.

use super::{LstmWeights, ModelMeta, N_FEATURES, RC_INDEX};

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// P(assist) for one window of raw features (`meta.window × 7`, row-major `[t][f]`).
///
/// # Panics
/// If `window.len() != meta.window * 7`, `weights.input != 7`, or a weight vector has the wrong
/// length (see [`LstmWeights::check_sizes`]).
pub fn reference_forward(weights: &LstmWeights, meta: &ModelMeta, window: &[f32]) -> f32 {
    if let Err(reason) = weights.check_sizes() {
        panic!("reference_forward: {reason}");
    }
    assert_eq!(
        weights.input, N_FEATURES,
        "reference_forward: weights.input must be {N_FEATURES}"
    );
    assert_eq!(
        window.len(),
        meta.window * N_FEATURES,
        "reference_forward: window has {} floats, expected window × 7 = {}",
        window.len(),
        meta.window * N_FEATURES
    );
    let (h, n_in) = (weights.hidden, weights.input);
    let mut hidden = vec![0.0f64; h];
    let mut cell = vec![0.0f64; h];
    let mut gates = vec![0.0f64; 4 * h];
    for sample in window.chunks_exact(N_FEATURES) {
        let mut x = [0.0f64; N_FEATURES];
        for (f, slot) in x.iter_mut().enumerate() {
            let clamp = if f == RC_INDEX {
                meta.rc_max as f64
            } else {
                f32::MAX as f64
            };
            let raw = (sample[f] as f64).min(clamp);
            *slot = (raw - meta.mean[f] as f64) / meta.std[f] as f64;
        }
        for (g, gate) in gates.iter_mut().enumerate() {
            let mut acc = weights.b[g] as f64 + weights.b[4 * h + g] as f64;
            for (k, xk) in x.iter().enumerate() {
                acc += weights.w[g * n_in + k] as f64 * xk;
            }
            for (k, hk) in hidden.iter().enumerate() {
                acc += weights.r[g * h + k] as f64 * hk;
            }
            *gate = acc;
        }
        for j in 0..h {
            let i_t = sigmoid(gates[j]);
            let o_t = sigmoid(gates[h + j]);
            let f_t = sigmoid(gates[2 * h + j]);
            let c_tilde = gates[3 * h + j].tanh();
            cell[j] = f_t * cell[j] + i_t * c_tilde;
            hidden[j] = o_t * cell[j].tanh();
        }
    }
    let logit = weights.b_out as f64
        + weights
            .w_out
            .iter()
            .zip(&hidden)
            .map(|(w, h)| *w as f64 * h)
            .sum::<f64>();
    sigmoid(logit) as f32
}
