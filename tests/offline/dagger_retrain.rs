//! `iart retrain` through its library entry point and its binary: β-weighted override windows, warm start,
//! registry promotion, and every bad input leaving the models directory untouched.

use crate::dagger_util;

use std::path::Path;

use dagger_util::*;
use iart::dagger::{self, DaggerError, RetrainConfig};
use iart::registry::Registry;
use iart_data::recording::Row;
use iart_model as model;
use iart_model::Backend;

fn cfg(root: &Path, warm: bool, beta: f32, epochs: usize) -> RetrainConfig {
    RetrainConfig {
        patient: "p1".into(),
        data_dir: root.join("data"),
        models_dir: root.join("models"),
        beta,
        warm_start: warm,
        reaction_s: dagger::DEFAULT_REACTION_S,
        train: tiny(epochs),
        promote: true,
    }
}

/// A demonstration, a registered v1 and a dagger session with overrides.
fn fixture() -> (tempfile::TempDir, Vec<Row>) {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let demo = write_demo(&data, "p1", "demo-1", 15.0, 1);
    let v1 = register_model(&dir.path().join("models"), "p1", &demo, 25);
    let dg = closed_loop_rows(&v1, 10.0, 2, true);
    write_rec(&data, "p1", "dagger-1", "dagger", &dg);
    (dir, dg)
}

#[test]
fn retrain_warm_starts_adds_beta_weighted_override_windows_and_promotes() {
    let (dir, dg) = fixture();
    let overridden: Vec<usize> = dg
        .iter()
        .enumerate()
        .filter(|(_, r)| r.label != 0)
        .map(|(k, _)| k)
        .collect();
    assert!(
        overridden.iter().filter(|&&k| k >= 29).count() > 5,
        "the override rule must fire: {overridden:?}"
    );
    assert!(
        dg.iter().all(|r| (r.label != 0) == (r.source == 3)),
        "overridden rows have source 3"
    );

    let g = dagger::gather(&dir.path().join("data"), "p1", 30, 20.0, 0.0).unwrap();
    assert_eq!(
        g.override_windows,
        overridden.iter().filter(|&&k| k >= 29).count()
    );
    // With a reaction time, the model's decisions just before each press are added, never removed.
    let labels = dagger::reaction_labels(&dg, 0.3);
    let covered: Vec<usize> = (0..dg.len())
        .filter(|&k| labels[k] != 0 && k >= 29)
        .collect();
    let gr = dagger::gather(&dir.path().join("data"), "p1", 30, 20.0, 0.3).unwrap();
    assert_eq!(gr.override_windows, covered.len());
    assert!(gr.override_windows >= g.override_windows);
    assert_eq!(g.demo_windows, 15 * 30 - 29);
    assert!(g.ds.weights[..g.demo_windows].iter().all(|&w| w == 1.0));
    assert!(g.ds.weights[g.demo_windows..].iter().all(|&w| w == 20.0));
    for (j, &k) in overridden.iter().filter(|&&k| k >= 29).enumerate() {
        let want = if dg[k].label == 2 { 1.0 } else { 0.0 };
        assert_eq!(
            g.ds.targets[g.demo_windows + j],
            want,
            "override target of row {k}"
        );
        let w = g.ds.window_at(g.demo_windows + j);
        assert_eq!(
            &w[29 * 7..],
            &dg[k].features[..],
            "window ends at the overridden row"
        );
        assert_eq!(
            &w[..7],
            &dg[k - 29].features[..],
            "and starts 29 rows before it"
        );
    }

    let out = dagger::retrain(&cfg(dir.path(), true, 20.0, 2)).unwrap();
    assert_eq!(out.entry.file, "v2.onnx");
    assert_eq!(out.parent.as_deref(), Some("p1/v1.onnx"));
    assert!(out.promoted);
    let reg = Registry::open(&dir.path().join("models"), "p1").unwrap();
    assert_eq!(reg.current().unwrap().as_deref(), Some("v2.onnx"));
    let e = reg.entry(2).unwrap();
    assert_eq!(e.kind, "retrain");
    assert_eq!(e.info["beta"], serde_json::json!(20.0));
    assert!(e.evaluation.as_ref().unwrap()["override_agreement"].is_number());
    let meta = model::read_meta(&reg.path_of("v2.onnx")).unwrap();
    assert_eq!(meta.provenance["dagger"]["beta"], serde_json::json!(20.0));
    assert_eq!(meta.provenance["warm_start"], serde_json::json!(true));
    // Warm start keeps v1's normalisation.
    let m1 = model::read_meta(&reg.path_of("v1.onnx")).unwrap();
    assert_eq!(
        (m1.mean, m1.std, m1.rc_max),
        (meta.mean, meta.std, meta.rc_max)
    );
    assert!(iart_infer::load_policy(&reg.path_of("v2.onnx"), Backend::Tract).is_ok());
}

/// Constant features make the network's best answer a constant: the weighted mean of the targets. With 171
/// demonstration windows labelled off (weight 1) and 20 override windows labelled on (weight β), that is
/// 20β/(171 + 20β): 0.105 for β = 1, 0.70 for β = 20, and 0.98 if β were squared. The trained model, read
/// back from its ONNX file, must land on the β = 20 value — so the weights reach the loss, linearly.
/// (With smaller batches each batch is normalised by its own Σw, which moves the optimum a little.)
#[test]
fn beta_reaches_the_loss_as_a_linear_sample_weight() {
    let row = |k: usize, label: u8, source: u8| Row {
        seq: k as u32,
        t: k as f64 / 30.0,
        features: [1.0, 2.0, 0.5, 2.3, 80.0, 10.0, 1.0],
        pos: [0.0; 3],
        label,
        p_assist: f32::NAN,
        assist: u8::from(label == 2),
        source,
    };
    let mut results = Vec::new();
    for beta in [1.0f32, 20.0] {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        let demo: Vec<Row> = (0..200).map(|k| row(k, 1, 2)).collect();
        write_rec(&data, "p1", "demo", "demonstrate", &demo);
        let dg: Vec<Row> = (0..60)
            .map(|k| {
                if (30..50).contains(&k) {
                    row(k, 2, 3)
                } else {
                    row(k, 0, 1)
                }
            })
            .collect();
        write_rec(&data, "p1", "dagger", "dagger", &dg);
        // One batch holds every window, so the trainer's per-batch normalisation Σw is the global one.
        let mut c = cfg(dir.path(), false, beta, 300);
        c.train.lr = 0.05;
        c.train.batch = 256;
        c.reaction_s = 0.0; // the pressed rows only, so the window count is exact

        let out = dagger::retrain(&c).unwrap();
        assert_eq!((out.demo_windows, out.override_windows), (171, 20));
        let p =
            iart_infer::load_policy(&dir.path().join("models/p1/v1.onnx"), Backend::Tract).unwrap();
        let window: Vec<f32> = (0..30).flat_map(|k| row(k, 1, 2).features).collect();
        results.push(p.predict(&window).unwrap()[0]);
    }
    let want = |b: f32| 20.0 * b / (171.0 + 20.0 * b);
    assert!(
        (results[0] - want(1.0)).abs() < 0.05,
        "β = 1: {} vs {}",
        results[0],
        want(1.0)
    );
    assert!(
        (results[1] - want(20.0)).abs() < 0.05,
        "β = 20: {} vs {} (β² would give {})",
        results[1],
        want(20.0),
        want(400.0)
    );
}

fn assert_untouched(dir: &Path, before: &[String], e: &DaggerError, needles: &[&str]) {
    let msg = e.to_string();
    for n in needles {
        assert!(msg.contains(n), "message {msg:?} lacks {n:?}");
    }
    assert!(msg.contains("nothing written"), "{msg}");
    assert_eq!(
        tree(&dir.join("models")),
        before,
        "models dir changed after: {msg}"
    );
}

#[test]
fn bad_input_gives_a_clear_message_and_writes_nothing() {
    // No recordings at all.
    let dir = tempfile::tempdir().unwrap();
    let e = dagger::retrain(&cfg(dir.path(), false, 20.0, 1)).unwrap_err();
    assert!(matches!(e, DaggerError::NoRecordings { .. }), "{e}");
    assert_untouched(dir.path(), &[], &e, &["no recordings", "p1"]);

    let (dir, dg) = fixture();
    let root = dir.path();
    let before = tree(&root.join("models"));
    let data = root.join("data");
    let dagger_csv = data.join("p1/dagger-1.csv");

    // Another patient's recording in p1's folder.
    write_rec(&data, "p1", "stray", "demonstrate", &dg);
    let side = data.join("p1/stray.json");
    let text = std::fs::read_to_string(&side)
        .unwrap()
        .replace("\"patient\": \"p1\"", "\"patient\": \"p2\"");
    std::fs::write(&side, text).unwrap();
    let e = dagger::retrain(&cfg(root, true, 20.0, 1)).unwrap_err();
    assert!(matches!(e, DaggerError::OtherPatient { .. }), "{e}");
    assert_untouched(root, &before, &e, &["stray.csv", "\"p2\""]);
    std::fs::remove_file(data.join("p1/stray.csv")).unwrap();
    std::fs::remove_file(&side).unwrap();

    // A recording without its sidecar.
    std::fs::copy(&dagger_csv, data.join("p1/orphan.csv")).unwrap();
    let e = dagger::retrain(&cfg(root, true, 20.0, 1)).unwrap_err();
    assert_untouched(root, &before, &e, &["orphan.json", "sidecar"]);
    std::fs::remove_file(data.join("p1/orphan.csv")).unwrap();

    // A corrupt CSV: a non-number in column `v` on line 40.
    let good = std::fs::read_to_string(&dagger_csv).unwrap();
    let mut lines: Vec<String> = good.lines().map(String::from).collect();
    let mut f: Vec<String> = lines[39].split(',').map(String::from).collect();
    f[7] = "fast".into();
    lines[39] = f.join(",");
    std::fs::write(&dagger_csv, lines.join("\n") + "\n").unwrap();
    let e = dagger::retrain(&cfg(root, true, 20.0, 1)).unwrap_err();
    assert_untouched(root, &before, &e, &["dagger-1.csv", "line 40", "`v`"]);

    // No overrides: the dagger session is replaced by an assist session.
    std::fs::remove_file(&dagger_csv).unwrap();
    write_rec(&data, "p1", "dagger-1", "assist", &dg);
    let e = dagger::retrain(&cfg(root, true, 20.0, 1)).unwrap_err();
    assert!(matches!(e, DaggerError::NoOverrides { .. }), "{e}");
    assert_untouched(
        root,
        &before,
        &e,
        &["no overridden samples", "no dagger session"],
    );

    // Overrides only in the first 29 rows: no full window.
    let mut early = dg.clone();
    for (k, r) in early.iter_mut().enumerate() {
        r.label = if k == 3 { 2 } else { 0 };
    }
    write_rec(&data, "p1", "dagger-1", "dagger", &early);
    let e = dagger::retrain(&cfg(root, true, 20.0, 1)).unwrap_err();
    assert_untouched(root, &before, &e, &["1 overridden row(s)", "first 29 rows"]);

    // Bad β.
    let e = dagger::retrain(&cfg(root, true, 0.0, 1)).unwrap_err();
    assert_untouched(root, &before, &e, &["--beta 0"]);
}

#[test]
fn a_warm_start_without_any_model_file_begins_from_the_built_in_default() {
    // A models directory with neither the patient's model nor a default: the warm start begins from
    // the default built into the binary, which is what the server served the patient.
    let (fresh, _) = fixture();
    let empty = tempfile::tempdir().unwrap();
    let mut c = cfg(fresh.path(), true, 20.0, 1);
    c.models_dir = empty.path().to_path_buf();
    let built_in = iart_model::read_weights_bytes(
        std::path::Path::new("built-in"),
        iart_data::layout::EMBEDDED_DEFAULT,
    )
    .unwrap()
    .1;
    let out = dagger::retrain(&c).unwrap();
    assert_eq!(
        out.parent.as_deref(),
        Some(iart_data::layout::EMBEDDED_DEFAULT_NAME)
    );
    let meta = iart_model::read_meta(&empty.path().join("p1").join(&out.entry.file)).unwrap();
    assert_eq!(
        meta.window, built_in.window,
        "the built-in default's window"
    );
    assert_eq!(meta.hidden, built_in.hidden, "the built-in default's size");
}

#[test]
fn retrain_cli_retrains_and_reports_bad_input() {
    let (dir, _) = fixture();
    let run = |extra: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_iart"))
            .args([
                "retrain",
                "--patient",
                "p1",
                "--warm-start",
                "--epochs",
                "1",
                "--threads",
                "1",
                "--data",
            ])
            .arg(dir.path().join("data"))
            .arg("--models")
            .arg(dir.path().join("models"))
            .args(extra)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr),
        )
    };
    let (ok, out) = run(&[]);
    assert!(
        ok && out.contains("v2.onnx")
            && out.contains("current → v2.onnx")
            && out.contains("β = 20"),
        "{out}"
    );
    let before = tree(&dir.path().join("models"));
    for (flag, value) in [("--reaction-s", "-1"), ("--beta", "0")] {
        let (ok, out) = run(&[&format!("{flag}={value}")]);
        assert!(!ok && out.contains(flag), "{flag} {value}: {out}");
        assert_eq!(tree(&dir.path().join("models")), before, "{flag} {value}");
    }
    std::fs::write(dir.path().join("data/p1/dagger-1.csv"), "seq,t\n1,2\n").unwrap();
    let (ok, out) = run(&[]);
    assert!(
        !ok && out.contains("dagger-1.csv") && out.contains("header"),
        "{out}"
    );
    assert_eq!(tree(&dir.path().join("models")), before);
}
