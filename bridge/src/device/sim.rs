//! The simulated Touch: a stylus point mass held by the simulated patient's hand
//! (`iart_core::sim::Patient`) through a stiff, damped grip. The commanded force acts on the stylus, the
//! grip passes it on to the hand, so the assistance really moves the cursor against the patient's own
//! dynamics. One [`HapticDevice::command`] advances the physics by one fixed servo period; the runner
//! paces the calls at 1 kHz in real time.

use iart_core::curves::Curve;
use iart_core::sim::patient::{HandSample, Patient, Subject};
use iart_core::V3;

use super::{DeviceError, DeviceInfo, DeviceSample, HapticDevice};
use crate::control::{TOUCH_CONTINUOUS_FORCE_N, TOUCH_PEAK_FORCE_N};

/// Effective moving mass of the Touch's stylus and arm (kg).
pub const STYLUS_MASS_KG: f64 = 0.045;
/// Grip stiffness between hand and stylus (N/mm).
pub const GRIP_N_PER_MM: f64 = 0.5;
/// Grip damping (N·s/mm): about 0.7 of critical for the stylus mass.
pub const GRIP_DAMPING_N_S_PER_MM: f64 = 0.0066;
/// Integration substeps per servo period (0.5 ms each at 1 kHz; the grip mode is ~17 Hz).
const SUBSTEPS: usize = 2;

/// How to build the simulated device.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// The simulated patient.
    pub subject: Subject,
    /// Seed of the patient's noise and episodes.
    pub seed: u64,
    /// The curve the patient tracks until the first TRAJECTORY (and always, if `follow_trajectory` is
    /// false).
    pub curve: Curve,
    /// Whether a TRAJECTORY makes the patient start tracking that curve (from its start point).
    pub follow_trajectory: bool,
    /// Physics step per `command` (s): the servo period.
    pub period_s: f64,
}

impl SimConfig {
    /// Preset subject `subject` (1..=9), tracking the library curve `curve` with default parameters.
    pub fn preset(subject: u32, curve: &str, seed: u64) -> Result<SimConfig, DeviceError> {
        let subject = Subject::preset(subject).ok_or_else(|| {
            DeviceError::Other(format!(
                "--sim-subject {subject}: presets are 1..={}",
                iart_core::sim::patient::PRESET_COUNT
            ))
        })?;
        let curve = iart_core::curves::build(curve, &[] as &[(&str, f64)])
            .map_err(|e| DeviceError::Other(format!("--sim-curve {curve}: {e}")))?;
        Ok(SimConfig {
            subject,
            seed,
            curve,
            follow_trajectory: true,
            period_s: 1.0 / crate::control::SERVO_HZ,
        })
    }
}

/// The simulated device (see the module doc).
#[derive(Debug, Clone)]
pub struct SimDevice {
    /// Construction parameters (for re-targeting the patient).
    cfg: SimConfig,
    /// The hand.
    patient: Patient,
    /// The hand's last sample.
    hand: HandSample,
    /// Stylus position (mm).
    pos: V3,
    /// Stylus velocity (mm/s).
    vel: V3,
    /// The force applied at the last `command` (N).
    applied: V3,
}

impl SimDevice {
    /// A stylus in the patient's hand at the start of `cfg.curve`, at rest.
    pub fn new(cfg: SimConfig) -> SimDevice {
        let patient = Patient::new(cfg.subject.clone(), cfg.curve.clone(), cfg.seed);
        let hand = patient.sample();
        SimDevice {
            cfg,
            patient,
            pos: hand.pos,
            vel: hand.vel,
            hand,
            applied: V3::zeros(),
        }
    }

    /// The simulated hand's last sample (ground truth, tests).
    pub fn hand(&self) -> &HandSample {
        &self.hand
    }

    /// The force applied at the last `command` (N).
    pub fn applied_force(&self) -> V3 {
        self.applied
    }

    /// The physics step per `command` (s).
    pub fn period_s(&self) -> f64 {
        self.cfg.period_s
    }
}

impl HapticDevice for SimDevice {
    fn info(&self) -> DeviceInfo {
        DeviceInfo {
            name: "sim".to_string(),
            peak_force_n: TOUCH_PEAK_FORCE_N,
            continuous_force_n: TOUCH_CONTINUOUS_FORCE_N,
        }
    }

    fn read(&mut self) -> Result<DeviceSample, DeviceError> {
        Ok(DeviceSample {
            pos: self.pos,
            vel: self.vel,
            buttons: 0,
        })
    }

    fn command(&mut self, force: V3) -> Result<(), DeviceError> {
        let force = if force.iter().all(|f| f.is_finite()) {
            force
        } else {
            V3::zeros()
        };
        self.applied = force;
        let h = self.cfg.period_s / SUBSTEPS as f64;
        for _ in 0..SUBSTEPS {
            // Grip force on the stylus (N): spring and damper to the hand.
            let grip = (self.hand.pos - self.pos) * GRIP_N_PER_MM
                + (self.hand.vel - self.vel) * GRIP_DAMPING_N_S_PER_MM;
            // N / kg = m/s² = 1000 mm/s². Semi-implicit Euler.
            let acc = (force + grip) * (1000.0 / STYLUS_MASS_KG);
            self.vel += acc * h;
            self.pos += self.vel * h;
            self.hand = self.patient.step(h, -grip);
        }
        Ok(())
    }

    fn reference_changed(&mut self, curve: &Curve) {
        if self.cfg.follow_trajectory {
            self.patient = Patient::new(self.cfg.subject.clone(), curve.clone(), self.cfg.seed);
            self.hand = self.patient.sample();
            self.pos = self.hand.pos;
            self.vel = self.hand.vel;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dev(follow: bool) -> SimDevice {
        let mut cfg = SimConfig::preset(5, "circle", 7).unwrap();
        cfg.follow_trajectory = follow;
        SimDevice::new(cfg)
    }

    #[test]
    fn stylus_follows_the_hand_without_force() {
        let mut d = dev(true);
        let mut worst: f64 = 0.0;
        for _ in 0..3000 {
            d.command(V3::zeros()).unwrap();
            let s = d.read().unwrap();
            worst = worst.max(s.pos.metric_distance(&d.hand().pos));
        }
        // The hand moves along the circle at ~30 mm/s; the grip keeps the stylus within a fraction of a mm.
        assert!(worst < 1.0, "stylus lagged the hand by {worst} mm");
        assert!(
            d.read().unwrap().vel.norm() > 1.0,
            "the patient should be moving"
        );
    }

    #[test]
    fn a_constant_force_displaces_the_stylus_and_the_hand() {
        let mut a = dev(true);
        let mut b = dev(true);
        for _ in 0..2000 {
            a.command(V3::zeros()).unwrap();
            b.command(V3::new(0.0, 0.0, 0.5)).unwrap();
        }
        let dz = b.read().unwrap().pos[2] - a.read().unwrap().pos[2];
        // Same seed and curve, so the only difference is the force: 0.5 N against the hand's spring
        // (0.036 .. 0.144 N/mm across presets) moves it several mm.
        assert!(dz > 2.0, "0.5 N moved the stylus only {dz} mm");
        assert!(b.hand().pos[2] - a.hand().pos[2] > 2.0);
    }

    #[test]
    fn non_finite_force_is_ignored() {
        let mut d = dev(true);
        d.command(V3::new(f64::NAN, 0.0, 0.0)).unwrap();
        assert_eq!(d.applied_force(), V3::zeros());
        assert!(d.read().unwrap().pos.iter().all(|p| p.is_finite()));
    }

    #[test]
    fn reference_change_retargets_the_patient_only_when_following() {
        let line = iart_core::curves::build("line", &[] as &[(&str, f64)]).unwrap();
        let mut d = dev(true);
        d.reference_changed(&line);
        assert_eq!(d.read().unwrap().pos, line.start());
        let mut d = dev(false);
        let before = d.read().unwrap().pos;
        d.reference_changed(&line);
        assert_eq!(d.read().unwrap().pos, before);
    }
}
