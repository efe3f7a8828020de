//! The ONNX Runtime backend (cargo feature `ort`): agrees with tract and with `reference_forward`
//! within 1e-5, and a missing or unloadable `ORT_DYLIB_PATH` gives an error naming the variable or
//! the path. Run with `ORT_DYLIB_PATH=$(scripts/pyenv.sh) cargo test -p iart --features ort`; built
//! with the feature but without the variable, the agreement tests fail and say so.
#![cfg(feature = "ort")]

use std::path::PathBuf;

use iart_infer::{load_ort_policy, load_policy, ORT_DYLIB_ENV};

use iart_model::{
    reference_forward, synthetic_meta, synthetic_windows, write_onnx, Backend, LstmWeights,
};

fn dylib() -> PathBuf {
    match std::env::var_os(ORT_DYLIB_ENV).filter(|v| !v.is_empty()) {
        Some(p) => PathBuf::from(p),
        None => panic!(
            "{ORT_DYLIB_ENV} is not set but this test binary was built with --features ort; \
             run `export {ORT_DYLIB_ENV}=$(scripts/pyenv.sh)` first"
        ),
    }
}

fn check(hidden: usize, seed: u64) {
    dylib();
    let dir = tempfile::tempdir().unwrap();
    let weights = LstmWeights::random(hidden, 0.4, seed);
    let meta = synthetic_meta(hidden, seed);
    let path = dir.path().join(format!("ort_h{hidden}.onnx"));
    write_onnx(&path, &weights, &meta).unwrap();
    let ort = load_policy(&path, Backend::Ort).unwrap();
    let tract = load_policy(&path, Backend::Tract).unwrap();
    assert_eq!(ort.id(), tract.id());
    assert_eq!(ort.meta(), tract.meta());
    let windows = synthetic_windows(70, meta.window, seed);
    assert!(windows.iter().any(|x| x.is_infinite()));
    let expected: Vec<f32> = windows
        .chunks_exact(meta.window_len())
        .map(|w| reference_forward(&weights, &meta, w))
        .collect();
    for n in [1usize, 3, 64, 70] {
        let slice = &windows[..n * meta.window_len()];
        let from_ort = ort.predict(slice).unwrap();
        let from_tract = tract.predict(slice).unwrap();
        assert_eq!(from_ort.len(), n);
        for k in 0..n {
            let (o, t, e) = (from_ort[k], from_tract[k], expected[k]);
            assert!(
                (o - e).abs() < 1e-5,
                "H={hidden} n={n} window {k}: ort {o} vs reference {e}"
            );
            assert!(
                (o - t).abs() < 1e-5,
                "H={hidden} n={n} window {k}: ort {o} vs tract {t}"
            );
        }
    }
}

#[test]
fn model_ort_agrees_with_tract_and_reference_h8() {
    check(8, 31);
}

#[test]
fn model_ort_agrees_with_tract_and_reference_h100() {
    check(100, 32);
}

#[test]
fn model_ort_without_dylib_path_names_the_variable() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.onnx");
    write_onnx(
        &path,
        &LstmWeights::random(4, 0.5, 1),
        &synthetic_meta(4, 1),
    )
    .unwrap();
    let err = load_ort_policy(&path, None).err().unwrap().to_string();
    assert!(
        err.contains("ORT_DYLIB_PATH is not set") && err.contains("m.onnx"),
        "{err}"
    );
}

#[test]
fn model_ort_with_bad_dylib_names_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.onnx");
    write_onnx(
        &path,
        &LstmWeights::random(4, 0.5, 1),
        &synthetic_meta(4, 1),
    )
    .unwrap();

    let missing = dir.path().join("libonnxruntime.so.missing");
    let err = load_ort_policy(&path, Some(&missing))
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains(&missing.display().to_string()) && err.contains("does not exist"),
        "{err}"
    );

    // A file that exists but is no shared library: either dlopen fails on it, or (when another test
    // in this process already loaded the real library) it is refused as a second library. Both name it.
    let bogus = dir.path().join("libonnxruntime.so.bogus");
    std::fs::write(&bogus, b"not an ELF file").unwrap();
    let err = load_ort_policy(&path, Some(&bogus))
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains(&bogus.display().to_string()) && err.contains("ORT_DYLIB_PATH"),
        "{err}"
    );
}
