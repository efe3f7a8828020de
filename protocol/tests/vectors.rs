//! Checks the golden vectors in `protocol/vectors/` independently of the generator: each case's `fields`
//! are parsed by hand into a typed message, the `hex` frame is decoded through the codec and compared field
//! by field, and the decoded message must re-encode to the same bytes; `invalid.json` frames must fail
//! with the stated error kind.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use bytes::BytesMut;
use common::{compare, Floats};
use iart_protocol::*;
use serde_json::{Map, Value};
use tokio_util::codec::Decoder;

const FILES: [(&str, u8); 15] = [
    ("hello", ty::HELLO),
    ("state", ty::STATE),
    ("bye", ty::BYE),
    ("ping", ty::PING),
    ("welcome", ty::WELCOME),
    ("decision", ty::DECISION),
    ("bye_ack", ty::BYE_ACK),
    ("pong", ty::PONG),
    ("error", ty::ERROR),
    ("bridge_hello", ty::BRIDGE_HELLO),
    ("trajectory", ty::TRAJECTORY),
    ("assist", ty::ASSIST),
    ("heartbeat", ty::HEARTBEAT),
    ("bridge_welcome", ty::BRIDGE_WELCOME),
    ("device_state", ty::DEVICE_STATE),
];

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("vectors")
}

fn load(file: &str) -> Vec<Value> {
    let path = dir().join(file);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    match serde_json::from_str(&text) {
        Ok(Value::Array(cases)) => cases,
        other => panic!("{}: expected a JSON list, got {other:?}", path.display()),
    }
}

/// Reads the fields of one case, checking that every key is used exactly once.
struct Fields<'a> {
    map: &'a Map<String, Value>,
    used: BTreeSet<&'static str>,
    ctx: String,
}

impl<'a> Fields<'a> {
    fn get(&mut self, key: &'static str) -> &'a Value {
        self.used.insert(key);
        self.map
            .get(key)
            .unwrap_or_else(|| panic!("{}: missing field `{key}`", self.ctx))
    }

    fn int(&mut self, key: &'static str, max: u64) -> u64 {
        let ctx = self.ctx.clone();
        let v = self
            .get(key)
            .as_u64()
            .unwrap_or_else(|| panic!("{ctx}: `{key}` is not an unsigned integer"));
        assert!(v <= max, "{ctx}: `{key}` = {v} exceeds {max}");
        v
    }

    fn u8(&mut self, key: &'static str) -> u8 {
        self.int(key, u8::MAX.into()) as u8
    }

    fn u16(&mut self, key: &'static str) -> u16 {
        self.int(key, u16::MAX.into()) as u16
    }

    fn u32(&mut self, key: &'static str) -> u32 {
        self.int(key, u32::MAX.into()) as u32
    }

    fn string(&mut self, key: &'static str) -> String {
        let ctx = self.ctx.clone();
        self.get(key)
            .as_str()
            .unwrap_or_else(|| panic!("{ctx}: `{key}` is not a string"))
            .to_owned()
    }

    /// An optional string field: absent is `None`.
    fn optional_string(&mut self, key: &'static str) -> Option<String> {
        if self.map.contains_key(key) {
            Some(self.string(key))
        } else {
            None
        }
    }

    fn f64(&mut self, key: &'static str) -> f64 {
        let ctx = format!("{}: `{key}`", self.ctx);
        float64(self.get(key), &ctx)
    }

    fn f32(&mut self, key: &'static str) -> f32 {
        let ctx = format!("{}: `{key}`", self.ctx);
        float32(self.get(key), &ctx)
    }

    fn f32s<const N: usize>(&mut self, key: &'static str) -> [f32; N] {
        let ctx = format!("{}: `{key}`", self.ctx);
        f32_array(self.get(key), &ctx)
    }

    fn done(self) {
        let keys: BTreeSet<&str> = self.map.keys().map(String::as_str).collect();
        let used: BTreeSet<&str> = self.used.iter().copied().collect();
        assert_eq!(keys, used, "{}: unexpected or unused fields", self.ctx);
    }
}

fn float64(v: &Value, ctx: &str) -> f64 {
    match v {
        Value::String(s) if s == "NaN" => f64::NAN,
        Value::String(s) if s == "inf" => f64::INFINITY,
        Value::String(s) if s == "-inf" => f64::NEG_INFINITY,
        Value::Number(n) => n
            .as_f64()
            .unwrap_or_else(|| panic!("{ctx}: {n} is not a float")),
        other => panic!("{ctx}: {other} is not a float"),
    }
}

fn float32(v: &Value, ctx: &str) -> f32 {
    let wide = float64(v, ctx);
    let narrow = wide as f32;
    // A finite f32 field must be written as an exact f32 value.
    assert!(
        !wide.is_finite() || narrow as f64 == wide,
        "{ctx}: {wide} is not exactly representable as f32"
    );
    narrow
}

fn f32_array<const N: usize>(v: &Value, ctx: &str) -> [f32; N] {
    let items = v
        .as_array()
        .unwrap_or_else(|| panic!("{ctx}: not an array"));
    assert_eq!(items.len(), N, "{ctx}: expected {N} floats");
    let mut out = [0.0; N];
    for (i, (slot, item)) in out.iter_mut().zip(items).enumerate() {
        *slot = float32(item, &format!("{ctx}[{i}]"));
    }
    out
}

/// Hand-written: the typed message described by a case's `fields`, for message type `ty`.
fn parse_fields(ty: u8, map: &Map<String, Value>, ctx: &str) -> Message {
    let mut f = Fields {
        map,
        used: BTreeSet::new(),
        ctx: ctx.to_owned(),
    };
    let msg = match ty {
        ty::HELLO => Message::Hello(Hello {
            version: f.u16("version"),
            client: f.string("client"),
            patient: f.string("patient"),
            mode: f.u8("mode"),
            model: f.string("model"),
            token: f.string("token"),
        }),
        ty::STATE => Message::State(State {
            seq: f.u32("seq"),
            t: f.f64("t"),
            features: f.f32s("features"),
            pos: f.f32s("pos"),
            label: f.u8("label"),
        }),
        ty::BYE => Message::Bye,
        ty::PING => Message::Ping {
            nonce: f.u32("nonce"),
        },
        ty::WELCOME => Message::Welcome(Welcome {
            version: f.u16("version"),
            session: f.string("session"),
            model: f.string("model"),
            window: f.u16("window"),
            rate_hz: f.f32("rate_hz"),
            threshold: f.f32("threshold"),
        }),
        ty::DECISION => Message::Decision(Decision {
            seq: f.u32("seq"),
            p_assist: f.f32("p_assist"),
            assist: f.u8("assist"),
            source: f.u8("source"),
        }),
        ty::BYE_ACK => Message::ByeAck(ByeAck {
            samples: f.u32("samples"),
            recording: f.string("recording"),
        }),
        ty::PONG => Message::Pong {
            nonce: f.u32("nonce"),
        },
        ty::ERROR => Message::Error(ErrorMsg {
            code: f.u16("code"),
            fatal: f.u8("fatal"),
            seq: f.u32("seq"),
            message: f.string("message"),
        }),
        ty::BRIDGE_HELLO => Message::BridgeHello(BridgeHello {
            version: f.u16("version"),
            client: f.string("client"),
            stream_hz: f.u16("stream_hz"),
            token: f.optional_string("token"),
        }),
        ty::TRAJECTORY => {
            let points = f
                .get("points")
                .as_array()
                .unwrap_or_else(|| panic!("{ctx}: `points` is not an array"))
                .iter()
                .enumerate()
                .map(|(i, p)| f32_array::<3>(p, &format!("{ctx}: points[{i}]")))
                .collect();
            Message::Trajectory(Trajectory {
                points,
                radius: f.f32("radius"),
            })
        }
        ty::ASSIST => Message::Assist(Assist {
            on: f.u8("on"),
            phase: f.u8("phase"),
        }),
        ty::HEARTBEAT => Message::Heartbeat,
        ty::BRIDGE_WELCOME => Message::BridgeWelcome(BridgeWelcome {
            version: f.u16("version"),
            device: f.string("device"),
            max_force_n: f.f32("max_force_n"),
            servo_hz: f.f32("servo_hz"),
        }),
        ty::DEVICE_STATE => Message::DeviceState(DeviceState {
            t: f.f64("t"),
            pos: f.f32s("pos"),
            vel: f.f32s("vel"),
            force: f.f32s("force"),
            buttons: f.u8("buttons"),
            assist_active: f.u8("assist_active"),
            features: f.f32s("features"),
        }),
        other => panic!("no parser for type 0x{other:02x}"),
    };
    f.done();
    msg
}

fn contains_nan(v: &Value) -> bool {
    match v {
        Value::String(s) => s == "NaN",
        Value::Array(xs) => xs.iter().any(contains_nan),
        Value::Object(m) => m.values().any(contains_nan),
        _ => false,
    }
}

fn case_str<'a>(case: &'a Value, key: &str, ctx: &str) -> &'a str {
    case.get(key)
        .and_then(Value::as_str)
        .unwrap_or_else(|| panic!("{ctx}: missing string `{key}`"))
}

fn hex_bytes(hex_text: &str, ctx: &str) -> Vec<u8> {
    assert_eq!(
        hex_text,
        hex_text.to_lowercase(),
        "{ctx}: hex must be lowercase"
    );
    hex::decode(hex_text).unwrap_or_else(|e| panic!("{ctx}: bad hex: {e}"))
}

#[test]
fn vectors_cover_every_message_type_and_nothing_else() {
    let mut expected: BTreeSet<String> = FILES.iter().map(|(f, _)| format!("{f}.json")).collect();
    expected.insert("invalid.json".into());
    let present: BTreeSet<String> = std::fs::read_dir(dir())
        .expect("vectors dir")
        .map(|e| {
            e.expect("dir entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    assert_eq!(present, expected);
    for (file, ty) in FILES {
        assert_eq!(
            type_name(ty).map(str::to_lowercase).as_deref(),
            Some(file),
            "file name must be the lower-case message name"
        );
    }
}

#[test]
fn valid_vectors_decode_to_their_fields_and_reencode_byte_for_byte() {
    let mut checked = 0;
    for (file, ty) in FILES {
        let cases = load(&format!("{file}.json"));
        let min_cases = if ty == ty::BYE || ty == ty::HEARTBEAT {
            1
        } else {
            3
        };
        assert!(
            cases.len() >= min_cases,
            "{file}: only {} case(s)",
            cases.len()
        );
        let mut names = BTreeSet::new();
        for case in &cases {
            let ctx = format!("{file}.json/{}", case_str(case, "name", file));
            assert!(
                names.insert(case_str(case, "name", &ctx).to_owned()),
                "{ctx}: duplicate name"
            );
            let bytes = hex_bytes(case_str(case, "hex", &ctx), &ctx);
            let fields = case
                .get("fields")
                .and_then(Value::as_object)
                .unwrap_or_else(|| panic!("{ctx}: missing `fields` object"));
            let expected = parse_fields(ty, fields, &ctx);

            assert!(bytes.len() >= 5, "{ctx}: frame too short");
            let len = u32::from_le_bytes(bytes[..4].try_into().unwrap()) as usize;
            assert_eq!(len, bytes.len() - 4, "{ctx}: length prefix");
            assert_eq!(bytes[4], ty, "{ctx}: type byte");

            let mut buf = BytesMut::from(&bytes[..]);
            let mut codec = IartCodec::new();
            let decoded = codec
                .decode(&mut buf)
                .unwrap_or_else(|e| panic!("{ctx}: {e}"))
                .unwrap_or_else(|| panic!("{ctx}: codec wants more bytes"));
            assert!(buf.is_empty(), "{ctx}: codec left bytes behind");
            compare(&decoded, &expected, Floats::AnyNan).unwrap_or_else(|e| panic!("{ctx}: {e}"));

            let again = decoded.to_frame().unwrap_or_else(|e| panic!("{ctx}: {e}"));
            assert_eq!(hex::encode(&again), hex::encode(&bytes), "{ctx}: re-encode");
            if !contains_nan(&Value::Object(fields.clone())) {
                // No NaN whose bits `fields` cannot spell: the typed fields alone give the bytes.
                let from_fields = expected.to_frame().unwrap_or_else(|e| panic!("{ctx}: {e}"));
                assert_eq!(
                    hex::encode(&from_fields),
                    hex::encode(&bytes),
                    "{ctx}: encode fields"
                );
            }
            checked += 1;
        }
    }
    assert!(checked >= 50, "only {checked} valid vectors");
}

#[test]
fn invalid_vectors_fail_with_their_stated_error() {
    let cases = load("invalid.json");
    let kinds: BTreeSet<&str> = cases
        .iter()
        .map(|c| case_str(c, "error", "invalid.json"))
        .collect();
    for required in [
        "FrameLength",
        "UnknownType",
        "TrailingBytes",
        "Truncated",
        "StringTooLong",
        "InvalidUtf8",
        "TrajectoryTooShort",
    ] {
        assert!(
            kinds.contains(required),
            "invalid.json has no {required} case"
        );
    }
    for case in &cases {
        let ctx = format!("invalid.json/{}", case_str(case, "name", "invalid.json"));
        let bytes = hex_bytes(case_str(case, "hex", &ctx), &ctx);
        let want = case_str(case, "error", &ctx);

        // Whole frame in one read.
        let mut codec = IartCodec::new();
        let mut buf = BytesMut::from(&bytes[..]);
        let err = codec
            .decode(&mut buf)
            .err()
            .unwrap_or_else(|| panic!("{ctx}: decoded without error"));
        assert_eq!(err.kind(), want, "{ctx}: {err}");
        assert_eq!(err.error_code(), Some(ErrorCode::Malformed), "{ctx}");
        assert!(codec.is_poisoned(), "{ctx}");

        // One byte at a time: the same error, on the last byte at the latest.
        let mut codec = IartCodec::new();
        let mut buf = BytesMut::new();
        let mut got = None;
        for (i, b) in bytes.iter().enumerate() {
            buf.extend_from_slice(&[*b]);
            match codec.decode(&mut buf) {
                Ok(None) => {}
                Ok(Some(m)) => panic!("{ctx}: decoded {m} at byte {i}"),
                Err(e) => {
                    assert_eq!(i + 1, bytes.len(), "{ctx}: error before the last byte");
                    got = Some(e.kind());
                }
            }
        }
        assert_eq!(got, Some(want), "{ctx}: byte-at-a-time");
    }
}
