//! The hand-written LSTM kernels of the trainer: a batched forward pass that keeps every activation, its
//! exact backward pass (BPTT), the weighted-MSE loss on a sigmoid read-out (at the last step, and
//! optionally at earlier ones too: [`StepTargets`]), Keras-style initialisation and Adam. Pure: values
//! in, values out, all buffers preallocated in a [`Workspace`] so a training step allocates nothing. The
//! maths is ONNX's LSTM (gate order i, o, f, c; default sigmoid/tanh/tanh) followed by
//! `p = σ(h_T · w_out + b_out)`, so trained parameters export to `iart_model` unchanged.
//!
//! # Layout
//! One flat parameter vector ([`Dims::n_params`]) holds, in order: `W [4H, I]`, `R [4H, H]`, `b [4H]`,
//! `w_out [H]`, `b_out`. The trainer keeps a single bias `b = Wb + Rb` (as Keras does); exporting writes
//! `Wb = b`, `Rb = 0`. Because `Wb` and `Rb` enter every gate only through their sum, `∂L/∂Wb = ∂L/∂Rb =
//! ∂L/∂b` — [`Grads::wb_rb`] documents this for callers that want the ONNX-shaped gradient.
//!
//! Activations are stored time-major `[T, B, ·]` (row `t·B + j`), so one time step is a contiguous
//! `[B, ·]` matrix and the GEMMs run on whole batches: `G = X·Wᵀ` once for all T·B rows, then per step
//! `G_t += H_{t−1}·Rᵀ`; backwards `dH_{t−1} = dG_t·R` per step and `dW = dGᵀ·X`, `dR = dG_{1..}ᵀ·H_{..T−1}`
//! once per batch. Every product runs on a packed microkernel of [`kernels`] (AVX-512, AVX2+FMA or
//! portable, whichever [`kernels::kernel`] picks for the CPU) with operands packed once per batch into
//! workspace buffers, so a step allocates nothing on any CPU. [`Workspace::with_kernel`] with `None`
//! runs the products on `matrixmultiply::sgemm` instead, the reference the tests compare against (it
//! allocates a packing buffer per call).
//!
//! # Loss
//! For a batch with targets `y_j`, weights `w_j ≥ 0` and `S = Σ_batch w_j`:
//! `L = Σ_j w_j (p_j − y_j)² / S`. With all weights 1 this is the plain MSE of Keras/PyTorch; with DAgger's
//! β-weighted override windows a window of weight β counts as β ordinary ones (Keras' `sample_weight`
//! divides by the batch size instead; dividing by `S` keeps the step size independent of β). Callers that
//! split one batch over workers pass the whole batch's `1/S` to every part and add the parts.

use rand::Rng;

use iart_core::approx::cell_forward_approx;
use iart_core::kernels::{self, Kernel};
use iart_core::{fastmath, multiversion};

/// Network dimensions: hidden size H, input size I, sequence length T.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// LSTM units H.
    pub hidden: usize,
    /// Features per sample I.
    pub input: usize,
    /// Samples per window T.
    pub steps: usize,
}

impl Dims {
    /// Length of the flat parameter (and gradient) vector.
    pub fn n_params(&self) -> usize {
        let (h, i) = (self.hidden, self.input);
        4 * h * i + 4 * h * h + 4 * h + h + 1
    }
    /// Offset of `W [4H, I]`.
    pub fn off_w(&self) -> usize {
        0
    }
    /// Offset of `R [4H, H]`.
    pub fn off_r(&self) -> usize {
        4 * self.hidden * self.input
    }
    /// Offset of the combined bias `b [4H]`.
    pub fn off_b(&self) -> usize {
        self.off_r() + 4 * self.hidden * self.hidden
    }
    /// Offset of `w_out [H]`.
    pub fn off_w_out(&self) -> usize {
        self.off_b() + 4 * self.hidden
    }
    /// Offset of `b_out`.
    pub fn off_b_out(&self) -> usize {
        self.off_w_out() + self.hidden
    }
}

/// Named views of a flat parameter or gradient vector.
#[derive(Debug, Clone, Copy)]
pub struct Grads<'a> {
    /// `[4H, I]`.
    pub w: &'a [f32],
    /// `[4H, H]`.
    pub r: &'a [f32],
    /// `[4H]`: the gradient of the combined bias, which is also the gradient of ONNX's `Wb` and of `Rb`.
    pub b: &'a [f32],
    /// `[H]`.
    pub w_out: &'a [f32],
    /// Scalar.
    pub b_out: f32,
}

impl<'a> Grads<'a> {
    /// Splits `flat` (length [`Dims::n_params`]) into its tensors.
    pub fn of(d: Dims, flat: &'a [f32]) -> Self {
        assert_eq!(flat.len(), d.n_params(), "parameter vector length");
        Grads {
            w: &flat[d.off_w()..d.off_r()],
            r: &flat[d.off_r()..d.off_b()],
            b: &flat[d.off_b()..d.off_w_out()],
            w_out: &flat[d.off_w_out()..d.off_b_out()],
            b_out: flat[d.off_b_out()],
        }
    }

    /// The ONNX-shaped bias gradient `[8H] = ∂L/∂Wb ++ ∂L/∂Rb`; both halves equal `∂L/∂b` because the two
    /// biases are only ever added together.
    pub fn wb_rb(&self) -> Vec<f32> {
        let mut v = self.b.to_vec();
        v.extend_from_slice(self.b);
        v
    }
}

/// Every buffer one forward + backward pass over up to `cap` windows needs; reused across steps.
#[derive(Debug, Clone)]
pub struct Workspace {
    dims: Dims,
    cap: usize,
    /// Inputs `[T, B, I]`, filled by the caller ([`Workspace::load`]).
    x: Vec<f32>,
    /// Activated gates `[T, B, 4H]` (i, o, f as sigmoids, c̃ as tanh).
    gates: Vec<f32>,
    /// Cell states `[T, B, H]`.
    cell: Vec<f32>,
    /// tanh of the cell states `[T, B, H]`.
    tcell: Vec<f32>,
    /// Hidden states `[T, B, H]`.
    hid: Vec<f32>,
    /// Outputs `[B]`.
    prob: Vec<f32>,
    /// Gate pre-activation gradients `[T, B, 4H]`.
    dgates: Vec<f32>,
    /// Gradient w.r.t. the current hidden state `[B, H]`.
    dh: Vec<f32>,
    /// Gradient w.r.t. the current cell state `[B, H]`.
    dc: Vec<f32>,
    /// The packed-GEMM kernel for every product, or `None` for `matrixmultiply`.
    kernel: Option<Kernel>,
    /// `Rᵀ` (`[H, 4H]`) packed for the forward recurrent product.
    r_fwd: Vec<f32>,
    /// `R` (`[4H, H]`) packed for the backward recurrent product.
    r_bwd: Vec<f32>,
    /// `Wᵀ` (`[I, 4H]`) packed for the input product.
    w_fwd: Vec<f32>,
    /// `dGᵀ` (`[4H, T·B]`) packed into 8-row panels for `dW` and `dR`.
    dg_packed: Vec<f32>,
    /// `X` (`[T·B, I]`) packed for `dW`, then `H_{0..T−1}` (`[(T−1)·B, H]`) for `dR`.
    rows_packed: Vec<f32>,
}

impl Workspace {
    /// Buffers for batches of at most `cap` windows, multiplying on the packed kernel
    /// [`kernels::kernel`] chooses for this CPU.
    pub fn new(dims: Dims, cap: usize) -> Self {
        Workspace::with_kernel(dims, cap, Some(kernels::kernel()))
    }

    /// As [`Workspace::new`], but on packed kernel `kernel`, or with `None` on `matrixmultiply` (the
    /// reference path tests and benches compare the kernels with). Panics if the CPU cannot run `kernel`.
    pub fn with_kernel(dims: Dims, cap: usize, kernel: Option<Kernel>) -> Self {
        let (h, i, t) = (dims.hidden, dims.input, dims.steps);
        assert!(
            h > 0 && i > 0 && t > 0 && cap > 0,
            "empty dimensions {dims:?}, cap {cap}"
        );
        if let Some(k) = kernel {
            assert!(k.supported(), "this CPU cannot run the {k} kernel");
        }
        // The packing buffers are only needed by the packed kernels.
        let packing = |len: usize| vec![0.0; if kernel.is_some() { len } else { 0 }];
        Workspace {
            dims,
            cap,
            x: vec![0.0; t * cap * i],
            gates: vec![0.0; t * cap * 4 * h],
            cell: vec![0.0; t * cap * h],
            tcell: vec![0.0; t * cap * h],
            hid: vec![0.0; t * cap * h],
            prob: vec![0.0; cap],
            dgates: vec![0.0; t * cap * 4 * h],
            dh: vec![0.0; cap * h],
            dc: vec![0.0; cap * h],
            kernel,
            r_fwd: packing(kernels::packed_len(h, 4 * h)),
            r_bwd: packing(kernels::packed_len(4 * h, h)),
            w_fwd: packing(kernels::packed_len(i, 4 * h)),
            dg_packed: packing(kernels::a_packed_len(4 * h, t * cap)),
            rows_packed: packing(kernels::packed_len(t * cap, h.max(i))),
        }
    }

    /// The packed kernel this workspace multiplies on (`None`: `matrixmultiply`).
    pub fn kernel(&self) -> Option<Kernel> {
        self.kernel
    }

    /// The dimensions this workspace was made for.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Largest batch it holds.
    pub fn capacity(&self) -> usize {
        self.cap
    }

    /// Gathers the windows `idx` of `windows` (`n × T × I`, sample-major, already normalised) into the
    /// time-major input buffer; the batch size is `idx.len()`.
    pub fn load(&mut self, windows: &[f32], idx: &[usize]) {
        let (t_len, i_len) = (self.dims.steps, self.dims.input);
        let b = idx.len();
        assert!(
            b <= self.cap,
            "batch {b} exceeds workspace capacity {}",
            self.cap
        );
        let wl = t_len * i_len;
        for (j, &n) in idx.iter().enumerate() {
            let src = &windows[n * wl..(n + 1) * wl];
            for t in 0..t_len {
                let dst = (t * b + j) * i_len;
                self.x[dst..dst + i_len].copy_from_slice(&src[t * i_len..(t + 1) * i_len]);
            }
        }
    }

    /// Applies `rot(j)` (a 3 × 3 matrix, row-major) to features 0..3 of every step of loaded window `j`
    /// (`j < batch`): the rotation augmentation of [`super::augment`].
    pub fn rotate_loaded(&mut self, batch: usize, mut rot: impl FnMut(usize) -> [[f32; 3]; 3]) {
        let i_len = self.dims.input;
        assert!(i_len >= 3 && batch <= self.cap);
        for j in 0..batch {
            let r = rot(j);
            for t in 0..self.dims.steps {
                let o = (t * batch + j) * i_len;
                let v = [self.x[o], self.x[o + 1], self.x[o + 2]];
                for (a, row) in r.iter().enumerate() {
                    self.x[o + a] = row[0] * v[0] + row[1] * v[1] + row[2] * v[2];
                }
            }
        }
    }

    /// Outputs of the last [`forward`] (`batch` values).
    pub fn probs(&self, batch: usize) -> &[f32] {
        &self.prob[..batch]
    }
}

/// `C = α·A·B + β·C` for row/column-strided matrices, bounds-checked, then `matrixmultiply::sgemm`.
#[allow(clippy::too_many_arguments)]
fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    rsa: usize,
    csa: usize,
    b: &[f32],
    rsb: usize,
    csb: usize,
    beta: f32,
    c: &mut [f32],
    rsc: usize,
    csc: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    let last = |rows: usize, cols: usize, rs: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs;
    assert!(
        k == 0 || last(m, k, rsa, csa) < a.len(),
        "gemm: A out of bounds"
    );
    assert!(
        k == 0 || last(k, n, rsb, csb) < b.len(),
        "gemm: B out of bounds"
    );
    assert!(last(m, n, rsc, csc) < c.len(), "gemm: C out of bounds");
    // SAFETY: the asserts above keep every element sgemm reads or writes inside the three slices, and `c`
    // is borrowed mutably so it cannot alias `a` or `b`.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa as isize,
            csa as isize,
            b.as_ptr(),
            rsb as isize,
            csb as isize,
            beta,
            c.as_mut_ptr(),
            rsc as isize,
            csc as isize,
        );
    }
}

/// Forward pass over the `batch` windows loaded in `ws`; keeps every activation for [`backward`] and
/// returns the `batch` outputs `p = σ(h_T·w_out + b_out)`.
pub fn forward<'w>(params: &[f32], ws: &'w mut Workspace, batch: usize) -> &'w [f32] {
    let d = ws.dims;
    let (h, i_len, t_len) = (d.hidden, d.input, d.steps);
    let g4 = 4 * h;
    assert!(
        batch > 0 && batch <= ws.cap,
        "batch {batch} outside 1..={}",
        ws.cap
    );
    let p = Grads::of(d, params);
    let b = batch;
    let rows = t_len * b;
    // The cell step's fast path follows the workspace's kernel (the process's one for matrixmultiply).
    let cell_kernel = ws.kernel.unwrap_or_else(kernels::kernel);
    // G = X·Wᵀ for every (t, j) at once.
    if let Some(kern) = ws.kernel {
        kernels::pack_panels(p.w, i_len, g4, 1, i_len, &mut ws.w_fwd);
        kernels::gemm_packed_with(
            kern,
            rows,
            i_len,
            g4,
            &ws.x,
            i_len,
            1,
            8 * i_len,
            &ws.w_fwd,
            false,
            &mut ws.gates,
            g4,
        );
    } else {
        gemm(
            rows,
            i_len,
            g4,
            &ws.x,
            i_len,
            1,
            p.w,
            1,
            i_len,
            0.0,
            &mut ws.gates,
            g4,
            1,
        );
    }
    if ws.kernel.is_some() && t_len > 1 {
        // B[kk][nn] = Rᵀ[kk][nn] = R[nn][kk]
        kernels::pack_panels(p.r, h, g4, 1, h, &mut ws.r_fwd);
    }
    for t in 0..t_len {
        let gt = &mut ws.gates[t * b * g4..(t + 1) * b * g4];
        if t > 0 {
            // G_t += H_{t−1}·Rᵀ
            let hp = &ws.hid[(t - 1) * b * h..t * b * h];
            if let Some(kern) = ws.kernel {
                kernels::gemm_packed_with(kern, b, h, g4, hp, h, 1, 8 * h, &ws.r_fwd, true, gt, g4);
            } else {
                gemm(b, h, g4, hp, h, 1, p.r, 1, h, 1.0, gt, g4, 1);
            }
        }
        let (c_prev_all, c_rest) = ws.cell.split_at_mut(t * b * h);
        let c_prev = (t > 0).then(|| &c_prev_all[(t - 1) * b * h..]);
        let ct = &mut c_rest[..b * h];
        let tct = &mut ws.tcell[t * b * h..(t + 1) * b * h];
        let ht = &mut ws.hid[t * b * h..(t + 1) * b * h];
        cell_forward_approx(cell_kernel, gt, p.b, c_prev, ct, tct, ht, h);
    }
    let last = &ws.hid[(t_len - 1) * b * h..t_len * b * h];
    for j in 0..b {
        ws.prob[j] = read_out(&last[j * h..(j + 1) * h], &p);
    }
    &ws.prob[..b]
}

/// The read-out of one hidden state `hj`: `σ(hj·w_out + b_out)`.
fn read_out(hj: &[f32], p: &Grads<'_>) -> f32 {
    let z: f32 = hj.iter().zip(p.w_out).map(|(a, w)| a * w).sum::<f32>() + p.b_out;
    fastmath::sigmoid(z)
}

/// The weighted squared error `wj (pj − y)² · inv_wsum` of the read-out `pj` of `hj`: returns it and adds
/// its gradient to `gw_out`, `gb_out` and `dh` (`dL/dhj`).
#[allow(clippy::too_many_arguments)]
fn read_out_backward(
    pj: f32,
    y: f32,
    wj: f32,
    inv_wsum: f32,
    hj: &[f32],
    w_out: &[f32],
    gw_out: &mut [f32],
    gb_out: &mut f32,
    dh: &mut [f32],
) -> f64 {
    let err = pj - y;
    // dL/dz = 2 wj (p − y) / S · p (1 − p).
    let dz = 2.0 * wj * err * inv_wsum * pj * (1.0 - pj);
    *gb_out += dz;
    for (g, hk) in gw_out.iter_mut().zip(hj) {
        *g += dz * hk;
    }
    for (d, w) in dh.iter_mut().zip(w_out) {
        *d += dz * w;
    }
    (wj * err * err * inv_wsum) as f64
}

/// Targets for the read-out at the steps before a window's last ([`backward`]'s step loss).
#[derive(Debug, Clone, Copy)]
pub struct StepTargets<'a> {
    /// The first step (0-based) whose output is fitted; the steps `from..T−1` are.
    pub from: usize,
    /// `[B, T]`: the target of each window's row at each step; NaN where there is none.
    pub y: &'a [f32],
}

/// Backward pass after [`forward`] on the same workspace and batch: writes the gradient of this part's
/// contribution `Σ_j w_j (p_j − y_j)² · inv_wsum` into `grad` (overwriting it; layout of [`Dims`]) and returns
/// that contribution. `inv_wsum` is `1 / Σ w` over the *whole* batch (see the module doc). With `steps`,
/// the read-out is also fitted at every step `t` in `steps.from..T−1` that has a target:
/// `+ Σ_{j,t} w_j (σ(h_{j,t}·w_out + b_out) − y_{j,t})² · inv_wsum`, the same loss as at the last step.
#[allow(clippy::too_many_arguments)]
pub fn backward(
    params: &[f32],
    ws: &mut Workspace,
    batch: usize,
    targets: &[f32],
    weights: &[f32],
    inv_wsum: f32,
    steps: Option<StepTargets<'_>>,
    grad: &mut [f32],
) -> f64 {
    let d = ws.dims;
    let (h, i_len, t_len) = (d.hidden, d.input, d.steps);
    let g4 = 4 * h;
    let b = batch;
    assert!(
        b > 0 && b <= ws.cap && targets.len() == b && weights.len() == b,
        "batch / targets / weights"
    );
    assert_eq!(grad.len(), d.n_params(), "gradient vector length");
    if let Some(st) = steps {
        assert_eq!(st.y.len(), b * t_len, "step targets are [B, T]");
    }
    let p = Grads::of(d, params);
    let (off_w, off_r, off_b, off_wo, off_bo) = (
        d.off_w(),
        d.off_r(),
        d.off_b(),
        d.off_w_out(),
        d.off_b_out(),
    );

    // Head: dL/dz_j = 2 w_j (p_j − y_j) / S · p_j (1 − p_j).
    let mut loss = 0.0f64;
    let last = (t_len - 1) * b * h;
    {
        let gw_out = &mut grad[off_wo..off_bo];
        gw_out.fill(0.0);
        ws.dh[..b * h].fill(0.0);
        let mut gb_out = 0.0f32;
        for j in 0..b {
            loss += read_out_backward(
                ws.prob[j],
                targets[j],
                weights[j],
                inv_wsum,
                &ws.hid[last + j * h..last + (j + 1) * h],
                p.w_out,
                gw_out,
                &mut gb_out,
                &mut ws.dh[j * h..(j + 1) * h],
            );
        }
        grad[off_bo] = gb_out;
    }
    ws.dc[..b * h].fill(0.0);

    if ws.kernel.is_some() && t_len > 1 {
        // B[kk][nn] = R[kk][nn]
        kernels::pack_panels(p.r, g4, h, h, 1, &mut ws.r_bwd);
    }
    for t in (0..t_len).rev() {
        if let Some(st) = steps.filter(|st| t >= st.from && t + 1 < t_len) {
            // The read-out at step t adds to dL/dh_t, which holds the recurrent part by now.
            let ht = &ws.hid[t * b * h..(t + 1) * b * h];
            let mut gb_out = 0.0f32;
            for j in 0..b {
                let y = st.y[j * t_len + t];
                if y.is_nan() {
                    continue;
                }
                let hj = &ht[j * h..(j + 1) * h];
                loss += read_out_backward(
                    read_out(hj, &p),
                    y,
                    weights[j],
                    inv_wsum,
                    hj,
                    p.w_out,
                    &mut grad[off_wo..off_bo],
                    &mut gb_out,
                    &mut ws.dh[j * h..(j + 1) * h],
                );
            }
            grad[off_bo] += gb_out;
        }
        let gt = &ws.gates[t * b * g4..(t + 1) * b * g4];
        let tct = &ws.tcell[t * b * h..(t + 1) * b * h];
        let c_prev = (t > 0).then(|| &ws.cell[(t - 1) * b * h..t * b * h]);
        let dgt = &mut ws.dgates[t * b * g4..(t + 1) * b * g4];
        cell_backward(
            gt,
            tct,
            c_prev,
            &ws.dh[..b * h],
            &mut ws.dc[..b * h],
            dgt,
            h,
        );
        if t > 0 {
            // dH_{t−1} = dG_t·R (the step loss, if any, adds the read-out's part at t − 1).
            let dgt = &ws.dgates[t * b * g4..(t + 1) * b * g4];
            if let Some(kern) = ws.kernel {
                kernels::gemm_packed_with(
                    kern,
                    b,
                    g4,
                    h,
                    dgt,
                    g4,
                    1,
                    8 * g4,
                    &ws.r_bwd,
                    false,
                    &mut ws.dh[..b * h],
                    h,
                );
            } else {
                gemm(
                    b,
                    g4,
                    h,
                    dgt,
                    g4,
                    1,
                    p.r,
                    h,
                    1,
                    0.0,
                    &mut ws.dh[..b * h],
                    h,
                    1,
                );
            }
        }
    }

    let rows = t_len * b;
    // dW = dGᵀ·X : [4H, T·B]·[T·B, I] and dR below both have a long k = T·B with A = dGᵀ. dG is packed
    // once into 8-row panels (contiguous 8-float copies, since dG is row-major [T·B, 4H]) so the kernel's
    // broadcasts read sequentially; dR uses the same panels from k = B on.
    if let Some(kern) = ws.kernel {
        kernels::pack_a_panels(&ws.dgates, g4, rows, 1, g4, &mut ws.dg_packed);
        kernels::pack_panels(&ws.x, rows, i_len, i_len, 1, &mut ws.rows_packed);
        let (dg, xp) = (&ws.dg_packed, &ws.rows_packed);
        let gw = &mut grad[off_w..off_r];
        kernels::gemm_packed_with(
            kern,
            g4,
            rows,
            i_len,
            dg,
            1,
            8,
            8 * rows,
            xp,
            false,
            gw,
            i_len,
        );
    } else {
        let (dg, x) = (&ws.dgates, &ws.x);
        gemm(
            g4,
            rows,
            i_len,
            dg,
            1,
            g4,
            x,
            i_len,
            1,
            0.0,
            &mut grad[off_w..off_r],
            i_len,
            1,
        );
    }
    // dR = Σ_{t≥1} dG_tᵀ·H_{t−1} : [4H, (T−1)·B]·[(T−1)·B, H]
    if t_len > 1 {
        let k_rows = (t_len - 1) * b;
        let h_head = &ws.hid[..k_rows * h];
        let gr = &mut grad[off_r..off_b];
        if let Some(kern) = ws.kernel {
            kernels::pack_panels(h_head, k_rows, h, h, 1, &mut ws.rows_packed);
            let dg = &ws.dg_packed[b * kernels::MR..];
            kernels::gemm_packed_with(
                kern,
                g4,
                k_rows,
                h,
                dg,
                1,
                8,
                8 * rows,
                &ws.rows_packed,
                false,
                gr,
                h,
            );
        } else {
            let dg_tail = &ws.dgates[b * g4..rows * g4];
            gemm(g4, k_rows, h, dg_tail, 1, g4, h_head, h, 1, 0.0, gr, h, 1);
        }
    } else {
        grad[off_r..off_b].fill(0.0);
    }
    // db = Σ_rows dG
    let gb = &mut grad[off_b..off_wo];
    gb.fill(0.0);
    for row in ws.dgates[..rows * g4].chunks_exact(g4) {
        for (a, v) in gb.iter_mut().zip(row) {
            *a += v;
        }
    }
    loss
}

/// One backward time step for every row: from `dh` (gradient w.r.t. h_t) and `dc` (w.r.t. c_t, carried from
/// t + 1; updated in place to the gradient w.r.t. c_{t−1}) to the gate pre-activation gradients `dgt`.
#[inline(always)]
fn cell_backward_impl(
    gt: &[f32],
    tct: &[f32],
    c_prev: Option<&[f32]>,
    dh: &[f32],
    dc: &mut [f32],
    dgt: &mut [f32],
    h: usize,
) {
    let g4 = 4 * h;
    for (j, (g, dg)) in gt
        .chunks_exact(g4)
        .zip(dgt.chunks_exact_mut(g4))
        .enumerate()
    {
        let (gi, rest) = g.split_at(h);
        let (go, rest) = rest.split_at(h);
        let (gf, gc) = rest.split_at(h);
        let tc = &tct[j * h..(j + 1) * h];
        let dh = &dh[j * h..(j + 1) * h];
        let dc = &mut dc[j * h..(j + 1) * h];
        let (di, rest) = dg.split_at_mut(h);
        let (do_, rest) = rest.split_at_mut(h);
        let (df, dcand) = rest.split_at_mut(h);
        match c_prev {
            Some(cp) => {
                let cp = &cp[j * h..(j + 1) * h];
                for k in 0..h {
                    let dck = dc[k] + dh[k] * go[k] * (1.0 - tc[k] * tc[k]);
                    do_[k] = dh[k] * tc[k] * go[k] * (1.0 - go[k]);
                    di[k] = dck * gc[k] * gi[k] * (1.0 - gi[k]);
                    df[k] = dck * cp[k] * gf[k] * (1.0 - gf[k]);
                    dcand[k] = dck * gi[k] * (1.0 - gc[k] * gc[k]);
                    dc[k] = dck * gf[k];
                }
            }
            None => {
                for k in 0..h {
                    let dck = dc[k] + dh[k] * go[k] * (1.0 - tc[k] * tc[k]);
                    do_[k] = dh[k] * tc[k] * go[k] * (1.0 - go[k]);
                    di[k] = dck * gc[k] * gi[k] * (1.0 - gi[k]);
                    df[k] = 0.0;
                    dcand[k] = dck * gi[k] * (1.0 - gc[k] * gc[k]);
                    dc[k] = dck * gf[k];
                }
            }
        }
    }
}

multiversion!(
    /// See [`cell_backward_impl`].
    fn cell_backward => cell_backward_impl(
        gt: &[f32], tct: &[f32], c_prev: Option<&[f32]>, dh: &[f32], dc: &mut [f32], dgt: &mut [f32], h: usize,
    )
);

/// A standard normal deviate (Box–Muller), for the orthogonal initialiser.
fn normal<R: Rng>(rng: &mut R) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Keras' LSTM + Dense initialisation as a flat parameter vector: `W` glorot-uniform (fan_in I,
/// fan_out 4H), `R` orthogonal (`4H × H` with orthonormal columns: Gram–Schmidt of a Gaussian matrix, i.e.
/// the QR with positive diagonal Keras computes), bias 0 except the forget gate's 1 (`unit_forget_bias`),
/// `w_out` glorot-uniform (fan_in H, fan_out 1), `b_out` 0.
pub fn init_params<R: Rng>(d: Dims, rng: &mut R) -> Vec<f32> {
    let (h, i) = (d.hidden, d.input);
    let mut p = vec![0.0f32; d.n_params()];
    let lim_w = (6.0 / (i + 4 * h) as f64).sqrt();
    for x in &mut p[d.off_w()..d.off_r()] {
        *x = rng.random_range(-lim_w..lim_w) as f32;
    }
    // Orthogonal R: columns of a [4H, H] Gaussian matrix, modified Gram–Schmidt in f64.
    let rows = 4 * h;
    let mut q: Vec<f64> = (0..rows * h).map(|_| normal(rng)).collect(); // column-major: col c at c*rows
    for c in 0..h {
        for prev in 0..c {
            let dot: f64 = (0..rows)
                .map(|r| q[c * rows + r] * q[prev * rows + r])
                .sum();
            for r in 0..rows {
                q[c * rows + r] -= dot * q[prev * rows + r];
            }
        }
        let norm = (0..rows)
            .map(|r| q[c * rows + r].powi(2))
            .sum::<f64>()
            .sqrt();
        for r in 0..rows {
            q[c * rows + r] /= norm;
        }
    }
    let off_r = d.off_r();
    for r in 0..rows {
        for c in 0..h {
            p[off_r + r * h + c] = q[c * rows + r] as f32;
        }
    }
    // Forget gate is the third block in ONNX order (i, o, f, c).
    let off_b = d.off_b();
    p[off_b + 2 * h..off_b + 3 * h].fill(1.0);
    let lim_o = (6.0 / (h + 1) as f64).sqrt();
    for x in &mut p[d.off_w_out()..d.off_b_out()] {
        *x = rng.random_range(-lim_o..lim_o) as f32;
    }
    p
}

/// Adam as Keras implements it: `m ← β1·m + (1−β1)·g`, `v ← β2·v + (1−β2)·g²`,
/// `θ ← θ − lr·√(1−β2ᵗ)/(1−β1ᵗ) · m / (√v + ε)` with ε = 1e-7 (Keras' default; its ε sits outside the
/// bias correction of `v`, the "ε-hat" form of Kingma & Ba's paper).
#[derive(Debug, Clone)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Denominator guard.
    pub eps: f32,
    /// Steps taken.
    t: u64,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    /// Keras defaults (β1 0.9, β2 0.999, ε 1e-7) with learning rate `lr`, for `n` parameters.
    pub fn new(n: usize, lr: f32) -> Self {
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-7,
            t: 0,
            m: vec![0.0; n],
            v: vec![0.0; n],
        }
    }

    /// One update of `params` with gradient `grad`.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        assert!(
            params.len() == self.m.len() && grad.len() == self.m.len(),
            "Adam: length mismatch"
        );
        self.t += 1;
        let t = self.t as i32;
        let (b1, b2) = (self.beta1, self.beta2);
        let alpha = (self.lr as f64 * (1.0 - (b2 as f64).powi(t)).sqrt()
            / (1.0 - (b1 as f64).powi(t))) as f32;
        let eps = self.eps;
        for (((p, g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m += (1.0 - b1) * (*g - *m);
            *v += (1.0 - b2) * (*g * *g - *v);
            *p -= alpha * *m / (v.sqrt() + eps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Plain f64 forward + weighted-MSE loss, written independently of the kernels (scalar loops, libm).
    fn loss_f64(d: Dims, p: &[f64], windows: &[f32], y: &[f32], w: &[f32]) -> f64 {
        loss_steps_f64(d, p, windows, y, w, None)
    }

    /// [`loss_f64`] plus the step loss of `steps` (`from`, `[n, T]` targets, NaN = none).
    fn loss_steps_f64(
        d: Dims,
        p: &[f64],
        windows: &[f32],
        y: &[f32],
        w: &[f32],
        steps: Option<(usize, &[f32])>,
    ) -> f64 {
        let (h, i_len, t_len) = (d.hidden, d.input, d.steps);
        let at = |base: usize, idx: usize| p[base + idx];
        let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
        let n = y.len();
        let (mut num, mut den) = (0.0, 0.0);
        for s in 0..n {
            let mut hs = vec![0.0f64; h];
            let mut cs = vec![0.0f64; h];
            for t in 0..t_len {
                let x = &windows[(s * t_len + t) * i_len..(s * t_len + t + 1) * i_len];
                let mut pre = vec![0.0f64; 4 * h];
                for (g, pr) in pre.iter_mut().enumerate() {
                    let mut v = at(d.off_b(), g);
                    for (k, xk) in x.iter().enumerate() {
                        v += at(d.off_w(), g * i_len + k) * *xk as f64;
                    }
                    for (k, hk) in hs.iter().enumerate() {
                        v += at(d.off_r(), g * h + k) * hk;
                    }
                    *pr = v;
                }
                for k in 0..h {
                    let (i, o, f, c) = (
                        sig(pre[k]),
                        sig(pre[h + k]),
                        sig(pre[2 * h + k]),
                        pre[3 * h + k].tanh(),
                    );
                    cs[k] = f * cs[k] + i * c;
                    hs[k] = o * cs[k].tanh();
                }
                if let Some((from, sy)) = steps {
                    let ys = sy[s * t_len + t] as f64;
                    if t >= from && t + 1 < t_len && !ys.is_nan() {
                        let z: f64 = (0..h).map(|k| hs[k] * at(d.off_w_out(), k)).sum::<f64>()
                            + p[d.off_b_out()];
                        num += w[s] as f64 * (sig(z) - ys).powi(2);
                    }
                }
            }
            let z: f64 =
                (0..h).map(|k| hs[k] * at(d.off_w_out(), k)).sum::<f64>() + p[d.off_b_out()];
            let e = sig(z) - y[s] as f64;
            num += w[s] as f64 * e * e;
            den += w[s] as f64;
        }
        num / den
    }

    struct Case {
        d: Dims,
        params: Vec<f32>,
        windows: Vec<f32>,
        y: Vec<f32>,
        w: Vec<f32>,
    }

    fn case(seed: u64) -> Case {
        let d = Dims {
            hidden: 4,
            input: 7,
            steps: 5,
        };
        let mut c = case_of(seed, d, 6);
        c.w = vec![1.0, 2.0, 0.5, 1.0, 20.0, 1.0];
        c
    }

    /// `n` random windows for a network of `d` with perturbed Keras-initialised parameters.
    fn case_of(seed: u64, d: Dims, n: usize) -> Case {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let mut params = init_params(d, &mut rng);
        // Make every parameter matter and non-symmetric (biases and b_out are 0 after init).
        for x in params.iter_mut() {
            *x += rng.random_range(-0.3f32..0.3);
        }
        let windows: Vec<f32> = (0..n * d.steps * d.input)
            .map(|_| rng.random_range(-1.5f32..1.5))
            .collect();
        let y: Vec<f32> = (0..n).map(|k| (k % 2) as f32).collect();
        let w: Vec<f32> = (0..n).map(|_| rng.random_range(0.2f32..3.0)).collect();
        Case {
            d,
            params,
            windows,
            y,
            w,
        }
    }

    fn analytic(c: &Case) -> (Vec<f32>, f64, Vec<f32>) {
        let ws = Workspace::new(c.d, c.y.len());
        assert_eq!(ws.kernel(), Some(kernels::kernel()));
        analytic_on(c, ws)
    }

    fn analytic_on(c: &Case, ws: Workspace) -> (Vec<f32>, f64, Vec<f32>) {
        analytic_steps(c, ws, None)
    }

    fn analytic_steps(
        c: &Case,
        mut ws: Workspace,
        steps: Option<StepTargets<'_>>,
    ) -> (Vec<f32>, f64, Vec<f32>) {
        let n = c.y.len();
        let idx: Vec<usize> = (0..n).collect();
        ws.load(&c.windows, &idx);
        let probs = forward(&c.params, &mut ws, n).to_vec();
        let mut grad = vec![0.0; c.d.n_params()];
        let inv = 1.0 / c.w.iter().sum::<f32>();
        let loss = backward(&c.params, &mut ws, n, &c.y, &c.w, inv, steps, &mut grad);
        (grad, loss, probs)
    }

    /// Central differences on the f64 reference, compared element by element; Err names the worst entry.
    fn check(c: &Case, grad: &[f32]) -> Result<f64, String> {
        check_steps(c, grad, None)
    }

    /// [`check`] for the loss with the step loss of `steps`.
    fn check_steps(c: &Case, grad: &[f32], steps: Option<(usize, &[f32])>) -> Result<f64, String> {
        let p64: Vec<f64> = c.params.iter().map(|&x| x as f64).collect();
        let eps = 1e-5;
        let names = [
            ("W", c.d.off_w(), c.d.off_r()),
            ("R", c.d.off_r(), c.d.off_b()),
            ("b", c.d.off_b(), c.d.off_w_out()),
            ("w_out", c.d.off_w_out(), c.d.off_b_out()),
            ("b_out", c.d.off_b_out(), c.d.n_params()),
        ];
        let scale = grad.iter().fold(0.0f64, |m, g| m.max(g.abs() as f64));
        let mut worst = 0.0f64;
        for (name, lo, hi) in names {
            for k in lo..hi {
                let mut plus = p64.clone();
                plus[k] += eps;
                let mut minus = p64.clone();
                minus[k] -= eps;
                let fd = (loss_steps_f64(c.d, &plus, &c.windows, &c.y, &c.w, steps)
                    - loss_steps_f64(c.d, &minus, &c.windows, &c.y, &c.w, steps))
                    / (2.0 * eps);
                let err = (grad[k] as f64 - fd).abs() / (fd.abs() + 1e-3 * scale);
                if err > 1e-3 {
                    return Err(format!(
                        "{name}[{}]: analytic {} vs numeric {fd} (rel {err:e})",
                        k - lo,
                        grad[k]
                    ));
                }
                worst = worst.max(err);
            }
        }
        Ok(worst)
    }

    #[test]
    fn gradients_match_finite_differences_for_every_tensor() {
        for seed in [1, 2] {
            let c = case(seed);
            let (grad, loss, probs) = analytic(&c);
            let p64: Vec<f64> = c.params.iter().map(|&x| x as f64).collect();
            let ref_loss = loss_f64(c.d, &p64, &c.windows, &c.y, &c.w);
            assert!(
                (loss - ref_loss).abs() < 1e-5 * ref_loss.max(1e-3),
                "loss {loss} vs {ref_loss}"
            );
            assert!(probs.iter().all(|p| *p > 0.0 && *p < 1.0));
            // Every tensor has a non-trivial gradient, so the check below is not vacuous.
            let g = Grads::of(c.d, &grad);
            for (name, t) in [("W", g.w), ("R", g.r), ("b", g.b), ("w_out", g.w_out)] {
                assert!(
                    t.iter().any(|x| x.abs() > 1e-4),
                    "{name} gradient is all ~0"
                );
            }
            assert!(g.b_out.abs() > 1e-5);
            let worst = check(&c, &grad).unwrap();
            assert!(worst < 1e-3);
            let onnx_b = g.wb_rb();
            assert_eq!(&onnx_b[..16], g.b);
            assert_eq!(&onnx_b[16..], g.b);
        }
    }

    #[test]
    fn the_step_loss_gradient_matches_finite_differences_and_skips_steps_without_a_target() {
        for seed in [3, 4] {
            let c = case(seed);
            let (n, t_len) = (c.y.len(), c.d.steps);
            // Targets that change along the window, and some steps without one.
            let sy: Vec<f32> = (0..n * t_len)
                .map(|k| {
                    if k % 7 == 3 {
                        f32::NAN
                    } else {
                        ((k / 2) % 2) as f32
                    }
                })
                .collect();
            let from = 1;
            let steps = StepTargets { from, y: &sy };
            // Every kernel this CPU has (the portable one always) and matrixmultiply give the same
            // step-loss gradient, within rounding.
            let (grad, loss, _) = analytic_steps(&c, Workspace::new(c.d, n), Some(steps));
            let kernels = kernels_under_test().into_iter().map(Some).chain([None]);
            for k in kernels {
                let (g, l, _) = analytic_steps(&c, Workspace::with_kernel(c.d, n, k), Some(steps));
                assert!((l - loss).abs() < 1e-6 * loss, "{k:?}: loss {l} vs {loss}");
                let scale = grad.iter().fold(0.0f32, |m, x| m.max(x.abs()));
                let worst = g
                    .iter()
                    .zip(&grad)
                    .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
                assert!(worst <= 1e-5 * scale, "{k:?}: gradient differs by {worst}");
            }
            let p64: Vec<f64> = c.params.iter().map(|&x| x as f64).collect();
            let ref_loss = loss_steps_f64(c.d, &p64, &c.windows, &c.y, &c.w, Some((from, &sy)));
            assert!(
                (loss - ref_loss).abs() < 1e-5 * ref_loss.max(1e-3),
                "loss {loss} vs {ref_loss}"
            );
            let (plain, plain_loss, _) = analytic(&c);
            assert!(loss > plain_loss + 1e-3, "{loss} vs {plain_loss}");
            assert!(grad.iter().zip(&plain).any(|(a, b)| (a - b).abs() > 1e-4));
            let worst = check_steps(&c, &grad, Some((from, &sy))).unwrap();
            assert!(worst < 1e-3);
            // Only the missing targets are skipped: with every step's target NaN it is the plain loss.
            let none = vec![f32::NAN; n * t_len];
            let ws = Workspace::new(c.d, n);
            let (g_none, l_none, _) = analytic_steps(&c, ws, Some(StepTargets { from, y: &none }));
            assert_eq!((g_none, l_none), (plain, plain_loss));
        }
    }

    /// Every packed kernel this CPU runs; the portable one always, so the comparisons below never pass
    /// by skipping.
    fn kernels_under_test() -> Vec<Kernel> {
        let ks: Vec<Kernel> = Kernel::available().collect();
        assert!(ks.contains(&Kernel::Portable), "{ks:?}");
        eprintln!("kernels under test: {ks:?}");
        ks
    }

    /// Parameters after one Adam step (lr 1e-3) from `c.params` along `grad`.
    fn adam_step(c: &Case, grad: &[f32]) -> Vec<f32> {
        let mut p = c.params.clone();
        Adam::new(p.len(), 1e-3).step(&mut p, grad);
        p
    }

    /// Runs `c` on every available kernel and on the `matrixmultiply` reference; checks each loss against
    /// the f64 naive-product reference and each kernel's outputs, loss, gradient and Adam-updated
    /// parameters against the reference path within `tol` relative to the largest gradient entry.
    /// Returns the reference gradient and the kernels' ones.
    fn compare_kernels(c: &Case, tol: f32) -> (Vec<f32>, Vec<(Kernel, Vec<f32>)>) {
        let n = c.y.len();
        let p64: Vec<f64> = c.params.iter().map(|&x| x as f64).collect();
        let want_loss = loss_f64(c.d, &p64, &c.windows, &c.y, &c.w);
        let (g_ref, l_ref, p_ref) = analytic_on(c, Workspace::with_kernel(c.d, n, None));
        assert!(
            (l_ref - want_loss).abs() < 1e-5 * want_loss,
            "matrixmultiply loss {l_ref} vs f64 {want_loss}"
        );
        let scale = g_ref.iter().fold(0.0f32, |m, g| m.max(g.abs()));
        let after_ref = adam_step(c, &g_ref);
        let mut out = Vec::new();
        for k in kernels_under_test() {
            let ws = Workspace::with_kernel(c.d, n, Some(k));
            assert_eq!(ws.kernel(), Some(k));
            let (g, l, p) = analytic_on(c, ws);
            assert!(
                (l - want_loss).abs() < 1e-5 * want_loss,
                "{k} loss {l} vs f64 {want_loss}"
            );
            assert!((l - l_ref).abs() < 1e-6 * l_ref, "{k} loss {l} vs {l_ref}");
            for (a, b) in p.iter().zip(&p_ref) {
                assert!((a - b).abs() <= 1e-6, "{k} output {a} vs {b}");
            }
            for (j, (a, b)) in g.iter().zip(&g_ref).enumerate() {
                assert!(
                    (a - b).abs() <= tol * scale,
                    "{k} gradient [{j}] {a} vs {b} (scale {scale})"
                );
            }
            for (a, b) in adam_step(c, &g).iter().zip(&after_ref) {
                assert!(
                    (a - b).abs() <= 1e-6 * (1.0 + b.abs()),
                    "{k} after Adam {a} vs {b}"
                );
            }
            out.push((k, g));
        }
        (g_ref, out)
    }

    #[test]
    fn every_available_kernel_agrees_with_matrixmultiply_and_finite_differences() {
        let c = case(5);
        let (g_ref, per_kernel) = compare_kernels(&c, 1e-6);
        check(&c, &g_ref).expect("matrixmultiply gradient");
        for (k, g) in per_kernel {
            if let Err(e) = check(&c, &g) {
                panic!("{k} gradient: {e}");
            }
        }
    }

    #[test]
    fn every_available_kernel_agrees_with_matrixmultiply_on_multi_panel_multi_block_shapes() {
        // 4H = 148 is 9 full panels and a partial one, H = 37 two full and a partial; B = 19 rows split
        // into several register blocks; T·B = 285 rows take the weight-gradient products past one
        // 256-deep k-block.
        let d = Dims {
            hidden: 37,
            input: 7,
            steps: 15,
        };
        let c = case_of(9, d, 19);
        compare_kernels(&c, 1e-5);
    }

    #[test]
    fn the_backward_gate_clones_are_bit_identical_to_the_portable_loops() {
        // Whichever clone the chosen kernel selects (AVX-512, AVX2 or none) must match the plain loops
        // bit for bit; h = 37 gives full vectors and a remainder.
        let (h, rows) = (37, 3);
        let wave = |n: usize, f: f32, s: f32| -> Vec<f32> {
            (0..n).map(|k| (k as f32 * f).sin() * s).collect()
        };
        let bias = wave(4 * h, 0.11, 0.5);
        let cp = wave(rows * h, 0.7, 1.5);
        for c_prev in [Some(&cp[..]), None] {
            let mut g1 = wave(rows * 4 * h, 0.37, 4.0);
            let (mut c1, mut t1, mut h1) = (
                vec![0.0; rows * h],
                vec![0.0; rows * h],
                vec![0.0; rows * h],
            );
            iart_core::kernels::cell_forward_impl(
                &mut g1, &bias, c_prev, &mut c1, &mut t1, &mut h1, h,
            );

            let dh = wave(rows * h, 0.29, 0.8);
            let mut dc1 = wave(rows * h, 0.53, 0.6);
            let mut dc2 = dc1.clone();
            let (mut dg1, mut dg2) = (vec![0.0; rows * 4 * h], vec![0.0; rows * 4 * h]);
            cell_backward(&g1, &t1, c_prev, &dh, &mut dc1, &mut dg1, h);
            cell_backward_impl(&g1, &t1, c_prev, &dh, &mut dc2, &mut dg2, h);
            assert_eq!((dc1, dg1), (dc2, dg2), "backward");
        }
    }

    #[test]
    fn gradient_check_catches_a_one_percent_error_in_any_tensor() {
        let c = case(3);
        let (grad, _, _) = analytic(&c);
        let d = c.d;
        for (name, k) in [
            ("W", d.off_w() + 9),
            ("R", d.off_r() + 5),
            ("b", d.off_b() + 2 * d.hidden + 1),
            ("w_out", d.off_w_out() + 2),
            ("b_out", d.off_b_out()),
        ] {
            let mut bad = grad.clone();
            let bump = 0.01 * bad[k].abs().max(1e-3);
            bad[k] += bump;
            let err = check(&c, &bad).expect_err(&format!("1% error in {name} not caught"));
            assert!(err.starts_with(name), "{err}");
        }
    }

    #[test]
    fn batch_split_gradients_add_up_to_the_whole_batch() {
        let c = case(4);
        let (whole, loss, _) = analytic(&c);
        let inv = 1.0 / c.w.iter().sum::<f32>();
        let mut sum = vec![0.0f32; c.d.n_params()];
        let mut total = 0.0;
        for part in [0..2usize, 2..6] {
            let idx: Vec<usize> = part.clone().collect();
            let mut ws = Workspace::new(c.d, idx.len());
            ws.load(&c.windows, &idx);
            forward(&c.params, &mut ws, idx.len());
            let mut g = vec![0.0; c.d.n_params()];
            total += backward(
                &c.params,
                &mut ws,
                idx.len(),
                &c.y[part.clone()],
                &c.w[part],
                inv,
                None,
                &mut g,
            );
            for (s, x) in sum.iter_mut().zip(&g) {
                *s += x;
            }
        }
        assert!((total - loss).abs() < 1e-6);
        for (a, b) in sum.iter().zip(&whole) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn init_is_keras_like_and_seeded() {
        let d = Dims {
            hidden: 8,
            input: 7,
            steps: 3,
        };
        let a = init_params(d, &mut rand_pcg::Pcg64::seed_from_u64(7));
        let b = init_params(d, &mut rand_pcg::Pcg64::seed_from_u64(7));
        let c = init_params(d, &mut rand_pcg::Pcg64::seed_from_u64(8));
        assert_eq!(a, b);
        assert_ne!(a, c);
        let g = Grads::of(d, &a);
        // R has orthonormal columns.
        for c1 in 0..8 {
            for c2 in 0..8 {
                let dot: f32 = (0..32).map(|r| g.r[r * 8 + c1] * g.r[r * 8 + c2]).sum();
                let want = if c1 == c2 { 1.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-5, "R col {c1}·{c2} = {dot}");
            }
        }
        assert!(g.b[16..24].iter().all(|&x| x == 1.0));
        assert!(g.b[..16].iter().chain(&g.b[24..]).all(|&x| x == 0.0));
        let lim = (6.0f32 / 39.0).sqrt();
        assert!(g.w.iter().all(|x| x.abs() <= lim) && g.w.iter().any(|x| x.abs() > lim * 0.5));
    }

    #[test]
    fn adam_first_step_moves_each_parameter_by_lr_against_the_gradient_sign() {
        let mut adam = Adam::new(3, 1e-3);
        let mut p = vec![1.0f32, 1.0, 1.0];
        adam.step(&mut p, &[0.5, -2.0, 0.0]);
        assert!((p[0] - (1.0 - 1e-3)).abs() < 1e-6, "{}", p[0]);
        assert!((p[1] - (1.0 + 1e-3)).abs() < 1e-6, "{}", p[1]);
        assert_eq!(p[2], 1.0);
    }
}
