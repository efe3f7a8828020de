//! Writes the golden vectors in `protocol/vectors/` (one JSON file per message type plus `invalid.json`)
//! from the cases listed here; run it with `cargo run -p iart-protocol --example gen_vectors` after a
//! deliberate format change, then review the diff. The committed tests re-check the files independently.

use std::path::Path;

use iart_protocol::*;
use serde_json::{json, Value};

fn f32v(x: f32) -> Value {
    if x.is_nan() {
        json!("NaN")
    } else if x == f32::INFINITY {
        json!("inf")
    } else if x == f32::NEG_INFINITY {
        json!("-inf")
    } else {
        // Widened to f64: the printed decimal parses back (as f64, then narrowed) to exactly `x`.
        json!(x as f64)
    }
}

fn f64v(x: f64) -> Value {
    if x.is_nan() {
        json!("NaN")
    } else if x == f64::INFINITY {
        json!("inf")
    } else if x == f64::NEG_INFINITY {
        json!("-inf")
    } else {
        json!(x)
    }
}

fn arr(xs: &[f32]) -> Value {
    Value::Array(xs.iter().map(|x| f32v(*x)).collect())
}

fn fields(m: &Message) -> Value {
    match m {
        Message::Hello(h) => json!({
            "version": h.version, "client": h.client, "patient": h.patient,
            "mode": h.mode, "model": h.model, "token": h.token,
        }),
        Message::State(s) => json!({
            "seq": s.seq, "t": f64v(s.t), "features": arr(&s.features), "pos": arr(&s.pos), "label": s.label,
        }),
        Message::Bye | Message::Heartbeat => json!({}),
        Message::Ping { nonce } | Message::Pong { nonce } => json!({ "nonce": nonce }),
        Message::Welcome(w) => json!({
            "version": w.version, "session": w.session, "model": w.model, "window": w.window,
            "rate_hz": f32v(w.rate_hz), "threshold": f32v(w.threshold),
        }),
        Message::Decision(d) => json!({
            "seq": d.seq, "p_assist": f32v(d.p_assist), "assist": d.assist, "source": d.source,
        }),
        Message::ByeAck(b) => json!({ "samples": b.samples, "recording": b.recording }),
        Message::Error(e) => json!({
            "code": e.code, "fatal": e.fatal, "seq": e.seq, "message": e.message,
        }),
        Message::BridgeHello(b) => {
            let mut v = json!({
                "version": b.version, "client": b.client, "stream_hz": b.stream_hz,
            });
            if let Some(t) = &b.token {
                v["token"] = json!(t);
            }
            v
        }
        Message::Trajectory(t) => json!({
            "points": Value::Array(t.points.iter().map(|p| arr(p)).collect()),
            "radius": f32v(t.radius),
        }),
        Message::Assist(a) => json!({ "on": a.on, "phase": a.phase }),
        Message::BridgeWelcome(b) => json!({
            "version": b.version, "device": b.device,
            "max_force_n": f32v(b.max_force_n), "servo_hz": f32v(b.servo_hz),
        }),
        Message::DeviceState(d) => json!({
            "t": f64v(d.t), "pos": arr(&d.pos), "vel": arr(&d.vel), "force": arr(&d.force),
            "buttons": d.buttons, "assist_active": d.assist_active, "features": arr(&d.features),
        }),
    }
}

/// A string of exactly `n` bytes mixing 1-, 2-, 3- and 4-byte UTF-8 characters.
fn utf8_of_len(n: usize) -> String {
    let pieces = ["a", "é", "€", "🤖"];
    let mut s = String::new();
    let mut i = 0;
    while s.len() < n {
        let p = pieces[i % pieces.len()];
        if s.len() + p.len() <= n {
            s.push_str(p);
        } else {
            s.push('z');
        }
        i += 1;
    }
    s
}

const NAN_PAYLOAD: f32 = f32::from_bits(0x7fa0_0001); // signalling NaN with a payload
const NEG_NAN: f32 = f32::from_bits(0xffc0_0000);
const NAN64_PAYLOAD: f64 = f64::from_bits(0x7ff8_0000_0000_0001);

fn valid_cases() -> Vec<(&'static str, Vec<(&'static str, Message)>)> {
    let s1024 = utf8_of_len(MAX_STR_LEN);
    let unicode = "Ünïcødé 🤖 客户端 \u{0} \"quote\" \\".to_string();
    let state = |seq, t, features, pos, label| {
        Message::State(State {
            seq,
            t,
            features,
            pos,
            label,
        })
    };
    let dev = |t, pos, vel, force, buttons, assist_active, features| {
        Message::DeviceState(DeviceState {
            t,
            pos,
            vel,
            force,
            buttons,
            assist_active,
            features,
        })
    };
    let n = f32::NAN;
    vec![
        (
            "hello",
            vec![
                (
                    "typical",
                    Message::Hello(Hello {
                        version: 1,
                        client: "unity-task 2022.3".into(),
                        patient: "p01".into(),
                        mode: 0,
                        model: "".into(),
                        token: "".into(),
                    }),
                ),
                (
                    "dagger_with_model_and_token",
                    Message::Hello(Hello {
                        version: 1,
                        client: "harness".into(),
                        patient: "P_07-b".into(),
                        mode: 2,
                        model: "p07/2024-05-01T10-00-00.onnx".into(),
                        token: "s3cr3t".into(),
                    }),
                ),
                (
                    "all_empty_strings",
                    Message::Hello(Hello {
                        version: 1,
                        client: "".into(),
                        patient: "".into(),
                        mode: 1,
                        model: "".into(),
                        token: "".into(),
                    }),
                ),
                (
                    "unicode_client",
                    Message::Hello(Hello {
                        version: 1,
                        client: unicode.clone(),
                        patient: "p01".into(),
                        mode: 1,
                        model: "".into(),
                        token: "".into(),
                    }),
                ),
                (
                    "max_len_strings",
                    Message::Hello(Hello {
                        version: 1,
                        client: s1024.clone(),
                        patient: "a".repeat(MAX_STR_LEN),
                        mode: 0,
                        model: s1024.clone(),
                        token: s1024.clone(),
                    }),
                ),
                (
                    "raw_bad_version_and_mode",
                    Message::Hello(Hello {
                        version: 65535,
                        client: "x".into(),
                        patient: "p01".into(),
                        mode: 255,
                        model: "".into(),
                        token: "".into(),
                    }),
                ),
            ],
        ),
        (
            "state",
            vec![
                (
                    "typical",
                    state(
                        1,
                        0.033_333_333_333_333_33,
                        [1.5, -2.25, 0.125, 2.706_010_6, 120.0, 35.5, 1.0],
                        [10.0, 20.5, -30.25],
                        0,
                    ),
                ),
                (
                    "straight_section_inf_rc",
                    state(
                        42,
                        1.4,
                        [0.0, 0.0, 0.0, 0.0, f32::INFINITY, 0.0, 1.0],
                        [0.0, 0.0, 0.0],
                        2,
                    ),
                ),
                (
                    "nan_pos_returning",
                    state(
                        7,
                        12.5,
                        [0.1, 0.2, 0.3, 0.374_165_73, 50.0, 80.0, 0.0],
                        [n, n, n],
                        1,
                    ),
                ),
                (
                    "non_finite_everywhere",
                    state(
                        u32::MAX,
                        f64::NAN,
                        [f32::NEG_INFINITY, n, f32::INFINITY, n, n, n, n],
                        [f32::INFINITY, f32::NEG_INFINITY, n],
                        255,
                    ),
                ),
                (
                    "nan_payloads_preserved",
                    state(
                        3,
                        NAN64_PAYLOAD,
                        [NAN_PAYLOAD, NEG_NAN, 0.0, 0.0, 0.0, 0.0, 1.0],
                        [NAN_PAYLOAD, 0.0, NEG_NAN],
                        0,
                    ),
                ),
                (
                    "extremes",
                    state(
                        0,
                        -0.0,
                        [
                            -0.0,
                            f32::MAX,
                            f32::MIN,
                            f32::MIN_POSITIVE,
                            f32::from_bits(1),
                            f32::EPSILON,
                            1.0,
                        ],
                        [1e-40, -1e30, 0.1],
                        0,
                    ),
                ),
                ("f64_extremes", state(100, f64::MAX, [0.0; 7], [0.0; 3], 0)),
            ],
        ),
        ("bye", vec![("empty", Message::Bye)]),
        (
            "ping",
            vec![
                ("zero", Message::Ping { nonce: 0 }),
                ("small", Message::Ping { nonce: 1 }),
                ("pattern", Message::Ping { nonce: 0xdead_beef }),
                ("max", Message::Ping { nonce: u32::MAX }),
            ],
        ),
        (
            "welcome",
            vec![
                (
                    "typical",
                    Message::Welcome(Welcome {
                        version: 1,
                        session: "s-000001".into(),
                        model: "default-v1".into(),
                        window: 30,
                        rate_hz: 30.0,
                        threshold: 0.5,
                    }),
                ),
                (
                    "empty_strings",
                    Message::Welcome(Welcome {
                        version: 1,
                        session: "".into(),
                        model: "".into(),
                        window: 0,
                        rate_hz: 0.0,
                        threshold: 0.0,
                    }),
                ),
                (
                    "unicode_and_odd_floats",
                    Message::Welcome(Welcome {
                        version: 1,
                        session: unicode.clone(),
                        model: "modèle-ü".into(),
                        window: 65535,
                        rate_hz: 29.97,
                        threshold: 0.1,
                    }),
                ),
                (
                    "max_len_strings",
                    Message::Welcome(Welcome {
                        version: 2,
                        session: s1024.clone(),
                        model: s1024.clone(),
                        window: 1,
                        rate_hz: f32::INFINITY,
                        threshold: n,
                    }),
                ),
            ],
        ),
        (
            "decision",
            vec![
                (
                    "warm_up",
                    Message::Decision(Decision::new(1, f32::NAN, false, Source::WarmUp)),
                ),
                (
                    "model_on",
                    Message::Decision(Decision::new(31, 0.731_234_5, true, Source::Model)),
                ),
                (
                    "model_off_exact_threshold",
                    Message::Decision(Decision::new(32, 0.5, false, Source::Model)),
                ),
                (
                    "therapist",
                    Message::Decision(Decision::new(5, f32::NAN, true, Source::Therapist)),
                ),
                (
                    "override_max_seq",
                    Message::Decision(Decision::new(u32::MAX, 1.0, false, Source::Override)),
                ),
                (
                    "raw_bytes_out_of_range",
                    Message::Decision(Decision {
                        seq: 9,
                        p_assist: -0.0,
                        assist: 7,
                        source: 200,
                    }),
                ),
            ],
        ),
        (
            "bye_ack",
            vec![
                (
                    "typical",
                    Message::ByeAck(ByeAck {
                        samples: 5400,
                        recording: "p01/2024-05-01T10-00-00_s-000001.csv".into(),
                    }),
                ),
                (
                    "no_samples_empty_path",
                    Message::ByeAck(ByeAck {
                        samples: 0,
                        recording: "".into(),
                    }),
                ),
                (
                    "unicode_path",
                    Message::ByeAck(ByeAck {
                        samples: 1,
                        recording: "patiënt/録音.csv".into(),
                    }),
                ),
                (
                    "max_len_path",
                    Message::ByeAck(ByeAck {
                        samples: u32::MAX,
                        recording: s1024.clone(),
                    }),
                ),
            ],
        ),
        (
            "pong",
            vec![
                ("zero", Message::Pong { nonce: 0 }),
                ("pattern", Message::Pong { nonce: 0x0102_0304 }),
                ("max", Message::Pong { nonce: u32::MAX }),
            ],
        ),
        (
            "error",
            vec![
                (
                    "malformed_fatal",
                    Message::Error(ErrorMsg::new(
                        ErrorCode::Malformed,
                        0,
                        "unknown message type 0x05",
                    )),
                ),
                (
                    "invalid_state_non_fatal",
                    Message::Error(ErrorMsg::new(
                        ErrorCode::InvalidState,
                        42,
                        "is_track must be 0 or 1, got 0.5",
                    )),
                ),
                (
                    "seq_not_increasing",
                    Message::Error(ErrorMsg::new(
                        ErrorCode::SeqNotIncreasing,
                        41,
                        "seq 41 after 42",
                    )),
                ),
                (
                    "unknown_code_empty_message",
                    Message::Error(ErrorMsg {
                        code: 999,
                        fatal: 2,
                        seq: u32::MAX,
                        message: "".into(),
                    }),
                ),
                (
                    "max_len_unicode_message",
                    Message::Error(ErrorMsg::new(ErrorCode::Storage, 0, s1024.clone())),
                ),
            ],
        ),
        (
            "bridge_hello",
            vec![
                (
                    "default_rate",
                    Message::BridgeHello(BridgeHello {
                        version: 1,
                        client: "unity-task".into(),
                        stream_hz: 0,
                        token: None,
                    }),
                ),
                (
                    "fast_stream",
                    Message::BridgeHello(BridgeHello {
                        version: 1,
                        client: "harness".into(),
                        stream_hz: 1000,
                        token: None,
                    }),
                ),
                (
                    "empty_client",
                    Message::BridgeHello(BridgeHello {
                        version: 1,
                        client: "".into(),
                        stream_hz: 30,
                        token: None,
                    }),
                ),
                (
                    "unicode_max",
                    Message::BridgeHello(BridgeHello {
                        version: 0,
                        client: s1024.clone(),
                        stream_hz: u16::MAX,
                        token: None,
                    }),
                ),
                (
                    "with_token",
                    Message::BridgeHello(BridgeHello {
                        version: 1,
                        client: "unity-task".into(),
                        stream_hz: 0,
                        token: Some("s3cret".into()),
                    }),
                ),
                (
                    "empty_token",
                    Message::BridgeHello(BridgeHello {
                        version: 1,
                        client: "harness".into(),
                        stream_hz: 30,
                        token: Some(String::new()),
                    }),
                ),
            ],
        ),
        (
            "trajectory",
            vec![
                (
                    "two_points",
                    Message::Trajectory(Trajectory {
                        points: vec![[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]],
                        radius: 0.0,
                    }),
                ),
                (
                    "helix_with_radius",
                    Message::Trajectory(Trajectory {
                        points: (0..8)
                            .map(|i| {
                                let a = i as f32 * std::f32::consts::FRAC_PI_4;
                                [50.0 * a.cos(), 50.0 * a.sin(), i as f32 * 2.5]
                            })
                            .collect(),
                        radius: 1.5,
                    }),
                ),
                (
                    "non_finite_points",
                    Message::Trajectory(Trajectory {
                        points: vec![[n, f32::INFINITY, f32::NEG_INFINITY], [-0.0, 0.1, 1e-45]],
                        radius: n,
                    }),
                ),
                (
                    "max_points_5460",
                    Message::Trajectory(Trajectory {
                        points: (0..MAX_TRAJECTORY_POINTS)
                            .map(|i| [i as f32 * 0.5, -(i as f32), (i % 7) as f32])
                            .collect(),
                        radius: 0.0,
                    }),
                ),
            ],
        ),
        (
            "assist",
            vec![
                ("on_tracking", Message::Assist(Assist { on: 1, phase: 1 })),
                ("off_tracking", Message::Assist(Assist { on: 0, phase: 1 })),
                ("on_returning", Message::Assist(Assist { on: 1, phase: 0 })),
                (
                    "raw_out_of_range",
                    Message::Assist(Assist { on: 2, phase: 255 }),
                ),
            ],
        ),
        ("heartbeat", vec![("empty", Message::Heartbeat)]),
        (
            "bridge_welcome",
            vec![
                (
                    "simulated_touch",
                    Message::BridgeWelcome(BridgeWelcome {
                        version: 1,
                        device: "Geomagic Touch (simulated)".into(),
                        max_force_n: 3.3,
                        servo_hz: 1000.0,
                    }),
                ),
                (
                    "empty_device",
                    Message::BridgeWelcome(BridgeWelcome {
                        version: 1,
                        device: "".into(),
                        max_force_n: 0.88,
                        servo_hz: 0.0,
                    }),
                ),
                (
                    "unicode_non_finite",
                    Message::BridgeWelcome(BridgeWelcome {
                        version: 1,
                        device: unicode.clone(),
                        max_force_n: f32::INFINITY,
                        servo_hz: n,
                    }),
                ),
                (
                    "max_len_device",
                    Message::BridgeWelcome(BridgeWelcome {
                        version: 65535,
                        device: s1024.clone(),
                        max_force_n: -0.0,
                        servo_hz: f32::MAX,
                    }),
                ),
            ],
        ),
        (
            "device_state",
            vec![
                (
                    "typical_tracking",
                    dev(
                        1.001,
                        [10.5, -3.25, 40.0],
                        [12.0, 0.5, -1.0],
                        [0.25, -0.125, 0.0],
                        1,
                        1,
                        [1.0, 2.0, -2.0, 3.0, 75.0, 12.0, 1.0],
                    ),
                ),
                (
                    "before_trajectory_nan_features",
                    dev(0.0, [0.0; 3], [0.0; 3], [0.0; 3], 0, 0, [n; 7]),
                ),
                (
                    "returning_inf_rc",
                    dev(
                        3600.5,
                        [-100.0, 100.0, 0.1],
                        [-0.0, 0.0, 1e-40],
                        [0.88, -0.88, 3.3],
                        3,
                        0,
                        [0.5, 0.5, 0.5, 0.866_025_4, f32::INFINITY, 0.0, 0.0],
                    ),
                ),
                (
                    "nan_payloads_and_extremes",
                    dev(
                        NAN64_PAYLOAD,
                        [NAN_PAYLOAD, NEG_NAN, f32::MAX],
                        [f32::MIN, f32::MIN_POSITIVE, f32::NEG_INFINITY],
                        [f32::from_bits(1), 0.1, -0.1],
                        255,
                        255,
                        [NAN_PAYLOAD; 7],
                    ),
                ),
            ],
        ),
    ]
}

fn frame(body: &[u8]) -> Vec<u8> {
    let mut f = (body.len() as u32).to_le_bytes().to_vec();
    f.extend_from_slice(body);
    f
}

fn str_bytes(s: &[u8]) -> Vec<u8> {
    let mut v = (s.len() as u16).to_le_bytes().to_vec();
    v.extend_from_slice(s);
    v
}

/// HELLO body with `client` given as raw bytes (length prefix and content), the rest valid.
fn hello_with_client(client: Vec<u8>) -> Vec<u8> {
    let mut b = vec![ty::HELLO, 1, 0];
    b.extend(client);
    b.extend(str_bytes(b"p01"));
    b.push(0);
    b.extend(str_bytes(b""));
    b.extend(str_bytes(b""));
    b
}

fn invalid_cases() -> Vec<(&'static str, Vec<u8>, &'static str)> {
    let state = Message::State(State {
        seq: 1,
        t: 0.5,
        features: [0.0; 7],
        pos: [0.0; 3],
        label: 0,
    })
    .to_frame()
    .unwrap();
    let state_body = &state[4..];
    let traj = |n: u32, pts: usize| {
        let mut b = vec![ty::TRAJECTORY];
        b.extend(n.to_le_bytes());
        for i in 0..pts {
            for c in [i as f32, 0.0, 0.0] {
                b.extend(c.to_le_bytes());
            }
        }
        b.extend(0f32.to_le_bytes());
        frame(&b)
    };
    let mut with_extra = state_body.to_vec();
    with_extra.push(0);
    let mut long_err = vec![ty::ERROR, 1, 0, 1, 0, 0, 0, 0];
    long_err.extend(str_bytes(&[b'x'; MAX_STR_LEN + 1]));
    vec![
        ("zero_length", vec![0, 0, 0, 0], "FrameLength"),
        (
            "length_65537_header_only",
            65537u32.to_le_bytes().to_vec(),
            "FrameLength",
        ),
        (
            "length_u32_max_header_only",
            u32::MAX.to_le_bytes().to_vec(),
            "FrameLength",
        ),
        ("unknown_type_0x00", frame(&[0x00]), "UnknownType"),
        (
            "unknown_type_0x05_with_payload",
            frame(&[0x05, 1, 2, 3]),
            "UnknownType",
        ),
        ("unknown_type_0xff", frame(&[0xff]), "UnknownType"),
        (
            "bye_with_trailing_byte",
            frame(&[ty::BYE, 0]),
            "TrailingBytes",
        ),
        (
            "heartbeat_with_trailing_bytes",
            frame(&[ty::HEARTBEAT, 1, 2]),
            "TrailingBytes",
        ),
        (
            "ping_with_trailing_byte",
            frame(&[ty::PING, 1, 2, 3, 4, 5]),
            "TrailingBytes",
        ),
        (
            "state_with_trailing_byte",
            frame(&with_extra),
            "TrailingBytes",
        ),
        (
            "ping_truncated_nonce",
            frame(&[ty::PING, 1, 2, 3]),
            "Truncated",
        ),
        (
            "state_truncated_payload",
            frame(&state_body[..20]),
            "Truncated",
        ),
        (
            "state_missing_label",
            frame(&state_body[..state_body.len() - 1]),
            "Truncated",
        ),
        (
            "decision_missing_source",
            frame(&[ty::DECISION, 1, 0, 0, 0, 0, 0, 0, 0, 1]),
            "Truncated",
        ),
        (
            "hello_truncated_version",
            frame(&[ty::HELLO, 1]),
            "Truncated",
        ),
        (
            "hello_truncated_string_length",
            frame(&[ty::HELLO, 1, 0, 5]),
            "Truncated",
        ),
        (
            "hello_truncated_string",
            frame(&[ty::HELLO, 1, 0, 10, 0, b'a', b'b', b'c']),
            "Truncated",
        ),
        (
            "hello_invalid_utf8_ff",
            frame(&hello_with_client(str_bytes(&[b'o', b'k', 0xff, 0xfe]))),
            "InvalidUtf8",
        ),
        (
            "hello_invalid_utf8_overlong",
            frame(&hello_with_client(str_bytes(&[0xc0, 0xaf]))),
            "InvalidUtf8",
        ),
        (
            "hello_invalid_utf8_surrogate",
            frame(&hello_with_client(str_bytes(&[0xed, 0xa0, 0x80]))),
            "InvalidUtf8",
        ),
        (
            "hello_invalid_utf8_cut_char",
            frame(&hello_with_client(str_bytes(&[0xe2, 0x82]))),
            "InvalidUtf8",
        ),
        ("error_string_1025_bytes", frame(&long_err), "StringTooLong"),
        (
            "hello_string_len_65535",
            frame(&[ty::HELLO, 1, 0, 0xff, 0xff]),
            "StringTooLong",
        ),
        ("trajectory_zero_points", traj(0, 0), "TrajectoryTooShort"),
        ("trajectory_one_point", traj(1, 1), "TrajectoryTooShort"),
        ("trajectory_n_exceeds_points", traj(3, 2), "Truncated"),
        ("trajectory_n_u32_max", traj(u32::MAX, 2), "Truncated"),
        ("trajectory_points_exceed_n", traj(2, 3), "TrailingBytes"),
        (
            "trajectory_missing_radius",
            {
                let mut t = traj(2, 2);
                t.truncate(t.len() - 4);
                t[0] -= 4;
                t
            },
            "Truncated",
        ),
    ]
}

/// One case per line: small diffs, and no line per coordinate in the 5460-point trajectory.
fn write(dir: &Path, file: &str, value: &Value) {
    let cases = value.as_array().expect("a list of cases");
    let lines: Vec<String> = cases
        .iter()
        .map(|c| serde_json::to_string(c).expect("serialise"))
        .collect();
    let text = format!("[\n{}\n]\n", lines.join(",\n"));
    std::fs::write(dir.join(file), text).expect("write vector file");
}

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("vectors");
    std::fs::create_dir_all(&dir).expect("create vectors dir");
    for (file, cases) in valid_cases() {
        let list: Vec<Value> = cases
            .iter()
            .map(|(name, m)| {
                assert_eq!(
                    m.name().to_lowercase(),
                    file,
                    "case {name} is in the wrong file"
                );
                let bytes = m
                    .to_frame()
                    .unwrap_or_else(|e| panic!("{file}/{name}: {e}"));
                json!({ "name": name, "hex": hex::encode(&bytes), "fields": fields(m) })
            })
            .collect();
        write(&dir, &format!("{file}.json"), &Value::Array(list));
    }
    let list: Vec<Value> = invalid_cases()
        .into_iter()
        .map(|(name, bytes, error)| {
            // Guard against writing a vector that disagrees with its stated error.
            let mut codec = IartCodec::new();
            let mut buf = bytes::BytesMut::from(&bytes[..]);
            let got = tokio_util::codec::Decoder::decode(&mut codec, &mut buf)
                .err()
                .map(|e| e.kind());
            assert_eq!(got, Some(error), "invalid case {name}");
            json!({ "name": name, "hex": hex::encode(&bytes), "error": error })
        })
        .collect();
    write(&dir, "invalid.json", &Value::Array(list));
    println!("wrote vectors to {}", dir.display());
}
