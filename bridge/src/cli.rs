//! The `iart-bridge` command line: raw flags ([`Args`], clap) are validated into the runner's and the
//! server's configurations ([`Settings`]), then [`run`] either serves clients or, with `--stats`, runs
//! the servo headless for a few seconds and prints its timing next to a bare-pacer baseline.

use std::net::SocketAddr;
use std::time::Duration;

use anyhow::{bail, Context};
use clap::Parser;
use iart_core::auth::parse_secret;
use iart_core::control::Phase;

use crate::control::{
    Reference, ServoConfig, DEFAULT_KD_N_S_PER_MM, DEFAULT_KP_N_PER_MM, DEFAULT_MAX_DT_S,
    DEFAULT_MAX_FORCE_N, DEFAULT_RAMP_S, DEFAULT_RATE_LIMIT_N_PER_S, TOUCH_CONTINUOUS_FORCE_N,
    TOUCH_PEAK_FORCE_N,
};
use crate::device::openhaptics::LibrarySearch;
use crate::device::sim::SimConfig;
use crate::runner::{
    pacer_baseline, raise_priority, DeviceSpec, Runner, RunnerConfig, DEFAULT_SPIN,
};
use crate::server::{self, ServerConfig, DEFAULT_IDLE_TIMEOUT, DEFAULT_STREAM_HZ};

const LONG_ABOUT: &str = "\
iART haptic bridge: owns the haptic device and runs the error-reduction law
u = Kp (x_d - x) - Kd xdot at 1 kHz (x_d: closest point on the TRAJECTORY, or the
start point while returning), with a force clamp, on/off ramps, a force rate limit
and a watchdog, for one client speaking iART protocol v1.

Units: device frame in mm, velocity in mm/s, force in N, time in s. Kp is in N/mm
and Kd in N*s/mm. The paper's Kp = 4 was in its Unity plugin's units and cannot be
N/mm: the Touch's maximum closed-loop stiffness is about 0.5 N/mm, and 4 N/mm would
hit its 3.3 N peak force at under 1 mm of error. Kd = 0.001 is kept as N*s/mm.

Safety: |F| <= --max-force (default and ceiling: the device's continuous force; up to its
peak only with --allow-peak-force); assistance ramps on and off over
--ramp-ms; the force changes by at most --rate-limit N/s; no frame from the client
for --watchdog-ms (or a dropped connection) ramps the force to zero and keeps
assistance off until the next ASSIST.

OpenHaptics: --device openhaptics[:NAME] loads libHD at run time from $IART_LIBHD,
else libHD.so, libHD.so.3.4, ... (the dynamic loader's search path).";

/// Raw flags.
#[derive(Debug, Clone, Parser)]
#[command(name = "iart-bridge", version, about = "iART haptic bridge (1 kHz ER servo)", long_about = LONG_ABOUT)]
pub struct Args {
    /// Haptic device: `sim` or `openhaptics[:NAME]` (NAME: an OpenHaptics device configuration; default
    /// HD_DEFAULT_DEVICE).
    #[arg(long, default_value = "sim")]
    pub device: String,
    /// Address to listen on. A loopback address (127.0.0.0/8, ::1) unless a token is given: whoever
    /// connects drives the device's force.
    #[arg(long, default_value = "127.0.0.1:5556")]
    pub addr: SocketAddr,
    /// File whose first line is the secret every BRIDGE_HELLO must carry (else the IART_BRIDGE_TOKEN
    /// environment variable; neither = no authentication, loopback only). Not a flag value: argv is
    /// visible to every user in /proc.
    #[arg(long, value_name = "PATH")]
    pub token_file: Option<std::path::PathBuf>,
    /// Stiffness Kp, N/mm (Touch limit ~0.5 N/mm; at most 1).
    #[arg(long, default_value_t = DEFAULT_KP_N_PER_MM)]
    pub kp: f64,
    /// Damping Kd, N·s/mm.
    #[arg(long, default_value_t = DEFAULT_KD_N_S_PER_MM)]
    pub kd: f64,
    /// Force clamp, N. Default and ceiling: the Touch's continuous force, 0.88 N; up to its 3.3 N peak
    /// only with --allow-peak-force; never above the peak.
    #[arg(long, default_value_t = DEFAULT_MAX_FORCE_N)]
    pub max_force: f64,
    /// Allow --max-force above the device's continuous force (up to its peak, which the Touch only
    /// sustains for short bursts).
    #[arg(long)]
    pub allow_peak_force: bool,
    /// Duration of the linear on/off ramp of the assistance, ms.
    #[arg(long, default_value_t = DEFAULT_RAMP_S * 1000.0)]
    pub ramp_ms: f64,
    /// Largest rate of change of the force, N/s.
    #[arg(long, default_value_t = DEFAULT_RATE_LIMIT_N_PER_S)]
    pub rate_limit: f64,
    /// No frame from the client for this long ramps the force to zero (until a new ASSIST), ms.
    #[arg(long, default_value_t = 250)]
    pub watchdog_ms: u64,
    /// DEVICE_STATE rate for clients whose BRIDGE_HELLO asks for 0, Hz.
    #[arg(long, default_value_t = DEFAULT_STREAM_HZ)]
    pub stream_hz: u16,
    /// Close a client that sends nothing for this long, s.
    #[arg(long, default_value_t = DEFAULT_IDLE_TIMEOUT.as_secs_f64())]
    pub idle_timeout_s: f64,
    /// Simulated patient preset (1 mild ..= 9 severe), for `--device sim`.
    #[arg(long, default_value_t = 5)]
    pub sim_subject: u32,
    /// Library curve the simulated patient tracks until the first TRAJECTORY.
    #[arg(long, default_value = "circle")]
    pub sim_curve: String,
    /// Seed of the simulated patient.
    #[arg(long, default_value_t = 1)]
    pub sim_seed: u64,
    /// Keep the simulated patient on --sim-curve instead of following each TRAJECTORY.
    #[arg(long)]
    pub sim_no_follow: bool,
    /// Sim pacer: sleep until this long before each servo deadline, then busy-wait, µs.
    #[arg(long, default_value_t = DEFAULT_SPIN.as_micros() as u64)]
    pub spin_us: u64,
    /// Do not ask for real-time (SCHED_FIFO) priority for the sim servo thread.
    #[arg(long)]
    pub no_realtime: bool,
    /// Run the servo headless for --stats-seconds and print timing statistics, then exit.
    #[arg(long)]
    pub stats: bool,
    /// Duration of the --stats run, s.
    #[arg(long, default_value_t = 5.0)]
    pub stats_seconds: f64,
}

/// Validated settings.
#[derive(Debug, Clone)]
pub struct Settings {
    pub device: DeviceSpec,
    pub runner: RunnerConfig,
    pub addr: SocketAddr,
    pub default_stream_hz: u16,
    pub idle_timeout: Duration,
    /// The secret BRIDGE_HELLO must carry, if any.
    pub token: Option<String>,
    /// `Some(duration)` for `--stats`.
    pub stats: Option<Duration>,
}

/// A shared secret for `iart-bridge` and `iart serve`: the first line of `--token-file` when given (an
/// empty line is an error naming the file), else the environment variable's value, else `None`.
pub fn read_secret(
    file: Option<&std::path::Path>,
    env_value: Option<String>,
) -> anyhow::Result<Option<String>> {
    match file {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("--token-file {}", path.display()))?;
            let secret = parse_secret(&text).with_context(|| {
                format!(
                    "--token-file {}: line 1 is empty (expected the shared secret)",
                    path.display()
                )
            })?;
            Ok(Some(secret))
        }
        None => Ok(env_value.and_then(|t| parse_secret(&t))),
    }
}

/// The environment variable holding the bridge's secret when no `--token-file` is given.
pub const TOKEN_ENV: &str = "IART_BRIDGE_TOKEN";

/// Parse `sim` / `openhaptics[:NAME]`.
pub fn parse_device(spec: &str, args: &Args) -> anyhow::Result<DeviceSpec> {
    match spec.split_once(':') {
        None if spec == "sim" => {
            let mut sim = SimConfig::preset(args.sim_subject, &args.sim_curve, args.sim_seed)?;
            sim.follow_trajectory = !args.sim_no_follow;
            Ok(DeviceSpec::Sim(sim))
        }
        None if spec == "openhaptics" => Ok(DeviceSpec::OpenHaptics {
            name: None,
            library: LibrarySearch::from_env(),
        }),
        Some(("openhaptics", name)) if !name.is_empty() => Ok(DeviceSpec::OpenHaptics {
            name: Some(name.to_string()),
            library: LibrarySearch::from_env(),
        }),
        _ => bail!("--device {spec:?}: expected `sim`, `openhaptics` or `openhaptics:NAME`"),
    }
}

impl Args {
    /// Validate the flags (messages name the flag), the token read from `--token-file` or
    /// `IART_BRIDGE_TOKEN`.
    pub fn settings(&self) -> anyhow::Result<Settings> {
        self.settings_with_env(|k| std::env::var(k).ok())
    }

    /// As [`settings`](Self::settings), with the environment given (for tests).
    pub fn settings_with_env(
        &self,
        env: impl Fn(&str) -> Option<String>,
    ) -> anyhow::Result<Settings> {
        let token = read_secret(self.token_file.as_deref(), env(TOKEN_ENV))?;
        let servo = ServoConfig {
            kp: self.kp,
            kd: self.kd,
            max_force_n: self.max_force,
            device_limit_n: TOUCH_PEAK_FORCE_N,
            ramp_s: self.ramp_ms / 1000.0,
            rate_limit_n_per_s: self.rate_limit,
            max_dt_s: DEFAULT_MAX_DT_S,
        };
        servo.validate()?;
        if !self.addr.ip().is_loopback() && token.is_none() {
            bail!(
                "--addr {}: not a loopback address, refused without a token: anyone who can reach it could \
                 drive the device's force; listen on 127.0.0.1 (the machine of the Unity task), or give \
                 --token-file (or {TOKEN_ENV})",
                self.addr
            );
        }
        if self.max_force > TOUCH_PEAK_FORCE_N {
            bail!(
                "--max-force = {} N is above the device's peak force ({TOUCH_PEAK_FORCE_N} N): refused",
                self.max_force
            );
        }
        if self.max_force > TOUCH_CONTINUOUS_FORCE_N && !self.allow_peak_force {
            bail!(
                "--max-force = {} N is above the device's continuous force ({TOUCH_CONTINUOUS_FORCE_N} N); \
                 add --allow-peak-force to go up to its {TOUCH_PEAK_FORCE_N} N peak",
                self.max_force
            );
        }
        if self.watchdog_ms == 0 || self.watchdog_ms > 10_000 {
            bail!(
                "--watchdog-ms = {} is out of range: 1 ..= 10000 ms",
                self.watchdog_ms
            );
        }
        if self.spin_us > 900 {
            bail!("--spin-us = {} is out of range: 0 ..= 900 µs", self.spin_us);
        }
        if self.stream_hz == 0 || self.stream_hz > server::MAX_STREAM_HZ {
            bail!(
                "--stream-hz = {} is out of range: 1 ..= {}",
                self.stream_hz,
                server::MAX_STREAM_HZ
            );
        }
        if !(self.idle_timeout_s.is_finite() && self.idle_timeout_s > 0.0) {
            bail!("--idle-timeout-s = {} must be > 0", self.idle_timeout_s);
        }
        let stats = if self.stats {
            if !(self.stats_seconds.is_finite()
                && self.stats_seconds > 0.0
                && self.stats_seconds <= 3600.0)
            {
                bail!(
                    "--stats-seconds = {} is out of range: 0 < s <= 3600",
                    self.stats_seconds
                );
            }
            Some(Duration::from_secs_f64(self.stats_seconds))
        } else {
            None
        };
        Ok(Settings {
            device: parse_device(&self.device, self)?,
            runner: RunnerConfig {
                servo,
                watchdog: Duration::from_millis(self.watchdog_ms),
                realtime: !self.no_realtime,
                spin: Duration::from_micros(self.spin_us),
                ..RunnerConfig::default()
            },
            addr: self.addr,
            default_stream_hz: self.stream_hz,
            idle_timeout: Duration::from_secs_f64(self.idle_timeout_s),
            token,
            stats,
        })
    }
}

/// Run the binary: serve, or `--stats`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let settings = args.settings()?;
    if let Some(duration) = settings.stats {
        return run_stats(settings, duration);
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    rt.block_on(serve(settings))
}

async fn serve(settings: Settings) -> anyhow::Result<()> {
    let listener = tokio::net::TcpListener::bind(settings.addr)
        .await
        .with_context(|| format!("binding {}", settings.addr))?;
    let runner = Runner::start(settings.device, settings.runner).context("starting the servo")?;
    let mut cfg = ServerConfig::for_runner(&runner);
    cfg.default_stream_hz = settings.default_stream_hz;
    cfg.idle_timeout = settings.idle_timeout;
    cfg.token = settings.token.clone();
    tracing::info!(
        addr = %listener.local_addr()?,
        device = %cfg.device,
        max_force_n = cfg.max_force_n,
        auth = cfg.token.is_some(),
        "iart-bridge listening"
    );
    let result = server::run(listener, runner.link(), cfg, crate::shutdown::signal()).await;
    let report = runner.stop();
    tracing::info!(timing = %report.timing, nonfatal_errors = report.nonfatal_errors, "servo stopped");
    result.with_context(|| format!("serving {}", settings.addr))
}

/// `--stats`: a bare-pacer baseline, then the real servo with a local client holding assistance on (sim
/// only; on a real device the force stays off), and the figures.
fn run_stats(settings: Settings, duration: Duration) -> anyhow::Result<()> {
    let period = settings.runner.period;
    let realtime = settings.runner.realtime;
    let spin = settings.runner.spin;
    let baseline_run = duration.mul_f64(0.4).max(Duration::from_millis(200));
    let baseline = std::thread::spawn(move || {
        if realtime {
            raise_priority();
        }
        pacer_baseline(period, spin, baseline_run)
    })
    .join()
    .map_err(|_| anyhow::anyhow!("baseline pacer thread panicked"))?;
    let (assist, curve) = match &settings.device {
        DeviceSpec::Sim(sim) => (true, sim.curve.clone()),
        DeviceSpec::OpenHaptics { .. } => (
            false,
            iart_core::curves::build("circle", &[] as &[(&str, f64)])?,
        ),
    };
    let runner = Runner::start(settings.device.clone(), settings.runner.clone())
        .context("starting the servo")?;
    let link = runner.link();
    link.set_connected(true);
    link.set_reference(Reference::from_curve(curve, 0.0));
    link.assist(assist, Phase::Tracking);
    let end = std::time::Instant::now() + duration;
    let mut active_ticks = 0u64;
    let mut samples = 0u64;
    while std::time::Instant::now() < end {
        std::thread::sleep(Duration::from_millis(20));
        link.frame_received();
        link.collect_garbage();
        let s = link.state();
        samples += 1;
        active_ticks += s.assist_active as u64;
        if let Some(e) = link.fault() {
            bail!("device fault during --stats: {e}");
        }
    }
    let device = runner.info().name.clone();
    let priority = link.priority();
    let report = runner.stop();
    let t = report.timing;
    println!("baseline (bare pacer, no device): {baseline}");
    println!(
        "servo ({device}, assist {}, {priority:?}): {t}",
        if assist { "on" } else { "off" }
    );
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    println!(
        "servo / baseline: period error p50 {:.2}x, p99 {:.2}x; assist active in {active_ticks}/{samples} samples; \
         non-fatal device errors {}",
        ratio(t.err_p50_us, baseline.err_p50_us),
        ratio(t.err_p99_us, baseline.err_p99_us),
        report.nonfatal_errors
    );
    println!(
        "target p99 period error <= 100 µs: {}",
        if t.err_p99_us <= 100.0 {
            "met"
        } else {
            "NOT met"
        }
    );
    Ok(())
}
