//! `iart serve`: the command-line face of the assist server — flags, their validation into a
//! [`ServerConfig`], the tokio runtime, and SIGINT/SIGTERM wired to graceful shutdown.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Args;

use iart_bridge::cli::read_secret;
use iart_model::Backend;
use iart_server::tls::{ServerTls, TlsFiles};
use iart_server::{run, ServerConfig};

/// Parses a duration: `10`, `10s`, `2.5s`, `500ms`.
pub fn parse_duration(s: &str) -> Result<Duration, String> {
    let s = s.trim();
    let (num, scale) = if let Some(n) = s.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = s.strip_suffix('s') {
        (n, 1.0)
    } else {
        (s, 1.0)
    };
    let v: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a duration (e.g. 10, 10s, 500ms)"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("duration {s:?} must be positive"));
    }
    Ok(Duration::from_secs_f64(v * scale))
}

/// Flags of `iart serve`.
#[derive(Debug, Clone, Args)]
#[command(
    about = "Run the assist server (protocol v1 over TCP): sessions, windows, inference, decisions, recordings",
    long_about = "Run the assist server. Clients (the Unity task, `iart harness`) connect over TCP and speak \
protocol v1: HELLO, then one STATE per sample, answered by one DECISION each. Models are resolved inside \
--models: HELLO's model name (`default`, `<patient>/<name>`), else `<patient>/current` (a file naming the \
model), else `default.onnx`. Every session is recorded to --data as `<patient>/<session>.csv` plus a JSON \
sidecar. SIGINT/SIGTERM shut down gracefully (every recording flushed and fsynced). Log level: RUST_LOG."
)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:5555")]
    pub addr: SocketAddr,
    /// Models directory: `default.onnx`, `<patient>/current`, `<patient>/<name>.onnx`.
    #[arg(long, default_value = "models")]
    pub models: PathBuf,
    /// Data directory for recordings (`<patient>/<session>.csv` + `.json`); created if missing.
    #[arg(long, default_value = "data")]
    pub data: PathBuf,
    /// File whose first line is the shared secret every HELLO must carry (else the `IART_TOKEN`
    /// environment variable; neither = no authentication). Not a flag value: argv is visible to every
    /// user in /proc.
    #[arg(long, value_name = "PATH")]
    pub token_file: Option<PathBuf>,
    /// Most connections at once; one more is refused with ERROR 7 (default: what this machine's cores
    /// serve with per-patient models, 230 per core).
    #[arg(long, default_value_t = iart_server::models::default_max_sessions())]
    pub max_sessions: usize,
    /// Close a peer that sends nothing for this long (seconds; also `500ms`, `10s`).
    #[arg(long, default_value = "10s", value_parser = parse_duration)]
    pub idle_timeout: Duration,
    /// Close a connection that has not sent HELLO this long after connecting (PING does not count).
    #[arg(long, default_value = "5s", value_parser = parse_duration)]
    pub hello_timeout: Duration,
    /// Inference backend: native (built in; each model is checked against tract when loaded and served on
    /// tract if they disagree), tract (built in), or ort (needs --features ort and ORT_DYLIB_PATH).
    #[arg(long, default_value = "native")]
    pub backend: Backend,
    /// Most windows scored by one predict call (batching across sessions).
    #[arg(long, default_value_t = 64)]
    pub max_batch: usize,
    /// Inference worker threads, shared by every model (default: one per core).
    #[arg(long, default_value_t = iart_server::models::default_inference_threads())]
    pub inference_threads: usize,
    /// Models loaded at once when patients connect, at a lower scheduling priority than the sessions
    /// (default: one per core).
    #[arg(long, default_value_t = iart_server::models::default_load_threads())]
    pub load_threads: usize,
    /// Most megabytes of model files kept loaded; the least recently used model is released first (a
    /// session using it keeps it).
    #[arg(long, default_value_t = iart_server::models::DEFAULT_CACHE_BYTES >> 20)]
    pub model_cache_mb: usize,
    /// Refuse patients without a `current` model when the models directory has no default.onnx, instead
    /// of serving the default model built into this binary.
    #[arg(long)]
    pub no_embedded_default: bool,
    /// Tokio worker threads (0 = one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Speak TLS (1.3, or 1.2 for clients that cannot, such as Unity's): the server's certificate chain,
    /// PEM, leaf first. Needs --tls-key.
    #[arg(long, value_name = "PEM", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The private key of --tls-cert (PEM: PKCS#8, PKCS#1 or SEC1).
    #[arg(long, value_name = "PEM", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Mutual TLS: CA certificates (PEM) a client's certificate must chain to; clients without one are
    /// refused in the handshake.
    #[arg(long, value_name = "PEM", requires = "tls_cert")]
    pub tls_client_ca: Option<PathBuf>,
    /// Refuse TLS 1.2: only clients that speak TLS 1.3 get in (Unity's SslStream does not).
    #[arg(long, requires = "tls_cert")]
    pub tls13_only: bool,
}

impl ServeArgs {
    /// The validated configuration, the token read from `--token-file` or `IART_TOKEN`.
    pub fn config(&self) -> anyhow::Result<ServerConfig> {
        self.config_with_env(|k| std::env::var(k).ok())
    }

    /// As [`config`](Self::config), with the environment given (for tests).
    pub fn config_with_env(
        &self,
        env: impl Fn(&str) -> Option<String>,
    ) -> anyhow::Result<ServerConfig> {
        let token = read_secret(self.token_file.as_deref(), env(TOKEN_ENV))?;
        let tls = match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => Some(
                ServerTls::from_files(&TlsFiles {
                    cert: cert.clone(),
                    key: key.clone(),
                    client_ca: self.tls_client_ca.clone(),
                    tls13_only: self.tls13_only,
                })
                .context("--tls-cert/--tls-key/--tls-client-ca")?,
            ),
            _ => None,
        };
        anyhow::ensure!(self.max_sessions >= 1, "--max-sessions must be at least 1");
        anyhow::ensure!(self.max_batch >= 1, "--max-batch must be at least 1");
        anyhow::ensure!(
            self.inference_threads >= 1,
            "--inference-threads must be at least 1"
        );
        anyhow::ensure!(self.load_threads >= 1, "--load-threads must be at least 1");
        Ok(ServerConfig {
            models_dir: self.models.clone(),
            data_dir: self.data.clone(),
            token,
            max_sessions: self.max_sessions,
            idle_timeout: self.idle_timeout,
            hello_timeout: self.hello_timeout,
            backend: self.backend,
            max_batch: self.max_batch,
            inference_threads: self.inference_threads,
            load_threads: self.load_threads,
            model_cache_bytes: self.model_cache_mb << 20,
            embedded_default: !self.no_embedded_default,
            tls,
            ..ServerConfig::default()
        })
    }
}

/// `iart serve`: builds the runtime, binds `--addr`, serves until SIGINT/SIGTERM.
pub fn run_serve(args: ServeArgs) -> anyhow::Result<()> {
    let config = args.config()?;
    if config.tls.is_none() && !args.addr.ip().is_loopback() {
        tracing::warn!(
            "listening on {} without TLS: states, decisions and the token cross the network in the \
             clear (give --tls-cert and --tls-key)",
            args.addr
        );
    }
    let mut rt = tokio::runtime::Builder::new_multi_thread();
    rt.enable_all();
    if args.threads > 0 {
        rt.worker_threads(args.threads);
    }
    let rt = rt.build().context("cannot start the tokio runtime")?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(args.addr)
            .await
            .with_context(|| format!("cannot listen on {}", args.addr))?;
        run(listener, config, iart_bridge::shutdown::signal())
            .await
            .context("assist server")
    })
}

/// The environment variable holding the shared secret when no `--token-file` is given.
pub const TOKEN_ENV: &str = "IART_TOKEN";

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct P {
        #[command(flatten)]
        a: ServeArgs,
    }

    fn parse(argv: &[&str]) -> Result<P, clap::Error> {
        P::try_parse_from(std::iter::once("serve").chain(argv.iter().copied()))
    }

    #[test]
    fn the_token_comes_from_a_file_or_the_environment_never_from_argv() {
        assert!(parse(&["--token", "s3cret"]).is_err(), "no secret on argv");
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("token");
        std::fs::write(&f, "s3cret\nignored\n").unwrap();
        let a = parse(&["--token-file", f.to_str().unwrap()]).unwrap().a;
        let env_says = |_: &str| Some("from-env".to_string());
        assert_eq!(
            a.config_with_env(env_says).unwrap().token.as_deref(),
            Some("s3cret")
        );
        let none = parse(&[]).unwrap().a;
        assert_eq!(
            none.config_with_env(env_says).unwrap().token.as_deref(),
            Some("from-env")
        );
        assert_eq!(none.config_with_env(|_| None).unwrap().token, None);
        std::fs::write(&f, "\n").unwrap();
        let err = a.config_with_env(|_| None).unwrap_err().to_string();
        assert!(
            err.contains("--token-file") && err.contains("line 1 is empty"),
            "{err}"
        );
        let missing = parse(&["--token-file", "/nonexistent/t"]).unwrap().a;
        let err = format!("{:#}", missing.config_with_env(|_| None).unwrap_err());
        assert!(err.contains("/nonexistent/t"), "{err}");
    }

    #[test]
    fn tls_flags_come_in_pairs_and_a_file_that_is_not_pem_is_named() {
        assert!(
            parse(&["--tls-cert", "c.pem"]).is_err(),
            "a cert needs its key"
        );
        assert!(
            parse(&["--tls-key", "k.pem"]).is_err(),
            "a key needs its cert"
        );
        assert!(parse(&["--tls-client-ca", "ca.pem"]).is_err());
        assert!(parse(&["--tls13-only"]).is_err());
        let plain = parse(&[]).unwrap().a;
        assert!(plain.config_with_env(|_| None).unwrap().tls.is_none());

        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.pem");
        std::fs::write(&junk, "not a certificate\n").unwrap();
        let j = junk.to_str().unwrap();
        let a = parse(&["--tls-cert", j, "--tls-key", j]).unwrap().a;
        let err = format!("{:#}", a.config_with_env(|_| None).unwrap_err());
        assert!(
            err.contains("--tls-cert")
                && err.contains("junk.pem")
                && err.contains("no certificate"),
            "{err}"
        );
        let a = parse(&["--tls-cert", "/nonexistent/c.pem", "--tls-key", j])
            .unwrap()
            .a;
        let err = format!("{:#}", a.config_with_env(|_| None).unwrap_err());
        assert!(err.contains("/nonexistent/c.pem"), "{err}");
    }

    #[test]
    fn durations() {
        assert_eq!(parse_duration("10").unwrap(), Duration::from_secs(10));
        assert_eq!(parse_duration("10s").unwrap(), Duration::from_secs(10));
        assert_eq!(parse_duration("250ms").unwrap(), Duration::from_millis(250));
        assert!(parse_duration("0").is_err());
        assert!(parse_duration("fast").is_err());
    }
}
