//! The `iart` command line: thin wrappers that parse flags and call library functions that the tests also call.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "iart",
    version,
    about = "iART: learning when to assist, for home robotic stroke therapy"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    // Each helper adds its subcommand here, one line each: `Name(iart::module::cli::NameArgs),`
    Serve(iart::cli::serve::ServeArgs),
    Harness(iart::harness::cli::HarnessArgs),
    /// Train an LSTM model from recordings.
    Train(iart::cli::train::TrainArgs),
    /// List the named reference curves, or export one as CSV.
    Curves(iart::sim_cli::cli::CurvesArgs),
    /// Simulate a demonstration (patient + therapist) and write it as a recording.
    Simulate(iart::sim_cli::cli::SimulateArgs),
    /// Evaluate a model on recordings (accuracy, TPR, TNR, baselines, timeline plot).
    Eval(iart::eval::cli::EvalArgs),
    /// Run an experiment of the paper on the simulator.
    Experiment(iart::cli::experiment::ExperimentArgs),
    /// Run the whole system on one machine: server, bridge (sim device), harness as the Unity task.
    Demo(iart::demo::DemoArgs),
    /// Retrain a patient's model on demonstrations plus β-weighted DAgger overrides.
    Retrain(iart::dagger::cli::RetrainArgs),
    /// A patient's model registry: list, show, promote, rollback.
    Models(iart::registry::cli::ModelsArgs),
    /// Realtime evaluation of assist sessions against the therapist's shadow key.
    Report(iart::report::cli::ReportArgs),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        // Each helper adds its arm here, one line each: `Command::Name(a) => iart::module::cli::run_name(a),`
        Command::Serve(a) => iart::cli::serve::run_serve(a),
        Command::Harness(a) => iart::harness::cli::run_harness(a),
        Command::Train(a) => iart::cli::train::run_train(a),
        Command::Curves(a) => iart::sim_cli::cli::run_curves(a),
        Command::Simulate(a) => iart::sim_cli::cli::run_simulate(a),
        Command::Eval(a) => iart::eval::cli::run_eval(a),
        Command::Experiment(a) => iart::cli::experiment::run_experiment(a),
        Command::Demo(a) => iart::demo::run_demo(a),
        Command::Retrain(a) => iart::dagger::cli::run_retrain(a),
        Command::Models(a) => iart::registry::cli::run_models(a),
        Command::Report(a) => iart::report::cli::run_report(a),
    }
}

#[cfg(test)]
mod tests {
    use super::Cli;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_passes_clap_s_own_consistency_checks() {
        Cli::command().debug_assert();
    }

    /// Every help text of `cmd` and its subcommands that shows rustdoc's link syntax, by path.
    fn rustdoc_links(cmd: &clap::Command, path: &str, found: &mut Vec<String>) {
        let mut texts: Vec<(String, String)> = Vec::new();
        for (what, t) in [
            ("about", cmd.get_about()),
            ("long about", cmd.get_long_about()),
        ] {
            if let Some(t) = t {
                texts.push((what.into(), t.to_string()));
            }
        }
        for arg in cmd.get_arguments() {
            let id = arg.get_id().to_string();
            for t in [arg.get_help(), arg.get_long_help()].into_iter().flatten() {
                texts.push((format!("--{id}"), t.to_string()));
            }
            for v in arg.get_possible_values() {
                if let Some(t) = v.get_help() {
                    texts.push((format!("--{id} {}", v.get_name()), t.to_string()));
                }
            }
        }
        for (what, t) in texts {
            if ["[`", "`]", "]("].iter().any(|m| t.contains(m)) {
                found.push(format!("{path} {what}: {t}"));
            }
        }
        for sub in cmd.get_subcommands() {
            rustdoc_links(sub, &format!("{path} {}", sub.get_name()), found);
        }
    }

    #[test]
    fn no_help_text_shows_rustdoc_link_syntax() {
        let mut found = Vec::new();
        rustdoc_links(&Cli::command(), "iart", &mut found);
        assert!(found.is_empty(), "{}", found.join("\n"));
    }
}
