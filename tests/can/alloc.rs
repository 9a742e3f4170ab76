//! The CAN hot path allocates nothing: a counting global allocator (per thread, so other
//! tests and the log writer thread do not count) wraps a thousand 1 kHz cycles of a master
//! sending SYNC + RPDO1s through a [`LoggedBus`] over the virtual bus, the simulated rig
//! answering, and the master decoding every reply.
//!
//! Fixture: the compiled-in default configuration (three drives, nodes 1, 2, 3), on one
//! bus, and on two ([`MultiBus`] on both sides, node 3 on the second bus).

use crate::common;

use tendon_teleop::Config;
use tendon_teleop::can::cia402::*;
use tendon_teleop::can::{CanBus, LoggedBus, MultiBus, VirtualBus};
use tendon_teleop::sim::SimRig;

/// Bytes asked of the allocator by this thread so far.
fn allocated() -> u64 {
    common::counts().bytes
}

#[test]
fn a_thousand_cycles_allocate_nothing() {
    let cfg = Config::default_config();
    let bus = VirtualBus::new();
    let master = LoggedBus::new(bus.node(), std::io::sink(), &["vcan0"]);
    cycles(master, SimRig::new(&cfg, bus.node()));
}

#[test]
fn a_thousand_cycles_on_two_buses_allocate_nothing() {
    let mut cfg = Config::default_config();
    cfg.can.interface = None;
    cfg.can.interfaces = Some(vec!["vcan0".into(), "vcan1".into()]);
    cfg.manipulator.tendons[2].bus = Some(1);
    cfg.validate().unwrap();
    let buses = [VirtualBus::new(), VirtualBus::new()];
    let multi = || {
        let nodes: Vec<Box<dyn CanBus>> = buses.iter().map(|b| Box::new(b.node()) as Box<dyn CanBus>).collect();
        MultiBus::new(nodes, &cfg.node_buses())
    };
    let master = LoggedBus::new(multi(), std::io::sink(), &["vcan0", "vcan1"]);
    cycles(master, SimRig::new(&cfg, multi()));
}

/// Start-up, then a thousand counted cycles of the master and the rig.
fn cycles<M: CanBus, R: CanBus>(mut master: LoggedBus<M>, mut rig: SimRig<R>) {
    let mut t = 0.0;
    let dt = 1e-3;
    // Start-up (allocations allowed here): boot, NMT start, CSP, enable.
    let mut setup = vec![vec![], vec![nmt(NmtCommand::Start, 0)]];
    setup.push([1u8, 2, 3].map(|n| sdo_download(n, OD_MODES_OF_OPERATION, 0, SdoValue::I8(MODE_CSP))).into());
    for cw in [CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION] {
        setup.push([sync(), rpdo1(1, cw, 0), rpdo1(2, cw, 0), rpdo1(3, cw, 0)].into());
    }
    for frames in &setup {
        for f in frames {
            master.send(f).unwrap();
        }
        t += dt;
        rig.step(t, dt);
        while master.try_recv().unwrap().is_some() {}
    }

    let before = allocated();
    assert!(before > 0, "the counter sees the start-up's allocations");
    let mut tpdos = 0u32;
    let mut last = [0i32; 4];
    for k in 1..=1000i32 {
        master.send(&sync()).unwrap();
        for node in 1..=3u8 {
            master.send(&rpdo1(node, CW_ENABLE_OPERATION, 100 * k * i32::from(node))).unwrap();
        }
        t += dt;
        rig.step(t, dt);
        while let Some(f) = master.try_recv().unwrap() {
            if let Ok(Message::Tpdo1 { node, statusword, position }) = decode(&f) {
                assert_eq!(statusword, 0x0037);
                last[usize::from(node)] = position;
                tpdos += 1;
            }
        }
    }
    let bytes = allocated() - before;
    assert_eq!(bytes, 0, "the hot path allocated {bytes} bytes");
    // And it did real work: every SYNC answered by all three drives, which moved.
    assert_eq!(tpdos, 3000);
    assert!(last[1] > 90_000 && last[3] > 3 * 90_000, "{last:?}");
    assert_eq!(master.dropped(), 0);
}
