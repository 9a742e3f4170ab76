//! The simulated drives as CANopen slaves (SPEC 13): brought up by SDO exactly as a real
//! drive is, with the master's own SDO client (`can::sdo::Transfer`) on the virtual bus;
//! PDOs as mapped; the master's heartbeat consumed; the injected faults `reboot`,
//! `nmt_preop`, `sdo_abort` and `busoff` through the rig's handle and the fault schedule.
//!
//! Fixture: the compiled-in default configuration (nodes 1, 2, 3; `[drive]` heartbeat
//! 100 ms, 2e6 counts/s, 2e8 counts/s^2) on a virtual bus, the rig stepped in simulated
//! time with dt = 1 ms; the master's node id 0x7F. No wall-clock time is asserted.

use tendon_teleop::Config;
use tendon_teleop::can::cia402::{self, CW_ENABLE_OPERATION, CW_SHUTDOWN, CW_SWITCH_ON, NmtCommand, NmtState};
use tendon_teleop::can::od::{self, PDO_OFF, RPDO1_ENTRIES, TPDO1_ENTRIES};
use tendon_teleop::can::sdo::{SdoAbort, SdoData, Step, Transfer};
use tendon_teleop::can::{BusError, CanBus, CanFrame, VirtualBus, VirtualNode};
use tendon_teleop::sim::mock::{FaultKind, FaultSchedule, TimedFault};
use tendon_teleop::sim::{Fault, SimRig};

const DT: f64 = 1e-3;
const MASTER: u8 = 0x7F;
const NODES: [u8; 3] = [1, 2, 3];

/// The master's node and the rig, on one virtual bus, in simulated time.
struct Bench {
    master: VirtualNode,
    sim: SimRig<VirtualNode>,
    t: f64,
}

impl Bench {
    /// Booted: every drive's boot-up taken.
    fn new() -> Bench {
        let bus = VirtualBus::new();
        let master = bus.node();
        let mut b = Bench { master, sim: SimRig::new(&Config::default_config(), bus.node()), t: 0.0 };
        let boot = b.step(&[]);
        assert_eq!(boot, NODES.map(|n| cia402::heartbeat(n, NmtState::BootUp)));
        b
    }

    /// Send `frames`, step the rig by 1 ms, return what the master received.
    fn step(&mut self, frames: &[CanFrame]) -> Vec<CanFrame> {
        for f in frames {
            self.master.send(f).unwrap();
        }
        self.t += DT;
        self.sim.step(self.t, DT);
        let mut out = Vec::new();
        while let Some(f) = self.master.try_recv().unwrap() {
            out.push(f);
        }
        out
    }

    /// One SDO transfer to its end, a rig step per request (at most 50).
    fn sdo(&mut self, (mut t, first): (Transfer, CanFrame)) -> Result<SdoData, SdoAbort> {
        let mut req = Some(first);
        for _ in 0..50 {
            let sent: Vec<CanFrame> = req.take().into_iter().collect();
            for f in self.step(&sent) {
                match t.on_frame(&f) {
                    Step::Ignored => {}
                    Step::Send(next) => req = Some(next),
                    Step::Done => return Ok(*t.data()),
                    Step::Failed(a, _) => return Err(a),
                }
            }
        }
        panic!("SDO {:04X?}: no answer in 50 steps", t.object());
    }

    fn read(&mut self, node: u8, index: u16, sub: u8) -> Result<SdoData, SdoAbort> {
        self.sdo(Transfer::upload(node, index, sub))
    }

    fn write(&mut self, node: u8, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbort> {
        self.sdo(Transfer::download(node, index, sub, data).unwrap()).map(|_| ())
    }

    /// SPEC 13 steps 1 to 5 for `node` with TPDO1 mapped to `tpdo` (step 3 as written:
    /// COB-ID off, transmission type 1, count 0, the entries, the count, COB-ID on).
    fn bring_up(&mut self, node: u8, tpdo: &[u32]) {
        let r = self.step(&[cia402::nmt(NmtCommand::ResetCommunication, node)]);
        assert!(r.contains(&cia402::heartbeat(node, NmtState::BootUp)), "{r:?}");
        let device_type = self.read(node, od::DEVICE_TYPE, 0).unwrap().as_u32();
        assert_eq!(device_type & 0xFFFF, od::PROFILE_CIA402);
        let id: Vec<u32> = (1..=4).map(|s| self.read(node, od::IDENTITY, s).unwrap().as_u32()).collect();
        assert_eq!(id, [0x0ABC, 0x0402, 0x0001_0000, u32::from(node)]);
        let name = self.read(node, od::DEVICE_NAME, 0).unwrap();
        assert_eq!(name.as_slice(), b"tendon-teleop simulated CiA 402 drive");
        for (comm, map, cob, entries) in
            [(od::RPDO1_COMM, od::RPDO1_MAP, 0x200, &RPDO1_ENTRIES[..]), (od::TPDO1_COMM, od::TPDO1_MAP, 0x180, tpdo)]
        {
            let cob = cob + u32::from(node);
            self.write(node, comm, 1, &(PDO_OFF | cob).to_le_bytes()).unwrap();
            self.write(node, comm, 2, &[od::TRANSMISSION_EVERY_SYNC]).unwrap();
            self.write(node, map, 0, &[0]).unwrap();
            for (i, e) in entries.iter().enumerate() {
                self.write(node, map, i as u8 + 1, &e.to_le_bytes()).unwrap();
            }
            self.write(node, map, 0, &[entries.len() as u8]).unwrap();
            self.write(node, comm, 1, &cob.to_le_bytes()).unwrap();
        }
        let (value, exp) = od::interpolation_period(1000).unwrap();
        self.write(node, od::INTERPOLATION_PERIOD, 1, &[value]).unwrap();
        self.write(node, od::INTERPOLATION_PERIOD, 2, &[exp as u8]).unwrap();
        self.write(node, od::HEARTBEAT_PRODUCER, 0, &100u16.to_le_bytes()).unwrap();
        self.write(node, od::HEARTBEAT_CONSUMER, 1, &(u32::from(MASTER) << 16 | 300).to_le_bytes()).unwrap();
        self.write(node, od::MODES_OF_OPERATION, 0, &[8]).unwrap();
        assert_eq!(self.read(node, od::MODES_DISPLAY, 0).unwrap().as_slice(), [8]);
        let actual = self.read(node, od::POSITION_ACTUAL, 0).unwrap();
        self.write(node, od::TARGET_POSITION, 0, actual.as_slice()).unwrap();
    }
}

/// The TPDO1s of `node` among `frames`: their payloads.
fn tpdos(frames: &[CanFrame], node: u8) -> Vec<Vec<u8>> {
    frames.iter().filter(|f| f.id == 0x180 + u16::from(node)).map(|f| f.payload().to_vec()).collect()
}

fn emcys(frames: &[CanFrame]) -> Vec<(u8, u16)> {
    frames
        .iter()
        .filter(|f| (0x081..=0x0FF).contains(&f.id) && f.len == 8)
        .map(|f| ((f.id - 0x080) as u8, u16::from_le_bytes([f.data[0], f.data[1]])))
        .collect()
}

#[test]
fn the_spec_bring_up_by_sdo_then_csp_then_a_silent_master_stops_every_drive() {
    let mut b = Bench::new();
    for node in NODES {
        b.bring_up(node, &TPDO1_ENTRIES);
    }
    let heartbeat = cia402::heartbeat(MASTER, NmtState::Operational);
    let mut frames = vec![heartbeat, cia402::nmt(NmtCommand::Start, 0)];
    // A cycle: SYNC, then RPDO1 to every drive; the master's heartbeat every 100 cycles.
    let mut cycle = |b: &mut Bench, k: u32, cw: u16, target: i32, beat: bool| {
        frames.push(cia402::sync());
        frames.extend(NODES.map(|n| cia402::rpdo1(n, cw, target)));
        if beat && k % 100 == 0 {
            frames.push(heartbeat);
        }
        let r = b.step(&frames);
        frames.clear();
        r
    };
    let mut k = 0;
    for cw in [CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION, CW_ENABLE_OPERATION, CW_ENABLE_OPERATION] {
        k += 1;
        cycle(&mut b, k, cw, 0, true);
    }
    // Transmission type 1: each RPDO1 takes effect at the next SYNC, so the statusword of
    // a cycle is two cycles behind its controlword; enabled now.
    let r = cycle(&mut b, k + 1, CW_ENABLE_OPERATION, 0, true);
    k += 1;
    for node in NODES {
        assert_eq!(tpdos(&r, node), [vec![0x37, 0x00, 0, 0, 0, 0]], "node {node}");
    }
    // A ramp to 50 000 counts, followed; every TPDO1 6 bytes; nothing goes wrong.
    for i in 1..=500 {
        k += 1;
        let r = cycle(&mut b, k, CW_ENABLE_OPERATION, (100 * i).min(50_000), true);
        assert!(emcys(&r).is_empty(), "{:?}", emcys(&r));
        for node in NODES {
            assert!(tpdos(&r, node).iter().all(|p| p.len() == 6));
        }
    }
    // The master falls silent (no heartbeat): 300 ms after its last one, every drive
    // reports a heartbeat error and stops.
    let mut seen = Vec::new();
    for _ in 0..400 {
        k += 1;
        seen.extend(emcys(&cycle(&mut b, k, CW_ENABLE_OPERATION, 50_000, false)));
    }
    assert_eq!(seen, NODES.map(|n| (n, 0x8130)));
    assert_eq!(b.sim.handle().position(2), Some(50_000), "settled before the silence");
    for node in NODES {
        let sw = b.sim.handle().statusword(node).unwrap();
        assert_eq!(cia402::DriveState::from_statusword(sw), Some(cia402::DriveState::Fault), "node {node}: {sw:#06X}");
    }
}

#[test]
fn a_statusword_alone_mapped_gives_2_byte_tpdos() {
    let mut b = Bench::new();
    b.bring_up(2, &[od::mapping(od::STATUSWORD, 0, 16)]);
    let r = b.step(&[cia402::nmt(NmtCommand::Start, 0), cia402::sync()]);
    // Node 2 as mapped; nodes 1 and 3 with their defaults (section 7's 6 bytes).
    assert_eq!(tpdos(&r, 2), [vec![0x40, 0x00]]);
    assert_eq!(tpdos(&r, 1), [vec![0x40, 0x00, 0, 0, 0, 0]]);
    assert_eq!(tpdos(&r, 3).len(), 1);
}

#[test]
fn a_mapping_the_drive_cannot_take_is_refused_by_name() {
    let mut b = Bench::new();
    let code = |r: Result<(), SdoAbort>| r.unwrap_err().code;
    assert_eq!(code(b.write(1, od::TPDO1_MAP, 1, &0x6041_0010u32.to_le_bytes())), 0x0800_0022, "the PDO is valid");
    b.write(1, od::TPDO1_COMM, 1, &(PDO_OFF | 0x181).to_le_bytes()).unwrap();
    b.write(1, od::TPDO1_MAP, 0, &[0]).unwrap();
    let e = b.write(1, od::TPDO1_MAP, 1, &0x6060_0008u32.to_le_bytes()).unwrap_err();
    assert_eq!(e.to_string(), "SDO 0x1A00:1 aborted by the drive: object cannot be mapped (0x06040041)");
    let e = b.write(1, 0x6060, 0, &[1]).unwrap_err();
    assert_eq!(e.to_string(), "SDO 0x6060:0 aborted by the drive: value out of range (0x06090030)");
    let e = b.read(1, 0x2000, 0).unwrap_err();
    assert_eq!(e.to_string(), "SDO 0x2000:0 aborted by the drive: object does not exist (0x06020000)");
}

#[test]
fn reboot_nmt_preop_and_sdo_abort_through_the_handle() {
    let mut b = Bench::new();
    let h = b.sim.handle();
    b.step(&[cia402::nmt(NmtCommand::Start, 0)]);
    // reboot: a new boot-up, switch on disabled.
    assert!(h.inject(3, Fault::Reboot));
    assert_eq!(b.step(&[]), [cia402::heartbeat(3, NmtState::BootUp)]);
    assert_eq!(h.statusword(3), Some(0x0040));
    // nmt_preop: its heartbeat says 0x7F; no TPDO1 answers a SYNC.
    assert!(h.inject(1, Fault::NmtPreOperational));
    let mut beats = Vec::new();
    for _ in 0..100 {
        let r = b.step(&[cia402::sync()]);
        assert!(tpdos(&r, 1).is_empty());
        beats.extend(r.iter().filter(|f| f.id == 0x701).map(|f| f.data[0]));
    }
    assert_eq!(beats, [0x7F]);
    // sdo_abort: 0x60C2 aborted with 0x08000020, other objects served.
    assert!(h.inject(2, Fault::SdoAbort(0x60C2)));
    b.step(&[]);
    let e = b.write(2, 0x60C2, 1, &[1]).unwrap_err();
    assert_eq!((e.code, e.by_server), (0x0800_0020, true));
    assert_eq!(b.read(2, 0x6098, 0).unwrap().as_slice(), [37]);
}

#[test]
fn two_faults_at_one_time_for_one_drive_both_happen() {
    let mut b = Bench::new();
    let h = b.sim.handle();
    let faults: Vec<TimedFault> = ["2:sdo_abort:0x60C2@0", "2:reboot@0"].iter().map(|s| s.parse().unwrap()).collect();
    assert_eq!(faults[0].kind, FaultKind::SdoAbort(0x60C2));
    let mut schedule = FaultSchedule::new(&faults, h.nodes()).unwrap();
    schedule.poll(&h);
    schedule.poll(&h);
    assert!(!schedule.done(), "the second waits for the rig to take the first");
    b.step(&[]);
    schedule.poll(&h);
    assert!(schedule.done());
    assert_eq!(b.step(&[]), [cia402::heartbeat(2, NmtState::BootUp)]);
    assert_eq!(b.read(2, 0x60C2, 1).unwrap_err().code, 0x0800_0020);
}

#[test]
fn busoff_silences_the_drive_and_the_controllers_node_reports_it_once() {
    let cfg = Config::default_config();
    let (mut bus, mut rig) = tendon_teleop::sim::virtual_rig(&cfg, None).unwrap();
    let mut plant = rig.plant().unwrap();
    while bus.try_recv().unwrap().is_some() {} // the boot-ups
    assert!(rig.sim.inject(2, Fault::BusOff));
    plant(1_000_000);
    assert_eq!(bus.try_recv(), Err(BusError::BusOff));
    assert_eq!(bus.try_recv(), Ok(None), "once");
    // Node 2 answers nothing; node 1 does.
    for node in [1u8, 2] {
        bus.send(&cia402::sdo_upload_request(node, od::DEVICE_TYPE, 0)).unwrap();
    }
    plant(2_000_000);
    let mut from = Vec::new();
    while let Some(f) = bus.try_recv().unwrap() {
        from.push(f.id);
    }
    assert_eq!(from, [0x581]);
    // For good: a clear does not bring it back.
    rig.sim.clear(2);
    bus.send(&cia402::sdo_upload_request(2, od::DEVICE_TYPE, 0)).unwrap();
    plant(3_000_000);
    plant(4_000_000);
    assert_eq!(bus.try_recv(), Ok(None));
}
