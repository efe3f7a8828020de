//! The simulated patient in closed loop with a real model (an ONNX file run by its inference backend),
//! in simulated time: each frame the model scores the last `window` recorded states, an optional DAgger
//! override rule may press the key against it, and the decision drives the ER force of the next frame
//! interval. Rows follow the server's recording semantics (PROTOCOL.md): row `k` holds state `k`, the
//! model's `p_assist` on the window ending at `k`, the decision, the label and its source.
//!
//! # Decisions
//! - **One frame of latency**: `World::step_with` takes the decision before it computes the new state, so
//!   the decision for state `k` drives frame interval `k + 1` (33 ms at 30 Hz), as a networked server
//!   answering each STATE does.
//! - **Labels**: in [`LoopMode::Assist`] the label is the simulated therapist's shadow key (2 on, 1 off;
//!   no effect); in [`LoopMode::Dagger`] it is the patient's override (2 / 1 when the rule presses the key,
//!   0 otherwise), and an overridden row has source 3. The key is pressed the rule's `delay_s` after
//!   the patient starts wanting it ([`OverrideKey`]), so the model's decision stands for that long.

use iart_core::sim::{OverrideKey, World};
use iart_core::LocalState;

use iart_data::recording::Row;
use iart_model::{ModelError, Policy};

/// Who may overrule the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopMode {
    /// The model decides; the world's therapist labels (shadow key).
    Assist,
    /// The model decides unless the patient's key (its rule, and what the patient has learned so far)
    /// overrides it.
    Dagger(OverrideKey),
}

/// A closed-loop run: the recording rows and, per row, whether the world's therapist would assist.
#[derive(Debug, Clone)]
pub struct LoopRun {
    /// Rows in recording order.
    pub rows: Vec<Row>,
    /// The world's therapist's key per row (the shadow label in every mode).
    pub therapist_on: Vec<bool>,
    /// The patient's override key as it ended the run (dagger mode).
    pub key: Option<OverrideKey>,
}

/// Runs `world` for `seconds` with `policy` deciding (see the module doc).
pub fn run(
    policy: &dyn Policy,
    world: &mut World,
    seconds: f64,
    mode: LoopMode,
) -> Result<LoopRun, ModelError> {
    let meta = policy.meta();
    let (window, thr) = (meta.window, meta.threshold);
    let n = (seconds * world.config().rate_hz).round().max(0.0) as usize;
    let mut rows: Vec<Row> = Vec::with_capacity(n);
    let mut therapist_on = Vec::with_capacity(n);
    let mut buf: Vec<f32> = Vec::with_capacity(window * 7);
    let mut key = match mode {
        LoopMode::Dagger(key) => Some(key),
        LoopMode::Assist => None,
    };
    // Decides for the last row (if any) and returns the assistance for the next interval.
    let mut decide = |rows: &mut Vec<Row>| -> Result<bool, ModelError> {
        let Some(k) = rows.len().checked_sub(1) else {
            return Ok(false);
        };
        let full = rows.len() >= window;
        let p = if full {
            buf.clear();
            for r in &rows[rows.len() - window..] {
                buf.extend_from_slice(&r.features);
            }
            policy.predict(&buf)?[0]
        } else {
            f32::NAN
        };
        let model = full && p > thr;
        let row = &mut rows[k];
        row.p_assist = p;
        let (assist, source, label) = match mode {
            LoopMode::Assist => (model, u8::from(full), row.label),
            LoopMode::Dagger(_) => {
                let state = LocalState::from_f32(row.features);
                match key.as_mut().and_then(|k| k.press(&state, model, row.t)) {
                    Some(on) => (on, 3, if on { 2 } else { 1 }),
                    None => (model, u8::from(full), 0),
                }
            }
        };
        row.assist = u8::from(assist);
        row.source = source;
        row.label = label;
        Ok(assist)
    };
    for _ in 0..n {
        let assist = decide(&mut rows)?;
        let s = world.step_with(Some(assist));
        therapist_on.push(s.label_on);
        rows.push(Row {
            seq: s.seq,
            t: s.t,
            features: s.features,
            pos: s.pos,
            label: if s.label_on { 2 } else { 1 },
            p_assist: f32::NAN,
            assist: 0,
            source: 0,
        });
    }
    decide(&mut rows)?;
    Ok(LoopRun {
        rows,
        therapist_on,
        key,
    })
}
