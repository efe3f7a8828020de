// The byte pipe under a FramedClient: a plain TCP socket, or an SslStream over it. The TLS handshake lives
// here: the certificate checks (TlsValidation), the client certificate, and the reading of why a handshake
// failed (what the server sent, which alert, which callback ran), so that the error says what is wrong the same
// way on every runtime instead of passing on the TLS library's own text alone.
using System;
using System.IO;
using System.Net.Security;
using System.Net.Sockets;
using System.Security.Authentication;
using System.Security.Cryptography.X509Certificates;
using System.Threading;
using System.Threading.Tasks;

namespace Iart.Client.Core
{
    /// <summary>A connected byte pipe. One thread receives; writes are serialised by the caller.</summary>
    internal abstract class Transport
    {
        public readonly Socket Socket;
        /// <summary>Where <see cref="Receive"/> puts the bytes.</summary>
        public readonly byte[] Buffer = new byte[16384];

        protected Transport(Socket socket)
        {
            Socket = socket;
        }

        /// <summary>Wait up to <paramref name="timeoutMs"/> for bytes: -1 = none yet, 0 = the peer closed,
        /// n = n bytes in <see cref="Buffer"/>. Errors are IOException, SocketException or
        /// ObjectDisposedException.</summary>
        public abstract int Receive(int timeoutMs);

        /// <summary>Write all bytes. Errors as for <see cref="Receive"/>.</summary>
        public abstract void Write(byte[] data, int offset, int count);

        /// <summary>The TLS version in use, or None for plaintext.</summary>
        public virtual SslProtocols Protocol
        {
            get { return SslProtocols.None; }
        }

        /// <summary>The server's validated certificate, or null for plaintext.</summary>
        public virtual X509Certificate2 RemoteCertificate
        {
            get { return null; }
        }

        /// <summary>Shut the socket down (wakes the receiver; the owner closes later).</summary>
        public void Abort()
        {
            try { Socket.Shutdown(SocketShutdown.Both); } catch (Exception) { }
        }

        public virtual void Close()
        {
            Abort();
            try { Socket.Close(); } catch (Exception) { }
        }
    }

    internal sealed class PlainTransport : Transport
    {
        public PlainTransport(Socket s) : base(s)
        {
        }

        public override int Receive(int timeoutMs)
        {
            if (!Socket.Poll(timeoutMs * 1000, SelectMode.SelectRead)) return -1;
            return Socket.Receive(Buffer, 0, Buffer.Length, SocketFlags.None);
        }

        public override void Write(byte[] data, int offset, int count)
        {
            int end = offset + count;
            while (offset < end) offset += Socket.Send(data, offset, end - offset, SocketFlags.None);
        }
    }

    /// <summary>An authenticated SslStream. Reading keeps one BeginRead outstanding and waits on it with a
    /// timeout (an SslStream may hold decrypted bytes that Socket.Poll cannot see, and a read timeout on an
    /// SslStream may leave it unusable).</summary>
    internal sealed class TlsTransport : Transport
    {
        readonly SslStream ssl;
        readonly string where;
        readonly SslProtocols protocol;
        readonly X509Certificate2 remote;
        // Set by the read's callback: one event for the connection instead of a wait handle per read. Never
        // disposed: a late callback after Close must not hit a disposed event on a pool thread.
        readonly ManualResetEvent readReady = new ManualResetEvent(false);
        readonly AsyncCallback onRead;
        IAsyncResult pending;

        public TlsTransport(Socket s, SslStream ssl, string where, X509Certificate2 remote) : base(s)
        {
            this.ssl = ssl;
            this.where = where;
            this.remote = remote;
            protocol = ssl.SslProtocol;
            onRead = delegate { readReady.Set(); };
        }

        public override SslProtocols Protocol
        {
            get { return protocol; }
        }

        public override X509Certificate2 RemoteCertificate
        {
            get { return remote; }
        }

        public override int Receive(int timeoutMs)
        {
            try
            {
                if (pending == null)
                {
                    readReady.Reset();
                    pending = ssl.BeginRead(Buffer, 0, Buffer.Length, onRead, null);
                }
                if (!pending.IsCompleted && !readReady.WaitOne(timeoutMs)) return -1;
                IAsyncResult done = pending;
                pending = null;
                return ssl.EndRead(done);
            }
            catch (Exception e)
            {
                throw AsIo(e, "TLS read from");
            }
        }

        public override void Write(byte[] data, int offset, int count)
        {
            try
            {
                ssl.Write(data, offset, count);
            }
            catch (Exception e)
            {
                throw AsIo(e, "TLS write to");
            }
        }

        /// <summary>What the caller handles (IOException and friends); anything else from the TLS stack
        /// (AggregateException on Mono, AuthenticationException, InvalidOperationException) becomes an
        /// IOException so that the connection is dropped and retried, not the client stopped.</summary>
        Exception AsIo(Exception e, string what)
        {
            Exception u = TlsHandshake.Unwrap(e);
            if (u is IOException || u is SocketException || u is ObjectDisposedException) return u;
            return new IOException(what + " " + where + " failed: " + TlsHandshake.Chain(u), u);
        }

        public override void Close()
        {
            Abort();
            try { ssl.Dispose(); } catch (Exception) { }
            try { Socket.Close(); } catch (Exception) { }
        }
    }

    /// <summary>One client-side TLS handshake over a connected socket.</summary>
    internal sealed class TlsHandshake
    {
        readonly TlsOptions options;
        readonly TlsMaterial material;
        readonly string where;      // "the server at 127.0.0.1:5555"
        readonly string serverName;
        // What happened during the handshake (written by the TLS stack's callbacks, on its threads).
        volatile bool validated;
        volatile string rejectWhy;
        TlsFailure rejectKind;
        volatile bool certRequested;
        volatile bool certSent;
        string[] acceptableIssuers = new string[0];
        X509Certificate2 serverCert;

        TlsHandshake(TlsOptions options, TlsMaterial material, string where, string serverName)
        {
            this.options = options;
            this.material = material;
            this.where = where;
            this.serverName = serverName;
        }

        /// <summary>Run the handshake within <paramref name="timeoutMs"/>. Returns the transport, or null when
        /// <paramref name="stop"/> was set meanwhile. Throws <see cref="IartTlsException"/>; the socket is closed
        /// on every failure.</summary>
        public static TlsTransport Run(Socket s, TlsOptions options, TlsMaterial material, string host, int port,
            string peerName, int timeoutMs, WaitHandle stop)
        {
            string name = string.IsNullOrEmpty(options.ServerName) ? host : options.ServerName.Trim();
            string where = string.Format("the {0} at {1}:{2}", peerName, host, port);
            TlsHandshake h = new TlsHandshake(options, material, where, name);
            return h.Run(s, timeoutMs, stop);
        }

        TlsTransport Run(Socket s, int timeoutMs, WaitHandle stop)
        {
            SniffStream sniff = new SniffStream(new NetworkStream(s, false));
            SslStream ssl = new SslStream(sniff, false, Validate, Select);
            X509CertificateCollection mine = new X509CertificateCollection();
            if (material.ClientCertificate != null) mine.Add(material.ClientCertificate);
            IAsyncResult ar;
            try
            {
                ar = ssl.BeginAuthenticateAsClient(serverName, mine, options.Protocols, false, null, null);
            }
            catch (Exception e)
            {
                Close(ssl, s);
                throw Classify(e, sniff);
            }
            int w = WaitHandle.WaitAny(new WaitHandle[] { ar.AsyncWaitHandle, stop }, timeoutMs);
            if (w != 0)
            {
                Close(ssl, s);
                // Let the aborted handshake finish so that its error is observed, not left to the finaliser.
                ThreadPool.QueueUserWorkItem(delegate
                {
                    try { ssl.EndAuthenticateAsClient(ar); } catch (Exception) { }
                });
                if (w == 1) return null;
                throw new IartTlsException(TlsFailure.Timeout, string.Format(
                    "TLS handshake with {0} (server name \"{1}\") did not finish within {2} ms{3}", where, serverName,
                    timeoutMs, sniff.Received == 0 ? ": the server sent nothing (hung, overloaded, or not a TLS server " +
                    "that waits for more)" : ""), null, null);
            }
            try
            {
                ssl.EndAuthenticateAsClient(ar);
            }
            catch (Exception e)
            {
                Close(ssl, s);
                throw Classify(e, sniff);
            }
            if (!validated)
            {
                // The TLS stack finished without asking us about the certificate: never accept that.
                Close(ssl, s);
                throw new IartTlsException(TlsFailure.ServerCertificateUntrusted, "TLS with " + where +
                    ": the server's certificate was not validated by the client (the TLS stack skipped the " +
                    "validation callback); refusing the connection", null, null);
            }
            sniff.Sniffing = false;
            return new TlsTransport(s, ssl, where, serverCert);
        }

        static void Close(SslStream ssl, Socket s)
        {
            try { s.Shutdown(SocketShutdown.Both); } catch (Exception) { }
            try { ssl.Dispose(); } catch (Exception) { }
            try { s.Close(); } catch (Exception) { }
        }

        // ---- callbacks ----

        bool Validate(object sender, X509Certificate certificate, X509Chain chain, SslPolicyErrors errors)
        {
            try
            {
                if (certificate == null) return Reject(TlsFailure.ServerCertificateUntrusted, "the server sent no certificate");
                // A copy: the runtime may reset the instance it passes once the callback returns (Mono does).
                X509Certificate2 leaf = new X509Certificate2(certificate.GetRawCertData());
                serverCert = leaf;
                string why;
                if (material.TrustedCas == null)
                {
                    // The name is checked below by the same code on every runtime (Mono does not flag it at all).
                    SslPolicyErrors rest = errors & ~SslPolicyErrors.RemoteCertificateNameMismatch;
                    if (rest != SslPolicyErrors.None)
                        return Reject(TlsFailure.ServerCertificateUntrusted, "the server's certificate " +
                            TlsValidation.Describe(leaf) + " is not trusted by the platform's certificate store (" + rest +
                            (chain != null ? TlsValidation.StatusText(chain.ChainStatus) : "") +
                            "); for a clinic's own CA give its certificate (TlsOptions.CaCertificatesPath / the CA field)");
                }
                else if (!TlsValidation.ChainsTo(leaf, chain, material.TrustedCas, out why))
                {
                    return Reject(TlsFailure.ServerCertificateUntrusted, why);
                }
                if (!TlsValidation.IsServerCertificate(leaf, out why)) return Reject(TlsFailure.ServerCertificateUntrusted, why);
                if (!TlsValidation.MatchesName(leaf, serverName, out why)) return Reject(TlsFailure.ServerNameMismatch, why);
                validated = true;
                return true;
            }
            catch (Exception e)
            {
                return Reject(TlsFailure.ServerCertificateUntrusted, "the server's certificate could not be checked: " +
                    e.GetType().Name + ": " + e.Message);
            }
        }

        bool Reject(TlsFailure kind, string why)
        {
            rejectKind = kind;
            rejectWhy = why;
            return false;
        }

        X509Certificate Select(object sender, string targetHost, X509CertificateCollection local, X509Certificate remote,
            string[] issuers)
        {
            // Some stacks (SChannel) also call this before the server asks, without the server's certificate.
            if (remote != null || (issuers != null && issuers.Length > 0))
            {
                certRequested = true;
                if (issuers != null) acceptableIssuers = issuers;
                certSent = material.ClientCertificate != null;
            }
            return material.ClientCertificate;
        }

        // ---- why it failed ----

        IartTlsException Classify(Exception e, SniffStream sniff)
        {
            Exception u = Unwrap(e);
            string detail = Chain(e);
            string head = "TLS handshake with " + where + " failed: ";
            string tail = " [" + detail + "]";
            if (rejectWhy != null)
                return new IartTlsException(rejectKind, head + rejectWhy + tail, detail, u);
            if (sniff.Received > 0 && !sniff.LooksLikeTls)
                return new IartTlsException(TlsFailure.NotTlsServer, head + "the peer is not a TLS server: it answered " +
                    "the TLS hello with " + sniff.FirstBytesHex + " (an iART server started without --tls-cert? then " +
                    "turn TLS off, or start it with --tls-cert/--tls-key)" + tail, detail, u);
            int alert = sniff.Alert;
            string alertText = alert >= 0 ? "alert " + AlertName(alert) + " (" + alert + ")" : null;
            string mineText = material.ClientCertificate != null ? TlsValidation.Describe(material.ClientCertificate) : null;
            string issuersText = acceptableIssuers.Length > 0
                ? " (it accepts certificates issued by " + string.Join("; ", acceptableIssuers) + ")" : "";
            if (alert == 70 || alert == 71 || (alert == 40 && !sniff.SawServerHello))
                return new IartTlsException(TlsFailure.ProtocolMismatch, head + "the server refused the TLS versions or " +
                    "cipher suites offered (" + options.Protocols + "): " + alertText + ". Unity and Mono speak TLS 1.2: " +
                    "a server started with --tls13-only refuses them" + tail, detail, u);
            if (alert == 116 || (certRequested && !certSent))
                return new IartTlsException(TlsFailure.ClientCertificateRequired, head + "the server requires a client " +
                    "certificate (mutual TLS, --tls-client-ca)" + issuersText + " and none is configured: give a .pfx " +
                    "(TlsOptions.ClientCertificatePath and ClientCertificatePassword)" +
                    (alertText != null ? "; " + alertText : "") + tail, detail, u);
            if (certSent && validated && (IsCertificateAlert(alert) || alert < 0))
                return new IartTlsException(TlsFailure.ClientCertificateRejected, head + "the server refused the client " +
                    "certificate " + mineText + issuersText + (alertText != null ? ": " + alertText : "") + tail, detail, u);
            if (sniff.Received == 0)
                return new IartTlsException(TlsFailure.HandshakeFailed, head + "the server closed the connection " +
                    "without answering the TLS hello" + tail, detail, u);
            return new IartTlsException(TlsFailure.HandshakeFailed, head + (alertText != null ? "the server sent " +
                alertText : "the handshake broke off") + tail, detail, u);
        }

        static bool IsCertificateAlert(int a)
        {
            return a == 42 || a == 43 || a == 44 || a == 45 || a == 46 || a == 48 || a == 49 || a == 40;
        }

        static string AlertName(int a)
        {
            switch (a)
            {
                case 0: return "close_notify";
                case 10: return "unexpected_message";
                case 20: return "bad_record_mac";
                case 22: return "record_overflow";
                case 40: return "handshake_failure";
                case 42: return "bad_certificate";
                case 43: return "unsupported_certificate";
                case 44: return "certificate_revoked";
                case 45: return "certificate_expired";
                case 46: return "certificate_unknown";
                case 47: return "illegal_parameter";
                case 48: return "unknown_ca";
                case 49: return "access_denied";
                case 50: return "decode_error";
                case 51: return "decrypt_error";
                case 70: return "protocol_version";
                case 71: return "insufficient_security";
                case 80: return "internal_error";
                case 86: return "inappropriate_fallback";
                case 90: return "user_canceled";
                case 109: return "missing_extension";
                case 110: return "unsupported_extension";
                case 112: return "unrecognized_name";
                case 116: return "certificate_required";
                case 120: return "no_application_protocol";
                default: return "#" + a;
            }
        }

        internal static Exception Unwrap(Exception e)
        {
            while (e is AggregateException && e.InnerException != null) e = e.InnerException;
            return e;
        }

        /// <summary>The messages of an exception and its inner ones, joined.</summary>
        internal static string Chain(Exception e)
        {
            System.Text.StringBuilder b = new System.Text.StringBuilder();
            string last = null;
            for (Exception x = e; x != null; x = x.InnerException)
            {
                if (x is AggregateException && x.InnerException != null) continue;
                string m = x.Message.Replace("\r", " ").Replace("\n", " ").Trim();
                if (m == last) continue;
                if (b.Length > 0) b.Append(" / ");
                b.Append(x.GetType().Name).Append(": ").Append(m);
                last = m;
            }
            return b.ToString();
        }
    }

    /// <summary>The stream under the SslStream: passes bytes through and, during the handshake, reads the TLS
    /// record headers the server sends (not their encrypted contents): whether the peer speaks TLS at all, the
    /// first plaintext alert, whether a ServerHello arrived.</summary>
    internal sealed class SniffStream : Stream
    {
        readonly Stream inner;
        public volatile bool Sniffing = true;
        long received;
        readonly byte[] first = new byte[8];
        int firstN;
        // record parser state
        readonly byte[] header = new byte[5];
        int headerN;
        int bodyLeft;
        int recordType;
        int bodyPos;
        bool cipherChanged;
        int alert = -1;
        bool sawServerHello;
        byte[] lastReadBuffer;
        int lastReadOffset;

        public SniffStream(Stream inner)
        {
            this.inner = inner;
        }

        public long Received { get { return Interlocked.Read(ref received); } }

        /// <summary>The first bytes are a TLS record header (content type 20-23, version 3.x).</summary>
        public bool LooksLikeTls
        {
            get
            {
                lock (first)
                {
                    if (firstN == 0) return true;
                    if (first[0] < 20 || first[0] > 23) return false;
                    if (firstN >= 2 && first[1] != 3) return false;
                    if (firstN >= 3 && first[2] > 4) return false;
                    return true;
                }
            }
        }

        public string FirstBytesHex
        {
            get
            {
                lock (first)
                {
                    System.Text.StringBuilder b = new System.Text.StringBuilder();
                    for (int i = 0; i < firstN; i++) b.Append(i == 0 ? "" : " ").Append(first[i].ToString("x2"));
                    return "bytes " + b + (received > firstN ? " ..." : "");
                }
            }
        }

        /// <summary>The description of the first plaintext alert the server sent, or -1.</summary>
        public int Alert { get { lock (first) return alert; } }

        public bool SawServerHello { get { lock (first) return sawServerHello; } }

        void Observe(byte[] buf, int off, int n)
        {
            if (n <= 0) return;
            Interlocked.Add(ref received, n);
            if (!Sniffing) return;
            lock (first)
            {
                for (int i = 0; i < n; i++)
                {
                    byte b = buf[off + i];
                    if (firstN < first.Length) first[firstN++] = b;
                    if (bodyLeft == 0)
                    {
                        header[headerN++] = b;
                        if (headerN == 5)
                        {
                            headerN = 0;
                            recordType = header[0];
                            bodyLeft = (header[3] << 8) | header[4];
                            bodyPos = 0;
                            if (recordType == 20) cipherChanged = true;
                        }
                        continue;
                    }
                    // Inside a record body: a plaintext alert's description, a plaintext ServerHello.
                    if (!cipherChanged)
                    {
                        if (recordType == 21 && bodyPos == 1 && alert < 0) alert = b;
                        if (recordType == 22 && bodyPos == 0 && b == 2) sawServerHello = true;
                    }
                    bodyPos++;
                    bodyLeft--;
                }
            }
        }

        public override int Read(byte[] buffer, int offset, int count)
        {
            int n = inner.Read(buffer, offset, count);
            Observe(buffer, offset, n);
            return n;
        }

        public override IAsyncResult BeginRead(byte[] buffer, int offset, int count, AsyncCallback callback, object state)
        {
            // SslStream keeps at most one read outstanding.
            lastReadBuffer = buffer;
            lastReadOffset = offset;
            return inner.BeginRead(buffer, offset, count, callback, state);
        }

        public override int EndRead(IAsyncResult asyncResult)
        {
            int n = inner.EndRead(asyncResult);
            Observe(lastReadBuffer, lastReadOffset, n);
            return n;
        }

        public override Task<int> ReadAsync(byte[] buffer, int offset, int count, CancellationToken cancellationToken)
        {
            return inner.ReadAsync(buffer, offset, count, cancellationToken).ContinueWith(delegate(Task<int> t)
            {
                int n = t.GetAwaiter().GetResult();
                Observe(buffer, offset, n);
                return n;
            }, CancellationToken.None, TaskContinuationOptions.ExecuteSynchronously, TaskScheduler.Default);
        }

        public override void Write(byte[] buffer, int offset, int count)
        {
            inner.Write(buffer, offset, count);
        }

        public override IAsyncResult BeginWrite(byte[] buffer, int offset, int count, AsyncCallback callback, object state)
        {
            return inner.BeginWrite(buffer, offset, count, callback, state);
        }

        public override void EndWrite(IAsyncResult asyncResult)
        {
            inner.EndWrite(asyncResult);
        }

        public override Task WriteAsync(byte[] buffer, int offset, int count, CancellationToken cancellationToken)
        {
            return inner.WriteAsync(buffer, offset, count, cancellationToken);
        }

        public override void Flush()
        {
            inner.Flush();
        }

        public override Task FlushAsync(CancellationToken cancellationToken)
        {
            return inner.FlushAsync(cancellationToken);
        }

        public override bool CanRead { get { return inner.CanRead; } }
        public override bool CanWrite { get { return inner.CanWrite; } }
        public override bool CanSeek { get { return false; } }
        public override bool CanTimeout { get { return inner.CanTimeout; } }
        public override int ReadTimeout { get { return inner.ReadTimeout; } set { inner.ReadTimeout = value; } }
        public override int WriteTimeout { get { return inner.WriteTimeout; } set { inner.WriteTimeout = value; } }
        public override long Length { get { throw new NotSupportedException(); } }
        public override long Position { get { throw new NotSupportedException(); } set { throw new NotSupportedException(); } }
        public override long Seek(long offset, SeekOrigin origin) { throw new NotSupportedException(); }
        public override void SetLength(long value) { throw new NotSupportedException(); }

        protected override void Dispose(bool disposing)
        {
            if (disposing) inner.Dispose();
            base.Dispose(disposing);
        }
    }
}
