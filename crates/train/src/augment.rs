//! Rotation augmentation: during training, the error vector `(e_x, e_y, e_z)` of every window is turned
//! by a random 3D rotation, drawn afresh for each window at each Adam step, so the model learns that the
//! *direction* of a deviation in the device frame does not matter, only its size and history. A
//! demonstration on one curve shows errors in few directions (perpendicular to that curve's tangents);
//! without this, a model can key on those directions and miss the same deviation on another curve.
//! It is exact on the normalised inputs because [`isotropic`] gives the three components one mean (0) and
//! one std, so rotating before or after the normalisation is the same. Pure: the rotation is a function of
//! `(seed, step, window)`.

use nalgebra::{Quaternion, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use iart_data::dataset::Normalizer;

/// A uniformly random rotation (row-major), a pure function of its three keys.
pub fn rotation(seed: u64, step: u64, window: u64) -> [[f32; 3]; 3] {
    let [w, x, y, z] = quaternion(seed, step, window);
    let r = UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z)).to_rotation_matrix();
    std::array::from_fn(|row| std::array::from_fn(|col| r[(row, col)] as f32))
}

/// The unit quaternion `[w, x, y, z]` of [`rotation`].
fn quaternion(seed: u64, step: u64, window: u64) -> [f64; 4] {
    let key = seed
        ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ window.wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    let mut rng = Pcg64Mcg::seed_from_u64(key);
    // A uniform point of the unit 3-sphere (rejection from the cube) is a uniform unit quaternion.
    loop {
        let q: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
        let n2: f64 = q.iter().map(|v| v * v).sum();
        if n2 > 1e-6 && n2 <= 1.0 {
            let n = n2.sqrt();
            break q.map(|v| v / n);
        }
    }
}

/// `norm` with the error vector's components given mean 0 and their common RMS as std, so that the
/// normalisation commutes with rotations of `(e_x, e_y, e_z)`. `ms` are the raw per-component means of
/// the squares (what `mean² + std²` was).
pub fn isotropic(norm: &Normalizer) -> Normalizer {
    let ms: f32 = (0..3)
        .map(|f| norm.mean[f] * norm.mean[f] + norm.std[f] * norm.std[f])
        .sum::<f32>()
        / 3.0;
    let mut out = *norm;
    let s = ms.sqrt().max(iart_data::dataset::STD_FLOOR);
    for f in 0..3 {
        out.mean[f] = 0.0;
        out.std[f] = s;
    }
    out
}

/// Whether `norm` treats the three error components alike (mean 0, one std), as the augmentation needs.
pub fn is_isotropic(norm: &Normalizer) -> bool {
    (0..3).all(|f| norm.mean[f] == 0.0 && norm.std[f] == norm.std[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(r: &[[f32; 3]; 3]) -> f32 {
        r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0])
    }

    #[test]
    fn rotations_are_proper_orthogonal_deterministic_and_varied() {
        let mut first_rows = Vec::new();
        for w in 0..200u64 {
            let r = rotation(7, 3, w);
            assert_eq!(r, rotation(7, 3, w), "pure in its keys");
            for a in 0..3 {
                for b in 0..3 {
                    let d: f32 = (0..3).map(|k| r[a][k] * r[b][k]).sum();
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!((d - want).abs() < 1e-5, "R Rᵀ = I at ({a},{b}): {d}");
                }
            }
            assert!((det(&r) - 1.0).abs() < 1e-5, "a rotation, not a reflection");
            first_rows.push(r[0][0]);
        }
        assert_ne!(
            rotation(7, 3, 0),
            rotation(7, 4, 0),
            "a new rotation each step"
        );
        // Uniform rotations: R₀₀ is uniform on [−1, 1], so its mean is near 0 and it takes both signs.
        let mean = first_rows.iter().sum::<f32>() / first_rows.len() as f32;
        assert!(mean.abs() < 0.15, "mean of R00 {mean}");
        assert!(first_rows.iter().any(|v| *v < -0.5) && first_rows.iter().any(|v| *v > 0.5));
    }

    #[test]
    fn the_matrix_turns_a_vector_as_its_quaternion_does() {
        // q ⊗ (0, v) ⊗ q̄ by hand (Hamilton product), independent of nalgebra: pins that the matrix is the
        // active rotation of the quaternion drawn, row-major.
        let mul = |a: [f64; 4], b: [f64; 4]| {
            [
                a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
            ]
        };
        for w in 0..20 {
            let q = quaternion(11, 5, w);
            let conj = [q[0], -q[1], -q[2], -q[3]];
            let r = rotation(11, 5, w);
            for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, -2.0, 0.7]] {
                let turned = mul(mul(q, [0.0, v[0], v[1], v[2]]), conj);
                for (row, want) in r.iter().zip(&turned[1..]) {
                    let got: f64 = row.iter().zip(&v).map(|(a, b)| f64::from(*a) * b).sum();
                    assert!((got - want).abs() < 1e-5, "{got} vs {want}");
                }
            }
        }
    }

    #[test]
    fn isotropic_normalisation_commutes_with_rotation() {
        let norm = Normalizer {
            rc_max: 100.0,
            mean: [1.0, -2.0, 0.5, 4.0, 50.0, 30.0, 0.8],
            std: [2.0, 3.0, 1.0, 2.0, 25.0, 10.0, 0.4],
        };
        let iso = isotropic(&norm);
        assert!(is_isotropic(&iso) && !is_isotropic(&norm));
        assert_eq!(iso.mean[3..], norm.mean[3..], "other features untouched");
        let want = ((1.0 + 4.0 + 4.0 + 9.0 + 0.25 + 1.0) / 3.0f32).sqrt();
        assert!((iso.std[0] - want).abs() < 1e-6);
        let raw = [3.0, -1.0, 2.0, 3.74, 40.0, 20.0, 1.0];
        let r = rotation(1, 2, 3);
        let mut rotated = raw;
        for a in 0..3 {
            rotated[a] = (0..3).map(|k| r[a][k] * raw[k]).sum();
        }
        let (n_then_r, r_then_n) = (iso.apply(&raw), iso.apply(&rotated));
        for a in 0..3 {
            let v: f32 = (0..3).map(|k| r[a][k] * n_then_r[k]).sum();
            assert!((v - r_then_n[a]).abs() < 1e-5);
        }
    }
}
