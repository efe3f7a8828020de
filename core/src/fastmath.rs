//! Branch-free single-precision `exp`, `sigmoid` and `tanh` for the trainer's inner loops, written so that
//! LLVM vectorises them (no libm calls, no `mul_add`, selects instead of branches). They are the Cephes
//! `expf` / `tanhf` algorithms: `exp` reduces `x = n·ln2 + r` (Cody–Waite, two-part ln2, round-to-nearest by
//! the 1.5·2²³ trick), evaluates a degree-6 polynomial on |r| ≤ ln2/2 and scales by 2ⁿ through the exponent
//! bits; `tanh` uses Cephes' odd polynomial for |x| < 0.625 and `1 − 2/(e^{2|x|} + 1)` above. Measured maximum
//! relative error against f64 libm (see the tests, which fail above 1e-6): `exp` < 3e-7 on [−87, 88],
//! `sigmoid` < 5e-7 on [−87, 87], `tanh` < 5e-7 on [−20, 20] (and exactly 0 at 0). Inputs are clamped, so
//! `exp` never returns inf/0 for finite input, `sigmoid` saturates to 0/1 and `tanh` to ±1.

/// Below this `exp` returns `exp(EXP_LO)` (2⁻¹²⁶ scale stays a normal number).
pub(crate) const EXP_LO: f32 = -87.3;
/// Above this `exp` returns `exp(EXP_HI)` (2¹²⁷ is the largest finite power of two).
pub(crate) const EXP_HI: f32 = 88.3;
pub(crate) const LOG2E: f32 = std::f32::consts::LOG2_E;
/// ln 2 split in two (Cephes): C1 is exact in few bits so `n·C1` is exact.
pub(crate) const LN2_HI: f32 = 0.693_359_4;
pub(crate) const LN2_LO: f32 = -2.121_944_4e-4;
/// 1.5·2²³: adding it rounds a float of magnitude < 2²² to an integer held in the low mantissa bits.
pub(crate) const ROUND_MAGIC: f32 = 12_582_912.0;
/// `exp`'s polynomial on the reduced argument, highest degree first (Cephes `expf`).
pub(crate) const EXP_P: [f32; 6] = [
    1.987_569_1e-4,
    1.398_2e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    1.666_666_5e-1,
    5e-1,
];
/// `tanh`'s odd polynomial in x² for |x| < [`TANH_SMALL`], highest degree first (Cephes `tanhf`).
pub(crate) const TANH_P: [f32; 5] = [
    -5.704_988_7e-3,
    2.063_909e-2,
    -5.373_971_6e-2,
    1.333_144_2e-1,
    -3.333_328_3e-1,
];
/// Below this |x| `tanh` uses the odd polynomial.
pub(crate) const TANH_SMALL: f32 = 0.625;

/// e^x for finite x (clamped to [−87.3, 88.3]); relative error < 3e-7.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = if x < EXP_LO { EXP_LO } else { x };
    let x = if x > EXP_HI { EXP_HI } else { x };
    let t = x * LOG2E + ROUND_MAGIC;
    let n = t - ROUND_MAGIC;
    let r = x - n * LN2_HI;
    let r = r - n * LN2_LO;
    let z = r * r;
    let p = EXP_P[1..].iter().fold(EXP_P[0], |p, c| p * r + c);
    let y = p * z + r + 1.0;
    // The low mantissa bits of `t` hold n (two's complement around 0x4B40_0000).
    let n_int = t.to_bits().wrapping_sub(0x4B40_0000);
    let scale = f32::from_bits(n_int.wrapping_add(127) << 23);
    y * scale
}

/// 1 / (1 + e^−x); relative error < 5e-7.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// tanh x; relative error < 5e-7, exact at 0.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    let a = if x < 0.0 { -x } else { x };
    // Large branch: 1 − 2/(e^{2a} + 1), sign restored.
    let e = exp(a + a);
    let big = 1.0 - 2.0 / (e + 1.0);
    let big = if x < 0.0 { -big } else { big };
    // Small branch: Cephes' odd polynomial.
    let z = x * x;
    let small = TANH_P[1..].iter().fold(TANH_P[0], |p, c| p * z + c) * z * x + x;
    if a < TANH_SMALL {
        small
    } else {
        big
    }
}

/// `v[k] = sigmoid(v[k])` for all k.
#[inline(always)]
pub fn sigmoid_slice(v: &mut [f32]) {
    for x in v.iter_mut() {
        *x = sigmoid(*x);
    }
}

/// `v[k] = tanh(v[k])` for all k.
#[inline(always)]
pub fn tanh_slice(v: &mut [f32]) {
    for x in v.iter_mut() {
        *x = tanh(*x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f32, b: f64) -> f64 {
        let d = (a as f64 - b).abs();
        if b == 0.0 {
            d
        } else {
            d / b.abs()
        }
    }

    /// Dense grid over [lo, hi] plus the f32 neighbours of a few awkward points.
    fn grid(lo: f32, hi: f32, n: usize) -> Vec<f32> {
        let mut v: Vec<f32> = (0..=n)
            .map(|k| lo + (hi - lo) * k as f32 / n as f32)
            .collect();
        for p in [
            0.0f32,
            0.625,
            -0.625,
            1e-6,
            -1e-6,
            1e-30,
            0.346_573_6,
            10.0,
            -10.0,
        ] {
            let mut q = p;
            for _ in 0..8 {
                v.push(q);
                q = f32::from_bits(q.to_bits() + 1);
            }
        }
        v.retain(|x| *x >= lo && *x <= hi);
        v
    }

    #[test]
    fn exp_matches_libm_within_3e7_relative() {
        let worst = grid(-87.0, 88.0, 2_000_000)
            .into_iter()
            .map(|x| rel(exp(x), (x as f64).exp()))
            .fold(0.0, f64::max);
        assert!(worst < 3e-7, "max relative error {worst:e}");
    }

    #[test]
    fn sigmoid_matches_libm_within_5e7_relative() {
        let worst = grid(-87.0, 87.0, 2_000_000)
            .into_iter()
            .map(|x| rel(sigmoid(x), 1.0 / (1.0 + (-(x as f64)).exp())))
            .fold(0.0, f64::max);
        assert!(worst < 5e-7, "max relative error {worst:e}");
    }

    #[test]
    fn tanh_matches_libm_within_5e7_relative() {
        let worst = grid(-20.0, 20.0, 2_000_000)
            .into_iter()
            .map(|x| rel(tanh(x), (x as f64).tanh()))
            .fold(0.0, f64::max);
        assert!(worst < 5e-7, "max relative error {worst:e}");
        assert_eq!(tanh(0.0), 0.0);
    }

    #[test]
    fn saturation_is_finite_and_monotone_at_the_ends() {
        assert!(exp(1e30).is_finite() && exp(-1e30) > 0.0);
        assert_eq!(sigmoid(200.0), 1.0);
        assert!(sigmoid(-200.0) >= 0.0 && sigmoid(-200.0) < 1e-37);
        assert_eq!(tanh(50.0), 1.0);
        assert_eq!(tanh(-50.0), -1.0);
        let mut v = [-3.0f32, 0.0, 3.0];
        sigmoid_slice(&mut v);
        assert!(v[0] < v[1] && v[1] == 0.5 && v[1] < v[2]);
        let mut w = [-3.0f32, 0.0, 3.0];
        tanh_slice(&mut w);
        assert!(w[0] < 0.0 && w[1] == 0.0 && w[2] > 0.0);
    }
}
