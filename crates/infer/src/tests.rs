//! Unit tests of the inference engines: tract and the native engine against the f64 reference, the
//! native engine's load-time check against tract, and the refusals.

use super::*;
use iart_model::*;
use std::path::{Path, PathBuf};

fn write_tmp(
    dir: &tempfile::TempDir,
    name: &str,
    weights: &LstmWeights,
    meta: &ModelMeta,
) -> PathBuf {
    let path = dir.path().join(name);
    write_onnx(&path, weights, meta).unwrap();
    path
}

fn check_tract_agrees(hidden: usize, seed: u64) {
    let dir = tempfile::tempdir().unwrap();
    let weights = LstmWeights::random(hidden, 0.4, seed);
    let meta = synthetic_meta(hidden, seed);
    let path = write_tmp(&dir, &format!("h{hidden}.onnx"), &weights, &meta);
    let policy = load_policy(&path, Backend::Tract).unwrap();
    assert_eq!(policy.meta(), &meta);
    let windows = synthetic_windows(70, meta.window, seed);
    assert!(
        windows.iter().any(|x| x.is_infinite()),
        "windows must include rc = +inf"
    );
    let expected: Vec<f32> = windows
        .chunks_exact(meta.window_len())
        .map(|w| reference_forward(&weights, &meta, w))
        .collect();
    let spread = expected.iter().cloned().fold(f32::NEG_INFINITY, f32::max)
        - expected.iter().cloned().fold(f32::INFINITY, f32::min);
    assert!(
        spread > 1e-3,
        "test windows must give different outputs (spread {spread})"
    );
    // 1, 3 (batch-1 plans), 64 (one full batch), 70 (full batch + small remainder), 40 (padded).
    const { assert!(40 > PAD_CROSSOVER && 70 - 64 <= PAD_CROSSOVER) };
    for n in [1usize, 3, 64, 70, 40] {
        let got = policy.predict(&windows[..n * meta.window_len()]).unwrap();
        assert_eq!(got.len(), n);
        for (k, (g, e)) in got.iter().zip(&expected).enumerate() {
            assert!(
                (g - e).abs() < 1e-5,
                "H={hidden} n={n} window {k}: tract {g} vs reference {e}"
            );
        }
    }
    assert!(policy.predict(&[]).unwrap().is_empty());
}

#[test]
fn model_tract_agrees_with_reference_h8() {
    check_tract_agrees(8, 11);
}

#[test]
fn model_tract_agrees_with_reference_h100() {
    check_tract_agrees(100, 12);
}

#[test]
fn model_predict_rejects_partial_window() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_tmp(
        &dir,
        "p.onnx",
        &LstmWeights::random(4, 0.5, 3),
        &synthetic_meta(4, 3),
    );
    let policy = load_policy(&path, Backend::Tract).unwrap();
    let err = policy.predict(&vec![0.0; 209]).unwrap_err().to_string();
    assert!(
        err.contains(&path.display().to_string()) && err.contains("209") && err.contains("210"),
        "{err}"
    );
}

#[test]
fn model_id_is_stem_and_sha_prefix() {
    use sha2::Digest;
    let dir = tempfile::tempdir().unwrap();
    let path = write_tmp(
        &dir,
        "therapist_a.onnx",
        &LstmWeights::random(4, 0.5, 3),
        &synthetic_meta(4, 3),
    );
    let policy = load_policy(&path, Backend::Tract).unwrap();
    let sha = hex::encode(sha2::Sha256::digest(std::fs::read(&path).unwrap()));
    assert_eq!(policy.id(), format!("therapist_a@{}", &sha[..12]));
}

#[cfg(not(feature = "ort"))]
#[test]
fn model_ort_backend_without_feature_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_tmp(
        &dir,
        "o.onnx",
        &LstmWeights::random(4, 0.5, 3),
        &synthetic_meta(4, 3),
    );
    let err = load_policy(&path, Backend::Ort).err().unwrap().to_string();
    assert!(
        err.contains(&path.display().to_string()) && err.contains("--features ort"),
        "{err}"
    );
}

/// The native engine on every kernel this CPU has (the portable one always) against the f64 reference,
/// at batch sizes that cover one window, a partial pass, a full pass and a pass plus a remainder.
fn check_native_agrees(hidden: usize, seed: u64) {
    let weights = LstmWeights::random(hidden, 0.4, seed);
    let meta = synthetic_meta(hidden, seed);
    let windows = synthetic_windows(NATIVE_CHUNK + 9, meta.window, seed);
    let expected: Vec<f32> = windows
        .chunks_exact(meta.window_len())
        .map(|w| reference_forward(&weights, &meta, w))
        .collect();
    let kernels: Vec<_> = iart_core::kernels::Kernel::available().collect();
    assert!(kernels.contains(&iart_core::kernels::Kernel::Portable));
    for kernel in kernels {
        let native = NativePolicy::from_parts(
            Path::new("n.onnx"),
            "n@0".into(),
            &weights,
            meta.clone(),
            kernel,
        );
        assert_eq!(native.backend(), Backend::Native);
        for n in [1usize, 5, NATIVE_CHUNK, NATIVE_CHUNK + 9] {
            let got = native.predict(&windows[..n * meta.window_len()]).unwrap();
            assert_eq!(got.len(), n);
            for (k, (g, e)) in got.iter().zip(&expected).enumerate() {
                assert!(
                    (g - e).abs() < 2e-5,
                    "H={hidden} {kernel} n={n} window {k}: native {g} vs reference {e}"
                );
            }
        }
        assert!(native.predict(&[]).unwrap().is_empty());
        let err = native.predict(&[0.0; 209]).unwrap_err().to_string();
        assert!(err.contains("209") && err.contains("210"), "{err}");
    }
}

#[test]
fn native_engine_matches_the_reference_on_every_kernel_h8() {
    check_native_agrees(8, 21);
}

#[test]
fn native_engine_matches_the_reference_on_every_kernel_h100() {
    check_native_agrees(100, 22);
}

#[test]
fn loading_on_the_native_backend_checks_it_against_tract_and_keeps_it() {
    let dir = tempfile::tempdir().unwrap();
    let weights = LstmWeights::random(16, 0.4, 5);
    let meta = synthetic_meta(16, 5);
    let path = write_tmp(&dir, "n.onnx", &weights, &meta);
    let native = load_policy(&path, Backend::Native).unwrap();
    let tract = load_policy(&path, Backend::Tract).unwrap();
    assert_eq!(native.backend(), Backend::Native);
    assert_eq!(native.id(), tract.id());
    let a = agreement(&*native, &*tract, &synthetic_windows(CHECK_WINDOWS, 30, 9)).unwrap();
    assert!(a.max_abs_diff <= NATIVE_TOLERANCE, "{a:?}");
    assert_eq!(a.decision_flips, 0, "{a:?}");
}

#[test]
fn a_native_engine_that_disagrees_with_tract_is_refused_with_the_figures() {
    let dir = tempfile::tempdir().unwrap();
    let weights = LstmWeights::random(16, 0.4, 6);
    let meta = synthetic_meta(16, 6);
    let path = write_tmp(&dir, "d.onnx", &weights, &meta);
    let tract = TractPolicy::load(&path).unwrap();
    // The same file on the native engine agrees…
    let good = NativePolicy::load(&path).unwrap();
    assert!(good.checked(&tract).is_ok());
    // …an engine whose read-out is off by 0.5 in logit space does not.
    let mut off = weights.clone();
    off.b_out += 0.5;
    let bad = NativePolicy::from_parts(
        &path,
        "d@bad".into(),
        &off,
        meta.clone(),
        iart_core::kernels::Kernel::Portable,
    );
    let err = bad.checked(&tract).unwrap_err();
    let ModelError::Disagrees {
        max_abs_diff,
        windows,
        ..
    } = err
    else {
        panic!("expected Disagrees, got {err}");
    };
    assert!(max_abs_diff > 0.01, "{max_abs_diff}");
    assert_eq!(windows, CHECK_WINDOWS);
    let msg = bad.checked(&tract).unwrap_err().to_string();
    assert!(
        msg.contains("d.onnx") && msg.contains("disagrees with tract"),
        "{msg}"
    );
}

/// Random weights of `h` units whose recurrence is block-diagonal in `members` equal groups, as a
/// committee folded into one graph.
fn committee_weights(h: usize, members: usize, seed: u64) -> LstmWeights {
    let mut weights = LstmWeights::random(h, 0.4, seed);
    let size = h / members;
    for row in 0..4 * h {
        for k in 0..h {
            if (row % h) / size != k / size {
                weights.r[row * h + k] = 0.0;
            }
        }
    }
    weights
}

#[test]
fn a_block_diagonal_recurrence_runs_as_separate_members_and_still_matches_the_reference() {
    let (h, members) = (24usize, 3usize);
    let weights = committee_weights(h, members, 31);
    let size = h / members;
    let meta = synthetic_meta(h, 31);
    let windows = synthetic_windows(20, meta.window, 31);
    for kernel in iart_core::kernels::Kernel::available() {
        let native = NativePolicy::from_parts(
            Path::new("c.onnx"),
            "c@0".into(),
            &weights,
            meta.clone(),
            kernel,
        );
        assert_eq!(native.block_sizes(), vec![size; members]);
        let got = native.predict(&windows).unwrap();
        for (k, (g, w)) in got
            .iter()
            .zip(windows.chunks_exact(meta.window_len()))
            .enumerate()
        {
            let e = reference_forward(&weights, &meta, w);
            assert!(
                (g - e).abs() < 2e-5,
                "{kernel} window {k}: native {g} vs reference {e}"
            );
        }
    }
    // A dense model is one block.
    let dense = NativePolicy::from_parts(
        Path::new("d.onnx"),
        "d@0".into(),
        &LstmWeights::random(h, 0.4, 32),
        meta,
        iart_core::kernels::Kernel::Portable,
    );
    assert_eq!(dense.block_sizes(), vec![h]);
}

/// `committee_weights` reading only `e`, `v` and `is_track`, as `iart train` writes them.
fn magnitude_committee(h: usize, members: usize, seed: u64) -> LstmWeights {
    let mut weights = committee_weights(h, members, seed);
    for row in weights.w.chunks_exact_mut(7) {
        for f in [0, 1, 2, 4] {
            row[f] = 0.0;
        }
    }
    weights
}

#[test]
fn a_model_that_ignores_features_multiplies_only_those_it_reads_whatever_the_others_hold() {
    let (h, members) = (24usize, 3usize);
    let weights = magnitude_committee(h, members, 51);
    let meta = synthetic_meta(h, 51);
    let mut windows = synthetic_windows(20, meta.window, 51);
    // What the ignored features hold changes nothing: here, the error direction is huge.
    for s in windows.chunks_exact_mut(7).step_by(3) {
        s[0] = 1e6;
        s[2] = -3e5;
    }
    for kernel in iart_core::kernels::Kernel::available() {
        let native = NativePolicy::from_parts(
            Path::new("m.onnx"),
            "m@0".into(),
            &weights,
            meta.clone(),
            kernel,
        );
        assert_eq!(native.inputs(), &[3, 5, 6], "{kernel}");
        let got = native.predict(&windows).unwrap();
        for (k, (g, w)) in got
            .iter()
            .zip(windows.chunks_exact(meta.window_len()))
            .enumerate()
        {
            let e = reference_forward(&weights, &meta, w);
            assert!(
                (g - e).abs() < 2e-5,
                "{kernel} window {k}: native {g} vs reference {e}"
            );
        }
    }
    let dense = LstmWeights::random(8, 0.4, 52);
    let all = NativePolicy::from_parts(
        Path::new("d.onnx"),
        "d@0".into(),
        &dense,
        synthetic_meta(8, 52),
        iart_core::kernels::Kernel::Portable,
    );
    assert_eq!(all.inputs(), &[0, 1, 2, 3, 4, 5, 6]);
}

#[test]
fn the_shipped_committee_runs_as_its_five_members_and_agrees_with_tract() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default.onnx");
    let native = NativePolicy::load(&path).unwrap();
    assert_eq!(native.block_sizes(), vec![16; 5]);
    assert_eq!(native.inputs(), &[3, 5, 6], "e, v and is_track");
    let tract = TractPolicy::load(&path).unwrap();
    let a = native.checked(&tract).unwrap();
    assert_eq!(a.decision_flips, 0, "{a:?}");
}

#[test]
fn a_stream_gives_each_sliding_window_the_probability_predict_gives_it_bit_for_bit() {
    // A committee (block-diagonal recurrence) and a dense model, on every kernel the CPU has.
    let h = 24usize;
    for (weights, meta) in [
        (committee_weights(h, 3, 41), synthetic_meta(h, 41)),
        (LstmWeights::random(8, 0.4, 42), synthetic_meta(8, 42)),
        (magnitude_committee(h, 3, 44), synthetic_meta(h, 44)),
    ] {
        let t_len = meta.window;
        let n = 3 * t_len + 7;
        // One long session: consecutive samples of synthetic windows.
        let samples = synthetic_windows(n.div_ceil(t_len), t_len, 43);
        let samples = &samples[..n * 7];
        for kernel in iart_core::kernels::Kernel::available() {
            let native = NativePolicy::from_parts(
                Path::new("s.onnx"),
                "s@0".into(),
                &weights,
                meta.clone(),
                kernel,
            );
            let mut stream = native.window_stream();
            for t in 0..n {
                let sample: [f32; 7] = samples[t * 7..t * 7 + 7].try_into().unwrap();
                let got = stream.push(&sample);
                if t + 1 < t_len {
                    assert_eq!(
                        got, None,
                        "{kernel}: a decision before the window is full (t = {t})"
                    );
                    continue;
                }
                let window = &samples[(t + 1 - t_len) * 7..(t + 1) * 7];
                let want = native.predict(window).unwrap()[0];
                assert_eq!(got, Some(want), "{kernel} h={} t={t}", weights.hidden);
            }
            assert_eq!(stream.pushed(), n);
        }
    }
}
