//! `iart demo`: the whole closed loop on one machine, in one command. It starts the assist server on the
//! shipped default model (in-process on `127.0.0.1:0`, recording under `<out>/data/`) and the haptic
//! bridge on the simulated Touch (in-process on `127.0.0.1:0`; its simulated patient's hand is moved by
//! the assistance force), then plays the Unity task with the harness client over real TCP (see [`mod@play`]):
//! DEVICE_STATE → STATE with a simulated therapist's shadow label, DECISION → ASSIST. After the chosen
//! time it prints a summary — time assisted, agreement with the simulated therapist (accuracy, TPR, TNR),
//! mean error with and without assistance, decision latency — and writes `<out>/path.png` (the path over
//! the reference with the assisted stretches marked, like the paper's Fig. 6) and `<out>/summary.json`.
//!
//! # Layout
//! - [`phase`] — the task's tracking/returning phase from the cursor (the C# `TaskPhase`, see there).
//! - [`mod@play`] — the harness as the Unity task, between the server and the bridge.
//! - [`summary`] — the figures, from the samples.
//! - [`plot`] — `path.png`.
//! - this file — flags ([`DemoArgs`] → [`DemoOptions`]), in-process processes, outputs ([`run`], [`run_demo`]).
//!
//! # Decisions
//! - **Phase.** The client decides it, as the Unity task does: tracking until the cursor comes within
//!   `--reach-mm` (5 mm, the Unity sample's default and the simulated patient's arrival radius) of the
//!   curve's end, then returning until it comes within reach of the start; a pass only ends once the
//!   cursor has left the end's neighbourhood (closed curves). It goes to the bridge as the ASSIST phase
//!   (sent at once on a change) and into every STATE as `is_track`. The simulated patient keeps its own
//!   phase; the two differ briefly (the patient rests 0.5 s at the start with `is_track` 0; if a drift
//!   keeps it from arriving it returns after 1.5 s while the client still says tracking until the next
//!   pass reaches the end).
//! - **Shadow label.** The simulated therapist (`--therapist`, default `history`) decides on exactly the
//!   STATEs sent, with their `t`; label 2 on / 1 off. It has no effect in assist mode.
//! - **Model.** In-process, the server's models directory is the model file's directory and HELLO asks
//!   for the file by name. Without `--model` and without `models/default.onnx` in the working directory
//!   the server serves the default built into the binary (the shipped model, not invented weights), so
//!   the demo runs from any folder. A missing `--model` is refused before anything starts. With `--server-addr` the external server resolves `--server-model` (empty = the
//!   patient's current model or its default).
//! - **Timing.** The bridge runs in real time, so a run takes `--seconds` (30) from the first STATE plus
//!   start-up (about a second): well under a minute with the defaults.
//! - **External processes.** `--bridge-addr` / `--server-addr` use running ones instead; `--subject` and
//!   `--seed` then do not apply (the external bridge has its own simulated patient, or a real one).

pub mod phase;
pub mod play;
pub mod plot;
pub mod summary;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Args;
use iart_bridge::device::sim::SimConfig;
use iart_bridge::{DeviceSpec, Runner, RunnerConfig};
use iart_core::curves::Curve;
use iart_core::sim::patient::{Subject, PRESET_COUNT};
use iart_core::sim::therapist::{therapist_by_name, THERAPIST_NAMES};
use serde::Serialize;
use tokio::net::TcpListener;
use tokio::sync::oneshot;

use crate::sim_cli::cli::CurveArgs;
use crate::sim_cli::load_curve;
use phase::DEFAULT_REACH_MM;
use play::{play, PlaySpec, Played};
use summary::{figures, Figures};

/// The shipped default model, relative to the working directory.
pub const DEFAULT_MODEL_PATH: &str = "models/default.onnx";
/// Longest run `--seconds` accepts.
pub const MAX_SECONDS: f64 = 3600.0;

/// Flags of `iart demo`.
#[derive(Args, Debug, Clone)]
#[command(
    about = "Run the whole system on one machine: assist server, haptic bridge on the simulated device, \
                   and the harness playing the Unity task; prints a summary and writes path.png"
)]
pub struct DemoArgs {
    /// The reference curve (default: helix).
    #[command(flatten)]
    pub curve: CurveArgs,
    /// Preset simulated subject, 1 (mild) ..= 9 (severe) (in-process bridge only).
    #[arg(long, default_value_t = 5)]
    pub subject: u32,
    /// Simulated therapist giving the shadow label: history, too-often, on-stop or instant.
    #[arg(long, default_value = "history")]
    pub therapist: String,
    /// The simulated therapist also assists while returning to the start.
    #[arg(long)]
    pub assist_returning: bool,
    /// Run length from the first STATE (s, real time).
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    /// Seed of the simulated patient (in-process bridge only).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Model file served by the in-process server [default: models/default.onnx].
    #[arg(long, value_name = "PATH", conflicts_with = "server_addr")]
    pub model: Option<PathBuf>,
    /// Output directory (path.png, summary.json, data/ with the server's recording).
    #[arg(long, default_value = "demo_out")]
    pub out: PathBuf,
    /// Use a running haptic bridge at this address instead of an in-process one on the sim device.
    #[arg(long, value_name = "HOST:PORT")]
    pub bridge_addr: Option<String>,
    /// Use a running assist server at this address instead of an in-process one.
    #[arg(long, value_name = "HOST:PORT")]
    pub server_addr: Option<String>,
    /// HELLO model name for an external server (empty = the patient's current model or its default).
    #[arg(long, default_value = "", requires = "server_addr")]
    pub server_model: String,
    /// HELLO token for an external server that needs one.
    #[arg(long, default_value = "", requires = "server_addr")]
    pub token: String,
    /// HELLO patient id.
    #[arg(long, default_value = "demo")]
    pub patient: String,
    /// The task's arrival radius at the curve's end and start (mm).
    #[arg(long, default_value_t = DEFAULT_REACH_MM)]
    pub reach_mm: f64,
}

/// Where the assist server comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum ServerSide {
    /// In-process, serving `models_dir/model_name`.
    InProcess {
        model: PathBuf,
        models_dir: PathBuf,
        model_name: String,
    },
    /// A running server.
    External {
        addr: String,
        model: String,
        token: String,
    },
}

/// Where the bridge comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum BridgeSide {
    /// In-process on the simulated device.
    InProcess,
    /// A running bridge.
    External { addr: String },
}

/// Validated demo settings.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// The reference curve (device frame, mm).
    pub curve: Curve,
    /// How it was chosen (`helix`, `file:...`).
    pub curve_label: String,
    /// Preset subject.
    pub subject: u32,
    /// Therapist rule name.
    pub therapist: String,
    /// The therapist assists while returning.
    pub assist_returning: bool,
    /// Run length (s).
    pub seconds: f64,
    /// Patient seed.
    pub seed: u64,
    /// The assist server.
    pub server: ServerSide,
    /// The haptic bridge.
    pub bridge: BridgeSide,
    /// Output directory.
    pub out: PathBuf,
    /// HELLO patient.
    pub patient: String,
    /// Task-phase reach (mm).
    pub reach_mm: f64,
}

fn valid_model_file_name(name: &str) -> bool {
    let mut chars = name.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphanumeric() || c == '_' || c == '-')
        && name.len() <= 128
        && chars.all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
}

/// The in-process server's view of a model file: its directory and its name there. Refuses a missing
/// file (the demo never invents weights).
pub fn model_location(model: &Path, is_default: bool) -> anyhow::Result<(PathBuf, String)> {
    if !model.is_file() {
        if is_default {
            // The in-process server serves the default built into the binary in its place.
            eprintln!(
                "{} is not here: using the default model built into this binary",
                model.display()
            );
            let dir = model
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            return Ok((dir.to_path_buf(), iart_data::layout::DEFAULT_MODEL.into()));
        }
        bail!(
            "--model {}: no such model file (the demo never invents weights)",
            model.display()
        );
    }
    let name = model.file_name().and_then(|n| n.to_str()).unwrap_or("");
    if !valid_model_file_name(name) {
        bail!(
            "--model {}: the server serves models by file name, which must be [A-Za-z0-9_-][A-Za-z0-9_.-]*; \
             rename or copy the file",
            model.display()
        );
    }
    let dir = match model.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok((dir, name.to_string()))
}

impl DemoArgs {
    /// Validates the flags into [`DemoOptions`]; errors name the flag (and the file, for curves and models).
    pub fn options(&self) -> anyhow::Result<DemoOptions> {
        if !(self.seconds.is_finite() && self.seconds > 0.0 && self.seconds <= MAX_SECONDS) {
            bail!(
                "--seconds {}: must be more than 0 and at most {MAX_SECONDS}",
                self.seconds
            );
        }
        if Subject::preset(self.subject).is_none() {
            bail!(
                "--subject {}: the presets are 1..={PRESET_COUNT}",
                self.subject
            );
        }
        if therapist_by_name(&self.therapist, false).is_none() {
            bail!(
                "--therapist {:?}: known therapists are {}",
                self.therapist,
                THERAPIST_NAMES.join(", ")
            );
        }
        if !(self.reach_mm.is_finite() && self.reach_mm > 0.0) {
            bail!(
                "--reach-mm {}: must be a positive number of mm",
                self.reach_mm
            );
        }
        if self.out.is_file() {
            bail!("--out {}: is a file; give a directory", self.out.display());
        }
        let spec = self.curve.spec("helix")?;
        let curve = load_curve(&spec)?;
        let server = match &self.server_addr {
            Some(addr) => ServerSide::External {
                addr: addr.clone(),
                model: self.server_model.clone(),
                token: self.token.clone(),
            },
            None => {
                let (model, is_default) = match &self.model {
                    Some(m) => (m.clone(), false),
                    None => (PathBuf::from(DEFAULT_MODEL_PATH), true),
                };
                let (models_dir, model_name) = model_location(&model, is_default)?;
                ServerSide::InProcess {
                    model,
                    models_dir,
                    model_name,
                }
            }
        };
        let bridge = match &self.bridge_addr {
            Some(addr) => BridgeSide::External { addr: addr.clone() },
            None => BridgeSide::InProcess,
        };
        Ok(DemoOptions {
            curve,
            curve_label: spec.label(),
            subject: self.subject,
            therapist: self.therapist.clone(),
            assist_returning: self.assist_returning,
            seconds: self.seconds,
            seed: self.seed,
            server,
            bridge,
            out: self.out.clone(),
            patient: self.patient.clone(),
            reach_mm: self.reach_mm,
        })
    }
}

impl DemoOptions {
    /// What the harness plays with these options against the given server and bridge (HELLO `model`
    /// and `token`), with a fresh simulated therapist for the shadow label.
    pub fn play_spec<'a>(
        &'a self,
        server_addr: &'a str,
        bridge_addr: &'a str,
        model: &'a str,
        token: &'a str,
    ) -> anyhow::Result<PlaySpec<'a>> {
        let therapist = therapist_by_name(&self.therapist, self.assist_returning)
            .with_context(|| format!("--therapist {:?}: unknown", self.therapist))?;
        Ok(PlaySpec {
            server_addr,
            bridge_addr,
            curve: &self.curve,
            therapist,
            seconds: self.seconds,
            patient: &self.patient,
            model,
            token,
            reach_mm: self.reach_mm,
        })
    }
}

/// The bridge's servo timing over the run (in-process bridge only).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ServoFigures {
    pub ticks: u64,
    pub overruns: u64,
    pub period_err_p50_us: f64,
    pub period_err_p99_us: f64,
    pub period_err_max_us: f64,
}

/// Everything `summary.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DemoSummary {
    pub curve: String,
    pub curve_length_mm: f64,
    /// Preset subject and seed of the in-process bridge's patient (None with an external bridge).
    pub subject: Option<u32>,
    pub seed: Option<u64>,
    pub therapist: String,
    pub assist_returning: bool,
    pub seconds: f64,
    pub patient: String,
    /// `in-process` or the address.
    pub server: String,
    pub bridge: String,
    /// WELCOME fields.
    pub session: String,
    pub model: String,
    pub window: u16,
    pub rate_hz: f32,
    pub threshold: f32,
    /// BRIDGE_WELCOME fields.
    pub device: String,
    pub max_force_n: f32,
    /// Decisions received (= recorded rows).
    pub decisions: usize,
    /// Samples the server says it recorded (BYE_ACK).
    pub recorded: u32,
    /// The recording: a path on this machine (in-process server) or relative to the server's data dir.
    pub recording: String,
    pub laps: u32,
    pub device_states: u64,
    pub assists_sent: u64,
    pub heartbeats_sent: u64,
    pub server_errors: Vec<String>,
    pub bridge_errors: Vec<String>,
    pub figures: Figures,
    pub servo: Option<ServoFigures>,
    /// Wall time of the whole command (s).
    pub wall_s: f64,
}

/// What [`run`] produced.
#[derive(Debug, Clone)]
pub struct DemoReport {
    pub summary: DemoSummary,
    pub played: Played,
    /// The recording CSV on this machine (in-process server only).
    pub recording: Option<PathBuf>,
    pub png: PathBuf,
    pub summary_json: PathBuf,
}

fn nan_pct(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.1}%")
    } else {
        "n/a".into()
    }
}

fn nan_mm(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2} mm")
    } else {
        "n/a".into()
    }
}

impl DemoReport {
    /// The summary printed by `iart demo`.
    pub fn text(&self) -> String {
        let s = &self.summary;
        let f = &s.figures;
        let a = &f.agreement;
        let e = &f.mean_error_mm;
        let mut out = format!(
            "iart demo: {} ({:.0} mm), {}, therapist {}, model {} (window {}, {} Hz, threshold {})\n",
            s.curve,
            s.curve_length_mm,
            match s.subject {
                Some(n) => format!("sim subject {n} seed {}", s.seed.unwrap_or(0)),
                None => format!("bridge {} ({})", s.bridge, s.device),
            },
            s.therapist,
            s.model,
            s.window,
            s.rate_hz,
            s.threshold
        );
        out += &format!(
            "  run:              {:.1} s, {} decisions, {} pass(es) completed, {} ASSIST / {} HEARTBEAT sent\n",
            f.duration_s, f.samples, s.laps, s.assists_sent, s.heartbeats_sent
        );
        out += &format!(
            "  time assisted:    {} of samples (therapist would: {}; model decided {}, warm-up the rest)\n",
            nan_pct(f.assisted_pct),
            nan_pct(f.therapist_pct),
            nan_pct(f.model_decided_pct)
        );
        out += &format!(
            "  agreement:        accuracy {}, TPR {}, TNR {} (n = {}; tp {} fp {} tn {} fn {})\n",
            nan_pct(a.accuracy),
            nan_pct(a.tpr),
            nan_pct(a.tnr),
            a.n,
            a.confusion.tp,
            a.confusion.fp,
            a.confusion.tn,
            a.confusion.fn_
        );
        out += &format!(
            "  mean error:       {} (assisted {}, not assisted {}; tracking only {})\n",
            nan_mm(e.all),
            nan_mm(e.assisted),
            nan_mm(e.unassisted),
            nan_mm(e.tracking)
        );
        out += &format!(
            "  decision latency: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms (STATE sent -> DECISION received)\n",
            f.latency.p50_ms, f.latency.p99_ms, f.latency.max_ms
        );
        if let Some(v) = &s.servo {
            out += &format!(
                "  servo:            {} ticks, period error p50 {:.0} us, p99 {:.0} us, max {:.0} us, {} overrun(s)\n",
                v.ticks, v.period_err_p50_us, v.period_err_p99_us, v.period_err_max_us, v.overruns
            );
        }
        if !s.server_errors.is_empty() || !s.bridge_errors.is_empty() {
            out += &format!(
                "  errors:           {} from the server, {} from the bridge (see summary.json)\n",
                s.server_errors.len(),
                s.bridge_errors.len()
            );
        }
        out += &format!(
            "  wrote:            {}, {}; recording {} ({} rows)\n",
            self.png.display(),
            self.summary_json.display(),
            s.recording,
            s.recorded
        );
        out += &format!("  wall time:        {:.1} s\n", s.wall_s);
        out
    }
}

/// An assist server running in this process on `127.0.0.1:0`, as `iart demo` starts it.
pub struct LocalServer {
    /// Its address.
    pub addr: String,
    stop: oneshot::Sender<()>,
    task: tokio::task::JoinHandle<Result<(), iart_server::ServerError>>,
}

impl LocalServer {
    /// Starts the server serving the models in `models_dir`, recording under `data_dir`.
    pub async fn start(models_dir: &Path, data_dir: &Path) -> anyhow::Result<LocalServer> {
        let listener = TcpListener::bind("127.0.0.1:0")
            .await
            .context("cannot bind the assist server")?;
        let addr = listener
            .local_addr()
            .context("assist server address")?
            .to_string();
        let cfg = iart_server::ServerConfig {
            models_dir: models_dir.to_path_buf(),
            data_dir: data_dir.to_path_buf(),
            ..iart_server::ServerConfig::default()
        };
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(iart_server::run(listener, cfg, async move {
            let _ = stopped.await;
        }));
        Ok(LocalServer { addr, stop, task })
    }

    /// Shuts it down (it closes every recording on the way out) and waits; a failure is logged.
    pub async fn stop(self) {
        let _ = self.stop.send(());
        match self.task.await {
            Ok(Err(e)) => tracing::warn!("assist server: {e:#}"),
            Err(e) => tracing::warn!("assist server task: {e}"),
            Ok(Ok(())) => {}
        }
    }
}

/// A haptic bridge running in this process on `127.0.0.1:0` on the simulated Touch, whose simulated
/// patient's hand follows `curve` and is moved by the assistance force.
pub struct LocalBridge {
    /// Its address.
    pub addr: String,
    stop: oneshot::Sender<()>,
    task: tokio::task::JoinHandle<Result<(), iart_bridge::server::ServerError>>,
    runner: Runner,
}

impl LocalBridge {
    /// Starts the servo on the simulated device (preset `subject`, patient `seed`) with `runner`'s
    /// pacing, and the bridge's server on it.
    pub async fn start(
        subject: u32,
        seed: u64,
        curve: &Curve,
        runner: RunnerConfig,
    ) -> anyhow::Result<LocalBridge> {
        let subject = Subject::preset(subject)
            .with_context(|| format!("--subject {subject}: not a preset"))?;
        let sim = SimConfig {
            subject,
            seed,
            curve: curve.clone(),
            follow_trajectory: true,
            period_s: 1.0 / iart_bridge::control::SERVO_HZ,
        };
        let runner = Runner::start(DeviceSpec::Sim(sim), runner)
            .context("cannot start the bridge's servo on the simulated device")?;
        let listener = TcpListener::bind("127.0.0.1:0")
            .await
            .context("cannot bind the haptic bridge")?;
        let addr = listener
            .local_addr()
            .context("haptic bridge address")?
            .to_string();
        let cfg = iart_bridge::server::ServerConfig::for_runner(&runner);
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(iart_bridge::server::run(
            listener,
            runner.link(),
            cfg,
            async move {
                let _ = stopped.await;
            },
        ));
        Ok(LocalBridge {
            addr,
            stop,
            task,
            runner,
        })
    }

    /// Stops the bridge's server and the servo; returns the servo's timing over the run.
    pub async fn stop(self) -> ServoFigures {
        let _ = self.stop.send(());
        match self.task.await {
            Ok(Err(e)) => tracing::warn!("haptic bridge: {e}"),
            Err(e) => tracing::warn!("haptic bridge task: {e}"),
            Ok(Ok(())) => {}
        }
        let t = self.runner.stop().timing;
        ServoFigures {
            ticks: t.ticks,
            overruns: t.overruns,
            period_err_p50_us: t.err_p50_us,
            period_err_p99_us: t.err_p99_us,
            period_err_max_us: t.err_max_us,
        }
    }
}

/// [`fn@play`] within its time budget: the run, the first-STATE and BYE timeouts and 10 s of slack.
pub async fn play_in_time(spec: PlaySpec<'_>) -> anyhow::Result<Played> {
    let budget = Duration::from_secs_f64(spec.seconds)
        + play::FIRST_STATE_TIMEOUT
        + play::BYE_TIMEOUT
        + Duration::from_secs(10);
    match tokio::time::timeout(budget, play(spec)).await {
        Ok(r) => r,
        Err(_) => Err(anyhow::anyhow!("the demo did not finish within {budget:?}")),
    }
}

/// Runs the demo (see the module doc) and writes its outputs under `opts.out`.
pub async fn run(opts: &DemoOptions) -> anyhow::Result<DemoReport> {
    let wall = Instant::now();
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create --out {}", opts.out.display()))?;
    let data_dir = opts.out.join("data");

    // The assist server.
    let (server_addr, server, model, token) = match &opts.server {
        ServerSide::InProcess {
            models_dir,
            model_name,
            ..
        } => {
            let s = LocalServer::start(models_dir, &data_dir).await?;
            (s.addr.clone(), Some(s), model_name.clone(), String::new())
        }
        ServerSide::External { addr, model, token } => {
            (addr.clone(), None, model.clone(), token.clone())
        }
    };

    // The haptic bridge.
    let (bridge_addr, bridge) = match &opts.bridge {
        BridgeSide::InProcess => {
            let b = LocalBridge::start(
                opts.subject,
                opts.seed,
                &opts.curve,
                RunnerConfig::default(),
            )
            .await?;
            (b.addr.clone(), Some(b))
        }
        BridgeSide::External { addr } => (addr.clone(), None),
    };

    let played = match opts.play_spec(&server_addr, &bridge_addr, &model, &token) {
        Ok(spec) => play_in_time(spec).await,
        Err(e) => Err(e),
    };

    // Stop what we started, whatever happened (the server closes every recording on the way out).
    let servo = match bridge {
        Some(b) => Some(b.stop().await),
        None => None,
    };
    if let Some(s) = server {
        s.stop().await;
    }
    let played = played?;

    let recording = match &opts.server {
        ServerSide::InProcess { .. } => Some(data_dir.join(&played.bye_ack.recording)),
        ServerSide::External { .. } => None,
    };
    let figures = figures(&played.samples);
    let png = opts.out.join("path.png");
    let title = format!(
        "iart demo: {}, {}, model {} (red: assisted)",
        opts.curve_label,
        match opts.bridge {
            BridgeSide::InProcess => format!("subject {}", opts.subject),
            BridgeSide::External { .. } => "external bridge".to_string(),
        },
        played.welcome.model
    );
    plot::write_path_png(&png, opts.curve.points(), &played.samples, &title)?;
    let in_process = |b: bool, addr: &str| {
        if b {
            "in-process".to_string()
        } else {
            addr.to_string()
        }
    };
    let bridge_in = matches!(opts.bridge, BridgeSide::InProcess);
    let summary = DemoSummary {
        curve: opts.curve_label.clone(),
        curve_length_mm: opts.curve.length(),
        subject: bridge_in.then_some(opts.subject),
        seed: bridge_in.then_some(opts.seed),
        therapist: opts.therapist.clone(),
        assist_returning: opts.assist_returning,
        seconds: opts.seconds,
        patient: opts.patient.clone(),
        server: in_process(
            matches!(opts.server, ServerSide::InProcess { .. }),
            &server_addr,
        ),
        bridge: in_process(bridge_in, &bridge_addr),
        session: played.welcome.session.clone(),
        model: played.welcome.model.clone(),
        window: played.welcome.window,
        rate_hz: played.welcome.rate_hz,
        threshold: played.welcome.threshold,
        device: played.bridge_welcome.device.clone(),
        max_force_n: played.bridge_welcome.max_force_n,
        decisions: played.samples.len(),
        recorded: played.bye_ack.samples,
        recording: match &recording {
            Some(p) => p.display().to_string(),
            None => format!("{} (on the server {server_addr})", played.bye_ack.recording),
        },
        laps: played.laps,
        device_states: played.device_states,
        assists_sent: played.assists_sent,
        heartbeats_sent: played.heartbeats_sent,
        server_errors: played.server_errors.clone(),
        bridge_errors: played.bridge_errors.clone(),
        figures,
        servo,
        wall_s: wall.elapsed().as_secs_f64(),
    };
    let summary_json = opts.out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).context("summary as JSON")?;
    std::fs::write(&summary_json, text + "\n")
        .with_context(|| format!("cannot write {}", summary_json.display()))?;
    Ok(DemoReport {
        summary,
        played,
        recording,
        png,
        summary_json,
    })
}

/// `iart demo`: validate the flags, run on a tokio runtime built here, print the summary.
pub fn run_demo(args: DemoArgs) -> anyhow::Result<()> {
    let opts = args.options()?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the tokio runtime")?;
    let report = rt.block_on(run(&opts))?;
    print!("{}", report.text());
    Ok(())
}
