//! `iart train` end to end through the real CLI entry function (and once through the binary): a good run
//! writes the model, its loss curve and provenance; each kind of bad input is an error naming the file,
//! line and column, and leaves nothing in the output directory.

use std::path::{Path, PathBuf};

use iart_data::recording::Row;

use iart::cli::train::{run_train, TrainArgs};
use iart_data::recording;

/// A demonstrate-style recording: the therapist's key is on while |e| is large.
fn rows(n: usize, seed: u32) -> Vec<Row> {
    (0..n)
        .map(|k| {
            let ph = (k as f32 + seed as f32 * 3.7) * 0.15;
            let e = 8.0 * ph.sin().abs();
            Row {
                seq: k as u32,
                t: k as f64 / 30.0,
                features: [
                    e * 0.6,
                    -e * 0.8,
                    0.0,
                    e,
                    if k % 9 == 0 {
                        f32::INFINITY
                    } else {
                        60.0 + (k % 5) as f32
                    },
                    20.0,
                    1.0,
                ],
                pos: [f32::NAN; 3],
                label: if e > 5.0 { 2 } else { 1 },
                p_assist: f32::NAN,
                assist: u8::from(e > 5.0),
                source: 2,
            }
        })
        .collect()
}

fn args(recs: &[PathBuf], out: &Path, extra: &[&str]) -> TrainArgs {
    let mut argv: Vec<String> = recs.iter().map(|p| p.display().to_string()).collect();
    argv.extend(["--out".into(), out.display().to_string()]);
    for a in [
        "--epochs", "3", "--hidden", "4", "--window", "5", "--batch", "8", "--quiet",
    ] {
        argv.push(a.into());
    }
    argv.extend(extra.iter().map(|s| s.to_string()));
    TrainArgs::parse_from_args(argv).expect("flags parse")
}

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Runs `iart train` on a recording whose text is `text`; asserts it fails, wrote nothing, and returns
/// the error message.
fn fails_with(text: &str, name: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join(name);
    std::fs::write(&rec, text).unwrap();
    let out = dir.path().join("model.onnx");
    let err = run_train(args(&[rec], &out, &[])).expect_err("training must fail");
    assert_eq!(
        listing(dir.path()),
        vec![name.to_string()],
        "nothing may be written"
    );
    format!("{err:#}")
}

fn good_text(n: usize) -> String {
    let mut s = recording::header_line();
    for r in rows(n, 1) {
        recording::format_row(&mut s, &r);
    }
    s
}

#[test]
fn trains_and_writes_model_loss_curve_and_provenance() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("p1_demo.csv");
    let b = dir.path().join("p1_demo2.csv");
    recording::write_file(&a, &rows(120, 1)).unwrap();
    recording::write_file(&b, &rows(80, 2)).unwrap();
    let out = dir.path().join("model.onnx");
    run_train(args(
        &[a.clone(), b],
        &out,
        &["--seed", "7", "--threads", "2"],
    ))
    .unwrap();
    assert_eq!(
        listing(dir.path()),
        vec![
            "model.loss.png",
            "model.onnx",
            "p1_demo.csv",
            "p1_demo2.csv"
        ]
    );
    let png = std::fs::read(dir.path().join("model.loss.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
    let meta = iart_model::read_meta(&out).unwrap();
    // Two recordings of one tracking stretch each: two trials, so a committee of two 4-unit members.
    assert_eq!((meta.window, meta.hidden), (5, 8));
    assert_eq!(meta.provenance["members"], 2u64);
    assert_eq!(meta.provenance["cv_folds"], 2u64);
    assert!(meta.rc_max.is_finite() && meta.rc_max > 60.0);
    let p = &meta.provenance;
    let data = p["data"].as_array().unwrap();
    assert_eq!(data.len(), 2);
    assert_eq!(data[0]["file"], "p1_demo.csv");
    use sha2::Digest;
    let sha = hex::encode(sha2::Sha256::digest(std::fs::read(&a).unwrap()));
    assert_eq!(data[0]["sha256"], sha.as_str());
    assert_eq!(p["windows"], (116 + 76) as u64);
    assert_eq!(p["rows"], 200u64);
    assert_eq!(p["epochs_run"], 3u64);
    assert_eq!(p["seed"], 7u64);
    assert!(p["final_loss"].as_f64().unwrap() > 0.0);
    assert!(p["created_utc"].as_str().unwrap().ends_with('Z'));
    assert!(p.contains_key("command_line") && p["iart_version"] == env!("CARGO_PKG_VERSION"));
}

#[test]
fn missing_column_names_file_line_and_column() {
    let text = good_text(40).replacen(",assist,source", ",source", 1);
    let e = fails_with(&text, "nocol.csv");
    assert!(
        e.contains("nocol.csv") && e.contains("line 1") && e.contains("`assist`"),
        "{e}"
    );
}

#[test]
fn non_numeric_field_names_file_line_and_column() {
    let mut lines: Vec<String> = good_text(40).lines().map(String::from).collect();
    let mut f: Vec<String> = lines[7].split(',').map(String::from).collect();
    f[7] = "fast".into(); // column v
    lines[7] = f.join(",");
    let e = fails_with(&(lines.join("\n") + "\n"), "text.csv");
    assert!(
        e.contains("text.csv") && e.contains("line 8") && e.contains("`v`"),
        "{e}"
    );
}

#[test]
fn nan_feature_names_file_line_and_column() {
    let mut lines: Vec<String> = good_text(40).lines().map(String::from).collect();
    let mut f: Vec<String> = lines[12].split(',').map(String::from).collect();
    f[3] = "NaN".into(); // column ey
    lines[12] = f.join(",");
    let e = fails_with(&(lines.join("\n") + "\n"), "nan.csv");
    assert!(
        e.contains("nan.csv") && e.contains("line 13") && e.contains("`ey`"),
        "{e}"
    );
}

#[test]
fn fewer_rows_than_a_window_is_an_error() {
    let e = fails_with(&good_text(4), "short.csv");
    assert!(
        e.contains("short.csv") && e.contains("4 data rows") && e.contains("5 samples"),
        "{e}"
    );
}

#[test]
fn one_class_is_an_error() {
    let mut s = recording::header_line();
    for r in rows(40, 1) {
        recording::format_row(
            &mut s,
            &Row {
                label: 1,
                assist: 0,
                ..r
            },
        );
    }
    let e = fails_with(&s, "alloff.csv");
    assert!(
        e.contains("alloff.csv") && e.contains("`off`") && e.contains("`label`"),
        "{e}"
    );
}

#[test]
fn binary_reports_bad_input_and_exits_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("short.csv");
    std::fs::write(&rec, good_text(3)).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_iart"))
        .args(["train", rec.to_str().unwrap(), "--out"])
        .arg(dir.path().join("m.onnx"))
        .args(["--window", "5", "--quiet"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("short.csv") && err.contains("3 data rows"),
        "{err}"
    );
    assert_eq!(listing(dir.path()), vec!["short.csv"]);
}

/// Trials of 60 rows: 45 tracking (the key on while e is large), then 15 returning (off).
fn trial_rows(n: usize, seed: u32) -> Vec<Row> {
    let mut r = rows(n, seed);
    for (k, row) in r.iter_mut().enumerate() {
        if k % 60 >= 45 {
            row.features[6] = 0.0;
            row.label = 1;
            row.assist = 0;
        }
    }
    r
}

#[test]
fn a_committee_reports_a_cross_validated_estimate_beside_the_baselines_in_its_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("demo.csv");
    recording::write_file(&a, &trial_rows(600, 1)).unwrap();
    let out = dir.path().join("model.onnx");
    run_train(args(&[a], &out, &["--members", "3", "--threads", "1"])).unwrap();
    let meta = iart_model::read_meta(&out).unwrap();
    assert_eq!(
        meta.hidden,
        3 * 4,
        "three members of 4 units folded into one graph"
    );
    let p = &meta.provenance;
    assert_eq!(p["inputs"], "e,v,is_track");
    let cv = &p["cv_estimate"];
    assert_eq!(cv["folds"], 3u64, "{cv}");
    assert_eq!(cv["trials"], 10u64, "{cv}");
    assert!(cv["episodes"].as_u64().unwrap() >= 10, "{cv}");
    for k in ["model", "window_logistic", "logistic", "threshold", "never"] {
        let acc = cv[k]["accuracy"].as_f64().unwrap();
        assert!((0.0..=100.0).contains(&acc), "{k}: {cv}");
    }
    assert_eq!(cv["never"]["tpr"].as_f64(), Some(0.0));
    assert!(cv["warnings"].is_array());
}

#[test]
fn too_few_assisted_episodes_are_warned_about_in_plain_words() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("demo.csv");
    // Two trials, the key on in one stretch of each only.
    let mut r = trial_rows(120, 1);
    for (k, row) in r.iter_mut().enumerate() {
        let on = (10..20).contains(&(k % 60));
        row.label = if on { 2 } else { 1 };
        row.assist = u8::from(on);
    }
    recording::write_file(&a, &r).unwrap();
    let out = dir.path().join("model.onnx");
    run_train(args(&[a], &out, &["--members", "2", "--threads", "1"])).unwrap();
    let meta = iart_model::read_meta(&out).unwrap();
    let warnings = meta.provenance["cv_estimate"]["warnings"].to_string();
    assert!(
        warnings.contains("only 2 assisted episode(s)"),
        "{warnings}"
    );
}

/// `iart train REC --out OUT` through the binary, small and quiet, with `extra` flags.
fn train_quietly(rec: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_iart"))
        .arg("train")
        .arg(rec)
        .arg("--out")
        .arg(out)
        .args([
            "--epochs",
            "3",
            "--window",
            "5",
            "--threads",
            "1",
            "--quiet",
        ])
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn a_single_trial_demonstration_is_warned_about_even_when_quiet_and_says_why_there_is_no_estimate()
{
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("one-trial.csv");
    // Tracking throughout: the cursor never goes back to the start, so the demonstration is one trial.
    recording::write_file(&a, &rows(400, 1)).unwrap();
    let out = dir.path().join("model.onnx");
    let run = train_quietly(&a, &out, &[]);
    assert!(run.status.success(), "{run:?}");
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("warning: no cross-validated estimate") && err.contains("single trial"),
        "{err}"
    );
    assert!(
        !err.contains("`--members 5` gives"),
        "a committee was asked for already: {err}"
    );
    let meta = iart_model::read_meta(&out).unwrap();
    assert!(meta.provenance.get("cv_estimate").is_none());
    let why = meta.provenance["cv_estimate_none"]
        .as_str()
        .unwrap_or_default();
    assert!(why.contains("at least two trials"), "{why}");
    // The registry shows the reason beside the model.
    let models = dir.path().join("models");
    let (weights, meta) = iart_model::read_weights(&out).unwrap();
    let reg = iart::registry::Registry::open(&models, "p1").unwrap();
    let e = reg
        .add(&weights, &meta, "train", None, serde_json::json!({}))
        .unwrap();
    reg.promote(e.version).unwrap();
    let show = std::process::Command::new(env!("CARGO_BIN_EXE_iart"))
        .args(["models", "show", "--patient", "p1", "--models"])
        .arg(&models)
        .output()
        .unwrap();
    let shown = String::from_utf8_lossy(&show.stdout);
    assert!(
        shown.contains("cross-validated estimate: none: the demonstration is a single trial"),
        "{shown}"
    );

    // `--members 1` asked for a single model: no warning with --quiet, and the reason is its own.
    let single = dir.path().join("single.onnx");
    let run = train_quietly(&a, &single, &["--members", "1"]);
    assert!(run.status.success(), "{run:?}");
    assert!(!String::from_utf8_lossy(&run.stderr).contains("warning"));
    let meta = iart_model::read_meta(&single).unwrap();
    let why = meta.provenance["cv_estimate_none"]
        .as_str()
        .unwrap_or_default();
    assert!(why.contains("--members 1"), "{why}");
}
