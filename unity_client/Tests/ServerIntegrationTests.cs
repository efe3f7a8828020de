// IartClient against the real `iart serve`: a full session in each mode (decision count, seq order,
// source / assist / p_assist semantics of PROTOCOL.md, the BYE_ACK and its recording), server ERRORs as
// IartServerException, reconnect after a restart, and dead-connection detection within 2 s (killed and
// frozen server).
using System;
using System.Collections.Generic;
using System.Diagnostics;
using System.Globalization;
using System.IO;
using System.Threading;
using Iart.Client.Core;
using NUnit.Framework;

namespace Iart.Client.Tests
{
    [TestFixture]
    public class ServerIntegrationTests
    {
        const int Timeout = 10000;

        static IartClient NewClient(string patient, Mode mode)
        {
            string host;
            int port;
            TestEnv.SplitAddr(TestEnv.Require("IART_SERVER_ADDR"), out host, out port);
            SessionConfig cfg = new SessionConfig { ClientName = "nunit", Patient = patient, Mode = mode };
            return new IartClient(host, port, cfg);
        }

        /// <summary>Send one STATE per label and collect exactly one DECISION per STATE, in order.</summary>
        static List<DecisionMsg> RunSession(IartClient c, Label[] labels, int seed)
        {
            StateGen gen = new StateGen(seed);
            List<DecisionMsg> got = new List<DecisionMsg>();
            for (int i = 0; i < labels.Length; i++)
            {
                uint seq = c.SendState(i / 30.0, gen.Next(), new Vec3(i, 0, float.NaN), labels[i]);
                Assert.AreEqual((uint)(i + 1), seq, "seq assigned by the client");
            }
            while (got.Count < labels.Length)
            {
                ClientEvent ev = TestEnv.Expect(c, ClientEventKind.Decision, Timeout, "decision " + (got.Count + 1));
                got.Add(ev.Decision);
            }
            for (int i = 0; i < got.Count; i++) Assert.AreEqual((uint)(i + 1), got[i].Seq, "decisions in STATE order");
            Assert.AreEqual(labels.Length, c.DecisionsReceived);
            Assert.AreEqual(labels.Length, c.StatesSent);
            return got;
        }

        static string[][] ReadRecording(string recording)
        {
            string data = TestEnv.Require("IART_DATA_DIR");
            Assert.IsFalse(Path.IsPathRooted(recording), "recording path is relative to the data dir: " + recording);
            string path = Path.Combine(data, recording);
            Assert.IsTrue(File.Exists(path), "recording " + path + " exists");
            string[] lines = File.ReadAllLines(path);
            Assert.AreEqual("seq,t,ex,ey,ez,e,rc,v,is_track,x,y,z,label,p_assist,assist,source", lines[0]);
            string[][] rows = new string[lines.Length - 1][];
            for (int i = 1; i < lines.Length; i++) rows[i - 1] = lines[i].Split(',');
            return rows;
        }

        static void CheckWelcome(WelcomeMsg w)
        {
            Assert.AreEqual(1, w.Version);
            Assert.IsNotEmpty(w.Session);
            Assert.IsNotEmpty(w.Model);
            Assert.AreEqual(int.Parse(TestEnv.Require("IART_TEST_WINDOW")), w.Window, "window of the test model (IART_TEST_WINDOW)");
            Assert.AreEqual(30f, w.RateHz);
            Assert.AreEqual(0.5f, w.Threshold);
        }

        static Label[] Repeat(params object[] spec)
        {
            List<Label> l = new List<Label>();
            for (int i = 0; i < spec.Length; i += 2)
                for (int k = 0; k < (int)spec[i + 1]; k++) l.Add((Label)spec[i]);
            return l.ToArray();
        }

        static void CheckP(DecisionMsg d, bool windowFull, string what)
        {
            if (windowFull)
                Assert.That(d.PAssist, Is.InRange(0f, 1f), what + ": p_assist once the window is full");
            else
                Assert.IsTrue(float.IsNaN(d.PAssist), what + ": p_assist NaN before the window is full, got " + d.PAssist);
        }

        [Test, Timeout(60000)]
        public void DemonstrateSessionFollowsTheTherapist()
        {
            using (IartClient c = NewClient("unity_demo", Mode.Demonstrate))
            {
                WelcomeMsg w = c.Connect(Timeout);
                CheckWelcome(w);
                Assert.AreEqual(ClientEventKind.Connected, TestEnv.Expect(c, ClientEventKind.Connected, Timeout, "welcome event").Kind);
                Label[] labels = Repeat(Label.None, 10, Label.On, 40, Label.None, 5, Label.Off, 35);
                List<DecisionMsg> ds = RunSession(c, labels, 1);
                bool on = false;
                for (int i = 0; i < ds.Count; i++)
                {
                    if (labels[i] != Label.None) on = labels[i] == Label.On;
                    Assert.AreEqual((byte)Source.Therapist, ds[i].Source, "therapist decides from the first sample, #" + (i + 1));
                    Assert.AreEqual(on ? 1 : 0, ds[i].Assist, "last non-zero label, off until the first, #" + (i + 1));
                    CheckP(ds[i], i + 1 >= w.Window, "#" + (i + 1));
                }
                ByeAckMsg ack = c.Bye(Timeout);
                Assert.IsNotNull(ack, "BYE_ACK");
                Assert.AreEqual((uint)labels.Length, ack.Samples);
                string[][] rows = ReadRecording(ack.Recording);
                Assert.AreEqual(labels.Length, rows.Length, "one CSV row per STATE");
                for (int i = 0; i < rows.Length; i++)
                {
                    Assert.AreEqual((i + 1).ToString(), rows[i][0], "seq column");
                    Assert.AreEqual(((int)labels[i]).ToString(), rows[i][12], "label column");
                    Assert.AreEqual(ds[i].Assist.ToString(), rows[i][14], "assist column");
                    Assert.AreEqual("2", rows[i][15], "source column");
                }
                Thread.Sleep(200);
                Assert.AreEqual(ConnectionState.Stopped, c.State, "no reconnect after BYE");
            }
        }

        [Test, Timeout(60000)]
        public void AssistSessionIsTheModelAndTheShadowKeyHasNoEffect()
        {
            using (IartClient c = NewClient("unity_assist", Mode.Assist))
            {
                WelcomeMsg w = c.Connect(Timeout);
                CheckWelcome(w);
                Label[] labels = Repeat(Label.On, 45, Label.Off, 45); // the therapist's shadow key
                List<DecisionMsg> ds = RunSession(c, labels, 2);
                int onCount = 0;
                for (int i = 0; i < ds.Count; i++)
                {
                    bool full = i + 1 >= w.Window;
                    CheckP(ds[i], full, "#" + (i + 1));
                    if (!full)
                    {
                        Assert.AreEqual((byte)Source.WarmUp, ds[i].Source, "warm-up #" + (i + 1));
                        Assert.AreEqual(0, ds[i].Assist, "no assistance in warm-up #" + (i + 1));
                    }
                    else
                    {
                        Assert.AreEqual((byte)Source.Model, ds[i].Source, "model #" + (i + 1));
                        Assert.AreEqual(ds[i].PAssist > w.Threshold ? 1 : 0, ds[i].Assist, "assist = p > threshold, #" + (i + 1));
                        onCount += ds[i].Assist;
                    }
                }
                ByeAckMsg ack = c.Bye(Timeout);
                Assert.IsNotNull(ack);
                Assert.AreEqual((uint)labels.Length, ack.Samples);
                string[][] rows = ReadRecording(ack.Recording);
                Assert.AreEqual(labels.Length, rows.Length);
                for (int i = 0; i < rows.Length; i++)
                {
                    Assert.AreEqual(((int)labels[i]).ToString(), rows[i][12], "shadow label recorded");
                    if (!float.IsNaN(ds[i].PAssist))
                        Assert.AreEqual(ds[i].PAssist, float.Parse(rows[i][13], CultureInfo.InvariantCulture), 1e-6, "p_assist column");
                }
            }
        }

        [Test, Timeout(60000)]
        public void DaggerSessionLetsThePatientOverride()
        {
            using (IartClient c = NewClient("unity_dagger", Mode.Dagger))
            {
                WelcomeMsg w = c.Connect(Timeout);
                // Overrides before the window is full (they decide from the first sample) and after.
                Label[] labels = Repeat(Label.None, 4, Label.On, 6, Label.None, 30, Label.Off, 6, Label.On, 4, Label.None, 20);
                List<DecisionMsg> ds = RunSession(c, labels, 3);
                for (int i = 0; i < ds.Count; i++)
                {
                    bool full = i + 1 >= w.Window;
                    CheckP(ds[i], full, "#" + (i + 1));
                    if (labels[i] != Label.None)
                    {
                        Assert.AreEqual((byte)Source.Override, ds[i].Source, "override #" + (i + 1));
                        Assert.AreEqual(labels[i] == Label.On ? 1 : 0, ds[i].Assist, "override value #" + (i + 1));
                    }
                    else if (!full)
                    {
                        Assert.AreEqual((byte)Source.WarmUp, ds[i].Source, "warm-up #" + (i + 1));
                        Assert.AreEqual(0, ds[i].Assist);
                    }
                    else
                    {
                        Assert.AreEqual((byte)Source.Model, ds[i].Source, "model #" + (i + 1));
                        Assert.AreEqual(ds[i].PAssist > w.Threshold ? 1 : 0, ds[i].Assist, "#" + (i + 1));
                    }
                }
                ByeAckMsg ack = c.Bye(Timeout);
                Assert.IsNotNull(ack);
                Assert.AreEqual((uint)labels.Length, ack.Samples);
            }
        }

        [Test, Timeout(30000)]
        public void BadPatientIdIsAFatalServerException()
        {
            using (IartClient c = NewClient("bad id!", Mode.Assist))
            {
                IartServerException e = Assert.Throws<IartServerException>(delegate { c.Connect(Timeout); });
                Assert.AreEqual((ushort)ErrorCode.BadPatientOrModel, e.Code);
                Assert.AreEqual(ErrorCode.BadPatientOrModel, e.ErrorCode);
                Assert.IsTrue(e.Fatal);
                Assert.AreEqual(0u, e.Seq);
                Assert.IsNotEmpty(e.ServerMessage);
                StringAssert.Contains("error 3", e.Message);
                // The same error reaches the C# event on the polling thread.
                IartServerException fromEvent = null;
                c.ServerError += delegate(IartServerException x) { fromEvent = x; };
                Stopwatch sw = Stopwatch.StartNew();
                while (fromEvent == null && sw.ElapsedMilliseconds < Timeout)
                {
                    c.Poll();
                    Thread.Sleep(10);
                }
                Assert.IsNotNull(fromEvent, "ServerError event");
                Assert.AreEqual(e.Code, fromEvent.Code);
                Assert.AreEqual(e.ServerMessage, fromEvent.ServerMessage);
                Thread.Sleep(300);
                Assert.AreEqual(ConnectionState.Stopped, c.State, "no reconnect loop for a bad patient id");
                Assert.AreEqual(0, c.ConnectCount);
            }
        }

        [Test, Timeout(30000)]
        public void UnknownModelIsAFatalServerException()
        {
            string host;
            int port;
            TestEnv.SplitAddr(TestEnv.Require("IART_SERVER_ADDR"), out host, out port);
            SessionConfig cfg = new SessionConfig { Patient = "unity_model", Mode = Mode.Assist, Model = "no_such_model" };
            using (IartClient c = new IartClient(host, port, cfg))
            {
                IartServerException e = Assert.Throws<IartServerException>(delegate { c.Connect(Timeout); });
                Assert.AreEqual((ushort)ErrorCode.BadPatientOrModel, e.Code);
                Assert.IsTrue(e.Fatal);
            }
        }

        [Test, Timeout(30000)]
        public void InvalidStatesGetNonFatalErrorsWithTheirSeq()
        {
            using (IartClient c = NewClient("unity_errors", Mode.Assist))
            {
                c.Connect(Timeout);
                StateGen gen = new StateGen(4);
                Assert.AreEqual(1u, c.SendState(0, gen.Next(), new Vec3(), Label.None));
                float[] bad = gen.Next();
                bad[6] = 0.5f; // is_track must be 0 or 1
                Assert.AreEqual(2u, c.SendState(0.1, bad, new Vec3(), Label.None));
                // A repeat of the last accepted seq (1: the rejected STATE 2 left the session as it was), sent
                // raw past the client's own numbering.
                StateMsg repeat = new StateMsg { Seq = 1, T = 0.2, Features = gen.Next(), Label = 0 };
                Assert.IsTrue(c.Send(repeat));
                Assert.AreEqual(3u, c.SendState(0.3, gen.Next(), new Vec3(), Label.None));

                Assert.AreEqual(1u, TestEnv.Expect(c, ClientEventKind.Decision, Timeout, "first").Decision.Seq);
                IartServerException e5 = TestEnv.Expect(c, ClientEventKind.ServerError, Timeout, "bad is_track").Error;
                Assert.AreEqual((ushort)ErrorCode.InvalidState, e5.Code);
                Assert.IsFalse(e5.Fatal);
                Assert.AreEqual(2u, e5.Seq);
                IartServerException e6 = TestEnv.Expect(c, ClientEventKind.ServerError, Timeout, "repeated seq").Error;
                Assert.AreEqual((ushort)ErrorCode.SeqNotIncreasing, e6.Code);
                Assert.IsFalse(e6.Fatal);
                Assert.AreEqual(1u, e6.Seq);
                // The session goes on.
                Assert.AreEqual(3u, TestEnv.Expect(c, ClientEventKind.Decision, Timeout, "after the errors").Decision.Seq);
                Assert.IsTrue(c.IsConnected);
                ByeAckMsg ack = c.Bye(Timeout);
                Assert.IsNotNull(ack);
                Assert.AreEqual(2u, ack.Samples, "rejected STATEs are not recorded");
            }
        }

        [Test, Timeout(60000)]
        public void KilledServerIsDetectedWithinTwoSecondsAndTheClientReconnects()
        {
            string data = TestEnv.Require("IART_DATA_DIR");
            using (PeerProcess server = PeerProcess.Server(data).Start())
            using (IartClient c = new IartClient("127.0.0.1", server.Port, new SessionConfig { Patient = "unity_restart", Mode = Mode.Assist }))
            {
                WelcomeMsg w1 = c.Connect(Timeout);
                TestEnv.Expect(c, ClientEventKind.Connected, Timeout, "first welcome");
                StateGen gen = new StateGen(5);
                for (int i = 0; i < 5; i++) c.SendState(i / 30.0, gen.Next(), new Vec3(), Label.None);
                for (int i = 0; i < 5; i++) TestEnv.Expect(c, ClientEventKind.Decision, Timeout, "before the kill");

                Stopwatch sw = Stopwatch.StartNew();
                server.Kill();
                ClientEvent lost = TestEnv.Expect(c, ClientEventKind.Disconnected, 2000, "server killed");
                long detectMs = sw.ElapsedMilliseconds;
                Assert.Less(detectMs, 2000, "dead connection detected within 2 s");
                Assert.IsTrue(lost.WillReconnect);
                Assert.IsFalse(c.IsConnected);
                Assert.AreEqual(0u, c.SendState(1, gen.Next(), new Vec3(), Label.None), "nothing is sent while down");

                Thread.Sleep(500); // a few failed attempts with back-off
                server.Start();
                ClientEvent back = TestEnv.Expect(c, ClientEventKind.Connected, 15000, "reconnect after the restart");
                Assert.IsNotNull(back.Welcome, "HELLO re-sent, WELCOME received");
                Assert.AreNotEqual(w1.Session, back.Welcome.Session, "a new session");
                Assert.AreEqual(2, c.ConnectCount);
                uint seq = c.SendState(2, gen.Next(), new Vec3(), Label.None);
                Assert.AreEqual(6u, seq, "seq keeps increasing across reconnects");
                Assert.AreEqual(seq, TestEnv.Expect(c, ClientEventKind.Decision, Timeout, "after the reconnect").Decision.Seq);
                Assert.IsNotNull(c.Bye(Timeout));
            }
        }

        [Test, Timeout(60000)]
        public void PingKeepsAnIdleSessionPastTheServerIdleTimeout()
        {
            string data = TestEnv.Require("IART_DATA_DIR");
            using (PeerProcess server = PeerProcess.Server(data, "--idle-timeout 1s").Start())
            {
                foreach (bool keepalive in new bool[] { true, false })
                {
                    ClientOptions o = IartClient.DefaultOptions();
                    if (!keepalive)
                    {
                        o.KeepaliveIntervalMs = 60000; // negative control: no PING
                        o.DeadAfterMs = 60000;
                        o.AutoReconnect = false;
                    }
                    using (IartClient c = new IartClient("127.0.0.1", server.Port, new SessionConfig { Patient = "unity_idle", Mode = Mode.Assist }, o))
                    {
                        c.Connect(Timeout);
                        TestEnv.Expect(c, ClientEventKind.Connected, Timeout, "welcome");
                        Thread.Sleep(2500); // idle for 2.5 x the server's idle timeout
                        if (keepalive)
                        {
                            Assert.IsTrue(c.IsConnected, "PING keeps the session open: " + c.LastFailure);
                            Assert.AreEqual(1, c.ConnectCount, "no reconnect needed");
                            Assert.IsNotNull(c.Bye(Timeout));
                        }
                        else
                        {
                            Assert.IsFalse(c.IsConnected, "without PING the server closes an idle peer (control)");
                        }
                    }
                }
            }
        }

        [Test, Timeout(60000)]
        public void FrozenServerIsDetectedWithinTwoSeconds()
        {
            string data = TestEnv.Require("IART_DATA_DIR");
            using (PeerProcess server = PeerProcess.Server(data).Start())
            using (IartClient c = new IartClient("127.0.0.1", server.Port, new SessionConfig { Patient = "unity_frozen", Mode = Mode.Demonstrate }))
            {
                c.Connect(Timeout);
                TestEnv.Expect(c, ClientEventKind.Connected, Timeout, "welcome");
                Thread.Sleep(1500); // idle: only PINGs keep the session alive, and it stays up
                Assert.IsTrue(c.IsConnected, "PING keepalive holds an idle connection: " + c.LastFailure);
                Assert.AreEqual(0, c.PendingEvents, "no disconnect while idle");

                Stopwatch sw = Stopwatch.StartNew();
                server.Signal("STOP"); // the socket stays open, but nothing answers
                ClientEvent lost = TestEnv.Expect(c, ClientEventKind.Disconnected, 2000, "server frozen");
                Assert.Less(sw.ElapsedMilliseconds, 2000);
                StringAssert.Contains("sent nothing", lost.Reason);
                server.Signal("CONT");
                TestEnv.Expect(c, ClientEventKind.Connected, 15000, "reconnect once it runs again");
                Assert.IsNotNull(c.Bye(Timeout));
            }
        }
    }
}
