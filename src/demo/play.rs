//! The harness playing the Unity task for `iart demo`, over real TCP with the harness's [`Client`]: it
//! opens an assist session (HELLO, mode assist) and a bridge connection (BRIDGE_HELLO at the model's rate,
//! TRAJECTORY with the curve in the device frame), then forwards every DEVICE_STATE that carries a local
//! state as a STATE — `seq` increasing, `t` the client's clock, `is_track` the client's own phase
//! ([`TaskPhase`], as the C# `SessionLogic` does), `label` the shadow label of a simulated therapist run
//! on exactly those states — and every DECISION as an ASSIST with the current phase (a phase change is
//! sent at once). HEARTBEATs keep the bridge's watchdog fed when nothing else went out for 100 ms. After
//! the run it turns assistance off, says BYE and collects the remaining DECISIONs until BYE_ACK.

use std::collections::VecDeque;
use std::time::Duration;

use anyhow::{anyhow, bail, Context};
use futures::{SinkExt, StreamExt};
use iart_core::curves::Curve;
use iart_core::features::{LocalState, IS_TRACK};
use iart_core::sim::therapist::Therapist;
use iart_protocol::{
    Assist, BridgeHello, BridgeWelcome, ByeAck, Message, Mode, State, Trajectory, Welcome,
    MAX_TRAJECTORY_POINTS, VERSION,
};
use tokio::time::{interval, sleep_until, Instant, MissedTickBehavior};

use super::phase::TaskPhase;
use super::summary::Sample;
use crate::harness::client::{hello, Client};
use iart_data::recording::Row;

/// Send a HEARTBEAT when nothing went to the bridge for this long (its watchdog is 250 ms).
pub const HEARTBEAT_AFTER: Duration = Duration::from_millis(100);
/// Give up when the bridge sends no usable local state for this long after TRAJECTORY.
pub const FIRST_STATE_TIMEOUT: Duration = Duration::from_secs(5);
/// Give up waiting for the last DECISIONs and BYE_ACK after this long.
pub const BYE_TIMEOUT: Duration = Duration::from_secs(5);

/// What the harness needs to play one run.
pub struct PlaySpec<'a> {
    /// Assist server address.
    pub server_addr: &'a str,
    /// Bridge address.
    pub bridge_addr: &'a str,
    /// The curve, device frame (mm).
    pub curve: &'a Curve,
    /// The simulated therapist giving the shadow label.
    pub therapist: Box<dyn Therapist>,
    /// Run length, from the first STATE (s).
    pub seconds: f64,
    /// HELLO patient.
    pub patient: &'a str,
    /// HELLO model (empty = the patient's current model or the server's default).
    pub model: &'a str,
    /// HELLO token.
    pub token: &'a str,
    /// Arrival radius of the task phase (mm).
    pub reach_mm: f64,
}

/// What came out of a run.
#[derive(Debug, Clone)]
pub struct Played {
    /// One per DECISION, in seq order.
    pub samples: Vec<Sample>,
    /// The server's WELCOME.
    pub welcome: Welcome,
    /// The bridge's BRIDGE_WELCOME.
    pub bridge_welcome: BridgeWelcome,
    /// The server's BYE_ACK.
    pub bye_ack: ByeAck,
    /// Completed tracking passes.
    pub laps: u32,
    /// DEVICE_STATEs received / forwarded as STATE.
    pub device_states: u64,
    pub forwarded: u64,
    /// Non-fatal ERRORs from the server and from the bridge.
    pub server_errors: Vec<String>,
    pub bridge_errors: Vec<String>,
    /// ASSIST and HEARTBEAT frames sent to the bridge.
    pub assists_sent: u64,
    pub heartbeats_sent: u64,
}

/// True when these features can go in a STATE: finite except `rc` (which may be `+inf`), `is_track` 0
/// or 1 — a bridge without a TRAJECTORY sends NaN, which the server would reject (C# `IsForwardable`).
pub fn is_forwardable(f: &[f32; 7]) -> bool {
    f.iter()
        .enumerate()
        .all(|(i, &x)| x.is_finite() || (i == 4 && x == f32::INFINITY))
        && (f[6] == 0.0 || f[6] == 1.0)
}

/// The curve's points as a TRAJECTORY (every k-th point when it has more than a frame can carry; the
/// last point is always kept). The bridge resamples it at 1 mm itself.
pub fn trajectory(curve: &Curve) -> Trajectory {
    let pts = curve.points();
    let step = pts.len().div_ceil(MAX_TRAJECTORY_POINTS - 1).max(1);
    let mut points: Vec<[f32; 3]> = pts
        .iter()
        .step_by(step)
        .map(|p| p.map(|c| c as f32).into())
        .collect();
    if !(pts.len() - 1).is_multiple_of(step) {
        points.push(pts[pts.len() - 1].map(|c| c as f32).into());
    }
    Trajectory {
        points,
        radius: 0.0,
    }
}

fn describe(m: &Message) -> String {
    m.to_string()
}

/// Plays one run (see the module doc).
pub async fn play(mut spec: PlaySpec<'_>) -> anyhow::Result<Played> {
    // The assist session first: its WELCOME gives the model's rate, which the bridge then streams at.
    let mut server = Client::connect(spec.server_addr)
        .await
        .context("assist server")?;
    let welcome = server
        .hello(hello(
            "iart-demo",
            spec.patient,
            Mode::Assist,
            spec.model,
            spec.token,
        ))
        .await
        .context("assist server HELLO")?;
    let stream_hz = welcome.rate_hz.round().clamp(1.0, 1000.0) as u16;

    let mut bridge = Client::connect(spec.bridge_addr)
        .await
        .context("haptic bridge")?;
    let baddr = spec.bridge_addr.to_string();
    bridge
        .send(Message::BridgeHello(BridgeHello {
            version: VERSION,
            client: "iart-demo".into(),
            stream_hz,
            token: None,
        }))
        .await
        .context("haptic bridge BRIDGE_HELLO")?;
    let bridge_welcome = loop {
        match bridge.recv().await.context("haptic bridge")? {
            Some(Message::BridgeWelcome(w)) => break w,
            Some(Message::Error(e)) => {
                bail!(
                    "haptic bridge {baddr} refused BRIDGE_HELLO with ERROR {}: {}",
                    e.code,
                    e.message
                )
            }
            Some(Message::DeviceState(_)) => continue,
            Some(other) => bail!(
                "haptic bridge {baddr}: unexpected {} while waiting for BRIDGE_WELCOME",
                describe(&other)
            ),
            None => bail!("haptic bridge {baddr} closed the connection before BRIDGE_WELCOME"),
        }
    };
    bridge
        .send(Message::Trajectory(trajectory(spec.curve)))
        .await
        .context("haptic bridge TRAJECTORY")?;

    let saddr = spec.server_addr.to_string();
    let (mut b_tx, mut b_rx) = bridge.split();
    let (mut s_tx, mut s_rx) = server.split();
    let mut phase = TaskPhase::new(spec.curve, spec.reach_mm);
    let mut assist_on = false;
    let mut last_bridge_send = Instant::now();
    let mut hb = interval(Duration::from_millis(25));
    hb.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let clock = Instant::now();
    let first_deadline = clock + FIRST_STATE_TIMEOUT;
    let mut end: Option<Instant> = None;
    let mut seq: u32 = 0;
    // STATEs sent and not yet answered: (sample without the decision, when sent).
    let mut pending: VecDeque<(Sample, Instant)> = VecDeque::new();
    let mut out = Played {
        samples: Vec::new(),
        welcome,
        bridge_welcome,
        bye_ack: ByeAck {
            samples: 0,
            recording: String::new(),
        },
        laps: 0,
        device_states: 0,
        forwarded: 0,
        server_errors: Vec::new(),
        bridge_errors: Vec::new(),
        assists_sent: 0,
        heartbeats_sent: 0,
    };

    macro_rules! to_bridge {
        ($m:expr, $what:literal) => {{
            b_tx.send($m)
                .await
                .map_err(|e| anyhow!("haptic bridge {baddr}: sending {}: {e}", $what))?;
            last_bridge_send = Instant::now();
        }};
    }

    loop {
        let deadline = end.unwrap_or(first_deadline);
        tokio::select! {
            _ = sleep_until(deadline) => {
                if end.is_none() {
                    bail!(
                        "haptic bridge {baddr} sent no local state within {FIRST_STATE_TIMEOUT:?} of the TRAJECTORY \
                         ({} DEVICE_STATEs received, none with finite features)",
                        out.device_states
                    );
                }
                break;
            }
            _ = hb.tick() => {
                if last_bridge_send.elapsed() >= HEARTBEAT_AFTER {
                    to_bridge!(Message::Heartbeat, "HEARTBEAT");
                    out.heartbeats_sent += 1;
                }
            }
            m = b_rx.next() => {
                let d = match m {
                    Some(Ok(Message::DeviceState(d))) => d,
                    Some(Ok(Message::Error(e))) if e.fatal == 0 => {
                        out.bridge_errors.push(format!("ERROR {}: {}", e.code, e.message));
                        continue;
                    }
                    Some(Ok(Message::Error(e))) => bail!("haptic bridge {baddr}: fatal ERROR {}: {}", e.code, e.message),
                    Some(Ok(other)) => bail!("haptic bridge {baddr}: unexpected {}", describe(&other)),
                    Some(Err(e)) => bail!("haptic bridge {baddr}: {e}"),
                    None => bail!("haptic bridge {baddr} closed the connection"),
                };
                out.device_states += 1;
                let was = phase.tracking();
                let tracking = phase.update(d.pos.map(f64::from).into());
                if tracking != was {
                    to_bridge!(Message::Assist(Assist { on: assist_on as u8, phase: tracking as u8 }), "ASSIST");
                    out.assists_sent += 1;
                }
                let mut features = d.features;
                features[IS_TRACK] = if tracking { 1.0 } else { 0.0 };
                if !is_forwardable(&features) {
                    continue;
                }
                let now = Instant::now();
                if end.is_none() {
                    end = Some(now + Duration::from_secs_f64(spec.seconds));
                }
                let t = now.duration_since(clock).as_secs_f64();
                let label_on = spec.therapist.decide(&LocalState::from_f32(features), t);
                let label = if label_on { 2 } else { 1 };
                let state = State { seq, t, features, pos: d.pos, label };
                s_tx.send(Message::State(state)).await.map_err(|e| anyhow!("assist server {saddr}: sending STATE: {e}"))?;
                pending.push_back((
                    Sample {
                        row: Row::of_state(&state),
                        latency_s: f64::NAN,
                    },
                    now,
                ));
                seq += 1;
                out.forwarded += 1;
            }
            m = s_rx.next() => {
                let m = match m {
                    Some(Ok(m)) => m,
                    Some(Err(e)) => bail!("assist server {saddr}: {e}"),
                    None => bail!("assist server {saddr} closed the connection"),
                };
                if let Some(on) = take_reply(&mut out, &mut pending, m, &saddr)? {
                    assist_on = on;
                    to_bridge!(Message::Assist(Assist { on: on as u8, phase: phase.tracking() as u8 }), "ASSIST");
                    out.assists_sent += 1;
                }
            }
        }
    }

    // Stop: assistance off at once, then BYE and the remaining replies.
    let _ = b_tx
        .send(Message::Assist(Assist {
            on: 0,
            phase: phase.tracking() as u8,
        }))
        .await;
    s_tx.send(Message::Bye)
        .await
        .map_err(|e| anyhow!("assist server {saddr}: sending BYE: {e}"))?;
    let bye_deadline = Instant::now() + BYE_TIMEOUT;
    loop {
        let m = tokio::select! {
            m = s_rx.next() => m,
            _ = sleep_until(bye_deadline) => bail!(
                "assist server {saddr}: no BYE_ACK within {BYE_TIMEOUT:?} ({} STATEs unanswered)", pending.len()
            ),
        };
        let m = match m {
            Some(Ok(m)) => m,
            Some(Err(e)) => bail!("assist server {saddr}: {e}"),
            None => bail!("assist server {saddr} closed the connection before BYE_ACK"),
        };
        if let Message::ByeAck(a) = m {
            out.bye_ack = a;
            break;
        }
        take_reply(&mut out, &mut pending, m, &saddr)?;
    }
    let _ = SinkExt::<Message>::close(&mut b_tx).await;
    out.laps = phase.laps();
    if !pending.is_empty() {
        bail!(
            "assist server {saddr}: BYE_ACK came with {} STATEs unanswered",
            pending.len()
        );
    }
    Ok(out)
}

/// Handles one server message during the run: a DECISION completes the oldest pending sample (returns
/// its `assist`), a non-fatal ERROR drops it, anything else is an error.
fn take_reply(
    out: &mut Played,
    pending: &mut VecDeque<(Sample, Instant)>,
    m: Message,
    saddr: &str,
) -> anyhow::Result<Option<bool>> {
    match m {
        Message::Decision(d) => {
            let (mut s, sent) = pending.pop_front().ok_or_else(|| {
                anyhow!(
                    "assist server {saddr}: DECISION seq {} with no STATE outstanding",
                    d.seq
                )
            })?;
            if s.row.seq != d.seq {
                bail!(
                    "assist server {saddr}: DECISION seq {} answers STATE seq {} (out of order)",
                    d.seq,
                    s.row.seq
                );
            }
            s.latency_s = sent.elapsed().as_secs_f64();
            s.row = s.row.answered_by(&d);
            out.samples.push(s);
            Ok(Some(s.assisted()))
        }
        Message::Error(e) if e.fatal == 0 => {
            if pending.front().is_some_and(|(s, _)| s.row.seq == e.seq) {
                pending.pop_front();
            }
            out.server_errors
                .push(format!("seq {}: ERROR {}: {}", e.seq, e.code, e.message));
            Ok(None)
        }
        Message::Error(e) => bail!(
            "assist server {saddr}: fatal ERROR {}: {}",
            e.code,
            e.message
        ),
        Message::Pong { .. } => Ok(None),
        other => bail!("assist server {saddr}: unexpected {}", describe(&other)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iart_core::V3;

    #[test]
    fn forwardable_features() {
        assert!(is_forwardable(&[
            1.0,
            2.0,
            3.0,
            4.0,
            f32::INFINITY,
            5.0,
            1.0
        ]));
        assert!(is_forwardable(&[1.0, 2.0, 3.0, 4.0, 50.0, 5.0, 0.0]));
        assert!(!is_forwardable(&[f32::NAN; 7]));
        assert!(!is_forwardable(&[
            1.0,
            2.0,
            3.0,
            4.0,
            f32::NEG_INFINITY,
            5.0,
            1.0
        ]));
        assert!(!is_forwardable(&[1.0, 2.0, 3.0, 4.0, 50.0, 5.0, 0.5]));
    }

    #[test]
    fn trajectory_fits_a_frame_and_keeps_both_ends() {
        let long = Curve::from_points(&[V3::zeros(), V3::new(20_000.0, 0.0, 0.0)], 1.0).unwrap();
        let t = trajectory(&long);
        assert!(t.points.len() <= MAX_TRAJECTORY_POINTS);
        assert_eq!(t.points[0], [0.0, 0.0, 0.0]);
        assert_eq!(*t.points.last().unwrap(), [20_000.0, 0.0, 0.0]);
        let short = Curve::from_points(&[V3::zeros(), V3::new(10.0, 0.0, 0.0)], 1.0).unwrap();
        assert_eq!(trajectory(&short).points.len(), short.points().len());
    }
}
