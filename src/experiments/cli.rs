//! `iart experiment`: one subcommand per experiment, each experiment's flags and runner in its own module.

use clap::{Args, Subcommand};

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
    Imitation(super::imitation::ImitationArgs),
    /// DAgger: a too-often therapist's model corrected by the patient's overrides (β-weighted retraining).
    Dagger(super::dagger::DaggerArgs),
    /// Assist-on-stop: an on-stop therapist's model, speed at assistance on against the generic therapist.
    Special(super::special::SpecialArgs),
    /// Realtime evaluation: seven simulated subjects in closed loop through the real server and bridges.
    Realtime(super::realtime::RealtimeArgs),
    /// Generalisation: one demonstration, a new curve, therapists and patients drawn from families.
    Generalise(super::generalise::GeneraliseArgs),
}

/// `iart experiment`.
pub fn run_experiment(args: ExperimentArgs) -> anyhow::Result<()> {
    match args.command {
        ExperimentCommand::Imitation(a) => super::imitation::run_cli(a),
        ExperimentCommand::Dagger(a) => super::dagger::run_cli(a),
        ExperimentCommand::Special(a) => super::special::run_cli(a),
        ExperimentCommand::Realtime(a) => super::realtime::run_cli(a),
        ExperimentCommand::Generalise(a) => super::generalise::run_cli(a),
    }
}
