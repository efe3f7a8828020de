//! The paper's first experiment (imitation of the therapist) on the simulator: each of the nine preset
//! subjects demonstrates with the simulated therapist on one curve, an LSTM is trained on that one
//! demonstration, and it is tested on a recording of the same subject on a *different* curve. The two
//! instantaneous baselines are fitted on the same demonstration and tested on the same recording. The
//! figures are set beside the paper's (mean accuracy 91.41 %, range 85.77–94.71 %, TNR 90.21 %, TPR
//! 96.24 %), and a markdown report with per-subject timelines and loss curves is written.
//!
//! # Decisions
//! - Curves: subject `i` demonstrates on `CURVES[(i−1) mod 9]` and is tested on `CURVES[i mod 9]`, so
//!   every subject's test curve differs from its training curve and every curve is used once each way.
//! - Seeds: demonstration `seed·1000 + 2i`, test `seed·1000 + 2i + 1`, training `seed + i`.
//! - The model is written as ONNX and evaluated through tract, exactly as the server would run it.
//! - Training uses the rotation augmentation by default (`iart experiment imitation --no-augment-rotation`
//!   for the paper's plain setting), as the shipped default model does: one demonstration on one curve
//!   shows deviations in few directions, and the test curve's are others.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use serde::Serialize;

use crate::eval::metrics::{fmt_pct, Confusion, Metrics, Spread};
use crate::eval::plot::{write_timeline_png, Timeline};
use crate::eval::{evaluate, Baselines, EvalSet};
use crate::sim_cli::{self, CurveSpec, SimSpec};
use iart_data::recording::Row;
use iart_model as model;
use iart_model::Backend;
use iart_train as train;
use iart_train::{DataError, TrainConfig};

/// Curves of the experiment, in the order subjects use them.
pub const CURVES: [&str; 9] = [
    "helix", "circle", "figure8", "trefoil", "spiral", "sinusoid", "square", "zigzag", "line",
];

/// The paper's figures for this experiment (RA-L 2020, Table/Fig. 4), in %.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PaperFigures {
    /// Mean accuracy over the subjects.
    pub accuracy_mean: f64,
    /// Lowest subject accuracy.
    pub accuracy_min: f64,
    /// Highest subject accuracy.
    pub accuracy_max: f64,
    /// True-negative rate.
    pub tnr: f64,
    /// True-positive rate.
    pub tpr: f64,
}

/// The paper's numbers.
pub const PAPER: PaperFigures = PaperFigures {
    accuracy_mean: 91.41,
    accuracy_min: 85.77,
    accuracy_max: 94.71,
    tnr: 90.21,
    tpr: 96.24,
};

/// Settings of the imitation experiment.
#[derive(Debug, Clone)]
pub struct ImitationConfig {
    /// Preset subjects to run (the paper: 1..=9).
    pub subjects: Vec<u32>,
    /// Length of each demonstration (s).
    pub seconds: f64,
    /// Length of each test recording (s).
    pub test_seconds: f64,
    /// Base seed (see the module doc).
    pub seed: u64,
    /// Simulated therapist.
    pub therapist: String,
    /// The therapist also assists while the patient returns to the start.
    pub assist_returning: bool,
    /// LSTM training settings (`seed` is replaced per subject).
    pub train: TrainConfig,
    /// Output folder for recordings, models, plots and the report.
    pub out: PathBuf,
    /// Draw the per-subject timelines and loss curves.
    pub plots: bool,
}

/// One policy's headline figures on one subject.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Figures {
    /// Accuracy (%).
    pub accuracy: f64,
    /// TPR (%).
    pub tpr: f64,
    /// TNR (%).
    pub tnr: f64,
    /// Share of time assisted by the policy (%).
    pub assist_pct_model: f64,
}

impl From<&Metrics> for Figures {
    fn from(m: &Metrics) -> Self {
        Figures {
            accuracy: m.accuracy,
            tpr: m.tpr,
            tnr: m.tnr,
            assist_pct_model: m.assist_pct_model,
        }
    }
}

/// One subject's run.
#[derive(Debug, Clone, Serialize)]
pub struct SubjectResult {
    /// Preset subject.
    pub subject: u32,
    /// Demonstration curve.
    pub train_curve: String,
    /// Test curve.
    pub test_curve: String,
    /// Seeds of the demonstration and the test recording.
    pub demo_seed: u64,
    /// See `demo_seed`.
    pub test_seed: u64,
    /// Training seed of the LSTM.
    pub train_seed: u64,
    /// Training windows.
    pub train_windows: usize,
    /// Test windows.
    pub test_windows: usize,
    /// Share of test windows the therapist assisted (%).
    pub assist_pct_label: f64,
    /// Final training loss.
    pub final_loss: f32,
    /// Training wall time (s).
    pub train_seconds: f64,
    /// The LSTM's full figures on the test recording.
    pub lstm: Metrics,
    /// Threshold baseline.
    pub threshold: Metrics,
    /// Its θ (mm).
    pub theta_mm: f32,
    /// Logistic baseline.
    pub logistic: Metrics,
    /// Logistic regression on the window of e, v, is_track.
    pub window_logistic: Metrics,
}

/// A subject left out, and why.
#[derive(Debug, Clone, Serialize)]
pub struct Skipped {
    /// Preset subject.
    pub subject: u32,
    /// Demonstration curve.
    pub train_curve: String,
    /// Test curve.
    pub test_curve: String,
    /// Why.
    pub reason: String,
}

/// Mean and range of accuracy, TPR, TNR over the subjects for one policy.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PolicySummary {
    /// Accuracy (%).
    pub accuracy: Spread,
    /// TPR (%).
    pub tpr: Spread,
    /// TNR (%).
    pub tnr: Spread,
}

impl PolicySummary {
    fn of(ms: &[&Metrics]) -> Self {
        let f = |g: fn(&Metrics) -> f64| Spread::of(&ms.iter().map(|m| g(m)).collect::<Vec<_>>());
        PolicySummary {
            accuracy: f(|m| m.accuracy),
            tpr: f(|m| m.tpr),
            tnr: f(|m| m.tnr),
        }
    }
}

/// Whether the project's targets were met.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Targets {
    /// Mean LSTM accuracy ≥ 95 %.
    pub mean_accuracy_ge_95: bool,
    /// Worst subject ≥ 90 %.
    pub worst_subject_ge_90: bool,
    /// LSTM mean accuracy ≥ 5 points above both baselines' means.
    pub lstm_5_points_above_baselines: bool,
    /// LSTM mean minus the better baseline's mean (points).
    pub margin_points: f64,
}

/// The whole experiment.
#[derive(Debug, Clone, Serialize)]
pub struct ImitationReport {
    /// Settings as run.
    pub subjects: Vec<SubjectResult>,
    /// Subjects that could not be run (a one-class demonstration, or a failure, with its message).
    pub skipped: Vec<Skipped>,
    /// "Never assist" over subjects (the accuracy floor set by how rarely the therapist assists).
    pub majority: PolicySummary,
    /// LSTM over subjects.
    pub lstm: PolicySummary,
    /// Threshold baseline over subjects.
    pub threshold: PolicySummary,
    /// Logistic baseline over subjects.
    pub logistic: PolicySummary,
    /// Window logistic baseline over subjects.
    pub window_logistic: PolicySummary,
    /// The paper's figures.
    pub paper: PaperFigures,
    /// The targets.
    pub targets: Targets,
    /// Epochs, hidden size, seconds, seed, therapist.
    pub settings: serde_json::Value,
}

fn sim(
    curve: &str,
    subject: u32,
    cfg: &ImitationConfig,
    seconds: f64,
    seed: u64,
) -> anyhow::Result<(SimSpec, Vec<Row>)> {
    let cs = CurveSpec::named(curve);
    let spec = SimSpec {
        curve: sim_cli::load_curve(&cs)?,
        curve_label: cs.label(),
        subject,
        therapist: cfg.therapist.clone(),
        assist_returning: cfg.assist_returning,
        seconds,
        seed,
        rate_hz: cfg.train.rate_hz as f64,
    };
    let rows = sim_cli::simulate_rows(&spec)?;
    Ok((spec, rows))
}

/// Runs one subject; files go under `dir`.
fn run_subject(
    cfg: &ImitationConfig,
    subject: u32,
    dir: &Path,
    log: &mut dyn FnMut(&str),
) -> anyhow::Result<Result<SubjectResult, Skipped>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let train_curve = CURVES[((subject as usize) + CURVES.len() - 1) % CURVES.len()];
    let test_curve = CURVES[subject as usize % CURVES.len()];
    let demo_seed = cfg.seed.wrapping_mul(1000).wrapping_add(2 * subject as u64);
    let test_seed = demo_seed + 1;
    let train_seed = cfg.seed.wrapping_add(subject as u64);

    let demo_path = dir.join("demo.csv");
    let test_path = dir.join("test.csv");
    let (spec, rows) = sim(train_curve, subject, cfg, cfg.seconds, demo_seed)?;
    sim_cli::write_recording(&demo_path, &rows, &sim_cli::sidecar(&spec, &rows))?;
    let (spec, rows) = sim(test_curve, subject, cfg, cfg.test_seconds, test_seed)?;
    sim_cli::write_recording(&test_path, &rows, &sim_cli::sidecar(&spec, &rows))?;

    let window = cfg.train.window;
    let ds = match train::load_files(std::slice::from_ref(&demo_path), window) {
        Ok(ds) => ds,
        Err(e @ DataError::OneClass { .. }) => {
            let reason = format!(
                "the therapist's labels in the {} s demonstration are one class: {e}",
                cfg.seconds
            );
            log(&format!(
                "subject {subject}: {train_curve} → {test_curve}: SKIPPED ({reason})"
            ));
            return Ok(Err(Skipped {
                subject,
                train_curve: train_curve.into(),
                test_curve: test_curve.into(),
                reason,
            }));
        }
        Err(e) => {
            return Err(e).with_context(|| {
                format!("subject {subject}: demonstration {}", demo_path.display())
            })
        }
    };
    let tcfg = TrainConfig {
        seed: train_seed,
        ..cfg.train.clone()
    };
    let started = Instant::now();
    let outcome =
        train::train(&ds, &tcfg).with_context(|| format!("subject {subject}: training"))?;
    let train_seconds = started.elapsed().as_secs_f64();
    let model_path = dir.join("model.onnx");
    model::write_onnx(&model_path, &outcome.weights, &outcome.meta)?;
    if cfg.plots {
        crate::plot::write_loss_png(&dir.join("loss.png"), &outcome.losses, &outcome.val_losses)?;
    }
    let policy = iart_infer::load_policy(&model_path, Backend::Tract)?;

    let train_set = EvalSet::load(std::slice::from_ref(&demo_path), window)?;
    let test_set = EvalSet::load(std::slice::from_ref(&test_path), window)?;
    let baselines = Baselines::fit(&train_set);
    let ev = evaluate(policy.as_ref(), &test_set, Some((&baselines, "train")))?;
    let b = ev.baselines.as_ref().context("baselines missing")?;
    if cfg.plots {
        let title = format!("subject {subject}: trained on {train_curve}, tested on {test_curve}");
        write_timeline_png(
            &dir.join("timeline.png"),
            &Timeline {
                title: &title,
                set: &test_set,
                labels: &ev.labels,
                predictions: &ev.predictions,
                probabilities: &ev.probabilities,
            },
            1400,
        )?;
    }
    let r = SubjectResult {
        subject,
        train_curve: train_curve.into(),
        test_curve: test_curve.into(),
        demo_seed,
        test_seed,
        train_seed,
        train_windows: ds.len(),
        test_windows: test_set.len(),
        assist_pct_label: ev.metrics.assist_pct_label,
        final_loss: outcome.losses.last().copied().unwrap_or(f32::NAN),
        train_seconds,
        lstm: ev.metrics,
        threshold: b.threshold.metrics,
        theta_mm: baselines.threshold.theta_mm,
        logistic: b.logistic.metrics,
        window_logistic: b.window_logistic.metrics,
    };
    log(&format!(
        "subject {subject}: {train_curve} → {test_curve}: LSTM {}% (TPR {}, TNR {}), threshold {}%, logistic {}%, {:.0} s training",
        fmt_pct(r.lstm.accuracy),
        fmt_pct(r.lstm.tpr),
        fmt_pct(r.lstm.tnr),
        fmt_pct(r.threshold.accuracy),
        fmt_pct(r.logistic.accuracy),
        train_seconds
    ));
    Ok(Ok(r))
}

/// Runs the experiment, writing everything under `cfg.out` (`report.md`, `summary.json`, `s<i>/…`).
pub fn run_imitation(
    cfg: &ImitationConfig,
    log: &mut dyn FnMut(&str),
) -> anyhow::Result<ImitationReport> {
    if cfg.subjects.is_empty() {
        anyhow::bail!("no subjects to run");
    }
    std::fs::create_dir_all(&cfg.out).with_context(|| format!("creating {}", cfg.out.display()))?;
    let mut results = Vec::new();
    let mut skipped = Vec::new();
    for &s in &cfg.subjects {
        match run_subject(cfg, s, &cfg.out.join(format!("s{s}")), log) {
            Ok(Ok(r)) => results.push(r),
            Ok(Err(k)) => skipped.push(k),
            // One subject's failure (e.g. a model the writer refuses) must not cost the others' runs.
            Err(e) => {
                let k = (s as usize + CURVES.len() - 1) % CURVES.len();
                let reason = format!("failed: {e:#}");
                log(&format!("subject {s}: {reason}"));
                skipped.push(Skipped {
                    subject: s,
                    train_curve: CURVES[k].into(),
                    test_curve: CURVES[(k + 1) % CURVES.len()].into(),
                    reason,
                });
            }
        }
    }
    if results.is_empty() {
        anyhow::bail!(
            "every subject was skipped: {}",
            skipped
                .iter()
                .map(|k| k.reason.as_str())
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
    let summ = |f: fn(&SubjectResult) -> &Metrics| {
        PolicySummary::of(&results.iter().map(f).collect::<Vec<_>>())
    };
    let lstm = summ(|r| &r.lstm);
    let threshold = summ(|r| &r.threshold);
    let logistic = summ(|r| &r.logistic);
    let window_logistic = summ(|r| &r.window_logistic);
    // "Never assist" scored on each test recording: what accuracy is worth when the therapist rarely assists.
    let majority: Vec<Metrics> = results
        .iter()
        .map(|r| {
            let c = &r.lstm.confusion;
            Confusion {
                tp: 0,
                fn_: c.tp + c.fn_,
                fp: 0,
                tn: c.tn + c.fp,
            }
            .metrics()
        })
        .collect();
    let margin = lstm.accuracy.mean - threshold.accuracy.mean.max(logistic.accuracy.mean);
    let report = ImitationReport {
        targets: Targets {
            mean_accuracy_ge_95: lstm.accuracy.mean >= 95.0,
            worst_subject_ge_90: lstm.accuracy.min >= 90.0,
            lstm_5_points_above_baselines: margin >= 5.0,
            margin_points: margin,
        },
        subjects: results,
        skipped,
        majority: PolicySummary::of(&majority.iter().collect::<Vec<_>>()),
        lstm,
        threshold,
        logistic,
        window_logistic,
        paper: PAPER,
        settings: serde_json::json!({
            "subjects": cfg.subjects,
            "therapist": cfg.therapist,
            "assist_returning": cfg.assist_returning,
            "demo_seconds": cfg.seconds,
            "test_seconds": cfg.test_seconds,
            "seed": cfg.seed,
            "epochs": cfg.train.epochs,
            "hidden": cfg.train.hidden,
            "batch": cfg.train.batch,
            "lr": cfg.train.lr,
            "window": cfg.train.window,
            "augment_rotation": cfg.train.augment_rotation,
            "members": cfg.train.members,
            "inputs": cfg.train.inputs.names(),
            "patience": cfg.train.patience,
        }),
    };
    let json = serde_json::to_string_pretty(&report)?;
    let p = cfg.out.join("summary.json");
    std::fs::write(&p, json + "\n").with_context(|| format!("writing {}", p.display()))?;
    let p = cfg.out.join("report.md");
    std::fs::write(&p, markdown(&report, cfg))
        .with_context(|| format!("writing {}", p.display()))?;
    Ok(report)
}

/// The summary table printed by `iart experiment imitation`.
pub fn table(r: &ImitationReport) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "{:<8} {:<10} {:<10} {:>8} {:>9} {:>8} {:>8} {:>11} {:>10}\n",
        "subject", "train", "test", "label %", "LSTM acc", "TPR", "TNR", "threshold", "logistic"
    ));
    for x in &r.subjects {
        s.push_str(&format!(
            "{:<8} {:<10} {:<10} {:>8} {:>9} {:>8} {:>8} {:>11} {:>10}\n",
            x.subject,
            x.train_curve,
            x.test_curve,
            fmt_pct(x.assist_pct_label),
            fmt_pct(x.lstm.accuracy),
            fmt_pct(x.lstm.tpr),
            fmt_pct(x.lstm.tnr),
            fmt_pct(x.threshold.accuracy),
            fmt_pct(x.logistic.accuracy)
        ));
    }
    s.push('\n');
    s.push_str(&format!(
        "{:<26} {:>9} {:>15} {:>8} {:>8}\n",
        "", "mean acc", "range", "TPR", "TNR"
    ));
    let row = |name: &str, p: &PolicySummary| {
        format!(
            "{:<26} {:>9} {:>15} {:>8} {:>8}\n",
            name,
            fmt_pct(p.accuracy.mean),
            format!("{}–{}", fmt_pct(p.accuracy.min), fmt_pct(p.accuracy.max)),
            fmt_pct(p.tpr.mean),
            fmt_pct(p.tnr.mean)
        )
    };
    s.push_str(&row("LSTM (this run)", &r.lstm));
    s.push_str(&row("threshold e > θ", &r.threshold));
    s.push_str(&row("logistic (current sample)", &r.logistic));
    s.push_str(&row("logistic (window e,v,track)", &r.window_logistic));
    s.push_str(&row("never assist", &r.majority));
    s.push_str(&format!(
        "{:<26} {:>9} {:>15} {:>8} {:>8}\n",
        "paper (RA-L 2020)",
        fmt_pct(PAPER.accuracy_mean),
        format!(
            "{}–{}",
            fmt_pct(PAPER.accuracy_min),
            fmt_pct(PAPER.accuracy_max)
        ),
        fmt_pct(PAPER.tpr),
        fmt_pct(PAPER.tnr)
    ));
    for k in &r.skipped {
        s.push_str(&format!(
            "skipped subject {} ({} → {}): {}\n",
            k.subject, k.train_curve, k.test_curve, k.reason
        ));
    }
    let t = &r.targets;
    let mark = |b: bool| if b { "met" } else { "NOT met" };
    s.push_str(&format!(
        "\ntargets: mean ≥ 95%: {}; worst subject ≥ 90%: {}; LSTM ≥ 5 points above both baselines: {} (margin {:+.2} points)\n",
        mark(t.mean_accuracy_ge_95),
        mark(t.worst_subject_ge_90),
        mark(t.lstm_5_points_above_baselines),
        t.margin_points
    ));
    s
}

fn markdown(r: &ImitationReport, cfg: &ImitationConfig) -> String {
    let mut s = String::new();
    s.push_str("# Imitation experiment (simulated)\n\n");
    s.push_str(&format!(
        "Each subject demonstrates with the `{}` therapist{} for {} s on one curve; a one-layer LSTM ({} units, \
         window {}, {} epochs, batch {}, lr {}) is trained on that demonstration alone and tested on a {} s \
         recording of the same subject on a different curve. Baselines (fitted on the same demonstration): \
         the error threshold `e > θ` with the best θ, and a logistic regression on the current sample's \
         normalised features. Base seed {}.\n\n",
        cfg.therapist,
        if cfg.assist_returning { " (assisting while returning)" } else { "" },
        cfg.seconds,
        cfg.train.hidden, cfg.train.window, cfg.train.epochs, cfg.train.batch, cfg.train.lr, cfg.test_seconds, cfg.seed
    ));
    s.push_str("## Summary\n\n```text\n");
    s.push_str(&table(r));
    s.push_str("```\n\n## Subjects\n\n");
    s.push_str("| subject | train curve | test curve | train windows | test windows | label assist % | LSTM acc | TPR | TNR | model assist % | threshold acc (θ mm) | logistic acc | final loss | train s |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for x in &r.subjects {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} ({:.2}) | {} | {:.5} | {:.1} |\n",
            x.subject,
            x.train_curve,
            x.test_curve,
            x.train_windows,
            x.test_windows,
            fmt_pct(x.assist_pct_label),
            fmt_pct(x.lstm.accuracy),
            fmt_pct(x.lstm.tpr),
            fmt_pct(x.lstm.tnr),
            fmt_pct(x.lstm.assist_pct_model),
            fmt_pct(x.threshold.accuracy),
            x.theta_mm,
            fmt_pct(x.logistic.accuracy),
            x.final_loss,
            x.train_seconds
        ));
    }
    if cfg.plots {
        s.push_str("\n## Timelines (test recordings; squares: therapist, dots: LSTM, red: disagreement)\n\n");
        for x in &r.subjects {
            s.push_str(&format!(
                "### Subject {} ({} → {})\n\n![timeline](s{}/timeline.png)\n\n![loss](s{}/loss.png)\n\n",
                x.subject, x.train_curve, x.test_curve, x.subject, x.subject
            ));
        }
    }
    s.push_str("Files per subject: `s<i>/demo.csv` (training demonstration), `s<i>/test.csv`, `s<i>/model.onnx`; \
                all figures in `summary.json`.\n");
    s
}

/// The settings of `iart experiment imitation`, as plain values (its flags are
/// [`crate::cli::experiment::ImitationArgs`]).
#[derive(Debug, Clone)]
pub struct ImitationOptions {
    /// Base seed of the simulations and the training.
    pub seed: u64,
    /// Print the figures as JSON instead of a table.
    pub json: bool,
    /// Output folder (recordings, models, plots, report.md, summary.json).
    pub out: PathBuf,
    /// Training preset (as `iart train --preset`): `generalise` (the default) or `paper`.
    pub preset: iart_train::Preset,
    /// Training epochs (default: the preset's; the paper: 400).
    pub epochs: Option<usize>,
    /// Length of each demonstration and test recording (s).
    pub seconds: f64,
    /// Preset subjects to run (the paper: all nine).
    pub subjects: Vec<u32>,
    /// LSTM units (default: the preset's; the paper: 100).
    pub hidden: Option<usize>,
    /// Simulated therapist.
    pub therapist: String,
    /// The therapist also assists while the patient returns to the start.
    pub assist_returning: bool,
    /// Worker threads for training (default: all cores).
    pub threads: Option<usize>,
    /// Skip the PNG plots.
    pub no_plots: bool,
    /// Train without the rotation augmentation (`iart train --augment-rotation`), which is on by default
    /// here as it is for the shipped default model: the paper's plain setting.
    pub no_augment_rotation: bool,
}

/// The flags' defaults.
impl Default for ImitationOptions {
    fn default() -> Self {
        ImitationOptions {
            seed: 1,
            json: false,
            out: PathBuf::from("experiments/imitation"),
            preset: iart_train::Preset::Generalise,
            epochs: None,
            seconds: 120.0,
            subjects: (1..=9).collect(),
            hidden: None,
            therapist: "history".into(),
            assist_returning: false,
            threads: None,
            no_plots: false,
            no_augment_rotation: false,
        }
    }
}

/// `iart experiment imitation`.
pub fn run_cli(a: ImitationOptions) -> anyhow::Result<()> {
    if a.out.is_file() {
        bail!("--out {} is a file; give a folder", a.out.display());
    }
    let d = a.preset.config();
    let cfg = ImitationConfig {
        subjects: a.subjects.clone(),
        seconds: a.seconds,
        test_seconds: a.seconds,
        seed: a.seed,
        therapist: a.therapist.clone(),
        assist_returning: a.assist_returning,
        train: TrainConfig {
            epochs: a.epochs.unwrap_or(d.epochs),
            hidden: a.hidden.unwrap_or(d.hidden),
            threads: a.threads.unwrap_or(d.threads),
            augment_rotation: !a.no_augment_rotation,
            ..d
        },
        out: a.out.clone(),
        plots: !a.no_plots,
    };
    super::run_cli(a.json, &a.out, |log| run_imitation(&cfg, log), table)
}
