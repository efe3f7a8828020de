//! The paper's local state `s = [ex, ey, ez, e, rc, v, is_track]` computed from a cursor position and
//! velocity against a [`Curve`]: the closest point on the polyline (projection onto segments), the
//! radius of curvature there (circumradius of three points `h` apart along the curve), and a stateful
//! [`Tracker`] that keeps the closest-point search on the branch the cursor is following, so that
//! self-crossing or near-touching curves do not make the closest point jump. Pure: no clocks, no I/O.
//!
//! Decisions:
//! - `h` for the curvature is [`DEFAULT_RC_H_MM`] = 5 mm, rounded to a whole number of resampled
//!   spacings (at least one) so the three points sit at the same place within their segments; on a
//!   circle this makes the polyline's chord error cancel, leaving an error below 0.1 %.
//! - `rc` is `f64::INFINITY` when the three points are collinear within a relative tolerance
//!   [`COLLINEAR_TOL`] (`|AB x AC| <= tol |AB| |AC|`), e.g. on straight sections and at inflections.
//! - The tracker searches `[last_s - back_mm, last_s + ahead_mm]` (10 mm back, 30 mm ahead: forward
//!   progress favoured, small backtracking allowed; ties go to the larger arc length) and slides the
//!   window while the best point sits on its edge and keeps improving, so fast motion is followed.
//!   Recovery: whenever the windowed distance exceeds `margin_mm` (5 mm), a global search is made too;
//!   if windowed − global > margin and windowed > `jump_factor` (3) × global, it re-seats at once
//!   (a teleport); if only windowed − global > margin, it re-seats after `recover_samples`
//!   consecutive such samples (0.3 s worth: 9 at 30 Hz, see [`TrackerConfig::for_rate`]).

use serde::{Deserialize, Serialize};

use crate::curves::Curve;
use crate::V3;

/// Half-distance along the curve (mm) between the three points whose circumradius is `rc`.
pub const DEFAULT_RC_H_MM: f64 = 5.0;
/// Relative collinearity tolerance for `rc` (see the module doc).
pub const COLLINEAR_TOL: f64 = 1e-9;
/// Names of the local-state features, in wire order.
pub const FEATURE_NAMES: [&str; 7] = ["ex", "ey", "ez", "e", "rc", "v", "is_track"];
/// Index of `e`, the error's magnitude, in the feature vector.
pub const E_INDEX: usize = 3;
/// Index of `v`, the cursor's speed, in the feature vector.
pub const V_INDEX: usize = 5;
/// Index of `is_track` (1 tracking, 0 returning) in the feature vector.
pub const IS_TRACK: usize = 6;

/// Whether an `is_track` value means tracking: `>= 0.5`, so a NaN counts as returning. The one phase
/// rule for local states, recordings and harness samples alike.
pub fn is_tracking(is_track: f64) -> bool {
    is_track >= 0.5
}
/// Seconds of sustained branch mismatch before the tracker re-seats (see [`TrackerConfig::for_rate`]).
pub const RECOVER_S: f64 = 0.3;

/// The paper's local state. Units: mm, mm, mm, mm, mm, mm/s, 1/0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LocalState {
    /// x of the error vector `x_l - x` (closest point minus cursor), mm.
    pub ex: f64,
    /// y of the error vector, mm.
    pub ey: f64,
    /// z of the error vector, mm.
    pub ez: f64,
    /// Error magnitude `|x_l - x|`, mm.
    pub e: f64,
    /// Radius of curvature of the reference at `x_l`, mm (`+inf` on straight sections).
    pub rc: f64,
    /// Cursor speed `|xdot|`, mm/s.
    pub v: f64,
    /// 1.0 while tracking, 0.0 while returning to the start.
    pub is_track: f64,
}

impl LocalState {
    /// The features in wire order.
    pub fn to_array(&self) -> [f64; 7] {
        [
            self.ex,
            self.ey,
            self.ez,
            self.e,
            self.rc,
            self.v,
            self.is_track,
        ]
    }

    /// The features in wire order as `f32` (what STATE frames and recordings carry).
    pub fn to_f32(&self) -> [f32; 7] {
        self.to_array().map(|v| v as f32)
    }

    /// From features in wire order.
    pub fn from_array(a: [f64; 7]) -> LocalState {
        LocalState {
            ex: a[0],
            ey: a[1],
            ez: a[2],
            e: a[3],
            rc: a[4],
            v: a[5],
            is_track: a[6],
        }
    }

    /// From `f32` features in wire order.
    pub fn from_f32(a: [f32; 7]) -> LocalState {
        LocalState::from_array(a.map(f64::from))
    }

    /// The error vector `x_l - x`.
    pub fn error(&self) -> V3 {
        V3::new(self.ex, self.ey, self.ez)
    }

    /// Whether the patient is tracking ([`is_tracking`]).
    pub fn tracking(&self) -> bool {
        is_tracking(self.is_track)
    }
}

/// The closest point on a curve to a cursor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Closest {
    /// The closest point `x_l` (mm).
    pub point: V3,
    /// Its arc length along the curve (mm), in `[0, length]` (`[0, length)` when closed).
    pub s: f64,
    /// Distance from the cursor (mm).
    pub distance: f64,
}

/// Best projection over segments `i_lo..=i_hi` (indices wrap on a closed curve, clamp on an open one).
/// Returns (point, unwrapped arc length, squared distance). Ties go to the larger arc length.
fn search_segments(curve: &Curve, x: V3, i_lo: i64, i_hi: i64) -> (V3, f64, f64) {
    let pts = curve.points();
    let n = curve.segment_count() as i64;
    let sp = curve.spacing();
    let (lo, hi) = if curve.is_closed() {
        let hi = i_hi.min(i_lo + n - 1);
        (i_lo, hi)
    } else {
        (i_lo.clamp(0, n - 1), i_hi.clamp(0, n - 1))
    };
    let mut best = (pts[0], 0.0, f64::INFINITY);
    for i in lo..=hi {
        let k = i.rem_euclid(n) as usize;
        let (a, b) = (pts[k], pts[k + 1]);
        let ab = b - a;
        let l2 = ab.dot(&ab);
        let u = if l2 > 0.0 {
            ((x - a).dot(&ab) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = a + (b - a) * u;
        let d2 = (q - x).norm_squared();
        if d2 <= best.2 {
            best = (q, (i as f64 + u) * sp, d2);
        }
    }
    best
}

fn to_closest(curve: &Curve, found: (V3, f64, f64)) -> Closest {
    Closest {
        point: found.0,
        s: curve.normalize_s(found.1),
        distance: found.2.sqrt(),
    }
}

/// Global closest point on the whole polyline.
pub fn closest_point(curve: &Curve, x: V3) -> Closest {
    let n = curve.segment_count() as i64;
    to_closest(curve, search_segments(curve, x, 0, n - 1))
}

/// Closest point restricted to arc lengths `[s_from, s_to]` (segment granularity; wraps on closed curves).
pub fn closest_point_in(curve: &Curve, x: V3, s_from: f64, s_to: f64) -> Closest {
    let (lo, hi) = segment_range(curve, s_from, s_to);
    to_closest(curve, search_segments(curve, x, lo, hi))
}

fn segment_range(curve: &Curve, s_from: f64, s_to: f64) -> (i64, i64) {
    let sp = curve.spacing();
    let lo = (s_from / sp).floor() as i64;
    let hi = ((s_to / sp).ceil() as i64 - 1).max(lo);
    (lo, hi)
}

/// Circumradius (mm) of triangle `a, b, c`; `+inf` when collinear within [`COLLINEAR_TOL`].
pub fn circumradius(a: V3, b: V3, c: V3) -> f64 {
    let ab = b - a;
    let ac = c - a;
    let bc = c - b;
    let (lab, lac, lbc) = (ab.norm(), ac.norm(), bc.norm());
    let cr = ab.cross(&ac).norm();
    if lab == 0.0 || lac == 0.0 || lbc == 0.0 || cr <= COLLINEAR_TOL * lab * lac {
        return f64::INFINITY;
    }
    lab * lac * lbc / (2.0 * cr)
}

/// Radius of curvature (mm) at arc length `s`: circumradius of the points at `s - h`, `s`, `s + h`.
///
/// `h` is rounded to a whole number of spacings (at least one). On an open curve the triple is shifted
/// inwards near the ends; on a closed one it wraps.
pub fn radius_of_curvature(curve: &Curve, s: f64, h: f64) -> f64 {
    let sp = curve.spacing();
    let len = curve.length();
    let k = if h.is_finite() {
        (h / sp).round().max(1.0)
    } else {
        1.0
    };
    let mut hh = k * sp;
    let c = if curve.is_closed() {
        if 2.0 * hh >= len {
            hh = len / 3.0;
        }
        s
    } else {
        if 2.0 * hh > len {
            hh = len / 2.0;
        }
        s.clamp(hh, len - hh)
    };
    circumradius(
        curve.point_at(c - hh),
        curve.point_at(c),
        curve.point_at(c + hh),
    )
}

/// The local state for a cursor at `x` with velocity `vel`, given its closest point on `curve`.
pub fn local_state(
    curve: &Curve,
    closest: &Closest,
    x: V3,
    vel: V3,
    is_track: bool,
    h: f64,
) -> LocalState {
    let e = closest.point - x;
    LocalState {
        ex: e[0],
        ey: e[1],
        ez: e[2],
        e: e.norm(),
        rc: radius_of_curvature(curve, closest.s, h),
        v: vel.norm(),
        is_track: if is_track { 1.0 } else { 0.0 },
    }
}

/// Stateless local state using the global closest point (no branch tracking).
pub fn global_state(curve: &Curve, x: V3, vel: V3, is_track: bool) -> LocalState {
    let c = closest_point(curve, x);
    local_state(curve, &c, x, vel, is_track, DEFAULT_RC_H_MM)
}

/// Tracker window and recovery parameters (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    /// Arc length searched behind the last closest point (mm): small backtracking.
    pub back_mm: f64,
    /// Arc length searched ahead of the last closest point (mm): forward progress.
    pub ahead_mm: f64,
    /// Windowed minus global distance (mm) that counts as "on the wrong branch".
    pub margin_mm: f64,
    /// Consecutive mismatched samples before re-seating on the global closest point.
    pub recover_samples: u32,
    /// Windowed > factor × global (and over the margin) re-seats at once.
    pub jump_factor: f64,
    /// `h` for the radius of curvature (mm).
    pub rc_h_mm: f64,
}

impl TrackerConfig {
    /// Defaults with `recover_samples` set to [`RECOVER_S`] worth of samples at `hz` (at least 1).
    pub fn for_rate(hz: f64) -> TrackerConfig {
        let n = if hz.is_finite() && hz > 0.0 {
            (RECOVER_S * hz).ceil().max(1.0) as u32
        } else {
            1
        };
        TrackerConfig {
            back_mm: 10.0,
            ahead_mm: 30.0,
            margin_mm: 5.0,
            recover_samples: n,
            jump_factor: 3.0,
            rc_h_mm: DEFAULT_RC_H_MM,
        }
    }
}

impl Default for TrackerConfig {
    /// [`TrackerConfig::for_rate`] at the task's 30 Hz.
    fn default() -> Self {
        TrackerConfig::for_rate(30.0)
    }
}

/// Branch-keeping closest-point search along a curve (see the module doc for the rule).
#[derive(Debug, Clone)]
pub struct Tracker {
    /// The reference curve.
    curve: Curve,
    /// Window and recovery parameters.
    cfg: TrackerConfig,
    /// Arc length of the last closest point: the window is centred here.
    last_s: f64,
    /// Consecutive samples on which the window looked like the wrong branch.
    mismatch: u32,
    /// How many times the tracker re-seated on the global closest point (diagnostics, tests).
    reseats: u64,
}

/// Cap on window slides per sample (each slide moves up to `ahead_mm`).
const MAX_SLIDES: usize = 64;

impl Tracker {
    /// A tracker at the start of `curve` with [`TrackerConfig::default`] (30 Hz).
    pub fn new(curve: Curve) -> Tracker {
        Tracker::with_config(curve, TrackerConfig::default())
    }

    /// A tracker at the start of `curve`.
    pub fn with_config(curve: Curve, cfg: TrackerConfig) -> Tracker {
        Tracker {
            curve,
            cfg,
            last_s: 0.0,
            mismatch: 0,
            reseats: 0,
        }
    }

    /// The reference curve.
    pub fn curve(&self) -> &Curve {
        &self.curve
    }

    /// The parameters.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// Arc length of the last closest point (mm).
    pub fn last_s(&self) -> f64 {
        self.last_s
    }

    /// Number of recoveries (re-seats on the global closest point) so far.
    pub fn reseats(&self) -> u64 {
        self.reseats
    }

    /// New trial: back to the start of the curve.
    pub fn reset(&mut self) {
        self.last_s = 0.0;
        self.mismatch = 0;
    }

    /// Put the window at arc length `s` (e.g. to hand over from another tracker).
    pub fn seat(&mut self, s: f64) {
        self.last_s = self.curve.normalize_s(s);
        self.mismatch = 0;
    }

    fn window(&self, x: V3, center: f64) -> (V3, f64, f64) {
        let (lo, hi) = segment_range(
            &self.curve,
            center - self.cfg.back_mm,
            center + self.cfg.ahead_mm,
        );
        search_segments(&self.curve, x, lo, hi)
    }

    /// The closest point on the tracked branch; updates the window.
    pub fn locate(&mut self, x: V3) -> Closest {
        let sp = self.curve.spacing();
        let len = self.curve.length();
        let closed = self.curve.is_closed();
        let mut center = self.last_s;
        let mut best = self.window(x, center);
        for _ in 0..MAX_SLIDES {
            let lo = center - self.cfg.back_mm;
            let hi = center + self.cfg.ahead_mm;
            let at_hi = best.1 >= hi - sp && (closed || hi < len);
            let at_lo = best.1 <= lo + sp && (closed || lo > 0.0);
            if !(at_hi || at_lo) {
                break;
            }
            let next = self.window(x, best.1);
            if next.2 < best.2 * (1.0 - 1e-12) - 1e-18 {
                center = best.1;
                best = next;
            } else {
                break;
            }
        }
        let mut found = to_closest(&self.curve, best);
        if found.distance > self.cfg.margin_mm {
            let g = closest_point(&self.curve, x);
            let excess = found.distance - g.distance;
            if excess > self.cfg.margin_mm {
                self.mismatch += 1;
                if found.distance > self.cfg.jump_factor * g.distance
                    || self.mismatch >= self.cfg.recover_samples
                {
                    found = g;
                    self.mismatch = 0;
                    self.reseats += 1;
                }
            } else {
                self.mismatch = 0;
            }
        } else {
            self.mismatch = 0;
        }
        self.last_s = found.s;
        found
    }

    /// The local state of a cursor at `x` moving at `vel`; updates the window.
    pub fn update(&mut self, x: V3, vel: V3, is_track: bool) -> LocalState {
        let c = self.locate(x);
        local_state(&self.curve, &c, x, vel, is_track, self.cfg.rc_h_mm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::curves::build;

    #[test]
    fn the_phase_rule_counts_half_and_above_as_tracking_and_nan_as_returning() {
        assert!(is_tracking(1.0) && is_tracking(0.5));
        assert!(!is_tracking(0.0) && !is_tracking(0.49) && !is_tracking(f64::NAN));
        let mut s = LocalState::from_array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0]);
        assert!(s.tracking());
        s.is_track = f64::NAN;
        assert!(!s.tracking());
    }

    fn none() -> &'static [(&'static str, f64)] {
        &[]
    }

    #[test]
    fn circle_rc_matches_radius_in_tilted_planes() {
        for &r in &[10.0, 25.0, 40.0, 75.0] {
            for &tilt in &[0.0, 30.0, -65.0] {
                let c = build("circle", &[("radius", r), ("tilt_deg", tilt)]).unwrap();
                let mut s = 0.0;
                while s < c.length() {
                    let rc = radius_of_curvature(&c, s, DEFAULT_RC_H_MM);
                    assert!(
                        (rc - r).abs() / r < 0.01,
                        "R={r} tilt={tilt} s={s}: rc={rc}"
                    );
                    s += 0.37;
                }
                // Through the full pipeline, from a cursor off the curve.
                let st = global_state(&c, V3::new(0.5 * r, 0.0, 0.0), V3::zeros(), true);
                assert!((st.rc - r).abs() / r < 0.01);
            }
        }
    }

    #[test]
    fn helix_rc_matches_analytic() {
        let (r, pitch) = (30.0, 10.0);
        let c = build("helix", &[("radius", r), ("pitch", pitch)]).unwrap();
        let b = pitch / std::f64::consts::TAU;
        let expect = (r * r + b * b) / r;
        let rc = radius_of_curvature(&c, c.length() / 2.0, DEFAULT_RC_H_MM);
        assert!((rc - expect).abs() / expect < 0.01, "{rc} vs {expect}");
    }

    #[test]
    fn line_rc_is_infinite_and_square_sides_too() {
        let c = build("line", none()).unwrap();
        for k in 0..20 {
            let s = c.length() * k as f64 / 19.0;
            assert_eq!(radius_of_curvature(&c, s, DEFAULT_RC_H_MM), f64::INFINITY);
        }
        let sq = build("square", &[("side", 80.0)]).unwrap();
        // Middle of the bottom side (the start) is straight; the corner at s = 40 is sharp.
        assert_eq!(radius_of_curvature(&sq, 0.0, 5.0), f64::INFINITY);
        let corner = radius_of_curvature(&sq, 40.0, 5.0);
        assert!(corner.is_finite() && corner < 5.0, "{corner}");
    }

    #[test]
    fn known_offset_gives_exact_error_vector() {
        let c =
            Curve::from_points(&[V3::new(0.0, 0.0, 0.0), V3::new(100.0, 0.0, 0.0)], 1.0).unwrap();
        let x = V3::new(37.25, 3.0, -4.0);
        let st = global_state(&c, x, V3::new(3.0, 4.0, 12.0), true);
        assert_eq!(st.error(), V3::new(0.0, -3.0, 4.0));
        assert_eq!(st.e, 5.0);
        assert_eq!(st.v, 13.0);
        assert_eq!(st.is_track, 1.0);
        let c2 = closest_point(&c, x);
        assert!((c2.s - 37.25).abs() < 1e-12);
        // Beyond the end: the end point is closest.
        let st = global_state(&c, V3::new(110.0, 0.0, 0.0), V3::zeros(), false);
        assert_eq!(st.error(), V3::new(-10.0, 0.0, 0.0));
        assert_eq!(st.is_track, 0.0);
        assert_eq!(st.to_f32()[3], 10.0);
    }

    /// Walk a cursor along one branch of the figure eight with a 2 mm offset towards the other branch
    /// (3 mm away at the crossing). The global search jumps branches; the tracker must not.
    #[test]
    fn figure8_crossing_keeps_branch() {
        let gap = 3.0;
        let c = build("figure8", &[("gap", gap)]).unwrap();
        // First crossing (t = pi) is where z = -gap/2; the other branch is above it.
        let s_cross = closest_point(&c, V3::new(0.0, 0.0, -gap / 2.0)).s;
        assert!(s_cross > 50.0 && s_cross < c.length() / 2.0);
        let mut tracker = Tracker::new(c.clone());
        let mut prev_t: Option<f64> = None;
        let mut prev_g: Option<f64> = None;
        let mut global_jumped = false;
        let mut s = 0.0;
        while s < s_cross + 40.0 {
            let x = c.point_at(s) + V3::new(0.0, 0.0, 2.0);
            let t = tracker.locate(x).s;
            let g = closest_point(&c, x).s;
            if let Some(p) = prev_t {
                // Arc-length step, wrapped (the loop's start is also its end).
                let l = c.length();
                let ds = (t - p + l / 2.0).rem_euclid(l) - l / 2.0;
                assert!(
                    ds > -1.0 && ds < 4.0,
                    "tracker jumped from {p} to {t} at s={s}"
                );
            }
            if let Some(p) = prev_g {
                if (g - p).abs() > 50.0 {
                    global_jumped = true;
                }
            }
            prev_t = Some(t);
            prev_g = Some(g);
            s += 2.0;
        }
        assert!(
            global_jumped,
            "test is vacuous: the global search never switched branch"
        );
        assert_eq!(tracker.reseats(), 0);
        assert!((tracker.last_s() - (s_cross + 40.0)).abs() < 3.0);
    }

    #[test]
    fn helix_close_turns_keep_turn() {
        let pitch = 4.0;
        let c = build("helix", &[("radius", 30.0), ("pitch", pitch)]).unwrap();
        let mut tracker = Tracker::new(c.clone());
        let mut global_wrong = 0;
        let mut prev = 0.0;
        let mut s = 0.0;
        while s < c.length() - 200.0 {
            // 3 mm up: 1 mm from the next turn.
            let x = c.point_at(s) + V3::new(0.0, 0.0, 3.0);
            let st = tracker.update(x, V3::zeros(), true);
            assert!((st.e - 3.0).abs() < 0.05, "s={s}: e={}", st.e);
            assert!(tracker.last_s() >= prev - 0.5);
            prev = tracker.last_s();
            if closest_point(&c, x).distance < 2.0 {
                global_wrong += 1;
            }
            s += 3.0;
        }
        assert!(
            global_wrong > 10,
            "the global search would have switched turns"
        );
        assert_eq!(tracker.reseats(), 0);
    }

    #[test]
    fn fast_motion_is_followed_by_sliding_window() {
        let c = build("circle", &[("radius", 40.0)]).unwrap();
        let mut tracker = Tracker::new(c.clone());
        // 70 mm per sample, more than the 30 mm look-ahead.
        for k in 1..3 {
            let s = 70.0 * k as f64;
            let got = tracker.locate(c.point_at(s));
            assert!((got.s - s).abs() < 1e-6, "{} vs {s}", got.s);
        }
        assert_eq!(tracker.reseats(), 0);
    }

    #[test]
    fn teleport_reseats_at_once() {
        let c = build("figure8", none()).unwrap();
        let mut tracker = Tracker::new(c.clone());
        tracker.locate(c.point_at(20.0));
        let far = c.point_at(250.0);
        let got = tracker.locate(far);
        assert!((got.s - 250.0).abs() < 1e-6);
        assert_eq!(tracker.reseats(), 1);
        tracker.reset();
        assert_eq!(tracker.last_s(), 0.0);
    }

    #[test]
    fn sustained_mismatch_reseats_after_n_samples() {
        // Turns 20 mm apart: 14 mm above turn k is 6 mm below turn k+1 (excess 8 > 5, ratio 2.3 < 3).
        let c = build(
            "helix",
            &[("radius", 30.0), ("pitch", 20.0), ("turns", 3.0)],
        )
        .unwrap();
        let cfg = TrackerConfig::for_rate(30.0);
        assert_eq!(cfg.recover_samples, 9);
        let mut tracker = Tracker::with_config(c.clone(), cfg);
        let s0 = 100.0;
        tracker.locate(c.point_at(s0));
        let x = c.point_at(s0) + V3::new(0.0, 0.0, 14.0);
        for _ in 0..cfg.recover_samples - 1 {
            let got = tracker.locate(x);
            assert!((got.distance - 14.0).abs() < 0.1);
        }
        assert_eq!(tracker.reseats(), 0);
        let got = tracker.locate(x);
        assert_eq!(tracker.reseats(), 1);
        assert!((got.distance - 6.0).abs() < 0.1, "{}", got.distance);
        assert!(got.s > s0 + 150.0);
    }

    #[test]
    fn small_mismatch_never_reseats() {
        let c = build("helix", &[("radius", 30.0), ("pitch", 20.0)]).unwrap();
        let mut tracker = Tracker::new(c.clone());
        tracker.locate(c.point_at(100.0));
        // 12 mm above, 8 mm below the next turn: excess 4 < margin.
        let x = c.point_at(100.0) + V3::new(0.0, 0.0, 1.0) * 12.0;
        for _ in 0..100 {
            tracker.locate(x);
        }
        assert_eq!(tracker.reseats(), 0);
        // Still on the same turn: the foot of the perpendicular is a little along the rising helix.
        assert!(
            (tracker.last_s() - 100.0).abs() < 5.0,
            "{}",
            tracker.last_s()
        );
        let local = closest_point_in(&c, x, 80.0, 120.0);
        assert!((tracker.last_s() - local.s).abs() < 1e-9);
    }
}
