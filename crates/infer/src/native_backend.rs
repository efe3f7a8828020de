//! The native inference engine: the `iart-lstm-v1` graph (clamp `rc`, normalise, one LSTM layer, sigmoid
//! read-out) computed directly from the ONNX file's own weights on the trainer's packed GEMM microkernels
//! ([`iart_core::kernels`]: AVX-512, AVX2+FMA or portable, chosen at run time). Each time step is one
//! product `[x_t, h_{t−1}] · [Wᵀ; Rᵀ]` over the whole batch against weights packed once at load (of the
//! features some input weight reads), followed by inference's cell step, so a batch of one window costs 30 small products and nothing is allocated
//! after the first call. Hidden units that the recurrent matrix keeps apart (the members of a committee
//! folded into one graph) run as separate small LSTMs whose read-outs add into one logit, so the zero
//! blocks of a block-diagonal `R` cost nothing. tract stays the reference: [`NativePolicy::checked`] scores synthetic windows on
//! both engines and refuses the native one when they disagree by more than [`NATIVE_TOLERANCE`].

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use iart_core::approx::cell_infer_approx;
use iart_core::kernels::{self, Kernel};

use iart_model::{
    self as model, policy_id, window_count, Backend, LstmWeights, ModelError, ModelMeta, Policy,
    WindowStream,
};
use iart_model::{N_FEATURES, RC_INDEX};

/// Windows scored per pass; larger requests are cut into passes of this size.
pub const NATIVE_CHUNK: usize = 64;
/// Largest |Δp| against tract at which the native engine is accepted for a model.
pub const NATIVE_TOLERANCE: f32 = 1e-4;
/// Synthetic windows scored on both engines when a model is loaded.
pub const CHECK_WINDOWS: usize = 128;

/// A model on the native engine.
pub struct NativePolicy {
    path: PathBuf,
    id: String,
    meta: ModelMeta,
    /// The packed weights, shared with the model's [`NativeStream`]s (which do not count as sessions
    /// sharing the policy).
    engine: Arc<Engine>,
    /// Buffers of finished passes, reused by the next (one per concurrent caller).
    scratch: Mutex<Vec<Scratch>>,
}

impl std::fmt::Debug for NativePolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NativePolicy")
            .field("path", &self.path)
            .field("id", &self.id)
            .field("kernel", &self.engine.kernel)
            .finish_non_exhaustive()
    }
}

/// What a forward pass reads: the kernel, the packed blocks and the input transform.
struct Engine {
    kernel: Kernel,
    /// The features some input weight reads, in order: the product skips the others (a model trained
    /// on `e, v, is_track` multiplies 3 inputs, not 7).
    inputs: Vec<usize>,
    /// Independent groups of hidden units (one for a dense model; one per member for a committee).
    blocks: Vec<Block>,
    b_out: f32,
    /// Per-feature upper clamp (`rc_max` for `rc`, `f32::MAX` elsewhere), mean and std.
    clamp: [f32; N_FEATURES],
    mean: [f32; N_FEATURES],
    std: [f32; N_FEATURES],
    /// Samples per window.
    window: usize,
    /// Largest block's hidden size.
    widest: usize,
    /// Buffers of finished streamed steps, reused by the next (one per concurrent stream).
    lanes: Mutex<Vec<LaneScratch>>,
}

impl Engine {
    /// `raw` (`[ex, ey, ez, e, rc, v, is_track]`) clamped and normalised into `out`, as the graph does.
    fn normalise(&self, raw: &[f32], out: &mut [f32]) {
        for f in 0..N_FEATURES {
            out[f] = (raw[f].min(self.clamp[f]) - self.mean[f]) / self.std[f];
        }
    }

    /// Writes the features of normalised sample `xn` that the model reads ([`Engine::inputs`]) to the
    /// front of `row`.
    fn gather(&self, xn: &[f32], row: &mut [f32]) {
        for (d, &f) in row.iter_mut().zip(&self.inputs) {
            *d = xn[f];
        }
    }

    /// One time step of `block` for `rows` rows: `a` holds each row's `[x_t, h_{t−1}]` (`rows × (n + h)`,
    /// the `n` features the model reads), and the new hidden states replace the old ones in place;
    /// `cell` the previous cells (ignored when `fresh`: zeros), which the new ones replace; `gates` is
    /// the product's buffer.
    fn step(
        &self,
        block: &Block,
        rows: usize,
        a: &mut [f32],
        gates: &mut [f32],
        cell: &mut [f32],
        fresh: bool,
    ) {
        let h = block.h;
        let n = self.inputs.len();
        let (k, g4) = (n + h, 4 * h);
        kernels::gemm_packed_with(
            self.kernel,
            rows,
            k,
            g4,
            a,
            k,
            1,
            8 * k,
            &block.packed,
            false,
            gates,
            g4,
        );
        cell_infer_approx(
            self.kernel,
            &mut gates[..rows * g4],
            &block.bias,
            &mut cell[..rows * h],
            fresh,
            &mut a[n..rows * k],
            k,
            h,
        );
    }
}

/// P(assist) from the summed logit.
fn probability(z: f32) -> f32 {
    1.0 / (1.0 + (-z).exp())
}

/// A group of hidden units whose recurrence never reads a unit outside the group: an LSTM of its own,
/// whose read-out adds into the shared logit. A committee folded into one graph (block-diagonal `R`)
/// splits into its members, so the engine does none of the zero blocks' arithmetic.
struct Block {
    /// Hidden size of the group.
    h: usize,
    /// `[Wᵀ; Rᵀ]` (`(n + h) × 4h`, the `n` columns of `W` the model reads) of the group, packed by
    /// [`kernels::pack_panels`].
    packed: Vec<f32>,
    /// `Wb + Rb` of the group (`4h`).
    bias: Vec<f32>,
    /// The group's read-out weights (`h`).
    w_out: Vec<f32>,
}

/// The groups of hidden units that `R` connects (union-find over its non-zero entries), each sorted,
/// in the order of their smallest unit.
fn unit_groups(weights: &LstmWeights) -> Vec<Vec<usize>> {
    fn root(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let h = weights.hidden;
    let mut parent: Vec<usize> = (0..h).collect();
    for row in 0..4 * h {
        let j = row % h;
        for k in 0..h {
            if weights.r[row * h + k] != 0.0 {
                let (a, b) = (root(&mut parent, j), root(&mut parent, k));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut slot = vec![usize::MAX; h];
    for j in 0..h {
        let r = root(&mut parent, j);
        if slot[r] == usize::MAX {
            slot[r] = groups.len();
            groups.push(Vec::new());
        }
        groups[slot[r]].push(j);
    }
    groups
}

impl Block {
    /// This block's term of the logit for one row's hidden state `hj`.
    fn readout(&self, hj: &[f32]) -> f32 {
        hj.iter().zip(&self.w_out).map(|(a, w)| a * w).sum::<f32>()
    }

    fn new(weights: &LstmWeights, units: &[usize], inputs: &[usize]) -> Self {
        let (hh, ni, hb) = (weights.hidden, weights.input, units.len());
        let (n, g4) = (inputs.len(), 4 * hb);
        let k = n + hb;
        // Column nn = g·h + a is gate g of local unit a, read from row g·H + units[a] of W, R and the
        // biases: S[kk][nn] is W's column inputs[kk] for kk < n and R's column units[kk − n] after, so
        // [x, h] · S is every gate of the group at once.
        let mut stacked = vec![0.0f32; k * g4];
        let mut bias = vec![0.0f32; g4];
        for g in 0..4 {
            for (a, &u) in units.iter().enumerate() {
                let (nn, row) = (g * hb + a, g * hh + u);
                for (kk, &f) in inputs.iter().enumerate() {
                    stacked[kk * g4 + nn] = weights.w[row * ni + f];
                }
                for (b, &v) in units.iter().enumerate() {
                    stacked[(n + b) * g4 + nn] = weights.r[row * hh + v];
                }
                bias[nn] = weights.b[row] + weights.b[4 * hh + row];
            }
        }
        let mut packed = vec![0.0f32; kernels::packed_len(k, g4)];
        kernels::pack_panels(&stacked, k, g4, g4, 1, &mut packed);
        Block {
            h: hb,
            packed,
            bias,
            w_out: units.iter().map(|&u| weights.w_out[u]).collect(),
        }
    }
}

/// One pass's buffers for up to [`NATIVE_CHUNK`] windows.
struct Scratch {
    /// `[T, B, 7]`: the normalised samples.
    xn: Vec<f32>,
    /// `[B]`: the logit, summed over the blocks.
    z: Vec<f32>,
    /// `[B, n + h]`: this step's normalised sample (the `n` features the model reads), then the
    /// hidden state, which the step replaces in place.
    a: Vec<f32>,

    /// `[B, 4H]` gate pre-activations.
    gates: Vec<f32>,
    /// Cell state `[B, H]`, updated in place.
    cell: Vec<f32>,
}

impl Scratch {
    fn new(h: usize, window: usize) -> Self {
        let b = NATIVE_CHUNK;
        Scratch {
            xn: vec![0.0; window * b * N_FEATURES],
            z: vec![0.0; b],
            a: vec![0.0; b * (N_FEATURES + h)],
            gates: vec![0.0; b * 4 * h],
            cell: vec![0.0; b * h],
        }
    }
}

/// How two engines agree on the same windows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Agreement {
    /// Windows compared.
    pub windows: usize,
    /// Largest |p₁ − p₂|.
    pub max_abs_diff: f32,
    /// Windows on which the two decide differently at the model's threshold.
    pub decision_flips: usize,
}

/// Scores `windows` on both policies and compares them (`reference` decides what a flip is).
pub fn agreement(
    candidate: &dyn Policy,
    reference: &dyn Policy,
    windows: &[f32],
) -> Result<Agreement, ModelError> {
    let a = candidate.predict(windows)?;
    let b = reference.predict(windows)?;
    let thr = reference.meta().threshold;
    let mut out = Agreement {
        windows: b.len(),
        max_abs_diff: 0.0,
        decision_flips: 0,
    };
    for (p, q) in a.iter().zip(&b) {
        let d = (p - q).abs();
        // NaN on either side is the largest possible disagreement.
        out.max_abs_diff = if d.is_nan() {
            f32::INFINITY
        } else {
            out.max_abs_diff.max(d)
        };
        if (*p > thr) != (*q > thr) {
            out.decision_flips += 1;
        }
    }
    Ok(out)
}

impl NativePolicy {
    /// Reads and validates `path` for the native engine on the CPU's fastest kernel.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        Self::from_bytes(path, &model::read_file(path)?, kernels::kernel())
    }

    /// As [`NativePolicy::load`] for the bytes of an ONNX file, on `kernel` (panics if the CPU cannot run it).
    pub fn from_bytes(path: &Path, bytes: &[u8], kernel: Kernel) -> Result<Self, ModelError> {
        let (_, meta, weights) = model::parse(path, bytes)?;
        Ok(Self::from_parts(
            path,
            policy_id(path, bytes),
            &weights,
            meta,
            kernel,
        ))
    }

    /// The engine for already-validated weights (the reader checks sizes and finiteness).
    pub fn from_parts(
        path: &Path,
        id: String,
        weights: &LstmWeights,
        meta: ModelMeta,
        kernel: Kernel,
    ) -> Self {
        assert!(
            kernel.supported(),
            "this CPU cannot run the {kernel} kernel"
        );
        assert_eq!(
            weights.input, N_FEATURES,
            "native engine: weights.input must be 7"
        );
        // A feature no input weight reads adds exact zeros to every gate: leave it out of the product.
        let inputs: Vec<usize> = (0..N_FEATURES)
            .filter(|&f| weights.w.chunks_exact(N_FEATURES).any(|row| row[f] != 0.0))
            .collect();
        let blocks: Vec<Block> = unit_groups(weights)
            .iter()
            .map(|units| Block::new(weights, units, &inputs))
            .collect();
        let widest = blocks.iter().map(|b| b.h).max().unwrap_or(1);
        let mut clamp = [f32::MAX; N_FEATURES];
        clamp[RC_INDEX] = meta.rc_max;
        let engine = Arc::new(Engine {
            kernel,
            inputs,
            blocks,
            b_out: weights.b_out,
            clamp,
            mean: meta.mean,
            std: meta.std,
            window: meta.window,
            widest,
            lanes: Mutex::new(Vec::new()),
        });
        NativePolicy {
            path: path.to_path_buf(),
            id,
            meta,
            engine,
            scratch: Mutex::new(Vec::new()),
        }
    }

    /// The features the engine multiplies (those some input weight reads), in order.
    pub fn inputs(&self) -> &[usize] {
        &self.engine.inputs
    }

    /// Hidden sizes of the independent groups the engine runs (one entry for a dense model).
    pub fn block_sizes(&self) -> Vec<usize> {
        self.engine.blocks.iter().map(|b| b.h).collect()
    }

    /// The kernel its products run on.
    pub fn kernel(&self) -> Kernel {
        self.engine.kernel
    }

    /// `Ok(agreement)` when this engine agrees with `reference` (the same file on tract) to within
    /// [`NATIVE_TOLERANCE`] on [`CHECK_WINDOWS`] synthetic windows; otherwise [`ModelError::Disagrees`].
    pub fn checked(&self, reference: &dyn Policy) -> Result<Agreement, ModelError> {
        let windows = iart_model::synthetic_windows(CHECK_WINDOWS, self.meta.window, 0x1a27);
        let a = agreement(self, reference, &windows)?;
        if a.max_abs_diff <= NATIVE_TOLERANCE {
            Ok(a)
        } else {
            Err(ModelError::Disagrees {
                path: self.path.clone(),
                max_abs_diff: a.max_abs_diff,
                flips: a.decision_flips,
                windows: a.windows,
            })
        }
    }

    /// Scores `b ≤ NATIVE_CHUNK` windows (`b × T × 7` raw floats) into `out`.
    fn pass(&self, s: &mut Scratch, windows: &[f32], b: usize, out: &mut Vec<f32>) {
        let win = self.meta.window * N_FEATURES;
        for t in 0..self.meta.window {
            for j in 0..b {
                let src = &windows[j * win + t * N_FEATURES..j * win + (t + 1) * N_FEATURES];
                let dst = &mut s.xn[(t * b + j) * N_FEATURES..(t * b + j + 1) * N_FEATURES];
                self.engine.normalise(src, dst);
            }
        }
        s.z[..b].fill(self.engine.b_out);
        for block in &self.engine.blocks {
            self.run_block(block, s, b);
        }
        out.extend(s.z[..b].iter().map(|&z| probability(z)));
    }

    /// Runs one block over the normalised windows in `s.xn` and adds its read-out to `s.z`.
    fn run_block(&self, block: &Block, s: &mut Scratch, b: usize) {
        let h = block.h;
        let n = self.engine.inputs.len();
        let k = n + h;
        for t in 0..self.meta.window {
            for j in 0..b {
                let row = &mut s.a[j * k..(j + 1) * k];
                self.engine.gather(
                    &s.xn[(t * b + j) * N_FEATURES..(t * b + j + 1) * N_FEATURES],
                    row,
                );
                if t == 0 {
                    row[n..].fill(0.0);
                }
            }
            self.engine
                .step(block, b, &mut s.a, &mut s.gates, &mut s.cell, t == 0);
        }
        for (j, z) in s.z[..b].iter_mut().enumerate() {
            *z += block.readout(&s.a[j * k + n..j * k + k]);
        }
    }
}

/// One block's recurrent state in a [`NativeStream`]: a row per lane.
struct LaneState {
    /// `[T, n + h]`: each lane's row of the product, the sample (the `n` features the model reads)
    /// and then the lane's hidden state, which each step replaces in place.
    a: Vec<f32>,
    /// `[T, h]` cell states.
    cell: Vec<f32>,
}

/// The buffer of one streamed step, shared by every stream of the model (only the recurrent state
/// is a session's own, so that many sessions' state stays small).
struct LaneScratch {
    /// `[T, 4h]` gate pre-activations.
    gates: Vec<f32>,
}

impl LaneScratch {
    fn new(engine: &Engine) -> Self {
        let (t, h) = (engine.window, engine.widest);
        LaneScratch {
            gates: vec![0.0; t * 4 * h],
        }
    }
}

/// A session's windows on the native engine, advanced one sample at a time: `T` lanes, lane `l`
/// holding the LSTM state of the window that started at the last sample `s ≡ l (mod T)`, all advanced
/// by each new sample as one `T`-row product. A window's lane starts from zero and reads the same
/// samples in the same order as [`Policy::predict`] would, so the probabilities are the same bit for
/// bit, at the arithmetic of recomputing the window and the cost per row of a `T`-window batch. The
/// session keeps only the lanes' rows (sample and hidden state) and cells; the gates' buffer is the model's.
pub struct NativeStream {
    engine: Arc<Engine>,
    /// Samples pushed so far.
    pushed: usize,
    blocks: Vec<LaneState>,
}

impl NativeStream {
    /// Feeds one raw sample (`[ex, ey, ez, e, rc, v, is_track]`); once `T` samples are in, returns
    /// P(assist) for the window of the last `T`.
    pub fn push(&mut self, sample: &[f32; N_FEATURES]) -> Option<f32> {
        let p = &*self.engine;
        let t_len = p.window;
        let mut xn = [0.0f32; N_FEATURES];
        p.normalise(sample, &mut xn);
        let n = p.inputs.len();
        let mut xu = [0.0f32; N_FEATURES];
        p.gather(&xn, &mut xu);
        let t = self.pushed;
        // The lane whose window starts with this sample, and the one whose window it completes.
        let (start, done) = (t % t_len, (t + 1) % t_len);
        let taken = p.lanes.lock().ok().and_then(|mut v| v.pop());
        let mut sc = taken.unwrap_or_else(|| LaneScratch::new(p));
        for (block, st) in p.blocks.iter().zip(&mut self.blocks) {
            let h = block.h;
            let k = n + h;
            // The starting lane begins from zero hidden and cell states (as `predict` at t = 0).
            st.a[start * k + n..(start + 1) * k].fill(0.0);
            st.cell[start * h..(start + 1) * h].fill(0.0);
            for row in st.a.chunks_exact_mut(k) {
                row[..n].copy_from_slice(&xu[..n]);
            }
            p.step(block, t_len, &mut st.a, &mut sc.gates, &mut st.cell, false);
        }
        if let Ok(mut v) = p.lanes.lock() {
            v.push(sc);
        }
        self.pushed += 1;
        if self.pushed < t_len {
            return None;
        }
        let mut z = p.b_out;
        for (block, st) in p.blocks.iter().zip(&self.blocks) {
            let k = n + block.h;
            z += block.readout(&st.a[done * k + n..(done + 1) * k]);
        }
        Some(probability(z))
    }

    /// Samples pushed since the stream began.
    pub fn pushed(&self) -> usize {
        self.pushed
    }
}

impl NativePolicy {
    /// A stream of windows over this model (see [`NativeStream`]); allocates its `T`-lane state once.
    pub fn window_stream(&self) -> NativeStream {
        let t_len = self.meta.window;
        NativeStream {
            engine: self.engine.clone(),
            pushed: 0,
            blocks: self
                .engine
                .blocks
                .iter()
                .map(|block| LaneState {
                    a: vec![0.0; t_len * (self.engine.inputs.len() + block.h)],
                    cell: vec![0.0; t_len * block.h],
                })
                .collect(),
        }
    }
}

impl WindowStream for NativeStream {
    fn push(&mut self, sample: &[f32; N_FEATURES]) -> Option<f32> {
        NativeStream::push(self, sample)
    }
}

impl Policy for NativePolicy {
    fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    fn stream(self: Arc<Self>) -> Option<Box<dyn WindowStream>> {
        Some(Box::new(self.window_stream()))
    }

    fn id(&self) -> &str {
        &self.id
    }

    fn backend(&self) -> Backend {
        Backend::Native
    }

    fn predict(&self, windows: &[f32]) -> Result<Vec<f32>, ModelError> {
        let n = window_count(&self.path, &self.meta, windows)?;
        let mut out = Vec::with_capacity(n);
        if n == 0 {
            return Ok(out);
        }
        let taken = self.scratch.lock().ok().and_then(|mut v| v.pop());
        let mut s = taken.unwrap_or_else(|| Scratch::new(self.engine.widest, self.meta.window));
        let win = self.meta.window_len();
        for chunk in windows.chunks(NATIVE_CHUNK * win) {
            self.pass(&mut s, chunk, chunk.len() / win, &mut out);
        }
        if let Ok(mut v) = self.scratch.lock() {
            v.push(s);
        }
        Ok(out)
    }
}
