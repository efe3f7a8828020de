//! `iart harness replay`: streams a recording's states to a live assist server (in real time or as fast as
//! the server answers), collects the decisions, writes them as a new recording (the recording's STATE
//! columns and label with the server's `p_assist`, `assist` and `source`), and scores how often the
//! server's assistance agreed with the recording's labels.
//!
//! Agreement: the ground truth of a row is the *latched* label — the last non-zero label up to and
//! including that row (off before the first), i.e. the state of the therapist's key — compared with the
//! server's `assist` over every decision whose source is not warm-up.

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
    /// The server's WELCOME.
    pub welcome: Welcome,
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
        writeln!(
            f,
            "session {} model {} (window {})",
            self.welcome.session, self.welcome.model, self.welcome.window
        )?;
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

fn state_of(r: &Row) -> State {
    State {
        seq: r.seq,
        t: r.t,
        features: r.features,
        pos: r.pos,
        label: r.label,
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

/// Replays `rows` to the server in `opts` and returns what came back (also written to `opts.out`).
pub async fn replay(rows: &[Row], opts: &ReplayOptions) -> anyhow::Result<ReplayReport> {
    anyhow::ensure!(
        !rows.is_empty(),
        "nothing to replay: the recording has no rows"
    );
    let mut client = Client::connect_with(&opts.addr, opts.tls.as_ref()).await?;
    let welcome = client
        .hello(hello(
            "iart-harness-replay",
            &opts.patient,
            opts.mode,
            &opts.model,
            &opts.token,
        ))
        .await?;
    let addr = opts.addr.clone();
    let (mut sink, mut stream) = client.split();

    let states: Vec<State> = rows.iter().map(state_of).collect();
    let speed = opts.speed;
    let start = Instant::now();
    let writer = tokio::spawn(async move {
        let t0 = states[0].t;
        for s in &states {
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

    let by_seq: BTreeMap<u32, &Row> = rows.iter().map(|r| (r.seq, r)).collect();
    let mut out_rows = Vec::with_capacity(rows.len());
    let mut errors = Vec::new();
    let mut replies = 0usize;
    let mut fatal = false;
    while replies < rows.len() {
        match stream.next().await {
            Some(Ok(Message::Decision(d))) => {
                replies += 1;
                if let Some(r) = by_seq.get(&d.seq) {
                    out_rows.push(Row {
                        p_assist: d.p_assist,
                        assist: d.assist,
                        source: d.source,
                        ..**r
                    });
                }
            }
            Some(Ok(Message::Error(e))) => {
                let is_fatal = e.is_fatal();
                errors.push(e);
                if is_fatal {
                    fatal = true;
                    break;
                }
                replies += 1;
            }
            Some(Ok(other)) => anyhow::bail!("{addr}: unexpected {other} while replaying"),
            Some(Err(e)) => anyhow::bail!("{addr}: {e}"),
            None => {
                fatal = true;
                break;
            }
        }
    }
    let elapsed = start.elapsed();
    let mut bye = None;
    if !fatal {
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
    } else {
        writer.abort();
    }
    let agreement = agreement(rows, &out_rows);
    if let Some(out) = &opts.out {
        write_file(out, &out_rows)
            .with_context(|| format!("cannot write decisions to {}", out.display()))?;
    }
    Ok(ReplayReport {
        welcome,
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
