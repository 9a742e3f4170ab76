//! A counting allocator proves the per-command path allocates nothing: 1000 control
//! steps (filter (35), resolver, displacements (28), counts) on each design and resolver.

mod common;

use tendon_teleop::ResolverKind;
use tendon_teleop::model::Model;

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

/// Allocations and reallocations by this thread while `f` runs.
fn allocations_during(f: impl FnOnce()) -> u64 {
    common::counts_during(f).allocs
}

#[test]
fn a_thousand_control_steps_allocate_nothing() {
    for cfg in [common::fig11(), common::fig12d(), common::catheter()] {
        for kind in [ResolverKind::Minimax, ResolverKind::MinNorm] {
            let mut model = Model::from_config(&cfg, Some(kind)).unwrap();
            // Commands across the range, past max_curvature and the tension ceiling too.
            let qs: Vec<_> = (0..1000)
                .map(|i| {
                    let a = i as f64 * 0.37;
                    let k = 160.0 * (a.sin());
                    model
                        .q_des([k * a.cos(), k * a.sin()], if i % 3 == 0 { None } else { Some(0.02 * (i % 11) as f64) })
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
