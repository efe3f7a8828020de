//! Classification figures of an assist policy against the therapist's labels: the confusion matrix and,
//! from it, accuracy, TPR (recall of "assist"), TNR (recall of "no assist") and the share of time
//! assisted by the label and by the policy. All figures are percentages (0–100); a rate whose
//! denominator is zero (e.g. TPR with no "on" labels) is NaN, written as `null` in JSON.

use serde::Serialize;

/// Counts of (label, prediction) pairs; "positive" = assist on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Confusion {
    /// Label on, predicted on.
    pub tp: u64,
    /// Label off, predicted on.
    pub fp: u64,
    /// Label off, predicted off.
    pub tn: u64,
    /// Label on, predicted off.
    #[serde(rename = "fn")]
    pub fn_: u64,
}

impl Confusion {
    /// Counts `labels[k]` against `preds[k]` (the shorter length wins; callers pass equal lengths).
    pub fn count(labels: &[bool], preds: &[bool]) -> Self {
        let mut c = Confusion::default();
        for (&y, &p) in labels.iter().zip(preds) {
            match (y, p) {
                (true, true) => c.tp += 1,
                (false, true) => c.fp += 1,
                (false, false) => c.tn += 1,
                (true, false) => c.fn_ += 1,
            }
        }
        c
    }

    /// Pairs counted.
    pub fn n(&self) -> u64 {
        self.tp + self.fp + self.tn + self.fn_
    }

    /// Adds another matrix's counts.
    pub fn add(&mut self, o: &Confusion) {
        self.tp += o.tp;
        self.fp += o.fp;
        self.tn += o.tn;
        self.fn_ += o.fn_;
    }

    /// The derived figures.
    pub fn metrics(&self) -> Metrics {
        let pct = |a: u64, b: u64| {
            if b == 0 {
                f64::NAN
            } else {
                100.0 * a as f64 / b as f64
            }
        };
        let n = self.n();
        Metrics {
            accuracy: pct(self.tp + self.tn, n),
            tpr: pct(self.tp, self.tp + self.fn_),
            tnr: pct(self.tn, self.tn + self.fp),
            balanced_accuracy: (pct(self.tp, self.tp + self.fn_) + pct(self.tn, self.tn + self.fp))
                / 2.0,
            assist_pct_label: pct(self.tp + self.fn_, n),
            assist_pct_model: pct(self.tp + self.fp, n),
            n,
            confusion: *self,
        }
    }
}

/// Figures of one policy on one data set (percentages).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Metrics {
    /// Share of samples where the policy agrees with the label.
    pub accuracy: f64,
    /// True-positive rate: of the samples labelled "assist", the share the policy assists.
    pub tpr: f64,
    /// True-negative rate: of the samples labelled "no assist", the share the policy leaves alone.
    pub tnr: f64,
    /// Mean of TPR and TNR: what accuracy means when the therapist rarely assists (never-assist
    /// scores 50 %). NaN when one class is absent.
    pub balanced_accuracy: f64,
    /// Share of samples labelled "assist".
    pub assist_pct_label: f64,
    /// Share of samples the policy assists.
    pub assist_pct_model: f64,
    /// Samples (windows) evaluated.
    pub n: u64,
    /// The counts behind the figures.
    pub confusion: Confusion,
}

impl Metrics {
    /// Figures of `preds` against `labels`.
    pub fn of(labels: &[bool], preds: &[bool]) -> Self {
        Confusion::count(labels, preds).metrics()
    }
}

/// Mean, minimum and maximum of a list of figures (NaNs ignored; all NaN gives NaN).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// Arithmetic mean.
    pub mean: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Spread {
    /// Of `values`.
    pub fn of(values: &[f64]) -> Self {
        let v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
        if v.is_empty() {
            return Spread {
                mean: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
            };
        }
        Spread {
            mean: v.iter().sum::<f64>() / v.len() as f64,
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

/// `12.34` with two decimals, `—` for NaN.
pub fn fmt_pct(v: f64) -> String {
    if v.is_nan() {
        "—".to_string()
    } else {
        format!("{v:.2}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_and_empty_denominators() {
        let m = Metrics::of(
            &[true, true, false, false, false],
            &[true, false, false, false, true],
        );
        assert_eq!(
            m.confusion,
            Confusion {
                tp: 1,
                fp: 1,
                tn: 2,
                fn_: 1
            }
        );
        assert!((m.accuracy - 60.0).abs() < 1e-12);
        assert!((m.tpr - 50.0).abs() < 1e-12);
        assert!((m.tnr - 200.0 / 3.0).abs() < 1e-12);
        assert!((m.assist_pct_label - 40.0).abs() < 1e-12);
        let none_on = Metrics::of(&[false, false], &[false, true]);
        assert!(none_on.tpr.is_nan() && (none_on.tnr - 50.0).abs() < 1e-12);
        let s = Spread::of(&[1.0, f64::NAN, 3.0]);
        assert_eq!((s.mean, s.min, s.max), (2.0, 1.0, 3.0));
        assert_eq!(fmt_pct(f64::NAN), "—");
    }
}
