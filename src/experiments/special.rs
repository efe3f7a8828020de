//! `iart experiment special`: the paper's special case, assistance when the patient stops, reproduced on
//! the simulator. An `on-stop` therapist, who presses the key when the cursor has nearly stopped for a
//! while whatever the error, demonstrates; an LSTM is trained on that one demonstration as `iart
//! train` trains (the generalise preset by default, `--preset paper` for the paper's); the model then
//! assists in closed loop on a fresh test session (the on-stop therapist's would-be key recorded as the
//! shadow label). The same fresh session is also run with the on-stop therapist assisting and with the
//! generic `history` therapist (error with history) assisting. Reported: box plots of the cursor speed
//! `v` at the off→on switches of the three (the paper's point: low for the on-stop therapist and for the
//! model trained on it, not for the generic therapist), Welch's t-tests between the three pairs, and the
//! model's agreement (accuracy, TPR, TNR) with the on-stop therapist's shadow label.
//!
//! # Decisions
//! - **Speed at the switch**: `v` of the state on which the policy decided to switch on (row `k` with
//!   assistance on and row `k − 1` off, tracking only), as `dagger` does for `e`. A stopped hand still
//!   trembles, so the instantaneous `v` is noisy; the mean `v` over the second before the switch (30
//!   samples at the task's 30 Hz, whatever the model's window) is reported beside it
//!   (`v_mean_1s_at_switch_on`, a second box plot).
//! - **Agreement** is scored on the rows the model decided (warm-up rows left out, as `iart report`
//!   does), against the on-stop therapist's key for the same states.
//! - **Longer sessions than the paper's 2 minutes**: the simulated patient stops only every 20 s or so,
//!   and a 2-minute demonstration holds too few stops (2–9) to learn from or to test on; the defaults
//!   are 5-minute demonstration and test sessions of preset subject 7 (who hesitates often).
//! - **The paper** gives box plots for this case, not numbers; the table states its qualitative finding
//!   beside ours.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use iart_core::sim::{therapist_by_name, Subject, World, WorldConfig};
use serde::Serialize;
use serde_json::json;

use super::boxplot::write_boxplot_png;
use super::dagger::e_at_switch_on;
use super::{at_switch_on, fmt_p, write_outputs};
use crate::eval::metrics::{fmt_pct, Metrics};
use crate::report::{welch_t, BoxStats, TTest};
use crate::sim_cli::closed_loop::{self, LoopMode};
use crate::sim_cli::{self, CurveSpec, SimSpec};
use iart_data::recording::{Row, SessionMode};
use iart_model as model;
use iart_model::Backend;
use iart_train as train;
use iart_train::TrainConfig;

/// The paper's finding for this case (box plots only, no figures).
pub const PAPER_FINDING: &str =
    "speed at assistance on is low for the therapist and the model trained on it";

/// The demonstrating therapist and the generic one.
const ON_STOP: &str = "on-stop";
const GENERIC: &str = "history";

/// The sessions' sample rate (Hz): the task's.
const SPEC_RATE_HZ: f64 = 30.0;

/// The settings of `iart experiment special`, as plain values (its flags are
/// [`crate::cli::experiment::SpecialArgs`]).
#[derive(Debug, Clone)]
pub struct SpecialOptions {
    /// Base seed of the simulations and the training.
    pub seed: u64,
    /// Print the figures as one JSON object.
    pub json: bool,
    /// Output folder (recordings, model, plots, report.md, summary.json).
    pub out: PathBuf,
    /// Preset subject.
    pub subject: u32,
    /// Curve.
    pub curve: String,
    /// Demonstration length (s).
    pub demo_seconds: f64,
    /// Test session length (s).
    pub test_seconds: f64,
    /// Training preset (as `iart train --preset`): `generalise` (the default) or `paper`.
    pub preset: iart_train::Preset,
    /// Training epochs (default: the preset's).
    pub epochs: Option<usize>,
    /// LSTM units (default: the preset's).
    pub hidden: Option<usize>,
    /// Worker threads (default: all cores).
    pub threads: Option<usize>,
    /// Skip the PNG plots.
    pub no_plots: bool,
}

/// The flags' defaults.
impl Default for SpecialOptions {
    fn default() -> Self {
        SpecialOptions {
            seed: 1,
            json: false,
            out: PathBuf::from("experiments/special"),
            subject: 7,
            curve: "helix".into(),
            demo_seconds: 300.0,
            test_seconds: 300.0,
            preset: iart_train::Preset::Generalise,
            epochs: None,
            hidden: None,
            threads: None,
            no_plots: false,
        }
    }
}

/// One policy on the test session.
#[derive(Debug, Clone, Serialize)]
pub struct SpeedFigures {
    /// `therapist` (on-stop), `model`, `history`.
    pub policy: String,
    /// % of tracking rows assisted.
    pub tracking_assist_pct: f64,
    /// Off→on switches while tracking.
    pub switches_on: usize,
    /// `v` (mm/s) at the off→on switches (what the box plot and Welch's tests use).
    pub v_at_switch_on: Option<BoxStats>,
    /// Mean `v` (mm/s) over the second up to each switch.
    pub v_mean_1s_at_switch_on: Option<BoxStats>,
    /// `e` (mm) at the switches.
    pub e_at_switch_on: Option<BoxStats>,
}

/// Welch's p between the three pairs (`v` at the switches).
#[derive(Debug, Clone, Serialize)]
pub struct SpecialWelchP {
    /// On-stop therapist vs model.
    pub therapist_model: f64,
    /// On-stop therapist vs history therapist.
    pub therapist_history: f64,
    /// Model vs history therapist.
    pub model_history: f64,
}

/// The experiment's figures (`--json`).
#[derive(Debug, Clone, Serialize)]
pub struct SpecialReport {
    /// Mean `v` (mm/s) at the switches, per policy (`therapist`, `model`, `history`); null without any.
    pub v_at_switch_on_mean: serde_json::Map<String, serde_json::Value>,
    /// Welch p-values of `v` at the switches.
    pub welch_p: SpecialWelchP,
    /// Welch p-values of the mean `v` over the second up to the switches.
    pub welch_p_1s: SpecialWelchP,
    /// The full tests (`v`, then `v_mean_1s`).
    pub welch: serde_json::Value,
    /// Per policy.
    pub policies: Vec<SpeedFigures>,
    /// The model against the on-stop therapist's shadow key on the test session.
    pub agreement: Metrics,
    /// The demonstration: rows, switches, % assisted.
    pub demo: serde_json::Value,
    /// Training: windows, epochs, seconds.
    pub train: serde_json::Value,
    /// Speed at the switches: therapist and model below the history therapist; model vs history p < 0.01.
    pub targets: serde_json::Value,
    /// The paper's finding.
    pub paper: &'static str,
    /// Settings.
    pub settings: serde_json::Value,
}

/// `v` (mm/s) at each off→on switch while tracking.
pub fn v_at_switch_on(rows: &[Row], assist: &[bool]) -> Vec<f64> {
    at_switch_on(rows, assist, |k| rows[k].features[5] as f64)
}

/// Mean `v` over the `window` rows up to each off→on switch while tracking.
pub fn v_mean_at_switch_on(rows: &[Row], assist: &[bool], window: usize) -> Vec<f64> {
    at_switch_on(rows, assist, |k| {
        let w = &rows[(k + 1).saturating_sub(window.max(1))..=k];
        w.iter().map(|r| r.features[5] as f64).sum::<f64>() / w.len() as f64
    })
}

/// The figures of one policy's run.
pub fn speed_figures(policy: &str, rows: &[Row], assist: &[bool], window: usize) -> SpeedFigures {
    let (mut tr, mut tr_on) = (0usize, 0usize);
    for (r, &a) in rows.iter().zip(assist) {
        if r.tracking() {
            tr += 1;
            tr_on += usize::from(a);
        }
    }
    let v = v_at_switch_on(rows, assist);
    SpeedFigures {
        policy: policy.into(),
        tracking_assist_pct: if tr == 0 {
            f64::NAN
        } else {
            100.0 * tr_on as f64 / tr as f64
        },
        switches_on: v.len(),
        v_at_switch_on: BoxStats::of(&v),
        v_mean_1s_at_switch_on: BoxStats::of(&v_mean_at_switch_on(rows, assist, window)),
        e_at_switch_on: BoxStats::of(&e_at_switch_on(rows, assist)),
    }
}

fn assist_of(rows: &[Row]) -> Vec<bool> {
    rows.iter().map(|r| r.assist == 1).collect()
}

/// Runs the experiment under `a.out`.
pub fn run(a: &SpecialOptions, log: &mut dyn FnMut(&str)) -> anyhow::Result<SpecialReport> {
    if a.out.is_file() {
        anyhow::bail!("--out {} is a file; give a folder", a.out.display());
    }
    let subject = Subject::preset(a.subject)
        .with_context(|| format!("--subject {} is not a preset (1..=9)", a.subject))?;
    for (flag, v) in [
        ("--demo-seconds", a.demo_seconds),
        ("--test-seconds", a.test_seconds),
    ] {
        if !(v.is_finite() && v > 0.0) {
            anyhow::bail!("{flag} {v}: must be a positive number of seconds");
        }
    }
    let cs = CurveSpec::named(&a.curve);
    let curve = sim_cli::load_curve(&cs)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let d = a.preset.config();
    let threads = a.threads.unwrap_or(d.threads);
    let window = d.window;
    // The mean speed "over the second before" a switch is one second of samples whatever the model's
    // window.
    let second = SPEC_RATE_HZ as usize;

    // 1. The on-stop therapist demonstrates.
    let spec = SimSpec {
        curve: curve.clone(),
        curve_label: cs.label(),
        subject: a.subject,
        therapist: ON_STOP.into(),
        assist_returning: false,
        seconds: a.demo_seconds,
        seed: a.seed.wrapping_mul(1000),
        rate_hz: SPEC_RATE_HZ,
    };
    // Each recording with its sidecar, `<name>.csv`; `model` marks a closed-loop (assist) run.
    let save = |name: &str, spec: &SimSpec, rows: &[Row], model: Option<&str>| {
        let mut side = sim_cli::sidecar(spec, rows);
        side.session = name.into();
        side.client = "iart experiment special".into();
        if let Some(m) = model {
            side.mode = SessionMode::Assist;
            side.model = m.into();
        }
        let path = a.out.join(format!("{name}.csv"));
        sim_cli::write_recording(&path, rows, &side).map(|()| path)
    };
    let demo = sim_cli::simulate_rows(&spec)?;
    let demo_path = save("demo-on-stop", &spec, &demo, None)?;
    let demo_fig = speed_figures("demonstration", &demo, &assist_of(&demo), second);
    log(&format!(
        "demonstration: {} rows, {} switches on, {:.1} % of tracking assisted",
        demo.len(),
        demo_fig.switches_on,
        demo_fig.tracking_assist_pct
    ));

    // 2. The model.
    let ds = train::load_files(std::slice::from_ref(&demo_path), window)
        .with_context(|| format!("the demonstration {}", demo_path.display()))?;
    let tcfg = TrainConfig {
        epochs: a.epochs.unwrap_or(d.epochs),
        hidden: a.hidden.unwrap_or(d.hidden),
        threads,
        seed: a.seed,
        ..d
    };
    let t = Instant::now();
    let out = train::train(&ds, &tcfg)?;
    let train_seconds = t.elapsed().as_secs_f64();
    log(&format!(
        "trained on {} windows in {train_seconds:.1} s",
        ds.len()
    ));
    let model_path = a.out.join("model.onnx");
    model::write_onnx(&model_path, &out.weights, &out.meta)?;
    let policy = iart_infer::load_policy(&model_path, Backend::Tract)?;

    // 3. The same fresh test session three ways: on-stop therapist, the model, the history therapist.
    let test_seed = a.seed.wrapping_mul(1000) + 1;
    let th_spec = SimSpec {
        seconds: a.test_seconds,
        seed: test_seed,
        ..spec.clone()
    };
    let th_rows = sim_cli::simulate_rows(&th_spec)?;
    save("test-therapist", &th_spec, &th_rows, None)?;
    let gen_spec = SimSpec {
        therapist: GENERIC.into(),
        ..th_spec.clone()
    };
    let gen_rows = sim_cli::simulate_rows(&gen_spec)?;
    save("test-history", &gen_spec, &gen_rows, None)?;
    let th = therapist_by_name(ON_STOP, false).context("on-stop therapist")?;
    let mut w = World::new(
        curve.clone(),
        subject,
        th,
        WorldConfig {
            seed: test_seed,
            ..WorldConfig::default()
        },
    )?;
    let m = closed_loop::run(policy.as_ref(), &mut w, a.test_seconds, LoopMode::Assist)?;
    save("test-model", &th_spec, &m.rows, Some(policy.id()))?;
    let (mut labels, mut preds) = (Vec::new(), Vec::new());
    for (r, &l) in m.rows.iter().zip(&m.therapist_on) {
        if r.source != 0 {
            labels.push(l);
            preds.push(r.assist == 1);
        }
    }
    let agreement = Metrics::of(&labels, &preds);

    let runs: [(&str, &[Row]); 3] = [
        ("therapist", &th_rows),
        ("model", &m.rows),
        ("history", &gen_rows),
    ];
    let policies: Vec<SpeedFigures> = runs
        .iter()
        .map(|(n, rows)| speed_figures(n, rows, &assist_of(rows), second))
        .collect();
    let v: Vec<Vec<f64>> = runs
        .iter()
        .map(|(_, rows)| v_at_switch_on(rows, &assist_of(rows)))
        .collect();
    let v1s: Vec<Vec<f64>> = runs
        .iter()
        .map(|(_, rows)| v_mean_at_switch_on(rows, &assist_of(rows), second))
        .collect();
    let pairs = |x: &[Vec<f64>]| -> Vec<(&'static str, Option<TTest>)> {
        vec![
            ("therapist_model", welch_t(&x[0], &x[1])),
            ("therapist_history", welch_t(&x[0], &x[2])),
            ("model_history", welch_t(&x[1], &x[2])),
        ]
    };
    let (tests, tests_1s) = (pairs(&v), pairs(&v1s));
    let p_of = |t: &[(&str, Option<TTest>)]| {
        let p = |k: usize| t[k].1.map(|t| t.p).unwrap_or(f64::NAN);
        SpecialWelchP {
            therapist_model: p(0),
            therapist_history: p(1),
            model_history: p(2),
        }
    };
    let (welch_p, welch_p_1s) = (p_of(&tests), p_of(&tests_1s));
    let as_map = |t: &[(&str, Option<TTest>)]| {
        json!(t
            .iter()
            .map(|(k, t)| (k.to_string(), json!(t)))
            .collect::<serde_json::Map<_, _>>())
    };
    let mean_of = |k: usize| policies[k].v_at_switch_on.map(|b| b.mean);
    let below = |k: usize| matches!((mean_of(k), mean_of(2)), (Some(x), Some(h)) if x < h);
    let report = SpecialReport {
        v_at_switch_on_mean: policies
            .iter()
            .map(|p| (p.policy.clone(), json!(p.v_at_switch_on.map(|b| b.mean))))
            .collect(),
        targets: json!({
            "therapist_below_history": below(0),
            "model_below_history": below(1),
            "welch_p_model_history_lt_0_01": welch_p.model_history < 0.01,
            "welch_p_1s_model_history_lt_0_01": welch_p_1s.model_history < 0.01,
        }),
        welch_p,
        welch_p_1s,
        welch: json!({"v": as_map(&tests), "v_mean_1s": as_map(&tests_1s)}),
        policies,
        agreement,
        demo: json!({
            "rows": demo.len(), "switches_on": demo_fig.switches_on,
            "tracking_assist_pct": demo_fig.tracking_assist_pct,
            "v_at_switch_on": demo_fig.v_at_switch_on,
        }),
        train: json!({
            "windows": ds.len(), "epochs": out.epochs_run, "seconds": train_seconds,
            "threads": threads, "model": policy.id(),
            "members": out.meta.provenance.get("members"),
        }),
        paper: PAPER_FINDING,
        settings: json!({
            "seed": a.seed, "subject": a.subject, "curve": cs.label(), "demo_seconds": a.demo_seconds,
            "test_seconds": a.test_seconds, "preset": a.preset, "epochs": tcfg.epochs,
            "hidden": tcfg.hidden, "window": window, "members": tcfg.members,
            "demonstrator": ON_STOP, "generic": GENERIC,
        }),
    };
    let mut plots = Vec::new();
    if !a.no_plots {
        let boxes = |pick: fn(&SpeedFigures) -> Option<BoxStats>| -> Vec<(String, BoxStats)> {
            report
                .policies
                .iter()
                .filter_map(|p| pick(p).map(|b| (p.policy.clone(), b)))
                .collect()
        };
        let v_groups = boxes(|p| p.v_at_switch_on);
        if !v_groups.is_empty() {
            write_boxplot_png(
                &a.out.join("v_switch_on.png"),
                "cursor speed v when assistance switches on (tracking)",
                "v (mm/s)",
                &v_groups,
            )?;
            plots.push("v_switch_on.png");
            write_boxplot_png(
                &a.out.join("v1s_switch_on.png"),
                "mean speed over the second before assistance switches on",
                "mean v (mm/s)",
                &boxes(|p| p.v_mean_1s_at_switch_on),
            )?;
            plots.push("v1s_switch_on.png");
        }
        crate::plot::write_loss_png(&a.out.join("loss.png"), &out.losses, &out.val_losses)?;
        plots.push("loss.png");
    }
    write_outputs(&a.out, &report, &markdown(&report, &plots))?;
    Ok(report)
}

/// The table printed by `iart experiment special`.
pub fn table(r: &SpecialReport) -> String {
    let f = |v: Option<f64>| v.map(|v| format!("{v:.1}")).unwrap_or("—".into());
    let mut s = format!(
        "{:<12} {:>8} {:>5} {:>8} {:>7} {:>7} {:>7} {:>9} {:>8}\n",
        "switch on", "track %", "n", "v mean", "v q1", "v med", "v q3", "v̄1s mean", "e mean"
    );
    for p in &r.policies {
        let b = p.v_at_switch_on;
        s += &format!(
            "{:<12} {:>8} {:>5} {:>8} {:>7} {:>7} {:>7} {:>9} {:>8}\n",
            p.policy,
            fmt_pct(p.tracking_assist_pct),
            p.switches_on,
            f(b.map(|b| b.mean)),
            f(b.map(|b| b.q1)),
            f(b.map(|b| b.median)),
            f(b.map(|b| b.q3)),
            f(p.v_mean_1s_at_switch_on.map(|b| b.mean)),
            f(p.e_at_switch_on.map(|b| b.mean)),
        );
    }
    s += &format!(
        "\nWelch p (v at switch on): therapist–model {}, therapist–history {}, model–history {}\n",
        fmt_p(r.welch_p.therapist_model),
        fmt_p(r.welch_p.therapist_history),
        fmt_p(r.welch_p.model_history)
    );
    s += &format!(
        "Welch p (mean v over the second before): therapist–model {}, therapist–history {}, model–history {}\n",
        fmt_p(r.welch_p_1s.therapist_model),
        fmt_p(r.welch_p_1s.therapist_history),
        fmt_p(r.welch_p_1s.model_history)
    );
    s += &format!(
        "model vs on-stop therapist (shadow key): accuracy {}, TPR {}, TNR {} (n = {})\n",
        fmt_pct(r.agreement.accuracy),
        fmt_pct(r.agreement.tpr),
        fmt_pct(r.agreement.tnr),
        r.agreement.n
    );
    let low = |k: &str| r.targets[k].as_bool().unwrap_or(false);
    s += &format!(
        "\n{:<40} {}\n{:<40} {}\n",
        "paper (RA-L 2020, box plots)",
        PAPER_FINDING,
        "this run",
        match (low("therapist_below_history"), low("model_below_history")) {
            (true, true) =>
                "therapist and model switch on at a lower speed than the history therapist",
            (true, false) => "therapist below the history therapist, the model not",
            (false, true) => "model below the history therapist, the therapist not",
            (false, false) => "neither switches on at a lower speed than the history therapist",
        }
    );
    s += &format!("targets: {}\n", r.targets);
    s
}

fn markdown(r: &SpecialReport, plots: &[&str]) -> String {
    let mut md = String::from("# Special case: assistance when the patient stops (simulated)\n\n");
    md += "An `on-stop` therapist (assists when the cursor's mean speed has stayed below 10 mm/s for 0.6 s, \
           whatever the error) demonstrates; an LSTM is trained on it; the model then assists in closed loop \
           on a fresh test session (the on-stop therapist's key recorded as the shadow label). The same \
           session is also run with the on-stop therapist and with the generic `history` therapist \
           assisting. Compared: the cursor speed `v` when assistance switches on while tracking. Files: \
           `demo-on-stop.csv`, `model.onnx`, `test-*.csv`, `summary.json`.\n\n```text\n";
    md += &table(r);
    md += "```\n\n";
    for p in plots {
        md += &format!("![{p}]({p})\n\n");
    }
    md
}

/// `iart experiment special`.
pub fn run_cli(a: SpecialOptions) -> anyhow::Result<()> {
    super::run_cli(a.json, &a.out, |log| run(&a, log), table)
}
