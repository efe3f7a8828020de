//! `iart eval --baselines`: the threshold rule and the logistic regression are fitted on the `--train`
//! recordings (or, without them, on the evaluation data, said so) and scored on the evaluation windows;
//! `--json` carries the same keys per baseline.

use crate::eval_util;

use eval_util::*;
use serde_json::Value;

const KEYS: [&str; 6] = [
    "accuracy",
    "tpr",
    "tnr",
    "assist_pct_label",
    "assist_pct_model",
    "n",
];

fn run_json(args: &[&str]) -> Value {
    let o = iart(args);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn baselines_are_fitted_on_the_training_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.onnx");
    last_sample_threshold_model(&model, 7.0);
    // Training labels: e > 10 exactly, so the best θ lies in the gap 9..12 (midpoint 10.5).
    let train = recording(dir.path(), "train.csv", 300, |_, e| e > 10.0);
    // Evaluation labels: e > 7, with every 11th row flipped.
    let test_label = |k: u32, e: f32| (e > 7.0) != k.is_multiple_of(11);
    let test = recording(dir.path(), "test.csv", 200, test_label);
    let v = run_json(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        test.to_str().unwrap(),
        "--baselines",
        "--train",
        train.to_str().unwrap(),
        "--json",
    ]);
    for k in KEYS {
        assert!(v.get(k).is_some(), "model {k}");
        for b in ["threshold", "logistic", "window_logistic", "never"] {
            assert!(v["baselines"][b].get(k).is_some(), "{b} {k} missing in {v}");
        }
    }
    let never = &v["baselines"]["never"]["confusion"];
    assert_eq!(
        (never["tp"].as_u64(), never["fp"].as_u64()),
        (Some(0), Some(0))
    );
    assert_eq!(v["baselines"]["window_logistic"]["params"]["lags"], 30u64);
    let th = &v["baselines"]["threshold"];
    assert_eq!(th["fitted_on"], "train");
    assert_eq!(th["params"]["theta_mm"].as_f64(), Some(10.5));
    // Expected figures of "e > 10.5" on the evaluation windows, counted here.
    let (tp, fp, tn, fneg) = expected_confusion(200, 10.5, test_label);
    assert_eq!(th["confusion"]["tp"].as_u64(), Some(tp));
    assert_eq!(th["confusion"]["fp"].as_u64(), Some(fp));
    assert_eq!(th["confusion"]["tn"].as_u64(), Some(tn));
    assert_eq!(th["confusion"]["fn"].as_u64(), Some(fneg));
    let acc = 100.0 * (tp + tn) as f64 / (tp + fp + tn + fneg) as f64;
    assert!((th["accuracy"].as_f64().unwrap() - acc).abs() < 1e-9);
    // The logistic regression separates the training data the same way (no e between 9 and 12).
    let lg = &v["baselines"]["logistic"];
    assert_eq!(lg["fitted_on"], "train");
    assert_eq!(lg["confusion"], th["confusion"], "{lg}");
    // The model (θ = 7) differs from both.
    let (mtp, mfp, mtn, mfn) = expected_confusion(200, 7.0, test_label);
    assert_eq!(v["confusion"]["tp"].as_u64(), Some(mtp));
    assert_eq!(
        (
            v["confusion"]["fp"].as_u64(),
            v["confusion"]["tn"].as_u64(),
            v["confusion"]["fn"].as_u64()
        ),
        (Some(mfp), Some(mtn), Some(mfn))
    );
    assert!(v["accuracy"].as_f64().unwrap() > acc);
}

#[test]
fn without_training_data_the_baselines_fit_the_evaluation_data_and_say_so() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.onnx");
    last_sample_threshold_model(&model, 7.0);
    let test = recording(dir.path(), "test.csv", 150, |_, e| e > 3.0);
    let m = model.to_str().unwrap();
    let t = test.to_str().unwrap();
    let v = run_json(&["eval", "--model", m, t, "--baselines", "--json"]);
    let th = &v["baselines"]["threshold"];
    assert_eq!(th["fitted_on"], "eval");
    assert_eq!(
        th["params"]["theta_mm"].as_f64(),
        Some(3.5),
        "between 2 and 5"
    );
    assert_eq!(th["accuracy"].as_f64(), Some(100.0));
    assert_eq!(v["baselines"]["logistic"]["accuracy"].as_f64(), Some(100.0));
    let o = iart(&["eval", "--model", m, t, "--baselines"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(
        text.contains("threshold e > 3.50 mm") && text.contains("logistic"),
        "{text}"
    );
    assert!(text.contains("fitted on the evaluation data"), "{text}");
    // --train needs --baselines.
    assert!(!iart(&["eval", "--model", m, t, "--train", t])
        .status
        .success());
}
