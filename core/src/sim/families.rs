//! Families of therapists, patients and curves for a wider, domain-randomised evaluation world: each
//! family is a kind of behaviour (or shape) written from how therapists and stroke patients plausibly
//! act, and `draw(seed)` picks one member of it with its parameters drawn from fixed ranges, so an
//! evaluation can range over therapists, patients and curves that the simulator was not tuned with.
//! The ranges are frozen (stated on each family); every drawn therapist leaves the return to the start
//! alone, like the clinic's therapists. Deterministic for a seed.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::curves::{build, Curve};
use crate::features::LocalState;
use crate::sim::patient::Subject;
use crate::sim::therapist::{
    History, HistoryParams, Hysteresis, HysteresisParams, OnStop, OnStopParams, Therapist,
};

/// A generator for one draw: `seed` mixed with a salt naming what is drawn, so the same seed gives
/// unrelated draws for a therapist, a patient and a curve.
fn rng(seed: u64, salt: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ salt)
}

/// Uniform in `[a, b]`.
fn uni(r: &mut Pcg64Mcg, a: f64, b: f64) -> f64 {
    r.random_range(a..=b)
}

/// `v` rounded to a multiple of `step`, so a drawn value prints short and reads back exactly.
fn round_to(v: f64, step: f64) -> f64 {
    let q = (v / step).round() * step;
    // Strip the binary noise of the multiplication (0.30000000000000004 -> 0.3).
    format!("{q:.6}").parse().unwrap_or(q)
}

/// Therapist families: rules for when to switch the assistance on, each a different clinical habit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TherapistFamily {
    /// The error-history rule ([`History`]): assists once the error has stayed above a threshold for a
    /// while and is not shrinking; releases after recovery, with hysteresis. Drawn: `on_mm` 6–10,
    /// `sustain_s` 0.3–0.45, `shrink_mm_s` 1.5–3, `trend_s` 0.3–0.5, `off_mm` 0.4–0.6 × `on_mm`,
    /// `release_s` 0.3–0.5, `delay_on_s` 0.15–0.25, `delay_off_s` 0.2–0.35 (so it presses 0.45–0.7 s
    /// after the error crosses `on_mm` and lets go 0.5–0.85 s after it falls below `off_mm`).
    History,
    /// Lets the patient try to correct first: the history rule with a longer wait and a more lenient
    /// trend check, stepping in only if the error is not coming down (even slowly). Drawn: `on_mm`
    /// 6–10, `sustain_s` 0.55–0.65, `shrink_mm_s` 0.5–1.2, `trend_s` 0.4–0.6, `off_mm` 0.5–0.7 ×
    /// `on_mm`, `release_s` 0.2–0.4, `delay_on_s` 0.2–0.25, `delay_off_s` 0.2–0.35 (it presses
    /// 0.75–0.9 s after the error crosses `on_mm`, still inside the model's one-second window).
    PatientFirst,
    /// A plain threshold on the error with a lower release threshold and human reaction delays, no
    /// sustain time and no trend check ([`Hysteresis`]). Drawn: `on_mm` 6–10, `off_mm` 0.4–0.7 ×
    /// `on_mm`, `delay_on_s` and `delay_off_s` 0.15–0.4.
    Hysteresis,
    /// Assists at small deviations, quickly, and does not wait to see whether the patient corrects
    /// (the history rule without the trend check). Drawn: `on_mm` 4–5.5, `sustain_s` 0.1–0.2,
    /// `off_mm` 0.5–0.7 × `on_mm`, `release_s` 0.15–0.3, `delay_on_s` 0.1–0.2, `delay_off_s` 0.15–0.3.
    TooOften,
    /// Assists when the patient has nearly stopped (hesitates), whatever the error ([`OnStop`]): the
    /// mean speed over `stop_s` below `stop_mm_s`; lets go once the mean speed over `resume_s` is above
    /// `resume_mm_s`. Drawn: `stop_mm_s` 10–14, `stop_s` 0.3–0.55, `resume_mm_s` 16–20, `resume_s`
    /// 0.4–0.55, `delay_on_s` and `delay_off_s` 0.2–0.35.
    OnStop,
}

impl TherapistFamily {
    /// Every therapist family.
    pub const ALL: [TherapistFamily; 5] = [
        TherapistFamily::History,
        TherapistFamily::PatientFirst,
        TherapistFamily::Hysteresis,
        TherapistFamily::TooOften,
        TherapistFamily::OnStop,
    ];

    /// `"history" | "patient-first" | "hysteresis" | "too-often" | "on-stop"`.
    pub fn name(self) -> &'static str {
        match self {
            TherapistFamily::History => "history",
            TherapistFamily::PatientFirst => "patient-first",
            TherapistFamily::Hysteresis => "hysteresis",
            TherapistFamily::TooOften => "too-often",
            TherapistFamily::OnStop => "on-stop",
        }
    }

    /// The family with this [`name`](TherapistFamily::name).
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.name() == s)
    }

    /// A therapist of this family with parameters drawn per subject from `seed` (deterministic; the
    /// ranges are on each variant). Never assists while the patient returns (`is_track` = 0), like
    /// the clinic's therapists.
    pub fn draw(self, seed: u64) -> DrawnTherapist {
        let mut r = rng(seed, 0x7E4A_9157 ^ ((self as u64) << 40));
        let mm = |r: &mut Pcg64Mcg, a: f64, b: f64| round_to(uni(r, a, b), 0.1);
        let s = |r: &mut Pcg64Mcg, a: f64, b: f64| round_to(uni(r, a, b), 0.01);
        let params: Vec<(&str, f64)> = match self {
            TherapistFamily::History => {
                let on = mm(&mut r, 6.0, 10.0);
                vec![
                    ("on_mm", on),
                    ("sustain_s", s(&mut r, 0.3, 0.45)),
                    ("shrink_mm_s", mm(&mut r, 1.5, 3.0)),
                    ("trend_s", s(&mut r, 0.3, 0.5)),
                    ("off_mm", round_to(on * uni(&mut r, 0.4, 0.6), 0.1)),
                    ("release_s", s(&mut r, 0.3, 0.5)),
                    ("delay_on_s", s(&mut r, 0.15, 0.25)),
                    ("delay_off_s", s(&mut r, 0.2, 0.35)),
                ]
            }
            TherapistFamily::PatientFirst => {
                let on = mm(&mut r, 6.0, 10.0);
                vec![
                    ("on_mm", on),
                    ("sustain_s", s(&mut r, 0.55, 0.65)),
                    ("shrink_mm_s", mm(&mut r, 0.5, 1.2)),
                    ("trend_s", s(&mut r, 0.4, 0.6)),
                    ("off_mm", round_to(on * uni(&mut r, 0.5, 0.7), 0.1)),
                    ("release_s", s(&mut r, 0.2, 0.4)),
                    ("delay_on_s", s(&mut r, 0.2, 0.25)),
                    ("delay_off_s", s(&mut r, 0.2, 0.35)),
                ]
            }
            TherapistFamily::Hysteresis => {
                let on = mm(&mut r, 6.0, 10.0);
                vec![
                    ("on_mm", on),
                    ("off_mm", round_to(on * uni(&mut r, 0.4, 0.7), 0.1)),
                    ("delay_on_s", s(&mut r, 0.15, 0.4)),
                    ("delay_off_s", s(&mut r, 0.15, 0.4)),
                ]
            }
            TherapistFamily::TooOften => {
                let on = mm(&mut r, 4.0, 5.5);
                vec![
                    ("on_mm", on),
                    ("sustain_s", s(&mut r, 0.1, 0.2)),
                    ("off_mm", round_to(on * uni(&mut r, 0.5, 0.7), 0.1)),
                    ("release_s", s(&mut r, 0.15, 0.3)),
                    ("delay_on_s", s(&mut r, 0.1, 0.2)),
                    ("delay_off_s", s(&mut r, 0.15, 0.3)),
                ]
            }
            TherapistFamily::OnStop => vec![
                ("stop_mm_s", mm(&mut r, 10.0, 14.0)),
                ("stop_s", s(&mut r, 0.3, 0.55)),
                ("resume_mm_s", mm(&mut r, 16.0, 20.0)),
                ("resume_s", s(&mut r, 0.4, 0.55)),
                ("delay_on_s", s(&mut r, 0.2, 0.35)),
                ("delay_off_s", s(&mut r, 0.2, 0.35)),
            ],
        };
        DrawnTherapist {
            family: self,
            params: params
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
        }
    }
}

/// A drawn therapist: its family and its drawn parameters by name (the fields of [`HistoryParams`],
/// [`HysteresisParams`] or [`OnStopParams`]; all finite, so they serialise as JSON numbers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DrawnTherapist {
    /// The family the therapist was drawn from.
    pub family: TherapistFamily,
    /// The drawn parameters, `(name, value)`; a parameter left out takes the family's default.
    pub params: Vec<(String, f64)>,
}

impl DrawnTherapist {
    /// The drawn parameter `name`, if present.
    pub fn param(&self, name: &str) -> Option<f64> {
        self.params.iter().find(|(k, _)| k == name).map(|p| p.1)
    }

    /// A fresh therapist with these parameters (a new one on every call). Its
    /// [`name`](Therapist::name) is the family's name, and it never assists while the patient returns.
    pub fn build(&self) -> Box<dyn Therapist> {
        let get = |name: &str, default: f64| self.param(name).unwrap_or(default);
        let history = |d: HistoryParams| HistoryParams {
            on_mm: get("on_mm", d.on_mm),
            sustain_s: get("sustain_s", d.sustain_s),
            shrink_mm_s: get("shrink_mm_s", d.shrink_mm_s),
            trend_s: get("trend_s", d.trend_s),
            off_mm: get("off_mm", d.off_mm),
            release_s: get("release_s", d.release_s),
            delay_on_s: get("delay_on_s", d.delay_on_s),
            delay_off_s: get("delay_off_s", d.delay_off_s),
        };
        let inner: Box<dyn Therapist> = match self.family {
            TherapistFamily::History | TherapistFamily::PatientFirst => {
                Box::new(History::new(history(HistoryParams::default()), false))
            }
            TherapistFamily::TooOften => {
                Box::new(History::new(history(HistoryParams::too_often()), false))
            }
            TherapistFamily::Hysteresis => {
                let d = HysteresisParams::default();
                Box::new(Hysteresis::new(
                    HysteresisParams {
                        on_mm: get("on_mm", d.on_mm),
                        off_mm: get("off_mm", d.off_mm),
                        delay_on_s: get("delay_on_s", d.delay_on_s),
                        delay_off_s: get("delay_off_s", d.delay_off_s),
                    },
                    false,
                ))
            }
            TherapistFamily::OnStop => {
                let d = OnStopParams::default();
                Box::new(OnStop::new(
                    OnStopParams {
                        stop_mm_s: get("stop_mm_s", d.stop_mm_s),
                        stop_s: get("stop_s", d.stop_s),
                        resume_mm_s: get("resume_mm_s", d.resume_mm_s),
                        resume_s: get("resume_s", d.resume_s),
                        delay_on_s: get("delay_on_s", d.delay_on_s),
                        delay_off_s: get("delay_off_s", d.delay_off_s),
                    },
                    false,
                ))
            }
        };
        Box::new(LeavesReturns {
            inner,
            name: self.family.name(),
            was_tracking: true,
        })
    }
}

/// A therapist who lets go the moment a return starts and stays off through it: the patient ends each
/// pass themselves, so the return is an event the therapist sees coming, not one to react to. The rule
/// inside starts afresh with each pass.
struct LeavesReturns {
    /// The rule while tracking.
    inner: Box<dyn Therapist>,
    /// The family's name.
    name: &'static str,
    /// The previous state was tracking.
    was_tracking: bool,
}

impl Therapist for LeavesReturns {
    fn decide(&mut self, state: &LocalState, t: f64) -> bool {
        if !state.tracking() {
            if self.was_tracking {
                self.inner.reset();
            }
            self.was_tracking = false;
            return false;
        }
        self.was_tracking = true;
        self.inner.decide(state, t)
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.was_tracking = true;
    }

    fn name(&self) -> &'static str {
        self.name
    }
}

/// Patient families: how a subject errs. Every family starts from [`Subject::generated`] with an
/// impairment drawn in 0.4–1.0 and the same stroke baseline on top — drift episodes 1.5 × and
/// hesitations 2.5 × as frequent, and a guided drift fading 3 × more slowly (the patient takes over from
/// the robot gradually) — then scales the fields that make its own kind of error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PatientFamily {
    /// Long slow drifts off the path that the patient does not notice soon and leaves slowly even when
    /// guided: drift durations × 1.6–2.2, the share of short slips × 0.2–0.4, the episode rate ×
    /// 0.8–1, the guided fade × 1.3–1.6 slower.
    Drifter,
    /// Many short slips the patient corrects alone: episode rate × 2–2.5, 65–80 % of them slips
    /// lasting from 0.3–0.4 s to 0.5–0.8 s.
    Slipper,
    /// Large fast motor noise, an action tremor: `noise_mm` × 2–3, `noise_tau_s` 0.04–0.08 s, and
    /// only 20–35 % of it left while the hand is at rest in a hesitation
    /// ([`Subject::hesitation_noise_share`]).
    Tremor,
    /// Frequent long hesitations (stops): hesitation rate × 1.6–2.4 over the baseline, durations ×
    /// 1.3–1.6.
    Hesitant,
}

impl PatientFamily {
    /// Every patient family.
    pub const ALL: [PatientFamily; 4] = [
        PatientFamily::Drifter,
        PatientFamily::Slipper,
        PatientFamily::Tremor,
        PatientFamily::Hesitant,
    ];

    /// `"drifter" | "slipper" | "tremor" | "hesitant"`.
    pub fn name(self) -> &'static str {
        match self {
            PatientFamily::Drifter => "drifter",
            PatientFamily::Slipper => "slipper",
            PatientFamily::Tremor => "tremor",
            PatientFamily::Hesitant => "hesitant",
        }
    }

    /// The family with this [`name`](PatientFamily::name).
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.name() == s)
    }

    /// A subject of this family (impairment and parameters drawn from `seed`, ranges on each variant).
    pub fn draw(self, id: u32, seed: u64) -> Subject {
        let mut r = rng(seed, 0x9A71_E475 ^ ((self as u64) << 40));
        let impairment = uni(&mut r, 0.4, 1.0);
        let mut s = Subject::generated(id, impairment, r.random());
        s.hesitation_rate_hz *= 2.5;
        s.drift_rate_hz *= 1.5;
        s.guided_recovery_s *= 3.0;
        match self {
            PatientFamily::Drifter => {
                let k = uni(&mut r, 1.6, 2.2);
                s.drift_s = s.drift_s.map(|d| d * k);
                s.slip_share *= uni(&mut r, 0.2, 0.4);
                s.drift_rate_hz *= uni(&mut r, 0.8, 1.0);
                s.guided_recovery_s *= uni(&mut r, 1.3, 1.6);
            }
            PatientFamily::Slipper => {
                s.drift_rate_hz *= uni(&mut r, 2.0, 2.5);
                s.slip_share = uni(&mut r, 0.65, 0.8);
                s.slip_s = [uni(&mut r, 0.3, 0.4), uni(&mut r, 0.5, 0.8)];
            }
            PatientFamily::Tremor => {
                s.noise_mm *= uni(&mut r, 2.0, 3.0);
                s.noise_tau_s = uni(&mut r, 0.04, 0.08);
                s.hesitation_noise_share = uni(&mut r, 0.2, 0.35);
            }
            PatientFamily::Hesitant => {
                s.hesitation_rate_hz *= uni(&mut r, 1.6, 2.4);
                let k = uni(&mut r, 1.3, 1.6);
                s.hesitation_s = s.hesitation_s.map(|d| d * k);
            }
        }
        s
    }
}

/// Curve families: kinds of shape, each with named library curves ([`crate::curves`]) whose
/// parameters are drawn in ranges that keep the extent at about 50–150 mm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum CurveFamily {
    /// Smooth, everywhere-curved loops and coils, no radius of curvature below about 12 mm and no
    /// branch passing within 8 mm of another: `circle` (radius 30–55, tilt ±40°), `helix` (radius
    /// 25–35, pitch 8–20, 1.5–3 turns), `trefoil` (scale 14–22), `spiral` (radius 12–20 out to 40–65,
    /// 1.5–2.5 turns, rise ±30).
    Smooth,
    /// Curves with straight runs (`rc` = inf): `stadium` (sides 50–90, radius 10–25, tilt ±30°),
    /// `rounded_square` (side 60–100, corner radius 5–15, tilt ±30°), `line` (90–140 mm long, through
    /// the origin ±10 mm in a drawn direction), the sharp `square` (side 60–100, tilt ±30°).
    Straight,
    /// Tight bends: the sharp-cornered `zigzag` (width 90–140, amplitude 12–25, 3–6 teeth) and the
    /// `meander` (3–5 legs 50–80 long, 14–22 apart, corner radius 3 to 8 mm but at most half the
    /// pitch, a hairpin).
    TightBends,
    /// Curves that cross themselves, two branches passing a few mm apart: `figure8` (width 40–70,
    /// height 20–40, depth 0–25, gap 1–6), `lissajous` 3:2 (width 35–50, height 25–35, phase 60–90°,
    /// depth 0–4), the three-petal `rose` (radius 30–45, lift 2–6). The last two also turn tightly at
    /// their edges and petal tips.
    SelfCrossing,
}

impl CurveFamily {
    /// Every curve family.
    pub const ALL: [CurveFamily; 4] = [
        CurveFamily::Smooth,
        CurveFamily::Straight,
        CurveFamily::TightBends,
        CurveFamily::SelfCrossing,
    ];

    /// `"smooth" | "straight" | "tight-bends" | "self-crossing"`.
    pub fn name(self) -> &'static str {
        match self {
            CurveFamily::Smooth => "smooth",
            CurveFamily::Straight => "straight",
            CurveFamily::TightBends => "tight-bends",
            CurveFamily::SelfCrossing => "self-crossing",
        }
    }

    /// The family with this [`name`](CurveFamily::name).
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.name() == s)
    }

    /// A curve of this family with drawn shape parameters (ranges on each variant). The label names
    /// the library curve and its parameters, e.g. `"stadium(side=70,radius=12,tilt_deg=-5)"`; the
    /// part in parentheses, given to [`crate::curves::parse_params`] and [`build`], gives the curve.
    pub fn draw(self, seed: u64) -> (String, Curve) {
        let mut r = rng(seed, 0xC0B7_E5A1 ^ ((self as u64) << 40));
        let int = |r: &mut Pcg64Mcg, a: f64, b: f64| uni(r, a, b).round();
        let tenth = |r: &mut Pcg64Mcg, a: f64, b: f64| round_to(uni(r, a, b), 0.1);
        let pick = |r: &mut Pcg64Mcg, names: &[&'static str]| names[r.random_range(0..names.len())];
        let (name, params): (&str, Vec<(&str, f64)>) = match self {
            CurveFamily::Smooth => match pick(&mut r, &["circle", "helix", "trefoil", "spiral"]) {
                "circle" => (
                    "circle",
                    vec![
                        ("radius", int(&mut r, 30.0, 55.0)),
                        ("tilt_deg", int(&mut r, -40.0, 40.0)),
                    ],
                ),
                "helix" => (
                    "helix",
                    vec![
                        ("radius", int(&mut r, 25.0, 35.0)),
                        ("pitch", int(&mut r, 8.0, 20.0)),
                        ("turns", tenth(&mut r, 1.5, 3.0)),
                    ],
                ),
                "trefoil" => ("trefoil", vec![("scale", int(&mut r, 14.0, 22.0))]),
                _ => (
                    "spiral",
                    vec![
                        ("r_start", int(&mut r, 12.0, 20.0)),
                        ("r_end", int(&mut r, 40.0, 65.0)),
                        ("turns", tenth(&mut r, 1.5, 2.5)),
                        ("rise", int(&mut r, -30.0, 30.0)),
                    ],
                ),
            },
            CurveFamily::Straight => {
                match pick(&mut r, &["stadium", "rounded_square", "line", "square"]) {
                    "stadium" => (
                        "stadium",
                        vec![
                            ("side", int(&mut r, 50.0, 90.0)),
                            ("radius", int(&mut r, 10.0, 25.0)),
                            ("tilt_deg", int(&mut r, -30.0, 30.0)),
                        ],
                    ),
                    "rounded_square" => (
                        "rounded_square",
                        vec![
                            ("side", int(&mut r, 60.0, 100.0)),
                            ("radius", int(&mut r, 5.0, 15.0)),
                            ("tilt_deg", int(&mut r, -30.0, 30.0)),
                        ],
                    ),
                    "line" => {
                        let half = uni(&mut r, 45.0, 70.0);
                        let az = uni(&mut r, -std::f64::consts::PI, std::f64::consts::PI);
                        let el = uni(&mut r, -0.5, 0.5);
                        let d = [az.cos() * el.cos(), az.sin() * el.cos(), el.sin()];
                        let c = [
                            uni(&mut r, -10.0, 10.0),
                            uni(&mut r, -10.0, 10.0),
                            uni(&mut r, -10.0, 10.0),
                        ];
                        let end = |k: usize, sign: f64| (c[k] + sign * half * d[k]).round();
                        (
                            "line",
                            vec![
                                ("x1", end(0, -1.0)),
                                ("y1", end(1, -1.0)),
                                ("z1", end(2, -1.0)),
                                ("x2", end(0, 1.0)),
                                ("y2", end(1, 1.0)),
                                ("z2", end(2, 1.0)),
                            ],
                        )
                    }
                    _ => (
                        "square",
                        vec![
                            ("side", int(&mut r, 60.0, 100.0)),
                            ("tilt_deg", int(&mut r, -30.0, 30.0)),
                        ],
                    ),
                }
            }
            CurveFamily::TightBends => match pick(&mut r, &["zigzag", "meander"]) {
                "zigzag" => (
                    "zigzag",
                    vec![
                        ("width", int(&mut r, 90.0, 140.0)),
                        ("amplitude", int(&mut r, 12.0, 25.0)),
                        ("teeth", int(&mut r, 3.0, 6.0)),
                    ],
                ),
                _ => {
                    let legs = int(&mut r, 3.0, 5.0);
                    let length = int(&mut r, 50.0, 80.0);
                    let pitch = int(&mut r, 14.0, 22.0);
                    let radius = int(&mut r, 3.0, (pitch / 2.0).min(8.0));
                    (
                        "meander",
                        vec![
                            ("legs", legs),
                            ("length", length),
                            ("pitch", pitch),
                            ("radius", radius),
                        ],
                    )
                }
            },
            CurveFamily::SelfCrossing => match pick(&mut r, &["figure8", "lissajous", "rose"]) {
                "figure8" => (
                    "figure8",
                    vec![
                        ("width", int(&mut r, 40.0, 70.0)),
                        ("height", int(&mut r, 20.0, 40.0)),
                        ("depth", int(&mut r, 0.0, 25.0)),
                        ("gap", tenth(&mut r, 1.0, 6.0)),
                    ],
                ),
                "lissajous" => (
                    "lissajous",
                    vec![
                        ("width", int(&mut r, 35.0, 50.0)),
                        ("height", int(&mut r, 25.0, 35.0)),
                        ("fx", 3.0),
                        ("fy", 2.0),
                        ("phase_deg", int(&mut r, 60.0, 90.0)),
                        ("depth", tenth(&mut r, 0.0, 4.0)),
                    ],
                ),
                _ => (
                    "rose",
                    vec![
                        ("radius", int(&mut r, 30.0, 45.0)),
                        ("petals", 3.0),
                        ("lift", tenth(&mut r, 2.0, 6.0)),
                    ],
                ),
            },
        };
        let label = format!(
            "{name}({})",
            params
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect::<Vec<_>>()
                .join(",")
        );
        let curve = build(name, &params)
            .unwrap_or_else(|e| panic!("drawn curve {label} does not build: {e}"));
        (label, curve)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::curves::parse_params;
    use crate::features::{radius_of_curvature, DEFAULT_RC_H_MM};
    use crate::sim::world::{SimSample, World, WorldConfig};

    const DT: f64 = 1.0 / 30.0;

    use crate::sim::therapist::test_state as st;

    /// Decisions of a fresh therapist over a profile `(e, v)(t)` of tracking states at 30 Hz.
    fn run(th: &DrawnTherapist, secs: f64, ev: impl Fn(f64) -> (f64, f64)) -> Vec<bool> {
        let mut t = th.build();
        (0..(secs / DT) as usize)
            .map(|k| {
                let time = k as f64 * DT;
                let (e, v) = ev(time);
                t.decide(&st(e, v, true), time)
            })
            .collect()
    }

    fn first_on(d: &[bool]) -> Option<f64> {
        d.iter().position(|&a| a).map(|k| k as f64 * DT)
    }

    /// A 120 s session at 30 Hz with the therapist's key switching the force (the demonstration).
    fn session(
        th: TherapistFamily,
        pf: PatientFamily,
        cf: CurveFamily,
        seed: u64,
    ) -> Vec<SimSample> {
        let cfg = WorldConfig {
            rate_hz: 30.0,
            seed,
            ..WorldConfig::default()
        };
        let (_, curve) = cf.draw(seed);
        let mut w = World::new(curve, pf.draw(1, seed), th.draw(seed).build(), cfg).unwrap();
        w.run(120.0)
    }

    /// Share of frames assisted and number of assisted episodes.
    fn assisted(s: &[SimSample]) -> (f64, usize) {
        let on = s.iter().filter(|x| x.label_on).count();
        let starts = s.windows(2).filter(|p| p[1].label_on && !p[0].label_on);
        let episodes = starts.count() + usize::from(s[0].label_on);
        (on as f64 / s.len() as f64, episodes)
    }

    /// Smallest distance between two points of the curve at least `apart` mm from each other along
    /// it (both ways round on a closed curve).
    fn closest_return(c: &Curve, apart: f64) -> f64 {
        let pts = c.points();
        let (sp, len) = (c.spacing(), c.length());
        let mut best = f64::INFINITY;
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                let d = (j - i) as f64 * sp;
                let along = if c.is_closed() { d.min(len - d) } else { d };
                if along >= apart {
                    best = best.min(pts[i].metric_distance(&pts[j]));
                }
            }
        }
        best
    }

    /// Radius of curvature every mm along the curve.
    fn radii(c: &Curve) -> Vec<f64> {
        let n = c.length() as usize;
        (0..=n)
            .map(|k| radius_of_curvature(c, k as f64, DEFAULT_RC_H_MM))
            .collect()
    }

    #[test]
    fn every_family_name_round_trips_and_unknown_names_are_refused() {
        for f in TherapistFamily::ALL {
            assert_eq!(TherapistFamily::from_name(f.name()), Some(f));
            assert_eq!(f.draw(1).build().name(), f.name());
        }
        for f in PatientFamily::ALL {
            assert_eq!(PatientFamily::from_name(f.name()), Some(f));
        }
        for f in CurveFamily::ALL {
            assert_eq!(CurveFamily::from_name(f.name()), Some(f));
        }
        assert_eq!(TherapistFamily::from_name("nobody"), None);
        assert_eq!(PatientFamily::from_name("History"), None);
        assert_eq!(CurveFamily::from_name(""), None);
    }

    #[test]
    fn draws_are_deterministic_for_a_seed_and_differ_across_seeds() {
        for f in TherapistFamily::ALL {
            assert_eq!(f.draw(7), f.draw(7));
            let distinct: std::collections::BTreeSet<String> =
                (0..10).map(|s| format!("{:?}", f.draw(s).params)).collect();
            assert_eq!(distinct.len(), 10, "{}", f.name());
            // Every parameter is finite (JSON-able) and builds the same therapist each time.
            assert!(f.draw(3).params.iter().all(|(_, v)| v.is_finite()));
        }
        for f in PatientFamily::ALL {
            assert_eq!(f.draw(4, 7), f.draw(4, 7));
            assert_eq!(f.draw(4, 7).id, 4);
            assert_ne!(f.draw(1, 7), f.draw(1, 8), "{}", f.name());
        }
        for f in CurveFamily::ALL {
            assert_eq!(f.draw(7), f.draw(7));
            let labels: std::collections::BTreeSet<String> = (0..10).map(|s| f.draw(s).0).collect();
            assert!(labels.len() >= 9, "{}: {labels:?}", f.name());
        }
        // The same seed gives unrelated draws in different families.
        assert_ne!(
            PatientFamily::Drifter.draw(1, 5).impairment,
            PatientFamily::Tremor.draw(1, 5).impairment
        );
    }

    #[test]
    fn a_built_therapist_is_fresh_each_time() {
        let d = TherapistFamily::History.draw(2);
        let mut a = d.build();
        for k in 0..60 {
            a.decide(&st(30.0, 30.0, true), k as f64 * DT);
        }
        assert!(
            a.decide(&st(30.0, 30.0, true), 2.0),
            "sustained 30 mm error"
        );
        let mut b = d.build();
        assert!(
            !b.decide(&st(30.0, 30.0, true), 2.0),
            "history carried over"
        );
    }

    #[test]
    fn drawn_therapists_never_assist_while_the_patient_returns() {
        for f in TherapistFamily::ALL {
            for seed in 0..5 {
                let mut th = f.draw(seed).build();
                // Assisting on a sustained error (or a stop) ...
                let mut on = false;
                for k in 0..90 {
                    let v = if f == TherapistFamily::OnStop {
                        1.0
                    } else {
                        30.0
                    };
                    on = th.decide(&st(30.0, v, true), k as f64 * DT);
                }
                assert!(on, "{} seed {seed} did not assist", f.name());
                // ... and off from the first frame of the return, whatever the error.
                for k in 90..150 {
                    assert!(!th.decide(&st(40.0, 0.5, false), k as f64 * DT));
                }
                // Back to tracking: the rule starts afresh and waits again.
                assert!(!th.decide(&st(30.0, 1.0, true), 5.0));
            }
        }
        // In closed-loop sessions too.
        for f in TherapistFamily::ALL {
            for cf in [CurveFamily::Straight, CurveFamily::TightBends] {
                let s = session(f, PatientFamily::Drifter, cf, 2);
                assert!(s.iter().any(|x| x.features[6] == 0.0));
                assert!(
                    s.iter().all(|x| x.features[6] == 1.0 || !x.label_on),
                    "{} assisted a return",
                    f.name()
                );
            }
        }
    }

    #[test]
    fn a_patient_first_therapist_waits_longer_than_the_history_one() {
        // The error jumps to 20 mm at t = 1 s and stays there.
        let step = |t: f64| (if t < 1.0 { 1.0 } else { 20.0 }, 30.0);
        let wait = |f: TherapistFamily, seed: u64| {
            first_on(&run(&f.draw(seed), 4.0, step)).expect("never assisted") - 1.0
        };
        let history: Vec<f64> = (0..20).map(|s| wait(TherapistFamily::History, s)).collect();
        let first: Vec<f64> = (0..20)
            .map(|s| wait(TherapistFamily::PatientFirst, s))
            .collect();
        let h_max = history.iter().cloned().fold(0.0, f64::max);
        let p_min = first.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(
            p_min > h_max,
            "patient-first {first:?} vs history {history:?}"
        );
        // Both decide within the model's one-second window.
        assert!(first.iter().all(|&w| w < 0.95), "{first:?}");
        assert!(history.iter().all(|&w| w > 0.4), "{history:?}");
    }

    #[test]
    fn a_patient_first_therapist_leaves_an_error_that_comes_down_slowly_alone() {
        // From 20 mm, coming down at 1.35 mm/s: history steps in, patient-first does not.
        let slow = |t: f64| ((20.0 - 1.35 * t).max(1.0), 30.0);
        for seed in 0..10 {
            let d = run(&TherapistFamily::PatientFirst.draw(seed), 10.0, slow);
            assert!(d.iter().all(|&a| !a), "patient-first seed {seed}");
            let d = run(&TherapistFamily::History.draw(seed), 10.0, slow);
            assert!(d.iter().any(|&a| a), "history seed {seed}");
        }
    }

    #[test]
    fn a_hysteresis_therapist_steps_in_on_an_error_the_patient_is_already_correcting() {
        // Above 10 mm for 2.5 s, but shrinking at 6 mm/s all the while.
        let shrinking = |t: f64| ((25.0 - 6.0 * t).max(1.0), 30.0);
        for seed in 0..10 {
            let d = run(&TherapistFamily::Hysteresis.draw(seed), 5.0, shrinking);
            let on = first_on(&d).expect("hysteresis never assisted");
            let p = TherapistFamily::Hysteresis.draw(seed);
            // It presses a reaction delay after wanting to, and lets go once the error is small.
            let delay = p.param("delay_on_s").unwrap();
            assert!((on - delay).abs() < 2.0 * DT, "on at {on}, delay {delay}");
            assert!(!d[d.len() - 1]);
            for f in [TherapistFamily::History, TherapistFamily::PatientFirst] {
                assert!(run(&f.draw(seed), 5.0, shrinking).iter().all(|&a| !a));
            }
        }
    }

    #[test]
    fn a_too_often_therapist_assists_a_small_deviation_the_others_leave_alone() {
        // 5.8 mm off the path for 1.5 s, moving on.
        let small = |t: f64| (if (1.0..2.5).contains(&t) { 5.8 } else { 1.0 }, 30.0);
        for seed in 0..10 {
            let d = run(&TherapistFamily::TooOften.draw(seed), 4.0, small);
            let on = first_on(&d).expect("too-often never assisted");
            assert!(on < 1.5, "too-often is quick: on at {on}");
            for f in [
                TherapistFamily::History,
                TherapistFamily::PatientFirst,
                TherapistFamily::Hysteresis,
                TherapistFamily::OnStop,
            ] {
                let d = run(&f.draw(seed), 4.0, small);
                assert!(d.iter().all(|&a| !a), "{} seed {seed}", f.name());
            }
        }
    }

    #[test]
    fn an_on_stop_therapist_assists_a_patient_stopped_on_the_path_and_the_error_rules_do_not() {
        // On the path (1 mm), moving at 30 mm/s, stopped (2 mm/s) from t = 1 to 3 s.
        let stop = |t: f64| (1.0, if (1.0..3.0).contains(&t) { 2.0 } else { 30.0 });
        for seed in 0..10 {
            let d = run(&TherapistFamily::OnStop.draw(seed), 5.0, stop);
            let on = first_on(&d).expect("on-stop never assisted");
            assert!(on > 1.0 && on < 2.0, "on at {on}");
            assert!(!d[d.len() - 1], "released once moving again");
            for f in [
                TherapistFamily::History,
                TherapistFamily::PatientFirst,
                TherapistFamily::Hysteresis,
                TherapistFamily::TooOften,
            ] {
                assert!(run(&f.draw(seed), 5.0, stop).iter().all(|&a| !a));
            }
        }
    }

    #[test]
    fn patient_families_keep_their_kind_of_error() {
        let mean = |f: PatientFamily, x: &dyn Fn(&Subject) -> f64| {
            (0..20).map(|s| x(&f.draw(1, s))).sum::<f64>() / 20.0
        };
        let others = |f: PatientFamily, x: &dyn Fn(&Subject) -> f64| {
            PatientFamily::ALL
                .into_iter()
                .filter(|&g| g != f)
                .map(|g| mean(g, x))
                .fold(f64::NEG_INFINITY, f64::max)
        };
        use PatientFamily::*;
        let long_drift = |s: &Subject| s.drift_s[1];
        assert!(mean(Drifter, &long_drift) > 1.5 * others(Drifter, &long_drift));
        let slips = |s: &Subject| s.drift_rate_hz * s.slip_share;
        assert!(mean(Slipper, &slips) > 2.0 * others(Slipper, &slips));
        let tremor_speed = |s: &Subject| s.noise_mm / s.noise_tau_s;
        assert!(mean(Tremor, &tremor_speed) > 5.0 * others(Tremor, &tremor_speed));
        let stops = |s: &Subject| s.hesitation_rate_hz * s.hesitation_s[1];
        assert!(mean(Hesitant, &stops) > 2.5 * others(Hesitant, &stops));
        for f in PatientFamily::ALL {
            for seed in 0..20 {
                let s = f.draw(1, seed);
                assert!((0.4..=1.0).contains(&s.impairment), "{s:?}");
            }
        }
    }

    #[test]
    fn every_drawn_curve_builds_from_its_label_and_fits_the_workspace() {
        for f in CurveFamily::ALL {
            for seed in 0..30 {
                let (label, c) = f.draw(seed);
                let (name, rest) = label.split_once('(').expect("name(params)");
                let params = parse_params(rest.strip_suffix(')').unwrap()).unwrap();
                assert_eq!(build(name, &params).unwrap(), c, "{label}");
                let ext = (0..3)
                    .map(|k| {
                        let (lo, hi) = c
                            .points()
                            .iter()
                            .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p[k]), b.max(p[k])));
                        assert!(lo >= -80.0 && hi <= 80.0, "{label} leaves the workspace");
                        hi - lo
                    })
                    .fold(0.0, f64::max);
                assert!((45.0..=150.0).contains(&ext), "{label}: extent {ext}");
                // A pass takes several seconds at 25-40 mm/s.
                assert!(
                    (80.0..=900.0).contains(&c.length()),
                    "{label}: {}",
                    c.length()
                );
            }
        }
    }

    #[test]
    fn straight_curves_have_straight_runs_and_smooth_ones_none() {
        for seed in 0..30 {
            let (label, c) = CurveFamily::Straight.draw(seed);
            let straight = radii(&c).iter().filter(|r| r.is_infinite()).count();
            assert!(straight >= 20, "{label}: {straight} mm with rc = inf");
            let (label, c) = CurveFamily::Smooth.draw(seed);
            assert!(radii(&c).iter().all(|r| r.is_finite()), "{label}");
        }
    }

    #[test]
    fn tight_bend_curves_turn_on_a_few_mm_and_smooth_ones_do_not() {
        let min = |c: &Curve| radii(c).into_iter().fold(f64::INFINITY, f64::min);
        for seed in 0..30 {
            let (label, c) = CurveFamily::TightBends.draw(seed);
            assert!(min(&c) < 9.0, "{label}: smallest rc {}", min(&c));
            let (label, c) = CurveFamily::Smooth.draw(seed);
            assert!(min(&c) > 11.0, "{label}: smallest rc {}", min(&c));
        }
    }

    #[test]
    fn self_crossing_curves_pass_within_a_few_mm_of_themselves() {
        for seed in 0..30 {
            let (label, c) = CurveFamily::SelfCrossing.draw(seed);
            let d = closest_return(&c, 40.0);
            assert!(d < 6.5, "{label}: branches {d} mm apart at the closest");
            let (label, c) = CurveFamily::Smooth.draw(seed);
            let d = closest_return(&c, 40.0);
            assert!(d > 7.5, "{label}: comes back within {d} mm");
        }
    }

    /// Seeds of the calibration check.
    const CALIBRATION_SEEDS: [u64; 3] = [1, 2, 3];

    #[test]
    fn the_therapist_assists_about_a_quarter_of_the_time_and_no_combination_is_one_class() {
        let mut means = Vec::new();
        for th in TherapistFamily::ALL {
            for pf in PatientFamily::ALL {
                let mut sum = 0.0;
                let mut n = 0;
                for cf in CurveFamily::ALL {
                    for seed in CALIBRATION_SEEDS {
                        let (share, episodes) = assisted(&session(th, pf, cf, seed));
                        let what =
                            format!("{} x {} x {} seed {seed}", th.name(), pf.name(), cf.name());
                        assert!(episodes >= 4, "{what}: {episodes} assisted episodes");
                        assert!((0.02..=0.7).contains(&share), "{what}: {share}");
                        sum += share;
                        n += 1;
                    }
                }
                let mean = sum / n as f64;
                assert!(
                    (0.05..=0.45).contains(&mean),
                    "{} x {}: assisted {mean}",
                    th.name(),
                    pf.name()
                );
                means.push(mean);
            }
        }
        let overall = means.iter().sum::<f64>() / means.len() as f64;
        assert!(
            (0.21..=0.29).contains(&overall),
            "assisted {overall} on average"
        );
    }

    /// The assisted share per therapist family x patient family, as a Markdown table (mean over the
    /// curve families and seeds 1-10). `cargo test -p iart-core -- --ignored --nocapture share_table`
    #[test]
    #[ignore]
    fn share_table() {
        let mut out = String::from("| therapist |");
        for pf in PatientFamily::ALL {
            out += &format!(" {} |", pf.name());
        }
        out += " mean |\n|---|";
        out += &"---:|".repeat(PatientFamily::ALL.len() + 1);
        out += "\n";
        let mut all = 0.0;
        for th in TherapistFamily::ALL {
            out += &format!("| {} |", th.name());
            let mut row = 0.0;
            for pf in PatientFamily::ALL {
                let mut sum = 0.0;
                for cf in CurveFamily::ALL {
                    for seed in 1..=10 {
                        sum += assisted(&session(th, pf, cf, seed)).0;
                    }
                }
                let m = sum / 40.0;
                row += m / 4.0;
                out += &format!(" {:.1} % |", 100.0 * m);
            }
            all += row / 5.0;
            out += &format!(" {:.1} % |\n", 100.0 * row);
        }
        out += &format!("\nmean over all: {:.1} %", 100.0 * all);
        println!("{out}");
    }
}
