//! Two-sample statistics for the reports: the paired t-test (% assist time, therapist vs model, across
//! sessions) and Welch's unequal-variance t-test (assist-on errors of two policies). The statistics are
//! computed here; statrs only supplies Student's t distribution for the two-sided p-value
//! `p = 2·sf(|t|)` (the survival function, so very small p-values do not round to 0 through `1 − cdf`).

use iart_core::stats::quantile_linear;
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

/// A t statistic, its degrees of freedom and two-sided p-value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TTest {
    /// The t statistic (first sample minus second).
    pub t: f64,
    /// Degrees of freedom (Welch: Welch–Satterthwaite, not an integer in general).
    pub df: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// Mean of the first sample (paired: of the differences).
    pub mean_a: f64,
    /// Mean of the second sample (paired: 0).
    pub mean_b: f64,
}

/// Mean and sample variance (n − 1 in the denominator).
pub fn mean_var(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n - 1.0);
    (m, v)
}

fn two_sided(t: f64, df: f64) -> f64 {
    if t.is_nan() || df.is_nan() || df <= 0.0 {
        return f64::NAN;
    }
    if t.is_infinite() {
        return 0.0;
    }
    match StudentsT::new(0.0, 1.0, df) {
        Ok(d) => (2.0 * d.sf(t.abs())).min(1.0),
        Err(_) => f64::NAN,
    }
}

/// Paired t-test of `a[i] − b[i]`: `t = mean(d) / (sd(d)/√n)`, `df = n − 1`. `None` with fewer than 2
/// pairs or unequal lengths. Identical pairs give `t` NaN and `p` NaN; a constant non-zero difference
/// gives `t = ±inf`, `p = 0`.
pub fn paired_t(a: &[f64], b: &[f64]) -> Option<TTest> {
    if a.len() != b.len() || a.len() < 2 {
        return None;
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let (m, v) = mean_var(&d);
    let n = d.len() as f64;
    let t = m / (v / n).sqrt();
    let df = n - 1.0;
    Some(TTest {
        t,
        df,
        p: two_sided(t, df),
        mean_a: m,
        mean_b: 0.0,
    })
}

/// Welch's t-test of `a` against `b`: `t = (m_a − m_b)/√(s_a²/n_a + s_b²/n_b)` with the
/// Welch–Satterthwaite `df`. `None` unless both samples have at least 2 values.
pub fn welch_t(a: &[f64], b: &[f64]) -> Option<TTest> {
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    let (ma, va) = mean_var(a);
    let (mb, vb) = mean_var(b);
    let (qa, qb) = (va / a.len() as f64, vb / b.len() as f64);
    let t = (ma - mb) / (qa + qb).sqrt();
    let df =
        (qa + qb).powi(2) / (qa * qa / (a.len() as f64 - 1.0) + qb * qb / (b.len() as f64 - 1.0));
    Some(TTest {
        t,
        df,
        p: two_sided(t, df),
        mean_a: ma,
        mean_b: mb,
    })
}

/// Quartiles, whiskers (1.5 IQR, clipped to the data) and mean of a sample, for box plots and tables.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoxStats {
    /// Values.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Lower whisker.
    pub lo: f64,
    /// First quartile.
    pub q1: f64,
    /// Median.
    pub median: f64,
    /// Third quartile.
    pub q3: f64,
    /// Upper whisker.
    pub hi: f64,
}

impl BoxStats {
    /// Of the finite values of `x`; `None` when there are none.
    pub fn of(x: &[f64]) -> Option<Self> {
        let mut s: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
        if s.is_empty() {
            return None;
        }
        s.sort_by(f64::total_cmp);
        let (q1, median, q3) = (
            quantile_linear(&s, 0.25),
            quantile_linear(&s, 0.5),
            quantile_linear(&s, 0.75),
        );
        let iqr = q3 - q1;
        let lo = s
            .iter()
            .copied()
            .find(|&v| v >= q1 - 1.5 * iqr)
            .unwrap_or(s[0]);
        let hi = s
            .iter()
            .rev()
            .copied()
            .find(|&v| v <= q3 + 1.5 * iqr)
            .unwrap_or(s[s.len() - 1]);
        Some(BoxStats {
            n: s.len(),
            mean: s.iter().sum::<f64>() / s.len() as f64,
            lo,
            q1,
            median,
            q3,
            hi,
        })
    }
}
