//! Conversions between the raw bytes carried on the wire and the protocol's enums (`Mode`, `Label`,
//! `Source`, `ErrorCode`), plus small constructors and accessors on the message structs, so that peers
//! validate raw fields in one place and build replies without repeating the spec's tables.

use std::fmt;

use crate::error::UnknownValue;
use crate::message::*;

macro_rules! byte_enum {
    ($ty:ident, $repr:ty, $what:literal, { $($variant:ident = $value:literal => $text:literal),* $(,)? }) => {
        impl TryFrom<$repr> for $ty {
            type Error = UnknownValue;

            fn try_from(value: $repr) -> Result<Self, UnknownValue> {
                match value {
                    $($value => Ok($ty::$variant),)*
                    _ => Err(UnknownValue { what: $what, value: value as u16 }),
                }
            }
        }

        impl From<$ty> for $repr {
            fn from(value: $ty) -> $repr {
                value as $repr
            }
        }

        impl fmt::Display for $ty {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(match self {
                    $($ty::$variant => $text,)*
                })
            }
        }
    };
}

byte_enum!(Mode, u8, "mode", {
    Demonstrate = 0 => "demonstrate",
    Assist = 1 => "assist",
    Dagger = 2 => "dagger",
});

byte_enum!(Label, u8, "label", {
    None = 0 => "none",
    Off = 1 => "off",
    On = 2 => "on",
});

byte_enum!(Source, u8, "source", {
    WarmUp = 0 => "warm-up",
    Model = 1 => "model",
    Therapist = 2 => "therapist",
    Override = 3 => "override",
});

byte_enum!(ErrorCode, u16, "error code", {
    Malformed = 1 => "malformed frame / unknown type / bad length",
    Version = 2 => "unsupported version / HELLO missing or repeated",
    BadPatientOrModel = 3 => "bad patient id or unknown model",
    Auth = 4 => "authentication failed",
    InvalidState = 5 => "invalid state",
    SeqNotIncreasing = 6 => "seq not increasing",
    Busy = 7 => "server busy",
    ModelFailure = 8 => "model failure",
    Storage = 9 => "storage failure",
    DeviceFault = 10 => "device fault",
    DeviceForceError = 11 => "device force error",
});

impl ErrorCode {
    /// Whether the spec's table marks this code fatal (the sender closes the connection after it).
    pub fn is_fatal(self) -> bool {
        !matches!(
            self,
            ErrorCode::InvalidState
                | ErrorCode::SeqNotIncreasing
                | ErrorCode::ModelFailure
                | ErrorCode::DeviceForceError
        )
    }

    /// The numeric code carried on the wire.
    pub fn code(self) -> u16 {
        self as u16
    }
}

impl Label {
    /// The therapist's / patient's key as a decision: `None` for [`Label::None`], else whether it says "on".
    pub fn as_assist(self) -> Option<bool> {
        match self {
            Label::None => None,
            Label::Off => Some(false),
            Label::On => Some(true),
        }
    }
}

impl Hello {
    /// The `mode` byte as a [`Mode`]; an error for values > 2.
    pub fn mode(&self) -> Result<Mode, UnknownValue> {
        Mode::try_from(self.mode)
    }
}

impl State {
    /// The `label` byte as a [`Label`]; an error for values > 2.
    pub fn label(&self) -> Result<Label, UnknownValue> {
        Label::try_from(self.label)
    }
}

impl Decision {
    /// A DECISION for `seq`, with the booleans and enums turned into their wire bytes.
    pub fn new(seq: u32, p_assist: f32, assist: bool, source: Source) -> Self {
        Decision {
            seq,
            p_assist,
            assist: assist as u8,
            source: source.into(),
        }
    }

    /// The `source` byte as a [`Source`]; an error for values > 3.
    pub fn source(&self) -> Result<Source, UnknownValue> {
        Source::try_from(self.source)
    }
}

impl ErrorMsg {
    /// An ERROR with `fatal` taken from the spec's table and `message` cut (at a character boundary) to
    /// the 1024 bytes a `str` may hold, so the result always encodes.
    pub fn new(code: ErrorCode, seq: u32, message: impl Into<String>) -> Self {
        let mut message = message.into();
        if message.len() > MAX_STR_LEN {
            let mut cut = MAX_STR_LEN;
            while !message.is_char_boundary(cut) {
                cut -= 1;
            }
            message.truncate(cut);
        }
        ErrorMsg {
            code: code.code(),
            fatal: code.is_fatal() as u8,
            seq,
            message,
        }
    }

    /// The `code` as a known [`ErrorCode`]; an error (carrying the raw value) for codes protocol v1 does
    /// not define, which still decode.
    pub fn error_code(&self) -> Result<ErrorCode, UnknownValue> {
        ErrorCode::try_from(self.code)
    }

    /// Whether the sender marked this error fatal (`fatal != 0`).
    pub fn is_fatal(&self) -> bool {
        self.fatal != 0
    }
}

impl From<ErrorMsg> for Message {
    fn from(value: ErrorMsg) -> Self {
        Message::Error(value)
    }
}

impl From<Decision> for Message {
    fn from(value: Decision) -> Self {
        Message::Decision(value)
    }
}

impl From<State> for Message {
    fn from(value: State) -> Self {
        Message::State(value)
    }
}

impl From<DeviceState> for Message {
    fn from(value: DeviceState) -> Self {
        Message::DeviceState(value)
    }
}

impl fmt::Display for Message {
    /// A one-line summary for logs: the name and the most telling fields, never a whole trajectory.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = self.name();
        match self {
            Message::Hello(h) => write!(
                f,
                "{name} v{} client={:?} patient={:?} mode={} model={:?}",
                h.version, h.client, h.patient, h.mode, h.model
            ),
            Message::State(s) => write!(f, "{name} seq={} t={} label={}", s.seq, s.t, s.label),
            Message::Ping { nonce } | Message::Pong { nonce } => write!(f, "{name} nonce={nonce}"),
            Message::Welcome(w) => write!(
                f,
                "{name} v{} session={:?} model={:?} window={}",
                w.version, w.session, w.model, w.window
            ),
            Message::Decision(d) => write!(
                f,
                "{name} seq={} p={} assist={} source={}",
                d.seq, d.p_assist, d.assist, d.source
            ),
            Message::ByeAck(b) => write!(
                f,
                "{name} samples={} recording={:?}",
                b.samples, b.recording
            ),
            Message::Error(e) => write!(
                f,
                "{name} code={} fatal={} seq={} {:?}",
                e.code, e.fatal, e.seq, e.message
            ),
            Message::BridgeHello(b) => write!(
                f,
                "{name} v{} client={:?} stream_hz={} token={}",
                b.version,
                b.client,
                b.stream_hz,
                match &b.token {
                    None => "none",
                    Some(_) => "(given)",
                }
            ),
            Message::Trajectory(t) => {
                write!(f, "{name} n={} radius={}", t.points.len(), t.radius)
            }
            Message::Assist(a) => write!(f, "{name} on={} phase={}", a.on, a.phase),
            Message::BridgeWelcome(b) => write!(
                f,
                "{name} v{} device={:?} max_force_n={} servo_hz={}",
                b.version, b.device, b.max_force_n, b.servo_hz
            ),
            Message::DeviceState(d) => write!(
                f,
                "{name} t={} buttons={} assist_active={}",
                d.t, d.buttons, d.assist_active
            ),
            Message::Bye | Message::Heartbeat => f.write_str(name),
        }
    }
}
