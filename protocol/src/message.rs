//! Typed values for every message of iART wire protocol v1 (`../shared/PROTOCOL.md`), for the assist server
//! and the haptic bridge alike; this file is the contract the server, the bridge, the harness and the C#
//! client are written against, and it holds no I/O.

/// Protocol version carried in HELLO, WELCOME, BRIDGE_HELLO and BRIDGE_WELCOME.
pub const VERSION: u16 = 1;
/// Largest allowed frame body (type byte + payload), in bytes.
pub const MAX_FRAME_LEN: usize = 65536;
/// Largest allowed `str` payload, in bytes of UTF-8.
pub const MAX_STR_LEN: usize = 1024;

/// Type bytes, one per message.
pub mod ty {
    pub const HELLO: u8 = 0x01;
    pub const STATE: u8 = 0x02;
    pub const BYE: u8 = 0x03;
    pub const PING: u8 = 0x04;
    pub const BRIDGE_HELLO: u8 = 0x21;
    pub const TRAJECTORY: u8 = 0x22;
    pub const ASSIST: u8 = 0x23;
    pub const HEARTBEAT: u8 = 0x24;
    pub const WELCOME: u8 = 0x81;
    pub const DECISION: u8 = 0x82;
    pub const BYE_ACK: u8 = 0x83;
    pub const PONG: u8 = 0x84;
    pub const BRIDGE_WELCOME: u8 = 0xA1;
    pub const DEVICE_STATE: u8 = 0xA2;
    pub const ERROR: u8 = 0xEE;
}

/// Session mode: the paper's three phases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Mode {
    /// The therapist decides with a key; recorded as training data (chi).
    Demonstrate = 0,
    /// The model decides; `label` is the therapist's shadow key (ground truth).
    Assist = 1,
    /// The model decides unless the patient overrides; overridden rows are chi_o.
    Dagger = 2,
}

/// The `label` byte of a STATE: 0 none, 1 off, 2 on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Label {
    None = 0,
    Off = 1,
    On = 2,
}

/// The `source` byte of a DECISION: what decided `assist`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Source {
    WarmUp = 0,
    Model = 1,
    Therapist = 2,
    Override = 3,
}

/// Error codes of the spec's error table, and the two the haptic bridge adds (`protocol/README.md`
/// decision 16): 10 device fault (fatal) and 11 device force error (not fatal).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum ErrorCode {
    Malformed = 1,
    Version = 2,
    BadPatientOrModel = 3,
    Auth = 4,
    InvalidState = 5,
    SeqNotIncreasing = 6,
    Busy = 7,
    ModelFailure = 8,
    Storage = 9,
    DeviceFault = 10,
    DeviceForceError = 11,
}

/// HELLO (0x01), client -> server. `mode` stays a raw byte so a server can answer a bad one with ERROR.
#[derive(Debug, Clone, PartialEq)]
pub struct Hello {
    pub version: u16,
    pub client: String,
    pub patient: String,
    pub mode: u8,
    pub model: String,
    pub token: String,
}

/// STATE (0x02), client -> server: one 30 Hz sample of the local state.
/// `label` stays a raw byte so the server can answer a value > 2 with ERROR 5.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub seq: u32,
    pub t: f64,
    /// `[ex, ey, ez, e, rc, v, is_track]`, in the paper's order.
    pub features: [f32; 7],
    pub pos: [f32; 3],
    pub label: u8,
}

/// WELCOME (0x81), server -> client.
#[derive(Debug, Clone, PartialEq)]
pub struct Welcome {
    pub version: u16,
    pub session: String,
    pub model: String,
    pub window: u16,
    pub rate_hz: f32,
    pub threshold: f32,
}

/// DECISION (0x82), server -> client: exactly one per STATE.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub seq: u32,
    pub p_assist: f32,
    pub assist: u8,
    pub source: u8,
}

/// BYE_ACK (0x83), server -> client.
#[derive(Debug, Clone, PartialEq)]
pub struct ByeAck {
    pub samples: u32,
    /// The CSV's path relative to the server's data directory.
    pub recording: String,
}

/// ERROR (0xEE), server or bridge -> client. `code` stays raw so unknown codes still decode.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorMsg {
    pub code: u16,
    pub fatal: u8,
    pub seq: u32,
    pub message: String,
}

/// BRIDGE_HELLO (0x21), client -> bridge.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeHello {
    pub version: u16,
    pub client: String,
    /// DEVICE_STATE rate; 0 means 30.
    pub stream_hz: u16,
    /// The bridge's shared secret, an optional trailing `str` (decision 18): `None` = the field is absent
    /// (the v1 layout every older client sends), which a bridge without a token accepts.
    pub token: Option<String>,
}

/// TRAJECTORY (0x22), client -> bridge: the reference curve in the device frame (mm).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub points: Vec<[f32; 3]>,
    /// No-error zone radius r (mm); 0 = iART.
    pub radius: f32,
}

/// ASSIST (0x23), client -> bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Assist {
    pub on: u8,
    /// 1 tracking (pull to the closest point), 0 returning (pull to the start point).
    pub phase: u8,
}

/// BRIDGE_WELCOME (0xA1), bridge -> client.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeWelcome {
    pub version: u16,
    pub device: String,
    pub max_force_n: f32,
    pub servo_hz: f32,
}

/// DEVICE_STATE (0xA2), bridge -> client.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceState {
    pub t: f64,
    pub pos: [f32; 3],
    pub vel: [f32; 3],
    pub force: [f32; 3],
    pub buttons: u8,
    pub assist_active: u8,
    /// `[ex, ey, ez, e, rc, v, is_track]` against the last TRAJECTORY (NaN before one).
    pub features: [f32; 7],
}

/// Every message of protocol v1, in both directions and for both peers.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    Hello(Hello),
    State(State),
    Bye,
    Ping { nonce: u32 },
    Welcome(Welcome),
    Decision(Decision),
    ByeAck(ByeAck),
    Pong { nonce: u32 },
    Error(ErrorMsg),
    BridgeHello(BridgeHello),
    Trajectory(Trajectory),
    Assist(Assist),
    Heartbeat,
    BridgeWelcome(BridgeWelcome),
    DeviceState(DeviceState),
}
