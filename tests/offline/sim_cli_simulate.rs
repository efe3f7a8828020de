//! `iart simulate` and `iart curves` through the real binary: determinism for a seed, the recording
//! format read back by `iart_data::recording`, the sidecar, curve export / curve files, and bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use iart_data::recording::{Sidecar, COLUMNS};

use iart_data::recording;

fn iart(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_iart"))
        .args(args)
        .output()
        .expect("run iart")
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn simulate(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let p = dir.join(name);
    let mut args = vec!["simulate", "--out", p.to_str().unwrap(), "-q"];
    args.extend_from_slice(extra);
    ok(&iart(&args));
    p
}

#[test]
fn same_seed_is_byte_identical_and_another_seed_differs() {
    let dir = tempfile::tempdir().unwrap();
    let flags = [
        "--curve",
        "helix",
        "--subject",
        "3",
        "--therapist",
        "history",
        "--seconds",
        "8",
        "--seed",
        "7",
    ];
    let a = simulate(dir.path(), "a.csv", &flags);
    let b = simulate(dir.path(), "b.csv", &flags);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(
        std::fs::read(recording::sidecar_path(&a)).unwrap(),
        std::fs::read(recording::sidecar_path(&b)).unwrap(),
        "sidecars identical too"
    );
    let mut other = flags;
    other[9] = "8";
    let c = simulate(dir.path(), "c.csv", &other);
    assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&c).unwrap());
}

#[test]
fn recording_is_in_the_server_format_in_demonstrate_mode() {
    let dir = tempfile::tempdir().unwrap();
    let p = simulate(
        dir.path(),
        "demo.csv",
        &[
            "--curve",
            "helix",
            "--subject",
            "9",
            "--seconds",
            "30",
            "--seed",
            "3",
            "--assist-returning",
        ],
    );
    let text = std::fs::read_to_string(&p).unwrap();
    assert_eq!(text.lines().next().unwrap(), COLUMNS.join(","));
    let rec = recording::read_file(&p).unwrap();
    assert!(!rec.torn_tail);
    assert_eq!(rec.rows.len(), 900, "30 s at 30 Hz");
    let mut on = 0;
    let mut returning = 0;
    let mut returning_on = 0;
    for (k, r) in rec.rows.iter().enumerate() {
        assert_eq!(r.seq as usize, k);
        assert!((r.t - k as f64 / 30.0).abs() < 1e-9);
        assert!(r.label == 1 || r.label == 2, "row {k}: label {}", r.label);
        assert_eq!(
            r.assist,
            u8::from(r.label == 2),
            "assist = therapist's action"
        );
        assert_eq!(r.source, 2, "therapist");
        assert!(r.p_assist.is_nan());
        assert!(r.features[6] == 0.0 || r.features[6] == 1.0);
        let e = r.features[3];
        let n = (r.features[0].powi(2) + r.features[1].powi(2) + r.features[2].powi(2)).sqrt();
        assert!((e - n).abs() < 1e-3 * (1.0 + e), "e = |e_xyz| at row {k}");
        on += usize::from(r.label == 2);
        if r.features[6] == 0.0 {
            returning += 1;
            returning_on += usize::from(r.label == 2);
        }
    }
    assert!(on > 0 && returning > 0, "on {on}, returning {returning}");
    // --assist-returning: the therapist assists while returning (after a reaction delay of a few frames).
    assert!(
        returning_on * 2 > returning,
        "{returning_on} of {returning} returning samples assisted"
    );
    let side: Sidecar =
        serde_json::from_str(&std::fs::read_to_string(recording::sidecar_path(&p)).unwrap())
            .unwrap();
    assert_eq!(side.mode, iart_data::recording::SessionMode::Demonstrate);
    assert_eq!(side.patient, "sim-s9");
    assert_eq!(side.samples, 900);
    assert_eq!(side.extra["curve"], "helix");
    assert_eq!(side.extra["subject"], 9);
    assert_eq!(side.extra["therapist"], "history");
    assert_eq!(side.extra["seed"], 3);
    assert_eq!(side.extra["assist_returning"], true);
    assert!(side.extra["simulator"]
        .as_str()
        .unwrap()
        .starts_with("iart-core/"));
}

#[test]
fn curves_list_names_every_library_curve_and_its_parameters() {
    let out = iart(&["curves", "list"]);
    ok(&out);
    let text = String::from_utf8(out.stdout).unwrap();
    for c in iart_core::curves::library() {
        assert!(text.contains(c.name), "{} missing", c.name);
        for p in &c.params {
            assert!(text.contains(p.name), "{}.{} missing", c.name, p.name);
        }
    }
    assert_eq!(
        String::from_utf8(iart(&["curves"]).stdout).unwrap(),
        text,
        "list is the default"
    );
}

#[test]
fn exported_curve_is_usable_as_curve_file() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("h.csv");
    ok(&iart(&[
        "curves",
        "export",
        "helix",
        "--param",
        "turns=2,radius=25",
        "--spacing",
        "2",
        "--out",
        csv.to_str().unwrap(),
    ]));
    let pts = iart_core::curves::parse_csv_points(&std::fs::read_to_string(&csv).unwrap()).unwrap();
    let expect = iart_core::curves::build(
        "helix",
        &[("turns", 2.0), ("radius", 25.0), ("spacing", 2.0)],
    )
    .unwrap();
    assert_eq!(pts.len(), expect.points().len());
    for (a, b) in pts.iter().zip(expect.points()) {
        assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9));
        assert!((a[0].hypot(a[1]) - 25.0).abs() < 1e-3, "radius 25");
    }
    let from_file = simulate(
        dir.path(),
        "f.csv",
        &[
            "--curve-file",
            csv.to_str().unwrap(),
            "--spacing",
            "2",
            "--seconds",
            "5",
        ],
    );
    let named = simulate(
        dir.path(),
        "n.csv",
        &[
            "--curve",
            "helix",
            "--param",
            "turns=2,radius=25",
            "--spacing",
            "2",
            "--seconds",
            "5",
        ],
    );
    let (f, n) = (
        recording::read_file(&from_file).unwrap(),
        recording::read_file(&named).unwrap(),
    );
    assert_eq!(f.rows.len(), n.rows.len());
    // The two curves agree to 1e-9 mm, but the therapist's key is a threshold: once a key press lands
    // one frame apart the two patients feel different forces. Until then they must track identically,
    // and the keys must agree nearly everywhere.
    let same_key = f
        .rows
        .iter()
        .zip(&n.rows)
        .take_while(|(a, b)| a.assist == b.assist)
        .count();
    assert!(same_key >= 60, "keys agree for {same_key} rows only");
    let worst = f
        .rows
        .iter()
        .zip(&n.rows)
        .take(same_key)
        .map(|(a, b)| (a.features[3] - b.features[3]).abs())
        .fold(0.0f32, f32::max);
    assert!(
        worst < 0.05,
        "same curve from a file tracks the same way (max |Δe| {worst} mm)"
    );
    let agree = f
        .rows
        .iter()
        .zip(&n.rows)
        .filter(|(a, b)| a.assist == b.assist)
        .count();
    assert!(
        agree * 100 >= f.rows.len() * 95,
        "keys agree on {agree} of {} rows",
        f.rows.len()
    );
}

fn fails_without_output(args: &[&str], out: &Path, needles: &[&str]) {
    let o = iart(args);
    assert!(!o.status.success(), "{args:?} should fail");
    let err = String::from_utf8_lossy(&o.stderr);
    for n in needles {
        assert!(err.contains(n), "{args:?}: {n:?} not in {err}");
    }
    assert!(!out.exists(), "{args:?} wrote {}", out.display());
    assert!(!recording::sidecar_path(out).exists());
}

#[test]
fn bad_input_names_the_problem_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.csv");
    let o = out.to_str().unwrap();
    fails_without_output(
        &["simulate", "--curve", "spirograph", "--out", o],
        &out,
        &["spirograph", "helix"],
    );
    fails_without_output(
        &[
            "simulate", "--curve", "helix", "--param", "wobble=3", "--out", o,
        ],
        &out,
        &["wobble", "turns"],
    );
    fails_without_output(
        &[
            "simulate",
            "--curve",
            "helix",
            "--param",
            "turns=abc",
            "--out",
            o,
        ],
        &out,
        &["abc"],
    );
    fails_without_output(
        &["simulate", "--subject", "10", "--out", o],
        &out,
        &["subject 10"],
    );
    fails_without_output(
        &["simulate", "--therapist", "nobody", "--out", o],
        &out,
        &["nobody", "on-stop"],
    );
    fails_without_output(
        &["simulate", "--seconds=-1", "--out", o],
        &out,
        &["seconds"],
    );
    let bad = dir.path().join("bad_curve.csv");
    std::fs::write(&bad, "x,y,z\n0,0,0\n1,2,3\n4,five,6\n").unwrap();
    fails_without_output(
        &[
            "simulate",
            "--curve-file",
            bad.to_str().unwrap(),
            "--out",
            o,
        ],
        &out,
        &["bad_curve.csv", "line 4", "column 2"],
    );
    let missing = dir.path().join("nope.csv");
    fails_without_output(
        &[
            "simulate",
            "--curve-file",
            missing.to_str().unwrap(),
            "--out",
            o,
        ],
        &out,
        &["nope.csv"],
    );
    let exp = dir.path().join("e.csv");
    fails_without_output(
        &[
            "curves",
            "export",
            "zigzag",
            "--param",
            "teeth=0",
            "--out",
            exp.to_str().unwrap(),
        ],
        &exp,
        &["teeth"],
    );
}

#[test]
fn a_model_in_the_loop_decides_and_the_therapist_labels_in_shadow() {
    let dir = tempfile::tempdir().unwrap();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/default.onnx");
    let meta = iart_model::read_meta(&model).unwrap();
    let flags = [
        "--curve",
        "helix",
        "--subject",
        "8",
        "--therapist",
        "history",
        "--seconds",
        "10",
        "--seed",
        "3",
        "--model",
        model.to_str().unwrap(),
    ];
    let a = simulate(dir.path(), "a.csv", &flags);
    let b = simulate(dir.path(), "b.csv", &flags);
    assert_eq!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        "deterministic"
    );
    let side: Sidecar =
        serde_json::from_str(&std::fs::read_to_string(recording::sidecar_path(&a)).unwrap())
            .unwrap();
    assert_eq!(side.mode, iart_data::recording::SessionMode::Assist);
    assert!(side.model.starts_with("default@"), "{}", side.model);
    let rows = recording::read_file(&a).unwrap().rows;
    assert_eq!(rows.len(), 300);
    let threshold = meta.threshold;
    for (k, r) in rows.iter().enumerate() {
        assert!(
            r.label == 1 || r.label == 2,
            "row {k}: the shadow key, {}",
            r.label
        );
        if k + 1 < meta.window {
            assert!(
                r.p_assist.is_nan() && r.assist == 0 && r.source == 0,
                "row {k}: warm-up"
            );
        } else {
            assert_eq!(r.source, 1, "row {k}: the model decides");
            assert_eq!(
                r.assist == 1,
                r.p_assist > threshold,
                "row {k}: decision = p > threshold"
            );
        }
    }
    // The therapist's shadow key is what such a recording teaches.
    let ds = iart_train::load_files(std::slice::from_ref(&a), meta.window).unwrap();
    let labels: Vec<f32> = rows[meta.window - 1..]
        .iter()
        .map(|r| f32::from(u8::from(r.label == 2)))
        .collect();
    assert_eq!(ds.targets, labels);
    // Without the plain simulator's rows: another decision-maker gives another recording.
    let plain = simulate(dir.path(), "plain.csv", &flags[..10]);
    assert_ne!(std::fs::read(&plain).unwrap(), std::fs::read(&a).unwrap());
    // A model that is not there: the flag and the file are named, nothing is written.
    let out = dir.path().join("none.csv");
    let missing = dir.path().join("missing.onnx");
    let o = iart(&[
        "simulate",
        "--out",
        out.to_str().unwrap(),
        "--model",
        missing.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--model") && err.contains("missing.onnx"),
        "{err}"
    );
    assert!(!out.exists());
}
