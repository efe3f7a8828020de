//! The simulated patient: a hand tracking a curve at a pace, then returning to the start, trial after
//! trial. The hand is a damped spring (per unit mass) pulled towards a reference point that moves along
//! the curve with a lag; motor noise (Ornstein–Uhlenbeck offset of the reference), drift episodes (the
//! reference wanders off the path, perpendicular to it) and hesitations (the reference stops) make it
//! err; an external force (the ER assistance, N) acts on the same dynamics, so assistance really
//! reduces the error, and while it pushes (more than [`GUIDED_FORCE_N`]) a drift episode fades with the
//! subject's `guided_recovery_s` (haptic guidance helps the patient find the path again, so an assisted
//! drift is shorter than an unassisted one). Deterministic for a seed: event times are drawn from their own generator, so the
//! episode timeline does not depend on the step size.

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Exp, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::control::Phase;
use crate::curves::Curve;
use crate::V3;

/// Largest internal integration step (s); `step` splits longer steps.
pub const MAX_SUBSTEP_S: f64 = 0.001;
/// Number of presets [`Subject::preset`] accepts (ids `1..=PRESET_COUNT`).
pub const PRESET_COUNT: u32 = 9;
/// The hand counts as arrived at a point within this distance (mm).
const ARRIVE_MM: f64 = 5.0;
/// Longest wait at the end of the curve before returning anyway (s).
const END_HOLD_S: f64 = 1.5;
/// Longest wait at the start after the return reference arrived (s).
const RETURN_TIMEOUT_S: f64 = 2.0;
/// An external force above this (N) counts as guidance: an active drift fades (see the module doc).
pub const GUIDED_FORCE_N: f64 = 0.05;

fn default_guided_recovery_s() -> f64 {
    0.5
}

fn default_one() -> f64 {
    1.0
}

fn default_slip_s() -> [f64; 2] {
    [0.35, 0.6]
}

/// Parameters of a simulated patient. Units: mm, s, kg, rad/s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Subject {
    /// Subject number (presets are 1..=9).
    pub id: u32,
    /// 0 mild ... 1 severe; documents how the parameters were chosen.
    pub impairment: f64,
    /// Tracking pace along the curve (mm/s).
    pub pace_mm_s: f64,
    /// Pace of the straight-line return to the start (mm/s).
    pub return_pace_mm_s: f64,
    /// Natural frequency of the hand's spring (rad/s): the patient's own correction stiffness.
    pub omega_rad_s: f64,
    /// Damping ratio of the hand.
    pub zeta: f64,
    /// Effective mass moved by the external force (kg): 1 N gives 1000/m mm/s².
    pub mass_kg: f64,
    /// Lag of the reference behind the curve-progress target (s, times the pace gives mm).
    pub lag_s: f64,
    /// Standard deviation of the motor-noise offset per axis (mm).
    pub noise_mm: f64,
    /// Correlation time of the motor noise (s).
    pub noise_tau_s: f64,
    /// Share of the motor noise left while the patient hesitates (the hand at rest): 1 for noise that
    /// does not depend on movement, below 1 for an action tremor, which fades when the hand stops.
    #[serde(default = "default_one")]
    pub hesitation_noise_share: f64,
    /// Mean rate of drift episodes (drifts and slips) while tracking (1/s).
    pub drift_rate_hz: f64,
    /// Range of the drift amplitude (mm).
    pub drift_mm: [f64; 2],
    /// Range of the drift duration (s), including the 0.5 s rise and fall.
    pub drift_s: [f64; 2],
    /// Share of the episodes that are short slips instead of drifts (same amplitude, `slip_s` long):
    /// excursions the patient corrects alone, before a therapist who waits would step in.
    #[serde(default)]
    pub slip_share: f64,
    /// Range of the slip duration (s), including the rise and fall.
    #[serde(default = "default_slip_s")]
    pub slip_s: [f64; 2],
    /// Mean rate of hesitations (stops) while tracking (1/s).
    pub hesitation_rate_hz: f64,
    /// Range of the hesitation duration (s).
    pub hesitation_s: [f64; 2],
    /// Rest at the start before the next trial (s, `is_track` still 0).
    pub rest_s: f64,
    /// Time constant (s) with which a drift fades while the assistance force guides the hand.
    #[serde(default = "default_guided_recovery_s")]
    pub guided_recovery_s: f64,
}

impl Subject {
    /// Preset subject `i` in `1..=9`, impairment rising with `i` (1 mild, 9 severe), with a per-subject
    /// jitter of ±10 % on each parameter. `None` outside that range.
    pub fn preset(i: u32) -> Option<Subject> {
        if !(1..=PRESET_COUNT).contains(&i) {
            return None;
        }
        let impairment = (i - 1) as f64 / (PRESET_COUNT - 1) as f64;
        Some(Subject::generated(i, impairment, 0x1A27_0000 + i as u64))
    }

    /// All presets, 1..=9.
    pub fn presets() -> Vec<Subject> {
        (1..=PRESET_COUNT).filter_map(Subject::preset).collect()
    }

    /// A subject with the given impairment (0..1, clamped) and a parameter jitter drawn from `seed`.
    pub fn generated(id: u32, impairment: f64, seed: u64) -> Subject {
        let k = if impairment.is_finite() {
            impairment.clamp(0.0, 1.0)
        } else {
            0.5
        };
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut j = |v: f64| v * (1.0 + 0.1 * rng.random_range(-1.0..=1.0));
        let mix = |a: f64, b: f64| a + (b - a) * k;
        Subject {
            id,
            impairment: k,
            pace_mm_s: j(mix(40.0, 25.0)),
            return_pace_mm_s: j(mix(60.0, 40.0)),
            omega_rad_s: j(mix(12.0, 6.0)),
            zeta: j(mix(0.9, 0.7)),
            mass_kg: j(1.0),
            lag_s: j(mix(0.1, 0.35)),
            noise_mm: j(mix(0.6, 2.5)),
            noise_tau_s: j(0.25),
            hesitation_noise_share: 1.0,
            drift_rate_hz: j(mix(1.0 / 5.0, 1.0 / 3.5)),
            drift_mm: [j(mix(10.0, 14.0)), j(mix(16.0, 35.0))],
            drift_s: [j(mix(2.0, 3.0)), j(mix(3.0, 6.0))],
            slip_share: j(mix(0.4, 0.3)),
            slip_s: [j(0.35), j(0.6)],
            hesitation_rate_hz: j(mix(1.0 / 30.0, 1.0 / 10.0)),
            hesitation_s: [j(mix(0.5, 1.0)), j(mix(1.5, 3.0))],
            rest_s: 0.5,
            guided_recovery_s: j(mix(0.3, 0.7)),
        }
    }
}

/// A drift episode: the reference moves off the path along `dir` with a smooth envelope.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Drift {
    start: f64,
    duration: f64,
    dir: V3,
    amp_mm: f64,
}

impl Drift {
    fn offset(&self, t: f64) -> V3 {
        let tau = t - self.start;
        let ramp = (self.duration / 3.0).min(0.5);
        let env = if tau <= 0.0 || tau >= self.duration {
            0.0
        } else if tau < ramp {
            smoothstep(tau / ramp)
        } else if tau > self.duration - ramp {
            smoothstep((self.duration - tau) / ramp)
        } else {
            1.0
        };
        self.dir * (self.amp_mm * env)
    }
}

fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// One observation of the simulated hand.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HandSample {
    /// Patient time (s) since creation.
    pub t: f64,
    /// Cursor position (mm).
    pub pos: V3,
    /// Cursor velocity (mm/s).
    pub vel: V3,
    /// Tracking (true) or returning (false).
    pub is_track: bool,
    /// Same as `is_track`, as the ER phase.
    pub phase: Phase,
    /// Trial number, from 0.
    pub trial: u32,
    /// Curve-progress target: arc length the patient is aiming for (mm, before the lag).
    pub target_s: f64,
    /// The patient's current reference point without noise and drift (mm).
    pub reference: V3,
    /// A drift episode is active (ground truth for evaluation).
    pub drifting: bool,
    /// A hesitation is active (ground truth for evaluation).
    pub hesitating: bool,
}

/// The simulated hand (see the module doc).
#[derive(Debug, Clone)]
pub struct Patient {
    /// Parameters.
    subject: Subject,
    /// The curve being tracked.
    curve: Curve,
    /// Episode onsets, directions, sizes and durations.
    events: Pcg64Mcg,
    /// Motor noise, one draw per substep.
    noise_rng: Pcg64Mcg,
    /// Time since creation (s).
    t: f64,
    /// Hand position (mm).
    pos: V3,
    /// Hand velocity (mm/s).
    vel: V3,
    /// Tracking or returning.
    phase: Phase,
    /// Trial counter.
    trial: u32,
    /// Unclamped progress target (mm); the reference is at `target_s - pace * lag`, clamped to the curve.
    target_s: f64,
    /// Time spent at the end of the curve waiting to arrive (s).
    end_hold: f64,
    /// Where the return started (mm).
    ret_from: V3,
    /// Distance covered by the return reference (mm).
    ret_progress: f64,
    /// Time since the return reference arrived (s).
    ret_wait: f64,
    /// Time rested at the start (s).
    rest: f64,
    /// Motor-noise offset of the reference (mm).
    noise: V3,
    /// Active drift episode.
    drift: Option<Drift>,
    /// Next drift onset (s).
    next_drift: f64,
    /// End of the active hesitation (s).
    hesitation_until: Option<f64>,
    /// Next hesitation onset (s).
    next_hesitation: f64,
}

fn draw_exp(rng: &mut Pcg64Mcg, rate: f64) -> f64 {
    match Exp::new(rate) {
        Ok(d) if rate > 0.0 && rate.is_finite() => d.sample(rng),
        _ => f64::INFINITY,
    }
}

fn draw_range(rng: &mut Pcg64Mcg, r: [f64; 2]) -> f64 {
    let (a, b) = if r[0] <= r[1] {
        (r[0], r[1])
    } else {
        (r[1], r[0])
    };
    if b > a {
        rng.random_range(a..=b)
    } else {
        a
    }
}

impl Patient {
    /// A patient at the start of `curve`, at rest, tracking trial 0.
    pub fn new(subject: Subject, curve: Curve, seed: u64) -> Patient {
        let mut events = Pcg64Mcg::seed_from_u64(seed ^ 0x5EED_E7E7);
        let noise_rng = Pcg64Mcg::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x0415E);
        let next_drift = draw_exp(&mut events, subject.drift_rate_hz);
        let next_hesitation = draw_exp(&mut events, subject.hesitation_rate_hz);
        let start = curve.start();
        Patient {
            subject,
            curve,
            events,
            noise_rng,
            t: 0.0,
            pos: start,
            vel: V3::zeros(),
            phase: Phase::Tracking,
            trial: 0,
            target_s: 0.0,
            end_hold: 0.0,
            ret_from: start,
            ret_progress: 0.0,
            ret_wait: 0.0,
            rest: 0.0,
            noise: V3::zeros(),
            drift: None,
            next_drift,
            hesitation_until: None,
            next_hesitation,
        }
    }

    /// The parameters.
    pub fn subject(&self) -> &Subject {
        &self.subject
    }

    /// The curve being tracked.
    pub fn curve(&self) -> &Curve {
        &self.curve
    }

    /// Curve-progress target (mm), clamped to the curve.
    pub fn target_s(&self) -> f64 {
        self.target_s.clamp(0.0, self.curve.length())
    }

    /// The curve-progress target point (mm).
    pub fn target_point(&self) -> V3 {
        self.curve.point_at(self.target_s())
    }

    /// Current trial number.
    pub fn trial(&self) -> u32 {
        self.trial
    }

    /// The current state without advancing time.
    pub fn sample(&self) -> HandSample {
        HandSample {
            t: self.t,
            pos: self.pos,
            vel: self.vel,
            is_track: self.phase.is_tracking(),
            phase: self.phase,
            trial: self.trial,
            target_s: self.target_s(),
            reference: self.reference_clean(),
            drifting: self.drift.is_some(),
            hesitating: self.hesitation_until.is_some(),
        }
    }

    /// Advance by `dt` seconds under `external_force_n` (N, held constant over `dt`), in internal
    /// substeps of at most [`MAX_SUBSTEP_S`]. A non-positive or non-finite `dt` changes nothing.
    pub fn step(&mut self, dt: f64, external_force_n: V3) -> HandSample {
        if dt.is_finite() && dt > 0.0 {
            let force = if external_force_n.iter().all(|f| f.is_finite()) {
                external_force_n
            } else {
                V3::zeros()
            };
            let n = (dt / MAX_SUBSTEP_S - 1e-9).ceil().max(1.0) as usize;
            let h = dt / n as f64;
            for _ in 0..n {
                self.substep(h, force);
            }
        }
        self.sample()
    }

    fn ref_s(&self) -> f64 {
        (self.target_s - self.subject.pace_mm_s * self.subject.lag_s)
            .clamp(0.0, self.curve.length())
    }

    fn reference_clean(&self) -> V3 {
        match self.phase {
            Phase::Tracking => self.curve.point_at(self.ref_s()),
            Phase::Returning => {
                let d = self.ret_from.metric_distance(&self.curve.start());
                let u = if d > 0.0 {
                    (self.ret_progress / d).min(1.0)
                } else {
                    1.0
                };
                self.ret_from + (self.curve.start() - self.ret_from) * u
            }
        }
    }

    fn update_events(&mut self) {
        let t = self.t;
        if let Some(d) = self.drift {
            if t >= d.start + d.duration {
                self.drift = None;
            }
        }
        if let Some(end) = self.hesitation_until {
            if t >= end {
                self.hesitation_until = None;
            }
        }
        while t >= self.next_drift {
            if self.phase.is_tracking() && self.drift.is_none() {
                let tangent = self.curve.tangent_at(self.ref_s());
                let mut dir = V3::zeros();
                for _ in 0..8 {
                    let g = V3::new(
                        StandardNormal.sample(&mut self.events),
                        StandardNormal.sample(&mut self.events),
                        StandardNormal.sample(&mut self.events),
                    );
                    let perp = g - tangent * g.dot(&tangent);
                    let l = perp.norm();
                    if l > 1e-3 {
                        dir = perp * (1.0 / l);
                        break;
                    }
                }
                let amp_mm = draw_range(&mut self.events, self.subject.drift_mm);
                let slip = self
                    .events
                    .random_bool(self.subject.slip_share.clamp(0.0, 1.0));
                let range = if slip {
                    self.subject.slip_s
                } else {
                    self.subject.drift_s
                };
                let duration = draw_range(&mut self.events, range).max(0.05);
                self.drift = Some(Drift {
                    start: t,
                    duration,
                    dir,
                    amp_mm,
                });
            }
            self.next_drift += draw_exp(&mut self.events, self.subject.drift_rate_hz);
        }
        while t >= self.next_hesitation {
            if self.phase.is_tracking() && self.hesitation_until.is_none() {
                let d = draw_range(&mut self.events, self.subject.hesitation_s);
                self.hesitation_until = Some(t + d);
            }
            self.next_hesitation += draw_exp(&mut self.events, self.subject.hesitation_rate_hz);
        }
    }

    fn substep(&mut self, h: f64, force: V3) {
        self.t += h;
        self.update_events();
        if force.norm() > GUIDED_FORCE_N {
            if let Some(d) = self.drift.as_mut() {
                d.amp_mm *= (-h / self.subject.guided_recovery_s.max(1e-3)).exp();
            }
        }
        let len = self.curve.length();
        match self.phase {
            Phase::Tracking => {
                if self.hesitation_until.is_none() {
                    self.target_s += self.subject.pace_mm_s * h;
                }
                if self.ref_s() >= len {
                    self.end_hold += h;
                    if self.pos.metric_distance(&self.curve.end()) < ARRIVE_MM
                        || self.end_hold > END_HOLD_S
                    {
                        self.phase = Phase::Returning;
                        self.ret_from = self.pos;
                        self.ret_progress = 0.0;
                        self.ret_wait = 0.0;
                        self.rest = 0.0;
                        self.drift = None;
                        self.hesitation_until = None;
                    }
                }
            }
            Phase::Returning => {
                let d = self.ret_from.metric_distance(&self.curve.start());
                self.ret_progress += self.subject.return_pace_mm_s * h;
                if self.ret_progress >= d {
                    self.ret_wait += h;
                    if self.pos.metric_distance(&self.curve.start()) < ARRIVE_MM
                        || self.ret_wait > RETURN_TIMEOUT_S
                    {
                        self.rest += h;
                    }
                    if self.rest >= self.subject.rest_s {
                        self.phase = Phase::Tracking;
                        self.trial += 1;
                        self.target_s = 0.0;
                        self.end_hold = 0.0;
                    }
                }
            }
        }
        // Motor noise: exact Ornstein-Uhlenbeck update, stationary std `noise_mm` per axis (times
        // `hesitation_noise_share` while hesitating).
        let tau = self.subject.noise_tau_s.max(1e-3);
        let a = (-h / tau).exp();
        let std = if self.hesitation_until.is_some() {
            self.subject.noise_mm * self.subject.hesitation_noise_share.max(0.0)
        } else {
            self.subject.noise_mm
        };
        let b = std * (1.0 - a * a).sqrt();
        for c in 0..3 {
            let z: f64 = StandardNormal.sample(&mut self.noise_rng);
            self.noise[c] = a * self.noise[c] + b * z;
        }
        let mut reference = self.reference_clean() + self.noise;
        if let Some(d) = self.drift {
            reference += d.offset(self.t);
        }
        let w = self.subject.omega_rad_s;
        let zeta = self.subject.zeta;
        let per_n = 1000.0 / self.subject.mass_kg.max(1e-3);
        let acc = (reference - self.pos) * (w * w) - self.vel * (2.0 * zeta * w) + force * per_n;
        // Semi-implicit Euler: stable for the stiffness and damping here at h <= 1 ms.
        self.vel += acc * h;
        self.pos += self.vel * h;
    }
}
