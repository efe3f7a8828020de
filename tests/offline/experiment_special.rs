//! `iart experiment special` end to end through the real binary on a short run (small net, few epochs):
//! the JSON keys, the files it writes (recordings, model, box plots, report), figures that must hold
//! whatever the simulator's tuning — percentages in [0, 100], the on-stop therapist switching on at a
//! lower speed than the history therapist — and the speeds recomputed from the recordings it wrote.
//! Bad flags are refused naming the flag, with nothing written.

use std::path::Path;
use std::process::Command;

use iart_data::recording::{read_file, Row};

fn iart(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_iart"))
        .args(args)
        .output()
        .expect("run iart")
}

/// The rows at which assistance switches off→on while tracking, from a recording's `assist` column.
fn switches_on(rows: &[Row]) -> Vec<usize> {
    (1..rows.len())
        .filter(|&k| rows[k].assist == 1 && rows[k - 1].assist == 0 && rows[k].features[6] >= 0.5)
        .collect()
}

/// `v` at the off→on switches while tracking.
fn v_at_switch_on(rows: &[Row]) -> Vec<f64> {
    switches_on(rows)
        .into_iter()
        .map(|k| rows[k].features[5] as f64)
        .collect()
}

/// The mean `v` over the 30 rows (one second) up to each off→on switch while tracking.
fn v_mean_1s_at_switch_on(rows: &[Row]) -> Vec<f64> {
    switches_on(rows)
        .into_iter()
        .map(|k| {
            let w = &rows[(k + 1).saturating_sub(30)..=k];
            w.iter().map(|r| r.features[5] as f64).sum::<f64>() / w.len() as f64
        })
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn is_png(p: &Path) -> bool {
    std::fs::read(p)
        .map(|b| b.starts_with(b"\x89PNG\r\n\x1a\n") && b.len() > 2000)
        .unwrap_or(false)
}

/// `v` is null (no denominator) or a number in `[0, max]`.
fn null_or_within(v: &serde_json::Value, max: f64, what: &str) {
    if !v.is_null() {
        let x = v.as_f64().unwrap_or(f64::NAN);
        assert!((0.0..=max).contains(&x), "{what} = {v}");
    }
}

#[test]
fn special_experiment_trains_the_default_preset_and_reports_speed_at_switch_on_for_three_policies()
{
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("special");
    let o = iart(&[
        "experiment",
        "special",
        "--seed",
        "3",
        "--json",
        "--out",
        out.to_str().unwrap(),
        "--demo-seconds",
        "90",
        "--test-seconds",
        "240",
        "--epochs",
        "4",
        "--hidden",
        "16",
        "--threads",
        "2",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");

    for k in ["therapist_model", "therapist_history", "model_history"] {
        for w in ["welch_p", "welch_p_1s"] {
            assert!(v[w].get(k).is_some(), "{w}.{k} missing: {v}");
            null_or_within(&v[w][k], 1.0, k);
        }
    }
    let policies = v["policies"].as_array().unwrap();
    let names: Vec<&str> = policies
        .iter()
        .map(|p| p["policy"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["therapist", "model", "history"]);
    for p in policies {
        null_or_within(&p["tracking_assist_pct"], 100.0, "tracking_assist_pct");
    }
    let a = &v["agreement"];
    for k in ["accuracy", "tpr", "tnr"] {
        null_or_within(&a[k], 100.0, k);
    }
    assert!(!a["accuracy"].is_null());
    assert!(v["paper"].as_str().unwrap().contains("low"));

    // The speeds at the switches, recomputed from the recordings the experiment wrote.
    let th = read_file(&out.join("test-therapist.csv")).unwrap().rows;
    let gen = read_file(&out.join("test-history.csv")).unwrap().rows;
    let model = read_file(&out.join("test-model.csv")).unwrap().rows;
    assert_eq!(th.len(), 240 * 30);
    assert_eq!(gen.len(), th.len());
    assert_eq!(model.len(), th.len());
    let (v_th, v_gen) = (v_at_switch_on(&th), v_at_switch_on(&gen));
    assert!(
        !v_th.is_empty() && !v_gen.is_empty(),
        "both therapists switch on in 4 minutes"
    );
    assert_eq!(policies[0]["switches_on"].as_u64(), Some(v_th.len() as u64));
    assert_eq!(
        policies[2]["switches_on"].as_u64(),
        Some(v_gen.len() as u64)
    );
    assert_eq!(
        policies[1]["switches_on"].as_u64(),
        Some(v_at_switch_on(&model).len() as u64)
    );
    let close = |a: f64, b: &serde_json::Value| (a - b.as_f64().unwrap()).abs() < 1e-6;
    assert!(close(mean(&v_th), &v["v_at_switch_on_mean"]["therapist"]));
    assert!(close(mean(&v_gen), &v["v_at_switch_on_mean"]["history"]));
    // The mean over "the second before" is one second of rows, not the model's (two-second) window.
    assert!(close(
        mean(&v_mean_1s_at_switch_on(&th)),
        &policies[0]["v_mean_1s_at_switch_on"]["mean"]
    ));
    assert!(close(
        mean(&v_mean_1s_at_switch_on(&gen)),
        &policies[2]["v_mean_1s_at_switch_on"]["mean"]
    ));
    assert!(
        mean(&v_th) < mean(&v_gen),
        "the on-stop therapist switches on at a lower speed ({:.1} mm/s) than the history therapist ({:.1})",
        mean(&v_th),
        mean(&v_gen)
    );
    assert_eq!(v["targets"]["therapist_below_history"], true);

    // The model is what `iart train` trains by default: the generalise preset, its two-second window
    // and its committee, with the epochs and units the flags asked for.
    let meta = iart_model::read_meta(&out.join("model.onnx")).unwrap();
    let preset = iart_train::TrainConfig::generalising();
    let s = &v["settings"];
    assert_eq!(s["preset"], "generalise");
    assert_eq!(s["window"].as_u64(), Some(preset.window as u64));
    assert_eq!(s["members"].as_u64(), Some(preset.members as u64));
    assert_eq!(
        (s["epochs"].as_u64(), s["hidden"].as_u64()),
        (Some(4), Some(16))
    );
    assert_eq!(meta.window, preset.window);
    // As many members as the demonstration has folds of trials (at most the preset's), 16 units each.
    let members = meta.provenance["members"].as_u64().unwrap() as usize;
    assert!((2..=preset.members).contains(&members), "{members} members");
    assert_eq!(v["train"]["members"].as_u64(), Some(members as u64));
    assert_eq!(
        meta.hidden,
        16 * members,
        "a folded committee of 16-unit members"
    );

    // The model decided every row after its warm-up, and the agreement counts exactly those rows.
    let warm_up = meta.window - 1;
    assert!(model[..warm_up].iter().all(|r| r.source == 0));
    assert!(model[warm_up..].iter().all(|r| r.source == 1));
    assert_eq!(a["n"].as_u64(), Some((model.len() - warm_up) as u64));

    for f in ["v_switch_on.png", "v1s_switch_on.png", "loss.png"] {
        assert!(is_png(&out.join(f)), "{f}");
    }
    assert!(out.join("model.onnx").is_file());
    assert!(out.join("demo-on-stop.json").is_file());
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("paper") && md.contains("![v_switch_on.png](v_switch_on.png)"));
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(again["policies"], v["policies"]);
}

#[test]
fn special_refuses_bad_flags_naming_them_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let o = out.to_str().unwrap();
    for (args, needle) in [
        (vec!["--subject", "12"], "--subject 12"),
        (vec!["--demo-seconds", "0"], "--demo-seconds"),
        (vec!["--test-seconds", "NaN"], "--test-seconds"),
        (vec!["--curve", "no-such-curve"], "no-such-curve"),
    ] {
        let mut a = vec!["experiment", "special", "--out", o];
        a.extend(args);
        let r = iart(&a);
        assert!(!r.status.success(), "{a:?} accepted");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(needle), "{a:?}: {err}");
        assert!(!out.exists(), "{a:?} wrote {}", out.display());
    }
}
