//! Property tests: for every message type, random messages (floats from random bits, so every NaN
//! payload, infinity and subnormal occurs; strings up to the 1024-byte limit) encode, travel through the
//! codec split at random points, and decode to the same message, float bits included.

mod common;

use bytes::BytesMut;
use common::{compare, Floats};
use iart_protocol::*;
use proptest::prelude::*;
use proptest::sample::Index;
use tokio_util::codec::Decoder;

fn f32_bits() -> impl Strategy<Value = f32> {
    prop_oneof![
        any::<u32>().prop_map(f32::from_bits),
        prop_oneof![
            Just(f32::NAN),
            Just(f32::INFINITY),
            Just(f32::NEG_INFINITY),
            Just(-0.0f32),
            Just(0.0f32),
        ],
    ]
}

fn f64_bits() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<u64>().prop_map(f64::from_bits),
        Just(f64::NAN),
        Just(f64::INFINITY),
    ]
}

/// Any UTF-8 string of at most 1024 bytes (cut at a character boundary).
fn wire_str() -> impl Strategy<Value = String> {
    prop_oneof![
        3 => "\\PC{0,40}",
        1 => "[a-z\u{e9}\u{20ac}\u{1f916}]{300,400}",
    ]
    .prop_map(|mut s| {
        let mut cut = s.len().min(MAX_STR_LEN);
        while !s.is_char_boundary(cut) {
            cut -= 1;
        }
        s.truncate(cut);
        s
    })
}

fn vec3() -> impl Strategy<Value = [f32; 3]> {
    [f32_bits(), f32_bits(), f32_bits()]
}

fn features() -> impl Strategy<Value = [f32; 7]> {
    [
        f32_bits(),
        f32_bits(),
        f32_bits(),
        f32_bits(),
        f32_bits(),
        f32_bits(),
        f32_bits(),
    ]
}

fn hello() -> impl Strategy<Value = Message> {
    (
        any::<u16>(),
        wire_str(),
        wire_str(),
        any::<u8>(),
        wire_str(),
        wire_str(),
    )
        .prop_map(|(version, client, patient, mode, model, token)| {
            Message::Hello(Hello {
                version,
                client,
                patient,
                mode,
                model,
                token,
            })
        })
}

fn state() -> impl Strategy<Value = Message> {
    (any::<u32>(), f64_bits(), features(), vec3(), any::<u8>()).prop_map(
        |(seq, t, features, pos, label)| {
            Message::State(State {
                seq,
                t,
                features,
                pos,
                label,
            })
        },
    )
}

fn bye() -> impl Strategy<Value = Message> {
    Just(Message::Bye)
}

fn ping() -> impl Strategy<Value = Message> {
    any::<u32>().prop_map(|nonce| Message::Ping { nonce })
}

fn welcome() -> impl Strategy<Value = Message> {
    (
        any::<u16>(),
        wire_str(),
        wire_str(),
        any::<u16>(),
        f32_bits(),
        f32_bits(),
    )
        .prop_map(|(version, session, model, window, rate_hz, threshold)| {
            Message::Welcome(Welcome {
                version,
                session,
                model,
                window,
                rate_hz,
                threshold,
            })
        })
}

fn decision() -> impl Strategy<Value = Message> {
    (any::<u32>(), f32_bits(), any::<u8>(), any::<u8>()).prop_map(
        |(seq, p_assist, assist, source)| {
            Message::Decision(Decision {
                seq,
                p_assist,
                assist,
                source,
            })
        },
    )
}

fn bye_ack() -> impl Strategy<Value = Message> {
    (any::<u32>(), wire_str())
        .prop_map(|(samples, recording)| Message::ByeAck(ByeAck { samples, recording }))
}

fn pong() -> impl Strategy<Value = Message> {
    any::<u32>().prop_map(|nonce| Message::Pong { nonce })
}

fn error() -> impl Strategy<Value = Message> {
    (any::<u16>(), any::<u8>(), any::<u32>(), wire_str()).prop_map(|(code, fatal, seq, message)| {
        Message::Error(ErrorMsg {
            code,
            fatal,
            seq,
            message,
        })
    })
}

fn bridge_hello() -> impl Strategy<Value = Message> {
    (
        any::<u16>(),
        wire_str(),
        any::<u16>(),
        proptest::option::of(wire_str()),
    )
        .prop_map(|(version, client, stream_hz, token)| {
            Message::BridgeHello(BridgeHello {
                version,
                client,
                stream_hz,
                token,
            })
        })
}

fn trajectory() -> impl Strategy<Value = Message> {
    (
        prop_oneof![
            20 => prop::collection::vec(vec3(), MIN_TRAJECTORY_POINTS..64),
            1 => prop::collection::vec(vec3(), MAX_TRAJECTORY_POINTS - 2..=MAX_TRAJECTORY_POINTS),
        ],
        f32_bits(),
    )
        .prop_map(|(points, radius)| Message::Trajectory(Trajectory { points, radius }))
}

fn assist() -> impl Strategy<Value = Message> {
    (any::<u8>(), any::<u8>()).prop_map(|(on, phase)| Message::Assist(Assist { on, phase }))
}

fn heartbeat() -> impl Strategy<Value = Message> {
    Just(Message::Heartbeat)
}

fn bridge_welcome() -> impl Strategy<Value = Message> {
    (any::<u16>(), wire_str(), f32_bits(), f32_bits()).prop_map(
        |(version, device, max_force_n, servo_hz)| {
            Message::BridgeWelcome(BridgeWelcome {
                version,
                device,
                max_force_n,
                servo_hz,
            })
        },
    )
}

fn device_state() -> impl Strategy<Value = Message> {
    (
        f64_bits(),
        vec3(),
        vec3(),
        vec3(),
        any::<u8>(),
        any::<u8>(),
        features(),
    )
        .prop_map(|(t, pos, vel, force, buttons, assist_active, features)| {
            Message::DeviceState(DeviceState {
                t,
                pos,
                vel,
                force,
                buttons,
                assist_active,
                features,
            })
        })
}

fn any_message() -> impl Strategy<Value = Message> {
    prop_oneof![
        hello(),
        state(),
        bye(),
        ping(),
        welcome(),
        decision(),
        bye_ack(),
        pong(),
        error(),
        bridge_hello(),
        trajectory(),
        assist(),
        heartbeat(),
        bridge_welcome(),
        device_state(),
    ]
}

/// Encode `msgs` back to back, feed the bytes to one codec in chunks cut at `splits`, and check that
/// exactly `msgs` come out, bit for bit, with nothing left over.
fn check_round_trip(msgs: &[Message], splits: &[Index]) -> Result<(), TestCaseError> {
    let mut wire = BytesMut::new();
    for m in msgs {
        let before = wire.len();
        m.encode(&mut wire)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(
            wire.len() - before,
            HEADER_LEN + m.body_len(),
            "frame size of {}",
            m.name()
        );
    }
    let mut cuts: Vec<usize> = splits.iter().map(|i| i.index(wire.len() + 1)).collect();
    cuts.push(0);
    cuts.push(wire.len());
    cuts.sort_unstable();
    cuts.dedup();

    let mut codec = IartCodec::new();
    let mut buf = BytesMut::new();
    let mut got = Vec::new();
    for pair in cuts.windows(2) {
        buf.extend_from_slice(&wire[pair[0]..pair[1]]);
        while let Some(m) = codec
            .decode(&mut buf)
            .map_err(|e| TestCaseError::fail(e.to_string()))?
        {
            got.push(m);
        }
    }
    prop_assert!(codec
        .decode_eof(&mut buf)
        .map_err(|e| TestCaseError::fail(e.to_string()))?
        .is_none());
    prop_assert!(buf.is_empty());
    prop_assert_eq!(got.len(), msgs.len());
    for (g, m) in got.iter().zip(msgs) {
        compare(g, m, Floats::Bitwise).map_err(TestCaseError::fail)?;
    }
    Ok(())
}

macro_rules! round_trip_tests {
    ($($test:ident => $strategy:expr;)*) => {
        proptest! {
            #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]
            $(
                #[test]
                fn $test(
                    msgs in prop::collection::vec($strategy, 1..4),
                    splits in prop::collection::vec(any::<Index>(), 0..8),
                ) {
                    check_round_trip(&msgs, &splits)?;
                }
            )*
        }
    };
}

round_trip_tests! {
    round_trip_hello => hello();
    round_trip_state => state();
    round_trip_bye => bye();
    round_trip_ping => ping();
    round_trip_welcome => welcome();
    round_trip_decision => decision();
    round_trip_bye_ack => bye_ack();
    round_trip_pong => pong();
    round_trip_error => error();
    round_trip_bridge_hello => bridge_hello();
    round_trip_trajectory => trajectory();
    round_trip_assist => assist();
    round_trip_heartbeat => heartbeat();
    round_trip_bridge_welcome => bridge_welcome();
    round_trip_device_state => device_state();
    round_trip_mixed_stream => any_message();
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// Arbitrary bytes never panic the decoder, and once it errors it stays quiet.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        let mut codec = IartCodec::new();
        let mut buf = BytesMut::from(&bytes[..]);
        let mut errors = 0;
        for _ in 0..bytes.len() + 2 {
            match codec.decode(&mut buf) {
                Ok(Some(m)) => {
                    // Whatever decodes re-encodes to a frame that decodes to the same thing.
                    let again = Message::decode_body(&m.to_frame().unwrap()[4..]).unwrap();
                    compare(&again, &m, Floats::Bitwise).map_err(TestCaseError::fail)?;
                }
                Ok(None) => break,
                Err(_) => errors += 1,
            }
        }
        prop_assert!(errors <= 1);
    }
}
