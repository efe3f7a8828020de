// Knobs of the two clients: connect timeout, keepalive, dead-connection detection, reconnect back-off, TLS.
namespace Iart.Client.Core
{
    /// <summary>Timing of a client connection. The defaults detect a dead peer within 2 s.</summary>
    public sealed class ClientOptions
    {
        /// <summary>Give up a TCP connect, a TLS handshake or a hello (HELLO to WELCOME) after this long (each
        /// step gets the whole time). Keep it under the server's `--hello-timeout` (5 s), which covers the TLS
        /// handshake and the HELLO together.</summary>
        public int ConnectTimeoutMs = 2000;
        /// <summary>Send a keepalive (PING to the server, HEARTBEAT to the bridge) when nothing was sent for
        /// this long. The bridge's watchdog cuts the force after 250 ms of silence, so keep it below that for
        /// the bridge.</summary>
        public int KeepaliveIntervalMs = 100;
        /// <summary>Declare the connection dead when nothing arrived for this long (the server answers every
        /// PING, the bridge streams DEVICE_STATE).</summary>
        public int DeadAfterMs = 1500;
        /// <summary>Reconnect automatically after a connection is lost.</summary>
        public bool AutoReconnect = true;
        /// <summary>First reconnect delay; doubles on every failed attempt up to <see cref="ReconnectMaxMs"/>.</summary>
        public int ReconnectInitialMs = 100;
        public int ReconnectMaxMs = 2000;
        /// <summary>Events held for the main thread before the oldest are dropped.</summary>
        public int QueueCapacity = 4096;
        /// <summary>How often the receive thread wakes to check timers.</summary>
        public int PollIntervalMs = 10;
        /// <summary>TLS for this connection (the assist server's `--tls-cert`), or null for plaintext (the
        /// default). iart-bridge speaks no TLS: leave it null for a <see cref="BridgeClient"/>.</summary>
        public TlsOptions Tls;

        public ClientOptions Clone()
        {
            ClientOptions o = (ClientOptions)MemberwiseClone();
            if (Tls != null) o.Tls = Tls.Clone();
            return o;
        }
    }
}
