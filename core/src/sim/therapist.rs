//! Simulated therapists: rules with history (not instantaneous thresholds) that decide from the local
//! state when to assist, with a human-like reaction delay, plus the patient's DAgger override rule.
//! All time-based (seconds from the `t` passed in), so they behave the same at any sample rate.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::features::LocalState;

/// Names accepted by [`therapist_by_name`].
pub const THERAPIST_NAMES: [&str; 4] = ["history", "too-often", "on-stop", "instant"];

/// A (simulated) therapist pressing the assistance key.
pub trait Therapist: Send {
    /// Whether assistance is wanted now, given the state at time `t` (s). Call with increasing `t`.
    fn decide(&mut self, state: &LocalState, t: f64) -> bool;
    /// Forget all history (new session).
    fn reset(&mut self);
    /// The rule's name: for the rules in [`THERAPIST_NAMES`] as accepted by [`therapist_by_name`];
    /// other rules (e.g. [`Hysteresis`], the drawn therapists of [`crate::sim::families`]) give their
    /// own or their family's name.
    fn name(&self) -> &'static str;
}

impl dyn Therapist {
    /// `"history" | "too-often" | "on-stop" | "instant"`; see [`therapist_by_name`].
    pub fn by_name(name: &str, assist_returning: bool) -> Option<Box<dyn Therapist>> {
        therapist_by_name(name, assist_returning)
    }
}

/// Build a therapist with default parameters by name (see [`THERAPIST_NAMES`]).
pub fn therapist_by_name(name: &str, assist_returning: bool) -> Option<Box<dyn Therapist>> {
    match name {
        "history" => Some(Box::new(History::new(
            HistoryParams::default(),
            assist_returning,
        ))),
        "too-often" => Some(Box::new(TooOften::new(assist_returning))),
        "on-stop" => Some(Box::new(OnStop::new(
            OnStopParams::default(),
            assist_returning,
        ))),
        "instant" => Some(Box::new(Instant::new(8.0, assist_returning))),
        _ => None,
    }
}

/// A key press takes effect `delay` seconds after the intent changes; a change of mind before then
/// cancels it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reaction {
    /// Delay before switching assistance on (s).
    pub delay_on_s: f64,
    /// Delay before switching assistance off (s).
    pub delay_off_s: f64,
    /// The key state the therapist currently shows.
    output: bool,
    /// Intended key state and when it takes effect.
    pending: Option<(bool, f64)>,
}

impl Reaction {
    /// Off, with the given delays.
    pub fn new(delay_on_s: f64, delay_off_s: f64) -> Reaction {
        Reaction {
            delay_on_s,
            delay_off_s,
            output: false,
            pending: None,
        }
    }

    /// Feed the intent at time `t`; returns the (delayed) key state.
    pub fn apply(&mut self, intent: bool, t: f64) -> bool {
        if intent == self.output {
            self.pending = None;
        } else {
            let due = match self.pending {
                Some((v, due)) if v == intent => due,
                _ => {
                    let d = if intent {
                        self.delay_on_s
                    } else {
                        self.delay_off_s
                    };
                    let due = t + d;
                    self.pending = Some((intent, due));
                    due
                }
            };
            if t >= due {
                self.output = intent;
                self.pending = None;
            }
        }
        self.output
    }

    /// Back to off, nothing pending.
    pub fn reset(&mut self) {
        self.output = false;
        self.pending = None;
    }
}

/// Parameters of the error-history rule ([`History`], and [`TooOften`] with other numbers).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HistoryParams {
    /// Error (mm) above which the therapist starts to watch.
    pub on_mm: f64,
    /// How long (s) the error must stay above `on_mm` before assisting.
    pub sustain_s: f64,
    /// The error counts as shrinking when its slope over `trend_s` is below `-shrink_mm_s` (mm/s);
    /// a shrinking error is left to the patient. `f64::INFINITY` disables the check.
    pub shrink_mm_s: f64,
    /// Window (s) for the error slope (least squares).
    pub trend_s: f64,
    /// Error (mm) below which assistance may be released (hysteresis: `off_mm < on_mm`).
    pub off_mm: f64,
    /// How long (s) the error must stay below `off_mm` before releasing.
    pub release_s: f64,
    /// Reaction delay before pressing (s).
    pub delay_on_s: f64,
    /// Reaction delay before releasing (s).
    pub delay_off_s: f64,
}

impl Default for HistoryParams {
    /// The default therapist: lets the patient try to recover. The waits are chosen so that what the
    /// decision depends on fits in the model's one-second window: `sustain_s + delay_on_s` = 0.65 s and
    /// `release_s + delay_off_s` = 0.6 s. A therapist who waited longer than the window before pressing
    /// would be unlearnable from it in principle: two windows that both show the error above `on_mm`
    /// throughout could carry either label.
    fn default() -> Self {
        HistoryParams {
            on_mm: 8.0,
            sustain_s: 0.4,
            shrink_mm_s: 2.0,
            trend_s: 0.4,
            off_mm: 4.0,
            release_s: 0.3,
            delay_on_s: 0.25,
            delay_off_s: 0.3,
        }
    }
}

impl HistoryParams {
    /// A therapist who assists at small deviations, quickly.
    pub fn too_often() -> HistoryParams {
        HistoryParams {
            on_mm: 3.0,
            sustain_s: 0.1,
            shrink_mm_s: f64::INFINITY,
            trend_s: 0.3,
            off_mm: 1.5,
            release_s: 0.3,
            delay_on_s: 0.15,
            delay_off_s: 0.2,
        }
    }
}

/// Assists when the error has stayed above a threshold for a while and is not shrinking; releases after
/// recovery, with hysteresis. While returning it assists iff `assist_returning`.
#[derive(Debug, Clone)]
pub struct History {
    /// Thresholds and times.
    params: HistoryParams,
    /// Assist during the return phase.
    assist_returning: bool,
    /// Recent `(t, e)` for the slope.
    recent: VecDeque<(f64, f64)>,
    /// Since when the error has been above `on_mm`.
    above_since: Option<f64>,
    /// Since when the error has been below `off_mm` (while assisting).
    below_since: Option<f64>,
    /// Undelayed decision.
    intent: bool,
    /// Key press delay.
    reaction: Reaction,
    /// Last `t`, to detect time going backwards.
    last_t: f64,
}

impl History {
    /// With the given parameters.
    pub fn new(params: HistoryParams, assist_returning: bool) -> History {
        History {
            params,
            assist_returning,
            recent: VecDeque::new(),
            above_since: None,
            below_since: None,
            intent: false,
            reaction: Reaction::new(params.delay_on_s, params.delay_off_s),
            last_t: f64::NEG_INFINITY,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &HistoryParams {
        &self.params
    }

    /// Least-squares slope of the error (mm/s) over the trend window; 0 with fewer than two samples.
    fn slope(&self) -> f64 {
        let n = self.recent.len();
        if n < 2 {
            return 0.0;
        }
        let (mt, me) = self
            .recent
            .iter()
            .fold((0.0, 0.0), |(a, b), &(t, e)| (a + t, b + e));
        let (mt, me) = (mt / n as f64, me / n as f64);
        let (mut num, mut den) = (0.0, 0.0);
        for &(t, e) in &self.recent {
            num += (t - mt) * (e - me);
            den += (t - mt) * (t - mt);
        }
        if den > 0.0 {
            num / den
        } else {
            0.0
        }
    }
}

impl Therapist for History {
    fn decide(&mut self, state: &LocalState, t: f64) -> bool {
        if t < self.last_t {
            self.reset();
        }
        self.last_t = t;
        let p = self.params;
        if !state.tracking() {
            self.recent.clear();
            self.above_since = None;
            self.below_since = None;
            self.intent = self.assist_returning;
            return self.reaction.apply(self.intent, t);
        }
        let e = state.e;
        if e.is_finite() {
            self.recent.push_back((t, e));
        }
        while let Some(&(t0, _)) = self.recent.front() {
            if t - t0 > p.trend_s {
                self.recent.pop_front();
            } else {
                break;
            }
        }
        if e > p.on_mm {
            self.above_since.get_or_insert(t);
        } else {
            self.above_since = None;
        }
        if !self.intent {
            let sustained = self.above_since.is_some_and(|t0| t - t0 >= p.sustain_s);
            let shrinking = self.slope() < -p.shrink_mm_s;
            if sustained && !shrinking {
                self.intent = true;
                self.below_since = None;
            }
        } else if e < p.off_mm {
            let t0 = *self.below_since.get_or_insert(t);
            if t - t0 >= p.release_s {
                self.intent = false;
                self.below_since = None;
            }
        } else {
            self.below_since = None;
        }
        self.reaction.apply(self.intent, t)
    }

    fn reset(&mut self) {
        self.recent.clear();
        self.above_since = None;
        self.below_since = None;
        self.intent = false;
        self.reaction.reset();
        self.last_t = f64::NEG_INFINITY;
    }

    fn name(&self) -> &'static str {
        "history"
    }
}

/// Assists at small deviations, quickly ([`HistoryParams::too_often`]).
#[derive(Debug, Clone)]
pub struct TooOften(History);

impl TooOften {
    /// With [`HistoryParams::too_often`].
    pub fn new(assist_returning: bool) -> TooOften {
        TooOften(History::new(HistoryParams::too_often(), assist_returning))
    }
}

impl Therapist for TooOften {
    fn decide(&mut self, state: &LocalState, t: f64) -> bool {
        self.0.decide(state, t)
    }

    fn reset(&mut self) {
        self.0.reset()
    }

    fn name(&self) -> &'static str {
        "too-often"
    }
}

/// Parameters of [`OnStop`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OnStopParams {
    /// Mean speed (mm/s) over `stop_s` below which the cursor counts as stopped (tremor keeps the
    /// instantaneous speed of a stopped hand well above zero, so the mean is what a person sees).
    pub stop_mm_s: f64,
    /// Window (s) over which the cursor must have been stopped before assisting.
    pub stop_s: f64,
    /// Mean speed (mm/s) over `resume_s` above which the cursor counts as moving again (hysteresis).
    pub resume_mm_s: f64,
    /// Window (s) for the resume test.
    pub resume_s: f64,
    /// Reaction delay before pressing (s).
    pub delay_on_s: f64,
    /// Reaction delay before releasing (s).
    pub delay_off_s: f64,
}

impl Default for OnStopParams {
    fn default() -> Self {
        OnStopParams {
            stop_mm_s: 10.0,
            stop_s: 0.6,
            resume_mm_s: 18.0,
            resume_s: 0.4,
            delay_on_s: 0.3,
            delay_off_s: 0.3,
        }
    }
}

/// Assists when the cursor has nearly stopped for a while (mean speed over a window), whatever the
/// error; releases when it has been moving again for a while.
#[derive(Debug, Clone)]
pub struct OnStop {
    /// Thresholds and times.
    params: OnStopParams,
    /// Assist during the return phase.
    assist_returning: bool,
    /// Recent `(t, v)`.
    recent: VecDeque<(f64, f64)>,
    /// Time of the first sample of the current tracking stretch (windows need this much history).
    since: Option<f64>,
    /// Undelayed decision.
    intent: bool,
    /// Key press delay.
    reaction: Reaction,
    /// Last `t`, to detect time going backwards.
    last_t: f64,
}

impl OnStop {
    /// With the given parameters.
    pub fn new(params: OnStopParams, assist_returning: bool) -> OnStop {
        OnStop {
            params,
            assist_returning,
            recent: VecDeque::new(),
            since: None,
            intent: false,
            reaction: Reaction::new(params.delay_on_s, params.delay_off_s),
            last_t: f64::NEG_INFINITY,
        }
    }

    /// Mean speed over the last `span` seconds, if there is that much history.
    fn mean_over(&self, t: f64, span: f64) -> Option<f64> {
        if self.since.is_none_or(|t0| t - t0 < span) {
            return None;
        }
        let (sum, n) = self
            .recent
            .iter()
            .filter(|(ti, _)| t - ti <= span)
            .fold((0.0, 0usize), |(s, n), &(_, v)| (s + v, n + 1));
        (n > 0).then(|| sum / n as f64)
    }
}

impl Therapist for OnStop {
    fn decide(&mut self, state: &LocalState, t: f64) -> bool {
        if t < self.last_t {
            self.reset();
        }
        self.last_t = t;
        let p = self.params;
        if !state.tracking() {
            self.recent.clear();
            self.since = None;
            self.intent = self.assist_returning;
            return self.reaction.apply(self.intent, t);
        }
        self.since.get_or_insert(t);
        if state.v.is_finite() {
            self.recent.push_back((t, state.v));
        }
        let keep = p.stop_s.max(p.resume_s);
        while let Some(&(t0, _)) = self.recent.front() {
            if t - t0 > keep {
                self.recent.pop_front();
            } else {
                break;
            }
        }
        if !self.intent {
            if self.mean_over(t, p.stop_s).is_some_and(|m| m < p.stop_mm_s) {
                self.intent = true;
            }
        } else if self
            .mean_over(t, p.resume_s)
            .is_some_and(|m| m > p.resume_mm_s)
        {
            self.intent = false;
        }
        self.reaction.apply(self.intent, t)
    }

    fn reset(&mut self) {
        self.recent.clear();
        self.since = None;
        self.intent = false;
        self.reaction.reset();
        self.last_t = f64::NEG_INFINITY;
    }

    fn name(&self) -> &'static str {
        "on-stop"
    }
}

/// Parameters of [`Hysteresis`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HysteresisParams {
    /// Error (mm) above which the therapist wants to assist.
    pub on_mm: f64,
    /// Error (mm) below which the therapist wants to stop (`off_mm < on_mm`).
    pub off_mm: f64,
    /// Reaction delay before pressing (s).
    pub delay_on_s: f64,
    /// Reaction delay before releasing (s).
    pub delay_off_s: f64,
}

impl Default for HysteresisParams {
    fn default() -> Self {
        HysteresisParams {
            on_mm: 8.0,
            off_mm: 4.0,
            delay_on_s: 0.25,
            delay_off_s: 0.3,
        }
    }
}

/// A plain threshold on the error with hysteresis and a human reaction delay: wants to assist once
/// `e > on_mm`, to stop once `e < off_mm`, and presses `delay_*` seconds after wanting to (a change of
/// mind before then cancels, [`Reaction`]). No sustain time and no trend check, so unlike [`History`]
/// it also steps in on an error the patient is already correcting. While returning it assists iff
/// `assist_returning`.
#[derive(Debug, Clone)]
pub struct Hysteresis {
    /// Thresholds and delays.
    params: HysteresisParams,
    /// Assist during the return phase.
    assist_returning: bool,
    /// Undelayed decision.
    intent: bool,
    /// Key press delay.
    reaction: Reaction,
    /// Last `t`, to detect time going backwards.
    last_t: f64,
}

impl Hysteresis {
    /// With the given parameters.
    pub fn new(params: HysteresisParams, assist_returning: bool) -> Hysteresis {
        Hysteresis {
            params,
            assist_returning,
            intent: false,
            reaction: Reaction::new(params.delay_on_s, params.delay_off_s),
            last_t: f64::NEG_INFINITY,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &HysteresisParams {
        &self.params
    }
}

impl Therapist for Hysteresis {
    fn decide(&mut self, state: &LocalState, t: f64) -> bool {
        if t < self.last_t {
            self.reset();
        }
        self.last_t = t;
        if !state.tracking() {
            self.intent = self.assist_returning;
        } else if state.e > self.params.on_mm {
            self.intent = true;
        } else if state.e < self.params.off_mm {
            self.intent = false;
        }
        self.reaction.apply(self.intent, t)
    }

    fn reset(&mut self) {
        self.intent = false;
        self.reaction.reset();
        self.last_t = f64::NEG_INFINITY;
    }

    fn name(&self) -> &'static str {
        "hysteresis"
    }
}

/// Baseline without history: assists exactly while `e > threshold_mm` (no delay). Useful as the
/// "naive" contrast to the history rules.
#[derive(Debug, Clone)]
pub struct Instant {
    /// Error threshold (mm).
    pub threshold_mm: f64,
    /// Assist during the return phase.
    pub assist_returning: bool,
}

impl Instant {
    /// With the given threshold.
    pub fn new(threshold_mm: f64, assist_returning: bool) -> Instant {
        Instant {
            threshold_mm,
            assist_returning,
        }
    }
}

impl Therapist for Instant {
    fn decide(&mut self, state: &LocalState, _t: f64) -> bool {
        if state.tracking() {
            state.e > self.threshold_mm
        } else {
            self.assist_returning
        }
    }

    fn reset(&mut self) {}

    fn name(&self) -> &'static str {
        "instant"
    }
}

/// The patient's override in DAgger experiments: "no assistance while returning; assistance only for
/// larger deviations". [`OverrideRule::decide`] says what the patient wants (`Some(decision)` against
/// the model, `None` to let it decide); the key press itself comes `delay_s` after the want starts
/// ([`OverrideKey`]), because a person needs a moment to notice and react.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OverrideRule {
    /// Deviation (mm) at which the patient wants assistance the model is not giving.
    pub on_mm: f64,
    /// Deviation (mm) below which the patient refuses assistance the model is giving.
    pub off_mm: f64,
    /// Reaction time (s) from wanting to override to pressing the key.
    #[serde(default)]
    pub delay_s: f64,
    /// Once the patient has had to press "off" during a return, they hold the key until tracking
    /// resumes, whatever the model would do (with the force off they cannot feel what it wants).
    /// Without it the key is let go the moment the model stops by itself.
    #[serde(default)]
    pub hold_returning: bool,
    /// With `hold_returning`: after the first held return, hold the key from the first frame of every
    /// later return, before the model acts. The patient has learned that the model assists returns,
    /// and they end each pass themselves, so a return is an event they plan, not one they react to.
    #[serde(default)]
    pub anticipate_returns: bool,
}

impl Default for OverrideRule {
    fn default() -> Self {
        OverrideRule {
            on_mm: 12.0,
            off_mm: 6.0,
            delay_s: 0.3,
            hold_returning: true,
            anticipate_returns: true,
        }
    }
}

/// The patient's override key over time: [`OverrideRule::decide`] with its reaction delay. Time-based,
/// like the therapists.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OverrideKey {
    /// The rule.
    pub rule: OverrideRule,
    /// What the patient wants and since when (s).
    pending: Option<(bool, f64)>,
    /// The off key is held through the rest of this return ([`OverrideRule::hold_returning`]).
    held: bool,
    /// The patient has learned that the model assists returns and holds the key from their start.
    anticipate: bool,
    /// The previous state was tracking.
    was_tracking: bool,
}

impl OverrideKey {
    /// Nothing pending.
    pub fn new(rule: OverrideRule) -> OverrideKey {
        OverrideKey {
            rule,
            pending: None,
            held: false,
            anticipate: false,
            was_tracking: true,
        }
    }

    /// The same patient at the start of their next session: what they learned in this one (to hold
    /// the off key from the first frame of each return) stays; everything else starts afresh.
    pub fn next_session(&self) -> OverrideKey {
        OverrideKey {
            anticipate: self.anticipate,
            ..OverrideKey::new(self.rule)
        }
    }

    /// Whether the patient holds the off key from the first frame of each return.
    pub fn anticipates(&self) -> bool {
        self.anticipate
    }

    /// The override in force at time `t` (s, increasing) given the state and the model's decision:
    /// `Some(decision)` once the rule has wanted that decision for `delay_s`, else `None`.
    pub fn press(&mut self, state: &LocalState, model_assist: bool, t: f64) -> Option<bool> {
        let return_starts = self.was_tracking && !state.tracking();
        self.was_tracking = state.tracking();
        if state.tracking() {
            self.held = false;
        } else if self.held || (return_starts && self.anticipate) {
            self.held = true;
            return Some(false);
        }
        let pressed = self.want(state, model_assist, t);
        if pressed == Some(false) && !state.tracking() && self.rule.hold_returning {
            self.held = true;
            self.anticipate = self.rule.anticipate_returns;
        }
        pressed
    }

    fn want(&mut self, state: &LocalState, model_assist: bool, t: f64) -> Option<bool> {
        match self.rule.decide(state, model_assist) {
            None => {
                self.pending = None;
                None
            }
            Some(on) => {
                let since = match self.pending {
                    Some((v, since)) if v == on && since <= t => since,
                    _ => t,
                };
                self.pending = Some((on, since));
                (t - since >= self.rule.delay_s).then_some(on)
            }
        }
    }
}

impl OverrideRule {
    /// The override given the state and what the model decided.
    pub fn decide(&self, state: &LocalState, model_assist: bool) -> Option<bool> {
        if !state.tracking() {
            return model_assist.then_some(false);
        }
        if model_assist && state.e < self.off_mm {
            Some(false)
        } else if !model_assist && state.e > self.on_mm {
            Some(true)
        } else {
            None
        }
    }
}

/// A tracking (or returning) state with error `e` along x and speed `v`: what the therapist tests feed.
#[cfg(test)]
pub(crate) fn test_state(e: f64, v: f64, tracking: bool) -> LocalState {
    LocalState {
        ex: e,
        ey: 0.0,
        ez: 0.0,
        e,
        rc: 40.0,
        v,
        is_track: if tracking { 1.0 } else { 0.0 },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0 / 30.0;

    use super::test_state as st;

    /// Run a therapist over an error profile `e(t)` sampled at 30 Hz; returns the decisions.
    fn run(th: &mut dyn Therapist, secs: f64, e: impl Fn(f64) -> f64) -> Vec<bool> {
        let n = (secs / DT) as usize;
        (0..n)
            .map(|k| {
                let t = k as f64 * DT;
                th.decide(&st(e(t), 30.0, true), t)
            })
            .collect()
    }

    fn spike(t: f64) -> f64 {
        // 2 mm, rising to 15 mm over 0.2 s at t = 1, back to 2 mm by t = 1.7 (the patient recovers).
        if !(1.0..1.7).contains(&t) {
            2.0
        } else if t < 1.2 {
            2.0 + 13.0 * (t - 1.0) / 0.2
        } else {
            15.0 - 13.0 * (t - 1.2) / 0.5
        }
    }

    fn sustained(t: f64) -> f64 {
        // Rises to 15 mm and stays there (slowly growing) from t = 1 to t = 4, then recovers.
        if t < 1.0 {
            2.0
        } else if t < 1.3 {
            2.0 + 13.0 * (t - 1.0) / 0.3
        } else if t < 4.0 {
            15.0 + (t - 1.3)
        } else {
            1.0
        }
    }

    #[test]
    fn history_ignores_short_spike_that_instant_threshold_catches() {
        let mut h = History::new(HistoryParams::default(), false);
        let d = run(&mut h, 4.0, spike);
        assert!(
            d.iter().all(|&a| !a),
            "history assisted on a self-recovering spike"
        );
        let mut i = Instant::new(8.0, false);
        let d = run(&mut i, 4.0, spike);
        assert!(
            d.iter().any(|&a| a),
            "the instantaneous threshold should fire"
        );
    }

    #[test]
    fn history_assists_on_sustained_error_then_releases() {
        let p = HistoryParams::default();
        let mut h = History::new(p, false);
        let d = run(&mut h, 6.0, sustained);
        let first_on = d.iter().position(|&a| a).expect("never assisted") as f64 * DT;
        // Error above 8 mm from about t = 1.14; assist after sustain + reaction delay.
        let expect = 1.0 + 0.3 * (6.0 / 13.0) + p.sustain_s + p.delay_on_s;
        assert!(
            (first_on - expect).abs() < 0.1,
            "on at {first_on}, expected {expect}"
        );
        let last_on = d.iter().rposition(|&a| a).unwrap() as f64 * DT;
        // Error drops at t = 4; release after release_s + delay_off.
        let expect_off = 4.0 + p.release_s + p.delay_off_s;
        assert!(
            (last_on - expect_off).abs() < 0.1,
            "off at {last_on}, expected {expect_off}"
        );
    }

    #[test]
    fn history_leaves_a_shrinking_error_alone() {
        // Above 8 mm for ~2.8 s, but shrinking at 6 mm/s the whole time.
        let mut h = History::new(HistoryParams::default(), false);
        let d = run(&mut h, 5.0, |t| (25.0 - 6.0 * t).max(1.0));
        assert!(d.iter().all(|&a| !a));
        // The same error held constant is assisted.
        let mut h = History::new(HistoryParams::default(), false);
        let d = run(&mut h, 5.0, |_| 25.0);
        assert!(d.iter().any(|&a| a));
    }

    #[test]
    fn history_hysteresis_keeps_assisting_between_thresholds() {
        let mut h = History::new(HistoryParams::default(), false);
        // 15 mm for 2 s, then 6 mm (between off 4 and on 8) for 3 s.
        let d = run(&mut h, 5.0, |t| if t < 2.0 { 15.0 } else { 6.0 });
        assert!(
            d[(4.9 / DT) as usize],
            "released inside the hysteresis band"
        );
    }

    #[test]
    fn too_often_assists_small_deviation_history_does_not() {
        let e = |t: f64| if (1.0..1.6).contains(&t) { 4.0 } else { 1.0 };
        let mut to = TooOften::new(false);
        assert!(run(&mut to, 3.0, e).iter().any(|&a| a));
        let mut h = History::new(HistoryParams::default(), false);
        assert!(run(&mut h, 3.0, e).iter().all(|&a| !a));
    }

    #[test]
    fn hysteresis_presses_a_reaction_delay_after_the_threshold_and_holds_between_thresholds() {
        let p = HysteresisParams::default();
        let mut h = Hysteresis::new(p, false);
        // 15 mm from t = 1 s, 6 mm (between off 4 and on 8) from t = 2 s, 2 mm from t = 4 s.
        let e = |t: f64| match t {
            t if t < 1.0 => 2.0,
            t if t < 2.0 => 15.0,
            t if t < 4.0 => 6.0,
            _ => 2.0,
        };
        let d = run(&mut h, 6.0, e);
        let first_on = d.iter().position(|&a| a).unwrap() as f64 * DT;
        assert!(
            (first_on - (1.0 + p.delay_on_s)).abs() < 0.05,
            "on at {first_on}"
        );
        assert!(
            d[(3.9 / DT) as usize],
            "released inside the hysteresis band"
        );
        let last_on = d.iter().rposition(|&a| a).unwrap() as f64 * DT;
        assert!(
            (last_on - (4.0 + p.delay_off_s)).abs() < 0.05,
            "off at {last_on}"
        );
        // No trend check: a shrinking error is assisted too, unlike the history rule.
        let mut h = Hysteresis::new(p, false);
        assert!(run(&mut h, 5.0, |t| (25.0 - 6.0 * t).max(1.0))
            .iter()
            .any(|&a| a));
        // A spike shorter than the reaction delay is cancelled (a change of mind).
        let mut h = Hysteresis::new(p, false);
        let blip = |t: f64| if (1.0..1.15).contains(&t) { 15.0 } else { 1.0 };
        assert!(run(&mut h, 3.0, blip).iter().all(|&a| !a));
        assert_eq!(h.name(), "hysteresis");
    }

    #[test]
    fn on_stop_assists_when_stopped_whatever_the_error() {
        let mut th = OnStop::new(OnStopParams::default(), false);
        let mut on = false;
        for k in 0..60 {
            let t = k as f64 * DT;
            on |= th.decide(&st(0.0, 1.0, true), t);
        }
        assert!(on, "stopped on the curve for 2 s should be assisted");
        let mut th = OnStop::new(OnStopParams::default(), false);
        for k in 0..60 {
            let t = k as f64 * DT;
            assert!(!th.decide(&st(30.0, 40.0, true), t));
        }
        // Tremor while stopped (speed alternating 0 and 14 mm/s, mean 7) still counts as stopped.
        let mut th = OnStop::new(OnStopParams::default(), false);
        let mut on = false;
        for k in 0..60 {
            let t = k as f64 * DT;
            on |= th.decide(&st(0.0, if k % 2 == 0 { 0.0 } else { 14.0 }, true), t);
        }
        assert!(on);
        // A brief stop (0.4 s) is not.
        let mut th = OnStop::new(OnStopParams::default(), false);
        for k in 0..90 {
            let t = k as f64 * DT;
            let v = if (1.0..1.4).contains(&t) { 0.0 } else { 40.0 };
            assert!(!th.decide(&st(0.0, v, true), t));
        }
    }

    #[test]
    fn assist_returning_flag_and_reaction_delay() {
        for name in ["history", "too-often", "on-stop", "instant"] {
            for flag in [false, true] {
                let mut th = <dyn Therapist>::by_name(name, flag).unwrap();
                assert_eq!(th.name(), name);
                let d: Vec<bool> = (0..30)
                    .map(|k| th.decide(&st(0.0, 40.0, false), k as f64 * DT))
                    .collect();
                assert_eq!(d.iter().any(|&a| a), flag, "{name} flag={flag}");
                if flag && name != "instant" {
                    assert!(!d[0], "{name}: no reaction delay");
                }
            }
        }
        assert!(therapist_by_name("nobody", false).is_none());
    }

    #[test]
    fn reaction_cancels_on_change_of_mind() {
        let mut r = Reaction::new(0.3, 0.3);
        assert!(!r.apply(true, 0.0));
        assert!(!r.apply(false, 0.2));
        assert!(!r.apply(true, 0.25));
        assert!(!r.apply(true, 0.5));
        assert!(r.apply(true, 0.55));
    }

    #[test]
    fn reset_forgets_history() {
        let mut h = History::new(HistoryParams::default(), false);
        run(&mut h, 3.0, |_| 20.0);
        assert!(h.decide(&st(20.0, 30.0, true), 3.0));
        h.reset();
        assert!(!h.decide(&st(20.0, 30.0, true), 3.1));
    }

    #[test]
    fn override_rule() {
        let r = OverrideRule::default();
        assert_eq!(r.decide(&st(20.0, 0.0, false), true), Some(false));
        assert_eq!(r.decide(&st(20.0, 0.0, false), false), None);
        assert_eq!(r.decide(&st(3.0, 0.0, true), true), Some(false));
        assert_eq!(r.decide(&st(9.0, 0.0, true), true), None);
        assert_eq!(r.decide(&st(20.0, 0.0, true), false), Some(true));
        assert_eq!(r.decide(&st(9.0, 0.0, true), false), None);
    }

    #[test]
    fn override_key_presses_after_the_reaction_delay_and_lets_go_at_once() {
        let rule = OverrideRule {
            delay_s: 0.3,
            hold_returning: false,
            ..OverrideRule::default()
        };
        let mut key = OverrideKey::new(rule);
        let returning = st(20.0, 0.0, false);
        // The model assists while returning: the patient wants it off, presses 0.3 s later.
        let pressed: Vec<Option<bool>> = (0..15)
            .map(|k| key.press(&returning, true, k as f64 / 30.0))
            .collect();
        let first = pressed.iter().position(|p| p.is_some()).unwrap();
        assert_eq!(first, 9, "0.3 s at 30 Hz: {pressed:?}");
        assert!(pressed[first..].iter().all(|p| *p == Some(false)));
        // The model stops by itself: nothing to override, and a new want starts its delay afresh.
        assert_eq!(key.press(&returning, false, 0.5), None);
        assert_eq!(key.press(&returning, true, 0.6), None);
        assert_eq!(key.press(&returning, true, 0.9), Some(false));
        let instant = OverrideRule {
            delay_s: 0.0,
            ..rule
        };
        assert_eq!(
            OverrideKey::new(instant).press(&returning, true, 0.0),
            Some(false)
        );
    }

    #[test]
    fn override_key_holds_off_through_the_rest_of_a_return() {
        let rule = OverrideRule {
            delay_s: 0.1,
            hold_returning: true,
            anticipate_returns: true,
            ..OverrideRule::default()
        };
        let mut key = OverrideKey::new(rule);
        let returning = st(20.0, 0.0, false);
        // Not pressed before the model assists, nor during the reaction delay.
        assert_eq!(key.press(&returning, false, 0.0), None);
        assert_eq!(key.press(&returning, true, 0.1), None);
        assert_eq!(key.press(&returning, true, 0.2), Some(false));
        // Held although the model would now stop by itself, and although it would assist again.
        assert_eq!(key.press(&returning, false, 0.3), Some(false));
        assert_eq!(key.press(&returning, true, 0.4), Some(false));
        // Tracking resumes: let go, and the tracking rule applies afresh.
        let tracking = st(9.0, 0.0, true);
        assert_eq!(key.press(&tracking, true, 0.5), None);
        assert_eq!(key.press(&tracking, false, 0.6), None);
        // Having learned that the model assists returns, the patient holds the key through the next
        // one from its first frame, whatever the model does.
        assert_eq!(key.press(&returning, false, 0.7), Some(false));
        assert_eq!(key.press(&returning, true, 0.8), Some(false));
        assert_eq!(key.press(&tracking, false, 0.9), None);
        // A patient who never had to override a return never holds the key before the model acts.
        let mut fresh = OverrideKey::new(rule);
        assert_eq!(fresh.press(&tracking, false, 0.0), None);
        assert_eq!(fresh.press(&returning, false, 0.1), None);
        // Without anticipation: held through the return once pressed, but every return starts with
        // the key up and the reaction delay.
        let mut reactive = OverrideKey::new(OverrideRule {
            anticipate_returns: false,
            ..rule
        });
        assert_eq!(reactive.press(&returning, true, 0.0), None);
        assert_eq!(reactive.press(&returning, true, 0.1), Some(false));
        assert_eq!(reactive.press(&returning, false, 0.2), Some(false));
        assert_eq!(reactive.press(&tracking, false, 0.3), None);
        assert_eq!(reactive.press(&returning, false, 0.4), None);
        assert_eq!(reactive.press(&returning, true, 0.5), None);
        assert_eq!(reactive.press(&returning, true, 0.7), Some(false));
    }

    #[test]
    fn the_next_session_keeps_what_the_patient_learned_and_nothing_else() {
        let rule = OverrideRule {
            delay_s: 0.1,
            ..OverrideRule::default()
        };
        let (tracking, returning) = (st(9.0, 0.0, true), st(20.0, 0.0, false));
        // A session that ends in the middle of a held return, with a tracking press pending.
        let mut key = OverrideKey::new(rule);
        assert!(!key.anticipates());
        assert_eq!(key.press(&returning, true, 0.0), None);
        assert_eq!(key.press(&returning, true, 0.1), Some(false));
        assert!(key.anticipates());
        // The next session starts tracking at t = 0, the key up, nothing pending ...
        let mut next = key.next_session();
        assert!(next.anticipates());
        assert_eq!(next.press(&tracking, true, 0.0), None);
        // ... and its first return is held from its first frame, before the model acts.
        assert_eq!(next.press(&returning, false, 0.1), Some(false));
        // A patient who never overrode a return starts the next session without that habit.
        let fresh = OverrideKey::new(rule).next_session();
        assert!(!fresh.anticipates());
        // Without anticipation nothing is learned to carry over.
        let mut reactive = OverrideKey::new(OverrideRule {
            anticipate_returns: false,
            ..rule
        });
        assert_eq!(reactive.press(&returning, true, 0.0), None);
        assert_eq!(reactive.press(&returning, true, 0.1), Some(false));
        assert!(!reactive.next_session().anticipates());
    }
}
