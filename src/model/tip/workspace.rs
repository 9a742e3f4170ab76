//! The sampled workspace: reachable tips for plotting (`GET /api/workspace`).

use super::kinematics::Chain;
use crate::model::Model;
use std::f64::consts::TAU;

/// Sampled reachable tip positions \[m\], for plotting (`GET /api/workspace`): each
/// section's curvature on a grid over its curvature limit (a square grid clipped to the
/// disk |kappa| <= max_curvature; planar: the interval), every combination of the
/// sections' grids, each at the default strain and passed through the input filter, so
/// every tip is reachable. About `samples` points, at most `samples` (at least one
/// curvature per section: the straight pose). A section without a curvature limit is
/// sampled up to one full turn (kappa = 2 pi / lb).
pub fn workspace(model: &mut Model, samples: usize) -> Vec<[f64; 3]> {
    let chain = Chain::of(&model.man);
    let (k, sm) = (chain.k, chain.sm);
    let kmax: Vec<f64> =
        model.sections().iter().enumerate().map(|(j, s)| s.max_curvature.unwrap_or(TAU / chain.lb[j])).collect();
    // Points per section n with n^k <= samples; a grid of g per axis gives about
    // (pi/4) g^2 points in the disk (planar: g points).
    let per = (samples.max(1) as f64).powf(1.0 / k as f64).floor().max(1.0);
    let grids: Vec<Vec<[f64; 2]>> = (0..k)
        .map(|j| {
            let km = kmax[j];
            let mut pts = Vec::new();
            if sm == 2 {
                // Odd, so the straight pose is among them.
                let g = (per as usize - 1) | 1;
                for i in 0..g {
                    let x = if g == 1 { 0.0 } else { -km + 2.0 * km * i as f64 / (g - 1) as f64 };
                    pts.push([x, 0.0]);
                }
            } else {
                // The largest odd g (the straight pose on the grid) whose disk holds at
                // most `per` points.
                let in_disk = |g: usize| -> Vec<[f64; 2]> {
                    if g <= 1 {
                        return vec![[0.0, 0.0]];
                    }
                    let h = 2.0 * km / (g - 1) as f64;
                    let mut v = Vec::new();
                    for a in 0..g {
                        for b in 0..g {
                            let (x, y) = (-km + h * a as f64, -km + h * b as f64);
                            if x.hypot(y) <= km * (1.0 + 1e-12) {
                                v.push([x, y]);
                            }
                        }
                    }
                    v
                };
                let mut g = ((per * 4.0 / std::f64::consts::PI).sqrt().ceil() as usize + 2) | 1;
                while g > 1 && in_disk(g).len() > per as usize {
                    g -= 2;
                }
                pts = in_disk(g);
                if pts.is_empty() {
                    pts.push([0.0, 0.0]);
                }
            }
            pts
        })
        .collect();
    let total: usize = grids.iter().map(Vec::len).product();
    let mut out = Vec::with_capacity(total);
    let mut idx = vec![0usize; k];
    for _ in 0..total {
        let sections = (0..k).map(|j| (grids[j][idx[j]], None));
        let q = model.q_of_sections(sections);
        let (q, _) = model.filter_q(&q);
        out.push(chain.frame(&q).0);
        for j in 0..k {
            idx[j] += 1;
            if idx[j] < grids[j].len() {
                break;
            }
            idx[j] = 0;
        }
    }
    out
}
