//! `iart harness replay`: streams a recording's states to a live assist server (in real time or as fast as
//! the server answers), collects the decisions, writes them as a new recording (the recording's STATE
//! columns and label with the server's `p_assist`, `assist` and `source`), and scores how often the
//! server's assistance agreed with the recording's labels.
//!
//! Agreement: the ground truth of a row is the *latched* label — the last non-zero label up to and
//! including that row (off before the first), i.e. the state of the therapist's key — compared with the
//! server's `assist` over every decision whose source is not warm-up.
//!
//! Reconnecting (`--reconnect-budget`): when the connection drops mid-replay (a node behind a balancer dies,
//! a server restarts) without a fatal ERROR, the replay dials again with backoff for at most the budget,
//! opens a new session with the same HELLO, and carries on from the first state that got no reply, on the
//! recording's schedule. Each session is reported with how many states it answered.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use anyhow::Context;
use futures::{SinkExt, StreamExt};
use iart_protocol::{ByeAck, ErrorMsg, Message, Mode, State, Welcome};
use tokio::time::Instant;

use super::client::{hello, Client};
use iart_data::recording::{read_file, write_file, Row};

/// Replay pacing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Send at the recording's own timestamps, sped up by this factor (1 = real time).
    Factor(f64),
    /// Send as fast as the connection takes them.
    Max,
}

impl FromStr for Speed {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.eq_ignore_ascii_case("max") {
            return Ok(Speed::Max);
        }
        match s.parse::<f64>() {
            Ok(f) if f.is_finite() && f > 0.0 => Ok(Speed::Factor(f)),
            _ => Err(format!("speed {s:?} must be a positive number or `max`")),
        }
    }
}

/// What to replay against which server.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// Server address, e.g. `127.0.0.1:5555`.
    pub addr: String,
    /// TLS, if the server speaks it.
    pub tls: Option<iart_server::tls::ClientTls>,
    /// Session mode for the HELLO.
    pub mode: Mode,
    /// Pacing.
    pub speed: Speed,
    /// Patient id for the HELLO.
    pub patient: String,
    /// Model name for the HELLO (empty = the patient's current / the default).
    pub model: String,
    /// Token for the HELLO.
    pub token: String,
    /// Where to write the decisions (recording format), if anywhere.
    pub out: Option<PathBuf>,
    /// How long to keep dialling after the connection drops (`None` = a drop ends the replay).
    pub reconnect_budget: Option<Duration>,
}

/// One session of a replay (more than one when it reconnected).
#[derive(Debug, Clone)]
pub struct SessionPart {
    /// The server's WELCOME.
    pub welcome: Welcome,
    /// Index of the first input row this session was sent.
    pub first_row: usize,
    /// States it answered (DECISION or non-fatal ERROR).
    pub answered: usize,
}

/// Agreement between the server's assistance and the recording's latched labels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Agreement {
    /// Decisions compared (source not warm-up).
    pub compared: u64,
    /// Of those, how many matched the latched label.
    pub agreed: u64,
}

impl Agreement {
    /// `agreed / compared`, NaN when nothing was compared.
    pub fn rate(&self) -> f64 {
        if self.compared == 0 {
            f64::NAN
        } else {
            self.agreed as f64 / self.compared as f64
        }
    }
}

/// The outcome of one replay.
#[derive(Debug, Clone)]
pub struct ReplayReport {
    /// The first server's WELCOME.
    pub welcome: Welcome,
    /// Every session the replay opened, in order (one unless it reconnected).
    pub sessions: Vec<SessionPart>,
    /// STATEs sent.
    pub sent: u64,
    /// The decisions received, as recording rows (STATE columns from the input).
    pub rows: Vec<Row>,
    /// Non-fatal and fatal ERRORs received, in order.
    pub errors: Vec<ErrorMsg>,
    /// The server's BYE_ACK (None if the session ended otherwise).
    pub bye: Option<ByeAck>,
    /// Agreement with the recording's labels.
    pub agreement: Agreement,
    /// Wall time from the first STATE to the last reply.
    pub elapsed: Duration,
}

impl fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut by_code: BTreeMap<u16, u64> = BTreeMap::new();
        for e in &self.errors {
            *by_code.entry(e.code).or_default() += 1;
        }
        for p in &self.sessions {
            writeln!(
                f,
                "session {} model {} (window {}): rows {}.. answered {}",
                p.welcome.session, p.welcome.model, p.welcome.window, p.first_row, p.answered
            )?;
        }
        writeln!(
            f,
            "sent {} states, {} decisions, {} errors {:?} in {:.3} s",
            self.sent,
            self.rows.len(),
            self.errors.len(),
            by_code,
            self.elapsed.as_secs_f64()
        )?;
        let a = self.agreement;
        writeln!(
            f,
            "agreement with labels: {}/{} = {:.2}%",
            a.agreed,
            a.compared,
            100.0 * a.rate()
        )?;
        if let Some(b) = &self.bye {
            write!(
                f,
                "server recorded {} samples to {}",
                b.samples, b.recording
            )?;
        }
        Ok(())
    }
}

/// Agreement of `decisions` (server rows) with the latched labels of the `input` rows they answer.
pub fn agreement(input: &[Row], decisions: &[Row]) -> Agreement {
    let mut latched: BTreeMap<u32, bool> = BTreeMap::new();
    let mut on = false;
    for r in input {
        if let Some(v) = r.label_on() {
            on = v;
        }
        latched.insert(r.seq, on);
    }
    let mut a = Agreement::default();
    for d in decisions.iter().filter(|d| d.source != 0) {
        if let Some(&truth) = latched.get(&d.seq) {
            a.compared += 1;
            a.agreed += u64::from(truth == (d.assist == 1));
        }
    }
    a
}

/// How one session's stream of replies ended.
enum PartEnd {
    /// Every remaining state was answered.
    Done,
    /// A fatal ERROR (already pushed to the errors).
    Fatal,
    /// The connection dropped before every state was answered.
    Dropped(String),
}

/// Connects and says HELLO; on a reconnect, retried with backoff (100 ms doubling to 1 s) until
/// `deadline`.
async fn open_part(
    opts: &ReplayOptions,
    deadline: Option<Instant>,
) -> anyhow::Result<(Client, Welcome)> {
    let mut wait = Duration::from_millis(100);
    loop {
        let attempt = async {
            let mut client = Client::connect_with(&opts.addr, opts.tls.as_ref()).await?;
            let hello = hello(
                "iart-harness-replay",
                &opts.patient,
                opts.mode,
                &opts.model,
                &opts.token,
            );
            let welcome = client.hello(hello).await?;
            Ok::<_, super::client::ClientError>((client, welcome))
        };
        match (attempt.await, deadline) {
            (Ok(open), _) => return Ok(open),
            // A server that refuses with an ERROR will refuse again: only a lost connection is retried.
            (Err(e @ super::client::ClientError::Refused { .. }), _) | (Err(e), None) => {
                return Err(e.into())
            }
            (Err(e), Some(d)) => {
                if Instant::now() + wait > d {
                    return Err(anyhow::Error::new(e).context("reconnect budget spent"));
                }
                tokio::time::sleep(wait).await;
                wait = (wait * 2).min(Duration::from_secs(1));
            }
        }
    }
}

/// Replays `rows` to the server in `opts` and returns what came back (also written to `opts.out`).
pub async fn replay(rows: &[Row], opts: &ReplayOptions) -> anyhow::Result<ReplayReport> {
    anyhow::ensure!(
        !rows.is_empty(),
        "nothing to replay: the recording has no rows"
    );
    let addr = opts.addr.clone();
    let states: Vec<State> = rows.iter().map(Row::state).collect();
    let t0 = states[0].t;
    let by_seq: BTreeMap<u32, &Row> = rows.iter().map(|r| (r.seq, r)).collect();
    let mut out_rows = Vec::with_capacity(rows.len());
    let mut errors = Vec::new();
    let mut sessions: Vec<SessionPart> = Vec::new();
    let mut bye = None;
    let mut next = 0usize;
    let mut reconnect_deadline = None;
    let start = Instant::now();
    loop {
        let (client, welcome) = open_part(opts, reconnect_deadline).await?;
        let (mut sink, mut stream) = client.split();
        let first_row = next;
        let todo: Vec<State> = states[next..].to_vec();
        let speed = opts.speed;
        // States go out on the recording's schedule from the replay's start, so after a reconnect the
        // ones whose time has passed go at once and the rest on time.
        let writer = tokio::spawn(async move {
            for s in &todo {
                if let Speed::Factor(k) = speed {
                    let dt = (s.t - t0) / k;
                    if dt.is_finite() && dt > 0.0 {
                        tokio::time::sleep_until(start + Duration::from_secs_f64(dt)).await;
                    }
                }
                sink.send(Message::State(*s)).await?;
            }
            Ok::<_, iart_protocol::ProtocolError>(sink)
        });
        let end = loop {
            if next == rows.len() {
                break PartEnd::Done;
            }
            match stream.next().await {
                Some(Ok(Message::Decision(d))) => {
                    next += 1;
                    if let Some(r) = by_seq.get(&d.seq) {
                        out_rows.push(r.answered_by(&d));
                    }
                }
                Some(Ok(Message::Error(e))) => {
                    let is_fatal = e.is_fatal();
                    errors.push(e);
                    if is_fatal {
                        break PartEnd::Fatal;
                    }
                    next += 1;
                }
                Some(Ok(other)) => anyhow::bail!("{addr}: unexpected {other} while replaying"),
                Some(Err(e)) => break PartEnd::Dropped(e.to_string()),
                None => break PartEnd::Dropped("the server closed the connection".into()),
            }
        };
        sessions.push(SessionPart {
            welcome,
            first_row,
            answered: next - first_row,
        });
        match end {
            PartEnd::Done => {
                let mut sink = writer
                    .await
                    .context("replay writer task")?
                    .with_context(|| format!("{addr}: sending"))?;
                sink.send(Message::Bye)
                    .await
                    .with_context(|| format!("{addr}: sending BYE"))?;
                match stream.next().await {
                    Some(Ok(Message::ByeAck(b))) => bye = Some(b),
                    Some(Ok(Message::Error(e))) => errors.push(e),
                    other => anyhow::bail!("{addr}: expected BYE_ACK, got {other:?}"),
                }
                break;
            }
            PartEnd::Fatal => {
                writer.abort();
                break;
            }
            PartEnd::Dropped(why) => {
                writer.abort();
                let Some(budget) = opts.reconnect_budget else {
                    break;
                };
                tracing::warn!(
                    "{addr}: {why} after {} of {} states; reconnecting (budget {budget:?})",
                    next,
                    rows.len()
                );
                reconnect_deadline = Some(Instant::now() + budget);
            }
        }
    }
    let elapsed = start.elapsed();
    let agreement = agreement(rows, &out_rows);
    if let Some(out) = &opts.out {
        write_file(out, &out_rows)
            .with_context(|| format!("cannot write decisions to {}", out.display()))?;
    }
    Ok(ReplayReport {
        welcome: sessions[0].welcome.clone(),
        sessions,
        sent: rows.len() as u64,
        rows: out_rows,
        errors,
        bye,
        agreement,
        elapsed,
    })
}

/// Reads the recording at `path` and replays it.
pub async fn replay_file(path: &Path, opts: &ReplayOptions) -> anyhow::Result<ReplayReport> {
    let rec = read_file(path)?;
    if rec.torn_tail {
        tracing::warn!("{}: last line is torn and was skipped", path.display());
    }
    replay(&rec.rows, opts)
        .await
        .with_context(|| format!("replaying {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_parses() {
        assert_eq!("max".parse::<Speed>().unwrap(), Speed::Max);
        assert_eq!("2".parse::<Speed>().unwrap(), Speed::Factor(2.0));
        assert!("0".parse::<Speed>().is_err() && "x".parse::<Speed>().is_err());
    }

    #[test]
    fn agreement_uses_latched_labels_and_skips_warm_up() {
        let row = |seq, label, assist, source| Row {
            seq,
            t: 0.0,
            features: [0.0; 7],
            pos: [0.0; 3],
            label,
            p_assist: 0.0,
            assist,
            source,
        };
        let input = [
            row(0, 0, 0, 0),
            row(1, 2, 0, 0),
            row(2, 0, 0, 0),
            row(3, 1, 0, 0),
            row(4, 0, 0, 0),
        ];
        let decisions = [
            row(0, 0, 1, 0),
            row(1, 2, 1, 1),
            row(2, 0, 0, 1),
            row(3, 1, 0, 1),
            row(4, 0, 1, 1),
        ];
        assert_eq!(
            agreement(&input, &decisions),
            Agreement {
                compared: 4,
                agreed: 2
            }
        );
    }
}
