//! Criterion benches of the hot path: each resolver per design, and the whole control
//! step (filter (35), minimax, displacements (28), counts). The clarabel LP is the fair
//! baseline: built once, updated in place (`update_b`, presolve off).
//!
//! `cargo bench --bench resolvers`; the `bench` subcommand gives the same figures as JSON.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use tendon_teleop::ResolverKind;
use tendon_teleop::cli::bench::builtin_designs;
use tendon_teleop::model::{Manipulator, Model, Q, Resolver};

/// The `bench` subcommand's commands (each section its own curvature and strain), filtered,
/// so every resolver sees feasible configurations.
fn commands(model: &mut Model, kmax: f64) -> Vec<Q> {
    tendon_teleop::cli::bench::commands(model, kmax, 256)
        .into_iter()
        .map(|q| model.solve(&q).map(|s| s.q).unwrap_or(q))
        .collect()
}

fn resolvers(c: &mut Criterion) {
    for d in builtin_designs() {
        let cfg = &d.config;
        let man = Manipulator::from_config(cfg);
        let mut model = Model::from_config(cfg, Some(ResolverKind::Minimax)).unwrap();
        let qs = commands(&mut model, cfg.controller.max_curvature);
        let lo = cfg.controller.min_tension;
        let mut g = c.benchmark_group(d.name.clone());
        for kind in [ResolverKind::MinNorm, ResolverKind::Minimax, ResolverKind::MinimaxLp] {
            let mut r = Resolver::new(kind, &man, lo).unwrap();
            let mut i = 0;
            g.bench_function(kind.name(), |b| {
                b.iter(|| {
                    i = (i + 1) % qs.len();
                    black_box(r.resolve(&man, black_box(&qs[i]), lo))
                })
            });
        }
        let mut i = 0;
        g.bench_function("control step", |b| {
            b.iter(|| {
                i = (i + 1) % qs.len();
                black_box(model.solve(black_box(&qs[i])))
            })
        });
        g.finish();
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = resolvers
}
criterion_main!(benches);
