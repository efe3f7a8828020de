// Exceptions of the client: a frame that cannot be decoded or encoded, an ERROR sent by the peer, and a TLS
// handshake that failed.
using System;

namespace Iart.Client.Core
{
    /// <summary>Why bytes from the wire could not be decoded. Names match the Rust crate's DecodeError::kind()
    /// and protocol/vectors/invalid.json.</summary>
    public enum DecodeErrorKind
    {
        /// <summary>A body with no type byte (a zero frame length).</summary>
        Empty,
        /// <summary>The type byte names no message of protocol v1.</summary>
        UnknownType,
        /// <summary>The body ends before a field is complete.</summary>
        Truncated,
        /// <summary>The body is longer than its type's layout.</summary>
        TrailingBytes,
        /// <summary>A str declares more than 1024 bytes.</summary>
        StringTooLong,
        /// <summary>A str is not valid UTF-8.</summary>
        InvalidUtf8,
        /// <summary>A TRAJECTORY with fewer than 2 points.</summary>
        TrajectoryTooShort,
        /// <summary>A body larger than 65536 handed straight to <see cref="Codec.DecodeBody(byte[])"/>.</summary>
        BodyTooLong,
        /// <summary>A frame header declaring a body length outside 1..65536 (detected from the header alone).</summary>
        FrameLength,
        /// <summary>The stream ended inside a frame (see <see cref="FrameReader.Finish"/>).</summary>
        IncompleteAtEof,
    }

    /// <summary>A malformed frame (spec error code 1, fatal). Thrown by <see cref="Codec"/> and
    /// <see cref="FrameReader"/>.</summary>
    public class ProtocolException : Exception
    {
        public readonly DecodeErrorKind Kind;
        /// <summary>The message being decoded, e.g. "STATE", or null when unknown.</summary>
        public readonly string MessageName;
        /// <summary>The field being decoded, or null.</summary>
        public readonly string Field;

        public ProtocolException(DecodeErrorKind kind, string messageName, string field, string text)
            : base(text)
        {
            Kind = kind;
            MessageName = messageName;
            Field = field;
        }

        /// <summary>Always <see cref="ErrorCode.Malformed"/>.</summary>
        public ErrorCode Code
        {
            get { return ErrorCode.Malformed; }
        }
    }

    /// <summary>Why a message could not be encoded.</summary>
    public enum EncodeErrorKind
    {
        StringTooLong,
        FrameTooLong,
        TrajectoryTooShort,
        /// <summary>A features array that is not 7 long, or a null field.</summary>
        BadField,
    }

    /// <summary>A message that cannot be put on the wire (a string over 1024 bytes, a body over 65536 bytes,
    /// a TRAJECTORY of fewer than 2 points).</summary>
    public class EncodeException : Exception
    {
        public readonly EncodeErrorKind Kind;

        public EncodeException(EncodeErrorKind kind, string text)
            : base(text)
        {
            Kind = kind;
        }
    }

    /// <summary>An ERROR frame sent by the assist server (or the bridge): the spec's code, whether it is fatal,
    /// the offending STATE's seq (0 when not about a STATE) and the peer's message.</summary>
    public class IartServerException : Exception
    {
        /// <summary>The raw code (see <see cref="ErrorCode"/>; unknown codes are kept).</summary>
        public readonly ushort Code;
        public readonly bool Fatal;
        public readonly uint Seq;
        /// <summary>The peer's text, unchanged.</summary>
        public readonly string ServerMessage;
        /// <summary>"server" or "bridge".</summary>
        public readonly string Peer;

        public IartServerException(ushort code, bool fatal, uint seq, string serverMessage, string peer)
            : base(string.Format("iART {0} error {1} ({2}{3}){4}: {5}", peer, code, CodeName(code),
                fatal ? ", fatal" : "", seq != 0 ? ", seq " + seq : "", serverMessage))
        {
            Code = code;
            Fatal = fatal;
            Seq = seq;
            ServerMessage = serverMessage;
            Peer = peer;
        }

        public IartServerException(ErrorMsg e, string peer)
            : this(e.Code, e.Fatal != 0, e.Seq, e.Text, peer)
        {
        }

        /// <summary>The code as the enum (may be a value outside the enum's names).</summary>
        public ErrorCode ErrorCode
        {
            get { return (ErrorCode)Code; }
        }

        /// <summary>A short name for a spec error code.</summary>
        public static string CodeName(ushort code)
        {
            switch (code)
            {
                case 1: return "malformed frame";
                case 2: return "unsupported version / HELLO missing or repeated";
                case 3: return "bad patient id or unknown model";
                case 4: return "authentication failed";
                case 5: return "invalid state";
                case 6: return "seq not increasing";
                case 7: return "server busy";
                case 8: return "model failure";
                case 9: return "storage failure";
                case 10: return "device fault";
                case 11: return "device force error";
                default: return "unknown code";
            }
        }
    }

    /// <summary>Why a TLS connection could not be set up (<see cref="IartTlsException.Kind"/>).</summary>
    public enum TlsFailure
    {
        /// <summary>The <see cref="TlsOptions"/> cannot be used: a CA or .pfx file that is missing or unreadable,
        /// a wrong .pfx password, a client certificate without its private key. Not retried.</summary>
        Configuration,
        /// <summary>The server's certificate does not chain to the trusted CA (or the platform's store does not
        /// trust it), is expired or not yet valid, has a bad signature, or is not a TLS server certificate. Not
        /// retried: an impostor or a misconfigured server does not fix itself.</summary>
        ServerCertificateUntrusted,
        /// <summary>The server's certificate is trusted but does not carry the server name (DNS name or IP
        /// address in subjectAltName). Not retried.</summary>
        ServerNameMismatch,
        /// <summary>The server asked for a client certificate (mutual TLS, <c>--tls-client-ca</c>) and none is
        /// configured. Not retried.</summary>
        ClientCertificateRequired,
        /// <summary>The server refused the client certificate (not issued by its client CA, expired, not for
        /// client authentication). Not retried.</summary>
        ClientCertificateRejected,
        /// <summary>TLS is on, but the peer answered the TLS hello with something else: a plaintext iART server
        /// (no <c>--tls-cert</c>) or another program. Not retried.</summary>
        NotTlsServer,
        /// <summary>TLS is off, but the server answered the plaintext HELLO with a TLS alert: it runs with
        /// <c>--tls-cert</c>; turn TLS on. Not retried.</summary>
        ServerRequiresTls,
        /// <summary>The server speaks no protocol version (or cipher suite) the client offers, e.g. a server run
        /// with <c>--tls13-only</c> and a Unity/Mono client, which speaks TLS 1.2. Not retried.</summary>
        ProtocolMismatch,
        /// <summary>The handshake did not finish within <see cref="ClientOptions.ConnectTimeoutMs"/> (a hung or
        /// overloaded server). Retried with the reconnect back-off.</summary>
        Timeout,
        /// <summary>Any other handshake failure: the connection was closed or reset during the handshake, an
        /// unexpected alert. Retried with the reconnect back-off.</summary>
        HandshakeFailed,
    }

    /// <summary>A TLS connection that could not be set up: the kind, whether the client retries it, and the
    /// runtime's own error text. Thrown by the blocking <c>Connect(timeoutMs)</c>; the
    /// <see cref="ClientEventKind.Disconnected"/> event carries it in <see cref="ClientEvent.TlsError"/>.</summary>
    public class IartTlsException : Exception
    {
        public readonly TlsFailure Kind;
        /// <summary>The runtime's message (SslStream / its TLS library), or null.</summary>
        public readonly string Detail;

        public IartTlsException(TlsFailure kind, string message, string detail, Exception inner)
            : base(message, inner)
        {
            Kind = kind;
            Detail = detail;
        }

        /// <summary>Whether reconnecting can help: only for <see cref="TlsFailure.Timeout"/> and
        /// <see cref="TlsFailure.HandshakeFailed"/>. A certificate or a configuration that fails now fails the
        /// same way on every attempt, so the client stops (<see cref="ConnectionState.Stopped"/>).</summary>
        public bool Retryable
        {
            get { return Kind == TlsFailure.Timeout || Kind == TlsFailure.HandshakeFailed; }
        }
    }
}
