//! `tendon-teleop bench`: the resolvers and the whole control step timed in process; and
//! `bench loop` ([`bench_loop`]), the real-time loop on the virtual rig.
//!
//! Every figure of one run comes from the same process, interleaved design by design, so
//! ratios (minimax against the clarabel LP) are fair on a shared, noisy machine. Times are
//! per call: the median (and 90th percentile) over batches of calls on varied commands.

use crate::config::{Config, ResolverKind};
use crate::model::{Manipulator, Model, Q, Resolver, TendonVec};
use serde_json::{Value, json};
use std::hint::black_box;
use std::time::{Duration, Instant};

use super::error::CliError;
use crate::control::{Command, Controller, StartOptions};
use crate::sim::virtual_rig;
use crate::wire::{LoopReport, PercentilesJson, RecordingCost, Ros2Cost};
use std::path::Path;

/// A design to time, by name.
pub struct BenchDesign {
    /// Name in the output.
    pub name: String,
    /// Its configuration.
    pub config: Config,
}

/// The built-in designs: the paper's three- and four-tendon ones, the catheter, an
/// eight-tendon spatial ring, and the two- and three-section catheters.
pub fn builtin_designs() -> Vec<BenchDesign> {
    let parse = |s: &str| Config::from_toml_str(s).expect("shipped configs are valid");
    vec![
        BenchDesign { name: "fig11 (3 planar)".into(), config: parse(include_str!("../../config/fig11.toml")) },
        BenchDesign { name: "fig12d (4 planar)".into(), config: parse(include_str!("../../config/fig12d.toml")) },
        BenchDesign { name: "catheter (4 spatial)".into(), config: parse(include_str!("../../config/catheter.toml")) },
        BenchDesign { name: "ring (8 spatial)".into(), config: parse(include_str!("../../config/ring8.toml")) },
        BenchDesign {
            name: "two sections (2 x 4 spatial)".into(),
            config: parse(include_str!("../../config/two-section.toml")),
        },
        BenchDesign {
            name: "three sections (3 x 4 spatial)".into(),
            config: parse(include_str!("../../config/three-section.toml")),
        },
    ]
}

/// Deterministic pseudo-random commands within the design's curvature range.
pub fn commands(model: &Model, kmax: f64, count: usize) -> Vec<Q> {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..count)
        .map(|_| {
            // Each section its own curvature and strain.
            let sections: Vec<([f64; 2], Option<f64>)> = (0..model.man.k)
                .map(|_| {
                    let k = [(2.0 * next() - 1.0) * kmax, (2.0 * next() - 1.0) * kmax];
                    (k, Some(model.default_eps * (0.5 + next())))
                })
                .collect();
            if model.man.k == 1 { model.q_des(sections[0].0, sections[0].1) } else { model.q_of_sections(sections) }
        })
        .collect()
}

/// Per-call times [ns] of calls timed one by one.
struct Each {
    median: f64,
    p90: f64,
    p99: f64,
    p999: f64,
    max: f64,
    mean: f64,
}

impl Each {
    fn json(&self, what: &str) -> Value {
        json!({"median_ns": round1(self.median), "p90_ns": round1(self.p90), "p99_ns": round1(self.p99),
               "p999_ns": round1(self.p999), "max_ns": round1(self.max), "mean_ns": round1(self.mean), "what": what})
    }
}

/// Time `calls` calls of `f` one by one, after a warm-up of a tenth as many.
fn time_each(calls: usize, mut f: impl FnMut(usize)) -> Each {
    let warm = calls / 10;
    for i in 0..warm {
        f(i);
    }
    let mut t = Vec::with_capacity(calls);
    for i in warm..warm + calls {
        let start = Instant::now();
        f(i);
        t.push(start.elapsed().as_nanos() as f64);
    }
    let mean = t.iter().sum::<f64>() / calls.max(1) as f64;
    t.sort_by(f64::total_cmp);
    let at = |p: f64| t[((t.len() - 1) as f64 * p).round() as usize];
    Each { median: at(0.5), p90: at(0.9), p99: at(0.99), p999: at(0.999), max: at(1.0), mean }
}

/// Median and 90th percentile of per-call times [ns] over `samples` batches of `batch` calls.
fn time_per_call(samples: usize, batch: usize, mut f: impl FnMut(usize)) -> (f64, f64) {
    let mut t = Vec::with_capacity(samples);
    let mut i = 0;
    for _ in 0..batch {
        f(i);
        i += 1;
    }
    for _ in 0..samples {
        let start = Instant::now();
        for _ in 0..batch {
            f(i);
            i += 1;
        }
        t.push(start.elapsed().as_nanos() as f64 / batch as f64);
    }
    t.sort_by(f64::total_cmp);
    (t[samples / 2], t[samples * 9 / 10])
}

/// Time every resolver and the control step on each design; one JSON object.
pub fn run(designs: &[BenchDesign], quick: bool) -> Value {
    let (samples, batch) = if quick { (21, 64) } else { (201, 512) };
    let mut out = Vec::new();
    for d in designs {
        let cfg = &d.config;
        let man = Manipulator::from_config(cfg);
        let base = Model::from_config(cfg, Some(ResolverKind::MinNorm)).expect("min-norm fits every design");
        let mut qs = commands(&base, cfg.controller.max_curvature, 1024);
        // Resolvers see feasible q (the filter's output), as in the control loop.
        let mut mm = Model::from_config(cfg, Some(ResolverKind::Minimax)).expect("minimax fits every design");
        for q in qs.iter_mut() {
            *q = mm.solve(q).map(|s| s.q).unwrap_or(*q);
        }
        let lo = cfg.controller.min_tension;
        let mut resolvers = serde_json::Map::new();
        let mut medians = std::collections::HashMap::new();
        for kind in ResolverKind::ALL {
            let Ok(mut r) = Resolver::new(kind, &man, lo) else {
                continue;
            };
            // Into one vector, as the control step resolves (a by-value `resolve` adds a
            // copy of a largest design's tensions).
            let mut tau = TendonVec::zeros(man.n);
            let (med, p90) = time_per_call(samples, batch, |i| {
                let _ = black_box(r.resolve_into(&man, black_box(&qs[i % qs.len()]), lo, &mut tau));
            });
            medians.insert(kind, med);
            resolvers.insert(kind.name().into(), json!({"median_ns": round1(med), "p90_ns": round1(p90)}));
        }
        let raw = commands(&base, cfg.controller.max_curvature * 1.2, 1024);
        let (step_med, step_p90) = time_per_call(samples, batch, |i| {
            let _ = black_box(mm.solve(black_box(&raw[i % raw.len()])));
        });
        // Task space: the inverse kinematics per command along a path of tip targets (the
        // tips of a slow walk between the feasible commands above, 1 mm apart at most, as
        // an operator's stream of tip commands), warm-started from the previous answer as in
        // the loop; and the whole step with it (IK, then filter, minimax, displacements).
        // Each command is timed on its own (a call takes microseconds, the clock tens of
        // nanoseconds): the median per command, the tail, and the mean over the path.
        let targets = tip_path(&man, &qs, 1e-3);
        let calls = if quick { 2 * targets.len() } else { 6 * targets.len() };
        let mut here = Q::zeros_sections(man.k, man.sec_m);
        let (mut reached, mut filter_calls, mut at_cap) = (0usize, 0usize, 0usize);
        let opts = crate::model::IkOptions::default();
        let cap = opts.max_iter;
        let ik_t = time_each(calls, |i| {
            let r = crate::model::ik(&mut mm, black_box(targets[i % targets.len()]), &here);
            reached += usize::from(r.reached);
            filter_calls += r.iterations;
            at_cap += usize::from(r.iterations >= cap);
            here = r.q;
        });
        // The same path as the control thread runs it: each target a new command, its
        // solve within the cycle's budget (`controller.ik_budget_us`), the next one
        // warm-started from the best configuration so far.
        let budget = std::time::Duration::from_micros(u64::from(cfg.controller.ik_budget_us));
        let mut here = Q::zeros_sections(man.k, man.sec_m);
        let mut stopped = 0usize;
        let cycle_t = time_each(calls, |i| {
            let mut solve = crate::model::IkSolve::new(&mm, black_box(targets[i % targets.len()]), &here, &opts);
            let r = solve.resume_for(&mut mm, budget);
            stopped += usize::from(!r.finished);
            here = r.q;
        });
        let mut here = Q::zeros_sections(man.k, man.sec_m);
        let ikstep_t = time_each(calls, |i| {
            let r = crate::model::ik(&mut mm, black_box(targets[i % targets.len()]), &here);
            here = r.q;
            let _ = black_box(mm.solve(&r.q));
        });
        let mut ik_json = ik_t.json("tip target -> feasible q, warm-started, targets <= 1 mm apart, each call timed");
        let share = |count: usize, digits: f64| json!((digits * count as f64 / calls as f64).round() / digits);
        ik_json["reached_fraction"] = share(reached, 1000.0);
        ik_json["filter_calls_mean"] = share(filter_calls, 100.0);
        ik_json["at_cap_fraction"] = share(at_cap, 1000.0);
        let mut cycle_json =
            cycle_t.json("the same path, one target a cycle, each solve within controller.ik_budget_us");
        cycle_json["budget_us"] = json!(cfg.controller.ik_budget_us);
        cycle_json["stopped_fraction"] = share(stopped, 1000.0);
        let speedup = match (medians.get(&ResolverKind::MinimaxLp), medians.get(&ResolverKind::Minimax)) {
            (Some(lp), Some(mx)) => json!(round1(lp / mx)),
            _ => Value::Null,
        };
        out.push(json!({
            "design": d.name,
            "tendons": man.n,
            "sections": man.k,
            "spatial": man.sec_m == 3,
            "resolvers": resolvers,
            "control_step": {"median_ns": round1(step_med), "p90_ns": round1(step_p90),
                             "what": "filter (35) + minimax + displacements (28) + counts"},
            "minimax_speedup_vs_lp": speedup,
            "inverse_kinematics": ik_json,
            "inverse_kinematics_per_cycle": cycle_json,
            "control_step_with_ik": ikstep_t.json("inverse kinematics + the control step, each call timed"),
        }));
    }
    json!({"unit": "ns per call", "samples": samples, "batch": batch, "designs": out})
}

/// Tip targets along straight walks between the tips of `qs`, at most `step` [m] apart.
fn tip_path(man: &Manipulator, qs: &[Q], step: f64) -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    for w in qs.windows(2).take(64) {
        let (a, b) = (crate::model::tip(man, &w[0]), crate::model::tip(man, &w[1]));
        let d = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
        let n = (d / step).ceil().max(1.0) as usize;
        for i in 0..n {
            let t = i as f64 / n as f64;
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])]);
        }
    }
    out
}

fn round1(x: f64) -> f64 {
    (x * 10.0).round() / 10.0
}

/// CPU time [s] of this process's threads whose name `name` accepts (Linux
/// `/proc/self/task/*/stat`).
fn thread_cpu_s(name: impl Fn(&str) -> bool) -> f64 {
    let tick = 100.0; // USER_HZ on Linux
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else { return 0.0 };
    let mut total = 0.0;
    for e in dir.flatten() {
        let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else { continue };
        if !name(&stat[open + 1..close]) {
            continue;
        }
        let f: Vec<&str> = stat[close + 2..].split(' ').collect();
        // Fields 14 and 15 of stat (utime, stime), here 11 and 12 after the name and state.
        let t = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
        total += (t(11) + t(12)) / tick;
    }
    total
}

/// `bench loop`: the controller on the virtual rig for `seconds` \[s\], commanded along a
/// slow curvature sweep; its loop figures; with `record`, recording all of it to that file,
/// opened as its [`crate::record::Create`] says.
pub fn bench_loop(
    cfg: &Config,
    seconds: f64,
    record: Option<(&Path, crate::record::Create)>,
    ros2: bool,
) -> Result<LoopReport, CliError> {
    let (bus, mut rig) = virtual_rig(cfg, None).map_err(|e| CliError::failed("cannot build the virtual rig", e))?;
    let (r, tap) = crate::record::Recorder::detached(cfg);
    let recorder = match record {
        Some((p, create)) => {
            r.start(p, create).map_err(super::io::record_error)?;
            Some(r)
        }
        None => None,
    };
    let ctl = Controller::start(
        cfg,
        bus,
        StartOptions { measured: Some(rig.measured.clone()), plant: rig.plant(), tap: recorder.as_ref().map(|_| tap) },
    )
    .map_err(|e| CliError::failed("cannot start the controller", e))?;
    if let Some(r) = &recorder {
        r.set_epoch(ctl.epoch_ns());
    }
    let ctl = std::sync::Arc::new(ctl);
    let node = match ros2 {
        true => {
            let mut c = cfg.clone();
            c.ros2.enabled = true;
            let port = std::sync::Arc::new(BenchPort(ctl.clone()));
            let state = crate::server::AppState::new(c, port, crate::server::Token::generate());
            let node =
                crate::ros2::start(state.clone()).map_err(|e| CliError::failed("cannot start the ROS 2 node", e))?;
            Some((node, state))
        }
        false => None,
    };
    let cpu0 = process_cpu_s();
    let t0 = Instant::now();
    let mut seq = 0;
    while t0.elapsed().as_secs_f64() < seconds {
        let t = t0.elapsed().as_secs_f64();
        seq += 1;
        let k = 0.5 * cfg.controller.max_curvature * (0.5 * t).sin();
        ctl.command(Command::new([k, 0.0], None, seq));
        std::thread::sleep(Duration::from_millis(20));
    }
    let faults = ctl.telemetry().faults.as_slice().len() as u64;
    let ros2 = node.map(|(node, state)| {
        let cpu = thread_cpu_s(|n| n == "ros2-node" || n == "ros2-spin");
        // RustDDS's own threads (names cut to 15 bytes: "RustDDS Partici", "RustDDS discove").
        let dds = thread_cpu_s(|n| n.starts_with("RustDDS"));
        let wall = t0.elapsed().as_secs_f64();
        drop(node);
        Ros2Cost {
            rate_hz: cfg.ros2.rate_hz.min(cfg.controller.rate_hz),
            node_cpu_percent: round1(100.0 * cpu / wall.max(1e-9)),
            dds_cpu_percent: round1(100.0 * dds / wall.max(1e-9)),
            dropped: state.counters().ros2_dropped.load(std::sync::atomic::Ordering::Relaxed),
        }
    });
    let process_cpu_percent = round1(100.0 * (process_cpu_s() - cpu0) / t0.elapsed().as_secs_f64().max(1e-9));
    let recording = recorder.map(|r| {
        // The writer thread's CPU before it exits, over the run's wall time.
        let cpu = thread_cpu_s(|n| n == "recorder");
        let wall = t0.elapsed().as_secs_f64();
        r.stop_within(Duration::MAX);
        let st = r.status();
        RecordingCost {
            messages: st.messages,
            dropped: st.dropped,
            bytes: st.bytes,
            mb_per_minute: round1(st.bytes as f64 / 1e6 / (st.seconds / 60.0).max(1e-9)),
            writer_cpu_percent: round1(100.0 * cpu / wall.max(1e-9)),
        }
    });
    let ctl = std::sync::Arc::into_inner(ctl).expect("the ROS 2 node has let the controller go");
    let s = ctl.finish();
    Ok(LoopReport {
        rate_hz: s.rate_hz,
        cycles: s.cycles,
        overruns: s.overruns,
        jitter_us: PercentilesJson {
            p50: s.jitter.p50,
            p99: s.jitter.p99,
            p999: Some(s.jitter.p999),
            max: s.jitter.max,
        },
        compute_us: PercentilesJson { p50: s.compute.p50, p99: s.compute.p99, p999: None, max: s.compute.max },
        mode: s.mode.name(),
        sched_fifo: s.sched_fifo,
        mlockall: s.mlockall,
        frames_sent: s.frames_sent,
        frames_received: s.frames_received,
        faults,
        recording,
        process_cpu_percent,
        ros2,
    })
}

/// CPU time [s] of this whole process (Linux `/proc/self/stat`).
fn process_cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let Some(close) = stat.rfind(')') else { return 0.0 };
    let f: Vec<&str> = stat[close + 2..].split(' ').collect();
    let t = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    (t(11) + t(12)) / 100.0
}

/// The controller of a `bench loop` as the ROS 2 node reads it (telemetry, metrics); it
/// takes no command (the bench commands the controller itself).
struct BenchPort(std::sync::Arc<Controller>);

impl crate::server::ControlPort for BenchPort {
    fn command(&self, _: crate::wire::Command) {}
    fn stop(&self) {}
    fn reset(&self) {}
    fn telemetry_json(&self) -> Value {
        self.0.telemetry().to_json(&[])
    }
    fn state(&self) -> &'static str {
        self.0.telemetry().state.name()
    }
    fn swap_config(&self, _: Config) -> Result<(), crate::server::SwapError> {
        Err(crate::server::SwapError::Conflict("a bench takes no configuration".into()))
    }
    fn metrics(&self) -> crate::server::LoopMetrics {
        crate::server::LoopMetrics::from(&self.0.loop_stats())
    }
    fn snapshot(&self) -> Option<(crate::control::Telemetry, u64)> {
        Some((self.0.telemetry(), self.0.epoch_ns()))
    }
}
