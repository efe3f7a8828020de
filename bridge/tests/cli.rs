//! The real `iart-bridge` binary: `--help` documents the units, bad flags are refused with a message
//! naming the flag, a missing libHD is named, and `--stats` runs headless and prints its figures.

use std::process::{Command, Output};

fn bridge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_iart-bridge"))
        .args(args)
        .env_remove("IART_LIBHD")
        .env_remove("IART_BRIDGE_TOKEN")
        .output()
        .expect("run iart-bridge")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn help_documents_units_and_flags() {
    let o = bridge(&["--help"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "N/mm",
        "N*s/mm",
        "Kp = 4",
        "0.5 N/mm",
        "--device",
        "--addr",
        "--kp",
        "--kd",
        "--max-force",
        "--ramp-ms",
        "--watchdog-ms",
        "--stream-hz",
        "--stats",
        "IART_LIBHD",
    ] {
        assert!(text.contains(needle), "--help lacks {needle:?}:\n{text}");
    }
}

#[test]
fn out_of_range_flags_are_refused_naming_the_flag() {
    for (args, flag) in [
        (&["--kp", "4"][..], "--kp"),
        (&["--max-force", "0"][..], "--max-force"),
        (&["--max-force", "1.5"][..], "--allow-peak-force"),
        (
            &["--max-force", "3.5", "--allow-peak-force"][..],
            "peak force",
        ),
        (&["--ramp-ms=-5"][..], "--ramp-ms"),
        (&["--watchdog-ms", "0"][..], "--watchdog-ms"),
        (&["--stream-hz", "0"][..], "--stream-hz"),
        (&["--device", "phantom"][..], "--device"),
        (&["--sim-subject", "12"][..], "--sim-subject"),
        (&["--sim-curve", "nope"][..], "--sim-curve"),
        (&["--addr", "0.0.0.0:5556"][..], "not a loopback address"),
        (
            &["--addr", "192.168.1.20:5556"][..],
            "--addr 192.168.1.20:5556",
        ),
        (&["--addr", "[::]:5556"][..], "not a loopback address"),
    ] {
        let o = bridge(args);
        assert!(!o.status.success(), "{args:?} was accepted");
        assert!(stderr(&o).contains(flag), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn beyond_the_loopback_the_bridge_needs_a_token_from_a_file_or_the_environment() {
    let dir = tempfile::tempdir().unwrap();
    let token = dir.path().join("token");
    std::fs::write(&token, "s3cret\n").unwrap();
    let t = token.to_str().unwrap();
    // `--stats` validates every flag, then runs the servo headless without listening.
    let stats = ["--stats", "--stats-seconds", "0.2", "--no-realtime"];
    let with_file: Vec<&str> = ["--addr", "0.0.0.0:5556", "--token-file", t]
        .into_iter()
        .chain(stats)
        .collect();
    let o = bridge(&with_file);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = Command::new(env!("CARGO_BIN_EXE_iart-bridge"))
        .args(["--addr", "0.0.0.0:5556"])
        .args(stats)
        .env("IART_BRIDGE_TOKEN", "s3cret")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::write(&token, "\n").unwrap();
    let o = bridge(&with_file);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--token-file") && stderr(&o).contains("line 1 is empty"),
        "{}",
        stderr(&o)
    );
    let o = bridge(&["--token", "s3cret"]);
    assert!(!o.status.success(), "no secret on argv");
}

#[test]
fn a_missing_libhd_is_named() {
    let o = Command::new(env!("CARGO_BIN_EXE_iart-bridge"))
        .args(["--device", "openhaptics", "--addr", "127.0.0.1:0"])
        .env("IART_LIBHD", "/nonexistent/iart/libHD.so")
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("/nonexistent/iart/libHD.so") && err.contains("IART_LIBHD"),
        "{err}"
    );
}

#[test]
fn an_address_in_use_is_named() {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap().to_string();
    let o = bridge(&["--addr", &addr]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains(&addr), "{}", stderr(&o));
}

#[test]
fn stats_runs_headless_and_prints_the_figures() {
    let o = bridge(&["--stats", "--stats-seconds", "0.5", "--no-realtime"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("baseline (bare pacer"), "{out}");
    assert!(out.contains("servo (sim, assist on"), "{out}");
    assert!(out.contains("period error p50"), "{out}");
    assert!(out.contains("p99"), "{out}");
    assert!(out.contains("overrun"), "{out}");
}

#[test]
fn sigterm_stops_the_bridge_as_sigint_does() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr = format!("127.0.0.1:{port}");
    let child = Command::new(env!("CARGO_BIN_EXE_iart-bridge"))
        .args(["--device", "sim", "--addr", &addr])
        .env("RUST_LOG", "info")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until it listens, then send SIGTERM as a service manager would.
    let up = (0..200).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(25));
        std::net::TcpStream::connect(&addr).is_ok()
    });
    assert!(up, "iart-bridge did not come up on {addr}");
    let pid = child.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    let out = rx
        .recv_timeout(std::time::Duration::from_secs(10))
        .expect("iart-bridge still running 10 s after SIGTERM")
        .unwrap();
    let err = stderr(&out);
    assert!(out.status.success(), "{:?}: {err}", out.status);
    assert!(
        err.contains("SIGTERM received") && err.contains("servo stopped"),
        "{err}"
    );
}

#[test]
fn the_force_ceiling_is_the_continuous_force_unless_peak_force_is_allowed() {
    use clap::Parser;
    let settings = |argv: &[&str]| {
        iart_bridge::cli::Args::try_parse_from(
            std::iter::once("iart-bridge").chain(argv.iter().copied()),
        )
        .unwrap()
        .settings()
    };
    assert!(settings(&[]).is_ok(), "the default is the continuous force");
    assert!(settings(&["--max-force", "0.88"]).is_ok());
    let err = settings(&["--max-force", "1.5"]).unwrap_err().to_string();
    assert!(
        err.contains("continuous force") && err.contains("--allow-peak-force"),
        "{err}"
    );
    assert!(settings(&["--max-force", "1.5", "--allow-peak-force"]).is_ok());
    assert!(settings(&["--max-force", "3.3", "--allow-peak-force"]).is_ok());
    let err = settings(&["--max-force", "3.31", "--allow-peak-force"])
        .unwrap_err()
        .to_string();
    assert!(err.contains("peak force"), "{err}");
}
