// Typed values for every message of protocol v1, for the assist server and the haptic bridge alike.
// Raw bytes (mode, label, source, code, fatal, on, phase) stay raw so that a peer can receive and
// report out-of-range values instead of failing to decode them.
using System.Globalization;

namespace Iart.Client.Core
{
    /// <summary>One message of protocol v1. <see cref="Codec"/> encodes and decodes it.</summary>
    public abstract class Message
    {
        /// <summary>The type byte (see <see cref="MsgType"/>).</summary>
        public abstract byte Type { get; }

        /// <summary>The spec's name, e.g. "STATE".</summary>
        public string Name
        {
            get { return MsgType.Name(Type); }
        }

        protected static string F(double x)
        {
            return x.ToString("R", CultureInfo.InvariantCulture);
        }
    }

    /// <summary>HELLO (0x01), client to server.</summary>
    public sealed class HelloMsg : Message
    {
        public ushort Version = Protocol.Version;
        public string Client = "";
        public string Patient = "";
        public byte Mode;
        public string Model = "";
        public string Token = "";

        public override byte Type { get { return MsgType.Hello; } }

        public override string ToString()
        {
            return string.Format("HELLO(v{0}, client={1}, patient={2}, mode={3}, model={4})", Version, Client, Patient, Mode, Model);
        }
    }

    /// <summary>STATE (0x02), client to server: one 30 Hz sample of the local state.</summary>
    public sealed class StateMsg : Message
    {
        public uint Seq;
        /// <summary>Client time in seconds.</summary>
        public double T;
        /// <summary>[ex, ey, ez, e, rc, v, is_track], the paper's order. Always 7 long.</summary>
        public float[] Features = new float[Protocol.FeatureCount];
        /// <summary>Cursor position, for plots (NaN allowed).</summary>
        public Vec3 Pos;
        /// <summary>0 none, 1 off, 2 on (see <see cref="Core.Label"/>).</summary>
        public byte Label;

        public override byte Type { get { return MsgType.State; } }

        public override string ToString()
        {
            return string.Format("STATE(seq={0}, t={1}, e={2}, label={3})", Seq, F(T), F(Features[3]), Label);
        }
    }

    /// <summary>BYE (0x03), client to server.</summary>
    public sealed class ByeMsg : Message
    {
        public override byte Type { get { return MsgType.Bye; } }
        public override string ToString() { return "BYE"; }
    }

    /// <summary>PING (0x04), client to server.</summary>
    public sealed class PingMsg : Message
    {
        public uint Nonce;
        public override byte Type { get { return MsgType.Ping; } }
        public override string ToString() { return "PING(" + Nonce + ")"; }
    }

    /// <summary>WELCOME (0x81), server to client.</summary>
    public sealed class WelcomeMsg : Message
    {
        public ushort Version;
        public string Session = "";
        public string Model = "";
        public ushort Window;
        public float RateHz;
        public float Threshold;

        public override byte Type { get { return MsgType.Welcome; } }

        public override string ToString()
        {
            return string.Format("WELCOME(v{0}, session={1}, model={2}, window={3}, rate={4}, threshold={5})",
                Version, Session, Model, Window, F(RateHz), F(Threshold));
        }
    }

    /// <summary>DECISION (0x82), server to client: exactly one per STATE.</summary>
    public sealed class DecisionMsg : Message
    {
        public uint Seq;
        /// <summary>The model's probability when its window is full, NaN before.</summary>
        public float PAssist;
        public byte Assist;
        /// <summary>0 warm-up, 1 model, 2 therapist, 3 override.</summary>
        public byte Source;

        public override byte Type { get { return MsgType.Decision; } }

        public override string ToString()
        {
            return string.Format("DECISION(seq={0}, p={1}, assist={2}, source={3})", Seq, F(PAssist), Assist, Source);
        }
    }

    /// <summary>BYE_ACK (0x83), server to client.</summary>
    public sealed class ByeAckMsg : Message
    {
        public uint Samples;
        /// <summary>The CSV's path relative to the server's data directory.</summary>
        public string Recording = "";

        public override byte Type { get { return MsgType.ByeAck; } }
        public override string ToString() { return string.Format("BYE_ACK(samples={0}, recording={1})", Samples, Recording); }
    }

    /// <summary>PONG (0x84), server to client.</summary>
    public sealed class PongMsg : Message
    {
        public uint Nonce;
        public override byte Type { get { return MsgType.Pong; } }
        public override string ToString() { return "PONG(" + Nonce + ")"; }
    }

    /// <summary>ERROR (0xEE), server or bridge to client.</summary>
    public sealed class ErrorMsg : Message
    {
        public ushort Code;
        public byte Fatal;
        public uint Seq;
        public string Text = "";

        public override byte Type { get { return MsgType.Error; } }
        public override string ToString() { return string.Format("ERROR(code={0}, fatal={1}, seq={2}, {3})", Code, Fatal, Seq, Text); }
    }

    /// <summary>BRIDGE_HELLO (0x21), client to bridge.</summary>
    public sealed class BridgeHelloMsg : Message
    {
        public ushort Version = Protocol.Version;
        public string Client = "";
        /// <summary>DEVICE_STATE rate; 0 means 30.</summary>
        public ushort StreamHz;
        /// <summary>The bridge's shared secret, an optional trailing field (protocol decision 18): null = absent
        /// (the layout older peers send), which a bridge without a token accepts.</summary>
        public string Token;

        public override byte Type { get { return MsgType.BridgeHello; } }
        public override string ToString() { return string.Format("BRIDGE_HELLO(v{0}, client={1}, hz={2}, token={3})", Version, Client, StreamHz, Token == null ? "none" : "(given)"); }
    }

    /// <summary>TRAJECTORY (0x22), client to bridge: the reference curve in the device frame (mm).</summary>
    public sealed class TrajectoryMsg : Message
    {
        public Vec3[] Points = new Vec3[0];
        /// <summary>No-error zone radius r (mm); 0 = iART.</summary>
        public float Radius;

        public override byte Type { get { return MsgType.Trajectory; } }
        public override string ToString() { return string.Format("TRAJECTORY(n={0}, r={1})", Points.Length, F(Radius)); }
    }

    /// <summary>ASSIST (0x23), client to bridge.</summary>
    public sealed class AssistMsg : Message
    {
        public byte On;
        /// <summary>1 tracking (pull to the closest point), 0 returning (pull to the start point).</summary>
        public byte Phase;

        public override byte Type { get { return MsgType.Assist; } }
        public override string ToString() { return string.Format("ASSIST(on={0}, phase={1})", On, Phase); }
    }

    /// <summary>HEARTBEAT (0x24), client to bridge.</summary>
    public sealed class HeartbeatMsg : Message
    {
        public override byte Type { get { return MsgType.Heartbeat; } }
        public override string ToString() { return "HEARTBEAT"; }
    }

    /// <summary>BRIDGE_WELCOME (0xA1), bridge to client.</summary>
    public sealed class BridgeWelcomeMsg : Message
    {
        public ushort Version;
        public string Device = "";
        public float MaxForceN;
        public float ServoHz;

        public override byte Type { get { return MsgType.BridgeWelcome; } }
        public override string ToString() { return string.Format("BRIDGE_WELCOME(v{0}, device={1}, max={2} N, servo={3} Hz)", Version, Device, F(MaxForceN), F(ServoHz)); }
    }

    /// <summary>DEVICE_STATE (0xA2), bridge to client.</summary>
    public sealed class DeviceStateMsg : Message
    {
        public double T;
        public Vec3 Pos;
        public Vec3 Vel;
        public Vec3 Force;
        public byte Buttons;
        public byte AssistActive;
        /// <summary>[ex, ey, ez, e, rc, v, is_track] against the last TRAJECTORY (NaN before one).</summary>
        public float[] Features = new float[Protocol.FeatureCount];

        public override byte Type { get { return MsgType.DeviceState; } }
        public override string ToString() { return string.Format("DEVICE_STATE(t={0}, pos={1}, assist={2}, e={3})", F(T), Pos, AssistActive, F(Features[3])); }
    }
}
