//! The simulator turned into data: choosing a reference curve (a library name with parameters, or any
//! `x,y,z` CSV), running the `iart-core` world (a simulated patient, a simulated therapist and the ER
//! force) and writing the result as a recording in exactly the server's CSV format plus its JSON sidecar,
//! in demonstrate mode. [`simulate_rows`] and [`sidecar`] are pure and deterministic for a seed; the only
//! file access is [`load_curve`] (reading a curve CSV) and [`write_recording`]. `iart curves` and
//! `iart simulate` ([`cli`]) are thin wrappers over these, and the experiments call them directly.
//! [`closed_loop`] runs the same world with a real model deciding (and, in DAgger, the patient overriding):
//! `iart simulate --model` and the experiments.
//!
//! # Decisions
//! - Row mapping (demonstrate mode): `label` = 2 when the therapist's key is on, else 1; `assist` = the
//!   same action (the therapist decides in demonstrate mode); `source` = 2 (therapist); `p_assist` = NaN
//!   (no model ran); `t` = simulated seconds from 0; `seq` = frame number from 0.
//! - The sidecar is deterministic too: a simulated session has no wall clock, so `started_unix` is 0
//!   (the simulation's t = 0) and the seed, curve, subject and therapist go into `extra`, which makes two
//!   runs with the same flags byte-identical, CSV and JSON.

pub mod cli;
pub mod closed_loop;

use std::path::{Path, PathBuf};

use anyhow::Context;
use iart_core::control::ForceLimits;
use iart_core::curves::{self, Curve};
use iart_core::sim::{
    therapist_by_name, Subject, World, WorldConfig, PRESET_COUNT, THERAPIST_NAMES,
};
use serde_json::{json, Map, Value};

use iart_data::recording::{Ended, Row, SessionMode, Sidecar};

use iart_data::recording;

/// Simulator identification written into every sidecar (`extra.simulator`).
pub const SIMULATOR_VERSION: &str = concat!("iart-core/", env!("CARGO_PKG_VERSION"), " world-v1");
pub use iart_data::dataset::SOURCE_THERAPIST;

/// Where a reference curve comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum CurveSpec {
    /// A library curve with `name=value` parameters (`spacing` among them if wanted).
    Named {
        /// Library name (`iart curves list`).
        name: String,
        /// Parameter overrides.
        params: Vec<(String, f64)>,
    },
    /// Any CSV of `x,y,z` points, resampled at `spacing` mm.
    File {
        /// The CSV file.
        path: PathBuf,
        /// Resampling step (mm).
        spacing: f64,
    },
}

impl CurveSpec {
    /// A library curve with its default parameters.
    pub fn named(name: &str) -> Self {
        CurveSpec::Named {
            name: name.to_string(),
            params: Vec::new(),
        }
    }

    /// The short description written into sidecars and reports (`helix`, `helix(turns=4)`, `file:path`).
    pub fn label(&self) -> String {
        match self {
            CurveSpec::Named { name, params } if params.is_empty() => name.clone(),
            CurveSpec::Named { name, params } => {
                let p: Vec<String> = params.iter().map(|(k, v)| format!("{k}={v}")).collect();
                format!("{name}({})", p.join(","))
            }
            CurveSpec::File { path, .. } => format!("file:{}", path.display()),
        }
    }
}

/// Builds (or reads) the curve. Errors name the curve or the file with its line and column.
pub fn load_curve(spec: &CurveSpec) -> anyhow::Result<Curve> {
    match spec {
        CurveSpec::Named { name, params } => {
            curves::build(name, params).with_context(|| format!("curve {name:?}"))
        }
        CurveSpec::File { path, spacing } => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read curve file {}", path.display()))?;
            Curve::from_csv_str_with_spacing(&text, *spacing)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
        }
    }
}

/// One simulated demonstration.
#[derive(Debug, Clone)]
pub struct SimSpec {
    /// The reference curve.
    pub curve: Curve,
    /// How the curve was chosen ([`CurveSpec::label`]).
    pub curve_label: String,
    /// Preset subject `1..=9`.
    pub subject: u32,
    /// Therapist rule name (one of [`THERAPIST_NAMES`]).
    pub therapist: String,
    /// The therapist also assists while the patient returns to the start.
    pub assist_returning: bool,
    /// Simulated duration (s).
    pub seconds: f64,
    /// Seed of the patient's noise and episodes.
    pub seed: u64,
    /// Frame rate (Hz) of the task (the paper: 30).
    pub rate_hz: f64,
}

/// What is wrong with a [`SimSpec`].
#[derive(Debug, thiserror::Error)]
pub enum SimSpecError {
    /// Subject outside the presets.
    #[error("subject {0} is not a preset (1..={PRESET_COUNT})")]
    Subject(u32),
    /// Unknown therapist.
    #[error("unknown therapist {0:?}; known: {known}", known = THERAPIST_NAMES.join(", "))]
    Therapist(String),
    /// Duration not positive and finite, or too short for a frame.
    #[error("--seconds {0} must be finite and give at least one frame")]
    Seconds(f64),
    /// The world refused the settings.
    #[error(transparent)]
    World(#[from] iart_core::sim::SimError),
}

/// Runs the simulation and returns the recording rows (see the module doc for the mapping), with the
/// ideal ER force ([`WorldConfig::limits`] `None`).
pub fn simulate_rows(spec: &SimSpec) -> Result<Vec<Row>, SimSpecError> {
    simulate_rows_with(spec, None)
}

/// [`simulate_rows`] with the force shaped by `limits` (the bridge's ramp, clamp and rate limit).
pub fn simulate_rows_with(
    spec: &SimSpec,
    limits: Option<ForceLimits>,
) -> Result<Vec<Row>, SimSpecError> {
    let mut world = world_of(spec, limits)?;
    Ok(rows_of(world.run(spec.seconds)))
}

/// The world of `spec` (its preset subject, its named therapist, its curve and seed), with the force
/// shaped by `limits` (`None`: the ideal ER force).
pub fn world_of(spec: &SimSpec, limits: Option<ForceLimits>) -> Result<World, SimSpecError> {
    let subject = Subject::preset(spec.subject).ok_or(SimSpecError::Subject(spec.subject))?;
    let therapist = therapist_by_name(&spec.therapist, spec.assist_returning)
        .ok_or_else(|| SimSpecError::Therapist(spec.therapist.clone()))?;
    if !(spec.seconds.is_finite() && spec.seconds * spec.rate_hz >= 1.0) {
        return Err(SimSpecError::Seconds(spec.seconds));
    }
    let cfg = WorldConfig {
        rate_hz: spec.rate_hz,
        seed: spec.seed,
        limits,
        ..WorldConfig::default()
    };
    Ok(World::new(spec.curve.clone(), subject, therapist, cfg)?)
}

/// Recording rows of simulated samples: the therapist's decision is the row's action and `assist`.
pub fn rows_of(samples: Vec<iart_core::sim::SimSample>) -> Vec<Row> {
    samples
        .into_iter()
        .map(|s| {
            let action = if s.label_on { 2 } else { 1 };
            Row {
                seq: s.seq,
                t: s.t,
                features: s.features,
                pos: s.pos,
                label: action,
                p_assist: f32::NAN,
                assist: u8::from(s.label_on),
                source: SOURCE_THERAPIST,
            }
        })
        .collect()
}

/// The sidecar of a simulated demonstration (deterministic, see the module doc).
pub fn sidecar(spec: &SimSpec, rows: &[Row]) -> Sidecar {
    let mut extra = Map::new();
    let mut put = |k: &str, v: Value| {
        extra.insert(k.to_string(), v);
    };
    put("curve", json!(spec.curve_label));
    put("curve_length_mm", json!(spec.curve.length()));
    put("subject", json!(spec.subject));
    put("therapist", json!(spec.therapist));
    put("assist_returning", json!(spec.assist_returning));
    put("seconds", json!(spec.seconds));
    put("rate_hz", json!(spec.rate_hz));
    put("seed", json!(spec.seed));
    put("simulator", json!(SIMULATOR_VERSION));
    Sidecar {
        protocol_version: 1,
        session: format!(
            "sim-s{}-{}-seed{}",
            spec.subject,
            sanitize(&spec.curve_label),
            spec.seed
        ),
        client: "iart simulate".to_string(),
        patient: format!("sim-s{}", spec.subject),
        mode: SessionMode::Demonstrate,
        model_requested: String::new(),
        model: String::new(),
        started_utc: "1970-01-01T00:00:00Z".to_string(),
        started_unix: 0.0,
        samples: rows.len() as u64,
        seq_gaps: 0,
        ended: Ended::Bye,
        extra,
    }
}

/// `[A-Za-z0-9_-]` only, other characters as `_` (session ids follow the patient-id alphabet).
fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Writes `rows` to `out` (fsynced) and the sidecar next to it (`out` with `.json`) through the durable
/// atomic write, whose fsync of the directory also makes the recording's new name durable.
pub fn write_recording(out: &Path, rows: &[Row], sidecar: &Sidecar) -> anyhow::Result<()> {
    recording::write_file(out, rows)?;
    let side = recording::sidecar_path(out);
    let mut text = serde_json::to_string_pretty(sidecar).context("serialising the sidecar")?;
    text.push('\n');
    iart_data::layout::atomic_write(&side, text.as_bytes())
        .with_context(|| format!("writing {}", side.display()))?;
    Ok(())
}

/// Simulates `spec` and writes the recording and its sidecar to `out`; returns the rows.
pub fn simulate_to_file(spec: &SimSpec, out: &Path) -> anyhow::Result<Vec<Row>> {
    let rows = simulate_rows(spec)?;
    write_recording(out, &rows, &sidecar(spec, &rows))?;
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(seed: u64) -> SimSpec {
        SimSpec {
            curve: curves::build::<&str>("circle", &[]).unwrap(),
            curve_label: "circle".into(),
            subject: 5,
            therapist: "history".into(),
            assist_returning: false,
            seconds: 4.0,
            seed,
            rate_hz: 30.0,
        }
    }

    #[test]
    fn rows_follow_the_demonstrate_mapping() {
        let rows = simulate_rows(&spec(1)).unwrap();
        assert_eq!(rows.len(), 120);
        for (k, r) in rows.iter().enumerate() {
            assert_eq!(r.seq as usize, k);
            assert!((r.t - k as f64 / 30.0).abs() < 1e-9);
            assert!(r.label == 1 || r.label == 2);
            assert_eq!(r.assist, u8::from(r.label == 2));
            assert_eq!(r.source, 2);
            assert!(r.p_assist.is_nan());
        }
    }

    #[test]
    fn bad_specs_are_refused() {
        assert!(matches!(
            simulate_rows(&SimSpec {
                subject: 10,
                ..spec(1)
            }),
            Err(SimSpecError::Subject(10))
        ));
        assert!(matches!(
            simulate_rows(&SimSpec {
                subject: 0,
                ..spec(1)
            }),
            Err(SimSpecError::Subject(0))
        ));
        let e = simulate_rows(&SimSpec {
            therapist: "nobody".into(),
            ..spec(1)
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("nobody") && e.contains("history"), "{e}");
        assert!(simulate_rows(&SimSpec {
            seconds: f64::NAN,
            ..spec(1)
        })
        .is_err());
        assert!(simulate_rows(&SimSpec {
            seconds: 0.0,
            ..spec(1)
        })
        .is_err());
    }

    #[test]
    fn curve_labels() {
        assert_eq!(CurveSpec::named("helix").label(), "helix");
        let s = CurveSpec::Named {
            name: "helix".into(),
            params: vec![("turns".into(), 4.0)],
        };
        assert_eq!(s.label(), "helix(turns=4)");
        assert_eq!(sanitize("helix(turns=4)"), "helix_turns_4_");
    }
}
