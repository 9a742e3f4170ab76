//! A counting allocator proves the per-command path allocates nothing: 1000 control
//! steps (filter (35), resolver, displacements (28), counts) on each design and resolver,
//! the two- and three-section catheters included.

use crate::common;

use tendon_teleop::ResolverKind;
use tendon_teleop::model::Model;

/// Allocations and reallocations by this thread while `f` runs.
fn allocations_during(f: impl FnOnce()) -> u64 {
    common::counts_during(f).allocs
}

#[test]
fn a_thousand_control_steps_allocate_nothing() {
    let two = tendon_teleop::config::Config::load(std::path::Path::new("config/two-section.toml")).unwrap();
    let three = tendon_teleop::config::Config::load(std::path::Path::new("config/three-section.toml")).unwrap();
    for cfg in [common::fig11(), common::fig12d(), common::catheter(), two, three] {
        for kind in [ResolverKind::Minimax, ResolverKind::MinNorm] {
            let mut model = Model::from_config(&cfg, Some(kind)).unwrap();
            // Commands across the range, past max_curvature and the tension ceiling too;
            // each section of a coupled design its own.
            let qs: Vec<_> = (0..1000)
                .map(|i| {
                    let sections: Vec<([f64; 2], Option<f64>)> = (0..model.man.k)
                        .map(|j| {
                            let a = i as f64 * 0.37 + j as f64 * 1.3;
                            let k = 160.0 * (a.sin());
                            ([k * a.cos(), k * a.sin()], if i % 3 == 0 { None } else { Some(0.02 * (i % 11) as f64) })
                        })
                        .collect();
                    if model.man.k == 1 {
                        model.q_des(sections[0].0, sections[0].1)
                    } else {
                        model.q_of_sections(sections)
                    }
                })
                .collect();
            let mut sum = 0.0;
            let n = allocations_during(|| {
                for q in &qs {
                    let s = model.solve(q).unwrap();
                    sum += s.tensions[0] + s.counts[0] as f64;
                }
            });
            assert_eq!(n, 0, "{kind:?}: {n} allocations in 1000 steps");
            assert!(sum.is_finite());
        }
    }
}
