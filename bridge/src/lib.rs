//! `iart-bridge`: the haptic bridge. It owns the haptic device (a Geomagic Touch through OpenHaptics, or a
//! simulated one), runs the paper's error-reduction law at 1 kHz with the safety rules around it (force
//! clamp, on/off ramps, rate limit, watchdog), and speaks protocol v1 (`shared/PROTOCOL.md`, bridge
//! section) to one controlling client over TCP, streaming DEVICE_STATE with the local state so a client
//! can forward it as STATE without doing geometry itself.
//!
//! # Layout
//!
//! - [`control`]: the pure servo law, [`control::Servo::step`] — ER law (from `iart-core`) against the
//!   current [`control::Reference`], ramp, clamp, rate limit, watchdog latch. No clocks, no allocation.
//! - [`device`]: the [`device::HapticDevice`] trait, [`device::sim`] (stylus mass in the simulated
//!   patient's hand) and [`device::openhaptics`] (libHD loaded at run time with `libloading`).
//! - [`handoff`]: lock-free seqlock and mailbox between the servo thread and the network thread.
//! - [`timing`]: allocation-free histograms of period error and work time.
//! - [`runner`]: the only code that touches the device and the clock — the 1 kHz loop, the watchdog
//!   verdict, the [`runner::Link`] the network side holds.
//! - [`server`]: the only socket code — tokio TCP, one controlling client, the bridge messages.
//! - [`cli`]: flags of the `iart-bridge` binary, parsed then validated into the configs above.
//!
//! # Units
//!
//! Device frame in **mm**, velocity in **mm/s**, force in **N**, time in **s**. `Kp` in **N/mm**
//! (default 0.1), `Kd` in **N·s/mm** (default 0.001). The paper's Kp = 4 was in its Unity plugin's units
//! and cannot be N/mm: 4 N/mm is eight times the Touch's maximum closed-loop stiffness (about 0.5 N/mm)
//! and would reach the 3.3 N peak force at under 1 mm of error, so the bridge refuses `--kp` above
//! 1 N/mm. Its Kd = 0.001 is kept as N·s/mm (0.1 N at 100 mm/s). The force clamp defaults to 0.88 N (the
//! Touch's continuous force) and can never exceed the device's peak (3.3 N for the Touch).
//!
//! # Decisions
//!
//! - **Ramps.** Every on/off change of assistance ramps a gain linearly 0→1 or 1→0 over `--ramp-ms`
//!   (100 ms) and the force is `gain × ER force`, clamped. On top, the force vector's rate of change is
//!   limited to `--rate-limit` N/s (20 N/s: the whole 0.88 N range in 44 ms, faster than the ramp so
//!   ramps are not distorted, but it smooths the steps the ER law can make — a new TRAJECTORY, a
//!   re-seated closest point, a velocity spike). A step never integrates more than 5 ms at once.
//! - **Watchdog.** The runner marks the command stale when no frame (of any type) has come from the
//!   controlling client for `--watchdog-ms` (250 ms), when the connection drops, or before any client.
//!   Stale latches assistance off (force ramps to zero) until a *new* ASSIST frame arrives; heartbeats
//!   alone do not re-enable it. Worst case from the last frame to zero force:
//!   watchdog + ramp + clamp / rate limit (250 + 100 + 44 ms with the defaults).
//! - **Reference.** TRAJECTORY points are resampled by `iart_core::curves` at 1 mm (coarser for curves
//!   that would need over 10 000 points, so a global closest-point search stays well inside a tick) and
//!   tracked by an `iart_core::features::Tracker` configured for 1 kHz. It is built on the network
//!   thread, handed to the servo through a mailbox, and the replaced one is handed back to be freed
//!   there: the servo thread neither allocates nor frees for it. A TRAJECTORY that does not make a curve
//!   (non-finite point, zero length, too long) or has a negative/non-finite radius is answered with a
//!   non-fatal ERROR code 5 and the previous reference stays.
//! - **Features.** DEVICE_STATE carries the local state computed by the servo against the current
//!   reference at the last tick; `is_track` is the last ASSIST's phase (1 = tracking before any ASSIST);
//!   all seven are NaN before the first TRAJECTORY. `t` is seconds since the bridge started.
//!   `assist_active` is 1 while assistance is effectively on (ASSIST on, fresh, not latched, a reference).
//!   `max_force_n` in BRIDGE_WELCOME is the clamp in effect, `servo_hz` the nominal 1000.
//! - **One client.** A second connection while one is controlling gets ERROR code 7 (busy, fatal) and is
//!   closed. Frames before BRIDGE_HELLO get ERROR 2; a repeated BRIDGE_HELLO or a version other than 1
//!   gets ERROR 2; a malformed frame gets ERROR 1; a client-to-server or bridge-to-client message type
//!   sent to the bridge gets ERROR 1 (unknown type for the bridge). All of these are fatal and the bridge
//!   closes the connection. `stream_hz` 0 means 30; values above 1000 are served at 1000.
//! - **Token.** With a secret (`--token-file`, `IART_BRIDGE_TOKEN`; required beyond the loopback),
//!   BRIDGE_HELLO must carry it in its optional trailing `token` (`protocol/README.md` decision 18): a
//!   missing or wrong one is fatal ERROR 4, and that address's next BRIDGE_HELLO waits as after wrong
//!   tokens on the assist server ([`iart_core::auth`]).
//! - **Device faults.** An HD force error (0x02xx: warm motors, force, impulse or velocity over the
//!   device's limit) is counted, ramps assistance off and latches it off until the client commands it
//!   off ([`control::Servo::force_error`]); the loop goes on and the client gets a non-fatal ERROR 11,
//!   at most one a second ([`server::ForceErrorReports`]). Any other HD error, a servo that stops
//!   ticking or a panic in it zeroes the force (one zero-force frame, then
//!   `hdDisable(HD_FORCE_OUTPUT)`), stops the callback, and the server sends the client a fatal ERROR
//!   10 naming the fault, closes it and returns the error: the process exits non-zero. Codes 10 and 11
//!   are the bridge's additions to the spec's table (`protocol/README.md` decision 16).

pub mod cli;
pub mod control;
pub mod device;
pub mod handoff;
pub mod runner;
pub mod server;
pub mod shutdown;
pub mod timing;

pub use control::{Command, Measurement, Reference, Servo, ServoConfig};
pub use device::{DeviceError, DeviceInfo, DeviceSample, ErrorKind, Flow, HapticDevice};
pub use runner::{DeviceSpec, Link, Runner, RunnerConfig, ServoReport, ServoState};
