//! A minimal protocol-v1 client over a real TCP socket (plain, or TLS through the server crate's
//! [`ClientTls`]), framed with the protocol crate's [`IartCodec`]: connect, HELLO → WELCOME, send and receive
//! messages. The replay and load harnesses (and the tests) are
//! built on it; it hides nothing of the protocol, so a test can still send any frame it likes.

use futures::stream::{SplitSink, SplitStream};
use futures::{SinkExt, StreamExt};
use iart_protocol::{ErrorMsg, Hello, IartCodec, Message, Mode, ProtocolError, Welcome, VERSION};
use iart_server::tls::ClientTls;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::net::TcpStream;
use tokio_util::codec::Framed;

/// A connection's byte stream: plain TCP or TLS over it.
pub trait Io: AsyncRead + AsyncWrite + Send + Unpin {}
impl<T: AsyncRead + AsyncWrite + Send + Unpin> Io for T {}

/// The framed connection type.
pub type Conn = Framed<Box<dyn Io>, IartCodec>;

/// What can go wrong talking to a server.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// TCP connect failed.
    #[error("cannot connect to {addr}: {source}")]
    Connect {
        /// The address dialled.
        addr: String,
        /// The socket error.
        source: std::io::Error,
    },
    /// The TLS handshake failed (an untrusted or misnamed certificate, a refused client certificate, a
    /// server that does not speak TLS).
    #[error("TLS handshake with {addr} failed: {source}")]
    Tls {
        /// The address dialled.
        addr: String,
        /// The handshake's error.
        source: std::io::Error,
    },
    /// Reading or writing frames failed.
    #[error("{addr}: {source}")]
    Protocol {
        /// The server's address.
        addr: String,
        /// The framing or I/O error.
        source: ProtocolError,
    },
    /// The server answered with an ERROR.
    #[error("{addr}: server refused with ERROR {} (fatal {}): {}", .error.code, .error.fatal, .error.message)]
    Refused {
        /// The server's address.
        addr: String,
        /// The ERROR frame.
        error: ErrorMsg,
    },
    /// The server sent something the protocol does not allow here.
    #[error("{addr}: unexpected {got} while waiting for {want}")]
    Unexpected {
        /// The server's address.
        addr: String,
        /// What was expected.
        want: &'static str,
        /// A summary of what came instead.
        got: String,
    },
    /// The server closed the connection.
    #[error("{addr}: connection closed while waiting for {want}")]
    Closed {
        /// The server's address.
        addr: String,
        /// What was expected.
        want: &'static str,
    },
}

/// A HELLO for protocol v1.
pub fn hello(client: &str, patient: &str, mode: Mode, model: &str, token: &str) -> Hello {
    Hello {
        version: VERSION,
        client: client.into(),
        patient: patient.into(),
        mode: mode as u8,
        model: model.into(),
        token: token.into(),
    }
}

/// One connection to an assist server.
pub struct Client {
    /// The framed socket.
    conn: Conn,
    /// The server's address, for error messages.
    addr: String,
}

impl Client {
    /// Connects over plain TCP (with TCP_NODELAY, as a 30 Hz client must).
    pub async fn connect(addr: &str) -> Result<Client, ClientError> {
        Self::connect_with(addr, None).await
    }

    /// Connects, over TLS when `tls` is given (the handshake runs before this returns).
    pub async fn connect_with(addr: &str, tls: Option<&ClientTls>) -> Result<Client, ClientError> {
        let stream = TcpStream::connect(addr)
            .await
            .map_err(|source| ClientError::Connect {
                addr: addr.into(),
                source,
            })?;
        let _ = stream.set_nodelay(true);
        let io: Box<dyn Io> = match tls {
            None => Box::new(stream),
            Some(t) => Box::new(
                t.connector
                    .connect(t.server_name.clone(), stream)
                    .await
                    .map_err(|source| ClientError::Tls {
                        addr: addr.into(),
                        source,
                    })?,
            ),
        };
        Ok(Client {
            conn: Framed::new(io, IartCodec::new()),
            addr: addr.into(),
        })
    }

    /// The server's address.
    pub fn addr(&self) -> &str {
        &self.addr
    }

    /// Sends one message (flushed).
    pub async fn send(&mut self, m: Message) -> Result<(), ClientError> {
        let addr = &self.addr;
        self.conn
            .send(m)
            .await
            .map_err(|source| ClientError::Protocol {
                addr: addr.clone(),
                source,
            })
    }

    /// The next message, or `None` when the server closed.
    pub async fn recv(&mut self) -> Result<Option<Message>, ClientError> {
        match self.conn.next().await {
            Some(Ok(m)) => Ok(Some(m)),
            Some(Err(source)) => Err(ClientError::Protocol {
                addr: self.addr.clone(),
                source,
            }),
            None => Ok(None),
        }
    }

    /// Sends HELLO and waits for WELCOME (an ERROR becomes [`ClientError::Refused`]).
    pub async fn hello(&mut self, h: Hello) -> Result<Welcome, ClientError> {
        self.send(Message::Hello(h)).await?;
        match self.recv().await? {
            Some(Message::Welcome(w)) => Ok(w),
            Some(Message::Error(error)) => Err(ClientError::Refused {
                addr: self.addr.clone(),
                error,
            }),
            Some(other) => Err(ClientError::Unexpected {
                addr: self.addr.clone(),
                want: "WELCOME",
                got: other.to_string(),
            }),
            None => Err(ClientError::Closed {
                addr: self.addr.clone(),
                want: "WELCOME",
            }),
        }
    }

    /// The framed socket, for tests that need raw access.
    pub fn conn_mut(&mut self) -> &mut Conn {
        &mut self.conn
    }

    /// The framed socket itself (for tests that speak the protocol frame by frame).
    pub fn into_conn(self) -> Conn {
        self.conn
    }

    /// Splits into a sink and a stream so one task can send while another receives.
    pub fn split(self) -> (SplitSink<Conn, Message>, SplitStream<Conn>) {
        self.conn.split()
    }
}
