//! The iART assist server (`iart serve`): a tokio TCP server that speaks protocol v1 (`PROTOCOL.md`) to
//! Unity tasks and harnesses, keeps one [`session::Session`] per connection, scores full windows with the
//! patient's ONNX model on a pool of batching inference threads off the reactor, answers every STATE with exactly one
//! DECISION or non-fatal ERROR in order, and records every accepted sample to `data/<patient>/<session>.csv`
//! with a JSON sidecar.
//!
//! # Layout
//! - [`session`]: pure per-session logic (STATE validation, window, mode state machine).
//! - [`models`]: the load-once model cache and the batching inference worker (which file serves a
//!   patient is `iart_data::layout`'s rule).
//! - [`storage`]: the recording files (CSV + sidecar) and session ids.
//! - `handler`: one connection — the only code here that reads and writes a socket.
//! - this file: [`run`] — accept loop, session limit, graceful shutdown (mini-redis style).
//!
//! The `iart serve` flags are the `iart` binary's (`src/cli/serve.rs`).
//!
//! # Connection rules and decisions
//! - The first frame must be HELLO; PING before HELLO is answered with PONG (a stateless liveness/RTT
//!   probe that opens no session). Any other client frame before HELLO, and a repeated HELLO, is fatal
//!   ERROR 2. A frame the assist server never accepts (server-to-client or bridge types) is fatal ERROR 1.
//! - HELLO checks, in order: version (2), token (4, compared in constant time; a token sent to a server
//!   without one is ignored), mode byte > 2 (1, a malformed field), patient id (3, checked before any path
//!   is built), model (3), recording creation (9). Authentication is checked before anything that could
//!   reveal which patients or models exist.
//! - The session limit counts connections, checked at accept: connection `max_sessions + 1` gets fatal
//!   ERROR 7 at once, without waiting for its HELLO.
//! - After every fatal ERROR (and after BYE_ACK) the server half-closes the socket and discards input until
//!   the peer closes (at most 500 ms), so the peer reads the ERROR instead of a connection reset.
//! - Idle timeout: any frame of an open session resets it; on expiry the connection is closed silently
//!   (sidecar `ended: "idle"`). Every frame the server sends has the same deadline: a peer that stops
//!   reading is closed when its socket stays full that long, and its recording ends `idle` too. A STATE
//!   already being scored is answered before shutdown or idle close whenever the peer still reads.
//! - HELLO deadline (`--hello-timeout`, 5 s): a connection without a session is closed that long after
//!   it was accepted; PINGs before HELLO are answered but do not extend it.
//! - A STATE answered with ERROR 8 (model failure) is still valid data: it stays in the window and is
//!   recorded with `p_assist = NaN` and the decision the mode gives without a model (therapist key,
//!   override, or warm-up). A STATE answered with ERROR 5/6 is neither windowed nor recorded. Both are
//!   counted in the sidecar's `extra` (`model_failures`, `rejected_states`, `skipped_seqs`).
//! - Storage: rows are buffered and written at least every `flush_interval` (1 s) and on BYE, disconnect,
//!   error and shutdown; the CSV is fsynced and the sidecar rewritten on close. A failed write is fatal
//!   ERROR 9 (`seq` = the STATE being recorded, else 0).
//! - TLS (`--tls-cert`, `--tls-key`; [`tls`]): every connection's handshake runs before the first frame and
//!   counts against the HELLO deadline; a failed handshake (a plaintext client, a refused client
//!   certificate, a stall) closes that connection only and opens no session. Connection `max_sessions + 1`
//!   is refused with ERROR 7 inside TLS, after its handshake.
//! - Crash recovery: the server holds a lock on every CSV it has open; at start it marks each sidecar
//!   still `open` whose CSV nobody holds as `ended: "crashed"` with the rows that reached the disk
//!   ([`storage::recover_crashed`]). Live sessions of another server on the same data directory are left
//!   alone.
//! - Shutdown: stop accepting, tell every handler, let in-flight replies finish, close every recording
//!   (flush + fsync + sidecar), then return.
//! - Inference: one pool of `--inference-threads` workers (one per core) for every model; a worker blocks
//!   for a request, drains up to `--max-batch` (64) more from every session, and makes one `predict`
//!   call per model among them, on the native engine by default (`--backend native|tract|ort`). Each session has at most one window in flight (replies are in order), so the queue is bounded
//!   by the number of sessions. A panic or error inside `predict` is ERROR 8 for exactly those STATEs.
//!
//! # `iart serve`
//! ```text
//! iart serve [--addr 127.0.0.1:5555] [--models models/] [--data data/] [--token-file PATH]
//!            [--max-sessions <230 per core>] [--idle-timeout 10s] [--hello-timeout 5s] [--backend native|tract|ort]
//!            [--max-batch 64] [--inference-threads <cores>] [--model-cache-mb 256] [--threads 0]
//!            [--tls-cert PEM --tls-key PEM [--tls-client-ca PEM] [--tls13-only]]
//! ```
//! `--idle-timeout` takes seconds (`10`, `10s`) or milliseconds (`500ms`); `--threads 0` = one tokio
//! worker per core; `RUST_LOG` sets the log level (default `info`: one line per session open and close).
//! Measure with `iart harness make-models --count N --models M` (seeded random weights, untrained, one
//! model per patient), `iart serve --models M`, then `iart harness load --sessions N --rate 30 --seconds 10
//! --distinct-patients`.

mod handler;
pub mod models;
pub mod session;
pub mod storage;
pub mod tls;

use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use tokio::net::TcpListener;
use tokio::sync::{broadcast, mpsc, Semaphore};
use tracing::{info, warn};

use iart_data::layout::{Resolved, DEFAULT_MODEL};
use iart_model::Backend;
use models::ModelCache;

/// Everything the server is configured with.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Where models are resolved (`default.onnx`, `<patient>/current`, `<patient>/<name>.onnx`).
    pub models_dir: PathBuf,
    /// Where recordings are written (`<patient>/<session>.csv` + `.json`).
    pub data_dir: PathBuf,
    /// Shared secret HELLO must carry; `None` = no authentication.
    pub token: Option<String>,
    /// Most connections served at once; one more gets ERROR 7.
    pub max_sessions: usize,
    /// A peer silent for this long is closed, and so is one that takes longer than this to accept a
    /// frame the server sends (it stopped reading).
    pub idle_timeout: Duration,
    /// A connection that has not opened a session with HELLO this long after it was accepted is closed
    /// (PING does not extend it).
    pub hello_timeout: Duration,
    /// Inference engine for every model (native, checked against tract at load, by default).
    pub backend: Backend,
    /// How often buffered recording rows are written out.
    pub flush_interval: Duration,
    /// Most windows one `predict` call scores.
    pub max_batch: usize,
    /// Inference worker threads, shared by every model (one per core by default).
    pub inference_threads: usize,
    /// Models loaded at once, on threads of lower priority than the runtime's ([`models::Loader`]).
    pub load_threads: usize,
    /// Most bytes of model files the model cache holds (least recently used out first).
    pub model_cache_bytes: usize,
    /// Serve the default model built into the binary where `models_dir` has no `default.onnx`.
    pub embedded_default: bool,
    /// TLS on every connection (`None` = plaintext TCP). The handshake must finish within the HELLO
    /// deadline.
    pub tls: Option<tls::ServerTls>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            models_dir: PathBuf::from("models"),
            data_dir: PathBuf::from("data"),
            token: None,
            max_sessions: models::default_max_sessions(),
            idle_timeout: Duration::from_secs(10),
            hello_timeout: Duration::from_secs(5),
            backend: Backend::Native,
            flush_interval: Duration::from_secs(1),
            max_batch: 64,
            inference_threads: models::default_inference_threads(),
            load_threads: models::default_load_threads(),
            model_cache_bytes: models::DEFAULT_CACHE_BYTES,
            embedded_default: true,
            tls: None,
        }
    }
}

/// State every handler shares.
pub(crate) struct Shared {
    /// The configuration.
    pub(crate) config: ServerConfig,
    /// Loaded models.
    pub(crate) models: ModelCache,
    /// Failed HELLOs per address ([`iart_core::auth`]).
    pub(crate) auth_backoff: std::sync::Mutex<iart_core::auth::AuthBackoff>,
}

impl Shared {
    /// The failed-HELLO record (a poisoned lock still holds a usable record).
    pub(crate) fn backoff(&self) -> std::sync::MutexGuard<'_, iart_core::auth::AuthBackoff> {
        self.auth_backoff.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The data directory could not be created.
    #[error("cannot create data directory {}: {source}", path.display())]
    DataDir {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// Runs the server on `listener` until `shutdown` completes, then shuts down gracefully: no new
/// connections, every handler finishes its in-flight reply and closes its recording, and only then does
/// this return. Errors only for a bad configuration (the data directory cannot be created).
pub async fn run(
    listener: TcpListener,
    config: ServerConfig,
    shutdown: impl Future,
) -> Result<(), ServerError> {
    let models = ModelCache::for_config(&config);
    run_with_cache(listener, config, models, shutdown).await
}

/// As [`run`], with a model cache the caller may have filled ([`ModelCache::insert`]).
pub async fn run_with_cache(
    listener: TcpListener,
    config: ServerConfig,
    models: ModelCache,
    shutdown: impl Future,
) -> Result<(), ServerError> {
    std::fs::create_dir_all(&config.data_dir).map_err(|source| ServerError::DataDir {
        path: config.data_dir.clone(),
        source,
    })?;
    match storage::recover_crashed(&config.data_dir) {
        Ok(found) => {
            for r in &found {
                warn!(csv = %r.csv.display(), samples = r.samples, torn_tail = r.torn_tail,
                    "recording left open by a crashed server: marked crashed");
            }
        }
        Err(e) => warn!(
            "cannot look for crashed sessions in {}: {e}",
            config.data_dir.display()
        ),
    }
    let default = config.models_dir.join(DEFAULT_MODEL);
    if models.is_cached(&default) {
        info!("default model {} preloaded", default.display());
    } else if default.is_file() {
        // Load it now so the first session does not pay for it, and so a broken default shows at start.
        let resolved = Resolved::file(default.clone(), DEFAULT_MODEL);
        if let Err(e) = models.load(resolved).await {
            warn!("default model {} cannot be loaded: {e}", default.display());
        }
    } else if models.serves_embedded_default() {
        match models.load(Resolved::embedded_default()).await {
            Ok(h) => info!(
                "{} does not exist: patients without a `current` model get the default built into \
                 this binary, {}",
                default.display(),
                h.id()
            ),
            Err(e) => warn!("the built-in default model cannot be loaded: {e}"),
        }
    } else {
        warn!(
            "no default model present: {} does not exist; sessions of patients without a `current` model \
             will be refused with ERROR 3",
            default.display()
        );
    }
    let addr = listener.local_addr().ok();
    info!(?addr, models = %config.models_dir.display(), data = %config.data_dir.display(),
        max_sessions = config.max_sessions, idle_timeout = ?config.idle_timeout, backend = %config.backend,
        auth = config.token.is_some(), tls = config.tls.is_some(),
        mutual_tls = config.tls.as_ref().is_some_and(|t| t.mutual), "assist server listening");

    let (notify_shutdown, _) = broadcast::channel::<()>(1);
    let (shutdown_complete_tx, mut shutdown_complete_rx) = mpsc::channel::<()>(1);
    let mut server = Listener {
        listener,
        limit: Arc::new(Semaphore::new(config.max_sessions)),
        shared: Arc::new(Shared {
            config,
            models,
            auth_backoff: Default::default(),
        }),
        notify_shutdown,
        shutdown_complete_tx,
    };
    tokio::select! {
        _ = server.accept_loop() => {}
        _ = shutdown => info!("shutdown requested: closing sessions"),
    }
    let Listener {
        notify_shutdown,
        shutdown_complete_tx,
        listener,
        ..
    } = server;
    drop(listener);
    drop(notify_shutdown);
    drop(shutdown_complete_tx);
    let _ = shutdown_complete_rx.recv().await;
    info!("assist server stopped; every recording is closed");
    Ok(())
}

/// The accept loop's state.
struct Listener {
    /// The bound socket.
    listener: TcpListener,
    /// One permit per open connection (`max_sessions`).
    limit: Arc<Semaphore>,
    /// Config and models for the handlers.
    shared: Arc<Shared>,
    /// Dropped to tell every handler to stop.
    notify_shutdown: broadcast::Sender<()>,
    /// Cloned into every handler; `recv()` on the other end returns `None` once all are gone.
    shutdown_complete_tx: mpsc::Sender<()>,
}

impl Listener {
    /// Accepts until the task is dropped (it never returns: accept errors are retried).
    async fn accept_loop(&mut self) {
        let mut backoff = Duration::from_millis(10);
        loop {
            let (socket, peer) = match self.listener.accept().await {
                Ok(s) => {
                    backoff = Duration::from_millis(10);
                    s
                }
                Err(e) => {
                    // EMFILE and friends: wait and retry rather than spin or die.
                    warn!("accept failed: {e}; retrying in {backoff:?}");
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(Duration::from_secs(1));
                    continue;
                }
            };
            let accepted = tokio::time::Instant::now();
            let _ = socket.set_nodelay(true);
            let shutdown = self.notify_shutdown.subscribe();
            let done = self.shutdown_complete_tx.clone();
            let shared = self.shared.clone();
            match self.limit.clone().try_acquire_owned() {
                Ok(permit) => {
                    tokio::spawn(async move {
                        // The handshake counts against the HELLO deadline: a peer that stalls in it
                        // holds its slot no longer than one that never sends HELLO.
                        let deadline = accepted + shared.config.hello_timeout;
                        match handler::open_stream(shared.config.tls.as_ref(), socket, deadline)
                            .await
                        {
                            Ok(stream) => {
                                handler::serve(stream, peer, accepted, shared, shutdown).await
                            }
                            Err(e) => warn!(%peer, "TLS handshake failed: {e}"),
                        }
                        drop(permit);
                        drop(done);
                    });
                }
                Err(_) => {
                    let max = self.shared.config.max_sessions;
                    warn!(%peer, max, "session limit reached; refusing connection with ERROR 7");
                    tokio::spawn(async move {
                        let deadline = accepted + handler::REFUSAL_SEND;
                        let tls = shared.config.tls.as_ref();
                        if let Ok(stream) = handler::open_stream(tls, socket, deadline).await {
                            handler::refuse_busy(stream, max).await;
                        }
                        drop(done);
                    });
                }
            }
        }
    }
}
