//! TLS for the assist server and for the Rust peers that talk to it (the harness, the tests): PEM files in,
//! a rustls acceptor or connector out. The server offers TLS 1.3 and, unless told `tls13_only`, TLS 1.2
//! (rustls's 1.2 suites are all ECDHE with an AEAD, so forward-secret): Unity's and Mono's `SslStream` speak
//! 1.2 at most. With a client CA the server requires a client certificate signed by it (mutual TLS). Every
//! error names the file it came from; nothing here touches a socket.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use tokio_rustls::rustls::{
    self,
    crypto::CryptoProvider,
    pki_types::{pem::PemObject, CertificateDer, PrivateKeyDer, ServerName},
    server::WebPkiClientVerifier,
    RootCertStore, SupportedProtocolVersion,
};
pub use tokio_rustls::{TlsAcceptor, TlsConnector};

/// Why a TLS configuration could not be built.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    /// A file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A PEM file holds no item of the kind asked for, or a malformed one.
    #[error("{}: {what}", path.display())]
    Pem {
        /// The file.
        path: PathBuf,
        /// What is wrong, in words.
        what: String,
    },
    /// rustls refused the combination (a key that does not match the certificate, a bad CA, ...).
    #[error("{context}: {source}")]
    Rustls {
        /// Which files were being combined.
        context: String,
        /// rustls's reason.
        source: rustls::Error,
    },
    /// The client-certificate verifier could not be built from the client CA.
    #[error("{}: {source}", path.display())]
    ClientCa {
        /// The client-CA file.
        path: PathBuf,
        /// The verifier's reason.
        source: rustls::server::VerifierBuilderError,
    },
    /// The server name a client is to check is not a DNS name or an IP address.
    #[error("{name:?} is not a server name a certificate can be checked against")]
    ServerName {
        /// The name given.
        name: String,
    },
}

/// The server's TLS settings: where the PEM files are.
#[derive(Debug, Clone)]
pub struct TlsFiles {
    /// Certificate chain, leaf first.
    pub cert: PathBuf,
    /// The leaf's private key (PKCS#8, PKCS#1 or SEC1).
    pub key: PathBuf,
    /// CA certificates a client must present a certificate from (mutual TLS); `None` = no client
    /// certificates.
    pub client_ca: Option<PathBuf>,
    /// Refuse TLS 1.2 (only clients that speak 1.3 get in).
    pub tls13_only: bool,
}

/// A server's TLS acceptor with what it was built from, for the start-up log.
#[derive(Clone)]
pub struct ServerTls {
    /// The acceptor every connection's handshake runs through.
    pub acceptor: TlsAcceptor,
    /// Whether clients must present a certificate.
    pub mutual: bool,
    /// Whether TLS 1.2 is refused.
    pub tls13_only: bool,
}

impl fmt::Debug for ServerTls {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ServerTls")
            .field("mutual", &self.mutual)
            .field("tls13_only", &self.tls13_only)
            .finish_non_exhaustive()
    }
}

/// The crypto provider every configuration here uses: ring. rustls 0.23.48 deprecated ring's provider for
/// lacking post-quantum key exchange (X25519MLKEM768), which only its aws-lc-rs provider has; that one
/// builds the aws-lc C library, and none of iART's clients (Unity's and Mono's `SslStream`) offer the
/// hybrid group anyway. Both providers negotiate X25519 with them.
#[allow(deprecated)]
fn provider() -> Arc<CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

/// TLS 1.3 alone.
static TLS13_ONLY: &[&SupportedProtocolVersion] = &[&rustls::version::TLS13];
/// TLS 1.2 alone (a client that cannot speak 1.3, in tests).
static TLS12_ONLY: &[&SupportedProtocolVersion] = &[&rustls::version::TLS12];

/// The protocol versions offered.
fn versions(tls13_only: bool) -> &'static [&'static SupportedProtocolVersion] {
    if tls13_only {
        TLS13_ONLY
    } else {
        rustls::ALL_VERSIONS
    }
}

fn read(path: &Path) -> Result<Vec<u8>, TlsError> {
    std::fs::read(path).map_err(|source| TlsError::Read {
        path: path.to_owned(),
        source,
    })
}

/// Every certificate in a PEM file (at least one).
pub fn load_certs(path: &Path) -> Result<Vec<CertificateDer<'static>>, TlsError> {
    let pem = read(path)?;
    let certs = CertificateDer::pem_slice_iter(&pem)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| TlsError::Pem {
            path: path.to_owned(),
            what: format!("not a PEM certificate file: {e}"),
        })?;
    if certs.is_empty() {
        return Err(TlsError::Pem {
            path: path.to_owned(),
            what: "holds no certificate (no `BEGIN CERTIFICATE` block)".into(),
        });
    }
    Ok(certs)
}

/// The first private key in a PEM file.
pub fn load_key(path: &Path) -> Result<PrivateKeyDer<'static>, TlsError> {
    let pem = read(path)?;
    PrivateKeyDer::from_pem_slice(&pem).map_err(|e| TlsError::Pem {
        path: path.to_owned(),
        what: format!("holds no usable private key (PKCS#8, PKCS#1 or SEC1 PEM): {e}"),
    })
}

/// A root store of every certificate in a PEM file.
fn load_roots(path: &Path) -> Result<RootCertStore, TlsError> {
    let mut roots = RootCertStore::empty();
    for c in load_certs(path)? {
        roots.add(c).map_err(|source| TlsError::Rustls {
            context: format!("CA certificate in {}", path.display()),
            source,
        })?;
    }
    Ok(roots)
}

impl ServerTls {
    /// Reads the files and builds the acceptor.
    pub fn from_files(files: &TlsFiles) -> Result<ServerTls, TlsError> {
        let certs = load_certs(&files.cert)?;
        let key = load_key(&files.key)?;
        let builder = rustls::ServerConfig::builder_with_provider(provider())
            .with_protocol_versions(versions(files.tls13_only))
            .map_err(|source| TlsError::Rustls {
                context: "protocol versions".into(),
                source,
            })?;
        let builder = match &files.client_ca {
            Some(ca) => {
                let verifier = WebPkiClientVerifier::builder_with_provider(
                    Arc::new(load_roots(ca)?),
                    provider(),
                )
                .build()
                .map_err(|source| TlsError::ClientCa {
                    path: ca.clone(),
                    source,
                })?;
                builder.with_client_cert_verifier(verifier)
            }
            None => builder.with_no_client_auth(),
        };
        let config = builder
            .with_single_cert(certs, key)
            .map_err(|source| TlsError::Rustls {
                context: format!(
                    "certificate {} with key {}",
                    files.cert.display(),
                    files.key.display()
                ),
                source,
            })?;
        Ok(ServerTls {
            acceptor: TlsAcceptor::from(Arc::new(config)),
            mutual: files.client_ca.is_some(),
            tls13_only: files.tls13_only,
        })
    }
}

/// What a Rust client needs to reach a TLS server: the CA to trust, the name to check, and optionally
/// its own certificate (mutual TLS).
#[derive(Debug, Clone)]
pub struct ClientTlsFiles {
    /// CA certificates the server's certificate must chain to.
    pub ca: PathBuf,
    /// The name the server's certificate must carry (DNS name or IP address).
    pub server_name: String,
    /// The client's certificate chain and key, for a server that asks for one.
    pub identity: Option<(PathBuf, PathBuf)>,
    /// Offer TLS 1.2 only (to test a server that refuses it); `false` offers 1.3 and 1.2.
    pub tls12_only: bool,
}

/// A connector plus the server name it checks.
#[derive(Clone)]
pub struct ClientTls {
    /// The connector.
    pub connector: TlsConnector,
    /// The name checked against the server's certificate.
    pub server_name: ServerName<'static>,
}

impl fmt::Debug for ClientTls {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ClientTls")
            .field("server_name", &self.server_name)
            .finish_non_exhaustive()
    }
}

impl ClientTls {
    /// Reads the files and builds the connector.
    pub fn from_files(files: &ClientTlsFiles) -> Result<ClientTls, TlsError> {
        let server_name =
            ServerName::try_from(files.server_name.clone()).map_err(|_| TlsError::ServerName {
                name: files.server_name.clone(),
            })?;
        let offered = if files.tls12_only {
            TLS12_ONLY
        } else {
            versions(false)
        };
        let builder = rustls::ClientConfig::builder_with_provider(provider())
            .with_protocol_versions(offered)
            .map_err(|source| TlsError::Rustls {
                context: "protocol versions".into(),
                source,
            })?
            .with_root_certificates(load_roots(&files.ca)?);
        let config = match &files.identity {
            Some((cert, key)) => builder
                .with_client_auth_cert(load_certs(cert)?, load_key(key)?)
                .map_err(|source| TlsError::Rustls {
                    context: format!(
                        "client certificate {} with key {}",
                        cert.display(),
                        key.display()
                    ),
                    source,
                })?,
            None => builder.with_no_client_auth(),
        };
        Ok(ClientTls {
            connector: TlsConnector::from(Arc::new(config)),
            server_name,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A self-signed certificate for `localhost` and its key, as PEM files in `dir`.
    fn self_signed(dir: &Path) -> (PathBuf, PathBuf) {
        let ck = rcgen::generate_simple_self_signed(vec!["localhost".to_string()]).unwrap();
        let (cert, key) = (dir.join("cert.pem"), dir.join("key.pem"));
        std::fs::write(&cert, ck.cert.pem()).unwrap();
        std::fs::write(&key, ck.signing_key.serialize_pem()).unwrap();
        (cert, key)
    }

    fn files(cert: &Path, key: &Path) -> TlsFiles {
        TlsFiles {
            cert: cert.to_owned(),
            key: key.to_owned(),
            client_ca: None,
            tls13_only: false,
        }
    }

    #[test]
    fn a_certificate_and_its_key_make_an_acceptor() {
        let dir = tempfile::tempdir().unwrap();
        let (cert, key) = self_signed(dir.path());
        let tls = ServerTls::from_files(&files(&cert, &key)).unwrap();
        assert!(!tls.mutual && !tls.tls13_only);
        let with_ca = ServerTls::from_files(&TlsFiles {
            client_ca: Some(cert.clone()),
            ..files(&cert, &key)
        })
        .unwrap();
        assert!(with_ca.mutual);
    }

    #[test]
    fn a_missing_file_a_key_without_a_key_and_a_certificate_without_a_certificate_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let (cert, key) = self_signed(dir.path());
        let missing = dir.path().join("nope.pem");
        let e = ServerTls::from_files(&files(&missing, &key)).unwrap_err();
        assert!(matches!(e, TlsError::Read { .. }), "{e}");
        assert!(e.to_string().contains("nope.pem"), "{e}");

        // The certificate given as key, and the key given as certificate.
        let e = ServerTls::from_files(&files(&cert, &cert)).unwrap_err();
        assert!(
            e.to_string().contains("cert.pem") && e.to_string().contains("private key"),
            "{e}"
        );
        let e = ServerTls::from_files(&files(&key, &key)).unwrap_err();
        assert!(
            e.to_string().contains("key.pem") && e.to_string().contains("no certificate"),
            "{e}"
        );
    }

    #[test]
    fn a_key_that_does_not_match_the_certificate_is_refused() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let (cert, _) = self_signed(a.path());
        let (_, other_key) = self_signed(b.path());
        let e = ServerTls::from_files(&files(&cert, &other_key)).unwrap_err();
        assert!(matches!(e, TlsError::Rustls { .. }), "{e}");
        assert!(e.to_string().contains("cert.pem"), "{e}");
    }

    #[test]
    fn a_client_needs_a_checkable_server_name() {
        let dir = tempfile::tempdir().unwrap();
        let (cert, _) = self_signed(dir.path());
        let mk = |name: &str| {
            ClientTls::from_files(&ClientTlsFiles {
                ca: cert.clone(),
                server_name: name.into(),
                identity: None,
                tls12_only: false,
            })
        };
        assert!(mk("localhost").is_ok() && mk("127.0.0.1").is_ok());
        assert!(matches!(
            mk("not a name!"),
            Err(TlsError::ServerName { .. })
        ));
    }
}
