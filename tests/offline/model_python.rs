//! Checks iART's hand-written ONNX writer against the official tools: `onnx.checker` (full check)
//! and the onnxruntime Python wheel, driven through `scripts/onnx_check.py`, must accept the file
//! and reproduce `reference_forward` within 1e-5.
//!
//! Needs the venv from `scripts/pyenv.sh` (or `IART_PYTHON` pointing at a Python with onnx,
//! onnxruntime ≥ 1.31 and numpy); without one the test fails and says so.

use std::path::{Path, PathBuf};
use std::process::Command;

use iart_model::{
    reference_forward, synthetic_meta, synthetic_windows, write_onnx, LstmWeights, FORMAT, OPSET,
};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("IART_PYTHON").filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    let venv = repo().join(".venv/bin/python");
    assert!(
        venv.exists(),
        "no Python for the ONNX cross-check: {} does not exist and IART_PYTHON is not set; run scripts/pyenv.sh",
        venv.display()
    );
    venv
}

/// Windows as JSON (`[n][t][f]`), with `+inf` written as the string "inf".
fn windows_json(windows: &[f32], window: usize) -> String {
    let rows: Vec<serde_json::Value> = windows
        .chunks_exact(window * 7)
        .map(|w| {
            serde_json::Value::Array(
                w.chunks_exact(7)
                    .map(|s| {
                        serde_json::Value::Array(
                            s.iter()
                                .map(|&x| {
                                    if x.is_infinite() {
                                        "inf".into()
                                    } else {
                                        serde_json::json!(x)
                                    }
                                })
                                .collect(),
                        )
                    })
                    .collect(),
            )
        })
        .collect();
    serde_json::to_string(&rows).unwrap()
}

fn run_check(model: &Path, windows: &Path) -> serde_json::Value {
    let py = python();
    let out = Command::new(&py)
        .arg(repo().join("scripts/onnx_check.py"))
        .arg(model)
        .arg(windows)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}; run scripts/pyenv.sh", py.display()));
    assert!(
        out.status.success(),
        "onnx_check.py failed on {}:\n{}",
        model.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("onnx_check.py prints JSON")
}

fn check(hidden: usize, seed: u64, n: usize) {
    let dir = tempfile::tempdir().unwrap();
    let weights = LstmWeights::random(hidden, 0.4, seed);
    let meta = synthetic_meta(hidden, seed);
    let model = dir.path().join(format!("py_h{hidden}.onnx"));
    write_onnx(&model, &weights, &meta).unwrap();
    let windows = synthetic_windows(n, meta.window, seed);
    assert!(windows.iter().any(|x| x.is_infinite()));
    let windows_path = dir.path().join("windows.json");
    std::fs::write(&windows_path, windows_json(&windows, meta.window)).unwrap();

    let report = run_check(&model, &windows_path);
    assert_eq!(report["opset"], OPSET);
    assert_eq!(report["ir_version"], 8);
    assert_eq!(report["metadata"]["iart.format"], FORMAT);
    assert_eq!(report["metadata"]["iart.hidden"], hidden.to_string());
    let outputs: Vec<f64> = report["outputs"]
        .as_array()
        .expect("outputs array")
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(outputs.len(), n);
    for (k, (w, got)) in windows
        .chunks_exact(meta.window_len())
        .zip(&outputs)
        .enumerate()
    {
        let expected = reference_forward(&weights, &meta, w) as f64;
        assert!(
            (got - expected).abs() < 1e-5,
            "H={hidden} window {k}: onnxruntime {got} vs reference {expected}"
        );
    }
}

#[test]
fn model_python_onnxruntime_matches_reference_h100() {
    check(100, 21, 5);
}

#[test]
fn model_python_onnxruntime_matches_reference_h8() {
    check(8, 22, 70);
}
