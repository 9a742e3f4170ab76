//! The virtual bus and the simulated drives, driven by a small CANopen master written here.
//!
//! Fixture: the compiled-in default configuration (nodes 1, 2, 3; `[drive]`
//! heartbeat 100 ms, following error limit 20 000 counts, 2e6 counts/s, 2e8 counts/s^2) on a
//! virtual bus, the rig stepped in simulated time with dt = 1 ms (the 1 kHz control rate):
//! no wall-clock timing is asserted anywhere.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use tendon_teleop::Config;
use tendon_teleop::can::cia402::*;
use tendon_teleop::can::{BusError, CanBus, CanFrame, LoggedBus, VirtualBus, VirtualNode};
use tendon_teleop::sim::{Fault, SimRig};

const DT: f64 = 1e-3;

/// The master's node and the rig, on one virtual bus, in simulated time.
struct Rig {
    master: VirtualNode,
    sim: SimRig<VirtualNode>,
    t: f64,
}

impl Rig {
    fn new() -> Rig {
        let cfg = Config::default_config();
        let bus = VirtualBus::new();
        let master = bus.node();
        let sim = SimRig::new(&cfg, bus.node());
        Rig { master, sim, t: 0.0 }
    }

    /// Send `frames`, step the rig by 1 ms, return what the master received, decoded.
    fn step(&mut self, frames: &[CanFrame]) -> Vec<Message> {
        for f in frames {
            self.master.send(f).unwrap();
        }
        self.t += DT;
        self.sim.step(self.t, DT);
        let mut out = Vec::new();
        while let Some(f) = self.master.try_recv().unwrap() {
            out.push(decode(&f).unwrap_or_else(|e| panic!("the rig sent a malformed frame {f:?}: {e}")));
        }
        out
    }

    /// One control cycle: SYNC, then RPDO1 (controlword, target) to every drive.
    fn cycle(&mut self, cw: u16, targets: [i32; 3]) -> Vec<Message> {
        let mut frames = vec![sync()];
        for (node, t) in [1u8, 2, 3].into_iter().zip(targets) {
            frames.push(rpdo1(node, cw, t));
        }
        self.step(&frames)
    }

    /// Boot, NMT start every node, CSP by SDO, then 0x06, 0x07, 0x0F: operation enabled.
    fn enabled() -> Rig {
        let mut rig = Rig::new();
        rig.step(&[]);
        rig.step(&[nmt(NmtCommand::Start, 0)]);
        let sdo: Vec<_> = [1u8, 2, 3].map(|n| sdo_download(n, OD_MODES_OF_OPERATION, 0, SdoValue::I8(MODE_CSP))).into();
        rig.step(&sdo);
        for cw in [CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION] {
            rig.cycle(cw, [0; 3]);
        }
        rig
    }
}

fn tpdo(msgs: &[Message], node: u8) -> Option<(u16, i32)> {
    msgs.iter().find_map(|m| match *m {
        Message::Tpdo1 { node: n, statusword, position } if n == node => Some((statusword, position)),
        _ => None,
    })
}

fn from_node(m: &Message) -> Option<u8> {
    match *m {
        Message::Emcy { node, .. }
        | Message::Tpdo1 { node, .. }
        | Message::SdoResponse { node, .. }
        | Message::Heartbeat { node, .. } => Some(node),
        _ => None,
    }
}

#[test]
fn every_drive_sends_its_boot_up_on_the_first_step() {
    let mut rig = Rig::new();
    let boot = rig.step(&[]);
    let want: Vec<_> = [1u8, 2, 3].map(|node| Message::Heartbeat { node, state: NmtState::BootUp }).into();
    assert_eq!(boot, want);
    // Pre-operational: SYNC is not answered (no PDOs before NMT start).
    assert_eq!(rig.step(&[sync()]), vec![]);
}

#[test]
fn start_up_sequence_reaches_operation_enabled() {
    let mut rig = Rig::new();
    rig.step(&[]);
    assert!(rig.step(&[nmt(NmtCommand::Start, 0)]).is_empty());
    // SDO 0x6060 = 8 is acknowledged by each drive on 0x580 + node.
    for node in [1u8, 2, 3] {
        let r = rig.step(&[sdo_download(node, OD_MODES_OF_OPERATION, 0, SdoValue::I8(8))]);
        assert_eq!(
            r,
            vec![Message::SdoResponse { node, response: SdoResponse::DownloadAck { index: 0x6060, sub: 0 } }]
        );
    }
    // Operational, switch on disabled: statusword 0x0040.
    assert_eq!(tpdo(&rig.cycle(CW_SHUTDOWN, [0; 3]), 2), Some((0x0040, 0)));
    // Each TPDO reports the state before this cycle's RPDO: the effect shows one cycle later.
    assert_eq!(tpdo(&rig.cycle(CW_SWITCH_ON, [0; 3]), 2), Some((0x0031, 0)));
    assert_eq!(tpdo(&rig.cycle(CW_ENABLE_OPERATION, [0; 3]), 2), Some((0x0033, 0)));
    let r = rig.cycle(CW_ENABLE_OPERATION, [0; 3]);
    for node in [1u8, 2, 3] {
        let (sw, pos) = tpdo(&r, node).unwrap();
        assert_eq!((sw, pos), (0x0037, 0), "node {node}");
        assert_eq!(DriveState::from_statusword(sw), Some(DriveState::OperationEnabled));
    }
    // The same by SDO reads: mode display 8, statusword 0x0037, position 0.
    let r = rig.step(&[
        sdo_upload_request(3, OD_MODES_DISPLAY, 0),
        sdo_upload_request(3, OD_STATUSWORD, 0),
        sdo_upload_request(3, OD_POSITION_ACTUAL, 0),
    ]);
    let up = |index, data, size| Message::SdoResponse {
        node: 3,
        response: SdoResponse::Upload { index, sub: 0, data, size },
    };
    assert_eq!(r, vec![up(0x6061, [8, 0, 0, 0], 1), up(0x6041, [0x37, 0, 0, 0], 2), up(0x6064, [0, 0, 0, 0], 4)]);
}

#[test]
fn sdo_refuses_other_modes_and_unknown_objects() {
    let mut rig = Rig::new();
    rig.step(&[]);
    let abort = |index, sub, code| Message::SdoResponse { node: 1, response: SdoResponse::Abort { index, sub, code } };
    // Profile position (1) is not CSP: abort 0x06090030, mode stays 0.
    let r = rig.step(&[sdo_download(1, 0x6060, 0, SdoValue::I8(1))]);
    assert_eq!(r, vec![abort(0x6060, 0, 0x0609_0030)]);
    assert_eq!(rig.sim.drives()[0].mode(), 0);
    let r = rig.step(&[
        sdo_download(1, 0x6064, 0, SdoValue::I32(5)),
        sdo_upload_request(1, 0x2000, 0),
        sdo_upload_request(1, 0x6064, 1),
    ]);
    assert_eq!(r, vec![abort(0x6064, 0, 0x0601_0002), abort(0x2000, 0, 0x0602_0000), abort(0x6064, 1, 0x0609_0011)]);
}

#[test]
fn drives_do_not_follow_targets_before_csp_is_set() {
    let mut rig = Rig::new();
    rig.step(&[]);
    rig.step(&[nmt(NmtCommand::Start, 0)]);
    for cw in [CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION] {
        rig.cycle(cw, [0; 3]);
    }
    for _ in 0..50 {
        rig.cycle(CW_ENABLE_OPERATION, [1000; 3]);
    }
    // Operation enabled, but mode 0: the motor holds.
    assert_eq!(tpdo(&rig.cycle(CW_ENABLE_OPERATION, [1000; 3]), 1), Some((0x0037, 0)));
}

#[test]
fn a_ramping_target_is_followed_within_the_speed_and_acceleration_limits() {
    let mut rig = Rig::enabled();
    // Ramp at 1e6 counts/s (half the speed limit) for 200 ms, then hold at 200 000.
    let (v_ramp, vmax, amax) = (1.0e6, 2.0e6, 2.0e8);
    let mut prev = [0i32; 2];
    let (mut max_lag, mut min_lag, mut lag_at_200) = (0i32, 0i32, 0i32);
    for k in 1..=400 {
        let target = (v_ramp * DT * f64::from(k.min(200))) as i32;
        rig.cycle(CW_ENABLE_OPERATION, [target; 3]);
        let p = rig.sim.drives()[0].position();
        // Per step: |dx| <= vmax dt, |d2x| <= amax dt^2, each +1 count of rounding.
        assert!((p - prev[1]).abs() <= (vmax * DT) as i32 + 1, "step {k}: speed");
        assert!((p - 2 * prev[1] + prev[0]).abs() <= (amax * DT * DT) as i32 + 2, "step {k}: acceleration");
        max_lag = max_lag.max(target - p);
        min_lag = min_lag.min(target - p);
        if k == 200 {
            lag_at_200 = target - p;
        }
        prev = [prev[1], p];
    }
    // The profile runs at the fastest speed from which it can still stop at the target:
    // on a ramp it lags by the stopping distance v^2 / (2 a) = 2500 counts less the one
    // step v dt = 1000 it has already moved when measured: 1500 counts.
    assert!((1499..=1501).contains(&lag_at_200), "steady lag {lag_at_200}");
    // Peak lag while accelerating (10 ms at 2e8 counts/s^2): 800, 1400, 1800, 2000.
    assert!((1999..=2001).contains(&max_lag), "max lag {max_lag}");
    // The target stops dead; the motor cannot: it overshoots by 500 counts (< v^2 / (2 a)).
    assert!((-501..=-499).contains(&min_lag), "overshoot {min_lag}");
    let r = rig.cycle(CW_ENABLE_OPERATION, [200_000; 3]);
    for node in [1u8, 2, 3] {
        assert_eq!(tpdo(&r, node), Some((0x0037, 200_000)), "node {node} settles exactly, no fault");
    }
}

#[test]
fn a_target_faster_than_the_speed_limit_runs_away_into_a_following_error() {
    let mut rig = Rig::enabled();
    // 3e6 counts/s > max_velocity 2e6: the motor tops out at 2000 counts per 1 ms step and
    // the lag grows by 1000 counts per step until it exceeds 20 000 (step 12, by the profile).
    let mut prev = 0;
    let mut max_step = 0;
    for k in 1..=11 {
        let r = rig.cycle(CW_ENABLE_OPERATION, [3000 * k; 3]);
        assert!(!r.iter().any(|m| matches!(m, Message::Emcy { .. })), "step {k}");
        let p = rig.sim.drives()[0].position();
        max_step = max_step.max(p - prev);
        prev = p;
    }
    assert_eq!(max_step, 2000);
    let r = rig.cycle(CW_ENABLE_OPERATION, [3000 * 12; 3]);
    let fe = Emcy { code: EMCY_FOLLOWING_ERROR, register: 0x01, manufacturer: [0; 5] };
    for node in [1u8, 2, 3] {
        assert!(r.contains(&Message::Emcy { node, emcy: fe }), "node {node}");
    }
}

#[test]
fn a_target_jump_beyond_the_limit_is_a_following_error() {
    let mut rig = Rig::enabled();
    let r = rig.cycle(CW_ENABLE_OPERATION, [0, 50_000, 0]);
    let fe = Emcy { code: 0x8611, register: 0x01, manufacturer: [0; 5] };
    assert_eq!(
        r.iter().filter(|m| matches!(m, Message::Emcy { .. })).collect::<Vec<_>>(),
        vec![&Message::Emcy { node: 2, emcy: fe }]
    );
    // Fault (0x0008) with the following error bit (0x2000); the others stay enabled.
    let r = rig.cycle(CW_ENABLE_OPERATION, [0, 50_000, 0]);
    let (sw, _) = tpdo(&r, 2).unwrap();
    assert_eq!(sw, 0x2008);
    assert!(statusword_fault(sw) && statusword_following_error(sw));
    assert_eq!(tpdo(&r, 1).unwrap().0, 0x0037);
}

#[test]
fn injected_following_error_stalls_the_motor_until_the_limit_trips() {
    let mut rig = Rig::enabled();
    assert!(rig.sim.handle().inject(2, Fault::FollowingError));
    // Ramp 1000 counts per cycle: |target - actual| = 1000 k exceeds 20 000 at k = 21.
    let mut tripped_at = None;
    for k in 1..=30 {
        let r = rig.cycle(CW_ENABLE_OPERATION, [1000 * k; 3]);
        if r.iter().any(|m| matches!(m, Message::Emcy { node: 2, emcy } if emcy.code == EMCY_FOLLOWING_ERROR)) {
            tripped_at.get_or_insert(k);
        }
        assert!(!r.iter().any(|m| matches!(m, Message::Emcy { node: 1 | 3, .. })));
    }
    assert_eq!(tripped_at, Some(21));
    assert_eq!(rig.sim.drives()[1].position(), 0);
    assert_eq!(rig.sim.handle().statusword(2), Some(0x2008));
}

#[test]
fn a_silent_drive_sends_nothing_until_cleared() {
    let mut rig = Rig::enabled();
    let h = rig.sim.handle();
    assert!(h.inject(2, Fault::Silent));
    assert!(!h.inject(9, Fault::Silent), "no drive has node 9");
    let mut from = [0usize; 4];
    for _ in 0..500 {
        let mut frames = vec![sync(), sdo_upload_request(2, OD_STATUSWORD, 0)];
        frames.extend([1u8, 2, 3].map(|n| rpdo1(n, CW_ENABLE_OPERATION, 0)));
        for m in rig.step(&frames) {
            from[usize::from(from_node(&m).unwrap())] += 1;
        }
    }
    // 500 ms: nodes 1 and 3 answer every SYNC (500 TPDOs) and beat 5 times; node 2 is mute.
    assert_eq!(from, [0, 505, 0, 505]);
    assert!(h.clear(2));
    let r = rig.cycle(CW_ENABLE_OPERATION, [0; 3]);
    assert_eq!(tpdo(&r, 2), Some((0x0037, 0)));
}

#[test]
fn an_injected_emcy_is_sent_and_faults_the_drive_until_cleared_and_reset() {
    let mut rig = Rig::enabled();
    let h = rig.sim.handle();
    h.inject(3, Fault::Emcy(0x2310));
    let r = rig.cycle(CW_ENABLE_OPERATION, [0; 3]);
    assert!(r.contains(&Message::Emcy { node: 3, emcy: Emcy { code: 0x2310, register: 0x01, manufacturer: [0; 5] } }));
    let (sw, _) = tpdo(&rig.cycle(CW_ENABLE_OPERATION, [0; 3]), 3).unwrap();
    assert_eq!(sw, 0x0008);
    assert_eq!(DriveState::from_statusword(sw), Some(DriveState::Fault));
    // A fault reset is refused while the cause is present.
    rig.cycle(CW_FAULT_RESET, [0; 3]);
    rig.cycle(0, [0; 3]);
    assert_eq!(tpdo(&rig.cycle(0, [0; 3]), 3).unwrap().0, 0x0008);
    // Cleared: the rising edge of bit 7 resets to switch on disabled, with an EMCY "no error".
    h.clear(3);
    rig.cycle(0, [0; 3]);
    let r = rig.cycle(CW_FAULT_RESET, [0; 3]);
    assert!(r.contains(&Message::Emcy { node: 3, emcy: Emcy { code: 0, register: 0, manufacturer: [0; 5] } }));
    assert_eq!(tpdo(&rig.cycle(CW_FAULT_RESET, [0; 3]), 3).unwrap().0, 0x0040);
}

#[test]
fn quick_stop_brakes_at_the_acceleration_limit_and_holds() {
    let mut rig = Rig::enabled();
    for k in 1..=100 {
        rig.cycle(CW_ENABLE_OPERATION, [1000 * k; 3]);
    }
    assert!((rig.sim.drives()[0].velocity() - 1.0e6).abs() < 1.0);
    let p0 = rig.sim.drives()[0].position();
    // Quick stop: 1e6 counts/s down to 0 at 2e8 counts/s^2 takes 5 steps of 1 ms:
    // 800 + 600 + 400 + 200 + 0 = 2000 counts.
    for _ in 0..20 {
        rig.cycle(CW_QUICK_STOP, [200_000; 3]);
    }
    let d = &rig.sim.drives()[0];
    assert_eq!((d.state(), d.velocity()), (DriveState::QuickStopActive, 0.0));
    assert!((1999..=2001).contains(&(d.position() - p0)), "{}", d.position() - p0);
    let p1 = d.position();
    assert_eq!(tpdo(&rig.cycle(CW_QUICK_STOP, [0; 3]), 1), Some((0x0017, p1)));
    // Enable operation again resumes from where it stopped (target = actual, no jump).
    rig.cycle(CW_ENABLE_OPERATION, [p1; 3]);
    assert_eq!(tpdo(&rig.cycle(CW_ENABLE_OPERATION, [p1; 3]), 1), Some((0x0037, p1)));
}

#[test]
fn heartbeats_come_every_heartbeat_period() {
    let mut rig = Rig::new();
    let mut beats = Vec::new();
    for _ in 0..1000 {
        let t = rig.t + DT;
        for m in rig.step(&[]) {
            if let Message::Heartbeat { node: 1, state } = m {
                beats.push((t, state));
            }
        }
    }
    assert_eq!(beats[0].1, NmtState::BootUp);
    assert!(beats[1..].iter().all(|b| b.1 == NmtState::PreOperational));
    // Boot-up at 1 ms, then every 100 ms of simulated time: 10 in the first second.
    assert_eq!(beats.len(), 10, "{beats:?}");
    for w in beats.windows(2) {
        let gap = w[1].0 - w[0].0;
        assert!((0.1 - 1e-9..=0.1 + DT + 1e-9).contains(&gap), "gap {gap}");
    }
}

#[test]
fn nmt_stop_silences_pdos_but_not_heartbeats() {
    let mut rig = Rig::enabled();
    rig.step(&[nmt(NmtCommand::Stop, 1)]);
    let mut n1 = Vec::new();
    for _ in 0..200 {
        n1.extend(rig.cycle(CW_ENABLE_OPERATION, [0; 3]).into_iter().filter(|m| from_node(m) == Some(1)));
    }
    assert_eq!(n1, vec![Message::Heartbeat { node: 1, state: NmtState::Stopped }; 2]);
}

#[test]
fn virtual_bus_delivers_every_frame_to_every_other_node_in_one_order_across_threads() {
    const PER_SENDER: u32 = 20_000;
    let bus = VirtualBus::with_capacity(1 << 17);
    let receivers: Vec<VirtualNode> = (0..2).map(|_| bus.node()).collect();
    let senders: Vec<VirtualNode> = (0..3).map(|_| bus.node()).collect();
    let total = 3 * PER_SENDER as usize;
    let rx: Vec<_> = receivers
        .into_iter()
        .map(|mut node| {
            std::thread::spawn(move || {
                let mut got = Vec::with_capacity(total);
                while got.len() < total {
                    match node.try_recv().unwrap() {
                        Some(f) => got.push(f),
                        None => std::thread::yield_now(),
                    }
                }
                assert_eq!(node.try_recv(), Ok(None));
                (got, node.overruns())
            })
        })
        .collect();
    let tx: Vec<_> = senders
        .into_iter()
        .enumerate()
        .map(|(s, mut node)| {
            std::thread::spawn(move || {
                for i in 0..PER_SENDER {
                    let b = i.to_le_bytes();
                    node.send(&CanFrame::fixed(0x100 + s as u16, [b[0], b[1], b[2], b[3]])).unwrap();
                }
                // A sender never hears itself.
                while let Some(f) = node.try_recv().unwrap() {
                    assert_ne!(f.id, 0x100 + s as u16);
                }
            })
        })
        .collect();
    for t in tx {
        t.join().unwrap();
    }
    let results: Vec<_> = rx.into_iter().map(|t| t.join().unwrap()).collect();
    for (got, overruns) in &results {
        assert_eq!(*overruns, 0);
        assert_eq!(got.len(), total);
        // Each sender's frames arrive complete and in the order sent.
        let mut next = [0u32; 3];
        for f in got {
            let s = usize::from(f.id - 0x100);
            assert_eq!(u32::from_le_bytes([f.data[0], f.data[1], f.data[2], f.data[3]]), next[s]);
            next[s] += 1;
        }
        assert_eq!(next, [PER_SENDER; 3]);
    }
    // Both receivers saw the same global order, as on one wire.
    assert_eq!(results[0].0, results[1].0);
    assert_eq!(bus.frames_sent(), total as u64);
}

#[test]
fn injected_send_and_receive_errors() {
    let bus = VirtualBus::new();
    let (mut a, mut b) = (bus.node(), bus.node());
    let ctl = a.control();
    let f = CanFrame::fixed(0x080, []);
    ctl.fail_send(Some(BusError::BusOff));
    assert_eq!(a.send(&f), Err(BusError::BusOff));
    assert_eq!(a.send(&f), Err(BusError::BusOff));
    assert_eq!(b.try_recv(), Ok(None), "a failed send puts nothing on the bus");
    ctl.fail_send(None);
    a.send(&f).unwrap();
    assert_eq!(b.try_recv(), Ok(Some(f)));
    ctl.fail_next_send(BusError::Io(libc::EIO));
    assert_eq!(a.send(&f), Err(BusError::Io(libc::EIO)));
    a.send(&f).unwrap();
    b.control().fail_next_recv(BusError::ErrorFrame(0x04));
    assert_eq!(b.try_recv(), Err(BusError::ErrorFrame(0x04)));
    assert_eq!(b.try_recv(), Ok(Some(f)));
}

#[test]
fn logged_bus_writes_candump_lines_for_both_directions() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("can.log");
    let bus = VirtualBus::new();
    let mut peer = bus.node();
    fn clock() -> u64 {
        1_700_000_000_123_456
    }
    let file = std::fs::File::create(&path).unwrap();
    let mut logged = LoggedBus::with_options(bus.node(), file, &["vcan0"], 64, clock);
    logged.send(&rpdo1(3, 0x000F, 1000)).unwrap();
    peer.send(&tpdo1(3, 0x0037, 999)).unwrap();
    assert_eq!(logged.try_recv().unwrap(), Some(tpdo1(3, 0x0037, 999)));
    assert_eq!(logged.try_recv().unwrap(), None);
    logged.flush();
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(text, "(1700000000.123456) vcan0 203#0F00E8030000\n(1700000000.123456) vcan0 183#3700E7030000\n");
    assert_eq!(logged.dropped(), 0);
    drop(logged);
}

#[test]
fn bench_thread_boots_the_drives_and_feeds_the_catheter_hook() {
    let cfg = Config::default_config();
    let bus = VirtualBus::new();
    let mut master = bus.node();
    let stop = Arc::new(AtomicBool::new(false));
    let calls = Arc::new(AtomicU64::new(0));
    let c = calls.clone();
    let hook = Box::new(move |counts: &[i32], _t: f64| {
        assert_eq!(counts, &[0, 0, 0]);
        c.fetch_add(1, Ordering::Relaxed);
    });
    let (join, handle) = tendon_teleop::sim::rig::spawn_with(&cfg, bus.node(), stop.clone(), Some(hook));
    assert_eq!(handle.nodes(), &[1, 2, 3]);
    let mut booted = Vec::new();
    // Bounded wait for the thread (not a timing assertion): up to 10 s of wall time.
    for _ in 0..10_000 {
        while let Some(f) = master.try_recv().unwrap() {
            if let Ok(Message::Heartbeat { node, state: NmtState::BootUp }) = decode(&f) {
                booted.push(node);
            }
        }
        if booted.len() == 3 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    stop.store(true, Ordering::Release);
    join.join().unwrap();
    assert_eq!(booted, vec![1, 2, 3]);
    assert!(calls.load(Ordering::Relaxed) >= 1);
    assert_eq!(calls.load(Ordering::Relaxed), handle.steps());
    assert_eq!(handle.position(2), Some(0));
}
