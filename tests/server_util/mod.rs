//! Shared fixtures of the server and harness integration tests: a temp models/data tree with a real ONNX
//! model written from seeded random weights (via `iart_model::write_onnx`), a server spawned on
//! 127.0.0.1:0 with `iart_server::run`, and raw framed connections speaking the protocol codec.
#![allow(dead_code)]

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use futures::{SinkExt, StreamExt};
use iart::harness::load::synthetic_state;
use iart_model::{random_meta, random_weights};
use iart_model::{reference_forward, write_onnx, LstmWeights, ModelMeta};
use iart_protocol::{ErrorMsg, Hello, IartCodec, Message, Mode, State, Welcome, VERSION};
use iart_server::models::ModelCache;
use iart_server::{run_with_cache, ServerConfig};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tokio_util::codec::Framed;

/// A framed connection, plain or TLS (the harness client's type).
pub type Conn = iart::harness::client::Conn;

pub const HIDDEN: usize = 8;
pub const WINDOW: usize = 5;
pub const SEED: u64 = 42;

/// A temp tree with `models/default.onnx` (H = 8, window = 5) and an empty `data/`.
pub struct Fixture {
    pub dir: tempfile::TempDir,
    pub models: PathBuf,
    pub data: PathBuf,
    pub weights: LstmWeights,
    pub meta: ModelMeta,
}

/// The test states: deterministic, valid, varied.
pub fn st(seq: u32, label: u8) -> State {
    State {
        label,
        ..synthetic_state(0, seq, 30.0)
    }
}

/// The raw window the server holds after the states `states[..=k]` (oldest first, rc clamped).
pub fn window_at(states: &[State], k: usize, meta: &ModelMeta) -> Option<Vec<f32>> {
    if k + 1 < meta.window {
        return None;
    }
    let mut w = Vec::new();
    for s in &states[k + 1 - meta.window..=k] {
        let mut f = s.features;
        f[4] = f[4].min(meta.rc_max);
        w.extend_from_slice(&f);
    }
    Some(w)
}

/// Writes a model to `path` whose threshold is the median of the reference probabilities over the
/// windows of `st(0..n)`, so both decisions occur in a test run.
pub fn write_model(path: &Path, seed: u64, n: u32) -> (LstmWeights, ModelMeta) {
    let weights = random_weights(HIDDEN, seed);
    let mut meta = random_meta(HIDDEN, WINDOW, seed);
    let states: Vec<State> = (0..n).map(|k| st(k, 0)).collect();
    let mut ps: Vec<f32> = (0..states.len())
        .filter_map(|k| window_at(&states, k, &meta))
        .map(|w| reference_forward(&weights, &meta, &w))
        .collect();
    ps.sort_by(|a, b| a.partial_cmp(b).unwrap());
    if !ps.is_empty() {
        meta.threshold = ps[ps.len() / 2].clamp(0.001, 0.999);
    }
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    write_onnx(path, &weights, &meta).unwrap();
    (weights, meta)
}

pub fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let models = dir.path().join("models");
    let data = dir.path().join("data");
    let (weights, meta) = write_model(&models.join("default.onnx"), SEED, 40);
    Fixture {
        dir,
        models,
        data,
        weights,
        meta,
    }
}

impl Fixture {
    pub fn config(&self) -> ServerConfig {
        ServerConfig {
            models_dir: self.models.clone(),
            data_dir: self.data.clone(),
            idle_timeout: Duration::from_secs(5),
            flush_interval: Duration::from_millis(100),
            ..ServerConfig::default()
        }
    }

    /// The reference probability for the window ending at `states[k]`.
    pub fn reference(&self, states: &[State], k: usize) -> Option<f32> {
        window_at(states, k, &self.meta).map(|w| reference_forward(&self.weights, &self.meta, &w))
    }
}

/// A server running in the test's runtime.
pub struct Running {
    pub addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    join: JoinHandle<Result<(), iart_server::ServerError>>,
}

pub async fn start(config: ServerConfig) -> Running {
    let cache = ModelCache::for_config(&config);
    start_with(config, cache).await
}

pub async fn start_with(config: ServerConfig, cache: ModelCache) -> Running {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (tx, rx) = oneshot::channel::<()>();
    let join = tokio::spawn(run_with_cache(listener, config, cache, async move {
        let _ = rx.await;
    }));
    Running {
        addr,
        stop: Some(tx),
        join,
    }
}

impl Running {
    /// Signals shutdown and waits for `run` to return.
    pub async fn shutdown(mut self) {
        let _ = self.stop.take().unwrap().send(());
        tokio::time::timeout(Duration::from_secs(10), &mut self.join)
            .await
            .expect("server did not shut down within 10 s")
            .unwrap()
            .unwrap();
    }
}

pub async fn connect(addr: SocketAddr) -> Conn {
    let s = TcpStream::connect(addr).await.unwrap();
    s.set_nodelay(true).unwrap();
    Framed::new(Box::new(s), IartCodec::new())
}

/// Throwaway PEM files for TLS tests: a CA and a server certificate it signed for `localhost` and
/// 127.0.0.1; a client CA and a client certificate it signed; and an unrelated CA.
pub struct TlsFixture {
    pub dir: tempfile::TempDir,
    pub ca: PathBuf,
    pub server_cert: PathBuf,
    pub server_key: PathBuf,
    pub client_ca: PathBuf,
    pub client_cert: PathBuf,
    pub client_key: PathBuf,
    pub other_ca: PathBuf,
}

pub fn tls_fixture() -> TlsFixture {
    use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair};
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: String| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let make_ca = |name: &str| {
        let key = KeyPair::generate().unwrap();
        let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params
            .distinguished_name
            .push(rcgen::DnType::CommonName, name);
        let cert = params.self_signed(&key).unwrap();
        (cert, Issuer::new(params, key))
    };
    let leaf = |names: &[&str], issuer: &Issuer<'_, KeyPair>| {
        let key = KeyPair::generate().unwrap();
        let params =
            CertificateParams::new(names.iter().map(|n| n.to_string()).collect::<Vec<_>>())
                .unwrap();
        (params.signed_by(&key, issuer).unwrap(), key)
    };
    let (ca, ca_issuer) = make_ca("iart test CA");
    let (server, server_key) = leaf(&["localhost", "127.0.0.1"], &ca_issuer);
    let (client_ca, client_issuer) = make_ca("iart test client CA");
    let (client, client_key) = leaf(&["tablet-7"], &client_issuer);
    let (other_ca, _) = make_ca("someone else's CA");
    TlsFixture {
        ca: write("ca.pem", ca.pem()),
        server_cert: write("server.pem", server.pem()),
        server_key: write("server.key", server_key.serialize_pem()),
        client_ca: write("client-ca.pem", client_ca.pem()),
        client_cert: write("client.pem", client.pem()),
        client_key: write("client.key", client_key.serialize_pem()),
        other_ca: write("other-ca.pem", other_ca.pem()),
        dir,
    }
}

impl TlsFixture {
    /// The server's TLS settings, optionally with mutual TLS.
    pub fn server(&self, mutual: bool, tls13_only: bool) -> iart_server::tls::ServerTls {
        iart_server::tls::ServerTls::from_files(&iart_server::tls::TlsFiles {
            cert: self.server_cert.clone(),
            key: self.server_key.clone(),
            client_ca: mutual.then(|| self.client_ca.clone()),
            tls13_only,
        })
        .unwrap()
    }

    /// A client trusting `ca`, checking `name`, with the client certificate when `identity`.
    pub fn client(&self, ca: &Path, name: &str, identity: bool) -> iart_server::tls::ClientTls {
        iart_server::tls::ClientTls::from_files(&iart_server::tls::ClientTlsFiles {
            ca: ca.to_owned(),
            server_name: name.into(),
            identity: identity.then(|| (self.client_cert.clone(), self.client_key.clone())),
            tls12_only: false,
        })
        .unwrap()
    }
}

/// A connection through `tls`, or the handshake's error.
pub async fn connect_tls(
    addr: SocketAddr,
    tls: &iart_server::tls::ClientTls,
) -> Result<Conn, iart::harness::client::ClientError> {
    let c = iart::harness::client::Client::connect_with(&addr.to_string(), Some(tls)).await?;
    Ok(c.into_conn())
}

pub fn hello(patient: &str, mode: Mode) -> Hello {
    Hello {
        version: VERSION,
        client: "test".into(),
        patient: patient.into(),
        mode: mode as u8,
        model: String::new(),
        token: String::new(),
    }
}

pub async fn send(c: &mut Conn, m: Message) {
    c.send(m).await.unwrap();
}

/// The next message, or `None` if the server closed; panics after 5 s.
pub async fn recv_opt(c: &mut Conn) -> Option<Message> {
    match tokio::time::timeout(Duration::from_secs(5), c.next())
        .await
        .expect("no reply within 5 s")
    {
        Some(Ok(m)) => Some(m),
        Some(Err(_)) | None => None,
    }
}

pub async fn recv(c: &mut Conn) -> Message {
    recv_opt(c)
        .await
        .expect("connection closed while a reply was expected")
}

pub async fn expect_error(c: &mut Conn, code: u16, fatal: bool) -> ErrorMsg {
    match recv(c).await {
        Message::Error(e) => {
            assert_eq!((e.code, e.fatal != 0), (code, fatal), "{e:?}");
            e
        }
        other => panic!("expected ERROR {code}, got {other}"),
    }
}

pub async fn expect_closed(c: &mut Conn) {
    if let Some(m) = recv_opt(c).await {
        panic!("expected the server to close, got {m}");
    }
}

pub async fn open(addr: SocketAddr, patient: &str, mode: Mode) -> (Conn, Welcome) {
    let mut c = connect(addr).await;
    send(&mut c, Message::Hello(hello(patient, mode))).await;
    match recv(&mut c).await {
        Message::Welcome(w) => (c, w),
        other => panic!("expected WELCOME, got {other}"),
    }
}

/// Sends every state and returns the replies, in order (one per STATE).
pub async fn exchange(c: &mut Conn, states: &[State]) -> Vec<Message> {
    let mut out = Vec::new();
    for s in states {
        send(c, Message::State(*s)).await;
        out.push(recv(c).await);
    }
    out
}

pub fn decision(m: &Message) -> iart_protocol::Decision {
    match m {
        Message::Decision(d) => *d,
        other => panic!("expected DECISION, got {other}"),
    }
}

/// Polls `f` for up to 5 s.
pub async fn eventually(mut f: impl FnMut() -> bool) -> bool {
    for _ in 0..100 {
        if f() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    f()
}

/// Every file under `dir`, recursively.
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            out.push(p.clone());
            if p.is_dir() {
                out.extend(files_under(&p));
            }
        }
    }
    out
}

/// A real `iart serve` on a free loopback port over the fixture's directories. With `max_file_bytes` no file
/// the server writes may grow beyond that size (`RLIMIT_FSIZE`, with `SIGXFSZ` ignored, so a write past it
/// fails with EFBIG as one on a full disk fails with ENOSPC).
pub fn serve_process(
    fx: &Fixture,
    max_file_bytes: Option<u64>,
) -> (ServeProcess, std::net::SocketAddr) {
    let addr = free_addr();
    (
        serve_process_on(&fx.models, &fx.data, addr, max_file_bytes),
        addr,
    )
}

/// A free loopback address (bound and released: another process could take it meanwhile, which no test
/// here does).
pub fn free_addr() -> SocketAddr {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
}

/// As [`serve_process`], on `addr` over the given directories.
pub fn serve_process_on(
    models: &Path,
    data: &Path,
    addr: SocketAddr,
    max_file_bytes: Option<u64>,
) -> ServeProcess {
    use std::os::unix::process::CommandExt;
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_iart"));
    cmd.args(["serve", "--addr", &addr.to_string(), "--models"])
        .arg(models)
        .arg("--data")
        .arg(data)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    if let Some(limit) = max_file_bytes {
        // SAFETY: setrlimit and signal are async-signal-safe, and the closure touches nothing else.
        unsafe {
            cmd.pre_exec(move || {
                let lim = libc::rlimit {
                    rlim_cur: limit,
                    rlim_max: limit,
                };
                if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                Ok(())
            });
        }
    }
    ServeProcess(cmd.spawn().unwrap())
}

/// An `iart serve` child process, killed when dropped, so that none outlives a failing test.
pub struct ServeProcess(pub std::process::Child);

impl Drop for ServeProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A client connection to `addr`, retried while the server comes up (10 s at most).
pub async fn connect_when_up(addr: std::net::SocketAddr) -> Conn {
    for _ in 0..200 {
        if let Ok(s) = tokio::net::TcpStream::connect(addr).await {
            return tokio_util::codec::Framed::new(Box::new(s), iart_protocol::IartCodec::new());
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    panic!("iart serve did not come up on {addr}");
}
