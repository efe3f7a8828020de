//! CPU-specific fast paths of the LSTM kernels, shared by the trainer (`iart_train::lstm`) and the native
//! inference engine (`iart_infer::NativePolicy`). Every product of a training step — the recurrent ones of
//! each time step (`G_t += H_{t−1}·Rᵀ` forward, `dH_{t−1} = dG_t·R` backward: small `B × H × 4H` products
//! run 2·(T−1) times per batch with the same `R`) and the once-per-batch input and weight-gradient ones —
//! multiplies against an operand packed once per batch into 16-column panels ([`pack_panels`]), so nothing
//! is re-packed or allocated per call (`matrixmultiply` re-packs, and allocates, on every call). Three
//! register-blocked microkernels read that layout, chosen at run time by [`kernel`] (`IART_KERNEL`
//! overrides it): AVX-512 (8 rows × two panels), AVX2+FMA (up to 6 rows × one panel as two 8-lane
//! vectors) and a portable plain-Rust one that auto-vectorises for the baseline ISA and runs anywhere. All
//! three sum in the same order ([`KC`]-deep blocks, each summed front to back), so the two FMA kernels
//! agree bit for bit and the portable one differs only by rounding each product. The trainer's backward
//! gate loop gets an AVX-512 or AVX2 clone following the chosen kernel through `multiversion!` (same
//! IEEE operations, no FMA contraction, so bit-identical to the portable build); the forward cell step
//! ([`cell_forward_impl`]) is the portable one, and [`crate::approx`] has its fast paths.

use std::fmt;

/// Columns per packed panel (one 512-bit vector of f32, two 256-bit ones).
pub const PANEL: usize = 16;

/// A microkernel for [`gemm_packed_with`]; all read the same packed layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// AVX-512F: 8 rows × 32 columns per register block.
    Avx512,
    /// AVX2 + FMA: up to 6 rows × 16 columns per register block (12 of the 16 ymm registers).
    Avx2Fma,
    /// Plain Rust on fixed-size `[f32; 16]` accumulators; available everywhere.
    Portable,
}

impl Kernel {
    /// Every kernel, fastest first.
    pub const ALL: [Kernel; 3] = [Kernel::Avx512, Kernel::Avx2Fma, Kernel::Portable];

    /// Whether this CPU can run the kernel (ignores the environment variables [`kernel`] reads).
    pub fn supported(self) -> bool {
        match self {
            Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2Fma => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Kernel::Avx512 | Kernel::Avx2Fma => false,
        }
    }

    /// The kernels this CPU supports, fastest first; always ends with [`Kernel::Portable`].
    pub fn available() -> impl Iterator<Item = Kernel> {
        Kernel::ALL.into_iter().filter(|k| k.supported())
    }

    /// The `IART_KERNEL` spelling: `avx512`, `avx2` or `portable`.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Avx512 => "avx512",
            Kernel::Avx2Fma => "avx2",
            Kernel::Portable => "portable",
        }
    }

    /// Parses an `IART_KERNEL` value (case-insensitive, surrounding blanks ignored).
    pub fn from_name(s: &str) -> Option<Kernel> {
        let s = s.trim();
        Kernel::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(s))
    }
}

impl fmt::Display for Kernel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The kernel [`gemm_packed`], the trainer's workspaces and the native engine use by default, chosen once per process: the
/// fastest one the CPU supports, or the one `IART_KERNEL=portable|avx2|avx512` names if the CPU supports
/// it (otherwise the request is ignored with a warning). `IART_NO_AVX512` (set to anything) rules out
/// AVX-512, as it always has.
pub fn kernel() -> Kernel {
    use std::sync::OnceLock;
    static CHOSEN: OnceLock<Kernel> = OnceLock::new();
    *CHOSEN.get_or_init(|| {
        let forced = std::env::var("IART_KERNEL").ok();
        let no_avx512 = std::env::var_os("IART_NO_AVX512").is_some();
        let (k, warning) = choose(forced.as_deref(), no_avx512, Kernel::supported);
        if let Some(w) = warning {
            tracing::warn!("{w}");
        }
        k
    })
}

/// [`kernel`]'s rule for a CPU that supports the kernels `has` accepts: the forced kernel if usable, else
/// the fastest usable one, plus a warning when a request was not honoured.
fn choose(
    forced: Option<&str>,
    no_avx512: bool,
    has: impl Fn(Kernel) -> bool,
) -> (Kernel, Option<String>) {
    let usable =
        |k: Kernel| k == Kernel::Portable || (has(k) && !(no_avx512 && k == Kernel::Avx512));
    let best = Kernel::ALL
        .into_iter()
        .find(|&k| usable(k))
        .unwrap_or(Kernel::Portable);
    let Some(name) = forced.filter(|s| !s.trim().is_empty()) else {
        return (best, None);
    };
    match Kernel::from_name(name) {
        Some(k) if usable(k) => (k, None),
        Some(k) => {
            let why = if has(k) {
                "IART_NO_AVX512 is set"
            } else {
                "this CPU lacks it"
            };
            (
                best,
                Some(format!(
                    "IART_KERNEL={name}: the {k} kernel is unavailable ({why}); using {best}"
                )),
            )
        }
        None => (
            best,
            Some(format!(
                "IART_KERNEL={name} is not one of portable, avx2, avx512; using {best}"
            )),
        ),
    }
}

/// True when the chosen [`kernel`] is AVX-512.
pub fn avx512() -> bool {
    kernel() == Kernel::Avx512
}

/// Floats [`pack_panels`] needs for a `k × n` matrix.
pub fn packed_len(k: usize, n: usize) -> usize {
    n.div_ceil(PANEL) * k * PANEL
}

/// Packs the `k × n` matrix `B[kk][nn] = src[kk·rs + nn·cs]` into panels of [`PANEL`] columns,
/// `out[(p·k + kk)·16 + l] = B[kk][p·16 + l]`, zero-padding the last panel.
pub fn pack_panels(src: &[f32], k: usize, n: usize, rs: usize, cs: usize, out: &mut [f32]) {
    assert!(
        out.len() >= packed_len(k, n),
        "pack_panels: output too small"
    );
    assert!(
        k == 0 || n == 0 || (k - 1) * rs + (n - 1) * cs < src.len(),
        "pack_panels: source too small"
    );
    if k == 0 {
        return;
    }
    for p in 0..n.div_ceil(PANEL) {
        let (n0, w) = (p * PANEL, (n - p * PANEL).min(PANEL));
        let panel = &mut out[p * k * PANEL..(p + 1) * k * PANEL];
        if cs == 1 {
            // Rows of B are contiguous: one copy per row.
            for (kk, dst) in panel.chunks_exact_mut(PANEL).enumerate() {
                let s0 = kk * rs + n0;
                dst[..w].copy_from_slice(&src[s0..s0 + w]);
                dst[w..].fill(0.0);
            }
        } else if rs == 1 {
            // Columns of B are contiguous (B is a transposed row-major matrix): read each once.
            if w < PANEL {
                panel.fill(0.0);
            }
            for l in 0..w {
                let s0 = (n0 + l) * cs;
                for (dst, v) in panel.chunks_exact_mut(PANEL).zip(&src[s0..s0 + k]) {
                    dst[l] = *v;
                }
            }
        } else {
            for (kk, dst) in panel.chunks_exact_mut(PANEL).enumerate() {
                for (l, d) in dst.iter_mut().enumerate() {
                    *d = if l < w {
                        src[kk * rs + (n0 + l) * cs]
                    } else {
                        0.0
                    };
                }
            }
        }
    }
}

/// Rows per A block of the microkernel.
pub const MR: usize = 8;

/// Depth of one k-block of every kernel: each block's products are summed front to back in registers and
/// then added to C. A 16-column panel of it is 16 KiB, so it stays in L1 across row blocks.
pub const KC: usize = 256;

/// Floats [`pack_a_panels`] needs for an `m × k` matrix.
pub fn a_packed_len(m: usize, k: usize) -> usize {
    m.div_ceil(MR) * k * MR
}

/// Packs `A[r][kk] = src[r·rs + kk·cs]` (`m × k`) into 8-row panels, `out[((r/8)·k + kk)·8 + r%8]`,
/// zero-padding the last panel. With `rs = 1` (A is a transposed row-major matrix) each 8-float group is
/// one contiguous copy. Read it back with `gemm_packed(.., rsa = 1, csa = 8, abs = 8·k, ..)`.
pub fn pack_a_panels(src: &[f32], m: usize, k: usize, rs: usize, cs: usize, out: &mut [f32]) {
    assert!(
        out.len() >= a_packed_len(m, k),
        "pack_a_panels: output too small"
    );
    assert!(
        m == 0 || k == 0 || (m - 1) * rs + (k - 1) * cs < src.len(),
        "pack_a_panels: source too small"
    );
    // kk outer: with rs = 1 each source row kk is read once, front to back.
    for kk in 0..k {
        for rb in 0..m.div_ceil(MR) {
            let rows = (m - rb * MR).min(MR);
            let dst = &mut out[(rb * k + kk) * MR..(rb * k + kk + 1) * MR];
            if rs == 1 && rows == MR {
                let s0 = rb * MR + kk * cs;
                dst.copy_from_slice(&src[s0..s0 + MR]);
            } else {
                for (r, d) in dst.iter_mut().enumerate() {
                    *d = if r < rows {
                        src[(rb * MR + r) * rs + kk * cs]
                    } else {
                        0.0
                    };
                }
            }
        }
    }
}

/// `C[m × n] (+)= A[m × k] · B` with `B` packed by [`pack_panels`], on the chosen [`kernel`]; see
/// [`gemm_packed_with`].
#[allow(clippy::too_many_arguments)]
pub fn gemm_packed(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    rsa: usize,
    csa: usize,
    abs: usize,
    packed: &[f32],
    accumulate: bool,
    c: &mut [f32],
    ldc: usize,
) {
    gemm_packed_with(
        kernel(),
        m,
        k,
        n,
        a,
        rsa,
        csa,
        abs,
        packed,
        accumulate,
        c,
        ldc,
    )
}

/// `C[m × n] (+)= A[m × k] · B` on `kernel`, with `B` packed by [`pack_panels`]; A is read by scalar
/// broadcasts at `A[r][kk] = a[(r / 8)·abs + (r % 8)·rsa + kk·csa]` — a plain strided matrix is
/// `abs = 8·rsa`, panels from [`pack_a_panels`] are `rsa = 1, csa = 8, abs = 8·k`. `C` is row-major with
/// row stride `ldc`; `accumulate` adds to `C`, otherwise overwrites it. Allocates nothing. Panics if the
/// CPU does not support `kernel` ([`Kernel::supported`]) or an operand is too small.
#[allow(clippy::too_many_arguments)]
pub fn gemm_packed_with(
    kernel: Kernel,
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    rsa: usize,
    csa: usize,
    abs: usize,
    packed: &[f32],
    accumulate: bool,
    c: &mut [f32],
    ldc: usize,
) {
    assert!(
        kernel.supported(),
        "gemm_packed: this CPU cannot run the {kernel} kernel"
    );
    if m == 0 || n == 0 {
        return;
    }
    assert!(
        k > 0 && a_max(m, rsa, abs) + (k - 1) * csa < a.len(),
        "gemm_packed: A out of bounds"
    );
    assert!(
        packed.len() >= packed_len(k, n),
        "gemm_packed: packed B too small"
    );
    assert!(
        (m - 1) * ldc + n <= c.len() && ldc >= n,
        "gemm_packed: C out of bounds"
    );
    match kernel {
        Kernel::Portable => portable::gemm(m, k, n, a, rsa, csa, abs, packed, accumulate, c, ldc),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX-512F is present (asserted); the asserts above bound every A/B read and (masked) C
        // access.
        Kernel::Avx512 => unsafe {
            avx512_impl::gemm(
                m,
                k,
                n,
                a.as_ptr(),
                rsa,
                csa,
                abs,
                packed.as_ptr(),
                accumulate,
                c.as_mut_ptr(),
                ldc,
            )
        },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX2 and FMA are present (asserted); the asserts above bound every A/B read and every C
        // access (the kernel touches only columns < n of rows < m).
        Kernel::Avx2Fma => unsafe {
            avx2_impl::gemm(
                m,
                k,
                n,
                a.as_ptr(),
                rsa,
                csa,
                abs,
                packed.as_ptr(),
                accumulate,
                c.as_mut_ptr(),
                ldc,
            )
        },
        #[cfg(not(target_arch = "x86_64"))]
        Kernel::Avx512 | Kernel::Avx2Fma => unreachable!("only x86_64 supports {kernel}"),
    }
}

/// Offset of row `r` of A within its k-slice: `(r / 8)·abs + (r % 8)·rsa`.
fn a_row(r: usize, rsa: usize, abs: usize) -> usize {
    (r / MR) * abs + (r % MR) * rsa
}

/// Splits `m > 0` rows into `⌈m / rb⌉` consecutive blocks of nearly equal size (`rb` or one less rows
/// each, rather than full blocks and a runt), as `(first row, rows)`.
fn row_blocks(m: usize, rb: usize) -> impl Iterator<Item = (usize, usize)> {
    let nb = m.div_ceil(rb);
    let (base, extra) = (m / nb, m % nb);
    (0..nb).map(move |b| (b * base + b.min(extra), base + usize::from(b < extra)))
}

/// Largest in-block row offset of an `m`-row A (the last row of the last block, or row 7 of the one
/// before it).
fn a_max(m: usize, rsa: usize, abs: usize) -> usize {
    let last = ((m - 1) / MR) * abs + ((m - 1) % MR) * rsa;
    let prev = if m > MR {
        ((m - 1) / MR - 1) * abs + (MR - 1) * rsa
    } else {
        0
    };
    last.max(prev)
}

#[cfg(target_arch = "x86_64")]
mod avx512_impl {
    use super::{KC, PANEL};
    use std::arch::x86_64::*;

    /// `MR` rows × `NP` panels of C, accumulators in registers.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn block<const MR: usize, const NP: usize>(
        k: usize,
        a: *const f32,
        rsa: usize,
        csa: usize,
        bp: *const f32,
        pstride: usize,
        c: *mut f32,
        ldc: usize,
        masks: [u16; 2],
        accumulate: bool,
    ) {
        let mut acc = [[_mm512_setzero_ps(); NP]; MR];
        for kk in 0..k {
            let mut bv = [_mm512_setzero_ps(); NP];
            for (q, b) in bv.iter_mut().enumerate() {
                *b = _mm512_loadu_ps(bp.add(q * pstride + kk * PANEL));
            }
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*a.add(r * rsa + kk * csa));
                for (q, v) in row.iter_mut().enumerate() {
                    *v = _mm512_fmadd_ps(av, bv[q], *v);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            for (q, v) in row.iter().enumerate() {
                let cp = c.add(r * ldc + q * PANEL);
                let out = if accumulate {
                    _mm512_add_ps(*v, _mm512_maskz_loadu_ps(masks[q], cp))
                } else {
                    *v
                };
                _mm512_mask_storeu_ps(cp, masks[q], out);
            }
        }
    }

    macro_rules! dispatch {
        ($mr:expr, $np:expr, $($args:expr),*) => {
            match ($mr, $np) {
                (8, 2) => block::<8, 2>($($args),*), (8, 1) => block::<8, 1>($($args),*),
                (7, 2) => block::<7, 2>($($args),*), (7, 1) => block::<7, 1>($($args),*),
                (6, 2) => block::<6, 2>($($args),*), (6, 1) => block::<6, 1>($($args),*),
                (5, 2) => block::<5, 2>($($args),*), (5, 1) => block::<5, 1>($($args),*),
                (4, 2) => block::<4, 2>($($args),*), (4, 1) => block::<4, 1>($($args),*),
                (3, 2) => block::<3, 2>($($args),*), (3, 1) => block::<3, 1>($($args),*),
                (2, 2) => block::<2, 2>($($args),*), (2, 1) => block::<2, 1>($($args),*),
                (1, 2) => block::<1, 2>($($args),*), (1, 1) => block::<1, 1>($($args),*),
                _ => unreachable!("block shape"),
            }
        };
    }

    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn gemm(
        m: usize,
        k: usize,
        n: usize,
        a: *const f32,
        rsa: usize,
        csa: usize,
        abs: usize,
        packed: *const f32,
        accumulate: bool,
        c: *mut f32,
        ldc: usize,
    ) {
        let panels = n.div_ceil(PANEL);
        let pstride = k * PANEL;
        let mask = |p: usize| -> u16 {
            let cols = (n - p * PANEL).min(PANEL);
            if cols == PANEL {
                u16::MAX
            } else {
                (1u16 << cols) - 1
            }
        };
        let mut p = 0;
        while p < panels {
            let np = if p + 1 < panels { 2 } else { 1 };
            let masks = [mask(p), if np == 2 { mask(p + 1) } else { 0 }];
            let mut k0 = 0;
            while k0 < k {
                let kc = (k - k0).min(KC);
                let acc = accumulate || k0 > 0;
                let bp = packed.add(p * pstride + k0 * PANEL);
                let ak = a.add(k0 * csa);
                let mut r0 = 0;
                while r0 < m {
                    let mr = (m - r0).min(8);
                    dispatch!(
                        mr,
                        np,
                        kc,
                        ak.add((r0 / 8) * abs),
                        rsa,
                        csa,
                        bp,
                        pstride,
                        c.add(r0 * ldc + p * PANEL),
                        ldc,
                        masks,
                        acc
                    );
                    r0 += mr;
                }
                k0 += kc;
            }
            p += np;
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2_impl {
    use super::{a_row, row_blocks, KC, PANEL};
    use std::arch::x86_64::*;

    /// Rows per register block: 6 rows × (2 × 8) columns is 12 accumulators, which with the two B vectors
    /// and one broadcast fills 15 of the 16 ymm registers, and covers the FMA latency × throughput.
    const RB: usize = 6;

    macro_rules! dispatch {
        ($rb:expr, $($args:expr),*) => {
            match $rb {
                6 => block::<6>($($args),*),
                5 => block::<5>($($args),*),
                4 => block::<4>($($args),*),
                3 => block::<3>($($args),*),
                2 => block::<2>($($args),*),
                1 => block::<1>($($args),*),
                rb => unreachable!("block of {rb} rows"),
            }
        };
    }

    /// `R` rows (`rows[r]` points at row r of A's k-slice) × one panel (`cols ≤ 16` valid columns) of C.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn block<const R: usize>(
        k: usize,
        rows: [*const f32; RB],
        csa: usize,
        bp: *const f32,
        c: *mut f32,
        ldc: usize,
        cols: usize,
        accumulate: bool,
    ) {
        let mut acc = [[_mm256_setzero_ps(); 2]; R];
        for kk in 0..k {
            let b0 = _mm256_loadu_ps(bp.add(kk * PANEL));
            let b1 = _mm256_loadu_ps(bp.add(kk * PANEL + 8));
            for (r, v) in acc.iter_mut().enumerate() {
                let av = _mm256_broadcast_ss(&*rows[r].add(kk * csa));
                v[0] = _mm256_fmadd_ps(av, b0, v[0]);
                v[1] = _mm256_fmadd_ps(av, b1, v[1]);
            }
        }
        for (r, v) in acc.iter().enumerate() {
            let cp = c.add(r * ldc);
            if cols == PANEL {
                let (mut lo, mut hi) = (v[0], v[1]);
                if accumulate {
                    lo = _mm256_add_ps(lo, _mm256_loadu_ps(cp));
                    hi = _mm256_add_ps(hi, _mm256_loadu_ps(cp.add(8)));
                }
                _mm256_storeu_ps(cp, lo);
                _mm256_storeu_ps(cp.add(8), hi);
            } else {
                // Partial panel: spill the two vectors and write the valid columns one by one.
                let mut tmp = [0.0f32; PANEL];
                _mm256_storeu_ps(tmp.as_mut_ptr(), v[0]);
                _mm256_storeu_ps(tmp.as_mut_ptr().add(8), v[1]);
                for (l, t) in tmp.iter().enumerate().take(cols) {
                    let d = cp.add(l);
                    *d = if accumulate { *t + *d } else { *t };
                }
            }
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn gemm(
        m: usize,
        k: usize,
        n: usize,
        a: *const f32,
        rsa: usize,
        csa: usize,
        abs: usize,
        packed: *const f32,
        accumulate: bool,
        c: *mut f32,
        ldc: usize,
    ) {
        let pstride = k * PANEL;
        for p in 0..n.div_ceil(PANEL) {
            let cols = (n - p * PANEL).min(PANEL);
            let mut k0 = 0;
            while k0 < k {
                let kc = (k - k0).min(KC);
                let acc = accumulate || k0 > 0;
                let bp = packed.add(p * pstride + k0 * PANEL);
                for (r0, rb) in row_blocks(m, RB) {
                    // Rows past the block repeat its last row (never read), so every pointer is in bounds.
                    let rows: [*const f32; RB] = std::array::from_fn(|r| {
                        a.add(a_row(r0 + r.min(rb - 1), rsa, abs) + k0 * csa)
                    });
                    let cp = c.add(r0 * ldc + p * PANEL);
                    dispatch!(rb, kc, rows, csa, bp, cp, ldc, cols, acc);
                }
                k0 += kc;
            }
        }
    }
}

/// The portable kernel: the same blocking in plain Rust. Each row's 16 accumulators are a `[f32; 16]`
/// updated by fixed-length loops, which the compiler turns into whole-register multiplies and adds of the
/// baseline vector ISA (SSE2 on x86_64, NEON on aarch64).
mod portable {
    use super::{a_row, row_blocks, KC, PANEL};

    /// Rows per register block: 2 rows × 16 floats are 8 xmm accumulators, which with B's 4 vectors and
    /// a broadcast fit the 16 registers of baseline x86_64 (3 rows spill).
    const RB: usize = 2;

    /// `R` rows (`rows[r]`: offset of row r of A's k-slice in `a`) × one panel (`cols ≤ 16` columns) of C.
    /// Kept out of line, and written so that the accumulators never need to live in memory (copying B's
    /// row and A's column into locals first; a whole-row epilogue), or the vectoriser loses them.
    #[allow(clippy::too_many_arguments)]
    #[inline(never)]
    fn block<const R: usize>(
        a: &[f32],
        rows: &[usize; RB],
        csa: usize,
        bp: &[f32],
        c: &mut [f32],
        ldc: usize,
        cols: usize,
        accumulate: bool,
    ) {
        let mut acc = [[0.0f32; PANEL]; R];
        for (kk, b) in bp.chunks_exact(PANEL).enumerate() {
            let b: [f32; PANEL] = b.try_into().expect("a chunk of PANEL floats");
            let av: [f32; R] = std::array::from_fn(|r| a[rows[r] + kk * csa]);
            for r in 0..R {
                for l in 0..PANEL {
                    acc[r][l] += av[r] * b[l];
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            let dst = &mut c[r * ldc..r * ldc + cols];
            let mut out = *row;
            if accumulate {
                for (o, d) in out.iter_mut().zip(dst.iter()) {
                    *o += *d;
                }
            }
            dst.copy_from_slice(&out[..cols]);
        }
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) fn gemm(
        m: usize,
        k: usize,
        n: usize,
        a: &[f32],
        rsa: usize,
        csa: usize,
        abs: usize,
        packed: &[f32],
        accumulate: bool,
        c: &mut [f32],
        ldc: usize,
    ) {
        let pstride = k * PANEL;
        for p in 0..n.div_ceil(PANEL) {
            let cols = (n - p * PANEL).min(PANEL);
            for k0 in (0..k).step_by(KC) {
                let kc = (k - k0).min(KC);
                let acc = accumulate || k0 > 0;
                let bp = &packed[p * pstride + k0 * PANEL..p * pstride + (k0 + kc) * PANEL];
                for (r0, rb) in row_blocks(m, RB) {
                    let rows: [usize; RB] =
                        std::array::from_fn(|r| a_row(r0 + r.min(rb - 1), rsa, abs) + k0 * csa);
                    let cb = &mut c[r0 * ldc + p * PANEL..];
                    match rb {
                        2 => block::<2>(a, &rows, csa, bp, cb, ldc, cols, acc),
                        1 => block::<1>(a, &rows, csa, bp, cb, ldc, cols, acc),
                        _ => unreachable!("block of {rb} rows"),
                    }
                }
            }
        }
    }
}

/// Defines `$name` calling `$imp` through an AVX-512 or AVX2 clone when the chosen kernel is that one
/// (same operations, wider vectors; results are bit-identical because nothing is fused: the AVX2 clone
/// does not enable FMA, and Rust never contracts a multiply and an add on its own).
#[macro_export]
macro_rules! multiversion {
    ($(#[$doc:meta])* $vis:vis fn $name:ident => $imp:ident ($($arg:ident : $ty:ty),* $(,)?)) => {
        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn fast512($($arg: $ty),*) {
                    $imp($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn fast256($($arg: $ty),*) {
                    $imp($($arg),*)
                }
                match $crate::kernels::kernel() {
                    // SAFETY: the AVX-512 kernel is only chosen when the CPU has AVX-512F.
                    $crate::kernels::Kernel::Avx512 => return unsafe { fast512($($arg),*) },
                    // SAFETY: the AVX2+FMA kernel is only chosen when the CPU has AVX2 (and FMA).
                    $crate::kernels::Kernel::Avx2Fma => return unsafe { fast256($($arg),*) },
                    $crate::kernels::Kernel::Portable => {}
                }
            }
            $imp($($arg),*)
        }
    };
}

/// One row's gates activated in place with [`crate::fastmath`]'s exact functions: `bias` added, σ on the
/// input, output and forget gates, tanh on the candidate. Returns the four gates `(i, o, f, c)`, `h` each.
#[inline(always)]
pub(crate) fn activate_row_exact<'a>(
    g: &'a mut [f32],
    bias: &[f32],
    h: usize,
) -> (&'a [f32], &'a [f32], &'a [f32], &'a [f32]) {
    for (x, b) in g.iter_mut().zip(bias) {
        *x += b;
    }
    let (sig, cand) = g.split_at_mut(3 * h);
    crate::fastmath::sigmoid_slice(sig);
    crate::fastmath::tanh_slice(cand);
    let (gi, rest) = g.split_at(h);
    let (go, rest) = rest.split_at(h);
    let (gf, gc) = rest.split_at(h);
    (gi, go, gf, gc)
}

/// One forward time step for every row of the batch: bias, gate activations, cell and hidden state, in
/// plain Rust on [`crate::fastmath`]'s exact-to-5e-7 functions: the portable kernel's cell step and the
/// reference for [`crate::approx::cell_forward_approx`]. `gt` is `[B, 4H]` pre-activations (activated in
/// place), `c_prev` the previous `[B, H]` cells (`None` at t = 0, i.e. zeros).
#[inline(always)]
pub fn cell_forward_impl(
    gt: &mut [f32],
    bias: &[f32],
    c_prev: Option<&[f32]>,
    ct: &mut [f32],
    tct: &mut [f32],
    ht: &mut [f32],
    h: usize,
) {
    let g4 = 4 * h;
    for (j, g) in gt.chunks_exact_mut(g4).enumerate() {
        let (gi, go, gf, gc) = activate_row_exact(g, bias, h);
        let c = &mut ct[j * h..(j + 1) * h];
        match c_prev {
            Some(cp) => {
                let cp = &cp[j * h..(j + 1) * h];
                for k in 0..h {
                    c[k] = gf[k] * cp[k] + gi[k] * gc[k];
                }
            }
            None => {
                for k in 0..h {
                    c[k] = gi[k] * gc[k];
                }
            }
        }
        let tc = &mut tct[j * h..(j + 1) * h];
        let hh = &mut ht[j * h..(j + 1) * h];
        for k in 0..h {
            let v = crate::fastmath::tanh(c[k]);
            tc[k] = v;
            hh[k] = go[k] * v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, k: usize, n: usize, a: &[f32], b: &[f32]) -> Vec<f64> {
        let mut c = vec![0.0f64; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k)
                    .map(|kk| a[i * k + kk] as f64 * b[kk * n + j] as f64)
                    .sum();
            }
        }
        c
    }

    /// Every kernel this CPU runs; never empty, since the portable one runs everywhere.
    fn kernels() -> Vec<Kernel> {
        let ks: Vec<Kernel> = Kernel::available().collect();
        assert_eq!(ks.last(), Some(&Kernel::Portable), "{ks:?}");
        eprintln!("kernels under test: {ks:?}");
        ks
    }

    #[test]
    fn every_available_kernel_matches_the_naive_product_for_awkward_shapes() {
        for kernel in kernels() {
            for &(m, k, n) in &[
                (16, 100, 400),
                (16, 400, 100),
                (32, 100, 400),
                (32, 400, 100),
                (400, 600, 100),
                (400, 960, 7),
                (13, 7, 37),
                (1, 1, 1),
                (9, 33, 16),
                (8, 5, 17),
                (7, 3, 8),
                (6, 4, 16),
                (5, 257, 33),
            ] {
                let a: Vec<f32> = (0..m * k)
                    .map(|x| ((x * 37 % 101) as f32 - 50.0) / 50.0)
                    .collect();
                let b: Vec<f32> = (0..k * n)
                    .map(|x| ((x * 53 % 97) as f32 - 48.0) / 48.0)
                    .collect();
                let mut packed = vec![f32::NAN; packed_len(k, n)];
                pack_panels(&b, k, n, n, 1, &mut packed);
                let want = naive(m, k, n, &a, &b);
                let tol = 1e-6 * k as f64;
                // C has one extra column of sentinel per row (ldc = n + 1) that must stay untouched.
                let mut c = vec![7.0f32; m * (n + 1)];
                let run = |acc: bool, c: &mut [f32]| {
                    gemm_packed_with(kernel, m, k, n, &a, k, 1, 8 * k, &packed, acc, c, n + 1)
                };
                run(false, &mut c);
                for i in 0..m {
                    for j in 0..n {
                        let got = c[i * (n + 1) + j] as f64;
                        assert!(
                            (got - want[i * n + j]).abs() < tol,
                            "{kernel} ({m},{k},{n}) [{i},{j}]: {got} vs {}",
                            want[i * n + j]
                        );
                    }
                    assert_eq!(c[i * (n + 1) + n], 7.0, "{kernel} wrote past the row");
                }
                run(true, &mut c);
                for i in 0..m {
                    for j in 0..n {
                        let got = c[i * (n + 1) + j] as f64;
                        assert!(
                            (got - 2.0 * want[i * n + j]).abs() < 2.0 * tol,
                            "{kernel} ({m},{k},{n}) accumulated [{i},{j}]"
                        );
                    }
                    assert_eq!(c[i * (n + 1) + n], 7.0, "{kernel} wrote past the row");
                }
            }
        }
    }

    /// `C (+)= A·B` summed as the kernels do: per output, each [`KC`]-deep block front to back from 0
    /// (`fused`: `f32::mul_add`, else a rounded product and an add), then added to C.
    fn blocked_reference(
        (m, k, n): (usize, usize, usize),
        a: &[f32],
        b: &[f32],
        fused: bool,
        c: &mut [f32],
        accumulate: bool,
    ) {
        for i in 0..m {
            for j in 0..n {
                for k0 in (0..k).step_by(KC) {
                    let mut acc = 0.0f32;
                    for kk in k0..(k0 + KC).min(k) {
                        let (x, y) = (a[i * k + kk], b[kk * n + j]);
                        acc = if fused {
                            x.mul_add(y, acc)
                        } else {
                            acc + x * y
                        };
                    }
                    let cij = &mut c[i * n + j];
                    *cij = if accumulate || k0 > 0 {
                        acc + *cij
                    } else {
                        acc
                    };
                }
            }
        }
    }

    #[test]
    fn fma_kernels_sum_exactly_like_a_fused_reference_and_the_portable_one_like_an_unfused_one() {
        // The fixed summation order makes the products the same bit for bit on AVX2 and AVX-512 CPUs
        // (the forward cell step's reciprocal estimates still differ between them: see `approx`).
        let mut checked = 0;
        for kernel in kernels() {
            for &(m, k, n) in &[(13, 600, 37), (32, 100, 400), (7, 3, 5)] {
                let a: Vec<f32> = (0..m * k)
                    .map(|x| ((x * 37 % 101) as f32 - 50.0) / 47.0)
                    .collect();
                let b: Vec<f32> = (0..k * n)
                    .map(|x| ((x * 53 % 97) as f32 - 48.0) / 43.0)
                    .collect();
                let mut packed = vec![0.0; packed_len(k, n)];
                pack_panels(&b, k, n, n, 1, &mut packed);
                let fused = kernel != Kernel::Portable;
                for accumulate in [false, true] {
                    let start: Vec<f32> = (0..m * n).map(|x| (x % 13) as f32 * 0.37).collect();
                    let (mut got, mut want) = (start.clone(), start);
                    gemm_packed_with(
                        kernel,
                        m,
                        k,
                        n,
                        &a,
                        k,
                        1,
                        8 * k,
                        &packed,
                        accumulate,
                        &mut got,
                        n,
                    );
                    blocked_reference((m, k, n), &a, &b, fused, &mut want, accumulate);
                    let same = got
                        .iter()
                        .zip(&want)
                        .all(|(x, y)| x.to_bits() == y.to_bits());
                    assert!(same, "{kernel} ({m},{k},{n}) accumulate {accumulate}");
                    checked += 1;
                }
            }
        }
        assert!(checked >= 6);
    }

    #[test]
    fn every_available_kernel_reads_a_transposed_through_strides() {
        for kernel in kernels() {
            // A = Sᵀ with S [k × m] row-major: A[r][kk] = S[kk][r] → rsa = 1, csa = m.
            let (m, k, n) = (20, 300, 7);
            let st: Vec<f32> = (0..k * m)
                .map(|x| ((x * 29 % 89) as f32 - 44.0) / 44.0)
                .collect();
            let a: Vec<f32> = (0..m * k).map(|i| st[(i % k) * m + i / k]).collect();
            let b: Vec<f32> = (0..k * n)
                .map(|x| ((x * 31 % 83) as f32 - 41.0) / 41.0)
                .collect();
            let mut packed = vec![0.0; packed_len(k, n)];
            pack_panels(&b, k, n, n, 1, &mut packed);
            let gemm = |m, k, a: &[f32], rsa, csa, abs, packed: &[f32], c: &mut [f32]| {
                gemm_packed_with(kernel, m, k, n, a, rsa, csa, abs, packed, false, c, n)
            };
            let mut c = vec![0.0f32; m * n];
            gemm(m, k, &st, 1, m, 8, &packed, &mut c);
            // The same product with A packed into 8-row panels, and with a k-offset slice of those panels.
            let mut ap = vec![f32::NAN; a_packed_len(m, k)];
            pack_a_panels(&st, m, k, 1, m, &mut ap);
            let mut c2 = vec![0.0f32; m * n];
            gemm(m, k, &ap, 1, MR, MR * k, &packed, &mut c2);
            assert_eq!(c, c2, "{kernel}");
            let off = 100;
            let mut tail = vec![0.0; packed_len(k - off, n)];
            pack_panels(&b[off * n..], k - off, n, n, 1, &mut tail);
            let mut c3 = vec![0.0f32; m * n];
            gemm(m, k - off, &ap[off * MR..], 1, MR, MR * k, &tail, &mut c3);
            let a_tail: Vec<f32> = (0..m)
                .flat_map(|r| a[r * k + off..(r + 1) * k].to_vec())
                .collect();
            for (x, y) in c3.iter().zip(&naive(m, k - off, n, &a_tail, &b[off * n..])) {
                assert!((*x as f64 - y).abs() < 1e-4, "{kernel}: {x} vs {y}");
            }
            let want = naive(m, k, n, &a, &b);
            for (x, y) in c.iter().zip(&want) {
                assert!((*x as f64 - y).abs() < 1e-4, "{kernel}: {x} vs {y}");
            }
        }
    }

    #[test]
    fn packing_gives_the_same_panels_for_row_column_and_general_strides() {
        let (k, n) = (5, 37);
        let b: Vec<f32> = (0..k * n).map(|x| x as f32 + 1.0).collect();
        let bt: Vec<f32> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
        // B embedded with row stride 4n and column stride 2, the gaps holding -1.
        let mut spread = vec![-1.0f32; 4 * k * n];
        for kk in 0..k {
            for nn in 0..n {
                spread[kk * 4 * n + nn * 2] = b[kk * n + nn];
            }
        }
        let mut want = vec![f32::NAN; packed_len(k, n)];
        for p in 0..n.div_ceil(PANEL) {
            for kk in 0..k {
                for l in 0..PANEL {
                    let nn = p * PANEL + l;
                    want[(p * k + kk) * PANEL + l] = if nn < n { b[kk * n + nn] } else { 0.0 };
                }
            }
        }
        for (src, rs, cs) in [(&b, n, 1), (&bt, 1, k), (&spread, 4 * n, 2)] {
            let mut out = vec![f32::NAN; packed_len(k, n)];
            pack_panels(src, k, n, rs, cs, &mut out);
            assert_eq!(out, want, "rs {rs}, cs {cs}");
        }
    }

    #[test]
    fn packing_transposes_through_strides() {
        // B = Sᵀ for S [3 × 2] row-major: B[kk][nn] = S[nn][kk] → rs = 1, cs = 2.
        let s = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut out = vec![9.0; packed_len(2, 3)];
        pack_panels(&s, 2, 3, 1, 2, &mut out);
        assert_eq!(&out[..4], &[1.0, 3.0, 5.0, 0.0]);
        assert_eq!(&out[16..20], &[2.0, 4.0, 6.0, 0.0]);
    }

    #[test]
    fn row_blocks_cover_every_row_once_in_near_equal_blocks() {
        for rb in [3, 6] {
            for m in 1..50 {
                let blocks: Vec<_> = row_blocks(m, rb).collect();
                assert_eq!(blocks.len(), m.div_ceil(rb));
                let mut next = 0;
                for &(r0, len) in &blocks {
                    assert_eq!(r0, next);
                    assert!(
                        len >= 1 && len <= rb && len + 1 >= blocks[0].1,
                        "{m}/{rb}: {blocks:?}"
                    );
                    next += len;
                }
                assert_eq!(next, m);
            }
        }
    }

    #[test]
    fn the_fastest_supported_kernel_is_chosen_unless_one_is_forced() {
        let all = |_: Kernel| true;
        let avx2_cpu = |k: Kernel| k != Kernel::Avx512;
        assert_eq!(choose(None, false, all), (Kernel::Avx512, None));
        assert_eq!(choose(None, false, avx2_cpu), (Kernel::Avx2Fma, None));
        assert_eq!(choose(Some(""), false, avx2_cpu), (Kernel::Avx2Fma, None));
        assert_eq!(choose(None, false, |_| false), (Kernel::Portable, None));
        assert_eq!(
            choose(Some("portable"), false, all),
            (Kernel::Portable, None)
        );
        assert_eq!(choose(Some(" AVX2 "), false, all), (Kernel::Avx2Fma, None));
        assert_eq!(choose(Some("avx512"), false, all), (Kernel::Avx512, None));
    }

    #[test]
    fn a_forced_kernel_the_cpu_lacks_falls_back_to_the_best_available_with_a_warning() {
        let avx2_cpu = |k: Kernel| k != Kernel::Avx512;
        let (k, w) = choose(Some("avx512"), false, avx2_cpu);
        assert_eq!(k, Kernel::Avx2Fma);
        assert!(w.unwrap().contains("lacks"));
        let (k, w) = choose(Some("avx2"), false, |_| false);
        assert_eq!(k, Kernel::Portable);
        assert!(w.is_some());
        let (k, w) = choose(Some("sse9"), false, avx2_cpu);
        assert_eq!(k, Kernel::Avx2Fma);
        assert!(w.unwrap().contains("not one of"));
    }

    #[test]
    fn iart_no_avx512_rules_out_only_the_avx512_kernel() {
        let all = |_: Kernel| true;
        assert_eq!(choose(None, true, all), (Kernel::Avx2Fma, None));
        let (k, w) = choose(Some("avx512"), true, all);
        assert_eq!(k, Kernel::Avx2Fma);
        assert!(w.unwrap().contains("IART_NO_AVX512"));
        assert_eq!(
            choose(Some("portable"), true, all),
            (Kernel::Portable, None)
        );
        assert_eq!(
            choose(None, true, |k| k == Kernel::Avx512),
            (Kernel::Portable, None)
        );
    }

    #[test]
    fn kernel_names_round_trip_and_the_chosen_kernel_is_supported() {
        for k in Kernel::ALL {
            assert_eq!(Kernel::from_name(k.name()), Some(k));
            assert_eq!(k.to_string(), k.name());
        }
        assert!(kernel().supported());
        assert_eq!(avx512(), kernel() == Kernel::Avx512);
    }
}
