//! The assist server over TLS: a whole session on TLS 1.3, TLS 1.2 for clients that cannot do better
//! (refused with `tls13_only`), mutual TLS, and the handshake's faults — a plaintext client, an untrusted
//! or misnamed certificate, a peer that stalls in the handshake, a full server — none of which disturbs
//! another session.

use crate::server_util;

use std::time::{Duration, Instant};

use iart_data::recording::read_file;
use iart_protocol::{IartCodec, Message, Mode, State};
use iart_server::tls::{ClientTls, ClientTlsFiles};
use iart_server::ServerConfig;
use server_util::*;
use tokio::io::AsyncReadExt;
use tokio::net::TcpStream;
use tokio_rustls::rustls::ProtocolVersion;
use tokio_util::codec::Framed;

/// The fixture's server configuration, speaking TLS with the fixture's server certificate.
fn with_tls(fx: &Fixture, tls: &TlsFixture, mutual: bool, tls13_only: bool) -> ServerConfig {
    ServerConfig {
        tls: Some(tls.server(mutual, tls13_only)),
        ..fx.config()
    }
}

fn states(n: u32) -> Vec<State> {
    (0..n).map(|k| st(k, 0)).collect()
}

/// A TLS connection through `tls`, with the protocol version it negotiated.
async fn connect_raw(
    addr: std::net::SocketAddr,
    tls: &ClientTls,
) -> std::io::Result<(Conn, Option<ProtocolVersion>)> {
    let tcp = TcpStream::connect(addr).await?;
    let s = tls.connector.connect(tls.server_name.clone(), tcp).await?;
    let version = s.get_ref().1.protocol_version();
    Ok((Framed::new(Box::new(s), IartCodec::new()), version))
}

/// HELLO over `c`; the WELCOME's session id, or `None` if the server closed or refused.
async fn hello_over(c: &mut Conn, patient: &str) -> Option<String> {
    if futures::SinkExt::send(c, Message::Hello(hello(patient, Mode::Assist)))
        .await
        .is_err()
    {
        return None;
    }
    match recv_opt(c).await {
        Some(Message::Welcome(w)) => Some(w.session),
        _ => None,
    }
}

/// Whether a connection through `tls` gets as far as WELCOME.
async fn admitted(addr: std::net::SocketAddr, tls: &ClientTls, patient: &str) -> bool {
    match connect_raw(addr, tls).await {
        Ok((mut c, _)) => hello_over(&mut c, patient).await.is_some(),
        Err(_) => false,
    }
}

#[tokio::test]
async fn a_tls_session_runs_from_hello_to_bye_on_tls13_and_is_recorded() {
    let fx = fixture();
    let tls = tls_fixture();
    let srv = start(with_tls(&fx, &tls, false, false)).await;
    let client = tls.client(&tls.ca, "localhost", false);
    let (mut c, version) = connect_raw(srv.addr, &client).await.unwrap();
    assert_eq!(version, Some(ProtocolVersion::TLSv1_3));
    let session = hello_over(&mut c, "tls-1").await.expect("WELCOME over TLS");
    let sts = states(12);
    let replies = exchange(&mut c, &sts).await;
    for (s, m) in sts.iter().zip(&replies) {
        assert_eq!(decision(m).seq, s.seq);
    }
    send(&mut c, Message::Bye).await;
    let ack = match recv(&mut c).await {
        Message::ByeAck(a) => a,
        other => panic!("expected BYE_ACK, got {other}"),
    };
    assert_eq!(ack.recording, format!("tls-1/{session}.csv"));
    expect_closed(&mut c).await;
    let rec = read_file(&fx.data.join(&ack.recording)).unwrap();
    assert_eq!(rec.rows.len(), 12);

    // The same through the harness's client, by IP address (the certificate names 127.0.0.1 too).
    let by_ip = tls.client(&tls.ca, "127.0.0.1", false);
    let mut c = connect_tls(srv.addr, &by_ip).await.unwrap();
    assert!(hello_over(&mut c, "tls-2").await.is_some());
    srv.shutdown().await;
}

#[tokio::test]
async fn a_tls12_client_is_served_unless_the_server_is_tls13_only() {
    let fx = fixture();
    let tls = tls_fixture();
    let tls12 = ClientTls::from_files(&ClientTlsFiles {
        ca: tls.ca.clone(),
        server_name: "localhost".into(),
        identity: None,
        tls12_only: true,
    })
    .unwrap();
    let lenient = start(with_tls(&fx, &tls, false, false)).await;
    let (mut c, version) = connect_raw(lenient.addr, &tls12).await.unwrap();
    assert_eq!(version, Some(ProtocolVersion::TLSv1_2));
    assert!(hello_over(&mut c, "old-tablet").await.is_some());

    let strict = start(with_tls(&fx, &tls, false, true)).await;
    assert!(
        connect_raw(strict.addr, &tls12).await.is_err(),
        "a TLS 1.2 handshake must fail on a tls13_only server"
    );
    let modern = tls.client(&tls.ca, "localhost", false);
    assert!(admitted(strict.addr, &modern, "new-tablet").await);
    lenient.shutdown().await;
    strict.shutdown().await;
}

#[tokio::test]
async fn a_plaintext_client_on_a_tls_port_is_closed_without_a_session_and_others_carry_on() {
    let fx = fixture();
    let tls = tls_fixture();
    let srv = start(with_tls(&fx, &tls, false, false)).await;
    let client = tls.client(&tls.ca, "localhost", false);
    let (mut good, _) = connect_raw(srv.addr, &client).await.unwrap();
    assert!(hello_over(&mut good, "good").await.is_some());

    let mut plain = connect(srv.addr).await;
    let started = Instant::now();
    assert_eq!(
        hello_over(&mut plain, "plain").await,
        None,
        "a plaintext HELLO must not open a session"
    );
    assert!(started.elapsed() < Duration::from_secs(5));

    let replies = exchange(&mut good, &states(8)).await;
    assert!(replies.iter().all(|m| matches!(m, Message::Decision(_))));
    assert!(
        !fx.data.join("plain").exists(),
        "nothing is recorded for the plaintext client"
    );
    srv.shutdown().await;
}

#[tokio::test]
async fn a_client_refuses_a_server_certificate_from_another_ca_or_for_another_name() {
    let fx = fixture();
    let tls = tls_fixture();
    let srv = start(with_tls(&fx, &tls, false, false)).await;
    for (ca, name) in [(&tls.other_ca, "localhost"), (&tls.ca, "assist.example")] {
        let client = tls.client(ca, name, false);
        let e = connect_tls(srv.addr, &client)
            .await
            .err()
            .unwrap_or_else(|| panic!("trusting {} for {name} must fail", ca.display()));
        assert!(
            matches!(e, iart::harness::client::ClientError::Tls { .. }),
            "{e}"
        );
        assert!(e.to_string().contains("TLS handshake"), "{e}");
    }
    assert!(admitted(srv.addr, &tls.client(&tls.ca, "localhost", false), "ok").await);
    srv.shutdown().await;
}

#[tokio::test]
async fn mutual_tls_admits_only_clients_with_a_certificate_from_the_client_ca() {
    let fx = fixture();
    let tls = tls_fixture();
    let srv = start(with_tls(&fx, &tls, true, false)).await;
    // No certificate: the server's refusal arrives in the handshake or, on TLS 1.3, at the first read.
    let anonymous = tls.client(&tls.ca, "localhost", false);
    assert!(!admitted(srv.addr, &anonymous, "anon").await);
    // A certificate from the server's CA, not the client CA.
    let stranger = ClientTls::from_files(&ClientTlsFiles {
        ca: tls.ca.clone(),
        server_name: "localhost".into(),
        identity: Some((tls.server_cert.clone(), tls.server_key.clone())),
        tls12_only: false,
    })
    .unwrap();
    assert!(!admitted(srv.addr, &stranger, "stranger").await);
    let tablet = tls.client(&tls.ca, "localhost", true);
    assert!(admitted(srv.addr, &tablet, "tablet").await);
    assert!(!fx.data.join("anon").exists() && !fx.data.join("stranger").exists());
    srv.shutdown().await;
}

#[tokio::test]
async fn a_peer_that_stalls_in_the_handshake_holds_its_slot_only_until_the_hello_deadline() {
    let fx = fixture();
    let tls = tls_fixture();
    let srv = start(ServerConfig {
        hello_timeout: Duration::from_millis(400),
        max_sessions: 1,
        ..with_tls(&fx, &tls, false, false)
    })
    .await;
    // Connects and sends half a ClientHello, then nothing.
    let mut stall = TcpStream::connect(srv.addr).await.unwrap();
    tokio::io::AsyncWriteExt::write_all(&mut stall, &[0x16, 0x03, 0x01, 0x00, 0x80, 0x01])
        .await
        .unwrap();
    let started = Instant::now();
    let mut buf = [0u8; 64];
    let closed = tokio::time::timeout(Duration::from_secs(5), async {
        loop {
            match stall.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(_) => {}
            }
        }
    })
    .await;
    assert!(closed.is_ok(), "the stalled handshake was not closed");
    let held = started.elapsed();
    assert!(held >= Duration::from_millis(300), "closed after {held:?}");
    // The one slot is free again.
    let client = tls.client(&tls.ca, "localhost", false);
    assert!(admitted(srv.addr, &client, "after-stall").await);
    srv.shutdown().await;
}

#[tokio::test]
async fn beyond_the_session_limit_a_tls_client_reads_error_7() {
    let fx = fixture();
    let tls = tls_fixture();
    let srv = start(ServerConfig {
        max_sessions: 1,
        ..with_tls(&fx, &tls, false, false)
    })
    .await;
    let client = tls.client(&tls.ca, "localhost", false);
    let (mut first, _) = connect_raw(srv.addr, &client).await.unwrap();
    assert!(hello_over(&mut first, "first").await.is_some());
    let (mut second, _) = connect_raw(srv.addr, &client).await.unwrap();
    let e = expect_error(&mut second, 7, true).await;
    assert!(e.message.contains("busy"), "{e:?}");
    srv.shutdown().await;
}
