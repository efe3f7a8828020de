//! `iart experiment generalise`: does one short demonstration carry over to a new curve, a patient and a
//! therapist the simulator was not tuned on? The world is domain-randomised ([`iart_core::sim::families`]):
//! for every seed and every therapist family, a patient family, a therapist's parameters, a training curve
//! and a test curve of *another* curve family are drawn; the therapist demonstrates on the training curve,
//! the model is trained on that one recording with the configured settings (the `iart train` default
//! unless told otherwise), written as ONNX and run through tract on a recording of the same pair on the
//! test curve, beside every baseline fitted on the same demonstration (never assist, the best threshold,
//! logistic on one sample, logistic on the window of `e`, `v`, `is_track`) and a reference ceiling, the
//! therapist's own rule refitted on the demonstration ([`super::own_rule`]). It writes `summary.json`
//! (every case and every family's summary), `report.md`, `accuracy.png` and each case's recordings and
//! model, and prints the table.
//!
//! # Decisions
//! - Case `(seed s, therapist family f)`: patient family `(s + f) mod 4`, training curve family
//!   `(s + 2f) mod 4`, test curve family `(train + 1 + s mod 3) mod 4` (never the training one).
//! - Seeds of the draws and simulations are derived from `(s, f)` by [`case_seed`]; training seed `s`.
//! - The families are written and frozen in `iart-core`; nothing here tunes them.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;

use iart_core::curves::Curve;
use iart_core::sim::families::{CurveFamily, PatientFamily, TherapistFamily};
use iart_core::sim::{Subject, World, WorldConfig};

use crate::eval::metrics::{fmt_pct, Metrics, Spread};
use crate::eval::{evaluate, Baselines, EvalSet, Evaluation};
use iart_data::recording;
use iart_data::recording::{Recording, Row};
use iart_model as model;
use iart_model::Backend;
use iart_train as train;
use iart_train::{Dataset, TrainConfig};

/// Settings of the experiment.
#[derive(Debug, Clone)]
pub struct GeneraliseConfig {
    /// Seeds (one case per seed and therapist family).
    pub seeds: Vec<u64>,
    /// Therapist families to run.
    pub families: Vec<TherapistFamily>,
    /// Demonstration length (s).
    pub seconds: f64,
    /// Test recording length (s).
    pub test_seconds: f64,
    /// Training settings (`seed` is replaced per case).
    pub train: TrainConfig,
    /// Also train the paper's preset on every case (slow: LSTM 100, 400 epochs).
    pub compare_paper: bool,
    /// Output folder.
    pub out: PathBuf,
    /// Draw `accuracy.png`.
    pub plots: bool,
}

/// One case's draw and figures.
#[derive(Debug, Clone, Serialize)]
pub struct Case {
    /// Seed.
    pub seed: u64,
    /// Therapist family.
    pub therapist: &'static str,
    /// The therapist's drawn parameters.
    pub therapist_params: Vec<(String, f64)>,
    /// Patient family.
    pub patient: &'static str,
    /// The drawn patient's impairment (0 mild … 1 severe).
    pub impairment: f64,
    /// Training curve family and shape.
    pub train_curve: String,
    /// Test curve family and shape.
    pub test_curve: String,
    /// Share of demonstration windows assisted (%).
    pub assist_pct_train: f64,
    /// Share of test windows assisted (%).
    pub assist_pct_test: f64,
    /// Training windows.
    pub train_windows: usize,
    /// Training wall time (s).
    pub train_seconds: f64,
    /// The model on the test curve.
    pub model: Metrics,
    /// The paper's preset on the test curve (with `compare_paper`).
    pub paper: Option<Metrics>,
    /// Never assist.
    pub never: Metrics,
    /// Best threshold on e.
    pub threshold: Metrics,
    /// Logistic on the current sample.
    pub logistic: Metrics,
    /// Logistic on the window of e, v, is_track.
    pub window_logistic: Metrics,
    /// A reference ceiling: the therapist's own rule, its parameters fitted on the demonstration
    /// ([`super::own_rule`]).
    pub own_rule: Metrics,
    /// The own rule restarted on each of the model's windows, with no state from before it: where it
    /// falls below [`Case::own_rule`], the therapist's decision rests on more than the window shows.
    pub own_rule_windowed: Metrics,
    /// The fitted parameters of the own rule.
    pub own_rule_params: Vec<(String, f64)>,
}

/// Means over one therapist family's cases (%).
#[derive(Debug, Clone, Serialize)]
pub struct FamilySummary {
    /// Therapist family.
    pub family: &'static str,
    /// Cases.
    pub cases: usize,
    /// Model accuracy.
    pub model: Spread,
    /// Model TPR (mean).
    pub model_tpr: f64,
    /// Model TNR (mean).
    pub model_tnr: f64,
    /// Model balanced accuracy (mean).
    pub model_balanced: f64,
    /// Paper preset accuracy (with `compare_paper`).
    pub paper: Option<Spread>,
    /// Never assist accuracy.
    pub never: Spread,
    /// Threshold accuracy.
    pub threshold: Spread,
    /// Logistic (one sample) accuracy.
    pub logistic: Spread,
    /// Logistic (window) accuracy.
    pub window_logistic: Spread,
    /// The own rule's accuracy (a reference ceiling).
    pub own_rule: Spread,
    /// The own rule's accuracy with the model's window of history.
    pub own_rule_windowed: Spread,
    /// Model mean accuracy minus the window logistic's (points).
    pub margin_over_window: f64,
    /// The model's mean is at least never-assist's.
    pub not_below_never: bool,
}

/// The targets of the issue, evaluated.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Targets {
    /// Mean model accuracy over every case.
    pub mean_accuracy: f64,
    /// Worst case.
    pub worst_case: f64,
    /// Mean ≥ 92 %.
    pub mean_ge_92: bool,
    /// On every family the model beats the window logistic by ≥ 2 points.
    pub every_family_beats_window_by_2: bool,
    /// On no family is the model's mean below never-assist's.
    pub never_below_never_assist: bool,
    /// Worst case ≥ 85 %.
    pub worst_ge_85: bool,
}

/// The whole experiment.
#[derive(Debug, Clone, Serialize)]
pub struct GeneraliseReport {
    /// Every case.
    pub cases: Vec<Case>,
    /// Per therapist family.
    pub families: Vec<FamilySummary>,
    /// Targets.
    pub targets: Targets,
    /// Settings as run.
    pub settings: serde_json::Value,
}

/// A seed for draw `what` of case `(seed, family)` (splitmix64 of the three).
pub fn case_seed(seed: u64, family: usize, what: u64) -> u64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((family as u64) << 32)
        .wrapping_add(what.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Simulates one recording of `subject` with a fresh therapist on `curve`.
fn simulate(
    curve: &Curve,
    subject: &Subject,
    therapist: &iart_core::sim::families::DrawnTherapist,
    seconds: f64,
    seed: u64,
) -> anyhow::Result<Vec<Row>> {
    let cfg = WorldConfig {
        rate_hz: 30.0,
        seed,
        ..WorldConfig::default()
    };
    let mut world = World::new(curve.clone(), subject.clone(), therapist.build(), cfg)?;
    Ok(crate::sim_cli::rows_of(world.run(seconds)))
}

fn percent_on(ds: &Dataset) -> f64 {
    100.0 * ds.positives() as f64 / ds.len().max(1) as f64
}

/// Trains on `ds`, writes the model to `path`, evaluates it through tract on `test` (with `baselines`
/// scored on the same windows, if given); returns the evaluation and the training time (s).
fn train_and_score(
    ds: &Dataset,
    cfg: &TrainConfig,
    path: &Path,
    test: &EvalSet,
    baselines: Option<&Baselines>,
) -> anyhow::Result<(Evaluation, f64)> {
    let started = Instant::now();
    let outcome = train::train(ds, cfg).context("training")?;
    let seconds = started.elapsed().as_secs_f64();
    model::write_onnx(path, &outcome.weights, &outcome.meta)?;
    let policy = iart_infer::load_policy(path, Backend::Tract)?;
    let ev = evaluate(policy.as_ref(), test, baselines.map(|b| (b, "train")))?;
    Ok((ev, seconds))
}

fn run_case(
    cfg: &GeneraliseConfig,
    seed: u64,
    fi: usize,
    family: TherapistFamily,
    log: &mut dyn FnMut(&str),
) -> anyhow::Result<Case> {
    let dir = cfg.out.join(format!("seed{seed}-{}", family.name()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let k = seed as usize + fi;
    let patient = PatientFamily::ALL[k % PatientFamily::ALL.len()];
    let n_cf = CurveFamily::ALL.len();
    let train_cf = CurveFamily::ALL[(seed as usize + 2 * fi) % n_cf];
    let test_cf =
        CurveFamily::ALL[((seed as usize + 2 * fi) % n_cf + 1 + seed as usize % 3) % n_cf];
    let subject = patient.draw(fi as u32 + 1, case_seed(seed, fi, 1));
    let therapist = family.draw(case_seed(seed, fi, 2));
    let (train_label, train_curve) = train_cf.draw(case_seed(seed, fi, 3));
    let (test_label, test_curve) = test_cf.draw(case_seed(seed, fi, 4));

    let demo_rows = simulate(
        &train_curve,
        &subject,
        &therapist,
        cfg.seconds,
        case_seed(seed, fi, 5),
    )?;
    let test_rows = simulate(
        &test_curve,
        &subject,
        &therapist,
        cfg.test_seconds,
        case_seed(seed, fi, 6),
    )?;
    let demo_path = dir.join("demo.csv");
    let test_path = dir.join("test.csv");
    recording::write_file(&demo_path, &demo_rows)?;
    recording::write_file(&test_path, &test_rows)?;
    let as_rec = |path: &Path, rows: Vec<Row>| Recording {
        path: path.to_path_buf(),
        rows,
        torn_tail: false,
    };
    let demo = as_rec(&demo_path, demo_rows);
    let test = as_rec(&test_path, test_rows);
    let window = cfg.train.window;
    let train_set = EvalSet::from_recordings(std::slice::from_ref(&demo), window)?;
    let test_set = EvalSet::from_recordings(std::slice::from_ref(&test), window)?;
    train_set
        .ds
        .check_trainable()
        .with_context(|| format!("the {} demonstration", demo_path.display()))?;

    let tcfg = TrainConfig {
        seed,
        ..cfg.train.clone()
    };
    let fitted = Baselines::fit(&train_set);
    let (ev, train_seconds) = train_and_score(
        &train_set.ds,
        &tcfg,
        &dir.join("model.onnx"),
        &test_set,
        Some(&fitted),
    )?;
    let b = ev.baselines.context("baselines missing")?;
    // The reference ceiling, scored on the rows the model's windows end at.
    let (own_rule, _) = super::own_rule::fit(family, &demo.rows, window - 1, seed);
    let labels: Vec<bool> = test.rows[window - 1..]
        .iter()
        .map(iart_data::dataset::target_of)
        .collect();
    let own_metrics = Metrics::of(
        &labels,
        &super::own_rule::replay(&own_rule, &test.rows)[window - 1..],
    );
    let own_windowed = Metrics::of(
        &labels,
        &super::own_rule::replay_windowed(&own_rule, &test.rows, window)[window - 1..],
    );
    let paper = if cfg.compare_paper {
        let pcfg = TrainConfig {
            seed,
            threads: cfg.train.threads,
            ..TrainConfig::default()
        };
        Some(
            train_and_score(
                &train_set.ds,
                &pcfg,
                &dir.join("paper.onnx"),
                &test_set,
                None,
            )?
            .0
            .metrics,
        )
    } else {
        None
    };
    let case = Case {
        seed,
        therapist: family.name(),
        therapist_params: therapist.params.clone(),
        patient: patient.name(),
        impairment: subject.impairment,
        train_curve: format!("{}: {train_label}", train_cf.name()),
        test_curve: format!("{}: {test_label}", test_cf.name()),
        assist_pct_train: percent_on(&train_set.ds),
        assist_pct_test: ev.metrics.assist_pct_label,
        train_windows: train_set.len(),
        train_seconds,
        model: ev.metrics,
        paper,
        never: b.never.metrics,
        threshold: b.threshold.metrics,
        logistic: b.logistic.metrics,
        window_logistic: b.window_logistic.metrics,
        own_rule: own_metrics,
        own_rule_windowed: own_windowed,
        own_rule_params: own_rule.params,
    };
    log(&format!(
        "seed {seed} {:<13} {:<9} {} → {}: model {}% (TPR {}, TNR {}), window logistic {}%, own rule {}% ({}% with the window), never {}%, label {}%, {:.1} s",
        family.name(),
        patient.name(),
        train_cf.name(),
        test_cf.name(),
        fmt_pct(case.model.accuracy),
        fmt_pct(case.model.tpr),
        fmt_pct(case.model.tnr),
        fmt_pct(case.window_logistic.accuracy),
        fmt_pct(case.own_rule.accuracy),
        fmt_pct(case.own_rule_windowed.accuracy),
        fmt_pct(case.never.accuracy),
        fmt_pct(case.assist_pct_test),
        train_seconds
    ));
    Ok(case)
}

fn summarise(family: TherapistFamily, cases: &[&Case]) -> FamilySummary {
    let acc =
        |f: &dyn Fn(&Case) -> f64| Spread::of(&cases.iter().map(|c| f(c)).collect::<Vec<_>>());
    let model = acc(&|c| c.model.accuracy);
    let never = acc(&|c| c.never.accuracy);
    let window_logistic = acc(&|c| c.window_logistic.accuracy);
    let mean = |f: &dyn Fn(&Case) -> f64| acc(f).mean;
    FamilySummary {
        family: family.name(),
        cases: cases.len(),
        model,
        model_tpr: mean(&|c| c.model.tpr),
        model_tnr: mean(&|c| c.model.tnr),
        model_balanced: mean(&|c| c.model.balanced_accuracy),
        paper: cases
            .iter()
            .all(|c| c.paper.is_some())
            .then(|| acc(&|c| c.paper.map_or(f64::NAN, |m| m.accuracy))),
        never,
        threshold: acc(&|c| c.threshold.accuracy),
        logistic: acc(&|c| c.logistic.accuracy),
        window_logistic,
        own_rule: acc(&|c| c.own_rule.accuracy),
        own_rule_windowed: acc(&|c| c.own_rule_windowed.accuracy),
        margin_over_window: model.mean - window_logistic.mean,
        not_below_never: model.mean >= never.mean,
    }
}

/// Runs every case, writing everything under `cfg.out`.
pub fn run(cfg: &GeneraliseConfig, log: &mut dyn FnMut(&str)) -> anyhow::Result<GeneraliseReport> {
    if cfg.seeds.is_empty() || cfg.families.is_empty() {
        anyhow::bail!("no seeds or no therapist families to run");
    }
    std::fs::create_dir_all(&cfg.out).with_context(|| format!("creating {}", cfg.out.display()))?;
    let mut cases = Vec::new();
    for &seed in &cfg.seeds {
        for (fi, &family) in TherapistFamily::ALL.iter().enumerate() {
            if !cfg.families.contains(&family) {
                continue;
            }
            cases.push(
                run_case(cfg, seed, fi, family, log)
                    .with_context(|| format!("seed {seed}, therapist family {}", family.name()))?,
            );
        }
    }
    let families: Vec<FamilySummary> = TherapistFamily::ALL
        .iter()
        .filter(|f| cfg.families.contains(f))
        .map(|&f| {
            let of: Vec<&Case> = cases.iter().filter(|c| c.therapist == f.name()).collect();
            summarise(f, &of)
        })
        .collect();
    let all = Spread::of(&cases.iter().map(|c| c.model.accuracy).collect::<Vec<_>>());
    let targets = Targets {
        mean_accuracy: all.mean,
        worst_case: all.min,
        mean_ge_92: all.mean >= 92.0,
        every_family_beats_window_by_2: families.iter().all(|f| f.margin_over_window >= 2.0),
        never_below_never_assist: families.iter().all(|f| f.not_below_never),
        worst_ge_85: all.min >= 85.0,
    };
    let t = &cfg.train;
    let report = GeneraliseReport {
        cases,
        families,
        targets,
        settings: serde_json::json!({
            "seeds": cfg.seeds,
            "families": cfg.families.iter().map(|f| f.name()).collect::<Vec<_>>(),
            "demo_seconds": cfg.seconds,
            "test_seconds": cfg.test_seconds,
            "window": t.window,
            "train": {
                "epochs": t.epochs, "hidden": t.hidden, "members": t.members, "lr": t.lr,
                "batch": t.batch, "patience": t.patience, "inputs": t.inputs.names(),
                "augment_rotation": t.augment_rotation, "val_split": t.val_split,
                "step_loss_from": t.step_loss_from, "stride": t.stride,
            },
            "compare_paper": cfg.compare_paper,
        }),
    };
    if cfg.plots {
        write_png(&cfg.out.join("accuracy.png"), &report)?;
    }
    super::write_outputs(&cfg.out, &report, &markdown(&report))?;
    Ok(report)
}

fn write_png(path: &Path, r: &GeneraliseReport) -> anyhow::Result<()> {
    let mut groups = Vec::new();
    for f in &r.families {
        let of = |g: fn(&Case) -> f64| -> Vec<f64> {
            r.cases
                .iter()
                .filter(|c| c.therapist == f.family)
                .map(g)
                .collect()
        };
        for (name, values) in [
            ("model", of(|c| c.model.accuracy)),
            ("window", of(|c| c.window_logistic.accuracy)),
            ("never", of(|c| c.never.accuracy)),
        ] {
            if let Some(b) = crate::report::BoxStats::of(&values) {
                groups.push((format!("{} {name}", f.family), b));
            }
        }
    }
    super::boxplot::write_boxplot_png(
        path,
        "accuracy on a new curve, per therapist family",
        "accuracy (%)",
        &groups,
    )
}

/// The table `iart experiment generalise` prints.
pub fn table(r: &GeneraliseReport) -> String {
    let mut s = format!(
        "{:<14} {:>5} {:>9} {:>7} {:>7} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
        "therapist",
        "cases",
        "model",
        "TPR",
        "TNR",
        "bal.acc",
        "paper",
        "window",
        "logistic",
        "threshold",
        "never",
        "own rule",
        "rule@win"
    );
    for f in &r.families {
        s.push_str(&format!(
            "{:<14} {:>5} {:>9} {:>7} {:>7} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
            f.family,
            f.cases,
            fmt_pct(f.model.mean),
            fmt_pct(f.model_tpr),
            fmt_pct(f.model_tnr),
            fmt_pct(f.model_balanced),
            f.paper.map_or("—".to_string(), |p| fmt_pct(p.mean)),
            fmt_pct(f.window_logistic.mean),
            fmt_pct(f.logistic.mean),
            fmt_pct(f.threshold.mean),
            fmt_pct(f.never.mean),
            fmt_pct(f.own_rule.mean),
            fmt_pct(f.own_rule_windowed.mean),
        ));
    }
    let t = &r.targets;
    let mark = |b: bool| if b { "met" } else { "NOT met" };
    s.push_str(&format!(
        "\nmean {}%, worst case {}%. targets: mean ≥ 92%: {}; every family ≥ 2 points over the window logistic: {}; \
         never below never-assist: {}; worst ≥ 85%: {}\n",
        fmt_pct(t.mean_accuracy),
        fmt_pct(t.worst_case),
        mark(t.mean_ge_92),
        mark(t.every_family_beats_window_by_2),
        mark(t.never_below_never_assist),
        mark(t.worst_ge_85)
    ));
    s
}

fn markdown(r: &GeneraliseReport) -> String {
    let mut s = String::from("# Generalisation experiment (domain-randomised simulation)\n\n");
    s.push_str(
        "Each case: one therapist and one patient drawn from their families demonstrate on a curve of one \
         family; the model is trained on that demonstration alone and tested on a curve of another family. \
         Baselines are fitted on the same demonstration. `own rule` is a reference ceiling: a learner told the \
         therapist's family, so the exact rule it follows, fitting only its parameters on the demonstration; `rule@win` is the same rule restarted on each of the \
         model's windows (no state from before it).\n\n```text\n",
    );
    s.push_str(&table(r));
    s.push_str("```\n\n![accuracy](accuracy.png)\n\n| seed | therapist | patient | train curve | test curve | label % | model | TPR | TNR | window | never | own rule | rule@win |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for c in &r.cases {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            c.seed,
            c.therapist,
            c.patient,
            c.train_curve,
            c.test_curve,
            fmt_pct(c.assist_pct_test),
            fmt_pct(c.model.accuracy),
            fmt_pct(c.model.tpr),
            fmt_pct(c.model.tnr),
            fmt_pct(c.window_logistic.accuracy),
            fmt_pct(c.never.accuracy),
            fmt_pct(c.own_rule.accuracy),
            fmt_pct(c.own_rule_windowed.accuracy)
        ));
    }
    s
}

/// The settings of `iart experiment generalise`, as plain values (its flags are
/// [`crate::cli::experiment::GeneraliseArgs`]).
#[derive(Debug, Clone)]
pub struct GeneraliseOptions {
    /// Seeds (one case per seed and therapist family).
    pub seeds: Vec<u64>,
    /// Therapist families (empty: all).
    pub families: Vec<TherapistFamily>,
    /// Length of each demonstration and test recording (s).
    pub seconds: f64,
    /// Training preset (as `iart train --preset`).
    pub preset: train::Preset,
    /// Epochs (default: the preset's).
    pub epochs: Option<usize>,
    /// Samples per window, of the model and of the window baseline (default: the preset's).
    pub window: Option<usize>,
    /// Also train the paper's preset on every case, for comparison (slow).
    pub compare_paper: bool,
    /// Worker threads for training (default: all cores).
    pub threads: Option<usize>,
    /// Print the figures as JSON instead of a table.
    pub json: bool,
    /// Output folder.
    pub out: PathBuf,
    /// Skip the PNG.
    pub no_plots: bool,
}

/// The flags' defaults.
impl Default for GeneraliseOptions {
    fn default() -> Self {
        GeneraliseOptions {
            seeds: (1..=5).collect(),
            families: Vec::new(),
            seconds: 120.0,
            preset: train::Preset::Generalise,
            epochs: None,
            window: None,
            compare_paper: false,
            threads: None,
            json: false,
            out: PathBuf::from("experiments/generalise"),
            no_plots: false,
        }
    }
}

/// `iart experiment generalise`.
pub fn run_cli(a: GeneraliseOptions) -> anyhow::Result<()> {
    if a.out.is_file() {
        anyhow::bail!("--out {} is a file; give a folder", a.out.display());
    }
    let base = a.preset.config();
    let cfg = GeneraliseConfig {
        seeds: a.seeds.clone(),
        families: if a.families.is_empty() {
            TherapistFamily::ALL.to_vec()
        } else {
            a.families.clone()
        },
        seconds: a.seconds,
        test_seconds: a.seconds,
        train: TrainConfig {
            threads: a.threads.unwrap_or(base.threads),
            epochs: a.epochs.unwrap_or(base.epochs),
            window: a.window.unwrap_or(base.window),
            ..base
        },
        compare_paper: a.compare_paper,
        out: a.out.clone(),
        plots: !a.no_plots,
    };
    super::run_cli(a.json, &a.out, |log| run(&cfg, log), table)
}
