// iART wire protocol v1: constants, type bytes and the enums of PROTOCOL.md. No UnityEngine, no I/O.
namespace Iart.Client.Core
{
    /// <summary>Constants of protocol version 1.</summary>
    public static class Protocol
    {
        /// <summary>Protocol version carried in HELLO, WELCOME, BRIDGE_HELLO and BRIDGE_WELCOME.</summary>
        public const ushort Version = 1;
        /// <summary>Largest frame body (type byte + payload) in bytes.</summary>
        public const int MaxFrameLen = 65536;
        /// <summary>Largest <c>str</c> payload in UTF-8 bytes.</summary>
        public const int MaxStrLen = 1024;
        /// <summary>Bytes of the frame header (u32 LE body length).</summary>
        public const int HeaderLen = 4;
        /// <summary>Fewest points a TRAJECTORY may carry.</summary>
        public const int MinTrajectoryPoints = 2;
        /// <summary>Most points that fit in one body: (65536 - 1 - 4 - 4) / 12.</summary>
        public const int MaxTrajectoryPoints = (MaxFrameLen - 1 - 4 - 4) / 12;
        /// <summary>Default assist server port (127.0.0.1:5555).</summary>
        public const int DefaultServerPort = 5555;
        /// <summary>Default haptic bridge port (127.0.0.1:5556).</summary>
        public const int DefaultBridgePort = 5556;
        /// <summary>Number of local-state features: ex, ey, ez, e, rc, v, is_track.</summary>
        public const int FeatureCount = 7;
    }

    /// <summary>Type bytes, one per message.</summary>
    public static class MsgType
    {
        public const byte Hello = 0x01;
        public const byte State = 0x02;
        public const byte Bye = 0x03;
        public const byte Ping = 0x04;
        public const byte BridgeHello = 0x21;
        public const byte Trajectory = 0x22;
        public const byte Assist = 0x23;
        public const byte Heartbeat = 0x24;
        public const byte Welcome = 0x81;
        public const byte Decision = 0x82;
        public const byte ByeAck = 0x83;
        public const byte Pong = 0x84;
        public const byte BridgeWelcome = 0xA1;
        public const byte DeviceState = 0xA2;
        public const byte Error = 0xEE;

        /// <summary>The spec's name of a type byte, or null when protocol v1 defines no such type.</summary>
        public static string Name(byte type)
        {
            switch (type)
            {
                case Hello: return "HELLO";
                case State: return "STATE";
                case Bye: return "BYE";
                case Ping: return "PING";
                case BridgeHello: return "BRIDGE_HELLO";
                case Trajectory: return "TRAJECTORY";
                case Assist: return "ASSIST";
                case Heartbeat: return "HEARTBEAT";
                case Welcome: return "WELCOME";
                case Decision: return "DECISION";
                case ByeAck: return "BYE_ACK";
                case Pong: return "PONG";
                case BridgeWelcome: return "BRIDGE_WELCOME";
                case DeviceState: return "DEVICE_STATE";
                case Error: return "ERROR";
                default: return null;
            }
        }
    }

    /// <summary>Session mode: the paper's three phases.</summary>
    public enum Mode : byte
    {
        /// <summary>The therapist decides with a key; recorded as training data.</summary>
        Demonstrate = 0,
        /// <summary>The model decides; the label is the therapist's shadow key (ground truth).</summary>
        Assist = 1,
        /// <summary>The model decides unless the patient overrides.</summary>
        Dagger = 2,
    }

    /// <summary>The label byte of a STATE.</summary>
    public enum Label : byte
    {
        None = 0,
        Off = 1,
        On = 2,
    }

    /// <summary>The source byte of a DECISION: what decided <c>assist</c>.</summary>
    public enum Source : byte
    {
        WarmUp = 0,
        Model = 1,
        Therapist = 2,
        Override = 3,
    }

    /// <summary>Error codes of the spec's error table, plus the haptic bridge's 10 (device fault, fatal)
    /// and 11 (device force error: assistance latched off until an ASSIST off; not fatal), as
    /// protocol/README.md decision 16 defines them. Act on the frame's fatal byte, not on the code.</summary>
    public enum ErrorCode : ushort
    {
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

    /// <summary>A 3-vector of f32 (device frame, mm). Unity code converts to and from UnityEngine.Vector3.</summary>
    public struct Vec3
    {
        public float X;
        public float Y;
        public float Z;

        public Vec3(float x, float y, float z)
        {
            X = x;
            Y = y;
            Z = z;
        }

        public override string ToString()
        {
            return string.Format(System.Globalization.CultureInfo.InvariantCulture, "({0}, {1}, {2})", X, Y, Z);
        }
    }
}
