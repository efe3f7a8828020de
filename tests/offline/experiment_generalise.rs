//! `iart experiment generalise` end to end at small scale (one seed, two therapist families, 60 s
//! recordings): every case is tested on a curve of another family, every baseline and the therapist's
//! own rule refitted (the reference ceiling) are scored beside the model, and the summary, report and
//! plot are written; an unknown family is refused by name.

use crate::eval_util;

use eval_util::*;
use serde_json::Value;

#[test]
fn a_small_generalisation_run_scores_the_model_and_every_baseline_on_another_curve_family() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("gen");
    let o = iart(&[
        "experiment",
        "generalise",
        "--seeds",
        "1",
        "--families",
        "history,on-stop",
        "--seconds",
        "60",
        "--epochs",
        "4",
        "--threads",
        "1",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let cases = v["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 2, "{v}");
    for c in cases {
        let family = |k: &str| {
            c[k].as_str()
                .unwrap()
                .split(':')
                .next()
                .unwrap()
                .to_string()
        };
        assert_ne!(family("train_curve"), family("test_curve"), "{c}");
        for p in [
            "model",
            "never",
            "threshold",
            "logistic",
            "window_logistic",
            "own_rule",
            "own_rule_windowed",
        ] {
            for k in ["accuracy", "tpr", "tnr", "balanced_accuracy"] {
                assert!(c[p].get(k).is_some(), "{p}.{k} in {c}");
            }
        }
        assert_eq!(c["never"]["tpr"].as_f64(), Some(0.0));
        assert!(c["assist_pct_test"].as_f64().unwrap() > 0.0, "{c}");
        assert!(!c["therapist_params"].as_array().unwrap().is_empty());
        // The own rule is refitted over the same parameters the therapist was drawn with.
        let names = |k: &str| -> Vec<String> {
            c[k].as_array()
                .unwrap()
                .iter()
                .map(|p| p[0].as_str().unwrap().to_string())
                .collect()
        };
        assert_eq!(names("own_rule_params"), names("therapist_params"), "{c}");
    }
    let fams: Vec<&str> = v["families"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["family"].as_str().unwrap())
        .collect();
    assert_eq!(fams, ["history", "on-stop"]);
    for f in ["summary.json", "report.md", "accuracy.png"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert!(out.join("seed1-history").join("model.onnx").is_file());
}

#[test]
fn an_unknown_therapist_family_is_refused_by_name() {
    let o = iart(&["experiment", "generalise", "--families", "history,gentle"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("`gentle`") && e.contains("patient-first"), "{e}");
}
