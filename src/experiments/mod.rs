//! The experiments on the simulator (`iart experiment imitation|dagger|special|realtime|generalise`): the
//! paper's imitation of the therapist on unseen curves, the DAgger correction of a therapist who assists too
//! often, the assist-on-stop behaviour, realtime evaluation of seven subjects in closed loop, and
//! generalisation in a domain-randomised world. Each takes `--seed` and `--json`, writes a markdown report
//! with its plots, and prints a table beside the paper's numbers.
//!
//! # Layout
//! - [`boxplot`]: the box-plot PNG.
//! - [`imitation`], [`dagger`], [`special`], [`realtime`]: the experiments, each run from its plain
//!   `…Options` (the flags of `iart experiment` are in [`crate::cli::experiment`]).
//! - [`generalise`]: one demonstration carried to a new curve in a domain-randomised world, beside
//!   [`own_rule`], its ceiling: each therapist's own rule with its parameters fitted on the demonstration.

pub mod boxplot;
pub mod dagger;
pub mod generalise;
pub mod imitation;
pub mod own_rule;
pub mod realtime;
pub mod special;

use std::path::Path;

use anyhow::Context;
use serde::Serialize;

use iart_data::recording::Row;

/// `f(k)` at each off→on switch of `assist` while tracking (`k` the first assisted row of the switch).
pub fn at_switch_on(rows: &[Row], assist: &[bool], f: impl Fn(usize) -> f64) -> Vec<f64> {
    (1..rows.len().min(assist.len()))
        .filter(|&k| assist[k] && !assist[k - 1] && rows[k].tracking())
        .map(f)
        .collect()
}

pub use crate::report::fmt_p;

/// Writes an experiment's `summary.json` (the figures, pretty) and `report.md` under `out`.
pub fn write_outputs(out: &Path, figures: &impl Serialize, markdown: &str) -> anyhow::Result<()> {
    let p = out.join("summary.json");
    std::fs::write(&p, serde_json::to_string_pretty(figures)? + "\n")
        .with_context(|| format!("writing {}", p.display()))?;
    let p = out.join("report.md");
    std::fs::write(&p, markdown).with_context(|| format!("writing {}", p.display()))?;
    Ok(())
}

/// An experiment command: runs `run` (its progress to stderr unless `json`), then prints the figures as
/// one JSON object (`json`) or `table` of them and where the report went.
pub fn run_cli<R: Serialize>(
    json: bool,
    out: &Path,
    run: impl FnOnce(&mut dyn FnMut(&str)) -> anyhow::Result<R>,
    table: impl Fn(&R) -> String,
) -> anyhow::Result<()> {
    let mut log = |m: &str| {
        if !json {
            eprintln!("{m}");
        }
    };
    let r = run(&mut log)?;
    if json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        print!("{}", table(&r));
        println!("report → {}", out.join("report.md").display());
    }
    Ok(())
}
