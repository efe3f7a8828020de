//! `iart eval` figures on crafted recordings and a closed-form model, against a confusion matrix the
//! test computes itself from the recording (not through `iart::eval`).

use crate::eval_util;

use eval_util::*;
use serde_json::Value;

/// Labels that agree with "e > 7" only part of the time, so all four cells are non-empty.
fn label(k: u32, e: f32) -> bool {
    k.is_multiple_of(3) || e > 10.0
}

fn json_of(args: &[&str]) -> Value {
    let o = iart(args);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).expect("one JSON object on stdout")
}

#[test]
fn confusion_matrix_and_rates_match_an_independent_count() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.onnx");
    last_sample_threshold_model(&model, 7.0);
    let rec = recording(dir.path(), "r.csv", 200, label);
    let v = json_of(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        rec.to_str().unwrap(),
        "--json",
    ]);

    let (tp, fp, tn, fneg) = expected_confusion(200, 7.0, label);
    assert!(
        tp > 0 && fp > 0 && tn > 0 && fneg > 0,
        "crafted case covers every cell"
    );
    let c = &v["confusion"];
    assert_eq!(
        (
            c["tp"].as_u64(),
            c["fp"].as_u64(),
            c["tn"].as_u64(),
            c["fn"].as_u64()
        ),
        (Some(tp), Some(fp), Some(tn), Some(fneg))
    );
    let n = (tp + fp + tn + fneg) as f64;
    assert_eq!(
        v["n"].as_u64(),
        Some(171),
        "200 rows give 171 windows of 30"
    );
    let close = |key: &str, want: f64| {
        let got = v[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} missing in {v}"));
        assert!((got - want).abs() < 1e-9, "{key}: {got} vs {want}");
    };
    close("accuracy", 100.0 * (tp + tn) as f64 / n);
    close("tpr", 100.0 * tp as f64 / (tp + fneg) as f64);
    close("tnr", 100.0 * tn as f64 / (tn + fp) as f64);
    close("assist_pct_label", 100.0 * (tp + fneg) as f64 / n);
    close("assist_pct_model", 100.0 * (tp + fp) as f64 / n);
    assert!(v.get("baselines").is_none(), "no baselines unless asked");
}

#[test]
fn windows_never_span_two_recordings_and_the_table_shows_the_figures() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.onnx");
    last_sample_threshold_model(&model, 7.0);
    let a = recording(dir.path(), "a.csv", 100, label);
    let b = recording(dir.path(), "b.csv", 60, |_, e| e > 7.0);
    let v = json_of(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(v["n"].as_u64(), Some(71 + 31));
    let (tp_a, fp_a, tn_a, fn_a) = expected_confusion(100, 7.0, label);
    let (tp_b, fp_b, tn_b, fn_b) = expected_confusion(60, 7.0, |_, e| e > 7.0);
    assert_eq!((fp_b, fn_b), (0, 0), "b's labels are the model's rule");
    assert_eq!(v["confusion"]["tp"].as_u64(), Some(tp_a + tp_b));
    assert_eq!(v["confusion"]["fp"].as_u64(), Some(fp_a));
    assert_eq!(v["confusion"]["tn"].as_u64(), Some(tn_a + tn_b));
    assert_eq!(v["confusion"]["fn"].as_u64(), Some(fn_a));

    let o = iart(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        a.to_str().unwrap(),
        b.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    let acc = v["accuracy"].as_f64().unwrap();
    assert!(text.contains(&format!("{acc:.2}")), "{text}");
    assert!(
        text.contains("confusion matrix") && text.contains(&format!("{}", tp_a + tp_b)),
        "{text}"
    );
}

#[test]
fn plot_writes_a_png() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.onnx");
    last_sample_threshold_model(&model, 7.0);
    let rec = recording(dir.path(), "r.csv", 120, label);
    let png = dir.path().join("timeline.png");
    let o = iart(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        rec.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 2000);
}
