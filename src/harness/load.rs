//! `iart harness load`: N concurrent sessions, each streaming synthetic 30 Hz states to a live assist
//! server over its own TCP connection, measuring every STATE→DECISION latency on the client side. Each
//! STATE has a scheduled instant and its latency counts from there (a sender held up by the server does
//! not hide the wait); each reply is matched to its STATE by `seq`; a STATE with no reply within `grace`
//! after the last is infinitely late in the percentiles. A PING connection of its own gives the transport
//! baseline. With `distinct_patients`, session i is patient `<patient><i>` with that patient's own model.
//! Session start times are spread evenly over one sample period, as independent clients would be.

use std::fmt;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use futures::stream::SplitSink;
use futures::{FutureExt, SinkExt, StreamExt};
use iart_protocol::{Message, Mode, State};
use tokio::sync::{mpsc, oneshot};
use tokio::time::Instant;

use super::client::{hello, Client, Conn};

/// What load to generate.
#[derive(Debug, Clone)]
pub struct LoadOptions {
    /// Server address.
    pub addr: String,
    /// TLS, if the server speaks it.
    pub tls: Option<iart_server::tls::ClientTls>,
    /// Concurrent sessions.
    pub sessions: usize,
    /// STATEs per second per session.
    pub rate_hz: f64,
    /// How long each session streams.
    pub seconds: f64,
    /// Session mode (assist exercises the model on every full window).
    pub mode: Mode,
    /// Patient id shared by every session.
    pub patient: String,
    /// Model name for HELLO (empty = current/default).
    pub model: String,
    /// Token for HELLO.
    pub token: String,
    /// A reply later than this is counted late.
    pub late_ms: f64,
    /// How long to wait for outstanding replies after the last STATE.
    pub grace: Duration,
    /// Session i is patient `<patient><i>` (its own `models/<patient><i>/current`), not `patient`.
    pub distinct_patients: bool,
    /// The server's process id, to report its CPU time per decision from `/proc`.
    pub server_pid: Option<u32>,
    /// While the sessions open (every model loads before the schedule starts), each one already open
    /// PINGs this often, so that a server whose idle timeout is shorter than the opening does not close
    /// the first ones as idle. Keep it below the server's idle timeout.
    pub keepalive: Duration,
}

impl LoadOptions {
    /// STATEs each session sends: `seconds × rate`, at least one.
    fn states_per_session(&self) -> u32 {
        (self.seconds * self.rate_hz).round().max(1.0) as u32
    }
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            tls: None,
            addr: "127.0.0.1:5555".into(),
            sessions: 1,
            rate_hz: 30.0,
            seconds: 10.0,
            mode: Mode::Assist,
            patient: "load".into(),
            model: String::new(),
            token: String::new(),
            late_ms: 33.0,
            grace: Duration::from_secs(2),
            distinct_patients: false,
            server_pid: None,
            keepalive: Duration::from_secs(1),
        }
    }
}

/// Figures of one load run.
#[derive(Debug, Clone, Default)]
pub struct LoadReport {
    /// Sessions that got a WELCOME.
    pub sessions_ok: usize,
    /// Sessions that could not connect or were refused, with the first few reasons.
    pub sessions_failed: usize,
    /// Up to 5 failure messages.
    pub failures: Vec<String>,
    /// STATEs sent.
    pub sent: u64,
    /// DECISIONs received.
    pub decisions: u64,
    /// ERRORs received in reply to STATEs.
    pub errors: u64,
    /// STATEs without any reply.
    pub missing: u64,
    /// Replies whose `seq` matched no outstanding STATE (a duplicate or a wrong sequence number).
    pub stray: u64,
    /// Time to open every session (connect, HELLO, the server loading their models) before streaming.
    pub setup: Duration,
    /// STATEs per second asked for (sessions × rate).
    pub offered_per_sec: f64,
    /// STATEs per second actually sent.
    pub achieved_per_sec: f64,
    /// 99th percentile of how late a STATE left after its scheduled instant.
    pub send_lag_p99: Duration,
    /// The server's CPU use over the run, in cores (with `server_pid`).
    pub server_cpu_cores: Option<f64>,
    /// This load generator's own CPU use over the run, in cores: on a shared machine, what the server
    /// could not have.
    pub client_cpu_cores: Option<f64>,
    /// The server's CPU time per decision (with `server_pid`).
    pub server_cpu_per_decision: Option<Duration>,
    /// Replies later than `late_ms`.
    pub late: u64,
    /// Latency percentiles over every STATE sent, a missing reply counting as `Duration::MAX`.
    pub p50: Duration,
    /// 99th percentile.
    pub p99: Duration,
    /// Worst reply.
    pub max: Duration,
    /// Mean reply latency.
    pub mean: Duration,
    /// Wall time of the streaming phase.
    pub elapsed: Duration,
    /// Decisions per second over `elapsed`.
    pub decisions_per_sec: f64,
    /// PING→PONG round trip (no inference) p50, every 100 ms on a connection of its own under the same
    /// load: the baseline the STATE latency is compared with.
    pub ping_p50: Duration,
    /// PING→PONG p99.
    pub ping_p99: Duration,
    /// Model window reported by the server, for context.
    pub window: u16,
}

impl fmt::Display for LoadReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "sessions: {} ok, {} failed, opened in {:.2} s",
            self.sessions_ok,
            self.sessions_failed,
            self.setup.as_secs_f64()
        )?;
        for m in &self.failures {
            writeln!(f, "  failure: {m}")?;
        }
        writeln!(
            f,
            "offered {:.0} states/s, sent {:.0}/s (send lag p99 {}); {} states, {} decisions, {} errors, \
             {} missing, {} stray in {:.2} s -> {:.0} decisions/s",
            self.offered_per_sec,
            self.achieved_per_sec,
            ms(self.send_lag_p99),
            self.sent,
            self.decisions,
            self.errors,
            self.missing,
            self.stray,
            self.elapsed.as_secs_f64(),
            self.decisions_per_sec
        )?;
        write!(
            f,
            "STATE->DECISION latency from the scheduled send (missing = infinite): p50 {}, p99 {}, max {}, \
             mean of answered {}; late {}",
            ms(self.p50),
            ms(self.p99),
            ms(self.max),
            ms(self.mean),
            self.late
        )?;
        write!(
            f,
            "\nbaseline PING->PONG on its own connection under the same load: p50 {}, p99 {}",
            ms(self.ping_p50),
            ms(self.ping_p99),
        )?;
        if let (Some(cores), Some(per)) = (self.server_cpu_cores, self.server_cpu_per_decision) {
            write!(
                f,
                "\nserver CPU: {cores:.2} cores, {:.0} µs per decision",
                per.as_secs_f64() * 1e6
            )?;
        }
        if let Some(cores) = self.client_cpu_cores {
            write!(f, "\nload generator CPU: {cores:.2} cores")?;
        }
        Ok(())
    }
}

/// A duration in ms for the report, `inf` for a missing reply.
fn ms(d: Duration) -> String {
    if d == Duration::MAX {
        "inf".into()
    } else {
        format!("{:.3} ms", d.as_secs_f64() * 1e3)
    }
}

/// A deterministic synthetic local state for session `s`, sample `k` at `rate_hz`: a cursor wandering a
/// few mm around the curve, straight segments (`rc = +inf`) now and then, return phases every 10 s.
pub fn synthetic_state(s: usize, k: u32, rate_hz: f64) -> State {
    let t = k as f64 / rate_hz;
    let ph = s as f64 * 0.7;
    let w = 2.0 * std::f64::consts::PI * 0.3;
    let (ex, ey, ez) = (
        (2.0 * (w * t + ph).sin()) as f32,
        (1.5 * (0.7 * w * t + ph).cos()) as f32,
        (0.5 * (1.3 * w * t).sin()) as f32,
    );
    let e = (ex * ex + ey * ey + ez * ez).sqrt();
    let rc = if (k / 60).is_multiple_of(4) {
        f32::INFINITY
    } else {
        (40.0 + 20.0 * (0.2 * t).sin()) as f32
    };
    let v = (30.0 + 10.0 * (w * t).sin()) as f32;
    let is_track = if (k as f64 % (10.0 * rate_hz)) > 9.0 * rate_hz {
        0.0
    } else {
        1.0
    };
    State {
        seq: k,
        t,
        features: [ex, ey, ez, e, rc, v, is_track],
        pos: [(10.0 * t).sin() as f32 * 50.0, 0.0, f32::NAN],
        label: 0,
    }
}

/// Per-session raw results.
#[derive(Default)]
struct SessionResult {
    sent: u64,
    decisions: u64,
    errors: u64,
    missing: u64,
    /// Replies whose `seq` matched no outstanding STATE of the session.
    stray: u64,
    /// STATE→reply, measured from each STATE's scheduled instant; a missing reply is `u32::MAX`.
    latencies_us: Vec<u32>,
    /// How long after its scheduled instant each STATE left.
    send_lag_us: Vec<u32>,
    window: u16,
}

fn micros(d: Duration) -> u32 {
    d.as_micros().min(u32::MAX as u128 - 1) as u32
}

/// The patient id of session `i`.
fn patient_of(opts: &LoadOptions, i: usize) -> String {
    if opts.distinct_patients {
        format!("{}{i}", opts.patient)
    } else {
        opts.patient.clone()
    }
}

/// When each STATE is due: session i's sample k at `start + (k + i / sessions) · period`, so the
/// sessions' samples are spread evenly over each period, as independent clients would be.
#[derive(Debug, Clone, Copy)]
struct Schedule {
    start: Instant,
    period: Duration,
    sessions: usize,
}

impl Schedule {
    fn due(&self, i: usize, k: u32) -> Instant {
        self.start + self.period * k + self.period.mul_f64(i as f64 / self.sessions.max(1) as f64)
    }
}

/// The sending half of one session's connection.
type Sink = SplitSink<Conn, Message>;

/// A STATE the socket has not taken within this long abandons its session (its later STATEs are not
/// sent, and the unanswered ones count as missing).
const SEND_LIMIT: Duration = Duration::from_secs(1);

/// What the pacer hands back to a session once its last STATE is sent: the sink (none if a send
/// failed) and how late each STATE left after its scheduled instant.
struct Sent {
    sink: Option<Sink>,
    lag_us: Vec<u32>,
}

/// One open session as the pacer holds it.
struct Lane {
    sink: Sink,
    lag_us: Vec<u32>,
    back: oneshot::Sender<Sent>,
}

impl Lane {
    /// Hands the lags, and the sink while it still works, back to the session.
    fn hand_back(self, sink_works: bool) {
        let _ = self.back.send(Sent {
            sink: sink_works.then_some(self.sink),
            lag_us: self.lag_us,
        });
    }
}

/// Waits until `due`: sleeps on the OS timer until `slack` before it, then spins. A sleeping thread on
/// a virtual machine wakes up to a millisecond late, which would count against the server.
fn wait_until(due: std::time::Instant, slack: Duration) {
    let now = std::time::Instant::now();
    if due > now + slack {
        std::thread::sleep(due - now - slack);
    }
    while std::time::Instant::now() < due {
        std::hint::spin_loop();
    }
}

/// How long before each due instant the pacer stops sleeping and spins: a millisecond, or a twentieth of
/// the gap between two sends when that is shorter, so spinning takes at most 5 % of a core (the server
/// may need the rest).
fn spin_slack(schedule: &Schedule) -> Duration {
    (schedule.period / schedule.sessions.max(1) as u32 / 20).min(Duration::from_millis(1))
}

/// The pacer: one thread that waits until each STATE is due, in time order over every session, and
/// writes it to that session's socket itself (through the runtime, without waking a task), so a STATE
/// leaves at its instant and not when a woken writer gets to run.
fn pace(
    rt: tokio::runtime::Handle,
    schedule: Schedule,
    n: u32,
    rate: f64,
    mut lanes: Vec<Option<Lane>>,
) {
    // SAFETY: prctl(PR_SET_TIMERSLACK) only changes this thread's timer slack (default 50 µs).
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
    let _runtime = rt.enter();
    let slack = spin_slack(&schedule);
    for k in 0..n {
        for (i, slot) in lanes.iter_mut().enumerate() {
            let Some(lane) = slot.as_mut() else { continue };
            let due = schedule.due(i, k).into_std();
            wait_until(due, slack);
            lane.lag_us.push(micros(
                std::time::Instant::now().saturating_duration_since(due),
            ));
            let state = Message::State(synthetic_state(i, k, rate));
            // A socket with room takes the frame at the first poll, without the runtime's timer or a
            // park; only a full one waits, and at most `SEND_LIMIT`.
            let mut send = lane.sink.send(state);
            let sent = match (&mut send).now_or_never() {
                Some(r) => r.is_ok(),
                None => matches!(
                    rt.block_on(tokio::time::timeout(SEND_LIMIT, send)),
                    Ok(Ok(()))
                ),
            };
            if !sent {
                slot.take()
                    .expect("the lane was just used")
                    .hand_back(false);
            }
        }
    }
    for lane in lanes.into_iter().flatten() {
        lane.hand_back(true);
    }
}

/// Connects and says HELLO.
async fn open_session(i: usize, opts: &LoadOptions) -> Result<(Client, u16), String> {
    let patient = patient_of(opts, i);
    let mut client = Client::connect_with(&opts.addr, opts.tls.as_ref())
        .await
        .map_err(|e| format!("session {i}: {e}"))?;
    let welcome = client
        .hello(hello(
            "iart-harness-load",
            &patient,
            opts.mode,
            &opts.model,
            &opts.token,
        ))
        .await
        .map_err(|e| format!("session {i} (patient {patient}): {e}"))?;
    Ok((client, welcome.window))
}

/// A session that has opened hands its sink to the pacer (none if it could not open).
type Ready = (usize, Option<Lane>);

/// One session: opens (and hands its sink to the pacer on `ready` when it has, or reports that it has
/// failed to), waits for the schedule that starts once every session is open, then reads the replies
/// to the STATEs the pacer sends.
async fn one_session(
    i: usize,
    opts: Arc<LoadOptions>,
    ready: mpsc::UnboundedSender<Ready>,
    mut schedule: tokio::sync::watch::Receiver<Option<Schedule>>,
) -> Result<SessionResult, String> {
    let (client, window) = match open_session(i, &opts).await {
        Ok(opened) => opened,
        Err(e) => {
            let _ = ready.send((i, None));
            return Err(e);
        }
    };
    let n = opts.states_per_session();
    let (sink, mut stream) = client.split();
    let (back, sent) = oneshot::channel();
    let lane = Lane {
        sink,
        lag_us: Vec::with_capacity(n as usize),
        back,
    };
    let _ = ready.send((i, Some(lane)));
    let schedule = schedule
        .wait_for(Option::is_some)
        .await
        .map_err(|_| format!("session {i}: the run was abandoned"))?
        .expect("waited for Some");
    // STATE k is due at `schedule.due(i, k)`, whenever the pacer gets to send it: latency counts from
    // there, so a sender held up by a slow server does not hide the delay (coordinated omission).
    let due = move |k: u32| schedule.due(i, k);

    let mut r = SessionResult {
        window,
        ..Default::default()
    };
    let mut latency = vec![u32::MAX; n as usize];
    let deadline = due(n) + opts.grace;
    let mut answered = 0u32;
    while answered < n {
        let msg = tokio::select! {
            m = stream.next() => m,
            _ = tokio::time::sleep_until(deadline) => break,
        };
        let Some(Ok(msg)) = msg else { break };
        let replied = Instant::now();
        let seq = match msg {
            Message::Decision(d) => {
                r.decisions += 1;
                d.seq
            }
            Message::Error(e) if !e.is_fatal() => {
                r.errors += 1;
                e.seq
            }
            // The answer to a keep-alive PING sent while the other sessions opened.
            Message::Pong { .. } => continue,
            _ => break,
        };
        match latency.get_mut(seq as usize) {
            Some(slot) if *slot == u32::MAX => {
                *slot = micros(replied.saturating_duration_since(due(seq)));
                answered += 1;
            }
            _ => r.stray += 1,
        }
    }
    let Sent { sink, lag_us: lag } = sent
        .await
        .map_err(|_| format!("session {i}: the pacer stopped"))?;
    r.sent = lag.len() as u64;
    r.missing = r.sent.saturating_sub(u64::from(answered));
    latency.truncate(lag.len());
    r.latencies_us = latency;
    r.send_lag_us = lag;
    // Close the session politely; its recording is the server's business.
    let Some(mut sink) = sink else {
        return Ok(r);
    };
    if sink.send(Message::Bye).await.is_ok() {
        let _ = tokio::time::timeout(Duration::from_secs(2), stream.next()).await;
    }
    Ok(r)
}

/// PING→PONG round trips on a connection of their own (so they never queue behind a session's STATEs),
/// every 100 ms until `until`; the transport-and-reactor baseline under the same load.
async fn ping_monitor(opts: Arc<LoadOptions>, until: Instant) -> Result<Vec<u32>, String> {
    let mut client = Client::connect_with(&opts.addr, opts.tls.as_ref())
        .await
        .map_err(|e| format!("ping connection: {e}"))?;
    client
        .hello(hello(
            "iart-harness-load-ping",
            &format!("{}ping", opts.patient),
            Mode::Assist,
            &opts.model,
            &opts.token,
        ))
        .await
        .map_err(|e| format!("ping connection: {e}"))?;
    let (mut sink, mut stream) = client.split();
    let mut out = Vec::new();
    let mut nonce = 0u32;
    while Instant::now() < until {
        let sent = Instant::now();
        if sink.send(Message::Ping { nonce }).await.is_err() {
            break;
        }
        loop {
            match tokio::time::timeout(Duration::from_secs(2), stream.next()).await {
                Ok(Some(Ok(Message::Pong { nonce: got }))) if got == nonce => {
                    out.push(micros(sent.elapsed()));
                    break;
                }
                Ok(Some(Ok(_))) => continue,
                _ => {
                    out.push(u32::MAX);
                    break;
                }
            }
        }
        nonce += 1;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    if sink.send(Message::Bye).await.is_ok() {
        let _ = tokio::time::timeout(Duration::from_secs(2), stream.next()).await;
    }
    Ok(out)
}

/// Nearest-rank percentile of sorted microseconds; `u32::MAX` (a missing reply) is infinitely late.
fn percentile(sorted: &[u32], q: f64) -> Duration {
    match iart_core::stats::nearest_rank(sorted, q) {
        None => Duration::ZERO,
        Some(u32::MAX) => Duration::MAX,
        Some(us) => Duration::from_micros(u64::from(us)),
    }
}

/// CPU time (user + system, every thread) the process `pid` has used, from `/proc/<pid>/stat`.
pub fn process_cpu_time(pid: u32) -> Option<Duration> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name: state is field 3, utime 14 and stime 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (hz > 0).then(|| Duration::from_secs_f64(ticks as f64 / hz as f64))
}

/// Runs the load described by `opts` against a live server.
pub async fn load(opts: &LoadOptions) -> anyhow::Result<LoadReport> {
    anyhow::ensure!(opts.sessions >= 1, "--sessions must be at least 1");
    anyhow::ensure!(
        opts.rate_hz > 0.0 && opts.rate_hz.is_finite(),
        "--rate must be positive"
    );
    anyhow::ensure!(
        opts.seconds > 0.0 && opts.seconds.is_finite(),
        "--seconds must be positive"
    );
    let opts = Arc::new(opts.clone());
    let n = opts.states_per_session();
    let (ready_tx, mut ready_rx) = mpsc::unbounded_channel();
    let (go_tx, go_rx) = tokio::sync::watch::channel(None);
    let opening = Instant::now();
    let tasks: Vec<_> = (0..opts.sessions)
        .map(|i| {
            let (ready, go) = (ready_tx.clone(), go_rx.clone());
            tokio::spawn(one_session(i, opts.clone(), ready, go))
        })
        .collect();
    // Every session opens (and its model loads) before the first STATE is due: the figures are of the
    // steady state, and the time to open them all is reported on its own.
    // The sessions already open PING while the others open, or a server whose idle timeout is
    // shorter than the opening would close them before their first STATE.
    let mut lanes: Vec<Option<Lane>> = (0..opts.sessions).map(|_| None).collect();
    let mut keepalive = tokio::time::interval_at(Instant::now() + opts.keepalive, opts.keepalive);
    keepalive.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut reported = 0;
    while reported < opts.sessions {
        tokio::select! {
            r = ready_rx.recv() => match r {
                Some((i, lane)) => {
                    lanes[i] = lane;
                    reported += 1;
                }
                None => break,
            },
            _ = keepalive.tick() => {
                for lane in lanes.iter_mut().flatten() {
                    // A failed send shows again, and is counted, when the pacer sends a STATE.
                    let _ = lane.sink.send(Message::Ping { nonce: 0 }).await;
                }
            }
        }
    }
    let setup = opening.elapsed();
    let start = Instant::now() + Duration::from_millis(50);
    let end = start + Duration::from_secs_f64(opts.seconds);
    let schedule = Schedule {
        start,
        period: Duration::from_secs_f64(1.0 / opts.rate_hz),
        sessions: opts.sessions,
    };
    let _ = go_tx.send(Some(schedule));
    let ping = tokio::spawn(ping_monitor(opts.clone(), end));
    let rt = tokio::runtime::Handle::current();
    let rate = opts.rate_hz;
    let pacer = std::thread::Builder::new()
        .name("iart-load-pacer".into())
        .spawn(move || pace(rt, schedule, n, rate, lanes))
        .context("cannot start the pacer thread")?;
    tokio::time::sleep_until(start).await;
    let cpu_before = opts.server_pid.and_then(process_cpu_time);
    let own_before = process_cpu_time(std::process::id());
    let mut report = LoadReport {
        setup,
        offered_per_sec: opts.sessions as f64 * opts.rate_hz,
        ..LoadReport::default()
    };
    let mut all = Vec::new();
    let mut lags = Vec::new();
    let fail = |report: &mut LoadReport, e: String| {
        report.sessions_failed += 1;
        if report.failures.len() < 5 {
            report.failures.push(e);
        }
    };
    for t in tasks {
        match t.await {
            Ok(Ok(r)) => {
                report.sessions_ok += 1;
                report.sent += r.sent;
                report.decisions += r.decisions;
                report.errors += r.errors;
                report.missing += r.missing;
                report.stray += r.stray;
                report.window = r.window;
                all.extend(r.latencies_us);
                lags.extend(r.send_lag_us);
            }
            Ok(Err(e)) => fail(&mut report, e),
            Err(e) => fail(&mut report, format!("session task failed: {e}")),
        }
    }
    report.elapsed = Instant::now().saturating_duration_since(start);
    if !matches!(
        tokio::task::spawn_blocking(move || pacer.join()).await,
        Ok(Ok(()))
    ) {
        report.failures.push("the pacer thread panicked".into());
    }
    let run_secs = report.elapsed.as_secs_f64().max(1e-9);
    if let (Some(before), Some(after)) = (own_before, process_cpu_time(std::process::id())) {
        report.client_cpu_cores = Some(after.saturating_sub(before).as_secs_f64() / run_secs);
    }
    if let (Some(pid), Some(before)) = (opts.server_pid, cpu_before) {
        if let Some(after) = process_cpu_time(pid) {
            let used = after.saturating_sub(before);
            report.server_cpu_cores = Some(used.as_secs_f64() / report.elapsed.as_secs_f64());
            if report.decisions > 0 {
                report.server_cpu_per_decision = Some(used / report.decisions as u32);
            }
        }
    }
    all.sort_unstable();
    let late_us = (opts.late_ms * 1e3) as u32;
    report.late = all
        .iter()
        .filter(|&&us| us > late_us && us != u32::MAX)
        .count() as u64;
    report.p50 = percentile(&all, 0.50);
    report.p99 = percentile(&all, 0.99);
    report.max = percentile(&all, 1.0);
    let answered: Vec<u64> = all
        .iter()
        .filter(|&&u| u != u32::MAX)
        .map(|&u| u64::from(u))
        .collect();
    if !answered.is_empty() {
        report.mean = Duration::from_micros(answered.iter().sum::<u64>() / answered.len() as u64);
    }
    lags.sort_unstable();
    report.send_lag_p99 = percentile(&lags, 0.99);
    match ping.await {
        Ok(Ok(mut p)) => {
            p.sort_unstable();
            report.ping_p50 = percentile(&p, 0.50);
            report.ping_p99 = percentile(&p, 0.99);
        }
        // The baseline connection is not a session: its failure is reported, not counted.
        Ok(Err(e)) => report.failures.push(e),
        Err(e) => report.failures.push(format!("ping task failed: {e}")),
    }
    let secs = report.elapsed.as_secs_f64();
    if secs > 0.0 {
        report.decisions_per_sec = report.decisions as f64 / secs;
        report.achieved_per_sec = report.sent as f64 / secs.min(opts.seconds).max(1e-9);
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_nearest_rank() {
        let v: Vec<u32> = (1..=100).collect();
        assert_eq!(percentile(&v, 0.5), Duration::from_micros(50));
        assert_eq!(percentile(&v, 0.99), Duration::from_micros(99));
        assert_eq!(percentile(&[7], 0.99), Duration::from_micros(7));
        assert_eq!(percentile(&[], 0.5), Duration::ZERO);
    }

    #[test]
    fn a_missing_reply_is_infinitely_late_in_the_percentiles() {
        // 98 answered within 1 ms, 2 never answered: p99 lands on a missing one.
        let mut v: Vec<u32> = (1..=98).map(|k| k * 10).collect();
        v.extend([u32::MAX, u32::MAX]);
        v.sort_unstable();
        assert_eq!(percentile(&v, 0.5), Duration::from_micros(500));
        assert_eq!(percentile(&v, 0.99), Duration::MAX);
        assert_eq!(ms(percentile(&v, 0.99)), "inf");
        v.truncate(99);
        v[98] = 2000;
        assert_eq!(percentile(&v, 0.99), Duration::from_micros(2000));
    }

    #[test]
    fn the_cpu_time_of_a_process_is_read_from_proc_and_grows_with_work() {
        let me = std::process::id();
        let before = process_cpu_time(me).expect("/proc/self/stat");
        let t = std::time::Instant::now();
        let mut x = 0u64;
        while t.elapsed() < Duration::from_millis(300) {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        std::hint::black_box(x);
        let after = process_cpu_time(me).unwrap();
        assert!(after > before, "{before:?} -> {after:?}");
        assert!(process_cpu_time(u32::MAX).is_none());
    }

    #[test]
    fn the_pacer_never_sends_before_the_scheduled_instant() {
        for us in [0u64, 40, 300, 1_500, 4_000] {
            let due = std::time::Instant::now() + Duration::from_micros(us);
            wait_until(due, Duration::from_millis(1));
            assert!(std::time::Instant::now() >= due, "{us} µs ahead");
        }
    }

    #[test]
    fn the_pacer_spins_at_most_a_twentieth_of_the_gap_between_sends_and_at_most_a_millisecond() {
        let at = |sessions| Schedule {
            start: Instant::now(),
            period: Duration::from_secs_f64(1.0 / 30.0),
            sessions,
        };
        assert_eq!(spin_slack(&at(1)), Duration::from_millis(1));
        assert_eq!(spin_slack(&at(0)), Duration::from_millis(1));
        let many = spin_slack(&at(1000));
        let gap = Duration::from_secs_f64(1.0 / 30.0 / 1000.0);
        assert!(many * 20 <= gap && many * 21 > gap, "{many:?} of {gap:?}");
    }

    #[test]
    fn synthetic_states_are_valid() {
        for k in 0..2000 {
            let s = synthetic_state(3, k, 30.0);
            assert!(
                iart_server::session::validate_values(&s).is_ok(),
                "{k}: {s:?}"
            );
        }
    }
}
