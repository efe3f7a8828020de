//! iART wire protocol v1 (`shared/PROTOCOL.md`): the typed messages exchanged by a Unity task or harness
//! with the assist server and the haptic bridge, their hand-written little-endian byte layout, and a
//! `tokio_util` codec that frames them on a TCP stream. Pure values in, bytes out: no sockets, no clocks.
//!
//! # Layout
//!
//! - [`message`]: the message structs and enums (the contract other crates code against).
//! - `convert`: raw byte ↔ enum conversions (`Mode::try_from(u8)`, `ErrorCode::is_fatal`, …) and small
//!   constructors such as [`ErrorMsg::new`] and [`Decision::new`].
//! - `wire`: [`Message::encode`] (one whole frame) and [`Message::decode_body`] (one body).
//! - `codec` (the default feature `codec`): `IartCodec`, the `Decoder`/`Encoder` for `Framed`, and
//!   `ProtocolError`.
//! - [`error`]: [`DecodeError`], [`EncodeError`], [`UnknownValue`].
//!
//! # Design decisions
//!
//! The frame length counts the type byte; bodies are `1..=65536` bytes; every malformed frame is fatal
//! code 1 and poisons the codec; raw bytes with a closed set of values (`mode`, `label`, `source`, `code`)
//! decode as-is and are validated by the receiving peer; float bits (NaN payloads included) survive a
//! decode/encode round trip unchanged. The full list is in `protocol/README.md`, "Decisions", and the
//! golden vectors in `protocol/vectors/` pin the bytes.

#[cfg(feature = "codec")]
pub mod codec;
mod convert;
pub mod error;
pub mod message;
mod wire;

#[cfg(feature = "codec")]
pub use codec::{IartCodec, ProtocolError};
pub use error::{DecodeError, EncodeError, UnknownValue};
pub use message::*;
pub use wire::{type_name, HEADER_LEN, MAX_TRAJECTORY_POINTS, MIN_TRAJECTORY_POINTS};
