//! `iart curves` (list the library, export a curve as CSV) and `iart simulate` (a simulated demonstration
//! written as a recording): flag parsing and validation only; the work is in [`super`].

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use iart_core::curves::{self, DEFAULT_SPACING_MM};

use super::{load_curve, simulate_to_file, CurveSpec, SimSpec};

/// Flags shared by every command that takes a reference curve: `--curve NAME [--param k=v,...]` or
/// `--curve-file path.csv`.
#[derive(Args, Debug, Clone, Default)]
pub struct CurveArgs {
    /// Library curve (`iart curves list`).
    #[arg(long, conflicts_with = "curve_file")]
    pub curve: Option<String>,
    /// Parameters of the library curve, `name=value` separated by commas (e.g. `radius=50,turns=4`).
    #[arg(long, value_name = "K=V,...", requires = "curve")]
    pub param: Option<String>,
    /// Any CSV of `x,y,z` points (mm; header optional) as the curve.
    #[arg(long, value_name = "CSV")]
    pub curve_file: Option<PathBuf>,
    /// Resampling step along the curve (mm).
    #[arg(long)]
    pub spacing: Option<f64>,
}

impl CurveArgs {
    /// The curve these flags name; `default` when neither `--curve` nor `--curve-file` is given.
    pub fn spec(&self, default: &str) -> anyhow::Result<CurveSpec> {
        if let Some(path) = &self.curve_file {
            return Ok(CurveSpec::File {
                path: path.clone(),
                spacing: self.spacing.unwrap_or(DEFAULT_SPACING_MM),
            });
        }
        let name = self.curve.clone().unwrap_or_else(|| default.to_string());
        let mut params = match &self.param {
            Some(p) => curves::parse_params(p).with_context(|| format!("--param {p:?}"))?,
            None => Vec::new(),
        };
        if let Some(s) = self.spacing {
            params.retain(|(k, _)| k != "spacing");
            params.push(("spacing".into(), s));
        }
        Ok(CurveSpec::Named { name, params })
    }
}

/// Flags of `iart curves`.
#[derive(Args, Debug, Clone)]
pub struct CurvesArgs {
    /// `list` (default) or `export`.
    #[command(subcommand)]
    pub command: Option<CurvesCommand>,
}

/// `iart curves` subcommands.
#[derive(Subcommand, Debug, Clone)]
pub enum CurvesCommand {
    /// List the named curves with their parameters.
    List,
    /// Write a library curve as `x,y,z` CSV (usable as `--curve-file`).
    Export(ExportArgs),
}

/// Flags of `iart curves export`.
#[derive(Args, Debug, Clone)]
pub struct ExportArgs {
    /// Library curve name.
    pub name: String,
    /// Parameters, `name=value` separated by commas.
    #[arg(long, value_name = "K=V,...")]
    pub param: Option<String>,
    /// Resampling step along the curve (mm).
    #[arg(long)]
    pub spacing: Option<f64>,
    /// Output CSV.
    #[arg(long, short)]
    pub out: PathBuf,
}

/// The text of `iart curves list`.
pub fn list_text() -> String {
    let mut s = String::new();
    for c in curves::library() {
        s.push_str(&format!(
            "{}{}: {}\n",
            c.name,
            if c.closed { " (closed)" } else { "" },
            c.description
        ));
        for p in &c.params {
            let unit = if p.unit.is_empty() {
                String::new()
            } else {
                format!(" {}", p.unit)
            };
            s.push_str(&format!(
                "    {:<10} default {}{unit}, range [{}, {}]: {}\n",
                p.name, p.default, p.min, p.max, p.help
            ));
        }
    }
    s
}

/// `iart curves`.
pub fn run_curves(args: CurvesArgs) -> anyhow::Result<()> {
    match args.command.unwrap_or(CurvesCommand::List) {
        CurvesCommand::List => {
            print!("{}", list_text());
            Ok(())
        }
        CurvesCommand::Export(a) => {
            let spec = CurveArgs {
                curve: Some(a.name.clone()),
                param: a.param,
                curve_file: None,
                spacing: a.spacing,
            }
            .spec(&a.name)?;
            let curve = load_curve(&spec)?;
            std::fs::write(&a.out, curve.to_csv_string())
                .with_context(|| format!("writing {}", a.out.display()))?;
            eprintln!(
                "iart curves: {} ({} points, {:.1} mm) → {}",
                spec.label(),
                curve.points().len(),
                curve.length(),
                a.out.display()
            );
            Ok(())
        }
    }
}

/// Flags of `iart simulate`.
#[derive(Args, Debug, Clone)]
pub struct SimulateArgs {
    /// The reference curve.
    #[command(flatten)]
    pub curve: CurveArgs,
    /// Preset subject, 1 (mild) ..= 9 (severe).
    #[arg(long, default_value_t = 1)]
    pub subject: u32,
    /// Simulated therapist: history, too-often, on-stop or instant.
    #[arg(long, default_value = "history")]
    pub therapist: String,
    /// The therapist also assists while the patient returns to the start.
    #[arg(long)]
    pub assist_returning: bool,
    /// Simulated duration (s).
    #[arg(long, default_value_t = 120.0)]
    pub seconds: f64,
    /// Seed of the patient's noise and episodes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Task frame rate (Hz).
    #[arg(long, default_value_t = 30.0)]
    pub rate_hz: f64,
    /// Output recording CSV (the sidecar goes next to it as `.json`).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Let this model decide instead of the therapist (closed loop, simulated time, one frame of
    /// latency as over the network): the recording is an assist session whose `label` is the
    /// therapist's shadow key (2 would assist, 1 would not), `assist` the model's decision and
    /// `source` 1 (model). Such recordings train like demonstrations: they label the states the model
    /// itself leads the patient into (DAgger with the simulated therapist as the expert).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// No summary line.
    #[arg(long, short)]
    pub quiet: bool,
}

/// `iart simulate`.
pub fn run_simulate(args: SimulateArgs) -> anyhow::Result<()> {
    if args.out.is_dir() {
        bail!(
            "--out {} is a directory; give a file name such as demo.csv",
            args.out.display()
        );
    }
    let spec = args.curve.spec("helix")?;
    let curve = load_curve(&spec)?;
    let sim = SimSpec {
        curve,
        curve_label: spec.label(),
        subject: args.subject,
        therapist: args.therapist.clone(),
        assist_returning: args.assist_returning,
        seconds: args.seconds,
        seed: args.seed,
        rate_hz: args.rate_hz,
    };
    if let Some(model) = &args.model {
        return simulate_closed_loop(&sim, model, &args);
    }
    let rows = simulate_to_file(&sim, &args.out)?;
    if !args.quiet {
        let on = rows.iter().filter(|r| r.label == 2).count();
        eprintln!(
            "iart simulate: subject {} on {}, therapist {}, {} samples ({:.1}% assisted) → {}",
            sim.subject,
            sim.curve_label,
            sim.therapist,
            rows.len(),
            100.0 * on as f64 / rows.len().max(1) as f64,
            args.out.display()
        );
    }
    Ok(())
}

/// `iart simulate --model`: the model decides, the therapist labels in shadow (see the flag's doc).
fn simulate_closed_loop(sim: &SimSpec, model: &Path, args: &SimulateArgs) -> anyhow::Result<()> {
    use super::closed_loop::{self, LoopMode};
    let policy = iart_infer::load_policy(model, iart_model::Backend::Native)
        .with_context(|| format!("loading --model {}", model.display()))?;
    let mut world = super::world_of(sim, None)?;
    let run = closed_loop::run(policy.as_ref(), &mut world, sim.seconds, LoopMode::Assist)
        .with_context(|| format!("running {} in the loop", model.display()))?;
    let mut side = super::sidecar(sim, &run.rows);
    side.mode = iart_data::recording::SessionMode::Assist;
    side.model = policy.id().to_string();
    side.model_requested = model.display().to_string();
    side.extra
        .insert("closed_loop".into(), serde_json::json!(true));
    super::write_recording(&args.out, &run.rows, &side)?;
    if !args.quiet {
        let n = run.rows.len().max(1) as f64;
        let would = run.therapist_on.iter().filter(|&&on| on).count() as f64;
        let did = run.rows.iter().filter(|r| r.assist == 1).count() as f64;
        eprintln!(
            "iart simulate: subject {} on {}, model {} deciding, therapist {} in shadow: {} samples, \
             the model assisted {:.1}%, the therapist would have {:.1}% → {}",
            sim.subject,
            sim.curve_label,
            policy.id(),
            sim.therapist,
            run.rows.len(),
            100.0 * did / n,
            100.0 * would / n,
            args.out.display()
        );
    }
    Ok(())
}
