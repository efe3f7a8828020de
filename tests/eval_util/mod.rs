//! Shared fixtures of the `eval_*` tests: crafted recordings and a hand-built LSTM whose decision is
//! known in closed form, so expected figures are computed here, independently of `iart::eval`.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use iart_data::recording::{write_file, Row};
use iart_model::{write_onnx, LstmWeights, ModelMeta};

/// Runs the real binary.
pub fn iart(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_iart"))
        .args(args)
        .output()
        .expect("run iart")
}

/// Stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A row with error magnitude `e` (as `ex`), the rest constant, and the given therapist action.
pub fn row(seq: u32, e: f32, on: bool) -> Row {
    Row {
        seq,
        t: seq as f64 / 30.0,
        features: [e, 0.0, 0.0, e, 50.0, 10.0, 1.0],
        pos: [0.0; 3],
        label: if on { 2 } else { 1 },
        p_assist: f32::NAN,
        assist: u8::from(on),
        source: 2,
    }
}

/// Error magnitudes cycling through values far from 7 mm (2, 5, 9, 12), in a pattern that is not
/// periodic with the labels.
pub fn e_of(k: u32) -> f32 {
    [2.0, 9.0, 5.0, 12.0, 12.0, 2.0, 9.0][(k % 7) as usize]
}

/// Writes rows `(e_of(k), label(k))` for `k < n` to `dir/name`.
pub fn recording(dir: &Path, name: &str, n: u32, label: impl Fn(u32, f32) -> bool) -> PathBuf {
    let p = dir.join(name);
    let rows: Vec<Row> = (0..n).map(|k| row(k, e_of(k), label(k, e_of(k)))).collect();
    write_file(&p, &rows).unwrap();
    p
}

/// An LSTM (H = 1, window 30) that decides "assist" iff the window's *last* sample has `e > theta`:
/// the forget gate is shut (bias −30), input and output gates open (+30), the cell input is
/// `tanh(k (e − θ))`, and the read-out is `σ(12 h)`, so P is ≈ 0 or ≈ 1 for e at least 2 mm from θ.
pub fn last_sample_threshold_model(path: &Path, theta: f32) -> ModelMeta {
    let mut w = LstmWeights::zeros(1, 7);
    let k = 4.0;
    // W rows are gates i, o, f, c (ONNX order); columns are the 7 features.
    w.w[3 * 7 + 3] = k; // cell input reads e
    w.b[0] = 30.0; // i
    w.b[1] = 30.0; // o
    w.b[2] = -30.0; // f
    w.b[3] = -k * theta; // c
    w.w_out = vec![12.0];
    let mut meta = ModelMeta::paper_defaults(1, 1000.0);
    meta.provenance
        .insert("source".into(), "eval test: last-sample threshold".into());
    write_onnx(path, &w, &meta).unwrap();
    meta
}

/// Confusion counts `(tp, fp, tn, fn)` of "e > theta at each window's last row" against the labels,
/// over windows of 30 rows: rows 29..n.
pub fn expected_confusion(
    n: u32,
    theta: f32,
    label: impl Fn(u32, f32) -> bool,
) -> (u64, u64, u64, u64) {
    let (mut tp, mut fp, mut tn, mut fneg) = (0, 0, 0, 0);
    for k in 29..n {
        let e = e_of(k);
        match (label(k, e), e > theta) {
            (true, true) => tp += 1,
            (false, true) => fp += 1,
            (false, false) => tn += 1,
            (true, false) => fneg += 1,
        }
    }
    (tp, fp, tn, fneg)
}
