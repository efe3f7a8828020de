//! `iart demo` end to end: the real assist server, the real bridge on the simulated device and the harness
//! over TCP, for a few seconds, on a model written from seeded (untrained) weights. The figures the demo
//! reports are recomputed here from the server's own recording, so they cannot agree by construction.

use std::path::{Path, PathBuf};
use std::process::Command;

use clap::Parser;
use iart::demo::{run, DemoArgs, DemoReport};
use iart_data::recording::{read_file, Row};
use iart_model::write_random_model;

#[derive(Parser)]
struct Wrapper {
    #[command(flatten)]
    demo: DemoArgs,
}

fn args(list: &[&str]) -> DemoArgs {
    let mut v = vec!["demo"];
    v.extend_from_slice(list);
    Wrapper::try_parse_from(v).expect("flags parse").demo
}

fn seeded_model(dir: &Path) -> PathBuf {
    let path = dir.join("models").join("seeded.onnx");
    write_random_model(&path, 16, 30, 7).unwrap();
    path
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn is_png(p: &Path) -> bool {
    std::fs::read(p)
        .map(|b| b.starts_with(b"\x89PNG\r\n\x1a\n") && b.len() > 5000)
        .unwrap_or(false)
}

/// Percentage as the summary computes it (null for an empty denominator).
fn pct(a: usize, b: usize) -> Option<f64> {
    (b > 0).then(|| 100.0 * a as f64 / b as f64)
}

fn json_f64(v: &serde_json::Value) -> Option<f64> {
    v.as_f64()
}

fn close(a: Option<f64>, b: Option<f64>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => (a - b).abs() < 1e-9,
        (None, None) => true,
        _ => false,
    }
}

/// Checks the recording against the report and the summary JSON written to disk.
fn check_recording(report: &DemoReport, rows: &[Row]) {
    let played = &report.played;
    assert_eq!(
        rows.len(),
        played.samples.len(),
        "one recorded row per DECISION"
    );
    assert_eq!(
        rows.len() as u32,
        played.bye_ack.samples,
        "BYE_ACK counts the same rows"
    );
    assert!(
        rows.len() >= 60,
        "3 s at 30 Hz should give ~90 decisions, got {}",
        rows.len()
    );
    for (r, s) in rows.iter().zip(&played.samples) {
        // What the harness sent and was answered is the row the server recorded (the shadow label as
        // 2 on / 1 off), field for field.
        let h = &s.row;
        assert_eq!(
            (r.seq, r.label, r.assist, r.source),
            (h.seq, h.label, h.assist, h.source)
        );
        assert_eq!(r.features.map(f32::to_bits), h.features.map(f32::to_bits));
        assert_eq!(r.p_assist.to_bits(), h.p_assist.to_bits(), "seq {}", r.seq);
    }
    assert!(
        rows.windows(2).all(|w| w[1].seq > w[0].seq),
        "seq increases"
    );
    assert!(rows
        .iter()
        .all(|r| r.features[6] == 0.0 || r.features[6] == 1.0));
    // The window (30) fills after 29 warm-up samples; from then on the model decides.
    assert!(rows[..29].iter().all(|r| r.source == 0 && r.assist == 0));
    assert!(rows[29..]
        .iter()
        .all(|r| r.source == 1 && r.p_assist.is_finite()));

    // Agreement, independently, from the recording's label and assist columns.
    let (mut tp, mut fp, mut tn, mut fn_) = (0, 0, 0, 0);
    for r in rows {
        match (r.label == 2, r.assist == 1) {
            (true, true) => tp += 1,
            (false, true) => fp += 1,
            (false, false) => tn += 1,
            (true, false) => fn_ += 1,
        }
    }
    let n = rows.len();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report.summary_json).unwrap()).unwrap();
    let f = &json["figures"];
    let a = &f["agreement"];
    assert_eq!(json["decisions"].as_u64(), Some(n as u64));
    assert_eq!(a["confusion"]["tp"].as_u64(), Some(tp as u64));
    assert_eq!(a["confusion"]["fn"].as_u64(), Some(fn_ as u64));
    assert!(
        close(json_f64(&a["accuracy"]), pct(tp + tn, n)),
        "accuracy {:?}",
        a["accuracy"]
    );
    assert!(
        close(json_f64(&a["tpr"]), pct(tp, tp + fn_)),
        "tpr {:?}",
        a["tpr"]
    );
    assert!(
        close(json_f64(&a["tnr"]), pct(tn, tn + fp)),
        "tnr {:?}",
        a["tnr"]
    );
    assert!(close(json_f64(&f["assisted_pct"]), pct(tp + fp, n)));
    assert!(close(json_f64(&f["therapist_pct"]), pct(tp + fn_, n)));

    // Mean error, assisted vs not, from the recording's e column.
    let mean = |pick: &dyn Fn(&Row) -> bool| {
        let v: Vec<f64> = rows
            .iter()
            .filter(|r| pick(r))
            .map(|r| r.features[3] as f64)
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let e = &f["mean_error_mm"];
    let near = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => (a - b).abs() < 1e-6 * a.abs().max(1.0),
        (None, None) => true,
        _ => false,
    };
    assert!(near(json_f64(&e["all"]), mean(&|_| true)));
    assert!(near(json_f64(&e["assisted"]), mean(&|r| r.assist == 1)));
    assert!(near(json_f64(&e["unassisted"]), mean(&|r| r.assist == 0)));

    // The simulated hand really moved along the curve: the cursor covered tens of mm.
    let path: f64 = rows
        .windows(2)
        .map(|w| {
            let d: f64 = (0..3)
                .map(|i| (w[1].pos[i] - w[0].pos[i]) as f64)
                .map(|x| x * x)
                .sum();
            d.sqrt()
        })
        .sum();
    assert!(path > 30.0, "cursor moved only {path:.1} mm in 3 s");
    let lat = f["latency"]["p50_ms"].as_f64().unwrap();
    assert!(lat > 0.0 && lat.is_finite());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn demo_runs_end_to_end_and_its_figures_match_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let model = seeded_model(dir.path());
    let out = dir.path().join("demo_out");
    let opts = args(&[
        "--model",
        s(&model),
        "--out",
        s(&out),
        "--seconds",
        "3",
        "--curve",
        "sinusoid",
        "--subject",
        "7",
    ])
    .options()
    .unwrap();
    let report = run(&opts).await.expect("demo runs");

    assert!(is_png(&out.join("path.png")), "path.png written");
    assert_eq!(report.summary_json, out.join("summary.json"));
    let csv = report
        .recording
        .clone()
        .expect("in-process server recording");
    assert!(
        csv.starts_with(out.join("data").join("demo")),
        "recording under --out/data: {}",
        csv.display()
    );
    let rec = read_file(&csv).unwrap();
    assert!(!rec.torn_tail);
    check_recording(&report, &rec.rows);
    assert!(
        report.summary.model.starts_with("seeded"),
        "served the given model: {}",
        report.summary.model
    );
    assert_eq!(report.summary.device, "sim");
    assert!(
        report.summary.servo.unwrap().ticks > 2500,
        "the servo ran at 1 kHz for the run"
    );
    let text = report.text();
    for needle in [
        "time assisted",
        "accuracy",
        "TPR",
        "TNR",
        "mean error",
        "p50",
        "p99",
    ] {
        assert!(
            text.contains(needle),
            "summary text lacks {needle:?}:\n{text}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn demo_drives_external_server_and_bridge() {
    let dir = tempfile::tempdir().unwrap();
    let model = seeded_model(dir.path());
    let data = dir.path().join("server_data");

    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let server_addr = listener.local_addr().unwrap().to_string();
    let cfg = iart_server::ServerConfig {
        models_dir: model.parent().unwrap().to_path_buf(),
        data_dir: data.clone(),
        ..Default::default()
    };
    let (stop_server, server_stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(iart_server::run(listener, cfg, async move {
        let _ = server_stopped.await;
    }));

    let sim = iart_bridge::device::sim::SimConfig::preset(3, "circle", 11).unwrap();
    let runner = iart_bridge::Runner::start(
        iart_bridge::DeviceSpec::Sim(sim),
        iart_bridge::RunnerConfig::default(),
    )
    .unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let bridge_addr = listener.local_addr().unwrap().to_string();
    let bcfg = iart_bridge::server::ServerConfig::for_runner(&runner);
    let (stop_bridge, bridge_stopped) = tokio::sync::oneshot::channel::<()>();
    let bridge = tokio::spawn(iart_bridge::server::run(
        listener,
        runner.link(),
        bcfg,
        async move {
            let _ = bridge_stopped.await;
        },
    ));

    let out = dir.path().join("out");
    let opts = args(&[
        "--server-addr",
        &server_addr,
        "--server-model",
        "seeded",
        "--bridge-addr",
        &bridge_addr,
        "--out",
        s(&out),
        "--seconds",
        "3",
        "--curve",
        "circle",
        "--patient",
        "ext01",
    ])
    .options()
    .unwrap();
    let report = run(&opts)
        .await
        .expect("demo runs against external processes");
    assert_eq!(report.summary.server, server_addr);
    assert_eq!(report.summary.bridge, bridge_addr);
    assert_eq!(report.summary.subject, None);
    assert!(report.recording.is_none());

    let _ = stop_server.send(());
    let _ = stop_bridge.send(());
    server.await.unwrap().unwrap();
    bridge.await.unwrap().unwrap();
    drop(runner);

    let csv = data.join(&report.played.bye_ack.recording);
    assert!(csv.starts_with(data.join("ext01")));
    check_recording(&report, &read_file(&csv).unwrap().rows);
    assert!(is_png(&out.join("path.png")));
}

#[test]
fn missing_model_is_refused_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope").join("model.onnx");
    let out = dir.path().join("out");
    let err = args(&["--model", s(&missing), "--out", s(&out)])
        .options()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(s(&missing)) && err.contains("never invents weights"),
        "{err}"
    );
    assert!(
        !out.exists(),
        "nothing is written when the model is missing"
    );
}

#[test]
fn the_demo_runs_from_a_folder_without_models_on_the_built_in_default() {
    let dir = tempfile::tempdir().unwrap();
    let outcome = Command::new(env!("CARGO_BIN_EXE_iart"))
        .args(["demo", "--seconds", "1", "--out", "o"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&outcome.stdout),
        String::from_utf8_lossy(&outcome.stderr),
    );
    assert!(outcome.status.success(), "{stderr}");
    assert!(stderr.contains("built into this binary"), "{stderr}");
    let shipped = iart_infer::load_policy(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/default.onnx"),
        iart_model::Backend::Tract,
    )
    .unwrap();
    assert!(
        stdout.contains(shipped.id()),
        "the report names the model: {stdout}"
    );
    assert!(dir.path().join("o").is_dir());
    assert!(
        !dir.path().join("models").exists(),
        "nothing written into models/"
    );
}

#[test]
fn bad_flags_are_refused_naming_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let model = seeded_model(dir.path());
    for (flags, needle) in [
        (vec!["--seconds", "0"], "--seconds"),
        (vec!["--seconds", "NaN"], "--seconds"),
        (vec!["--subject", "12"], "--subject 12"),
        (vec!["--therapist", "nobody"], "--therapist"),
        (vec!["--reach-mm=-1"], "--reach-mm"),
        (vec!["--curve", "no-such-curve"], "no-such-curve"),
    ] {
        let mut f = vec!["--model", s(&model)];
        f.extend(flags);
        let err = format!("{:#}", args(&f).options().unwrap_err());
        assert!(err.contains(needle), "{f:?}: {err}");
    }
    let csv = dir.path().join("bad.csv");
    std::fs::write(&csv, "x,y,z\n0,0,0\n1,oops,0\n").unwrap();
    let err = format!(
        "{:#}",
        args(&["--model", s(&model), "--curve-file", s(&csv)])
            .options()
            .unwrap_err()
    );
    assert!(err.contains("bad.csv"), "{err}");
}
