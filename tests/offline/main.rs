//! Integration tests of the offline tools, through their library entry points and the `iart` binary:
//! training and export, retraining and the registry, evaluation and its baselines, the experiments,
//! the simulator CLI, the statistics of the report, and the ONNX Runtime and Python checks of the model
//! format. One test binary, so that these link the inference stack once.

#[path = "../dagger_util/mod.rs"]
mod dagger_util;
#[path = "../eval_util/mod.rs"]
mod eval_util;

mod dagger_retrain;
mod eval_bad_input;
mod eval_baselines;
mod eval_experiment;
mod eval_metrics;
mod experiment_dagger;
mod experiment_generalise;
mod experiment_special;
mod model_ort;
mod model_python;
mod registry_versions;
mod report_stats;
mod sim_cli_simulate;
mod train_cli;
mod train_export;
