//! `iart models list|show|promote|rollback --patient P`: the therapist's view of a patient's models.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};

use super::{Entry, Registry};
use iart_model as model;

/// Flags of `iart models`.
#[derive(Args, Debug, Clone)]
pub struct ModelsArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: ModelsCommand,
}

/// Flags every `iart models` command takes.
#[derive(Args, Debug, Clone)]
pub struct PatientArgs {
    /// The patient id.
    #[arg(long)]
    pub patient: String,
    /// The models directory.
    #[arg(long, default_value = "models")]
    pub models: PathBuf,
}

/// The `iart models` commands.
#[derive(Subcommand, Debug, Clone)]
pub enum ModelsCommand {
    /// List the patient's models, marking the current one.
    List(PatientArgs),
    /// Print a model's metadata and evaluation (default: the current model).
    Show {
        #[command(flatten)]
        p: PatientArgs,
        /// Version `N` of `v<N>.onnx`.
        #[arg(long)]
        version: Option<u32>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Make version N current (refused when its file does not load).
    Promote {
        #[command(flatten)]
        p: PatientArgs,
        /// Version `N` of `v<N>.onnx`.
        version: u32,
    },
    /// Make the previously current model current again.
    Rollback(PatientArgs),
}

fn version_of(file: &str) -> Option<u32> {
    file.strip_prefix('v')?.strip_suffix(".onnx")?.parse().ok()
}

/// One line of `iart models list`.
pub fn list_line(e: &Entry, current: Option<&str>) -> String {
    let mark = if current == Some(e.file.as_str()) {
        "*"
    } else {
        " "
    };
    let beta = e
        .info
        .get("beta")
        .map(|b| format!(" β={b}"))
        .unwrap_or_default();
    let warm = match e.info.get("warm_start") {
        Some(serde_json::Value::Bool(true)) => " warm-start",
        _ => "",
    };
    let acc = e
        .evaluation
        .as_ref()
        .and_then(|v| v.get("accuracy"))
        .and_then(|v| v.as_f64())
        .map(|a| format!(" accuracy {a:.2}%"))
        .unwrap_or_default();
    format!(
        "{mark} {:<10} {:<8}{beta}{warm}{acc}  sha256 {}",
        e.file,
        e.kind,
        &e.sha256[..12.min(e.sha256.len())]
    )
}

/// `iart models`.
pub fn run_models(args: ModelsArgs) -> anyhow::Result<()> {
    match args.command {
        ModelsCommand::List(p) => {
            let reg = Registry::open(&p.models, &p.patient)?;
            let m = reg.manifest()?;
            let current = reg.current()?;
            if m.models.is_empty() {
                println!(
                    "patient {}: no registered models in {}",
                    p.patient,
                    reg.dir().display()
                );
            }
            for e in &m.models {
                println!("{}", list_line(e, current.as_deref()));
            }
            if let Some(c) = &current {
                if !m.models.iter().any(|e| &e.file == c) {
                    println!("current: {c} (not in the manifest)");
                }
            }
            Ok(())
        }
        ModelsCommand::Show { p, version, json } => {
            let reg = Registry::open(&p.models, &p.patient)?;
            let version = match version {
                Some(v) => v,
                None => {
                    let c = reg
                        .current()?
                        .with_context(|| format!("patient {} has no current model", p.patient))?;
                    version_of(&c)
                        .with_context(|| format!("current model {c} is not a registry version"))?
                }
            };
            let e = reg.entry(version)?;
            let path = reg.path_of(&e.file);
            let meta = model::read_meta(&path)?;
            let current = reg.current()?;
            if json {
                let v = serde_json::json!({
                    "entry": e,
                    "current": current.as_deref() == Some(e.file.as_str()),
                    "meta": {
                        "window": meta.window, "rate_hz": meta.rate_hz, "threshold": meta.threshold,
                        "rc_max": meta.rc_max, "features": meta.features, "mean": meta.mean, "std": meta.std,
                        "hidden": meta.hidden, "provenance": meta.provenance,
                    },
                });
                println!("{}", serde_json::to_string_pretty(&v)?);
            } else {
                println!("{}", path.display());
                println!("{}", list_line(&e, current.as_deref()));
                println!(
                    "window {} samples at {} Hz, threshold {}, hidden {}, rc_max {}",
                    meta.window, meta.rate_hz, meta.threshold, meta.hidden, meta.rc_max
                );
                println!("features {}", meta.features.join(","));
                if let Some(inputs) = meta.provenance.get("inputs").and_then(|v| v.as_str()) {
                    println!("the LSTM reads {inputs}");
                }
                println!("mean {:?}\nstd  {:?}", meta.mean, meta.std);
                match meta.provenance.get(crate::cli::train::ESTIMATE_KEY) {
                    Some(cv) => {
                        let acc = |k: &str| cv[k]["accuracy"].as_f64().unwrap_or(f64::NAN);
                        println!(
                            "cross-validated on its demonstration ({} trials, {} folds, {} assisted episodes): \
                             model {:.2} %, window logistic {:.2} %, never assist {:.2} %",
                            cv["trials"], cv["folds"], cv["episodes"],
                            acc("model"), acc("window_logistic"), acc("never")
                        );
                        for w in cv["warnings"].as_array().into_iter().flatten() {
                            println!("warning: {}", w.as_str().unwrap_or_default());
                        }
                    }
                    None => match meta
                        .provenance
                        .get(crate::cli::train::NO_ESTIMATE_KEY)
                        .and_then(|v| v.as_str())
                    {
                        Some(why) => println!("cross-validated estimate: none: {why}"),
                        None => {
                            println!("cross-validated estimate: none (a single model or a retrain)")
                        }
                    },
                }
                if let Some(parent) = &e.parent {
                    println!("parent {parent}");
                }
                println!("info {}", serde_json::to_string_pretty(&e.info)?);
                match &e.evaluation {
                    Some(ev) => println!("evaluation {}", serde_json::to_string_pretty(ev)?),
                    None => println!("evaluation: none recorded"),
                }
                println!(
                    "provenance {}",
                    serde_json::to_string_pretty(&meta.provenance)?
                );
            }
            Ok(())
        }
        ModelsCommand::Promote { p, version } => {
            let reg = Registry::open(&p.models, &p.patient)?;
            let e = reg.promote(version)?;
            println!("patient {}: current → {}", p.patient, e.file);
            Ok(())
        }
        ModelsCommand::Rollback(p) => {
            let reg = Registry::open(&p.models, &p.patient)?;
            let e = reg.rollback()?;
            println!("patient {}: rolled back, current → {}", p.patient, e.file);
            Ok(())
        }
    }
}
