// IartClient through HAProxy (TCP mode) in front of the two `iart serve` nodes that scripts/test_unity.sh starts
// (one models dir, a data dir each; issue 14): the node holding the session is killed with SIGKILL mid-session;
// the client sees the loss, redials the balancer, gets a new session on the other node and carries on to BYE /
// BYE_ACK; the killed node, restarted on its port and data dir, marks its recording crashed with every row up
// to at most one flush interval (1 s) before the kill.
using System;
using System.Collections.Generic;
using System.Diagnostics;
using System.IO;
using System.Net;
using System.Net.Sockets;
using System.Threading;
using Iart.Client.Core;
using NUnit.Framework;

namespace Iart.Client.Tests
{
    [TestFixture]
    public class BalancerIntegrationTests
    {
        const int Timeout = 10000;
        const double PeriodMs = 1000.0 / 30;
        /// <summary>Kill to the new WELCOME. The client itself retries without limit (back-off 100 ms doubling
        /// to 2 s); this is the budget the Rust harness gets in tests/server/two_nodes.rs.</summary>
        const int ReconnectBudgetMs = 5000;
        /// <summary>1 s of rows at 30 Hz (the server's flush interval) plus the one being written.</summary>
        const int MaxRowsLost = 31;
        const string Patient = "unity_balanced";
        const string CsvHeader = "seq,t,ex,ey,ez,e,rc,v,is_track,x,y,z,label,p_assist,assist,source";

        sealed class Node
        {
            public int Index;
            public string Addr;
            public int Port;
            public int Pid;
            public string Data;

            public string Csv(string session) { return Path.Combine(Path.Combine(Data, Patient), session + ".csv"); }
            public string Sidecar(string session) { return Path.Combine(Path.Combine(Data, Patient), session + ".json"); }
        }

        static Node NodeFromEnv(int i)
        {
            Node n = new Node();
            n.Index = i;
            n.Addr = TestEnv.Require("IART_NODE" + i + "_ADDR");
            string host;
            TestEnv.SplitAddr(n.Addr, out host, out n.Port);
            n.Pid = int.Parse(TestEnv.Require("IART_NODE" + i + "_PID"));
            n.Data = TestEnv.Require("IART_NODE" + i + "_DATA_DIR");
            return n;
        }

        /// <summary>One connection's session as the client saw it, in event order.</summary>
        sealed class Leg
        {
            public WelcomeMsg Welcome;
            public long ConnectedAtMs;
            public readonly List<uint> Decisions = new List<uint>();
        }

        /// <summary>The client's side of the run: what was sent, the events, when.</summary>
        sealed class Run
        {
            public readonly Stopwatch Clock = Stopwatch.StartNew();
            public readonly List<uint> Sent = new List<uint>();
            public readonly List<Leg> Legs = new List<Leg>();
            public readonly List<string> Disconnects = new List<string>();
            public long FirstDisconnectAtMs = -1;
            public int Dropped;
            public int K;

            public long Ms { get { return Clock.ElapsedMilliseconds; } }
            public Leg Current { get { return Legs[Legs.Count - 1]; } }
        }

        static void Drain(IartClient c, Run run)
        {
            ClientEvent ev;
            while (c.TryDequeue(out ev))
            {
                switch (ev.Kind)
                {
                    case ClientEventKind.Connected:
                        Leg leg = new Leg();
                        leg.Welcome = ev.Welcome;
                        leg.ConnectedAtMs = run.Ms;
                        run.Legs.Add(leg);
                        break;
                    case ClientEventKind.Decision:
                        Assert.IsNotEmpty(run.Legs, "a DECISION before any WELCOME");
                        run.Current.Decisions.Add(ev.Decision.Seq);
                        break;
                    case ClientEventKind.Disconnected:
                        Assert.IsTrue(ev.WillReconnect, "the client gave up: " + ev.Reason);
                        if (run.FirstDisconnectAtMs < 0) run.FirstDisconnectAtMs = run.Ms;
                        run.Disconnects.Add(run.Ms + " ms: " + ev.Reason);
                        break;
                    case ClientEventKind.ServerError:
                        Assert.Fail("server error: " + ev.Error.Message);
                        break;
                }
            }
        }

        /// <summary>STATEs at 30 Hz (no catch-up burst after a late tick), draining the events, until
        /// <paramref name="done"/> or the deadline.</summary>
        static void Stream(IartClient c, StateGen gen, Run run, Func<bool> done, long deadlineMs, string what)
        {
            double next = run.Clock.Elapsed.TotalMilliseconds;
            while (true)
            {
                Drain(c, run);
                if (done()) return;
                if (run.Ms > deadlineMs)
                    Assert.Fail(what + ": not done by " + deadlineMs + " ms; legs " + run.Legs.Count + ", disconnects: " +
                                string.Join("; ", run.Disconnects.ToArray()) + "; last failure: " + c.LastFailure);
                double now = run.Clock.Elapsed.TotalMilliseconds;
                if (now < next) Thread.Sleep((int)Math.Ceiling(next - now));
                run.K++;
                uint seq = c.SendState(run.K / 30.0, gen.Next(), new Vec3(run.K, 0, 0), Label.None);
                if (seq != 0) run.Sent.Add(seq);
                else run.Dropped++;
                next += PeriodMs;
                now = run.Clock.Elapsed.TotalMilliseconds;
                if (next < now) next = now + PeriodMs;
            }
        }

        /// <summary>The seq column of a recording's complete rows (a last line torn by a crash is not a row).</summary>
        static List<uint> ReadSeqs(string csv)
        {
            Assert.IsTrue(File.Exists(csv), "recording " + csv + " exists");
            string text = File.ReadAllText(csv);
            string[] lines = text.Split('\n');
            Assert.AreEqual(CsvHeader, lines[0], csv + " header");
            List<uint> seqs = new List<uint>();
            // The last piece is "" after a final newline, or a torn row.
            for (int i = 1; i < lines.Length - 1; i++) seqs.Add(uint.Parse(lines[i].Split(',')[0]));
            return seqs;
        }

        static Dictionary<string, object> ReadSidecar(string json)
        {
            Assert.IsTrue(File.Exists(json), "sidecar " + json + " exists");
            return (Dictionary<string, object>)MiniJson.Parse(File.ReadAllText(json));
        }

        /// <summary>Wait until the sidecar's "ended" is no longer "open" (it is rewritten when the session closes,
        /// or by the next server to start on the data dir), and return it.</summary>
        static Dictionary<string, object> WaitClosedSidecar(string json, int timeoutMs)
        {
            Stopwatch sw = Stopwatch.StartNew();
            while (true)
            {
                Dictionary<string, object> s = null;
                try { s = ReadSidecar(json); }
                catch (FormatException) { } // caught mid-rewrite
                catch (IOException) { }
                if (s != null && (string)s["ended"] != "open") return s;
                if (sw.ElapsedMilliseconds > timeoutMs)
                    Assert.Fail(json + " still says ended = open after " + timeoutMs + " ms");
                Thread.Sleep(50);
            }
        }

        static bool Listens(int port)
        {
            try
            {
                using (TcpClient c = new TcpClient())
                {
                    c.Connect(IPAddress.Loopback, port);
                    return true;
                }
            }
            catch (SocketException)
            {
                return false;
            }
        }

        static List<uint> Where(List<uint> l, Func<uint, bool> keep)
        {
            List<uint> o = new List<uint>();
            foreach (uint x in l) if (keep(x)) o.Add(x);
            return o;
        }

        static bool IsPrefix(List<uint> prefix, List<uint> of)
        {
            if (prefix.Count > of.Count) return false;
            for (int i = 0; i < prefix.Count; i++) if (prefix[i] != of[i]) return false;
            return true;
        }

        static string Span(List<uint> l)
        {
            return l.Count == 0 ? "none" : l.Count + " (" + l[0] + ".." + l[l.Count - 1] + ")";
        }

        [Test, Timeout(90000)]
        public void ClientBehindHaproxyReconnectsToTheOtherNodeWhenItsNodeIsKilled()
        {
            string host;
            int port;
            TestEnv.SplitAddr(TestEnv.Require("IART_BALANCER_ADDR"), out host, out port);
            Node[] nodes = { NodeFromEnv(0), NodeFromEnv(1) };
            string bin = TestEnv.Require("IART_BIN");
            string models = TestEnv.Require("IART_MODELS_DIR");
            string logDir = Environment.GetEnvironmentVariable("IART_TEST_LOG_DIR");
            if (string.IsNullOrEmpty(logDir)) logDir = Path.GetTempPath();
            Process restarted = null;
            Run run = new Run();
            StateGen gen = new StateGen(14);
            try
            {
                using (IartClient c = new IartClient(host, port, new SessionConfig { ClientName = "nunit-balancer", Patient = Patient, Mode = Mode.Assist }))
                {
                    WelcomeMsg w1 = c.Connect(Timeout);
                    // 3.5 s of states on the first node: the kill falls between two of its 1 s flushes.
                    Stream(c, gen, run, delegate { return run.Sent.Count >= 105; }, run.Ms + Timeout, "streaming before the kill");
                    Assert.AreEqual(1, run.Legs.Count, "one session before the kill: " + string.Join("; ", run.Disconnects.ToArray()));
                    Assert.AreEqual(w1.Session, run.Legs[0].Welcome.Session);
                    Node victim = null;
                    foreach (Node n in nodes)
                        if (File.Exists(n.Sidecar(w1.Session))) { Assert.IsNull(victim, "the session is on both nodes"); victim = n; }
                    Assert.IsNotNull(victim, "neither node's data dir holds session " + w1.Session);
                    Node survivor = nodes[1 - victim.Index];

                    // SIGKILL the node holding the session, and keep streaming.
                    Process kill = Process.Start("kill", "-KILL " + victim.Pid);
                    kill.WaitForExit(5000);
                    Assert.AreEqual(0, kill.ExitCode, "kill -KILL " + victim.Pid + " (node " + victim.Index + ")");
                    long killAt = run.Ms;
                    int before = run.Legs[0].Decisions.Count;
                    Stream(c, gen, run, delegate { return run.Legs.Count >= 2 && run.Current.Decisions.Count >= 60; },
                        killAt + ReconnectBudgetMs + Timeout, "reconnecting through haproxy and streaming on the survivor");
                    long detectMs = run.FirstDisconnectAtMs - killAt;
                    long reconnectMs = run.Legs[1].ConnectedAtMs - killAt;
                    Console.WriteLine("[balancer] session {0} on node {1} killed after {2} decisions; loss seen after {3} ms, " +
                                      "new session {4} after {5} ms (attempts that failed: {6}); {7} states dropped while down",
                        w1.Session, victim.Index, before, detectMs, run.Legs[1].Welcome.Session, reconnectMs,
                        run.Disconnects.Count - 1, run.Dropped);
                    foreach (string d in run.Disconnects) Console.WriteLine("[balancer] disconnected at " + d);
                    Assert.Less(detectMs, 2000, "the killed node is seen within 2 s");
                    Assert.Less(reconnectMs, ReconnectBudgetMs, "a new session through haproxy within the budget");
                    Assert.AreEqual(2, run.Legs.Count, "one reconnect: " + string.Join("; ", run.Disconnects.ToArray()));
                    WelcomeMsg w2 = run.Legs[1].Welcome;
                    Assert.AreNotEqual(w1.Session, w2.Session, "a new session");
                    Assert.IsTrue(File.Exists(survivor.Sidecar(w2.Session)), "the new session is on the other node (" + survivor.Index + ")");
                    Assert.IsFalse(File.Exists(victim.Sidecar(w2.Session)));
                    Assert.AreEqual(2, c.ConnectCount);

                    // BYE -> BYE_ACK on the survivor.
                    ByeAckMsg ack = c.Bye(Timeout);
                    Assert.IsNotNull(ack, "BYE_ACK from the survivor; last failure: " + c.LastFailure);
                    Drain(c, run);
                    Thread.Sleep(200);
                    Assert.AreEqual(ConnectionState.Stopped, c.State, "no reconnect after BYE");

                    List<uint> d1 = run.Legs[0].Decisions, d2 = run.Legs[1].Decisions;
                    Assert.IsNotEmpty(d2);
                    uint first2 = d2[0];
                    List<uint> sent1 = Where(run.Sent, delegate(uint s) { return s < first2; });
                    List<uint> sent2 = Where(run.Sent, delegate(uint s) { return s >= first2; });
                    Assert.IsTrue(IsPrefix(d1, sent1), "the first node answered a prefix of what was sent to it, in order");
                    CollectionAssert.AreEqual(sent2, d2, "the survivor answered every STATE sent to it, in order");
                    for (int i = 1; i < run.Sent.Count; i++)
                        Assert.AreEqual(run.Sent[i - 1] + 1, run.Sent[i], "seq keeps increasing across the reconnect; dropped states use none");

                    // The survivor's recording: what it answered, closed by the BYE.
                    Assert.AreEqual((uint)d2.Count, ack.Samples, "BYE_ACK samples = the survivor's decisions");
                    Assert.AreEqual(Patient + "/" + w2.Session + ".csv", ack.Recording.Replace('\\', '/'));
                    CollectionAssert.AreEqual(d2, ReadSeqs(survivor.Csv(w2.Session)), "the survivor's rows = the states it answered");
                    Dictionary<string, object> side2 = WaitClosedSidecar(survivor.Sidecar(w2.Session), 5000);
                    Assert.AreEqual("bye", side2["ended"]);
                    Assert.AreEqual((double)d2.Count, side2["samples"]);
                    Assert.AreEqual(w2.Session, side2["session"]);

                    // The killed node comes back on its port and data dir and accounts for its recording.
                    Stopwatch down = Stopwatch.StartNew();
                    while (Listens(victim.Port))
                    {
                        if (down.ElapsedMilliseconds > 5000) Assert.Fail("node " + victim.Index + " still listens 5 s after SIGKILL");
                        Thread.Sleep(20);
                    }
                    string log = Path.Combine(logDir, "serve-node" + victim.Index + "-restarted.log");
                    ProcessStartInfo si = new ProcessStartInfo("/bin/sh", string.Format(
                        "-c \"exec '{0}' serve --addr {1} --models '{2}' --data '{3}' >>'{4}' 2>&1\"", bin, victim.Addr, models, victim.Data, log));
                    si.UseShellExecute = false;
                    restarted = Process.Start(si);
                    Assert.IsTrue(TestEnv.WaitForPort(victim.Port, 20000), "the restarted node listens on " + victim.Addr + ": " +
                                  (File.Exists(log) ? File.ReadAllText(log) : "(no log)"));
                    Dictionary<string, object> side1 = WaitClosedSidecar(victim.Sidecar(w1.Session), Timeout);
                    List<uint> rows1 = ReadSeqs(victim.Csv(w1.Session));
                    Console.WriteLine("[balancer] killed node: {0} rows on disk of {1} sent, {2} answered; survivor: {3} rows",
                        Span(rows1), Span(sent1), Span(d1), Span(d2));
                    Assert.AreEqual("crashed", side1["ended"], "the restarted node marks the killed recording crashed");
                    Assert.AreEqual((double)rows1.Count, side1["samples"], "crashed sidecar: samples = rows on disk");
                    Assert.AreEqual(w1.Session, side1["session"]);
                    Assert.IsTrue(IsPrefix(rows1, sent1), "the crashed recording is a prefix of the states sent to the node: " + Span(rows1));
                    Assert.GreaterOrEqual(rows1.Count + MaxRowsLost, d1.Count,
                        "at most 1 s (+1 row) of what the killed node answered is missing from its recording");
                    Assert.GreaterOrEqual(d1.Count, 60, "the kill came mid-session (after 3.5 s of states)");
                }
            }
            finally
            {
                if (restarted != null)
                {
                    try
                    {
                        if (!restarted.HasExited) restarted.Kill();
                        restarted.WaitForExit(5000);
                    }
                    catch (InvalidOperationException) { }
                }
            }
        }
    }
}
