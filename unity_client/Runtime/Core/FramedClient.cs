// The connection machinery both clients share: one background thread that connects (TCP, then TLS when
// ClientOptions.Tls is set), sends the hello, reads frames, keeps the link alive, detects a dead peer and
// reconnects with back-off; sends from any thread under a lock; everything received goes to a bounded queue
// that the main thread drains.
using System;
using System.Diagnostics;
using System.IO;
using System.Net;
using System.Net.Sockets;
using System.Security.Authentication;
using System.Security.Cryptography.X509Certificates;
using System.Threading;

namespace Iart.Client.Core
{
    /// <summary>Connection state of a client.</summary>
    public enum ConnectionState
    {
        Idle,
        Connecting,
        /// <summary>Handshake done; messages flow.</summary>
        Connected,
        /// <summary>Waiting before the next connect attempt.</summary>
        Backoff,
        /// <summary>Stopped for good: <see cref="FramedClient.Close"/>, a BYE, a fatal error that a retry cannot
        /// fix (codes 2, 3, 4; a TLS failure other than a timeout or a broken-off handshake, see
        /// <see cref="IartTlsException.Retryable"/>), or AutoReconnect off.</summary>
        Stopped,
    }

    /// <summary>Base of <see cref="IartClient"/> and <see cref="BridgeClient"/>.</summary>
    public abstract class FramedClient : IDisposable
    {
        public readonly string Host;
        public readonly int Port;
        protected readonly ClientOptions Options;
        protected readonly EventQueue<ClientEvent> Queue;
        readonly string peerName;

        readonly object sendLock = new object();
        readonly object stateLock = new object();
        readonly ManualResetEvent stopSignal = new ManualResetEvent(false);
        readonly ManualResetEvent handshakeSignal = new ManualResetEvent(false);
        Thread thread;
        Transport transport;
        TlsMaterial tlsMaterial;
        volatile Transport lastTransport;
        volatile bool stopping;
        volatile bool stopAfterClose;
        volatile ConnectionState state = ConnectionState.Idle;
        readonly Stopwatch clock = Stopwatch.StartNew();
        long lastSentMs;
        long lastRecvMs;
        Message handshakeReply;
        Exception handshakeError;
        string lastFailure;
        int connects;
        bool welcomedThisConnection;

        protected FramedClient(string host, int port, ClientOptions options, string peerName)
        {
            Host = host;
            Port = port;
            Options = (options ?? new ClientOptions()).Clone();
            Queue = new EventQueue<ClientEvent>(Options.QueueCapacity);
            this.peerName = peerName;
        }

        /// <summary>Current connection state (any thread).</summary>
        public ConnectionState State
        {
            get { return state; }
        }

        public bool IsConnected
        {
            get { return state == ConnectionState.Connected; }
        }

        /// <summary>How many times the handshake succeeded (1 after the first connect, +1 per reconnect).</summary>
        public int ConnectCount
        {
            get { return connects; }
        }

        /// <summary>Why the last connection or attempt ended, or null.</summary>
        public string LastFailure
        {
            get { return lastFailure; }
        }

        /// <summary>True when the connection is (to be) TLS (<see cref="ClientOptions.Tls"/> set).</summary>
        public bool UsesTls
        {
            get { return Options.Tls != null; }
        }

        /// <summary>The TLS version of the current (or last) connection: None before the first TLS handshake
        /// and for plaintext. Unity and Mono negotiate Tls12.</summary>
        public SslProtocols TlsProtocol
        {
            get { Transport t = lastTransport; return t != null ? t.Protocol : SslProtocols.None; }
        }

        /// <summary>The server certificate the current (or last) TLS connection validated, or null.</summary>
        public X509Certificate2 TlsServerCertificate
        {
            get { Transport t = lastTransport; return t != null ? t.RemoteCertificate : null; }
        }

        /// <summary>Events dropped because the main thread did not drain the queue.</summary>
        public long DroppedEvents
        {
            get { return Queue.Dropped; }
        }

        /// <summary>Milliseconds since this client was created (monotonic).</summary>
        protected long NowMs
        {
            get { return clock.ElapsedMilliseconds; }
        }

        /// <summary>Start the background thread (connects, then reconnects as needed). Returns at once.</summary>
        public void Start()
        {
            lock (stateLock)
            {
                if (thread != null) return;
                stopping = false;
                state = ConnectionState.Connecting;
                thread = new Thread(Run);
                thread.IsBackground = true;
                thread.Name = "iart-" + peerName + "-" + Port;
                thread.Start();
            }
        }

        /// <summary>Start and block until the first handshake completes (for tools and tests; in Unity prefer
        /// <see cref="Start"/> and wait for the Connected event).</summary>
        /// <exception cref="IartServerException">the peer answered the hello with an ERROR.</exception>
        /// <exception cref="IartTlsException">the TLS handshake failed in a way that is not retried (or any way,
        /// with AutoReconnect off).</exception>
        /// <exception cref="TimeoutException">no handshake within the timeout.</exception>
        protected Message StartAndWait(int timeoutMs)
        {
            Start();
            if (!handshakeSignal.WaitOne(timeoutMs))
                throw new TimeoutException(string.Format("no handshake with the {0} at {1}:{2} within {3} ms{4}",
                    peerName, Host, Port, timeoutMs, lastFailure != null ? " (last failure: " + lastFailure + ")" : ""));
            lock (stateLock)
            {
                if (handshakeError != null) throw handshakeError;
                return handshakeReply;
            }
        }

        /// <summary>Take the next event, if any (main thread, non-blocking).</summary>
        public bool TryDequeue(out ClientEvent ev)
        {
            return Queue.TryDequeue(out ev);
        }

        /// <summary>Take the next event, waiting up to <paramref name="timeoutMs"/> (not for a Unity main
        /// thread).</summary>
        public bool TryDequeue(out ClientEvent ev, int timeoutMs)
        {
            return Queue.TryDequeue(out ev, timeoutMs);
        }

        /// <summary>Events waiting in the queue.</summary>
        public int PendingEvents
        {
            get { return Queue.Count; }
        }

        /// <summary>Send one message now. Returns false (and drops it) when not connected or the write fails;
        /// a failed write tears the connection down, and the receive thread reconnects.</summary>
        public bool Send(Message m)
        {
            byte[] frame = Codec.Encode(m);
            return SendFrame(frame, false);
        }

        bool SendFrame(byte[] frame, bool duringHandshake)
        {
            lock (sendLock)
            {
                Transport t = transport;
                if (t == null) return false;
                if (!duringHandshake && state != ConnectionState.Connected) return false;
                try
                {
                    t.Write(frame, 0, frame.Length);
                    Interlocked.Exchange(ref lastSentMs, NowMs);
                    return true;
                }
                catch (Exception e)
                {
                    if (e is SocketException || e is ObjectDisposedException || e is IOException)
                    {
                        lastFailure = "send failed: " + e.Message;
                        t.Abort();
                        return false;
                    }
                    throw;
                }
            }
        }

        /// <summary>Stop the background thread and close the connection (no BYE; see
        /// <see cref="IartClient.Bye"/>).</summary>
        public void Close()
        {
            Thread t;
            lock (stateLock)
            {
                stopping = true;
                stopSignal.Set();
                t = thread;
            }
            CloseSocket();
            if (t != null && t != Thread.CurrentThread) t.Join(2000);
            state = ConnectionState.Stopped;
        }

        public void Dispose()
        {
            Close();
        }

        /// <summary>After the current connection ends, do not reconnect (used after BYE).</summary>
        protected void StopAfterThisConnection()
        {
            stopAfterClose = true;
        }

        // ---- hooks for the two clients ----

        /// <summary>The hello to send right after connecting.</summary>
        protected abstract Message MakeHello();

        /// <summary>True if <paramref name="m"/> completes the handshake.</summary>
        protected abstract bool IsWelcome(Message m);

        /// <summary>Called on the receive thread after the handshake (e.g. re-send a TRAJECTORY).</summary>
        protected virtual void OnConnected(Message welcome)
        {
        }

        /// <summary>Handle one message after the handshake, on the receive thread.</summary>
        protected abstract void OnMessage(Message m);

        /// <summary>The keepalive to send when idle.</summary>
        protected abstract Message MakeKeepalive();

        /// <summary>True when the connection is expected to close now (e.g. after BYE_ACK): no Disconnected
        /// event is queued for it and no reconnect follows.</summary>
        protected virtual bool ClosedCleanly
        {
            get { return false; }
        }

        protected void Enqueue(ClientEvent ev)
        {
            Queue.Enqueue(ev);
        }

        // ---- the receive thread ----

        void Run()
        {
            int backoff = Options.ReconnectInitialMs;
            while (!stopping)
            {
                bool retry = true;
                string reason;
                IartTlsException tlsError = null;
                welcomedThisConnection = false;
                try
                {
                    RunOneConnection();
                    reason = "connection closed";
                }
                catch (IartTlsException e)
                {
                    // A certificate, a configuration or a protocol mismatch fails the same way next time: stop.
                    // A timeout or a handshake that broke off is retried like a failed TCP connect.
                    reason = e.Message;
                    retry = e.Retryable;
                    tlsError = e;
                    if (!retry || !Options.AutoReconnect)
                    {
                        lock (stateLock)
                        {
                            if (handshakeReply == null && handshakeError == null) handshakeError = e;
                        }
                    }
                }
                catch (IartServerException e)
                {
                    // A fatal ERROR: the peer closes the connection after it.
                    reason = e.Message;
                    retry = IsRetryable(e);
                }
                catch (ProtocolException e)
                {
                    reason = "protocol error from the " + peerName + ": " + e.Message;
                }
                catch (PeerClosedException e)
                {
                    reason = e.Message;
                }
                catch (TimeoutException e)
                {
                    reason = e.Message;
                }
                catch (SocketException e)
                {
                    reason = string.Format("{0} {1}:{2}: {3}", peerName, Host, Port, e.Message);
                }
                catch (ObjectDisposedException)
                {
                    reason = "connection closed";
                }
                catch (IOException e)
                {
                    reason = e.Message;
                }
                catch (Exception e)
                {
                    // A bug or an unencodable hello (e.g. a str over 1024 bytes): retrying cannot help.
                    reason = "the " + peerName + " client failed: " + e.GetType().Name + ": " + e.Message;
                    retry = false;
                }
                bool welcomed = welcomedThisConnection;
                bool clean = ClosedCleanly;
                CloseSocket();
                if (stopping) break;
                lastFailure = reason;
                bool again = retry && Options.AutoReconnect && !stopAfterClose && !clean;
                // Not Connected any more before anyone can see the Disconnected event.
                state = again ? ConnectionState.Backoff : ConnectionState.Stopped;
                if (!clean)
                {
                    ClientEvent ev = new ClientEvent();
                    ev.Kind = ClientEventKind.Disconnected;
                    ev.Reason = reason;
                    ev.WillReconnect = again;
                    ev.TlsError = tlsError;
                    Enqueue(ev);
                }
                if (!again) break;
                if (welcomed) backoff = Options.ReconnectInitialMs;
                if (stopSignal.WaitOne(backoff)) break;
                backoff = Math.Min(backoff * 2, Options.ReconnectMaxMs);
            }
            state = ConnectionState.Stopped;
            // Wake a StartAndWait that would otherwise wait for its full timeout.
            lock (stateLock)
            {
                if (handshakeReply == null && handshakeError == null && lastFailure != null)
                    handshakeError = new IOException("the " + peerName + " client stopped: " + lastFailure);
            }
            handshakeSignal.Set();
        }

        /// <summary>One connection from connect to close; sets welcomedThisConnection at the handshake.</summary>
        void RunOneConnection()
        {
            state = ConnectionState.Connecting;
            TlsOptions tls = Options.Tls;
            if (tls != null && tlsMaterial == null)
                tlsMaterial = TlsMaterial.Load(tls, string.Format("the {0} at {1}:{2}", peerName, Host, Port));
            Socket s = Connect();
            Transport t;
            if (tls == null)
            {
                t = new PlainTransport(s);
            }
            else
            {
                // Its own ConnectTimeoutMs, like the TCP connect before it and the HELLO -> reply after it.
                t = TlsHandshake.Run(s, tls, tlsMaterial, Host, Port, peerName, Options.ConnectTimeoutMs, stopSignal);
                if (t == null) return; // Close() during the handshake
            }
            lock (sendLock) transport = t;
            lastTransport = t;
            if (stopping) return;
            FrameReader reader = new FrameReader();
            byte[] buf = t.Buffer;
            // Plaintext: the first bytes of the reply, to recognise a TLS server's alert.
            byte[] first = tls == null ? new byte[3] : null;
            int firstN = 0;
            if (!SendFrame(Codec.Encode(MakeHello()), true))
                throw new IOException("could not send the hello to the " + peerName + ": " + lastFailure);
            long helloAt = NowMs;
            lastRecvMs = NowMs;
            bool welcomed = false;
            while (!stopping)
            {
                int n = t.Receive(Options.PollIntervalMs);
                if (n >= 0)
                {
                    if (n == 0)
                    {
                        if (ClosedCleanly) return;
                        throw new PeerClosedException(string.Format("the {0} at {1}:{2} closed the connection{3}", peerName, Host, Port,
                            welcomed ? "" : tls == null ? " before answering the hello (if the server runs with --tls-cert, " +
                            "turn TLS on; behind a balancer, no node may be up)" : " before answering the hello"));
                    }
                    lastRecvMs = NowMs;
                    if (first != null && firstN < first.Length)
                    {
                        for (int i = 0; i < n && firstN < first.Length; i++) first[firstN++] = buf[i];
                        if (firstN == first.Length && LooksLikeTlsRecord(first))
                            throw new IartTlsException(TlsFailure.ServerRequiresTls, string.Format(
                                "the {0} at {1}:{2} speaks TLS (it answered the plaintext HELLO with a TLS record, " +
                                "{3:x2} {4:x2} {5:x2}): turn TLS on (ClientOptions.Tls, or useTls on the behaviour)",
                                peerName, Host, Port, first[0], first[1], first[2]), null, null);
                    }
                    reader.Feed(buf, 0, n);
                    Message m;
                    while ((m = reader.Next()) != null)
                    {
                        if (!welcomed)
                        {
                            if (IsWelcome(m))
                            {
                                welcomed = true;
                                welcomedThisConnection = true;
                                connects++;
                                state = ConnectionState.Connected;
                                OnConnected(m);
                                ClientEvent ev = MakeConnectedEvent(m);
                                Enqueue(ev);
                                lock (stateLock)
                                {
                                    if (handshakeReply == null && handshakeError == null) handshakeReply = m;
                                }
                                handshakeSignal.Set();
                                continue;
                            }
                            ErrorMsg em = m as ErrorMsg;
                            if (em != null)
                            {
                                IartServerException ex = new IartServerException(em, peerName);
                                EnqueueError(ex);
                                if (em.Fatal == 0) continue;
                                // A refusal that a retry cannot fix ends StartAndWait; a busy peer is retried.
                                if (!IsRetryable(ex) || !Options.AutoReconnect)
                                {
                                    lock (stateLock)
                                    {
                                        if (handshakeReply == null && handshakeError == null) handshakeError = ex;
                                    }
                                    handshakeSignal.Set();
                                }
                                throw ex;
                            }
                            throw new ProtocolException(DecodeErrorKind.UnknownType, m.Name, null,
                                "expected the handshake reply, got " + m.Name);
                        }
                        ErrorMsg err = m as ErrorMsg;
                        if (err != null)
                        {
                            IartServerException ex = new IartServerException(err, peerName);
                            EnqueueError(ex);
                            if (err.Fatal != 0) throw ex;
                            continue;
                        }
                        OnMessage(m);
                    }
                }
                long now = NowMs;
                if (!welcomed)
                {
                    if (now - helloAt > Options.ConnectTimeoutMs)
                        throw new TimeoutException(string.Format("no handshake reply from the {0} at {1}:{2} within {3} ms",
                            peerName, Host, Port, Options.ConnectTimeoutMs));
                    continue;
                }
                if (now - lastRecvMs > Options.DeadAfterMs)
                    throw new TimeoutException(string.Format("the {0} at {1}:{2} sent nothing for {3} ms: connection dead",
                        peerName, Host, Port, now - lastRecvMs));
                if (now - Interlocked.Read(ref lastSentMs) >= Options.KeepaliveIntervalMs)
                {
                    SendFrame(Codec.Encode(MakeKeepalive()), false);
                }
            }
        }

        /// <summary>A TLS record header (alert 21 or handshake 22, version 3.1-3.4). An iART frame cannot start
        /// so: its third byte is bits 16-23 of a length of at most 65536, so 0 or 1, and a length with a 1 there
        /// and 0x03 in bits 8-15 is over the limit.</summary>
        static bool LooksLikeTlsRecord(byte[] b)
        {
            return (b[0] == 21 || b[0] == 22) && b[1] == 3 && b[2] >= 1 && b[2] <= 4;
        }

        /// <summary>Whether reconnecting can help after this fatal error: not for a bad version, patient,
        /// model or token (codes 2, 3, 4); yes for busy, storage, malformed.</summary>
        public static bool IsRetryable(IartServerException e)
        {
            return !(e.Code == (ushort)ErrorCode.Version || e.Code == (ushort)ErrorCode.BadPatientOrModel ||
                     e.Code == (ushort)ErrorCode.Auth);
        }

        void EnqueueError(IartServerException ex)
        {
            ClientEvent ev = new ClientEvent();
            ev.Kind = ClientEventKind.ServerError;
            ev.Error = ex;
            Enqueue(ev);
        }

        /// <summary>The Connected event for a welcome message.</summary>
        protected virtual ClientEvent MakeConnectedEvent(Message welcome)
        {
            ClientEvent ev = new ClientEvent();
            ev.Kind = ClientEventKind.Connected;
            ev.Welcome = welcome as WelcomeMsg;
            ev.BridgeWelcome = welcome as BridgeWelcomeMsg;
            return ev;
        }

        Socket Connect()
        {
            IPAddress[] addrs;
            IPAddress ip;
            if (IPAddress.TryParse(Host, out ip)) addrs = new IPAddress[] { ip };
            else addrs = Dns.GetHostAddresses(Host);
            if (addrs.Length == 0) throw new IOException("cannot resolve " + Host);
            Exception last = null;
            foreach (IPAddress a in addrs)
            {
                Socket s = new Socket(a.AddressFamily, SocketType.Stream, ProtocolType.Tcp);
                s.NoDelay = true;
                try
                {
                    IAsyncResult ar = s.BeginConnect(new IPEndPoint(a, Port), null, null);
                    if (!ar.AsyncWaitHandle.WaitOne(Options.ConnectTimeoutMs))
                    {
                        s.Close();
                        last = new TimeoutException(string.Format("connect to the {0} at {1}:{2} timed out after {3} ms",
                            peerName, Host, Port, Options.ConnectTimeoutMs));
                        continue;
                    }
                    s.EndConnect(ar);
                    return s;
                }
                catch (SocketException e)
                {
                    s.Close();
                    last = e;
                }
            }
            if (last is SocketException) throw (SocketException)last;
            throw (TimeoutException)last;
        }

        void CloseSocket()
        {
            Transport t;
            lock (sendLock)
            {
                t = transport;
                transport = null;
            }
            if (t == null) return;
            t.Close();
        }

        /// <summary>The peer closed the TCP connection.</summary>
        sealed class PeerClosedException : Exception
        {
            public PeerClosedException(string message) : base(message) { }
        }
    }
}
