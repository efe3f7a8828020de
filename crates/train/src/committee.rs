//! What makes one short demonstration generalise to a new curve: the features the LSTM may read
//! ([`Inputs`]: by default the error's magnitude, the speed and the phase, not the curve-specific
//! direction of the error vector or the radius of curvature), the demonstration's trials
//! ([`trial_ids`], [`trial_folds`]) for cross-validation and early stopping on whole held-out trials,
//! and the folding of a committee of LSTMs into one block-diagonal LSTM ([`fold`]) whose logit is the
//! members' mean, so the ensemble ships as one ordinary `iart-lstm-v1` graph. All pure.

use serde::{Deserialize, Serialize};

use iart_model::{LstmWeights, FEATURES, N_FEATURES};

/// Index of `is_track` in a sample.
const IS_TRACK: usize = iart_core::features::IS_TRACK;

/// Which of the seven wire features the LSTM reads. An unused feature gets an all-zero column of the
/// input weights `W`, so the exported graph (which still takes all seven) ignores it exactly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Inputs(pub [bool; N_FEATURES]);

impl Inputs {
    /// All seven features (the paper).
    pub const ALL: Inputs = Inputs([true; N_FEATURES]);
    /// `e`, `v`, `is_track`: what a therapist watching the screen judges, independent of the curve's
    /// shape and of the direction of the deviation.
    pub const MAGNITUDES: Inputs = Inputs([false, false, false, true, false, true, true]);

    /// Parses a comma-separated list of feature names (`e,v,is_track`), or `all`.
    pub fn parse(s: &str) -> Result<Inputs, String> {
        if s.trim() == "all" {
            return Ok(Inputs::ALL);
        }
        let mut used = [false; N_FEATURES];
        for name in s.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            let k = FEATURES.iter().position(|f| *f == name).ok_or_else(|| {
                format!(
                    "unknown feature `{name}`; the features are {} (or `all`)",
                    FEATURES.join(",")
                )
            })?;
            if used[k] {
                return Err(format!("feature `{name}` is listed twice"));
            }
            used[k] = true;
        }
        if !used.iter().any(|&u| u) {
            return Err("no feature listed".into());
        }
        Ok(Inputs(used))
    }

    /// The names of the used features, comma-separated, in wire order.
    pub fn names(&self) -> String {
        FEATURES
            .iter()
            .zip(self.0)
            .filter(|(_, u)| *u)
            .map(|(f, _)| *f)
            .collect::<Vec<_>>()
            .join(",")
    }

    /// The inputs a model's weights read: every feature whose `W` column is not all zero.
    pub fn of_weights(w: &LstmWeights) -> Inputs {
        let mut used = [false; N_FEATURES];
        for row in w.w.chunks_exact(w.input.max(1)) {
            for (u, v) in used.iter_mut().zip(row) {
                *u |= *v != 0.0;
            }
        }
        Inputs(used)
    }

    /// Sets the unused features of normalised samples (`… × 7`) to 0, so they carry no signal in
    /// training (their `W` columns then get no gradient).
    pub fn blank(&self, x: &mut [f32]) {
        for s in x.chunks_exact_mut(N_FEATURES) {
            for (v, u) in s.iter_mut().zip(self.0) {
                if !u {
                    *v = 0.0;
                }
            }
        }
    }

    /// Zeroes the `W` columns of the unused features.
    pub fn mask_weights(&self, w: &mut LstmWeights) {
        let i = w.input;
        for row in w.w.chunks_exact_mut(i) {
            for (v, u) in row.iter_mut().zip(self.0) {
                if !u {
                    *v = 0.0;
                }
            }
        }
    }
}

/// The trial each window belongs to: a trial is one tracking pass and the return after it, so a new
/// trial begins at a window whose last sample tracks after one whose last sample did not, and at the
/// first window of every recording (`recording_windows`: how many windows each recording gave, in
/// order; what is left over counts as one more recording). Windows are `n × window × 7` raw samples in
/// data order.
pub fn trial_ids(windows: &[f32], window: usize, recording_windows: &[usize]) -> Vec<usize> {
    let wl = window * N_FEATURES;
    let mut starts = std::collections::HashSet::new();
    let mut at = 0usize;
    for &n in recording_windows {
        starts.insert(at);
        at += n;
    }
    starts.insert(at);
    let mut ids = Vec::with_capacity(windows.len() / wl.max(1));
    let (mut id, mut was_tracking) = (0usize, None::<bool>);
    for (k, w) in windows.chunks_exact(wl).enumerate() {
        let tracking = iart_core::features::is_tracking(w[wl - N_FEATURES + IS_TRACK] as f64);
        let new_recording = k > 0 && starts.contains(&k);
        if (was_tracking == Some(false) && tracking) || new_recording {
            id += 1;
        }
        was_tracking = Some(tracking);
        ids.push(id);
    }
    ids
}

/// Assigns trials to `k` folds round-robin (trial `j` to fold `j mod k`), so each fold holds trials
/// from the whole demonstration; returns each window's fold. `k` is clamped to the number of trials.
pub fn trial_folds(trials: &[usize], k: usize) -> (Vec<usize>, usize) {
    let n_trials = trials.iter().max().map_or(0, |m| m + 1);
    let k = k.min(n_trials).max(1);
    (trials.iter().map(|t| t % k).collect(), k)
}

/// One LSTM whose logit is the mean of the members' logits: hidden size `Σ H_k`, `W`, `Wb`, `Rb` stacked
/// gate by gate, `R` block-diagonal, read-out weights divided by the number of members and the read-out
/// bias their mean. `Err` when the members disagree on the input size or one is malformed.
pub fn fold(members: &[LstmWeights]) -> Result<LstmWeights, String> {
    let first = members.first().ok_or("no members to fold")?;
    let input = first.input;
    for m in members {
        m.check_sizes()?;
        if m.input != input {
            return Err(format!("members take {} and {} inputs", input, m.input));
        }
    }
    let k = members.len() as f32;
    let hidden: usize = members.iter().map(|m| m.hidden).sum();
    let mut out = LstmWeights::zeros(hidden, input);
    let mut off = 0usize; // first unit of the current member in the folded hidden state
    for m in members {
        let h = m.hidden;
        for g in 0..4 {
            for u in 0..h {
                let src = g * h + u;
                let dst = g * hidden + off + u;
                out.w[dst * input..(dst + 1) * input]
                    .copy_from_slice(&m.w[src * input..(src + 1) * input]);
                out.r[dst * hidden + off..dst * hidden + off + h]
                    .copy_from_slice(&m.r[src * h..(src + 1) * h]);
                out.b[dst] = m.b[src];
                out.b[4 * hidden + dst] = m.b[4 * h + src];
            }
        }
        for u in 0..h {
            out.w_out[off + u] = m.w_out[u] / k;
        }
        out.b_out += m.b_out / k;
        off += h;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use iart_model::{reference_forward, synthetic_meta, synthetic_windows};

    fn logit(p: f32) -> f64 {
        let p = p as f64;
        (p / (1.0 - p)).ln()
    }

    #[test]
    fn a_folded_committee_outputs_the_sigmoid_of_its_members_mean_logit() {
        let members: Vec<LstmWeights> = (0..3)
            .map(|s| LstmWeights::random(4 + s as usize, 0.6, 10 + s))
            .collect();
        let folded = fold(&members).unwrap();
        assert_eq!(folded.hidden, 4 + 5 + 6);
        let mut meta = synthetic_meta(folded.hidden, 1);
        let windows = synthetic_windows(20, meta.window, 3);
        let wl = meta.window * N_FEATURES;
        for w in windows.chunks_exact(wl) {
            let mean_logit = members
                .iter()
                .map(|m| {
                    meta.hidden = m.hidden;
                    logit(reference_forward(m, &meta, w))
                })
                .sum::<f64>()
                / 3.0;
            meta.hidden = folded.hidden;
            let p = reference_forward(&folded, &meta, w) as f64;
            let want = 1.0 / (1.0 + (-mean_logit).exp());
            assert!((p - want).abs() < 1e-5, "{p} vs {want}");
        }
    }

    #[test]
    fn folding_refuses_members_of_different_input_sizes() {
        let a = LstmWeights::random(3, 0.5, 1);
        let mut b = LstmWeights::zeros(3, 5);
        b.w_out[0] = 1.0;
        assert!(fold(&[a, b]).unwrap_err().contains("inputs"));
        assert!(fold(&[]).is_err());
    }

    #[test]
    fn masked_inputs_do_not_change_the_output_whatever_their_value() {
        let mut w = LstmWeights::random(5, 0.8, 4);
        Inputs::MAGNITUDES.mask_weights(&mut w);
        assert_eq!(Inputs::of_weights(&w), Inputs::MAGNITUDES);
        let meta = synthetic_meta(5, 2);
        let a = synthetic_windows(4, meta.window, 7);
        let mut b = a.clone();
        for s in b.chunks_exact_mut(N_FEATURES) {
            s[0] += 50.0;
            s[1] -= 30.0;
            s[2] *= -3.0;
            s[4] = f32::INFINITY; // a straight run
        }
        let wl = meta.window * N_FEATURES;
        for (x, y) in a.chunks_exact(wl).zip(b.chunks_exact(wl)) {
            assert_eq!(
                reference_forward(&w, &meta, x),
                reference_forward(&w, &meta, y)
            );
        }
        let mut x = a.clone();
        Inputs::MAGNITUDES.blank(&mut x);
        assert!(x
            .chunks_exact(N_FEATURES)
            .all(|s| s[0] == 0.0 && s[4] == 0.0));
    }

    #[test]
    fn inputs_parse_by_name_and_refuse_unknown_or_repeated_features() {
        assert_eq!(Inputs::parse("e,v,is_track").unwrap(), Inputs::MAGNITUDES);
        assert_eq!(Inputs::parse("all").unwrap(), Inputs::ALL);
        assert_eq!(Inputs::MAGNITUDES.names(), "e,v,is_track");
        assert!(Inputs::parse("e,speed").unwrap_err().contains("`speed`"));
        assert!(Inputs::parse("e,e").unwrap_err().contains("twice"));
        assert!(Inputs::parse("").is_err());
    }

    #[test]
    fn a_new_trial_starts_where_tracking_resumes_after_a_return() {
        // is_track of each window's last sample: 1 1 0 0 1 1 0 1
        let pattern = [1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0];
        let window = 2;
        let mut windows = Vec::new();
        for &tr in &pattern {
            for _ in 0..window {
                let mut s = [0.0f32; N_FEATURES];
                s[IS_TRACK] = tr;
                windows.extend_from_slice(&s);
            }
        }
        let ids = trial_ids(&windows, window, &[8]);
        assert_eq!(ids, vec![0, 0, 0, 0, 1, 1, 1, 2]);
        // A second recording that starts while tracking starts a trial of its own.
        assert_eq!(
            trial_ids(&windows, window, &[2, 6]),
            vec![0, 0, 1, 1, 2, 2, 2, 3]
        );
        let (folds, k) = trial_folds(&ids, 2);
        assert_eq!(k, 2);
        assert_eq!(folds, vec![0, 0, 0, 0, 1, 1, 1, 0]);
        assert_eq!(trial_folds(&ids, 10).1, 3, "no more folds than trials");
    }
}
