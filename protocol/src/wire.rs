//! The hand-written byte layout of every message: `Message::encode` writes one whole frame (u32 LE length,
//! type byte, payload) and `Message::decode_body` parses one body, field by field, with no I/O and no
//! framing state; the tokio codec in `codec.rs` is a thin layer over these two.

use bytes::{BufMut, BytesMut};

use crate::error::{DecodeError, EncodeError};
use crate::message::*;

/// Bytes of the frame header (the u32 LE body length).
pub const HEADER_LEN: usize = 4;
/// Fewest points a TRAJECTORY may carry (one segment).
pub const MIN_TRAJECTORY_POINTS: usize = 2;
/// Most points a TRAJECTORY can carry inside one 65536-byte body: `(65536 - 1 - 4 - 4) / 12`.
pub const MAX_TRAJECTORY_POINTS: usize = (MAX_FRAME_LEN - 1 - 4 - 4) / 12;

impl Message {
    /// The type byte of this message (see [`crate::ty`]).
    pub fn type_byte(&self) -> u8 {
        match self {
            Message::Hello(_) => ty::HELLO,
            Message::State(_) => ty::STATE,
            Message::Bye => ty::BYE,
            Message::Ping { .. } => ty::PING,
            Message::Welcome(_) => ty::WELCOME,
            Message::Decision(_) => ty::DECISION,
            Message::ByeAck(_) => ty::BYE_ACK,
            Message::Pong { .. } => ty::PONG,
            Message::Error(_) => ty::ERROR,
            Message::BridgeHello(_) => ty::BRIDGE_HELLO,
            Message::Trajectory(_) => ty::TRAJECTORY,
            Message::Assist(_) => ty::ASSIST,
            Message::Heartbeat => ty::HEARTBEAT,
            Message::BridgeWelcome(_) => ty::BRIDGE_WELCOME,
            Message::DeviceState(_) => ty::DEVICE_STATE,
        }
    }

    /// The spec's name of this message, e.g. `"STATE"`.
    pub fn name(&self) -> &'static str {
        type_name(self.type_byte()).unwrap_or("?")
    }

    /// Length of the body (type byte + payload) this message encodes to, before any validity check.
    pub fn body_len(&self) -> usize {
        let s = |s: &String| 2 + s.len();
        1 + match self {
            Message::Hello(h) => 2 + s(&h.client) + s(&h.patient) + 1 + s(&h.model) + s(&h.token),
            Message::State(_) => 4 + 8 + 7 * 4 + 12 + 1,
            Message::Bye | Message::Heartbeat => 0,
            Message::Ping { .. } | Message::Pong { .. } => 4,
            Message::Welcome(w) => 2 + s(&w.session) + s(&w.model) + 2 + 4 + 4,
            Message::Decision(_) => 4 + 4 + 1 + 1,
            Message::ByeAck(b) => 4 + s(&b.recording),
            Message::Error(e) => 2 + 1 + 4 + s(&e.message),
            Message::BridgeHello(b) => 2 + s(&b.client) + 2 + b.token.as_ref().map_or(0, s),
            Message::Trajectory(t) => 4 + 12 * t.points.len() + 4,
            Message::Assist(_) => 2,
            Message::BridgeWelcome(b) => 2 + s(&b.device) + 4 + 4,
            Message::DeviceState(_) => 8 + 3 * 12 + 1 + 1 + 7 * 4,
        }
    }

    /// Append this message as one full frame (u32 LE length + type + payload) to `dst`.
    ///
    /// Refuses a `str` longer than 1024 bytes, a body longer than 65536 bytes and a TRAJECTORY of fewer than
    /// two points; on error `dst` is left exactly as it was.
    pub fn encode(&self, dst: &mut BytesMut) -> Result<(), EncodeError> {
        let body_len = self.body_len();
        if body_len > MAX_FRAME_LEN {
            return Err(EncodeError::FrameTooLong {
                message: self.name(),
                len: body_len,
            });
        }
        let start = dst.len();
        dst.reserve(HEADER_LEN + body_len);
        dst.put_u32_le(body_len as u32);
        let result = self.encode_body_unchecked(dst);
        if result.is_err() {
            dst.truncate(start);
        }
        debug_assert!(result.is_err() || dst.len() - start == HEADER_LEN + body_len);
        result
    }

    /// Encode into a fresh `Vec` holding one full frame; a convenience for tests and tools.
    pub fn to_frame(&self) -> Result<Vec<u8>, EncodeError> {
        let mut buf = BytesMut::with_capacity(HEADER_LEN + self.body_len());
        self.encode(&mut buf)?;
        Ok(buf.to_vec())
    }

    fn encode_body_unchecked(&self, dst: &mut BytesMut) -> Result<(), EncodeError> {
        let name = self.name();
        let put_str = |dst: &mut BytesMut, field: &'static str, s: &str| {
            if s.len() > MAX_STR_LEN {
                return Err(EncodeError::StringTooLong {
                    message: name,
                    field,
                    len: s.len(),
                });
            }
            dst.put_u16_le(s.len() as u16);
            dst.put_slice(s.as_bytes());
            Ok(())
        };
        let put_f32s = |dst: &mut BytesMut, xs: &[f32]| {
            for x in xs {
                dst.put_f32_le(*x);
            }
        };
        dst.put_u8(self.type_byte());
        match self {
            Message::Hello(h) => {
                dst.put_u16_le(h.version);
                put_str(dst, "client", &h.client)?;
                put_str(dst, "patient", &h.patient)?;
                dst.put_u8(h.mode);
                put_str(dst, "model", &h.model)?;
                put_str(dst, "token", &h.token)?;
            }
            Message::State(s) => {
                dst.put_u32_le(s.seq);
                dst.put_f64_le(s.t);
                put_f32s(dst, &s.features);
                put_f32s(dst, &s.pos);
                dst.put_u8(s.label);
            }
            Message::Bye | Message::Heartbeat => {}
            Message::Ping { nonce } | Message::Pong { nonce } => dst.put_u32_le(*nonce),
            Message::Welcome(w) => {
                dst.put_u16_le(w.version);
                put_str(dst, "session", &w.session)?;
                put_str(dst, "model", &w.model)?;
                dst.put_u16_le(w.window);
                dst.put_f32_le(w.rate_hz);
                dst.put_f32_le(w.threshold);
            }
            Message::Decision(d) => {
                dst.put_u32_le(d.seq);
                dst.put_f32_le(d.p_assist);
                dst.put_u8(d.assist);
                dst.put_u8(d.source);
            }
            Message::ByeAck(b) => {
                dst.put_u32_le(b.samples);
                put_str(dst, "recording", &b.recording)?;
            }
            Message::Error(e) => {
                dst.put_u16_le(e.code);
                dst.put_u8(e.fatal);
                dst.put_u32_le(e.seq);
                put_str(dst, "message", &e.message)?;
            }
            Message::BridgeHello(b) => {
                dst.put_u16_le(b.version);
                put_str(dst, "client", &b.client)?;
                dst.put_u16_le(b.stream_hz);
                if let Some(t) = &b.token {
                    put_str(dst, "token", t)?;
                }
            }
            Message::Trajectory(t) => {
                if t.points.len() < MIN_TRAJECTORY_POINTS {
                    return Err(EncodeError::TrajectoryTooShort { n: t.points.len() });
                }
                dst.put_u32_le(t.points.len() as u32);
                for p in &t.points {
                    put_f32s(dst, p);
                }
                dst.put_f32_le(t.radius);
            }
            Message::Assist(a) => {
                dst.put_u8(a.on);
                dst.put_u8(a.phase);
            }
            Message::BridgeWelcome(b) => {
                dst.put_u16_le(b.version);
                put_str(dst, "device", &b.device)?;
                dst.put_f32_le(b.max_force_n);
                dst.put_f32_le(b.servo_hz);
            }
            Message::DeviceState(d) => {
                dst.put_f64_le(d.t);
                put_f32s(dst, &d.pos);
                put_f32s(dst, &d.vel);
                put_f32s(dst, &d.force);
                dst.put_u8(d.buttons);
                dst.put_u8(d.assist_active);
                put_f32s(dst, &d.features);
            }
        }
        Ok(())
    }

    /// Decode one frame body: the type byte followed by exactly that type's payload.
    ///
    /// Raw bytes such as `mode`, `label`, `source`, `code` and `fatal` are not range-checked here; the
    /// receiving peer validates them (see the crate README, "Decisions").
    pub fn decode_body(body: &[u8]) -> Result<Message, DecodeError> {
        if body.len() > MAX_FRAME_LEN {
            return Err(DecodeError::BodyTooLong { len: body.len() });
        }
        let (&ty, payload) = body.split_first().ok_or(DecodeError::Empty)?;
        let message = type_name(ty).ok_or(DecodeError::UnknownType { ty })?;
        let mut r = Reader {
            buf: payload,
            message,
        };
        let msg = match ty {
            ty::HELLO => Message::Hello(Hello {
                version: r.u16("version")?,
                client: r.str("client")?,
                patient: r.str("patient")?,
                mode: r.u8("mode")?,
                model: r.str("model")?,
                token: r.str("token")?,
            }),
            ty::STATE => Message::State(State {
                seq: r.u32("seq")?,
                t: r.f64("t")?,
                features: r.features()?,
                pos: r.vec3("pos")?,
                label: r.u8("label")?,
            }),
            ty::BYE => Message::Bye,
            ty::PING => Message::Ping {
                nonce: r.u32("nonce")?,
            },
            ty::WELCOME => Message::Welcome(Welcome {
                version: r.u16("version")?,
                session: r.str("session")?,
                model: r.str("model")?,
                window: r.u16("window")?,
                rate_hz: r.f32("rate_hz")?,
                threshold: r.f32("threshold")?,
            }),
            ty::DECISION => Message::Decision(Decision {
                seq: r.u32("seq")?,
                p_assist: r.f32("p_assist")?,
                assist: r.u8("assist")?,
                source: r.u8("source")?,
            }),
            ty::BYE_ACK => Message::ByeAck(ByeAck {
                samples: r.u32("samples")?,
                recording: r.str("recording")?,
            }),
            ty::PONG => Message::Pong {
                nonce: r.u32("nonce")?,
            },
            ty::ERROR => Message::Error(ErrorMsg {
                code: r.u16("code")?,
                fatal: r.u8("fatal")?,
                seq: r.u32("seq")?,
                message: r.str("message")?,
            }),
            ty::BRIDGE_HELLO => Message::BridgeHello(BridgeHello {
                version: r.u16("version")?,
                client: r.str("client")?,
                stream_hz: r.u16("stream_hz")?,
                // Optional trailing field: present exactly when bytes remain (then it must be one whole
                // `str`, and anything after it is still TrailingBytes).
                token: if r.buf.is_empty() {
                    None
                } else {
                    Some(r.str("token")?)
                },
            }),
            ty::TRAJECTORY => {
                let n = r.u32("n")?;
                if (n as usize) < MIN_TRAJECTORY_POINTS {
                    return Err(DecodeError::TrajectoryTooShort { n });
                }
                // Check the whole point array is there before allocating for it: `n` is untrusted.
                let need = (n as usize).saturating_mul(12);
                r.need("points", need)?;
                let mut points = Vec::with_capacity(n as usize);
                for _ in 0..n {
                    points.push(r.vec3("points")?);
                }
                Message::Trajectory(Trajectory {
                    points,
                    radius: r.f32("radius")?,
                })
            }
            ty::ASSIST => Message::Assist(Assist {
                on: r.u8("on")?,
                phase: r.u8("phase")?,
            }),
            ty::HEARTBEAT => Message::Heartbeat,
            ty::BRIDGE_WELCOME => Message::BridgeWelcome(BridgeWelcome {
                version: r.u16("version")?,
                device: r.str("device")?,
                max_force_n: r.f32("max_force_n")?,
                servo_hz: r.f32("servo_hz")?,
            }),
            ty::DEVICE_STATE => Message::DeviceState(DeviceState {
                t: r.f64("t")?,
                pos: r.vec3("pos")?,
                vel: r.vec3("vel")?,
                force: r.vec3("force")?,
                buttons: r.u8("buttons")?,
                assist_active: r.u8("assist_active")?,
                features: r.features()?,
            }),
            _ => unreachable!("type_name accepted 0x{ty:02x}"),
        };
        r.finish()?;
        Ok(msg)
    }
}

/// The spec's name for a type byte, or `None` for a type protocol v1 does not define.
pub fn type_name(ty: u8) -> Option<&'static str> {
    Some(match ty {
        ty::HELLO => "HELLO",
        ty::STATE => "STATE",
        ty::BYE => "BYE",
        ty::PING => "PING",
        ty::BRIDGE_HELLO => "BRIDGE_HELLO",
        ty::TRAJECTORY => "TRAJECTORY",
        ty::ASSIST => "ASSIST",
        ty::HEARTBEAT => "HEARTBEAT",
        ty::WELCOME => "WELCOME",
        ty::DECISION => "DECISION",
        ty::BYE_ACK => "BYE_ACK",
        ty::PONG => "PONG",
        ty::BRIDGE_WELCOME => "BRIDGE_WELCOME",
        ty::DEVICE_STATE => "DEVICE_STATE",
        ty::ERROR => "ERROR",
        _ => return None,
    })
}

/// Field-by-field reader over one payload; every error names the message and the field.
struct Reader<'a> {
    buf: &'a [u8],
    message: &'static str,
}

impl<'a> Reader<'a> {
    fn need(&self, field: &'static str, need: usize) -> Result<(), DecodeError> {
        if self.buf.len() < need {
            return Err(DecodeError::Truncated {
                message: self.message,
                field,
                need,
                have: self.buf.len(),
            });
        }
        Ok(())
    }

    fn take<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], DecodeError> {
        self.need(field, N)?;
        let (head, rest) = self.buf.split_at(N);
        self.buf = rest;
        Ok(head.try_into().expect("split_at gave N bytes"))
    }

    fn u8(&mut self, field: &'static str) -> Result<u8, DecodeError> {
        Ok(self.take::<1>(field)?[0])
    }

    fn u16(&mut self, field: &'static str) -> Result<u16, DecodeError> {
        self.take(field).map(u16::from_le_bytes)
    }

    fn u32(&mut self, field: &'static str) -> Result<u32, DecodeError> {
        self.take(field).map(u32::from_le_bytes)
    }

    fn f32(&mut self, field: &'static str) -> Result<f32, DecodeError> {
        // from_le_bytes is a bit copy: NaN payloads survive.
        self.take(field).map(f32::from_le_bytes)
    }

    fn f64(&mut self, field: &'static str) -> Result<f64, DecodeError> {
        self.take(field).map(f64::from_le_bytes)
    }

    fn vec3(&mut self, field: &'static str) -> Result<[f32; 3], DecodeError> {
        Ok([self.f32(field)?, self.f32(field)?, self.f32(field)?])
    }

    fn features(&mut self) -> Result<[f32; 7], DecodeError> {
        const NAMES: [&str; 7] = ["ex", "ey", "ez", "e", "rc", "v", "is_track"];
        let mut out = [0.0; 7];
        for (slot, name) in out.iter_mut().zip(NAMES) {
            *slot = self.f32(name)?;
        }
        Ok(out)
    }

    fn str(&mut self, field: &'static str) -> Result<String, DecodeError> {
        let len = self.u16(field)? as usize;
        if len > MAX_STR_LEN {
            return Err(DecodeError::StringTooLong {
                message: self.message,
                field,
                len,
            });
        }
        self.need(field, len)?;
        let (head, rest) = self.buf.split_at(len);
        self.buf = rest;
        match std::str::from_utf8(head) {
            Ok(s) => Ok(s.to_owned()),
            Err(e) => Err(DecodeError::InvalidUtf8 {
                message: self.message,
                field,
                valid_up_to: e.valid_up_to(),
            }),
        }
    }

    fn finish(self) -> Result<(), DecodeError> {
        if self.buf.is_empty() {
            Ok(())
        } else {
            Err(DecodeError::TrailingBytes {
                message: self.message,
                extra: self.buf.len(),
            })
        }
    }
}
