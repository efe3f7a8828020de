// What the background receive threads hand to the main thread: one ClientEvent per thing that happened,
// through a bounded, thread-safe queue that the main thread drains (TryDequeue / Poll).
using System.Collections.Generic;

namespace Iart.Client.Core
{
    /// <summary>Kinds of <see cref="ClientEvent"/>.</summary>
    public enum ClientEventKind
    {
        /// <summary>Handshake done: <see cref="ClientEvent.Welcome"/> or <see cref="ClientEvent.BridgeWelcome"/>
        /// is set. Fires again after every reconnect.</summary>
        Connected,
        /// <summary>A DECISION (assist server).</summary>
        Decision,
        /// <summary>A BYE_ACK (assist server); the session is over.</summary>
        ByeAck,
        /// <summary>A DEVICE_STATE (bridge).</summary>
        DeviceState,
        /// <summary>An ERROR frame from the peer: <see cref="ClientEvent.Error"/>.</summary>
        ServerError,
        /// <summary>The connection is gone (peer closed, reset, dead for the timeout, protocol error, or a
        /// connect attempt failed, a TLS failure in <see cref="ClientEvent.TlsError"/>): <see cref="ClientEvent.Reason"/>. A reconnect follows unless
        /// <see cref="ClientEvent.WillReconnect"/> is false.</summary>
        Disconnected,
    }

    /// <summary>One event from a client's receive thread. Exactly the fields of its kind are set.</summary>
    public sealed class ClientEvent
    {
        public ClientEventKind Kind;
        public WelcomeMsg Welcome;
        public BridgeWelcomeMsg BridgeWelcome;
        public DecisionMsg Decision;
        public ByeAckMsg ByeAck;
        public DeviceStateMsg DeviceState;
        public IartServerException Error;
        public string Reason;
        public bool WillReconnect;
        /// <summary>Disconnected: the TLS failure that ended the connection attempt, or null.</summary>
        public IartTlsException TlsError;

        public override string ToString()
        {
            switch (Kind)
            {
                case ClientEventKind.Connected: return "Connected " + (Welcome != null ? (object)Welcome : BridgeWelcome);
                case ClientEventKind.Decision: return Decision.ToString();
                case ClientEventKind.ByeAck: return ByeAck.ToString();
                case ClientEventKind.DeviceState: return DeviceState.ToString();
                case ClientEventKind.ServerError: return Error.Message;
                default: return "Disconnected: " + Reason + (WillReconnect ? " (reconnecting)" : "");
            }
        }
    }

    /// <summary>A bounded multi-producer queue. When full, the oldest item is dropped and counted.</summary>
    public sealed class EventQueue<T>
    {
        readonly Queue<T> items = new Queue<T>();
        readonly object gate = new object();
        readonly int capacity;
        long dropped;

        public EventQueue(int capacity)
        {
            this.capacity = capacity < 1 ? 1 : capacity;
        }

        /// <summary>Items dropped because the queue was full.</summary>
        public long Dropped
        {
            get { lock (gate) return dropped; }
        }

        public int Count
        {
            get { lock (gate) return items.Count; }
        }

        public void Enqueue(T item)
        {
            lock (gate)
            {
                if (items.Count >= capacity)
                {
                    items.Dequeue();
                    dropped++;
                }
                items.Enqueue(item);
                System.Threading.Monitor.PulseAll(gate);
            }
        }

        public bool TryDequeue(out T item)
        {
            lock (gate)
            {
                if (items.Count > 0)
                {
                    item = items.Dequeue();
                    return true;
                }
            }
            item = default(T);
            return false;
        }

        /// <summary>Wait up to <paramref name="timeoutMs"/> for an item (for tools and tests, not a Unity
        /// main thread).</summary>
        public bool TryDequeue(out T item, int timeoutMs)
        {
            System.Diagnostics.Stopwatch sw = System.Diagnostics.Stopwatch.StartNew();
            lock (gate)
            {
                while (items.Count == 0)
                {
                    int left = timeoutMs - (int)sw.ElapsedMilliseconds;
                    if (left <= 0)
                    {
                        item = default(T);
                        return false;
                    }
                    System.Threading.Monitor.Wait(gate, left);
                }
                item = items.Dequeue();
                return true;
            }
        }
    }
}
