//! `iart experiment imitation` end to end at tiny scale (subjects 8 and 9, 10 s, 3 epochs, 4 units): every
//! subject is tested on a curve it did not demonstrate on, and the report, summary and per-subject files
//! are written.

use crate::eval_util;

use eval_util::*;
use serde_json::Value;

#[test]
fn tiny_imitation_experiment_writes_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("imit");
    // Subjects 8 and 9 are the most impaired presets, so 10 s demonstrations contain assistance.
    let o = iart(&[
        "experiment",
        "imitation",
        "--subjects",
        "8,9",
        "--epochs",
        "3",
        "--seconds",
        "10",
        "--hidden",
        "4",
        "--threads",
        "1",
        "--seed",
        "3",
        "--json",
        "--assist-returning",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let subjects = v["subjects"].as_array().unwrap();
    let skipped = v["skipped"].as_array().unwrap();
    assert_eq!(subjects.len() + skipped.len(), 2, "{v}");
    assert!(!subjects.is_empty(), "{v}");
    // The default preset's window: two seconds, so 300 rows give 300 - 59 windows.
    assert_eq!(v["settings"]["window"].as_u64(), Some(60), "{v}");
    for s in subjects {
        assert_ne!(
            s["train_curve"], s["test_curve"],
            "tested on an unseen curve"
        );
        assert_eq!(s["test_windows"].as_u64(), Some(300 - 59));
        for key in [
            "accuracy",
            "tpr",
            "tnr",
            "assist_pct_label",
            "assist_pct_model",
            "n",
        ] {
            assert!(
                s["lstm"].get(key).is_some()
                    && s["threshold"].get(key).is_some()
                    && s["logistic"].get(key).is_some()
            );
        }
        let acc = s["lstm"]["accuracy"].as_f64().unwrap();
        assert!((0.0..=100.0).contains(&acc));
        let dir = out.join(format!("s{}", s["subject"]));
        for f in [
            "demo.csv",
            "demo.json",
            "test.csv",
            "model.onnx",
            "timeline.png",
            "loss.png",
        ] {
            assert!(dir.join(f).is_file(), "{} missing", dir.join(f).display());
        }
        let meta = iart_model::read_meta(&dir.join("model.onnx")).unwrap();
        // The default preset's committee: one 4-unit member per fold of the demonstration's trials.
        let members = meta.provenance["members"].as_u64().unwrap() as usize;
        assert!((1..=5).contains(&members), "{members}");
        assert_eq!((meta.window, meta.hidden), (60, 4 * members));
    }
    let mean = v["lstm"]["accuracy"]["mean"].as_f64().unwrap();
    let accs: Vec<f64> = subjects
        .iter()
        .map(|s| s["lstm"]["accuracy"].as_f64().unwrap())
        .collect();
    assert!((mean - accs.iter().sum::<f64>() / accs.len() as f64).abs() < 1e-9);
    assert_eq!(v["paper"]["accuracy_mean"].as_f64(), Some(91.41));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("91.41") && md.contains("timeline.png") && md.contains("threshold"),
        "{md}"
    );
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["lstm"], v["lstm"]);
}
