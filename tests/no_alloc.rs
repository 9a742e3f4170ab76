//! A counting allocator proves the per-command path allocates nothing: 1000 control
//! steps (filter (35), resolver, displacements (28), counts) on each design and resolver.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use tendon_teleop::ResolverKind;
use tendon_teleop::config::Config;
use tendon_teleop::model::Model;

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> u64 {
    let before = ALLOCS.with(|c| c.get());
    f();
    ALLOCS.with(|c| c.get()) - before
}

#[test]
fn a_thousand_control_steps_allocate_nothing() {
    let designs = [
        include_str!("../config/fig11.toml"),
        include_str!("../config/fig12d.toml"),
        include_str!("../config/catheter.toml"),
    ];
    for text in designs {
        let cfg = Config::from_toml_str(text).unwrap();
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
