//! The offline LSTM trainer: recordings → labelled windows → a one-layer LSTM with a sigmoid read-out
//! trained by weighted MSE and Adam → an `iart-lstm-v1` ONNX model. The kernels are hand-written (a
//! deliberate exception to "prefer crates") and train on exactly the transform the ONNX graph applies
//! (`rc` clamp, then `(x − mean)/std`), so the exported model reproduces the trainer's own outputs.
//!
//! # Layout
//! The packed GEMM microkernels (AVX-512, AVX2+FMA, portable, chosen at run time), the cell step and the
//! vectorisable `exp`/`sigmoid`/`tanh` live in [`iart_core::kernels`] and [`iart_core::fastmath`], shared
//! with the native inference engine.
//! - [`lstm`]: forward, BPTT backward, loss, Keras-style init and Adam on preallocated workspaces.
//! - `iart_data::dataset` (its [`Dataset`] and [`Normalizer`] re-exported here): windows, targets,
//!   weights, label semantics, input checks.
//! - [`fit`]: the data-parallel mini-batch loop with early stopping.
//! - [`augment`]: the optional rotation augmentation of the error vector (`--augment-rotation`).
//! - [`committee`]: the LSTM's inputs, trials and cross-validation folds, and the committee fold.
//!
//! The library entry points are [`train`] (fresh weights) and [`train_init`] (warm start from a model,
//! keeping its normalisation — what DAgger retraining uses); both are pure apart from worker threads.

pub mod augment;
pub mod committee;
pub mod fit;
pub mod lstm;

use rand::SeedableRng;
use serde_json::{json, Map, Value};

use iart_data::dataset as data;
use iart_model::{LstmWeights, ModelMeta, N_FEATURES};

pub use self::committee::Inputs;
pub use self::fit::EpochStats;
use self::lstm::{Dims, Workspace};
pub use iart_data::dataset::{load_files, DataError, DataSource, Dataset, Normalizer};

/// Hyper-parameters of one training run; [`Default`] is the paper's setting.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainConfig {
    /// Passes over the training windows (paper: 400).
    pub epochs: usize,
    /// Windows per Adam step (paper: 32).
    pub batch: usize,
    /// LSTM units (paper: 100). Ignored on a warm start (the model's size is kept).
    pub hidden: usize,
    /// Adam learning rate (Keras default 1e-3).
    pub lr: f32,
    /// Data-parallel worker threads.
    pub threads: usize,
    /// Seeds the initial weights and the epoch shuffles.
    pub seed: u64,
    /// Fraction of windows (the last ones) held out for validation; 0 = none.
    pub val_split: f64,
    /// Early stopping after this many epochs without improvement; `None` = run every epoch.
    pub patience: Option<usize>,
    /// Decision threshold written into the model.
    pub threshold: f32,
    /// Sample rate written into the model.
    pub rate_hz: f32,
    /// Turn each window's error vector by a fresh random rotation at every step ([`augment`]).
    pub augment_rotation: bool,
    /// The features the LSTM reads ([`Inputs`]); the others get all-zero input weights. Ignored on a
    /// warm start (the model's own inputs are kept).
    pub inputs: Inputs,
    /// Committee size: with 2 or more, one member per fold of the demonstration's trials, each trained
    /// on the other folds and early-stopped on its own (with `patience`), folded into one LSTM
    /// ([`committee::fold`]); their out-of-fold outputs are the cross-validated estimate. 1 = one model.
    pub members: usize,
    /// Samples per window (the LSTM's sequence length; the paper: 30, one second at 30 Hz): what the
    /// loaders cut recordings into for this configuration (`iart train`, `iart retrain`, the
    /// experiments). [`train`] itself learns on the windows of the dataset it is given.
    pub window: usize,
    /// Also fit the read-out at every step of a window from this one (0-based) on, against the target
    /// of the row there, with the same loss as at the last step; a step has no target when its row lies
    /// in another trial than the window's last, or when the windows between the two do not follow each
    /// other row by row (DAgger's override windows, where they are not adjacent). `None`: the last step
    /// only (the paper). Fresh training only: a warm start fine-tunes on the last step.
    pub step_loss_from: Option<usize>,
    /// With the step loss, train on every `stride`-th window of each run of windows that follow each
    /// other row by row, and on the last of each run and of each trial; a window left out has its
    /// row's target fitted at a step of the next window kept, which follows it by fewer than `stride`
    /// rows. Counted only while `stride ≤ window − step_loss_from`, so that every row keeps a fitted
    /// step; 1 (and any training without the step loss) trains on every window.
    pub stride: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            epochs: 400,
            batch: 32,
            hidden: 100,
            lr: 1e-3,
            threads: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1),
            seed: 0,
            val_split: 0.0,
            patience: None,
            threshold: 0.5,
            rate_hz: 30.0,
            augment_rotation: false,
            inputs: Inputs::ALL,
            members: 1,
            window: 30,
            step_loss_from: None,
            stride: 1,
        }
    }
}

/// Named training settings: `iart train --preset`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    // The variants' doc comments are `--preset`'s help text: plain words, no rustdoc links.
    /// The default: a committee of small LSTMs on e, v and is_track over two-second windows, which
    /// carries over from one demonstration to a new curve.
    Generalise,
    /// The paper's configuration: all 7 features, one LSTM of 100 units, one-second windows, 400
    /// epochs.
    Paper,
}

impl Preset {
    /// The configuration of the preset.
    pub fn config(self) -> TrainConfig {
        match self {
            Preset::Generalise => TrainConfig::generalising(),
            Preset::Paper => TrainConfig::default(),
        }
    }
}

impl TrainConfig {
    /// The default of `iart train`: the LSTM reads the error's magnitude, the speed and the phase
    /// ([`Inputs::MAGNITUDES`]) over the last two seconds (a therapist who waits for the patient to
    /// correct has decided on more than one), a committee of small LSTMs, one per fold of the
    /// demonstration's trials, each early-stopped on its held-out trials, folded into one graph; the
    /// read-out fitted at every step of the window's second half, on every second window. Chosen by
    /// the measurements in the README (the generalisation experiment's selection seeds).
    pub fn generalising() -> TrainConfig {
        TrainConfig {
            epochs: 150,
            hidden: 16,
            lr: 3e-3,
            patience: Some(15),
            inputs: Inputs::MAGNITUDES,
            members: 5,
            window: 60,
            step_loss_from: Some(30),
            stride: STRIDE,
            ..TrainConfig::default()
        }
    }
}

/// [`TrainConfig::generalising`]'s stride: every second window, the rows of those left out fitted by
/// the step loss of the next (the README has the measurements).
const STRIDE: usize = 2;

/// The first step the step loss fits, if it fits any: [`TrainConfig::step_loss_from`] on a fresh
/// training whose window has a step between it and the last.
fn step_loss_from(cfg: &TrainConfig, window: usize, warm: bool) -> Option<usize> {
    cfg.step_loss_from
        .filter(|&f| !warm && f < window.saturating_sub(1))
}

/// The step targets of [`TrainConfig::step_loss_from`] (`n × window`, `trials` each window's trial from
/// [`committee::trial_ids`]): at step `t` of window `k`, the
/// target of window `k − (window − 1 − t)`, whose last row is that step's row, when the windows between
/// the two follow each other row by row (each is the one before moved on by a row: a recording's
/// windows do, β-weighted override windows only where they are adjacent) and the two are of the same
/// trial; NaN otherwise.
fn step_targets(ds: &Dataset, runs: &[usize], trials: &[usize]) -> Vec<f32> {
    let t_len = ds.window;
    let mut st = vec![f32::NAN; ds.len() * t_len];
    for (k, &run) in runs.iter().enumerate() {
        for t in 0..t_len {
            let back = t_len - 1 - t;
            if back <= run && trials[k - back] == trials[k] {
                st[k * t_len + t] = ds.targets[k - back];
            }
        }
    }
    st
}

/// For every window, how many windows before it follow each other row by row up to it (each the one
/// before moved on by a row, within one recording): 0 where a run starts.
fn runs(ds: &Dataset) -> Vec<usize> {
    let wl = ds.window * N_FEATURES;
    let mut runs = Vec::with_capacity(ds.len());
    let mut start = 0usize;
    for n in ds.sources.iter().map(|s| s.windows) {
        let mut run = 0usize;
        for k in start..start + n {
            let follows = k > start
                && ds.windows[k * wl..(k + 1) * wl - N_FEATURES]
                    == ds.windows[(k - 1) * wl + N_FEATURES..k * wl];
            run = if follows { run + 1 } else { 0 };
            runs.push(run);
        }
        start += n;
    }
    runs
}

/// The stride [`TrainConfig::stride`] asks for, where it counts: with the step loss from `from` on
/// windows of `window` samples, at most `window − from`; otherwise 1.
fn stride_of(cfg: &TrainConfig, window: usize, from: Option<usize>) -> usize {
    from.map_or(1, |f| cfg.stride.clamp(1, window - f))
}

/// Whether window `k` is trained on at `stride` ([`TrainConfig::stride`]): every `stride`-th of its run
/// (`runs` from [`runs`]), and the last of its run and of its trial.
fn kept(k: usize, stride: usize, runs: &[usize], trials: &[usize]) -> bool {
    let ends_run = runs.get(k + 1).is_none_or(|&r| r == 0) || trials[k + 1] != trials[k];
    runs[k].is_multiple_of(stride) || ends_run
}

/// Out-of-fold outputs of a committee: each window scored by the member that did not see its trial.
#[derive(Debug, Clone, PartialEq)]
pub struct CrossValidation {
    /// Folds (members) actually used (fewer than asked when the demonstration has fewer trials).
    pub folds: usize,
    /// Trials in the demonstration.
    pub trials: usize,
    /// The fold of every window.
    pub fold_of: Vec<usize>,
    /// P(assist) of every window from the member that held its fold out.
    pub oof: Vec<f32>,
}

/// A trained model and how training went.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOutcome {
    /// The weights in ONNX layout (`Wb` = trained bias, `Rb` = 0).
    pub weights: LstmWeights,
    /// Window, rate, threshold, normalisation and provenance, ready for `model::write_onnx`.
    pub meta: ModelMeta,
    /// Training loss per epoch.
    pub losses: Vec<f32>,
    /// Validation loss per epoch (empty without `val_split`).
    pub val_losses: Vec<f32>,
    /// Epochs actually run (by the first member of a committee).
    pub epochs_run: usize,
    /// The committee's out-of-fold outputs (`None` for a single model or a warm start).
    pub cv: Option<CrossValidation>,
}

/// Errors of [`train`] / [`train_init`].
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The data set is unusable.
    #[error(transparent)]
    Data(#[from] DataError),
    /// A setting is out of range or a warm start does not fit the data.
    #[error("invalid training setting: {0}")]
    Config(String),
}

/// Trains fresh weights (Keras init seeded by `cfg.seed`) on `ds`.
pub fn train(ds: &Dataset, cfg: &TrainConfig) -> Result<TrainOutcome, TrainError> {
    train_with_progress(ds, cfg, None, &mut |_| {})
}

/// As [`train`], but `init = Some((weights, meta))` (e.g. from `model::read_weights`) starts from those
/// weights and keeps the model's normalisation (`rc_max`, mean, std) and hidden size; `None` is [`train`].
pub fn train_init(
    ds: &Dataset,
    cfg: &TrainConfig,
    init: Option<(LstmWeights, ModelMeta)>,
) -> Result<TrainOutcome, TrainError> {
    train_with_progress(ds, cfg, init, &mut |_| {})
}

/// The flat trainer parameters of ONNX-layout weights (`b = Wb + Rb`).
pub fn params_from_weights(w: &LstmWeights) -> Result<Vec<f32>, TrainError> {
    w.check_sizes().map_err(TrainError::Config)?;
    let h = w.hidden;
    let mut p = Vec::with_capacity(
        Dims {
            hidden: h,
            input: w.input,
            steps: 1,
        }
        .n_params(),
    );
    p.extend_from_slice(&w.w);
    p.extend_from_slice(&w.r);
    p.extend((0..4 * h).map(|k| w.b[k] + w.b[4 * h + k]));
    p.extend_from_slice(&w.w_out);
    p.push(w.b_out);
    Ok(p)
}

/// ONNX-layout weights of flat trainer parameters (`Wb = b`, `Rb = 0`).
pub fn weights_from_params(d: Dims, p: &[f32]) -> LstmWeights {
    let g = lstm::Grads::of(d, p);
    let mut b = g.b.to_vec();
    b.resize(8 * d.hidden, 0.0);
    LstmWeights {
        hidden: d.hidden,
        input: d.input,
        w: g.w.to_vec(),
        r: g.r.to_vec(),
        b,
        w_out: g.w_out.to_vec(),
        b_out: g.b_out,
    }
}

/// The trainer's own forward pass on raw windows (`n × window × 7`, rc may be +inf): normalise as the
/// graph does, run the LSTM kernels, return `n` probabilities. The ONNX export must agree with this.
pub fn predict(
    weights: &LstmWeights,
    norm: &Normalizer,
    window: usize,
    raw: &[f32],
) -> Result<Vec<f32>, TrainError> {
    let p = params_from_weights(weights)?;
    let wl = window * N_FEATURES;
    if window == 0 || !raw.len().is_multiple_of(wl) {
        return Err(TrainError::Config(format!(
            "{} floats is not a whole number of {window}×7 windows",
            raw.len()
        )));
    }
    let x = norm.apply(raw);
    let n = raw.len() / wl;
    let d = Dims {
        hidden: weights.hidden,
        input: weights.input,
        steps: window,
    };
    let idx: Vec<usize> = (0..n).collect();
    Ok(forward_windows(&p, d, &x, &idx))
}

/// The outputs of `params` on the normalised windows `idx` of `x`, in that order (chunks of at most 256).
fn forward_windows(params: &[f32], dims: Dims, x: &[f32], idx: &[usize]) -> Vec<f32> {
    let mut ws = Workspace::new(dims, idx.len().clamp(1, 256));
    let mut out = Vec::with_capacity(idx.len());
    for chunk in idx.chunks(ws.capacity()) {
        ws.load(x, chunk);
        out.extend_from_slice(lstm::forward(params, &mut ws, chunk.len()));
    }
    out
}

fn check_config(cfg: &TrainConfig, n: usize) -> Result<(), TrainError> {
    let bad = |m: String| Err(TrainError::Config(m));
    if cfg.epochs == 0 {
        return bad("epochs must be at least 1".into());
    }
    if cfg.batch == 0 {
        return bad("batch must be at least 1".into());
    }
    if cfg.hidden == 0 {
        return bad("hidden must be at least 1".into());
    }
    if cfg.threads == 0 {
        return bad("threads must be at least 1".into());
    }
    if !(cfg.lr.is_finite() && cfg.lr > 0.0) {
        return bad(format!("learning rate {} must be finite and > 0", cfg.lr));
    }
    if !(0.0..1.0).contains(&cfg.val_split) {
        return bad(format!("val-split {} must be in [0, 1)", cfg.val_split));
    }
    if !(cfg.threshold > 0.0 && cfg.threshold < 1.0) {
        return bad(format!("threshold {} must be in (0, 1)", cfg.threshold));
    }
    if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0) {
        return bad(format!("rate {} Hz must be finite and > 0", cfg.rate_hz));
    }
    if cfg.patience == Some(0) {
        return bad("patience must be at least 1".into());
    }
    if cfg.members == 0 {
        return bad("members must be at least 1".into());
    }
    if cfg.members > 1 && cfg.val_split > 0.0 {
        return bad(format!(
            "a committee of {} members early-stops each member on the whole trials it did not train on, \
             so a validation split ({}) has nothing left to hold out: leave it out, or train one model \
             (members = 1) to hold out the last windows instead",
            cfg.members, cfg.val_split
        ));
    }
    let (train_idx, val_idx) = data::split_indices(n, cfg.val_split);
    if train_idx.is_empty() || (cfg.val_split > 0.0 && val_idx.is_empty()) {
        return bad(format!(
            "val-split {} of {n} windows leaves an empty training or validation set",
            cfg.val_split
        ));
    }
    Ok(())
}

/// The general entry point: optional warm start and a callback after every epoch.
pub fn train_with_progress(
    ds: &Dataset,
    cfg: &TrainConfig,
    init: Option<(LstmWeights, ModelMeta)>,
    progress: &mut dyn FnMut(&EpochStats),
) -> Result<TrainOutcome, TrainError> {
    ds.check_trainable()?;
    check_config(cfg, ds.len())?;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(cfg.seed);
    let warm = init.is_some();
    let (norm, hidden, mut params) = match init {
        Some((w, meta)) => {
            if meta.window != ds.window {
                return Err(TrainError::Config(format!(
                    "warm-start model has a window of {} samples, the data {}",
                    meta.window, ds.window
                )));
            }
            if w.input != N_FEATURES {
                return Err(TrainError::Config(format!(
                    "warm-start model has {} inputs, expected 7",
                    w.input
                )));
            }
            let p = params_from_weights(&w)?;
            (Normalizer::from_meta(&meta), w.hidden, p)
        }
        None => {
            let d = Dims {
                hidden: cfg.hidden,
                input: N_FEATURES,
                steps: ds.window,
            };
            (
                Normalizer::fit(ds),
                cfg.hidden,
                lstm::init_params(d, &mut rng),
            )
        }
    };
    let norm = match (cfg.augment_rotation, warm) {
        (false, _) => norm,
        (true, false) => augment::isotropic(&norm),
        (true, true) if augment::is_isotropic(&norm) => norm,
        (true, true) => {
            return Err(TrainError::Config(
                "rotation augmentation needs the warm-start model's error normalisation to be \
                 isotropic (a model trained with --augment-rotation); train from scratch instead"
                    .into(),
            ))
        }
    };
    let dims = Dims {
        hidden,
        input: N_FEATURES,
        steps: ds.window,
    };
    let inputs = if warm {
        Inputs::of_weights(&weights_from_params(dims, &params))
    } else {
        cfg.inputs
    };
    let mut x = norm.apply(&ds.windows);
    inputs.blank(&mut x);
    let settings = fit::FitSettings {
        dims,
        epochs: cfg.epochs,
        batch: cfg.batch,
        lr: cfg.lr,
        threads: cfg.threads,
        patience: cfg.patience,
    };
    let rotate_seed = |seed: u64| cfg.augment_rotation.then_some(seed);
    // The demonstration's trials: the committee's folds and the step loss's boundaries.
    let per_recording: Vec<usize> = ds.sources.iter().map(|s| s.windows).collect();
    let trials = committee::trial_ids(&ds.windows, ds.window, &per_recording);
    let step_from = step_loss_from(cfg, ds.window, warm);
    // The windows' runs, only where the step loss needs them (its targets and the stride).
    let runs = step_from.map(|_| runs(ds));
    let step_targets = runs.as_ref().map(|r| step_targets(ds, r, &trials));
    let stride = stride_of(cfg, ds.window, step_from);
    let thin = |idx: Vec<usize>| -> Vec<usize> {
        match (stride, &runs) {
            (s, Some(runs)) if s > 1 => idx
                .into_iter()
                .filter(|&k| kept(k, s, runs, &trials))
                .collect(),
            _ => idx,
        }
    };
    let committee = !warm && cfg.members > 1;
    let (mut weights, report, cv, member_epochs) = if committee {
        let (fold_of, k) = committee::trial_folds(&trials, cfg.members);
        let n_trials = trials.last().map_or(0, |t| t + 1);
        // One member per fold: trained on the other folds' trials, stopped on its own. With one trial
        // only (k = 1) the member trains on everything and nothing is held out. The members train side
        // by side, one worker each (a 16-unit LSTM gains less from splitting a batch than from running
        // alone), so a member's weights do not depend on which worker ran it.
        let member_settings = fit::FitSettings {
            threads: (cfg.threads / k).max(1),
            ..settings
        };
        let train_member = |f: usize, progress: &mut dyn FnMut(&EpochStats)| {
            let (train_idx, val_idx): (Vec<usize>, Vec<usize>) = if k > 1 {
                (0..ds.len()).partition(|&i| fold_of[i] != f)
            } else {
                ((0..ds.len()).collect(), Vec::new())
            };
            let train_idx = thin(train_idx);
            let seed = cfg.seed.wrapping_add(0x9E37_79B9 * f as u64);
            let mut mrng = rand_pcg::Pcg64::seed_from_u64(seed);
            let mut p = lstm::init_params(dims, &mut mrng);
            let fd = fit::FitData {
                x: &x,
                targets: &ds.targets,
                weights: &ds.weights,
                train: &train_idx,
                val: &val_idx,
                rotate_seed: rotate_seed(seed),
                steps: step_from.zip(step_targets.as_deref()),
            };
            let r = fit::fit(&mut p, &fd, &member_settings, &mut mrng, progress);
            let oof = forward_windows(&p, dims, &x, &val_idx);
            (p, r, val_idx, oof)
        };
        type Trained = (usize, (Vec<f32>, fit::FitReport, Vec<usize>, Vec<f32>));
        let next = std::sync::atomic::AtomicUsize::new(1);
        let drain = |out: &mut Vec<Trained>| loop {
            let f = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if f >= k {
                break;
            }
            out.push((f, train_member(f, &mut |_| {})));
        };
        let mut done = std::thread::scope(|scope| {
            let handles: Vec<_> = (1..cfg.threads.min(k))
                .map(|_| {
                    scope.spawn(|| {
                        let mut out = Vec::new();
                        drain(&mut out);
                        out
                    })
                })
                .collect();
            // This thread trains member 0, the one the progress callback follows, then helps.
            let mut out = vec![(0, train_member(0, &mut *progress))];
            drain(&mut out);
            for h in handles {
                out.extend(h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)));
            }
            out
        });
        done.sort_by_key(|(f, _)| *f);
        let mut members = Vec::with_capacity(k);
        let mut first_report = None;
        let mut member_epochs = Vec::with_capacity(k);
        let mut oof = vec![f32::NAN; ds.len()];
        for (_, (p, r, val_idx, scores)) in done {
            for (&i, pi) in val_idx.iter().zip(scores) {
                oof[i] = pi;
            }
            member_epochs.push(r.best_epoch.unwrap_or(r.epochs_run));
            first_report.get_or_insert(r);
            members.push(weights_from_params(dims, &p));
        }
        let folded = committee::fold(&members).map_err(TrainError::Config)?;
        let cv = (k > 1).then_some(CrossValidation {
            folds: k,
            trials: n_trials,
            fold_of,
            oof,
        });
        let report = first_report.expect("at least one member");
        (folded, report, cv, member_epochs)
    } else {
        let (train_idx, val_idx) = data::split_indices(ds.len(), cfg.val_split);
        let train_idx = thin(train_idx);
        let fd = fit::FitData {
            x: &x,
            targets: &ds.targets,
            weights: &ds.weights,
            train: &train_idx,
            val: &val_idx,
            rotate_seed: rotate_seed(cfg.seed),
            steps: step_from.zip(step_targets.as_deref()),
        };
        let report = fit::fit(&mut params, &fd, &settings, &mut rng, progress);
        let epochs = vec![report.best_epoch.unwrap_or(report.epochs_run)];
        (weights_from_params(dims, &params), report, None, epochs)
    };
    inputs.mask_weights(&mut weights);

    let mut meta = ModelMeta::paper_defaults(weights.hidden, norm.rc_max);
    meta.window = ds.window;
    meta.rate_hz = cfg.rate_hz;
    meta.threshold = cfg.threshold;
    norm.write_meta(&mut meta);
    meta.provenance = provenance(ds, cfg, &report, weights.hidden, warm);
    meta.provenance
        .insert("inputs".into(), json!(inputs.names()));
    meta.provenance
        .insert("members".into(), json!(member_epochs.len()));
    meta.provenance
        .insert("member_hidden".into(), json!(hidden));
    meta.provenance
        .insert("member_epochs".into(), json!(member_epochs));
    if let Some(cv) = &cv {
        meta.provenance.insert("cv_folds".into(), json!(cv.folds));
        meta.provenance.insert("trials".into(), json!(cv.trials));
    }
    Ok(TrainOutcome {
        weights,
        meta,
        losses: report.losses,
        val_losses: report.val_losses,
        epochs_run: report.epochs_run,
        cv,
    })
}

fn provenance(
    ds: &Dataset,
    cfg: &TrainConfig,
    r: &fit::FitReport,
    hidden: usize,
    warm: bool,
) -> Map<String, Value> {
    let step_from = step_loss_from(cfg, ds.window, warm);
    let data: Vec<Value> = ds
        .sources
        .iter()
        .map(|s| {
            json!({
                "file": s.path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
                "path": s.path.display().to_string(),
                "sha256": s.sha256,
                "rows": s.rows,
                "windows": s.windows,
                "weight": s.weight,
            })
        })
        .collect();
    let v = json!({
        "trainer": "iart train",
        "iart_version": env!("CARGO_PKG_VERSION"),
        "data": data,
        "rows": ds.sources.iter().map(|s| s.rows).sum::<usize>(),
        "windows": ds.len(),
        "positive_windows": ds.positives(),
        "epochs_requested": cfg.epochs,
        "epochs_run": r.epochs_run,
        "best_epoch": r.best_epoch,
        "final_loss": r.losses.last(),
        "final_val_loss": r.val_losses.last(),
        "loss": "weighted MSE: sum_i w_i (p_i - y_i)^2 / sum_i w_i",
        "optimizer": {"name": "adam", "lr": cfg.lr, "beta1": 0.9, "beta2": 0.999, "epsilon": 1e-7},
        "batch": cfg.batch,
        "hidden": hidden,
        "seed": cfg.seed,
        "val_split": cfg.val_split,
        "augment_rotation": cfg.augment_rotation,
        "patience": cfg.patience,
        // The first step whose output is fitted besides the last (none on a warm start).
        "step_loss_from": step_from,
        // Every how many windows of a run were trained on (1: all).
        "stride": stride_of(cfg, ds.window, step_from),
        "warm_start": warm,
    });
    match v {
        Value::Object(m) => m,
        _ => unreachable!("json! object"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iart_data::recording::{Recording, Row};
    use std::path::PathBuf;

    /// `n` rows whose error is the row's number, labelled on when it is a multiple of 3; the cursor
    /// returns over `ret`.
    fn counting_rows(n: usize, ret: std::ops::Range<usize>) -> Vec<Row> {
        (0..n)
            .map(|k| Row {
                seq: k as u32,
                t: k as f64 / 30.0,
                features: [
                    0.0,
                    0.0,
                    0.0,
                    k as f32,
                    50.0,
                    10.0,
                    if ret.contains(&k) { 0.0 } else { 1.0 },
                ],
                pos: [0.0; 3],
                label: if k % 3 == 0 { 2 } else { 1 },
                p_assist: f32::NAN,
                assist: 0,
                source: 2,
            })
            .collect()
    }

    fn recording(name: &str, rows: Vec<Row>) -> Recording {
        Recording {
            path: PathBuf::from(name),
            rows,
            torn_tail: false,
        }
    }

    #[test]
    fn step_targets_are_each_steps_own_row_and_none_across_a_trial_a_recording_or_a_gap() {
        let (rows, rec) = (counting_rows, recording);
        let w = 4;
        let mut ds = Dataset::new(w);
        ds.push_recording(&rec("a.csv", rows(12, 6..8)), 1.0)
            .unwrap();
        ds.push_recording(&rec("b.csv", rows(6, 0..0)), 1.0)
            .unwrap();
        // Override windows as DAgger adds them: two adjacent, then one after a gap.
        ds.windows_ending_at(&rec("c.csv", rows(12, 0..0)), &[5, 6, 9], 20.0)
            .unwrap();
        let per_recording: Vec<usize> = ds.sources.iter().map(|s| s.windows).collect();
        let st = step_targets(
            &ds,
            &runs(&ds),
            &committee::trial_ids(&ds.windows, w, &per_recording),
        );
        assert_eq!(st.len(), ds.len() * w);
        // (recording, last row) of every window, in order. Recording a's second trial starts at row 8,
        // the first tracking row after its return.
        let ends: Vec<(usize, usize)> = (3..12)
            .map(|r| (0, r))
            .chain((3..6).map(|r| (1, r)))
            .chain([5, 6, 9].map(|r| (2, r)))
            .collect();
        let trial = |rec: usize, r: usize| if rec == 0 { usize::from(r >= 8) } else { 0 };
        let mut with_target = 0;
        for (k, &(src, last)) in ends.iter().enumerate() {
            for t in 0..w {
                let back = w - 1 - t;
                let r = last as isize - back as isize;
                let follows = (1..=back).all(|i| k >= i && ends[k - i] == (src, last - i));
                let want = (follows && trial(src, r as usize) == trial(src, last))
                    .then(|| f32::from(u8::from(r % 3 == 0)));
                let got = st[k * w + t];
                assert_eq!(
                    (!got.is_nan()).then_some(got),
                    want,
                    "window {k}, step {t} (recording {src}, row {r})"
                );
                with_target += usize::from(want.is_some());
            }
        }
        // Not vacuous: both earlier steps with a target and without one occur.
        assert!(with_target > ends.len() && with_target < ends.len() * w);
    }

    /// A learnable toy task: assist is on when the error magnitude `e` was large over the window's end.
    pub(crate) fn toy_dataset(n_rows: usize, window: usize, seed: u64) -> Dataset {
        use rand::Rng;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let mut e = 0.0f32;
        let rows: Vec<Row> = (0..n_rows)
            .map(|k| {
                e = (0.9 * e + rng.random_range(-1.0f32..1.0)).clamp(-3.0, 3.0);
                let mag = e.abs() * 10.0;
                Row {
                    seq: k as u32,
                    t: k as f64 / 30.0,
                    features: [
                        e,
                        -e,
                        0.5 * e,
                        mag,
                        if k % 7 == 0 {
                            f32::INFINITY
                        } else {
                            40.0 + (k % 13) as f32
                        },
                        rng.random_range(0.0..30.0),
                        1.0,
                    ],
                    pos: [0.0; 3],
                    label: if mag > 12.0 { 2 } else { 1 },
                    p_assist: f32::NAN,
                    assist: 0,
                    source: 2,
                }
            })
            .collect();
        let mut ds = Dataset::new(window);
        ds.push_recording(
            &Recording {
                path: PathBuf::from("toy.csv"),
                rows,
                torn_tail: false,
            },
            1.0,
        )
        .unwrap();
        ds
    }

    /// The toy task in trials: 45 tracking rows then 15 returning rows (never assisted), repeated.
    fn toy_trials(n_rows: usize, window: usize, seed: u64) -> Dataset {
        let mut ds = toy_dataset(n_rows, window, seed);
        let wl = window * N_FEATURES;
        // Rewrite is_track of every sample from its row index (window k covers rows k..k+window).
        let n = ds.len();
        for k in 0..n {
            for t in 0..window {
                let row = k + t;
                let tracking = row % 60 < 45;
                ds.windows[k * wl + t * N_FEATURES + 6] = if tracking { 1.0 } else { 0.0 };
                if t == window - 1 && !tracking {
                    ds.targets[k] = 0.0;
                }
            }
        }
        ds
    }

    #[test]
    fn a_committee_holds_out_whole_trials_and_scores_every_window_once_out_of_fold() {
        let ds = toy_trials(600, 6, 11);
        let cfg = TrainConfig {
            members: 3,
            inputs: Inputs::MAGNITUDES,
            patience: Some(3),
            ..small_cfg()
        };
        let out = train(&ds, &cfg).unwrap();
        let cv = out.cv.as_ref().expect("several trials: cross-validated");
        assert_eq!(cv.folds, 3);
        assert!(cv.trials >= 9, "{} trials", cv.trials);
        assert_eq!(cv.oof.len(), ds.len());
        assert!(cv.oof.iter().all(|p| p.is_finite()), "every window scored");
        let trials = committee::trial_ids(&ds.windows, 6, &[ds.len()]);
        for (i, &f) in cv.fold_of.iter().enumerate() {
            assert_eq!(f, trials[i] % 3, "whole trials per fold");
        }
        assert_eq!(out.weights.hidden, 3 * cfg.hidden);
        assert_eq!(out.meta.hidden, 3 * cfg.hidden);
        assert_eq!(Inputs::of_weights(&out.weights), Inputs::MAGNITUDES);
        // The held-out figures are informative: the toy rule is learnable from e.
        let acc = cv
            .oof
            .iter()
            .zip(&ds.targets)
            .filter(|(p, y)| (**p > 0.5) == (**y > 0.5))
            .count() as f64
            / ds.len() as f64;
        assert!(acc > 0.8, "out-of-fold accuracy {acc}");
        let again = train(&ds, &cfg).unwrap();
        assert_eq!(out.weights, again.weights, "deterministic");
        assert!(
            matches!(
                train(
                    &ds,
                    &TrainConfig {
                        val_split: 0.2,
                        ..cfg.clone()
                    }
                ),
                Err(TrainError::Config(_))
            ),
            "a committee holds out trials itself"
        );
    }

    #[test]
    fn a_committee_trains_the_same_members_on_one_worker_as_on_two() {
        let ds = toy_trials(400, 6, 13);
        let cfg = TrainConfig {
            members: 3,
            inputs: Inputs::MAGNITUDES,
            epochs: 6,
            ..small_cfg()
        };
        let two = train(
            &ds,
            &TrainConfig {
                threads: 2,
                ..cfg.clone()
            },
        )
        .unwrap();
        let one = train(&ds, &TrainConfig { threads: 1, ..cfg }).unwrap();
        assert_eq!(one.weights, two.weights);
        assert_eq!(one.cv.unwrap().oof, two.cv.unwrap().oof);
    }

    #[test]
    fn the_exported_committee_ignores_the_error_direction_and_the_curvature() {
        let ds = toy_trials(400, 6, 12);
        let cfg = TrainConfig {
            members: 2,
            inputs: Inputs::MAGNITUDES,
            epochs: 5,
            ..small_cfg()
        };
        let out = train(&ds, &cfg).unwrap();
        let norm = Normalizer::from_meta(&out.meta);
        let a: Vec<f32> = (0..20).flat_map(|i| ds.window_at(i).to_vec()).collect();
        let mut b = a.clone();
        for s in b.chunks_exact_mut(N_FEATURES) {
            s[0] = -s[0] + 40.0;
            s[2] = 3.0;
            s[4] = f32::INFINITY;
        }
        assert_eq!(
            predict(&out.weights, &norm, 6, &a).unwrap(),
            predict(&out.weights, &norm, 6, &b).unwrap()
        );
    }

    fn small_cfg() -> TrainConfig {
        TrainConfig {
            epochs: 30,
            batch: 16,
            hidden: 8,
            lr: 1e-2,
            threads: 2,
            seed: 5,
            ..TrainConfig::default()
        }
    }

    #[test]
    fn a_stride_leaves_out_only_windows_whose_row_a_kept_window_fits_at_a_step_loss_step() {
        let (w, from) = (6, 2);
        let mut ds = Dataset::new(w);
        ds.push_recording(&recording("a.csv", counting_rows(40, 15..19)), 1.0)
            .unwrap();
        ds.push_recording(&recording("b.csv", counting_rows(9, 0..0)), 1.0)
            .unwrap();
        ds.windows_ending_at(
            &recording("c.csv", counting_rows(30, 0..0)),
            &[8, 9, 10, 20],
            20.0,
        )
        .unwrap();
        let per_recording: Vec<usize> = ds.sources.iter().map(|s| s.windows).collect();
        let trials = committee::trial_ids(&ds.windows, w, &per_recording);
        let runs = runs(&ds);
        let st = step_targets(&ds, &runs, &trials);
        let cfg = |stride| TrainConfig {
            step_loss_from: Some(from),
            stride,
            ..TrainConfig::default()
        };
        // At most window − from: the oldest step fitted is then the one just after the kept window before.
        assert_eq!(stride_of(&cfg(9), w, Some(from)), w - from);
        assert_eq!(stride_of(&cfg(3), w, None), 1);
        let mut counts = Vec::new();
        for stride in 1..=w - from {
            let keep: Vec<usize> = (0..ds.len())
                .filter(|&k| kept(k, stride, &runs, &trials))
                .collect();
            for k in 0..ds.len() {
                let fitted = keep.iter().any(|&j| {
                    j >= k
                        && j - k <= w - 1 - from
                        && st[j * w + (w - 1 - (j - k))] == ds.targets[k]
                });
                assert!(
                    fitted,
                    "stride {stride}: window {k}'s row is fitted nowhere"
                );
            }
            // The lone override window and the last of each recording and trial are kept.
            for k in [ds.len() - 1, ds.len() - 2, per_recording[0] - 1] {
                assert!(keep.contains(&k), "stride {stride}: {k} left out");
            }
            counts.push(keep.len());
        }
        assert_eq!(counts[0], ds.len());
        assert!(
            counts.windows(2).all(|c| c[1] < c[0]),
            "a longer stride keeps fewer windows: {counts:?}"
        );
        assert!(counts[1] <= ds.len() / 2 + 6, "{counts:?} of {}", ds.len());
    }

    #[test]
    fn a_stride_changes_the_model_only_with_the_step_loss_and_says_so() {
        let ds = toy_dataset(400, 6, 1);
        let with = |from: Option<usize>, stride: usize| {
            train(
                &ds,
                &TrainConfig {
                    step_loss_from: from,
                    stride,
                    ..small_cfg()
                },
            )
            .unwrap()
        };
        let (all, thinned) = (with(Some(2), 1), with(Some(2), 2));
        assert_ne!(all.weights, thinned.weights);
        assert_eq!(all.meta.provenance["stride"], json!(1));
        assert_eq!(thinned.meta.provenance["stride"], json!(2));
        // Without the step loss a left-out window's row would be fitted nowhere: every window trains.
        let (plain, plain_stride) = (with(None, 1), with(None, 2));
        assert_eq!(plain.weights, plain_stride.weights);
        assert_eq!(plain_stride.meta.provenance["stride"], json!(1));
    }

    #[test]
    fn training_reduces_the_loss_and_is_reproducible() {
        let ds = toy_dataset(400, 6, 1);
        let a = train(&ds, &small_cfg()).unwrap();
        assert_eq!(a.losses.len(), 30);
        assert!(a.losses[29] < 0.6 * a.losses[0], "{:?}", a.losses);
        let b = train(&ds, &small_cfg()).unwrap();
        assert_eq!(
            a.weights, b.weights,
            "same seed, same threads → same weights"
        );
        let c = train(
            &ds,
            &TrainConfig {
                seed: 6,
                ..small_cfg()
            },
        )
        .unwrap();
        assert_ne!(a.weights, c.weights);
        assert_eq!(a.meta.window, 6);
        assert_eq!(a.meta.provenance["windows"], json!(ds.len()));
        assert_eq!(a.meta.provenance["epochs_run"], json!(30));
    }

    #[test]
    fn the_step_loss_changes_the_model_only_when_a_step_before_the_last_is_fitted_and_says_so() {
        let ds = toy_dataset(400, 6, 1);
        let with = |from: Option<usize>| {
            train(
                &ds,
                &TrainConfig {
                    step_loss_from: from,
                    ..small_cfg()
                },
            )
            .unwrap()
        };
        let plain = with(None);
        let steps = with(Some(2));
        assert_ne!(plain.weights, steps.weights);
        assert_eq!(steps.meta.provenance["step_loss_from"], json!(2));
        assert_eq!(plain.meta.provenance["step_loss_from"], json!(null));
        // From the last step (window 6: step 5) on there is nothing besides the last step to fit.
        let last = with(Some(5));
        assert_eq!(last.weights, plain.weights);
        assert_eq!(last.meta.provenance["step_loss_from"], json!(null));
    }

    #[test]
    fn one_thread_and_two_threads_train_the_same_model_up_to_rounding() {
        let ds = toy_dataset(200, 5, 2);
        let cfg = TrainConfig {
            epochs: 3,
            ..small_cfg()
        };
        let one = train(
            &ds,
            &TrainConfig {
                threads: 1,
                ..cfg.clone()
            },
        )
        .unwrap();
        let two = train(&ds, &TrainConfig { threads: 2, ..cfg }).unwrap();
        let max_diff = one
            .weights
            .w
            .iter()
            .zip(&two.weights.w)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(max_diff < 1e-4, "{max_diff}");
        assert!((one.losses[2] - two.losses[2]).abs() < 1e-4);
    }

    #[test]
    fn early_stopping_stops_and_keeps_the_best_epoch() {
        let ds = toy_dataset(300, 5, 3);
        // A huge learning rate makes the validation loss wander, so patience 2 fires early.
        let cfg = TrainConfig {
            epochs: 200,
            lr: 0.5,
            val_split: 0.3,
            patience: Some(2),
            ..small_cfg()
        };
        let out = train(&ds, &cfg).unwrap();
        assert!(out.epochs_run < 200, "ran {}", out.epochs_run);
        let best = out.meta.provenance["best_epoch"].as_u64().unwrap() as usize;
        let min = out.val_losses.iter().cloned().fold(f32::INFINITY, f32::min);
        assert_eq!(out.val_losses[best - 1], min);
        // The kept weights are the best epoch's: re-evaluating them gives the best validation loss.
        let norm = Normalizer::from_meta(&out.meta);
        let (_, val) = data::split_indices(ds.len(), 0.3);
        let raw: Vec<f32> = val.iter().flat_map(|&i| ds.window_at(i).to_vec()).collect();
        let p = predict(&out.weights, &norm, 5, &raw).unwrap();
        let mse = val
            .iter()
            .zip(&p)
            .map(|(&i, p)| (p - ds.targets[i]).powi(2))
            .sum::<f32>()
            / val.len() as f32;
        assert!((mse - min).abs() < 1e-5, "{mse} vs {min}");
    }

    #[test]
    fn warm_start_keeps_normalisation_and_continues_from_the_weights() {
        let ds = toy_dataset(300, 5, 4);
        let first = train(
            &ds,
            &TrainConfig {
                epochs: 10,
                ..small_cfg()
            },
        )
        .unwrap();
        let mut other = toy_dataset(300, 5, 9);
        other.weights.iter_mut().for_each(|w| *w = 20.0);
        let cfg = TrainConfig {
            epochs: 1,
            lr: 1e-6,
            ..small_cfg()
        };
        let again = train_init(
            &other,
            &cfg,
            Some((first.weights.clone(), first.meta.clone())),
        )
        .unwrap();
        assert_eq!(again.meta.mean, first.meta.mean);
        assert_eq!(again.meta.rc_max, first.meta.rc_max);
        let moved = again
            .weights
            .w
            .iter()
            .zip(&first.weights.w)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(moved > 0.0 && moved < 1e-4, "{moved}");
        let wrong = TrainConfig { ..cfg };
        let short = toy_dataset(100, 4, 1);
        assert!(train_init(&short, &wrong, Some((first.weights, first.meta))).is_err());
    }

    #[test]
    fn bad_settings_are_rejected() {
        let ds = toy_dataset(100, 5, 1);
        for cfg in [
            TrainConfig {
                epochs: 0,
                ..small_cfg()
            },
            TrainConfig {
                batch: 0,
                ..small_cfg()
            },
            TrainConfig {
                val_split: 1.0,
                ..small_cfg()
            },
            TrainConfig {
                val_split: 0.001,
                ..small_cfg()
            },
            TrainConfig {
                lr: f32::NAN,
                ..small_cfg()
            },
            TrainConfig {
                threshold: 1.0,
                ..small_cfg()
            },
            TrainConfig {
                patience: Some(0),
                ..small_cfg()
            },
            TrainConfig {
                members: 0,
                ..small_cfg()
            },
        ] {
            assert!(
                matches!(train(&ds, &cfg), Err(TrainError::Config(_))),
                "{cfg:?}"
            );
        }
    }

    #[test]
    fn a_validation_split_on_a_committee_is_refused_with_the_two_ways_out() {
        let ds = toy_dataset(100, 5, 1);
        let cfg = TrainConfig {
            members: 3,
            val_split: 0.2,
            ..small_cfg()
        };
        match train(&ds, &cfg) {
            Err(TrainError::Config(m)) => assert!(
                m.contains("committee of 3")
                    && m.contains("leave it out")
                    && m.contains("members = 1"),
                "{m}"
            ),
            other => panic!("{other:?}"),
        }
        let one = TrainConfig { members: 1, ..cfg };
        assert!(train(&ds, &one).is_ok());
    }

    #[test]
    fn weights_round_trip_through_params_with_folded_bias() {
        let d = Dims {
            hidden: 3,
            input: 7,
            steps: 2,
        };
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let p = lstm::init_params(d, &mut rng);
        let w = weights_from_params(d, &p);
        assert!(w.check_sizes().is_ok());
        assert_eq!(params_from_weights(&w).unwrap(), p);
        let mut w2 = w.clone();
        w2.b[12 + 1] = 0.25; // Rb
        assert_eq!(
            params_from_weights(&w2).unwrap()[d.off_b() + 1],
            p[d.off_b() + 1] + 0.25
        );
    }
}
