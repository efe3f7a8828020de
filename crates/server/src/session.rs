//! The pure per-session logic of the assist server: patient-id validation, STATE validation, the sliding
//! window of the last `window` samples, and the mode state machine that turns a STATE (plus the model's
//! probability, when the window is full) into the DECISION of `PROTOCOL.md`. It takes values and returns
//! values — no sockets, clocks, files or models — so every rule of the spec is unit-tested here.
//!
//! # Decisions
//! - A STATE rejected with ERROR 5 or 6 leaves the session exactly as it was: it does not enter the window,
//!   does not advance `seq` (a client may resend a corrected STATE with the same `seq`), does not touch the
//!   therapist's latched key, and is not recorded (it is counted, see [`Session::rejected`]).
//! - Allowed non-finite values: `rc = +inf` (straight segment; clamped to `rc_max` on entry) and `NaN` in
//!   `pos`. Everything else — `t`, the other features, `rc` NaN or `-inf`, `pos` ±inf — must be finite.
//!   `is_track` must be exactly 0.0 or 1.0 and `label` ≤ 2.
//! - The first STATE may carry any `seq`; after that `seq` must increase. A jump of more than one is a gap:
//!   accepted, counted once per jump in [`Session::gaps`] and written to the sidecar.
//! - demonstrate: the label is *latched* — assistance follows the last non-zero label (off before the first).
//!   dagger: an override is *momentary per sample* — only a STATE whose own label is non-zero is overridden
//!   (source 3, from the first sample); the client keeps sending 1/2 while the patient holds the key and 0
//!   when it is released, at which point the model decides again. This is what the spec's table says
//!   ("the model, unless `label != 0`") and keeps each recorded override row an explicit patient action.
//! - assist: the label is only the shadow key; the model decides once the window is full, before that the
//!   decision is warm-up (assist 0, source 0).
//! - `p_assist` is the model's probability whenever the window is full, in every mode (demonstrate and
//!   overridden dagger samples included); NaN before that.

use iart_core::features::{FEATURE_NAMES, IS_TRACK};
use iart_protocol::{Decision, ErrorCode, Mode, Source, State};

/// A STATE the session refuses, with the (non-fatal) code to answer it with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rejection {
    /// [`ErrorCode::InvalidState`] or [`ErrorCode::SeqNotIncreasing`].
    pub code: ErrorCode,
    /// Human-readable reason, sent in the ERROR's message.
    pub message: String,
}

/// Checks the values of a STATE (not its `seq`): see the module's decisions for what is allowed.
pub fn validate_values(s: &State) -> Result<(), String> {
    if !s.t.is_finite() {
        return Err(format!("t = {} is not finite", s.t));
    }
    for (i, (&v, name)) in s.features.iter().zip(FEATURE_NAMES).enumerate() {
        let ok = v.is_finite() || (i == 4 && v == f32::INFINITY);
        if !ok {
            return Err(format!(
                "{name} = {v} is not allowed (must be finite{})",
                if i == 4 { " or +inf" } else { "" }
            ));
        }
    }
    let is_track = s.features[IS_TRACK];
    if is_track != 0.0 && is_track != 1.0 {
        return Err(format!("is_track = {is_track} must be 0 or 1"));
    }
    for (&v, name) in s.pos.iter().zip(["x", "y", "z"]) {
        if v.is_infinite() {
            return Err(format!("pos.{name} = {v} is not allowed (finite or NaN)"));
        }
    }
    if s.label > 2 {
        return Err(format!(
            "label = {} must be 0 (none), 1 (off) or 2 (on)",
            s.label
        ));
    }
    Ok(())
}

/// The last `window` samples of a session, as a ring of `window × 7` floats.
#[derive(Debug, Clone)]
pub struct Window {
    /// Samples per window, from the model's metadata.
    window: usize,
    /// Clamp for `rc` (feature 4), from the model's metadata; the spec says the server clamps.
    rc_max: f32,
    /// `window × 7` floats; slot `k` holds sample `k mod window`.
    data: Vec<f32>,
    /// Index of the slot the next sample goes to (= the oldest sample once full).
    next: usize,
    /// Samples pushed, saturating at `window`.
    len: usize,
}

impl Window {
    /// An empty window of `window` samples (≥ 1) that clamps `rc` to `rc_max`.
    pub fn new(window: usize, rc_max: f32) -> Self {
        let window = window.max(1);
        Window {
            window,
            rc_max,
            data: vec![0.0; window * 7],
            next: 0,
            len: 0,
        }
    }

    /// Appends one sample, dropping the oldest once full. `rc` is clamped to `rc_max` (so `+inf` becomes it).
    pub fn push(&mut self, features: &[f32; 7]) {
        let slot = &mut self.data[self.next * 7..self.next * 7 + 7];
        slot.copy_from_slice(features);
        slot[4] = slot[4].min(self.rc_max);
        self.next = (self.next + 1) % self.window;
        self.len = (self.len + 1).min(self.window);
    }

    /// Whether `window` samples have been pushed.
    pub fn is_full(&self) -> bool {
        self.len == self.window
    }

    /// Samples held (≤ window).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no sample has been pushed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Samples per window.
    pub fn capacity(&self) -> usize {
        self.window
    }

    /// Appends the held samples, oldest first, to `out` (`len × 7` floats, row-major).
    pub fn extend_into(&self, out: &mut Vec<f32>) {
        let start = if self.is_full() { self.next } else { 0 };
        for k in 0..self.len {
            let i = (start + k) % self.window;
            out.extend_from_slice(&self.data[i * 7..i * 7 + 7]);
        }
    }

    /// The held samples, oldest first, as a new vector.
    pub fn to_vec(&self) -> Vec<f32> {
        let mut v = Vec::with_capacity(self.len * 7);
        self.extend_into(&mut v);
        v
    }
}

/// What [`Session::accept`] asks of its caller for an accepted STATE.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accepted {
    /// The window is full: run the model on it ([`Session::window`]'s floats, oldest first, or a stream
    /// fed every accepted sample), then call [`Session::decide`] with the probability.
    NeedsModel,
    /// The window is not full yet: call [`Session::decide`] with `None`.
    NoModel,
}

/// One session's decision state: mode, window, seq tracking and the therapist's latched key.
#[derive(Debug, Clone)]
pub struct Session {
    /// demonstrate / assist / dagger, from HELLO.
    mode: Mode,
    /// The model's threshold: assist when `p > threshold`.
    threshold: f32,
    /// The sliding window fed to the model.
    window: Window,
    /// The last accepted `seq`; `None` before the first STATE.
    last_seq: Option<u32>,
    /// Demonstrate mode: the last non-zero label as on/off (off until the first).
    therapist_on: bool,
    /// Number of seq jumps > 1 seen.
    gaps: u64,
    /// Number of seq values skipped by those jumps.
    skipped: u64,
    /// STATEs refused with ERROR 5 or 6.
    rejected: u64,
}

impl Session {
    /// A fresh session for `mode` with the model's `window`, `threshold` and `rc_max`.
    pub fn new(mode: Mode, window: usize, threshold: f32, rc_max: f32) -> Self {
        Session {
            mode,
            threshold,
            window: Window::new(window, rc_max),
            last_seq: None,
            therapist_on: false,
            gaps: 0,
            skipped: 0,
            rejected: 0,
        }
    }

    /// Validates a STATE and, if it is accepted, pushes it into the window and updates seq tracking. A
    /// rejected STATE changes nothing but the rejection counter.
    pub fn accept(&mut self, s: &State) -> Result<Accepted, Rejection> {
        if let Err(message) = validate_values(s) {
            self.rejected += 1;
            return Err(Rejection {
                code: ErrorCode::InvalidState,
                message,
            });
        }
        if let Some(last) = self.last_seq {
            if s.seq <= last {
                self.rejected += 1;
                return Err(Rejection {
                    code: ErrorCode::SeqNotIncreasing,
                    message: format!("seq {} is not greater than the previous seq {last}", s.seq),
                });
            }
            if s.seq > last + 1 {
                self.gaps += 1;
                self.skipped += u64::from(s.seq - last - 1);
            }
        }
        self.last_seq = Some(s.seq);
        self.window.push(&s.features);
        if self.mode == Mode::Demonstrate {
            match s.label {
                1 => self.therapist_on = false,
                2 => self.therapist_on = true,
                _ => {}
            }
        }
        if self.window.is_full() {
            Ok(Accepted::NeedsModel)
        } else {
            Ok(Accepted::NoModel)
        }
    }

    /// The DECISION for an accepted STATE `s`, given the model's probability `p` (`Some` exactly when
    /// [`Session::accept`] returned [`Accepted::NeedsModel`] and the model answered).
    pub fn decide(&self, s: &State, p: Option<f32>) -> Decision {
        let p_assist = p.unwrap_or(f32::NAN);
        let model = |p: Option<f32>| match p {
            Some(p) => (p > self.threshold, Source::Model),
            None => (false, Source::WarmUp),
        };
        let (assist, source) = match self.mode {
            Mode::Demonstrate => (self.therapist_on, Source::Therapist),
            Mode::Assist => model(p),
            Mode::Dagger => match s.label {
                1 => (false, Source::Override),
                2 => (true, Source::Override),
                _ => model(p),
            },
        };
        Decision::new(s.seq, p_assist, assist, source)
    }

    /// The session's mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The window (for inspection).
    pub fn window(&self) -> &Window {
        &self.window
    }

    /// Number of gaps (seq jumps of more than one) seen.
    pub fn gaps(&self) -> u64 {
        self.gaps
    }

    /// Number of seq values skipped by the gaps.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Number of STATEs rejected (ERROR 5 or 6).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn st(seq: u32, label: u8) -> State {
        State {
            seq,
            t: seq as f64 / 30.0,
            features: [0.1 * seq as f32, 0.0, 0.0, 0.1 * seq as f32, 50.0, 1.0, 1.0],
            pos: [f32::NAN; 3],
            label,
        }
    }

    /// Drives a session with a fake probability `p_of(seq)` whenever the window is full.
    fn drive(sess: &mut Session, states: &[State], p_of: impl Fn(u32) -> f32) -> Vec<Decision> {
        states
            .iter()
            .map(|s| match sess.accept(s).expect("accepted") {
                Accepted::NeedsModel => sess.decide(s, Some(p_of(s.seq))),
                Accepted::NoModel => sess.decide(s, None),
            })
            .collect()
    }

    #[test]
    fn window_orders_oldest_first_and_clamps_rc() {
        let mut w = Window::new(3, 100.0);
        assert!(w.is_empty());
        for k in 0..5 {
            let mut f = [k as f32; 7];
            f[4] = if k == 4 { f32::INFINITY } else { 1000.0 };
            w.push(&f);
        }
        assert!(w.is_full());
        let v = w.to_vec();
        assert_eq!(v.len(), 21);
        assert_eq!([v[0], v[7], v[14]], [2.0, 3.0, 4.0]);
        assert_eq!([v[4], v[11], v[18]], [100.0, 100.0, 100.0]);
    }

    #[test]
    fn values_validation() {
        let ok = st(1, 0);
        assert!(validate_values(&ok).is_ok());
        let mut s = ok;
        s.features[4] = f32::INFINITY;
        s.pos = [f32::NAN, 0.0, f32::NAN];
        assert!(
            validate_values(&s).is_ok(),
            "rc=+inf and pos NaN are allowed"
        );
        type Mutation = Box<dyn Fn(&mut State)>;
        let bad: Vec<Mutation> = vec![
            Box::new(|s| s.features[0] = f32::NAN),
            Box::new(|s| s.features[3] = f32::INFINITY),
            Box::new(|s| s.features[4] = f32::NAN),
            Box::new(|s| s.features[4] = f32::NEG_INFINITY),
            Box::new(|s| s.features[5] = f32::NEG_INFINITY),
            Box::new(|s| s.features[IS_TRACK] = 0.5),
            Box::new(|s| s.features[IS_TRACK] = f32::NAN),
            Box::new(|s| s.pos[1] = f32::INFINITY),
            Box::new(|s| s.t = f64::NAN),
            Box::new(|s| s.label = 3),
        ];
        for (i, f) in bad.iter().enumerate() {
            let mut s = ok;
            f(&mut s);
            assert!(validate_values(&s).is_err(), "case {i}: {s:?}");
        }
    }

    #[test]
    fn rejected_state_changes_nothing() {
        let mut sess = Session::new(Mode::Demonstrate, 2, 0.5, 10.0);
        assert_eq!(sess.accept(&st(5, 2)).unwrap(), Accepted::NoModel);
        let mut bad = st(6, 1);
        bad.features[0] = f32::NAN;
        assert_eq!(sess.accept(&bad).unwrap_err().code, ErrorCode::InvalidState);
        assert_eq!(
            sess.window().len(),
            1,
            "rejected STATE must not enter the window"
        );
        // label 1 of the rejected STATE did not switch the therapist off
        let s6 = st(6, 0);
        assert!(matches!(sess.accept(&s6).unwrap(), Accepted::NeedsModel));
        assert_eq!(sess.decide(&s6, Some(0.0)).assist, 1);
        assert_eq!(
            sess.accept(&st(6, 0)).unwrap_err().code,
            ErrorCode::SeqNotIncreasing
        );
        assert_eq!(
            sess.accept(&st(3, 0)).unwrap_err().code,
            ErrorCode::SeqNotIncreasing
        );
        assert_eq!(sess.rejected(), 3);
        assert_eq!(sess.window().len(), 2);
        sess.accept(&st(10, 0)).unwrap();
        assert_eq!((sess.gaps(), sess.skipped()), (1, 3));
    }

    #[test]
    fn demonstrate_latches_last_nonzero_label() {
        let mut sess = Session::new(Mode::Demonstrate, 3, 0.5, 10.0);
        let labels = [0, 0, 2, 0, 0, 1, 0, 2];
        let states: Vec<State> = labels
            .iter()
            .enumerate()
            .map(|(i, &l)| st(i as u32, l))
            .collect();
        let d = drive(&mut sess, &states, |_| 0.9);
        let assist: Vec<u8> = d.iter().map(|d| d.assist).collect();
        assert_eq!(assist, [0, 0, 1, 1, 1, 0, 0, 1]);
        assert!(d.iter().all(|d| d.source == Source::Therapist as u8));
        assert!(d[..2].iter().all(|d| d.p_assist.is_nan()));
        assert!(
            d[2..].iter().all(|d| d.p_assist == 0.9),
            "p_assist is reported in demonstrate too"
        );
    }

    #[test]
    fn assist_warms_up_then_thresholds_and_ignores_label() {
        let mut sess = Session::new(Mode::Assist, 3, 0.5, 10.0);
        let states: Vec<State> = (0..6)
            .map(|i| st(i, if i % 2 == 0 { 2 } else { 1 }))
            .collect();
        let d = drive(&mut sess, &states, |seq| {
            [0.0, 0.0, 0.2, 0.5, 0.51, 0.9][seq as usize]
        });
        let got: Vec<(u8, u8)> = d.iter().map(|d| (d.assist, d.source)).collect();
        assert_eq!(got, [(0, 0), (0, 0), (0, 1), (0, 1), (1, 1), (1, 1)]);
        assert!(d[0].p_assist.is_nan() && d[1].p_assist.is_nan());
    }

    #[test]
    fn dagger_override_is_momentary_and_from_first_sample() {
        let mut sess = Session::new(Mode::Dagger, 3, 0.5, 10.0);
        let labels = [2, 0, 0, 1, 0, 2, 0];
        let states: Vec<State> = labels
            .iter()
            .enumerate()
            .map(|(i, &l)| st(i as u32, l))
            .collect();
        let d = drive(&mut sess, &states, |_| 0.8);
        let got: Vec<(u8, u8)> = d.iter().map(|d| (d.assist, d.source)).collect();
        assert_eq!(
            got,
            [(1, 3), (0, 0), (1, 1), (0, 3), (1, 1), (1, 3), (1, 1)]
        );
        assert!(d[0].p_assist.is_nan());
        assert_eq!(d[3].p_assist, 0.8, "overridden sample still reports p");
    }
}
