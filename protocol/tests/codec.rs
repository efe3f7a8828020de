//! Edge cases of the framing codec and the body encoder/decoder, one test per case, named after it; plus
//! `FramedRead`/`FramedWrite` over an in-memory duplex to show the codec behaves under tokio.

mod common;

use bytes::{BufMut, BytesMut};
use common::{compare, Floats};
use futures::{SinkExt, StreamExt};
use iart_protocol::*;
use tokio::io::AsyncWriteExt;
use tokio_util::codec::{Decoder, Encoder, FramedRead, FramedWrite};

fn state(seq: u32) -> Message {
    Message::State(State {
        seq,
        t: seq as f64 / 30.0,
        features: [1.0, -2.0, 0.5, 2.29, f32::INFINITY, 30.0, 1.0],
        pos: [f32::NAN, 2.0, 3.0],
        label: 2,
    })
}

fn hello(client: &str) -> Message {
    Message::Hello(Hello {
        version: VERSION,
        client: client.into(),
        patient: "p01".into(),
        mode: 1,
        model: "".into(),
        token: "".into(),
    })
}

fn frame(body: &[u8]) -> BytesMut {
    let mut b = BytesMut::new();
    b.put_u32_le(body.len() as u32);
    b.put_slice(body);
    b
}

fn decode_err(bytes: &[u8]) -> ProtocolError {
    let mut codec = IartCodec::new();
    let mut buf = BytesMut::from(bytes);
    match codec.decode(&mut buf) {
        Err(e) => {
            assert!(codec.is_poisoned());
            e
        }
        Ok(m) => panic!("expected an error, got {m:?}"),
    }
}

fn sample_of_each_type() -> Vec<Message> {
    vec![
        hello("unity"),
        state(7),
        Message::Bye,
        Message::Ping { nonce: 9 },
        Message::Welcome(Welcome {
            version: 1,
            session: "s-1".into(),
            model: "m".into(),
            window: 30,
            rate_hz: 30.0,
            threshold: 0.5,
        }),
        Message::Decision(Decision::new(7, 0.25, false, Source::Model)),
        Message::ByeAck(ByeAck {
            samples: 3,
            recording: "p01/x.csv".into(),
        }),
        Message::Pong { nonce: 9 },
        Message::Error(ErrorMsg::new(
            ErrorCode::SeqNotIncreasing,
            7,
            "seq 7 after 8",
        )),
        Message::BridgeHello(BridgeHello {
            version: 1,
            client: "unity".into(),
            stream_hz: 0,
            token: None,
        }),
        Message::Trajectory(Trajectory {
            points: vec![[0.0; 3], [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
            radius: 0.0,
        }),
        Message::Assist(Assist { on: 1, phase: 1 }),
        Message::Heartbeat,
        Message::BridgeWelcome(BridgeWelcome {
            version: 1,
            device: "sim".into(),
            max_force_n: 3.3,
            servo_hz: 1000.0,
        }),
        Message::DeviceState(DeviceState {
            t: 1.0,
            pos: [1.0; 3],
            vel: [2.0; 3],
            force: [0.1; 3],
            buttons: 1,
            assist_active: 0,
            features: [f32::NAN; 7],
        }),
    ]
}

#[test]
fn decode_header_split_across_reads() {
    let msg = hello("ünïcode client");
    let bytes = msg.to_frame().unwrap();
    let mut codec = IartCodec::new();
    let mut buf = BytesMut::new();
    for (i, b) in bytes.iter().enumerate() {
        buf.put_u8(*b);
        let got = codec.decode(&mut buf).unwrap();
        if i + 1 < bytes.len() {
            assert!(got.is_none(), "decoded early at byte {i}");
        } else {
            assert_eq!(got, Some(msg.clone()));
        }
    }
    assert!(buf.is_empty());
}

#[test]
fn decode_partial_body_reserves_the_whole_frame() {
    let bytes = state(1).to_frame().unwrap();
    let mut codec = IartCodec::new();
    let mut buf = BytesMut::from(&bytes[..6]);
    assert_eq!(codec.decode(&mut buf).unwrap(), None);
    assert_eq!(buf.len(), 6, "a partial frame must not be consumed");
    assert!(buf.capacity() >= bytes.len());
    buf.put_slice(&bytes[6..]);
    let got = codec.decode(&mut buf).unwrap().expect("whole frame");
    compare(&got, &state(1), Floats::Bitwise).unwrap();
}

#[test]
fn decode_many_frames_in_one_read() {
    let msgs = sample_of_each_type();
    let mut buf = BytesMut::new();
    for _ in 0..10 {
        for m in &msgs {
            m.encode(&mut buf).unwrap();
        }
    }
    let mut codec = IartCodec::new();
    let mut got = Vec::new();
    while let Some(m) = codec.decode(&mut buf).unwrap() {
        got.push(m);
    }
    assert!(buf.is_empty());
    assert_eq!(got.len(), msgs.len() * 10);
    for (g, want) in got.iter().zip(msgs.iter().cycle()) {
        compare(g, want, Floats::Bitwise).unwrap();
    }
    assert_eq!(codec.decode_eof(&mut buf).unwrap(), None);
}

#[test]
fn decode_waits_for_the_header() {
    let mut codec = IartCodec::new();
    for n in 0..4 {
        let mut buf = BytesMut::from(&[5u8, 0, 0, 0][..n]);
        assert_eq!(codec.decode(&mut buf).unwrap(), None);
        assert_eq!(buf.len(), n);
    }
}

#[test]
fn decode_zero_length_is_error() {
    let err = decode_err(&[0, 0, 0, 0, 0x03]);
    assert!(
        matches!(err, ProtocolError::FrameLength { len: 0 }),
        "{err}"
    );
    assert_eq!(err.error_code(), Some(ErrorCode::Malformed));
}

#[test]
fn decode_over_long_length_is_error() {
    // Only the header: the error must come without waiting for 65537 body bytes.
    let err = decode_err(&65537u32.to_le_bytes());
    assert!(
        matches!(err, ProtocolError::FrameLength { len: 65537 }),
        "{err}"
    );
    let err = decode_err(&u32::MAX.to_le_bytes());
    assert!(
        matches!(err, ProtocolError::FrameLength { len: u32::MAX }),
        "{err}"
    );
}

#[test]
fn decode_length_65536_is_accepted_and_waits_for_body() {
    let mut codec = IartCodec::new();
    let mut buf = BytesMut::from(&65536u32.to_le_bytes()[..]);
    assert_eq!(codec.decode(&mut buf).unwrap(), None);
    // The full 65536-byte body arrives; no v1 message is that long, so the body (not the length) fails.
    buf.put_u8(ty::TRAJECTORY);
    buf.put_u32_le(2);
    buf.put_bytes(0, 65536 - 5);
    let err = codec.decode(&mut buf).unwrap_err();
    assert_eq!(err.kind(), "TrailingBytes", "{err}");
}

#[test]
fn decode_unknown_type_is_error() {
    for t in [0x00u8, 0x05, 0x20, 0x25, 0x80, 0x85, 0xA0, 0xA3, 0xEF, 0xFF] {
        let err = decode_err(&frame(&[t, 1, 2, 3]));
        assert!(
            matches!(err, ProtocolError::Decode(DecodeError::UnknownType { ty }) if ty == t),
            "{err}"
        );
        assert!(err.to_string().contains(&format!("0x{t:02x}")), "{err}");
    }
}

#[test]
fn decode_trailing_bytes_is_error() {
    for msg in sample_of_each_type() {
        let mut body = msg.to_frame().unwrap().split_off(4);
        body.push(0);
        let err = decode_err(&frame(&body));
        match err {
            ProtocolError::Decode(DecodeError::TrailingBytes { message, extra: 1 }) => {
                assert_eq!(message, msg.name())
            }
            // BRIDGE_HELLO's optional trailing token (decision 18): a byte after stream_hz starts it.
            ProtocolError::Decode(DecodeError::Truncated {
                message: "BRIDGE_HELLO",
                field: "token",
                ..
            }) if matches!(msg, Message::BridgeHello(_)) => {}
            other => panic!("{}: {other}", msg.name()),
        }
    }
}

#[test]
fn a_bridge_hello_without_a_token_keeps_the_v1_bytes_and_a_token_is_one_trailing_str() {
    let v1 = BridgeHello {
        version: 1,
        client: "unity".into(),
        stream_hz: 30,
        token: None,
    };
    let plain = Message::BridgeHello(v1.clone()).to_frame().unwrap();
    // u32 length, type, u16 version, str client (u16 + 5 bytes), u16 stream_hz: nothing else.
    assert_eq!(plain.len(), 4 + 1 + 2 + 2 + 5 + 2);
    let with = Message::BridgeHello(BridgeHello {
        token: Some("s3cret".into()),
        ..v1.clone()
    });
    let bytes = with.to_frame().unwrap();
    assert_eq!(&bytes[4..plain.len()], &plain[4..]);
    assert_eq!(&bytes[plain.len()..], b"\x06\x00s3cret");
    let mut codec = IartCodec::new();
    assert_eq!(
        codec.decode(&mut BytesMut::from(&bytes[..])).unwrap(),
        Some(with.clone())
    );
    // An empty token is present (Some("")), not absent: decoding keeps every byte.
    let empty = Message::BridgeHello(BridgeHello {
        token: Some(String::new()),
        ..v1
    });
    let eb = empty.to_frame().unwrap();
    assert_eq!(eb.len(), plain.len() + 2);
    assert_eq!(
        IartCodec::new()
            .decode(&mut BytesMut::from(&eb[..]))
            .unwrap(),
        Some(empty)
    );
    // After the token nothing more may follow; a token cut short is truncated.
    let mut body = bytes[4..].to_vec();
    body.push(0);
    assert!(matches!(
        decode_err(&frame(&body)),
        ProtocolError::Decode(DecodeError::TrailingBytes { extra: 1, .. })
    ));
    let cut = &bytes[4..bytes.len() - 2];
    assert!(matches!(
        decode_err(&frame(cut)),
        ProtocolError::Decode(DecodeError::Truncated { field: "token", .. })
    ));
}

#[test]
fn decode_truncated_payload_is_error() {
    // Every proper prefix of every body (after the type byte) is truncated.
    for msg in sample_of_each_type() {
        let body = msg.to_frame().unwrap().split_off(4);
        for cut in 1..body.len() {
            let err = decode_err(&frame(&body[..cut]));
            assert!(
                matches!(
                    err,
                    ProtocolError::Decode(
                        DecodeError::Truncated { .. } | DecodeError::TrajectoryTooShort { .. }
                    )
                ),
                "{} cut at {cut}: {err}",
                msg.name()
            );
        }
    }
}

#[test]
fn decode_truncated_string_is_error() {
    let err = decode_err(&frame(&[ty::HELLO, 1, 0, 10, 0, b'a', b'b', b'c']));
    match err {
        ProtocolError::Decode(DecodeError::Truncated {
            message: "HELLO",
            field: "client",
            need: 10,
            have: 3,
        }) => {}
        other => panic!("{other}"),
    }
}

#[test]
fn decode_invalid_utf8_is_error() {
    let mut body = vec![ty::BYE_ACK, 1, 0, 0, 0, 4, 0];
    body.extend_from_slice(&[b'a', b'b', 0xff, b'c']);
    match decode_err(&frame(&body)) {
        ProtocolError::Decode(DecodeError::InvalidUtf8 {
            message: "BYE_ACK",
            field: "recording",
            valid_up_to: 2,
        }) => {}
        other => panic!("{other}"),
    }
}

#[test]
fn decode_string_over_1024_is_error() {
    let mut body = vec![ty::BRIDGE_WELCOME, 1, 0];
    body.put_u16_le(1025);
    body.extend_from_slice(&[b'd'; 1025]);
    body.put_f32_le(3.3);
    body.put_f32_le(1000.0);
    match decode_err(&frame(&body)) {
        ProtocolError::Decode(DecodeError::StringTooLong {
            field: "device",
            len: 1025,
            ..
        }) => {}
        other => panic!("{other}"),
    }
}

#[test]
fn decode_trajectory_count_mismatch_is_error() {
    let traj = |n: u32, pts: usize| {
        let mut b = vec![ty::TRAJECTORY];
        b.put_u32_le(n);
        b.put_bytes(0, pts * 12 + 4);
        frame(&b)
    };
    assert_eq!(decode_err(&traj(3, 2)).kind(), "Truncated");
    assert_eq!(decode_err(&traj(2, 3)).kind(), "TrailingBytes");
    // A huge n is rejected from the length check, before any allocation for it.
    assert_eq!(decode_err(&traj(u32::MAX, 2)).kind(), "Truncated");
    assert_eq!(decode_err(&traj(1, 1)).kind(), "TrajectoryTooShort");
    assert_eq!(decode_err(&traj(0, 0)).kind(), "TrajectoryTooShort");
}

#[test]
fn decode_body_rejects_empty_and_oversized_bodies() {
    assert_eq!(Message::decode_body(&[]), Err(DecodeError::Empty));
    let big = vec![ty::TRAJECTORY; MAX_FRAME_LEN + 1];
    assert_eq!(
        Message::decode_body(&big),
        Err(DecodeError::BodyTooLong {
            len: MAX_FRAME_LEN + 1
        })
    );
}

#[test]
fn decode_after_error_discards_input() {
    let mut codec = IartCodec::new();
    let mut buf = frame(&[0x05]);
    Message::Ping { nonce: 1 }.encode(&mut buf).unwrap();
    assert!(codec.decode(&mut buf).is_err());
    assert!(buf.is_empty(), "the poisoned codec drops what it holds");
    // A valid frame after the error is never interpreted, and the codec never errors twice.
    Message::Ping { nonce: 2 }.encode(&mut buf).unwrap();
    for _ in 0..3 {
        assert_eq!(codec.decode(&mut buf).unwrap(), None);
        assert!(buf.is_empty());
    }
    assert_eq!(codec.decode_eof(&mut buf).unwrap(), None);
}

#[test]
fn decode_eof_mid_frame_is_error() {
    let bytes = Message::Ping { nonce: 1 }.to_frame().unwrap();
    for cut in 1..bytes.len() {
        let mut codec = IartCodec::new();
        let mut buf = BytesMut::from(&bytes[..cut]);
        let err = codec.decode_eof(&mut buf).unwrap_err();
        match &err {
            ProtocolError::IncompleteAtEof { have, need } => {
                assert_eq!(*have, cut);
                assert_eq!(*need, if cut < 4 { 4 } else { bytes.len() });
            }
            other => panic!("{other}"),
        }
        assert_eq!(err.error_code(), None, "nobody left to answer");
        assert!(codec.is_poisoned());
    }
}

#[test]
fn encode_refuses_long_string() {
    let mut buf = BytesMut::from(&b"keep"[..]);
    let long = "é".repeat(512) + "x"; // 1025 bytes
    let err = hello(&long).encode(&mut buf).unwrap_err();
    assert_eq!(
        err,
        EncodeError::StringTooLong {
            message: "HELLO",
            field: "client",
            len: 1025
        }
    );
    assert_eq!(
        &buf[..],
        b"keep",
        "a refused message leaves the buffer as it was"
    );
    let mut codec = IartCodec::new();
    assert!(matches!(
        Encoder::<&Message>::encode(&mut codec, &hello(&long), &mut buf),
        Err(ProtocolError::Encode(_))
    ));
    assert_eq!(&buf[..], b"keep");
}

#[test]
fn encode_refuses_long_string_in_a_later_field() {
    // The failing field comes after bytes have been written: they must be rolled back.
    let mut buf = BytesMut::new();
    let msg = Message::Welcome(Welcome {
        version: 1,
        session: "ok".into(),
        model: "m".repeat(2000),
        window: 30,
        rate_hz: 30.0,
        threshold: 0.5,
    });
    assert!(matches!(
        msg.encode(&mut buf),
        Err(EncodeError::StringTooLong {
            field: "model",
            len: 2000,
            ..
        })
    ));
    assert!(buf.is_empty());
}

#[test]
fn encode_accepts_1024_byte_string() {
    let s = "€".repeat(341) + "a"; // 1024 bytes
    assert_eq!(s.len(), 1024);
    let msg = hello(&s);
    let bytes = msg.to_frame().unwrap();
    assert_eq!(bytes.len(), 4 + msg.body_len());
    let mut codec = IartCodec::new();
    let mut buf = BytesMut::from(&bytes[..]);
    assert_eq!(codec.decode(&mut buf).unwrap(), Some(msg));
}

#[test]
fn encode_trajectory_limits() {
    let traj = |n: usize| {
        Message::Trajectory(Trajectory {
            points: vec![[1.0, 2.0, 3.0]; n],
            radius: 0.0,
        })
    };
    let max = traj(MAX_TRAJECTORY_POINTS);
    assert_eq!(MAX_TRAJECTORY_POINTS, 5460);
    let bytes = max.to_frame().unwrap();
    assert_eq!(bytes.len() - 4, 1 + 4 + 5460 * 12 + 4);
    let mut buf = BytesMut::from(&bytes[..]);
    assert_eq!(IartCodec::new().decode(&mut buf).unwrap(), Some(max));
    assert_eq!(
        traj(MAX_TRAJECTORY_POINTS + 1).to_frame(),
        Err(EncodeError::FrameTooLong {
            message: "TRAJECTORY",
            len: 1 + 4 + 5461 * 12 + 4
        })
    );
    assert_eq!(
        traj(1).to_frame(),
        Err(EncodeError::TrajectoryTooShort { n: 1 })
    );
    assert_eq!(
        traj(0).to_frame(),
        Err(EncodeError::TrajectoryTooShort { n: 0 })
    );
}

#[test]
fn empty_messages_are_one_byte_bodies() {
    assert_eq!(Message::Bye.to_frame().unwrap(), vec![1, 0, 0, 0, ty::BYE]);
    assert_eq!(
        Message::Heartbeat.to_frame().unwrap(),
        vec![1, 0, 0, 0, ty::HEARTBEAT]
    );
}

#[test]
fn nan_bits_survive_a_round_trip() {
    let odd = f32::from_bits(0x7fa0_0001);
    let msg = Message::Decision(Decision {
        seq: 1,
        p_assist: odd,
        assist: 0,
        source: 0,
    });
    let bytes = msg.to_frame().unwrap();
    assert_eq!(&bytes[9..13], &0x7fa0_0001u32.to_le_bytes());
    match Message::decode_body(&bytes[4..]).unwrap() {
        Message::Decision(d) => assert_eq!(d.p_assist.to_bits(), 0x7fa0_0001),
        other => panic!("{other}"),
    }
}

#[test]
fn wrong_direction_and_raw_out_of_range_bytes_decode() {
    // Codec level accepts them; the receiving peer decides (ERROR 1 / 2 / 5).
    let mut hello = Hello {
        version: 99,
        client: "c".into(),
        patient: "bad id!".into(),
        mode: 7,
        model: "".into(),
        token: "".into(),
    };
    let got =
        Message::decode_body(&Message::Hello(hello.clone()).to_frame().unwrap()[4..]).unwrap();
    assert_eq!(got, Message::Hello(hello.clone()));
    assert!(hello.mode().is_err());
    hello.mode = 2;
    assert_eq!(hello.mode(), Ok(Mode::Dagger));
    let unknown = Message::Error(ErrorMsg {
        code: 4242,
        fatal: 1,
        seq: 0,
        message: "?".into(),
    });
    let got = Message::decode_body(&unknown.to_frame().unwrap()[4..]).unwrap();
    match got {
        Message::Error(e) => {
            assert_eq!(
                e.error_code(),
                Err(UnknownValue {
                    what: "error code",
                    value: 4242
                })
            );
            assert!(e.is_fatal());
        }
        other => panic!("{other}"),
    }
}

#[test]
fn type_byte_and_name_match_the_spec_table() {
    let expected = [
        (0x01, "HELLO"),
        (0x02, "STATE"),
        (0x03, "BYE"),
        (0x04, "PING"),
        (0x81, "WELCOME"),
        (0x82, "DECISION"),
        (0x83, "BYE_ACK"),
        (0x84, "PONG"),
        (0xEE, "ERROR"),
        (0x21, "BRIDGE_HELLO"),
        (0x22, "TRAJECTORY"),
        (0x23, "ASSIST"),
        (0x24, "HEARTBEAT"),
        (0xA1, "BRIDGE_WELCOME"),
        (0xA2, "DEVICE_STATE"),
    ];
    for (msg, (t, name)) in sample_of_each_type().iter().zip(expected) {
        assert_eq!((msg.type_byte(), msg.name()), (t, name));
        assert_eq!(msg.to_frame().unwrap()[4], t);
        assert_eq!(type_name(t), Some(name));
        assert!(msg.to_string().starts_with(name), "{msg}");
    }
    assert_eq!(type_name(0x05), None);
}

#[test]
fn error_code_table() {
    // 1-9 from the spec's table, 10 and 11 the bridge's (protocol/README.md decision 16).
    let fatal = [
        true, true, true, true, false, false, true, false, true, true, false,
    ];
    for (i, f) in fatal.iter().enumerate() {
        let code = i as u16 + 1;
        let e = ErrorCode::try_from(code).unwrap();
        assert_eq!(u16::from(e), code);
        assert_eq!(e.code(), code);
        assert_eq!(e.is_fatal(), *f, "code {code}");
    }
    for bad in [0u16, 12, 0xEE, u16::MAX] {
        assert_eq!(
            ErrorCode::try_from(bad),
            Err(UnknownValue {
                what: "error code",
                value: bad
            })
        );
    }
}

#[test]
fn byte_enum_conversions() {
    assert_eq!(Mode::try_from(0), Ok(Mode::Demonstrate));
    assert_eq!(Mode::try_from(1), Ok(Mode::Assist));
    assert_eq!(Mode::try_from(2), Ok(Mode::Dagger));
    assert!(Mode::try_from(3).is_err());
    assert_eq!(Label::try_from(2), Ok(Label::On));
    assert_eq!(Label::On.as_assist(), Some(true));
    assert_eq!(Label::None.as_assist(), None);
    assert!(Label::try_from(3).is_err());
    assert_eq!(Source::try_from(3), Ok(Source::Override));
    assert!(Source::try_from(4).is_err());
    assert_eq!(u8::from(Source::WarmUp), 0);
    assert_eq!(Mode::Dagger.to_string(), "dagger");
    let d = Decision::new(3, 0.9, true, Source::Override);
    assert_eq!((d.assist, d.source), (1, 3));
    assert_eq!(d.source(), Ok(Source::Override));
}

#[test]
fn error_msg_new_fits_any_message_into_a_str() {
    let long = "🤖".repeat(300); // 1200 bytes, 4-byte chars: the cut must land on a boundary
    let e = ErrorMsg::new(ErrorCode::Malformed, 0, long);
    assert_eq!(e.message.len(), 1024);
    assert_eq!((e.code, e.fatal, e.seq), (1, 1, 0));
    let e = ErrorMsg::new(ErrorCode::InvalidState, 5, "x".repeat(1023) + "é");
    assert_eq!(e.message.len(), 1023);
    assert_eq!(e.fatal, 0);
    assert!(Message::Error(e).to_frame().is_ok());
}

#[test]
fn protocol_error_maps_to_an_error_frame() {
    let err = decode_err(&frame(&[0x05]));
    let reply = err.to_error_msg().expect("malformed frames are answered");
    assert_eq!((reply.code, reply.fatal, reply.seq), (1, 1, 0));
    assert!(
        reply.message.contains("unknown message type 0x05"),
        "{}",
        reply.message
    );
    let io = ProtocolError::from(std::io::Error::other("reset"));
    assert_eq!(io.error_code(), None);
    assert!(io.to_error_msg().is_none());
}

#[tokio::test]
async fn framed_read_handles_one_byte_reads() {
    let msgs = sample_of_each_type();
    let (mut tx, rx) = tokio::io::duplex(1); // every read returns at most one byte
    let mut wire = BytesMut::new();
    for m in &msgs {
        m.encode(&mut wire).unwrap();
    }
    let writer = tokio::spawn(async move {
        tx.write_all(&wire).await.unwrap();
    });
    let got: Vec<Message> = FramedRead::new(rx, IartCodec::new())
        .map(|r| r.expect("valid stream"))
        .collect()
        .await;
    writer.await.unwrap();
    assert_eq!(got.len(), msgs.len());
    for (g, m) in got.iter().zip(&msgs) {
        compare(g, m, Floats::Bitwise).unwrap();
    }
}

#[tokio::test]
async fn framed_stream_ends_after_malformed_frame() {
    let (mut tx, rx) = tokio::io::duplex(64);
    let mut wire = BytesMut::new();
    Message::Ping { nonce: 1 }.encode(&mut wire).unwrap();
    wire.put_slice(&frame(&[ty::BYE, 0xAA]));
    Message::Ping { nonce: 2 }.encode(&mut wire).unwrap();
    tokio::spawn(async move {
        tx.write_all(&wire).await.unwrap();
        // tx dropped: EOF
    });
    let mut framed = FramedRead::new(rx, IartCodec::new());
    assert_eq!(
        framed.next().await.unwrap().unwrap(),
        Message::Ping { nonce: 1 }
    );
    let err = framed.next().await.unwrap().unwrap_err();
    assert_eq!(err.kind(), "TrailingBytes");
    // The stream pauses, then ends at EOF without ever yielding the frame after the bad one.
    let mut rest = Vec::new();
    while let Some(item) = framed.next().await {
        rest.push(item.map_err(|e| e.to_string()));
        assert!(rest.len() < 10, "the stream must end");
    }
    assert!(rest.is_empty(), "{rest:?}");
}

#[tokio::test]
async fn framed_write_sends_frames() {
    let (tx, rx) = tokio::io::duplex(1 << 16);
    let mut sink = FramedWrite::new(tx, IartCodec::new());
    sink.send(Message::Ping { nonce: 5 }).await.unwrap();
    sink.send(&Message::Bye).await.unwrap();
    drop(sink);
    let got: Vec<Message> = FramedRead::new(rx, IartCodec::new())
        .map(Result::unwrap)
        .collect()
        .await;
    assert_eq!(got, vec![Message::Ping { nonce: 5 }, Message::Bye]);
}
