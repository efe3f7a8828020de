//! `iart experiment realtime`: the paper's realtime evaluation (Sec. V) on seven simulated subjects, run
//! through the real processes exactly as `iart demo` runs one: the assist server in-process on
//! `127.0.0.1:0` (recording under `<out>/data/`), one haptic bridge per subject on the simulated Touch
//! (its simulated patient, preset `i`, moved by the assistance force), and the harness playing the Unity
//! task over real TCP for each ([`crate::demo`]'s [`LocalServer`], [`LocalBridge`] and
//! [`play_in_time`]). The model assists; the simulated therapist's would-be key (`history` by default)
//! goes with every STATE as the shadow label. The server's recordings are then scored as `iart report`
//! scores them ([`crate::report::build`]): per subject accuracy, TPR and TNR against the shadow key and
//! the % of time the therapist would have assisted and the model did, and across subjects the paired
//! t-test of the two shares beside the paper's t(6) = 0.92, p = 0.39; one timeline per subject.
//!
//! # Decisions
//! - **Concurrency**: the subjects run at the same time, so the whole experiment takes about
//!   `--seconds` of wall time (plus a second or two to start): one server with one session per
//!   subject (patient `sim-s<i>`), one bridge and one harness client per subject.
//! - **Servo pacing**: by default the bridges' servo threads sleep to each 1 ms deadline instead of
//!   `iart demo`'s sleep-then-spin at real-time priority (`--spin-servo` restores it). Measured with seven
//!   subjects for 10 s on the 2-core machine: spinning costs 1.37 cores (13.7 CPU-s) against 0.21 with
//!   sleeping, which would leave little for anything else on the machine; sleeping gives a servo period
//!   error of p50 ≈ 25 µs, p99 ≈ 1 ms (a late tick, caught up at once) against p99 ≈ 50–130 µs spinning.
//!   The pacer catches late ticks up, so the simulated patient still runs on wall time; the servo
//!   timing is reported per subject.
//! - **Seeds**: subject `i`'s simulated patient gets seed `1000·seed + i`.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use iart_bridge::RunnerConfig;
use serde::Serialize;
use serde_json::json;

use super::{run_cli as cli, write_outputs};
use crate::demo::phase::DEFAULT_REACH_MM;
use crate::demo::play::Played;
use crate::demo::summary::{figures, ErrorFigures, LatencyFigures};
use crate::demo::{
    play_in_time, DemoArgs, DemoOptions, LocalBridge, LocalServer, ServerSide, ServoFigures,
};
use crate::report::{build, read_sessions, write_timeline, Report, PAPER};
use crate::sim_cli::cli::CurveArgs;

/// The settings of `iart experiment realtime`, as plain values (its flags are
/// [`crate::cli::experiment::RealtimeArgs`]).
#[derive(Debug, Clone)]
pub struct RealtimeOptions {
    /// Base seed of the simulated patients.
    pub seed: u64,
    /// Print the figures as one JSON object.
    pub json: bool,
    /// Output folder (data/ with the server's recordings, plots, report.md, summary.json).
    pub out: PathBuf,
    /// The model that assists (`None`: models/default.onnx, or the default built into the binary).
    pub model: Option<PathBuf>,
    /// Preset subjects, run at the same time (the paper: seven).
    pub subjects: Vec<u32>,
    /// Length of each session from its first STATE (s, real time).
    pub seconds: f64,
    /// The reference curve (default: helix).
    pub curve: CurveArgs,
    /// Simulated therapist giving the shadow label.
    pub therapist: String,
    /// The simulated therapist also assists while returning to the start.
    pub assist_returning: bool,
    /// The task's arrival radius at the curve's end and start (mm).
    pub reach_mm: f64,
    /// Pace the bridges' servos as `iart demo` does (sleep, then spin to each deadline, at real-time
    /// priority when permitted): tighter servo timing for about 0.2 of a core per subject.
    pub spin_servo: bool,
    /// Skip the PNG plots.
    pub no_plots: bool,
}

/// The flags' defaults.
impl Default for RealtimeOptions {
    fn default() -> Self {
        RealtimeOptions {
            seed: 1,
            json: false,
            out: PathBuf::from("experiments/realtime"),
            model: None,
            subjects: (1..=7).collect(),
            seconds: 60.0,
            curve: CurveArgs::default(),
            therapist: "history".into(),
            assist_returning: false,
            reach_mm: DEFAULT_REACH_MM,
            spin_servo: false,
            no_plots: false,
        }
    }
}

/// What one subject's run adds to the scored session.
#[derive(Debug, Clone, Serialize)]
pub struct SubjectRun {
    /// Preset subject.
    pub subject: u32,
    /// Its simulated patient's seed.
    pub seed: u64,
    /// Server session id.
    pub session: String,
    /// The server's recording.
    pub recording: String,
    /// DECISIONs received (= recorded rows).
    pub decisions: usize,
    /// Completed tracking passes.
    pub laps: u32,
    /// Mean error, assisted and not.
    pub mean_error_mm: ErrorFigures,
    /// STATE sent → DECISION received.
    pub latency: LatencyFigures,
    /// The bridge's servo timing.
    pub servo: ServoFigures,
    /// Non-fatal ERRORs from the server and the bridge.
    pub errors: usize,
}

/// The experiment's figures (`--json`): `iart report`'s figures over the subjects' sessions, plus each
/// subject's run.
#[derive(Debug, Clone, Serialize)]
pub struct RealtimeReport {
    /// Per session (in subject order), pooled, means, the paired t-test and the paper's.
    #[serde(flatten)]
    pub report: Report,
    /// Per subject.
    pub subjects: Vec<SubjectRun>,
    /// Wall time of the closed-loop part (all subjects together, s).
    pub wall_s: f64,
    /// Settings.
    pub settings: serde_json::Value,
}

/// The subjects' closed-loop runs, at the same time (see the module doc): one in-process server
/// (from the first options), one in-process bridge and one harness client per options.
async fn run_all(
    opts: &[DemoOptions],
    spin_servo: bool,
    data_dir: &Path,
) -> anyhow::Result<Vec<(Played, ServoFigures)>> {
    let Some(ServerSide::InProcess {
        models_dir,
        model_name,
        ..
    }) = opts.first().map(|o| &o.server)
    else {
        bail!("no subjects to run");
    };
    let server = LocalServer::start(models_dir, data_dir).await?;
    let runner = if spin_servo {
        RunnerConfig::default()
    } else {
        RunnerConfig {
            spin: Duration::ZERO,
            realtime: false,
            ..RunnerConfig::default()
        }
    };
    let mut bridges = Vec::new();
    for o in opts {
        match LocalBridge::start(o.subject, o.seed, &o.curve, runner.clone()).await {
            Ok(b) => bridges.push(b),
            Err(e) => {
                for b in bridges {
                    b.stop().await;
                }
                server.stop().await;
                return Err(e.context(format!("subject {}", o.subject)));
            }
        }
    }
    let plays = opts.iter().zip(&bridges).map(|(o, b)| async {
        let spec = o.play_spec(&server.addr, &b.addr, model_name, "")?;
        play_in_time(spec)
            .await
            .with_context(|| format!("subject {}", o.subject))
    });
    let played = futures::future::join_all(plays).await;
    let mut servo = Vec::new();
    for b in bridges {
        servo.push(b.stop().await);
    }
    server.stop().await;
    played
        .into_iter()
        .zip(servo)
        .map(|(p, v)| p.map(|p| (p, v)))
        .collect()
}

fn seed_of(seed: u64, subject: u32) -> u64 {
    seed.wrapping_mul(1000).wrapping_add(subject as u64)
}

/// Checks the flags as `iart demo` checks its own, one subject at a time (patient `sim-s<i>`).
fn options(a: &RealtimeOptions) -> anyhow::Result<Vec<DemoOptions>> {
    if a.subjects.is_empty() {
        bail!("--subjects: give at least one preset subject");
    }
    let mut seen = a.subjects.clone();
    seen.sort_unstable();
    if seen.windows(2).any(|w| w[0] == w[1]) {
        bail!("--subjects {:?}: a subject is listed twice", a.subjects);
    }
    a.subjects
        .iter()
        .map(|&subject| {
            DemoArgs {
                curve: a.curve.clone(),
                subject,
                therapist: a.therapist.clone(),
                assist_returning: a.assist_returning,
                seconds: a.seconds,
                seed: seed_of(a.seed, subject),
                model: a.model.clone(),
                out: a.out.clone(),
                bridge_addr: None,
                server_addr: None,
                server_model: String::new(),
                token: String::new(),
                patient: format!("sim-s{subject}"),
                reach_mm: a.reach_mm,
            }
            .options()
        })
        .collect()
}

/// Runs the experiment under `a.out`.
pub fn run(a: &RealtimeOptions, log: &mut dyn FnMut(&str)) -> anyhow::Result<RealtimeReport> {
    let opts = options(a)?;
    let first = &opts[0];
    let model = match &first.server {
        ServerSide::InProcess { model, .. } => model.display().to_string(),
        ServerSide::External { addr, .. } => addr.clone(),
    };
    let data_dir = a.out.join("data");
    if data_dir.exists() {
        std::fs::remove_dir_all(&data_dir)
            .with_context(|| format!("clearing the previous run's {}", data_dir.display()))?;
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    log(&format!(
        "{} subject(s) in closed loop for {} s each, at the same time (model {})",
        a.subjects.len(),
        a.seconds,
        model
    ));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the tokio runtime")?;
    let wall = Instant::now();
    let runs = rt.block_on(run_all(&opts, a.spin_servo, &data_dir))?;
    let wall_s = wall.elapsed().as_secs_f64();
    drop(rt);

    let recordings: Vec<PathBuf> = runs
        .iter()
        .map(|(p, _)| data_dir.join(&p.bye_ack.recording))
        .collect();
    let sess = read_sessions(&recordings)?;
    let (mut report, scored) = build(&sess)?;
    let mut subjects = Vec::new();
    for ((f, (p, servo)), &s) in report.sessions.iter_mut().zip(&runs).zip(&a.subjects) {
        let fig = figures(&p.samples);
        subjects.push(SubjectRun {
            subject: s,
            seed: seed_of(a.seed, s),
            session: p.welcome.session.clone(),
            recording: f.file.clone(),
            decisions: p.samples.len(),
            laps: p.laps,
            mean_error_mm: fig.mean_error_mm,
            latency: fig.latency,
            servo: *servo,
            errors: p.server_errors.len() + p.bridge_errors.len(),
        });
        f.session = format!("s{s} {}", f.session);
        log(&format!(
            "subject {s}: {} decisions, accuracy {:.1} %",
            p.samples.len(),
            f.metrics.accuracy
        ));
    }
    let mut plots = Vec::new();
    if !a.no_plots {
        for ((f, sc), s) in report.sessions.iter().zip(&scored).zip(&a.subjects) {
            let name = format!("timeline-s{s}.png");
            write_timeline(
                &a.out.join(&name),
                sc,
                &format!("subject {s}: {} (model {})", f.session, f.model),
            )?;
            plots.push((f.session.clone(), name));
        }
        for ((p, _), s) in runs.iter().zip(&a.subjects) {
            let name = format!("path-s{s}.png");
            crate::demo::plot::write_path_png(
                &a.out.join(&name),
                first.curve.points(),
                &p.samples,
                &format!("subject {s}, model {} (red: assisted)", p.welcome.model),
            )?;
            plots.push((format!("s{s} path"), name));
        }
    }
    let r = RealtimeReport {
        report,
        subjects,
        wall_s,
        settings: json!({
            "seed": a.seed, "subjects": a.subjects, "seconds": a.seconds, "curve": first.curve_label,
            "model": model,
            "therapist": a.therapist, "assist_returning": a.assist_returning, "reach_mm": a.reach_mm,
            "servo_pacing": if a.spin_servo { "sleep then spin, real-time priority (as iart demo)" } else { "sleep to each deadline, no real-time priority" },
        }),
    };
    write_outputs(&a.out, &r, &markdown(a, &r, &plots))?;
    Ok(r)
}

/// The table printed by `iart experiment realtime`: `iart report`'s table, then each subject's run.
pub fn table(r: &RealtimeReport) -> String {
    let mut s = crate::report::table(&r.report);
    s += &format!(
        "\n{:<8} {:>9} {:>5} {:>9} {:>9} {:>10} {:>10} {:>10} {:>6}\n",
        "subject",
        "decisions",
        "laps",
        "e mm",
        "e on mm",
        "lat p50",
        "lat p99",
        "servo p99",
        "errors"
    );
    let f = |v: f64, unit: &str| {
        if v.is_finite() {
            format!("{v:.2}{unit}")
        } else {
            "—".into()
        }
    };
    for x in &r.subjects {
        s += &format!(
            "{:<8} {:>9} {:>5} {:>9} {:>9} {:>10} {:>10} {:>10} {:>6}\n",
            format!("s{}", x.subject),
            x.decisions,
            x.laps,
            f(x.mean_error_mm.all, ""),
            f(x.mean_error_mm.assisted, ""),
            f(x.latency.p50_ms, " ms"),
            f(x.latency.p99_ms, " ms"),
            f(x.servo.period_err_p99_us, " us"),
            x.errors
        );
    }
    s += &format!(
        "\n{} subject(s) together in {:.1} s of wall time; paper: t({}) = {}, p = {}\n",
        r.subjects.len(),
        r.wall_s,
        PAPER.df,
        PAPER.t,
        PAPER.p
    );
    s
}

fn markdown(a: &RealtimeOptions, r: &RealtimeReport, plots: &[(String, String)]) -> String {
    let mut md = String::from("# Realtime evaluation (simulated subjects, real processes)\n\n");
    md += &format!(
        "{} simulated subjects at the same time, each through the real assist server, a haptic bridge on \
         the simulated Touch and the harness playing the Unity task over TCP, for {} s. The model assists; \
         the `{}` therapist's would-be key is the shadow label. The server's recordings (`data/`) are \
         scored as `iart report` scores them (warm-up rows left out). Files: `data/`, `summary.json`, \
         `timeline-s<i>.png`, `path-s<i>.png`.\n\n```text\n",
        r.subjects.len(),
        a.seconds,
        a.therapist
    );
    md += &table(r);
    md += "```\n\n";
    for (name, png) in plots {
        md += &format!("## {name}\n\n![{name}]({png})\n\n");
    }
    md
}

/// `iart experiment realtime`.
pub fn run_cli(a: RealtimeOptions) -> anyhow::Result<()> {
    cli(a.json, &a.out, |log| run(&a, log), table)
}
