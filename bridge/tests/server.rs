//! The bridge over a real TCP socket with the simulated device: handshake, one controlling client,
//! ERROR codes for bad input, the TRAJECTORY + ASSIST loop actually pulling the simulated hand towards
//! the curve, and the watchdog (silence or a dropped connection ramps the force to zero and assistance
//! stays off until a new ASSIST). The servo pacer sleeps without spinning here, to keep the parallel
//! tests light on 2 cores; timing figures come from `iart-bridge --stats`, not from these tests.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use futures::{SinkExt, StreamExt};
use iart_bridge::device::sim::SimConfig;
use iart_bridge::runner::{DeviceSpec, Runner, RunnerConfig};
use iart_bridge::server::{self, ServerConfig};
use iart_protocol::{Assist, BridgeHello, DeviceState, ErrorMsg, IartCodec, Message, Trajectory};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::oneshot;
use tokio_util::codec::Framed;

struct Bridge {
    addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    server: tokio::task::JoinHandle<Result<(), server::ServerError>>,
    runner: Option<Runner>,
    sim_curve: iart_core::Curve,
}

impl Bridge {
    async fn start(follow: bool) -> Bridge {
        Bridge::start_with_period(follow, RunnerConfig::default().period).await
    }

    /// A bridge whose servo ticks every `period` (a slow servo widens every network/servo race).
    async fn start_with_period(follow: bool, period: Duration) -> Bridge {
        Bridge::start_with(follow, period, None).await
    }

    /// As [`Bridge::start_with_period`], with the server's idle timeout (and send deadline) set.
    async fn start_with(follow: bool, period: Duration, idle: Option<Duration>) -> Bridge {
        Bridge::start_configured(follow, period, |c| {
            if let Some(idle) = idle {
                c.idle_timeout = idle;
            }
        })
        .await
    }

    /// A bridge whose server configuration `configure` adjusts.
    async fn start_configured(
        follow: bool,
        period: Duration,
        configure: impl FnOnce(&mut ServerConfig),
    ) -> Bridge {
        let mut sim = SimConfig::preset(5, "circle", 11).unwrap();
        sim.follow_trajectory = follow;
        let sim_curve = sim.curve.clone();
        let cfg = RunnerConfig {
            spin: Duration::ZERO,
            realtime: false,
            period,
            ..RunnerConfig::default()
        };
        let runner = Runner::start(DeviceSpec::Sim(sim), cfg).unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = oneshot::channel::<()>();
        let mut server_cfg = ServerConfig::for_runner(&runner);
        configure(&mut server_cfg);
        let server = tokio::spawn(server::run(
            listener,
            runner.link(),
            server_cfg,
            async move {
                let _ = rx.await;
            },
        ));
        Bridge {
            addr,
            stop: Some(tx),
            server,
            runner: Some(runner),
            sim_curve,
        }
    }

    async fn client(&self) -> Client {
        Client(Framed::new(
            TcpStream::connect(self.addr).await.unwrap(),
            IartCodec::new(),
        ))
    }

    /// A client through its handshake at 200 Hz, retrying while the last one's slot is still held
    /// (ERROR 7). Nothing but BRIDGE_WELCOME may come before the first DEVICE_STATE.
    async fn next_client(&self) -> Client {
        loop {
            let mut n = self.client().await;
            n.send(Message::BridgeHello(BridgeHello {
                version: 1,
                client: "next".into(),
                stream_hz: 200,
                token: None,
            }))
            .await;
            match n.next().await {
                Some(Message::BridgeWelcome(_)) => return n,
                Some(Message::Error(e)) if e.code == 7 => {
                    tokio::time::sleep(Duration::from_millis(2)).await
                }
                other => panic!("expected BRIDGE_WELCOME or ERROR 7, got {other:?}"),
            }
        }
    }

    /// As [`Bridge::next_client`], sending `token`; panics if the handshake takes 100 ms or more (the
    /// backoff after wrong tokens would).
    async fn next_client_with_token(&self, token: &str) -> Client {
        loop {
            let mut n = self.client().await;
            let started = Instant::now();
            match hello_with_token(&mut n, Some(token)).await {
                Some(Message::BridgeWelcome(_)) => {
                    assert!(started.elapsed() < Duration::from_millis(100));
                    return n;
                }
                Some(Message::Error(e)) if e.code == 7 => {
                    tokio::time::sleep(Duration::from_millis(2)).await
                }
                other => panic!("expected BRIDGE_WELCOME or ERROR 7, got {other:?}"),
            }
        }
    }

    async fn shutdown(mut self) {
        let _ = self.stop.take().unwrap().send(());
        tokio::time::timeout(Duration::from_secs(3), &mut self.server)
            .await
            .expect("server stops on shutdown")
            .unwrap()
            .expect("clean shutdown");
        self.runner.take().unwrap().stop();
    }
}

struct Client(Framed<TcpStream, IartCodec>);

impl Client {
    async fn send(&mut self, m: Message) {
        self.0.send(m).await.unwrap();
    }

    async fn hello(&mut self, stream_hz: u16) {
        self.send(Message::BridgeHello(BridgeHello {
            version: 1,
            client: "test".into(),
            stream_hz,
            token: None,
        }))
        .await;
        match self.next().await {
            Some(Message::BridgeWelcome(w)) => {
                assert_eq!(w.version, 1);
                assert_eq!(w.device, "sim");
                assert!((w.max_force_n - 0.88).abs() < 1e-6);
                assert_eq!(w.servo_hz, 1000.0);
            }
            other => panic!("expected BRIDGE_WELCOME, got {other:?}"),
        }
    }

    /// The next message (`None` at EOF or error), within 2 s.
    async fn next(&mut self) -> Option<Message> {
        match tokio::time::timeout(Duration::from_secs(2), self.0.next()).await {
            Ok(Some(Ok(m))) => Some(m),
            Ok(_) => None,
            Err(_) => panic!("no message within 2 s"),
        }
    }

    /// The next message that is not a DEVICE_STATE.
    async fn next_non_state(&mut self) -> Option<Message> {
        loop {
            match self.next().await {
                Some(Message::DeviceState(_)) => continue,
                other => return other,
            }
        }
    }

    async fn state(&mut self) -> DeviceState {
        loop {
            match self.next().await {
                Some(Message::DeviceState(s)) => return s,
                Some(_) => continue,
                None => panic!("connection closed while waiting for DEVICE_STATE"),
            }
        }
    }

    /// Read DEVICE_STATEs for `d`, sending a HEARTBEAT every 50 ms if `beat`.
    async fn states_for(&mut self, d: Duration, beat: bool) -> Vec<DeviceState> {
        let end = Instant::now() + d;
        let mut next_beat = Instant::now();
        let mut out = Vec::new();
        while Instant::now() < end {
            if beat && Instant::now() >= next_beat {
                self.send(Message::Heartbeat).await;
                next_beat += Duration::from_millis(50);
            }
            out.push(self.state().await);
        }
        out
    }

    async fn expect_error(&mut self, code: u16, fatal: bool) -> ErrorMsg {
        match self.next_non_state().await {
            Some(Message::Error(e)) => {
                assert_eq!(e.code, code, "{e:?}");
                assert_eq!(e.fatal != 0, fatal, "{e:?}");
                e
            }
            other => panic!("expected ERROR {code}, got {other:?}"),
        }
    }

    async fn expect_closed(&mut self) {
        assert!(
            self.next_non_state().await.is_none(),
            "connection should be closed"
        );
    }
}

fn norm(f: [f32; 3]) -> f32 {
    (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()
}

fn mean_e(states: &[DeviceState]) -> f32 {
    states.iter().map(|s| s.features[3]).sum::<f32>() / states.len() as f32
}

/// The sim's own curve shifted by 15 mm in z: the patient tracks the original, 13-15 mm away.
fn shifted(curve: &iart_core::Curve) -> Trajectory {
    Trajectory {
        points: curve
            .points()
            .iter()
            .step_by(4)
            .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32 + 15.0])
            .collect(),
        radius: 0.0,
    }
}

fn assist(on: bool) -> Message {
    Message::Assist(Assist {
        on: on as u8,
        phase: 1,
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hello_welcome_then_device_state_stream_with_nan_features_before_a_trajectory() {
    let bridge = Bridge::start(true).await;
    let mut c = bridge.client().await;
    c.hello(100).await;
    let states = c.states_for(Duration::from_millis(500), true).await;
    // ~50 at 100 Hz; loose bounds, this is about the rate setting, not timing precision.
    assert!(
        (20..=80).contains(&states.len()),
        "{} states in 500 ms at 100 Hz",
        states.len()
    );
    for w in states.windows(2) {
        assert!(w[1].t > w[0].t, "t must increase");
    }
    let s = states.last().unwrap();
    assert!(s.pos.iter().all(|p| p.is_finite()));
    assert!(s.features.iter().all(|f| f.is_nan()), "{:?}", s.features);
    assert_eq!(s.assist_active, 0);
    assert_eq!(s.force, [0.0; 3]);
    bridge.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_client_is_refused_busy_until_the_first_leaves() {
    let bridge = Bridge::start(true).await;
    let mut first = bridge.client().await;
    first.hello(30).await;
    let mut second = bridge.client().await;
    let e = second.expect_error(7, true).await;
    assert!(e.message.contains("busy"), "{e:?}");
    second.expect_closed().await;
    drop(first);
    // The slot frees when the first handler ends.
    let deadline = Instant::now() + Duration::from_secs(2);
    loop {
        let mut third = bridge.client().await;
        third
            .send(Message::BridgeHello(BridgeHello {
                version: 1,
                client: "third".into(),
                stream_hz: 30,
                token: None,
            }))
            .await;
        match third.next_non_state().await {
            Some(Message::BridgeWelcome(_)) => break,
            Some(Message::Error(e)) if e.code == 7 && Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(20)).await
            }
            other => panic!("expected BRIDGE_WELCOME after the first client left, got {other:?}"),
        }
    }
    bridge.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_before_hello_repeated_hello_and_bad_versions_get_error_2() {
    let bridge = Bridge::start(true).await;
    let mut c = bridge.client().await;
    c.send(Message::Heartbeat).await;
    let e = c.expect_error(2, true).await;
    assert!(e.message.contains("before BRIDGE_HELLO"), "{e:?}");
    c.expect_closed().await;

    let mut c = bridge.client().await;
    c.send(assist(true)).await;
    c.expect_error(2, true).await;
    c.expect_closed().await;

    let mut c = bridge.client().await;
    c.hello(30).await;
    c.send(Message::BridgeHello(BridgeHello {
        version: 1,
        client: "again".into(),
        stream_hz: 30,
        token: None,
    }))
    .await;
    let e = c.expect_error(2, true).await;
    assert!(e.message.contains("repeated"), "{e:?}");
    c.expect_closed().await;

    let mut c = bridge.client().await;
    c.send(Message::BridgeHello(BridgeHello {
        version: 2,
        client: "future".into(),
        stream_hz: 30,
        token: None,
    }))
    .await;
    let e = c.expect_error(2, true).await;
    assert!(e.message.contains("version 2"), "{e:?}");
    c.expect_closed().await;
    bridge.shutdown().await;
}

/// Raw bytes in, the ERROR frame's code and fatal flag out (then EOF).
async fn raw_exchange(addr: SocketAddr, bytes: &[u8]) -> (u16, u8) {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(bytes).await.unwrap();
    let mut buf = Vec::new();
    tokio::time::timeout(Duration::from_secs(2), s.read_to_end(&mut buf))
        .await
        .expect("bridge closes after a fatal error")
        .unwrap();
    // u32 len, u8 type 0xEE, u16 code, u8 fatal, ...
    assert!(buf.len() >= 8, "no ERROR frame: {buf:?}");
    assert_eq!(buf[4], 0xEE, "{buf:?}");
    (u16::from_le_bytes([buf[5], buf[6]]), buf[7])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_frames_and_foreign_message_types_get_fatal_error_1() {
    let bridge = Bridge::start(true).await;
    // Zero length.
    assert_eq!(raw_exchange(bridge.addr, &[0, 0, 0, 0]).await, (1, 1));
    // Unknown type.
    assert_eq!(raw_exchange(bridge.addr, &[1, 0, 0, 0, 0x7F]).await, (1, 1));
    // HEARTBEAT with a trailing byte.
    assert_eq!(
        raw_exchange(bridge.addr, &[2, 0, 0, 0, 0x24, 0]).await,
        (1, 1)
    );
    // A PING (assist-server message) is not for the bridge.
    assert_eq!(
        raw_exchange(bridge.addr, &[5, 0, 0, 0, 0x04, 1, 2, 3, 4]).await,
        (1, 1)
    );
    bridge.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn invalid_trajectory_and_assist_values_get_non_fatal_error_5_and_the_session_goes_on() {
    let bridge = Bridge::start(true).await;
    let mut c = bridge.client().await;
    c.hello(50).await;
    c.send(Message::Trajectory(Trajectory {
        points: vec![[0.0, 0.0, 0.0], [f32::NAN, 1.0, 0.0]],
        radius: 0.0,
    }))
    .await;
    let e = c.expect_error(5, false).await;
    assert!(e.message.contains("non-finite"), "{e:?}");
    c.send(Message::Trajectory(Trajectory {
        points: vec![[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]],
        radius: -1.0,
    }))
    .await;
    let e = c.expect_error(5, false).await;
    assert!(e.message.contains("radius"), "{e:?}");
    c.send(Message::Assist(Assist { on: 2, phase: 1 })).await;
    let e = c.expect_error(5, false).await;
    assert!(e.message.contains("on = 2"), "{e:?}");
    // Still connected, still streaming, still no reference.
    let s = c.states_for(Duration::from_millis(100), true).await;
    assert!(s.last().unwrap().features[3].is_nan());
    bridge.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trajectory_and_assist_on_pull_the_simulated_hand_to_the_curve() {
    let bridge = Bridge::start(false).await;
    let mut c = bridge.client().await;
    c.hello(100).await;
    c.send(Message::Trajectory(shifted(&bridge.sim_curve)))
        .await;
    let off = c.states_for(Duration::from_millis(800), true).await;
    let off = &off[off.len() / 2..];
    let e_off = mean_e(off);
    assert!(
        e_off > 10.0,
        "the patient should be ~13-15 mm off the shifted curve, e = {e_off}"
    );
    assert!(off
        .iter()
        .all(|s| s.force == [0.0; 3] && s.assist_active == 0));

    c.send(assist(true)).await;
    let on = c.states_for(Duration::from_millis(1500), true).await;
    let on = &on[on.len() / 2..];
    let e_on = mean_e(on);
    assert!(on.iter().all(|s| s.assist_active == 1));
    assert!(on.iter().all(|s| norm(s.force) <= 0.88 + 1e-4));
    assert!(
        norm(on.last().unwrap().force) > 0.1,
        "{:?}",
        on.last().unwrap().force
    );
    eprintln!("mean error: assist off {e_off:.2} mm, assist on {e_on:.2} mm");
    assert!(
        e_on < 0.75 * e_off,
        "assistance should shrink the error: {e_off:.1} mm off, {e_on:.1} mm on"
    );
    // The force points from the cursor towards the curve: along the error vector.
    let s = on.last().unwrap();
    let dot: f32 = (0..3).map(|i| s.force[i] * s.features[i]).sum();
    assert!(
        dot > 0.0,
        "force {:?} against error {:?}",
        s.force,
        &s.features[..3]
    );
    bridge.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watchdog_ramps_to_zero_after_silence_and_stays_off_until_a_new_assist() {
    let bridge = Bridge::start(false).await;
    let mut c = bridge.client().await;
    c.hello(200).await;
    c.send(Message::Trajectory(shifted(&bridge.sim_curve)))
        .await;
    c.send(assist(true)).await;
    let s = c.states_for(Duration::from_millis(600), true).await;
    assert!(
        norm(s.last().unwrap().force) > 0.2,
        "{:?}",
        s.last().unwrap().force
    );

    // Silence from now on.
    c.send(Message::Heartbeat).await;
    let last_frame = Instant::now();
    let mut active_dropped = None;
    let zero_at = loop {
        let s = c.state().await;
        if s.assist_active == 0 && active_dropped.is_none() {
            active_dropped = Some(last_frame.elapsed());
        }
        if s.force == [0.0; 3] {
            break last_frame.elapsed();
        }
        assert!(
            last_frame.elapsed() < Duration::from_secs(2),
            "force never reached zero"
        );
    };
    let watchdog = Duration::from_millis(250);
    // Worst case: watchdog + ramp (100 ms) + clamp / rate limit (44 ms), plus slack for scheduling
    // and the 5 ms stream period.
    let bound = watchdog + Duration::from_millis(100 + 44 + 250);
    assert!(
        zero_at >= watchdog,
        "force reached zero {zero_at:?} after the last frame, before the {watchdog:?} watchdog"
    );
    assert!(
        zero_at <= bound,
        "force reached zero after {zero_at:?}, bound {bound:?}"
    );
    let dropped = active_dropped.unwrap();
    eprintln!(
        "last frame -> assist_active 0: {dropped:?}, -> zero force: {zero_at:?} (bound {bound:?})"
    );
    assert!(
        dropped >= watchdog && dropped <= watchdog + Duration::from_millis(250),
        "{dropped:?}"
    );

    // Heartbeats again: the latch holds, assistance stays off.
    let s = c.states_for(Duration::from_millis(300), true).await;
    assert!(s
        .iter()
        .all(|s| s.force == [0.0; 3] && s.assist_active == 0));

    // A new ASSIST releases it.
    c.send(assist(true)).await;
    let s = c.states_for(Duration::from_millis(400), true).await;
    assert_eq!(s.last().unwrap().assist_active, 1);
    assert!(norm(s.last().unwrap().force) > 0.1);
    bridge.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_connection_ramps_to_zero_and_the_next_client_starts_with_assistance_off() {
    let bridge = Bridge::start(false).await;
    let mut c = bridge.client().await;
    c.hello(100).await;
    c.send(Message::Trajectory(shifted(&bridge.sim_curve)))
        .await;
    c.send(assist(true)).await;
    let s = c.states_for(Duration::from_millis(500), true).await;
    assert!(norm(s.last().unwrap().force) > 0.2);
    drop(c);
    let dropped = Instant::now();

    let mut next = bridge.next_client().await;
    let zero_at = loop {
        let s = next.state().await;
        assert_eq!(
            s.assist_active, 0,
            "a new client must not inherit assistance"
        );
        if s.force == [0.0; 3] {
            break dropped.elapsed();
        }
        assert!(dropped.elapsed() < Duration::from_secs(2));
    };
    // Ramp (100 ms) + rate limit (44 ms) + slack; no watchdog wait on a drop.
    assert!(
        zero_at <= Duration::from_millis(100 + 44 + 250),
        "{zero_at:?}"
    );
    // The reference survives the connection: features are still computed.
    let s = next.states_for(Duration::from_millis(200), true).await;
    assert!(s.last().unwrap().features[3].is_finite());
    assert!(s.iter().all(|s| s.assist_active == 0));
    bridge.shutdown().await;
}

/// The next client's handshake may come before the servo has run a tick since the last client left;
/// its first DEVICE_STATE must still show assistance off. A 20 ms servo tick makes that window wide.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_next_clients_first_state_shows_assistance_off_even_with_a_slow_servo() {
    let bridge = Bridge::start_with_period(false, Duration::from_millis(20)).await;
    for round in 0..3 {
        let mut c = bridge.next_client().await;
        c.send(Message::Trajectory(shifted(&bridge.sim_curve)))
            .await;
        c.send(assist(true)).await;
        let on = loop {
            let s = c.state().await;
            if s.assist_active == 1 {
                break s;
            }
        };
        assert_eq!(on.assist_active, 1, "round {round}");
        drop(c);
        let mut next = bridge.next_client().await;
        let first = next.state().await;
        assert_eq!(
            first.assist_active, 0,
            "round {round}: the first state after the handshake shows the last client's assistance"
        );
        drop(next);
    }
    bridge.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_keeps_sending_but_never_reads_loses_the_slot() {
    let idle = Duration::from_millis(500);
    let bridge = Bridge::start_with(true, RunnerConfig::default().period, Some(idle)).await;
    let sock = tokio::net::TcpSocket::new_v4().unwrap();
    sock.set_recv_buffer_size(1024).unwrap();
    let mut c = Framed::new(sock.connect(bridge.addr).await.unwrap(), IartCodec::new());
    c.send(Message::BridgeHello(BridgeHello {
        version: 1,
        client: "stuck".into(),
        stream_hz: server::MAX_STREAM_HZ,
        token: None,
    }))
    .await
    .unwrap();
    // Invalid ASSISTs as fast as the socket takes them keep it from being idle, and each is answered
    // with a non-fatal ERROR 5 that, with the 1 kHz DEVICE_STATEs, piles up unread.
    let bad = Message::Assist(Assist { on: 7, phase: 1 });
    let t0 = Instant::now();
    let closed = loop {
        let left = Duration::from_secs(20).saturating_sub(t0.elapsed());
        if left.is_zero() {
            break false;
        }
        match tokio::time::timeout(left, c.send(bad.clone())).await {
            Ok(Ok(())) => {}
            Ok(Err(_)) => break true,
            Err(_) => break false,
        }
    };
    assert!(closed, "the stuck client still held the bridge after 20 s");
    // The slot is free: the next client gets its BRIDGE_WELCOME.
    let _next = bridge.next_client().await;
    bridge.shutdown().await;
}

/// BRIDGE_HELLO with `token`; the reply.
async fn hello_with_token(c: &mut Client, token: Option<&str>) -> Option<Message> {
    c.send(Message::BridgeHello(BridgeHello {
        version: 1,
        client: "tablet".into(),
        stream_hz: 30,
        token: token.map(str::to_string),
    }))
    .await;
    c.next().await
}

#[tokio::test]
async fn a_bridge_with_a_token_admits_only_the_right_one_and_slows_down_the_wrong_ones() {
    let b = Bridge::start_configured(false, RunnerConfig::default().period, |c| {
        c.token = Some("s3cret".into())
    })
    .await;
    for token in [None, Some("guess"), Some("")] {
        let mut c = b.client().await;
        match hello_with_token(&mut c, token).await {
            Some(Message::Error(e)) => {
                assert_eq!((e.code, e.fatal), (4, 1), "{e:?}");
                assert!(e.message.contains("token"), "{e:?}");
            }
            other => panic!("token {token:?}: expected ERROR 4, got {other:?}"),
        }
        assert!(c.next().await.is_none(), "closed after ERROR 4");
    }
    // Three wrong ones in a row: the next BRIDGE_HELLO waits 400 ms (100 ms doubling) before it is
    // checked, even with the right token.
    let mut c = b.client().await;
    let started = Instant::now();
    match hello_with_token(&mut c, Some("s3cret")).await {
        Some(Message::BridgeWelcome(_)) => {}
        other => panic!("expected BRIDGE_WELCOME, got {other:?}"),
    }
    let waited = started.elapsed();
    assert!(waited >= Duration::from_millis(350), "{waited:?}");
    drop(c);
    // The right token cleared the record: the next client is not slowed.
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut c = b.next_client_with_token("s3cret").await;
    c.send(Message::Heartbeat).await;
    b.shutdown().await;
}

#[tokio::test]
async fn a_bridge_without_a_token_ignores_one_sent_anyway() {
    let b = Bridge::start(false).await;
    let mut c = b.client().await;
    assert!(matches!(
        hello_with_token(&mut c, Some("whatever")).await,
        Some(Message::BridgeWelcome(_))
    ));
    drop(c);
    b.shutdown().await;
}
