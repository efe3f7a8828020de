//! The bridge's TCP server, the only socket code: it accepts one controlling client at a time (a second
//! one gets ERROR 7 and is closed), runs the BRIDGE_HELLO handshake, turns TRAJECTORY, ASSIST and
//! HEARTBEAT frames into calls on the runner's [`Link`], streams DEVICE_STATE at the client's rate, and
//! answers bad input with the spec's ERROR frames. It stops on `shutdown` or when the device faults.

use iart_core::auth::AuthBackoff;
use std::future::Future;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use futures::{SinkExt, StreamExt};
use iart_core::control::Phase;
use iart_core::V3;
use iart_protocol::{
    BridgeWelcome, DeviceState, ErrorCode, ErrorMsg, IartCodec, Message, ProtocolError, VERSION,
};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{broadcast, mpsc};
use tokio::time::{interval, sleep_until, timeout, Instant, MissedTickBehavior};
use tokio_util::codec::{FramedRead, FramedWrite};

use crate::control::Reference;
use crate::device::DeviceError;
use crate::runner::{Link, Runner};

/// DEVICE_STATE rate when BRIDGE_HELLO asks for 0.
pub const DEFAULT_STREAM_HZ: u16 = 30;
/// Highest DEVICE_STATE rate served (the servo rate).
pub const MAX_STREAM_HZ: u16 = 1000;
/// A client that sends nothing for this long is closed.
pub const DEFAULT_IDLE_TIMEOUT: Duration = Duration::from_secs(10);

/// What the server announces and how it serves.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// BRIDGE_WELCOME `device`.
    pub device: String,
    /// BRIDGE_WELCOME `max_force_n`: the clamp in effect.
    pub max_force_n: f32,
    /// BRIDGE_WELCOME `servo_hz`.
    pub servo_hz: f32,
    /// DEVICE_STATE rate for `stream_hz = 0`.
    pub default_stream_hz: u16,
    /// Close a client silent for this long.
    pub idle_timeout: Duration,
    /// A servo that has not ticked for this long is a fatal fault ([`crate::runner::Link::check_servo`]).
    pub servo_stall: Duration,
    /// Shared secret BRIDGE_HELLO must carry (`protocol/README.md` decision 18); `None` = none asked
    /// (a token sent anyway is ignored), which the CLI allows on loopback addresses only.
    pub token: Option<String>,
}

impl ServerConfig {
    /// The announcement for `runner`, with the default rates and timeout.
    pub fn for_runner(runner: &Runner) -> ServerConfig {
        ServerConfig {
            device: runner.info().name.clone(),
            max_force_n: runner.clamp_n() as f32,
            servo_hz: crate::control::SERVO_HZ as f32,
            default_stream_hz: DEFAULT_STREAM_HZ,
            idle_timeout: DEFAULT_IDLE_TIMEOUT,
            servo_stall: crate::runner::DEFAULT_STALL,
            token: None,
        }
    }
}

/// Why the server stopped other than by `shutdown`.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The device reported a fatal error; the force is zero and the servo stopped.
    #[error("device fault, servo stopped: {0}")]
    DeviceFault(DeviceError),
    /// Accepting connections failed repeatedly.
    #[error("accept failed: {0}")]
    Accept(std::io::Error),
}

/// Serve `listener` until `shutdown` completes (`Ok`) or the device faults (`Err`).
pub async fn run(
    listener: TcpListener,
    link: Link,
    cfg: ServerConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ServerError> {
    let (notify, _) = broadcast::channel::<()>(1);
    let (done_tx, mut done_rx) = mpsc::channel::<()>(1);
    let busy = Arc::new(AtomicBool::new(false));
    let cfg = Arc::new(cfg);
    let backoff = Arc::new(std::sync::Mutex::new(AuthBackoff::default()));
    let mut fault_check = interval(Duration::from_millis(20));
    tokio::pin!(shutdown);
    let mut accept_failures = 0u32;

    let result = loop {
        tokio::select! {
            _ = &mut shutdown => break Ok(()),
            _ = fault_check.tick() => {
                if let Some(e) = link.check_servo(cfg.servo_stall) {
                    tracing::error!(error = %e, "device fault: force zeroed, servo stopped");
                    break Err(ServerError::DeviceFault(e));
                }
                link.collect_garbage();
            }
            accepted = listener.accept() => {
                let (socket, peer) = match accepted {
                    Ok(a) => {
                        accept_failures = 0;
                        a
                    }
                    Err(e) => {
                        accept_failures += 1;
                        tracing::warn!(error = %e, "accept failed");
                        if accept_failures > 8 {
                            break Err(ServerError::Accept(e));
                        }
                        tokio::time::sleep(Duration::from_millis(10 << accept_failures.min(6))).await;
                        continue;
                    }
                };
                let _ = socket.set_nodelay(true);
                if busy.swap(true, Ordering::AcqRel) {
                    tracing::info!(%peer, "refused: another client is controlling the device");
                    tokio::spawn(refuse_busy(socket));
                    continue;
                }
                let handler = Handler {
                    link: link.clone(),
                    cfg: Arc::clone(&cfg),
                    shutdown: notify.subscribe(),
                    _done: done_tx.clone(),
                    slot: SlotGuard(Arc::clone(&busy)),
                    peer: peer.to_string(),
                    peer_ip: peer.ip(),
                    backoff: Arc::clone(&backoff),
                };
                tokio::spawn(handler.run(socket));
            }
        }
    };
    // Tell the handlers, then wait for all of them (each holds a clone of `done_tx`).
    drop(notify);
    drop(done_tx);
    let _ = done_rx.recv().await;
    result
}

/// Refuse a second client: ERROR 7 (busy, fatal), then close.
async fn refuse_busy(socket: TcpStream) {
    let mut out = FramedWrite::new(socket, IartCodec::new());
    let err = ErrorMsg::new(
        ErrorCode::Busy,
        0,
        "bridge busy: another client is controlling the device",
    );
    let _ = timeout(REFUSAL_SEND, out.send(Message::Error(err))).await;
    let _ = timeout(REFUSAL_SEND, SinkExt::<Message>::close(&mut out)).await;
}

/// Deadline of the ERROR 7 sent to a second client.
const REFUSAL_SEND: Duration = Duration::from_secs(1);

/// The fatal ERROR 10 for the runner's fault, if it has one (`protocol/README.md` decision 16).
fn fault_error(link: &Link) -> Option<ErrorMsg> {
    let fault = link.fault()?;
    Some(ErrorMsg::new(
        ErrorCode::DeviceFault,
        0,
        format!("device fault: {fault}; the force is zeroed and the bridge stops"),
    ))
}

/// Shortest time between two ERROR 11 frames while force errors go on.
pub const FORCE_ERROR_REPORT_EVERY: Duration = Duration::from_secs(1);

/// Turns the runner's count of device force errors into ERROR 11 frames (not fatal): one when the count
/// grows, then at most one per [`FORCE_ERROR_REPORT_EVERY`] while it keeps growing. Pure.
#[derive(Debug, Default)]
pub struct ForceErrorReports {
    /// Errors already reported.
    reported: u64,
    /// When the last ERROR 11 went out.
    last: Option<std::time::Instant>,
}

impl ForceErrorReports {
    /// The ERROR 11 to send now, given the runner's error count and last code, if any.
    pub fn next(&mut self, count: u64, code: u32, now: std::time::Instant) -> Option<ErrorMsg> {
        if count <= self.reported {
            return None;
        }
        if self
            .last
            .is_some_and(|t| now.saturating_duration_since(t) < FORCE_ERROR_REPORT_EVERY)
        {
            return None;
        }
        let new = count - self.reported;
        self.reported = count;
        self.last = Some(now);
        Some(ErrorMsg::new(
            ErrorCode::DeviceForceError,
            0,
            format!(
                "device force error 0x{code:04x} {} ({new} new, {count} in all): assistance is ramped off \
                 and held off until an ASSIST with on = 0",
                crate::device::openhaptics::hd::error_name(code)
            ),
        ))
    }
}

/// Why a bounded send ended the connection, if it did.
fn sent<E>(r: Result<Result<(), E>, tokio::time::error::Elapsed>) -> Option<String> {
    match r {
        Ok(Ok(())) => None,
        Ok(Err(_)) => Some("write failed".into()),
        Err(_) => Some("client stopped reading (send deadline passed)".into()),
    }
}

/// Frees the one-client slot when the handler ends, however it ends.
struct SlotGuard(Arc<AtomicBool>);

impl Drop for SlotGuard {
    fn drop(&mut self) {
        self.0.store(false, Ordering::Release);
    }
}

struct Handler {
    /// The runner.
    link: Link,
    /// What to announce.
    cfg: Arc<ServerConfig>,
    /// Closed (dropped sender) when the server stops.
    shutdown: broadcast::Receiver<()>,
    /// Dropped when this handler ends: the server waits for all of them.
    _done: mpsc::Sender<()>,
    /// The controlling-client slot.
    slot: SlotGuard,
    /// For logs.
    peer: String,
    /// For the backoff after wrong tokens.
    peer_ip: std::net::IpAddr,
    /// Wrong tokens per address (shared by every connection).
    backoff: Arc<std::sync::Mutex<AuthBackoff>>,
}

/// What handling one frame led to.
enum Next {
    Continue,
    /// Send this reply and keep going.
    Reply(Message),
    /// Send this fatal ERROR and close.
    Fatal(ErrorMsg),
}

impl Handler {
    /// The wrong-token record (a poisoned lock still holds a usable record).
    fn backoff(&self) -> std::sync::MutexGuard<'_, AuthBackoff> {
        self.backoff.lock().unwrap_or_else(|p| p.into_inner())
    }

    async fn run(mut self, socket: TcpStream) {
        let (rd, wr) = socket.into_split();
        let mut input = FramedRead::new(rd, IartCodec::new());
        let mut output = FramedWrite::new(wr, IartCodec::new());
        let mut hello_done = false;
        let mut stream = interval(Duration::from_secs(3600));
        stream.set_missed_tick_behavior(MissedTickBehavior::Skip);
        let mut deadline = Instant::now() + self.cfg.idle_timeout;
        // Every frame sent has the idle timeout as deadline: a client that stops reading cannot keep
        // the one controlling slot (nor a shutdown) waiting.
        let limit = self.cfg.idle_timeout;
        tracing::info!(peer = %self.peer, "client connected");

        let mut force_errors = ForceErrorReports::default();
        let reason: String = loop {
            tokio::select! {
                _ = self.shutdown.recv() => {
                    // The server stops on a device fault too: say so before closing.
                    if let (true, Some(err)) = (hello_done, fault_error(&self.link)) {
                        let _ = timeout(limit, output.send(Message::Error(err))).await;
                        break "device fault".into();
                    }
                    break "bridge shutting down".into();
                }
                _ = sleep_until(deadline) => break format!("idle for {:?}", self.cfg.idle_timeout),
                _ = stream.tick(), if hello_done => {
                    if let Some(err) = fault_error(&self.link) {
                        let _ = timeout(limit, output.send(Message::Error(err))).await;
                        break "device fault".into();
                    }
                    let (count, code) = self.link.nonfatal_errors();
                    if let Some(err) = force_errors.next(count, code, Instant::now().into_std()) {
                        if let Some(why) = sent(timeout(limit, output.send(Message::Error(err))).await) {
                            break why;
                        }
                    }
                    self.link.collect_garbage();
                    if let Some(why) = sent(timeout(limit, output.send(device_state(&self.link))).await) {
                        break why;
                    }
                }
                frame = input.next() => {
                    let msg = match frame {
                        None => break "connection closed by client".into(),
                        Some(Err(e)) => {
                            if let Some(err) = e.to_error_msg() {
                                let _ = timeout(limit, output.send(Message::Error(err))).await;
                            }
                            break describe(&e);
                        }
                        Some(Ok(m)) => m,
                    };
                    deadline = Instant::now() + self.cfg.idle_timeout;
                    if let (Message::BridgeHello(_), Some(_), false) = (&msg, &self.cfg.token, hello_done) {
                        // An address that has just given wrong tokens waits before its HELLO is checked.
                        let wait = self.backoff().wait(self.peer_ip, std::time::Instant::now());
                        if !wait.is_zero() {
                            tracing::debug!(peer = %self.peer, ?wait, "BRIDGE_HELLO after failed ones: waiting");
                            tokio::time::sleep(wait).await;
                        }
                    }
                    let next = self.handle(msg, &mut hello_done, &mut stream);
                    match next {
                        Next::Continue => {}
                        Next::Reply(m) => {
                            if let Some(why) = sent(timeout(limit, output.send(m)).await) {
                                break why;
                            }
                        }
                        Next::Fatal(err) => {
                            let why = err.message.clone();
                            let _ = timeout(limit, output.send(Message::Error(err))).await;
                            break why;
                        }
                    }
                }
            }
        };
        if hello_done {
            self.link.set_connected(false);
            // Keep the slot until the servo has acted on the disconnect, so that the next client's
            // first DEVICE_STATE never shows this client's assistance still on.
            servo_caught_up(&self.link).await;
        }
        let _ = timeout(limit, SinkExt::<Message>::close(&mut output)).await;
        tracing::info!(peer = %self.peer, %reason, "client disconnected");
        drop(self.slot);
    }

    fn handle(
        &mut self,
        msg: Message,
        hello_done: &mut bool,
        stream: &mut tokio::time::Interval,
    ) -> Next {
        let bridge_type = matches!(
            msg,
            Message::BridgeHello(_)
                | Message::Trajectory(_)
                | Message::Assist(_)
                | Message::Heartbeat
        );
        if !bridge_type {
            return Next::Fatal(ErrorMsg::new(
                ErrorCode::Malformed,
                0,
                format!(
                    "message type {} is not accepted by the haptic bridge",
                    msg.name()
                ),
            ));
        }
        match msg {
            Message::BridgeHello(h) => {
                if *hello_done {
                    return Next::Fatal(ErrorMsg::new(
                        ErrorCode::Version,
                        0,
                        "BRIDGE_HELLO repeated",
                    ));
                }
                if h.version != VERSION {
                    return Next::Fatal(ErrorMsg::new(
                        ErrorCode::Version,
                        0,
                        format!(
                            "unsupported protocol version {} (this bridge speaks {VERSION})",
                            h.version
                        ),
                    ));
                }
                if let Some(expected) = self.cfg.token.as_deref() {
                    let now = std::time::Instant::now();
                    if !self
                        .backoff()
                        .verify(self.peer_ip, h.token.as_deref(), expected, now)
                    {
                        return Next::Fatal(ErrorMsg::new(
                            ErrorCode::Auth,
                            0,
                            "authentication failed: wrong or missing token",
                        ));
                    }
                }
                *hello_done = true;
                let hz = match h.stream_hz {
                    0 => self.cfg.default_stream_hz.max(1),
                    hz => hz.min(MAX_STREAM_HZ),
                };
                let mut iv = interval(Duration::from_secs_f64(1.0 / hz as f64));
                iv.set_missed_tick_behavior(MissedTickBehavior::Skip);
                *stream = iv;
                self.link.set_connected(true);
                tracing::info!(peer = %self.peer, client = %h.client, stream_hz = hz, "BRIDGE_HELLO");
                Next::Reply(Message::BridgeWelcome(BridgeWelcome {
                    version: VERSION,
                    device: self.cfg.device.clone(),
                    max_force_n: self.cfg.max_force_n,
                    servo_hz: self.cfg.servo_hz,
                }))
            }
            _ if !*hello_done => Next::Fatal(ErrorMsg::new(
                ErrorCode::Version,
                0,
                format!("{} before BRIDGE_HELLO", msg.name()),
            )),
            Message::Trajectory(t) => {
                self.link.frame_received();
                match Reference::from_f32(&t.points, t.radius) {
                    Ok(r) => {
                        tracing::info!(points = t.points.len(), radius = t.radius, "TRAJECTORY");
                        self.link.set_reference(r);
                        Next::Continue
                    }
                    Err(e) => Next::Reply(Message::Error(ErrorMsg::new(
                        ErrorCode::InvalidState,
                        0,
                        format!("TRAJECTORY ignored, previous reference kept: {e}"),
                    ))),
                }
            }
            Message::Assist(a) => {
                self.link.frame_received();
                if a.on > 1 || a.phase > 1 {
                    return Next::Reply(Message::Error(ErrorMsg::new(
                        ErrorCode::InvalidState,
                        0,
                        format!(
                            "ASSIST ignored: on = {} and phase = {} must each be 0 or 1",
                            a.on, a.phase
                        ),
                    )));
                }
                self.link
                    .assist(a.on == 1, Phase::from_tracking(a.phase == 1));
                Next::Continue
            }
            Message::Heartbeat => {
                self.link.frame_received();
                Next::Continue
            }
            _ => unreachable!("filtered above"),
        }
    }
}

/// Longest wait for the servo to act on a disconnect (a stopped servo never does).
const DISCONNECT_ACK: Duration = Duration::from_millis(250);

/// Wait until the servo has run two ticks after a command change, the first of which may have read
/// the command before it changed, and shows assistance off; give up after [`DISCONNECT_ACK`] or on a
/// device fault.
async fn servo_caught_up(link: &Link) {
    let seen = link.state().tick;
    let give_up = Instant::now() + DISCONNECT_ACK;
    loop {
        let s = link.state();
        if (s.tick >= seen + 2 && !s.assist_active)
            || Instant::now() >= give_up
            || link.fault().is_some()
        {
            return;
        }
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
}

fn describe(e: &ProtocolError) -> String {
    format!("protocol error: {e}")
}

/// A servo vector as the protocol's plain array.
fn f32x3(v: V3) -> [f32; 3] {
    v.map(|x| x as f32).into()
}

/// The latest servo state as a DEVICE_STATE.
pub fn device_state(link: &Link) -> Message {
    let s = link.state();
    Message::DeviceState(DeviceState {
        t: s.t,
        pos: f32x3(s.pos),
        vel: f32x3(s.vel),
        force: f32x3(s.force),
        buttons: s.buttons,
        assist_active: s.assist_active as u8,
        features: s.features.map(|x| x as f32),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_errors_are_reported_once_then_at_most_once_a_second() {
        let mut r = ForceErrorReports::default();
        let t0 = std::time::Instant::now();
        assert!(r.next(0, 0, t0).is_none(), "nothing to report");
        let first = r.next(1, 0x0200, t0).expect("the first error is reported");
        assert_eq!(first.error_code(), Ok(ErrorCode::DeviceForceError));
        assert_eq!(first.fatal, 0, "a force error is not fatal");
        assert!(
            first.message.contains("HD_WARM_MOTORS"),
            "{}",
            first.message
        );
        // A storm within the second: silent.
        for k in 2..50 {
            assert!(r
                .next(k, 0x0201, t0 + Duration::from_millis(k * 10))
                .is_none());
        }
        // After a second: one more, counting what came meanwhile.
        let later = r
            .next(60, 0x0201, t0 + Duration::from_millis(1000))
            .expect("reported again after a second");
        assert!(
            later.message.contains("59 new, 60 in all"),
            "{}",
            later.message
        );
        assert!(
            later.message.contains("HD_EXCEEDED_MAX_FORCE"),
            "{}",
            later.message
        );
        // No new errors: nothing, however long it has been.
        assert!(r.next(60, 0x0201, t0 + Duration::from_secs(10)).is_none());
    }
}
