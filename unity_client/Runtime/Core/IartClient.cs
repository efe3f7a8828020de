// Client of the iART assist server: HELLO/WELCOME handshake (re-sent on every reconnect), STATE out,
// DECISION / BYE_ACK / ERROR in as events, PING keepalive, BYE at the end of a session.
using System;
using System.Threading;

namespace Iart.Client.Core
{
    /// <summary>What the client says in its HELLO.</summary>
    public sealed class SessionConfig
    {
        /// <summary>Free text naming the client, e.g. "unity-basic-task".</summary>
        public string ClientName = "iart-unity";
        /// <summary>1-64 chars of [A-Za-z0-9_-]; anything else is rejected by the server (code 3).</summary>
        public string Patient = "";
        public Mode Mode = Mode.Demonstrate;
        /// <summary>Empty: the patient's current model (or the shipped default).</summary>
        public string Model = "";
        /// <summary>Empty unless the server is configured with a token.</summary>
        public string Token = "";

        public SessionConfig Clone()
        {
            return (SessionConfig)MemberwiseClone();
        }
    }

    /// <summary>Connection to the assist server (default 127.0.0.1:5555).</summary>
    /// <remarks>
    /// Threading: one background thread receives; <see cref="SendState(double,float[],Vec3,Label)"/> and
    /// <see cref="Bye"/> may be called from any thread (usually Unity's main thread); received messages become
    /// <see cref="ClientEvent"/>s that the main thread drains with <see cref="FramedClient.TryDequeue(out ClientEvent)"/>
    /// or <see cref="Poll"/>, which raises the C# events on the calling thread.
    /// </remarks>
    public sealed class IartClient : FramedClient
    {
        readonly SessionConfig config;
        uint lastSeq;
        uint pingNonce;
        volatile WelcomeMsg welcome;
        volatile bool byeSent;
        volatile bool byeAcked;
        readonly ManualResetEvent byeAckSignal = new ManualResetEvent(false);
        ByeAckMsg byeAck;
        long statesSent;
        long decisionsReceived;

        /// <summary>Raised by <see cref="Poll"/> after each (re)connect.</summary>
        public event Action<WelcomeMsg> Welcomed;
        /// <summary>Raised by <see cref="Poll"/> for each DECISION.</summary>
        public event Action<DecisionMsg> DecisionReceived;
        /// <summary>Raised by <see cref="Poll"/> for each ERROR from the server.</summary>
        public event Action<IartServerException> ServerError;
        /// <summary>Raised by <see cref="Poll"/> for the BYE_ACK.</summary>
        public event Action<ByeAckMsg> ByeAcknowledged;
        /// <summary>Raised by <see cref="Poll"/> when the connection is lost (reason, will reconnect).</summary>
        public event Action<string, bool> Disconnected;

        public IartClient(string host, int port, SessionConfig config, ClientOptions options)
            : base(host, port, options ?? DefaultOptions(), "server")
        {
            if (config == null) throw new ArgumentNullException("config");
            this.config = config.Clone();
        }

        public IartClient(string host, int port, SessionConfig config)
            : this(host, port, config, null)
        {
        }

        /// <summary>Defaults for the server: PING every 500 ms of silence, dead after 1.5 s.</summary>
        public static ClientOptions DefaultOptions()
        {
            ClientOptions o = new ClientOptions();
            o.KeepaliveIntervalMs = 500;
            return o;
        }

        public SessionConfig Config
        {
            get { return config.Clone(); }
        }

        /// <summary>The last WELCOME (session id, model, window, rate, threshold), or null before one.</summary>
        public WelcomeMsg Welcome
        {
            get { return welcome; }
        }

        /// <summary>The last seq sent (seq grows across reconnects; gaps are allowed by the protocol).</summary>
        public uint LastSeq
        {
            get { return lastSeq; }
        }

        /// <summary>STATEs written to the socket.</summary>
        public long StatesSent
        {
            get { return Interlocked.Read(ref statesSent); }
        }

        /// <summary>DECISIONs received.</summary>
        public long DecisionsReceived
        {
            get { return Interlocked.Read(ref decisionsReceived); }
        }

        /// <summary>Start and block until WELCOME (tools and tests).</summary>
        /// <exception cref="IartServerException">the server refused the HELLO (bad patient, version, token, busy).</exception>
        /// <exception cref="IartTlsException">TLS could not be set up (untrusted certificate, name mismatch, client
        /// certificate required or refused, not a TLS server, ...; see <see cref="TlsFailure"/>).</exception>
        /// <exception cref="TimeoutException">no WELCOME in time.</exception>
        public WelcomeMsg Connect(int timeoutMs)
        {
            return (WelcomeMsg)StartAndWait(timeoutMs);
        }

        /// <summary>Send one STATE with the next seq. Returns the seq, or 0 when not connected (the sample is
        /// dropped: a recording cannot hold what the server never saw).</summary>
        public uint SendState(double t, float[] features, Vec3 pos, Label label)
        {
            StateMsg s = new StateMsg();
            s.T = t;
            if (features == null || features.Length != Protocol.FeatureCount)
                throw new ArgumentException("features must hold 7 values: ex, ey, ez, e, rc, v, is_track", "features");
            Array.Copy(features, s.Features, Protocol.FeatureCount);
            s.Pos = pos;
            s.Label = (byte)label;
            return SendState(s);
        }

        /// <summary>Send a prepared STATE; its seq is replaced by the next seq. Returns it, or 0 when not sent.</summary>
        public uint SendState(StateMsg s)
        {
            if (byeSent) return 0;
            lock (this)
            {
                uint seq = lastSeq + 1;
                s.Seq = seq;
                if (!Send(s)) return 0;
                lastSeq = seq;
                Interlocked.Increment(ref statesSent);
                return seq;
            }
        }

        /// <summary>Send BYE (the server answers BYE_ACK and closes); no reconnect follows.</summary>
        public bool SendBye()
        {
            byeSent = true;
            StopAfterThisConnection();
            return Send(new ByeMsg());
        }

        /// <summary>Send BYE and wait for BYE_ACK (samples recorded, recording path). Returns null on timeout
        /// or when not connected.</summary>
        public ByeAckMsg Bye(int timeoutMs)
        {
            if (!SendBye()) return null;
            if (!byeAckSignal.WaitOne(timeoutMs)) return null;
            return byeAck;
        }

        /// <summary>Drain the event queue on the calling thread, raising the C# events. Returns the number of
        /// events handled.</summary>
        public int Poll()
        {
            int n = 0;
            ClientEvent ev;
            while (TryDequeue(out ev))
            {
                n++;
                Dispatch(ev);
            }
            return n;
        }

        void Dispatch(ClientEvent ev)
        {
            switch (ev.Kind)
            {
                case ClientEventKind.Connected:
                    if (Welcomed != null) Welcomed(ev.Welcome);
                    break;
                case ClientEventKind.Decision:
                    if (DecisionReceived != null) DecisionReceived(ev.Decision);
                    break;
                case ClientEventKind.ServerError:
                    if (ServerError != null) ServerError(ev.Error);
                    break;
                case ClientEventKind.ByeAck:
                    if (ByeAcknowledged != null) ByeAcknowledged(ev.ByeAck);
                    break;
                case ClientEventKind.Disconnected:
                    if (Disconnected != null) Disconnected(ev.Reason, ev.WillReconnect);
                    break;
            }
        }

        protected override Message MakeHello()
        {
            HelloMsg h = new HelloMsg();
            h.Version = Protocol.Version;
            h.Client = config.ClientName;
            h.Patient = config.Patient;
            h.Mode = (byte)config.Mode;
            h.Model = config.Model;
            h.Token = config.Token;
            return h;
        }

        protected override bool IsWelcome(Message m)
        {
            return m is WelcomeMsg;
        }

        protected override void OnConnected(Message w)
        {
            welcome = (WelcomeMsg)w;
        }

        protected override Message MakeKeepalive()
        {
            PingMsg p = new PingMsg();
            p.Nonce = unchecked(++pingNonce);
            return p;
        }

        protected override bool ClosedCleanly
        {
            get { return byeAcked; }
        }

        protected override void OnMessage(Message m)
        {
            ClientEvent ev = new ClientEvent();
            switch (m.Type)
            {
                case MsgType.Decision:
                    Interlocked.Increment(ref decisionsReceived);
                    ev.Kind = ClientEventKind.Decision;
                    ev.Decision = (DecisionMsg)m;
                    Enqueue(ev);
                    break;
                case MsgType.ByeAck:
                    byeAck = (ByeAckMsg)m;
                    byeAcked = true;
                    ev.Kind = ClientEventKind.ByeAck;
                    ev.ByeAck = byeAck;
                    Enqueue(ev);
                    byeAckSignal.Set();
                    break;
                case MsgType.Pong:
                    break; // liveness only: any frame resets the dead-connection timer
                default:
                    throw new ProtocolException(DecodeErrorKind.UnknownType, m.Name, null,
                        "the server sent " + m.Name + ", which is not a server-to-client message");
            }
        }
    }
}
