//! The assist server's recordings at the ends of sessions, over real sockets: a graceful shutdown flushes,
//! fsyncs and closes every open recording (`ended: "shutdown"`) before `run` returns; a server killed with
//! SIGKILL leaves sessions the next one marks `crashed`; a recording that cannot grow (a full disk) ends
//! its session with ERROR 9 and a sidecar that counts the rows that reached the disk.

use crate::server_util;

use iart_data::recording::{read_file, Ended, Sidecar};
use iart_protocol::{Message, Mode};
use server_util::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_flushes_every_open_recording() {
    let fx = fixture();
    let mut cfg = fx.config();
    // A long flush interval: only the shutdown path can have written these rows.
    cfg.flush_interval = std::time::Duration::from_secs(3600);
    let srv = start(cfg).await;
    let mut sessions = Vec::new();
    for (i, mode) in [Mode::Demonstrate, Mode::Assist, Mode::Dagger]
        .into_iter()
        .enumerate()
    {
        let (mut c, w) = open(srv.addr, &format!("s{i}"), mode).await;
        let sts: Vec<_> = (0..(8 + i as u32)).map(|k| st(k, (k % 3) as u8)).collect();
        let replies = exchange(&mut c, &sts).await;
        assert_eq!(replies.len(), sts.len());
        sessions.push((c, w, sts.len()));
    }
    for (i, (_, w, _)) in sessions.iter().enumerate() {
        let csv = fx.data.join(format!("s{i}/{}.csv", w.session));
        assert_eq!(
            read_file(&csv).unwrap().rows.len(),
            0,
            "rows are still buffered before shutdown"
        );
    }
    srv.shutdown().await;
    for (i, (mut c, w, n)) in sessions.into_iter().enumerate() {
        expect_closed(&mut c).await;
        let csv = fx.data.join(format!("s{i}/{}.csv", w.session));
        let rec = read_file(&csv).unwrap();
        assert_eq!(rec.rows.len(), n, "{}", csv.display());
        assert!(!rec.torn_tail);
        let side: Sidecar =
            serde_json::from_str(&std::fs::read_to_string(csv.with_extension("json")).unwrap())
                .unwrap();
        assert_eq!((side.ended.as_str(), side.samples), ("shutdown", n as u64));
    }
}

#[tokio::test]
async fn shutdown_with_no_sessions_returns_and_refuses_new_connections() {
    let fx = fixture();
    let srv = start(fx.config()).await;
    let addr = srv.addr;
    let mut c = connect(addr).await;
    send(&mut c, Message::Ping { nonce: 1 }).await;
    assert_eq!(recv(&mut c).await, Message::Pong { nonce: 1 });
    srv.shutdown().await;
    expect_closed(&mut c).await;
    assert!(
        tokio::net::TcpStream::connect(addr).await.is_err(),
        "listener is closed after shutdown"
    );
}

fn sidecar_of(csv: &std::path::Path) -> Sidecar {
    serde_json::from_str(&std::fs::read_to_string(csv.with_extension("json")).unwrap()).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_killed_with_its_server_is_marked_crashed_at_the_next_start() {
    let fx = fixture();
    // A real `iart serve` process, killed with SIGKILL in the middle of a session.
    let (mut child, addr) = serve_process(&fx, None);
    let mut c = connect_when_up(addr).await;
    send(&mut c, Message::Hello(hello("p1", Mode::Demonstrate))).await;
    let Message::Welcome(w) = recv(&mut c).await else {
        panic!("no WELCOME")
    };
    let sts: Vec<_> = (0..12).map(|k| st(k, 0)).collect();
    assert_eq!(exchange(&mut c, &sts).await.len(), 12);
    let csv = fx.data.join(format!("p1/{}.csv", w.session));
    // The server writes buffered rows at least once a second.
    assert!(eventually(|| read_file(&csv).is_ok_and(|r| r.rows.len() == 12)).await);
    assert!(
        iart_data::recording::recording_in_progress(&csv),
        "a live session's CSV is held"
    );
    child.0.kill().unwrap();
    child.0.wait().unwrap();
    assert_eq!(sidecar_of(&csv).ended, Ended::Open, "nobody closed it");
    assert!(!iart_data::recording::recording_in_progress(&csv));

    // The next server marks it crashed with the rows that reached the disk.
    let srv = start(fx.config()).await;
    assert!(eventually(|| sidecar_of(&csv).ended == Ended::Crashed).await);
    let side = sidecar_of(&csv);
    assert_eq!((side.ended.as_str(), side.samples), ("crashed", 12));
    assert_eq!(side.extra["torn_tail"], false);
    // A session that is live now is not mistaken for a crashed one, and retrain skips it.
    let (mut live, lw) = open(srv.addr, "p2", Mode::Demonstrate).await;
    assert_eq!(exchange(&mut live, &sts).await.len(), 12);
    let live_csv = fx.data.join(format!("p2/{}.csv", lw.session));
    assert!(iart_server::storage::recover_crashed(&fx.data)
        .unwrap()
        .is_empty());
    assert_eq!(sidecar_of(&live_csv).ended, Ended::Open);
    let err = iart::dagger::gather(&fx.data, "p2", 5, 20.0, 0.3)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("1 still being recorded"), "{err}");
    srv.shutdown().await;
    assert_eq!(sidecar_of(&live_csv).ended, Ended::Shutdown);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_that_cannot_grow_ends_with_error_9_keeping_every_row_that_reached_the_disk() {
    let fx = fixture();
    // No file may pass 32 KiB: a session's CSV fills up after a few hundred rows, as on a full disk.
    let (child, addr) = serve_process(&fx, Some(32 << 10));
    let mut other = connect_when_up(addr).await;
    send(&mut other, Message::Hello(hello("p2", Mode::Demonstrate))).await;
    let Message::Welcome(ow) = recv(&mut other).await else {
        panic!("no WELCOME for the other session")
    };
    let sts: Vec<_> = (0..10).map(|k| st(k, 2)).collect();
    assert_eq!(exchange(&mut other, &sts).await.len(), 10);

    let mut c = connect_when_up(addr).await;
    send(&mut c, Message::Hello(hello("p1", Mode::Demonstrate))).await;
    let Message::Welcome(w) = recv(&mut c).await else {
        panic!("no WELCOME")
    };
    let mut failed = None;
    for k in 0..5_000u32 {
        send(&mut c, Message::State(st(k, 1))).await;
        match recv(&mut c).await {
            Message::Decision(d) => assert_eq!(d.seq, k),
            Message::Error(e) => {
                failed = Some((k, e));
                break;
            }
            other => panic!("expected DECISION or ERROR, got {other}"),
        }
    }
    let (k, e) = failed.expect("5,000 rows never filled a 32 KiB file");
    assert_eq!((e.code, e.fatal), (9, 1), "{e:?}");
    assert!(e.message.contains("recording failed"), "{}", e.message);
    assert!(k > 50, "the file took only {k} rows");
    expect_closed(&mut c).await;

    // The sidecar says what reached the disk: every row there is whole and in order, the count matches,
    // and the session ended `error` with the write error named.
    let csv = fx.data.join(format!("p1/{}.csv", w.session));
    assert!(eventually(|| sidecar_of(&csv).ended == Ended::Error).await);
    let side = sidecar_of(&csv);
    let rec = read_file(&csv).unwrap();
    assert!(!rec.rows.is_empty());
    assert_eq!(side.samples, rec.rows.len() as u64);
    assert!(rec.rows.iter().enumerate().all(|(i, r)| r.seq == i as u32));
    assert!(std::fs::metadata(&csv).unwrap().len() <= 32 << 10);
    let why = side.extra["write_error"].as_str().unwrap().to_string();
    assert!(
        why.contains("too large") && why.contains(&w.session),
        "{why}"
    );

    // The other session carries on, and its recording is complete.
    let more: Vec<_> = (10..20).map(|k| st(k, 2)).collect();
    assert_eq!(exchange(&mut other, &more).await.len(), 10);
    send(&mut other, Message::Bye).await;
    let Message::ByeAck(ack) = recv(&mut other).await else {
        panic!("no BYE_ACK")
    };
    assert_eq!(ack.samples, 20);
    let ocsv = fx.data.join(format!("p2/{}.csv", ow.session));
    assert_eq!(read_file(&ocsv).unwrap().rows.len(), 20);
    assert_eq!(sidecar_of(&ocsv).ended, Ended::Bye);
    drop(child);
}
