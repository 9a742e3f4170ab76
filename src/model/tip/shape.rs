//! The whole backbone in the base frame, for viewers: each section's tip frame
//! ([`section_frames`]) and points along the chained arcs ([`backbone`]), from the same
//! arcs (T1, T2) and chain (T3) as [`super::tip_frame`].

use super::kinematics::{Chain, local};
use crate::model::dense::{IDENTITY, Mat3, Vec3, add, mul_m, mul_v};
use crate::model::{Manipulator, Q, S_MAX};

/// Each section's tip: position \[m\] and orientation (columns: the frame's axes in the base
/// frame) at q; entry j is section j's (the last of the design's k is the tip), entries
/// from k on are the identity at the tip.
pub fn section_frames(man: &Manipulator, q: &Q) -> [(Vec3, Mat3); S_MAX] {
    let chain = Chain::of(man);
    let mut out = [([0.0; 3], IDENTITY); S_MAX];
    let (mut p, mut r) = ([0.0; 3], IDENTITY);
    for (j, o) in out.iter_mut().enumerate() {
        if j < chain.k {
            let (kx, ky, s) = chain.section(q, j);
            let a = local(kx, ky, s);
            p = add(p, mul_v(&r, a.p));
            r = mul_m(&r, &a.r);
        }
        *o = (p, r);
    }
    out
}

/// Points along the backbone at q, base first: the base, then `per_section` points evenly
/// along each section's arc (its tip last), into `out` (cleared first; `1 + k per_section`
/// points).
pub fn backbone(man: &Manipulator, q: &Q, per_section: usize, out: &mut Vec<Vec3>) {
    let chain = Chain::of(man);
    out.clear();
    out.push([0.0; 3]);
    let (mut p, mut r) = ([0.0; 3], IDENTITY);
    let n = per_section.max(1);
    for j in 0..chain.k {
        let (kx, ky, s) = chain.section(q, j);
        for i in 1..=n {
            out.push(add(p, mul_v(&r, local(kx, ky, s * i as f64 / n as f64).p)));
        }
        let a = local(kx, ky, s);
        p = add(p, mul_v(&r, a.p));
        r = mul_m(&r, &a.r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn close(a: Vec3, b: Vec3) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < 1e-12)
    }

    /// The last section's frame is `tip_frame`'s; the backbone ends at the tip, its points
    /// lie on a circle of radius 1/kappa for one bent section, and a straight design's run
    /// along z at the strained length.
    #[test]
    fn frames_and_backbone_agree_with_the_tip() {
        for text in [crate::config::DEFAULT_TOML, include_str!("../../../config/two-section.toml")] {
            let man = Manipulator::from_config(&Config::from_toml_str(text).unwrap());
            let mut q = Q::zeros_sections(man.k, man.sec_m);
            for (i, v) in q.v.iter_mut().enumerate().take(q.m) {
                *v = if (i + 1) % man.sec_m == 0 { 0.001 } else { 5.0 + i as f64 };
            }
            let (tip, rot) = super::super::tip_frame(&man, &q);
            let frames = section_frames(&man, &q);
            assert!(close(frames[man.k - 1].0, tip));
            for c in 0..3 {
                assert!(close(frames[man.k - 1].1[c], rot[c]));
            }
            let mut pts = Vec::new();
            backbone(&man, &q, 8, &mut pts);
            assert_eq!(pts.len(), 1 + 8 * man.k);
            assert!(close(*pts.last().unwrap(), tip));
            for j in 0..man.k {
                assert!(close(pts[8 * (j + 1)], frames[j].0), "section {j}'s last point is its tip");
            }
        }
        let man = Manipulator::from_config(&Config::from_toml_str(crate::config::DEFAULT_TOML).unwrap());
        let mut pts = Vec::new();
        let q = Q::zeros_sections(1, man.sec_m);
        backbone(&man, &q, 4, &mut pts);
        let l = man.l0[0];
        for (i, p) in pts.iter().enumerate() {
            assert!(close(*p, [0.0, 0.0, l * i as f64 / 4.0]), "{p:?}");
        }
        let k = 10.0;
        let mut q = Q::zeros_sections(1, man.sec_m);
        q.v[0] = k;
        backbone(&man, &q, 6, &mut pts);
        // The arc bends in a plane through z; its centre is 1/k from the base, off z.
        let centre = {
            let t = pts[6];
            let off = [t[0], t[1]];
            let norm = (off[0] * off[0] + off[1] * off[1]).sqrt();
            [off[0] / norm / k, off[1] / norm / k, 0.0]
        };
        for p in &pts {
            let d = ((p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2) + p[2].powi(2)).sqrt();
            assert!((d - 1.0 / k).abs() < 1e-12, "{d}");
        }
    }
}
