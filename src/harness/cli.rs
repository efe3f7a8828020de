//! `iart harness` flags: `replay`, `load`, `make-model` and `make-models`, each parsed into the library's options and run
//! on a tokio runtime built here, with results printed to stdout.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use iart_protocol::Mode;
use iart_server::tls::{ClientTls, ClientTlsFiles};

use super::load::{load, LoadOptions};
use super::model_util::register_random_model;
use super::replay::{replay_file, ReplayOptions, Speed};
use iart_model::write_random_model;

/// Session mode on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// The therapist's labels decide.
    Demonstrate,
    /// The model decides; labels are the shadow key.
    Assist,
    /// The model decides unless a label overrides.
    Dagger,
}

impl From<ModeArg> for Mode {
    fn from(m: ModeArg) -> Mode {
        match m {
            ModeArg::Demonstrate => Mode::Demonstrate,
            ModeArg::Assist => Mode::Assist,
            ModeArg::Dagger => Mode::Dagger,
        }
    }
}

/// `iart harness`.
#[derive(Debug, Clone, Args)]
#[command(
    about = "Headless socket client for the assist server: replay recordings, generate load, make test models"
)]
pub struct HarnessArgs {
    #[command(subcommand)]
    pub command: HarnessCommand,
}

/// The harness's subcommands.
#[derive(Debug, Clone, Subcommand)]
pub enum HarnessCommand {
    /// Stream a recording's states to a server and record its decisions.
    Replay(ReplayArgs),
    /// N concurrent synthetic sessions; prints decisions/s and STATE->DECISION latency.
    Load(LoadArgs),
    /// Write a seeded random-weight (UNTRAINED) model for tests and load measurement.
    MakeModel(MakeModelArgs),
    /// Write N distinct random (UNTRAINED) models, one per patient `<prefix><i>`, each its patient's
    /// current model in the registry (for `load --distinct-patients`).
    MakeModels(MakeModelsArgs),
}

/// `iart harness replay`.
#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// The recording CSV to replay.
    pub recording: PathBuf,
    /// Server address.
    #[arg(long, default_value = "127.0.0.1:5555")]
    pub addr: String,
    /// TLS to the server.
    #[command(flatten)]
    pub tls: TlsArgs,
    /// Session mode.
    #[arg(long, value_enum, default_value = "assist")]
    pub mode: ModeArg,
    /// Pacing: a factor of real time (1 = as recorded) or `max`.
    #[arg(long, default_value = "1")]
    pub speed: Speed,
    /// Patient id for the HELLO.
    #[arg(long, default_value = "replay")]
    pub patient: String,
    /// Model name (empty = the patient's current model or the default).
    #[arg(long, default_value = "")]
    pub model: String,
    /// Token, if the server needs one.
    #[arg(long, default_value = "")]
    pub token: String,
    /// Write the decisions received as a recording CSV here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// When the connection drops mid-replay, keep dialling this long (e.g. `5s`), then open a new session
    /// and carry on from the first unanswered state (default: a drop ends the replay).
    #[arg(long, value_parser = crate::cli::serve::parse_duration)]
    pub reconnect_budget: Option<Duration>,
}

/// `iart harness load`.
#[derive(Debug, Clone, Args)]
pub struct LoadArgs {
    /// Concurrent sessions.
    #[arg(long, default_value_t = 1)]
    pub sessions: usize,
    /// STATEs per second per session.
    #[arg(long, default_value_t = 30.0)]
    pub rate: f64,
    /// Seconds each session streams.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Server address.
    #[arg(long, default_value = "127.0.0.1:5555")]
    pub addr: String,
    /// TLS to the server.
    #[command(flatten)]
    pub tls: TlsArgs,
    /// Session mode.
    #[arg(long, value_enum, default_value = "assist")]
    pub mode: ModeArg,
    /// Patient id shared by the sessions.
    #[arg(long, default_value = "load")]
    pub patient: String,
    /// Model name (empty = current/default).
    #[arg(long, default_value = "")]
    pub model: String,
    /// Token, if the server needs one.
    #[arg(long, default_value = "")]
    pub token: String,
    /// Replies later than this (ms) are counted late.
    #[arg(long, default_value_t = 33.0)]
    pub late_ms: f64,
    /// Session i is patient `<patient><i>`, with that patient's own current model (see make-models).
    #[arg(long)]
    pub distinct_patients: bool,
    /// The server's process id: report its CPU time per decision (read from /proc).
    #[arg(long)]
    pub server_pid: Option<u32>,
    /// While the sessions open, those already open PING this often (ms), so that the server does not
    /// close them as idle before the run starts; keep it below the server's idle timeout.
    #[arg(long, default_value_t = 1000)]
    pub keepalive_ms: u64,
}

/// TLS flags of the harness's connections (`iart serve --tls-cert`).
#[derive(Debug, Clone, Args)]
pub struct TlsArgs {
    /// Speak TLS, trusting the CA certificates in this PEM file for the server's certificate.
    #[arg(long, value_name = "PEM")]
    pub tls_ca: Option<PathBuf>,
    /// The name the server's certificate must carry (default: the host part of --addr).
    #[arg(long, requires = "tls_ca")]
    pub tls_server_name: Option<String>,
    /// Mutual TLS: this client's certificate chain (PEM). Needs --tls-client-key.
    #[arg(
        long,
        value_name = "PEM",
        requires = "tls_ca",
        requires = "tls_client_key"
    )]
    pub tls_client_cert: Option<PathBuf>,
    /// The private key of --tls-client-cert (PEM).
    #[arg(long, value_name = "PEM", requires = "tls_client_cert")]
    pub tls_client_key: Option<PathBuf>,
}

impl TlsArgs {
    /// The connector, or `None` without --tls-ca.
    pub fn client_tls(&self, addr: &str) -> anyhow::Result<Option<ClientTls>> {
        let Some(ca) = &self.tls_ca else {
            return Ok(None);
        };
        let server_name = match &self.tls_server_name {
            Some(n) => n.clone(),
            None => host_of(addr).to_string(),
        };
        let identity = self
            .tls_client_cert
            .clone()
            .zip(self.tls_client_key.clone());
        let files = ClientTlsFiles {
            ca: ca.clone(),
            server_name,
            identity,
            tls12_only: false,
        };
        Ok(Some(
            ClientTls::from_files(&files).context("--tls-ca/--tls-client-cert")?,
        ))
    }
}

/// The host part of `host:port` or `[v6]:port`.
fn host_of(addr: &str) -> &str {
    let host = addr.rsplit_once(':').map_or(addr, |(h, _)| h);
    host.trim_start_matches('[').trim_end_matches(']')
}

/// `iart harness make-models`.
#[derive(Debug, Clone, Args)]
pub struct MakeModelsArgs {
    /// How many patients (and models).
    #[arg(long)]
    pub count: usize,
    /// The models directory to register them in.
    #[arg(long, default_value = "models")]
    pub models: PathBuf,
    /// Patient ids are `<prefix><i>` for i in 0..count.
    #[arg(long, default_value = "load")]
    pub prefix: String,
    /// LSTM hidden size (of the whole committee).
    #[arg(long, default_value_t = 80)]
    pub hidden: usize,
    /// Committee members the hidden units are split into (block-diagonal recurrence, as `iart train`
    /// writes; 1 = one dense LSTM).
    #[arg(long, default_value_t = 5)]
    pub members: usize,
    /// Window length in samples (default: `iart train`'s).
    #[arg(long, default_value_t = iart_train::TrainConfig::generalising().window)]
    pub window: usize,
    /// Patient i's weights use seed `seed + i`.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// `iart harness make-model`.
#[derive(Debug, Clone, Args)]
pub struct MakeModelArgs {
    /// Output file (e.g. models/default.onnx).
    #[arg(long)]
    pub out: PathBuf,
    /// LSTM hidden size.
    #[arg(long, default_value_t = 100)]
    pub hidden: usize,
    /// Window length in samples.
    #[arg(long, default_value_t = 30)]
    pub window: usize,
    /// Seed of the weights.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the tokio runtime")
}

/// Runs `iart harness ...`.
pub fn run_harness(args: HarnessArgs) -> anyhow::Result<()> {
    match args.command {
        HarnessCommand::Replay(a) => {
            let opts = ReplayOptions {
                tls: a.tls.client_tls(&a.addr)?,
                addr: a.addr,
                mode: a.mode.into(),
                speed: a.speed,
                patient: a.patient,
                model: a.model,
                token: a.token,
                out: a.out.clone(),
                reconnect_budget: a.reconnect_budget,
            };
            let report = runtime()?.block_on(replay_file(&a.recording, &opts))?;
            println!("{report}");
            if let Some(out) = a.out {
                println!("decisions written to {}", out.display());
            }
            Ok(())
        }
        HarnessCommand::Load(a) => {
            let opts = LoadOptions {
                tls: a.tls.client_tls(&a.addr)?,
                addr: a.addr,
                sessions: a.sessions,
                rate_hz: a.rate,
                seconds: a.seconds,
                mode: a.mode.into(),
                patient: a.patient,
                model: a.model,
                token: a.token,
                late_ms: a.late_ms,
                grace: Duration::from_secs(2),
                distinct_patients: a.distinct_patients,
                server_pid: a.server_pid,
                keepalive: Duration::from_millis(a.keepalive_ms.max(1)),
            };
            let report = runtime()?.block_on(load(&opts))?;
            println!("{report}");
            Ok(())
        }
        HarnessCommand::MakeModels(a) => {
            anyhow::ensure!(a.count >= 1, "--count must be at least 1");
            anyhow::ensure!(
                a.members >= 1 && a.hidden % a.members == 0,
                "--hidden {} must split evenly into --members {}",
                a.hidden,
                a.members
            );
            for i in 0..a.count {
                let patient = format!("{}{i}", a.prefix);
                let entry = register_random_model(
                    &a.models,
                    &patient,
                    a.hidden,
                    a.members,
                    a.window,
                    a.seed + i as u64,
                )
                .with_context(|| format!("patient {patient} in {}", a.models.display()))?;
                if i + 1 == a.count || i < 2 {
                    println!("{patient}: {} (current)", entry.file);
                } else if i == 2 {
                    println!("...");
                }
            }
            println!(
                "wrote {} random models (H={} in {} members, window={}): NOT trained models",
                a.count, a.hidden, a.members, a.window
            );
            Ok(())
        }
        HarnessCommand::MakeModel(a) => {
            write_random_model(&a.out, a.hidden, a.window, a.seed)?;
            println!(
                "wrote {} (H={}, window={}, seed={}): random weights, NOT a trained model",
                a.out.display(),
                a.hidden,
                a.window,
                a.seed
            );
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::host_of;

    #[test]
    fn the_tls_server_name_defaults_to_the_host_of_the_address() {
        assert_eq!(host_of("127.0.0.1:5555"), "127.0.0.1");
        assert_eq!(
            host_of("assist.clinic.example:443"),
            "assist.clinic.example"
        );
        assert_eq!(host_of("[::1]:5555"), "::1");
        assert_eq!(host_of("localhost"), "localhost");
    }
}
