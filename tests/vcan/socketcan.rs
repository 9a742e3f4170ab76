//! The SocketCAN backend on a real kernel's `vcan0` (feature `vcan-tests`).
//!
//! Needs a kernel with CAN and an up `vcan0`: `sudo scripts/vcan-up.sh` on a Linux host,
//! or the QEMU micro-VM of `scripts/vcan-vm-test.sh` where this machine's kernel has no
//! CAN. Tests that reconfigure interfaces (a down interface, a plugged transmit queue)
//! create their own `vcant*` interfaces with `ip` / `tc` and need root; without root or
//! those tools they print why they did nothing, unless `VCAN_TESTS_STRICT=1` (set in the
//! VM), where that is a failure.
//!
//! Every test takes [`common::lock`]: all sockets on `vcan0` see every other socket's frames, so
//! tests in this binary (the `server` module's too) must not overlap even when the harness
//! runs them on threads.

use crate::common::{XorShift, lock, strict};
use std::process::Command;
use std::time::{Duration, Instant};
use tendon_teleop::Config;
use tendon_teleop::can::cia402::*;
use tendon_teleop::can::socketcan_bus::CAN_ERR_BUSOFF;
use tendon_teleop::can::{BusError, CanBus, CanFrame, SocketCanBus};
use tendon_teleop::sim::SimRig;

const IFACE: &str = "vcan0";

/// Open a socket on `vcan0`, or fail saying how to get one.
fn open() -> SocketCanBus {
    SocketCanBus::open(IFACE).unwrap_or_else(|e| {
        panic!("cannot open {IFACE}: {e}; run `sudo scripts/vcan-up.sh` (or scripts/vcan-vm-test.sh on a kernel without CAN)")
    })
}

/// Drain every frame already waiting on `bus` (left over from an earlier test).
fn drain(bus: &mut SocketCanBus) {
    while let Ok(Some(_)) = bus.try_recv() {}
}

/// The next frame on `bus`, waiting up to `timeout`; bus errors are returned as they come.
fn recv_within(bus: &mut SocketCanBus, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(f) = bus.try_recv()? {
            return Ok(Some(f));
        }
        if Instant::now() >= deadline {
            return Ok(None);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

fn recv(bus: &mut SocketCanBus) -> CanFrame {
    recv_within(bus, Duration::from_secs(2))
        .unwrap_or_else(|e| panic!("bus error while waiting for a frame: {e}"))
        .expect("no frame within 2 s")
}

/// A random frame (deterministic: same frames on every run): any 11-bit id, 0..=8 bytes,
/// one in 16 a remote request.
fn random_frame(rng: &mut XorShift) -> CanFrame {
    let r = rng.next_u64();
    let id = (r & 0x7FF) as u16;
    let len = ((r >> 11) % 9) as u8;
    if (r >> 16) & 0xF == 0 {
        return CanFrame::remote(id, len).unwrap();
    }
    let bytes = rng.next_u64().to_le_bytes();
    CanFrame::new(id, &bytes[..usize::from(len)]).unwrap()
}

#[test]
fn frames_go_out_and_back_exactly_and_in_order() {
    let _g = lock();
    let (mut a, mut b) = (open(), open());
    drain(&mut a);
    drain(&mut b);
    let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
    let sent: Vec<CanFrame> = (0..10_000).map(|_| random_frame(&mut rng)).collect();
    // Batches well under a socket's default receive buffer (about 200 frames), so no
    // frame may be lost: the receiver drains between batches.
    let (mut at_b, mut back_at_a) = (Vec::with_capacity(sent.len()), Vec::with_capacity(sent.len()));
    for batch in sent.chunks(50) {
        for f in batch {
            a.send(f).unwrap_or_else(|e| panic!("send {f:?}: {e}"));
        }
        for _ in batch {
            let f = recv(&mut b);
            at_b.push(f);
            // Echo it back to the first socket.
            b.send(&f).unwrap_or_else(|e| panic!("echo {f:?}: {e}"));
        }
        for _ in batch {
            back_at_a.push(recv(&mut a));
        }
    }
    for (i, (s, r)) in sent.iter().zip(&at_b).enumerate() {
        assert_eq!(s, r, "frame {i} out: id, length, bytes and RTR must survive the kernel");
    }
    assert_eq!(at_b.len(), sent.len());
    assert_eq!(back_at_a, sent, "the echoed frames, in order");
    // A socket does not receive its own frames (CAN_RAW_RECV_OWN_MSGS is off): nothing is left.
    assert_eq!(a.try_recv(), Ok(None));
    assert_eq!(b.try_recv(), Ok(None));
    assert!(sent.iter().any(|f| f.rtr) && sent.iter().any(|f| f.len == 0) && sent.iter().any(|f| f.len == 8));
}

#[test]
fn cia402_frames_keep_their_exact_bytes_on_the_wire() {
    let _g = lock();
    let (mut a, mut b) = (open(), open());
    drain(&mut b);
    // Raw socketcan on the receiving side: the bytes the kernel carries, not our decoding.
    let raw = socketcan::CanSocket::open(IFACE).unwrap();
    use socketcan::{EmbeddedFrame, Frame, Socket};
    raw.set_read_timeout(Duration::from_secs(2)).unwrap();
    let cases: [(CanFrame, u32, &[u8]); 5] = [
        (nmt(NmtCommand::Start, 0), 0x000, &[0x01, 0x00]),
        (sync(), 0x080, &[]),
        (rpdo1(2, CW_ENABLE_OPERATION, 1000), 0x202, &[0x0F, 0x00, 0xE8, 0x03, 0x00, 0x00]),
        (sdo_download(3, OD_MODES_OF_OPERATION, 0, SdoValue::I8(MODE_CSP)), 0x603, &[0x2F, 0x60, 0x60, 0, 8, 0, 0, 0]),
        (tpdo1(1, 0x0037, -2), 0x181, &[0x37, 0x00, 0xFE, 0xFF, 0xFF, 0xFF]),
    ];
    for (f, id, bytes) in cases {
        a.send(&f).unwrap();
        let r = raw.read_frame().expect("raw socket read");
        assert_eq!((r.raw_id(), r.data()), (id, bytes), "{f:?} on the wire");
        assert!(!r.is_extended() && !r.is_remote_frame());
        assert_eq!(recv(&mut b), f);
    }
}

#[test]
fn filters_pass_only_matching_ids() {
    let _g = lock();
    let (mut a, mut b) = (open(), open());
    drain(&mut b);
    // TPDO1 of any node (0x180..=0x1FF) and exactly node 5's heartbeat.
    b.set_filters(&[(TPDO1_BASE, 0x780), (HEARTBEAT_BASE + 5, 0x7FF)]).unwrap();
    let frames = [
        tpdo1(1, 0x0037, 10),
        rpdo1(1, 0x000F, 10),
        heartbeat(5, NmtState::Operational),
        heartbeat(6, NmtState::Operational),
        sync(),
        tpdo1(127, 0x0040, -1),
        CanFrame::remote(0x185, 6).unwrap(),
    ];
    for f in &frames {
        a.send(f).unwrap();
    }
    // An extended frame whose low 11 bits would match: never passes an 11-bit filter.
    let raw = socketcan::CanSocket::open(IFACE).unwrap();
    use socketcan::{EmbeddedFrame, Socket};
    let ext = socketcan::CanFrame::new(socketcan::ExtendedId::new(0x1234_0181).unwrap(), &[1]).unwrap();
    raw.write_frame(&ext).unwrap();
    a.send(&tpdo1(3, 0x0031, 0)).unwrap();
    let mut got = Vec::new();
    while let Some(f) = recv_within(&mut b, Duration::from_millis(200)).unwrap() {
        got.push(f);
    }
    let want = [frames[0], frames[2], frames[5], CanFrame::remote(0x185, 6).unwrap(), tpdo1(3, 0x0031, 0)].to_vec();
    assert_eq!(got, want);

    // No filter at all: nothing is received.
    b.set_filters(&[]).unwrap();
    a.send(&tpdo1(1, 0x0037, 11)).unwrap();
    assert_eq!(recv_within(&mut b, Duration::from_millis(100)), Ok(None));
    // Accept everything again.
    b.accept_all().unwrap();
    a.send(&sync()).unwrap();
    assert_eq!(recv(&mut b), sync());
}

#[test]
fn error_frames_are_reported_as_bus_errors_and_reception_goes_on() {
    let _g = lock();
    let mut b = open();
    drain(&mut b);
    // vcan has no controller to raise bus errors, but a raw socket may send error frames
    // (CAN_ERR_FLAG ids), which the kernel delivers to every socket whose error mask has
    // the class: the same path a real controller's error frames take.
    use socketcan::Socket;
    let raw = socketcan::CanSocket::open(IFACE).unwrap();
    let err = |class: u32| socketcan::CanFrame::from(socketcan::CanErrorFrame::new_error(class, &[]).unwrap());
    // CAN_ERR_CRTL (controller problem) and CAN_ERR_BUSOFF.
    raw.write_frame(&err(0x0004)).unwrap();
    raw.write_frame(&err(CAN_ERR_BUSOFF)).unwrap();
    raw.write_frame(&socketcan::CanFrame::from(sync())).unwrap();
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut seen = Vec::new();
    while seen.len() < 3 && Instant::now() < deadline {
        match b.try_recv() {
            Ok(None) => std::thread::sleep(Duration::from_micros(200)),
            r => seen.push(r),
        }
    }
    assert_eq!(seen, vec![Err(BusError::ErrorFrame(0x0004)), Err(BusError::BusOff), Ok(Some(sync()))]);
    // Error frames pass even a socket that filters every data frame out.
    b.set_filters(&[]).unwrap();
    raw.write_frame(&err(0x0004)).unwrap();
    raw.write_frame(&socketcan::CanFrame::from(sync())).unwrap();
    assert_eq!(recv_within(&mut b, Duration::from_secs(2)), Err(BusError::ErrorFrame(0x0004)));
    assert_eq!(recv_within(&mut b, Duration::from_millis(100)), Ok(None));
}

#[test]
fn opening_a_missing_interface_is_no_such_interface() {
    let _g = lock();
    let e = SocketCanBus::open("vcannone9").unwrap_err();
    assert_eq!(e, BusError::NoSuchInterface);
    assert!(e.to_string().contains("ip link add"), "{e}");
    // A name longer than IFNAMSIZ cannot exist either: an error, not a panic.
    assert!(SocketCanBus::open("a-name-far-too-long-for-linux").is_err());
}

/// Run `prog args`; `Err` with its stderr when it fails or is missing.
fn run(prog: &str, args: &[&str]) -> Result<(), String> {
    match Command::new(prog).args(args).output() {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => Err(format!("`{prog} {}`: {}", args.join(" "), String::from_utf8_lossy(&o.stderr).trim())),
        Err(e) => Err(format!("`{prog}`: {e}")),
    }
}

/// A vcan interface of this test's own, deleted on drop.
struct OwnIface(&'static str);

impl OwnIface {
    /// Create `name` (type vcan, down); `None` (after saying why) when that is not
    /// possible here and not strict.
    fn create(name: &'static str) -> Option<OwnIface> {
        let _ = run("ip", &["link", "del", "dev", name]);
        match run("ip", &["link", "add", "dev", name, "type", "vcan"]) {
            Ok(()) => Some(OwnIface(name)),
            Err(e) if strict() => panic!("cannot create {name}: {e}"),
            Err(e) => {
                eprintln!("NOTE: test did nothing: cannot create {name} (needs root and iproute2): {e}");
                None
            }
        }
    }
}

impl Drop for OwnIface {
    fn drop(&mut self) {
        let _ = run("ip", &["link", "del", "dev", self.0]);
    }
}

#[test]
fn a_down_interface_gives_network_is_down() {
    let _g = lock();
    let Some(iface) = OwnIface::create("vcant0") else { return };
    // Binding to a down interface works; sending on it does not.
    let mut a = SocketCanBus::open(iface.0).expect("open a down vcan");
    let e = a.send(&sync()).unwrap_err();
    assert_eq!(e, BusError::Io(libc::ENETDOWN));
    assert!(e.to_string().contains("Network is down"), "{e}");
    assert_eq!(a.try_recv(), Ok(None));

    // Up: frames flow.
    run("ip", &["link", "set", "up", iface.0]).unwrap();
    let mut b = SocketCanBus::open(iface.0).unwrap();
    a.send(&sync()).unwrap();
    assert_eq!(recv(&mut b), sync());

    // Taken down under open sockets: the receiver is told once (ENETDOWN), then it is quiet,
    // and the sender gets ENETDOWN on every send.
    run("ip", &["link", "set", "down", iface.0]).unwrap();
    assert_eq!(b.try_recv(), Err(BusError::Io(libc::ENETDOWN)));
    assert_eq!(b.try_recv(), Ok(None));
    assert_eq!(a.send(&sync()), Err(BusError::Io(libc::ENETDOWN)));
    assert_eq!(a.send(&sync()), Err(BusError::Io(libc::ENETDOWN)));

    // Deleted under open sockets: the receiver gets ENODEV, the sender ENXIO (the bound
    // ifindex is gone), both reported as NoSuchInterface, never a panic.
    drop(iface);
    assert_eq!(b.try_recv(), Err(BusError::NoSuchInterface));
    assert_eq!(a.send(&sync()), Err(BusError::NoSuchInterface));
}

#[test]
fn a_full_transmit_queue_is_tx_queue_full_not_a_panic() {
    let _g = lock();
    // vcan has no transmit queue of its own (frames loop back at once), so this interface
    // gets a `plug` qdisc: it holds every frame, as a stalled controller's queue does, and
    // drops past its byte limit, which the kernel returns as ENOBUFS.
    let Some(iface) = OwnIface::create("vcant1") else { return };
    run("ip", &["link", "set", "up", iface.0]).unwrap();
    if let Err(e) = run("tc", &["qdisc", "add", "dev", iface.0, "root", "plug", "limit", "2000"]) {
        assert!(!strict(), "cannot plug {}: {e}", iface.0);
        eprintln!("NOTE: test did nothing: no plug qdisc (tc, sch_plug): {e}");
        return;
    }
    let (mut a, mut b) = (SocketCanBus::open(iface.0).unwrap(), SocketCanBus::open(iface.0).unwrap());
    let mut accepted = Vec::new();
    let mut first_error = None;
    for i in 0..10_000u32 {
        let f = rpdo1(1, CW_ENABLE_OPERATION, i as i32);
        match a.send(&f) {
            Ok(()) => accepted.push(f),
            Err(e) => {
                first_error = Some(e);
                break;
            }
        }
    }
    assert_eq!(first_error, Some(BusError::TxQueueFull), "after {} frames", accepted.len());
    assert!(!accepted.is_empty() && accepted.len() < 1000, "{} frames queued", accepted.len());
    assert_eq!(a.send(&sync()), Err(BusError::TxQueueFull), "still full");
    // The kernel loops a frame back to local sockets when it is queued: the receiver has
    // exactly the accepted frames, in order, and none of the refused ones.
    let mut got = Vec::new();
    while let Some(f) = recv_within(&mut b, Duration::from_millis(100)).unwrap() {
        got.push(f);
    }
    assert_eq!(got, accepted);
    // Release the queue: sending works again.
    run("tc", &["qdisc", "change", "dev", iface.0, "root", "plug", "release_indefinite"]).unwrap();
    let deadline = Instant::now() + Duration::from_secs(2);
    while a.send(&sync()).is_err() {
        assert!(Instant::now() < deadline, "the queue never drained");
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(recv(&mut b), sync());
}

#[test]
fn a_receiver_that_does_not_keep_up_loses_frames_without_errors_for_the_sender() {
    let _g = lock();
    let (mut a, mut b) = (open(), open());
    drain(&mut b);
    // 5 000 frames in one burst overflow b's receive buffer (about 200 frames with the
    // default net.core.rmem_default): the kernel drops the excess for b alone. The sender
    // sees no error, what b keeps is in order, and the bus works afterwards.
    for i in 0..5_000u32 {
        a.send(&tpdo1(9, 0x0037, i as i32)).expect("a receiver's full buffer is no error of the sender");
    }
    let mut got = Vec::new();
    while let Some(f) = recv_within(&mut b, Duration::from_millis(100)).unwrap() {
        got.push(f);
    }
    assert!(!got.is_empty(), "nothing received");
    // A host with a huge rmem_default may keep them all; the VM's default kernel may not.
    assert!(got.len() < 5_000 || !strict(), "{} of 5000 frames received: no overrun", got.len());
    let positions: Vec<i32> = got
        .iter()
        .map(|f| match decode(f) {
            Ok(Message::Tpdo1 { position, .. }) => position,
            m => panic!("unexpected {m:?}"),
        })
        .collect();
    assert!(positions.windows(2).all(|w| w[0] < w[1]), "received frames keep their order");
    a.send(&sync()).unwrap();
    assert_eq!(recv(&mut b), sync());
}

/// A tiny CiA 402 master on one socket, the simulated drives of the default configuration
/// (nodes 1, 2, 3) on another, both on vcan0, the rig stepped in simulated time.
struct Rig {
    master: SocketCanBus,
    sim: SimRig<SocketCanBus>,
    t: f64,
}

const DT: f64 = 1e-3;

impl Rig {
    fn new() -> Rig {
        let mut master = open();
        let mut bus = open();
        drain(&mut master);
        drain(&mut bus);
        Rig { master, sim: SimRig::new(&Config::default_config(), bus), t: 0.0 }
    }

    /// Send `frames`, step the rig by 1 ms, and collect what the master receives until
    /// `want` frames (heartbeats excluded) have come or 2 s pass, decoded.
    fn exchange(&mut self, frames: &[CanFrame], want: usize) -> Vec<Message> {
        for f in frames {
            self.master.send(f).unwrap();
        }
        self.t += DT;
        self.sim.step(self.t, DT);
        let mut out = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            while let Some(f) = self.master.try_recv().unwrap() {
                let m = decode(&f).unwrap_or_else(|e| panic!("the rig sent a malformed frame {f:?}: {e}"));
                if !matches!(m, Message::Heartbeat { state: NmtState::Operational | NmtState::PreOperational, .. }) {
                    out.push(m);
                }
            }
            if out.len() >= want || Instant::now() > deadline {
                break;
            }
            // Frames the rig had not yet seen when it stepped: step again, no time passing.
            std::thread::sleep(Duration::from_millis(1));
            self.sim.step(self.t, 0.0);
        }
        assert_eq!(self.sim.handle().tx_errors(), 0, "the rig failed to send");
        assert_eq!(self.sim.handle().rx_errors(), 0, "the rig got bus errors");
        out
    }

    /// SYNC and RPDO1 (controlword, target) to nodes 1, 2, 3: three TPDO1 answers.
    fn cycle(&mut self, cw: u16, targets: [i32; 3]) -> Vec<(u8, u16, i32)> {
        let mut frames = vec![sync()];
        frames.extend([1u8, 2, 3].into_iter().zip(targets).map(|(n, t)| rpdo1(n, cw, t)));
        let mut tpdos: Vec<_> = self
            .exchange(&frames, 3)
            .into_iter()
            .map(|m| match m {
                Message::Tpdo1 { node, statusword, position } => (node, statusword, position),
                m => panic!("expected only TPDO1 answers, got {m:?}"),
            })
            .collect();
        tpdos.sort();
        tpdos
    }
}

#[test]
fn simulated_drives_on_one_socket_answer_a_master_on_another() {
    let _g = lock();
    let mut rig = Rig::new();
    let boot = rig.exchange(&[], 3);
    let want: Vec<_> = [1u8, 2, 3].map(|node| Message::Heartbeat { node, state: NmtState::BootUp }).into();
    assert_eq!(boot, want);

    assert!(rig.exchange(&[nmt(NmtCommand::Start, 0)], 0).is_empty());
    for node in [1u8, 2, 3] {
        let r = rig.exchange(&[sdo_download(node, OD_MODES_OF_OPERATION, 0, SdoValue::I8(MODE_CSP))], 1);
        assert_eq!(
            r,
            vec![Message::SdoResponse { node, response: SdoResponse::DownloadAck { index: 0x6060, sub: 0 } }]
        );
    }
    // Each TPDO reports the state before this cycle's RPDO.
    let sw = |r: Vec<(u8, u16, i32)>| r.iter().map(|&(_, s, _)| s).collect::<Vec<_>>();
    assert_eq!(sw(rig.cycle(CW_SHUTDOWN, [0; 3])), [0x0040; 3]);
    assert_eq!(sw(rig.cycle(CW_SWITCH_ON, [0; 3])), [0x0031; 3]);
    assert_eq!(sw(rig.cycle(CW_ENABLE_OPERATION, [0; 3])), [0x0033; 3]);
    assert_eq!(rig.cycle(CW_ENABLE_OPERATION, [0; 3]), [(1, 0x0037, 0), (2, 0x0037, 0), (3, 0x0037, 0)]);
    assert_eq!(DriveState::from_statusword(0x0037), Some(DriveState::OperationEnabled));

    // The same by SDO read over the real sockets.
    let r = rig.exchange(&[sdo_upload_request(2, OD_STATUSWORD, 0)], 1);
    assert_eq!(
        r,
        vec![Message::SdoResponse {
            node: 2,
            response: SdoResponse::Upload { index: OD_STATUSWORD, sub: 0, data: [0x37, 0, 0, 0], size: 2 }
        }]
    );

    // CSP motion: node 2 follows a small step target within a few cycles; the others hold.
    let mut last = Vec::new();
    for _ in 0..50 {
        last = rig.cycle(CW_ENABLE_OPERATION, [0, 500, 0]);
    }
    assert_eq!(last, [(1, 0x0037, 0), (2, 0x0037, 500), (3, 0x0037, 0)]);
    assert_eq!(rig.sim.handle().position(2), Some(500));
}
