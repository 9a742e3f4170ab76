//! The imperfect plant (conduit friction, the shape sensor), the paper's stiffness
//! identification on it, the feedback loop and its tracking experiment, and tendon-space
//! commands: through the real binary (`identify`, `track`) and the real controller on the
//! virtual rig in simulated time ([`SimRun`]).
//!
//! Fixture: `config/catheter-bench.toml` (the paper's catheter, Ka = 2281 N, Kb = 458 N mm^2,
//! with friction on) and `config/track-six-poses.jsonl`.

use crate::common;

use serde_json::Value;
use std::process::Command as Process;
use tendon_teleop::lab::simrun::SimRun;
use tendon_teleop::model::ResolveError;
use tendon_teleop::wire::Command;

fn bin() -> Process {
    let mut c = Process::new(env!("CARGO_BIN_EXE_tendon-teleop"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn run_json(args: &[&str]) -> Value {
    let out = bin().args(args).output().unwrap();
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn identify_on_the_simulated_catheter_recovers_the_papers_stiffnesses() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fig6");
    let v = run_json(&["identify", "--config", "config/catheter-bench.toml", "--out", out.to_str().unwrap()]);
    let rel = |k: &str, want: f64| (v[k].as_f64().unwrap() / want - 1.0).abs();
    // The plant's own values (stiffness_error = 0: the paper's identified catheter).
    let (ka, kb) = (2281.0, 4.58e-4);
    assert!(rel("ka_geometric", ka) < 0.03, "{v}");
    assert!(rel("kb_geometric", kb) < 0.03, "{v}");
    assert!(rel("ka", ka) < 0.06, "{v}");
    assert!(rel("kb", kb) < 0.06, "{v}");
    // Friction makes flexion stiffer than extension (the capstan law), with hysteresis.
    assert!(v["ka_flex"].as_f64().unwrap() > v["ka_extend"].as_f64().unwrap(), "{v}");
    assert!(v["kb_flex"].as_f64().unwrap() > v["kb_extend"].as_f64().unwrap(), "{v}");
    assert!(v["hysteresis_n"].as_f64().unwrap() > 1.0, "{v}");
    assert_eq!(v["points"], 18, "3 lengths x 3 angles x 2 directions");
    for f in ["identify.csv", "fig6c.svg", "fig6d.svg"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // The CSV it wrote fits to the same numbers (the --data path on the protocol's data).
    let again = run_json(&["identify", "--data", out.join("identify.csv").to_str().unwrap()]);
    assert!((again["ka"].as_f64().unwrap() / v["ka"].as_f64().unwrap() - 1.0).abs() < 1e-9);
}

#[test]
fn feedback_cuts_the_tracking_error_of_the_frictional_plant() {
    let open = run_json(&["track", "config/track-six-poses.jsonl", "--config", "config/catheter-bench.toml"]);
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/catheter-bench.toml")).unwrap();
    let on = text.replace("feedback = \"off\"", "feedback = \"integral\"");
    assert_ne!(on, text);
    let cfg = dir.path().join("fb.toml");
    std::fs::write(&cfg, on).unwrap();
    let out = dir.path().join("fig13");
    let closed = run_json(&[
        "track",
        "config/track-six-poses.jsonl",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let (o, c) = (open["rms"]["kappa"].as_f64().unwrap(), closed["rms"]["kappa"].as_f64().unwrap());
    assert!(o >= 0.5, "friction matters open loop: {o} 1/m");
    assert!(c * 5.0 <= o, "feedback cuts it five-fold: {o} -> {c}");
    assert_eq!(open["poses"].as_array().unwrap().len(), 6);
    let p = &closed["poses"][1];
    assert_eq!(p["q_cmd"]["kappa"][0], 40.0);
    assert!(p["q_true"]["kappa"].is_array() && p["q_sensor"]["eps"].is_number(), "{p}");
    for f in ["track.csv", "track_kappa.svg", "track_eps.svg"] {
        assert!(out.join(f).exists(), "{f}");
    }
}

#[test]
fn the_default_design_without_simulation_tracks_exactly() {
    // No [simulation]: the plant is the model, so open-loop tracking is exact.
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("s.jsonl");
    std::fs::write(&script, "{\"t\": 0, \"kappa\": 40, \"eps\": 0.1}\n{\"t\": 1, \"kappa\": -20, \"eps\": 0.1}\n")
        .unwrap();
    let v = run_json(&["track", script.to_str().unwrap()]);
    // Exact up to the encoder: one count is 0.27 um of tendon here.
    assert!(v["rms"]["kappa"].as_f64().unwrap() < 1e-3, "{v}");
}

#[test]
fn tendon_space_commands_move_within_the_limits_and_refuse_over_tension() {
    let cfg = common::catheter_bench();
    let mut run = SimRun::new(&cfg).unwrap();
    // Pull the east tendon 5 mm, the others slack: the catheter bends toward east (-x).
    run.command(Command::displacements(&[5e-3, -1e-3, -1e-3, -1e-3], 0));
    let max_step = cfg.controller.max_tendon_speed / f64::from(cfg.controller.rate_hz);
    let mut prev = run.telemetry().displacements;
    let moved = run.run_until(2.0, |t| {
        for i in 0..4 {
            assert!((t.displacements[i] - prev[i]).abs() <= max_step * (1.0 + 1e-9), "rate limit");
        }
        prev = t.displacements;
        t.displacements[0] == 5e-3
    });
    assert!(moved);
    run.run(1.0);
    let t = run.telemetry();
    assert!(t.measured.q.v[0] < -10.0, "bent toward the pulled tendon: {:?}", t.measured.q);
    assert!(t.command_error.is_none());
    // 60 mm would pull far above max_tension: refused, the targets hold.
    let held = t.displacements;
    run.command(Command::displacements(&[60e-3, 0.0, 0.0, 0.0], 0));
    run.run(0.5);
    let t = run.telemetry();
    assert!(matches!(t.command_error, Some((_, ResolveError::OverTension(0)))), "{:?}", t.command_error);
    assert_eq!(t.displacements, held);
}

#[test]
fn bad_identification_data_and_track_scripts_are_one_line_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("bad.jsonl");
    std::fs::write(&script, "{\"t\": 0, \"kappa\": [1, 2]}\n").unwrap();
    let out = bin().args(["track", script.to_str().unwrap()]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("line 1"), "{err}");
    let out = bin().args(["track", "/nonexistent/script.jsonl"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    // A tendon-space line in a track script is refused (track compares curvature).
    std::fs::write(&script, "{\"t\": 0, \"displacements\": [0, 0, 0]}\n").unwrap();
    let out = bin().args(["track", script.to_str().unwrap()]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn a_run_on_the_frictional_plant_with_feedback_replays_bit_for_bit() {
    // The plant, the sensor's noise and the feedback loop are determined by the cycle index:
    // a recorded run replays with zero mismatches.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/catheter-bench.toml")).unwrap();
    let cfg = dir.path().join("fb.toml");
    std::fs::write(&cfg, text.replace("feedback = \"off\"", "feedback = \"integral\"")).unwrap();
    let script = dir.path().join("s.jsonl");
    std::fs::write(&script, "{\"t\": 0, \"kappa\": [20, 0]}\n{\"t\": 1, \"kappa\": [0, 30]}\n").unwrap();
    let rec = dir.path().join("run.mcap");
    let out = bin()
        .args(["play", "--config", cfg.to_str().unwrap(), "--record", rec.to_str().unwrap(), script.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let last = lines.last().unwrap();
    assert_eq!(last["feedback"], "integral");
    assert_eq!(last["sensor"]["source"], "simulated", "{last}");
    assert!(last["q_correction"]["kappa"].is_array(), "{last}");
    let v = run_json(&["replay", rec.to_str().unwrap()]);
    assert_eq!(v["mismatches"], 0, "{v}");
    assert!(v["compared"].as_u64().unwrap() > 500, "{v}");
}
