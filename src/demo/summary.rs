//! The figures of one demo run, computed from the samples the harness exchanged (one per DECISION, so
//! exactly the rows the server recorded): time assisted, agreement of the model's decisions with the
//! simulated therapist's shadow labels (accuracy, TPR, TNR via [`crate::eval::metrics`]), mean error with
//! and without assistance, and STATE→DECISION latency percentiles. Pure: samples in, figures out.

use iart_core::stats::nearest_rank;
use iart_data::recording::Row;
use serde::Serialize;

use crate::eval::metrics::Metrics;

/// One STATE the harness sent with the DECISION that answered it: the row the server records for it (the
/// shadow label as `label`, the DECISION's `p_assist`, `assist` and `source`) and the round trip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The row, as the server's recording has it.
    pub row: Row,
    /// Seconds from sending the STATE to receiving its DECISION.
    pub latency_s: f64,
}

impl Sample {
    /// The error magnitude `e` (mm).
    pub fn error_mm(&self) -> f64 {
        self.row.features[3] as f64
    }

    /// Whether the client was in the tracking phase.
    pub fn tracking(&self) -> bool {
        self.row.tracking()
    }

    /// Whether the DECISION switched assistance on.
    pub fn assisted(&self) -> bool {
        self.row.assist != 0
    }

    /// Whether the simulated therapist, in shadow, would have assisted.
    pub fn therapist_on(&self) -> bool {
        self.row.label_on() == Some(true)
    }
}

/// Mean error (mm) overall and split by whether assistance was on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorFigures {
    /// All samples.
    pub all: f64,
    /// Samples with assistance on (NaN when none).
    pub assisted: f64,
    /// Samples with assistance off (NaN when none).
    pub unassisted: f64,
    /// Tracking-phase samples only.
    pub tracking: f64,
}

/// Latency percentiles (ms).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyFigures {
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

/// The figures of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Figures {
    /// Samples (= DECISIONs = recorded rows).
    pub samples: usize,
    /// Seconds from the first to the last sample.
    pub duration_s: f64,
    /// Share of samples with assistance on (%).
    pub assisted_pct: f64,
    /// Share of samples the simulated therapist would assist (%).
    pub therapist_pct: f64,
    /// Share of samples decided by the model (the rest are warm-up) (%).
    pub model_decided_pct: f64,
    /// The model's decisions against the shadow labels.
    pub agreement: Metrics,
    /// Mean error `e`.
    pub mean_error_mm: ErrorFigures,
    /// STATE sent → DECISION received.
    pub latency: LatencyFigures,
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = values
        .filter(|v| v.is_finite())
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

fn pct(k: usize, n: usize) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        100.0 * k as f64 / n as f64
    }
}

/// The figures of `samples`.
pub fn figures(samples: &[Sample]) -> Figures {
    let n = samples.len();
    let labels: Vec<bool> = samples.iter().map(Sample::therapist_on).collect();
    let preds: Vec<bool> = samples.iter().map(Sample::assisted).collect();
    let mut lat: Vec<f64> = samples
        .iter()
        .map(|s| s.latency_s * 1e3)
        .filter(|v| v.is_finite())
        .collect();
    lat.sort_by(f64::total_cmp);
    let duration_s = match (samples.first(), samples.last()) {
        (Some(a), Some(b)) => b.row.t - a.row.t,
        _ => 0.0,
    };
    Figures {
        samples: n,
        duration_s,
        assisted_pct: pct(preds.iter().filter(|&&p| p).count(), n),
        therapist_pct: pct(labels.iter().filter(|&&l| l).count(), n),
        model_decided_pct: pct(samples.iter().filter(|s| s.row.source == 1).count(), n),
        agreement: Metrics::of(&labels, &preds),
        mean_error_mm: ErrorFigures {
            all: mean(samples.iter().map(Sample::error_mm)),
            assisted: mean(
                samples
                    .iter()
                    .filter(|s| s.assisted())
                    .map(Sample::error_mm),
            ),
            unassisted: mean(
                samples
                    .iter()
                    .filter(|s| !s.assisted())
                    .map(Sample::error_mm),
            ),
            tracking: mean(
                samples
                    .iter()
                    .filter(|s| s.tracking())
                    .map(Sample::error_mm),
            ),
        },
        latency: LatencyFigures {
            p50_ms: nearest_rank(&lat, 0.50).unwrap_or(f64::NAN),
            p99_ms: nearest_rank(&lat, 0.99).unwrap_or(f64::NAN),
            max_ms: lat.last().copied().unwrap_or(f64::NAN),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u32, e: f32, label_on: bool, assist: bool, latency_ms: f64) -> Sample {
        Sample {
            row: Row {
                seq,
                t: seq as f64 / 30.0,
                features: [0.0, 0.0, 0.0, e, 100.0, 10.0, 1.0],
                pos: [0.0; 3],
                label: if label_on { 2 } else { 1 },
                p_assist: 0.5,
                assist: u8::from(assist),
                source: 1,
            },
            latency_s: latency_ms * 1e-3,
        }
    }

    #[test]
    fn figures_split_error_and_count_agreement() {
        let s = [
            sample(0, 2.0, false, false, 1.0),
            sample(1, 4.0, true, true, 2.0),
            sample(2, 10.0, true, false, 3.0),
            sample(3, 6.0, false, true, 4.0),
        ];
        let f = figures(&s);
        assert_eq!(f.samples, 4);
        assert_eq!(f.assisted_pct, 50.0);
        assert_eq!(f.therapist_pct, 50.0);
        assert_eq!(f.agreement.accuracy, 50.0);
        assert_eq!(f.agreement.tpr, 50.0);
        assert_eq!(f.agreement.tnr, 50.0);
        assert_eq!(f.mean_error_mm.all, 5.5);
        assert_eq!(f.mean_error_mm.assisted, 5.0);
        assert_eq!(f.mean_error_mm.unassisted, 6.0);
        assert_eq!(f.latency.p50_ms, 2.0);
        assert_eq!(f.latency.max_ms, 4.0);
        assert!((f.duration_s - 0.1).abs() < 1e-12);
    }
}
