//! Task space in the control loop: `tip` and `tip_delta` commands through the real
//! controller and virtual bus in simulated time ([`SimRun`]): the inverse kinematics'
//! configuration is driven to, the tip reaches the target, an unreachable one is said,
//! the clutch and the motion scale, a master device's glitch clipped; and over the
//! WebSocket, the clutch message and the clipped delta's reply.
//!
//! Fixture: `config/two-section.toml` (two spatial sections: the tip reaches a volume).

use tendon_teleop::config::Config;
use tendon_teleop::control::Request;
use tendon_teleop::lab::simrun::SimRun;
use tendon_teleop::wire::Command;

fn two_section() -> Config {
    Config::from_toml_str(include_str!("../../config/two-section.toml")).unwrap()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn a_tip_target_is_reached_and_an_unreachable_one_is_said() {
    let cfg = two_section();
    let mut run = SimRun::new(&cfg).unwrap();
    let straight = run.telemetry().tip;
    assert!(straight[2] > 0.0 && straight[0].abs() < 1e-9, "{straight:?}");
    // A reachable point: off to -x and a little lower than straight.
    let target = [-0.01, 0.004, straight[2] - 0.006];
    run.command(Command::tip(target, 0));
    run.run(3.0);
    let t = run.telemetry();
    assert_eq!(t.tip_target, Some(target));
    assert!(dist(t.tip, target) < 10e-6, "the commanded q's tip {:?} vs {target:?}", t.tip);
    assert!(dist(t.tip_measured, target) < 1e-4, "the catheter's tip {:?}", t.tip_measured);
    assert!(t.command_error.is_none() && !t.reasons.names().any(|n| n == "tip_unreachable"));
    // Far beyond reach: the nearest reachable tip, said as tip_unreachable, no fault.
    let far = [0.5, 0.0, 0.0];
    run.command(Command::tip(far, 0));
    run.run(3.0);
    let t = run.telemetry();
    assert!(t.reasons.names().any(|n| n == "tip_unreachable"), "{:?}", t.reasons);
    assert!(dist(t.tip, far) < dist(target, far), "it moved toward the target");
    assert!(t.command_error.is_none());
}

#[test]
fn deltas_move_the_target_scaled_only_with_the_clutch_in_and_glitches_are_clipped() {
    let mut cfg = two_section();
    cfg.controller.motion_scale = 0.5;
    let mut run = SimRun::new(&cfg).unwrap();
    // Home (straight, unstrained) is not a feasible pose (the filter raises eps): start
    // from a reachable target.
    let home = run.telemetry().tip;
    let start = [-0.005, 0.0, home[2] - 0.004];
    run.command(Command::tip(start, 0));
    run.run(2.0);
    // 4 mm of hand motion, scaled by 0.5: the target moves 2 mm in -x.
    run.command(Command::tip_delta([-0.004, 0.0, 0.0], 0));
    run.run(1.0);
    let t = run.telemetry();
    let want = [start[0] - 0.002, start[1], start[2]];
    assert!(dist(t.tip_target.unwrap(), want) < 1e-12, "{:?}", t.tip_target);
    assert!(dist(t.tip, want) < 10e-6, "{:?}", t.tip);
    // Clutch out: deltas move nothing, and the target follows the tip.
    assert!(run.request(Request::ClutchOut));
    run.run(0.1);
    let held = run.telemetry().tip;
    run.command(Command::tip_delta([-0.004, 0.0, 0.0], 0));
    run.run(1.0);
    let t = run.telemetry();
    assert!(dist(t.tip, held) < 1e-12, "nothing moved: {:?} vs {held:?}", t.tip);
    assert_eq!(t.tip_target, Some(t.tip));
    // Clutch in: deltas move it again, from where the tip is.
    assert!(run.request(Request::ClutchIn));
    run.run(0.1);
    run.command(Command::tip_delta([0.0, 0.002, 0.0], 0));
    run.run(1.0);
    let t = run.telemetry();
    assert!(dist(t.tip, [held[0], held[1] + 0.001, held[2]]) < 10e-6, "{:?}", t.tip);
    // A glitch: 1 m of hand motion is clipped to max_tip_step (5 mm) and counted.
    let before = t.tip_target.unwrap();
    run.command(Command::tip_delta([0.0, 2.0, 0.0], 0));
    run.run(1.0);
    let t = run.telemetry();
    assert_eq!(t.tip_clipped, 1);
    let moved = dist(t.tip_target.unwrap(), before);
    assert!((moved - cfg.controller.max_tip_step).abs() < 1e-12, "moved {moved}");
}

#[test]
fn a_path_of_small_tip_steps_moves_the_targets_without_a_jump() {
    let cfg = two_section();
    let mut run = SimRun::new(&cfg).unwrap();
    let start = run.telemetry().tip;
    let max_step = cfg.controller.max_tendon_speed / f64::from(cfg.controller.rate_hz);
    let mut prev = run.telemetry().displacements;
    // A circle of 8 mm radius around the straight tip, 400 steps of 0.13 mm, one per 10 ms.
    for i in 0..=400 {
        let a = std::f64::consts::TAU * f64::from(i) / 400.0;
        let target = [start[0] + 0.008 * (a.cos() - 1.0), start[1] + 0.008 * a.sin(), start[2] - 0.002];
        run.command(Command::tip(target, 0));
        for _ in 0..10 {
            run.run(0.001);
            let t = run.telemetry();
            for k in 0..t.n {
                assert!((t.displacements[k] - prev[k]).abs() <= max_step * (1.0 + 1e-9), "a tendon jumped");
            }
            prev = t.displacements;
        }
        assert!(run.telemetry().command_error.is_none());
    }
    run.run(1.0);
    let t = run.telemetry();
    assert!(dist(t.tip, [start[0], start[1], start[2] - 0.002]) < 10e-6, "{:?}", t.tip);
}

#[test]
fn a_play_script_of_tip_commands_records_and_replays_bit_for_bit() {
    // Each tip_delta line is applied once (not re-sent like an absolute command), and the
    // recorded run replays with zero mismatches (tip commands are recorded as such).
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("tips.jsonl");
    std::fs::write(
        &script,
        "{\"t\": 0, \"tip\": [-0.01, 0.0, 0.095]}\n{\"t\": 1.0, \"tip_delta\": [0.0, 0.003, 0.0]}\n\
         {\"t\": 1.5, \"tip_delta\": [0.0, 0.003, 0.0]}\n",
    )
    .unwrap();
    let rec = dir.path().join("tips.mcap");
    let bin = env!("CARGO_BIN_EXE_tendon-teleop");
    let out = std::process::Command::new(bin)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["play", "--config", "config/two-section.toml", "--record", rec.to_str().unwrap()])
        .arg(&script)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(last["tip_target"], serde_json::json!([-0.01, 0.006, 0.095]), "{last}");
    let out = std::process::Command::new(bin).arg("replay").arg(&rec).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["mismatches"], 0, "{v}");
}

/// Every design the repository ships.
fn every_design() -> Vec<(String, Config)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/config")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let cfg = Config::from_toml_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            out.push((p.file_name().unwrap().to_string_lossy().into_owned(), cfg));
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(out.len() >= 8, "{} designs", out.len());
    out
}

/// Ten 0.5 mm deltas along the design's bending direction, one every 50 ms.
fn ten_deltas(run: &mut SimRun) {
    for _ in 0..10 {
        run.command(Command::tip_delta([0.0005, 0.0, 0.0], 0));
        run.run(0.05);
    }
    run.run(0.5);
}

#[test]
fn a_bouncing_clutch_ends_where_the_last_request_left_it_on_every_design() {
    for (name, cfg) in every_design() {
        let mut run = SimRun::new(&cfg).unwrap();
        // Engaged, the deltas move the tip (so the check below could fail).
        let before = run.telemetry().tip;
        ten_deltas(&mut run);
        let moved = run.telemetry().tip;
        assert!(dist(moved, before) > 1e-3, "{name}: ten engaged deltas moved the tip only {:?} -> {moved:?}", before);
        // Out, in, out again before the controller's next cycle: it ends out.
        for r in [Request::ClutchOut, Request::ClutchIn, Request::ClutchOut] {
            assert!(run.request(r), "{name}");
        }
        run.run(0.1);
        assert!(run.telemetry().clutch_out, "{name}: the clutch ended engaged");
        let held = run.telemetry().tip;
        ten_deltas(&mut run);
        let t = run.telemetry();
        assert!(dist(t.tip, held) < 1e-12, "{name}: the deltas moved the tip {held:?} -> {:?}", t.tip);
        // In, out, in: it ends engaged, and the deltas move it again.
        for r in [Request::ClutchIn, Request::ClutchOut, Request::ClutchIn] {
            assert!(run.request(r), "{name}");
        }
        run.run(0.1);
        assert!(!run.telemetry().clutch_out, "{name}: the clutch ended out");
        ten_deltas(&mut run);
        assert!(dist(run.telemetry().tip, held) > 1e-3, "{name}: engaged again, the deltas moved nothing");
    }
}

#[test]
fn a_delta_sent_before_a_clutch_out_moves_and_one_after_does_not() {
    let cfg = two_section();
    let mut run = SimRun::new(&cfg).unwrap();
    let home = run.telemetry().tip;
    run.command(Command::tip([-0.005, 0.0, home[2] - 0.004], 0));
    run.run(2.0);
    let start = run.telemetry().tip_target.unwrap();
    // The delta, then the clutch out, both before the next cycle: the delta applies.
    run.command(Command::tip_delta([0.001, 0.0, 0.0], 0));
    assert!(run.request(Request::ClutchOut));
    run.run(1.0);
    let t = run.telemetry();
    assert!(t.clutch_out);
    assert!(dist(t.tip, [start[0] + 0.001, start[1], start[2]]) < 10e-6, "{:?} from {start:?}", t.tip);
    // The clutch out, then a delta: nothing moves.
    let held = t.tip;
    assert!(run.request(Request::ClutchIn));
    run.run(0.1);
    assert!(run.request(Request::ClutchOut));
    run.command(Command::tip_delta([0.001, 0.0, 0.0], 0));
    run.run(1.0);
    assert!(dist(run.telemetry().tip, held) < 1e-12, "{:?} vs {held:?}", run.telemetry().tip);
}

#[test]
fn deltas_past_the_workspace_do_not_wind_the_target_up() {
    let cfg = two_section();
    let max = cfg.controller.max_tip_step;
    let mut run = SimRun::new(&cfg).unwrap();
    // 400 presses of +5 mm: far past the reach of a 100 mm catheter.
    let mut worst = 0.0f64;
    for _ in 0..400 {
        run.command(Command::tip_delta([0.005, 0.0, 0.0], 0));
        run.run(0.005);
        let t = run.telemetry();
        let target = t.tip_target.unwrap();
        worst = worst.max(dist(target, t.tip));
    }
    let t = run.telemetry();
    assert!(t.reasons.names().any(|n| n == "tip_unreachable"), "{:?}", t.reasons);
    // The target never leaves the reachable set by more than max_tip_step.
    assert!(worst <= max * (1.0 + 1e-9), "the target ran {worst} m beyond the reachable tip (max_tip_step {max})");
    // One press back answers at once: the tip moves back toward the base.
    let far = t.tip;
    run.command(Command::tip_delta([-0.005, 0.0, 0.0], 0));
    run.run(0.5);
    let back = run.telemetry();
    assert!(back.tip[0] < far[0] - 1e-3, "one reversing press moved the tip {far:?} -> {:?}", back.tip);
    assert!(!back.reasons.names().any(|n| n == "tip_unreachable"), "{:?}", back.reasons);
}

/// The distance from the tip to `target` of each cycle's q, and the checks every cycle of
/// a split solve passes: at most one filter call, a feasible q, the tendons within their
/// rate limit, no `tip_unreachable` while a solve is under way, no command error.
struct Watch {
    model: tendon_teleop::model::Model,
    max_step: f64,
    prev: tendon_teleop::model::TendonVec,
}

impl Watch {
    fn cycle(&mut self, run: &mut SimRun, what: &str) {
        run.run(1.0 / f64::from(run_rate(run)));
        let t = run.telemetry();
        assert!(t.ik_calls <= 1, "{what}: {} filter calls in a cycle", t.ik_calls);
        let (f, reasons) = self.model.filter_q(&t.q);
        assert!(f.v[..t.q.m] == t.q.v[..t.q.m] && !reasons.any(), "{what}: the driven q is not feasible");
        for k in 0..t.n {
            assert!(
                (t.displacements[k] - self.prev[k]).abs() <= self.max_step * (1.0 + 1e-9),
                "{what}: a tendon jumped"
            );
        }
        self.prev = t.displacements;
        if t.ik_solving {
            assert!(!t.reasons.names().any(|n| n == "tip_unreachable"), "{what}: unreachable said before the end");
        }
        assert!(t.command_error.is_none(), "{what}: {:?}", t.command_error);
    }
}

fn run_rate(run: &SimRun) -> u32 {
    run.telemetry().loop_stats.rate_hz
}

#[test]
fn far_targets_alternating_in_and_out_of_reach_each_cycle_one_filter_call_a_cycle() {
    use tendon_teleop::model::{IkOptions, Model, ik_with, tip};
    let cfg = Config::from_toml_str(include_str!("../../config/three-section.toml")).unwrap();
    let mut model = Model::from_config(&cfg, None).unwrap();
    // Within reach, curled far from straight; and beyond reach (the sections are 120 mm).
    let curl = model.q_of_sections([([-20.0, 10.0], None), ([35.0, -20.0], None), ([-50.0, 40.0], None)]);
    let curl = model.filter_q(&curl).0;
    let near = tip(&model.man, &curl);
    let far = [0.3, 0.0, 0.0];
    let mut run = SimRun::new(&cfg).unwrap();
    // The budget spent after one filter call, every cycle: the dearest case a budget makes.
    run.set_ik_split(Some(1));
    let max_step = cfg.controller.max_tendon_speed / f64::from(cfg.controller.rate_hz);
    let prev = run.telemetry().displacements;
    let mut w = Watch { model: Model::from_config(&cfg, None).unwrap(), max_step, prev };
    // A new target every cycle, alternating: each solve is replaced before it ends, and
    // the configuration driven is never farther from the cycle's target than the last one.
    let mut last_tip = run.telemetry().tip;
    for c in 0..300 {
        let target = if c % 2 == 0 { near } else { far };
        run.command(Command::tip(target, 0));
        w.cycle(&mut run, &format!("alternating cycle {c}"));
        let t = run.telemetry();
        assert_eq!(t.tip_target, Some(target));
        if c > 0 {
            assert!(
                dist(t.tip, target) <= dist(last_tip, target) + 1e-12,
                "cycle {c}: the tip went away from its target"
            );
        }
        last_tip = t.tip;
    }
    // Each target held: the solve goes on one filter call a cycle, its tip nearer every
    // cycle, and ends at the answer of one whole solve from where it began.
    for (target, reachable) in [(near, true), (far, false), (near, true)] {
        let from = run.telemetry().q;
        let whole = ik_with(&mut model, target, &from, &IkOptions::default());
        run.command(Command::tip(target, 0));
        let mut err = f64::INFINITY;
        let mut cycles = 0;
        loop {
            w.cycle(&mut run, "held");
            let t = run.telemetry();
            let e = dist(t.tip, target);
            assert!(e <= err + 1e-6, "held: the tip went away from the target, {err} -> {e}");
            err = e;
            cycles += 1;
            if !t.ik_solving {
                break;
            }
            assert!(cycles < 100, "the solve did not end");
        }
        let t = run.telemetry();
        assert!(cycles > 1, "the solve took {cycles} cycle(s)");
        assert!(dist(t.tip, whole.tip) <= 1e-9, "{:?} vs the whole solve's {:?}", t.tip, whole.tip);
        assert_eq!(t.reasons.names().any(|n| n == "tip_unreachable"), !reachable, "{:?}", t.reasons);
        assert_eq!(whole.reached, reachable);
        if reachable {
            assert!(dist(t.tip, target) < 10e-6, "{:?}", t.tip);
        }
    }
}

/// The console re-sends its target at its command rate: an out-of-reach target's ended
/// solve keeps its answer, so `tip_unreachable` stays said on every cycle it is re-sent
/// (no new solve, no filter call) and is not taken back while one would run; the clutch
/// out lets it go (the target follows the tip, which is within reach of itself).
#[test]
fn a_re_sent_target_keeps_its_ended_solves_answer() {
    let cfg = Config::from_toml_str(include_str!("../../config/three-section.toml")).unwrap();
    let far = [0.3, 0.0, 0.0];
    let mut run = SimRun::new(&cfg).unwrap();
    run.set_ik_split(Some(1));
    run.command(Command::tip(far, 0));
    let mut cycles = 0;
    loop {
        run.run(1.0 / f64::from(run_rate(&run)));
        cycles += 1;
        if !run.telemetry().ik_solving {
            break;
        }
        assert!(cycles < 100, "the solve did not end");
    }
    let t = run.telemetry();
    assert!(t.reasons.names().any(|n| n == "tip_unreachable"), "{:?}", t.reasons);
    let q = t.q;
    for c in 0..50 {
        run.set_ik_split(Some(1));
        run.command(Command::tip(far, 0));
        run.run(1.0 / f64::from(run_rate(&run)));
        let t = run.telemetry();
        assert!(t.reasons.names().any(|n| n == "tip_unreachable"), "cycle {c}: {:?}", t.reasons);
        assert!(!t.ik_solving, "cycle {c}: no new solve for the same target");
        assert_eq!(t.ik_calls, 0, "cycle {c}: no filter call");
        assert_eq!(t.q.as_slice(), q.as_slice(), "cycle {c}: the configuration stays");
    }
}
