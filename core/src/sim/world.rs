//! The simulated session: a patient tracking a curve, the task computing the local state at the frame
//! rate (30 Hz), a therapist deciding from it, and the ER force applied by a simulated servo (1 kHz)
//! while assistance is on. Deterministic for a seed; produces one [`SimSample`] per frame.

use serde::{Deserialize, Serialize};

use crate::control::{target_point, ErParams, ForceLimits, ForceShaper, Phase};
use crate::curves::Curve;
use crate::features::{Tracker, TrackerConfig};
use crate::sim::patient::{Patient, Subject};
use crate::sim::therapist::Therapist;
use crate::V3;

/// What went wrong setting up a simulation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// Frame or servo rate not positive and finite, or servo slower than frames.
    #[error("bad rate: {what} = {value} Hz (frame rate must be > 0, servo rate >= frame rate)")]
    BadRate {
        /// Which rate.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// ER gains or radius negative or non-finite.
    #[error("bad ER parameters: {0}")]
    BadGains(String),
}

/// Simulation settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WorldConfig {
    /// Task frame rate (Hz): features, therapist decisions and samples.
    pub rate_hz: f64,
    /// Servo rate (Hz) at which the ER force is recomputed, like the haptic bridge.
    pub servo_hz: f64,
    /// ER law gains and radius.
    pub er: ErParams,
    /// Seed of the patient's noise and episodes.
    pub seed: u64,
    /// The haptic bridge's shaping of the force (gain ramp, clamp, rate limit; [`ForceShaper`]), or
    /// `None` for the ideal ER force: on and off at once and unbounded (up to ~13 N on a 130 mm
    /// return where the Touch gives 0.88 N). `None` is the default because the imitation figures and
    /// the default model were measured with it; the DAgger experiment uses the bridge's limits.
    #[serde(default)]
    pub limits: Option<ForceLimits>,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            rate_hz: 30.0,
            servo_hz: 1000.0,
            er: ErParams::default(),
            seed: 1,
            limits: None,
        }
    }
}

/// Who switches the force on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AssistMode {
    /// The therapist's key (demonstration).
    Therapist,
    /// Never (the therapist's key is still recorded as the label).
    Never,
    /// Always.
    Always,
}

/// One frame of a simulated session.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimSample {
    /// Frame number, from 0.
    pub seq: u32,
    /// Time (s) of the frame.
    pub t: f64,
    /// Local state `[ex, ey, ez, e, rc, v, is_track]`.
    pub features: [f32; 7],
    /// Cursor position (mm).
    pub pos: [f32; 3],
    /// The therapist's key.
    pub label_on: bool,
    /// Whether the ER force is applied during the following frame interval.
    pub assist: bool,
    /// Trial number (ground truth).
    pub trial: u32,
    /// The patient is in a drift episode (ground truth).
    pub drifting: bool,
    /// The patient is hesitating (ground truth).
    pub hesitating: bool,
}

/// Patient + curve + trackers + therapist at a fixed frame rate.
pub struct World {
    /// Settings.
    cfg: WorldConfig,
    /// The simulated hand.
    patient: Patient,
    /// What the task (Unity) computes features with, at the frame rate.
    task_tracker: Tracker,
    /// What the servo (bridge) computes the ER target with, at the servo rate.
    servo_tracker: Tracker,
    /// Who labels (and, in [`AssistMode::Therapist`], assists).
    therapist: Box<dyn Therapist>,
    /// Who switches the force on.
    mode: AssistMode,
    /// Next frame number.
    seq: u32,
    /// Trial the trackers were last reset for.
    trial: u32,
    /// Whether the force was on during the last frame (to hand over the tracker seat).
    was_assisting: bool,
    /// Ramp, clamp and rate limit state when [`WorldConfig::limits`] is set.
    shaper: ForceShaper,
    /// Largest |F| (N) applied so far.
    max_force_n: f64,
}

impl World {
    /// A session at t = 0 with the patient at the start of `curve`.
    pub fn new(
        curve: Curve,
        subject: Subject,
        therapist: Box<dyn Therapist>,
        cfg: WorldConfig,
    ) -> Result<World, SimError> {
        if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0) {
            return Err(SimError::BadRate {
                what: "rate_hz",
                value: cfg.rate_hz,
            });
        }
        if !(cfg.servo_hz.is_finite() && cfg.servo_hz >= cfg.rate_hz) {
            return Err(SimError::BadRate {
                what: "servo_hz",
                value: cfg.servo_hz,
            });
        }
        let ErParams { kp, kd, r } = cfg.er;
        if ![kp, kd, r].iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(SimError::BadGains(format!("kp={kp} kd={kd} r={r}")));
        }
        if let Some(l) = cfg.limits {
            let ForceLimits {
                clamp_n,
                ramp_s,
                rate_limit_n_per_s,
            } = l;
            if ![clamp_n, ramp_s, rate_limit_n_per_s]
                .iter()
                .all(|v| v.is_finite() && *v >= 0.0)
            {
                return Err(SimError::BadGains(format!(
                    "force limits clamp_n={clamp_n} ramp_s={ramp_s} rate_limit_n_per_s={rate_limit_n_per_s}"
                )));
            }
        }
        let task_tracker =
            Tracker::with_config(curve.clone(), TrackerConfig::for_rate(cfg.rate_hz));
        let servo_tracker =
            Tracker::with_config(curve.clone(), TrackerConfig::for_rate(cfg.servo_hz));
        let patient = Patient::new(subject, curve, cfg.seed);
        Ok(World {
            cfg,
            patient,
            task_tracker,
            servo_tracker,
            therapist,
            mode: AssistMode::Therapist,
            seq: 0,
            trial: 0,
            was_assisting: false,
            shaper: ForceShaper::new(),
            max_force_n: 0.0,
        })
    }

    /// Choose who switches the force on (default [`AssistMode::Therapist`]).
    pub fn set_mode(&mut self, mode: AssistMode) {
        self.mode = mode;
    }

    /// The simulated patient.
    pub fn patient(&self) -> &Patient {
        &self.patient
    }

    /// The largest force magnitude (N) the simulated servo has applied so far.
    pub fn max_force_n(&self) -> f64 {
        self.max_force_n
    }

    /// The settings.
    pub fn config(&self) -> &WorldConfig {
        &self.cfg
    }

    /// Current time (s).
    pub fn t(&self) -> f64 {
        self.seq as f64 / self.cfg.rate_hz
    }

    /// One frame, assistance chosen by the mode.
    pub fn step(&mut self) -> SimSample {
        self.step_with(None)
    }

    /// One frame: features now, the therapist's label, then `assist` (or the mode's choice when
    /// `None`) held over the frame interval while the servo applies the ER force.
    pub fn step_with(&mut self, assist: Option<bool>) -> SimSample {
        let t = self.t();
        let hand = self.patient.sample();
        self.sync_trial(hand.trial);
        let state = self.task_tracker.update(hand.pos, hand.vel, hand.is_track);
        let label_on = self.therapist.decide(&state, t);
        let assist = assist.unwrap_or(match self.mode {
            AssistMode::Therapist => label_on,
            AssistMode::Never => false,
            AssistMode::Always => true,
        });
        let sample = SimSample {
            seq: self.seq,
            t,
            features: state.to_f32(),
            pos: hand.pos.map(|v| v as f32).into(),
            label_on,
            assist,
            trial: hand.trial,
            drifting: hand.drifting,
            hesitating: hand.hesitating,
        };
        if assist && !self.was_assisting {
            self.servo_tracker.seat(self.task_tracker.last_s());
        }
        self.was_assisting = assist;
        let frame = 1.0 / self.cfg.rate_hz;
        let n = (self.cfg.servo_hz / self.cfg.rate_hz - 1e-9)
            .ceil()
            .max(1.0) as usize;
        let h = frame / n as f64;
        for _ in 0..n {
            let hand = self.patient.sample();
            self.sync_trial(hand.trial);
            // With the bridge's limits the force also ramps down after assistance ends.
            let pulling = assist || (self.cfg.limits.is_some() && self.shaper.gain() > 0.0);
            let raw: V3 = if pulling {
                let closest = self.servo_tracker.locate(hand.pos);
                let target = target_point(
                    self.servo_tracker.curve(),
                    &closest,
                    hand.pos,
                    Phase::from_tracking(hand.is_track),
                    self.cfg.er.r,
                );
                self.cfg.er.force(hand.pos, hand.vel, &target)
            } else {
                V3::zeros()
            };
            let force = match &self.cfg.limits {
                Some(lim) => self.shaper.step(raw, assist, h, lim),
                None => raw,
            };
            self.max_force_n = self.max_force_n.max(force.norm());
            self.patient.step(h, force);
        }
        self.seq += 1;
        sample
    }

    fn sync_trial(&mut self, trial: u32) {
        if trial != self.trial {
            self.trial = trial;
            self.task_tracker.reset();
            self.servo_tracker.reset();
        }
    }

    /// Run for `seconds` of frames.
    pub fn run(&mut self, seconds: f64) -> Vec<SimSample> {
        let n = (seconds * self.cfg.rate_hz).round().max(0.0) as usize;
        (0..n).map(|_| self.step()).collect()
    }
}

/// Convenience: a fresh [`World`] run for `seconds`.
pub fn simulate(
    curve: Curve,
    subject: Subject,
    therapist: Box<dyn Therapist>,
    cfg: WorldConfig,
    seconds: f64,
) -> Result<Vec<SimSample>, SimError> {
    let mut w = World::new(curve, subject, therapist, cfg)?;
    Ok(w.run(seconds))
}
