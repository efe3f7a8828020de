//! The baselines a reviewer asks for beside the LSTM, all fitted on the training recordings only: two
//! instantaneous ones that see only the current sample — [`ThresholdRule`] (assist when the error `e`
//! exceeds θ, the ER law's own switch with θ chosen for the best accuracy on the training samples) and
//! [`Logistic`] (logistic regression on the current sample's seven normalised features, fitted by plain
//! full-batch gradient descent on the mean cross-entropy) — and [`WindowLogistic`], a ridge-regularised
//! logistic regression on the whole window of the magnitude features (`e`, `v`, `is_track` at every lag),
//! fitted by Newton's method, which is what the LSTM's one second of history must beat. All pure and
//! deterministic.

use serde::Serialize;

use iart_model::{N_FEATURES, RC_INDEX};
use iart_train::Normalizer;

pub use iart_core::features::E_INDEX;

/// Assist when `e > theta`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ThresholdRule {
    /// Error threshold (mm).
    pub theta_mm: f32,
}

impl ThresholdRule {
    /// The θ with the highest accuracy on (`e[k]`, `labels[k]`): every split between two distinct sorted
    /// values is tried (θ at the midpoint), plus "always on" and "always off"; ties go to the smaller θ.
    /// Empty input gives θ = +inf (never assist).
    pub fn fit(e: &[f32], labels: &[bool]) -> Self {
        let mut idx: Vec<usize> = (0..e.len().min(labels.len())).collect();
        if idx.is_empty() {
            return ThresholdRule {
                theta_mm: f32::INFINITY,
            };
        }
        idx.sort_by(|&a, &b| e[a].total_cmp(&e[b]));
        let positives = idx.iter().filter(|&&k| labels[k]).count();
        // Split at k: samples idx[..k] are predicted off, idx[k..] on.
        let (mut best_correct, mut best_k) = (positives, 0usize);
        let mut neg_below = 0usize;
        let mut pos_below = 0usize;
        for k in 1..=idx.len() {
            if labels[idx[k - 1]] {
                pos_below += 1;
            } else {
                neg_below += 1;
            }
            if k < idx.len() && e[idx[k]] == e[idx[k - 1]] {
                continue; // cannot split between equal values
            }
            let correct = neg_below + (positives - pos_below);
            if correct > best_correct {
                best_correct = correct;
                best_k = k;
            }
        }
        let theta_mm = if best_k == 0 {
            f32::NEG_INFINITY
        } else if best_k == idx.len() {
            e[idx[best_k - 1]]
        } else {
            let (lo, hi) = (e[idx[best_k - 1]], e[idx[best_k]]);
            let mid = lo + (hi - lo) / 2.0;
            if mid > lo {
                mid
            } else {
                lo
            }
        };
        ThresholdRule { theta_mm }
    }

    /// Decision for one sample's features.
    pub fn predict(&self, sample: &[f32; N_FEATURES]) -> bool {
        sample[E_INDEX] > self.theta_mm
    }
}

/// Settings of the gradient descent in [`Logistic::fit`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogisticConfig {
    /// Step size on the mean cross-entropy (features are normalised, so 1.0 is stable).
    pub lr: f64,
    /// Most full-batch steps.
    pub max_iter: usize,
    /// Stop when the gradient's Euclidean norm falls below this.
    pub tol: f64,
}

impl Default for LogisticConfig {
    fn default() -> Self {
        LogisticConfig {
            lr: 1.0,
            max_iter: 3000,
            tol: 1e-6,
        }
    }
}

/// `P(assist) = σ(w · normalise(x) + b)`, assist when P > 0.5.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Logistic {
    /// Clamp of `rc` before normalising (as the LSTM's graph does).
    pub rc_max: f32,
    /// Per-feature mean.
    pub mean: [f32; N_FEATURES],
    /// Per-feature standard deviation.
    pub std: [f32; N_FEATURES],
    /// Weights on the normalised features.
    pub w: [f64; N_FEATURES],
    /// Bias.
    pub b: f64,
    /// Gradient steps taken.
    pub iterations: usize,
    /// Final mean cross-entropy on the training samples.
    pub loss: f64,
}

fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

impl Logistic {
    /// Fits on `samples` (raw features) and `labels`, normalised with `norm` (the LSTM trainer's
    /// [`Normalizer`] fitted on the same training data). Starts from zero, so it is deterministic.
    pub fn fit(
        samples: &[[f32; N_FEATURES]],
        labels: &[bool],
        norm: &Normalizer,
        cfg: &LogisticConfig,
    ) -> Self {
        let mut model = Logistic {
            rc_max: norm.rc_max,
            mean: norm.mean,
            std: norm.std,
            w: [0.0; N_FEATURES],
            b: 0.0,
            iterations: 0,
            loss: f64::NAN,
        };
        let x: Vec<[f64; N_FEATURES]> = samples.iter().map(|s| model.normalise(s)).collect();
        let y: Vec<f64> = labels.iter().map(|&l| if l { 1.0 } else { 0.0 }).collect();
        let n = x.len().min(y.len());
        if n == 0 {
            return model;
        }
        for it in 0..cfg.max_iter {
            let mut gw = [0.0f64; N_FEATURES];
            let mut gb = 0.0f64;
            for (xi, &yi) in x.iter().zip(&y) {
                let d = sigmoid(model.z(xi)) - yi;
                for f in 0..N_FEATURES {
                    gw[f] += d * xi[f];
                }
                gb += d;
            }
            let inv = 1.0 / n as f64;
            let norm2 = gw.iter().map(|g| (g * inv).powi(2)).sum::<f64>() + (gb * inv).powi(2);
            model.iterations = it + 1;
            if norm2.sqrt() < cfg.tol {
                break;
            }
            for (w, g) in model.w.iter_mut().zip(&gw) {
                *w -= cfg.lr * g * inv;
            }
            model.b -= cfg.lr * gb * inv;
        }
        let eps = 1e-12;
        model.loss = x
            .iter()
            .zip(&y)
            .map(|(xi, &yi)| {
                let p = sigmoid(model.z(xi)).clamp(eps, 1.0 - eps);
                -(yi * p.ln() + (1.0 - yi) * (1.0 - p).ln())
            })
            .sum::<f64>()
            / n as f64;
        model
    }

    fn normalise(&self, s: &[f32; N_FEATURES]) -> [f64; N_FEATURES] {
        std::array::from_fn(|f| {
            let v = if f == RC_INDEX {
                s[f].min(self.rc_max)
            } else {
                s[f]
            };
            ((v - self.mean[f]) / self.std[f]) as f64
        })
    }

    fn z(&self, x: &[f64; N_FEATURES]) -> f64 {
        self.b + self.w.iter().zip(x).map(|(w, x)| w * x).sum::<f64>()
    }

    /// P(assist) for one sample's raw features.
    pub fn probability(&self, sample: &[f32; N_FEATURES]) -> f64 {
        sigmoid(self.z(&self.normalise(sample)))
    }

    /// Decision for one sample's raw features.
    pub fn predict(&self, sample: &[f32; N_FEATURES]) -> bool {
        self.probability(sample) > 0.5
    }
}

/// Features of [`WindowLogistic`] at every lag of the window: `e`, `v`, `is_track`.
pub const WINDOW_FEATURES: [usize; 3] = [
    E_INDEX,
    iart_core::features::V_INDEX,
    iart_core::features::IS_TRACK,
];

/// `P(assist) = σ(w · standardise(window of e, v, is_track) + b)`, assist when P > 0.5: a linear model of
/// the same second of history the LSTM sees, without the curve-specific features.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WindowLogistic {
    /// Samples per window.
    pub window: usize,
    /// Per-input mean (`window × 3`, lag-major).
    pub mean: Vec<f64>,
    /// Per-input standard deviation (`window × 3`; 1 for a constant input).
    pub std: Vec<f64>,
    /// Weights on the standardised inputs.
    pub w: Vec<f64>,
    /// Bias.
    pub b: f64,
    /// Ridge penalty `λ/2·|w|²` added to the summed cross-entropy.
    pub ridge: f64,
    /// Newton steps taken.
    pub iterations: usize,
}

impl WindowLogistic {
    /// Ridge penalty of [`WindowLogistic::fit`]: small, only so that separable data has a finite optimum.
    pub const RIDGE: f64 = 1.0;

    fn inputs(window: usize, raw: &[f32]) -> impl Iterator<Item = f64> + '_ {
        (0..window).flat_map(move |t| {
            WINDOW_FEATURES
                .iter()
                .map(move |&f| raw[t * N_FEATURES + f] as f64)
        })
    }

    /// Fits on `windows` (`n × window × 7` raw features) and their labels by Newton's method on the
    /// ridge-penalised cross-entropy (at most 50 steps, until the step is below 1e-8). Deterministic.
    pub fn fit(windows: &[f32], window: usize, labels: &[bool]) -> Self {
        let wl = window * N_FEATURES;
        let d = window * WINDOW_FEATURES.len();
        let n = (windows.len() / wl.max(1)).min(labels.len());
        let mut x = vec![0.0f64; n * d];
        for (k, raw) in windows.chunks_exact(wl).take(n).enumerate() {
            for (slot, v) in x[k * d..(k + 1) * d]
                .iter_mut()
                .zip(Self::inputs(window, raw))
            {
                *slot = v;
            }
        }
        let mut mean = vec![0.0; d];
        let mut std = vec![1.0; d];
        if n > 0 {
            for j in 0..d {
                let m = (0..n).map(|k| x[k * d + j]).sum::<f64>() / n as f64;
                let var = (0..n).map(|k| (x[k * d + j] - m).powi(2)).sum::<f64>() / n as f64;
                mean[j] = m;
                std[j] = if var.sqrt() > 1e-9 { var.sqrt() } else { 1.0 };
            }
            for k in 0..n {
                for j in 0..d {
                    x[k * d + j] = (x[k * d + j] - mean[j]) / std[j];
                }
            }
        }
        // Parameters θ = (w, b); the bias is not penalised.
        let dim = d + 1;
        let mut theta = nalgebra::DVector::<f64>::zeros(dim);
        let mut iterations = 0;
        // Each step's Hessian is Xsᵀ·Xs for the rows of [x, 1] scaled by √(p(1 − p)), one product.
        let mut xs = nalgebra::DMatrix::<f64>::zeros(n, dim);
        for it in 0..50 {
            let mut grad = nalgebra::DVector::<f64>::zeros(dim);
            for k in 0..n {
                let xi = &x[k * d..(k + 1) * d];
                let z = theta[d] + xi.iter().zip(theta.iter()).map(|(a, w)| a * w).sum::<f64>();
                let p = sigmoid(z);
                let r = p - f64::from(u8::from(labels[k]));
                let root = (p * (1.0 - p)).max(1e-12).sqrt();
                for (a, &xa) in xi.iter().enumerate() {
                    grad[a] += r * xa;
                    xs[(k, a)] = root * xa;
                }
                grad[d] += r;
                xs[(k, d)] = root;
            }
            // (`Mul` runs matrixmultiply's packed kernel; `tr_mul` is a dot product per entry.)
            let mut hess = xs.transpose() * &xs;
            for a in 0..dim {
                if a < d {
                    grad[a] += Self::RIDGE * theta[a];
                    hess[(a, a)] += Self::RIDGE;
                } else {
                    hess[(a, a)] += 1e-9;
                }
            }
            iterations = it + 1;
            let Some(chol) = nalgebra::linalg::Cholesky::new(hess) else {
                break;
            };
            let step = chol.solve(&grad);
            theta -= &step;
            if step.norm() < 1e-8 {
                break;
            }
        }
        WindowLogistic {
            window,
            mean,
            std,
            w: theta.iter().take(d).copied().collect(),
            b: theta[d],
            ridge: Self::RIDGE,
            iterations,
        }
    }

    /// P(assist) for one raw window (`window × 7`).
    pub fn probability(&self, raw: &[f32]) -> f64 {
        let z = Self::inputs(self.window, raw)
            .zip(self.mean.iter().zip(&self.std))
            .zip(&self.w)
            .map(|((v, (m, s)), w)| w * (v - m) / s)
            .sum::<f64>();
        sigmoid(z + self.b)
    }

    /// Decision for one raw window.
    pub fn predict(&self, raw: &[f32]) -> bool {
        self.probability(raw) > 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(e: f32, v: f32) -> [f32; 7] {
        [0.0, 0.0, 0.0, e, 50.0, v, 1.0]
    }

    #[test]
    fn threshold_finds_the_separating_gap() {
        let e = [1.0, 2.0, 3.0, 7.0, 8.0, 9.0];
        let y = [false, false, false, true, true, true];
        let r = ThresholdRule::fit(&e, &y);
        assert_eq!(r.theta_mm, 5.0);
        assert!(!r.predict(&sample(3.0, 0.0)) && r.predict(&sample(7.0, 0.0)));
    }

    #[test]
    fn threshold_handles_ties_and_one_class() {
        // Equal e values with different labels cannot be split; the best split is after all 2.0s.
        let e = [1.0, 2.0, 2.0, 2.0, 5.0];
        let y = [false, false, true, false, true];
        let r = ThresholdRule::fit(&e, &y);
        assert_eq!(r.theta_mm, 3.5);
        let all_on = ThresholdRule::fit(&[1.0, 2.0], &[true, true]);
        assert!(all_on.predict(&sample(0.5, 0.0)));
        let all_off = ThresholdRule::fit(&[1.0, 2.0], &[false, false]);
        assert!(!all_off.predict(&sample(2.0, 0.0)) && all_off.predict(&sample(2.5, 0.0)));
        assert!(!ThresholdRule::fit(&[], &[]).predict(&sample(1e9, 0.0)));
    }

    #[test]
    fn logistic_learns_a_linear_rule_on_another_feature() {
        // Labels depend on the speed only; the error is noise. A threshold on e cannot do it.
        let samples: Vec<[f32; 7]> = (0..400)
            .map(|k| sample((k * 37 % 11) as f32, (k % 20) as f32))
            .collect();
        let labels: Vec<bool> = samples.iter().map(|s| s[5] > 9.5).collect();
        let mut ds = iart_train::Dataset::new(1);
        ds.windows = samples.iter().flat_map(|s| s.to_vec()).collect();
        ds.targets = labels.iter().map(|&l| f32::from(u8::from(l))).collect();
        ds.weights = vec![1.0; labels.len()];
        let norm = Normalizer::fit(&ds);
        let m = Logistic::fit(&samples, &labels, &norm, &LogisticConfig::default());
        let acc = samples
            .iter()
            .zip(&labels)
            .filter(|(s, &l)| m.predict(s) == l)
            .count();
        assert!(acc >= 396, "{acc}/400");
        assert!(
            m.w[5] > 0.0 && m.w[5].abs() > 5.0 * m.w[3].abs(),
            "{:?}",
            m.w
        );
        let t = ThresholdRule::fit(&samples.iter().map(|s| s[3]).collect::<Vec<_>>(), &labels);
        let acc_t = samples
            .iter()
            .zip(&labels)
            .filter(|(s, &l)| t.predict(s) == l)
            .count();
        assert!(acc_t < 300, "{acc_t}");
    }

    /// Uniform draws in [0, 1) from a 64-bit LCG seeded with `state` (the same sequence every run).
    fn uniform(mut state: u64) -> impl FnMut() -> f32 {
        move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f32) / (1u64 << 31) as f32
        }
    }

    #[test]
    fn the_window_logistic_learns_a_rule_on_the_error_history_that_one_sample_cannot_show() {
        // Label: the error was above 5 mm one second ago (lag 0 of a 4-sample window); the current
        // error is independent noise, so no instantaneous rule can do it.
        let window = 4;
        let mut next = uniform(7);
        let mut windows = Vec::new();
        let mut labels = Vec::new();
        for _ in 0..600 {
            let mut first = 0.0;
            for t in 0..window {
                let e = 10.0 * next();
                if t == 0 {
                    first = e;
                }
                windows.extend_from_slice(&[0.0, 0.0, 0.0, e, 50.0, 20.0 * next(), 1.0]);
            }
            labels.push(first > 5.0);
        }
        let m = WindowLogistic::fit(&windows, window, &labels);
        let wl = window * N_FEATURES;
        let acc = windows
            .chunks_exact(wl)
            .zip(&labels)
            .filter(|(w, &l)| m.predict(w) == l)
            .count();
        assert!(acc >= 570, "{acc}/600");
        assert!(
            m.w[0].abs() > 5.0 * m.w[3 * (window - 1)].abs(),
            "{:?}",
            m.w
        );
        assert!(m.iterations < 50);
        let again = WindowLogistic::fit(&windows, window, &labels);
        assert_eq!(m, again, "deterministic");
    }

    #[test]
    fn the_window_logistic_stops_where_the_ridge_penalised_gradient_vanishes() {
        // Newton's method with the right Hessian converges in a few steps; with a wrong one it stops
        // at 50 steps short of the optimum, where this gradient is not zero.
        let window = 6;
        let mut next = uniform(11);
        let (mut windows, mut labels) = (Vec::new(), Vec::new());
        for _ in 0..400 {
            let mut sum = 0.0;
            for t in 0..window {
                let (e, v) = (8.0 * next(), 30.0 * next());
                sum += e * (t + 1) as f32 - 0.1 * v;
                windows.extend_from_slice(&[0.0, 0.0, 0.0, e, 50.0, v, (t % 2) as f32]);
            }
            // Noisy labels, so that the data are not separable and the optimum is interior.
            labels.push(sum + 20.0 * (next() - 0.5) > 70.0);
        }
        let m = WindowLogistic::fit(&windows, window, &labels);
        let d = m.w.len();
        let (mut gw, mut gb) = (vec![0.0f64; d], 0.0f64);
        for (raw, &l) in windows.chunks_exact(window * N_FEATURES).zip(&labels) {
            let xs: Vec<f64> = WindowLogistic::inputs(window, raw)
                .zip(m.mean.iter().zip(&m.std))
                .map(|(v, (mu, sd))| (v - mu) / sd)
                .collect();
            let r = m.probability(raw) - f64::from(u8::from(l));
            for (g, x) in gw.iter_mut().zip(&xs) {
                *g += r * x;
            }
            gb += r;
        }
        let norm = gw
            .iter()
            .zip(&m.w)
            .map(|(g, w)| (g + WindowLogistic::RIDGE * w).powi(2))
            .sum::<f64>()
            + gb * gb;
        assert!(
            norm.sqrt() < 1e-6,
            "gradient norm {} after {} steps",
            norm.sqrt(),
            m.iterations
        );
        assert!(m.iterations < 20, "{} Newton steps", m.iterations);
    }
}
