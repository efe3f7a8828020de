//! The whole OpenHaptics path against the fake libHD (`bridge/fakehd`, a cdylib with the HD C ABI):
//! load at run time, hdInitDevice, the scheduler calling our callback at 1 kHz, the ER force commanded,
//! a non-fatal force error counted while the loop goes on, a fatal communication error ending in zero
//! force, force output disabled and the callback unscheduled, and the server reporting the fault.
//!
//! The fake is built by the test itself (`cargo build -p fakehd` into `target/fakehd-tests`, a
//! target directory of its own so the nested build never waits on the outer one's lock); set
//! `IART_FAKEHD=/path/to/libHD.so` to use a prebuilt one instead.

use std::path::PathBuf;
use std::process::Command;
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use iart_bridge::device::openhaptics::{LibrarySearch, OpenHaptics};
use iart_bridge::device::{DeviceError, ErrorKind};
use iart_bridge::runner::{DeviceSpec, Runner, RunnerConfig};
use iart_bridge::server::{self, ServerConfig};
use iart_bridge::Reference;
use iart_core::control::Phase;
use iart_core::V3;
use libloading::Library;

/// The fake keeps global state: one test at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn fake_path() -> &'static PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        if let Some(p) = std::env::var_os("IART_FAKEHD") {
            return PathBuf::from(p);
        }
        // target/<profile>/deps/<this test> → target/
        let exe = std::env::current_exe().expect("test executable path");
        let target = exe
            .ancestors()
            .nth(3)
            .expect("test executable lives in target/<profile>/deps")
            .to_path_buf();
        let dir = target.join("fakehd-tests");
        let status = Command::new(env!("CARGO"))
            .args(["build", "--quiet", "-p", "fakehd", "--target-dir"])
            .arg(&dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .status()
            .expect("run cargo build -p fakehd");
        assert!(status.success(), "cargo build -p fakehd failed");
        let lib = dir
            .join("debug")
            .join(if cfg!(windows) { "HD.dll" } else { "libHD.so" });
        assert!(lib.exists(), "{} was not built", lib.display());
        lib
    })
}

/// The fake's test hooks.
struct Hooks {
    lib: Library,
}

impl Hooks {
    fn load() -> Hooks {
        // SAFETY: the fake's initialisers are trivial.
        Hooks {
            lib: unsafe { Library::new(fake_path()) }.expect("load the fake libHD"),
        }
    }
    fn call0<R>(&self, name: &str) -> R {
        // SAFETY: each hook is declared `extern "system" fn() -> R` in fakehd.
        unsafe {
            (self
                .lib
                .get::<unsafe extern "system" fn() -> R>(name.as_bytes())
                .unwrap())()
        }
    }
    fn reset(&self) {
        self.call0::<()>("fakehd_reset")
    }
    fn inject(&self, code: u32) {
        // SAFETY: `fakehd_inject_error(c_uint)`.
        unsafe {
            (self
                .lib
                .get::<unsafe extern "system" fn(u32)>(b"fakehd_inject_error")
                .unwrap())(code)
        }
    }
    fn vec3(&self, name: &str) -> V3 {
        let mut v = [f64::NAN; 3];
        // SAFETY: the hook writes 3 doubles.
        unsafe {
            (self
                .lib
                .get::<unsafe extern "system" fn(*mut f64)>(name.as_bytes())
                .unwrap())(v.as_mut_ptr())
        };
        V3::from(v)
    }
    fn set_position(&self, p: [f64; 3]) {
        // SAFETY: the hook reads 3 doubles.
        unsafe {
            (self
                .lib
                .get::<unsafe extern "system" fn(*const f64)>(b"fakehd_set_position")
                .unwrap())(p.as_ptr())
        }
    }
    fn callbacks(&self) -> u64 {
        self.call0("fakehd_callback_count")
    }
}

fn wait_for(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let end = Instant::now() + timeout;
    while !ok() {
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn spec() -> DeviceSpec {
    DeviceSpec::OpenHaptics {
        name: None,
        library: LibrarySearch::paths([fake_path()]),
    }
}

#[test]
fn force_loop_survives_a_force_error_and_stops_with_zero_force_on_a_comm_error() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let hooks = Hooks::load();
    hooks.reset();
    // The resting hand holds the stylus 20 mm above a line along x.
    hooks.set_position([0.0, 20.0, 0.0]);

    let runner = Runner::start(spec(), RunnerConfig::default()).expect("open the fake Touch");
    assert_eq!(runner.info().name, "openhaptics:FakeHD Touch");
    assert_eq!(runner.info().peak_force_n, 3.3);
    assert_eq!(hooks.call0::<i32>("fakehd_force_output_enabled"), 1);
    let link = runner.link();
    link.set_connected(true);
    link.set_reference(
        Reference::new(&[V3::new(-60.0, 0.0, 0.0), V3::new(60.0, 0.0, 0.0)], 0.0).unwrap(),
    );
    link.assist(true, Phase::Tracking);
    let start = hooks.callbacks();
    let beat = |d: Duration| {
        let end = Instant::now() + d;
        while Instant::now() < end {
            link.frame_received();
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    beat(Duration::from_millis(400));
    let calls = hooks.callbacks() - start;
    assert!(calls > 200, "only {calls} callbacks in 400 ms");
    // Pulled towards y = 0, at most the 0.88 N clamp.
    let f = hooks.vec3("fakehd_applied_force");
    assert!(f[1] < -0.2, "force {f:?} should pull towards the line");
    assert!(f.norm() <= 0.88 + 1e-9, "force {f:?} above the clamp");
    let s = link.state();
    assert!(s.assist_active);
    assert!(
        s.features[3] < 19.0,
        "error did not shrink: {:?}",
        s.features
    );
    assert!(
        (s.features[3] as f32 - s.pos[1] as f32).abs() < 0.5,
        "e should be the height above the line"
    );

    // A force error: counted, the loop goes on, and assistance ramps off and stays off while ASSIST
    // stays on.
    hooks.inject(0x0200); // HD_WARM_MOTORS
    wait_for(
        "the warm-motors error to be seen",
        Duration::from_secs(1),
        || link.nonfatal_errors().0 >= 1,
    );
    assert_eq!(link.nonfatal_errors(), (1, 0x0200));
    let before = hooks.callbacks();
    beat(Duration::from_millis(300));
    assert!(
        hooks.callbacks() > before + 100,
        "the loop stopped after a non-fatal error"
    );
    assert!(runner.is_running());
    assert!(link.fault().is_none());
    let s = link.state();
    assert!(s.force_latched && !s.assist_active, "{s:?}");
    assert_eq!(
        hooks.vec3("fakehd_applied_force"),
        V3::zeros(),
        "force not ramped off"
    );
    // ASSIST off, then on: assistance comes back.
    link.assist(false, Phase::Tracking);
    beat(Duration::from_millis(50));
    assert!(!link.state().force_latched);
    link.assist(true, Phase::Tracking);
    beat(Duration::from_millis(400));
    assert!(link.state().assist_active);
    assert!(hooks.vec3("fakehd_applied_force").norm() > 0.2);

    // A communication error: fatal.
    hooks.inject(0x0302); // HD_COMM_ERROR
    wait_for("the fault", Duration::from_secs(1), || {
        link.fault().is_some()
    });
    let fault = link.fault().unwrap();
    assert_eq!(fault.kind(), ErrorKind::Fatal);
    assert!(
        matches!(
            fault,
            DeviceError::Hd {
                code: 0x0302,
                name: "HD_COMM_ERROR",
                ..
            }
        ),
        "{fault:?}"
    );
    wait_for("the callback to finish", Duration::from_secs(1), || {
        !runner.is_running()
    });
    assert_eq!(hooks.vec3("fakehd_applied_force"), V3::zeros());
    assert_eq!(hooks.call0::<i32>("fakehd_force_output_enabled"), 0);
    assert_eq!(hooks.call0::<u32>("fakehd_scheduled_count"), 0);
    let after = hooks.callbacks();
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(
        hooks.callbacks(),
        after,
        "callback still running after a fatal error"
    );

    let report = runner.stop();
    assert!(report.fault.is_some());
    assert!(report.timing.ticks > 300);
    assert_eq!(hooks.call0::<i32>("fakehd_device_enabled"), 0);
    assert_eq!(hooks.call0::<i32>("fakehd_scheduler_running"), 0);
}

#[test]
fn server_returns_the_device_fault_and_closes_the_client() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let hooks = Hooks::load();
    hooks.reset();
    let runner = Runner::start(spec(), RunnerConfig::default()).unwrap();
    let link = runner.link();
    let cfg = ServerConfig::for_runner(&runner);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let result = rt.block_on(async {
        use futures::{SinkExt, StreamExt};
        use iart_protocol::{BridgeHello, IartCodec, Message};
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let server = tokio::spawn(server::run(listener, link, cfg, std::future::pending()));
        let sock = tokio::net::TcpStream::connect(addr).await.unwrap();
        let mut c = tokio_util::codec::Framed::new(sock, IartCodec::new());
        c.send(Message::BridgeHello(BridgeHello {
            version: 1,
            client: "fault-test".into(),
            stream_hz: 100,
            token: None,
        }))
        .await
        .unwrap();
        match c.next().await {
            Some(Ok(Message::BridgeWelcome(w))) => assert_eq!(w.device, "openhaptics:FakeHD Touch"),
            other => panic!("expected BRIDGE_WELCOME, got {other:?}"),
        }
        hooks.inject(0x0304); // HD_TIMER_ERROR
                              // The client gets a fatal ERROR 10 naming the fault, then sees the stream end.
        let mut fatal = None;
        let closed = tokio::time::timeout(Duration::from_secs(2), async {
            loop {
                match c.next().await {
                    None | Some(Err(_)) => break,
                    Some(Ok(Message::Error(e))) => fatal = Some(e),
                    Some(Ok(_)) => {}
                }
            }
        })
        .await;
        assert!(closed.is_ok(), "client not closed after the device fault");
        let e = fatal.expect("no ERROR before the close");
        assert_eq!(e.error_code(), Ok(iart_protocol::ErrorCode::DeviceFault));
        assert_eq!(e.fatal, 1);
        assert!(e.message.contains("HD_TIMER_ERROR"), "{}", e.message);
        tokio::time::timeout(Duration::from_secs(2), server)
            .await
            .expect("server did not stop")
            .unwrap()
    });
    match result {
        Err(server::ServerError::DeviceFault(DeviceError::Hd { code, .. })) => {
            assert_eq!(code, 0x0304)
        }
        other => panic!("expected a device fault, got {other:?}"),
    }
    assert_eq!(hooks.vec3("fakehd_applied_force"), V3::zeros());
    drop(runner);
}

#[test]
fn a_force_error_reaches_the_client_as_one_non_fatal_error_and_holds_assistance_off() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let hooks = Hooks::load();
    hooks.reset();
    hooks.set_position([0.0, 20.0, 0.0]);
    let runner = Runner::start(spec(), RunnerConfig::default()).unwrap();
    let link = runner.link();
    let cfg = ServerConfig::for_runner(&runner);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        use futures::{SinkExt, StreamExt};
        use iart_protocol::{Assist, BridgeHello, ErrorCode, IartCodec, Message, Trajectory};
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(server::run(listener, link.clone(), cfg, async {
            let _ = stop_rx.await;
        }));
        let sock = tokio::net::TcpStream::connect(addr).await.unwrap();
        let mut c = tokio_util::codec::Framed::new(sock, IartCodec::new());
        c.send(Message::BridgeHello(BridgeHello {
            version: 1,
            client: "force-error-test".into(),
            stream_hz: 100,
            token: None,
        }))
        .await
        .unwrap();
        c.send(Message::Trajectory(Trajectory {
            points: vec![[-60.0, 0.0, 0.0], [60.0, 0.0, 0.0]],
            radius: 0.0,
        }))
        .await
        .unwrap();
        let assist = |on: u8| Message::Assist(Assist { on, phase: 1 });
        // Reads for `d`, sending ASSIST `on` every 20 ms (as a client forwards decisions); returns the
        // ERRORs and the last DEVICE_STATE's assist_active.
        async fn run_for(
            c: &mut tokio_util::codec::Framed<tokio::net::TcpStream, IartCodec>,
            d: Duration,
            msg: &Message,
        ) -> (Vec<iart_protocol::ErrorMsg>, Option<u8>) {
            let end = tokio::time::Instant::now() + d;
            let mut errors = Vec::new();
            let mut active = None;
            let mut beat = tokio::time::interval(Duration::from_millis(20));
            loop {
                tokio::select! {
                    _ = tokio::time::sleep_until(end) => break,
                    _ = beat.tick() => c.send(msg.clone()).await.unwrap(),
                    m = c.next() => match m {
                        Some(Ok(Message::Error(e))) => errors.push(e),
                        Some(Ok(Message::DeviceState(s))) => active = Some(s.assist_active),
                        Some(Ok(_)) => {}
                        other => panic!("stream ended: {other:?}"),
                    },
                }
            }
            (errors, active)
        }
        let (errors, active) = run_for(&mut c, Duration::from_millis(500), &assist(1)).await;
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(active, Some(1), "assistance on before the error");

        hooks.inject(0x0201); // HD_EXCEEDED_MAX_FORCE
        let (errors, active) = run_for(&mut c, Duration::from_millis(500), &assist(1)).await;
        assert_eq!(errors.len(), 1, "one ERROR 11: {errors:?}");
        assert_eq!(errors[0].error_code(), Ok(ErrorCode::DeviceForceError));
        assert_eq!(errors[0].fatal, 0);
        assert!(
            errors[0].message.contains("HD_EXCEEDED_MAX_FORCE"),
            "{}",
            errors[0].message
        );
        assert_eq!(active, Some(0), "assistance held off while ASSIST stays on");
        assert_eq!(hooks.vec3("fakehd_applied_force"), V3::zeros());

        // Off, then on again: assistance is back, on the same connection.
        let _ = run_for(&mut c, Duration::from_millis(100), &assist(0)).await;
        let (errors, active) = run_for(&mut c, Duration::from_millis(500), &assist(1)).await;
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(active, Some(1), "assistance back after off, on");
        assert!(hooks.vec3("fakehd_applied_force").norm() > 0.2);
        let _ = stop_tx.send(());
        tokio::time::timeout(Duration::from_secs(2), server)
            .await
            .expect("server did not stop")
            .unwrap()
            .unwrap();
    });
    drop(runner);
}

#[test]
fn named_devices_and_bad_names() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let hooks = Hooks::load();
    hooks.reset();
    let lib = LibrarySearch::paths([fake_path()]);
    let dev =
        OpenHaptics::open(Some("Default Device"), &lib).expect("the fake accepts its default name");
    assert!(dev.is_fake());
    assert!(dev.library().ends_with("libHD.so"));
    drop(dev);
    assert_eq!(
        hooks.call0::<i32>("fakehd_device_enabled"),
        0,
        "drop disables the device"
    );
    let err = OpenHaptics::open(Some("Left Arm"), &lib).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("hdInitDevice(Left Arm)") && msg.contains("HD_DEVICE_FAULT"),
        "{msg}"
    );
    assert_eq!(err.kind(), ErrorKind::Fatal);
}

#[test]
fn missing_library_is_a_clear_error() {
    let e = match Runner::start(
        DeviceSpec::OpenHaptics {
            name: None,
            library: LibrarySearch::paths(["/nonexistent/iart/libHD.so"]),
        },
        RunnerConfig::default(),
    ) {
        Err(e) => e,
        Ok(_) => panic!("a missing library must not start"),
    };
    let msg = e.to_string();
    assert!(msg.contains("/nonexistent/iart/libHD.so"), "{msg}");
    assert!(
        msg.contains("cannot load the OpenHaptics HD library"),
        "{msg}"
    );
}

/// A frame handler that commands a force, then panics at frame `at`; it records the errors it is told of.
struct PanicsAt {
    frames: u64,
    at: u64,
    errors: std::sync::Arc<Mutex<Vec<String>>>,
}

impl iart_bridge::device::openhaptics::FrameHandler for PanicsAt {
    fn frame(
        &mut self,
        dev: &mut iart_bridge::device::openhaptics::HdFrame<'_>,
    ) -> iart_bridge::device::Flow {
        use iart_bridge::device::HapticDevice;
        self.frames += 1;
        if self.frames == self.at {
            panic!("injected panic in the HD callback");
        }
        let _ = dev.command(V3::new(0.3, 0.0, 0.0));
        iart_bridge::device::Flow::Continue
    }
    fn error(&mut self, err: DeviceError) -> iart_bridge::device::Flow {
        self.errors.lock().unwrap().push(err.to_string());
        iart_bridge::device::Flow::Stop
    }
}

#[test]
fn a_panic_in_the_hd_callback_zeroes_the_force_and_is_reported_as_a_fault() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let hooks = Hooks::load();
    hooks.reset();
    let errors = std::sync::Arc::new(Mutex::new(Vec::new()));
    let dev = OpenHaptics::open(None, &LibrarySearch::paths([fake_path()])).unwrap();
    let running = dev
        .start(PanicsAt {
            frames: 0,
            at: 200,
            errors: errors.clone(),
        })
        .unwrap();
    wait_for("the callback to stop", Duration::from_secs(10), || {
        running.is_done()
    });
    assert_eq!(hooks.vec3("fakehd_applied_force"), V3::zeros());
    let errors = errors.lock().unwrap().clone();
    assert!(
        errors
            .iter()
            .any(|e| e.contains("the servo panicked") && e.contains("injected panic")),
        "{errors:?}"
    );
    drop(running);
}
