//! `iart report` on real closed-loop assist sessions (a real tiny model deciding, the simulated
//! therapist's shadow key recorded): figures checked against an independent count, the paired t-test
//! against its formula, plots written; bad input refused with nothing written.

use crate::dagger_util;

use dagger_util::*;
use iart::report::cli::{run_report, ReportArgs};

fn args(data: &std::path::Path, out: &std::path::Path) -> ReportArgs {
    ReportArgs {
        patient: Some("p1".into()),
        data: data.to_path_buf(),
        recordings: vec![],
        out: Some(out.to_path_buf()),
        json: false,
        no_plots: false,
    }
}

#[test]
fn report_scores_assist_sessions_against_the_shadow_key() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let demo = write_demo(&data, "p1", "demo", 15.0, 1);
    let model = register_model(&dir.path().join("models"), "p1", &demo, 25);
    let mut expect = Vec::new();
    for s in 0..3u64 {
        let rows = closed_loop_rows(&model, 6.0, 10 + s, false);
        // Independent count: latched key vs `assist`, warm-up rows (the first 29) left out.
        let (mut key, mut agree, mut n, mut th, mut mo) = (false, 0, 0, 0, 0);
        for r in &rows {
            if r.label != 0 {
                key = r.label == 2;
            }
            if r.source == 0 {
                continue;
            }
            n += 1;
            agree += usize::from(key == (r.assist == 1));
            th += usize::from(key);
            mo += usize::from(r.assist == 1);
        }
        assert_eq!(n, rows.len() - 29);
        expect.push((
            100.0 * agree as f64 / n as f64,
            100.0 * th as f64 / n as f64,
            100.0 * mo as f64 / n as f64,
        ));
        write_rec(&data, "p1", &format!("assist-{s}"), "assist", &rows);
    }
    let out = dir.path().join("report");
    run_report(args(&data, &out)).unwrap();
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let sessions = r["sessions"].as_array().unwrap();
    assert_eq!(
        sessions.len(),
        3,
        "the demonstration is not an assist session"
    );
    for (s, (acc, th, mo)) in sessions.iter().zip(&expect) {
        assert!((s["accuracy"].as_f64().unwrap() - acc).abs() < 1e-9);
        assert!((s["therapist_assist_pct"].as_f64().unwrap() - th).abs() < 1e-9);
        assert!((s["model_assist_pct"].as_f64().unwrap() - mo).abs() < 1e-9);
    }
    let d: Vec<f64> = expect.iter().map(|e| e.1 - e.2).collect();
    let m = d.iter().sum::<f64>() / 3.0;
    let sd = (d.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 2.0).sqrt();
    let t = r["paired_t"]["t"].as_f64().unwrap();
    assert!((t - m / (sd / 3f64.sqrt())).abs() < 1e-9, "{t}");
    assert_eq!(r["paired_t"]["df"], serde_json::json!(2.0));
    assert_eq!(r["paper"]["p"], serde_json::json!(0.39));
    for s in 0..3 {
        let png = std::fs::read(out.join(format!("assist-{s}.timeline.png"))).unwrap();
        assert!(png.starts_with(b"\x89PNG"));
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("paper (RA-L 2020)") && md.contains("assist-0.timeline.png"),
        "{md}"
    );
}

#[test]
fn report_refuses_bad_input_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let out = dir.path().join("report");
    // No assist sessions (only a demonstration).
    let demo = write_demo(&data, "p1", "demo", 3.0, 1);
    let e = run_report(args(&data, &out)).unwrap_err().to_string();
    assert!(
        e.contains("no assist-mode recordings") && e.contains("p1"),
        "{e}"
    );
    // A demonstration given explicitly.
    let a = ReportArgs {
        patient: None,
        recordings: vec![data.join("p1/demo.csv")],
        ..args(&data, &out)
    };
    let e = run_report(a).unwrap_err().to_string();
    assert!(
        e.contains("demo.csv") && e.contains("\"demonstrate\""),
        "{e}"
    );
    // An assist session without shadow labels.
    let mut rows = demo.clone();
    for r in &mut rows {
        r.label = 0;
        r.source = 1;
    }
    write_rec(&data, "p1", "nolabel", "assist", &rows);
    let e = run_report(args(&data, &out)).unwrap_err().to_string();
    assert!(
        e.contains("nolabel.csv") && e.contains("no shadow labels"),
        "{e}"
    );
    // A corrupt CSV.
    std::fs::write(data.join("p1/nolabel.csv"), "seq,t,ex\n").unwrap();
    let e = run_report(args(&data, &out)).unwrap_err().to_string();
    assert!(e.contains("nolabel.csv") && e.contains("header"), "{e}");
    assert!(!out.exists(), "nothing written");
}
