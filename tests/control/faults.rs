//! The safety state machine on the virtual bus, cycle by cycle: every fault reaches `fault`
//! within 3 cycles of the cycle in which it can first be detected, quick-stops every drive,
//! is named in telemetry, and only a reset resumes; a command timeout holds without a
//! fault; a configuration swap never makes a target jump by more than the rate limit.
//!
//! Fixture: `config/fig11.toml` (three drives, nodes 1, 2, 3, 1 kHz, heartbeat 100 ms). The
//! loop body ([`ControlCore::cycle`]) and the simulated drives ([`SimRig::step`]) are
//! stepped alternately in the test thread with simulated time, so cycle counts are exact.
//! One test at the end runs the real thread, waiting for conditions with generous timeouts
//! (one at a time with `run`'s: [`common::real_time`]).

use crate::common;

use crate::common::fig11;
use std::sync::Arc;
use std::time::Duration;
use tendon_teleop::Config;
use tendon_teleop::can::cia402::{self, Message};
use tendon_teleop::can::{BusError, CanBus, CanFrame, NodeControl, VirtualBus, VirtualNode};
use tendon_teleop::control::{Command, ControlCore, Controller, Link, StartOptions, State, Telemetry};
use tendon_teleop::sim::virtual_rig;
use tendon_teleop::sim::{Fault, SimRig};

/// The controller's loop body and the simulated drives, stepped in turn.
pub(crate) struct Rig {
    pub(crate) core: ControlCore,
    pub(crate) link: Arc<Link>,
    pub(crate) sim: SimRig<VirtualNode>,
    pub(crate) sniffer: VirtualNode,
    control: NodeControl,
    t_ns: u64,
    period_ns: u64,
    /// Every frame on the bus but the drives' own TPDO1s and heartbeats: (cycle, frame).
    pub(crate) sent: Vec<(u64, CanFrame)>,
}

impl Rig {
    fn new(cfg: &Config) -> Rig {
        Rig::with_sim(cfg, cfg)
    }

    /// The controller of `cfg` and the simulated drives of `sim_cfg` (which start at its
    /// homing offsets).
    pub(crate) fn with_sim(cfg: &Config, sim_cfg: &Config) -> Rig {
        let bus = VirtualBus::new();
        let node = bus.node();
        let control = node.control();
        let sniffer = bus.node();
        let mut sim = SimRig::new(sim_cfg, bus.node());
        sim.step(0.0, 0.0); // boot-up
        let (core, link) = ControlCore::new(cfg, Box::new(node), None).unwrap();
        let period_ns = 1_000_000_000 / u64::from(cfg.controller.rate_hz);
        Rig { core, link, sim, sniffer, control, t_ns: 0, period_ns, sent: Vec::new() }
    }

    pub(crate) fn cycle(&mut self) -> Telemetry {
        self.t_ns += self.period_ns;
        self.core.cycle(self.t_ns);
        let seq = self.core.telemetry().seq;
        while let Ok(Some(f)) = self.sniffer.try_recv() {
            if matches!(cia402::decode(&f), Ok(Message::Tpdo1 { .. } | Message::Heartbeat { .. })) {
                continue;
            }
            self.sent.push((seq, f));
        }
        let t = self.t_ns as f64 * 1e-9;
        self.sim.step(t + 0.4 * self.period_ns as f64 * 1e-9, self.period_ns as f64 * 1e-9);
        *self.core.telemetry()
    }

    pub(crate) fn until(&mut self, what: &str, max: u32, mut f: impl FnMut(&Telemetry) -> bool) -> Telemetry {
        for _ in 0..max {
            let t = self.cycle();
            if f(&t) {
                return t;
            }
        }
        panic!("{what}: not reached in {max} cycles; telemetry {:?}", self.core.telemetry());
    }

    fn enabled(cfg: &Config) -> Rig {
        let mut r = Rig::new(cfg);
        r.until("holding after start-up", 2000, |t| t.state == State::Holding);
        r
    }

    fn command(&self, kappa: f64, eps: f64, seq: u64) {
        self.link.command(Command::new([kappa, 0.0], Some(eps), seq));
    }

    /// Run `cycles` cycles re-sending the same command every 10 (as an operator's 100 Hz stream).
    pub(crate) fn drive(&mut self, kappa: f64, eps: f64, cycles: u32) -> Telemetry {
        let mut t = *self.core.telemetry();
        for k in 0..cycles {
            if k % 10 == 0 {
                self.command(kappa, eps, u64::from(k));
            }
            t = self.cycle();
        }
        t
    }

    /// Run `cycles` cycles with no new command.
    fn drive_held(&mut self, cycles: u32) -> Telemetry {
        let mut t = *self.core.telemetry();
        for _ in 0..cycles {
            t = self.cycle();
        }
        t
    }

    /// The controlwords of the RPDO1s sent in cycle `seq`, by node.
    fn rpdos_in(&self, seq: u64) -> Vec<(u8, u16, i32)> {
        self.sent
            .iter()
            .filter(|(s, _)| *s == seq)
            .filter_map(|(_, f)| match cia402::decode(f) {
                Ok(Message::Rpdo1 { node, controlword, target }) => Some((node, controlword, target)),
                _ => None,
            })
            .collect()
    }
}

/// Assert the fault state, its name, and a quick stop to every drive in the entry cycle.
fn assert_faulted(r: &Rig, t: &Telemetry, name: &str, possible_at: u64) {
    assert_eq!(t.state, State::Fault);
    let f = t.faults.iter().find(|f| f.name() == name).unwrap_or_else(|| panic!("no {name} in {:?}", t.faults));
    assert!(
        f.seq >= possible_at && f.seq - possible_at <= 3,
        "{name} detected in cycle {}, possible at {possible_at}",
        f.seq
    );
    assert!(t.seq - possible_at <= 3, "fault state in cycle {}, detection possible at {possible_at}", t.seq);
    let rpdos = r.rpdos_in(t.seq);
    if name != "bus_error" {
        assert_eq!(rpdos.len(), 3, "one RPDO1 per drive in the fault cycle");
        for (node, cw, target) in rpdos {
            assert_eq!(cw, cia402::CW_QUICK_STOP, "node {node} told to quick stop");
            let i = usize::from(node - 1);
            assert_eq!(target, t.counts_actual[i], "node {node}'s target held at its position");
        }
    }
}

/// Reset, and check that the controller re-enables to holding and runs on a new command.
fn assert_reset_resumes(r: &mut Rig) {
    // Stays in fault without a reset.
    for _ in 0..50 {
        assert_eq!(r.cycle().state, State::Fault);
    }
    r.link.request(tendon_teleop::control::Request::Reset);
    let t = r.until("holding after reset", 2000, |t| t.state == State::Holding);
    assert!(t.faults.is_empty(), "faults cleared by a successful reset: {:?}", t.faults);
    // The command sent before the fault does not resume on its own; a new one does.
    for _ in 0..20 {
        assert_eq!(r.cycle().state, State::Holding);
    }
    r.command(20.0, 0.05, 99);
    r.until("running after reset", 10, |t| t.state == State::Running);
}

#[test]
fn start_up_brings_each_drive_up_by_sdo_then_starts_it_with_controlwords_6_7_f() {
    let mut r = Rig::enabled(&fig11());
    // Each drive's SDO requests in order (index, sub), and the order of everything else.
    let mut sdo: std::collections::BTreeMap<u8, Vec<(u16, u8)>> = Default::default();
    let mut kinds: Vec<String> = Vec::new();
    for (_, f) in &r.sent {
        let k = match cia402::decode(f) {
            Ok(Message::Nmt { command, node }) => format!("nmt {command:?} {node}"),
            Ok(Message::Rpdo1 { controlword, .. }) => format!("cw {controlword:#x}"),
            _ if f.id & !0x7F == 0x600 && f.data[0] >> 5 != 3 && f.data[0] >> 5 != 0 => {
                let node = (f.id & 0x7F) as u8;
                sdo.entry(node).or_default().push((u16::from_le_bytes([f.data[1], f.data[2]]), f.data[3]));
                "sdo".to_string()
            }
            _ => continue,
        };
        if kinds.last() != Some(&k) {
            kinds.push(k);
        }
    }
    let want = [
        "nmt ResetCommunication 1",
        "nmt ResetCommunication 2",
        "nmt ResetCommunication 3",
        "sdo",
        "nmt Start 1",
        "nmt Start 2",
        "nmt Start 3",
        "cw 0x6",
        "cw 0x7",
        "cw 0xf",
    ];
    assert_eq!(kinds, want);
    let order: Vec<(u16, u8)> = vec![
        (0x1000, 0),
        (0x1018, 1),
        (0x1018, 2),
        (0x1018, 3),
        (0x1018, 4),
        (0x1008, 0),
        (0x1400, 1),
        (0x1400, 2),
        (0x1600, 0),
        (0x1600, 1),
        (0x1600, 2),
        (0x1600, 0),
        (0x1400, 1),
        (0x1800, 1),
        (0x1800, 2),
        (0x1A00, 0),
        (0x1A00, 1),
        (0x1A00, 2),
        (0x1A00, 0),
        (0x1800, 1),
        (0x60C2, 1),
        (0x60C2, 2),
        (0x1017, 0),
        (0x1016, 1),
        (0x6060, 0),
        (0x6061, 0),
        (0x6041, 0),
        (0x6064, 0),
    ];
    for node in 1..=3 {
        assert_eq!(sdo[&node], order, "node {node}: the bring-up's objects in order");
        assert_eq!(r.sim.handle().statusword(node).map(|s| s & 0x6F), Some(0x27), "node {node} operation enabled");
    }
    assert_eq!(r.cycle().state, State::Holding);
}

#[test]
fn emcy_faults_within_three_cycles_and_only_reset_resumes() {
    let mut r = Rig::enabled(&fig11());
    r.drive(30.0, 0.1, 100);
    r.sim.handle().inject(2, Fault::Emcy(0x2310));
    // The drive sends EMCY in its next step, after this cycle: detection is possible next cycle.
    let possible_at = r.core.telemetry().seq + 1;
    let t = r.until("fault after EMCY", 10, |t| t.state == State::Fault);
    assert_faulted(&r, &t, "emcy", possible_at);
    assert_eq!(t.faults.find(tendon_teleop::control::FaultKind::Emcy).unwrap().code, 0x2310);
    // The drive refuses a reset while its fault persists: still fault.
    r.link.request(tendon_teleop::control::Request::Reset);
    let t = r.until("fault again", 1000, |t| t.state == State::Fault && t.seq > possible_at + 5);
    assert_eq!(t.state, State::Fault);
    r.sim.handle().clear(2);
    assert_reset_resumes(&mut r);
}

#[test]
fn a_tpdo1_of_the_wrong_length_is_pdo_length() {
    for len in [2usize, 4, 8] {
        let mut r = Rig::enabled(&fig11());
        r.drive(30.0, 0.1, 50);
        // A TPDO1 of node 2 mapped otherwise (a statusword alone, say): not its 6 bytes.
        let f = CanFrame::new(cia402::TPDO1_BASE + 2, &[0x27, 0x02, 0, 0, 0, 0, 0, 0][..len]).unwrap();
        r.sniffer.send(&f).unwrap();
        let possible_at = r.core.telemetry().seq + 1;
        let t = r.until("fault after the short TPDO1", 10, |t| t.state == State::Fault);
        assert_faulted(&r, &t, "pdo_length", possible_at);
        let f = t.faults.find(tendon_teleop::control::FaultKind::PdoLength).unwrap();
        assert_eq!((f.node, f.code), (2, len as u32));
        assert_eq!(f.message(), format!("node 2: TPDO1 of {len} bytes, the mapping has 6"));
        assert_reset_resumes(&mut r);
    }
}

#[test]
fn a_stalled_motor_is_a_following_error() {
    let mut r = Rig::enabled(&fig11());
    r.drive(30.0, 0.1, 50);
    r.sim.handle().inject(3, Fault::FollowingError);
    // The stalled motor trips once the target moves beyond the limit: command a big move.
    let mut t = *r.core.telemetry();
    let mut possible_at = None;
    for k in 0..5000u32 {
        if k % 10 == 0 {
            r.command(90.0, 0.1, u64::from(k));
        }
        let sw = r.sim.handle().statusword(3).unwrap();
        t = r.cycle();
        if possible_at.is_none() && cia402::statusword_fault(sw) {
            // The drive faulted in the previous step; its TPDO1 answers this cycle's SYNC.
            possible_at = Some(t.seq + 1);
        }
        if t.state == State::Fault {
            break;
        }
    }
    assert_eq!(t.state, State::Fault);
    // Whichever evidence came first (EMCY 0x8611, statusword bit 13, or our own target check), it is named.
    assert!(t.has_fault("following_error"), "{:?}", t.faults);
    if let Some(p) = possible_at {
        assert!(t.seq <= p + 3);
    }
    assert_faulted(&r, &t, "following_error", t.faults.iter().map(|f| f.seq).min().unwrap());
    r.sim.handle().clear(3);
    assert_reset_resumes(&mut r);
}

/// A CiA 402 drive's answer to the master's bring-up SDO `request`: writes acknowledged,
/// reads from a short table (device type 0x0192, an expedited name, mode 8, switch on
/// disabled, everything else 0).
fn answer_sdo(node: u8, request: cia402::SdoRequest) -> tendon_teleop::can::CanFrame {
    use cia402::{SdoRequest, SdoValue};
    match request {
        SdoRequest::Download { index, sub, .. } => cia402::sdo_download_ack(node, index, sub),
        SdoRequest::Upload { index, sub } => {
            let v = match (index, sub) {
                (0x1000, 0) => SdoValue::U32(0x0002_0192),
                (0x1008, 0) => SdoValue::U32(u32::from_le_bytes(*b"fake")),
                (0x6061, 0) => SdoValue::I8(8),
                (0x6041, 0) => SdoValue::U16(0x0040),
                _ => SdoValue::U32(0),
            };
            cia402::sdo_upload_response(node, index, sub, v)
        }
        SdoRequest::Abort { index, sub, code } => cia402::sdo_abort(node, index, sub, code),
    }
}

#[test]
fn statusword_fault_bit_without_emcy_is_drive_fault() {
    // A drive whose EMCY is lost: the TPDO1's fault bit alone must fault the controller.
    let cfg = fig11();
    let bus = VirtualBus::new();
    let node = bus.node();
    let mut fake = bus.node(); // plays all three drives by hand
    let sniffer_bus = bus.clone();
    let (mut core, link) = ControlCore::new(&cfg, Box::new(node), None).unwrap();
    let _ = (sniffer_bus, &link);
    let mut t_ns = 0;
    let mut sw = [0x0040u16; 3];
    for cycle in 0..200u64 {
        t_ns += 1_000_000;
        core.cycle(t_ns);
        // Answer like drives: heartbeats, SDO acks, TPDO1s with states following the controlwords.
        let mut sync = false;
        let mut cws = [None; 3];
        while let Ok(Some(f)) = fake.try_recv() {
            match cia402::decode(&f) {
                Ok(Message::Sync { .. }) => sync = true,
                Ok(Message::Rpdo1 { node, controlword, .. }) => cws[usize::from(node - 1)] = Some(controlword),
                // The bring-up: a boot-up after NMT reset communication, every SDO answered.
                Ok(Message::Nmt { command: cia402::NmtCommand::ResetCommunication, node }) => {
                    fake.send(&cia402::heartbeat(node, cia402::NmtState::BootUp)).unwrap();
                }
                Ok(Message::SdoRequest { node, request }) => fake.send(&answer_sdo(node, request)).unwrap(),
                _ => {}
            }
        }
        for n in 1..=3u8 {
            if cycle % 50 == 0 {
                fake.send(&cia402::heartbeat(n, cia402::NmtState::Operational)).unwrap();
            }
            if sync {
                fake.send(&cia402::tpdo1(n, sw[usize::from(n - 1)], 0)).unwrap();
            }
            sw[usize::from(n - 1)] = match cws[usize::from(n - 1)] {
                Some(0x06) => 0x0031,
                Some(0x07) => 0x0033,
                Some(0x0F) => 0x0037,
                _ => sw[usize::from(n - 1)],
            };
        }
        if core.telemetry().state == State::Holding {
            break;
        }
    }
    assert_eq!(core.telemetry().state, State::Holding);
    // Drive 1 reports fault (0x0008) in its next TPDO1.
    core.cycle(t_ns + 1_000_000);
    let possible_at = core.telemetry().seq + 1;
    for n in 1..=3u8 {
        let s = if n == 1 { 0x0008 } else { 0x0037 };
        fake.send(&cia402::tpdo1(n, s, 0)).unwrap();
    }
    core.cycle(t_ns + 2_000_000);
    let t = core.telemetry();
    assert_eq!(t.state, State::Fault);
    let f = t.faults.iter().find(|f| f.name() == "drive_fault").expect("drive_fault named");
    assert_eq!((f.node, f.code), (1, 0x0008));
    assert!(t.seq <= possible_at + 3);
}

#[test]
fn a_silent_drive_is_heartbeat_lost_after_three_periods() {
    let cfg = fig11();
    let mut r = Rig::enabled(&cfg);
    r.drive(30.0, 0.1, 50);
    r.sim.handle().inject(1, Fault::Silent);
    // Its last sign of life is the TPDO1 answering this cycle's SYNC (drained next cycle);
    // silence is a fault once 3 heartbeat periods (300 cycles at 1 kHz) have passed since.
    let last_life = r.core.telemetry().seq + 1;
    let possible_at = last_life + 3 * u64::from(cfg.drive.heartbeat_ms) + 1;
    let t = r.until("fault after silence", 1000, |t| t.state == State::Fault);
    assert_faulted(&r, &t, "heartbeat_lost", possible_at);
    let f = t.faults.iter().find(|f| f.name() == "heartbeat_lost").unwrap();
    assert_eq!(f.node, 1, "the silent drive is named");
    assert!(t.seq >= possible_at - 1, "not before 3 heartbeat periods: cycle {}, possible {possible_at}", t.seq);
    r.sim.handle().clear(1);
    assert_reset_resumes(&mut r);
}

#[test]
fn a_bus_write_error_is_bus_error() {
    let mut r = Rig::enabled(&fig11());
    r.drive(30.0, 0.1, 50);
    r.control.fail_send(Some(BusError::BusOff));
    let possible_at = r.core.telemetry().seq + 1;
    let t = r.until("fault after send error", 10, |t| t.state == State::Fault);
    assert_faulted(&r, &t, "bus_error", possible_at);
    r.control.fail_send(None);
    // The first cycle with a working bus sends quick stop to every drive.
    let t = r.cycle();
    assert_eq!(r.rpdos_in(t.seq).iter().filter(|x| x.1 == cia402::CW_QUICK_STOP).count(), 3);
    assert_reset_resumes(&mut r);
}

#[test]
fn a_following_error_beyond_the_limit_faults() {
    let mut cfg = fig11();
    // The simulated drives may only move slowly: the target (at the rate limit) runs away from them.
    cfg.drive.max_velocity = 1.0e5;
    cfg.drive.following_error_limit = 5_000;
    let mut r = Rig::enabled(&cfg);
    let mut t = *r.core.telemetry();
    for k in 0..2000u32 {
        if k % 10 == 0 {
            r.command(60.0, 0.1, u64::from(k));
        }
        t = r.cycle();
        if t.state == State::Fault {
            break;
        }
    }
    assert!(t.has_fault("following_error"), "{:?}", t.faults);
    let first = t.faults.iter().map(|f| f.seq).min().unwrap();
    assert_faulted(&r, &t, "following_error", first);
}

#[test]
fn a_command_timeout_holds_without_a_fault_and_stop_holds() {
    let cfg = fig11();
    let mut r = Rig::enabled(&cfg);
    r.command(40.0, 0.1, 1);
    let t = r.until("running", 5, |t| t.state == State::Running);
    let started = t.seq;
    // No more commands: hold once command_timeout_ms (250 cycles) has passed, without a fault.
    let t = r.until("holding after timeout", 400, |t| t.state == State::Holding);
    assert!(t.seq - started >= 249, "not before the timeout: {} cycles", t.seq - started);
    assert!(t.faults.is_empty());
    let held = t.counts_cmd;
    for _ in 0..100 {
        let t = r.cycle();
        assert_eq!(t.state, State::Holding);
        assert_eq!(t.counts_cmd, held, "targets hold");
        assert!(t.faults.is_empty());
    }
    // Stop while running holds at once; the stopped command does not resume, a new one does.
    r.command(-30.0, 0.1, 2);
    r.until("running again", 5, |t| t.state == State::Running);
    r.cycle();
    r.link.request(tendon_teleop::control::Request::Stop);
    let t = r.cycle();
    assert_eq!(t.state, State::Holding);
    let held = t.counts_cmd;
    for _ in 0..20 {
        assert_eq!(r.cycle().counts_cmd, held);
    }
    r.command(-30.0, 0.1, 3);
    r.until("running after a new command", 5, |t| t.state == State::Running);
}

#[test]
fn a_config_swap_never_makes_a_target_jump() {
    let cfg = fig11();
    let mut r = Rig::enabled(&cfg);
    let max_step = cfg.controller.max_tendon_speed / f64::from(cfg.controller.rate_hz);
    r.drive(50.0, 0.1, 200);
    // Mid-ramp and settled: swap to min-norm with a different gear ratio and homing offset.
    let mut next = cfg.clone();
    next.controller.resolver = tendon_teleop::ResolverKind::MinNorm;
    next.drive.gear_ratio = 58.0;
    next.drive.homing_offset = 10_000;
    next.controller.max_tendon_speed = 0.02;
    let mut prev = r.core.telemetry().counts_cmd;
    let cpm = |c: &Config| c.drive_params(0).counts_per_metre();
    let limit = (max_step * cpm(&cfg).max(cpm(&next))).ceil() as i32 + 1;
    let mut swapped = false;
    for k in 0..600u32 {
        if k == 3 {
            assert!(r.link.pending.replace(Box::new(pending(&next))).is_none());
            swapped = true;
        }
        if k % 10 == 0 {
            r.command(if k < 300 { 50.0 } else { -20.0 }, 0.1, u64::from(k) + 100);
        }
        let t = r.cycle();
        assert!(t.faults.is_empty(), "{:?}", t.faults);
        for i in 0..3 {
            let d = (t.counts_cmd[i] - prev[i]).abs();
            assert!(d <= limit, "cycle {k}: tendon {i} target jumped {d} counts (limit {limit})");
        }
        prev = t.counts_cmd;
    }
    assert!(swapped);
    assert!(r.link.retired.take().is_some(), "the old model comes back to be freed off the real-time thread");
    // Settled on the new model's solution.
    let mut m = tendon_teleop::model::Model::from_config(&next, None).unwrap();
    let s = m.solve(&m.q_des([-20.0, 0.0], Some(0.1))).unwrap();
    let t = r.drive(-20.0, 0.1, 600);
    assert_eq!(t.counts_cmd(), s.counts());
}

/// A configuration built as `Controller::swap_config` builds it.
pub(crate) fn pending(next: &Config) -> tendon_teleop::control::link::Pending {
    let model = tendon_teleop::model::Model::from_config(next, None).unwrap();
    tendon_teleop::control::link::Pending { model, params: tendon_teleop::control::Params::of(next) }
}

#[test]
fn the_real_thread_faults_on_emcy_and_resumes_after_reset() {
    let _one = common::real_time();
    let cfg = fig11();
    let (bus, mut rig) = virtual_rig(&cfg, None).unwrap();
    let ctl = Controller::start(
        &cfg,
        bus,
        StartOptions { measured: Some(rig.measured.clone()), plant: rig.plant(), ..Default::default() },
    )
    .unwrap();
    let wait = |what: &str, f: &dyn Fn(&Telemetry) -> bool| common::wait_for(&ctl, what, Duration::from_secs(20), f);
    wait("holding", &|t| t.state == State::Holding);
    ctl.command(Command::new([30.0, 0.0], Some(0.1), 1));
    wait("running", &|t| t.state == State::Running);
    rig.sim.inject(1, Fault::Emcy(0x5000));
    let t = wait("fault", &|t| t.state == State::Fault);
    assert!(t.has_fault("emcy"));
    let j = t.to_json(&["extensor".into(), "centre".into(), "flexor".into()]);
    assert_eq!(j["state"], "fault");
    assert_eq!(j["faults"][0]["name"], "emcy");
    assert_eq!(j["faults"][0]["tendon"], "extensor");
    rig.sim.clear(1);
    ctl.reset();
    wait("holding after reset", &|t| t.state == State::Holding);
    ctl.command(Command::new([10.0, 0.0], Some(0.1), 2));
    wait("running after reset", &|t| t.state == State::Running);
    let stats = ctl.finish();
    assert!(stats.cycles > 0 && stats.frames_sent > 0 && stats.frames_received > 0);
}

#[test]
fn a_rebooted_drive_is_drive_rebooted_and_reset_brings_it_up_again() {
    let mut r = Rig::enabled(&fig11());
    r.drive(30.0, 0.1, 50);
    // Someone resets node 2 (NMT reset node): it boots again, pre-operational, CSP mode lost.
    r.sniffer.send(&cia402::nmt(cia402::NmtCommand::ResetNode, 2)).unwrap();
    let t = r.until("fault after reboot", 20, |t| t.state == State::Fault);
    let f = t.faults.iter().find(|f| f.name() == "drive_rebooted").expect("drive_rebooted");
    assert_eq!(f.node, 2);
    assert_eq!(f.message(), "node 2: sent a boot-up after it was started: it has reset itself");
    let nmt = |r: &Rig, cmd: u8| r.sent.iter().filter(|(_, f)| f.id == cia402::NMT_ID && f.data[0] == cmd).count();
    let (reset_before, start_before) = (nmt(&r, 0x82), nmt(&r, 0x01));
    assert_reset_resumes(&mut r);
    assert!(nmt(&r, 0x82) >= reset_before + 3, "every drive brought up again, from NMT reset communication");
    assert!(nmt(&r, 0x01) >= start_before + 3, "and started again");
    assert_eq!(r.sim.drives()[1].mode(), cia402::MODE_CSP);
}

#[test]
fn a_command_the_model_cannot_take_holds_and_is_reported_without_a_fault() {
    let mut r = Rig::enabled(&fig11());
    let settled = r.drive(30.0, 0.1, 400);
    assert_eq!(settled.state, State::Running);
    // A finite but huge curvature (the parser refuses it; here it bypasses the parser):
    // kappa 100 / kappa used to overflow to inf and quick-stop every drive (solve_error).
    // It is clipped to max_curvature = 100 1/m and followed.
    r.link.command(Command::new([1e307, 0.0], Some(0.1), 7));
    r.until("clipped to kappa 100", 10, |t| t.q.v[0] == 100.0);
    let mut t = *r.core.telemetry();
    for k in 0..600 {
        if k % 10 == 0 {
            r.link.command(Command::new([1e307, 0.0], Some(0.1), 7));
        }
        t = r.cycle();
    }
    assert_eq!(t.state, State::Running);
    assert!(t.faults.is_empty(), "{:?}", t.faults);
    assert!(t.command_error.is_none());
    let before = t.counts_cmd;
    // A command no resolver can take (NaN, as a buggy client of the link would send): the
    // targets hold where they are, the drives keep operation enabled (0x0F), and telemetry
    // names the command and why.
    r.link.command(Command::new([f64::NAN, 0.0], Some(0.1), 8));
    for _ in 0..50 {
        let t = r.cycle();
        assert_eq!(t.state, State::Running);
        assert!(t.faults.is_empty(), "{:?}", t.faults);
        assert_eq!(t.counts_cmd, before, "targets held");
        for (node, cw, target) in r.rpdos_in(t.seq) {
            assert_eq!(cw, cia402::CW_ENABLE_OPERATION, "node {node} stays enabled");
            assert_eq!(target, before[usize::from(node - 1)]);
        }
    }
    let t = *r.core.telemetry();
    let (seq, _) = t.command_error.expect("the refused command is reported");
    assert_eq!(seq, 8);
    let v = t.to_json(&["a".into(), "b".into(), "c".into()]);
    assert_eq!(v["command_error"]["seq"], 8);
    assert!(v["command_error"]["message"].as_str().unwrap().contains("non-finite"), "{v}");
    // The next good command clears it and moves.
    r.command(20.0, 0.1, 9);
    let t = r.until("moving again", 10, |t| t.counts_cmd != before);
    assert!(t.command_error.is_none() && t.faults.is_empty());
}

#[test]
fn a_target_beyond_i32_holds_and_is_target_overflow_not_a_saturated_jump() {
    let cfg = fig11();
    let mut r = Rig::enabled(&cfg);
    r.drive(30.0, 0.1, 400);
    // A gear ratio of 1e300 (validation refuses it; the model is built around it): 40 1/m
    // needs ~1e303 counts. Before, `as i32` saturated to 2147483647 in the next cycle, a
    // jump past max_tendon_speed.
    // Swapped in while holding (a swap while running re-resolves the command at once, and
    // faults the same way).
    r.link.request(tendon_teleop::control::Request::Stop);
    r.until("holding", 5, |t| t.state == State::Holding);
    let mut next = cfg.clone();
    next.drive.gear_ratio = 1e300;
    assert!(r.link.pending.replace(Box::new(pending(&next))).is_none());
    let t = r.drive_held(20);
    assert_eq!(t.state, State::Holding);
    assert!(t.faults.is_empty(), "holding at the drives' positions fits: {:?}", t.faults);
    let before = t.counts_cmd;
    r.command(40.0, 0.1, 50);
    let t = r.until("target_overflow", 5, |t| t.state == State::Fault);
    let f = t.faults.iter().find(|f| f.name() == "target_overflow").expect("target_overflow named");
    assert_eq!(f.node, 1, "tendon 0's target is the first that does not fit");
    assert_eq!(t.command_error.map(|e| e.0), Some(50));
    for k in 0..20 {
        let t = if k == 0 { t } else { r.cycle() };
        for (node, cw, target) in r.rpdos_in(t.seq) {
            assert_eq!(cw, cia402::CW_QUICK_STOP, "node {node}");
            let i = usize::from(node - 1);
            // Held where the drive is: never i32::MAX, never further than the settled target.
            assert!((target - before[i]).abs() <= 2, "node {node}: target {target}, was {}", before[i]);
        }
    }
}
