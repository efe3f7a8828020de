//! `iart eval` (a model against recordings, optionally with baselines, a timeline plot and JSON output)
//! and `iart experiment imitation` (the paper's first experiment on the simulator). Everything is checked
//! and computed before anything is written, so bad input leaves no output behind.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::{Args, Subcommand};

use super::experiment::{self, ImitationConfig};
use super::plot::{write_timeline_png, Timeline};
use super::{evaluate, table, Baselines, EvalSet};
use iart_model::Backend;
use iart_train::TrainConfig;

/// Flags of `iart eval`.
#[derive(Args, Debug, Clone)]
pub struct EvalArgs {
    /// The model (ONNX).
    #[arg(long, short)]
    pub model: PathBuf,
    /// Recordings to evaluate on.
    #[arg(required = true)]
    pub recordings: Vec<PathBuf>,
    /// Also score the threshold rule and the logistic regression on the current sample.
    #[arg(long)]
    pub baselines: bool,
    /// Training recordings to fit the baselines on (default: the evaluation recordings, flagged as such).
    #[arg(long, num_args = 1.., value_name = "REC.csv", requires = "baselines")]
    pub train: Vec<PathBuf>,
    /// Draw the Fig. 4 timeline to this PNG.
    #[arg(long, value_name = "PNG")]
    pub plot: Option<PathBuf>,
    /// Print the figures as one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Inference backend (`tract`, or `ort` when built with the feature).
    #[arg(long, default_value = "tract")]
    pub backend: Backend,
}

/// `iart eval`.
pub fn run_eval(args: EvalArgs) -> anyhow::Result<()> {
    let policy = iart_infer::load_policy(&args.model, args.backend)?;
    let window = policy.meta().window;
    let set = EvalSet::load(&args.recordings, window)?;
    if set.is_empty() {
        bail!("no windows of {window} samples in the recordings");
    }
    let (baselines, fitted_on) = if args.baselines {
        let train = if args.train.is_empty() {
            set.clone()
        } else {
            EvalSet::load(&args.train, window)?
        };
        if train.is_empty() {
            bail!("no training windows for the baselines");
        }
        (
            Some(Baselines::fit(&train)),
            if args.train.is_empty() {
                "eval"
            } else {
                "train"
            },
        )
    } else {
        (None, "")
    };
    let ev = evaluate(
        policy.as_ref(),
        &set,
        baselines.as_ref().map(|b| (b, fitted_on)),
    )?;
    if let Some(png) = &args.plot {
        let title = format!("{} on {}", ev.model, super::file_label(&args.recordings[0]));
        write_timeline_png(
            png,
            &Timeline {
                title: &title,
                set: &set,
                labels: &ev.labels,
                predictions: &ev.predictions,
                probabilities: &ev.probabilities,
            },
            1400,
        )?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&ev).context("serialising the figures")?
        );
    } else {
        println!(
            "model {} (threshold {}), {} recording(s), {} windows",
            ev.model,
            ev.threshold,
            ev.files.len(),
            ev.metrics.n
        );
        print!("{}", table(&ev));
        if let Some(png) = &args.plot {
            println!("timeline → {}", png.display());
        }
    }
    Ok(())
}

/// Flags of `iart experiment`.
#[derive(Args, Debug, Clone)]
pub struct ExperimentArgs {
    /// Which experiment.
    #[command(subcommand)]
    pub command: ExperimentCommand,
}

/// The experiments.
#[derive(Subcommand, Debug, Clone)]
pub enum ExperimentCommand {
    /// The paper's first experiment: imitation of the therapist on unseen curves, 9 simulated subjects.
    Imitation(ImitationArgs),
    /// DAgger: a too-often therapist's model corrected by the patient's overrides (β-weighted retraining).
    Dagger(crate::experiments::dagger::DaggerArgs),
    /// Assist-on-stop: an on-stop therapist's model, speed at assistance on against the generic therapist.
    Special(crate::experiments::special::SpecialArgs),
    /// Realtime evaluation: seven simulated subjects in closed loop through the real server and bridges.
    Realtime(crate::experiments::realtime::RealtimeArgs),
    /// Generalisation: one demonstration, a new curve, therapists and patients drawn from families.
    Generalise(crate::experiments::generalise::GeneraliseArgs),
}

/// Flags of `iart experiment imitation`.
#[derive(Args, Debug, Clone)]
pub struct ImitationArgs {
    /// Base seed of the simulations and the training.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print the figures as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Output folder (recordings, models, plots, report.md, summary.json).
    #[arg(long, default_value = "experiments/imitation")]
    pub out: PathBuf,
    /// Training preset (as `iart train --preset`): `generalise` (the default) or `paper`.
    #[arg(long, value_enum, default_value = "generalise")]
    pub preset: iart_train::Preset,
    /// Training epochs (default: the preset's; the paper: 400).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Length of each demonstration and test recording (s).
    #[arg(long, default_value_t = 120.0)]
    pub seconds: f64,
    /// Preset subjects to run, comma-separated (the paper: all nine).
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5,6,7,8,9",
          value_parser = clap::value_parser!(u32).range(1..=9))]
    pub subjects: Vec<u32>,
    /// LSTM units (default: the preset's; the paper: 100).
    #[arg(long)]
    pub hidden: Option<usize>,
    /// Simulated therapist.
    #[arg(long, default_value = "history")]
    pub therapist: String,
    /// The therapist also assists while the patient returns to the start.
    #[arg(long)]
    pub assist_returning: bool,
    /// Worker threads for training (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Train without the rotation augmentation (`iart train --augment-rotation`), which is on by default
    /// here as it is for the shipped default model: the paper's plain setting.
    #[arg(long)]
    pub no_augment_rotation: bool,
}

/// `iart experiment`.
pub fn run_experiment(args: ExperimentArgs) -> anyhow::Result<()> {
    match args.command {
        ExperimentCommand::Imitation(a) => run_imitation(a),
        ExperimentCommand::Dagger(a) => crate::experiments::dagger::run_cli(a),
        ExperimentCommand::Special(a) => crate::experiments::special::run_cli(a),
        ExperimentCommand::Realtime(a) => crate::experiments::realtime::run_cli(a),
        ExperimentCommand::Generalise(a) => crate::experiments::generalise::run_cli(a),
    }
}

fn run_imitation(a: ImitationArgs) -> anyhow::Result<()> {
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
    let quiet = a.json;
    let mut log = |m: &str| {
        if !quiet {
            eprintln!("{m}");
        }
    };
    let report = experiment::run_imitation(&cfg, &mut log)?;
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", experiment::table(&report));
        println!("report → {}", a.out.join("report.md").display());
    }
    Ok(())
}
