//! The servo law, pure: [`Servo::step`] takes one measurement, the current command and the time step and
//! returns the force to command, with every safety rule inside it — the iart-core ER law against the
//! current [`Reference`] (closest point tracked by an `iart_core::features::Tracker`), a linear gain ramp on
//! every on/off change, a clamp of |F| to min(configured max, device limit), a rate limit on the change of
//! force, the watchdog latch (a stale command ramps assistance off and keeps it off until a new
//! ASSIST) and the force-error latch (a force error the device reports ramps assistance off and keeps
//! it off until the client commands it off). No clocks, threads, locks or allocation: the runner adapts
//! it to the device and to time.

use iart_core::control::{er_force, target_point, ForceLimits, ForceShaper, Phase};
use iart_core::curves::{Curve, CurveError};
use iart_core::features::{local_state, Tracker, TrackerConfig};
use iart_core::V3;

/// Default stiffness Kp (N/mm), from `iart_core::control`.
pub const DEFAULT_KP_N_PER_MM: f64 = iart_core::control::DEFAULT_KP_N_PER_MM;
/// Default damping Kd (N·s/mm), from `iart_core::control`.
pub const DEFAULT_KD_N_S_PER_MM: f64 = iart_core::control::DEFAULT_KD_N_S_PER_MM;
/// Default force clamp (N): the Touch's continuous force, from `iart_core::control`.
pub const DEFAULT_MAX_FORCE_N: f64 = iart_core::control::DEFAULT_MAX_FORCE_N;
/// The Geomagic Touch's nominal peak force (N).
pub const TOUCH_PEAK_FORCE_N: f64 = 3.3;
/// The Geomagic Touch's nominal continuous force (N).
pub const TOUCH_CONTINUOUS_FORCE_N: f64 = 0.88;
/// Default on/off ramp of the assistance gain (s), from `iart_core::control`.
pub const DEFAULT_RAMP_S: f64 = iart_core::control::DEFAULT_RAMP_S;
/// Default limit on the rate of change of the force vector (N/s), from `iart_core::control` (which says
/// why 20 N/s).
pub const DEFAULT_RATE_LIMIT_N_PER_S: f64 = iart_core::control::DEFAULT_RATE_LIMIT_N_PER_S;
/// Default longest time step the servo integrates at once (s): a late tick never buys a bigger change.
pub const DEFAULT_MAX_DT_S: f64 = 0.005;
/// Servo rate the bridge runs at (Hz).
pub const SERVO_HZ: f64 = 1000.0;
/// The bridge resamples a TRAJECTORY at this spacing (mm), coarser only for very long curves.
pub const TRAJECTORY_SPACING_MM: f64 = 1.0;
/// At most this many resampled points, so a global closest-point search stays well under a servo tick.
pub const MAX_REFERENCE_POINTS: usize = 10_000;

/// One device reading, in the device frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Stylus position (mm).
    pub pos: V3,
    /// Stylus velocity (mm/s).
    pub vel: V3,
}

/// What the network side asks of the servo, as seen by the runner at this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Command {
    /// The last ASSIST's `on`.
    pub on: bool,
    /// The last ASSIST's phase: pull to the closest point (tracking) or to the start point (returning).
    pub phase: Phase,
    /// Counts ASSIST frames; a change is "a new ASSIST", which clears the watchdog latch.
    pub assist_seq: u32,
    /// The runner's watchdog verdict: no client frame for the watchdog time, or no client at all.
    pub stale: bool,
}

impl Default for Command {
    /// Off, tracking, no ASSIST yet, stale (no client).
    fn default() -> Self {
        Command {
            on: false,
            phase: Phase::Tracking,
            assist_seq: 0,
            stale: true,
        }
    }
}

/// A configuration value the servo refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A parameter outside its range; `field` is the CLI flag's name.
    #[error("{field} = {value} is out of range: {expected}")]
    OutOfRange {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
}

/// Gains and limits of the servo. Units: N, mm, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoConfig {
    /// Stiffness Kp (N/mm).
    pub kp: f64,
    /// Damping Kd (N·s/mm).
    pub kd: f64,
    /// Configured force clamp (N).
    pub max_force_n: f64,
    /// The device's own hard limit (N); the clamp is `min(max_force_n, device_limit_n)`.
    pub device_limit_n: f64,
    /// Duration of the linear on/off ramp of the assistance gain (s); 0 switches at once (the rate
    /// limit still applies).
    pub ramp_s: f64,
    /// Largest rate of change of the force vector (N/s).
    pub rate_limit_n_per_s: f64,
    /// Longest time step taken in one `step` (s); longer `dt`s are cut to this.
    pub max_dt_s: f64,
}

impl Default for ServoConfig {
    fn default() -> Self {
        ServoConfig {
            kp: DEFAULT_KP_N_PER_MM,
            kd: DEFAULT_KD_N_S_PER_MM,
            max_force_n: DEFAULT_MAX_FORCE_N,
            device_limit_n: TOUCH_PEAK_FORCE_N,
            ramp_s: DEFAULT_RAMP_S,
            rate_limit_n_per_s: DEFAULT_RATE_LIMIT_N_PER_S,
            max_dt_s: DEFAULT_MAX_DT_S,
        }
    }
}

fn check(
    field: &'static str,
    value: f64,
    ok: bool,
    expected: &'static str,
) -> Result<(), ConfigError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            field,
            value,
            expected,
        })
    }
}

impl ServoConfig {
    /// Check every field; the error names the CLI flag.
    pub fn validate(&self) -> Result<(), ConfigError> {
        // Touch: max closed-loop stiffness about 0.5 N/mm; allow a little headroom, refuse nonsense such
        // as the paper's Kp = 4 taken as N/mm.
        check(
            "--kp",
            self.kp,
            (0.0..=1.0).contains(&self.kp),
            "0 ..= 1 N/mm (the Touch's stiffness limit is about 0.5 N/mm)",
        )?;
        check(
            "--kd",
            self.kd,
            (0.0..=0.05).contains(&self.kd),
            "0 ..= 0.05 N·s/mm",
        )?;
        check(
            "--max-force",
            self.max_force_n,
            self.max_force_n > 0.0,
            "> 0 N",
        )?;
        check(
            "device limit",
            self.device_limit_n,
            self.device_limit_n > 0.0,
            "> 0 N",
        )?;
        check(
            "--ramp-ms",
            self.ramp_s,
            (0.0..=10.0).contains(&self.ramp_s),
            "0 ..= 10000 ms",
        )?;
        check(
            "--rate-limit",
            self.rate_limit_n_per_s,
            self.rate_limit_n_per_s > 0.0,
            "> 0 N/s",
        )?;
        check(
            "max dt",
            self.max_dt_s,
            self.max_dt_s > 0.0 && self.max_dt_s <= 0.1,
            "0 < dt <= 0.1 s",
        )?;
        Ok(())
    }

    /// The force clamp actually applied (N).
    pub fn clamp_n(&self) -> f64 {
        self.max_force_n.min(self.device_limit_n)
    }
}

/// Why a TRAJECTORY cannot become a reference.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// The points do not make a curve (non-finite coordinate, zero length, ...).
    #[error("TRAJECTORY points: {0}")]
    Curve(#[from] CurveError),
    /// The no-error radius is negative or not finite.
    #[error("TRAJECTORY radius {0} must be finite and >= 0 mm")]
    Radius(f64),
}

/// The curve the servo pulls towards: the resampled TRAJECTORY, its branch-keeping closest-point
/// tracker (configured for the servo rate), and the no-error radius r.
#[derive(Debug, Clone)]
pub struct Reference {
    /// Closest-point tracker; owns the resampled curve.
    tracker: Tracker,
    /// No-error zone radius r (mm).
    radius: f64,
}

impl Reference {
    /// Resample `points` (mm) at [`TRAJECTORY_SPACING_MM`] (coarser if the curve would need more than
    /// [`MAX_REFERENCE_POINTS`] points) and build a tracker for [`SERVO_HZ`]. Allocates: build it off the
    /// servo thread.
    pub fn new(points: &[V3], radius: f64) -> Result<Reference, ReferenceError> {
        if !(radius.is_finite() && radius >= 0.0) {
            return Err(ReferenceError::Radius(radius));
        }
        // Validate (finite points, non-zero length) and measure with a coarse first pass.
        let polyline: f64 = points.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        let spacing = if polyline.is_finite() {
            TRAJECTORY_SPACING_MM.max(polyline / (MAX_REFERENCE_POINTS - 1) as f64)
        } else {
            TRAJECTORY_SPACING_MM
        };
        let curve = Curve::from_points(points, spacing)?;
        Ok(Reference::from_curve(curve, radius))
    }

    /// A reference on an already resampled curve (radius assumed valid).
    pub fn from_curve(curve: Curve, radius: f64) -> Reference {
        Reference {
            tracker: Tracker::with_config(curve, TrackerConfig::for_rate(SERVO_HZ)),
            radius,
        }
    }

    /// From the f32 points of a TRAJECTORY frame.
    pub fn from_f32(points: &[[f32; 3]], radius: f32) -> Result<Reference, ReferenceError> {
        let pts: Vec<V3> = points.iter().map(|p| V3::from(p.map(f64::from))).collect();
        Reference::new(&pts, f64::from(radius))
    }

    /// The resampled curve.
    pub fn curve(&self) -> &Curve {
        self.tracker.curve()
    }

    /// The no-error radius r (mm).
    pub fn radius(&self) -> f64 {
        self.radius
    }
}

/// Features reported before any TRAJECTORY, or when the measurement is not finite.
pub const NO_FEATURES: [f64; 7] = [f64::NAN; 7];

/// The servo: ER law plus ramp, clamp, rate limit and watchdog latch (see the module doc).
#[derive(Debug)]
pub struct Servo {
    /// Validated gains and limits.
    cfg: ServoConfig,
    /// The current reference curve; `None` before the first TRAJECTORY (no force, NaN features).
    reference: Option<Box<Reference>>,
    /// Gain ramp, clamp and rate limit (shared with the simulator), and the last force commanded.
    shaper: ForceShaper,
    /// `Some(assist_seq)` while latched off by the watchdog: cleared by a different `assist_seq`.
    latched: Option<u32>,
    /// Set by [`Servo::force_error`]; cleared by the first step whose command is off.
    force_latched: bool,
    /// Whether assistance was effectively on at the last step (on, not stale, not latched, reference).
    active: bool,
    /// Local state `[ex, ey, ez, e, rc, v, is_track]` at the last step.
    features: [f64; 7],
}

impl Servo {
    /// A servo at rest: gain 0, force 0, no reference, not latched.
    pub fn new(cfg: ServoConfig) -> Result<Servo, ConfigError> {
        cfg.validate()?;
        Ok(Servo {
            cfg,
            reference: None,
            shaper: ForceShaper::new(),
            latched: None,
            force_latched: false,
            active: false,
            features: NO_FEATURES,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ServoConfig {
        &self.cfg
    }

    /// Install a new reference; returns the previous one so the caller can free it off the servo thread.
    /// Does not allocate or free.
    pub fn set_reference(&mut self, reference: Option<Box<Reference>>) -> Option<Box<Reference>> {
        std::mem::replace(&mut self.reference, reference)
    }

    /// The current reference.
    pub fn reference(&self) -> Option<&Reference> {
        self.reference.as_deref()
    }

    /// The assistance gain in `[0, 1]`.
    pub fn gain(&self) -> f64 {
        self.shaper.gain()
    }

    /// The force commanded at the last step (N).
    pub fn force(&self) -> V3 {
        self.shaper.force()
    }

    /// Whether assistance was effectively on at the last step.
    pub fn assist_active(&self) -> bool {
        self.active
    }

    /// Whether the watchdog latch holds assistance off.
    pub fn latched(&self) -> bool {
        self.latched.is_some()
    }

    /// The device reported a force error (motors too warm, force or velocity over the device's limit):
    /// assistance ramps off from the next step and stays off, whatever ASSIST says, until a step whose
    /// command is off. The assistance that follows starts from gain 0 again, so after a force error
    /// the force only comes back as a fresh ramp the client asked for.
    pub fn force_error(&mut self) {
        self.force_latched = true;
    }

    /// Whether the force-error latch holds assistance off.
    pub fn force_latched(&self) -> bool {
        self.force_latched
    }

    /// The local state at the last step (NaN before a reference or for a non-finite measurement).
    pub fn features(&self) -> [f64; 7] {
        self.features
    }

    /// One servo step: the force (N) to command for `meas`, given `cmd`, `dt` seconds after the last
    /// step. `dt` is cut to `[0, max_dt_s]` (non-finite counts as 0). Never allocates.
    ///
    /// Guarantees, for any inputs: `|F| <= clamp_n()`, `|F - F_prev| <= rate_limit · dt`, the gain moves by
    /// at most `dt / ramp_s`, and once assistance is off (command off, stale, latched by the watchdog or by
    /// a force error, no reference or a non-finite measurement) the force reaches exactly zero within
    /// `ramp_s + clamp_n / rate_limit`.
    pub fn step(&mut self, meas: &Measurement, cmd: &Command, dt: f64) -> V3 {
        let dt = if dt.is_finite() && dt > 0.0 {
            dt.min(self.cfg.max_dt_s)
        } else {
            0.0
        };

        // Watchdog latch: stale latches off; a new ASSIST (a different seq) releases it.
        if cmd.stale {
            self.latched = Some(cmd.assist_seq);
        } else if self.latched.is_some_and(|seq| seq != cmd.assist_seq) {
            self.latched = None;
        }
        // Force-error latch: released once the command is off.
        if !cmd.on {
            self.force_latched = false;
        }

        let finite =
            meas.pos.iter().all(|c| c.is_finite()) && meas.vel.iter().all(|c| c.is_finite());
        let mut raw = V3::zeros();
        self.features = NO_FEATURES;
        if let (Some(r), true) = (self.reference.as_deref_mut(), finite) {
            let closest = r.tracker.locate(meas.pos);
            let curve = r.tracker.curve();
            let ls = local_state(
                curve,
                &closest,
                meas.pos,
                meas.vel,
                cmd.phase.is_tracking(),
                r.tracker.config().rc_h_mm,
            );
            self.features = ls.to_array();
            let t = target_point(curve, &closest, meas.pos, cmd.phase, r.radius);
            raw = er_force(
                meas.pos,
                meas.vel,
                t.x_d,
                t.d,
                r.radius,
                self.cfg.kp,
                self.cfg.kd,
            );
        }

        self.active = cmd.on
            && !cmd.stale
            && self.latched.is_none()
            && !self.force_latched
            && self.reference.is_some()
            && finite;

        // A non-finite ER force (say, from an extreme velocity) counts as zero in `ForceShaper::step`.
        let limits = ForceLimits {
            clamp_n: self.cfg.clamp_n(),
            ramp_s: self.cfg.ramp_s,
            rate_limit_n_per_s: self.cfg.rate_limit_n_per_s,
        };
        self.shaper.step(raw, self.active, dt, &limits)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line_ref() -> Box<Reference> {
        Box::new(Reference::new(&[V3::new(-50.0, 0.0, 0.0), V3::new(50.0, 0.0, 0.0)], 0.0).unwrap())
    }

    fn on(seq: u32) -> Command {
        Command {
            on: true,
            phase: Phase::Tracking,
            assist_seq: seq,
            stale: false,
        }
    }

    fn at(y: f64) -> Measurement {
        Measurement {
            pos: V3::new(0.0, y, 0.0),
            vel: V3::zeros(),
        }
    }

    #[test]
    fn no_reference_means_no_force_and_nan_features() {
        let mut s = Servo::new(ServoConfig::default()).unwrap();
        for _ in 0..200 {
            assert_eq!(s.step(&at(10.0), &on(1), 0.001), V3::zeros());
        }
        assert!(s.features().iter().all(|f| f.is_nan()));
        assert!(!s.assist_active());
    }

    #[test]
    fn ramps_on_linearly_over_ramp_time_to_the_er_force() {
        let cfg = ServoConfig {
            rate_limit_n_per_s: 1e6,
            ..ServoConfig::default()
        };
        let mut s = Servo::new(cfg).unwrap();
        s.set_reference(Some(line_ref()));
        // 5 mm off the line: ER force 0.1 N/mm * 5 mm = 0.5 N towards -y.
        let f = s.step(&at(5.0), &on(1), 0.001);
        assert!((f[1] + 0.5 * 0.01).abs() < 1e-9, "{f:?}");
        for _ in 0..49 {
            s.step(&at(5.0), &on(1), 0.001);
        }
        assert!((s.gain() - 0.5).abs() < 1e-9);
        for _ in 0..60 {
            s.step(&at(5.0), &on(1), 0.001);
        }
        let f = s.force();
        assert!((f[1] + 0.5).abs() < 1e-9, "{f:?}");
        assert_eq!(s.features()[3], 5.0);
    }

    #[test]
    fn clamps_to_min_of_configured_and_device_limit() {
        let cfg = ServoConfig {
            max_force_n: 5.0,
            ramp_s: 0.0,
            rate_limit_n_per_s: 1e6,
            ..ServoConfig::default()
        };
        assert_eq!(cfg.clamp_n(), TOUCH_PEAK_FORCE_N);
        let mut s = Servo::new(cfg).unwrap();
        s.set_reference(Some(line_ref()));
        let f = s.step(&at(100.0), &on(1), 0.001);
        assert!((f.norm() - TOUCH_PEAK_FORCE_N).abs() < 1e-12, "{f:?}");
        let mut s = Servo::new(ServoConfig {
            ramp_s: 0.0,
            rate_limit_n_per_s: 1e6,
            ..ServoConfig::default()
        })
        .unwrap();
        s.set_reference(Some(line_ref()));
        let f = s.step(&at(100.0), &on(1), 0.001);
        assert!((f.norm() - DEFAULT_MAX_FORCE_N).abs() < 1e-12, "{f:?}");
    }

    #[test]
    fn stale_latches_off_until_a_new_assist() {
        let mut s = Servo::new(ServoConfig::default()).unwrap();
        s.set_reference(Some(line_ref()));
        for _ in 0..300 {
            s.step(&at(5.0), &on(1), 0.001);
        }
        assert!(s.force().norm() > 0.4);
        let stale = Command {
            stale: true,
            ..on(1)
        };
        s.step(&at(5.0), &stale, 0.001);
        assert!(s.latched());
        // Fresh again but the same ASSIST: stays off and ramps to exactly zero.
        for _ in 0..300 {
            s.step(&at(5.0), &on(1), 0.001);
        }
        assert!(s.latched());
        assert_eq!(s.force(), V3::zeros());
        assert!(!s.assist_active());
        // A new ASSIST releases the latch.
        s.step(&at(5.0), &on(2), 0.001);
        assert!(!s.latched());
        assert!(s.assist_active());
    }

    #[test]
    fn a_force_error_ramps_off_and_holds_until_the_command_goes_off() {
        let mut s = Servo::new(ServoConfig::default()).unwrap();
        s.set_reference(Some(line_ref()));
        for _ in 0..300 {
            s.step(&at(5.0), &on(1), 0.001);
        }
        assert!(s.force().norm() > 0.4);
        s.force_error();
        assert!(s.force_latched());
        // New ASSISTs that stay on (the client streams one per decision) do not release it.
        let mut prev = s.force().norm();
        for k in 0..300 {
            let f = s.step(&at(5.0), &on(2 + k), 0.001).norm();
            assert!(
                f <= prev + 1e-12,
                "the force grew while latched: {prev} -> {f}"
            );
            prev = f;
        }
        assert!(s.force_latched() && !s.assist_active());
        assert_eq!(s.force(), V3::zeros());
        // Off, then on: released, and the force comes back as a fresh ramp from zero.
        let off = Command {
            on: false,
            ..on(400)
        };
        s.step(&at(5.0), &off, 0.001);
        assert!(!s.force_latched());
        let f = s.step(&at(5.0), &on(401), 0.001);
        assert!(s.assist_active());
        assert!(f.norm() < 0.05, "no jump back to full force: {f:?}");
        for _ in 0..300 {
            s.step(&at(5.0), &on(401), 0.001);
        }
        assert!(s.force().norm() > 0.4);
    }

    #[test]
    fn returning_pulls_to_the_start_point() {
        let mut s = Servo::new(ServoConfig {
            ramp_s: 0.0,
            rate_limit_n_per_s: 1e6,
            ..ServoConfig::default()
        })
        .unwrap();
        s.set_reference(Some(line_ref()));
        let cmd = Command {
            phase: Phase::Returning,
            ..on(1)
        };
        let f = s.step(&at(0.0), &cmd, 0.001);
        // Start at x = -50: 50 mm * 0.1 = 5 N, clamped to 0.88 N towards -x.
        assert!((f[0] + DEFAULT_MAX_FORCE_N).abs() < 1e-12, "{f:?}");
        assert_eq!(s.features()[6], 0.0);
    }

    #[test]
    fn no_error_zone_gives_zero_inside_and_pulls_to_the_surface_outside() {
        let mut s = Servo::new(ServoConfig {
            ramp_s: 0.0,
            rate_limit_n_per_s: 1e6,
            ..ServoConfig::default()
        })
        .unwrap();
        s.set_reference(Some(Box::new(
            Reference::new(&[V3::new(-50.0, 0.0, 0.0), V3::new(50.0, 0.0, 0.0)], 3.0).unwrap(),
        )));
        assert_eq!(s.step(&at(2.0), &on(1), 0.001), V3::zeros());
        let f = s.step(&at(5.0), &on(1), 0.001);
        assert!((f[1] + 0.2).abs() < 1e-9, "{f:?}");
    }

    #[test]
    fn non_finite_measurement_gives_no_force() {
        let mut s = Servo::new(ServoConfig::default()).unwrap();
        s.set_reference(Some(line_ref()));
        for _ in 0..300 {
            s.step(&at(5.0), &on(1), 0.001);
        }
        for _ in 0..300 {
            s.step(&at(f64::NAN), &on(1), 0.001);
        }
        assert_eq!(s.force(), V3::zeros());
        assert!(s.features().iter().all(|f| f.is_nan()));
    }

    #[test]
    fn config_rejects_out_of_range_values_naming_the_flag() {
        let e = Servo::new(ServoConfig {
            kp: 4.0,
            ..ServoConfig::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("--kp"), "{e}");
        let e = ServoConfig {
            max_force_n: f64::NAN,
            ..ServoConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("--max-force"), "{e}");
    }

    #[test]
    fn reference_rejects_bad_radius_and_degenerate_points() {
        assert!(matches!(
            Reference::new(&[V3::zeros(), V3::new(1.0, 0.0, 0.0)], -1.0),
            Err(ReferenceError::Radius(_))
        ));
        assert!(matches!(
            Reference::new(&[V3::zeros(), V3::zeros()], 0.0),
            Err(ReferenceError::Curve(CurveError::ZeroLength))
        ));
        assert!(matches!(
            Reference::new(&[V3::zeros(), V3::new(f64::NAN, 0.0, 0.0)], 0.0),
            Err(ReferenceError::Curve(CurveError::NonFinite { index: 1 }))
        ));
        // A very long curve is resampled coarser, within the point budget.
        let zig: Vec<V3> = (0..5000)
            .map(|i| V3::new(if i % 2 == 0 { -80.0 } else { 80.0 }, i as f64 * 0.01, 0.0))
            .collect();
        let r = Reference::new(&zig, 0.0).unwrap();
        assert!(r.curve().points().len() <= MAX_REFERENCE_POINTS);
    }
}
