//! Whether a tendon layout gives D (eq. 27) full row rank m: the one mechanics question the
//! configuration check asks. A leaf: it imports nothing, so `config` may call it without a cycle.

/// Whether D has full row rank m for tendons at `pts` (planar: `[d, 0]`) \[m\]:
/// planar, two distinct offsets; spatial, three positions not on one line. Tolerances
/// are relative to the largest coordinate, so a small catheter is judged like a big one.
pub fn full_row_rank(pts: &[[f64; 2]], spatial: bool) -> bool {
    let scale = pts.iter().map(|p| p[0].abs().max(p[1].abs())).fold(0.0, f64::max).max(1e-12);
    if !spatial {
        return pts.iter().any(|p| (p[0] - pts[0][0]).abs() > 1e-9 * scale);
    }
    let tol = 1e-9 * scale * scale;
    for i in 0..pts.len() {
        for j in i + 1..pts.len() {
            for k in j + 1..pts.len() {
                let (a, b, c) = (pts[i], pts[j], pts[k]);
                let cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
                if cross.abs() > tol {
                    return true;
                }
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::full_row_rank;

    #[test]
    fn rank_of_d() {
        // Planar: two distinct offsets, at any scale.
        assert!(full_row_rank(&[[1e-3, 0.0], [0.0, 0.0]], false));
        assert!(full_row_rank(&[[1e-6, 0.0], [1e-6, 0.0], [-1e-6, 0.0]], false));
        assert!(!full_row_rank(&[[1e-3, 0.0], [1e-3, 0.0]], false));
        // Spatial: three positions off one line.
        assert!(full_row_rank(&[[1e-3, 0.0], [0.0, 1e-3], [-1e-3, 0.0]], true));
        assert!(!full_row_rank(&[[1e-3, 1e-3], [0.0, 0.0], [-1e-3, -1e-3]], true));
        assert!(!full_row_rank(&[[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]], true));
    }
}
