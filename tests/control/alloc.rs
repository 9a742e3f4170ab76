//! The whole control loop body allocates nothing: a counting global allocator (per thread)
//! wraps 10 000 cycles of [`ControlCore::cycle`] (drain frames, safety machine, step,
//! encode, send, publish telemetry) on the virtual bus, through start-up, commands across
//! the range, a stop, a fault (EMCY) and a reset, with the simulated drives and catheter
//! stepped in the same thread between cycles (their steps are not counted), and recording
//! on: every cycle's records go into the tap's rings.
//!
//! Fixture: `config/fig11.toml`, 1 kHz, simulated time.

use crate::common;

use tendon_teleop::can::VirtualBus;
use tendon_teleop::control::{Command, ControlCore, Request, State};
use tendon_teleop::sim::Catheter;
use tendon_teleop::sim::{Fault, SimRig};

/// Calls into the allocator (alloc, dealloc, realloc) by this thread so far.
fn count() -> u64 {
    common::counts().calls()
}

#[test]
fn ten_thousand_cycles_of_the_loop_body_allocate_nothing() {
    let cfg = common::fig11();
    let bus = VirtualBus::new();
    let node = bus.node();
    let mut rig = SimRig::new(&cfg, bus.node());
    let (catheter, measured) = Catheter::new(&cfg);
    rig.set_catheter(catheter.into_hook());
    rig.step(0.0, 0.0);
    let (mut core, link) = ControlCore::new(&cfg, Box::new(node), Some(measured)).unwrap();
    // Recording on from the first cycle: the tap's rings drained here between cycles (as
    // the recorder's thread would), outside the counted region.
    let (producer, mut consumer) = tendon_teleop::control::tap::tap();
    assert!(link.tap.put_if_empty(Box::new(producer)).is_ok());
    consumer.flag.set(true);
    let mut recorded = [0u64; 4];
    let handle = rig.handle();
    let before = count();
    assert!(before > 0, "the counter sees set-up allocations");
    let mut in_cycles = 0;
    let mut states = Vec::with_capacity(16);
    let dt = 1e-3;
    for k in 1..=10_000u64 {
        let t_ns = k * 1_000_000;
        // Operator traffic and simulated drive faults (outside the counted region, as other threads would).
        if k % 20 == 0 {
            let a = k as f64 * 1e-3;
            let kappa = 95.0 * (0.7 * a).sin();
            link.command(Command::new([kappa, 0.0], if k % 60 == 0 { None } else { Some(0.1) }, k));
        }
        match k {
            3000 => {
                link.request(Request::Stop);
            }
            5000 => {
                handle.inject(2, Fault::Emcy(0x2310));
            }
            5500 => {
                handle.clear(2);
                link.request(Request::Reset);
            }
            _ => {}
        }
        let a = count();
        core.cycle(t_ns);
        core.record_timing(1_000, 20_000, false);
        in_cycles += count() - a;
        let s = core.telemetry().state;
        if states.last() != Some(&s) {
            states.push(s);
        }
        rig.step(t_ns as f64 * 1e-9 + 0.4e-3, dt);
        recorded[0] += std::iter::from_fn(|| consumer.cycles.pop()).count() as u64;
        recorded[1] += std::iter::from_fn(|| consumer.frames.pop()).count() as u64;
        recorded[2] += std::iter::from_fn(|| consumer.commands.pop()).count() as u64;
        recorded[3] += std::iter::from_fn(|| consumer.events.pop()).count() as u64;
    }
    // The tap saw every cycle, the frames, the commands and the state changes and faults.
    assert_eq!(recorded[0], 10_000);
    assert!(recorded[1] > 60_000 && recorded[2] >= 400 && recorded[3] >= 6, "{recorded:?}");
    assert_eq!(consumer.dropped(), 0);
    assert_eq!(in_cycles, 0, "{in_cycles} allocations in 10 000 cycles");
    // The run went through every state it was meant to.
    for s in [State::Enabling, State::Holding, State::Running, State::Fault] {
        assert!(states.contains(&s), "{s:?} not visited: {states:?}");
    }
    assert_eq!(core.telemetry().state, State::Running);
}

/// The imperfect plant and the feedback loop allocate nothing either: 5000 cycles on
/// `config/catheter-bench.toml` (conduit friction, the shape sensor at 40 Hz) with
/// `feedback = "integral"`, counting the control cycle AND the plant's step (which runs on
/// the control thread in lockstep), through commands across the range.
#[test]
fn the_plant_and_the_feedback_loop_allocate_nothing() {
    let mut cfg = common::catheter_bench();
    cfg.controller.feedback = tendon_teleop::config::FeedbackMode::Integral;
    let bus = VirtualBus::new();
    let node = bus.node();
    let mut rig = SimRig::new(&cfg, bus.node());
    let (catheter, measured) = Catheter::new(&cfg);
    rig.set_catheter(catheter.into_hook());
    rig.step(0.0, 0.0);
    let (mut core, link) = ControlCore::new(&cfg, Box::new(node), Some(measured)).unwrap();
    let mut in_cycles = 0;
    let period = 2_000_000u64; // 500 Hz
    for k in 1..=5_000u64 {
        let t_ns = k * period;
        if k % 50 == 0 {
            let a = k as f64 * 2e-3;
            link.command(Command::new([40.0 * (0.5 * a).sin(), 30.0 * (0.3 * a).cos()], None, k));
        }
        let a = count();
        core.cycle(t_ns);
        rig.step(t_ns as f64 * 1e-9 + 0.8e-3, 2e-3);
        in_cycles += count() - a;
    }
    let t = core.telemetry();
    assert_eq!(t.state, State::Running);
    assert!(t.sensor_counts.0 > 150, "the sensor was heard: {:?}", t.sensor_counts);
    assert!(t.q_correction.as_slice().iter().any(|v| *v != 0.0), "feedback corrected");
    assert_eq!(in_cycles, 0, "{in_cycles} allocations in 5000 cycles with the plant");
}

/// Task space allocates nothing either: 3000 cycles on `config/two-section.toml` with a
/// tip command every 10 cycles along a circle (each one the controller's inverse
/// kinematics, then the step), the clutch out and in, and tip deltas.
#[test]
fn the_loop_with_inverse_kinematics_allocates_nothing() {
    let cfg = tendon_teleop::config::Config::from_toml_str(include_str!("../../config/two-section.toml")).unwrap();
    let (bus, mut rig) = tendon_teleop::sim::virtual_rig(&cfg, None).unwrap();
    let mut plant = rig.plant().unwrap();
    let (mut core, link) = ControlCore::new(&cfg, bus, Some(rig.measured.clone())).unwrap();
    let period = 1_000_000_000 / u64::from(cfg.controller.rate_hz);
    let mut in_cycles = 0;
    let mut tips = 0;
    for k in 1..=3_000u64 {
        let t_ns = k * period;
        if k > 200 && k % 10 == 0 {
            let a = k as f64 * 0.002;
            let c = if k % 100 == 0 {
                Command::tip_delta([0.0005, 0.0, 0.0], k)
            } else {
                Command::tip([0.006 * a.cos() - 0.006, 0.006 * a.sin(), 0.095], k)
            };
            link.command(c);
            tips += 1;
        }
        match k {
            1500 => {
                link.request(Request::ClutchOut);
            }
            1700 => {
                link.request(Request::ClutchIn);
            }
            _ => {}
        }
        let a = count();
        core.cycle(t_ns);
        in_cycles += count() - a;
        plant(t_ns);
    }
    let t = core.telemetry();
    assert_eq!(t.state, State::Running);
    assert!(t.tip_target.is_some() && tips > 250);
    assert_eq!(in_cycles, 0, "{in_cycles} allocations in 3000 cycles with inverse kinematics");
}
