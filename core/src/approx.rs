//! The LSTM's forward cell step on AVX-512 or AVX2+FMA, for the trainer and the native inference engine:
//! the same Cephes `exp` and `tanh` as [`crate::fastmath`] in intrinsics with fused multiply-adds, and
//! each `1/d` taken as the hardware's reciprocal estimate refined by one Newton step instead of a
//! division (the division is the slowest instruction of the gate loop, and that loop, not the product,
//! is most of a small LSTM's time). The results differ from the portable
//! [`crate::kernels::cell_forward_impl`], which the portable kernel runs, and between the two fast paths,
//! by a few units in the last place (the tests bound it), so a model trained on one CPU is not bit for
//! bit the one another CPU trains; the native engine is still checked against tract at load. Inference
//! has a leaner step of its own ([`cell_infer_approx`]), which keeps only the cell and hidden states and
//! takes a leaner `exp` (a degree-5 polynomial after a one-constant reduction).

use crate::kernels::{cell_forward_impl, Kernel};

/// One forward time step for every row of the batch, as [`crate::kernels::cell_forward_impl`]
/// (`gt` is `[B, 4H]` pre-activations in the gate order i, o, f, c, activated in place; `c_prev` is
/// `None` at t = 0), on `kernel`'s fast path. Panics if the CPU cannot run `kernel`.
#[allow(clippy::too_many_arguments)]
pub fn cell_forward_approx(
    kernel: Kernel,
    gt: &mut [f32],
    bias: &[f32],
    c_prev: Option<&[f32]>,
    ct: &mut [f32],
    tct: &mut [f32],
    ht: &mut [f32],
    h: usize,
) {
    let rows = gt.len() / (4 * h);
    assert!(gt.len() == rows * 4 * h && bias.len() >= 4 * h);
    assert!(ct.len() >= rows * h && tct.len() >= rows * h && ht.len() >= rows * h);
    assert!(c_prev.is_none_or(|c| c.len() >= rows * h));
    assert!(
        kernel.supported(),
        "this CPU cannot run the {kernel} kernel"
    );
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU supports AVX-512F (asserted above) and every slice is long enough.
        Kernel::Avx512 => unsafe { x86::cell512(gt, bias, c_prev, ct, tct, ht, h) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU supports AVX2 and FMA (asserted above) and every slice is long enough.
        Kernel::Avx2Fma => unsafe { x86::cell256(gt, bias, c_prev, ct, tct, ht, h) },
        _ => cell_forward_impl(gt, bias, c_prev, ct, tct, ht, h),
    }
}

/// The cell step of inference, which needs neither the activated gates nor `tanh(c)` afterwards (the
/// trainer's backward pass does): for every row of `gt` (`[B, 4H]` pre-activations, gate order i, o, f,
/// c; left unspecified afterwards), the new cell state replaces the previous one in `c` (or starts from zero when
/// `fresh`) and the hidden state goes to `ht`, row `j` at `ht[j·ldh..j·ldh + h]` (so that it can land
/// in place in the next step's `[x, h]` rows, `ldh ≥ h`; the rest of each row is left alone). On the fast paths both tanh are `2·σ(2x) − 1`, one `exp`
/// where [`cell_forward_approx`] takes an `exp` and a polynomial and chooses (an absolute error of
/// about 10⁻⁶ near 0 instead of a relative one; the native engine is checked against tract at load),
/// and every `exp` is a leaner one (a one-constant reduction and a degree-5 polynomial); the
/// portable path computes what [`crate::kernels::cell_forward_impl`] does. Panics if the CPU cannot run
/// `kernel`.
#[allow(clippy::too_many_arguments)]
pub fn cell_infer_approx(
    kernel: Kernel,
    gt: &mut [f32],
    bias: &[f32],
    c: &mut [f32],
    fresh: bool,
    ht: &mut [f32],
    ldh: usize,
    h: usize,
) {
    let rows = gt.len() / (4 * h);
    assert!(gt.len() == rows * 4 * h && bias.len() >= 4 * h);
    assert!(ldh >= h && c.len() >= rows * h && (rows == 0 || ht.len() >= (rows - 1) * ldh + h));
    assert!(
        kernel.supported(),
        "this CPU cannot run the {kernel} kernel"
    );
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU supports AVX-512F (asserted above) and every slice is long enough.
        Kernel::Avx512 => unsafe { x86::cell_infer512(gt, bias, c, fresh, ht, ldh, h) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU supports AVX2 and FMA (asserted above) and every slice is long enough.
        Kernel::Avx2Fma => unsafe { x86::cell_infer256(gt, bias, c, fresh, ht, ldh, h) },
        _ => cell_infer_portable(gt, bias, c, fresh, ht, ldh, h),
    }
}

/// [`cell_infer_approx`] on the portable kernel: the arithmetic of
/// [`crate::kernels::cell_forward_impl`] (the gates activated in place, by slices, which vectorise).
fn cell_infer_portable(
    gt: &mut [f32],
    bias: &[f32],
    c: &mut [f32],
    fresh: bool,
    ht: &mut [f32],
    ldh: usize,
    h: usize,
) {
    let g4 = 4 * h;
    for (j, g) in gt.chunks_exact_mut(g4).enumerate() {
        let (gi, go, gf, gc) = crate::kernels::activate_row_exact(g, bias, h);
        let c = &mut c[j * h..(j + 1) * h];
        let hh = &mut ht[j * ldh..j * ldh + h];
        // Two loops, as `cell_forward_impl`: each vectorises.
        if fresh {
            for k in 0..h {
                c[k] = gi[k] * gc[k];
            }
        } else {
            for k in 0..h {
                c[k] = gf[k] * c[k] + gi[k] * gc[k];
            }
        }
        for k in 0..h {
            hh[k] = go[k] * crate::fastmath::tanh(c[k]);
        }
    }
}

/// `v[k] = sigmoid(v[k])` on `kernel`'s fast path (the exact [`crate::fastmath::sigmoid`] on the
/// portable one). Panics if the CPU cannot run `kernel`.
pub fn sigmoid_slice_approx(kernel: Kernel, v: &mut [f32]) {
    map_slice::<SIGMOID>(kernel, v, crate::fastmath::sigmoid_slice)
}

/// `v[k] = tanh(v[k])` on `kernel`'s fast path (the exact [`crate::fastmath::tanh`] on the portable
/// one). Panics if the CPU cannot run `kernel`.
pub fn tanh_slice_approx(kernel: Kernel, v: &mut [f32]) {
    map_slice::<TANH>(kernel, v, crate::fastmath::tanh_slice)
}

/// Which function a fast-path map computes (see `x86::map`): the trainer's σ and tanh, and inference's σ.
const SIGMOID: u8 = 0;
const TANH: u8 = 1;

/// `v = f(v)` for the function `F` names on `kernel`'s fast path, `portable` on the portable kernel.
fn map_slice<const F: u8>(kernel: Kernel, v: &mut [f32], portable: fn(&mut [f32])) {
    assert!(
        kernel.supported(),
        "this CPU cannot run the {kernel} kernel"
    );
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU supports AVX-512F.
        Kernel::Avx512 => unsafe { x86::map512::<F>(v) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU supports AVX2 and FMA.
        Kernel::Avx2Fma => unsafe { x86::map256::<F>(v) },
        _ => portable(v),
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::TANH;

    use crate::fastmath::{
        EXP_HI, EXP_LO, EXP_P, LN2_HI, LN2_LO, LOG2E, ROUND_MAGIC, TANH_P, TANH_SMALL,
    };

    /// One vector of f32 lanes and the operations the cell step needs, so that `exp`, `sigmoid`, `tanh`
    /// and the cell step are written once for both instruction sets. Every method is `unsafe`: it may
    /// only run on a CPU with the type's instruction set, inlined into a function that enables it.
    trait Lanes: Copy {
        /// Lanes per vector.
        const N: usize;
        /// Which lanes a partial vector keeps.
        type Mask: Copy;
        unsafe fn mask(k: usize, n: usize) -> Self::Mask;
        unsafe fn load(m: Self::Mask, p: *const f32) -> Self;
        unsafe fn store(self, m: Self::Mask, p: *mut f32);
        unsafe fn splat(x: f32) -> Self;
        unsafe fn add(self, b: Self) -> Self;
        unsafe fn mul(self, b: Self) -> Self;
        /// `self · b + c`, fused.
        unsafe fn fmadd(self, b: Self, c: Self) -> Self;
        /// `c − self · b`, fused.
        unsafe fn fnmadd(self, b: Self, c: Self) -> Self;
        unsafe fn clamp(self, lo: f32, hi: f32) -> Self;
        /// `(n, t)` with n = round(self · `log2e`) as a float (`log2e` is ±log₂e) and `t` whatever
        /// [`Lanes::scale`] needs.
        unsafe fn exp_split(self, log2e: f32) -> (Self, Self);
        /// `self · 2ⁿ` for the `(n, t)` of [`Lanes::exp_split`].
        unsafe fn scale(self, n: Self, t: Self) -> Self;
        /// As [`Lanes::scale`] where `self · 2ⁿ` is a normal number; some value below 2⁻¹²⁶ where it
        /// would be smaller (cheaper where the exponent can be added to the bits). [`Lanes::scale`]
        /// itself unless an instruction set has the cheaper way.
        #[inline(always)]
        unsafe fn scale_normal(self, n: Self, t: Self) -> Self {
            // SAFETY: the caller's contract, as for every method.
            unsafe { self.scale(n, t) }
        }
        /// The hardware's estimate of `1/self`.
        unsafe fn recip_estimate(self) -> Self;
        unsafe fn abs(self) -> Self;
        /// `self` with the sign of `x` (`self` ≥ 0).
        unsafe fn with_sign_of(self, x: Self) -> Self;
        /// `small` where `a < thr`, else `self`.
        unsafe fn select_below(self, a: Self, thr: f32, small: Self) -> Self;
    }

    /// The [`Lanes`] methods that are one intrinsic each, the same on both instruction sets.
    macro_rules! arithmetic {
        ($set1:ident, $add:ident, $mul:ident, $fmadd:ident, $fnmadd:ident, $min:ident, $max:ident) => {
            #[inline(always)]
            unsafe fn splat(x: f32) -> Self {
                $set1(x)
            }
            #[inline(always)]
            unsafe fn add(self, b: Self) -> Self {
                $add(self, b)
            }
            #[inline(always)]
            unsafe fn mul(self, b: Self) -> Self {
                $mul(self, b)
            }
            #[inline(always)]
            unsafe fn fmadd(self, b: Self, c: Self) -> Self {
                $fmadd(self, b, c)
            }
            #[inline(always)]
            unsafe fn fnmadd(self, b: Self, c: Self) -> Self {
                $fnmadd(self, b, c)
            }
            #[inline(always)]
            unsafe fn clamp(self, lo: f32, hi: f32) -> Self {
                $min($max(self, $set1(lo)), $set1(hi))
            }
        };
    }

    impl Lanes for __m512 {
        const N: usize = 16;
        type Mask = __mmask16;
        #[inline(always)]
        unsafe fn mask(k: usize, n: usize) -> __mmask16 {
            let left = n - k;
            if left >= 16 {
                0xffff
            } else {
                ((1u32 << left) - 1) as __mmask16
            }
        }
        #[inline(always)]
        unsafe fn load(m: __mmask16, p: *const f32) -> Self {
            // SAFETY: the caller keeps every lane of `m` inside its slice; masked lanes are not read.
            unsafe { _mm512_maskz_loadu_ps(m, p) }
        }
        #[inline(always)]
        unsafe fn store(self, m: __mmask16, p: *mut f32) {
            // SAFETY: as `load`; masked lanes are not written.
            unsafe { _mm512_mask_storeu_ps(p, m, self) }
        }
        arithmetic!(
            _mm512_set1_ps,
            _mm512_add_ps,
            _mm512_mul_ps,
            _mm512_fmadd_ps,
            _mm512_fnmadd_ps,
            _mm512_min_ps,
            _mm512_max_ps
        );
        #[inline(always)]
        unsafe fn exp_split(self, log2e: f32) -> (Self, Self) {
            let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
                _mm512_mul_ps(self, _mm512_set1_ps(log2e)),
            );
            (n, n)
        }
        #[inline(always)]
        unsafe fn scale(self, n: Self, _t: Self) -> Self {
            _mm512_scalef_ps(self, n)
        }
        #[inline(always)]
        unsafe fn recip_estimate(self) -> Self {
            _mm512_rcp14_ps(self)
        }
        #[inline(always)]
        unsafe fn abs(self) -> Self {
            _mm512_abs_ps(self)
        }
        #[inline(always)]
        unsafe fn with_sign_of(self, x: Self) -> Self {
            let neg = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(x, _mm512_setzero_ps());
            _mm512_mask_sub_ps(self, neg, _mm512_setzero_ps(), self)
        }
        #[inline(always)]
        unsafe fn select_below(self, a: Self, thr: f32, small: Self) -> Self {
            let below = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(a, _mm512_set1_ps(thr));
            _mm512_mask_blend_ps(below, self, small)
        }
    }

    /// Which lanes of an AVX2 vector are kept: all of them (`full`, plain loads and stores), or those
    /// whose sign bit `lanes` sets (`vmaskmovps`). A full vector avoids `vmaskmovps`, whose store is
    /// microcoded and slow on AMD's Zen cores.
    #[derive(Clone, Copy)]
    struct Mask256 {
        full: bool,
        lanes: __m256i,
    }

    impl Lanes for __m256 {
        const N: usize = 8;
        type Mask = Mask256;
        #[inline(always)]
        unsafe fn mask(k: usize, n: usize) -> Mask256 {
            let left = (n - k).min(8) as i32;
            Mask256 {
                full: left == 8,
                lanes: _mm256_cmpgt_epi32(
                    _mm256_set1_epi32(left),
                    _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
                ),
            }
        }
        #[inline(always)]
        unsafe fn load(m: Mask256, p: *const f32) -> Self {
            // SAFETY: the caller keeps every lane of `m` inside its slice; masked lanes are not read.
            unsafe {
                if m.full {
                    _mm256_loadu_ps(p)
                } else {
                    _mm256_maskload_ps(p, m.lanes)
                }
            }
        }
        #[inline(always)]
        unsafe fn store(self, m: Mask256, p: *mut f32) {
            // SAFETY: as `load`; masked lanes are not written.
            unsafe {
                if m.full {
                    _mm256_storeu_ps(p, self)
                } else {
                    _mm256_maskstore_ps(p, m.lanes, self)
                }
            }
        }
        arithmetic!(
            _mm256_set1_ps,
            _mm256_add_ps,
            _mm256_mul_ps,
            _mm256_fmadd_ps,
            _mm256_fnmadd_ps,
            _mm256_min_ps,
            _mm256_max_ps
        );
        #[inline(always)]
        unsafe fn exp_split(self, log2e: f32) -> (Self, Self) {
            // Adding 1.5·2²³ rounds to an integer held in the low mantissa bits of `t`.
            let t = _mm256_fmadd_ps(self, _mm256_set1_ps(log2e), _mm256_set1_ps(ROUND_MAGIC));
            (_mm256_sub_ps(t, _mm256_set1_ps(ROUND_MAGIC)), t)
        }
        #[inline(always)]
        unsafe fn scale(self, _n: Self, t: Self) -> Self {
            // n sits in `t`'s low mantissa bits (two's complement around 0x4B40_0000).
            let ni = _mm256_sub_epi32(_mm256_castps_si256(t), _mm256_set1_epi32(0x4B40_0000));
            let pow = _mm256_slli_epi32::<23>(_mm256_add_epi32(ni, _mm256_set1_epi32(127)));
            _mm256_mul_ps(self, _mm256_castsi256_ps(pow))
        }
        #[inline(always)]
        unsafe fn scale_normal(self, _n: Self, t: Self) -> Self {
            // `t`'s bits are 0x4B40_0000 + n, whose low 9 bits are n's: shifted by 23 they are n in
            // the exponent field, added to `self`'s (exact while the result stays normal).
            let e = _mm256_slli_epi32::<23>(_mm256_castps_si256(t));
            _mm256_castsi256_ps(_mm256_add_epi32(_mm256_castps_si256(self), e))
        }
        #[inline(always)]
        unsafe fn recip_estimate(self) -> Self {
            _mm256_rcp_ps(self)
        }
        #[inline(always)]
        unsafe fn abs(self) -> Self {
            _mm256_andnot_ps(_mm256_set1_ps(-0.0), self)
        }
        #[inline(always)]
        unsafe fn with_sign_of(self, x: Self) -> Self {
            _mm256_xor_ps(self, _mm256_and_ps(x, _mm256_set1_ps(-0.0)))
        }
        #[inline(always)]
        unsafe fn select_below(self, a: Self, thr: f32, small: Self) -> Self {
            let below = _mm256_cmp_ps::<_CMP_LT_OQ>(a, _mm256_set1_ps(thr));
            _mm256_blendv_ps(self, small, below)
        }
    }

    /// The polynomial with coefficients `c` (highest degree first) at `x`, in Horner form: one fused
    /// multiply-add per coefficient after the first.
    #[inline(always)]
    unsafe fn horner<V: Lanes>(x: V, c: &[f32]) -> V {
        // SAFETY: as `exp`.
        unsafe {
            c[1..]
                .iter()
                .fold(V::splat(c[0]), |p, c| p.fmadd(x, V::splat(*c)))
        }
    }

    /// e^x (clamped as [`crate::fastmath::exp`]).
    #[inline(always)]
    unsafe fn exp<V: Lanes>(x: V) -> V {
        // SAFETY: the caller runs on V's instruction set (the contract of every `Lanes` method).
        unsafe {
            let x = x.clamp(EXP_LO, EXP_HI);
            let (n, t) = x.exp_split(LOG2E);
            let r = n.fnmadd(V::splat(LN2_HI), x);
            let r = n.fnmadd(V::splat(LN2_LO), r);
            horner(r, &EXP_P)
                .fmadd(r.mul(r), r)
                .add(V::splat(1.0))
                .scale(n, t)
        }
    }

    /// 1/d for d ≥ 1: the hardware estimate and one Newton step.
    #[inline(always)]
    unsafe fn recip<V: Lanes>(d: V) -> V {
        // SAFETY: as `exp`.
        unsafe {
            let r = d.recip_estimate();
            r.mul(d.fnmadd(r, V::splat(2.0)))
        }
    }

    #[inline(always)]
    unsafe fn sigmoid<V: Lanes>(x: V) -> V {
        // SAFETY: as `exp`.
        unsafe { recip(exp(x.mul(V::splat(-1.0))).add(V::splat(1.0))) }
    }

    #[inline(always)]
    unsafe fn tanh<V: Lanes>(x: V) -> V {
        // SAFETY: as `exp`.
        unsafe {
            let a = x.abs();
            let r = recip(exp(a.add(a)).add(V::splat(1.0)));
            let big = V::splat(2.0).fnmadd(r, V::splat(1.0)).with_sign_of(x);
            let z = x.mul(x);
            let p = horner(z, &TANH_P);
            big.select_below(a, TANH_SMALL, p.mul(z).fmadd(x, x))
        }
    }

    /// ln 2 rounded to f32, for the one-constant reduction of [`exp_lean`].
    const LN2: f32 = std::f32::consts::LN_2;

    /// A degree-5 polynomial for e^r on |r| ≤ ln2/2, highest degree first: minimax in relative error
    /// (fitted by iteratively reweighted least squares; 7.5·10⁻⁸ in exact arithmetic, 1.9·10⁻⁷ in f32
    /// Horner form), where Cephes' `expf` spends two more multiplies and an add on 1 + r + r²·P(r).
    const EXP5: [f32; 6] = [
        8.297_655e-3,
        4.191_538e-2,
        1.666_757_5e-1,
        4.999_889_5e-1,
        9.999_997e-1,
        1.000_000_1,
    ];

    /// [`EXP5`] at −s: its odd coefficients negated.
    const EXP5_NEG: [f32; 6] = [-EXP5[0], EXP5[1], -EXP5[2], EXP5[3], -EXP5[4], EXP5[5]];

    /// e^(−x) for inference's sigmoid: one multiply-add of range reduction (its error, n·2·10⁻⁹,
    /// matters only where σ has saturated) and [`EXP5`] in Horner form: five multiply-adds after the
    /// reduction, where [`exp`] takes nine operations. The negation is folded into the constants (the
    /// reduced argument is s = x + n·ln2 = −r, and the polynomial is read at −s), which changes no bit
    /// for any x but NaN: the clamp takes a NaN to its lower bound, now −88.3 where it was −87.3 for
    /// −x (the reader's and the server's checks keep NaN out of every gate).
    #[inline(always)]
    unsafe fn exp_neg_lean<V: Lanes>(x: V) -> V {
        // SAFETY: as `exp`.
        unsafe {
            let x = x.clamp(-EXP_HI, -EXP_LO);
            let (n, t) = x.exp_split(-LOG2E);
            let s = n.fmadd(V::splat(LN2), x);
            horner(s, &EXP5_NEG).scale_normal(n, t)
        }
    }

    /// σ(x) on [`exp_neg_lean`], for the inference step only (the trainer keeps [`sigmoid`]): its
    /// relative error is at most `exp`'s plus the reciprocal's, and the tests bound it at 6·10⁻⁷.
    #[inline(always)]
    unsafe fn sigmoid_lean<V: Lanes>(x: V) -> V {
        // SAFETY: as `exp`.
        unsafe { recip(exp_neg_lean(x).add(V::splat(1.0))) }
    }

    /// tanh as `2·σ(2x) − 1` on [`sigmoid_lean`]: one `exp`, no branch, an absolute error of about 10⁻⁶.
    #[inline(always)]
    unsafe fn tanh_by_sigmoid<V: Lanes>(x: V) -> V {
        // SAFETY: as `exp`.
        unsafe { sigmoid_lean(x.add(x)).fmadd(V::splat(2.0), V::splat(-1.0)) }
    }

    /// See [`super::cell_infer_approx`]. Two passes: the first activates every gate of every row in
    /// place, the second updates the cell and the hidden state. Each iteration of a pass is short and
    /// independent of the others, so the out-of-order core overlaps the long `exp` chains of many of
    /// them; with the cell update in the same iteration as its gates, each iteration waited on its
    /// own gates' chains (the loop was latency bound). The arithmetic is unchanged.
    #[inline(always)]
    unsafe fn cell_infer<V: Lanes>(
        gt: &mut [f32],
        bias: &[f32],
        ct: &mut [f32],
        fresh: bool,
        ht: &mut [f32],
        ldh: usize,
        h: usize,
    ) {
        let g4 = 4 * h;
        let rows = gt.len() / g4;
        let (g, b) = (gt.as_mut_ptr(), bias.as_ptr());
        let (c, hh) = (ct.as_mut_ptr(), ht.as_mut_ptr());
        // SAFETY (both passes): every lane the masks keep lies inside row j of its slice (the caller
        // checked the sizes); the caller runs on V's instruction set.
        for j in 0..rows {
            unsafe {
                let g = g.add(j * g4);
                activate_gates::<V, false>(g, b, h);
            }
        }
        for j in 0..rows {
            unsafe {
                let g = g.add(j * g4);
                for k in (0..h).step_by(V::N) {
                    let m = V::mask(k, h);
                    let gate = |q: usize| V::load(m, g.add(q * h + k));
                    // The candidate gate holds σ(2x): tanh(x) = 2·σ(2x) − 1.
                    let gc = gate(3).fmadd(V::splat(2.0), V::splat(-1.0));
                    let at = j * h + k;
                    let cn = if fresh {
                        gate(0).mul(gc)
                    } else {
                        gate(2).fmadd(V::load(m, c.add(at)), gate(0).mul(gc))
                    };
                    cn.store(m, c.add(at));
                    gate(1)
                        .mul(tanh_by_sigmoid(cn))
                        .store(m, hh.add(j * ldh + k));
                }
            }
        }
    }

    /// Activates one row's gates in place (`g`: pre-activations i, o, f, c of `h` units each, `b` their
    /// biases). When `TANH` (the trainer's step): σ(x + b) for i, o and f and `tanh(x + b)` for c.
    /// Otherwise (inference's): [`sigmoid_lean`] of x + b for i, o and f and of 2(x + b) for c (the
    /// step's `2·σ(2x) − 1` before its last multiply-add).
    ///
    /// # Safety
    /// `g` and `b` must hold `4h` values; the CPU must run V's instruction set.
    #[inline(always)]
    unsafe fn activate_gates<V: Lanes, const TANH: bool>(g: *mut f32, b: *const f32, h: usize) {
        // The four gates of the same units side by side: four independent chains in one loop body.
        for k in (0..h).step_by(V::N) {
            let m = V::mask(k, h);
            for q in 0..4 {
                // SAFETY: the mask keeps every lane inside the row (the caller's contract).
                unsafe {
                    let at = q * h + k;
                    let x = V::load(m, g.add(at)).add(V::load(m, b.add(at)));
                    let y = match (q, TANH) {
                        (3, true) => tanh(x),
                        (3, false) => sigmoid_lean(x.add(x)),
                        (_, true) => sigmoid(x),
                        (_, false) => sigmoid_lean(x),
                    };
                    y.store(m, g.add(at));
                }
            }
        }
    }

    /// Inference's σ, for [`map`] (only the tests map it over a slice).
    pub(super) const SIGMOID_LEAN: u8 = 2;

    /// `v = f(v)` for the function `F` names ([`super::SIGMOID`], [`TANH`] or [`SIGMOID_LEAN`]).
    #[inline(always)]
    unsafe fn map<V: Lanes, const F: u8>(v: &mut [f32]) {
        let n = v.len();
        let p = v.as_mut_ptr();
        for k in (0..n).step_by(V::N) {
            // SAFETY: the mask keeps every lane inside `v`; the caller runs on V's instruction set.
            unsafe {
                let m = V::mask(k, n);
                let x = V::load(m, p.add(k));
                let y = match F {
                    TANH => tanh(x),
                    SIGMOID_LEAN => sigmoid_lean(x),
                    _ => sigmoid(x),
                };
                y.store(m, p.add(k));
            }
        }
    }

    /// See [`super::cell_forward_approx`]. Two passes, as [`cell_infer`]: the gates of every row
    /// activated in place, then the cell, `tanh(c)` and the hidden state.
    #[inline(always)]
    unsafe fn cell<V: Lanes>(
        gt: &mut [f32],
        bias: &[f32],
        c_prev: Option<&[f32]>,
        ct: &mut [f32],
        tct: &mut [f32],
        ht: &mut [f32],
        h: usize,
    ) {
        let g4 = 4 * h;
        let rows = gt.len() / g4;
        let (g, b) = (gt.as_mut_ptr(), bias.as_ptr());
        let (c, tc, hh) = (ct.as_mut_ptr(), tct.as_mut_ptr(), ht.as_mut_ptr());
        let cp = c_prev.map(|c| c.as_ptr());
        // SAFETY (both passes): every lane the masks keep lies inside row j of its slice (the caller
        // checked the sizes); masked lanes are neither read nor written; the caller runs on V's
        // instruction set.
        for j in 0..rows {
            unsafe { activate_gates::<V, true>(g.add(j * g4), b, h) };
        }
        for j in 0..rows {
            unsafe {
                let g = g.add(j * g4);
                for k in (0..h).step_by(V::N) {
                    let m = V::mask(k, h);
                    let gate = |q: usize| V::load(m, g.add(q * h + k));
                    let at = j * h + k;
                    let (gi, gc) = (gate(0), gate(3));
                    let cn = match cp {
                        Some(cp) => gate(2).fmadd(V::load(m, cp.add(at)), gi.mul(gc)),
                        None => gi.mul(gc),
                    };
                    let t = tanh(cn);
                    cn.store(m, c.add(at));
                    t.store(m, tc.add(at));
                    gate(1).mul(t).store(m, hh.add(at));
                }
            }
        }
    }

    /// The entry points for one instruction set on lanes `$v`: `$map` (`v = f(v)`, `F` naming f as for
    /// [`map`]), `$cell` (see [`super::cell_forward_approx`]) and `$infer` (see
    /// [`super::cell_infer_approx`]).
    macro_rules! entry_points {
        ($feature:literal, $v:ty, $map:ident, $cell:ident, $infer:ident) => {
            /// # Safety
            #[doc = concat!("The CPU must support ", $feature, ".")]
            #[target_feature(enable = $feature)]
            pub(super) unsafe fn $map<const F: u8>(v: &mut [f32]) {
                // SAFETY: the instruction set is enabled here.
                unsafe { map::<$v, F>(v) }
            }

            /// # Safety
            #[doc = concat!("The CPU must support ", $feature, "; the slices must hold `rows × 4h` (`gt`),")]
            /// `4h` (`bias`) and `rows × h` (the others) values.
            #[target_feature(enable = $feature)]
            pub(super) unsafe fn $cell(
                gt: &mut [f32],
                bias: &[f32],
                c_prev: Option<&[f32]>,
                ct: &mut [f32],
                tct: &mut [f32],
                ht: &mut [f32],
                h: usize,
            ) {
                // SAFETY: the instruction set is enabled here; the caller's sizes.
                unsafe { cell::<$v>(gt, bias, c_prev, ct, tct, ht, h) }
            }

            /// # Safety
            #[doc = concat!("The CPU must support ", $feature, "; the slices must hold `rows × 4h` (`gt`),")]
            /// `4h` (`bias`) and `rows × h` (`ct`) values, and `ht` rows of `h` at a stride of `ldh`.
            #[target_feature(enable = $feature)]
            pub(super) unsafe fn $infer(
                gt: &mut [f32],
                bias: &[f32],
                ct: &mut [f32],
                fresh: bool,
                ht: &mut [f32],
                ldh: usize,
                h: usize,
            ) {
                // SAFETY: the instruction set is enabled here; the caller's sizes.
                unsafe { cell_infer::<$v>(gt, bias, ct, fresh, ht, ldh, h) }
            }
        };
    }

    entry_points!("avx512f", __m512, map512, cell512, cell_infer512);
    entry_points!("avx2,fma", __m256, map256, cell256, cell_infer256);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every fast path this CPU has (the portable one, which is exact, included).
    fn kernels() -> Vec<Kernel> {
        Kernel::available().collect()
    }

    /// A dense grid over [lo, hi], the tanh branch point and its neighbours, and the saturation ends.
    fn grid() -> Vec<f32> {
        let mut v: Vec<f32> = (0..=200_000)
            .map(|k| -40.0 + 80.0 * k as f32 / 200_000.0)
            .collect();
        for p in [
            0.0f32, 0.625, -0.625, 1e-6, -1e-6, 1e-30, 87.0, -87.0, 200.0, -200.0,
        ] {
            let mut q = p;
            for _ in 0..8 {
                v.push(q);
                q = f32::from_bits(q.to_bits() + 1);
            }
        }
        // 3 past a multiple of 16 and of 8, so the masked tails run.
        v.extend([0.3, -0.7, 2.5]);
        v
    }

    #[test]
    fn approximate_sigmoid_is_within_4e7_of_libm_on_every_kernel() {
        let xs = grid();
        for kernel in kernels() {
            let mut v = xs.clone();
            sigmoid_slice_approx(kernel, &mut v);
            for (x, y) in xs.iter().zip(&v) {
                let want = 1.0 / (1.0 + (-(*x as f64)).exp());
                let err = (*y as f64 - want).abs();
                assert!(
                    err <= 4e-7 * want.max(1e-30) + 1e-38,
                    "{kernel} sigmoid({x}) = {y}, libm {want}"
                );
            }
        }
    }

    #[test]
    fn the_inference_sigmoid_is_within_6e7_of_libm_on_every_fast_kernel() {
        let xs = grid();
        for kernel in kernels() {
            let mut v = xs.clone();
            match kernel {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `kernels()` lists only what this CPU runs.
                Kernel::Avx512 => unsafe { x86::map512::<{ x86::SIGMOID_LEAN }>(&mut v) },
                #[cfg(target_arch = "x86_64")]
                // SAFETY: as above.
                Kernel::Avx2Fma => unsafe { x86::map256::<{ x86::SIGMOID_LEAN }>(&mut v) },
                _ => continue,
            }
            for (x, y) in xs.iter().zip(&v) {
                let want = 1.0 / (1.0 + (-(*x as f64)).exp());
                let err = (*y as f64 - want).abs() / want.max(1e-30);
                assert!(err <= 6e-7, "{kernel} sigmoid_lean({x}) = {y}, libm {want}");
            }
        }
    }

    #[test]
    fn approximate_tanh_is_within_4e7_of_libm_on_every_kernel_and_odd_and_exact_at_zero() {
        let xs = grid();
        for kernel in kernels() {
            let mut v = xs.clone();
            tanh_slice_approx(kernel, &mut v);
            for (x, y) in xs.iter().zip(&v) {
                let want = (*x as f64).tanh();
                let err = (*y as f64 - want).abs();
                assert!(
                    err <= 4e-7 * want.abs(),
                    "{kernel} tanh({x}) = {y}, libm {want}"
                );
            }
            let mut w: Vec<f32> = xs.iter().map(|x| -x).collect();
            tanh_slice_approx(kernel, &mut w);
            for ((x, y), z) in xs.iter().zip(&v).zip(&w) {
                assert_eq!(*z, -*y, "{kernel}: tanh(−{x}) ≠ −tanh({x})");
            }
        }
    }

    #[test]
    fn the_inference_cell_step_updates_the_cell_in_place_within_2e6_of_the_exact_step_and_writes_h_at_its_stride_on_every_kernel(
    ) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        for kernel in kernels() {
            for h in [1usize, 5, 8, 16, 17, 100] {
                let rows = 3;
                let gates: Vec<f32> = (0..rows * 4 * h)
                    .map(|_| rng.random_range(-6.0..6.0))
                    .collect();
                let bias: Vec<f32> = (0..4 * h).map(|_| rng.random_range(-1.0..1.0)).collect();
                let prev: Vec<f32> = (0..rows * h).map(|_| rng.random_range(-3.0..3.0)).collect();
                for fresh in [true, false] {
                    let (mut g, mut c, mut tc, mut hh) = (
                        gates.clone(),
                        vec![0.0; rows * h],
                        vec![0.0; rows * h],
                        vec![0.0; rows * h],
                    );
                    let c_prev = (!fresh).then_some(&prev[..]);
                    cell_forward_impl(&mut g, &bias, c_prev, &mut c, &mut tc, &mut hh, h);
                    // The previous cells in place, and a sentinel past the rows on both outputs; h
                    // rows at a stride of h + 3, whose gaps hold the sentinel too.
                    let ldh = h + 3;
                    let mut ci = prev.clone();
                    ci.push(9.0);
                    let mut strided = vec![9.0; rows * ldh + 1];
                    cell_infer_approx(
                        kernel,
                        &mut gates.clone(),
                        &bias,
                        &mut ci,
                        fresh,
                        &mut strided,
                        ldh,
                        h,
                    );
                    let mut hi: Vec<f32> = (0..rows)
                        .flat_map(|j| strided[j * ldh..j * ldh + h].to_vec())
                        .collect();
                    hi.push(strided[rows * ldh]);
                    for j in 0..rows {
                        assert!(
                            strided[j * ldh + h..(j + 1) * ldh]
                                .iter()
                                .all(|&v| v == 9.0),
                            "{kernel} h={h}: wrote outside row {j}'s h"
                        );
                    }
                    for (name, x, y) in [("c", &ci, &c), ("h", &hi, &hh)] {
                        for (k, (p, q)) in x.iter().zip(y.iter()).enumerate() {
                            assert!(
                                (p - q).abs() <= 2e-6 * q.abs().max(1.0),
                                "{kernel} h={h} fresh={fresh} {name}[{k}]: {p} vs {q}"
                            );
                        }
                    }
                    if kernel == Kernel::Portable {
                        assert_eq!(&ci[..rows * h], &c[..], "portable h={h}: the exact cells");
                        assert_eq!(&hi[..rows * h], &hh[..], "portable h={h}: the exact h");
                    }
                    assert_eq!(ci[rows * h], 9.0, "{kernel} h={h}: wrote past the cells");
                    assert_eq!(hi[rows * h], 9.0, "{kernel} h={h}: wrote past h");
                }
            }
        }
    }

    #[test]
    fn the_approximate_cell_step_stays_within_1e6_of_the_exact_one_and_writes_only_its_rows() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        for kernel in kernels() {
            for h in [1usize, 5, 8, 16, 17, 100] {
                let rows = 3;
                let gates: Vec<f32> = (0..rows * 4 * h)
                    .map(|_| rng.random_range(-6.0..6.0))
                    .collect();
                let bias: Vec<f32> = (0..4 * h).map(|_| rng.random_range(-1.0..1.0)).collect();
                let prev: Vec<f32> = (0..rows * h).map(|_| rng.random_range(-3.0..3.0)).collect();
                for first in [true, false] {
                    let c_prev = (!first).then_some(&prev[..]);
                    let run = |approx: bool| {
                        let mut g = gates.clone();
                        // One sentinel past every output row, which neither step may touch.
                        let (mut c, mut tc, mut hh) = (
                            vec![9.0; rows * h + 1],
                            vec![9.0; rows * h + 1],
                            vec![9.0; rows * h + 1],
                        );
                        if approx {
                            cell_forward_approx(
                                kernel, &mut g, &bias, c_prev, &mut c, &mut tc, &mut hh, h,
                            );
                        } else {
                            cell_forward_impl(&mut g, &bias, c_prev, &mut c, &mut tc, &mut hh, h);
                        }
                        (g, c, tc, hh)
                    };
                    let (a, b) = (run(true), run(false));
                    for (name, x, y) in [
                        ("gates", &a.0, &b.0),
                        ("c", &a.1, &b.1),
                        ("tanh c", &a.2, &b.2),
                        ("h", &a.3, &b.3),
                    ] {
                        assert_eq!(x.len(), y.len());
                        for (k, (p, q)) in x.iter().zip(y).enumerate() {
                            assert!(
                                (p - q).abs() <= 1e-6 * q.abs().max(1.0),
                                "{kernel} h={h} {name}[{k}]: {p} vs {q}"
                            );
                        }
                    }
                    assert_eq!(a.1[rows * h], 9.0, "{kernel} h={h}: wrote past the cells");
                    assert_eq!(
                        a.3[rows * h],
                        9.0,
                        "{kernel} h={h}: wrote past the hidden state"
                    );
                }
            }
        }
    }
}
