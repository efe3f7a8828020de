//! `iart experiment`: the experiments' flags, one clap struct per experiment, each turned into the plain
//! options its module in [`crate::experiments`] runs with (`From<…Args> for …Options`). The flags'
//! defaults are not written here: each is read from the options' `Default`, so a default has one home,
//! beside the experiment that uses it.

use std::fmt::Display;
use std::path::PathBuf;

use clap::{Args, Subcommand};
use iart_core::sim::families::TherapistFamily;

use crate::experiments::dagger::{self, DaggerOptions};
use crate::experiments::generalise::{self, GeneraliseOptions};
use crate::experiments::imitation::{self, ImitationOptions};
use crate::experiments::realtime::{self, RealtimeOptions};
use crate::experiments::special::{self, SpecialOptions};
use crate::sim_cli::cli::CurveArgs;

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
    Dagger(DaggerArgs),
    /// Assist-on-stop: an on-stop therapist's model, speed at assistance on against the generic therapist.
    Special(SpecialArgs),
    /// Realtime evaluation: seven simulated subjects in closed loop through the real server and bridges.
    Realtime(RealtimeArgs),
    /// Generalisation: one demonstration, a new curve, therapists and patients drawn from families.
    Generalise(GeneraliseArgs),
}

/// `iart experiment`.
pub fn run_experiment(args: ExperimentArgs) -> anyhow::Result<()> {
    match args.command {
        ExperimentCommand::Imitation(a) => imitation::run_cli(a.into()),
        ExperimentCommand::Dagger(a) => dagger::run_cli(a.into()),
        ExperimentCommand::Special(a) => special::run_cli(a.into()),
        ExperimentCommand::Realtime(a) => realtime::run_cli(a.into()),
        ExperimentCommand::Generalise(a) => generalise::run_cli(a.into()),
    }
}

/// A list-valued default as its flag is typed (`1,2,3`): clap shows a list of default values
/// space-separated, and these flags are comma-separated. Leaked: clap keeps defaults as `&'static str`,
/// and the command is built once per process.
fn comma_list<T: Display>(values: &[T]) -> &'static str {
    let s = values
        .iter()
        .map(T::to_string)
        .collect::<Vec<_>>()
        .join(",");
    Box::leak(s.into_boxed_str())
}

fn parse_family(s: &str) -> Result<TherapistFamily, String> {
    TherapistFamily::from_name(s).ok_or_else(|| {
        format!(
            "unknown therapist family `{s}`; the families are {}",
            TherapistFamily::ALL
                .iter()
                .map(|f| f.name())
                .collect::<Vec<_>>()
                .join(", ")
        )
    })
}

/// Flags of `iart experiment imitation`.
#[derive(Args, Debug, Clone)]
pub struct ImitationArgs {
    /// Base seed of the simulations and the training.
    #[arg(long, default_value_t = ImitationOptions::default().seed)]
    pub seed: u64,
    /// Print the figures as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Output folder (recordings, models, plots, report.md, summary.json).
    #[arg(long, default_value_os_t = ImitationOptions::default().out)]
    pub out: PathBuf,
    /// Training preset (as `iart train --preset`): `generalise` (the default) or `paper`.
    #[arg(long, value_enum, default_value_t = ImitationOptions::default().preset)]
    pub preset: iart_train::Preset,
    /// Training epochs (default: the preset's; the paper: 400).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Length of each demonstration and test recording (s).
    #[arg(long, default_value_t = ImitationOptions::default().seconds)]
    pub seconds: f64,
    /// Preset subjects to run, comma-separated (the paper: all nine).
    #[arg(long, value_delimiter = ',', default_value = comma_list(&ImitationOptions::default().subjects),
          value_parser = clap::value_parser!(u32).range(1..=9))]
    pub subjects: Vec<u32>,
    /// LSTM units (default: the preset's; the paper: 100).
    #[arg(long)]
    pub hidden: Option<usize>,
    /// Simulated therapist.
    #[arg(long, default_value_t = ImitationOptions::default().therapist)]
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

impl From<ImitationArgs> for ImitationOptions {
    fn from(a: ImitationArgs) -> Self {
        ImitationOptions {
            seed: a.seed,
            json: a.json,
            out: a.out,
            preset: a.preset,
            epochs: a.epochs,
            seconds: a.seconds,
            subjects: a.subjects,
            hidden: a.hidden,
            therapist: a.therapist,
            assist_returning: a.assist_returning,
            threads: a.threads,
            no_plots: a.no_plots,
            no_augment_rotation: a.no_augment_rotation,
        }
    }
}

/// Flags of `iart experiment dagger`.
#[derive(Args, Debug, Clone)]
pub struct DaggerArgs {
    /// Base seed of the simulations and the training.
    #[arg(long, default_value_t = DaggerOptions::default().seed)]
    pub seed: u64,
    /// Print the figures as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Output folder (data/, models/, plots, report.md, summary.json).
    #[arg(long, default_value_os_t = DaggerOptions::default().out)]
    pub out: PathBuf,
    /// Preset subject.
    #[arg(long, default_value_t = DaggerOptions::default().subject)]
    pub subject: u32,
    /// Curve. The default is the straight `line` because its end is 130 mm from its start, so every
    /// return lasts about 3 s: the helix ends 30 mm above its start, a return there lasts under a second
    /// and a 60 s session has two, too few to measure the share of returning time assisted.
    #[arg(long, default_value_t = DaggerOptions::default().curve)]
    pub curve: String,
    /// Demonstration length (s).
    #[arg(long, default_value_t = DaggerOptions::default().demo_seconds)]
    pub demo_seconds: f64,
    /// DAgger (override) session length (s).
    #[arg(long, default_value_t = DaggerOptions::default().dagger_seconds)]
    pub dagger_seconds: f64,
    /// Test session length (s): long enough for some 40 assistance episodes per policy.
    #[arg(long, default_value_t = DaggerOptions::default().test_seconds)]
    pub test_seconds: f64,
    /// Training preset of v1 and of each retrain (as `iart train --preset`): `generalise` (the
    /// default) or `paper`.
    #[arg(long, value_enum, default_value_t = DaggerOptions::default().preset)]
    pub preset: iart_train::Preset,
    /// Epochs of the initial training (default: the preset's; the paper preset here: 60).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Epochs of the retraining (default: `iart retrain`'s default for the mode).
    #[arg(long)]
    pub retrain_epochs: Option<usize>,
    /// Fine-tune the current model at each retrain (`iart retrain --warm-start`) instead of training
    /// the preset's model from scratch on the demonstration plus every override so far.
    #[arg(long)]
    pub warm_start: bool,
    /// DAgger iterations (session with the current model, then retrain), as in Ross et al.'s DAgger:
    /// one round corrects what the model did in the first session, the next what the corrected model
    /// then does. Three: after two, a model that stopped assisting returns could also have stopped
    /// assisting large errors (seed 9: 21 of 1,198 tracking rows above the patient's 12 mm assisted),
    /// and only a third session shows it that.
    #[arg(long, default_value_t = DaggerOptions::default().iterations)]
    pub iterations: usize,
    /// β.
    #[arg(long, default_value_t = DaggerOptions::default().beta)]
    pub beta: f32,
    /// The patient's override rule: asks for assistance the model is not giving above this error (mm).
    #[arg(long, default_value_t = DaggerOptions::default().override_on_mm)]
    pub override_on_mm: f64,
    /// The patient's override rule: refuses assistance the model is giving below this error (mm).
    #[arg(long, default_value_t = DaggerOptions::default().override_off_mm)]
    pub override_off_mm: f64,
    /// The patient's reaction time before pressing the override key (s).
    #[arg(long, default_value_t = DaggerOptions::default().override_delay_s)]
    pub override_delay_s: f64,
    /// The patient lets go of the off key as soon as the model stops by itself during a return,
    /// instead of holding it until tracking resumes.
    #[arg(long)]
    pub no_override_hold: bool,
    /// The patient does not learn to hold the off key from the start of a return: every return waits
    /// for the model to assist and for the reaction delay.
    #[arg(long)]
    pub no_override_anticipate: bool,
    /// The patient forgets between dagger sessions that the model assisted returns: each session's
    /// key starts waiting for the model again instead of holding "off" from the start of every return.
    #[arg(long)]
    pub no_override_remember: bool,
    /// Train without the rotation augmentation (`iart train --augment-rotation`), which is on by
    /// default as in the imitation experiment.
    #[arg(long)]
    pub no_augment_rotation: bool,
    /// Apply the ideal ER force in the simulator (on and off at once, unbounded) instead of the haptic
    /// bridge's shaping (100 ms gain ramp, 0.88 N clamp, 20 N/s rate limit).
    #[arg(long)]
    pub ideal_force: bool,
    /// LSTM units, per committee member (default: the preset's).
    #[arg(long)]
    pub hidden: Option<usize>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
}

impl From<DaggerArgs> for DaggerOptions {
    fn from(a: DaggerArgs) -> Self {
        DaggerOptions {
            seed: a.seed,
            json: a.json,
            out: a.out,
            subject: a.subject,
            curve: a.curve,
            demo_seconds: a.demo_seconds,
            dagger_seconds: a.dagger_seconds,
            test_seconds: a.test_seconds,
            preset: a.preset,
            epochs: a.epochs,
            retrain_epochs: a.retrain_epochs,
            warm_start: a.warm_start,
            iterations: a.iterations,
            beta: a.beta,
            override_on_mm: a.override_on_mm,
            override_off_mm: a.override_off_mm,
            override_delay_s: a.override_delay_s,
            no_override_hold: a.no_override_hold,
            no_override_anticipate: a.no_override_anticipate,
            no_override_remember: a.no_override_remember,
            no_augment_rotation: a.no_augment_rotation,
            ideal_force: a.ideal_force,
            hidden: a.hidden,
            threads: a.threads,
            no_plots: a.no_plots,
        }
    }
}

/// Flags of `iart experiment special`.
#[derive(Args, Debug, Clone)]
pub struct SpecialArgs {
    /// Base seed of the simulations and the training.
    #[arg(long, default_value_t = SpecialOptions::default().seed)]
    pub seed: u64,
    /// Print the figures as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Output folder (recordings, model, plots, report.md, summary.json).
    #[arg(long, default_value_os_t = SpecialOptions::default().out)]
    pub out: PathBuf,
    /// Preset subject.
    #[arg(long, default_value_t = SpecialOptions::default().subject)]
    pub subject: u32,
    /// Curve.
    #[arg(long, default_value_t = SpecialOptions::default().curve)]
    pub curve: String,
    /// Demonstration length (s).
    #[arg(long, default_value_t = SpecialOptions::default().demo_seconds)]
    pub demo_seconds: f64,
    /// Test session length (s).
    #[arg(long, default_value_t = SpecialOptions::default().test_seconds)]
    pub test_seconds: f64,
    /// Training preset (as `iart train --preset`): `generalise` (the default) or `paper`.
    #[arg(long, value_enum, default_value_t = SpecialOptions::default().preset)]
    pub preset: iart_train::Preset,
    /// Training epochs (default: the preset's).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// LSTM units (default: the preset's).
    #[arg(long)]
    pub hidden: Option<usize>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
}

impl From<SpecialArgs> for SpecialOptions {
    fn from(a: SpecialArgs) -> Self {
        SpecialOptions {
            seed: a.seed,
            json: a.json,
            out: a.out,
            subject: a.subject,
            curve: a.curve,
            demo_seconds: a.demo_seconds,
            test_seconds: a.test_seconds,
            preset: a.preset,
            epochs: a.epochs,
            hidden: a.hidden,
            threads: a.threads,
            no_plots: a.no_plots,
        }
    }
}

/// Flags of `iart experiment realtime`.
#[derive(Args, Debug, Clone)]
pub struct RealtimeArgs {
    /// Base seed of the simulated patients.
    #[arg(long, default_value_t = RealtimeOptions::default().seed)]
    pub seed: u64,
    /// Print the figures as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Output folder (data/ with the server's recordings, plots, report.md, summary.json).
    #[arg(long, default_value_os_t = RealtimeOptions::default().out)]
    pub out: PathBuf,
    /// The model that assists [default: models/default.onnx].
    #[arg(long, value_name = "PATH")]
    pub model: Option<PathBuf>,
    /// Preset subjects, comma-separated, run at the same time (the paper: seven).
    #[arg(long, value_delimiter = ',', default_value = comma_list(&RealtimeOptions::default().subjects),
          value_parser = clap::value_parser!(u32).range(1..=9))]
    pub subjects: Vec<u32>,
    /// Length of each session from its first STATE (s, real time).
    #[arg(long, default_value_t = RealtimeOptions::default().seconds)]
    pub seconds: f64,
    /// The reference curve (default: helix).
    #[command(flatten)]
    pub curve: CurveArgs,
    /// Simulated therapist giving the shadow label.
    #[arg(long, default_value_t = RealtimeOptions::default().therapist)]
    pub therapist: String,
    /// The simulated therapist also assists while returning to the start.
    #[arg(long)]
    pub assist_returning: bool,
    /// The task's arrival radius at the curve's end and start (mm).
    #[arg(long, default_value_t = RealtimeOptions::default().reach_mm)]
    pub reach_mm: f64,
    /// Pace the bridges' servos as `iart demo` does (sleep, then spin to each deadline, at real-time
    /// priority when permitted): tighter servo timing for about 0.2 of a core per subject.
    #[arg(long)]
    pub spin_servo: bool,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
}

impl From<RealtimeArgs> for RealtimeOptions {
    fn from(a: RealtimeArgs) -> Self {
        RealtimeOptions {
            seed: a.seed,
            json: a.json,
            out: a.out,
            model: a.model,
            subjects: a.subjects,
            seconds: a.seconds,
            curve: a.curve,
            therapist: a.therapist,
            assist_returning: a.assist_returning,
            reach_mm: a.reach_mm,
            spin_servo: a.spin_servo,
            no_plots: a.no_plots,
        }
    }
}

/// Flags of `iart experiment generalise`.
#[derive(Args, Debug, Clone)]
pub struct GeneraliseArgs {
    /// Seeds, comma-separated (one case per seed and therapist family).
    #[arg(long, value_delimiter = ',', default_value = comma_list(&GeneraliseOptions::default().seeds))]
    pub seeds: Vec<u64>,
    /// Therapist families, comma-separated (default: all).
    #[arg(long, value_delimiter = ',', value_parser = parse_family)]
    pub families: Vec<TherapistFamily>,
    /// Length of each demonstration and test recording (s).
    #[arg(long, default_value_t = GeneraliseOptions::default().seconds)]
    pub seconds: f64,
    /// Training preset (as `iart train --preset`).
    #[arg(long, value_enum, default_value_t = GeneraliseOptions::default().preset)]
    pub preset: iart_train::Preset,
    /// Epochs (default: the preset's).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Samples per window, of the model and of the window baseline (default: the preset's).
    #[arg(long)]
    pub window: Option<usize>,
    /// Also train the paper's preset on every case, for comparison (slow).
    #[arg(long)]
    pub compare_paper: bool,
    /// Worker threads for training (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print the figures as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Output folder.
    #[arg(long, default_value_os_t = GeneraliseOptions::default().out)]
    pub out: PathBuf,
    /// Skip the PNG.
    #[arg(long)]
    pub no_plots: bool,
}

impl From<GeneraliseArgs> for GeneraliseOptions {
    fn from(a: GeneraliseArgs) -> Self {
        GeneraliseOptions {
            seeds: a.seeds,
            families: a.families,
            seconds: a.seconds,
            preset: a.preset,
            epochs: a.epochs,
            window: a.window,
            compare_paper: a.compare_paper,
            threads: a.threads,
            json: a.json,
            out: a.out,
            no_plots: a.no_plots,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(subcommand)]
        command: ExperimentCommand,
    }

    fn parse(argv: &[&str]) -> ExperimentCommand {
        Cli::try_parse_from(std::iter::once("experiment").chain(argv.iter().copied()))
            .unwrap()
            .command
    }

    #[test]
    fn an_experiment_given_no_flags_runs_with_its_options_defaults() {
        // The options have no PartialEq (f64 fields); their Debug text shows every field exactly.
        let same = |a: String, b: String| assert_eq!(a, b);
        for name in ["imitation", "dagger", "special", "realtime", "generalise"] {
            match parse(&[name]) {
                ExperimentCommand::Imitation(a) => same(
                    format!("{:?}", ImitationOptions::from(a)),
                    format!("{:?}", ImitationOptions::default()),
                ),
                ExperimentCommand::Dagger(a) => same(
                    format!("{:?}", DaggerOptions::from(a)),
                    format!("{:?}", DaggerOptions::default()),
                ),
                ExperimentCommand::Special(a) => same(
                    format!("{:?}", SpecialOptions::from(a)),
                    format!("{:?}", SpecialOptions::default()),
                ),
                ExperimentCommand::Realtime(a) => same(
                    format!("{:?}", RealtimeOptions::from(a)),
                    format!("{:?}", RealtimeOptions::default()),
                ),
                ExperimentCommand::Generalise(a) => same(
                    format!("{:?}", GeneraliseOptions::from(a)),
                    format!("{:?}", GeneraliseOptions::default()),
                ),
            }
        }
    }

    #[test]
    fn list_flags_take_comma_separated_values_as_their_defaults_are_shown() {
        let ExperimentCommand::Imitation(a) = parse(&["imitation", "--subjects", "2,7"]) else {
            panic!("imitation");
        };
        assert_eq!(a.subjects, [2, 7]);
        let ExperimentCommand::Generalise(a) = parse(&["generalise", "--seeds", "4,9"]) else {
            panic!("generalise");
        };
        assert_eq!(a.seeds, [4, 9]);
        assert_eq!(comma_list(&[1, 2, 3]), "1,2,3");
    }

    #[test]
    fn an_unknown_therapist_family_is_refused_naming_the_families() {
        let e = Cli::try_parse_from(["experiment", "generalise", "--families", "nobody"])
            .err()
            .expect("refused");
        let msg = e.to_string();
        assert!(msg.contains("unknown therapist family `nobody`"), "{msg}");
        assert!(msg.contains("history"), "{msg}");
    }
}
