// Helpers shared by the tests: hex, a canonical field dump for comparing messages bit for bit, and one
// sample value of every message type.
using System;
using System.Collections.Generic;
using System.Globalization;
using System.Text;
using Iart.Client.Core;

namespace Iart.Client.Tests
{
    public static class Hex
    {
        public static byte[] Parse(string hex)
        {
            hex = hex.Replace(" ", "");
            if (hex.Length % 2 != 0) throw new FormatException("odd hex length");
            byte[] b = new byte[hex.Length / 2];
            for (int i = 0; i < b.Length; i++)
                b[i] = byte.Parse(hex.Substring(2 * i, 2), NumberStyles.HexNumber, CultureInfo.InvariantCulture);
            return b;
        }

        public static string Of(byte[] b)
        {
            StringBuilder s = new StringBuilder(b.Length * 2);
            foreach (byte x in b) s.Append(x.ToString("x2"));
            return s.ToString();
        }
    }

    /// <summary>A canonical text of every field of a message, floats as raw bits, so two messages compare
    /// equal exactly when they would encode to the same bytes (NaN payloads included).</summary>
    public static class Dump
    {
        [ThreadStatic] static bool anyNan;

        static string F32(float x) { return anyNan && float.IsNaN(x) ? "nan" : Codec.SingleToBits(x).ToString("x8"); }
        static string F64(double x) { return anyNan && double.IsNaN(x) ? "nan" : BitConverter.DoubleToInt64Bits(x).ToString("x16"); }

        /// <summary>Like <see cref="Of"/> but every NaN prints as "nan" whatever its payload and sign (JSON
        /// fields carry NaN as the string "NaN", without a payload).</summary>
        public static string OfAnyNan(Message m)
        {
            anyNan = true;
            try { return Of(m); }
            finally { anyNan = false; }
        }
        static string V(Vec3 v) { return F32(v.X) + "," + F32(v.Y) + "," + F32(v.Z); }
        static string Fs(float[] f)
        {
            List<string> p = new List<string>();
            foreach (float x in f) p.Add(F32(x));
            return string.Join(",", p.ToArray());
        }

        public static string Of(Message m)
        {
            switch (m.Type)
            {
                case MsgType.Hello: { HelloMsg h = (HelloMsg)m; return string.Format("HELLO|{0}|{1}|{2}|{3}|{4}|{5}", h.Version, h.Client, h.Patient, h.Mode, h.Model, h.Token); }
                case MsgType.State: { StateMsg s = (StateMsg)m; return string.Format("STATE|{0}|{1}|{2}|{3}|{4}", s.Seq, F64(s.T), Fs(s.Features), V(s.Pos), s.Label); }
                case MsgType.Bye: return "BYE";
                case MsgType.Ping: return "PING|" + ((PingMsg)m).Nonce;
                case MsgType.Pong: return "PONG|" + ((PongMsg)m).Nonce;
                case MsgType.Welcome: { WelcomeMsg w = (WelcomeMsg)m; return string.Format("WELCOME|{0}|{1}|{2}|{3}|{4}|{5}", w.Version, w.Session, w.Model, w.Window, F32(w.RateHz), F32(w.Threshold)); }
                case MsgType.Decision: { DecisionMsg d = (DecisionMsg)m; return string.Format("DECISION|{0}|{1}|{2}|{3}", d.Seq, F32(d.PAssist), d.Assist, d.Source); }
                case MsgType.ByeAck: { ByeAckMsg b = (ByeAckMsg)m; return string.Format("BYE_ACK|{0}|{1}", b.Samples, b.Recording); }
                case MsgType.Error: { ErrorMsg e = (ErrorMsg)m; return string.Format("ERROR|{0}|{1}|{2}|{3}", e.Code, e.Fatal, e.Seq, e.Text); }
                case MsgType.BridgeHello: { BridgeHelloMsg b = (BridgeHelloMsg)m; return string.Format("BRIDGE_HELLO|{0}|{1}|{2}|{3}", b.Version, b.Client, b.StreamHz, b.Token == null ? "<none>" : "=" + b.Token); }
                case MsgType.Trajectory:
                {
                    TrajectoryMsg t = (TrajectoryMsg)m;
                    List<string> p = new List<string>();
                    foreach (Vec3 v in t.Points) p.Add(V(v));
                    return "TRAJECTORY|" + string.Join(";", p.ToArray()) + "|" + F32(t.Radius);
                }
                case MsgType.Assist: { AssistMsg a = (AssistMsg)m; return string.Format("ASSIST|{0}|{1}", a.On, a.Phase); }
                case MsgType.Heartbeat: return "HEARTBEAT";
                case MsgType.BridgeWelcome: { BridgeWelcomeMsg b = (BridgeWelcomeMsg)m; return string.Format("BRIDGE_WELCOME|{0}|{1}|{2}|{3}", b.Version, b.Device, F32(b.MaxForceN), F32(b.ServoHz)); }
                case MsgType.DeviceState:
                {
                    DeviceStateMsg d = (DeviceStateMsg)m;
                    return string.Format("DEVICE_STATE|{0}|{1}|{2}|{3}|{4}|{5}|{6}", F64(d.T), V(d.Pos), V(d.Vel), V(d.Force), d.Buttons, d.AssistActive, Fs(d.Features));
                }
                default: throw new ArgumentException("type " + m.Type);
            }
        }
    }

    public static class Samples
    {
        /// <summary>One value of every message type, with awkward values (NaN, inf, UTF-8, max ints).</summary>
        public static List<Message> All()
        {
            List<Message> l = new List<Message>();
            HelloMsg h = new HelloMsg { Version = 1, Client = "unity-é", Patient = "p_01-A", Mode = 2, Model = "", Token = "tok" };
            l.Add(h);
            StateMsg s = new StateMsg { Seq = uint.MaxValue, T = 12.345678901234, Pos = new Vec3(float.NaN, -0f, 1e-30f), Label = 2 };
            s.Features = new float[] { 0.1f, -2.5f, 3f, 4.0311289f, float.PositiveInfinity, 7.25f, 1f };
            l.Add(s);
            l.Add(new ByeMsg());
            l.Add(new PingMsg { Nonce = 0xDEADBEEF });
            l.Add(new WelcomeMsg { Version = 1, Session = "s-42", Model = "default@abc", Window = 30, RateHz = 30f, Threshold = 0.5f });
            l.Add(new DecisionMsg { Seq = 7, PAssist = float.NaN, Assist = 0, Source = 0 });
            l.Add(new ByeAckMsg { Samples = 300, Recording = "p_01/2024-01-01T00-00-00.csv" });
            l.Add(new PongMsg { Nonce = 0 });
            l.Add(new ErrorMsg { Code = 5, Fatal = 0, Seq = 9, Text = "is_track must be 0 or 1" });
            l.Add(new BridgeHelloMsg { Version = 1, Client = "harness", StreamHz = 0 });
            l.Add(new TrajectoryMsg { Points = new Vec3[] { new Vec3(0, 0, 0), new Vec3(10, 20, -30), new Vec3(1.5f, 2.5f, 3.5f) }, Radius = 0f });
            l.Add(new AssistMsg { On = 1, Phase = 0 });
            l.Add(new HeartbeatMsg());
            l.Add(new BridgeWelcomeMsg { Version = 1, Device = "sim", MaxForceN = 3.3f, ServoHz = 1000f });
            DeviceStateMsg d = new DeviceStateMsg { T = 1.5, Pos = new Vec3(1, 2, 3), Vel = new Vec3(-1, -2, -3), Force = new Vec3(0.1f, 0.2f, 0.3f), Buttons = 3, AssistActive = 1 };
            d.Features = new float[] { float.NaN, float.NaN, float.NaN, float.NaN, float.NaN, float.NaN, float.NaN };
            l.Add(d);
            return l;
        }
    }
}
