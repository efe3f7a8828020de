//! `iart experiment realtime` end to end through the real binary: two simulated subjects for a few
//! seconds, each through the real assist server, a bridge on the simulated Touch and the harness, on a
//! model written from seeded (untrained) weights. The per-subject figures are recomputed here from the
//! server's own recordings; the two sessions must have run at the same time. Bad flags are refused
//! naming the flag (or the model file), with nothing written.

use std::path::{Path, PathBuf};
use std::process::Command;

use iart_data::recording::read_file;
use iart_model::write_random_model;

const SECONDS: f64 = 4.0;

fn iart(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_iart"))
        .args(args)
        .output()
        .expect("run iart")
}

fn seeded_model(dir: &Path) -> PathBuf {
    let path = dir.join("models").join("seeded.onnx");
    write_random_model(&path, 16, 30, 11).unwrap();
    path
}

fn is_png(p: &Path) -> bool {
    std::fs::read(p)
        .map(|b| b.starts_with(b"\x89PNG\r\n\x1a\n") && b.len() > 2000)
        .unwrap_or(false)
}

/// Percentage as the report computes it (None for an empty denominator).
fn pct(a: usize, b: usize) -> Option<f64> {
    (b > 0).then(|| 100.0 * a as f64 / b as f64)
}

fn same(json: &serde_json::Value, ours: Option<f64>, what: &str) {
    match ours {
        Some(x) => assert!(
            (json.as_f64().unwrap() - x).abs() < 1e-9,
            "{what}: {json} vs {x}"
        ),
        None => assert!(json.is_null(), "{what}: {json} should be null"),
    }
}

#[test]
fn realtime_experiment_scores_concurrent_closed_loop_sessions() {
    let dir = tempfile::tempdir().unwrap();
    let model = seeded_model(dir.path());
    let out = dir.path().join("rt");
    let o = iart(&[
        "experiment",
        "realtime",
        "--json",
        "--seed",
        "2",
        "--subjects",
        "2,5",
        "--seconds",
        &SECONDS.to_string(),
        "--model",
        model.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    let sessions = v["sessions"].as_array().unwrap();
    let subjects = v["subjects"].as_array().unwrap();
    assert_eq!(sessions.len(), 2);
    assert_eq!(subjects.len(), 2);
    assert_eq!(subjects[0]["subject"], 2);
    assert_eq!(subjects[1]["subject"], 5);
    assert!(v.get("paired_t").is_some(), "paired t-test missing: {v}");
    assert_eq!(v["paper"]["t"].as_f64(), Some(0.92));
    assert_eq!(v["paper"]["p"].as_f64(), Some(0.39));

    let mut started = Vec::new();
    for (s, x) in sessions.iter().zip(subjects) {
        let csv = PathBuf::from(s["file"].as_str().unwrap());
        assert!(csv.starts_with(out.join("data")), "{}", csv.display());
        let rows = read_file(&csv).unwrap().rows;
        assert_eq!(rows.len() as u64, x["decisions"].as_u64().unwrap());
        assert!(
            rows.len() as f64 >= 0.6 * SECONDS * 30.0,
            "{} rows in {SECONDS} s at 30 Hz",
            rows.len()
        );
        // Every row carries the therapist's shadow key; the model decided after the warm-up.
        assert!(rows.iter().all(|r| r.label == 1 || r.label == 2));
        let scored: Vec<_> = rows.iter().filter(|r| r.source != 0).collect();
        assert_eq!(scored.len(), rows.len() - 29);
        let (mut tp, mut fp, mut tn, mut fn_) = (0, 0, 0, 0);
        for r in &scored {
            match (r.label == 2, r.assist == 1) {
                (true, true) => tp += 1,
                (false, true) => fp += 1,
                (false, false) => tn += 1,
                (true, false) => fn_ += 1,
            }
        }
        let n = scored.len();
        assert_eq!(s["n"].as_u64(), Some(n as u64));
        same(&s["accuracy"], pct(tp + tn, n), "accuracy");
        same(&s["tpr"], pct(tp, tp + fn_), "tpr");
        same(&s["tnr"], pct(tn, tn + fp), "tnr");
        same(
            &s["therapist_assist_pct"],
            pct(tp + fn_, n),
            "therapist_assist_pct",
        );
        same(&s["model_assist_pct"], pct(tp + fp, n), "model_assist_pct");
        for k in [
            "accuracy",
            "tpr",
            "tnr",
            "therapist_assist_pct",
            "model_assist_pct",
        ] {
            if let Some(p) = s[k].as_f64() {
                assert!((0.0..=100.0).contains(&p), "{k} = {p}");
            }
        }
        let side: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(csv.with_extension("json")).unwrap())
                .unwrap();
        assert_eq!(side["mode"], "assist");
        assert_eq!(
            side["patient"],
            format!("sim-s{}", x["subject"].as_u64().unwrap())
        );
        started.push(side["started_unix"].as_f64().unwrap());
        assert!(x["servo"]["ticks"].as_u64().unwrap() > 1000);
    }
    // Run at the same time, not one after the other.
    assert!(
        (started[0] - started[1]).abs() < SECONDS / 2.0,
        "sessions started {started:?}"
    );

    for f in [
        "timeline-s2.png",
        "timeline-s5.png",
        "path-s2.png",
        "path-s5.png",
    ] {
        assert!(is_png(&out.join(f)), "{f}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("0.92") && md.contains("0.39"),
        "paper's test beside ours"
    );
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(again["sessions"], v["sessions"]);
}

#[test]
fn realtime_refuses_bad_flags_naming_them_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let model = seeded_model(dir.path());
    let m = model.to_str().unwrap();
    let out = dir.path().join("o");
    let o = out.to_str().unwrap();
    let missing = dir.path().join("nope.onnx");
    for (args, needle) in [
        (vec!["--model", missing.to_str().unwrap()], "nope.onnx"),
        (vec!["--model", m, "--seconds", "0"], "--seconds"),
        (vec!["--model", m, "--subjects", "1,1"], "--subjects"),
        (vec!["--model", m, "--subjects", "12"], "--subjects"),
        (vec!["--model", m, "--therapist", "nobody"], "--therapist"),
    ] {
        let mut a = vec!["experiment", "realtime", "--out", o];
        a.extend(args);
        let r = iart(&a);
        assert!(!r.status.success(), "{a:?} accepted");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(needle), "{a:?}: {err}");
        assert!(!out.exists(), "{a:?} wrote {}", out.display());
    }
}
