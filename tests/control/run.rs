//! The controller's real-time thread on the virtual rig: the start-up sequence on the
//! bus, commands reaching the drives and the simulated catheter, and the paper's min-norm
//! versus minimax contrast measured on the catheter.
//!
//! Fixture: `config/fig11.toml` (the paper's Figs. 11-12 three-tendon design, nodes 1-3,
//! 1 kHz), on [`virtual_rig`]. No wall-clock timing is asserted: each test waits for
//! conditions with generous timeouts. The tests share the two cores, so they run one at a time
//! ([`common::real_time`], with the real-thread test of `faults`).

use crate::common;

use crate::common::fig11;
use std::time::{Duration, Instant};
use tendon_teleop::ResolverKind;
use tendon_teleop::can::cia402::{self, Message};
use tendon_teleop::can::{CanBus, VirtualNode};
use tendon_teleop::control::{Command, ControlError, Controller, StartOptions, State, Telemetry};
use tendon_teleop::model::Model;
use tendon_teleop::sim::virtual_rig;

fn wait(ctl: &Controller, what: &str, secs: u64, f: impl FnMut(&Telemetry) -> bool) -> Telemetry {
    common::wait_for(ctl, what, Duration::from_secs(secs), f)
}

/// Latest RPDO1 target per node seen by `sniffer`.
fn drain_targets(sniffer: &mut VirtualNode, last: &mut [Option<(u16, i32)>; 4]) {
    while let Ok(Some(f)) = sniffer.try_recv() {
        if let Ok(Message::Rpdo1 { node, controlword, target }) = cia402::decode(&f) {
            last[usize::from(node)] = Some((controlword, target));
        }
    }
}

/// Command (kappa, eps) until the targets equal the model's counts and the drives sit on them.
fn settle(ctl: &Controller, model: &mut Model, kappa: f64, eps: f64) -> (Telemetry, tendon_teleop::model::Solution) {
    let s = model.solve(&model.q_des([kappa, 0.0], Some(eps))).unwrap();
    let t0 = Instant::now();
    let mut seq = 0;
    loop {
        seq += 1;
        ctl.command(Command::new([kappa, 0.0], Some(eps), seq));
        let t = ctl.telemetry();
        let on_target = t.counts_cmd() == s.counts()
            && t.counts_actual().iter().zip(s.counts()).all(|(a, c)| (a - c).abs() <= 2)
            && t.measured.counts[..3].iter().zip(s.counts()).all(|(a, c)| (a - c).abs() <= 2);
        if t.state == State::Running && on_target {
            return (t, s);
        }
        assert!(t.faults.is_empty(), "{:?}", t.faults);
        assert!(t0.elapsed() < Duration::from_secs(30), "not settled: {t:?}\nwant {:?}", s.counts());
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn start_up_then_a_command_reaches_the_drives_and_the_catheter() {
    let _one = common::real_time();
    let cfg = fig11();
    let (bus, mut rig) = virtual_rig(&cfg, None).unwrap();
    let mut sniffer = rig.bus.node();
    let ctl = Controller::start(
        &cfg,
        bus,
        StartOptions { measured: Some(rig.measured.clone()), plant: rig.plant(), ..Default::default() },
    )
    .unwrap();

    // The start-up sequence, in order, as a sniffer on the bus sees it.
    let mut seen: Vec<String> = Vec::new();
    let t0 = Instant::now();
    let mut enabled = [false; 4];
    while !(ctl.telemetry().state == State::Holding && enabled[1..].iter().all(|&e| e)) {
        while let Ok(Some(f)) = sniffer.try_recv() {
            let k = match cia402::decode(&f) {
                Ok(Message::Nmt { command: cia402::NmtCommand::Start, node }) => format!("nmt start {node}"),
                Ok(Message::Nmt { command: cia402::NmtCommand::ResetCommunication, node }) => {
                    format!("nmt reset {node}")
                }
                Ok(Message::SdoRequest {
                    node,
                    request: cia402::SdoRequest::Download { index: 0x6060, sub: 0, data: [8, ..], .. },
                }) => format!("sdo 0x6060=8 {node}"),
                Ok(Message::SdoResponse { node, response: cia402::SdoResponse::DownloadAck { index: 0x6060, .. } }) => {
                    format!("ack {node}")
                }
                Ok(Message::Rpdo1 { controlword, .. }) => format!("cw {controlword:#06x}"),
                Ok(Message::Tpdo1 { node, statusword, .. }) if statusword & 0x6F == 0x27 => {
                    enabled[usize::from(node)] = true;
                    format!("enabled {node}")
                }
                _ => continue,
            };
            if !seen.contains(&k) {
                seen.push(k);
            }
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "start-up incomplete: {seen:?}");
        std::thread::sleep(Duration::from_millis(1));
    }
    let pos = |k: &str| seen.iter().position(|s| s == k).unwrap_or_else(|| panic!("{k} missing from {seen:?}"));
    for node in 1..=3 {
        // The bring-up by SDO (0x6060 = 8 its last write), then NMT start, then the controlwords.
        assert!(pos(&format!("nmt reset {node}")) < pos(&format!("sdo 0x6060=8 {node}")));
        assert!(pos(&format!("sdo 0x6060=8 {node}")) < pos(&format!("ack {node}")));
        assert!(pos(&format!("ack {node}")) < pos(&format!("nmt start {node}")));
        assert!(pos(&format!("nmt start {node}")) < pos("cw 0x0006"));
        assert!(pos("cw 0x000f") < pos(&format!("enabled {node}")));
    }
    assert!(pos("cw 0x0006") < pos("cw 0x0007") && pos("cw 0x0007") < pos("cw 0x000f"));

    // A command: the RPDO1 targets on the bus settle on Model::solve's counts, the drives'
    // TPDO1 positions reach counts_actual, and the catheter's measured q matches q.
    let mut model = Model::from_config(&cfg, None).unwrap();
    let (t, s) = settle(&ctl, &mut model, 40.0, 0.1);
    let mut last = [None; 4];
    std::thread::sleep(Duration::from_millis(20));
    drain_targets(&mut sniffer, &mut last);
    for node in 1..=3u8 {
        assert_eq!(last[usize::from(node)], Some((cia402::CW_ENABLE_OPERATION, s.counts()[usize::from(node - 1)])));
    }
    // Within the following error: a drive within 2 counts of its target is 0.1 um of tendon;
    // the tolerances below are far looser than that moves q.
    let m = t.measured;
    assert!((m.q.v[0] - s.q.v[0]).abs() < 0.1, "measured kappa {} vs {}", m.q.v[0], s.q.v[0]);
    assert!((m.q.eps() - s.q.eps()).abs() < 1e-4, "measured eps {} vs {}", m.q.eps(), s.q.eps());
    assert_eq!(m.slack(), &[false, false, false]);
    let j = t.to_json(&cfg.manipulator.tendons.iter().map(|t| t.name.clone()).collect::<Vec<_>>());
    assert_eq!(j["type"], "telemetry");
    assert_eq!(j["state"], "running");
    assert_eq!(j["q"]["kappa"], s.q.v[0]);
    assert_eq!(j["counts_cmd"].as_array().unwrap().len(), 3);
    assert_eq!(j["measured"]["slack"], serde_json::json!([false, false, false]));
    assert!(j["loop"]["rate_hz"] == 1000 && j["loop"]["overruns"].is_u64());

    // Configuration swaps: a structural change is refused, a resolver change is taken.
    let mut other = cfg.clone();
    other.manipulator.tendons[0].node_id = 9;
    assert!(matches!(ctl.swap_config(other), Err(ControlError::Conflict(_))));
    let mut other = cfg.clone();
    other.controller.rate_hz = 500;
    assert!(matches!(ctl.swap_config(other), Err(ControlError::Conflict(_))));
    let mut mn = cfg.clone();
    mn.controller.resolver = ResolverKind::MinNorm;
    ctl.swap_config(mn.clone()).unwrap();
    let mut mn_model = Model::from_config(&mn, None).unwrap();
    settle(&ctl, &mut mn_model, 20.0, 0.1);
    let stats = ctl.finish();
    assert!(stats.cycles > 100 && stats.frames_received > 0);
    // Shut down: the drives were disabled (switch on disabled).
    for node in 1..=3 {
        assert_eq!(rig.sim.statusword(node).map(|s| s & 0x4F), Some(0x40), "node {node} disabled");
    }
}

#[test]
fn min_norm_goes_slack_past_66_7_and_minimax_does_not() {
    let _one = common::real_time();
    // Paper Fig. 12(a): the min-norm extensor tension crosses zero at kappa = 66.7 1/m, so
    // at kappa = 90 1/m, eps = 0.1 it would have to push; the catheter lets it go slack.
    // Minimax at kappa = 90 drops the extensor to exactly 0 N (Fig. 12(b)): just taut,
    // carrying nothing, and not slack (measured slack means short of taut by more than
    // 2 encoder counts); with a 0.5 N pretension floor every tendon carries tension.
    for (kind, floor) in [(ResolverKind::MinNorm, 0.0), (ResolverKind::Minimax, 0.0), (ResolverKind::Minimax, 0.5)] {
        let mut cfg = fig11();
        cfg.controller.resolver = kind;
        cfg.controller.min_tension = floor;
        let (bus, mut rig) = virtual_rig(&cfg, None).unwrap();
        let ctl = Controller::start(
            &cfg,
            bus,
            StartOptions { measured: Some(rig.measured.clone()), plant: rig.plant(), ..Default::default() },
        )
        .unwrap();
        wait(&ctl, "holding", 20, |t| t.state == State::Holding);
        let mut model = Model::from_config(&cfg, None).unwrap();
        let (t, s) = settle(&ctl, &mut model, 90.0, 0.1);
        let m = t.measured;
        match kind {
            ResolverKind::MinNorm => {
                assert!(s.tensions[0] < 0.0, "min-norm extensor tension {} < 0", s.tensions[0]);
                assert!(m.slack()[0], "extensor slack: {m:?}");
                assert!(
                    (m.q.v[0] - s.q.v[0]).abs() > 1.0,
                    "measured kappa {} differs from the command {}",
                    m.q.v[0],
                    s.q.v[0]
                );
            }
            _ => {
                assert!(s.tensions.min() >= floor - 1e-9);
                assert!(!m.slack().iter().any(|&x| x), "no tendon slack with minimax: {m:?}");
                assert!((m.q.v[0] - s.q.v[0]).abs() < 0.1, "measured kappa {} vs {}", m.q.v[0], s.q.v[0]);
                assert!((m.q.eps() - s.q.eps()).abs() < 1e-4);
            }
        }
        ctl.shutdown();
    }
}

#[test]
fn play_prints_telemetry_lines_and_logs_candump() {
    let _one = common::real_time();
    let cfg = fig11();
    let script = tendon_teleop::wire::parse_script(
        "# a short script\n{\"t\": 0.0, \"kappa\": 20.0, \"eps\": 0.1}\n\n{\"t\": 0.3, \"kappa\": -20.0}\n",
        false,
        1,
        3,
    )
    .unwrap();
    assert_eq!(script.len(), 2);
    assert_eq!(script[1].command.section(0).eps, None);
    assert!(tendon_teleop::wire::parse_script("{\"t\": 1}\n{\"t\": 0.5, \"kappa\": 1}", false, 1, 3).is_err());
    assert!(
        tendon_teleop::wire::parse_script("{\"t\": 0, \"kappa\": 1, \"x\": 2}", false, 1, 3)
            .unwrap_err()
            .to_string()
            .contains("line 1")
    );

    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("can.log");
    let (bus, mut rig) = virtual_rig(&cfg, Some(&log)).unwrap();
    let mut out = Vec::new();
    let plant = rig.plant();
    let options = tendon_teleop::cli::play::PlayOptions { plant, seconds: Some(0.8), record: None };
    tendon_teleop::cli::play::play(&cfg, bus, Some(rig.measured.clone()), &script, options, 30, &mut out).unwrap();
    let lines: Vec<serde_json::Value> =
        String::from_utf8(out).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(lines.len() >= 20, "{} lines at 30 Hz over 0.8 s", lines.len());
    for l in &lines {
        assert_eq!(l["type"], "telemetry");
        for k in ["t", "seq", "state", "q_des", "q", "clipped", "tensions", "displacements", "counts_cmd"] {
            assert!(l.get(k).is_some(), "{k} missing");
        }
        assert!(l["measured"]["slack"].is_array() && l["loop"]["jitter_p99_us"].is_number());
    }
    let last = lines.last().unwrap();
    assert_eq!(last["state"], "running");
    assert_eq!(last["q_des"]["kappa"], -20.0);
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.lines().any(|l| l.contains(" vcan0 080#")), "SYNC logged");
    assert!(text.lines().any(|l| l.contains(" vcan0 181#")), "TPDO1 logged");
}

#[test]
fn bench_loop_reports_its_figures() {
    let _one = common::real_time();
    let j = serde_json::to_value(tendon_teleop::cli::bench::bench_loop(&fig11(), 0.3, None, false).unwrap()).unwrap();
    assert_eq!(j["rate_hz"], 1000, "{j}");
    assert!(j["cycles"].as_u64().unwrap() > 50, "{j}");
    for k in ["p50", "p99", "p999", "max"] {
        assert!(j["jitter_us"][k].is_number(), "{j}");
    }
    assert!(j["compute_us"]["p99"].is_number() && j["overruns"].is_u64());
    assert!(j["mode"] == "spin" || j["mode"] == "sleep");
    assert!(j["sched_fifo"].is_boolean() && j["mlockall"].is_boolean());
}
