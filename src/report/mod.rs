//! Realtime evaluation (`iart report`): scores assist-mode recordings, in which the model decided and the
//! therapist pressed a shadow key that had no effect, against that key — accuracy, TPR, TNR, the share of
//! time the therapist would have assisted and the model did — and, across sessions, a paired t-test of
//! the two shares (the paper: t(6) = 0.92, p = 0.39), with one timeline plot per session.
//!
//! # Decisions
//! - **Ground truth**: the shadow key is a key *state*, latched like a demonstration's: a row's label is
//!   the last non-zero `label` up to it (2 on, 1 off), off before the first. A recording with no non-zero
//!   label has no ground truth and is an error.
//! - **Model decision**: the recorded `assist` column (what the robot did). Warm-up rows (`source` 0, the
//!   window not yet full, assistance off by rule) are not scored.
//! - **Which recordings**: given files, or every `<data>/<patient>/*.csv` whose sidecar says `assist`.
//!   A given file whose sidecar names another mode is refused (its `assist` column is not the model's).
//! - The metrics, the table format and the timeline plot are `eval`'s ([`crate::eval::metrics`],
//!   [`crate::eval::plot`]); the statistics are [`stats`].

pub mod cli;
pub mod stats;

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::eval::plot::{write_timeline_png, Timeline};
use crate::eval::{Confusion, EvalSet, Metrics};
use iart_data::recording::{self, Recording, RecordingError, SessionMode, Sidecar};

pub use self::stats::{paired_t, welch_t, BoxStats, TTest};

/// The paper's realtime figures (RA-L 2020, Sec. V): paired t-test of % assist time, therapist vs model.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PaperRealtime {
    /// t statistic.
    pub t: f64,
    /// Degrees of freedom.
    pub df: f64,
    /// p-value.
    pub p: f64,
}

/// The paper's numbers.
pub const PAPER: PaperRealtime = PaperRealtime {
    t: 0.92,
    df: 6.0,
    p: 0.39,
};

/// Errors of the report; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// No recordings.
    #[error("no assist-mode recordings to report on{0}")]
    Empty(String),
    /// A recording without shadow labels.
    #[error("{}: no shadow labels (every `label` is 0), so there is no ground truth to score against", path.display())]
    NoLabels {
        /// The CSV.
        path: PathBuf,
    },
    /// Only warm-up rows.
    #[error("{}: no rows where the model decided (all {rows} rows are warm-up, source 0)", path.display())]
    NoDecisions {
        /// The CSV.
        path: PathBuf,
        /// Rows.
        rows: usize,
    },
    /// Not an assist recording.
    #[error("{}: sidecar says mode \"{mode}\"; only assist-mode recordings have the model's decisions and a shadow key", path.display())]
    Mode {
        /// The CSV.
        path: PathBuf,
        /// Its mode.
        mode: SessionMode,
    },
}

/// Reads each recording with its sidecar (when there is one), in the order given.
pub fn read_sessions(
    paths: &[PathBuf],
) -> Result<Vec<(Recording, Option<Sidecar>)>, RecordingError> {
    paths
        .iter()
        .map(|p| Ok((recording::read_file(p)?, recording::read_sidecar(p)?)))
        .collect()
}

/// One session scored.
#[derive(Debug, Clone, Serialize)]
pub struct SessionFigures {
    /// The CSV.
    pub file: String,
    /// Session id (sidecar) or file stem.
    pub session: String,
    /// Model id (sidecar), if known.
    pub model: String,
    /// The model against the shadow key.
    #[serde(flatten)]
    pub metrics: Metrics,
    /// % of scored rows the therapist would have assisted.
    pub therapist_assist_pct: f64,
    /// % of scored rows the model assisted.
    pub model_assist_pct: f64,
    /// Warm-up rows left out.
    pub warmup_rows: usize,
}

/// The whole report (what `--json` prints).
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Per session.
    pub sessions: Vec<SessionFigures>,
    /// All sessions' rows pooled.
    pub pooled: Metrics,
    /// Mean over sessions of the session accuracies (%).
    pub mean_accuracy: f64,
    /// Mean therapist % assist over sessions.
    pub mean_therapist_assist_pct: f64,
    /// Mean model % assist over sessions.
    pub mean_model_assist_pct: f64,
    /// Paired t-test, therapist % minus model %, across sessions (`None` with fewer than 2).
    pub paired_t: Option<TTest>,
    /// The paper's test.
    pub paper: PaperRealtime,
}

/// A recording's rows that the model decided, the latched shadow key and the decision of each.
#[derive(Debug, Clone)]
pub struct Scored {
    /// The scored rows, as a recording (for windowing and plots).
    pub rec: Recording,
    /// Shadow key state per scored row.
    pub labels: Vec<bool>,
    /// `assist` per scored row.
    pub preds: Vec<bool>,
    /// Warm-up rows dropped.
    pub warmup: usize,
}

/// Scores one assist recording (see the module doc).
pub fn score(rec: &Recording) -> Result<Scored, ReportError> {
    if rec.rows.iter().all(|r| r.label == 0) {
        return Err(ReportError::NoLabels {
            path: rec.path.clone(),
        });
    }
    let mut key = false;
    let (mut rows, mut labels, mut preds) = (Vec::new(), Vec::new(), Vec::new());
    let mut warmup = 0;
    for r in &rec.rows {
        if let Some(on) = r.label_on() {
            key = on;
        }
        if r.source == 0 {
            warmup += 1;
            continue;
        }
        rows.push(*r);
        labels.push(key);
        preds.push(r.assist == 1);
    }
    if rows.is_empty() {
        return Err(ReportError::NoDecisions {
            path: rec.path.clone(),
            rows: rec.rows.len(),
        });
    }
    Ok(Scored {
        rec: Recording {
            path: rec.path.clone(),
            rows,
            torn_tail: rec.torn_tail,
        },
        labels,
        preds,
        warmup,
    })
}

fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        f64::NAN
    } else {
        x.iter().sum::<f64>() / x.len() as f64
    }
}

/// The report over `sessions` (each recording with its sidecar, if any).
pub fn build(
    sessions: &[(Recording, Option<Sidecar>)],
) -> Result<(Report, Vec<Scored>), ReportError> {
    if sessions.is_empty() {
        return Err(ReportError::Empty(String::new()));
    }
    let mut figs = Vec::new();
    let mut scored = Vec::new();
    let mut pooled = Confusion::default();
    for (rec, side) in sessions {
        if let Some(s) = side {
            if s.mode != SessionMode::Assist {
                return Err(ReportError::Mode {
                    path: rec.path.clone(),
                    mode: s.mode,
                });
            }
        }
        let sc = score(rec)?;
        let c = Confusion::count(&sc.labels, &sc.preds);
        pooled.add(&c);
        let m = c.metrics();
        figs.push(SessionFigures {
            file: rec.path.display().to_string(),
            session: side.as_ref().map(|s| s.session.clone()).unwrap_or_else(|| {
                rec.path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            }),
            model: side.as_ref().map(|s| s.model.clone()).unwrap_or_default(),
            therapist_assist_pct: m.assist_pct_label,
            model_assist_pct: m.assist_pct_model,
            metrics: m,
            warmup_rows: sc.warmup,
        });
        scored.push(sc);
    }
    let th: Vec<f64> = figs.iter().map(|f| f.therapist_assist_pct).collect();
    let mo: Vec<f64> = figs.iter().map(|f| f.model_assist_pct).collect();
    let report = Report {
        pooled: pooled.metrics(),
        mean_accuracy: mean(&figs.iter().map(|f| f.metrics.accuracy).collect::<Vec<_>>()),
        mean_therapist_assist_pct: mean(&th),
        mean_model_assist_pct: mean(&mo),
        paired_t: paired_t(&th, &mo),
        sessions: figs,
        paper: PAPER,
    };
    Ok((report, scored))
}

/// Draws `eval`'s timeline for one scored session.
pub fn write_timeline(path: &Path, sc: &Scored, title: &str) -> anyhow::Result<()> {
    let set = EvalSet::from_recordings(std::slice::from_ref(&sc.rec), 1)?;
    let probs: Vec<f32> = sc.rec.rows.iter().map(|r| r.p_assist).collect();
    write_timeline_png(
        path,
        &Timeline {
            title,
            set: &set,
            labels: &sc.labels,
            predictions: &sc.preds,
            probabilities: &probs,
        },
        1400,
    )
}

/// A p-value for the tables: four decimals, scientific below 10⁻⁴, `—` for NaN (no test).
pub fn fmt_p(p: f64) -> String {
    if p.is_nan() {
        "—".into()
    } else if p < 1e-4 {
        format!("{p:.2e}")
    } else {
        format!("{p:.4}")
    }
}

/// The table `iart report` prints.
pub fn table(r: &Report) -> String {
    use crate::eval::metrics::fmt_pct;
    let mut s = format!(
        "{:<32} {:>9} {:>8} {:>8} {:>12} {:>10} {:>7}\n",
        "session", "accuracy", "TPR", "TNR", "therapist %", "model %", "n"
    );
    for f in &r.sessions {
        s += &format!(
            "{:<32} {:>9} {:>8} {:>8} {:>12} {:>10} {:>7}\n",
            f.session,
            fmt_pct(f.metrics.accuracy),
            fmt_pct(f.metrics.tpr),
            fmt_pct(f.metrics.tnr),
            fmt_pct(f.therapist_assist_pct),
            fmt_pct(f.model_assist_pct),
            f.metrics.n
        );
    }
    s += &format!(
        "{:<32} {:>9} {:>8} {:>8} {:>12} {:>10} {:>7}\n",
        "pooled",
        fmt_pct(r.pooled.accuracy),
        fmt_pct(r.pooled.tpr),
        fmt_pct(r.pooled.tnr),
        fmt_pct(r.pooled.assist_pct_label),
        fmt_pct(r.pooled.assist_pct_model),
        r.pooled.n
    );
    s += "\npaired t-test of % assist time (therapist − model) across sessions:\n";
    s += &format!("  {:<20} {:>8} {:>6} {:>10}\n", "", "t", "df", "p");
    match &r.paired_t {
        Some(t) => {
            s += &format!(
                "  {:<20} {:>8.3} {:>6} {:>10}\n",
                "this report",
                t.t,
                t.df,
                fmt_p(t.p)
            )
        }
        None => s += "  this report          (needs at least 2 sessions)\n",
    }
    s += &format!(
        "  {:<20} {:>8.2} {:>6} {:>10.2}\n",
        "paper (RA-L 2020)", PAPER.t, PAPER.df, PAPER.p
    );
    s
}

/// The markdown report, with the timeline images named by `plots` (relative paths), if any.
pub fn markdown(r: &Report, plots: &[(String, String)]) -> String {
    let mut s = String::from("# Realtime evaluation\n\n");
    s += "Assist-mode sessions: the model decided, the therapist's shadow key (latched) is the ground truth. \
          Warm-up rows are not scored.\n\n```text\n";
    s += &table(r);
    s += "```\n\n";
    for (session, png) in plots {
        s += &format!("## {session}\n\n![timeline]({png})\n\n");
    }
    s
}
