//! `iart eval`: a model against recordings, optionally with baselines, a timeline plot and JSON output.
//! Everything is checked and computed before anything is written, so bad input leaves no output behind.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;

use super::plot::{write_timeline_png, Timeline};
use super::{evaluate, table, Baselines, EvalSet};
use iart_model::Backend;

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
