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

/// The simulated plant's step, per control cycle: the paper's catheter with conduit
/// friction (`config/catheter-bench.toml`, [`ConduitPlant::step`]) against the perfect plant
/// (forward kinematics with slack), along a path of small moves like a cycle's.
fn plant(c: &mut Criterion) {
    use tendon_teleop::sim::plant::ConduitPlant;
    let cfg = tendon_teleop::config::Config::from_toml_str(include_str!("../config/catheter-bench.toml")).unwrap();
    let man = Manipulator::from_config(&cfg);
    let path: Vec<[f64; 4]> = (0..2000)
        .map(|k| {
            let a = f64::from(k) * std::f64::consts::TAU / 2000.0;
            let (x, y) = (8e-3 * a.cos(), 8e-3 * a.sin());
            [2e-3 + x, 2e-3 + y, 2e-3 - x, 2e-3 - y]
        })
        .collect();
    let mut g = c.benchmark_group("plant");
    let mut p = ConduitPlant::new(&cfg);
    let mut i = 0;
    g.bench_function("conduit friction step", |b| {
        b.iter(|| {
            i = (i + 1) % path.len();
            black_box(p.step(black_box(&path[i])).iterations)
        })
    });
    let mut i = 0;
    g.bench_function("perfect plant (forward)", |b| {
        b.iter(|| {
            i = (i + 1) % path.len();
            black_box(man.forward(black_box(&path[i])))
        })
    });
    g.finish();
}

/// Task-space control on the two-section catheter (`config/two-section.toml`): the inverse
/// kinematics per command along a path of small target steps, warm-started from the
/// previous command's q as the control thread does (a circle of 10 mm radius about the tip
/// of a bent pose, 2000 commands: 31 um each, a 1 kHz stream at 31 mm/s), the whole
/// control step with it (IK, then `Model::solve`), and a cold start (from straight to a
/// target 20 mm off the axis) for comparison.
fn ik(c: &mut Criterion) {
    use tendon_teleop::model::{ik, tip};
    let cfg = tendon_teleop::config::Config::from_toml_str(include_str!("../config/two-section.toml")).unwrap();
    let mut model = Model::from_config(&cfg, None).unwrap();
    let bent = model.q_of_sections([([10.0, 5.0], None), ([-20.0, 25.0], None)]);
    let bent = model.solve(&bent).unwrap().q;
    let p0 = tip(&model.man, &bent);
    let path: Vec<[f64; 3]> = (0..2000)
        .map(|k| {
            let a = f64::from(k) * std::f64::consts::TAU / 2000.0;
            [p0[0] + 0.01 * a.cos(), p0[1] + 0.01 * a.sin(), p0[2]]
        })
        .collect();
    // Once round the path, so every timed command starts from its predecessor's q.
    let mut q = bent;
    for p in &path {
        let r = ik(&mut model, *p, &q);
        assert!(r.reached, "the bench path must be reachable: {p:?} {r:?}");
        q = r.q;
    }
    let mut g = c.benchmark_group("ik (two sections)");
    let (mut i, mut qi) = (0, q);
    g.bench_function("ik per command", |b| {
        b.iter(|| {
            i = (i + 1) % path.len();
            let r = ik(&mut model, black_box(path[i]), &qi);
            qi = r.q;
            black_box(r.error)
        })
    });
    let (mut i, mut qi) = (0, q);
    g.bench_function("control step with ik", |b| {
        b.iter(|| {
            i = (i + 1) % path.len();
            let r = ik(&mut model, black_box(path[i]), &qi);
            qi = r.q;
            black_box(model.solve(&r.q))
        })
    });
    let straight = model.q_des([0.0, 0.0], None);
    let far = [0.02, 0.0, 0.09];
    g.bench_function("ik cold start", |b| b.iter(|| black_box(ik(&mut model, black_box(far), &straight).error)));
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = resolvers, plant, ik
}
criterion_main!(benches);
