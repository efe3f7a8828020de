//! `iart train`: reads recordings, trains, and writes `model.onnx` plus `model.loss.png` — both through a
//! temporary file in the output directory, fsynced and renamed only when everything succeeded and the
//! directory fsynced after ([`iart_data::layout::persist`]), so bad input or a failed run leaves nothing
//! behind and a reported success is on the disk. Adds the command line, the creation time and the training time to the
//! model's provenance. `--bench-epochs N` instead times N epochs on synthetic data (3,600 windows by
//! default) and prints seconds per epoch; `scripts/compare_train.sh` runs it next to PyTorch.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

use anyhow::{bail, Context};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use crate::eval::{metrics::fmt_pct, Baselines, Metrics};
use crate::plot;
use iart_data::dataset as data;
use iart_data::layout;
use iart_train::{
    train_with_progress, CrossValidation, Dataset, EpochStats, Inputs, Preset, TrainConfig,
};

/// Flags of `iart train`.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// Recording CSVs to train on (demonstrate sessions; DAgger rounds use `iart retrain`).
    #[arg(required_unless_present = "bench_epochs")]
    pub recordings: Vec<PathBuf>,
    /// Output model file; the loss curve goes next to it as `<name>.loss.png`.
    #[arg(long, short, required_unless_present = "bench_epochs")]
    pub out: Option<PathBuf>,
    /// Starting point for every setting below that is not given: `generalise` (the default: what carries
    /// one demonstration over to a new curve) or `paper` (the paper's LSTM 100 on all 7 features, 400
    /// epochs, one model).
    #[arg(long, value_enum, default_value = "generalise")]
    pub preset: Preset,
    /// Passes over the data (generalise: at most 150, stopped early; paper: 400).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Windows per Adam step (32).
    #[arg(long)]
    pub batch: Option<usize>,
    /// LSTM units, per committee member (generalise: 16; paper: 100).
    #[arg(long)]
    pub hidden: Option<usize>,
    /// Adam learning rate (generalise: 3e-3; paper: 1e-3).
    #[arg(long)]
    pub lr: Option<f32>,
    /// Samples per window (generalise: 60, two seconds; paper: 30).
    #[arg(long)]
    pub window: Option<usize>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Seed for the initial weights and the shuffles.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Fraction of windows (the last ones) held out for validation (one model only; a committee holds
    /// out whole trials).
    #[arg(long)]
    pub val_split: Option<f64>,
    /// Stop after this many epochs without improvement (validation loss if any, else training loss)
    /// (generalise: 15).
    #[arg(long)]
    pub patience: Option<usize>,
    /// Committee members, one per fold of the demonstration's trials (generalise: 5; paper: 1).
    #[arg(long)]
    pub members: Option<usize>,
    /// Train on every N-th window of each run, the rows between fitted by the step loss (generalise: 2;
    /// 1 = every window; counts only with the generalise preset's step loss, and at most 30 at a
    /// 60-sample window).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..))]
    pub stride: Option<u16>,
    /// Features the LSTM reads, comma-separated names or `all` (generalise: `e,v,is_track`; paper: all).
    #[arg(long, value_parser = parse_inputs)]
    pub inputs: Option<Inputs>,
    /// Assist when P(assist) > threshold (written into the model).
    #[arg(long, default_value_t = 0.5)]
    pub threshold: f32,
    /// Sample rate of the recordings (written into the model).
    #[arg(long, default_value_t = 30.0)]
    pub rate_hz: f32,
    /// Turn each window's error vector by a fresh random 3D rotation at every step, so the model ignores
    /// the direction of a deviation (only matters when `--inputs` includes ex, ey, ez).
    #[arg(long)]
    pub augment_rotation: bool,
    /// No progress bar and no summary.
    #[arg(long, short)]
    pub quiet: bool,
    /// Benchmark: train N epochs on synthetic data, print seconds per epoch, write nothing.
    #[arg(long, value_name = "N")]
    pub bench_epochs: Option<usize>,
    /// Synthetic windows for `--bench-epochs`.
    #[arg(long, default_value_t = 3600, requires = "bench_epochs")]
    pub bench_windows: usize,
}

#[derive(Parser)]
#[command(name = "iart train", no_binary_name = true)]
struct Standalone {
    #[command(flatten)]
    args: TrainArgs,
}

impl TrainArgs {
    /// Parses the flags of `iart train` (without the program and subcommand names), as tests do.
    pub fn parse_from_args<I, T>(argv: I) -> Result<Self, clap::Error>
    where
        I: IntoIterator<Item = T>,
        T: Into<std::ffi::OsString> + Clone,
    {
        Standalone::try_parse_from(argv).map(|s| s.args)
    }

    /// The library configuration these flags ask for: the preset, with every given flag over it.
    pub fn config(&self) -> TrainConfig {
        let d = self.preset.config();
        TrainConfig {
            epochs: self.epochs.unwrap_or(d.epochs),
            batch: self.batch.unwrap_or(d.batch),
            hidden: self.hidden.unwrap_or(d.hidden),
            lr: self.lr.unwrap_or(d.lr),
            threads: self.threads.unwrap_or(d.threads),
            seed: self.seed,
            val_split: self.val_split.unwrap_or(d.val_split),
            patience: self.patience.or(d.patience),
            threshold: self.threshold,
            rate_hz: self.rate_hz,
            augment_rotation: self.augment_rotation || d.augment_rotation,
            inputs: self.inputs.unwrap_or(d.inputs),
            members: self.members.unwrap_or(d.members),
            window: self.window.unwrap_or(d.window),
            step_loss_from: d.step_loss_from,
            stride: self.stride.map_or(d.stride, usize::from),
        }
    }
}

fn parse_inputs(s: &str) -> Result<Inputs, String> {
    Inputs::parse(s)
}

/// A temporary sibling of `path` (same directory, so the final rename is atomic), keeping its extension.
fn temp_sibling(path: &Path, ext: &str) -> PathBuf {
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}.{ext}", std::process::id()))
}

/// Removes the listed files when dropped unless disarmed.
struct Cleanup(Vec<PathBuf>);

impl Drop for Cleanup {
    fn drop(&mut self) {
        for p in &self.0 {
            let _ = std::fs::remove_file(p);
        }
    }
}

fn progress_bar(epochs: usize, quiet: bool) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(epochs as u64);
    let style = ProgressStyle::with_template("{bar:30} epoch {pos}/{len}  loss {msg}  ETA {eta}")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    pb.set_style(style);
    pb
}

/// `iart train`.
pub fn run_train(args: TrainArgs) -> anyhow::Result<()> {
    if let Some(n) = args.bench_epochs {
        return run_bench(&args, n);
    }
    let out = args.out.clone().context("--out is required")?;
    if args.recordings.is_empty() {
        bail!("no recordings given");
    }
    if out.is_dir() {
        bail!(
            "--out {} is a directory; give a file name such as model.onnx",
            out.display()
        );
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            bail!("output directory {} does not exist", dir.display());
        }
    }
    let cfg = args.config();
    let ds = data::load_files(&args.recordings, cfg.window)?;
    if !args.quiet {
        eprintln!(
            "iart train: {} windows ({} on) from {} recording(s), {} epochs, batch {}, hidden {}, {} thread(s)",
            ds.len(),
            ds.positives(),
            args.recordings.len(),
            cfg.epochs,
            cfg.batch,
            cfg.hidden,
            cfg.threads
        );
    }
    let pb = progress_bar(cfg.epochs, args.quiet);
    let started = Instant::now();
    let mut on_epoch = |s: &EpochStats| {
        pb.set_position(s.epoch as u64);
        pb.set_message(match s.val_loss {
            Some(v) => format!("{:.5} (val {v:.5})", s.loss),
            None => format!("{:.5}", s.loss),
        });
    };
    let mut outcome = train_with_progress(&ds, &cfg, None, &mut on_epoch)?;
    pb.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    let estimate = outcome
        .cv
        .as_ref()
        .map(|cv| estimate(&ds, cv, cfg.threshold));
    if let Some(e) = &estimate {
        outcome
            .meta
            .provenance
            .insert(ESTIMATE_KEY.into(), serde_json::to_value(e)?);
    }
    let no_estimate = estimate.is_none().then(|| NoEstimate::of(cfg.members));
    if let Some(n) = &no_estimate {
        outcome
            .meta
            .provenance
            .insert(NO_ESTIMATE_KEY.into(), json!(n.why));
    }
    let prov = &mut outcome.meta.provenance;
    prov.insert(
        "command_line".into(),
        json!(std::env::args().collect::<Vec<_>>().join(" ")),
    );
    prov.insert(
        "created_utc".into(),
        json!(iart_data::time::rfc3339_secs(SystemTime::now())),
    );
    prov.insert(
        "train_seconds".into(),
        json!((seconds * 1000.0).round() / 1000.0),
    );
    prov.insert("threads".into(), json!(cfg.threads));

    let png = plot::loss_png_path(&out);
    let tmp_model = temp_sibling(&out, "onnx");
    let tmp_png = temp_sibling(&png, "png");
    let cleanup = Cleanup(vec![tmp_model.clone(), tmp_png.clone()]);
    iart_model::write_onnx(&tmp_model, &outcome.weights, &outcome.meta)
        .with_context(|| format!("writing {}", out.display()))?;
    plot::write_loss_png(&tmp_png, &outcome.losses, &outcome.val_losses)?;
    // Durable through layout's one write: each temporary fsynced before its rename, then the directory
    // (the PNG sits beside the model, so the model's `persist` syncs both renames).
    layout::rename_synced(&tmp_png, &png).with_context(|| format!("writing {}", png.display()))?;
    layout::persist(&tmp_model, &out).with_context(|| format!("writing {}", out.display()))?;
    drop(cleanup);
    match &estimate {
        // --quiet keeps the warnings: they are what a therapist must not miss.
        Some(e) if args.quiet => e.warnings.iter().for_each(|w| eprintln!("warning: {w}")),
        Some(e) => eprint!("{}", e.report()),
        None => match &no_estimate {
            Some(n) if n.warning || !args.quiet => eprintln!(
                "{}no cross-validated estimate: {}",
                if n.warning {
                    "warning: "
                } else {
                    "iart train: "
                },
                n.why
            ),
            _ => {}
        },
    }
    if !args.quiet {
        eprintln!(
            "iart train: {} epochs in {seconds:.1} s, final loss {:.5} → {} (+ {})",
            outcome.epochs_run,
            outcome.losses.last().copied().unwrap_or(f32::NAN),
            out.display(),
            png.display()
        );
    }
    Ok(())
}

/// Fewer assisted episodes than this in a demonstration are too few to learn from.
pub const MIN_EPISODES: usize = 8;

/// How well one demonstration is likely to carry over: every window scored by the committee member
/// that did not see its trial, beside the baselines fitted the same way. Goes into the model's
/// provenance as `cv_estimate` (what `iart models show` prints).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Estimate {
    /// Folds of whole trials.
    pub folds: usize,
    /// Trials in the demonstration.
    pub trials: usize,
    /// Assisted episodes (runs of "on" windows).
    pub episodes: usize,
    /// The LSTM committee's members, out of fold.
    pub model: Metrics,
    /// Logistic regression on the window of e, v, is_track.
    pub window_logistic: Metrics,
    /// Logistic regression on the current sample.
    pub logistic: Metrics,
    /// Threshold on e.
    pub threshold: Metrics,
    /// Never assist.
    pub never: Metrics,
    /// Plain-words warnings (empty when the demonstration looks enough).
    pub warnings: Vec<String>,
}

impl Estimate {
    /// The table and warnings `iart train` prints.
    pub fn report(&self) -> String {
        let mut s = format!(
            "iart train: cross-validated estimate over {} trials in {} folds ({} assisted episodes); each \
             window scored by a model that did not see its trial:\n  {:<34} {:>9} {:>7} {:>7} {:>8}\n",
            self.trials, self.folds, self.episodes, "policy", "accuracy", "TPR", "TNR", "bal.acc"
        );
        for (name, f) in [
            ("LSTM committee (this model)", &self.model),
            ("logistic, window of e, v, is_track", &self.window_logistic),
            ("logistic, current sample", &self.logistic),
            ("threshold on e", &self.threshold),
            ("never assist", &self.never),
        ] {
            s.push_str(&format!(
                "  {:<34} {:>9} {:>7} {:>7} {:>8}\n",
                name,
                fmt_pct(f.accuracy),
                fmt_pct(f.tpr),
                fmt_pct(f.tnr),
                fmt_pct(f.balanced_accuracy)
            ));
        }
        for w in &self.warnings {
            s.push_str(&format!("warning: {w}\n"));
        }
        s
    }
}

/// Runs of "on" targets in data order.
fn episodes(targets: &[f32]) -> usize {
    let mut prev = false;
    let mut n = 0;
    for &y in targets {
        let on = y > 0.5;
        if on && !prev {
            n += 1;
        }
        prev = on;
    }
    n
}

/// The provenance key of a committee's cross-validated [`Estimate`] (`iart models show` prints it).
pub const ESTIMATE_KEY: &str = "cv_estimate";

/// The provenance key that says why a model has no cross-validated estimate (`iart models show` prints it).
pub const NO_ESTIMATE_KEY: &str = "cv_estimate_none";

/// Why a model has no cross-validated estimate, in a therapist's words, and whether that is theirs to fix.
struct NoEstimate {
    /// A warning (even with `--quiet`): the demonstration is a single trial, so record another. Not
    /// one when `--members 1` asked for a single model.
    warning: bool,
    why: &'static str,
}

impl NoEstimate {
    /// For a model trained with `members` members that came out without an estimate.
    fn of(members: usize) -> Self {
        if members > 1 {
            NoEstimate {
                warning: true,
                why: "the demonstration is a single trial (the cursor never went back to the start), so \
                      no trial could be held out to test the model on one it had not seen. Demonstrate \
                      at least two trials to learn whether one demonstration is enough (with five or \
                      more, each committee member holds out trials of its own)",
            }
        } else {
            NoEstimate {
                warning: false,
                why: "a single model (`--members 1`) holds no trials out; `--members 5` gives an estimate",
            }
        }
    }
}

/// The cross-validated [`Estimate`] of a committee trained on `ds`.
pub fn estimate(ds: &Dataset, cv: &CrossValidation, threshold: f32) -> Estimate {
    let labels: Vec<bool> = ds.targets.iter().map(|&y| y > 0.5).collect();
    let model: Vec<bool> = cv.oof.iter().map(|&p| p > threshold).collect();
    let b = Baselines::cross_validated(ds, &cv.fold_of, cv.folds);
    let fig = |preds: &[bool]| Metrics::of(&labels, preds);
    let mut e = Estimate {
        folds: cv.folds,
        trials: cv.trials,
        episodes: episodes(&ds.targets),
        model: fig(&model),
        window_logistic: fig(&b.window_logistic),
        logistic: fig(&b.logistic),
        threshold: fig(&b.threshold),
        never: fig(&vec![false; labels.len()]),
        warnings: Vec::new(),
    };
    if e.episodes < MIN_EPISODES {
        e.warnings.push(format!(
            "the demonstration has only {} assisted episode(s); {MIN_EPISODES} or more are needed to learn \
             when you step in. Record a longer demonstration.",
            e.episodes
        ));
    }
    if e.model.accuracy.is_nan() || e.model.accuracy <= e.window_logistic.accuracy {
        e.warnings.push(format!(
            "on held-out trials the model ({} %) does not beat a linear model of the same second of \
             error and speed ({} %); it may not carry over to a new curve. Record a longer or more varied \
             demonstration before deploying it.",
            fmt_pct(e.model.accuracy),
            fmt_pct(e.window_logistic.accuracy)
        ));
    }
    if e.model.accuracy.is_nan() || e.model.accuracy <= e.never.accuracy {
        e.warnings.push(format!(
            "on held-out trials the model ({} %) is no better than never assisting ({} %).",
            fmt_pct(e.model.accuracy),
            fmt_pct(e.never.accuracy)
        ));
    }
    e
}

/// `--bench-epochs N`: times N epochs on `--bench-windows` synthetic windows and prints one line:
/// `iart-train-bench windows=… s_per_epoch=<median> s_per_epoch_mean=…`.
fn run_bench(args: &TrainArgs, epochs: usize) -> anyhow::Result<()> {
    if epochs == 0 {
        bail!("--bench-epochs must be at least 1");
    }
    let ds = Dataset::synthetic(args.bench_windows, args.config().window, args.seed);
    let cfg = TrainConfig {
        epochs,
        ..args.config()
    };
    let mut marks = vec![Instant::now()];
    let mut on_epoch = |_: &EpochStats| marks.push(Instant::now());
    let out = train_with_progress(&ds, &cfg, None, &mut on_epoch)?;
    let mut per: Vec<f64> = marks
        .windows(2)
        .map(|w| (w[1] - w[0]).as_secs_f64())
        .collect();
    let mean = per.iter().sum::<f64>() / per.len() as f64;
    per.sort_by(f64::total_cmp);
    let median = per[per.len() / 2];
    println!(
        "iart-train-bench windows={} window={} batch={} hidden={} threads={} epochs={} s_per_epoch={median:.4} s_per_epoch_mean={mean:.4} final_loss={:.5}",
        ds.len(),
        ds.window,
        cfg.batch,
        cfg.hidden,
        cfg.threads,
        out.epochs_run,
        out.losses.last().copied().unwrap_or(f32::NAN)
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_parse_with_paper_defaults() {
        let a = TrainArgs::parse_from_args(["a.csv", "b.csv", "--out", "m.onnx"]).unwrap();
        assert_eq!(a.recordings.len(), 2);
        let c = a.config();
        assert_eq!(
            c,
            TrainConfig::generalising(),
            "no flag: the generalise preset"
        );
        let p = TrainArgs::parse_from_args(["a.csv", "-o", "m.onnx", "--preset", "paper"]).unwrap();
        let c = p.config();
        assert_eq!((c.epochs, c.batch, c.hidden, c.window), (400, 32, 100, 30));
        assert_eq!((c.members, c.inputs), (1, Inputs::ALL));
        let o = TrainArgs::parse_from_args([
            "a.csv", "-o", "m.onnx", "--hidden", "8", "--inputs", "e,rc",
        ])
        .unwrap()
        .config();
        assert_eq!(
            (o.hidden, o.members, o.inputs.names(), o.window),
            (8, 5, "e,rc".to_string(), 60)
        );
        let w = TrainArgs::parse_from_args(["a.csv", "-o", "m.onnx", "--window", "30"])
            .unwrap()
            .config();
        assert_eq!(
            (w.window, w.members),
            (30, 5),
            "--window overrides the preset's"
        );
        let one = TrainArgs::parse_from_args(["a.csv", "-o", "m.onnx", "--stride", "1"])
            .unwrap()
            .config();
        assert_eq!((one.stride, TrainConfig::generalising().stride), (1, 2));
        assert!(TrainArgs::parse_from_args(["a.csv", "-o", "m.onnx", "--stride", "0"]).is_err());
        assert!(
            TrainArgs::parse_from_args(["a.csv", "-o", "m.onnx", "--inputs", "speed"]).is_err()
        );
        assert!(
            TrainArgs::parse_from_args(["a.csv"]).is_err(),
            "--out required"
        );
        assert!(TrainArgs::parse_from_args(["--bench-epochs", "2"]).is_ok());
    }
}
