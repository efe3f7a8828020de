//! The paper's error-reduction (ER) law `u = Kp (x_d - x) - Kd xdot` when `d > r`, else 0, and the
//! choice of the target `x_d`: the closest point on the curve (`r = 0`, iART), the nearest point on the
//! surface of the no-error tube of radius `r` around the curve, or the start point while returning.
//! Pure values in, values out; [`ForceShaper`] adds what the haptic bridge applies on top (gain ramp,
//! clamp, rate limit), so the bridge and the simulator shape the force with one piece of code.
//!
//! Units: positions in mm, velocities in mm/s, `Kp` in N/mm, `Kd` in N·s/mm, force in N.

use serde::{Deserialize, Serialize};

use crate::curves::Curve;
use crate::features::Closest;
use crate::V3;

/// Default stiffness (N/mm).
pub const DEFAULT_KP_N_PER_MM: f64 = 0.1;
/// Default damping (N·s/mm): the paper's 0.001 reinterpreted in iART units.
pub const DEFAULT_KD_N_S_PER_MM: f64 = 0.001;

/// Default force clamp (N): the Geomagic Touch's continuous force.
pub const DEFAULT_MAX_FORCE_N: f64 = 0.88;
/// Default on/off ramp of the assistance gain (s).
pub const DEFAULT_RAMP_S: f64 = 0.1;
/// Default limit on the rate of change of the force vector (N/s). At 20 N/s the whole 0.88 N range takes
/// 44 ms: faster than the default gain ramp (0.88 N / 0.1 s = 8.8 N/s), so ramps are never distorted, but
/// it smooths the steps that the ER law itself can produce (a new TRAJECTORY, a closest point that
/// re-seats, a velocity spike in the damping term).
pub const DEFAULT_RATE_LIMIT_N_PER_S: f64 = 20.0;

/// What is applied to the ER force before it reaches the hand: the bridge's limits. Units: N, s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ForceLimits {
    /// Largest |F| (N).
    pub clamp_n: f64,
    /// Duration of the linear on/off ramp of the assistance gain (s); 0 switches at once.
    pub ramp_s: f64,
    /// Largest rate of change of the force vector (N/s).
    pub rate_limit_n_per_s: f64,
}

impl Default for ForceLimits {
    /// The bridge's defaults.
    fn default() -> Self {
        ForceLimits {
            clamp_n: DEFAULT_MAX_FORCE_N,
            ramp_s: DEFAULT_RAMP_S,
            rate_limit_n_per_s: DEFAULT_RATE_LIMIT_N_PER_S,
        }
    }
}

/// The state of the force shaping between steps: the assistance gain and the last force. Plain values;
/// [`ForceShaper::step`] neither allocates nor locks.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceShaper {
    /// Assistance gain in `[0, 1]`, ramped linearly towards 1 (on) or 0 (off).
    gain: f64,
    /// The force at the last step (N); the rate limit is relative to it.
    force: V3,
}

impl ForceShaper {
    /// At rest: gain 0, force 0.
    pub fn new() -> ForceShaper {
        ForceShaper::default()
    }

    /// The current gain in `[0, 1]`.
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// The force of the last step (N).
    pub fn force(&self) -> V3 {
        self.force
    }

    /// One step of `dt` seconds (finite, ≥ 0): the gain moves by at most `dt / ramp_s` towards 1 when
    /// `active`, else towards 0; the desired force `gain · raw` is clamped to `clamp_n`; the output moves
    /// from the last force towards it by at most `rate_limit · dt`. Guarantees `|F| <= clamp_n` and
    /// `|F - F_prev| <= rate_limit · dt` for any `raw` (a non-finite `raw` counts as zero).
    pub fn step(&mut self, raw: V3, active: bool, dt: f64, lim: &ForceLimits) -> V3 {
        let raw = if raw.iter().all(|v| v.is_finite()) {
            raw
        } else {
            V3::zeros()
        };
        let target_gain = if active { 1.0 } else { 0.0 };
        let max_dg = if lim.ramp_s > 0.0 {
            dt / lim.ramp_s
        } else {
            1.0
        };
        self.gain += (target_gain - self.gain).clamp(-max_dg, max_dg);
        self.gain = self.gain.clamp(0.0, 1.0);

        let clamp = lim.clamp_n;
        let mut desired = raw * self.gain;
        let n = desired.norm();
        if n > clamp {
            desired *= clamp / n;
        }
        // Move from the last force towards the desired one by at most rate · dt. The result lies on the
        // segment between two points inside the clamp ball, so it stays inside it.
        let delta = desired - self.force;
        let dn = delta.norm();
        let max_df = lim.rate_limit_n_per_s * dt;
        let mut f = if dn <= max_df {
            desired
        } else {
            self.force + delta * (max_df / dn)
        };
        // Guard against rounding at the boundary.
        let fn_ = f.norm();
        if fn_ > clamp {
            f *= clamp / fn_;
        }
        self.force = f;
        f
    }
}

/// Task phase, with the wire codes of the ASSIST frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Phase {
    /// Returning to the start point (`is_track` = 0, wire code 0).
    Returning = 0,
    /// Tracking the curve (`is_track` = 1, wire code 1).
    Tracking = 1,
}

impl Phase {
    /// From a boolean "tracking" flag.
    pub fn from_tracking(tracking: bool) -> Phase {
        if tracking {
            Phase::Tracking
        } else {
            Phase::Returning
        }
    }

    /// Whether this is the tracking phase.
    pub fn is_tracking(self) -> bool {
        self == Phase::Tracking
    }
}

/// Gains and no-error radius of the ER law.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ErParams {
    /// Stiffness, N/mm.
    pub kp: f64,
    /// Damping, N·s/mm.
    pub kd: f64,
    /// No-error zone radius, mm (0 in iART).
    pub r: f64,
}

impl Default for ErParams {
    fn default() -> Self {
        ErParams {
            kp: DEFAULT_KP_N_PER_MM,
            kd: DEFAULT_KD_N_S_PER_MM,
            r: 0.0,
        }
    }
}

impl ErParams {
    /// The ER force for a cursor at `x` moving at `xdot` towards `target`.
    pub fn force(&self, x: V3, xdot: V3, target: &Target) -> V3 {
        er_force(x, xdot, target.x_d, target.d, self.r, self.kp, self.kd)
    }
}

/// Where the ER law pulls and the distance it compares with `r`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// Target point `x_d` (mm).
    pub x_d: V3,
    /// Distance `d` (mm) from the cursor to the reference (curve while tracking, start while returning).
    pub d: f64,
}

/// `Kp (x_d - x) - Kd xdot` (N) when `d > r`, else zero. A NaN `d` gives zero.
///
/// `x`, `x_d` in mm, `xdot` in mm/s, `d`, `r` in mm, `kp` in N/mm, `kd` in N·s/mm.
pub fn er_force(x: V3, xdot: V3, x_d: V3, d: f64, r: f64, kp: f64, kd: f64) -> V3 {
    if d > r {
        (x_d - x) * kp - xdot * kd
    } else {
        V3::zeros()
    }
}

/// The ER target for a cursor at `x`.
///
/// Tracking: the reference point is the closest point `x_l` (from [`crate::features::Tracker`] or
/// [`crate::features::closest_point`]); returning: the curve's start point. With `r = 0` the target is
/// that point; with `r > 0` and `d > r` it is the nearest point to `x` on the sphere/tube of radius `r`
/// around it, `x_l + r (x - x_l)/d`; inside the zone (`d <= r`) it is `x` itself (no pull).
pub fn target_point(curve: &Curve, closest: &Closest, x: V3, phase: Phase, r: f64) -> Target {
    let reference = match phase {
        Phase::Tracking => closest.point,
        Phase::Returning => curve.start(),
    };
    let d = reference.metric_distance(&x);
    let x_d = if r <= 0.0 {
        reference
    } else if d > r {
        reference + (x - reference) * (r / d)
    } else {
        x
    };
    Target { x_d, d }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::closest_point;

    fn line() -> Curve {
        Curve::from_points(&[V3::new(0.0, 0.0, 0.0), V3::new(100.0, 0.0, 0.0)], 1.0).unwrap()
    }

    #[test]
    fn er_force_is_pd_outside_zone_and_zero_inside() {
        let f = er_force(
            V3::new(1.0, 2.0, 3.0),
            V3::new(10.0, 0.0, -20.0),
            V3::new(1.0, 12.0, 3.0),
            10.0,
            0.0,
            0.1,
            0.001,
        );
        let want = V3::new(-0.01, 1.0, 0.02);
        for i in 0..3 {
            assert!((f[i] - want[i]).abs() < 1e-12, "{f:?}");
        }
        assert_eq!(
            er_force(
                V3::zeros(),
                V3::repeat(5.0),
                V3::repeat(1.0),
                2.0,
                2.0,
                0.1,
                0.001
            ),
            V3::zeros()
        );
        assert_eq!(
            er_force(
                V3::zeros(),
                V3::repeat(5.0),
                V3::repeat(1.0),
                f64::NAN,
                0.0,
                0.1,
                0.001
            ),
            V3::zeros()
        );
    }

    #[test]
    fn a_target_serialises_its_point_as_a_plain_array_and_reads_back() {
        let t = Target {
            x_d: V3::new(1.0, -2.5, 3.0),
            d: 0.5,
        };
        let json = serde_json::to_string(&t).unwrap();
        assert_eq!(json, r#"{"x_d":[1.0,-2.5,3.0],"d":0.5}"#);
        assert_eq!(serde_json::from_str::<Target>(&json).unwrap(), t);
    }

    #[test]
    fn target_on_curve_tube_and_start() {
        let c = line();
        let x = V3::new(40.0, 10.0, 0.0);
        let cl = closest_point(&c, x);
        let t = target_point(&c, &cl, x, Phase::Tracking, 0.0);
        assert_eq!(t.x_d, V3::new(40.0, 0.0, 0.0));
        assert_eq!(t.d, 10.0);
        let t = target_point(&c, &cl, x, Phase::Tracking, 4.0);
        assert!((t.x_d - V3::new(40.0, 4.0, 0.0)).norm() < 1e-12);
        let p = ErParams {
            r: 4.0,
            ..ErParams::default()
        };
        let f = p.force(x, V3::zeros(), &t);
        assert!((f[1] + 0.6).abs() < 1e-12, "{f:?}");
        let inside = V3::new(40.0, 3.0, 0.0);
        let cl = closest_point(&c, inside);
        let t = target_point(&c, &cl, inside, Phase::Tracking, 4.0);
        assert_eq!(p.force(inside, V3::repeat(1.0), &t), V3::zeros());
        let t = target_point(&c, &cl, x, Phase::Returning, 0.0);
        assert_eq!(t.x_d, V3::zeros());
        assert!((t.d - x.norm()).abs() < 1e-12);
    }

    #[test]
    fn shaper_ramps_clamps_and_rate_limits() {
        let lim = ForceLimits::default();
        let mut sh = ForceShaper::new();
        let raw = V3::new(0.3, 0.0, 0.0);
        // Ramp: after 50 ms at 1 kHz the gain is 0.5 and the force half the raw force.
        let mut f = V3::zeros();
        for _ in 0..50 {
            f = sh.step(raw, true, 0.001, &lim);
        }
        assert!((sh.gain() - 0.5).abs() < 1e-9, "{}", sh.gain());
        assert!((f[0] - 0.15).abs() < 1e-9, "{f:?}");
        // Clamp: a large raw force is cut to clamp_n once the gain is 1.
        for _ in 0..200 {
            f = sh.step(V3::new(0.0, 10.0, 0.0), true, 0.001, &lim);
        }
        assert!((f.norm() - lim.clamp_n).abs() < 1e-9, "{f:?}");
        // Rate limit: a reversal moves by at most rate · dt per step.
        let before = sh.force();
        let after = sh.step(V3::new(0.0, -10.0, 0.0), true, 0.001, &lim);
        assert!((after - before).norm() <= lim.rate_limit_n_per_s * 0.001 + 1e-12);
        // Off: ramps down and reaches exactly zero.
        for _ in 0..200 {
            f = sh.step(V3::new(0.0, -10.0, 0.0), false, 0.001, &lim);
        }
        assert_eq!(f, V3::zeros());
        assert_eq!(sh.gain(), 0.0);
        // Non-finite raw counts as zero.
        let mut sh = ForceShaper::new();
        assert_eq!(
            sh.step(V3::new(f64::NAN, 0.0, 0.0), true, 0.001, &lim),
            V3::zeros()
        );
    }
}
