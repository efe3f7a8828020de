// The Rust crate's golden vectors (protocol/vectors/*.json), checked in C#: every valid frame decodes to the
// listed fields and re-encodes byte for byte; the fields, built into a message by this file, encode to the
// same bytes (when no NaN is involved: JSON carries NaN without its payload); every invalid frame is
// rejected with the listed error kind.
using System;
using System.Collections.Generic;
using System.IO;
using Iart.Client.Core;
using NUnit.Framework;

namespace Iart.Client.Tests
{
    [TestFixture]
    public class GoldenVectorTests
    {
        static List<object> Load(string file)
        {
            string path = Path.Combine(VectorFiles.Dir(), file);
            Assert.IsTrue(File.Exists(path), "missing vector file " + path);
            List<object> list = MiniJson.Parse(File.ReadAllText(path)) as List<object>;
            Assert.IsNotNull(list, path + " is not a JSON list");
            Assert.IsNotEmpty(list, path + " is empty");
            return list;
        }

        // ---- JSON fields to values ----

        static object Get(Dictionary<string, object> f, string k)
        {
            object v;
            if (!f.TryGetValue(k, out v)) throw new KeyNotFoundException("field `" + k + "` missing");
            return v;
        }

        static double Num(Dictionary<string, object> f, string k) { return Num(Get(f, k), k); }

        static double Num(object v, string k)
        {
            if (v is double) return (double)v;
            string s = v as string;
            if (s == "NaN") return double.NaN;
            if (s == "inf") return double.PositiveInfinity;
            if (s == "-inf") return double.NegativeInfinity;
            throw new FormatException("field `" + k + "` is not a number: " + v);
        }

        static uint U(Dictionary<string, object> f, string k, double max)
        {
            double d = Num(f, k);
            if (d < 0 || d > max || d != Math.Floor(d)) throw new FormatException("field `" + k + "` out of range: " + d);
            return (uint)d;
        }

        static byte U8(Dictionary<string, object> f, string k) { return (byte)U(f, k, byte.MaxValue); }
        static ushort U16(Dictionary<string, object> f, string k) { return (ushort)U(f, k, ushort.MaxValue); }
        static uint U32(Dictionary<string, object> f, string k) { return U(f, k, uint.MaxValue); }
        static float F32(Dictionary<string, object> f, string k) { return (float)Num(f, k); }
        static double F64(Dictionary<string, object> f, string k) { return Num(f, k); }

        static string S(Dictionary<string, object> f, string k)
        {
            string s = Get(f, k) as string;
            if (s == null) throw new FormatException("field `" + k + "` is not a string");
            return s;
        }

        static float[] Floats(object v, int n, string k)
        {
            List<object> l = v as List<object>;
            if (l == null || l.Count != n) throw new FormatException("field `" + k + "` is not a list of " + n);
            float[] r = new float[n];
            for (int i = 0; i < n; i++) r[i] = (float)Num(l[i], k);
            return r;
        }

        static Vec3 V3(object v, string k)
        {
            float[] a = Floats(v, 3, k);
            return new Vec3(a[0], a[1], a[2]);
        }

        /// <summary>The message that <paramref name="f"/> describes, for type <paramref name="type"/>.</summary>
        static Message FromFields(byte type, Dictionary<string, object> f)
        {
            switch (type)
            {
                case MsgType.Hello:
                    return new HelloMsg { Version = U16(f, "version"), Client = S(f, "client"), Patient = S(f, "patient"), Mode = U8(f, "mode"), Model = S(f, "model"), Token = S(f, "token") };
                case MsgType.State:
                    return new StateMsg { Seq = U32(f, "seq"), T = F64(f, "t"), Features = Floats(Get(f, "features"), 7, "features"), Pos = V3(Get(f, "pos"), "pos"), Label = U8(f, "label") };
                case MsgType.Bye: return new ByeMsg();
                case MsgType.Heartbeat: return new HeartbeatMsg();
                case MsgType.Ping: return new PingMsg { Nonce = U32(f, "nonce") };
                case MsgType.Pong: return new PongMsg { Nonce = U32(f, "nonce") };
                case MsgType.Welcome:
                    return new WelcomeMsg { Version = U16(f, "version"), Session = S(f, "session"), Model = S(f, "model"), Window = U16(f, "window"), RateHz = F32(f, "rate_hz"), Threshold = F32(f, "threshold") };
                case MsgType.Decision:
                    return new DecisionMsg { Seq = U32(f, "seq"), PAssist = F32(f, "p_assist"), Assist = U8(f, "assist"), Source = U8(f, "source") };
                case MsgType.ByeAck:
                    return new ByeAckMsg { Samples = U32(f, "samples"), Recording = S(f, "recording") };
                case MsgType.Error:
                    return new ErrorMsg { Code = U16(f, "code"), Fatal = U8(f, "fatal"), Seq = U32(f, "seq"), Text = S(f, "message") };
                case MsgType.BridgeHello:
                    return new BridgeHelloMsg { Version = U16(f, "version"), Client = S(f, "client"), StreamHz = U16(f, "stream_hz"), Token = f.ContainsKey("token") ? S(f, "token") : null };
                case MsgType.Trajectory:
                {
                    List<object> pts = Get(f, "points") as List<object>;
                    if (pts == null) throw new FormatException("field `points` is not a list");
                    Vec3[] p = new Vec3[pts.Count];
                    for (int i = 0; i < p.Length; i++) p[i] = V3(pts[i], "points");
                    return new TrajectoryMsg { Points = p, Radius = F32(f, "radius") };
                }
                case MsgType.Assist:
                    return new AssistMsg { On = U8(f, "on"), Phase = U8(f, "phase") };
                case MsgType.BridgeWelcome:
                    return new BridgeWelcomeMsg { Version = U16(f, "version"), Device = S(f, "device"), MaxForceN = F32(f, "max_force_n"), ServoHz = F32(f, "servo_hz") };
                case MsgType.DeviceState:
                    return new DeviceStateMsg
                    {
                        T = F64(f, "t"), Pos = V3(Get(f, "pos"), "pos"), Vel = V3(Get(f, "vel"), "vel"), Force = V3(Get(f, "force"), "force"),
                        Buttons = U8(f, "buttons"), AssistActive = U8(f, "assist_active"), Features = Floats(Get(f, "features"), 7, "features"),
                    };
                default: throw new ArgumentException("type " + type);
            }
        }

        [TestCase("hello", MsgType.Hello, 6)]
        [TestCase("state", MsgType.State, 5)]
        [TestCase("bye", MsgType.Bye, 0)]
        [TestCase("ping", MsgType.Ping, 1)]
        [TestCase("welcome", MsgType.Welcome, 6)]
        [TestCase("decision", MsgType.Decision, 4)]
        [TestCase("bye_ack", MsgType.ByeAck, 2)]
        [TestCase("pong", MsgType.Pong, 1)]
        [TestCase("error", MsgType.Error, 4)]
        [TestCase("bridge_hello", MsgType.BridgeHello, 3)]
        [TestCase("trajectory", MsgType.Trajectory, 2)]
        [TestCase("assist", MsgType.Assist, 2)]
        [TestCase("heartbeat", MsgType.Heartbeat, 0)]
        [TestCase("bridge_welcome", MsgType.BridgeWelcome, 4)]
        [TestCase("device_state", MsgType.DeviceState, 7)]
        public void ValidVectorsDecodeAndReencodeByteForByte(string file, byte type, int fieldCount)
        {
            List<object> cases = Load(file + ".json");
            List<string> failures = new List<string>();
            int checkedFromFields = 0;
            foreach (object o in cases)
            {
                Dictionary<string, object> c = (Dictionary<string, object>)o;
                string name = file + "/" + c["name"];
                try
                {
                    byte[] bytes = Hex.Parse((string)c["hex"]);
                    Message m = Codec.DecodeFrame(bytes);
                    if (m.Type != type) { failures.Add(name + ": decoded as " + m.Name); continue; }
                    string again = Hex.Of(Codec.Encode(m));
                    if (again != (string)c["hex"]) failures.Add(name + ": re-encoded differently:\n  got  " + again + "\n  want " + c["hex"]);
                    Dictionary<string, object> fields = (Dictionary<string, object>)c["fields"];
                    // BRIDGE_HELLO's token is an optional field (protocol decision 18).
                    int optional = type == MsgType.BridgeHello && fields.ContainsKey("token") ? 1 : 0;
                    if (fields.Count != fieldCount + optional) failures.Add(name + ": " + fields.Count + " fields listed, expected " + fieldCount);
                    Message fromFields = FromFields(type, fields);
                    if (Dump.OfAnyNan(fromFields) != Dump.OfAnyNan(m))
                        failures.Add(name + ": fields differ:\n  decoded " + Dump.OfAnyNan(m) + "\n  fields  " + Dump.OfAnyNan(fromFields));
                    if (Dump.OfAnyNan(m) == Dump.Of(m))
                    {
                        // No NaN anywhere: the listed fields alone must give the exact bytes.
                        string enc = Hex.Of(Codec.Encode(fromFields));
                        if (enc != (string)c["hex"]) failures.Add(name + ": fields encode to " + enc);
                        checkedFromFields++;
                    }
                }
                catch (Exception e)
                {
                    failures.Add(name + ": " + e.GetType().Name + ": " + e.Message);
                }
            }
            Assert.IsEmpty(failures, string.Join("\n", failures.ToArray()));
            Assert.Greater(checkedFromFields, 0, file + ": no NaN-free case to check encoding from fields");
        }

        [Test]
        public void EveryMessageTypeHasVectors()
        {
            string dir = VectorFiles.Dir();
            for (int t = 0; t < 256; t++)
            {
                string name = MsgType.Name((byte)t);
                if (name == null) continue;
                Assert.IsTrue(File.Exists(Path.Combine(dir, name.ToLowerInvariant() + ".json")), "no vectors for " + name);
            }
        }

        [Test]
        public void InvalidVectorsAreRejectedWithTheirKind()
        {
            List<object> cases = Load("invalid.json");
            List<string> failures = new List<string>();
            foreach (object o in cases)
            {
                Dictionary<string, object> c = (Dictionary<string, object>)o;
                string name = "invalid/" + c["name"];
                string want = (string)c["error"];
                byte[] bytes = Hex.Parse((string)c["hex"]);
                // Through the incremental reader, fed in one go and byte by byte: same verdict.
                foreach (int chunk in new int[] { bytes.Length, 1 })
                {
                    string got = null;
                    FrameReader r = new FrameReader();
                    try
                    {
                        for (int off = 0; off < bytes.Length && got == null; off += chunk)
                        {
                            r.Feed(bytes, off, Math.Min(chunk, bytes.Length - off));
                            Message m;
                            while ((m = r.Next()) != null) got = "accepted " + m;
                        }
                        if (got == null) r.Finish();
                        if (got == null) got = "accepted nothing, no error";
                    }
                    catch (ProtocolException e)
                    {
                        got = e.Kind.ToString();
                        if (string.IsNullOrEmpty(e.Message)) failures.Add(name + ": empty error message");
                    }
                    if (got != want) failures.Add(name + " (chunk " + chunk + "): got " + got + ", want " + want);
                }
            }
            Assert.IsEmpty(failures, string.Join("\n", failures.ToArray()));
        }
    }
}
