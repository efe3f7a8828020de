//! Shared fixtures of the DAgger, registry and report tests: real simulated recordings and real (tiny)
//! trained models; nothing is mocked.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use iart::registry::Registry;
use iart::sim_cli::closed_loop::{self, LoopMode};
use iart::sim_cli::{self, CurveSpec, SimSpec};
use iart_core::sim::{therapist_by_name, OverrideKey, OverrideRule, Subject, World, WorldConfig};
use iart_data::recording::{Ended, Row, Sidecar};
use iart_model::Backend;
use iart_train as train;
use iart_train::TrainConfig;

/// A tiny, fast trainer setting.
pub fn tiny(epochs: usize) -> TrainConfig {
    TrainConfig {
        epochs,
        hidden: 4,
        batch: 32,
        lr: 1e-2,
        threads: 1,
        seed: 3,
        ..TrainConfig::default()
    }
}

pub fn spec(seconds: f64, seed: u64) -> SimSpec {
    let cs = CurveSpec::named("helix");
    SimSpec {
        curve: sim_cli::load_curve(&cs).unwrap(),
        curve_label: cs.label(),
        subject: 5,
        therapist: "too-often".into(),
        assist_returning: true,
        seconds,
        seed,
        rate_hz: 30.0,
    }
}

pub fn sidecar(patient: &str, mode: &str, session: &str, rows: usize) -> Sidecar {
    Sidecar {
        protocol_version: 1,
        session: session.into(),
        client: "test".into(),
        patient: patient.into(),
        mode: mode.parse().unwrap(),
        model_requested: String::new(),
        model: "test-model".into(),
        started_utc: "1970-01-01T00:00:00Z".into(),
        started_unix: 0.0,
        samples: rows as u64,
        seq_gaps: 0,
        ended: Ended::Bye,
        extra: Default::default(),
    }
}

/// Writes a simulated demonstration of `patient` to `<data>/<patient>/<name>.csv` and returns its rows.
pub fn write_demo(data: &Path, patient: &str, name: &str, seconds: f64, seed: u64) -> Vec<Row> {
    let rows = sim_cli::simulate_rows(&spec(seconds, seed)).unwrap();
    let p = data.join(patient).join(format!("{name}.csv"));
    sim_cli::write_recording(
        &p,
        &rows,
        &sidecar(patient, "demonstrate", name, rows.len()),
    )
    .unwrap();
    rows
}

/// Trains a tiny model on `rows` and registers + promotes it for `patient`; returns its path.
pub fn register_model(models: &Path, patient: &str, rows: &[Row], epochs: usize) -> PathBuf {
    let mut ds = train::Dataset::new(30);
    ds.push_recording(
        &iart_data::recording::Recording {
            path: "mem.csv".into(),
            rows: rows.to_vec(),
            torn_tail: false,
        },
        1.0,
    )
    .unwrap();
    let out = train::train(&ds, &tiny(epochs)).unwrap();
    let reg = Registry::open(models, patient).unwrap();
    let e = reg
        .add(
            &out.weights,
            &out.meta,
            "train",
            None,
            serde_json::json!({}),
        )
        .unwrap();
    reg.promote(e.version).unwrap();
    reg.path_of(&e.file)
}

pub fn world(seed: u64) -> World {
    let s = spec(1.0, seed);
    World::new(
        s.curve,
        Subject::preset(5).unwrap(),
        therapist_by_name("too-often", true).unwrap(),
        WorldConfig {
            seed,
            ..WorldConfig::default()
        },
    )
    .unwrap()
}

/// A closed-loop session with the model at `model_path` (dagger: with the override rule).
pub fn closed_loop_rows(model_path: &Path, seconds: f64, seed: u64, dagger: bool) -> Vec<Row> {
    let p = iart_infer::load_policy(model_path, Backend::Tract).unwrap();
    let mode = if dagger {
        LoopMode::Dagger(OverrideKey::new(OverrideRule::default()))
    } else {
        LoopMode::Assist
    };
    closed_loop::run(p.as_ref(), &mut world(seed), seconds, mode)
        .unwrap()
        .rows
}

/// Writes rows as `<data>/<patient>/<name>.csv` with a sidecar of `mode`.
pub fn write_rec(data: &Path, patient: &str, name: &str, mode: &str, rows: &[Row]) -> PathBuf {
    let p = data.join(patient).join(format!("{name}.csv"));
    sim_cli::write_recording(&p, rows, &sidecar(patient, mode, name, rows.len())).unwrap();
    p
}

/// Every file under `dir`, relative, sorted (to check that nothing was written).
pub fn tree(dir: &Path) -> Vec<String> {
    fn walk(base: &Path, d: &Path, out: &mut Vec<String>) {
        if let Ok(rd) = std::fs::read_dir(d) {
            for e in rd.flatten() {
                let p = e.path();
                if p.is_dir() {
                    walk(base, &p, out);
                } else {
                    let bytes = std::fs::read(&p).unwrap_or_default();
                    out.push(format!(
                        "{} {}",
                        p.strip_prefix(base).unwrap().display(),
                        bytes.len()
                    ));
                }
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}
