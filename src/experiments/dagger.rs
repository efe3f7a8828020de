//! `iart experiment dagger`: the paper's DAgger correction (Sec. V-C). A `too-often` therapist, who also
//! assists while the patient returns to the start, demonstrates; a model is trained on that and
//! registered as the patient's `v1`; the simulated patient then runs a dagger session with the model
//! assisting and the override rule ("no assistance while returning; assistance only for larger
//! deviations") pressing the key; `iart retrain`'s library function (β = 20) trains `v2` from the
//! demonstration plus the overrides. All three are then run on the same fresh test session (therapist
//! assisting, v1 assisting, the last version assisting) and compared: the position error `e` while
//! assistance is on during tracking (box plots, Welch's t-tests between the three pairs), and the share
//! of returning time assisted (the paper: 62.18 % before → 28.25 % after). With `--iterations N` the
//! dagger session and retraining repeat N times, each with the newest model, as in Ross et al.'s DAgger.
//!
//! Decision: the box plots and Welch's tests use **one value per assistance episode**, the mean `e` over
//! the episode's tracking samples (`e_episode_mean`). The override rule acts on exactly that quantity
//! (assistance refused while `e` is below `off_mm`), so a model that learned it keeps assistance on only
//! while the deviation is large. All assisted samples (`e_when_on`) would count an episode once per frame,
//! and those frames are strongly correlated, which makes Welch's p far too small; `e` at the off→on switch
//! (`e_at_switch_on`, also reported) is dominated by how fast the error rises during the policy's own
//! reaction time, not by the threshold it learned.
//!
//! Decisions about the simulated patient and the training, each with a flag to undo it:
//! - **The bridge's force** (`--ideal-force` to undo): the simulator applies the haptic bridge's gain
//!   ramp, 0.88 N clamp and rate limit ([`iart_core::control::ForceShaper`], the same code the bridge
//!   runs). The ideal ER force pulls with up to 13 N at the start of a return and yanks the hand at
//!   ~500 mm/s, which no Touch does.
//! - **The override key while returning** (`--no-override-hold`, `--no-override-anticipate`): once the
//!   patient has pressed "off" in a return they hold it to the end of the return, and from then on they
//!   hold it from the first frame of each return ([`OverrideRule`]). A patient who presses only after
//!   each switch-on leaves the switch-on itself unlabelled, so the model keeps switching on a few frames
//!   into every return.
//! - **The patient remembers between sessions** (`--no-override-remember`): a patient who learned in
//!   one dagger session to hold the off key from the start of each return does so from the start of
//!   the next ([`OverrideKey::next_session`]), instead of waiting for the new model to assist a return
//!   first.
//! - **Reaction time in the retrain**: `iart retrain --reaction-s` is the override delay, so the model's
//!   decision over the reaction time before each press counts as overridden too.
//! - **Training** (`--preset`, `--warm-start`): v1 and every retrain use `iart train`'s default preset
//!   (a committee of small LSTMs on e, v and is_track), and each retrain trains afresh on the
//!   demonstration plus every override so far, as `iart retrain` does without `--warm-start`. A
//!   warm-started committee kept assisting returns on 4 of seeds 1–10 (8.6–14.3 % of returning time): the
//!   patient, holding the off key from the start of each return, never shows it an assisted return
//!   labelled "off", and fine-tuning for 12 epochs moves a model that learned the demonstration's
//!   assisted returns too little. `--preset paper --warm-start --iterations 2` is the previous setting.
//! - **Rotation augmentation** (`--no-augment-rotation`): on, as in the imitation experiment. Without it
//!   the model fits the demonstration's assisted returns ("on") and the overridden ones ("off") apart
//!   by details of the error vector, and a return it starts assisting looks like a demonstrated one to
//!   it, so it stays on: the share of returning time assisted after DAgger was 15–45 % over seeds
//!   1–3, against 3–17 % with it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use iart_core::control::ForceLimits;
use iart_core::sim::{therapist_by_name, OverrideKey, OverrideRule, Subject, World, WorldConfig};
use serde::Serialize;
use serde_json::json;

use super::boxplot::write_boxplot_png;
use crate::dagger::{self, RetrainConfig};
use crate::registry::Registry;
use crate::report::{welch_t, BoxStats, TTest};
use crate::sim_cli::closed_loop::{self, LoopMode};
use crate::sim_cli::{self, CurveSpec, SimSpec};
use iart_data::recording::{Ended, Row, SessionMode, Sidecar};
use iart_model::Backend;
use iart_train as train;
use iart_train::TrainConfig;

/// The paper's DAgger figures.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PaperDagger {
    /// Returning time assisted before DAgger (%).
    pub returning_assist_pct_before: f64,
    /// After (%).
    pub returning_assist_pct_after: f64,
}

/// RA-L 2020, Sec. V-C.
pub const PAPER: PaperDagger = PaperDagger {
    returning_assist_pct_before: 62.18,
    returning_assist_pct_after: 28.25,
};

/// The settings of `iart experiment dagger`, as plain values (its flags are
/// [`crate::cli::experiment::DaggerArgs`]).
#[derive(Debug, Clone)]
pub struct DaggerOptions {
    /// Base seed of the simulations and the training.
    pub seed: u64,
    /// Print the figures as one JSON object.
    pub json: bool,
    /// Output folder (data/, models/, plots, report.md, summary.json).
    pub out: PathBuf,
    /// Preset subject.
    pub subject: u32,
    /// Curve. The default is the straight `line` because its end is 130 mm from its start, so every
    /// return lasts about 3 s: the helix ends 30 mm above its start, a return there lasts under a second
    /// and a 60 s session has two, too few to measure the share of returning time assisted.
    pub curve: String,
    /// Demonstration length (s).
    pub demo_seconds: f64,
    /// DAgger (override) session length (s).
    pub dagger_seconds: f64,
    /// Test session length (s): long enough for some 40 assistance episodes per policy.
    pub test_seconds: f64,
    /// Training preset of v1 and of each retrain (as `iart train --preset`): `generalise` (the
    /// default) or `paper`.
    pub preset: train::Preset,
    /// Epochs of the initial training (default: the preset's; the paper preset here: 60).
    pub epochs: Option<usize>,
    /// Epochs of the retraining (default: `iart retrain`'s default for the mode).
    pub retrain_epochs: Option<usize>,
    /// Fine-tune the current model at each retrain (`iart retrain --warm-start`) instead of training
    /// the preset's model from scratch on the demonstration plus every override so far.
    pub warm_start: bool,
    /// DAgger iterations (session with the current model, then retrain), as in Ross et al.'s DAgger:
    /// one round corrects what the model did in the first session, the next what the corrected model
    /// then does. Three: after two, a model that stopped assisting returns could also have stopped
    /// assisting large errors (seed 9: 21 of 1,198 tracking rows above the patient's 12 mm assisted),
    /// and only a third session shows it that.
    pub iterations: usize,
    /// β.
    pub beta: f32,
    /// The patient's override rule: asks for assistance the model is not giving above this error (mm).
    pub override_on_mm: f64,
    /// The patient's override rule: refuses assistance the model is giving below this error (mm).
    pub override_off_mm: f64,
    /// The patient's reaction time before pressing the override key (s).
    pub override_delay_s: f64,
    /// The patient lets go of the off key as soon as the model stops by itself during a return,
    /// instead of holding it until tracking resumes.
    pub no_override_hold: bool,
    /// The patient does not learn to hold the off key from the start of a return: every return waits
    /// for the model to assist and for the reaction delay.
    pub no_override_anticipate: bool,
    /// The patient forgets between dagger sessions that the model assisted returns: each session's
    /// key starts waiting for the model again instead of holding "off" from the start of every return.
    pub no_override_remember: bool,
    /// Train without the rotation augmentation (`iart train --augment-rotation`), which is on by
    /// default as in the imitation experiment.
    pub no_augment_rotation: bool,
    /// Apply the ideal ER force in the simulator (on and off at once, unbounded) instead of the haptic
    /// bridge's shaping (100 ms gain ramp, 0.88 N clamp, 20 N/s rate limit).
    pub ideal_force: bool,
    /// LSTM units, per committee member (default: the preset's).
    pub hidden: Option<usize>,
    /// Worker threads (default: all cores).
    pub threads: Option<usize>,
    /// Skip the PNG plots.
    pub no_plots: bool,
}

/// The flags' defaults.
impl Default for DaggerOptions {
    fn default() -> Self {
        let rule = OverrideRule::default();
        DaggerOptions {
            seed: 1,
            json: false,
            out: PathBuf::from("experiments/dagger"),
            subject: 5,
            curve: "line".into(),
            demo_seconds: 120.0,
            dagger_seconds: 60.0,
            test_seconds: 180.0,
            preset: train::Preset::Generalise,
            epochs: None,
            retrain_epochs: None,
            warm_start: false,
            iterations: 3,
            beta: dagger::DEFAULT_BETA,
            override_on_mm: rule.on_mm,
            override_off_mm: rule.off_mm,
            override_delay_s: rule.delay_s,
            no_override_hold: false,
            no_override_anticipate: false,
            no_override_remember: false,
            no_augment_rotation: false,
            ideal_force: false,
            hidden: None,
            threads: None,
            no_plots: false,
        }
    }
}

/// One policy on the test session.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyFigures {
    /// `therapist`, `model`, `modified`.
    pub policy: String,
    /// % of returning rows assisted.
    pub returning_assist_pct: f64,
    /// % of tracking rows assisted.
    pub tracking_assist_pct: f64,
    /// `e` (mm) of tracking rows with assistance on.
    pub e_when_on: Option<BoxStats>,
    /// `e` (mm) at the off→on switches while tracking.
    pub e_at_switch_on: Option<BoxStats>,
    /// Mean `e` (mm) of each assistance episode's tracking samples (what the box plot and Welch's tests
    /// use; see the module doc).
    pub e_episode_mean: Option<BoxStats>,
}

/// Welch's p between the three pairs.
#[derive(Debug, Clone, Serialize)]
pub struct WelchP {
    /// Therapist vs model.
    pub therapist_model: f64,
    /// Therapist vs modified model.
    pub therapist_modified: f64,
    /// Model vs modified model.
    pub model_modified: f64,
}

/// The experiment's figures (`--json`).
#[derive(Debug, Clone, Serialize)]
pub struct DaggerReport {
    /// Model v1's share of returning time assisted on the test session (%).
    pub returning_assist_pct_before: f64,
    /// Model v2's (%).
    pub returning_assist_pct_after: f64,
    /// Welch p-values of `e` at assistance on.
    pub welch_p: WelchP,
    /// The full tests.
    pub welch: serde_json::Value,
    /// Per policy.
    pub policies: Vec<PolicyFigures>,
    /// Overridden rows in the dagger session, and how many while returning.
    pub overrides: usize,
    /// Overrides while returning.
    pub overrides_returning: usize,
    /// The retrain's wall time (s), its training time and windows.
    pub retrain: serde_json::Value,
    /// Targets: before > 60 %, after < 10 %, Welch p < 0.01 (therapist/model vs modified).
    pub targets: serde_json::Value,
    /// The paper.
    pub paper: PaperDagger,
    /// Settings.
    pub settings: serde_json::Value,
}

const PATIENT: &str = "sim-dagger";

fn sidecar(
    mode: SessionMode,
    session: &str,
    model: &str,
    rows: usize,
    extra: serde_json::Value,
) -> Sidecar {
    Sidecar {
        protocol_version: 1,
        session: session.into(),
        client: "iart experiment dagger".into(),
        patient: PATIENT.into(),
        mode,
        model_requested: String::new(),
        model: model.into(),
        started_utc: "1970-01-01T00:00:00Z".into(),
        started_unix: 0.0,
        samples: rows as u64,
        seq_gaps: 0,
        ended: Ended::Bye,
        extra: match extra {
            serde_json::Value::Object(m) => m,
            _ => Default::default(),
        },
    }
}

/// Share of returning / tracking rows assisted and `e` of the assisted tracking rows.
pub fn policy_figures(policy: &str, rows: &[Row], assist: &[bool]) -> PolicyFigures {
    let (mut ret, mut ret_on, mut tr, mut tr_on) = (0usize, 0usize, 0usize, 0usize);
    let mut e = Vec::new();
    for (r, &a) in rows.iter().zip(assist) {
        if !r.tracking() {
            ret += 1;
            ret_on += usize::from(a);
        } else {
            tr += 1;
            if a {
                tr_on += 1;
                e.push(r.features[3] as f64);
            }
        }
    }
    let pct = |a: usize, b: usize| {
        if b == 0 {
            f64::NAN
        } else {
            100.0 * a as f64 / b as f64
        }
    };
    PolicyFigures {
        policy: policy.into(),
        returning_assist_pct: pct(ret_on, ret),
        tracking_assist_pct: pct(tr_on, tr),
        e_when_on: BoxStats::of(&e),
        e_at_switch_on: BoxStats::of(&e_at_switch_on(rows, assist)),
        e_episode_mean: BoxStats::of(&e_episode_mean(rows, assist)),
    }
}

/// The mean `e` (mm) of each assistance episode (a run of assisted rows) over its tracking rows; an
/// episode with no tracking row gives nothing.
pub fn e_episode_mean(rows: &[Row], assist: &[bool]) -> Vec<f64> {
    let mut out = Vec::new();
    let (mut sum, mut n) = (0.0f64, 0usize);
    let mut close = |sum: &mut f64, n: &mut usize| {
        if *n > 0 {
            out.push(*sum / *n as f64);
        }
        (*sum, *n) = (0.0, 0);
    };
    for (r, &a) in rows.iter().zip(assist) {
        if !a {
            close(&mut sum, &mut n);
        } else if r.tracking() {
            sum += r.features[3] as f64;
            n += 1;
        }
    }
    close(&mut sum, &mut n);
    out
}

/// `e` (mm) at each off→on switch of assistance while tracking: where a policy decides to start helping.
pub fn e_at_switch_on(rows: &[Row], assist: &[bool]) -> Vec<f64> {
    super::at_switch_on(rows, assist, |k| rows[k].features[3] as f64)
}

fn world(
    cfg_seed: u64,
    subject: u32,
    curve: &iart_core::Curve,
    limits: Option<ForceLimits>,
) -> anyhow::Result<World> {
    let s = Subject::preset(subject)
        .with_context(|| format!("subject {subject} is not a preset (1..=9)"))?;
    let th = therapist_by_name("too-often", true).context("too-often therapist")?;
    Ok(World::new(
        curve.clone(),
        s,
        th,
        WorldConfig {
            seed: cfg_seed,
            limits,
            ..WorldConfig::default()
        },
    )?)
}

/// Runs the experiment under `a.out`.
pub fn run(a: &DaggerOptions, log: &mut dyn FnMut(&str)) -> anyhow::Result<DaggerReport> {
    if a.out.is_file() {
        anyhow::bail!("--out {} is a file; give a folder", a.out.display());
    }
    let data = a.out.join("data");
    let models = a.out.join("models");
    let pdir = data.join(PATIENT);
    for d in [&pdir, &models.join(PATIENT)] {
        if d.exists() {
            std::fs::remove_dir_all(d)
                .with_context(|| format!("clearing the previous run's {}", d.display()))?;
        }
    }
    std::fs::create_dir_all(&pdir).with_context(|| format!("creating {}", pdir.display()))?;
    let cs = CurveSpec::named(&a.curve);
    let curve = sim_cli::load_curve(&cs)?;
    let d = a.preset.config();
    let threads = a.threads.unwrap_or(d.threads);
    // The paper preset's 400 epochs overfit one 120 s demonstration; this experiment ran it at 60.
    let epochs = a.epochs.unwrap_or(match a.preset {
        train::Preset::Paper => 60,
        train::Preset::Generalise => d.epochs,
    });
    let hidden = a.hidden.unwrap_or(d.hidden);
    let limits = (!a.ideal_force).then(ForceLimits::default);

    // 1. Demonstration by the too-often therapist, assisting while returning too.
    let spec = SimSpec {
        curve: curve.clone(),
        curve_label: cs.label(),
        subject: a.subject,
        therapist: "too-often".into(),
        assist_returning: true,
        seconds: a.demo_seconds,
        seed: a.seed.wrapping_mul(1000),
        rate_hz: 30.0,
    };
    let demo = sim_cli::simulate_rows_with(&spec, limits)?;
    let demo_path = pdir.join("demo-1.csv");
    let mut side = sim_cli::sidecar(&spec, &demo);
    side.patient = PATIENT.into();
    side.session = "demo-1".into();
    sim_cli::write_recording(&demo_path, &demo, &side)?;

    // 2. The initial model, registered and promoted as v1.
    let ds = train::load_files(std::slice::from_ref(&demo_path), d.window)?;
    let tcfg = TrainConfig {
        epochs,
        hidden,
        threads,
        seed: a.seed,
        augment_rotation: !a.no_augment_rotation,
        ..d.clone()
    };
    let t = Instant::now();
    let out = train::train(&ds, &tcfg)?;
    log(&format!(
        "trained v1 on {} windows in {:.1} s",
        ds.len(),
        t.elapsed().as_secs_f64()
    ));
    let reg = Registry::open(&models, PATIENT)?;
    let v1 = reg.add(
        &out.weights,
        &out.meta,
        "train",
        None,
        json!({"epochs": epochs, "data": "demo-1.csv"}),
    )?;
    reg.promote(v1.version)?;
    let v1_path = reg.path_of(&v1.file);
    let p1 = iart_infer::load_policy(&v1_path, Backend::Tract)?;

    // 3–4. DAgger iterations: the current model assists, the patient overrides, `iart retrain`'s library
    // function (β) trains the next version from the demonstration plus every override so far.
    let rule = OverrideRule {
        on_mm: a.override_on_mm,
        off_mm: a.override_off_mm,
        delay_s: a.override_delay_s,
        hold_returning: !a.no_override_hold,
        anticipate_returns: !a.no_override_anticipate,
    };
    let (mut overrides, mut overrides_returning) = (0usize, 0usize);
    let mut rounds = Vec::new();
    let mut current = iart_infer::load_policy(&v1_path, Backend::Tract)?;
    let mut rt = None;
    let mut slowest_retrain = 0.0f64;
    let mut key = OverrideKey::new(rule);
    for it in 1..=a.iterations.max(1) {
        key = if a.no_override_remember {
            OverrideKey::new(rule)
        } else {
            key.next_session()
        };
        let anticipating = key.anticipates();
        let session = format!("dagger-{it}");
        let seed = a.seed.wrapping_mul(1000) + 1 + 10 * (it as u64 - 1);
        let mut w = world(seed, a.subject, &curve, limits)?;
        let run = closed_loop::run(
            current.as_ref(),
            &mut w,
            a.dagger_seconds,
            LoopMode::Dagger(key),
        )?;
        key = run.key.context("a dagger run returns its key")?;
        let n = run.rows.iter().filter(|r| r.label != 0).count();
        let n_ret = run
            .rows
            .iter()
            .filter(|r| r.label != 0 && !r.tracking())
            .count();
        overrides += n;
        overrides_returning += n_ret;
        crate::sim_cli::write_recording(
            &pdir.join(format!("{session}.csv")),
            &run.rows,
            &sidecar(
                SessionMode::Dagger,
                &session,
                current.id(),
                run.rows.len(),
                json!({"override_rule": rule, "anticipating_from_start": anticipating, "subject": a.subject, "curve": cs.label()}),
            ),
        )?;
        log(&format!(
            "{session} ({}): {} rows, {n} overridden ({n_ret} while returning)",
            current.id(),
            run.rows.len()
        ));
        let rcfg = RetrainConfig {
            patient: PATIENT.into(),
            data_dir: data.clone(),
            models_dir: models.clone(),
            beta: a.beta,
            warm_start: a.warm_start,
            reaction_s: a.override_delay_s,
            train: TrainConfig {
                epochs: a.retrain_epochs.unwrap_or(if a.warm_start {
                    dagger::WARM_EPOCHS
                } else {
                    epochs
                }),
                hidden,
                threads,
                seed: a.seed + it as u64,
                augment_rotation: !a.no_augment_rotation,
                ..d.clone()
            },
            promote: true,
        };
        let r = dagger::retrain(&rcfg)?;
        log(&format!(
            "retrained {} ({} + {} windows) in {:.1} s ({:.1} s training)",
            r.entry.file, r.demo_windows, r.override_windows, r.total_seconds, r.train_seconds
        ));
        rounds.push(json!({
            "session": session, "model": current.id(), "rows": run.rows.len(), "overrides": n,
            "anticipating_from_start": anticipating,
            "overrides_returning": n_ret, "retrained": r.entry.file, "epochs": r.epochs,
            "demo_windows": r.demo_windows, "override_windows": r.override_windows,
            "total_seconds": r.total_seconds, "train_seconds": r.train_seconds,
        }));
        current = iart_infer::load_policy(&reg.path_of(&r.entry.file), Backend::Tract)?;
        slowest_retrain = slowest_retrain.max(r.total_seconds);
        rt = Some(r);
    }
    let rt = rt.context("no DAgger iteration ran")?;
    let p2 = current;

    // 5. The same fresh test session, three ways.
    let test_seed = a.seed.wrapping_mul(1000) + 2;
    let th_spec = SimSpec {
        seconds: a.test_seconds,
        seed: test_seed,
        ..spec.clone()
    };
    let th_rows = sim_cli::simulate_rows_with(&th_spec, limits)?;
    let th_assist: Vec<bool> = th_rows.iter().map(|r| r.assist == 1).collect();
    let mut runs = Vec::new();
    for (name, p) in [("model", &p1), ("modified", &p2)] {
        let mut w = world(test_seed, a.subject, &curve, limits)?;
        let r = closed_loop::run(p.as_ref(), &mut w, a.test_seconds, LoopMode::Assist)?;
        let assist: Vec<bool> = r.rows.iter().map(|r| r.assist == 1).collect();
        crate::sim_cli::write_recording(
            &a.out.join(format!("test-{name}.csv")),
            &r.rows,
            &sidecar(
                SessionMode::Assist,
                &format!("test-{name}"),
                p.id(),
                r.rows.len(),
                json!({}),
            ),
        )?;
        runs.push((name, r.rows, assist));
    }
    let policies = vec![
        policy_figures("therapist", &th_rows, &th_assist),
        policy_figures("model", &runs[0].1, &runs[0].2),
        policy_figures("modified", &runs[1].1, &runs[1].2),
    ];
    let e_th = e_episode_mean(&th_rows, &th_assist);
    let e_m = e_episode_mean(&runs[0].1, &runs[0].2);
    let e_x = e_episode_mean(&runs[1].1, &runs[1].2);
    let tests: Vec<(&str, Option<TTest>)> = vec![
        ("therapist_model", welch_t(&e_th, &e_m)),
        ("therapist_modified", welch_t(&e_th, &e_x)),
        ("model_modified", welch_t(&e_m, &e_x)),
    ];
    let p_of = |k: usize| tests[k].1.map(|t| t.p).unwrap_or(f64::NAN);
    let welch_p = WelchP {
        therapist_model: p_of(0),
        therapist_modified: p_of(1),
        model_modified: p_of(2),
    };
    let before = policies[1].returning_assist_pct;
    let after = policies[2].returning_assist_pct;
    let report = DaggerReport {
        returning_assist_pct_before: before,
        returning_assist_pct_after: after,
        targets: json!({
            "before_gt_60": before > 60.0,
            "after_lt_10": after < 10.0,
            "welch_p_lt_0_01": welch_p.therapist_modified < 0.01 && welch_p.model_modified < 0.01,
            "retrain_le_10_s": slowest_retrain <= 10.0,
        }),
        welch_p,
        welch: json!(tests
            .iter()
            .map(|(k, t)| (k.to_string(), json!(t)))
            .collect::<serde_json::Map<_, _>>()),
        policies,
        overrides,
        overrides_returning,
        retrain: json!({
            "file": rt.entry.file, "warm_start": a.warm_start, "beta": a.beta, "epochs": rt.epochs,
            "demo_windows": rt.demo_windows, "override_windows": rt.override_windows,
            "total_seconds": rt.total_seconds, "train_seconds": rt.train_seconds, "threads": threads,
            "iterations": rounds,
        }),
        paper: PAPER,
        settings: json!({
            "seed": a.seed, "subject": a.subject, "curve": cs.label(), "demo_seconds": a.demo_seconds,
            "dagger_seconds": a.dagger_seconds, "iterations": a.iterations, "test_seconds": a.test_seconds, "epochs": epochs,
            "preset": a.preset, "hidden": hidden, "override_rule": rule, "override_remembered": !a.no_override_remember, "force_limits": limits,
            "augment_rotation": !a.no_augment_rotation, "therapist": "too-often (assisting while returning)",
        }),
    };
    let mut plots = Vec::new();
    if !a.no_plots {
        let groups: Vec<(String, BoxStats)> = report
            .policies
            .iter()
            .filter_map(|p| p.e_episode_mean.map(|b| (p.policy.clone(), b)))
            .collect();
        if !groups.is_empty() {
            write_boxplot_png(
                &a.out.join("e_assisted.png"),
                "error e while assistance is on (tracking), mean per episode",
                "e (mm)",
                &groups,
            )?;
            plots.push("e_assisted.png");
        }
        crate::plot::write_loss_png(&a.out.join("v1.loss.png"), &out.losses, &out.val_losses)?;
        plots.push("v1.loss.png");
    }
    write_outputs(&a.out, &report, &plots)?;
    Ok(report)
}

/// The table printed by `iart experiment dagger`.
pub fn table(r: &DaggerReport) -> String {
    use crate::eval::metrics::fmt_pct;
    let mut s = format!(
        "{:<34} {:>12} {:>12}\n",
        "returning time assisted", "this run", "paper"
    );
    s += &format!(
        "{:<34} {:>12} {:>12}\n",
        "before DAgger (model v1) %",
        fmt_pct(r.returning_assist_pct_before),
        fmt_pct(PAPER.returning_assist_pct_before)
    );
    s += &format!(
        "{:<34} {:>12} {:>12}\n",
        "after DAgger (modified, last) %",
        fmt_pct(r.returning_assist_pct_after),
        fmt_pct(PAPER.returning_assist_pct_after)
    );
    s += &format!(
        "\n{:<12} {:>10} {:>10} {:>8} {:>8} {:>8} {:>7} {:>10}\n",
        "policy", "return %", "track %", "e mean", "e q1", "e med", "e q3", "episodes"
    );
    for p in &r.policies {
        let b = p.e_episode_mean;
        let f = |v: Option<f64>| v.map(|v| format!("{v:.2}")).unwrap_or("—".into());
        s += &format!(
            "{:<12} {:>10} {:>10} {:>8} {:>8} {:>8} {:>7} {:>10}\n",
            p.policy,
            fmt_pct(p.returning_assist_pct),
            fmt_pct(p.tracking_assist_pct),
            f(b.map(|b| b.mean)),
            f(b.map(|b| b.q1)),
            f(b.map(|b| b.median)),
            f(b.map(|b| b.q3)),
            b.map(|b| b.n).unwrap_or(0)
        );
    }
    s += &format!(
        "\nWelch p (episode mean e while assisted): therapist–model {}, therapist–modified {}, model–modified {}\n",
        super::fmt_p(r.welch_p.therapist_model),
        super::fmt_p(r.welch_p.therapist_modified),
        super::fmt_p(r.welch_p.model_modified)
    );
    s += &format!(
        "overrides in the dagger session: {} ({} while returning); retrain {}\n",
        r.overrides, r.overrides_returning, r.retrain
    );
    s += &format!("targets: {}\n", r.targets);
    s
}

fn write_outputs(out: &Path, r: &DaggerReport, plots: &[&str]) -> anyhow::Result<()> {
    let mut md = String::from("# DAgger experiment (simulated)\n\n");
    md += &format!(
        "A `too-often` therapist (assisting at small deviations and while returning) demonstrates; model v1 is \
         trained on it; in {} dagger session(s) the patient overrides the current model (no assistance while \
         returning, assistance only for larger deviations: on above {} mm, off below {} mm, pressed {} s after \
         wanting it) and `iart retrain` (β = {}) trains the next version. Therapist, v1 and the last version \
         then run the same fresh test session. Files: `data/` (the recordings), `models/` (the registry), \
         `test-*.csv`, `summary.json`.\n\n```text\n",
        r.settings["iterations"], r.settings["override_rule"]["on_mm"], r.settings["override_rule"]["off_mm"],
        r.settings["override_rule"]["delay_s"], r.retrain["beta"]
    );
    md += &table(r);
    md += "```\n\n";
    for p in plots {
        md += &format!("![{p}]({p})\n\n");
    }
    super::write_outputs(out, r, &md)
}

/// `iart experiment dagger`.
pub fn run_cli(a: DaggerOptions) -> anyhow::Result<()> {
    super::run_cli(a.json, &a.out, |log| run(&a, log), table)
}
