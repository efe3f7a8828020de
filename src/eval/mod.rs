//! Offline evaluation: how well a model imitates the therapist on recordings it has not seen. The
//! recordings are windowed exactly as the trainer windows them ([`iart_train::Dataset`]: `window`
//! consecutive rows, labelled by the action at the last row), the model runs on them through its real
//! inference backend (tract), and its decisions (`P > threshold`) are scored against the labels
//! ([`metrics`]). Optional instantaneous [`baselines`] (an error threshold and a logistic regression on
//! the current sample) are fitted on training recordings and scored on the same windows; [`plot`]
//! draws the paper's Fig. 4 timeline; [`cli`] is `iart eval`. The experiments that use it are
//! `crate::experiments`.
//!
//! # Layout
//! - [`EvalSet`]: the windows, labels, current samples and times of a list of recordings.
//! - [`evaluate`] / [`Evaluation`]: model figures plus, optionally, [`Baselines`], as one serialisable
//!   object (what `--json` prints).

pub mod baselines;
pub mod cli;
pub mod metrics;
pub mod plot;

use std::path::{Path, PathBuf};

use serde::Serialize;

use iart_data::recording;
use iart_data::recording::{Recording, RecordingError};
use iart_model::{ModelError, Policy, N_FEATURES};
use iart_train::{DataError, Dataset, Normalizer};

pub use self::baselines::{Logistic, LogisticConfig, ThresholdRule, WindowLogistic};
pub use self::metrics::{Confusion, Metrics, Spread};

/// Labelled windows of one or more recordings, plus what the baselines and the plot need per window.
#[derive(Debug, Clone)]
pub struct EvalSet {
    /// The windows and their targets, built by the trainer's windowing.
    pub ds: Dataset,
    /// Time (s, the recording's `t`) of each window's last row.
    pub times: Vec<f64>,
    /// Each recording and how many windows it gave, in order.
    pub segments: Vec<(PathBuf, usize)>,
}

impl EvalSet {
    /// Windows of `recs` (each needs at least `window` rows and finite features; errors name the file,
    /// line and column).
    pub fn from_recordings(recs: &[Recording], window: usize) -> Result<Self, DataError> {
        let mut ds = Dataset::new(window);
        let mut times = Vec::new();
        let mut segments = Vec::new();
        for rec in recs {
            let n = ds.push_recording(rec, 1.0)?;
            // push_recording takes the windows ending at rows window-1 ..= len-1, in order.
            times.extend(rec.rows[window - 1..].iter().map(|r| r.t));
            debug_assert_eq!(n, rec.rows.len() + 1 - window);
            segments.push((rec.path.clone(), n));
        }
        Ok(EvalSet {
            ds,
            times,
            segments,
        })
    }

    /// Reads and windows the recording files.
    pub fn load(paths: &[PathBuf], window: usize) -> Result<Self, DataError> {
        let recs = read_all(paths)?;
        Self::from_recordings(&recs, window)
    }

    /// Number of windows.
    pub fn len(&self) -> usize {
        self.ds.len()
    }

    /// True without windows.
    pub fn is_empty(&self) -> bool {
        self.ds.is_empty()
    }

    /// The label (target) of each window: assist on?
    pub fn labels(&self) -> Vec<bool> {
        self.ds.targets.iter().map(|&y| y > 0.5).collect()
    }

    /// The current sample (the window's last row) of each window.
    pub fn current_samples(&self) -> Vec<[f32; N_FEATURES]> {
        let w = self.ds.window;
        (0..self.len())
            .map(|k| {
                let s = &self.ds.window_at(k)[(w - 1) * N_FEATURES..];
                std::array::from_fn(|f| s[f])
            })
            .collect()
    }
}

/// Reads recordings, failing on the first bad one (file, line and column named).
pub fn read_all(paths: &[PathBuf]) -> Result<Vec<Recording>, RecordingError> {
    paths.iter().map(|p| recording::read_file(p)).collect()
}

/// Errors of [`evaluate`].
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A recording is unusable.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The model failed.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Nothing to evaluate, or the model and the data disagree.
    #[error("{0}")]
    Invalid(String),
}

/// The baselines, fitted on training windows.
#[derive(Debug, Clone, PartialEq)]
pub struct Baselines {
    /// Error-threshold rule.
    pub threshold: ThresholdRule,
    /// Logistic regression on the current sample.
    pub logistic: Logistic,
    /// Logistic regression on the whole window of `e`, `v`, `is_track`.
    pub window_logistic: WindowLogistic,
}

/// Each baseline's decision on every window of a set.
#[derive(Debug, Clone, PartialEq)]
pub struct BaselineDecisions {
    /// [`ThresholdRule`].
    pub threshold: Vec<bool>,
    /// [`Logistic`].
    pub logistic: Vec<bool>,
    /// [`WindowLogistic`].
    pub window_logistic: Vec<bool>,
}

impl Baselines {
    /// Fits both on the windows of `train` (their current samples and labels); the logistic regression
    /// uses the LSTM trainer's normalisation fitted on the same windows.
    pub fn fit(train: &EvalSet) -> Self {
        let samples = train.current_samples();
        let labels = train.labels();
        let e: Vec<f32> = samples.iter().map(|s| s[baselines::E_INDEX]).collect();
        let threshold = ThresholdRule::fit(&e, &labels);
        let norm = Normalizer::fit(&train.ds);
        let logistic = Logistic::fit(&samples, &labels, &norm, &LogisticConfig::default());
        let window_logistic = WindowLogistic::fit(&train.ds.windows, train.ds.window, &labels);
        Baselines {
            threshold,
            logistic,
            window_logistic,
        }
    }

    /// Out-of-fold decisions of every baseline on `ds`: for each fold, fitted on the other folds' windows
    /// and applied to its own (`fold_of[i]` in `0..folds`), as the trainer's committee is scored.
    pub fn cross_validated(ds: &Dataset, fold_of: &[usize], folds: usize) -> BaselineDecisions {
        let n = ds.len();
        let mut out = BaselineDecisions {
            threshold: vec![false; n],
            logistic: vec![false; n],
            window_logistic: vec![false; n],
        };
        let set_of = |ds: Dataset| EvalSet {
            times: vec![0.0; ds.len()],
            segments: Vec::new(),
            ds,
        };
        for f in 0..folds {
            let (train, test): (Vec<usize>, Vec<usize>) = (0..n).partition(|&i| fold_of[i] != f);
            if train.is_empty() || test.is_empty() {
                continue;
            }
            let b = Baselines::fit(&set_of(ds.select(&train)));
            let d = b.predict(&set_of(ds.select(&test)));
            for (j, &i) in test.iter().enumerate() {
                out.threshold[i] = d.threshold[j];
                out.logistic[i] = d.logistic[j];
                out.window_logistic[i] = d.window_logistic[j];
            }
        }
        out
    }

    /// Every baseline's decisions on `set`'s windows.
    pub fn predict(&self, set: &EvalSet) -> BaselineDecisions {
        let samples = set.current_samples();
        BaselineDecisions {
            threshold: samples.iter().map(|s| self.threshold.predict(s)).collect(),
            logistic: samples.iter().map(|s| self.logistic.predict(s)).collect(),
            window_logistic: set
                .ds
                .windows
                .chunks_exact(set.ds.window_len())
                .map(|w| self.window_logistic.predict(w))
                .collect(),
        }
    }
}

/// A baseline's figures and what it was fitted on.
#[derive(Debug, Clone, Serialize)]
pub struct BaselineFigures {
    /// The figures on the evaluation windows.
    #[serde(flatten)]
    pub metrics: Metrics,
    /// `train` (the `--train` recordings) or `eval` (no training data given: fitted on the evaluation
    /// data itself, an optimistic figure).
    pub fitted_on: &'static str,
    /// The rule's parameter(s).
    pub params: serde_json::Value,
}

/// Figures of every baseline.
#[derive(Debug, Clone, Serialize)]
pub struct BaselineReport {
    /// Never assist: the accuracy floor set by how rarely the therapist assists.
    pub never: BaselineFigures,
    /// Assist when `e > θ`.
    pub threshold: BaselineFigures,
    /// Logistic regression on the current sample.
    pub logistic: BaselineFigures,
    /// Logistic regression on the window of `e`, `v`, `is_track`.
    pub window_logistic: BaselineFigures,
}

/// The result of `iart eval`: the model's figures at the top level, baselines nested.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// The model's figures.
    #[serde(flatten)]
    pub metrics: Metrics,
    /// The model's id.
    pub model: String,
    /// The decision threshold used.
    pub threshold: f32,
    /// Samples per window.
    pub window: usize,
    /// The evaluated recordings.
    pub files: Vec<String>,
    /// Baseline figures, when asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baselines: Option<BaselineReport>,
    /// Per-window model decisions (for the plot; not serialised).
    #[serde(skip)]
    pub predictions: Vec<bool>,
    /// Per-window model probabilities (not serialised).
    #[serde(skip)]
    pub probabilities: Vec<f32>,
    /// Per-window labels (not serialised).
    #[serde(skip)]
    pub labels: Vec<bool>,
}

/// Runs `policy` on every window of `set` and returns P(assist) per window.
pub fn predict(policy: &dyn Policy, set: &EvalSet) -> Result<Vec<f32>, EvalError> {
    let meta = policy.meta();
    if meta.window != set.ds.window {
        return Err(EvalError::Invalid(format!(
            "model {} takes windows of {} samples, the data was windowed at {}",
            policy.id(),
            meta.window,
            set.ds.window
        )));
    }
    let p = policy.predict(&set.ds.windows)?;
    if p.len() != set.len() {
        return Err(EvalError::Invalid(format!(
            "model {} returned {} outputs for {} windows",
            policy.id(),
            p.len(),
            set.len()
        )));
    }
    Ok(p)
}

/// Evaluates `policy` on `set`; with `baselines = Some((fitted, fitted_on))` the baselines are scored on
/// the same windows.
pub fn evaluate(
    policy: &dyn Policy,
    set: &EvalSet,
    baselines: Option<(&Baselines, &'static str)>,
) -> Result<Evaluation, EvalError> {
    if set.is_empty() {
        return Err(EvalError::Invalid("no windows to evaluate".into()));
    }
    let probabilities = predict(policy, set)?;
    let threshold = policy.meta().threshold;
    let predictions: Vec<bool> = probabilities.iter().map(|&p| p > threshold).collect();
    let labels = set.labels();
    let baselines = baselines.map(|(b, fitted_on)| {
        let d = b.predict(set);
        BaselineReport {
            never: BaselineFigures {
                metrics: Metrics::of(&labels, &vec![false; labels.len()]),
                fitted_on,
                params: serde_json::json!({}),
            },
            threshold: BaselineFigures {
                metrics: Metrics::of(&labels, &d.threshold),
                fitted_on,
                params: serde_json::json!({"theta_mm": b.threshold.theta_mm}),
            },
            logistic: BaselineFigures {
                metrics: Metrics::of(&labels, &d.logistic),
                fitted_on,
                params: serde_json::json!({
                    "w": b.logistic.w, "b": b.logistic.b,
                    "iterations": b.logistic.iterations, "train_loss": b.logistic.loss,
                }),
            },
            window_logistic: BaselineFigures {
                metrics: Metrics::of(&labels, &d.window_logistic),
                fitted_on,
                params: serde_json::json!({
                    "features": "e,v,is_track",
                    "lags": b.window_logistic.window,
                    "ridge": b.window_logistic.ridge,
                    "iterations": b.window_logistic.iterations,
                }),
            },
        }
    });
    Ok(Evaluation {
        metrics: Metrics::of(&labels, &predictions),
        model: policy.id().to_string(),
        threshold,
        window: set.ds.window,
        files: set
            .segments
            .iter()
            .map(|(p, _)| p.display().to_string())
            .collect(),
        baselines,
        predictions,
        probabilities,
        labels,
    })
}

/// The human-readable table of an [`Evaluation`].
pub fn table(ev: &Evaluation) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "{:<32} {:>9} {:>8} {:>8} {:>9} {:>10} {:>10} {:>8}\n",
        "policy", "accuracy", "TPR", "TNR", "bal.acc", "assist %", "label %", "n"
    ));
    let mut line = |name: &str, m: &Metrics| {
        s.push_str(&format!(
            "{:<32} {:>9} {:>8} {:>8} {:>9} {:>10} {:>10} {:>8}\n",
            name,
            metrics::fmt_pct(m.accuracy),
            metrics::fmt_pct(m.tpr),
            metrics::fmt_pct(m.tnr),
            metrics::fmt_pct(m.balanced_accuracy),
            metrics::fmt_pct(m.assist_pct_model),
            metrics::fmt_pct(m.assist_pct_label),
            m.n
        ));
    };
    line("LSTM (model)", &ev.metrics);
    if let Some(b) = &ev.baselines {
        let theta = b.threshold.params["theta_mm"].as_f64().unwrap_or(f64::NAN);
        line(
            &format!("threshold e > {theta:.2} mm"),
            &b.threshold.metrics,
        );
        line("logistic (current sample)", &b.logistic.metrics);
        line(
            "logistic (window e, v, is_track)",
            &b.window_logistic.metrics,
        );
        line("never assist", &b.never.metrics);
    }
    let c = ev.metrics.confusion;
    s.push_str(&format!(
        "\nconfusion matrix (model)      predicted on  predicted off\n  label on                    {:>12}  {:>13}\n  label off                   {:>12}  {:>13}\n",
        c.tp, c.fn_, c.fp, c.tn
    ));
    if let Some(b) = &ev.baselines {
        if b.threshold.fitted_on == "eval" {
            s.push_str("\nnote: no --train recordings given, so the baselines were fitted on the evaluation data itself (optimistic for them).\n");
        }
    }
    s
}

/// Label of a path for reports: its file name.
pub fn file_label(p: &Path) -> String {
    p.file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}
