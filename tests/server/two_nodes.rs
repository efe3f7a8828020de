//! Two `iart serve` nodes behind HAProxy in TCP mode, sharing one models directory: the node serving a
//! replay is killed with SIGKILL mid-session; the harness reconnects through the balancer within its budget
//! and carries on on the other node; the killed node, restarted by its service manager, marks its recording
//! crashed with every row up to at most one flush interval (1 s) before the kill. Needs `haproxy` (apt;
//! `scripts/test.sh` installs it).

use crate::server_util;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use iart::harness::{replay, ReplayOptions, Speed};
use iart_data::recording::{read_file, sidecar_path, Ended, Row, Sidecar};
use iart_protocol::Mode;
use server_util::*;

/// The haproxy binary: on PATH, or where Debian puts it.
fn haproxy() -> PathBuf {
    let on_path = std::env::var_os("PATH")
        .into_iter()
        .flat_map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
        .map(|d| d.join("haproxy"));
    on_path
        .chain([PathBuf::from("/usr/sbin/haproxy")])
        .find(|p| p.is_file())
        .expect("haproxy is not installed: `apt-get install haproxy` (scripts/test.sh installs it)")
}

/// Starts HAProxy in the foreground: `front` balanced over `nodes`, health-checked every 200 ms, a failed
/// connect redispatched to the other node.
fn balancer(
    dir: &Path,
    front: std::net::SocketAddr,
    nodes: &[std::net::SocketAddr],
) -> ServeProcess {
    let mut cfg = format!(
        "global\n  maxconn 1000\n\
         defaults\n  mode tcp\n  timeout connect 500ms\n  timeout client 30s\n  timeout server 30s\n  \
         retries 3\n  option redispatch\n\
         frontend assist\n  bind {front}\n  default_backend nodes\n\
         backend nodes\n  balance leastconn\n"
    );
    for (i, n) in nodes.iter().enumerate() {
        cfg.push_str(&format!(
            "  server node{i} {n} check inter 200ms fall 2 rise 2\n"
        ));
    }
    let path = dir.join("haproxy.cfg");
    std::fs::write(&path, cfg).unwrap();
    let log = std::fs::File::create(dir.join("haproxy.log")).unwrap();
    let child = Command::new(haproxy())
        .arg("-db")
        .arg("-f")
        .arg(&path)
        .stdout(Stdio::from(log.try_clone().unwrap()))
        .stderr(Stdio::from(log))
        .spawn()
        .expect("cannot start haproxy");
    ServeProcess(child)
}

/// The recordings (CSV) of `patient` under `data`.
fn recordings(data: &Path, patient: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(data.join(patient))
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "csv"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn sidecar(csv: &Path) -> Sidecar {
    serde_json::from_str(&std::fs::read_to_string(sidecar_path(csv)).unwrap()).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn behind_haproxy_a_replay_survives_the_death_of_its_node_and_both_recordings_are_complete() {
    let fx = fixture();
    let data: Vec<PathBuf> = ["data-a", "data-b"]
        .iter()
        .map(|d| fx.dir.path().join(d))
        .collect();
    let addrs = [free_addr(), free_addr()];
    let mut nodes: Vec<Option<ServeProcess>> = (0..2)
        .map(|i| Some(serve_process_on(&fx.models, &data[i], addrs[i], None)))
        .collect();
    for a in addrs {
        drop(connect_when_up(a).await);
    }
    let front = free_addr();
    let _haproxy = balancer(fx.dir.path(), front, &addrs);
    drop(connect_when_up(front).await);

    // 12 s of states at 30 Hz, replayed in real time through the balancer.
    let rows: Vec<Row> = (0..360).map(|k| Row::of_state(&st(k, 0))).collect();
    let opts = ReplayOptions {
        addr: front.to_string(),
        tls: None,
        mode: Mode::Assist,
        speed: Speed::Factor(1.0),
        patient: "roam".into(),
        model: String::new(),
        token: String::new(),
        out: None,
        reconnect_budget: Some(Duration::from_secs(5)),
    };
    let input = rows.clone();
    let run = tokio::spawn(async move { replay(&input, &opts).await });

    // Four seconds in, kill the node that holds the session.
    tokio::time::sleep(Duration::from_secs(4)).await;
    let victim = (0..2)
        .find(|&i| !recordings(&data[i], "roam").is_empty())
        .expect("neither node is recording the session");
    let survivor = 1 - victim;
    let mut killed = nodes[victim].take().unwrap();
    killed.0.kill().unwrap();
    killed.0.wait().unwrap();

    let report = tokio::time::timeout(Duration::from_secs(30), run)
        .await
        .expect("the replay did not finish")
        .unwrap()
        .expect("the replay failed instead of reconnecting");
    assert_eq!(report.sessions.len(), 2, "{report}");
    let (first, second) = (&report.sessions[0], &report.sessions[1]);
    assert_eq!(first.first_row, 0);
    assert_eq!(second.first_row, first.answered);
    assert_eq!(first.answered + second.answered, rows.len(), "{report}");
    assert!(
        first.answered >= 90,
        "the kill came after {} states",
        first.answered
    );
    let bye = report.bye.as_ref().expect("the survivor ends with BYE_ACK");
    assert_eq!(bye.samples as usize, second.answered);

    // The survivor's recording holds exactly what it answered, from where the first left off.
    let on_survivor = recordings(&data[survivor], "roam");
    assert_eq!(on_survivor.len(), 1);
    let rec = read_file(&on_survivor[0]).unwrap();
    let seqs: Vec<u32> = rec.rows.iter().map(|r| r.seq).collect();
    let want: Vec<u32> = rows[second.first_row..].iter().map(|r| r.seq).collect();
    assert_eq!(seqs, want);
    assert_eq!(sidecar(&on_survivor[0]).ended, Ended::Bye);

    // The killed node comes back (its service manager restarts it) and accounts for its recording.
    let _restarted = serve_process_on(&fx.models, &data[victim], addrs[victim], None);
    drop(connect_when_up(addrs[victim]).await);
    let on_victim = recordings(&data[victim], "roam");
    assert_eq!(on_victim.len(), 1);
    let side = sidecar(&on_victim[0]);
    assert_eq!(side.ended, Ended::Crashed);
    let rec = read_file(&on_victim[0]).unwrap();
    let got: Vec<u32> = rec.rows.iter().map(|r| r.seq).collect();
    let answered: Vec<u32> = rows[..first.answered].iter().map(|r| r.seq).collect();
    assert!(
        answered.starts_with(&got),
        "the crashed recording is not a prefix of what the node answered"
    );
    // At 30 Hz with a 1 s flush interval, at most 30 answered rows (plus one being written) are lost.
    assert!(
        got.len() + 31 >= first.answered,
        "{} rows on disk of {} answered",
        got.len(),
        first.answered
    );
    assert_eq!(side.samples as usize, got.len());
}
