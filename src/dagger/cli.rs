//! `iart retrain --patient P [--beta 20] [--warm-start] [--preset generalise|paper] [--data DIR]
//! [--models DIR] [--epochs N]`.

use std::path::PathBuf;

use clap::Args;

use super::{retrain, RetrainConfig, DEFAULT_BETA, DEFAULT_REACTION_S, WARM_EPOCHS};
use iart_train::{Preset, TrainConfig};

/// Flags of `iart retrain`.
#[derive(Args, Debug, Clone)]
pub struct RetrainArgs {
    /// The patient whose recordings (`<data>/<patient>/`) and models (`<models>/<patient>/`) are used.
    #[arg(long)]
    pub patient: String,
    /// Weight of each overridden window in the loss (β times its squared error).
    #[arg(long, default_value_t = DEFAULT_BETA)]
    pub beta: f32,
    /// Fine-tune the model that served the patient instead of training from scratch: their current
    /// model, else the models directory's `default.onnx`, else the default built into the binary.
    #[arg(long)]
    pub warm_start: bool,
    /// The patient's reaction time (s): the model's decision over this long before each run of
    /// overrides is taken as overridden too (0: only the pressed rows).
    #[arg(long, default_value_t = DEFAULT_REACTION_S)]
    pub reaction_s: f64,
    /// The recordings directory.
    #[arg(long, default_value = "data")]
    pub data: PathBuf,
    /// The models directory.
    #[arg(long, default_value = "models")]
    pub models: PathBuf,
    /// Training settings, as `iart train --preset`: `generalise` (the default) or `paper`. From scratch
    /// the preset's model is trained (a committee for `generalise`); a warm start keeps the model's size
    /// and inputs and takes the preset's learning rate and batch.
    #[arg(long, value_enum, default_value = "generalise")]
    pub preset: Preset,
    /// Epochs (default: 12 with --warm-start, else the preset's: generalise 150, stopped early; paper 400).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// LSTM units when training from scratch, per committee member (default: the preset's).
    #[arg(long)]
    pub hidden: Option<usize>,
    /// Adam learning rate (default: the preset's).
    #[arg(long)]
    pub lr: Option<f32>,
    /// Windows per Adam step (default: the preset's, 32).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Seed of the initial weights and the shuffles.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Register the model without making it current.
    #[arg(long)]
    pub no_promote: bool,
    /// Print the outcome as JSON.
    #[arg(long)]
    pub json: bool,
}

impl RetrainArgs {
    /// The library settings of these flags.
    pub fn config(&self) -> RetrainConfig {
        let d = self.preset.config();
        RetrainConfig {
            patient: self.patient.clone(),
            data_dir: self.data.clone(),
            models_dir: self.models.clone(),
            beta: self.beta,
            warm_start: self.warm_start,
            reaction_s: self.reaction_s,
            train: TrainConfig {
                epochs: self.epochs.unwrap_or(if self.warm_start {
                    WARM_EPOCHS
                } else {
                    d.epochs
                }),
                batch: self.batch.unwrap_or(d.batch),
                hidden: self.hidden.unwrap_or(d.hidden),
                lr: self.lr.unwrap_or(d.lr),
                threads: self.threads.unwrap_or(d.threads),
                seed: self.seed,
                ..d
            },
            promote: !self.no_promote,
        }
    }
}

/// `iart retrain`.
pub fn run_retrain(args: RetrainArgs) -> anyhow::Result<()> {
    let out = retrain(&args.config())?;
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
        return Ok(());
    }
    println!(
        "patient {}: {} ({}, β = {}, {} demonstration + {} override windows, {} epochs, final loss {:.5})",
        args.patient,
        out.entry.file,
        match &out.parent {
            Some(p) => format!("warm start from {p}"),
            None => "from scratch".into(),
        },
        args.beta,
        out.demo_windows,
        out.override_windows,
        out.epochs,
        out.final_loss
    );
    let f = |k: &str| {
        out.evaluation
            .get(k)
            .and_then(|v| v.as_f64())
            .map(|v| format!("{v:.2}%"))
            .unwrap_or("—".into())
    };
    println!(
        "  agreement on demonstrations {}, on overrides {}",
        f("accuracy"),
        f("override_agreement")
    );
    println!(
        "  time: {:.2} s total ({:.2} s reading, {:.2} s training)",
        out.total_seconds, out.gather_seconds, out.train_seconds
    );
    println!(
        "  {}",
        if out.promoted {
            format!("current → {}", out.entry.file)
        } else {
            "registered, not promoted (--no-promote)".into()
        }
    );
    Ok(())
}
