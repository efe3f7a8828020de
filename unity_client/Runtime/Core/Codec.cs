// The byte layout of every message of protocol v1: Codec.Encode writes one whole frame (u32 LE length, type
// byte, payload) and Codec.DecodeBody parses one body. Little-endian through explicit byte operations, so the
// result does not depend on the machine's endianness. Pure: no sockets, no clocks.
using System;
using System.Runtime.InteropServices;
using System.Text;

namespace Iart.Client.Core
{
    /// <summary>Encoder and decoder for the bodies and frames of protocol v1.</summary>
    public static class Codec
    {
        static readonly UTF8Encoding StrictUtf8 = new UTF8Encoding(false, true);

        [StructLayout(LayoutKind.Explicit)]
        struct FloatBits
        {
            [FieldOffset(0)] public float F;
            [FieldOffset(0)] public uint U;
        }

        /// <summary>The raw IEEE-754 bits of a float (NaN payloads preserved).</summary>
        public static uint SingleToBits(float x)
        {
            FloatBits b = default(FloatBits);
            b.F = x;
            return b.U;
        }

        /// <summary>The float with these IEEE-754 bits.</summary>
        public static float BitsToSingle(uint u)
        {
            FloatBits b = default(FloatBits);
            b.U = u;
            return b.F;
        }

        /// <summary>Encode one message as a full frame: u32 LE body length, type byte, payload.</summary>
        /// <exception cref="EncodeException">a str over 1024 bytes, a body over 65536 bytes, a TRAJECTORY of
        /// fewer than 2 points, a null or wrongly sized field.</exception>
        public static byte[] Encode(Message m)
        {
            if (m == null) throw new ArgumentNullException("m");
            Writer w = new Writer(m.Name, 64);
            w.U32(0); // length, patched below
            w.U8(m.Type);
            switch (m.Type)
            {
                case MsgType.Hello:
                {
                    HelloMsg h = (HelloMsg)m;
                    w.U16(h.Version);
                    w.Str("client", h.Client);
                    w.Str("patient", h.Patient);
                    w.U8(h.Mode);
                    w.Str("model", h.Model);
                    w.Str("token", h.Token);
                    break;
                }
                case MsgType.State:
                {
                    StateMsg s = (StateMsg)m;
                    w.U32(s.Seq);
                    w.F64(s.T);
                    w.Features(s.Features);
                    w.V3(s.Pos);
                    w.U8(s.Label);
                    break;
                }
                case MsgType.Bye:
                case MsgType.Heartbeat:
                    break;
                case MsgType.Ping:
                    w.U32(((PingMsg)m).Nonce);
                    break;
                case MsgType.Pong:
                    w.U32(((PongMsg)m).Nonce);
                    break;
                case MsgType.Welcome:
                {
                    WelcomeMsg x = (WelcomeMsg)m;
                    w.U16(x.Version);
                    w.Str("session", x.Session);
                    w.Str("model", x.Model);
                    w.U16(x.Window);
                    w.F32(x.RateHz);
                    w.F32(x.Threshold);
                    break;
                }
                case MsgType.Decision:
                {
                    DecisionMsg d = (DecisionMsg)m;
                    w.U32(d.Seq);
                    w.F32(d.PAssist);
                    w.U8(d.Assist);
                    w.U8(d.Source);
                    break;
                }
                case MsgType.ByeAck:
                {
                    ByeAckMsg b = (ByeAckMsg)m;
                    w.U32(b.Samples);
                    w.Str("recording", b.Recording);
                    break;
                }
                case MsgType.Error:
                {
                    ErrorMsg e = (ErrorMsg)m;
                    w.U16(e.Code);
                    w.U8(e.Fatal);
                    w.U32(e.Seq);
                    w.Str("message", e.Text);
                    break;
                }
                case MsgType.BridgeHello:
                {
                    BridgeHelloMsg b = (BridgeHelloMsg)m;
                    w.U16(b.Version);
                    w.Str("client", b.Client);
                    w.U16(b.StreamHz);
                    if (b.Token != null) w.Str("token", b.Token);
                    break;
                }
                case MsgType.Trajectory:
                {
                    TrajectoryMsg t = (TrajectoryMsg)m;
                    if (t.Points == null) throw new EncodeException(EncodeErrorKind.BadField, "TRAJECTORY `points` is null");
                    if (t.Points.Length < Protocol.MinTrajectoryPoints)
                        throw new EncodeException(EncodeErrorKind.TrajectoryTooShort,
                            "TRAJECTORY has " + t.Points.Length + " point(s), at least 2 are required");
                    long len = 1L + 4 + 12L * t.Points.Length + 4;
                    if (len > Protocol.MaxFrameLen)
                        throw new EncodeException(EncodeErrorKind.FrameTooLong,
                            "TRAJECTORY body would be " + len + " bytes, more than the 65536 allowed");
                    w.U32((uint)t.Points.Length);
                    for (int i = 0; i < t.Points.Length; i++) w.V3(t.Points[i]);
                    w.F32(t.Radius);
                    break;
                }
                case MsgType.Assist:
                {
                    AssistMsg a = (AssistMsg)m;
                    w.U8(a.On);
                    w.U8(a.Phase);
                    break;
                }
                case MsgType.BridgeWelcome:
                {
                    BridgeWelcomeMsg b = (BridgeWelcomeMsg)m;
                    w.U16(b.Version);
                    w.Str("device", b.Device);
                    w.F32(b.MaxForceN);
                    w.F32(b.ServoHz);
                    break;
                }
                case MsgType.DeviceState:
                {
                    DeviceStateMsg d = (DeviceStateMsg)m;
                    w.F64(d.T);
                    w.V3(d.Pos);
                    w.V3(d.Vel);
                    w.V3(d.Force);
                    w.U8(d.Buttons);
                    w.U8(d.AssistActive);
                    w.Features(d.Features);
                    break;
                }
                default:
                    throw new EncodeException(EncodeErrorKind.BadField, "unknown message type 0x" + m.Type.ToString("x2"));
            }
            int bodyLen = w.Length - Protocol.HeaderLen;
            if (bodyLen > Protocol.MaxFrameLen)
                throw new EncodeException(EncodeErrorKind.FrameTooLong,
                    m.Name + " body would be " + bodyLen + " bytes, more than the 65536 allowed");
            w.PatchU32(0, (uint)bodyLen);
            return w.ToArray();
        }

        /// <summary>Decode one whole body (type byte + payload).</summary>
        public static Message DecodeBody(byte[] body)
        {
            if (body == null) throw new ArgumentNullException("body");
            return DecodeBody(body, 0, body.Length);
        }

        /// <summary>Decode the body held in <paramref name="buf"/>[offset, offset + count).</summary>
        /// <exception cref="ProtocolException">unknown type, truncated field, trailing bytes, bad str, short
        /// TRAJECTORY, body over 65536 bytes.</exception>
        public static Message DecodeBody(byte[] buf, int offset, int count)
        {
            if (count > Protocol.MaxFrameLen)
                throw new ProtocolException(DecodeErrorKind.BodyTooLong, null, null,
                    "frame body is " + count + " bytes, more than the 65536 allowed");
            if (count <= 0)
                throw new ProtocolException(DecodeErrorKind.Empty, null, null, "empty frame body: no type byte");
            byte type = buf[offset];
            string name = MsgType.Name(type);
            if (name == null)
                throw new ProtocolException(DecodeErrorKind.UnknownType, null, null,
                    "unknown message type 0x" + type.ToString("x2"));
            Reader r = new Reader(buf, offset + 1, count - 1, name);
            Message msg;
            switch (type)
            {
                case MsgType.Hello:
                {
                    HelloMsg h = new HelloMsg();
                    h.Version = r.U16("version");
                    h.Client = r.Str("client");
                    h.Patient = r.Str("patient");
                    h.Mode = r.U8("mode");
                    h.Model = r.Str("model");
                    h.Token = r.Str("token");
                    msg = h;
                    break;
                }
                case MsgType.State:
                {
                    StateMsg s = new StateMsg();
                    s.Seq = r.U32("seq");
                    s.T = r.F64("t");
                    r.Features(s.Features);
                    s.Pos = r.V3("pos");
                    s.Label = r.U8("label");
                    msg = s;
                    break;
                }
                case MsgType.Bye:
                    msg = new ByeMsg();
                    break;
                case MsgType.Ping:
                {
                    PingMsg p = new PingMsg();
                    p.Nonce = r.U32("nonce");
                    msg = p;
                    break;
                }
                case MsgType.Welcome:
                {
                    WelcomeMsg x = new WelcomeMsg();
                    x.Version = r.U16("version");
                    x.Session = r.Str("session");
                    x.Model = r.Str("model");
                    x.Window = r.U16("window");
                    x.RateHz = r.F32("rate_hz");
                    x.Threshold = r.F32("threshold");
                    msg = x;
                    break;
                }
                case MsgType.Decision:
                {
                    DecisionMsg d = new DecisionMsg();
                    d.Seq = r.U32("seq");
                    d.PAssist = r.F32("p_assist");
                    d.Assist = r.U8("assist");
                    d.Source = r.U8("source");
                    msg = d;
                    break;
                }
                case MsgType.ByeAck:
                {
                    ByeAckMsg b = new ByeAckMsg();
                    b.Samples = r.U32("samples");
                    b.Recording = r.Str("recording");
                    msg = b;
                    break;
                }
                case MsgType.Pong:
                {
                    PongMsg p = new PongMsg();
                    p.Nonce = r.U32("nonce");
                    msg = p;
                    break;
                }
                case MsgType.Error:
                {
                    ErrorMsg e = new ErrorMsg();
                    e.Code = r.U16("code");
                    e.Fatal = r.U8("fatal");
                    e.Seq = r.U32("seq");
                    e.Text = r.Str("message");
                    msg = e;
                    break;
                }
                case MsgType.BridgeHello:
                {
                    BridgeHelloMsg b = new BridgeHelloMsg();
                    b.Version = r.U16("version");
                    b.Client = r.Str("client");
                    b.StreamHz = r.U16("stream_hz");
                    // Optional trailing field: present exactly when bytes remain (then one whole str).
                    b.Token = r.AtEnd ? null : r.Str("token");
                    msg = b;
                    break;
                }
                case MsgType.Trajectory:
                {
                    TrajectoryMsg t = new TrajectoryMsg();
                    uint n = r.U32("n");
                    if (n < Protocol.MinTrajectoryPoints)
                        throw new ProtocolException(DecodeErrorKind.TrajectoryTooShort, name, "n",
                            "TRAJECTORY has " + n + " point(s), at least 2 are required");
                    // n is untrusted: check the whole array is there before allocating for it.
                    r.Need("points", (long)n * 12);
                    t.Points = new Vec3[n];
                    for (int i = 0; i < n; i++) t.Points[i] = r.V3("points");
                    t.Radius = r.F32("radius");
                    msg = t;
                    break;
                }
                case MsgType.Assist:
                {
                    AssistMsg a = new AssistMsg();
                    a.On = r.U8("on");
                    a.Phase = r.U8("phase");
                    msg = a;
                    break;
                }
                case MsgType.Heartbeat:
                    msg = new HeartbeatMsg();
                    break;
                case MsgType.BridgeWelcome:
                {
                    BridgeWelcomeMsg b = new BridgeWelcomeMsg();
                    b.Version = r.U16("version");
                    b.Device = r.Str("device");
                    b.MaxForceN = r.F32("max_force_n");
                    b.ServoHz = r.F32("servo_hz");
                    msg = b;
                    break;
                }
                case MsgType.DeviceState:
                {
                    DeviceStateMsg d = new DeviceStateMsg();
                    d.T = r.F64("t");
                    d.Pos = r.V3("pos");
                    d.Vel = r.V3("vel");
                    d.Force = r.V3("force");
                    d.Buttons = r.U8("buttons");
                    d.AssistActive = r.U8("assist_active");
                    r.Features(d.Features);
                    msg = d;
                    break;
                }
                default:
                    throw new InvalidOperationException("MsgType.Name accepted 0x" + type.ToString("x2"));
            }
            r.Finish();
            return msg;
        }

        /// <summary>Decode one whole frame (header + body) that must hold exactly one message.</summary>
        public static Message DecodeFrame(byte[] frame)
        {
            FrameReader fr = new FrameReader();
            fr.Feed(frame, 0, frame.Length);
            Message m = fr.Next();
            if (m == null)
            {
                fr.Finish(); // throws IncompleteAtEof
                throw new ProtocolException(DecodeErrorKind.IncompleteAtEof, null, null, "no frame");
            }
            if (fr.Buffered != 0)
                throw new ProtocolException(DecodeErrorKind.TrailingBytes, m.Name, null,
                    fr.Buffered + " byte(s) after the frame");
            return m;
        }

        static readonly string[] FeatureNames = { "ex", "ey", "ez", "e", "rc", "v", "is_track" };

        /// <summary>Little-endian growable byte writer.</summary>
        sealed class Writer
        {
            byte[] buf;
            int len;
            readonly string message;

            public Writer(string message, int capacity)
            {
                this.message = message;
                buf = new byte[capacity];
            }

            public int Length { get { return len; } }

            void Reserve(int n)
            {
                if (len + n <= buf.Length) return;
                int cap = Math.Max(buf.Length * 2, len + n);
                byte[] nb = new byte[cap];
                Buffer.BlockCopy(buf, 0, nb, 0, len);
                buf = nb;
            }

            public void U8(byte v)
            {
                Reserve(1);
                buf[len++] = v;
            }

            public void U16(ushort v)
            {
                Reserve(2);
                buf[len++] = (byte)v;
                buf[len++] = (byte)(v >> 8);
            }

            public void U32(uint v)
            {
                Reserve(4);
                buf[len++] = (byte)v;
                buf[len++] = (byte)(v >> 8);
                buf[len++] = (byte)(v >> 16);
                buf[len++] = (byte)(v >> 24);
            }

            public void PatchU32(int at, uint v)
            {
                buf[at] = (byte)v;
                buf[at + 1] = (byte)(v >> 8);
                buf[at + 2] = (byte)(v >> 16);
                buf[at + 3] = (byte)(v >> 24);
            }

            public void U64(ulong v)
            {
                U32((uint)v);
                U32((uint)(v >> 32));
            }

            public void F32(float v)
            {
                U32(SingleToBits(v));
            }

            public void F64(double v)
            {
                U64((ulong)BitConverter.DoubleToInt64Bits(v));
            }

            public void V3(Vec3 v)
            {
                F32(v.X);
                F32(v.Y);
                F32(v.Z);
            }

            public void Features(float[] f)
            {
                if (f == null || f.Length != Protocol.FeatureCount)
                    throw new EncodeException(EncodeErrorKind.BadField,
                        message + " `features` must hold 7 values, has " + (f == null ? "null" : f.Length.ToString()));
                for (int i = 0; i < f.Length; i++) F32(f[i]);
            }

            public void Str(string field, string s)
            {
                if (s == null) s = "";
                int n = StrictUtf8.GetByteCount(s);
                if (n > Protocol.MaxStrLen)
                    throw new EncodeException(EncodeErrorKind.StringTooLong,
                        message + " `" + field + "` is " + n + " bytes long, more than the 1024 allowed");
                U16((ushort)n);
                Reserve(n);
                StrictUtf8.GetBytes(s, 0, s.Length, buf, len);
                len += n;
            }

            public byte[] ToArray()
            {
                byte[] r = new byte[len];
                Buffer.BlockCopy(buf, 0, r, 0, len);
                return r;
            }
        }

        /// <summary>Field-by-field little-endian reader over one payload; every error names message and field.</summary>
        sealed class Reader
        {
            readonly byte[] buf;
            int pos;
            readonly int end;
            readonly string message;

            public Reader(byte[] buf, int offset, int count, string message)
            {
                this.buf = buf;
                pos = offset;
                end = offset + count;
                this.message = message;
            }

            /// <summary>Whether every byte of the body has been read.</summary>
            public bool AtEnd { get { return pos >= end; } }

            public void Need(string field, long need)
            {
                long have = end - pos;
                if (have < need)
                    throw new ProtocolException(DecodeErrorKind.Truncated, message, field,
                        message + " truncated in `" + field + "`: need " + need + " more byte(s), " + have + " left");
            }

            public byte U8(string field)
            {
                Need(field, 1);
                return buf[pos++];
            }

            public ushort U16(string field)
            {
                Need(field, 2);
                ushort v = (ushort)(buf[pos] | (buf[pos + 1] << 8));
                pos += 2;
                return v;
            }

            public uint U32(string field)
            {
                Need(field, 4);
                uint v = (uint)buf[pos] | ((uint)buf[pos + 1] << 8) | ((uint)buf[pos + 2] << 16) | ((uint)buf[pos + 3] << 24);
                pos += 4;
                return v;
            }

            public float F32(string field)
            {
                return BitsToSingle(U32(field));
            }

            public double F64(string field)
            {
                Need(field, 8);
                ulong lo = U32(field);
                ulong hi = U32(field);
                return BitConverter.Int64BitsToDouble((long)(lo | (hi << 32)));
            }

            public Vec3 V3(string field)
            {
                Need(field, 12);
                float x = F32(field);
                float y = F32(field);
                float z = F32(field);
                return new Vec3(x, y, z);
            }

            public void Features(float[] into)
            {
                for (int i = 0; i < Protocol.FeatureCount; i++) into[i] = F32(FeatureNames[i]);
            }

            public string Str(string field)
            {
                int len = U16(field);
                if (len > Protocol.MaxStrLen)
                    throw new ProtocolException(DecodeErrorKind.StringTooLong, message, field,
                        message + " `" + field + "` is " + len + " bytes long, more than the 1024 allowed");
                Need(field, len);
                string s;
                try
                {
                    s = StrictUtf8.GetString(buf, pos, len);
                }
                catch (ArgumentException)
                {
                    throw new ProtocolException(DecodeErrorKind.InvalidUtf8, message, field,
                        message + " `" + field + "` is not valid UTF-8");
                }
                pos += len;
                return s;
            }

            public void Finish()
            {
                if (pos != end)
                    throw new ProtocolException(DecodeErrorKind.TrailingBytes, message, null,
                        message + " has " + (end - pos) + " trailing byte(s) after its last field");
            }
        }
    }
}
