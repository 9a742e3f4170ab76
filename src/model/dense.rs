//! The model's small dense algebra: 2- and 3-vectors, 3 x 3 rotations, and the leading
//! m x m blocks of fixed-size square matrices (`[[f64; N]; N]`, N = [`M_MAX`] or 3), with
//! no allocation (but [`invert_small`] beyond m = 3, built once per design).
//!
//! Every function evaluates its formula in the order written here, and nothing else in the
//! model repeats one: two results computed the same way are the same to the bit. Where two
//! operations look alike but differ in rounding they have names that say so: [`norm`]
//! sums the squares and may overflow, [`norm3_guarded`] rescales when they do; [`hypot`]
//! is the plain square root where it is safe and `f64::hypot` only where it is not (which
//! [`super::Q::kappa_norm`] uses everywhere, so the two are not interchangeable).

use super::M_MAX;

/// A point or vector in the base frame \[m\].
pub type Vec3 = [f64; 3];

/// A rotation, row-major: `r[i][c]` is component i (in the base frame) of the rotated
/// frame's axis c.
pub type Mat3 = [[f64; 3]; 3];

/// An [`M_MAX`] x [`M_MAX`] matrix of which the leading m x m block is used.
pub(crate) type MatM = [[f64; M_MAX]; M_MAX];

/// The identity rotation.
pub(crate) const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

// ---------------------------------------------------------------------------------------
// 2-vectors (curvatures, bending moments).

/// |(x, y)|: the square root of x^2 + y^2, with `f64::hypot`'s care (a few times the cost)
/// only where the squares overflow, underflow or are not numbers.
#[inline]
pub(crate) fn hypot(x: f64, y: f64) -> f64 {
    let s = x * x + y * y;
    if s.is_finite() && s > 1e-300 { s.sqrt() } else { x.hypot(y) }
}

/// a . b of 2-vectors.
pub(crate) fn dot2(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// The z component of a x b: a[0] b[1] - a[1] b[0].
pub(crate) fn cross2(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

// ---------------------------------------------------------------------------------------
// 3-vectors and rotations.

/// a + b.
pub(crate) fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// a - b.
pub(crate) fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// a s.
pub(crate) fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// a x b.
pub(crate) fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// The Euclidean length of `a`, finite for every finite `a` (the sum of squares overflows
/// past 1.3e154 m: then it is taken on `a` scaled by its largest component). Where the sum
/// is finite, the same as [`norm`]`(a, 3)`.
pub(crate) fn norm3_guarded(a: Vec3) -> f64 {
    let s = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
    if s.is_finite() {
        return s.sqrt();
    }
    let m = a[0].abs().max(a[1].abs()).max(a[2].abs());
    if !m.is_finite() {
        return m;
    }
    let (x, y, z) = (a[0] / m, a[1] / m, a[2] / m);
    m * (x * x + y * y + z * z).sqrt()
}

/// r v.
pub(crate) fn mul_v(r: &Mat3, v: Vec3) -> Vec3 {
    [
        r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
        r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
        r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
    ]
}

/// r^T v.
pub(crate) fn mul_tv(r: &Mat3, v: Vec3) -> Vec3 {
    [
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    ]
}

/// a b.
pub(crate) fn mul_m(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

// ---------------------------------------------------------------------------------------
// The leading m entries of fixed-size vectors and m x m blocks of fixed-size matrices.

/// a . b over the first m components, summed in order.
pub(crate) fn dot<const N: usize>(a: &[f64; N], b: &[f64; N], m: usize) -> f64 {
    (0..m).map(|r| a[r] * b[r]).sum()
}

/// The Euclidean length of the first m components: the square root of [`dot`]`(a, a, m)`,
/// no guard against overflow (see [`norm3_guarded`]).
pub(crate) fn norm<const N: usize>(a: &[f64; N], m: usize) -> f64 {
    dot(a, a, m).sqrt()
}

/// a v for the leading m x m block: each row's [`dot`] with v.
pub(crate) fn mul_nv<const N: usize>(a: &[[f64; N]; N], v: &[f64; N], m: usize) -> [f64; N] {
    let mut y = [0.0; N];
    for i in 0..m {
        y[i] = (0..m).map(|k| a[i][k] * v[k]).sum();
    }
    y
}

/// `f(args.., m)` with m a constant in each arm for the dimensions designs have (one to
/// four sections, planar or spatial), so that the compiler unrolls the m-long loops of an
/// `#[inline(always)]` `f`; the same arithmetic in the same order as with m unknown.
macro_rules! by_dim {
    ($f:ident($($a:expr),*), $m:expr) => {
        match $m {
            2 => $f($($a,)* 2),
            3 => $f($($a,)* 3),
            4 => $f($($a,)* 4),
            6 => $f($($a,)* 6),
            8 => $f($($a,)* 8),
            9 => $f($($a,)* 9),
            12 => $f($($a,)* 12),
            m => $f($($a,)* m),
        }
    };
}

pub(crate) use by_dim;

/// a b for the leading m x m blocks (a's zeros skipped). Always inlined: its callers fix m
/// with [`by_dim`].
#[inline(always)]
pub(crate) fn mul_n(a: &MatM, b: &MatM, m: usize) -> MatM {
    let mut c = [[0.0; M_MAX]; M_MAX];
    for i in 0..m {
        for k in 0..m {
            if a[i][k] != 0.0 {
                for j in 0..m {
                    c[i][j] += a[i][k] * b[k][j];
                }
            }
        }
    }
    c
}

/// P H P for symmetric P and H (leading m x m blocks): H P, then P of it on and above
/// the diagonal, mirrored.
pub(crate) fn project(p: &MatM, h: &MatM, m: usize) -> MatM {
    by_dim!(project_in(p, h), m)
}

#[inline(always)]
fn project_in(p: &MatM, h: &MatM, m: usize) -> MatM {
    let t = mul_n(h, p, m);
    let mut c = [[0.0; M_MAX]; M_MAX];
    for i in 0..m {
        for j in i..m {
            let v: f64 = (0..m).map(|k| p[i][k] * t[k][j]).sum();
            c[i][j] = v;
            c[j][i] = v;
        }
    }
    c
}

/// Solve the symmetric positive definite m x m system a x = b (Cholesky). When a is not
/// numerically positive definite: the first pivot that fails (its value s) and the vector
/// u = (-B^-1 b, 1, 0...) of the leading block [[B, b], [b^T, c]] where it failed, so
/// u^T a u = s: the witness that a is not positive definite.
///
/// Always inlined: its callers fix m with [`by_dim`].
#[inline(always)]
pub(crate) fn solve_spd(mut a: MatM, b: &[f64; M_MAX], m: usize) -> Result<[f64; M_MAX], (f64, [f64; M_MAX])> {
    // In place: L overwrites the lower triangle of a as it is computed (each entry read
    // before it is written).
    let l = &mut a;
    for i in 0..m {
        for j in 0..=i {
            let s = l[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if !(s > 1e-14 * l[i][i].abs()) {
                    // Row i of L so far is L_B^-1 b; B^-1 b = L_B^-T of it.
                    let mut u = [0.0; M_MAX];
                    for r in (0..i).rev() {
                        u[r] = (l[i][r] - (r + 1..i).map(|k| l[k][r] * u[k]).sum::<f64>()) / l[r][r];
                    }
                    for v in &mut u[..i] {
                        *v = -*v;
                    }
                    u[i] = 1.0;
                    return Err((s, u));
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut y = [0.0; M_MAX];
    for i in 0..m {
        y[i] = (b[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
    }
    let mut x = [0.0; M_MAX];
    for i in (0..m).rev() {
        x[i] = (y[i] - (i + 1..m).map(|k| l[k][i] * x[k]).sum::<f64>()) / l[i][i];
    }
    Ok(x)
}

/// The unit eigenvector of the most negative eigenvalue of the symmetric m x m block of
/// `a`, or `None` when none is below -1e-9 of the largest (fixed-size, no allocation).
pub(crate) fn most_negative_curvature(a: &MatM, m: usize) -> Option<[f64; M_MAX]> {
    let mat = nalgebra::SMatrix::<f64, M_MAX, M_MAX>::from_fn(|r, c| if r < m && c < m { a[r][c] } else { 0.0 });
    let eig = nalgebra::SymmetricEigen::new(mat);
    let top = eig.eigenvalues.iter().fold(0.0f64, |t, v| t.max(v.abs()));
    let (i, lam) = eig.eigenvalues.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1))?;
    if !(*lam < -1e-9 * top) {
        return None;
    }
    let mut v = [0.0; M_MAX];
    for r in 0..m {
        v[r] = eig.eigenvectors[(r, i)];
    }
    Some(v)
}

/// Inverse of the leading m x m block of an invertible matrix: closed forms for m <= 3
/// (one section), LU with partial pivoting beyond (several sections; built once per design).
pub(crate) fn invert_small<const N: usize>(a: &[[f64; N]; N], m: usize) -> [[f64; N]; N] {
    let mut out = [[0.0; N]; N];
    if m > 3 {
        let inv = nalgebra::DMatrix::from_fn(m, m, |r, c| a[r][c]).lu().try_inverse();
        let inv = inv.unwrap_or_else(|| nalgebra::DMatrix::from_element(m, m, f64::NAN));
        for (r, row) in out.iter_mut().enumerate().take(m) {
            for (c, v) in row.iter_mut().enumerate().take(m) {
                *v = inv[(r, c)];
            }
        }
        return out;
    }
    if m == 2 {
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        out[0][0] = a[1][1] / det;
        out[1][1] = a[0][0] / det;
        out[0][1] = -a[0][1] / det;
        out[1][0] = -a[1][0] / det;
    } else {
        let c = |i: usize, j: usize| {
            let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
            let (j1, j2) = ((j + 1) % 3, (j + 2) % 3);
            a[i1][j1] * a[i2][j2] - a[i1][j2] * a[i2][j1]
        };
        let det = a[0][0] * c(0, 0) + a[0][1] * c(0, 1) + a[0][2] * c(0, 2);
        for (i, row) in out.iter_mut().enumerate().take(3) {
            for (j, v) in row.iter_mut().enumerate().take(3) {
                *v = c(j, i) / det;
            }
        }
    }
    out
}

/// Solve the m x m system a x = b through [`invert_small`] (Cramer's rule for m <= 3):
/// [`mul_nv`] of the inverse and b.
pub(crate) fn solve_small<const N: usize>(a: &[[f64; N]; N], b: &[f64; N], m: usize) -> [f64; N] {
    mul_nv(&invert_small(a, m), b, m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A symmetric positive definite m x m block: B^T B + I of a fixed B.
    fn spd(m: usize) -> MatM {
        let b = |r: usize, c: usize| ((r * 7 + c * 3) % 5) as f64 - 2.0 + if r == c { 0.5 } else { 0.0 };
        let mut a = [[0.0; M_MAX]; M_MAX];
        for r in 0..m {
            for c in 0..m {
                a[r][c] = (0..m).map(|k| b(k, r) * b(k, c)).sum::<f64>() + if r == c { 1.0 } else { 0.0 };
            }
        }
        a
    }

    #[test]
    fn the_guarded_norm_is_the_plain_one_where_the_squares_are_finite() {
        for a in [[3.0, 4.0, 12.0], [1e-200, -2e-200, 0.0], [0.1, 0.2, 0.3], [-1e150, 1e150, 1.0]] {
            assert_eq!(norm3_guarded(a).to_bits(), norm(&a, 3).to_bits(), "{a:?}");
        }
        // Past 1.3e154 the plain sum overflows; the guarded one scales.
        let big = [3e200, 4e200, 0.0];
        assert_eq!(norm(&big, 3), f64::INFINITY);
        assert!((norm3_guarded(big) - 5e200).abs() <= 1e186);
        assert_eq!(norm3_guarded([f64::INFINITY, 0.0, 0.0]), f64::INFINITY);
    }

    #[test]
    fn hypot_is_the_plain_root_where_it_is_safe_and_f64_hypot_where_not() {
        assert_eq!(hypot(3.0, 4.0), 5.0);
        assert_eq!(hypot(0.3, -0.4).to_bits(), (0.3f64 * 0.3 + 0.4 * 0.4).sqrt().to_bits());
        for (x, y) in [(1e200, 1e200), (1e-200, 3e-200), (0.0, 0.0), (f64::NAN, 1.0)] {
            let (h, s) = (hypot(x, y), x.hypot(y));
            assert!(h.to_bits() == s.to_bits() || (h.is_nan() && s.is_nan()), "{x:e} {y:e}");
        }
        assert_eq!((dot2([1.0, 2.0], [3.0, -4.0]), cross2([1.0, 2.0], [3.0, -4.0])), (-5.0, -10.0));
    }

    #[test]
    fn rotations_compose_and_transpose() {
        let (c, s) = (0.6, 0.8);
        let rz: Mat3 = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
        let v = [1.0, 2.0, 3.0];
        let back = mul_tv(&rz, mul_v(&rz, v));
        assert!(norm3_guarded(sub(back, v)) < 1e-15);
        let r2 = mul_m(&rz, &rz);
        assert!(norm3_guarded(sub(mul_v(&r2, v), mul_v(&rz, mul_v(&rz, v)))) < 1e-15);
        assert_eq!(mul_m(&IDENTITY, &rz), rz);
        assert_eq!(cross([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]), [0.0, 0.0, 1.0]);
        assert_eq!(add(v, scale(v, -1.0)), [0.0; 3]);
    }

    #[test]
    fn solve_spd_solves_and_names_its_witness_when_not_positive_definite() {
        for m in [1, 2, 3, 6, M_MAX] {
            let a = spd(m);
            let b: [f64; M_MAX] = std::array::from_fn(|i| if i < m { 1.0 + i as f64 } else { 0.0 });
            let x = solve_spd(a, &b, m).expect("positive definite");
            let ax = mul_nv(&a, &x, m);
            assert!((0..m).all(|i| (ax[i] - b[i]).abs() < 1e-9 * (1.0 + b[i].abs())), "m {m}");
        }
        // Indefinite: the witness u has u^T a u equal to the failed pivot (< 0).
        let mut a = spd(4);
        a[2][2] = -50.0;
        let (s, u) = solve_spd(a, &[0.0; M_MAX], 4).expect_err("indefinite");
        assert!(s < 0.0);
        let uau = dot(&u, &mul_nv(&a, &u, 4), 4);
        assert!((uau - s).abs() < 1e-9 * s.abs(), "{uau} {s}");
    }

    #[test]
    fn the_inverse_solves_and_the_projection_is_p_h_p() {
        for m in [2, 3, 5] {
            let a = spd(m);
            let inv = invert_small(&a, m);
            let id = mul_n(&a, &inv, m);
            for r in 0..m {
                for c in 0..m {
                    let want = if r == c { 1.0 } else { 0.0 };
                    assert!((id[r][c] - want).abs() < 1e-12, "m {m}: {r} {c}");
                }
            }
            let b: [f64; M_MAX] = std::array::from_fn(|i| i as f64 - 1.5);
            assert_eq!(solve_small(&a, &b, m), mul_nv(&inv, &b, m));
        }
        let (h, m) = (spd(4), 4);
        let mut p = [[0.0; M_MAX]; M_MAX];
        for (r, row) in p.iter_mut().enumerate().take(3) {
            row[r] = 1.0;
        }
        let php = project(&p, &h, m);
        let direct = mul_n(&p, &mul_n(&h, &p, m), m);
        for r in 0..m {
            for c in 0..m {
                assert!((php[r][c] - direct[r][c]).abs() < 1e-12 && php[r][c] == php[c][r]);
            }
        }
    }

    #[test]
    fn the_most_negative_curvature_is_its_eigenvector() {
        let mut a = [[0.0; M_MAX]; M_MAX];
        (a[0][0], a[1][1], a[2][2]) = (1.0, -2.0, 3.0);
        let v = most_negative_curvature(&a, 3).expect("a negative eigenvalue");
        assert!((v[1].abs() - 1.0).abs() < 1e-12 && v[0].abs() < 1e-12 && v[2].abs() < 1e-12, "{v:?}");
        a[1][1] = 2.0;
        assert_eq!(most_negative_curvature(&a, 3), None);
    }
}
