//! Homing at enable on the simulated CANopen drives, cycle by cycle (the fixture of
//! `faults`): `drive.homing = "offset"` takes each drive's position at the first enable as
//! the straight pose, keeps it across a configuration swap and a drive's reboot, and moves
//! nothing; `"cia402"` runs the drive's own homing (mode 6) by SDO before CSP, and a drive
//! that refuses it is `enable_failed` naming the object.

use crate::common::fig11;
use crate::faults::{Rig, pending};
use tendon_teleop::Config;
use tendon_teleop::can::cia402::{self, Message, SdoRequest};
use tendon_teleop::can::{CanBus, od};
use tendon_teleop::config::Homing;
use tendon_teleop::control::{Command, Request, State};
use tendon_teleop::model::Model;
use tendon_teleop::sim::Fault;

/// Where the simulated drives stand at power-on [counts]: well away from 0.
const STANDING: [i32; 3] = [7000, -4000, 123_456];

/// fig11 with the drives standing at [`STANDING`] (each tendon's `homing_offset`, where
/// the simulated drives start).
fn standing() -> Config {
    let mut c = fig11();
    for (t, p) in c.manipulator.tendons.iter_mut().zip(STANDING) {
        t.homing_offset = Some(p);
    }
    c
}

/// The counts of fig11 (no offset) for the command `kappa` at the default strain.
fn counts_of(kappa: f64) -> Vec<i32> {
    let cfg = fig11();
    let mut m = Model::from_config(&cfg, None).unwrap();
    m.solve(&m.q_des([kappa, 0.0], None)).unwrap().counts().to_vec()
}

fn command(r: &Rig, kappa: f64, seq: u64) {
    r.link.command(Command::new([kappa, 0.0], None, seq));
}

/// Run `cycles` cycles streaming `kappa` (at the default strain) every 10.
fn stream(r: &mut Rig, kappa: f64, cycles: u32, seq0: u64) -> tendon_teleop::control::Telemetry {
    let mut t = *r.core.telemetry();
    for k in 0..cycles {
        if k % 10 == 0 {
            command(r, kappa, seq0 + u64::from(k));
        }
        t = r.cycle();
        assert!(t.faults.is_empty(), "{:?}", t.faults);
    }
    t
}

#[test]
fn offset_homing_takes_the_straight_pose_where_the_drives_stand_and_keeps_it() {
    let mut cfg = fig11();
    cfg.drive.homing = Homing::Offset;
    let mut r = Rig::with_sim(&cfg, &standing());
    let t = r.until("holding after start-up", 2000, |t| t.state == State::Holding);

    // Nothing moved, and each offset is the position less the straight pose's counts.
    let straight = counts_of(0.0);
    assert_eq!(&t.counts_cmd[..3], STANDING, "targets start where the drives stand");
    let offsets: Vec<i32> = STANDING.iter().zip(&straight).map(|(p, s)| p - s).collect();
    assert_eq!(&t.homing_offsets[..3], offsets, "offset = position - straight counts {straight:?}");
    assert!(straight.iter().any(|&s| s != 0), "a design whose straight pose pulls: the test sees the difference");

    // A straight command moves nothing; a bent one goes to the design's counts plus the offsets.
    let t = stream(&mut r, 0.0, 300, 1);
    assert_eq!(&t.counts_cmd[..3], STANDING, "the straight pose is where they stood");
    let bent = counts_of(30.0);
    let t = stream(&mut r, 30.0, 1500, 1000);
    let want: Vec<i32> = bent.iter().zip(&offsets).map(|(c, o)| c + o).collect();
    assert_eq!(&t.counts_cmd[..3], want);
    for (i, d) in r.sim.drives().iter().enumerate() {
        assert!((d.position() - want[i]).abs() <= 2, "drive {i} at {} for {}", d.position(), want[i]);
    }

    // A configuration swap keeps the offsets found (the new file's offsets are 0).
    let mut next = cfg.clone();
    next.controller.resolver = tendon_teleop::ResolverKind::MinNorm;
    assert!(r.link.pending.replace(Box::new(pending(&next))).is_none());
    let t = stream(&mut r, 30.0, 1500, 3000);
    assert_eq!(&t.homing_offsets[..3], offsets, "kept across the swap");
    let stood: Vec<i32> = r.sim.drives().iter().map(|d| d.position()).collect();

    // A drive's reboot and a reset: brought up again, the offsets kept (its pose now is no
    // straight pose).
    r.sniffer.send(&cia402::nmt(cia402::NmtCommand::ResetNode, 2)).unwrap();
    r.until("drive_rebooted", 50, |t| t.state == State::Fault);
    for _ in 0..20 {
        r.cycle();
    }
    r.link.request(Request::Reset);
    let t = r.until("holding after the reset", 2000, |t| t.state == State::Holding);
    assert_eq!(&t.homing_offsets[..3], offsets, "kept across a reboot");
    assert_eq!(&t.counts_cmd[..3], stood, "held where they stood");
}

/// The SDO downloads the master sent, in order: (node, index, sub, value).
fn downloads(r: &Rig) -> Vec<(u8, u16, u8, u32)> {
    r.sent
        .iter()
        .filter_map(|(_, f)| match cia402::decode(f) {
            Ok(Message::SdoRequest { node, request: SdoRequest::Download { index, sub, data, .. } }) => {
                Some((node, index, sub, u32::from_le_bytes(data)))
            }
            _ => None,
        })
        .collect()
}

#[test]
fn cia402_homing_runs_mode_6_by_sdo_then_csp_and_the_drives_read_0_where_they_stood() {
    let mut cfg = fig11();
    cfg.drive.homing = Homing::Cia402;
    let mut r = Rig::with_sim(&cfg, &standing());
    let t = r.until("holding after start-up with homing", 4000, |t| t.state == State::Holding);
    assert!(t.faults.is_empty(), "{:?}", t.faults);
    for (i, d) in r.sim.drives().iter().enumerate() {
        assert_eq!((d.home(), d.position(), d.encoder()), (STANDING[i], 0, STANDING[i]), "drive {i}: homed in place");
        assert_eq!(d.mode(), cia402::MODE_CSP);
    }
    assert_eq!(&t.counts_actual[..3], [0, 0, 0]);
    assert_eq!(&t.counts_cmd[..3], [0, 0, 0], "targets start at the homed position");
    assert_eq!(&t.homing_offsets[..3], [0, 0, 0], "the drive's own zero: no offset");

    // Per drive, in order: the method, mode 6, the controlword sequence with bit 4's
    // rising edge, then mode 8.
    for node in 1..=3u8 {
        let seq: Vec<(u16, u32)> = downloads(&r)
            .into_iter()
            .filter(|(n, i, _, _)| {
                *n == node && [od::HOMING_METHOD, od::MODES_OF_OPERATION, od::CONTROLWORD].contains(i)
            })
            .map(|(_, i, _, v)| (i, v))
            .collect();
        let want = [
            (od::HOMING_METHOD, 37),
            (od::MODES_OF_OPERATION, 6),
            (od::CONTROLWORD, 0x06),
            (od::CONTROLWORD, 0x07),
            (od::CONTROLWORD, 0x0F),
            (od::CONTROLWORD, 0x1F),
            (od::CONTROLWORD, 0x06),
            (od::MODES_OF_OPERATION, 8),
        ];
        assert_eq!(seq, want, "node {node}'s homing by SDO");
    }

    // A bent command goes to the design's counts from the homed zero.
    let t = stream(&mut r, 30.0, 1500, 1);
    assert_eq!(t.counts_cmd(), counts_of(30.0));
}

#[test]
fn a_drive_that_refuses_the_homing_method_is_enable_failed_naming_it() {
    let mut cfg = fig11();
    cfg.drive.homing = Homing::Cia402;
    let mut r = Rig::with_sim(&cfg, &standing());
    assert!(r.sim.handle().inject(2, Fault::SdoAbort(od::HOMING_METHOD)));
    let t = r.until("fault", 4000, |t| t.state == State::Fault);
    let f = t.faults.iter().find(|f| f.name() == "enable_failed").expect("enable_failed");
    assert_eq!(f.node, 2);
    let m = f.message();
    assert!(m.contains("node 2") && m.contains("0x6098") && m.contains("homing method"), "{m}");
    assert_eq!(r.sim.drives()[1].position(), STANDING[1], "nothing moved");
}

#[test]
fn a_tendon_overrides_its_drives_homing_and_identity() {
    // Tendon 1 (node 1) homes by CiA 402, the others by offset.
    let mut cfg = fig11();
    cfg.drive.homing = Homing::Offset;
    cfg.manipulator.tendons[0].homing = Some(Homing::Cia402);
    cfg.manipulator.tendons[0].homing_method = Some(35);
    let mut r = Rig::with_sim(&cfg, &standing());
    let t = r.until("holding after start-up", 4000, |t| t.state == State::Holding);
    let d = r.sim.drives();
    assert_eq!((d[0].home(), d[0].position()), (STANDING[0], 0), "node 1 homed itself");
    assert_eq!((d[1].home(), d[2].home()), (0, 0), "nodes 2 and 3 did not");
    assert_eq!(&t.counts_cmd[..3], [0, STANDING[1], STANDING[2]], "nothing moved");
    let straight = counts_of(0.0);
    assert_eq!(&t.homing_offsets[..3], [0, STANDING[1] - straight[1], STANDING[2] - straight[2]]);
    let methods: Vec<(u8, u32)> =
        downloads(&r).into_iter().filter(|(_, i, _, _)| *i == od::HOMING_METHOD).map(|(n, _, _, v)| (n, v)).collect();
    assert_eq!(methods, [(1, 35)], "only node 1 is told a homing method");

    // Tendon 3's drive must be another product: refused, named; the others are not.
    let mut cfg = fig11();
    cfg.manipulator.tendons[2].product_code = Some(0x999);
    let mut r = Rig::with_sim(&cfg, &standing());
    let t = r.until("fault", 4000, |t| t.state == State::Fault);
    let refused: Vec<u8> = t.faults.iter().filter(|f| f.name() == "enable_failed").map(|f| f.node).collect();
    assert_eq!(refused, [3], "{:?}", t.faults);
    let m = t.faults.iter().find(|f| f.node == 3).unwrap().message();
    assert_eq!(m, "node 3: 0x1018:2 (product code) is 0x00000402, the configuration wants 0x00000999");
}
