//! One assist-server connection, from accept to close: the only code of the server that reads and writes a
//! socket. It frames the stream with [`IartCodec`], runs the HELLO handshake, feeds STATEs through the pure
//! [`Session`], waits for the batching inference worker, writes DECISIONs and ERRORs in order, keeps the
//! recording flushed, and closes it on every way a connection can end (see the rules in the crate docs, `lib.rs`).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use futures::{SinkExt, StreamExt};
use iart_protocol::{
    ByeAck, ErrorCode, ErrorMsg, Hello, IartCodec, Message, ProtocolError, State, Welcome, VERSION,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::broadcast;
use tokio::time::{self, Duration, MissedTickBehavior};
use tokio_util::codec::Framed;
use tokio_util::either::Either;
use tracing::{debug, info, warn};

use super::models::ModelHandle;
use super::session::{Accepted, Session};
use super::storage::{new_session_id, SessionRecording};
use super::Shared;
use iart_data::layout::validate_patient;
use iart_data::recording::{Ended, Row, Sidecar};
use iart_data::time::rfc3339;
use iart_model::WindowStream;

/// How long a closing connection waits for the peer to close after our last frame.
const LINGER: Duration = Duration::from_millis(500);
/// Deadline of the one ERROR 7 frame sent to a connection beyond the session limit (over TLS, of its
/// handshake too).
pub(crate) const REFUSAL_SEND: Duration = Duration::from_secs(1);

/// A connection's byte stream: plain TCP, or TLS over it.
pub(crate) type Stream = Either<TcpStream, tokio_rustls::server::TlsStream<TcpStream>>;

/// The accepted socket as the connection's stream: as it is without TLS, else after the TLS handshake,
/// which is given up at `deadline`.
pub(crate) async fn open_stream(
    tls: Option<&crate::tls::ServerTls>,
    socket: TcpStream,
    deadline: time::Instant,
) -> std::io::Result<Stream> {
    let Some(tls) = tls else {
        return Ok(Either::Left(socket));
    };
    match time::timeout_at(deadline, tls.acceptor.accept(socket)).await {
        Ok(r) => r.map(Either::Right),
        Err(_) => Err(std::io::Error::new(
            std::io::ErrorKind::TimedOut,
            "the peer did not finish the handshake before the HELLO deadline",
        )),
    }
}

/// Why a bounded send did not complete.
enum SendStop {
    /// The socket failed or the peer went away.
    Lost,
    /// The peer did not take the frame within the deadline (it stopped reading).
    Stuck,
    /// The server is shutting down.
    Shutdown,
}

/// Sends `msg` unless the peer takes longer than `limit` to accept it, or the server shuts down first: a
/// peer that stops reading cannot hold its connection, its session slot or a shutdown.
async fn send_bounded(
    framed: &mut Framed<Stream, IartCodec>,
    msg: Message,
    limit: Duration,
    shutdown: &mut broadcast::Receiver<()>,
) -> Result<(), SendStop> {
    tokio::select! {
        biased;
        _ = shutdown.recv() => Err(SendStop::Shutdown),
        r = time::timeout(limit, framed.send(msg)) => match r {
            Ok(Ok(())) => Ok(()),
            Ok(Err(_)) => Err(SendStop::Lost),
            Err(_) => Err(SendStop::Stuck),
        },
    }
}

/// What woke the connection loop.
enum Event {
    Frame(Message),
    BadFrame(ProtocolError),
    Closed,
    Idle,
    Shutdown,
    Tick,
}

/// A session after a successful HELLO.
struct Active {
    /// The pure decision state.
    session: Session,
    /// The model scoring this session's windows.
    model: ModelHandle,
    /// The open recording; taken on close.
    rec: Option<SessionRecording>,
    /// Session id (also the recording's file stem).
    id: String,
    /// Patient id from HELLO.
    patient: String,
    /// When the session opened, for the close log line.
    opened: Instant,
    /// STATEs answered with ERROR 8.
    model_failures: u64,
    /// The model's stream of this session's windows, when it has one ([`ModelHandle::stream`]).
    stream: Option<Box<dyn WindowStream>>,
}

/// Sends fatal ERROR 7 to a connection beyond the session limit and closes it.
pub(crate) async fn refuse_busy(socket: Stream, max: usize) {
    let mut framed = Framed::new(socket, IartCodec::new());
    let msg = ErrorMsg::new(
        ErrorCode::Busy,
        0,
        format!("server busy: {max} sessions open (the server's limit)"),
    );
    if let Ok(Ok(())) = time::timeout(REFUSAL_SEND, framed.send(Message::Error(msg))).await {
        linger_close(framed, true).await;
    }
}

/// Half-closes the socket and, when `drain`, discards input until the peer closes or [`LINGER`] passes,
/// so the peer reads our last frame rather than a reset.
async fn linger_close(framed: Framed<Stream, IartCodec>, drain: bool) {
    let mut stream = framed.into_inner();
    let _ = stream.shutdown().await;
    if drain {
        let mut buf = [0u8; 4096];
        let _ = time::timeout(LINGER, async {
            while let Ok(n) = stream.read(&mut buf).await {
                if n == 0 {
                    break;
                }
            }
        })
        .await;
    }
}

/// Serves one connection to the end.
pub(crate) async fn serve(
    socket: Stream,
    peer: SocketAddr,
    accepted: time::Instant,
    shared: Arc<Shared>,
    mut shutdown: broadcast::Receiver<()>,
) {
    let cfg = &shared.config;
    let mut framed = Framed::new(socket, IartCodec::new());
    // Until HELLO opens a session the deadline is fixed (nothing before HELLO, PING included, extends
    // it), so connections that never authenticate cannot hold the slots.
    let idle = time::sleep_until(accepted + cfg.idle_timeout.min(cfg.hello_timeout));
    tokio::pin!(idle);
    let limit = cfg.idle_timeout;
    let mut tick = time::interval_at(
        time::Instant::now() + cfg.flush_interval,
        cfg.flush_interval,
    );
    tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let mut active: Option<Active> = None;
    debug!(%peer, "connection accepted");

    let end = loop {
        let event = tokio::select! {
            biased;
            _ = shutdown.recv() => Event::Shutdown,
            f = framed.next() => match f {
                Some(Ok(m)) => Event::Frame(m),
                Some(Err(e)) => Event::BadFrame(e),
                None => Event::Closed,
            },
            _ = tick.tick(), if active.is_some() => Event::Tick,
            _ = &mut idle => Event::Idle,
        };
        let msg = match event {
            Event::Frame(m) => m,
            Event::Shutdown => break Ended::Shutdown,
            Event::Closed => break Ended::Disconnect,
            Event::Idle => {
                debug!(%peer, "idle timeout");
                break Ended::Idle;
            }
            Event::Tick => {
                if let Some(rec) = active.as_mut().and_then(|a| a.rec.as_mut()) {
                    if let Err(e) = rec.flush() {
                        break fatal(
                            &mut framed,
                            limit,
                            ErrorCode::Storage,
                            0,
                            format!("recording failed: {e}"),
                        )
                        .await;
                    }
                }
                continue;
            }
            Event::BadFrame(e) => match e.to_error_msg() {
                Some(m) => {
                    warn!(%peer, "malformed input: {e}");
                    let _ = time::timeout(limit, framed.send(Message::Error(m))).await;
                    break Ended::Error;
                }
                None => {
                    debug!(%peer, "connection lost: {e}");
                    break Ended::Disconnect;
                }
            },
        };
        let reply = match msg {
            Message::Ping { nonce } => Message::Pong { nonce },
            Message::Hello(h) => {
                if active.is_some() {
                    break fatal(
                        &mut framed,
                        limit,
                        ErrorCode::Version,
                        0,
                        "HELLO repeated: a session is already open",
                    )
                    .await;
                }
                match open(&shared, peer, &h).await {
                    Ok((a, welcome)) => {
                        active = Some(a);
                        Message::Welcome(welcome)
                    }
                    Err((code, text)) => {
                        // Debug-formatted: a refused HELLO's strings are unvalidated, so they are escaped.
                        warn!(%peer, patient = ?h.patient, code = code.code(), "HELLO refused: {text}");
                        break fatal(&mut framed, limit, code, 0, text).await;
                    }
                }
            }
            Message::State(s) => {
                let Some(a) = active.as_mut() else {
                    break fatal(
                        &mut framed,
                        limit,
                        ErrorCode::Version,
                        s.seq,
                        "STATE before HELLO",
                    )
                    .await;
                };
                match on_state(a, &s).await {
                    Ok(reply) => reply,
                    Err(e) => {
                        break fatal(
                            &mut framed,
                            limit,
                            ErrorCode::Storage,
                            s.seq,
                            format!("recording failed: {e}"),
                        )
                        .await
                    }
                }
            }
            Message::Bye => {
                let Some(a) = active.as_mut() else {
                    break fatal(
                        &mut framed,
                        limit,
                        ErrorCode::Version,
                        0,
                        "BYE before HELLO",
                    )
                    .await;
                };
                let samples = a.rec.as_ref().map_or(0, |r| r.samples());
                let relative = a
                    .rec
                    .as_ref()
                    .map(|r| r.relative().to_string())
                    .unwrap_or_default();
                match close_recording(a, Ended::Bye).await {
                    Ok(()) => {
                        let ack = ByeAck {
                            samples: samples.min(u32::MAX as u64) as u32,
                            recording: relative,
                        };
                        let ack = Message::ByeAck(ack);
                        if send_bounded(&mut framed, ack, limit, &mut shutdown)
                            .await
                            .is_ok()
                        {
                            linger_close(framed, true).await;
                        }
                    }
                    Err(e) => {
                        let m =
                            ErrorMsg::new(ErrorCode::Storage, 0, format!("recording failed: {e}"));
                        let m = Message::Error(m);
                        if send_bounded(&mut framed, m, limit, &mut shutdown)
                            .await
                            .is_ok()
                        {
                            linger_close(framed, true).await;
                        }
                    }
                }
                return;
            }
            other => {
                let text = format!(
                    "{} is not a message the assist server accepts",
                    other.name()
                );
                break fatal(&mut framed, limit, ErrorCode::Malformed, 0, text).await;
            }
        };
        // Any frame of an open session is activity; before HELLO nothing is.
        if active.is_some() {
            idle.as_mut().reset(time::Instant::now() + cfg.idle_timeout);
        }
        match send_bounded(&mut framed, reply, limit, &mut shutdown).await {
            Ok(()) => {}
            Err(SendStop::Lost) => {
                debug!(%peer, "write failed");
                break Ended::Disconnect;
            }
            Err(SendStop::Stuck) => {
                debug!(%peer, "peer stopped reading: closed after {limit:?}");
                break Ended::Idle;
            }
            Err(SendStop::Shutdown) => break Ended::Shutdown,
        }
    };

    if let Some(a) = active.as_mut() {
        if let Err(e) = close_recording(a, end).await {
            warn!(session = %a.id, "closing the recording failed: {e}");
        }
    }
    match end {
        Ended::Error => linger_close(framed, true).await,
        Ended::Idle | Ended::Shutdown => linger_close(framed, false).await,
        // A connection never ends `open` or `crashed`: those are for sidecars the server did not close.
        Ended::Bye | Ended::Disconnect | Ended::Open | Ended::Crashed => {}
    }
}

/// Sends a fatal ERROR (given up after `limit` if the peer does not read); the caller then ends the
/// connection.
async fn fatal(
    framed: &mut Framed<Stream, IartCodec>,
    limit: Duration,
    code: ErrorCode,
    seq: u32,
    text: impl Into<String>,
) -> Ended {
    let msg = Message::Error(ErrorMsg::new(code, seq, text));
    let _ = time::timeout(limit, framed.send(msg)).await;
    Ended::Error
}

/// Validates a HELLO and opens the session: model, recording, WELCOME. Errors carry the fatal code.
async fn open(
    shared: &Shared,
    peer: SocketAddr,
    h: &Hello,
) -> Result<(Active, Welcome), (ErrorCode, String)> {
    let cfg = &shared.config;
    if h.version != VERSION {
        return Err((
            ErrorCode::Version,
            format!(
                "protocol version {} is not supported; this server speaks version {VERSION}",
                h.version
            ),
        ));
    }
    if let Some(expected) = cfg.token.as_deref() {
        // An address that has just given wrong tokens waits before its HELLO is checked.
        let wait = shared.backoff().wait(peer.ip(), std::time::Instant::now());
        if !wait.is_zero() {
            debug!(%peer, ?wait, "HELLO after failed ones: waiting");
            time::sleep(wait).await;
        }
        let now = std::time::Instant::now();
        if !shared
            .backoff()
            .verify(peer.ip(), Some(&h.token), expected, now)
        {
            return Err((
                ErrorCode::Auth,
                "authentication failed: wrong or missing token".into(),
            ));
        }
    }
    let mode = h
        .mode()
        .map_err(|e| (ErrorCode::Malformed, format!("HELLO: {e}")))?;
    validate_patient(&h.patient).map_err(|e| (ErrorCode::BadPatientOrModel, e))?;
    let model = shared
        .models
        .get(&h.patient, &h.model)
        .await
        .map_err(|e| (ErrorCode::BadPatientOrModel, e))?;
    let meta = model.meta().clone();

    let now = SystemTime::now();
    let id = new_session_id(now);
    let mut extra = serde_json::Map::new();
    extra.insert("model_file".into(), model.name().into());
    extra.insert("peer".into(), peer.to_string().into());
    extra.insert("window".into(), meta.window.into());
    let sidecar = Sidecar {
        protocol_version: VERSION,
        session: id.clone(),
        client: h.client.clone(),
        patient: h.patient.clone(),
        mode: mode.into(),
        model_requested: h.model.clone(),
        model: model.id().to_string(),
        started_utc: rfc3339(now),
        started_unix: now
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default()
            .as_secs_f64(),
        samples: 0,
        seq_gaps: 0,
        ended: Ended::Open,
        extra,
    };
    let data_dir = cfg.data_dir.clone();
    let rec = tokio::task::spawn_blocking(move || SessionRecording::create(&data_dir, sidecar))
        .await
        .map_err(|e| (ErrorCode::Storage, format!("recording task failed: {e}")))?
        .map_err(|e| {
            (
                ErrorCode::Storage,
                format!("cannot create the recording: {e}"),
            )
        })?;
    info!(session = %id, patient = %h.patient, client = ?h.client, %mode, model = model.id(), %peer,
        recording = rec.relative(), "session open");
    let welcome = Welcome {
        version: VERSION,
        session: id.clone(),
        model: model.id().to_string(),
        window: meta.window.min(u16::MAX as usize) as u16,
        rate_hz: meta.rate_hz,
        threshold: meta.threshold,
    };
    let stream = model.stream();
    let active = Active {
        session: Session::new(mode, meta.window, meta.threshold, meta.rc_max),
        model,
        rec: Some(rec),
        id,
        patient: h.patient.clone(),
        opened: Instant::now(),
        model_failures: 0,
        stream,
    };
    Ok((active, welcome))
}

/// Handles one STATE: the reply to send (DECISION or non-fatal ERROR), or the recording's I/O error.
async fn on_state(a: &mut Active, s: &State) -> std::io::Result<Message> {
    let accepted = match a.session.accept(s) {
        Ok(acc) => acc,
        Err(rej) => return Ok(Message::Error(ErrorMsg::new(rej.code, s.seq, rej.message))),
    };
    // A streamed session feeds every accepted sample to its stream, which answers once the window is
    // full, as the session's own window does; after a panic the window is scored from scratch instead.
    let streamed = match a.stream.as_mut() {
        Some(stream) => match a.model.push_stream(stream.as_mut(), &s.features) {
            Ok(p) => p.map(Ok),
            Err(e) => {
                a.stream = None;
                Some(Err(e))
            }
        },
        None => None,
    };
    let (decision, failure) = match accepted {
        Accepted::NoModel => (a.session.decide(s, None), None),
        Accepted::NeedsModel => {
            let p = match streamed {
                Some(p) => p,
                None => a.model.infer(a.session.window().to_vec()).await,
            };
            match p {
                Ok(p) => (a.session.decide(s, Some(p)), None),
                Err(e) => {
                    a.model_failures += 1;
                    (a.session.decide(s, None), Some(e))
                }
            }
        }
    };
    if let Some(rec) = a.rec.as_mut() {
        rec.push(&Row::of_state(s).answered_by(&decision))?;
    }
    Ok(match failure {
        None => Message::Decision(decision),
        Some(e) => Message::Error(ErrorMsg::new(
            ErrorCode::ModelFailure,
            s.seq,
            format!("model failure: {e}"),
        )),
    })
}

/// Closes the recording (flush, fsync, sidecar) on a blocking thread and logs the session's close line.
async fn close_recording(a: &mut Active, end: Ended) -> std::io::Result<()> {
    let Some(mut rec) = a.rec.take() else {
        return Ok(());
    };
    let samples = rec.samples();
    {
        let side = rec.sidecar_mut();
        side.seq_gaps = a.session.gaps();
        side.extra
            .insert("skipped_seqs".into(), a.session.skipped().into());
        side.extra
            .insert("rejected_states".into(), a.session.rejected().into());
        side.extra
            .insert("model_failures".into(), a.model_failures.into());
    }
    let result = tokio::task::spawn_blocking(move || rec.close(end))
        .await
        .unwrap_or_else(|e| Err(std::io::Error::other(format!("close task failed: {e}"))));
    info!(session = %a.id, patient = %a.patient, samples, gaps = a.session.gaps(),
        rejected = a.session.rejected(), model_failures = a.model_failures, ended = end.as_str(),
        secs = a.opened.elapsed().as_secs_f64(), ok = result.is_ok(), "session closed");
    result
}
