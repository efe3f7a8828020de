//! The simulated world that stands in for the person: a [`Patient`] whose hand tracks a curve (with
//! noise, drift episodes, hesitations and a real response to the assistance force), [`Therapist`] rules
//! with history that label when to assist, the patient's [`OverrideRule`] for DAgger, and a [`World`]
//! that runs them together at the task's frame rate with the ER force applied at the servo rate, and
//! [`families`] of therapists, patients and curves drawn at random for a wider evaluation world.
//! No I/O, no clocks; deterministic for a seed (PCG generators).

pub mod families;
pub mod patient;
pub mod therapist;
pub mod world;

pub use families::{CurveFamily, DrawnTherapist, PatientFamily, TherapistFamily};
pub use patient::{HandSample, Patient, Subject, MAX_SUBSTEP_S, PRESET_COUNT};
pub use therapist::{
    therapist_by_name, History, HistoryParams, Hysteresis, HysteresisParams, Instant, OnStop,
    OnStopParams, OverrideKey, OverrideRule, Reaction, Therapist, TooOften, THERAPIST_NAMES,
};
pub use world::{simulate, AssistMode, SimError, SimSample, World, WorldConfig};
