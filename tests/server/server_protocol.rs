//! The assist server over a real TCP socket: handshake, the three modes, every error code, recordings on
//! disk, and decisions checked against `reference_forward` on the same windows (a real ONNX model built
//! from seeded random weights, run by tract — nothing mocked).

use crate::server_util;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use iart_infer::load_policy;

use iart_data::layout::Resolved;
use iart_data::recording::{read_file, sidecar_path, Sidecar};
use iart_model::{Backend, ModelError, ModelMeta, Policy};
use iart_protocol::{Message, Mode, State, Welcome, VERSION};
use iart_server::models::ModelCache;
use server_util::*;
use tokio::io::AsyncWriteExt;

fn states(n: u32, label: impl Fn(u32) -> u8) -> Vec<State> {
    (0..n).map(|k| st(k, label(k))).collect()
}

#[tokio::test]
async fn welcome_carries_model_metadata() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let (_c, w) = open(srv.addr, "p1", Mode::Assist).await;
    assert_eq!(w.version, VERSION);
    assert_eq!(w.window as usize, fx.meta.window);
    assert_eq!(w.threshold, fx.meta.threshold);
    assert_eq!(w.rate_hz, fx.meta.rate_hz);
    assert!(w.model.starts_with("default@"), "{}", w.model);
    assert!(
        w.session.len() > 16 && w.session.contains('T'),
        "{}",
        w.session
    );
    srv.shutdown().await;
}

#[tokio::test]
async fn assist_mode_decisions_match_reference_forward() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let (mut c, _) = open(srv.addr, "p1", Mode::Assist).await;
    // Labels in assist mode are the shadow key: they must not change anything.
    let sts = states(40, |k| [0, 2, 1][k as usize % 3]);
    let replies = exchange(&mut c, &sts).await;
    let (mut on, mut off) = (0, 0);
    for (k, m) in replies.iter().enumerate() {
        let d = decision(m);
        assert_eq!(d.seq, sts[k].seq);
        match fx.reference(&sts, k) {
            None => {
                assert!(d.p_assist.is_nan(), "seq {k}: p before the window is full");
                assert_eq!((d.assist, d.source), (0, 0), "seq {k}: warm-up");
            }
            Some(p) => {
                assert!(
                    (d.p_assist - p).abs() < 1e-4,
                    "seq {k}: server p {} vs reference {p}",
                    d.p_assist
                );
                assert_eq!(d.source, 1);
                assert_eq!(
                    d.assist,
                    u8::from(d.p_assist > fx.meta.threshold),
                    "seq {k}"
                );
                if d.assist == 1 {
                    on += 1
                } else {
                    off += 1
                }
            }
        }
    }
    assert!(
        on > 5 && off > 5,
        "threshold at the median gives both decisions: on {on}, off {off}"
    );
    srv.shutdown().await;
}

#[tokio::test]
async fn demonstrate_mode_follows_latched_therapist_key() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let (mut c, _) = open(srv.addr, "p1", Mode::Demonstrate).await;
    let labels = [0u8, 0, 2, 0, 0, 0, 1, 0, 0, 2, 2, 0, 1];
    let sts = states(labels.len() as u32, |k| labels[k as usize]);
    let replies = exchange(&mut c, &sts).await;
    let got: Vec<u8> = replies.iter().map(|m| decision(m).assist).collect();
    assert_eq!(got, [0, 0, 1, 1, 1, 1, 0, 0, 0, 1, 1, 1, 0]);
    for (k, m) in replies.iter().enumerate() {
        let d = decision(m);
        assert_eq!(d.source, 2, "therapist decides from the first sample");
        match fx.reference(&sts, k) {
            None => assert!(d.p_assist.is_nan()),
            Some(p) => assert!(
                (d.p_assist - p).abs() < 1e-4,
                "p_assist is reported in demonstrate too"
            ),
        }
    }
    srv.shutdown().await;
}

#[tokio::test]
async fn dagger_override_is_per_sample_from_the_first_sample() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let (mut c, _) = open(srv.addr, "p1", Mode::Dagger).await;
    let labels = [2u8, 0, 1, 0, 0, 0, 2, 2, 0, 1, 0, 0];
    let sts = states(labels.len() as u32, |k| labels[k as usize]);
    let replies = exchange(&mut c, &sts).await;
    for (k, m) in replies.iter().enumerate() {
        let d = decision(m);
        let p = fx.reference(&sts, k);
        let want = match (labels[k], p) {
            (2, _) => (1, 3),
            (1, _) => (0, 3),
            (_, None) => (0, 0),
            (_, Some(_)) => (u8::from(d.p_assist > fx.meta.threshold), 1),
        };
        assert_eq!((d.assist, d.source), want, "seq {k} label {}", labels[k]);
        match p {
            None => assert!(d.p_assist.is_nan()),
            Some(p) => assert!((d.p_assist - p).abs() < 1e-4),
        }
    }
    srv.shutdown().await;
}

#[tokio::test]
async fn ping_pong_before_and_after_hello() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let mut c = connect(srv.addr).await;
    send(&mut c, Message::Ping { nonce: 7 }).await;
    assert_eq!(recv(&mut c).await, Message::Pong { nonce: 7 });
    send(&mut c, Message::Hello(hello("p1", Mode::Assist))).await;
    assert!(matches!(recv(&mut c).await, Message::Welcome(_)));
    send(&mut c, Message::Ping { nonce: 0xdead_beef }).await;
    assert_eq!(recv(&mut c).await, Message::Pong { nonce: 0xdead_beef });
    srv.shutdown().await;
}

#[tokio::test]
async fn bye_ack_and_recording_read_back() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let (mut c, w) = open(srv.addr, "p-07", Mode::Dagger).await;
    let mut sts = states(12, |k| if k == 3 { 2 } else { 0 });
    sts[0].features[4] = f32::INFINITY; // +inf radius is recorded as sent
    sts[1].pos = [f32::NAN, 1.0, 2.0];
    sts[8].seq = 20; // a gap (8..=19 missing)
    for (k, s) in sts.iter_mut().enumerate().skip(9) {
        s.seq = 21 + k as u32 - 9;
    }
    let replies = exchange(&mut c, &sts).await;
    // One invalid STATE in the middle: answered, not recorded.
    let mut bad = st(100, 0);
    bad.features[6] = 0.5;
    send(&mut c, Message::State(bad)).await;
    expect_error(&mut c, 5, false).await;
    send(&mut c, Message::Bye).await;
    let ack = match recv(&mut c).await {
        Message::ByeAck(a) => a,
        other => panic!("expected BYE_ACK, got {other}"),
    };
    assert_eq!(ack.samples, 12);
    assert_eq!(ack.recording, format!("p-07/{}.csv", w.session));
    expect_closed(&mut c).await;

    let csv = fx.data.join(&ack.recording);
    let rec = read_file(&csv).unwrap();
    assert!(!rec.torn_tail);
    assert_eq!(rec.rows.len(), 12);
    for ((row, s), m) in rec.rows.iter().zip(&sts).zip(&replies) {
        let d = decision(m);
        assert_eq!(
            (row.seq, row.label, row.assist, row.source),
            (s.seq, s.label, d.assist, d.source)
        );
        assert_eq!(row.t, s.t);
        for (a, b) in row.features.iter().zip(&s.features) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert!(
            row.p_assist.to_bits() == d.p_assist.to_bits()
                || (row.p_assist.is_nan() && d.p_assist.is_nan())
        );
    }
    assert_eq!(rec.rows[0].features[4], f32::INFINITY);
    assert!(rec.rows[1].pos[0].is_nan());
    let side: Sidecar =
        serde_json::from_str(&std::fs::read_to_string(sidecar_path(&csv)).unwrap()).unwrap();
    assert_eq!(side.session, w.session);
    assert_eq!(
        (
            side.patient.as_str(),
            side.mode.as_str(),
            side.ended.as_str()
        ),
        ("p-07", "dagger", "bye")
    );
    assert_eq!(
        (side.samples, side.seq_gaps, side.protocol_version),
        (12, 1, 1)
    );
    assert_eq!(side.model, w.model);
    assert_eq!(side.extra["rejected_states"], 1);
    assert_eq!(side.extra["skipped_seqs"], 12);
    srv.shutdown().await;
}

#[tokio::test]
async fn error_1_malformed_frames_are_fatal() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    // Unknown type byte, after a valid session start.
    let (mut c, _) = open(srv.addr, "p1", Mode::Assist).await;
    c.get_mut().write_all(&[1, 0, 0, 0, 0x7f]).await.unwrap();
    let e = expect_error(&mut c, 1, true).await;
    assert_eq!(e.seq, 0);
    expect_closed(&mut c).await;
    // Zero length, before HELLO.
    let mut c = connect(srv.addr).await;
    c.get_mut().write_all(&[0, 0, 0, 0]).await.unwrap();
    expect_error(&mut c, 1, true).await;
    expect_closed(&mut c).await;
    // Too long (65537).
    let mut c = connect(srv.addr).await;
    c.get_mut()
        .write_all(&65537u32.to_le_bytes())
        .await
        .unwrap();
    expect_error(&mut c, 1, true).await;
    expect_closed(&mut c).await;
    // A truncated STATE body (valid length header, short payload).
    let (mut c, _) = open(srv.addr, "p1", Mode::Assist).await;
    c.get_mut()
        .write_all(&[3, 0, 0, 0, 0x02, 1, 0])
        .await
        .unwrap();
    expect_error(&mut c, 1, true).await;
    expect_closed(&mut c).await;
    // A server-to-client message sent to the server.
    let mut c = connect(srv.addr).await;
    send(&mut c, Message::Pong { nonce: 1 }).await;
    expect_error(&mut c, 1, true).await;
    expect_closed(&mut c).await;
    // A HELLO with an undefined mode byte.
    let mut c = connect(srv.addr).await;
    let mut h = hello("p1", Mode::Assist);
    h.mode = 3;
    send(&mut c, Message::Hello(h)).await;
    expect_error(&mut c, 1, true).await;
    srv.shutdown().await;
}

#[tokio::test]
async fn error_2_hello_missing_repeated_or_wrong_version() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let mut c = connect(srv.addr).await;
    send(&mut c, Message::State(st(0, 0))).await;
    let e = expect_error(&mut c, 2, true).await;
    assert_eq!(e.seq, 0);
    expect_closed(&mut c).await;

    let mut c = connect(srv.addr).await;
    send(&mut c, Message::Bye).await;
    expect_error(&mut c, 2, true).await;
    expect_closed(&mut c).await;

    let (mut c, _) = open(srv.addr, "p1", Mode::Assist).await;
    send(&mut c, Message::Hello(hello("p1", Mode::Assist))).await;
    expect_error(&mut c, 2, true).await;
    expect_closed(&mut c).await;

    let mut c = connect(srv.addr).await;
    let mut h = hello("p1", Mode::Assist);
    h.version = 2;
    send(&mut c, Message::Hello(h)).await;
    let e = expect_error(&mut c, 2, true).await;
    assert!(e.message.contains("version 2"), "{}", e.message);
    expect_closed(&mut c).await;
    srv.shutdown().await;
}

#[tokio::test]
async fn error_3_bad_patient_ids_touch_no_files() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let before_models = files_under(&fx.models);
    for bad in [
        "../x",
        "",
        &"a".repeat(65),
        "pätient",
        "a/b",
        "..",
        "x.y",
        "a b",
    ] {
        let mut c = connect(srv.addr).await;
        send(&mut c, Message::Hello(hello(bad, Mode::Demonstrate))).await;
        let e = expect_error(&mut c, 3, true).await;
        assert!(e.message.contains("patient"), "{bad:?}: {}", e.message);
        expect_closed(&mut c).await;
    }
    assert!(
        files_under(&fx.data).is_empty(),
        "nothing created in data/: {:?}",
        files_under(&fx.data)
    );
    assert_eq!(files_under(&fx.models), before_models);
    assert!(!fx.dir.path().join("x").exists());
    // 64 characters is fine.
    let (_c, _) = open(srv.addr, &"a".repeat(64), Mode::Demonstrate).await;
    srv.shutdown().await;
}

#[tokio::test]
async fn error_3_unknown_or_unsafe_model_names() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    for name in [
        "nope",
        "../models/default",
        "p1/../../x",
        "/etc/passwd",
        "a/b/c",
    ] {
        let mut c = connect(srv.addr).await;
        let mut h = hello("p1", Mode::Assist);
        h.model = name.into();
        send(&mut c, Message::Hello(h)).await;
        expect_error(&mut c, 3, true).await;
        expect_closed(&mut c).await;
    }
    assert!(files_under(&fx.data).is_empty());
    srv.shutdown().await;
}

#[tokio::test]
async fn error_3_for_a_model_with_nan_weights_and_other_sessions_carry_on() {
    use iart_model::proto::ModelProto;
    use prost::Message as _;
    let fx = fixture();
    let (_, _) = write_model(&fx.models.join("p1/v1.onnx"), 3, 40);
    let mut proto = ModelProto::decode(
        std::fs::read(fx.models.join("p1/v1.onnx"))
            .unwrap()
            .as_slice(),
    )
    .unwrap();
    let r = proto
        .graph
        .as_mut()
        .unwrap()
        .initializer
        .iter_mut()
        .find(|t| t.name == "R")
        .unwrap();
    r.float_data[0] = f32::NAN;
    std::fs::write(fx.models.join("p1/v1.onnx"), proto.encode_to_vec()).unwrap();
    std::fs::write(fx.models.join("p1/current"), "v1.onnx\n").unwrap();
    let srv = start(fx.config()).await;
    let (mut other, _) = open(srv.addr, "p2", Mode::Assist).await;
    for named in ["", "p1/v1"] {
        let mut c = connect(srv.addr).await;
        let mut h = hello("p1", Mode::Assist);
        h.model = named.into();
        send(&mut c, Message::Hello(h)).await;
        let e = expect_error(&mut c, 3, true).await;
        assert!(
            e.message.contains("NaN or infinity"),
            "{named:?}: {}",
            e.message
        );
        expect_closed(&mut c).await;
    }
    assert!(
        !fx.data.join("p1").exists() || files_under(&fx.data.join("p1")).is_empty(),
        "no recording for a refused session"
    );
    let sts = states(8, |_| 0);
    let replies = exchange(&mut other, &sts).await;
    let p = decision(&replies[7]).p_assist;
    assert!(
        (p - fx.reference(&sts, 7).unwrap()).abs() < 1e-4,
        "p2 still served: {p}"
    );
    srv.shutdown().await;
}

#[tokio::test]
async fn model_selection_current_named_and_missing_default() {
    let fx = fixture();
    // p1 has a current model v2 with different weights; p2 falls back to the default.
    let (w2, m2) = write_model(&fx.models.join("p1/v2.onnx"), 7, 40);
    std::fs::write(fx.models.join("p1/current"), "v2.onnx\n").unwrap();
    let srv = start(fx.config()).await;
    let (_c, w) = open(srv.addr, "p2", Mode::Assist).await;
    assert!(w.model.starts_with("default@"));
    let (mut c, w) = open(srv.addr, "p1", Mode::Assist).await;
    assert!(w.model.starts_with("v2@"), "{}", w.model);
    let sts = states(8, |_| 0);
    let replies = exchange(&mut c, &sts).await;
    let win = window_at(&sts, 7, &m2).unwrap();
    let p = iart_model::reference_forward(&w2, &m2, &win);
    assert!(
        (decision(&replies[7]).p_assist - p).abs() < 1e-4,
        "p1's current model serves p1"
    );
    // Asking by name.
    let mut c = connect(srv.addr).await;
    let mut h = hello("p9", Mode::Assist);
    h.model = "p1/v2".into();
    send(&mut c, Message::Hello(h)).await;
    assert!(matches!(recv(&mut c).await, Message::Welcome(w) if w.model.starts_with("v2@")));
    srv.shutdown().await;

    // Without a default model file: the default built into the binary serves (the shipped model,
    // whose id is its file's sha), and the sidecar says so.
    std::fs::remove_file(fx.models.join("default.onnx")).unwrap();
    let srv = start(fx.config()).await;
    let shipped = load_policy(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/default.onnx"),
        Backend::Tract,
    )
    .unwrap();
    for requested in ["", "default"] {
        let mut c = connect(srv.addr).await;
        let mut h = hello("p2", Mode::Assist);
        h.model = requested.into();
        send(&mut c, Message::Hello(h)).await;
        let Message::Welcome(w) = recv(&mut c).await else {
            panic!("no WELCOME for {requested:?}")
        };
        assert_eq!(w.model, shipped.id(), "{requested:?}");
        assert_eq!(w.window as usize, shipped.meta().window);
        send(&mut c, Message::Bye).await;
        assert!(matches!(recv(&mut c).await, Message::ByeAck(_)));
        let side: Sidecar = serde_json::from_str(
            &std::fs::read_to_string(fx.data.join(format!("p2/{}.json", w.session))).unwrap(),
        )
        .unwrap();
        assert_eq!(side.model, shipped.id());
    }
    let (_c, w) = open(srv.addr, "p1", Mode::Assist).await;
    assert!(w.model.starts_with("v2@"));
    srv.shutdown().await;

    // `--no-embedded-default`: refused with a message that says so, and nothing invented.
    let mut cfg = fx.config();
    cfg.embedded_default = false;
    let srv = start(cfg).await;
    let mut c = connect(srv.addr).await;
    send(&mut c, Message::Hello(hello("p2", Mode::Demonstrate))).await;
    let e = expect_error(&mut c, 3, true).await;
    assert!(e.message.contains("no default model"), "{}", e.message);
    let (_c, w) = open(srv.addr, "p1", Mode::Assist).await;
    assert!(w.model.starts_with("v2@"));
    srv.shutdown().await;
}

#[tokio::test]
async fn error_4_token_mismatch() {
    let fx = fixture();
    let mut cfg = fx.config();
    cfg.token = Some("s3cret".into());
    let srv = start(cfg).await;
    for t in ["", "s3cre", "s3cret!", "S3CRET"] {
        let mut c = connect(srv.addr).await;
        let mut h = hello("p1", Mode::Assist);
        h.token = t.into();
        send(&mut c, Message::Hello(h)).await;
        expect_error(&mut c, 4, true).await;
        expect_closed(&mut c).await;
    }
    // Auth is checked before the patient id, so a bad token with a bad patient is still 4.
    let mut c = connect(srv.addr).await;
    send(&mut c, Message::Hello(hello("../x", Mode::Assist))).await;
    expect_error(&mut c, 4, true).await;
    let mut c = connect(srv.addr).await;
    let mut h = hello("p1", Mode::Assist);
    h.token = "s3cret".into();
    send(&mut c, Message::Hello(h)).await;
    assert!(matches!(recv(&mut c).await, Message::Welcome(_)));
    srv.shutdown().await;
}

#[tokio::test]
async fn wrong_tokens_slow_down_the_next_hello_from_that_address() {
    use iart_core::auth::FIRST;
    let fx = fixture();
    let mut cfg = fx.config();
    cfg.token = Some("s3cret".into());
    let srv = start(cfg).await;
    let try_once = |token: &'static str| {
        let addr = srv.addr;
        async move {
            let mut c = connect(addr).await;
            let mut h = hello("p1", Mode::Assist);
            h.token = token.into();
            send(&mut c, Message::Hello(h)).await;
            recv(&mut c).await
        }
    };
    for _ in 0..2 {
        assert!(matches!(try_once("guess").await, Message::Error(e) if e.code == 4));
    }
    // Two failures: the next HELLO from this address waits 2 × FIRST after the second.
    let t = std::time::Instant::now();
    assert!(matches!(try_once("s3cret").await, Message::Welcome(_)));
    let waited = t.elapsed();
    assert!(
        waited >= FIRST * 2 - Duration::from_millis(50),
        "{waited:?}"
    );
    // (That the right token clears the record, and that other addresses are not slowed, is pinned by
    // `iart_server::backoff`'s unit tests, which need no clock.)
    srv.shutdown().await;
}

#[tokio::test]
async fn error_5_invalid_states_are_non_fatal_and_not_windowed() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let (mut c, _) = open(srv.addr, "p1", Mode::Assist).await;
    let good = states(12, |_| 0);
    let mut cases: Vec<State> = Vec::new();
    for f in 0..7 {
        let mut s = good[0];
        s.features[f] = f32::NAN;
        cases.push(s);
    }
    let mut s = good[0];
    s.features[4] = f32::NEG_INFINITY;
    cases.push(s);
    let mut s = good[0];
    s.features[5] = f32::INFINITY;
    cases.push(s);
    let mut s = good[0];
    s.features[6] = 2.0;
    cases.push(s);
    let mut s = good[0];
    s.label = 3;
    cases.push(s);
    let mut s = good[0];
    s.t = f64::INFINITY;
    cases.push(s);
    // Interleave: a bad one (with the seq the next good one will use) before every good one.
    let mut replies = Vec::new();
    for (k, g) in good.iter().enumerate() {
        if let Some(b) = cases.get(k) {
            send(&mut c, Message::State(State { seq: g.seq, ..*b })).await;
            let e = expect_error(&mut c, 5, false).await;
            assert_eq!(e.seq, g.seq);
        }
        send(&mut c, Message::State(*g)).await;
        replies.push(recv(&mut c).await);
    }
    // The good ones decide exactly as if the bad ones had never been sent.
    for (k, m) in replies.iter().enumerate() {
        let d = decision(m);
        match fx.reference(&good, k) {
            None => assert!(d.p_assist.is_nan()),
            Some(p) => assert!((d.p_assist - p).abs() < 1e-4, "seq {k}"),
        }
    }
    // rc = +inf and NaN positions are valid.
    let mut s = st(12, 0);
    s.features[4] = f32::INFINITY;
    s.pos = [f32::NAN; 3];
    send(&mut c, Message::State(s)).await;
    assert!(matches!(recv(&mut c).await, Message::Decision(_)));
    srv.shutdown().await;
}

#[tokio::test]
async fn error_6_seq_repeat_or_decrease() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let (mut c, _) = open(srv.addr, "p1", Mode::Demonstrate).await;
    for seq in [10, 11] {
        send(&mut c, Message::State(st(seq, 0))).await;
        assert!(matches!(recv(&mut c).await, Message::Decision(d) if d.seq == seq));
    }
    for seq in [11, 5, 0] {
        send(&mut c, Message::State(st(seq, 2))).await;
        let e = expect_error(&mut c, 6, false).await;
        assert_eq!(e.seq, seq);
    }
    // The rejected label-2 states did not switch the therapist on.
    send(&mut c, Message::State(st(15, 0))).await;
    let d = decision(&recv(&mut c).await);
    assert_eq!((d.seq, d.assist, d.source), (15, 0, 2));
    srv.shutdown().await;
}

#[tokio::test]
async fn error_7_beyond_max_sessions() {
    let fx = fixture();
    let mut cfg = fx.config();
    cfg.max_sessions = 2;
    let srv = start(cfg).await;
    let (mut a, _) = open(srv.addr, "p1", Mode::Assist).await;
    let (_b, _) = open(srv.addr, "p2", Mode::Assist).await;
    let mut c = connect(srv.addr).await;
    send(&mut c, Message::Hello(hello("p3", Mode::Assist))).await;
    expect_error(&mut c, 7, true).await;
    expect_closed(&mut c).await;
    // The open sessions are unaffected; closing one frees a slot.
    let replies = exchange(&mut a, &states(3, |_| 0)).await;
    assert_eq!(replies.len(), 3);
    send(&mut a, Message::Bye).await;
    assert!(matches!(recv(&mut a).await, Message::ByeAck(_)));
    expect_closed(&mut a).await;
    let mut ok = false;
    for _ in 0..50 {
        let mut c = connect(srv.addr).await;
        send(&mut c, Message::Hello(hello("p3", Mode::Assist))).await;
        if matches!(recv(&mut c).await, Message::Welcome(_)) {
            ok = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(ok, "a slot frees up after BYE");
    srv.shutdown().await;
}

/// A real tract policy with a fault switch: while `fail` is set, `predict` returns the model error a
/// broken backend would. This is fault injection around the real model, not a stand-in for it.
struct FaultSwitch {
    real: Arc<dyn Policy>,
    fail: Arc<AtomicBool>,
}

impl Policy for FaultSwitch {
    fn meta(&self) -> &ModelMeta {
        self.real.meta()
    }
    fn id(&self) -> &str {
        self.real.id()
    }
    fn backend(&self) -> Backend {
        self.real.backend()
    }
    fn predict(&self, windows: &[f32]) -> Result<Vec<f32>, ModelError> {
        if self.fail.load(Ordering::SeqCst) {
            return Err(ModelError::Backend {
                path: "default.onnx".into(),
                backend: Backend::Tract,
                message: "injected fault".into(),
            });
        }
        self.real.predict(windows)
    }
}

#[tokio::test]
async fn error_8_model_failure_is_non_fatal() {
    let fx = fixture();
    let cfg = fx.config();
    let path = fx.models.join("default.onnx");
    let fail = Arc::new(AtomicBool::new(false));
    let real = load_policy(&path, Backend::Tract).unwrap();
    let cache = ModelCache::for_config(&cfg);
    let resolved = Resolved::file(path, "default.onnx");
    cache
        .insert(
            resolved,
            Arc::new(FaultSwitch {
                real,
                fail: fail.clone(),
            }),
        )
        .await
        .unwrap();
    let srv = start_with(cfg, cache).await;
    let (mut c, w) = open(srv.addr, "p1", Mode::Assist).await;
    let sts = states(10, |_| 0);
    let first = exchange(&mut c, &sts[..6]).await;
    assert_eq!(decision(&first[5]).source, 1);
    fail.store(true, Ordering::SeqCst);
    send(&mut c, Message::State(sts[6])).await;
    let e = expect_error(&mut c, 8, false).await;
    assert_eq!(e.seq, 6);
    assert!(e.message.contains("injected fault"), "{}", e.message);
    fail.store(false, Ordering::SeqCst);
    let rest = exchange(&mut c, &sts[7..]).await;
    for (i, m) in rest.iter().enumerate() {
        let k = 7 + i;
        let p = fx.reference(&sts, k).unwrap();
        assert!(
            (decision(m).p_assist - p).abs() < 1e-4,
            "the failed STATE stayed in the window (seq {k})"
        );
    }
    send(&mut c, Message::Bye).await;
    let ack = match recv(&mut c).await {
        Message::ByeAck(a) => a,
        other => panic!("{other}"),
    };
    assert_eq!(
        ack.samples, 10,
        "the STATE answered with ERROR 8 is still recorded"
    );
    let rec = read_file(&fx.data.join(&ack.recording)).unwrap();
    assert!(rec.rows[6].p_assist.is_nan() && rec.rows[6].source == 0);
    let side: Sidecar = serde_json::from_str(
        &std::fs::read_to_string(fx.data.join(format!("p1/{}.json", w.session))).unwrap(),
    )
    .unwrap();
    assert_eq!(side.extra["model_failures"], 1);
    srv.shutdown().await;
}

#[tokio::test]
async fn error_9_storage_failure_is_fatal() {
    let fx = fixture();
    std::fs::create_dir_all(&fx.data).unwrap();
    std::fs::write(
        fx.data.join("p1"),
        b"a file where the patient directory should be",
    )
    .unwrap();
    let srv = start(fx.config()).await;
    let mut c = connect(srv.addr).await;
    send(&mut c, Message::Hello(hello("p1", Mode::Demonstrate))).await;
    let e = expect_error(&mut c, 9, true).await;
    assert!(e.message.contains("p1"), "{}", e.message);
    expect_closed(&mut c).await;
    // Other patients still work.
    let (mut c, _) = open(srv.addr, "p2", Mode::Demonstrate).await;
    assert_eq!(exchange(&mut c, &states(2, |_| 0)).await.len(), 2);
    srv.shutdown().await;
}

#[tokio::test]
async fn idle_connections_are_closed_and_recorded() {
    let fx = fixture();
    let mut cfg = fx.config();
    cfg.idle_timeout = Duration::from_millis(300);
    let srv = start(cfg).await;
    // Before HELLO.
    let mut c = connect(srv.addr).await;
    let t0 = std::time::Instant::now();
    expect_closed(&mut c).await;
    assert!(t0.elapsed() >= Duration::from_millis(250));
    // In a session: traffic keeps it open, silence closes it.
    let (mut c, w) = open(srv.addr, "p1", Mode::Demonstrate).await;
    for k in 0..4 {
        tokio::time::sleep(Duration::from_millis(150)).await;
        send(&mut c, Message::State(st(k, 0))).await;
        assert!(matches!(recv(&mut c).await, Message::Decision(_)));
    }
    expect_closed(&mut c).await;
    let side = fx.data.join(format!("p1/{}.json", w.session));
    assert!(
        eventually(|| std::fs::read_to_string(&side).is_ok_and(|t| t.contains("\"idle\""))).await,
        "sidecar says idle"
    );
    assert_eq!(
        read_file(&side.with_extension("csv")).unwrap().rows.len(),
        4
    );
    srv.shutdown().await;
}

#[tokio::test]
async fn disconnect_without_bye_closes_the_recording() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let (mut c, w) = open(srv.addr, "p1", Mode::Assist).await;
    exchange(&mut c, &states(7, |_| 0)).await;
    drop(c);
    let side = fx.data.join(format!("p1/{}.json", w.session));
    assert!(
        eventually(|| std::fs::read_to_string(&side).is_ok_and(|t| t.contains("\"disconnect\"")))
            .await
    );
    let s: Sidecar = serde_json::from_str(&std::fs::read_to_string(&side).unwrap()).unwrap();
    assert_eq!(s.samples, 7);
    assert_eq!(
        read_file(&side.with_extension("csv")).unwrap().rows.len(),
        7
    );
    srv.shutdown().await;
}

#[tokio::test]
async fn rows_are_flushed_while_the_session_is_open() {
    let fx = fixture();
    let srv = start(fx.config()).await; // flush interval 100 ms in tests
    let (mut c, w) = open(srv.addr, "p1", Mode::Demonstrate).await;
    exchange(&mut c, &states(5, |_| 0)).await;
    let csv = fx.data.join(format!("p1/{}.csv", w.session));
    assert!(eventually(|| read_file(&csv).is_ok_and(|r| r.rows.len() == 5)).await);
    srv.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_misbehaving_session_does_not_disturb_another() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let (mut good, _) = open(srv.addr, "good", Mode::Assist).await;
    let sts = states(30, |_| 0);
    let addr = srv.addr;
    let bad = tokio::spawn(async move {
        for round in 0..5u32 {
            let (mut c, _) = open(addr, "bad", Mode::Dagger).await;
            send(&mut c, Message::State(st(0, 0))).await;
            let _ = recv(&mut c).await;
            match round % 3 {
                0 => c
                    .get_mut()
                    .write_all(b"\xff\xff\xff\xffgarbage garbage")
                    .await
                    .unwrap(),
                1 => send(&mut c, Message::Hello(hello("bad", Mode::Assist))).await,
                _ => c
                    .get_mut()
                    .write_all(&[3, 0, 0, 0, 0x02, 1, 2])
                    .await
                    .unwrap(),
            }
            let e = match recv(&mut c).await {
                Message::Error(e) => e,
                other => panic!("{other}"),
            };
            assert!(e.fatal == 1 && (e.code == 1 || e.code == 2), "{e:?}");
            expect_closed(&mut c).await;
        }
    });
    let replies = exchange(&mut good, &sts).await;
    for (k, m) in replies.iter().enumerate() {
        let d = decision(m);
        assert_eq!(d.seq, k as u32);
        if let Some(p) = fx.reference(&sts, k) {
            assert!((d.p_assist - p).abs() < 1e-4, "seq {k}");
        }
    }
    bad.await.unwrap();
    srv.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_sessions_are_batched_and_each_matches_the_reference() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let meta = fx.meta.clone();
    let weights = fx.weights.clone();
    let mut tasks = Vec::new();
    for s in 0..16usize {
        let (addr, meta, weights) = (srv.addr, meta.clone(), weights.clone());
        tasks.push(tokio::spawn(async move {
            let (mut c, _) = open(addr, &format!("c{s}"), Mode::Assist).await;
            let sts: Vec<State> = (0..20)
                .map(|k| State {
                    label: 0,
                    ..iart::harness::load::synthetic_state(s, k, 30.0)
                })
                .collect();
            let replies = exchange(&mut c, &sts).await;
            for (k, m) in replies.iter().enumerate() {
                if let Some(w) = window_at(&sts, k, &meta) {
                    let p = iart_model::reference_forward(&weights, &meta, &w);
                    assert!(
                        (decision(m).p_assist - p).abs() < 1e-4,
                        "session {s} seq {k}"
                    );
                }
            }
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    srv.shutdown().await;
}

/// Opens a demonstrate session for `patient` on a socket with a 1 KiB receive buffer, then writes
/// STATEs as fast as the socket takes them and never reads: every STATE after the first repeats its
/// seq, so each is answered at once with a non-fatal ERROR 6 (no inference) and the replies pile up.
/// Resolves when the server closes the connection (a write fails) or after `give_up`.
async fn never_read(
    addr: std::net::SocketAddr,
    patient: &str,
    give_up: Duration,
) -> (Welcome, Option<Duration>) {
    let sock = tokio::net::TcpSocket::new_v4().unwrap();
    sock.set_recv_buffer_size(1024).unwrap();
    let mut c: Conn = tokio_util::codec::Framed::new(
        Box::new(sock.connect(addr).await.unwrap()),
        iart_protocol::IartCodec::new(),
    );
    send(&mut c, Message::Hello(hello(patient, Mode::Demonstrate))).await;
    let Message::Welcome(w) = recv(&mut c).await else {
        panic!("no WELCOME")
    };
    let t0 = std::time::Instant::now();
    loop {
        let left = give_up.saturating_sub(t0.elapsed());
        if left.is_zero() {
            return (w, None);
        }
        match tokio::time::timeout(
            left,
            futures::SinkExt::send(&mut c, Message::State(st(0, 0))),
        )
        .await
        {
            Ok(Ok(())) => {}
            Ok(Err(_)) => return (w, Some(t0.elapsed())),
            Err(_) => return (w, None),
        }
    }
}

#[tokio::test]
async fn a_peer_that_never_reads_is_closed_and_its_recording_ends_idle() {
    let fx = fixture();
    let mut cfg = fx.config();
    cfg.idle_timeout = Duration::from_millis(500);
    let srv = start(cfg).await;
    let (w, closed) = never_read(srv.addr, "stuck", Duration::from_secs(20)).await;
    assert!(closed.is_some(), "the connection was still open after 20 s");
    let side = fx.data.join(format!("stuck/{}.json", w.session));
    assert!(
        eventually(|| std::fs::read_to_string(&side).is_ok_and(|t| t.contains("\"idle\""))).await,
        "sidecar says idle: {:?}",
        std::fs::read_to_string(&side)
    );
    // The slot is free again: other sessions are served.
    let (mut c, _) = open(srv.addr, "p2", Mode::Demonstrate).await;
    assert_eq!(exchange(&mut c, &states(3, |_| 0)).await.len(), 3);
    srv.shutdown().await;
}

#[tokio::test]
async fn shutdown_finishes_while_a_peer_never_reads() {
    let fx = fixture();
    let mut cfg = fx.config();
    cfg.idle_timeout = Duration::from_secs(60);
    let srv = start(cfg).await;
    let addr = srv.addr;
    let stuck =
        tokio::spawn(async move { never_read(addr, "stuck", Duration::from_secs(30)).await });
    // Let its socket fill up, then shut down: `shutdown` panics if the server takes over 10 s.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    srv.shutdown().await;
    let (w, closed) = stuck.await.unwrap();
    assert!(
        closed.is_some(),
        "the stuck peer was closed by the shutdown"
    );
    let side = fx.data.join(format!("stuck/{}.json", w.session));
    assert!(std::fs::read_to_string(&side)
        .unwrap()
        .contains("\"shutdown\""));
}

#[tokio::test]
async fn pings_before_hello_do_not_hold_a_connection_past_the_hello_deadline() {
    let fx = fixture();
    let mut cfg = fx.config();
    cfg.idle_timeout = Duration::from_secs(5);
    cfg.hello_timeout = Duration::from_millis(400);
    let srv = start(cfg).await;
    let mut c = connect(srv.addr).await;
    let t0 = std::time::Instant::now();
    let mut nonce = 0;
    let closed_after = loop {
        nonce += 1;
        if futures::SinkExt::send(&mut c, Message::Ping { nonce })
            .await
            .is_err()
        {
            break t0.elapsed();
        }
        match recv_opt(&mut c).await {
            Some(Message::Pong { nonce: n }) => assert_eq!(n, nonce),
            Some(other) => panic!("expected PONG, got {other}"),
            None => break t0.elapsed(),
        }
        assert!(
            t0.elapsed() < Duration::from_secs(3),
            "PINGs kept the connection open"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(
        closed_after >= Duration::from_millis(350),
        "{closed_after:?}"
    );
    // HELLO within the deadline opens a session that then lives by the idle timeout.
    let (mut c, _) = open(srv.addr, "p1", Mode::Demonstrate).await;
    tokio::time::sleep(Duration::from_millis(600)).await;
    assert_eq!(exchange(&mut c, &states(2, |_| 0)).await.len(), 2);
    srv.shutdown().await;
}
