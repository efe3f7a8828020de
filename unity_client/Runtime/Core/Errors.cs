// Exceptions of the client: a frame that cannot be decoded or encoded, and an ERROR sent by the peer.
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
}
