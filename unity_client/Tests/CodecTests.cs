// Hand-written codec tests: known byte layouts, round trips of every message, framing across split reads and
// many frames per read, and each decode and encode error. The golden vectors are in GoldenVectorTests.
using System;
using System.Collections.Generic;
using System.Text;
using Iart.Client.Core;
using NUnit.Framework;

namespace Iart.Client.Tests
{
    [TestFixture]
    public class CodecTests
    {
        static byte[] Concat(params byte[][] parts)
        {
            List<byte> l = new List<byte>();
            foreach (byte[] p in parts) l.AddRange(p);
            return l.ToArray();
        }

        static byte[] Frame(params byte[] body)
        {
            uint n = (uint)body.Length;
            return Concat(new byte[] { (byte)n, (byte)(n >> 8), (byte)(n >> 16), (byte)(n >> 24) }, body);
        }

        static ProtocolException DecodeFails(byte[] frame)
        {
            return Assert.Throws<ProtocolException>(delegate { Codec.DecodeFrame(frame); });
        }

        [Test]
        public void PingHasTheSpecLayout()
        {
            byte[] f = Codec.Encode(new PingMsg { Nonce = 0xDEADBEEF });
            Assert.AreEqual("0500000004efbeadde", Hex.Of(f));
        }

        [Test]
        public void StateIsLittleEndianFieldByField()
        {
            StateMsg s = new StateMsg { Seq = 0x01020304, T = 1.0, Pos = new Vec3(1f, 0f, -2f), Label = 2 };
            s.Features = new float[] { 1f, 0f, 0f, 1f, float.PositiveInfinity, 0.5f, 1f };
            byte[] f = Codec.Encode(s);
            string expect =
                "36000000" + "02" + "04030201" + "000000000000f03f" +
                "0000803f" + "00000000" + "00000000" + "0000803f" + "0000807f" + "0000003f" + "0000803f" +
                "0000803f" + "00000000" + "000000c0" + "02";
            Assert.AreEqual(expect, Hex.Of(f));
            Assert.AreEqual(4 + 1 + 4 + 8 + 28 + 12 + 1, f.Length);
        }

        [Test]
        public void StrIsU16LengthThenUtf8()
        {
            byte[] f = Codec.Encode(new ByeAckMsg { Samples = 1, Recording = "é" });
            Assert.AreEqual("0900000083" + "01000000" + "0200" + "c3a9", Hex.Of(f));
        }

        [Test]
        public void EveryMessageRoundTripsBitForBit()
        {
            foreach (Message m in Samples.All())
            {
                byte[] f = Codec.Encode(m);
                Message back = Codec.DecodeFrame(f);
                Assert.AreEqual(m.GetType(), back.GetType(), m.Name);
                Assert.AreEqual(Dump.Of(m), Dump.Of(back), m.Name);
                Assert.AreEqual(Hex.Of(f), Hex.Of(Codec.Encode(back)), m.Name);
            }
        }

        [Test]
        public void NanPayloadSurvives()
        {
            float odd = Codec.BitsToSingle(0x7fc01234);
            byte[] f = Codec.Encode(new DecisionMsg { Seq = 1, PAssist = odd, Assist = 1, Source = 1 });
            DecisionMsg d = (DecisionMsg)Codec.DecodeFrame(f);
            Assert.AreEqual(0x7fc01234u, Codec.SingleToBits(d.PAssist));
        }

        [Test]
        public void FramesSplitAcrossEveryByteBoundary()
        {
            List<Message> all = Samples.All();
            List<byte> stream = new List<byte>();
            foreach (Message m in all) stream.AddRange(Codec.Encode(m));
            byte[] bytes = stream.ToArray();
            // One byte per read.
            FrameReader r = new FrameReader();
            List<Message> got = new List<Message>();
            for (int i = 0; i < bytes.Length; i++)
            {
                r.Feed(bytes, i, 1);
                Message m;
                while ((m = r.Next()) != null) got.Add(m);
            }
            Assert.AreEqual(all.Count, got.Count);
            for (int i = 0; i < all.Count; i++) Assert.AreEqual(Dump.Of(all[i]), Dump.Of(got[i]));
            Assert.AreEqual(0, r.Buffered);
            r.Finish();
        }

        [Test]
        public void ManyFramesInOneReadAndOddChunks()
        {
            List<Message> all = Samples.All();
            List<byte> stream = new List<byte>();
            for (int k = 0; k < 50; k++)
                foreach (Message m in all) stream.AddRange(Codec.Encode(m));
            byte[] bytes = stream.ToArray();
            foreach (int chunk in new int[] { bytes.Length, 7, 4096, 3, 65 })
            {
                FrameReader r = new FrameReader();
                int n = 0;
                for (int off = 0; off < bytes.Length; off += chunk)
                {
                    r.Feed(bytes, off, Math.Min(chunk, bytes.Length - off));
                    Message m;
                    while ((m = r.Next()) != null)
                    {
                        Assert.AreEqual(Dump.Of(all[n % all.Count]), Dump.Of(m), "chunk " + chunk);
                        n++;
                    }
                }
                Assert.AreEqual(all.Count * 50, n, "chunk " + chunk);
            }
        }

        [Test]
        public void PartialFrameIsNotAnError()
        {
            byte[] f = Codec.Encode(Samples.All()[1]);
            FrameReader r = new FrameReader();
            r.Feed(f, 0, f.Length - 1);
            Assert.IsNull(r.Next());
            ProtocolException e = Assert.Throws<ProtocolException>(delegate { r.Finish(); });
            Assert.AreEqual(DecodeErrorKind.IncompleteAtEof, e.Kind);
        }

        [Test]
        public void TheBridgesDeviceErrorCodesAreNamedAndKeepTheirFatalByte()
        {
            // protocol/README.md decision 16: 10 device fault (fatal), 11 device force error (not fatal).
            ErrorMsg fault = new ErrorMsg { Code = 10, Fatal = 1, Seq = 0, Text = "HD_COMM_ERROR" };
            ErrorMsg force = new ErrorMsg { Code = 11, Fatal = 0, Seq = 0, Text = "HD_WARM_MOTORS" };
            IartServerException f = new IartServerException(fault, "bridge");
            IartServerException w = new IartServerException(force, "bridge");
            Assert.AreEqual(ErrorCode.DeviceFault, f.ErrorCode);
            Assert.AreEqual(ErrorCode.DeviceForceError, w.ErrorCode);
            Assert.IsTrue(f.Fatal);
            Assert.IsFalse(w.Fatal);
            StringAssert.Contains("device fault", f.Message);
            StringAssert.Contains("device force error", w.Message);
            // And they survive the codec.
            ErrorMsg back = (ErrorMsg)Codec.DecodeFrame(Codec.Encode(force));
            Assert.AreEqual(11, back.Code);
            Assert.AreEqual(0, back.Fatal);
        }

        [Test]
        public void ZeroLengthIsAFrameLengthError()
        {
            Assert.AreEqual(DecodeErrorKind.FrameLength, DecodeFails(new byte[] { 0, 0, 0, 0 }).Kind);
        }

        [Test]
        public void OversizeLengthIsRejectedFromTheHeaderAlone()
        {
            FrameReader r = new FrameReader();
            r.Feed(new byte[] { 0x01, 0x00, 0x01, 0x00 }, 0, 4); // 65537
            ProtocolException e = Assert.Throws<ProtocolException>(delegate { r.Next(); });
            Assert.AreEqual(DecodeErrorKind.FrameLength, e.Kind);
            Assert.AreEqual(ErrorCode.Malformed, e.Code);
            // Poisoned: no further input is interpreted.
            Assert.Throws<ProtocolException>(delegate { r.Feed(Codec.Encode(new ByeMsg()), 0, 5); });
        }

        [Test]
        public void MaxLengthFrameIsAccepted()
        {
            TrajectoryMsg t = new TrajectoryMsg { Points = new Vec3[Protocol.MaxTrajectoryPoints], Radius = 1f };
            byte[] f = Codec.Encode(t);
            Assert.LessOrEqual(f.Length - 4, Protocol.MaxFrameLen);
            TrajectoryMsg back = (TrajectoryMsg)Codec.DecodeFrame(f);
            Assert.AreEqual(Protocol.MaxTrajectoryPoints, back.Points.Length);
        }

        [Test]
        public void UnknownTypeIsRejected()
        {
            ProtocolException e = DecodeFails(Frame(0x7f));
            Assert.AreEqual(DecodeErrorKind.UnknownType, e.Kind);
            StringAssert.Contains("0x7f", e.Message);
        }

        [Test]
        public void TrailingByteIsRejected()
        {
            ProtocolException e = DecodeFails(Frame(0x03, 0x00));
            Assert.AreEqual(DecodeErrorKind.TrailingBytes, e.Kind);
            e = DecodeFails(Frame(0x04, 1, 2, 3, 4, 5));
            Assert.AreEqual(DecodeErrorKind.TrailingBytes, e.Kind);
            Assert.AreEqual("PING", e.MessageName);
        }

        [Test]
        public void EveryTruncationOfEveryMessageIsRejected()
        {
            foreach (Message m in Samples.All())
            {
                byte[] f = Codec.Encode(m);
                for (int cut = 1; cut < f.Length - 4; cut++)
                {
                    byte[] body = new byte[cut];
                    Array.Copy(f, 4, body, 0, cut);
                    ProtocolException e = Assert.Throws<ProtocolException>(delegate { Codec.DecodeBody(body); }, m.Name + " cut " + cut);
                    Assert.AreEqual(DecodeErrorKind.Truncated, e.Kind, m.Name + " cut " + cut);
                    Assert.AreEqual(m.Name, e.MessageName);
                }
            }
        }

        [Test]
        public void TruncatedNamesTheField()
        {
            ProtocolException e = DecodeFails(Frame(0x82, 1, 0, 0, 0));
            Assert.AreEqual(DecodeErrorKind.Truncated, e.Kind);
            Assert.AreEqual("p_assist", e.Field);
        }

        [Test]
        public void StringOver1024IsRejected()
        {
            List<byte> body = new List<byte> { 0x83, 0, 0, 0, 0, 0x01, 0x04 }; // len 1025
            for (int i = 0; i < 1025; i++) body.Add((byte)'a');
            ProtocolException e = DecodeFails(Frame(body.ToArray()));
            Assert.AreEqual(DecodeErrorKind.StringTooLong, e.Kind);
            Assert.AreEqual("recording", e.Field);
        }

        [Test]
        public void InvalidUtf8IsRejected()
        {
            ProtocolException e = DecodeFails(Frame(0x83, 0, 0, 0, 0, 2, 0, 0xc3, 0x28));
            Assert.AreEqual(DecodeErrorKind.InvalidUtf8, e.Kind);
            e = DecodeFails(Frame(0x83, 0, 0, 0, 0, 3, 0, 0xed, 0xa0, 0x80)); // an encoded surrogate
            Assert.AreEqual(DecodeErrorKind.InvalidUtf8, e.Kind);
        }

        [Test]
        public void ShortTrajectoryIsRejected()
        {
            ProtocolException e = DecodeFails(Frame(0x22, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0));
            Assert.AreEqual(DecodeErrorKind.TrajectoryTooShort, e.Kind);
        }

        [Test]
        public void HugeTrajectoryCountIsTruncatedNotAllocated()
        {
            ProtocolException e = DecodeFails(Frame(0x22, 0xff, 0xff, 0xff, 0xff));
            Assert.AreEqual(DecodeErrorKind.Truncated, e.Kind);
            Assert.AreEqual("points", e.Field);
        }

        [Test]
        public void DecodeBodyRefusesOversizeAndEmpty()
        {
            Assert.AreEqual(DecodeErrorKind.BodyTooLong,
                Assert.Throws<ProtocolException>(delegate { Codec.DecodeBody(new byte[65537]); }).Kind);
            Assert.AreEqual(DecodeErrorKind.Empty,
                Assert.Throws<ProtocolException>(delegate { Codec.DecodeBody(new byte[0]); }).Kind);
        }

        [Test]
        public void EncodeRefusesLongStringsButTakes1024Bytes()
        {
            string ok = new string('é', 512); // 1024 bytes of UTF-8
            Assert.AreEqual(1024, Encoding.UTF8.GetByteCount(ok));
            Codec.Encode(new ErrorMsg { Code = 1, Text = ok });
            string bad = ok + "a";
            EncodeException e = Assert.Throws<EncodeException>(delegate { Codec.Encode(new ErrorMsg { Code = 1, Text = bad }); });
            Assert.AreEqual(EncodeErrorKind.StringTooLong, e.Kind);
            StringAssert.Contains("message", e.Message);
        }

        [Test]
        public void EncodeRefusesBadTrajectories()
        {
            Assert.AreEqual(EncodeErrorKind.TrajectoryTooShort, Assert.Throws<EncodeException>(delegate
            {
                Codec.Encode(new TrajectoryMsg { Points = new Vec3[1] });
            }).Kind);
            Assert.AreEqual(EncodeErrorKind.FrameTooLong, Assert.Throws<EncodeException>(delegate
            {
                Codec.Encode(new TrajectoryMsg { Points = new Vec3[Protocol.MaxTrajectoryPoints + 1] });
            }).Kind);
        }

        [Test]
        public void EncodeRefusesWrongFeatureCount()
        {
            Assert.AreEqual(EncodeErrorKind.BadField, Assert.Throws<EncodeException>(delegate
            {
                Codec.Encode(new StateMsg { Features = new float[6] });
            }).Kind);
        }
    }
}
