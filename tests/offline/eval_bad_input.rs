//! `iart eval` on bad input: each error names the file (and line and column where there is one), and
//! nothing is written (no plot).

use crate::eval_util;

use std::path::Path;

use eval_util::*;

fn fails(args: &[&str], png: &Path, needles: &[&str]) {
    let o = iart(args);
    assert!(!o.status.success(), "{args:?} should fail");
    let err = stderr(&o);
    for n in needles {
        assert!(err.contains(n), "{args:?}: {n:?} not in:\n{err}");
    }
    assert!(o.stdout.is_empty(), "no figures printed");
    assert!(!png.exists(), "{args:?} wrote the plot");
}

#[test]
fn bad_recordings_and_models_are_named_with_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = d.join("m.onnx");
    last_sample_threshold_model(&model, 7.0);
    let good = recording(d, "good.csv", 60, |_, e| e > 7.0);
    let text = std::fs::read_to_string(&good).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let png = d.join("out.png");
    let m = model.to_str().unwrap();
    let p = png.to_str().unwrap();

    // A non-numeric field on line 5, column v.
    let mut bad = lines.clone();
    let broken = lines[4].replacen(",10,1,", ",fast,1,", 1);
    bad[4] = &broken;
    let f = d.join("word.csv");
    std::fs::write(&f, bad.join("\n") + "\n").unwrap();
    fails(
        &["eval", "--model", m, f.to_str().unwrap(), "--plot", p],
        &png,
        &["word.csv", "line 5", "`v`"],
    );

    // NaN feature on line 8, column e.
    let mut bad = lines.clone();
    let fields: Vec<&str> = lines[7].split(',').collect();
    let mut fs: Vec<String> = fields.iter().map(|s| s.to_string()).collect();
    fs[5] = "NaN".into();
    let nan_line = fs.join(",");
    bad[7] = &nan_line;
    let f = d.join("nan.csv");
    std::fs::write(&f, bad.join("\n") + "\n").unwrap();
    fails(
        &["eval", "--model", m, f.to_str().unwrap(), "--plot", p],
        &png,
        &["nan.csv", "line 8", "`e`"],
    );

    // Missing column: header and rows without `source`.
    let cut: Vec<String> = lines
        .iter()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect();
    let f = d.join("cols.csv");
    std::fs::write(&f, cut.join("\n") + "\n").unwrap();
    fails(
        &["eval", "--model", m, f.to_str().unwrap(), "--plot", p],
        &png,
        &["cols.csv", "line 1", "header"],
    );

    // Fewer rows than one window.
    let short = recording(d, "short.csv", 20, |_, e| e > 7.0);
    fails(
        &["eval", "--model", m, short.to_str().unwrap(), "--plot", p],
        &png,
        &["short.csv", "20 data rows", "30"],
    );

    // A good file before a bad one still writes nothing.
    let f = d.join("word.csv");
    fails(
        &[
            "eval",
            "--model",
            m,
            good.to_str().unwrap(),
            f.to_str().unwrap(),
            "--plot",
            p,
        ],
        &png,
        &["word.csv"],
    );

    // Missing recording, missing and garbage model.
    fails(
        &[
            "eval",
            "--model",
            m,
            d.join("nope.csv").to_str().unwrap(),
            "--plot",
            p,
        ],
        &png,
        &["nope.csv"],
    );
    let g = good.to_str().unwrap();
    fails(
        &[
            "eval",
            "--model",
            d.join("none.onnx").to_str().unwrap(),
            g,
            "--plot",
            p,
        ],
        &png,
        &["none.onnx"],
    );
    let junk = d.join("junk.onnx");
    std::fs::write(&junk, b"not a model").unwrap();
    fails(
        &["eval", "--model", junk.to_str().unwrap(), g, "--plot", p],
        &png,
        &["junk.onnx"],
    );

    // Bad training data for the baselines.
    fails(
        &[
            "eval",
            "--model",
            m,
            g,
            "--baselines",
            "--train",
            short.to_str().unwrap(),
            "--plot",
            p,
        ],
        &png,
        &["short.csv"],
    );
}
