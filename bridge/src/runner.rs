//! The servo runner: the only code that touches the device and the clock. It owns the 1 kHz loop —
//! its own thread pacing itself with a sleep-then-spin wait for the simulated device, the HD scheduler's
//! callback for OpenHaptics — and, every tick, takes a new reference from the network side if one is
//! waiting, reads the device, decides whether the client is stale (watchdog), runs [`Servo::step`],
//! commands the force and publishes the [`ServoState`]. Commands and states cross to the network thread
//! through the lock-free [`crate::handoff`] primitives; the network side holds a [`Link`], through which it
//! also checks that the servo still ticks ([`Link::check_servo`]); a panic in the loop zeroes the force and
//! faults the runner.

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iart_core::control::Phase;
use iart_core::V3;

use crate::control::{Command, ConfigError, Measurement, Reference, Servo, ServoConfig, SERVO_HZ};
use crate::device::openhaptics::{FrameHandler, HdFrame, LibrarySearch, OpenHaptics, RunningHd};
use crate::device::sim::{SimConfig, SimDevice};
use crate::device::{DeviceError, DeviceInfo, DeviceSample, ErrorKind, Flow, HapticDevice};
use crate::handoff::{seqlock, Mailbox, Reader, Words, Writer};
use crate::timing::{TimingStats, TimingSummary};

/// Default watchdog: no client frame for this long ramps the force to zero.
pub const DEFAULT_WATCHDOG: Duration = Duration::from_millis(250);
/// Default spin margin of the sim pacer: sleep until this long before the deadline, then spin.
pub const DEFAULT_SPIN: Duration = Duration::from_micros(200);

/// Which device to run.
#[derive(Debug, Clone)]
pub enum DeviceSpec {
    /// The simulated Touch.
    Sim(SimConfig),
    /// A Touch through OpenHaptics: configuration name (`None` = `HD_DEFAULT_DEVICE`) and where to
    /// find libHD.
    OpenHaptics {
        name: Option<String>,
        library: LibrarySearch,
    },
}

/// Runner parameters.
#[derive(Debug, Clone)]
pub struct RunnerConfig {
    /// Servo gains and limits; `device_limit_n` is replaced by the device's peak force.
    pub servo: ServoConfig,
    /// No client frame for this long → stale → force ramps to zero, latched off until a new ASSIST.
    pub watchdog: Duration,
    /// Servo period (sim pacer; OpenHaptics runs at the scheduler's rate, 1 kHz by default).
    pub period: Duration,
    /// Sim pacer: sleep until `spin` before each deadline, then busy-wait.
    pub spin: Duration,
    /// Try to give the sim servo thread real-time priority (`SCHED_FIFO`), else a higher nice level.
    pub realtime: bool,
}

impl Default for RunnerConfig {
    fn default() -> Self {
        RunnerConfig {
            servo: ServoConfig::default(),
            watchdog: DEFAULT_WATCHDOG,
            period: Duration::from_secs_f64(1.0 / SERVO_HZ),
            spin: DEFAULT_SPIN,
            realtime: true,
        }
    }
}

/// `SCHED_FIFO` priority asked for the servo thread (below the kernel's IRQ threads at 50).
pub const REALTIME_PRIORITY: i32 = 40;

/// The scheduling the servo thread got.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Priority {
    /// `SCHED_FIFO` at this priority.
    RealTime(i32),
    /// Normal scheduling at this nice level.
    Nice(i32),
    /// Unchanged.
    Normal,
}

impl Priority {
    fn code(self) -> u32 {
        match self {
            Priority::Normal => 0,
            Priority::Nice(n) => 0x100 | (n as u8 as u32),
            Priority::RealTime(p) => 0x200 | (p as u8 as u32),
        }
    }
    fn from_code(c: u32) -> Priority {
        match c >> 8 {
            2 => Priority::RealTime((c & 0xff) as u8 as i32),
            1 => Priority::Nice((c & 0xff) as u8 as i8 as i32),
            _ => Priority::Normal,
        }
    }
}

/// Raise the calling thread's priority: `SCHED_FIFO` if permitted, else nice −10, else nothing.
pub fn raise_priority() -> Priority {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: plain libc calls on the calling thread with initialised arguments.
        unsafe {
            let param = libc::sched_param {
                sched_priority: REALTIME_PRIORITY,
            };
            if libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) == 0 {
                return Priority::RealTime(REALTIME_PRIORITY);
            }
            let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
            if libc::setpriority(libc::PRIO_PROCESS, tid, -10) == 0 {
                return Priority::Nice(-10);
            }
        }
    }
    Priority::Normal
}

/// Why the runner could not start.
#[derive(Debug, thiserror::Error)]
pub enum RunnerError {
    /// The device failed to open or start.
    #[error("device: {0}")]
    Device(#[from] DeviceError),
    /// A servo parameter is out of range.
    #[error("servo configuration: {0}")]
    Config(#[from] ConfigError),
    /// The servo thread could not be spawned.
    #[error("cannot spawn the servo thread: {0}")]
    Spawn(std::io::Error),
}

/// The command as the network side last set it (crosses to the servo thread through a seqlock).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientCommand {
    /// Last ASSIST `on` (false when no client is connected).
    pub on: bool,
    /// Last ASSIST phase.
    pub phase: Phase,
    /// Number of ASSIST frames received so far (all connections).
    pub assist_seq: u32,
    /// A controlling client is connected.
    pub connected: bool,
    /// When its last frame arrived (ns since the runner's epoch).
    pub last_frame_ns: u64,
}

impl Default for ClientCommand {
    fn default() -> Self {
        ClientCommand {
            on: false,
            phase: Phase::Tracking,
            assist_seq: 0,
            connected: false,
            last_frame_ns: 0,
        }
    }
}

impl Words<2> for ClientCommand {
    fn to_words(&self) -> [u64; 2] {
        let flags =
            self.on as u64 | (self.phase.is_tracking() as u64) << 1 | (self.connected as u64) << 2;
        [flags | (self.assist_seq as u64) << 32, self.last_frame_ns]
    }
    fn from_words(w: [u64; 2]) -> Self {
        ClientCommand {
            on: w[0] & 1 != 0,
            phase: Phase::from_tracking(w[0] & 2 != 0),
            connected: w[0] & 4 != 0,
            assist_seq: (w[0] >> 32) as u32,
            last_frame_ns: w[1],
        }
    }
}

/// What the servo publishes every tick (crosses to the network thread through a seqlock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoState {
    /// Seconds since the runner started.
    pub t: f64,
    /// Stylus position (mm).
    pub pos: V3,
    /// Stylus velocity (mm/s).
    pub vel: V3,
    /// Commanded force (N).
    pub force: V3,
    /// Local state `[ex, ey, ez, e, rc, v, is_track]` (NaN before a TRAJECTORY).
    pub features: [f64; 7],
    /// Button mask.
    pub buttons: u8,
    /// Assistance effectively on.
    pub assist_active: bool,
    /// Held off by the watchdog latch.
    pub latched: bool,
    /// Held off by a device force error, until the client commands assistance off.
    pub force_latched: bool,
    /// Ticks so far.
    pub tick: u64,
}

impl Default for ServoState {
    fn default() -> Self {
        ServoState {
            t: 0.0,
            pos: V3::repeat(f64::NAN),
            vel: V3::repeat(f64::NAN),
            force: V3::zeros(),
            features: [f64::NAN; 7],
            buttons: 0,
            assist_active: false,
            latched: true,
            force_latched: false,
            tick: 0,
        }
    }
}

const STATE_WORDS: usize = 19;

impl Words<STATE_WORDS> for ServoState {
    fn to_words(&self) -> [u64; STATE_WORDS] {
        let mut w = [0u64; STATE_WORDS];
        w[0] = self.t.to_bits();
        for i in 0..3 {
            w[1 + i] = self.pos[i].to_bits();
            w[4 + i] = self.vel[i].to_bits();
            w[7 + i] = self.force[i].to_bits();
        }
        for i in 0..7 {
            w[10 + i] = self.features[i].to_bits();
        }
        w[17] = self.buttons as u64
            | (self.assist_active as u64) << 8
            | (self.latched as u64) << 9
            | (self.force_latched as u64) << 10;
        w[18] = self.tick;
        w
    }
    fn from_words(w: [u64; STATE_WORDS]) -> Self {
        let f = |i: usize| f64::from_bits(w[i]);
        ServoState {
            t: f(0),
            pos: V3::new(f(1), f(2), f(3)),
            vel: V3::new(f(4), f(5), f(6)),
            force: V3::new(f(7), f(8), f(9)),
            features: std::array::from_fn(|i| f(10 + i)),
            buttons: (w[17] & 0xff) as u8,
            assist_active: w[17] & (1 << 8) != 0,
            latched: w[17] & (1 << 9) != 0,
            force_latched: w[17] & (1 << 10) != 0,
            tick: w[18],
        }
    }
}

/// State shared by the servo side and the network side.
#[derive(Debug)]
struct Shared {
    /// Time origin of `last_frame_ns` and `ServoState::t`.
    epoch: Instant,
    /// Network side: the current command and the seqlock writer (the lock is never taken by the servo).
    command: Mutex<(ClientCommand, Writer<ClientCommand, 2>)>,
    /// Latest servo state.
    state: Reader<ServoState, STATE_WORDS>,
    /// A new reference waiting for the servo.
    reference: Mailbox<Reference>,
    /// A replaced reference waiting to be freed by the network side.
    garbage: Mailbox<Reference>,
    /// Ask the servo to stop.
    stop: AtomicBool,
    /// Set (with `fault`) when a fatal device error stopped the servo.
    faulted: AtomicBool,
    /// The fatal device error (written once, on the way out).
    fault: Mutex<Option<DeviceError>>,
    /// Count of non-fatal device errors.
    nonfatal: AtomicU64,
    /// HD code of the last non-fatal error (0 if none or not an HD error).
    last_nonfatal_code: AtomicU32,
    /// The servo thread's [`Priority`], encoded.
    priority: AtomicU32,
    /// When [`Link::check_servo`] last ran (ns since `epoch`; 0 = never).
    last_check_ns: AtomicU64,
}

impl Shared {
    fn now_ns(&self) -> u64 {
        self.epoch.elapsed().as_nanos() as u64
    }

    /// Keeps the first fatal error, marks the runner faulted and asks the servo to stop (zero force) if it
    /// ever runs again.
    fn record_fatal(&self, e: DeviceError) {
        let mut slot = self.fault.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some(e);
        }
        self.faulted.store(true, Ordering::Release);
        self.stop.store(true, Ordering::Release);
    }
}

/// The text of a caught panic's payload.
pub fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

/// Default servo-liveness limit: a servo that has not ticked for this long is declared stalled.
pub const DEFAULT_STALL: Duration = Duration::from_millis(100);
/// The servo gets this long after start before its first tick counts as late.
pub const FIRST_TICK_GRACE: Duration = Duration::from_secs(1);

/// The network side's handle on the runner: set commands and references, read the latest state.
/// Cheap to clone; every method is non-blocking for the servo.
#[derive(Debug, Clone)]
pub struct Link {
    shared: Arc<Shared>,
}

impl Link {
    fn update(&self, f: impl FnOnce(&mut ClientCommand)) {
        let mut guard = self
            .shared
            .command
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        let (cmd, writer) = &mut *guard;
        f(cmd);
        writer.write(cmd);
    }

    /// A frame (any frame) arrived from the controlling client: feeds the watchdog.
    pub fn frame_received(&self) {
        let now = self.shared.now_ns();
        self.update(|c| c.last_frame_ns = now);
    }

    /// An ASSIST arrived: set on/off and phase; counts as a new ASSIST (clears the watchdog latch).
    pub fn assist(&self, on: bool, phase: Phase) {
        let now = self.shared.now_ns();
        self.update(|c| {
            c.on = on;
            c.phase = phase;
            c.assist_seq = c.assist_seq.wrapping_add(1);
            c.last_frame_ns = now;
        });
    }

    /// A controlling client connected (`true`) or left (`false`; also turns assistance off).
    pub fn set_connected(&self, connected: bool) {
        let now = self.shared.now_ns();
        self.update(|c| {
            c.connected = connected;
            c.last_frame_ns = now;
            if !connected {
                c.on = false;
            }
        });
    }

    /// The command as last set.
    pub fn command(&self) -> ClientCommand {
        self.shared
            .command
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .0
    }

    /// Hand a new reference to the servo (it takes it at its next tick). Frees whatever it replaced.
    pub fn set_reference(&self, reference: Reference) {
        drop(self.shared.reference.put(Box::new(reference)));
        self.collect_garbage();
    }

    /// Free references the servo has let go of. Call regularly (the server does, at the stream rate).
    pub fn collect_garbage(&self) {
        drop(self.shared.garbage.take());
    }

    /// Whether a reference is still waiting to be picked up by the servo.
    pub fn reference_pending(&self) -> bool {
        !self.shared.reference.is_empty()
    }

    /// The latest servo state.
    pub fn state(&self) -> ServoState {
        self.shared.state.read()
    }

    /// The fatal device error that stopped the servo, if any.
    pub fn fault(&self) -> Option<DeviceError> {
        if !self.shared.faulted.load(Ordering::Acquire) {
            return None;
        }
        self.shared
            .fault
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Servo liveness, checked off the servo thread (the network side does, every 20 ms): if the servo
    /// has not ticked for `limit`, that is a fatal fault ("the servo stalled"): the runner is marked
    /// faulted and told to stop, so a servo that resumes zeroes the force and exits, and the bridge
    /// stops serving (DEVICE_STATE never again shows assistance). Returns the fault, if any.
    ///
    /// Only a checker that itself ran within `limit / 2` of its previous check judges: when the whole
    /// process was held up (stopped with SIGSTOP, a frozen VM), the servo was held up with it and is
    /// given until the next check to tick again.
    pub fn check_servo(&self, limit: Duration) -> Option<DeviceError> {
        let now_ns = self.shared.now_ns();
        let previous = self.shared.last_check_ns.swap(now_ns, Ordering::AcqRel);
        let judging =
            previous != 0 && now_ns.saturating_sub(previous) <= limit.as_nanos() as u64 / 2;
        if judging
            && !self.shared.faulted.load(Ordering::Acquire)
            && !self.shared.stop.load(Ordering::Acquire)
        {
            let s = self.shared.state.read();
            let last_ns = if s.tick == 0 {
                FIRST_TICK_GRACE.as_nanos() as u64
            } else {
                (s.t * 1e9) as u64
            };
            let silent = Duration::from_nanos(now_ns.saturating_sub(last_ns));
            if silent > limit {
                self.shared.record_fatal(DeviceError::Other(format!(
                    "the servo stalled: no tick for {} ms (limit {} ms)",
                    silent.as_millis(),
                    limit.as_millis()
                )));
            }
        }
        self.fault()
    }

    /// The servo thread's scheduling (sim device; OpenHaptics runs in the SDK's own thread).
    pub fn priority(&self) -> Priority {
        Priority::from_code(self.shared.priority.load(Ordering::Acquire))
    }

    /// Non-fatal device errors so far, and the HD code of the last one.
    pub fn nonfatal_errors(&self) -> (u64, u32) {
        (
            self.shared.nonfatal.load(Ordering::Acquire),
            self.shared.last_nonfatal_code.load(Ordering::Acquire),
        )
    }
}

/// The per-tick work, shared by both backends (see the module doc).
pub struct ServoTask {
    servo: Servo,
    shared: Arc<Shared>,
    commands: Reader<ClientCommand, 2>,
    state: Writer<ServoState, STATE_WORDS>,
    last_cmd: ClientCommand,
    watchdog_ns: u64,
    timing: TimingStats,
}

impl ServoTask {
    /// Record a device error: a non-fatal one (a force error) is counted and latches assistance off
    /// ([`Servo::force_error`]); a fatal one is kept and stops the loop.
    fn device_error(&mut self, e: DeviceError) -> Flow {
        match e.kind() {
            ErrorKind::NonFatal => {
                self.servo.force_error();
                self.shared.nonfatal.fetch_add(1, Ordering::AcqRel);
                if let DeviceError::Hd { code, .. } = e {
                    self.shared
                        .last_nonfatal_code
                        .store(code, Ordering::Release);
                }
                Flow::Continue
            }
            ErrorKind::Fatal => {
                self.shared.record_fatal(e);
                Flow::Stop
            }
        }
    }

    /// One servo tick at `now` on `dev`.
    pub fn tick<D: HapticDevice + ?Sized>(&mut self, dev: &mut D, now: Instant) -> Flow {
        if self.shared.stop.load(Ordering::Acquire) {
            let _ = dev.zero_force();
            return Flow::Stop;
        }
        let dt = self.timing.tick(now).as_secs_f64();

        // A new reference, if one is waiting and the old one can be handed back.
        if self.shared.garbage.is_empty() {
            if let Some(r) = self.shared.reference.take() {
                dev.reference_changed(r.curve());
                if let Some(old) = self.servo.set_reference(Some(r)) {
                    // The garbage slot is empty and only this thread fills it: nothing comes back.
                    let _ = self.shared.garbage.put(old);
                }
            }
        }

        let sample = match dev.read() {
            Ok(s) => s,
            Err(e) => {
                if self.device_error(e) == Flow::Stop {
                    let _ = dev.zero_force();
                    return Flow::Stop;
                }
                DeviceSample {
                    pos: V3::repeat(f64::NAN),
                    vel: V3::repeat(f64::NAN),
                    buttons: 0,
                }
            }
        };

        let c = self.commands.try_read(8).unwrap_or(self.last_cmd);
        self.last_cmd = c;
        let now_ns = now.saturating_duration_since(self.shared.epoch).as_nanos() as u64;
        let stale = !c.connected || now_ns.saturating_sub(c.last_frame_ns) > self.watchdog_ns;
        let cmd = Command {
            on: c.on,
            phase: c.phase,
            assist_seq: c.assist_seq,
            stale,
        };
        let meas = Measurement {
            pos: sample.pos,
            vel: sample.vel,
        };
        let force = self.servo.step(&meas, &cmd, dt);
        if let Err(e) = dev.command(force) {
            if self.device_error(e) == Flow::Stop {
                let _ = dev.zero_force();
                return Flow::Stop;
            }
        }
        self.state.write(&ServoState {
            t: now_ns as f64 * 1e-9,
            pos: sample.pos,
            vel: sample.vel,
            force,
            features: self.servo.features(),
            buttons: sample.buttons,
            assist_active: self.servo.assist_active(),
            latched: self.servo.latched(),
            force_latched: self.servo.force_latched(),
            tick: self.timing.ticks,
        });
        self.timing.work_done(now);
        Flow::Continue
    }
}

impl FrameHandler for ServoTask {
    fn frame(&mut self, dev: &mut HdFrame<'_>) -> Flow {
        self.tick(dev, Instant::now())
    }
    fn error(&mut self, err: DeviceError) -> Flow {
        self.device_error(err)
    }
}

/// What the runner reports when it stops.
#[derive(Debug, Clone)]
pub struct ServoReport {
    /// Period error, work time, overruns.
    pub timing: TimingSummary,
    /// Non-fatal device errors.
    pub nonfatal_errors: u64,
    /// The fatal device error that stopped it, if any.
    pub fault: Option<DeviceError>,
}

enum Backend {
    Thread(JoinHandle<ServoTask>),
    Hd(RunningHd<ServoTask>),
}

/// A running servo (see the module doc). Stop it with [`Runner::stop`]; dropping it stops it too.
pub struct Runner {
    shared: Arc<Shared>,
    info: DeviceInfo,
    clamp_n: f64,
    backend: Option<Backend>,
}

/// Wait until `deadline`: sleep until `spin` before it, then busy-wait.
pub fn wait_until(deadline: Instant, spin: Duration) {
    loop {
        let now = Instant::now();
        if now >= deadline {
            return;
        }
        let left = deadline - now;
        if left > spin {
            std::thread::sleep(left - spin);
        } else {
            std::hint::spin_loop();
        }
    }
}

/// The pacer loop: call `tick(now)` every `period` until it returns [`Flow::Stop`]. Late ticks are
/// caught up back to back (the sim's time stays wall time); more than 4 periods behind, it resyncs.
pub fn pace(period: Duration, spin: Duration, mut tick: impl FnMut(Instant) -> Flow) {
    let mut next = Instant::now();
    loop {
        wait_until(next, spin);
        if tick(Instant::now()) == Flow::Stop {
            return;
        }
        next += period;
        let now = Instant::now();
        if now > next + period * 4 {
            next = now;
        }
    }
}

/// The pacer alone with an empty tick for `duration`: the baseline `--stats` compares against.
pub fn pacer_baseline(period: Duration, spin: Duration, duration: Duration) -> TimingSummary {
    let mut stats = TimingStats::new(period);
    let end = Instant::now() + duration;
    pace(period, spin, |now| {
        stats.tick(now);
        stats.work_done(now);
        if now >= end {
            Flow::Stop
        } else {
            Flow::Continue
        }
    });
    stats.summary()
}

impl Runner {
    /// Open the device in `spec` and start its servo.
    pub fn start(spec: DeviceSpec, cfg: RunnerConfig) -> Result<Runner, RunnerError> {
        match spec {
            DeviceSpec::Sim(sim) => Runner::start_paced(SimDevice::new(sim), cfg),
            DeviceSpec::OpenHaptics { name, library } => {
                let dev = OpenHaptics::open(name.as_deref(), &library)?;
                let info = dev.info().clone();
                let (task, shared, clamp_n) = Runner::task(&info, &cfg)?;
                let running = dev.start(task)?;
                Ok(Runner {
                    shared,
                    info,
                    clamp_n,
                    backend: Some(Backend::Hd(running)),
                })
            }
        }
    }

    fn task(
        info: &DeviceInfo,
        cfg: &RunnerConfig,
    ) -> Result<(ServoTask, Arc<Shared>, f64), RunnerError> {
        let servo_cfg = ServoConfig {
            device_limit_n: info.peak_force_n,
            ..cfg.servo
        };
        let servo = Servo::new(servo_cfg)?;
        let clamp_n = servo_cfg.clamp_n();
        let (cmd_writer, cmd_reader) = seqlock(ClientCommand::default());
        let (state_writer, state_reader) = seqlock(ServoState::default());
        let shared = Arc::new(Shared {
            epoch: Instant::now(),
            command: Mutex::new((ClientCommand::default(), cmd_writer)),
            state: state_reader,
            reference: Mailbox::new(),
            garbage: Mailbox::new(),
            stop: AtomicBool::new(false),
            faulted: AtomicBool::new(false),
            fault: Mutex::new(None),
            nonfatal: AtomicU64::new(0),
            last_nonfatal_code: AtomicU32::new(0),
            priority: AtomicU32::new(0),
            last_check_ns: AtomicU64::new(0),
        });
        let task = ServoTask {
            servo,
            shared: Arc::clone(&shared),
            commands: cmd_reader,
            state: state_writer,
            last_cmd: ClientCommand::default(),
            watchdog_ns: cfg.watchdog.as_nanos() as u64,
            timing: TimingStats::new(cfg.period),
        };
        Ok((task, shared, clamp_n))
    }

    /// Run `dev` on a servo thread of our own, paced at `cfg.period`.
    pub fn start_paced<D: HapticDevice + Send + 'static>(
        mut dev: D,
        cfg: RunnerConfig,
    ) -> Result<Runner, RunnerError> {
        let info = dev.info();
        let (mut task, shared, clamp_n) = Runner::task(&info, &cfg)?;
        let (period, spin, realtime) = (cfg.period, cfg.spin, cfg.realtime);
        let handle = std::thread::Builder::new()
            .name("iart-servo".into())
            .spawn(move || {
                if realtime {
                    let p = raise_priority();
                    task.shared.priority.store(p.code(), Ordering::Release);
                }
                let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    pace(period, spin, |now| task.tick(&mut dev, now));
                }));
                let _ = dev.zero_force();
                if let Err(panic) = ran {
                    task.shared.record_fatal(DeviceError::Other(format!(
                        "the servo panicked: {}",
                        panic_message(&*panic)
                    )));
                }
                task
            })
            .map_err(RunnerError::Spawn)?;
        Ok(Runner {
            shared,
            info,
            clamp_n,
            backend: Some(Backend::Thread(handle)),
        })
    }

    /// The network side's handle.
    pub fn link(&self) -> Link {
        Link {
            shared: Arc::clone(&self.shared),
        }
    }

    /// Device name and limits.
    pub fn info(&self) -> &DeviceInfo {
        &self.info
    }

    /// The force clamp in effect (N): min(configured max, device peak). Sent in BRIDGE_WELCOME.
    pub fn clamp_n(&self) -> f64 {
        self.clamp_n
    }

    /// Whether the servo is still running (not stopped by a fault or by `stop`).
    pub fn is_running(&self) -> bool {
        match &self.backend {
            Some(Backend::Thread(h)) => !h.is_finished(),
            Some(Backend::Hd(r)) => !r.is_done(),
            None => false,
        }
    }

    /// Stop the servo (zero force) and report.
    pub fn stop(mut self) -> ServoReport {
        self.shutdown().expect("stop runs once")
    }

    fn shutdown(&mut self) -> Option<ServoReport> {
        let backend = self.backend.take()?;
        self.shared.stop.store(true, Ordering::Release);
        let task = match backend {
            Backend::Thread(h) => h.join().ok(),
            Backend::Hd(running) => Some(running.stop()),
        };
        let link = self.link();
        Some(ServoReport {
            timing: task
                .map(|t| t.timing.summary())
                .unwrap_or_else(|| TimingStats::new(Duration::from_millis(1)).summary()),
            nonfatal_errors: link.nonfatal_errors().0,
            fault: link.fault(),
        })
    }
}

impl Drop for Runner {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stand-in for the Touch (the one thing that cannot exist here) that misbehaves at tick `at`:
    /// blocks for `stall`, or panics; it counts the zero-force commands it gets.
    struct Misbehaving {
        ticks: u64,
        at: u64,
        stall: Option<Duration>,
        zeroed: Arc<AtomicU64>,
    }

    impl HapticDevice for Misbehaving {
        fn info(&self) -> DeviceInfo {
            DeviceInfo {
                name: "misbehaving".into(),
                peak_force_n: 3.3,
                continuous_force_n: 0.88,
            }
        }
        fn read(&mut self) -> Result<DeviceSample, DeviceError> {
            self.ticks += 1;
            if self.ticks == self.at {
                match self.stall {
                    Some(d) => std::thread::sleep(d),
                    None => panic!("injected servo panic"),
                }
            }
            Ok(DeviceSample {
                pos: V3::zeros(),
                vel: V3::zeros(),
                buttons: 0,
            })
        }
        fn command(&mut self, force: V3) -> Result<(), DeviceError> {
            if force == V3::zeros() {
                self.zeroed.fetch_add(1, Ordering::AcqRel);
            }
            Ok(())
        }
        fn zero_force(&mut self) -> Result<(), DeviceError> {
            self.zeroed.fetch_add(1_000_000, Ordering::AcqRel);
            Ok(())
        }
    }

    fn misbehaving(at: u64, stall: Option<Duration>) -> (Runner, Arc<AtomicU64>) {
        let zeroed = Arc::new(AtomicU64::new(0));
        let dev = Misbehaving {
            ticks: 0,
            at,
            stall,
            zeroed: zeroed.clone(),
        };
        let cfg = RunnerConfig {
            realtime: false,
            ..RunnerConfig::default()
        };
        (Runner::start_paced(dev, cfg).unwrap(), zeroed)
    }

    fn wait_for(what: &str, mut cond: impl FnMut() -> bool) {
        let give_up = Instant::now() + Duration::from_secs(10);
        while !cond() {
            assert!(Instant::now() < give_up, "gave up waiting for {what}");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn a_servo_that_panics_zeroes_the_force_and_faults_the_runner() {
        let (runner, zeroed) = misbehaving(50, None);
        let link = runner.link();
        wait_for("the fault", || link.fault().is_some());
        let fault = link.fault().unwrap().to_string();
        assert!(
            fault.contains("the servo panicked") && fault.contains("injected servo panic"),
            "{fault}"
        );
        wait_for("the thread to end", || !runner.is_running());
        assert!(
            zeroed.load(Ordering::Acquire) >= 1_000_000,
            "zero_force after the panic"
        );
        assert!(link.check_servo(DEFAULT_STALL).is_some());
    }

    #[test]
    fn a_servo_that_stops_ticking_is_declared_stalled_and_stops_when_it_resumes() {
        let (runner, zeroed) = misbehaving(50, Some(Duration::from_millis(600)));
        let link = runner.link();
        wait_for("the servo to tick", || link.state().tick >= 10);
        assert!(
            link.check_servo(DEFAULT_STALL).is_none(),
            "a ticking servo is alive"
        );
        // Checked off the servo thread, as the bridge's server does every 20 ms.
        wait_for("the stall to be seen", || {
            link.check_servo(DEFAULT_STALL).is_some()
        });
        let fault = link.fault().unwrap().to_string();
        assert!(fault.contains("the servo stalled"), "{fault}");
        // When the device call returns, the servo sees the stop, zeroes the force and exits.
        wait_for("the servo to stop", || !runner.is_running());
        assert!(zeroed.load(Ordering::Acquire) >= 1_000_000);
        let ticks = link.state().tick;
        assert!(
            (50..60).contains(&ticks),
            "no servo work after the stall: {ticks} ticks"
        );
    }

    #[test]
    fn priority_codes_round_trip() {
        for p in [
            Priority::Normal,
            Priority::Nice(-10),
            Priority::Nice(5),
            Priority::RealTime(40),
        ] {
            assert_eq!(Priority::from_code(p.code()), p);
        }
    }

    #[test]
    fn command_and_state_words_round_trip() {
        let c = ClientCommand {
            on: true,
            phase: Phase::Returning,
            assist_seq: u32::MAX - 3,
            connected: true,
            last_frame_ns: 123_456_789_012,
        };
        assert_eq!(ClientCommand::from_words(c.to_words()), c);
        let s = ServoState {
            t: 1.5,
            pos: V3::new(1.0, -2.0, 3.0),
            vel: V3::new(4.0, 5.0, -6.0),
            force: V3::new(0.1, 0.2, -0.3),
            features: [1.0, 2.0, 3.0, 4.0, f64::INFINITY, 6.0, 1.0],
            buttons: 3,
            assist_active: true,
            latched: false,
            force_latched: true,
            tick: 99,
        };
        assert_eq!(ServoState::from_words(s.to_words()), s);
    }
}
