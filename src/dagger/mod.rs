//! DAgger retraining (`iart retrain`), the paper's third phase: gathers a patient's demonstration
//! recordings (χ) and the overridden rows of their dagger recordings (χ_o), trains a new model on
//! χ ∪ χ_o with the override windows weighted by β, registers it as the next `v<N>.onnx` and promotes it.
//!
//! # Decisions
//! - **Which recordings**: every `<data>/<patient>/*.csv` with its JSON sidecar. The sidecar's `mode` says
//!   what a recording is: `demonstrate` → χ (every window, weight 1), `dagger` → χ_o (only the windows
//!   ending at an overridden row), `assist` → not training data (realtime evaluation; counted, skipped).
//!   A session still being recorded (sidecar `open`, CSV locked by a running server) is skipped; one whose
//!   server crashed (`crashed`, or `open` with the CSV unlocked) is used for its complete rows.
//!   A recording without a readable sidecar, of another patient (sidecar `patient`), or of an unknown mode
//!   is an error; so is a corrupt CSV (file, line and column named). All checks run before anything is
//!   written: bad input leaves the models directory untouched.
//! - **Overridden rows**: rows of a dagger recording whose `label` is not 0 (the patient pressed the key;
//!   the server records `source` 3 for them). Target: label 2 → 1, label 1 → 0. A window ends at each such
//!   row and takes its `window − 1` predecessors from the same recording; an override in the first
//!   `window − 1` rows has no full window and is skipped (counted in the outcome).
//! - **Reaction time** (`--reaction-s`, default [`DEFAULT_REACTION_S`]): a key press lags what it reacts
//!   to, so the first row of each run of overrides also corrects the model's decision over the
//!   `reaction_s` before it. Those preceding rows are labelled as the override, but only while the model
//!   itself was deciding (source 1) and deciding what the override reversed (assist on before an "off"
//!   press, off before an "on" press), and only within the same phase (tracking or returning) as the
//!   press: an "off" pressed as a return begins answers the return, not the assistance the model gave
//!   while the patient was still tracking. Without it the moment the model switches on wrongly is never
//!   labelled: the patient's "off" starts a reaction time later, and a model that switches on early in
//!   every return keeps doing so ([`reaction_labels`]). 0 uses the pressed rows only.
//! - **β in the loss**: the trainer's loss is `L = Σ_j w_j (p_j − y_j)² / Σ_j w_j` over a batch, and each
//!   override window has `w_j = β` (demonstration windows 1). So β multiplies the *squared* error — "β
//!   times" as the paper says, the same as repeating each override window β times. The alternative, scaling
//!   the error before squaring (`(β·(p − y))²`), would weight by β²; it is not used. The normalisation is
//!   per batch (`Σ_j w_j` of that batch), so an override window counts as β ordinary windows *of its
//!   batch*; with one batch per epoch this is exactly the global weighted MSE (tested).
//! - **Warm start** (`--warm-start`): fine-tune the patient's current model (`models/<patient>/current`, else
//!   the shipped `models/default.onnx`, which is what the server used) keeping its normalisation and size,
//!   for fewer epochs ([`WARM_EPOCHS`] by default); otherwise the configured model from fresh weights
//!   (`iart retrain --preset`, as `iart train`'s: by default a committee, one member per fold of the
//!   demonstration's and the dagger sessions' trials).
//! - **Evaluation**: the new model, loaded through the real backend (tract), is scored on the χ windows
//!   and on the χ_o windows; both go into the registry entry (`iart models show`).

pub mod cli;

use std::path::{Path, PathBuf};
use std::time::Instant;

use iart_protocol::Source;
use serde::Serialize;
use serde_json::json;
use sha2::Digest;

use crate::eval::Metrics;
use crate::registry::{Entry, Registry, RegistryError};
use iart_data::dataset::check_recording;
use iart_data::recording;
use iart_data::recording::{Ended, Recording, RecordingError, Row, SessionMode, Sidecar};
use iart_model as model;
use iart_model::{Backend, ModelError};
use iart_train as train;
use iart_train::{DataError, Dataset, TrainConfig, TrainError};

/// Default β (the paper).
pub const DEFAULT_BETA: f32 = 20.0;
/// Default reaction time (s) an override is taken to lag the decision it corrects.
pub const DEFAULT_REACTION_S: f64 = 0.3;
/// Default epochs of a warm-start fine-tune.
pub const WARM_EPOCHS: usize = 12;

/// Errors of [`retrain`]; each names the file, patient or setting.
#[derive(Debug, thiserror::Error)]
pub enum DaggerError {
    /// No recordings for the patient at all.
    #[error("no recordings for patient {patient} in {} (expected <data>/<patient>/*.csv with .json sidecars); nothing written", dir.display())]
    NoRecordings {
        /// The patient.
        patient: String,
        /// The folder looked in.
        dir: PathBuf,
    },
    /// Recordings, but no usable override.
    #[error("patient {patient}: no overridden samples to learn from ({detail}); retraining needs a dagger session in which the patient overrode the model; nothing written")]
    NoOverrides {
        /// The patient.
        patient: String,
        /// What was found.
        detail: String,
    },
    /// A recording of someone else in this patient's folder.
    #[error("{}: recording of patient {found:?} (sidecar `patient`), not {expected:?}; refusing to train {expected}'s model on it; nothing written", path.display())]
    OtherPatient {
        /// The CSV.
        path: PathBuf,
        /// The patient retrained.
        expected: String,
        /// The sidecar's patient.
        found: String,
    },
    /// The sidecar is missing or unreadable.
    #[error("{}: {message}; nothing written", path.display())]
    Sidecar {
        /// The sidecar.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A recording cannot be read or has bad rows.
    #[error("{0}; nothing written")]
    Recording(#[from] Box<RecordingError>),
    /// Windowing or the data set failed.
    #[error("{0}; nothing written")]
    Data(#[from] Box<DataError>),
    /// The training settings or the warm start do not fit.
    #[error("{0}; nothing written")]
    Train(#[from] Box<TrainError>),
    /// A setting is out of range.
    #[error("{0}; nothing written")]
    Config(String),
    /// The warm-start model cannot be read.
    #[error("warm start: {0}; nothing written")]
    WarmStart(Box<ModelError>),
    /// The registry failed.
    #[error(transparent)]
    Registry(#[from] Box<RegistryError>),
    /// The new model does not run.
    #[error("the retrained model failed: {0}")]
    Model(Box<ModelError>),
}

/// Settings of one retraining.
#[derive(Debug, Clone)]
pub struct RetrainConfig {
    /// The patient.
    pub patient: String,
    /// Folder holding `<patient>/*.csv`.
    pub data_dir: PathBuf,
    /// Folder holding `<patient>/v<N>.onnx`, `current` and `default.onnx`.
    pub models_dir: PathBuf,
    /// Weight of each override window in the loss (see the module doc).
    pub beta: f32,
    /// Fine-tune the current model instead of training from scratch.
    pub warm_start: bool,
    /// How far (s) before each run of overrides the model's decision is also taken as overridden.
    pub reaction_s: f64,
    /// Trainer settings (`hidden` ignored on a warm start).
    pub train: TrainConfig,
    /// Make the new model current.
    pub promote: bool,
}

/// One recording that was used.
#[derive(Debug, Clone, Serialize)]
pub struct UsedRecording {
    /// The CSV.
    pub path: String,
    /// Hex sha256 of the CSV.
    pub sha256: String,
    /// `demonstrate` or `dagger`.
    pub mode: SessionMode,
    /// Data rows.
    pub rows: usize,
    /// Windows taken.
    pub windows: usize,
    /// Overridden rows (dagger), or 0.
    pub overrides: usize,
    /// Overrides too early for a full window (dagger).
    pub overrides_skipped: usize,
    /// Rows before an override labelled as it by the reaction time (dagger), included in `overrides`.
    pub reaction_rows: usize,
}

/// χ ∪ χ_o for one patient, ready to train on.
#[derive(Debug, Clone)]
pub struct Gathered {
    /// The weighted windows (χ first, then χ_o).
    pub ds: Dataset,
    /// Windows of χ (the first `demo_windows` of `ds`).
    pub demo_windows: usize,
    /// Windows of χ_o (the rest).
    pub override_windows: usize,
    /// What was used.
    pub used: Vec<UsedRecording>,
    /// Assist-mode recordings seen (not training data).
    pub assist_skipped: usize,
    /// Recordings of sessions still running (sidecar `open`, CSV held by a server): skipped.
    pub in_progress_skipped: usize,
}

fn read_sidecar(csv: &Path) -> Result<Sidecar, DaggerError> {
    let path = recording::sidecar_path(csv);
    match recording::read_sidecar_file(&path) {
        Ok(side) => Ok(side),
        Err(recording::RecordingError::Sidecar { message, .. }) => Err(DaggerError::Sidecar {
            path,
            message: format!("not a recording sidecar: {message}"),
        }),
        Err(e) => Err(DaggerError::Sidecar {
            path,
            message: format!(
                "cannot read the sidecar of {} ({e}), so its patient and mode are unknown",
                csv.display()
            ),
        }),
    }
}

/// Rows of a dagger recording the patient overrode (label ≠ 0).
pub fn overridden_rows(rec: &Recording) -> Vec<usize> {
    rec.rows
        .iter()
        .enumerate()
        .filter(|(_, r)| r.label != 0)
        .map(|(k, _)| k)
        .collect()
}

/// The labels of a dagger recording's rows once each run of overrides also covers the model's decision
/// over the `reaction_s` before it (see the module doc): `labels[k]` is the row's own label, or the
/// override's for a covered row. Pure.
pub fn reaction_labels(rows: &[Row], reaction_s: f64) -> Vec<u8> {
    let mut labels: Vec<u8> = rows.iter().map(|r| r.label).collect();
    if !(reaction_s.is_finite() && reaction_s > 0.0) {
        return labels;
    }
    for k in 0..rows.len() {
        let l = rows[k].label;
        let starts_run = l != 0 && (k == 0 || rows[k - 1].label != l);
        if !starts_run {
            continue;
        }
        // The model decision this press reverses: on before an "off" (1), off before an "on" (2).
        let reversed = u8::from(l == 1);
        for j in (0..k).rev() {
            let r = &rows[j];
            let in_time = rows[k].t - r.t <= reaction_s + 1e-9;
            let same_phase = r.tracking() == rows[k].tracking();
            if !in_time
                || !same_phase
                || r.label != 0
                || r.source != Source::Model as u8
                || r.assist != reversed
            {
                break;
            }
            labels[j] = l;
        }
    }
    labels
}

/// Reads and checks every recording of `patient` and builds χ ∪ χ_o (pure apart from reading files).
pub fn gather(
    data_dir: &Path,
    patient: &str,
    window: usize,
    beta: f32,
    reaction_s: f64,
) -> Result<Gathered, DaggerError> {
    if !(beta.is_finite() && beta > 0.0) {
        return Err(DaggerError::Config(format!(
            "--beta {beta} must be finite and > 0"
        )));
    }
    if !(reaction_s.is_finite() && reaction_s >= 0.0) {
        return Err(DaggerError::Config(format!(
            "--reaction-s {reaction_s} must be finite and >= 0"
        )));
    }
    iart_data::layout::validate_patient(patient).map_err(DaggerError::Config)?;
    let paths = recording::patient_recordings(data_dir, patient)?;
    if paths.is_empty() {
        return Err(DaggerError::NoRecordings {
            patient: patient.into(),
            dir: data_dir.join(patient),
        });
    }
    let mut demos = Vec::new();
    let mut daggers = Vec::new();
    let mut assist_skipped = 0;
    let mut in_progress_skipped = 0;
    for p in &paths {
        let side = read_sidecar(p)?;
        // A session still being recorded is not data yet; one whose server crashed (`crashed`, or
        // `open` with nobody holding the CSV) is used for the rows that reached the disk.
        if side.ended == Ended::Open && recording::recording_in_progress(p) {
            in_progress_skipped += 1;
            continue;
        }
        if side.patient != patient {
            return Err(DaggerError::OtherPatient {
                path: p.clone(),
                expected: patient.into(),
                found: side.patient,
            });
        }
        let bytes = std::fs::read(p).map_err(|source| RecordingError::Io {
            path: p.clone(),
            source,
        })?;
        let sha = hex::encode(sha2::Sha256::digest(&bytes));
        let rec = recording::parse_str(p, &String::from_utf8_lossy(&bytes))?;
        match side.mode {
            SessionMode::Demonstrate => {
                check_recording(&rec, window)?;
                demos.push((rec, sha));
            }
            SessionMode::Dagger => {
                check_recording(&rec, window)?;
                daggers.push((rec, sha));
            }
            SessionMode::Assist => assist_skipped += 1,
        }
    }
    let mut ds = Dataset::new(window);
    let mut used = Vec::new();
    for (rec, sha) in &demos {
        let n = ds.push_recording(rec, 1.0)?;
        used.push(UsedRecording {
            path: rec.path.display().to_string(),
            sha256: sha.clone(),
            mode: SessionMode::Demonstrate,
            rows: rec.rows.len(),
            windows: n,
            overrides: 0,
            overrides_skipped: 0,
            reaction_rows: 0,
        });
    }
    let demo_windows = ds.len();
    let (mut total_overrides, mut total_skipped) = (0, 0);
    for (rec, sha) in &mut daggers {
        let pressed = overridden_rows(rec).len();
        let labels = reaction_labels(&rec.rows, reaction_s);
        for (row, l) in rec.rows.iter_mut().zip(labels) {
            row.label = l;
        }
        let rec = &*rec;
        let all = overridden_rows(rec);
        let ends: Vec<usize> = all.iter().copied().filter(|&k| k + 1 >= window).collect();
        total_overrides += all.len();
        total_skipped += all.len() - ends.len();
        let n = if ends.is_empty() {
            0
        } else {
            ds.windows_ending_at(rec, &ends, beta)?
        };
        used.push(UsedRecording {
            path: rec.path.display().to_string(),
            sha256: sha.clone(),
            mode: SessionMode::Dagger,
            rows: rec.rows.len(),
            windows: n,
            overrides: all.len(),
            overrides_skipped: all.len() - ends.len(),
            reaction_rows: all.len() - pressed,
        });
    }
    let override_windows = ds.len() - demo_windows;
    if override_windows == 0 {
        let detail = if daggers.is_empty() {
            format!(
                "{} recording(s): {} demonstrate, {assist_skipped} assist, {in_progress_skipped} still being recorded, no dagger session",
                paths.len(),
                demos.len()
            )
        } else {
            format!(
                "{} dagger recording(s) with {total_overrides} overridden row(s), {total_skipped} of them in the first {} rows (no full window)",
                daggers.len(),
                window - 1
            )
        };
        return Err(DaggerError::NoOverrides {
            patient: patient.into(),
            detail,
        });
    }
    ds.check_trainable()?;
    Ok(Gathered {
        ds,
        demo_windows,
        override_windows,
        used,
        assist_skipped,
        in_progress_skipped,
    })
}

/// What [`retrain`] did.
#[derive(Debug, Clone, Serialize)]
pub struct RetrainOutcome {
    /// The registered model.
    pub entry: Entry,
    /// Whether it was made current.
    pub promoted: bool,
    /// The model the warm start began from (`<patient>/vN.onnx`, `default.onnx` or the built-in
    /// default's name).
    pub parent: Option<String>,
    /// χ windows.
    pub demo_windows: usize,
    /// χ_o windows.
    pub override_windows: usize,
    /// Epochs run.
    pub epochs: usize,
    /// Final training loss.
    pub final_loss: f32,
    /// Wall time of gathering the data (s).
    pub gather_seconds: f64,
    /// Wall time of the training alone (s).
    pub train_seconds: f64,
    /// Wall time of the whole retrain (s).
    pub total_seconds: f64,
    /// The new model on χ and on χ_o.
    pub evaluation: serde_json::Value,
}

/// The model a warm start begins from: the one the server serves the patient
/// ([`iart_data::layout::resolve`]: their current model, else the models directory's default, else
/// the default built into the binary). Returns its weights, metadata and name (the new model's `parent`).
pub fn warm_start_base(
    models_dir: &Path,
    patient: &str,
) -> Result<(model::LstmWeights, model::ModelMeta, String), DaggerError> {
    use iart_data::layout::{resolve, EMBEDDED_DEFAULT};
    let r = resolve(models_dir, patient, "")
        .map_err(|m| DaggerError::Config(format!("--warm-start: {m}")))?;
    let read = if r.embedded {
        model::read_weights_bytes(&r.path, EMBEDDED_DEFAULT)
    } else {
        model::read_weights(&r.path)
    };
    let (w, meta) = read.map_err(|e| DaggerError::WarmStart(Box::new(e)))?;
    Ok((w, meta, r.name))
}

/// Retrains `cfg.patient`'s model (see the module doc). Nothing is written unless training succeeded and
/// the new model loads.
pub fn retrain(cfg: &RetrainConfig) -> Result<RetrainOutcome, DaggerError> {
    let t0 = Instant::now();
    let reg = Registry::open(&cfg.models_dir, &cfg.patient)?;
    let init = if cfg.warm_start {
        Some(warm_start_base(&cfg.models_dir, &cfg.patient)?)
    } else {
        None
    };
    let window = init
        .as_ref()
        .map(|(_, m, _)| m.window)
        .unwrap_or(cfg.train.window);
    let g = gather(
        &cfg.data_dir,
        &cfg.patient,
        window,
        cfg.beta,
        cfg.reaction_s,
    )?;
    let gather_seconds = t0.elapsed().as_secs_f64();
    let parent = init.as_ref().map(|(_, _, n)| n.clone());
    let t1 = Instant::now();
    let outcome = train::train_init(&g.ds, &cfg.train, init.map(|(w, m, _)| (w, m)))?;
    let train_seconds = t1.elapsed().as_secs_f64();

    let mut meta = outcome.meta.clone();
    meta.provenance
        .insert("trainer".into(), json!("iart retrain"));
    meta.provenance.insert(
        "dagger".into(),
        json!({
            "patient": cfg.patient,
            "beta": cfg.beta,
            "reaction_s": cfg.reaction_s,
            "loss_weighting": "override windows have sample weight beta in L = sum_j w_j (p_j - y_j)^2 / sum_j w_j (beta times the squared error)",
            "warm_start": cfg.warm_start,
            "parent": parent,
            "demo_windows": g.demo_windows,
            "override_windows": g.override_windows,
            "recordings": g.used,
        }),
    );
    let info = json!({
        "beta": cfg.beta,
        "warm_start": cfg.warm_start,
        "epochs": outcome.epochs_run,
        "final_loss": outcome.losses.last(),
        "demo_windows": g.demo_windows,
        "override_windows": g.override_windows,
        "train_seconds": train_seconds,
        "recordings": g.used.iter().map(|u| json!({"path": u.path, "mode": u.mode, "sha256": u.sha256})).collect::<Vec<_>>(),
    });
    let entry = reg.add(&outcome.weights, &meta, "retrain", parent.clone(), info)?;
    // Scored on the native engine (checked against tract as it loads): on tract this pass over every
    // training window took 0.88 s of an 11 s retrain, on the native engine 0.23 s.
    let policy = iart_infer::load_policy(&reg.path_of(&entry.file), Backend::Native)?;
    let p = policy.predict(&g.ds.windows)?;
    let thr = policy.meta().threshold;
    let labels: Vec<bool> = g.ds.targets.iter().map(|&y| y > 0.5).collect();
    let preds: Vec<bool> = p.iter().map(|&v| v > thr).collect();
    let split = g.demo_windows;
    let demo = (split > 0).then(|| Metrics::of(&labels[..split], &preds[..split]));
    let ovr = Metrics::of(&labels[split..], &preds[split..]);
    let evaluation = json!({
        "on": "training data (χ windows and χ_o windows), not held out",
        "demonstrations": demo,
        "overrides": ovr,
        "accuracy": demo.map(|m| m.accuracy),
        "override_agreement": ovr.accuracy,
    });
    reg.set_evaluation(entry.version, evaluation.clone())?;
    let entry = reg.entry(entry.version)?;
    if cfg.promote {
        reg.promote(entry.version)?;
    }
    Ok(RetrainOutcome {
        entry,
        promoted: cfg.promote,
        parent,
        demo_windows: g.demo_windows,
        override_windows: g.override_windows,
        epochs: outcome.epochs_run,
        final_loss: outcome.losses.last().copied().unwrap_or(f32::NAN),
        gather_seconds,
        train_seconds,
        total_seconds: t0.elapsed().as_secs_f64(),
        evaluation,
    })
}

impl From<RecordingError> for DaggerError {
    fn from(e: RecordingError) -> Self {
        DaggerError::Recording(Box::new(e))
    }
}

impl From<DataError> for DaggerError {
    fn from(e: DataError) -> Self {
        DaggerError::Data(Box::new(e))
    }
}

impl From<TrainError> for DaggerError {
    fn from(e: TrainError) -> Self {
        DaggerError::Train(Box::new(e))
    }
}

impl From<RegistryError> for DaggerError {
    fn from(e: RegistryError) -> Self {
        DaggerError::Registry(Box::new(e))
    }
}

impl From<ModelError> for DaggerError {
    fn from(e: ModelError) -> Self {
        DaggerError::Model(Box::new(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iart_core::features::IS_TRACK;

    /// Rows at 30 Hz from (assist, source, label) triples.
    fn rows(spec: &[(u8, u8, u8)]) -> Vec<Row> {
        spec.iter()
            .enumerate()
            .map(|(k, &(assist, source, label))| Row {
                seq: k as u32,
                t: k as f64 / 30.0,
                features: [0.0; 7],
                pos: [0.0; 3],
                label,
                p_assist: 0.5,
                assist,
                source,
            })
            .collect()
    }

    #[test]
    fn reaction_labels_cover_the_reversed_model_decision_just_before_a_press() {
        let m = Source::Model as u8;
        let o = Source::Override as u8;
        // Model off, then on for 12 rows, then the patient's "off" (label 1) for 3 rows, then model.
        let mut spec = vec![(0, m, 0); 3];
        spec.extend(vec![(1, m, 0); 12]);
        spec.extend(vec![(0, o, 1); 3]);
        spec.extend(vec![(1, m, 0); 2]);
        let r = rows(&spec);
        let l = reaction_labels(&r, 0.3);
        // 0.3 s at 30 Hz: the 9 model-on rows before the press (rows 6..15), not the earlier on rows,
        // not the model-off rows, not the rows after the run.
        let want: Vec<u8> = (0..r.len())
            .map(|k| u8::from((6..18).contains(&k)))
            .collect();
        assert_eq!(l, want);
        // No reaction time: the pressed rows only.
        assert_eq!(
            reaction_labels(&r, 0.0),
            r.iter().map(|x| x.label).collect::<Vec<_>>()
        );
        // An "on" press covers preceding model-off rows only; a warm-up row stops the walk.
        let mut spec = vec![(0, 0, 0); 2];
        spec.extend(vec![(1, m, 0); 2]);
        spec.extend(vec![(0, m, 0); 3]);
        spec.push((1, o, 2));
        let l = reaction_labels(&rows(&spec), 1.0);
        assert_eq!(l, vec![0, 0, 0, 0, 2, 2, 2, 2]);
        // An "off" pressed on the first frame of a return does not reach back into the tracking rows.
        let mut spec = vec![(1, m, 0); 12];
        spec.extend(vec![(0, o, 1); 3]);
        let mut r = rows(&spec);
        for (k, row) in r.iter_mut().enumerate() {
            row.features[IS_TRACK] = if k < 8 { 1.0 } else { 0.0 };
        }
        r[12].label = 1;
        let l = reaction_labels(&r, 0.3);
        let want: Vec<u8> = (0..r.len()).map(|k| u8::from(k >= 8)).collect();
        assert_eq!(l, want);
    }
}
