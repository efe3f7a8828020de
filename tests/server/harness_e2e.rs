//! The harness against a real in-process assist server: `replay` streams a recording and gets back exactly
//! the decisions the server itself recorded; `load` runs concurrent 30 Hz sessions with no missing reply.

use crate::server_util;

use std::time::Duration;

use iart::harness::{load, replay_file, LoadOptions, ReplayOptions, Speed};
use iart_data::recording::{read_file, write_file, Row};
use iart_protocol::Mode;
use server_util::*;

fn input_rows(n: u32) -> Vec<Row> {
    (0..n)
        .map(|k| {
            let s = st(
                k,
                match k {
                    3 => 2,
                    12 => 1,
                    20 => 2,
                    _ => 0,
                },
            );
            Row::of_state(&s)
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_writes_the_servers_decisions() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let input = fx.dir.path().join("in.csv");
    let rows = input_rows(30);
    write_file(&input, &rows).unwrap();
    for (mode, speed) in [
        (Mode::Assist, Speed::Max),
        (Mode::Demonstrate, Speed::Factor(10.0)),
    ] {
        let out = fx.dir.path().join(format!("out-{mode}.csv"));
        let opts = ReplayOptions {
            addr: srv.addr.to_string(),
            tls: None,
            mode,
            speed,
            patient: "rp".into(),
            model: String::new(),
            token: String::new(),
            out: Some(out.clone()),
            reconnect_budget: None,
        };
        let report = replay_file(&input, &opts).await.unwrap();
        assert_eq!(report.sent, 30);
        assert!(report.errors.is_empty(), "{:?}", report.errors);
        let ack = report.bye.as_ref().expect("BYE_ACK");
        assert_eq!(ack.samples, 30);
        let written = read_file(&out).unwrap().rows;
        let server_side = read_file(&fx.data.join(&ack.recording)).unwrap().rows;
        assert_eq!(written.len(), 30);
        for (k, (w, s)) in written.iter().zip(&server_side).enumerate() {
            assert_eq!(
                (w.seq, w.label, w.assist, w.source),
                (s.seq, s.label, s.assist, s.source),
                "row {k}"
            );
            assert_eq!(
                w.features.map(f32::to_bits),
                rows[k].features.map(f32::to_bits)
            );
            assert!(
                w.p_assist.to_bits() == s.p_assist.to_bits()
                    || (w.p_assist.is_nan() && s.p_assist.is_nan())
            );
            if let Some(p) = fx.reference(
                &rows.iter().map(|r| st(r.seq, r.label)).collect::<Vec<_>>(),
                k,
            ) {
                assert!((w.p_assist - p).abs() < 1e-4);
            }
        }
        if mode == Mode::Demonstrate {
            // The server follows the labels exactly, so agreement over every row is 100 %.
            assert_eq!(report.agreement.compared, 30);
            assert_eq!(report.agreement.agreed, 30);
        } else {
            assert_eq!(report.agreement.compared, 30 - (fx.meta.window as u64 - 1));
        }
    }
    srv.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn load_runs_concurrent_sessions_without_missing_decisions() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let opts = LoadOptions {
        addr: srv.addr.to_string(),
        sessions: 8,
        rate_hz: 30.0,
        seconds: 1.0,
        grace: Duration::from_secs(2),
        ..LoadOptions::default()
    };
    let r = load(&opts).await.unwrap();
    assert_eq!(r.sessions_ok, 8, "{:?}", r.failures);
    assert_eq!(r.sent, 8 * 30);
    assert_eq!(r.decisions, 8 * 30);
    assert_eq!((r.missing, r.errors), (0, 0));
    assert!(r.p50 <= r.p99 && r.p99 <= r.max && r.max > Duration::ZERO);
    assert!(
        r.ping_p50 > Duration::ZERO && r.ping_p50 <= r.ping_p99 && r.ping_p99 < Duration::MAX,
        "PINGs on their own connection are answered"
    );
    assert_eq!(r.stray, 0, "every reply matched its STATE's seq");
    assert!((r.offered_per_sec - 240.0).abs() < 1e-9);
    assert!(r.achieved_per_sec > 0.0 && r.send_lag_p99 < Duration::MAX);
    assert_eq!(r.window as usize, fx.meta.window);
    srv.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn distinct_patients_are_each_served_their_own_model() {
    let fx = fixture();
    for i in 0..3u64 {
        iart::harness::model_util::register_random_model(
            &fx.models,
            &format!("pp{i}"),
            8,
            2,
            30,
            100 + i,
        )
        .unwrap();
    }
    let srv = start(fx.config()).await;
    let opts = LoadOptions {
        addr: srv.addr.to_string(),
        sessions: 3,
        seconds: 1.0,
        patient: "pp".into(),
        distinct_patients: true,
        server_pid: Some(std::process::id()),
        ..LoadOptions::default()
    };
    let r = load(&opts).await.unwrap();
    assert_eq!(r.sessions_ok, 3, "{:?}", r.failures);
    assert_eq!((r.decisions, r.missing, r.stray), (90, 0, 0));
    assert!(r.server_cpu_per_decision.is_some() && r.server_cpu_cores.is_some());
    srv.shutdown().await;
    // Each patient's recording names the model that served it: three patients, three models.
    let mut models = std::collections::BTreeSet::new();
    for i in 0..3 {
        let dir = fx.data.join(format!("pp{i}"));
        let sidecar = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.extension().is_some_and(|x| x == "json"))
            .unwrap_or_else(|| panic!("no sidecar in {}", dir.display()));
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&sidecar).unwrap()).unwrap();
        let model = v["model"].as_str().unwrap().to_string();
        assert!(model.starts_with("v1@"), "{model}");
        models.insert(model);
    }
    assert_eq!(models.len(), 3, "{models:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sessions_waiting_for_the_others_to_open_are_kept_alive_past_the_servers_idle_timeout() {
    // Sixteen patients with models of `iart train`'s shape, loaded one at a time: opening them all
    // takes longer than the server's idle timeout, so without keep-alive PINGs the first sessions would
    // be closed as idle before the run starts.
    let fx = fixture();
    let n = 16usize;
    for i in 0..n {
        iart::harness::model_util::register_random_model(
            &fx.models,
            &format!("ka{i}"),
            80,
            5,
            60,
            300 + i as u64,
        )
        .unwrap();
    }
    let mut cfg = fx.config();
    cfg.idle_timeout = Duration::from_millis(200);
    cfg.load_threads = 1;
    let srv = start(cfg).await;
    let opts = LoadOptions {
        addr: srv.addr.to_string(),
        sessions: n,
        seconds: 1.0,
        patient: "ka".into(),
        distinct_patients: true,
        keepalive: Duration::from_millis(40),
        ..LoadOptions::default()
    };
    let r = load(&opts).await.unwrap();
    assert!(
        r.setup > Duration::from_millis(200),
        "the opening ({:?}) must outlast the idle timeout for this test to mean anything",
        r.setup
    );
    assert_eq!(r.sessions_ok, n, "{:?}", r.failures);
    assert_eq!(r.sent, n as u64 * 30, "every STATE was sent");
    assert_eq!((r.decisions, r.missing, r.stray), (n as u64 * 30, 0, 0));
    srv.shutdown().await;
}

#[tokio::test]
async fn load_reports_refused_sessions() {
    let fx = fixture();
    let mut cfg = fx.config();
    cfg.token = Some("t".into());
    let srv = start(cfg).await;
    let opts = LoadOptions {
        addr: srv.addr.to_string(),
        sessions: 2,
        seconds: 0.2,
        ..LoadOptions::default()
    };
    let r = load(&opts).await.unwrap();
    assert_eq!((r.sessions_ok, r.sessions_failed), (0, 2));
    assert!(r.failures[0].contains("ERROR 4"), "{:?}", r.failures);
    srv.shutdown().await;
}
