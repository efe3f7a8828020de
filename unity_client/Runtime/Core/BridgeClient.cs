// Client of the haptic bridge: BRIDGE_HELLO/BRIDGE_WELCOME handshake (re-sent on every reconnect, followed by
// the last TRAJECTORY), TRAJECTORY and ASSIST out, DEVICE_STATE in, HEARTBEAT keepalive so that the bridge's
// 250 ms watchdog keeps the force on while the client is alive.
using System;

namespace Iart.Client.Core
{
    /// <summary>Connection to the haptic bridge (default 127.0.0.1:5556).</summary>
    /// <remarks>Same threading model as <see cref="IartClient"/>. <see cref="LatestDeviceState"/> always
    /// holds the newest DEVICE_STATE, so a 30 Hz sampler need not drain every one.</remarks>
    public sealed class BridgeClient : FramedClient
    {
        readonly string clientName;
        readonly ushort streamHz;
        readonly object trajLock = new object();
        TrajectoryMsg trajectory;
        volatile BridgeWelcomeMsg welcome;
        volatile DeviceStateMsg latest;
        bool queueDeviceStates = true;

        /// <summary>Raised by <see cref="Poll"/> after each (re)connect.</summary>
        public event Action<BridgeWelcomeMsg> Welcomed;
        /// <summary>Raised by <see cref="Poll"/> for each queued DEVICE_STATE.</summary>
        public event Action<DeviceStateMsg> DeviceStateReceived;
        /// <summary>Raised by <see cref="Poll"/> for each ERROR from the bridge.</summary>
        public event Action<IartServerException> BridgeError;
        /// <summary>Raised by <see cref="Poll"/> when the connection is lost (reason, will reconnect).</summary>
        public event Action<string, bool> Disconnected;

        /// <param name="streamHz">DEVICE_STATE rate asked for; 0 means 30.</param>
        public BridgeClient(string host, int port, string clientName, ushort streamHz, ClientOptions options)
            : base(host, port, options ?? DefaultOptions(), "bridge")
        {
            this.clientName = clientName ?? "iart-unity";
            this.streamHz = streamHz;
        }

        /// <summary>The secret the bridge asks for (`iart-bridge --token-file` or IART_BRIDGE_TOKEN; needed when
        /// it listens beyond the loopback); null or empty sends none. Set before Start/Connect.</summary>
        public string Token { get; set; }

        public BridgeClient(string host, int port)
            : this(host, port, "iart-unity", 0, null)
        {
        }

        /// <summary>Defaults for the bridge: HEARTBEAT after 100 ms of silence (its watchdog is 250 ms), dead
        /// after 1.5 s without a DEVICE_STATE.</summary>
        public static ClientOptions DefaultOptions()
        {
            ClientOptions o = new ClientOptions();
            o.KeepaliveIntervalMs = 100;
            return o;
        }

        /// <summary>False: only <see cref="LatestDeviceState"/> is updated, no DeviceState events are queued.</summary>
        public bool QueueDeviceStates
        {
            get { return queueDeviceStates; }
            set { queueDeviceStates = value; }
        }

        /// <summary>The last BRIDGE_WELCOME (device name, force limit, servo rate), or null.</summary>
        public BridgeWelcomeMsg Welcome
        {
            get { return welcome; }
        }

        /// <summary>The newest DEVICE_STATE, or null before one.</summary>
        public DeviceStateMsg LatestDeviceState
        {
            get { return latest; }
        }

        /// <summary>Start and block until BRIDGE_WELCOME (tools and tests).</summary>
        public BridgeWelcomeMsg Connect(int timeoutMs)
        {
            return (BridgeWelcomeMsg)StartAndWait(timeoutMs);
        }

        /// <summary>Set the reference curve (device frame, mm) and send it now if connected; it is re-sent after
        /// every reconnect. Throws <see cref="EncodeException"/> for fewer than 2 or too many points.</summary>
        public bool SendTrajectory(Vec3[] points, float radius)
        {
            TrajectoryMsg t = new TrajectoryMsg();
            t.Points = (Vec3[])points.Clone();
            t.Radius = radius;
            Codec.Encode(t); // validate before storing
            lock (trajLock) trajectory = t;
            return Send(t);
        }

        /// <summary>Switch the assistance. <paramref name="tracking"/>: pull to the closest point (phase 1),
        /// else to the start point (phase 0).</summary>
        public bool SendAssist(bool on, bool tracking)
        {
            AssistMsg a = new AssistMsg();
            a.On = (byte)(on ? 1 : 0);
            a.Phase = (byte)(tracking ? 1 : 0);
            return Send(a);
        }

        /// <summary>Drain the event queue on the calling thread, raising the C# events.</summary>
        public int Poll()
        {
            int n = 0;
            ClientEvent ev;
            while (TryDequeue(out ev))
            {
                n++;
                switch (ev.Kind)
                {
                    case ClientEventKind.Connected:
                        if (Welcomed != null) Welcomed(ev.BridgeWelcome);
                        break;
                    case ClientEventKind.DeviceState:
                        if (DeviceStateReceived != null) DeviceStateReceived(ev.DeviceState);
                        break;
                    case ClientEventKind.ServerError:
                        if (BridgeError != null) BridgeError(ev.Error);
                        break;
                    case ClientEventKind.Disconnected:
                        if (Disconnected != null) Disconnected(ev.Reason, ev.WillReconnect);
                        break;
                }
            }
            return n;
        }

        protected override Message MakeHello()
        {
            BridgeHelloMsg h = new BridgeHelloMsg();
            h.Version = Protocol.Version;
            h.Client = clientName;
            h.StreamHz = streamHz;
            h.Token = string.IsNullOrEmpty(Token) ? null : Token;
            return h;
        }

        protected override bool IsWelcome(Message m)
        {
            return m is BridgeWelcomeMsg;
        }

        protected override void OnConnected(Message w)
        {
            welcome = (BridgeWelcomeMsg)w;
            TrajectoryMsg t;
            lock (trajLock) t = trajectory;
            // The state is Connected by now, so Send works; a new bridge connection has no trajectory.
            if (t != null) Send(t);
        }

        protected override Message MakeKeepalive()
        {
            return new HeartbeatMsg();
        }

        protected override void OnMessage(Message m)
        {
            DeviceStateMsg d = m as DeviceStateMsg;
            if (d == null)
                throw new ProtocolException(DecodeErrorKind.UnknownType, m.Name, null,
                    "the bridge sent " + m.Name + ", which is not a bridge-to-client message");
            latest = d;
            if (!queueDeviceStates) return;
            ClientEvent ev = new ClientEvent();
            ev.Kind = ClientEventKind.DeviceState;
            ev.DeviceState = d;
            Enqueue(ev);
        }
    }
}
