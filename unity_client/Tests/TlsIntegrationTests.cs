// IartClient over TLS against the real `iart serve --tls-cert/--tls-key [--tls-client-ca]` that
// scripts/test_unity.sh starts with throwaway certificates (openssl): a full session, the negotiated version,
// every way the handshake is refused (unrelated CA, the platform's store, an impostor CA of the same name, a
// name the certificate does not carry, mutual TLS without / with a wrong client certificate, a plaintext
// server, a TLS 1.3-only server, a hung server), which of them are retried, reconnect over TLS, and the
// certificate helpers (PEM / DER loading, subjectAltName matching).
using System;
using System.Collections.Generic;
using System.Diagnostics;
using System.IO;
using System.Net;
using System.Net.Sockets;
using System.Security.Authentication;
using System.Security.Cryptography.X509Certificates;
using System.Threading;
using Iart.Client.Core;
using NUnit.Framework;

namespace Iart.Client.Tests
{
    [TestFixture]
    public class TlsIntegrationTests
    {
        const int Timeout = 10000;

        static void Addr(string envVar, out string host, out int port)
        {
            TestEnv.SplitAddr(TestEnv.Require(envVar), out host, out port);
        }

        /// <summary>`iart serve` flags for the certificate and key named by two environment variables.</summary>
        static string TlsServerArgs(string certVar, string keyVar)
        {
            return "--tls-cert '" + TestEnv.Require(certVar) + "' --tls-key '" + TestEnv.Require(keyVar) + "'";
        }

        static TlsOptions TrustTestCa()
        {
            return TlsOptions.TrustingCaFile(TestEnv.Require("IART_TLS_CA"));
        }

        static IartClient Client(string host, int port, string patient, TlsOptions tls, bool autoReconnect)
        {
            ClientOptions o = IartClient.DefaultOptions();
            o.Tls = tls;
            o.AutoReconnect = autoReconnect;
            // Twice the default: on a loaded 2-core machine Mono once took over 2 s to report the alert a
            // --tls13-only server had sent within a millisecond, and the refusal read as a timeout.
            // ExpectRefused still asserts an answer within 5 s.
            o.ConnectTimeoutMs = 4000;
            return new IartClient(host, port, new SessionConfig { ClientName = "nunit-tls", Patient = patient, Mode = Mode.Assist }, o);
        }

        static IartClient TlsClient(string patient, TlsOptions tls)
        {
            string host;
            int port;
            Addr("IART_TLS_SERVER_ADDR", out host, out port);
            return Client(host, port, patient, tls, true);
        }

        static IartClient MutualClient(string patient, TlsOptions tls)
        {
            string host;
            int port;
            Addr("IART_MTLS_SERVER_ADDR", out host, out port);
            return Client(host, port, patient, tls, true);
        }

        /// <summary>Connect must fail with a TLS error of this kind, quickly and for good (no retry loop) when
        /// the kind is not retried.</summary>
        static IartTlsException ExpectRefused(IartClient c, TlsFailure kind, string mustMention)
        {
            Stopwatch sw = Stopwatch.StartNew();
            IartTlsException e = Assert.Throws<IartTlsException>(delegate { c.Connect(Timeout); });
            long ms = sw.ElapsedMilliseconds;
            Console.WriteLine("[tls] " + kind + " after " + ms + " ms: " + e.Message);
            Assert.AreEqual(kind, e.Kind, "kind of " + e.Message);
            StringAssert.Contains(c.Host + ":" + c.Port, e.Message, "the error names the address");
            if (mustMention != null) StringAssert.Contains(mustMention, e.Message);
            Assert.Less(ms, 5000, "refused within the connect timeout, no hang");
            Assert.IsFalse(e.Retryable, kind + " is not retried");
            ClientEvent ev = TestEnv.Expect(c, ClientEventKind.Disconnected, Timeout, "the refusal as an event");
            Assert.IsNotNull(ev.TlsError, "the Disconnected event carries the TLS error");
            Assert.AreEqual(kind, ev.TlsError.Kind);
            Assert.IsFalse(ev.WillReconnect, "no reconnect for " + kind);
            Thread.Sleep(400); // a retry loop would have tried again (back-off starts at 100 ms)
            Assert.AreEqual(ConnectionState.Stopped, c.State);
            Assert.AreEqual(0, c.PendingEvents, "no second attempt");
            Assert.AreEqual(0, c.ConnectCount);
            Assert.AreEqual(e.Message, c.LastFailure);
            return e;
        }

        static void ShortSession(IartClient c, int states)
        {
            StateGen gen = new StateGen(11);
            for (int i = 0; i < states; i++)
                Assert.AreEqual((uint)(i + 1), c.SendState(i / 30.0, gen.Next(), new Vec3(i, 0, 0), Label.None));
            for (int i = 0; i < states; i++)
                Assert.AreEqual((uint)(i + 1), TestEnv.Expect(c, ClientEventKind.Decision, Timeout, "decision " + (i + 1)).Decision.Seq);
            ByeAckMsg ack = c.Bye(Timeout);
            Assert.IsNotNull(ack, "BYE_ACK over TLS");
            Assert.AreEqual((uint)states, ack.Samples);
        }

        // ---- sessions ----

        [Test, Timeout(60000)]
        public void TlsSessionGetsDecisionsAndEndsWithByeAck()
        {
            // Host 127.0.0.1: checked against the certificate's IP:127.0.0.1 entry.
            using (IartClient c = TlsClient("unity_tls", TrustTestCa()))
            {
                WelcomeMsg w = c.Connect(Timeout);
                Assert.AreEqual(1, w.Version);
                Assert.IsNotEmpty(w.Session);
                Assert.AreEqual(int.Parse(TestEnv.Require("IART_TEST_WINDOW")), w.Window);
                Assert.IsNotNull(TestEnv.Expect(c, ClientEventKind.Connected, Timeout, "welcome event").Welcome);
                Assert.IsTrue(c.UsesTls);
                Assert.IsTrue(c.TlsProtocol >= SslProtocols.Tls12, "TLS 1.2 or newer, got " + c.TlsProtocol);
                Assert.AreEqual("CN=localhost", c.TlsServerCertificate.Subject);

                int n = 90;
                StateGen gen = new StateGen(3);
                for (int i = 0; i < n; i++)
                    Assert.AreEqual((uint)(i + 1), c.SendState(i / 30.0, gen.Next(), new Vec3(i, 0, 0), Label.None));
                List<DecisionMsg> ds = new List<DecisionMsg>();
                while (ds.Count < n) ds.Add(TestEnv.Expect(c, ClientEventKind.Decision, Timeout, "decision " + (ds.Count + 1)).Decision);
                for (int i = 0; i < n; i++)
                {
                    Assert.AreEqual((uint)(i + 1), ds[i].Seq, "decisions in STATE order");
                    if (i + 1 >= w.Window) Assert.AreEqual((byte)Source.Model, ds[i].Source, "model once the window is full");
                }
                ByeAckMsg ack = c.Bye(Timeout);
                Assert.IsNotNull(ack, "BYE_ACK");
                Assert.AreEqual((uint)n, ack.Samples);
                string rec = Path.Combine(TestEnv.Require("IART_DATA_DIR"), ack.Recording);
                Assert.IsTrue(File.Exists(rec), "recording " + rec);
                Assert.AreEqual(n + 1, File.ReadAllLines(rec).Length, "header + one row per STATE");
                Thread.Sleep(200);
                Assert.AreEqual(ConnectionState.Stopped, c.State, "no reconnect after BYE");
                Assert.AreEqual(1, c.ConnectCount);
            }
        }

        [Test, Timeout(30000)]
        public void NegotiatedVersionIsTls12OrNewerAndIsRecorded()
        {
            using (IartClient c = TlsClient("unity_tls_version", TrustTestCa()))
            {
                c.Connect(Timeout);
                SslProtocols p = c.TlsProtocol;
                string line = RuntimeName() + " negotiated " + p + " (offered " + new TlsOptions().Protocols + ")";
                Console.WriteLine("[tls] " + line);
                string report = Environment.GetEnvironmentVariable("IART_TLS_REPORT");
                if (!string.IsNullOrEmpty(report)) File.WriteAllText(report, line + "\n");
                Assert.IsTrue(p == SslProtocols.Tls12 || (int)p == 12288, "TLS 1.2 or 1.3, got " + p);
                Assert.AreEqual(SslProtocols.Tls12, p, "the client offers TLS 1.2 only by default");
                Assert.IsNotNull(c.Bye(Timeout));
            }
        }

        static string RuntimeName()
        {
            Type mono = Type.GetType("Mono.Runtime");
            if (mono == null) return ".NET " + Environment.Version;
            System.Reflection.MethodInfo m = mono.GetMethod("GetDisplayName",
                System.Reflection.BindingFlags.NonPublic | System.Reflection.BindingFlags.Static);
            return "Mono " + (m != null ? m.Invoke(null, null) : Environment.Version.ToString());
        }

        [Test, Timeout(30000)]
        public void DnsServerNameIsCheckedAndPingKeepsAnIdleTlsSessionUp()
        {
            TlsOptions t = TlsOptions.TrustingCa(File.ReadAllBytes(TestEnv.Require("IART_TLS_CA"))); // PEM bytes
            t.ServerName = "LOCALHOST."; // case and a trailing dot do not matter
            using (IartClient c = TlsClient("unity_tls_dns", t))
            {
                c.Connect(Timeout);
                TestEnv.Expect(c, ClientEventKind.Connected, Timeout, "welcome");
                // Idle past DeadAfterMs (1.5 s): only PING / PONG cross, written while a TLS read is pending.
                Thread.Sleep(2200);
                Assert.IsTrue(c.IsConnected, "PING keeps the TLS session up: " + c.LastFailure);
                Assert.AreEqual(1, c.ConnectCount, "no reconnect");
                Assert.AreEqual(0, c.PendingEvents, "no disconnect while idle");
                ShortSession(c, 5);
            }
        }

        [Test, Timeout(60000)]
        public void KilledTlsServerIsDetectedAndTheClientReconnectsOverTls()
        {
            string tlsArgs = TlsServerArgs("IART_TLS_SERVER_CERT", "IART_TLS_SERVER_KEY");
            using (PeerProcess server = PeerProcess.Server(TestEnv.Require("IART_DATA_DIR"), tlsArgs).Start())
            using (IartClient c = Client("127.0.0.1", server.Port, "unity_tls_restart", TrustTestCa(), true))
            {
                WelcomeMsg w1 = c.Connect(Timeout);
                TestEnv.Expect(c, ClientEventKind.Connected, Timeout, "first welcome");
                StateGen gen = new StateGen(5);
                for (int i = 0; i < 3; i++) c.SendState(i / 30.0, gen.Next(), new Vec3(), Label.None);
                for (int i = 0; i < 3; i++) TestEnv.Expect(c, ClientEventKind.Decision, Timeout, "before the kill");

                Stopwatch sw = Stopwatch.StartNew();
                server.Kill();
                ClientEvent lost = TestEnv.Expect(c, ClientEventKind.Disconnected, 2000, "TLS server killed");
                Assert.Less(sw.ElapsedMilliseconds, 2000, "a dead TLS connection is seen within 2 s");
                Assert.IsTrue(lost.WillReconnect);
                Assert.IsNull(lost.TlsError, "a lost connection is not a TLS failure");

                Thread.Sleep(300);
                server.Start();
                ClientEvent back = TestEnv.Expect(c, ClientEventKind.Connected, 15000, "reconnect over TLS");
                Assert.AreNotEqual(w1.Session, back.Welcome.Session, "a new session, a new handshake");
                Assert.AreEqual(2, c.ConnectCount);
                Assert.IsTrue(c.TlsProtocol >= SslProtocols.Tls12);
                uint seq = c.SendState(1, gen.Next(), new Vec3(), Label.None);
                Assert.AreEqual(4u, seq, "seq keeps increasing across reconnects");
                Assert.AreEqual(seq, TestEnv.Expect(c, ClientEventKind.Decision, Timeout, "after the reconnect").Decision.Seq);
                Assert.IsNotNull(c.Bye(Timeout));
            }
        }

        // ---- the server's certificate ----

        [Test, Timeout(30000)]
        public void CertificateFromAnUnrelatedCaIsRefusedAndNotRetried()
        {
            using (IartClient c = TlsClient("unity_tls_other_ca", TlsOptions.TrustingCaFile(TestEnv.Require("IART_TLS_OTHER_CA"))))
            {
                IartTlsException e = ExpectRefused(c, TlsFailure.ServerCertificateUntrusted, "does not chain to the trusted CA");
                StringAssert.Contains("unrelated CA", e.Message, "names the CA it trusted");
            }
        }

        [Test, Timeout(30000)]
        public void PlatformStoreDoesNotTrustThePrivateTestCa()
        {
            using (IartClient c = TlsClient("unity_tls_platform", new TlsOptions()))
            {
                ExpectRefused(c, TlsFailure.ServerCertificateUntrusted, "platform's certificate store");
            }
        }

        [Test, Timeout(60000)]
        public void ImpostorCaOfTheSameNameIsRefused()
        {
            // The server's certificate names "iART test CA" as its issuer but was signed by another key.
            string args = TlsServerArgs("IART_TLS_IMPOSTOR_CERT", "IART_TLS_IMPOSTOR_KEY");
            using (PeerProcess server = PeerProcess.Server(TestEnv.Require("IART_DATA_DIR"), args).Start())
            using (IartClient c = Client("127.0.0.1", server.Port, "unity_tls_impostor", TrustTestCa(), true))
            {
                IartTlsException e = ExpectRefused(c, TlsFailure.ServerCertificateUntrusted, null);
                StringAssert.Contains("iART test CA", e.Message);
            }
        }

        [Test, Timeout(30000)]
        public void ServerNameTheCertificateDoesNotCarryIsRefused()
        {
            TlsOptions t = TrustTestCa();
            t.ServerName = "iart.example.org";
            using (IartClient c = TlsClient("unity_tls_name", t))
            {
                IartTlsException e = ExpectRefused(c, TlsFailure.ServerNameMismatch, "\"iart.example.org\"");
                StringAssert.Contains("DNS:localhost, IP:127.0.0.1", e.Message, "says which names it carries");
            }
        }

        // ---- mutual TLS ----

        [Test, Timeout(30000)]
        public void MutualTlsWithoutAClientCertificateFailsWithAClearError()
        {
            using (IartClient c = MutualClient("unity_mtls_none", TrustTestCa()))
            {
                IartTlsException e = ExpectRefused(c, TlsFailure.ClientCertificateRequired, "requires a client certificate");
                StringAssert.Contains("iART test client CA", e.Message, "names the CA the server wants");
            }
        }

        [Test, Timeout(30000)]
        public void MutualTlsWithTheRightPfxGetsWelcome()
        {
            TlsOptions t = TrustTestCa();
            t.ClientCertificatePath = TestEnv.Require("IART_TLS_CLIENT_PFX");
            t.ClientCertificatePassword = TestEnv.Require("IART_TLS_CLIENT_PFX_PASSWORD");
            using (IartClient c = MutualClient("unity_mtls", t))
            {
                WelcomeMsg w = c.Connect(Timeout);
                Assert.IsNotEmpty(w.Session);
                Assert.IsTrue(c.TlsProtocol >= SslProtocols.Tls12);
                ShortSession(c, 10);
            }
        }

        [Test, Timeout(30000)]
        public void MutualTlsWithACertificateFromAnotherCaIsRefused()
        {
            TlsOptions t = TrustTestCa();
            // Loaded by the app itself this time (X509Certificate2), not from a path.
            t.ClientCertificate = TlsOptions.LoadPkcs12(TestEnv.Require("IART_TLS_OTHER_CLIENT_PFX"), TestEnv.Require("IART_TLS_CLIENT_PFX_PASSWORD"));
            using (IartClient c = MutualClient("unity_mtls_other", t))
            {
                IartTlsException e = ExpectRefused(c, TlsFailure.ClientCertificateRejected, "refused the client certificate");
                StringAssert.Contains("unity-other-client", e.Message, "names the certificate sent");
            }
        }

        [Test, Timeout(30000)]
        public void WrongPfxPasswordOrAnAesPfxIsAConfigurationError()
        {
            TlsOptions t = TrustTestCa();
            t.ClientCertificatePath = TestEnv.Require("IART_TLS_CLIENT_PFX");
            t.ClientCertificatePassword = "not the password";
            using (IartClient c = MutualClient("unity_mtls_pw", t))
            {
                ExpectRefused(c, TlsFailure.Configuration, TestEnv.Require("IART_TLS_CLIENT_PFX"));
            }
            // OpenSSL 3's default PKCS#12 (AES-256, PBKDF2): Mono cannot read it; the error says how to re-export.
            t.ClientCertificatePath = TestEnv.Require("IART_TLS_CLIENT_PFX_AES");
            t.ClientCertificatePassword = TestEnv.Require("IART_TLS_CLIENT_PFX_PASSWORD");
            bool readable;
            try { TlsOptions.LoadPkcs12(t.ClientCertificatePath, t.ClientCertificatePassword); readable = true; }
            catch (System.Security.Cryptography.CryptographicException) { readable = false; }
            Console.WriteLine("[tls] this runtime " + (readable ? "reads" : "does not read") + " AES-encrypted PKCS#12 (OpenSSL 3's default)");
            if (!readable)
            {
                using (IartClient c = MutualClient("unity_mtls_aes", t))
                {
                    ExpectRefused(c, TlsFailure.Configuration, "PBE-SHA1-3DES");
                }
            }
        }

        // ---- the wrong kind of server ----

        [Test, Timeout(30000)]
        public void TlsClientAgainstThePlaintextServerFailsFastWithAClearError()
        {
            string host;
            int port;
            Addr("IART_SERVER_ADDR", out host, out port);
            using (IartClient c = Client(host, port, "unity_tls_plain", TrustTestCa(), true))
            {
                ExpectRefused(c, TlsFailure.NotTlsServer, "not a TLS server");
            }
        }

        [Test, Timeout(30000)]
        public void PlaintextClientAgainstTheTlsServerIsToldToTurnTlsOn()
        {
            using (IartClient c = TlsClient("unity_plain_on_tls", null))
            {
                Assert.IsFalse(c.UsesTls);
                ExpectRefused(c, TlsFailure.ServerRequiresTls, "speaks TLS");
            }
        }

        [Test, Timeout(60000)]
        public void Tls13OnlyServerRefusesTheTls12Client()
        {
            string args = "--tls13-only " + TlsServerArgs("IART_TLS_SERVER_CERT", "IART_TLS_SERVER_KEY");
            using (PeerProcess server = PeerProcess.Server(TestEnv.Require("IART_DATA_DIR"), args).Start())
            using (IartClient c = Client("127.0.0.1", server.Port, "unity_tls13", TrustTestCa(), true))
            {
                IartTlsException e = ExpectRefused(c, TlsFailure.ProtocolMismatch, "--tls13-only");
                StringAssert.Contains("protocol_version", e.Message, "the server's alert");
            }
        }

        [Test, Timeout(30000)]
        public void HungTlsHandshakeTimesOutAndIsRetried()
        {
            // Accepts the TCP connection and never answers the TLS hello.
            TcpListener l = new TcpListener(IPAddress.Loopback, 0);
            l.Start();
            List<Socket> held = new List<Socket>();
            try
            {
                int port = ((IPEndPoint)l.LocalEndpoint).Port;
                ClientOptions o = IartClient.DefaultOptions();
                o.Tls = TrustTestCa();
                o.ConnectTimeoutMs = 500;
                using (IartClient c = new IartClient("127.0.0.1", port, new SessionConfig { Patient = "unity_tls_hang" }, o))
                {
                    Stopwatch sw = Stopwatch.StartNew();
                    c.Start();
                    for (int attempt = 1; attempt <= 2; attempt++)
                    {
                        while (l.Pending()) held.Add(l.AcceptSocket());
                        ClientEvent ev = TestEnv.Expect(c, ClientEventKind.Disconnected, 3000, "handshake timeout #" + attempt);
                        while (l.Pending()) held.Add(l.AcceptSocket());
                        Assert.IsNotNull(ev.TlsError, ev.Reason);
                        Assert.AreEqual(TlsFailure.Timeout, ev.TlsError.Kind, ev.Reason);
                        Assert.IsTrue(ev.TlsError.Retryable);
                        Assert.IsTrue(ev.WillReconnect, "a timeout is retried with back-off");
                        StringAssert.Contains("500 ms", ev.Reason);
                    }
                    Assert.Less(sw.ElapsedMilliseconds, 4000, "two 500 ms attempts and a back-off");
                    Assert.AreNotEqual(ConnectionState.Stopped, c.State);
                    Assert.AreEqual(0, c.ConnectCount);
                }
                // With AutoReconnect off the blocking Connect throws the timeout itself.
                o.AutoReconnect = false;
                using (IartClient c = new IartClient("127.0.0.1", port, new SessionConfig { Patient = "unity_tls_hang" }, o))
                {
                    IartTlsException e = Assert.Throws<IartTlsException>(delegate { c.Connect(Timeout); });
                    Assert.AreEqual(TlsFailure.Timeout, e.Kind);
                }
            }
            finally
            {
                while (l.Pending()) held.Add(l.AcceptSocket());
                foreach (Socket s in held) s.Close();
                l.Stop();
            }
        }

        // ---- certificate helpers (no server) ----

        [Test]
        public void ServerNamesAreMatchedAgainstSubjectAltNamesOnly()
        {
            X509Certificate2 server = TlsOptions.LoadCertificates(TestEnv.Require("IART_TLS_SERVER_CERT"))[0];
            string why;
            foreach (string ok in new string[] { "localhost", "LocalHost", "localhost.", "127.0.0.1" })
                Assert.IsTrue(TlsValidation.MatchesName(server, ok, out why), ok + ": " + why);
            foreach (string bad in new string[] { "127.0.0.2", "::1", "localhost.localdomain", "host", "2130706433", "" })
                Assert.IsFalse(TlsValidation.MatchesName(server, bad, out why), bad + " must not match");

            X509Certificate2 wild = TlsOptions.LoadCertificates(TestEnv.Require("IART_TLS_WILDCARD_CERT"))[0];
            Assert.IsTrue(TlsValidation.MatchesName(wild, "a.iart.test", out why), why);
            Assert.IsTrue(TlsValidation.MatchesName(wild, "Server-1.IART.test", out why), why);
            Assert.IsFalse(TlsValidation.MatchesName(wild, "iart.test", out why), "the wildcard needs a label");
            Assert.IsFalse(TlsValidation.MatchesName(wild, "a.b.iart.test", out why), "one label only");
            Assert.IsFalse(TlsValidation.MatchesName(wild, "a.iart.test.evil", out why));

            X509Certificate2 cnOnly = TlsOptions.LoadCertificates(TestEnv.Require("IART_TLS_CN_ONLY_CERT"))[0];
            Assert.AreEqual("CN=localhost", cnOnly.Subject);
            Assert.IsFalse(TlsValidation.MatchesName(cnOnly, "localhost", out why), "the CN is not a name to match");
            StringAssert.Contains("no subjectAltName", why);
        }

        [Test]
        public void CaCertificatesLoadFromPemBundlesAndDer()
        {
            byte[] ca = File.ReadAllBytes(TestEnv.Require("IART_TLS_CA"));
            byte[] other = File.ReadAllBytes(TestEnv.Require("IART_TLS_OTHER_CA"));
            byte[] bundle = new byte[ca.Length + other.Length];
            Array.Copy(ca, bundle, ca.Length);
            Array.Copy(other, 0, bundle, ca.Length, other.Length);
            X509Certificate2Collection both = TlsOptions.LoadCertificates(bundle);
            Assert.AreEqual(2, both.Count);
            Assert.AreEqual("CN=iART test CA", both[0].Subject);
            Assert.AreEqual("CN=unrelated CA", both[1].Subject);
            X509Certificate2Collection der = TlsOptions.LoadCertificates(both[0].RawData);
            Assert.AreEqual(1, der.Count);
            Assert.AreEqual(both[0].Thumbprint, der[0].Thumbprint);
            Assert.Throws<ArgumentException>(delegate { TlsOptions.LoadCertificates(System.Text.Encoding.ASCII.GetBytes("hello")); });

            // The server certificate chains to the test CA, found in a bundle, and not to the unrelated one.
            X509Certificate2 leaf = TlsOptions.LoadCertificates(TestEnv.Require("IART_TLS_SERVER_CERT"))[0];
            string why;
            Assert.IsTrue(TlsValidation.ChainsTo(leaf, null, both, out why), why);
            Assert.IsFalse(TlsValidation.ChainsTo(leaf, null, TlsOptions.LoadCertificates(other), out why));
            StringAssert.Contains("does not chain", why);
            Assert.IsTrue(TlsValidation.IsServerCertificate(leaf, out why), why);
            X509Certificate2 client = TlsOptions.LoadPkcs12(TestEnv.Require("IART_TLS_CLIENT_PFX"), TestEnv.Require("IART_TLS_CLIENT_PFX_PASSWORD"));
            Assert.IsTrue(client.HasPrivateKey);
            Assert.IsFalse(TlsValidation.IsServerCertificate(client, out why), "a clientAuth-only certificate is no server's");
            StringAssert.Contains("serverAuth", why);
        }
    }
}
