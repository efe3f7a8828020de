//! Unit tests of the model format: round trips, writer refusals, and the reference forward pass against
//! hand-computed values.

use super::*;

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

#[test]
fn model_roundtrip_weights_and_meta() {
    let dir = tempfile::tempdir().unwrap();
    let weights = LstmWeights::random(8, 0.5, 1);
    let mut meta = synthetic_meta(8, 1);
    meta.threshold = 0.37;
    meta.rate_hz = 29.97;
    meta.provenance.insert("epochs".into(), 400.into());
    let path = write_tmp(&dir, "m.onnx", &weights, &meta);
    assert_eq!(read_meta(&path).unwrap(), meta);
    let (w2, m2) = read_weights(&path).unwrap();
    assert_eq!(w2, weights);
    assert_eq!(m2, meta);
    assert_eq!(
        std::fs::read(&path).unwrap(),
        onnx_bytes(&weights, &meta).unwrap()
    );
}

#[test]
fn model_writer_refuses_inconsistent_input() {
    let meta = synthetic_meta(8, 1);
    let mut short = LstmWeights::random(8, 0.5, 1);
    short.r.pop();
    let err = onnx_bytes(&short, &meta).unwrap_err().to_string();
    assert!(err.contains("weights.r has 255 values"), "{err}");

    let err = onnx_bytes(&LstmWeights::random(4, 0.5, 1), &meta)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("weights.hidden is 4 but meta.hidden is 8"),
        "{err}"
    );

    let mut nan = LstmWeights::random(8, 0.5, 1);
    nan.w[3] = f32::NAN;
    let err = onnx_bytes(&nan, &meta).unwrap_err().to_string();
    assert!(
        err.contains("weights.w contains a non-finite value"),
        "{err}"
    );

    let mut bad_std = meta.clone();
    bad_std.std[2] = 0.0;
    let err = onnx_bytes(&LstmWeights::random(8, 0.5, 1), &bad_std)
        .unwrap_err()
        .to_string();
    assert!(err.contains("iart.std") && err.contains("`ez`"), "{err}");

    let mut bad_features = meta.clone();
    bad_features.features.swap(0, 1);
    let err = onnx_bytes(&LstmWeights::random(8, 0.5, 1), &bad_features)
        .unwrap_err()
        .to_string();
    assert!(err.contains("ey,ex,ez"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no_such_dir").join("m.onnx");
    let err = write_onnx(&path, &LstmWeights::random(8, 0.5, 1), &meta)
        .unwrap_err()
        .to_string();
    assert!(err.contains(&path.display().to_string()), "{err}");
}

/// One sample, H = 1: every gate computed by hand.
#[test]
fn model_reference_matches_hand_computation() {
    let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
    let mut meta = ModelMeta::paper_defaults(1, 10.0);
    meta.window = 1;
    meta.mean = [0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0];
    meta.std = [1.0, 1.0, 1.0, 1.0, 4.0, 1.0, 1.0];
    let mut w = LstmWeights::zeros(1, 7);
    // Gates i, o, f, c read only rc (index 4), with distinct weights and biases.
    for (g, wg) in [0.5f32, -0.25, 0.75, 1.5].into_iter().enumerate() {
        w.w[g * 7 + 4] = wg;
        w.b[g] = 0.1 * g as f32;
        w.b[4 + g] = -0.05;
    }
    w.w_out[0] = 2.0;
    w.b_out = -0.5;
    // rc = +inf is clamped to 10 → normalised (10 - 2) / 4 = 2.
    let window = [0.0, 0.0, 0.0, 0.0, f32::INFINITY, 0.0, 0.0];
    let x = 2.0f64;
    let pre = |g: usize, wg: f64| wg * x + 0.1 * g as f64 - 0.05;
    let (i, o, c_tilde) = (sig(pre(0, 0.5)), sig(pre(1, -0.25)), pre(3, 1.5).tanh());
    let c = i * c_tilde; // previous cell is 0, so the forget gate drops out
    let h = o * c.tanh();
    let expected = sig(2.0 * h - 0.5) as f32;
    let got = reference_forward(&w, &meta, &window);
    assert!((got - expected).abs() < 1e-7, "{got} vs {expected}");
    // A second, different sample must change the answer (the recurrence is live).
    let mut meta2 = meta.clone();
    meta2.window = 2;
    let two = [window, [0.0, 0.0, 0.0, 0.0, 6.0, 0.0, 0.0]].concat();
    assert!((reference_forward(&w, &meta2, &two) - got).abs() > 1e-4);
}

#[test]
fn model_reference_zero_weights_is_sigmoid_of_bias() {
    let meta = synthetic_meta(3, 0);
    let mut w = LstmWeights::zeros(3, 7);
    w.b_out = 0.8;
    let p = reference_forward(&w, &meta, &synthetic_windows(1, 30, 0));
    assert!((p - 1.0 / (1.0 + (-0.8f32).exp())).abs() < 1e-7);
}

#[test]
fn model_backend_parses_from_str() {
    assert_eq!("native".parse::<Backend>().unwrap(), Backend::Native);
    assert_eq!("tract".parse::<Backend>().unwrap(), Backend::Tract);
    assert_eq!("ort".parse::<Backend>().unwrap(), Backend::Ort);
    assert!("onnx".parse::<Backend>().unwrap_err().contains("onnx"));
}
