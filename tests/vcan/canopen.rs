//! The project's CANopen master against a CANopen stack it did not write: drives emulated
//! by `tests/vcan/canopen_drive.py` on the Python `canopen` package (2.4.1, over python-can),
//! whose `LocalNode` serves SDO from the EDS of the project's simulated drive, with what
//! LocalNode lacks (NMT boot-up, heartbeat producer and consumer, PDOs by the mapping the
//! master wrote, the CiA 402 state machine, a reboot on SIGUSR1) added in that file.
//!
//! Run in the VM (`scripts/vcan-vm-test.sh canopen::`), whose initramfs carries Debian's
//! python3.11 with python3-can and the canopen wheel. On a host with vcan, a Python that
//! imports `can` and `canopen` (`$CANOPEN_PYTHON`, else `python3`); without one the tests
//! say why they did nothing, unless `VCAN_TESTS_STRICT=1` (the VM), where that fails.
//!
//! Every test takes [`common::lock`]. Waits are generous bounds for an emulated machine;
//! nothing asserts how long anything took.

use crate::common::{self, Proc, strict};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use tendon_teleop::can::cia402::{self, NmtCommand};
use tendon_teleop::can::od;
use tendon_teleop::can::sdo::{self, SdoAbort, SdoData, Step, Transfer};
use tendon_teleop::can::{CanBus, CanFrame, SocketCanBus};
use tendon_teleop::control::bringup::{DriveBringUp, Failure, Outcome, Plan};

const IFACE: &str = "vcan0";
/// Longest wait for any one thing (the VM is emulated and slow).
const WAIT: Duration = Duration::from_secs(60);
/// Longest wait for one SDO answer from python-canopen (a bound, not a measurement).
const SDO_WAIT: Duration = Duration::from_secs(10);
/// 0x1008 of the simulated drive's EDS.
pub(crate) const DEVICE_NAME: &str = "tendon-teleop simulated CiA 402 drive";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The EDS the emulated drives are built from: the one the project ships
/// (`config/eds/tendon-teleop-sim-drive.eds`) or, until it is there, the stand-in beside
/// this file with the same object dictionary.
pub(crate) fn eds() -> PathBuf {
    let shipped = root().join("config/eds/tendon-teleop-sim-drive.eds");
    if shipped.exists() { shipped } else { root().join("tests/vcan/canopen-drive.eds") }
}

/// The Python to run the emulator with, or `None` (with a note) when there is none that
/// imports python-can and canopen, which is a failure when strict. In the VM the probe is
/// skipped (a Python start costs seconds there): the image has it, and a start that fails
/// fails the test anyway.
pub(crate) fn python() -> Option<String> {
    let py = std::env::var("CANOPEN_PYTHON").unwrap_or_else(|_| "python3".into());
    if strict() {
        return Some(py);
    }
    let ok = Command::new(&py)
        .args(["-c", "import can, canopen"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        eprintln!(
            "NOTE: test did nothing: {py} cannot import can and canopen (pip install canopen==2.4.1 python-can, \
             or CANOPEN_PYTHON=...); scripts/vcan-vm-test.sh has both"
        );
        return None;
    }
    Some(py)
}

/// `vcan0`, or `None` (with a note) when it cannot be opened and the run is not strict.
fn open_bus() -> Option<SocketCanBus> {
    match SocketCanBus::open(IFACE) {
        Ok(b) => Some(b),
        Err(e) if strict() => panic!("cannot open {IFACE}: {e}"),
        Err(e) => {
            eprintln!(
                "NOTE: test did nothing: cannot open {IFACE} ({e}); run `sudo scripts/vcan-up.sh` or scripts/vcan-vm-test.sh"
            );
            None
        }
    }
}

/// One emulator process serving `nodes`, its stderr forwarded; SIGKILLed on drop.
pub(crate) struct Emulator {
    pub(crate) proc: Proc,
}

/// An emulator started that has not said it listens yet (Python and its imports take
/// seconds under TCG: two started together start in the time of one).
struct Starting {
    proc: Proc,
    ready: mpsc::Receiver<String>,
    nodes: Vec<u8>,
    t0: Instant,
}

impl Emulator {
    /// Start it on [`eds`] and wait for its ready line (printed once it listens, after its
    /// boot-ups).
    pub(crate) fn start(py: &str, nodes: &[u8], extra: &[&str]) -> Emulator {
        Emulator::spawn(py, nodes, &eds(), extra).ready()
    }

    /// Start it on `eds`, not waiting.
    fn spawn(py: &str, nodes: &[u8], eds: &Path, extra: &[&str]) -> Starting {
        let mut cmd = Command::new(py);
        cmd.arg(root().join("tests/vcan/canopen_drive.py")).args(["--iface", IFACE]).arg("--eds").arg(eds);
        for n in nodes {
            cmd.args(["--node", &n.to_string()]);
        }
        cmd.args(extra).stdin(Stdio::null()).stdout(Stdio::piped());
        let mut proc = Proc::spawn_forwarding_stderr(&format!("canopen_drive {nodes:?}"), &mut cmd);
        let out = proc.child.as_mut().unwrap().stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        Starting { proc, ready: rx, nodes: nodes.to_vec(), t0: Instant::now() }
    }
}

impl Starting {
    /// Wait for the ready line (printed once it listens, after its boot-ups).
    fn ready(self) -> Emulator {
        let ready =
            self.ready.recv_timeout(WAIT).unwrap_or_else(|e| panic!("the emulator never said it listens ({e})"));
        let list = self.nodes.iter().map(u8::to_string).collect::<Vec<_>>().join(",");
        assert!(ready.starts_with(&format!("canopen_drive: nodes {list} on {IFACE} ")), "ready line: {ready}");
        assert!(ready.contains("(python-canopen 2.4.1, python-can "), "not the pinned stack: {ready}");
        eprintln!("{ready}, {:.1} s after its start", self.t0.elapsed().as_secs_f64());
        Emulator { proc: self.proc }
    }
}

/// A master's end of the bus for these tests: SDO transfers with the project's client, and
/// everything else it receives kept for the test to look at.
pub(crate) struct Master {
    bus: SocketCanBus,
    /// Frames received that no transfer took, in order.
    seen: Vec<CanFrame>,
}

impl Master {
    /// A master's end of `bus`.
    pub(crate) fn new(bus: SocketCanBus) -> Master {
        Master { bus, seen: Vec::new() }
    }

    fn send(&mut self, f: &CanFrame) {
        self.bus.send(f).unwrap_or_else(|e| panic!("send {f:?}: {e}"));
    }

    /// Receive what is there now into `seen` (and hand it back).
    fn poll(&mut self) -> Option<CanFrame> {
        match self.bus.try_recv() {
            Ok(Some(f)) => {
                self.seen.push(f);
                Some(f)
            }
            Ok(None) => None,
            Err(e) => panic!("receive on {IFACE}: {e}"),
        }
    }

    /// Receive until `pred` holds for a frame (which is returned), for at most `limit`.
    fn until(&mut self, what: &str, limit: Duration, mut pred: impl FnMut(&CanFrame) -> bool) -> CanFrame {
        let deadline = Instant::now() + limit;
        loop {
            match self.poll() {
                Some(f) if pred(&f) => return f,
                Some(_) => {}
                None => {
                    assert!(Instant::now() < deadline, "never saw {what} within {limit:?}");
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
        }
    }

    /// Run one transfer to its end: the data (an upload's bytes) or the abort, and how
    /// many frames the client sent (1 for an expedited transfer).
    fn transfer(&mut self, (mut t, first): (Transfer, CanFrame)) -> (Result<SdoData, SdoAbort>, usize) {
        self.send(&first);
        let mut sent = 1;
        let mut deadline = Instant::now() + SDO_WAIT;
        loop {
            let f = match self.bus.try_recv() {
                Ok(Some(f)) => f,
                Ok(None) => {
                    if Instant::now() >= deadline {
                        let (a, f) = t.timed_out();
                        self.send(&f);
                        return (Err(a), sent + 1);
                    }
                    std::thread::sleep(Duration::from_millis(1));
                    continue;
                }
                Err(e) => panic!("receive on {IFACE}: {e}"),
            };
            match t.on_frame(&f) {
                Step::Ignored => self.seen.push(f),
                Step::Send(next) => {
                    self.send(&next);
                    sent += 1;
                    deadline = Instant::now() + SDO_WAIT;
                }
                Step::Done => return (Ok(*t.data()), sent),
                Step::Failed(a, reply) => {
                    if let Some(r) = reply {
                        self.send(&r);
                        sent += 1;
                    }
                    return (Err(a), sent);
                }
            }
        }
    }

    fn upload(&mut self, node: u8, index: u16, sub: u8) -> Result<SdoData, SdoAbort> {
        self.transfer(Transfer::upload(node, index, sub)).0
    }

    pub(crate) fn read_u32(&mut self, node: u8, index: u16, sub: u8) -> u32 {
        match self.upload(node, index, sub) {
            Ok(d) => d.as_u32(),
            Err(a) => panic!("read {index:#06X}:{sub} of node {node}: {a}"),
        }
    }

    fn download(&mut self, node: u8, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbort> {
        self.transfer(Transfer::download(node, index, sub, data).expect("1..=256 bytes")).0.map(|_| ())
    }

    fn write(&mut self, node: u8, index: u16, sub: u8, data: &[u8]) {
        if let Err(a) = self.download(node, index, sub, data) {
            panic!("write {index:#06X}:{sub} = {data:02X?} to node {node}: {a}");
        }
    }
}

/// Hold the vcan lock, open the bus and find Python; `None` when the test is to do nothing.
fn setup() -> Option<(std::sync::MutexGuard<'static, ()>, Master, String)> {
    let g = common::lock();
    let bus = open_bus()?;
    let py = python()?;
    Some((g, Master::new(bus), py))
}

/// An abort from the drive (not the client's own) with this code and the standard's name.
fn assert_abort(r: Result<impl std::fmt::Debug, SdoAbort>, object: (u16, u8), code: u32, name: &str) {
    let a = r.expect_err("the drive aborts");
    assert_eq!((a.index, a.sub, a.code, a.by_server), (object.0, object.1, code, true), "{a}");
    assert_eq!(sdo::abort_name(a.code), name);
    assert!(a.to_string().contains(name), "{a}");
}

#[test]
fn the_sdo_client_against_python_canopen_expedited_segmented_and_its_aborts() {
    let Some((_g, mut m, py)) = setup() else { return };
    const NODE: u8 = 5;
    let _drive = Emulator::start(&py, &[NODE], &[]);

    // Expedited uploads: the device type and the identity, each one request and one answer.
    let (r, sent) = m.transfer(Transfer::upload(NODE, od::DEVICE_TYPE, 0));
    let d = r.expect("0x1000");
    assert_eq!((d.as_slice().len(), d.as_u32(), sent), (4, 0x0002_0192, 1), "{d:?}");
    assert_eq!(d.as_u32() & 0xFFFF, od::PROFILE_CIA402);
    assert_eq!(m.read_u32(NODE, od::IDENTITY, 0), 4);
    let identity: Vec<u32> = (1..=3).map(|s| m.read_u32(NODE, od::IDENTITY, s)).collect();
    assert_eq!(identity, [0x0000_0ABC, 0x0000_0402, 0x0001_0000]);
    let serial = m.upload(NODE, od::IDENTITY, 4).expect("0x1018:4");
    assert_eq!(serial.as_slice().len(), 4, "{serial:?}");

    // A segmented upload: the device name, 7 bytes a segment, toggled.
    let (r, sent) = m.transfer(Transfer::upload(NODE, od::DEVICE_NAME, 0));
    let name = r.expect("0x1008");
    assert_eq!(std::str::from_utf8(name.as_slice()), Ok(DEVICE_NAME));
    assert_eq!(sent, 1 + DEVICE_NAME.len().div_ceil(7), "one request per segment after the initiate");

    // Expedited downloads, read back.
    m.write(NODE, od::HEARTBEAT_PRODUCER, 0, &250u16.to_le_bytes());
    assert_eq!(m.read_u32(NODE, od::HEARTBEAT_PRODUCER, 0), 250);
    m.write(NODE, od::INTERPOLATION_PERIOD, 1, &[5]);
    m.write(NODE, od::INTERPOLATION_PERIOD, 2, &(-4i8).to_le_bytes());
    assert_eq!(m.read_u32(NODE, od::INTERPOLATION_PERIOD, 1), 5);
    assert_eq!(m.upload(NODE, od::INTERPOLATION_PERIOD, 2).unwrap().as_slice(), (-4i8).to_le_bytes());
    m.write(NODE, od::HEARTBEAT_CONSUMER, 1, &(0x7F << 16 | 300u32).to_le_bytes());
    assert_eq!(m.read_u32(NODE, od::HEARTBEAT_CONSUMER, 1), 0x007F_012C);

    // Segmented downloads: this dictionary has no writable string or domain, so none can
    // succeed; two run all their segments and python-canopen refuses the whole value.
    eprintln!("NOTE: no writable string or domain in the EDS: segmented downloads are checked by their aborts only");
    let (r, sent) = m.transfer(Transfer::download(NODE, od::DEVICE_NAME, 0, b"another drive name").unwrap());
    assert_eq!(sent, 1 + 18usize.div_ceil(7), "every segment went before the abort");
    assert_abort(r, (od::DEVICE_NAME, 0), 0x0601_0002, "write of a read-only object");
    let (r, sent) = m.transfer(Transfer::download(NODE, od::HEARTBEAT_PRODUCER, 0, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap());
    assert_eq!(sent, 3);
    assert_abort(r, (od::HEARTBEAT_PRODUCER, 0), sdo::ABORT_LENGTH, "data type does not match, length does not match");
    assert_eq!(m.read_u32(NODE, od::HEARTBEAT_PRODUCER, 0), 250, "a refused write changes nothing");

    // python-canopen's own aborts.
    assert_abort(m.upload(NODE, 0x2000, 0), (0x2000, 0), 0x0602_0000, "object does not exist");
    assert_abort(m.upload(NODE, od::IDENTITY, 9), (od::IDENTITY, 9), 0x0609_0011, "sub-index does not exist");
    assert_abort(
        m.download(NODE, od::DEVICE_TYPE, 0, &0u32.to_le_bytes()),
        (od::DEVICE_TYPE, 0),
        0x0601_0002,
        "write of a read-only object",
    );
    assert_eq!(m.read_u32(NODE, od::DEVICE_TYPE, 0), 0x0002_0192);
}

/// The power state a statusword shows (the CiA 402 masks).
fn state_of(sw: u16) -> Option<cia402::DriveState> {
    cia402::DriveState::from_statusword(sw)
}

#[test]
fn the_emulated_drive_honours_the_mapping_written_follows_csp_and_stops_without_its_master() {
    let Some((_g, mut m, py)) = setup() else { return };
    const NODE: u8 = 7;
    const START: i32 = 1234;
    let drive = Emulator::start(&py, &[NODE], &["--position", &START.to_string()]);
    let boot = |f: &CanFrame| f.id == 0x700 + u16::from(NODE) && f.payload() == [0x00];
    let tpdo_id = 0x180 + u16::from(NODE);

    // NMT reset communication: a boot-up, and the communication objects at their defaults.
    m.write(NODE, od::HEARTBEAT_PRODUCER, 0, &500u16.to_le_bytes());
    m.send(&cia402::nmt(NmtCommand::ResetCommunication, NODE));
    m.until("the boot-up after reset communication", WAIT, boot);
    assert_eq!(m.read_u32(NODE, od::HEARTBEAT_PRODUCER, 0), 100);

    // The mapping the SPEC's bring-up writes, TPDO1 in the other order (position first).
    let (rx_cob, tx_cob) = (0x200 + u32::from(NODE), u32::from(tpdo_id));
    m.write(NODE, od::RPDO1_COMM, 1, &(od::PDO_OFF | rx_cob).to_le_bytes());
    m.write(NODE, od::RPDO1_COMM, 2, &[od::TRANSMISSION_EVERY_SYNC]);
    m.write(NODE, od::RPDO1_MAP, 0, &[0]);
    for (i, e) in od::RPDO1_ENTRIES.iter().enumerate() {
        m.write(NODE, od::RPDO1_MAP, i as u8 + 1, &e.to_le_bytes());
    }
    m.write(NODE, od::RPDO1_MAP, 0, &[2]);
    m.write(NODE, od::RPDO1_COMM, 1, &rx_cob.to_le_bytes());
    m.write(NODE, od::TPDO1_COMM, 1, &(od::PDO_OFF | tx_cob).to_le_bytes());
    m.write(NODE, od::TPDO1_COMM, 2, &[od::TRANSMISSION_EVERY_SYNC]);
    m.write(NODE, od::TPDO1_MAP, 0, &[0]);
    // What CiA 301 refuses on the way: a mapping that exceeds 8 bytes, an object that is not
    // mappable, a mapping changed while its PDO is on.
    m.write(NODE, od::TPDO1_MAP, 1, &od::mapping(od::POSITION_ACTUAL, 0, 32).to_le_bytes());
    m.write(NODE, od::TPDO1_MAP, 2, &od::mapping(od::STATUSWORD, 0, 16).to_le_bytes());
    m.write(NODE, od::TPDO1_MAP, 3, &od::mapping(od::TARGET_POSITION, 0, 32).to_le_bytes());
    assert_abort(
        m.download(NODE, od::TPDO1_MAP, 0, &[3]),
        (od::TPDO1_MAP, 0),
        0x0604_0042,
        "mapping exceeds PDO length",
    );
    assert_abort(
        m.download(NODE, od::TPDO1_MAP, 3, &od::mapping(od::MODES_OF_OPERATION, 0, 8).to_le_bytes()),
        (od::TPDO1_MAP, 3),
        0x0604_0041,
        "object cannot be mapped",
    );
    m.write(NODE, od::TPDO1_MAP, 0, &[2]);
    m.write(NODE, od::TPDO1_COMM, 1, &tx_cob.to_le_bytes());
    assert_abort(m.download(NODE, od::TPDO1_MAP, 0, &[0]), (od::TPDO1_MAP, 0), 0x0800_0022, "not in this device state");

    // 10 ms interpolation period, the master's heartbeat watched at 300 ms, CSP.
    m.write(NODE, od::INTERPOLATION_PERIOD, 1, &[10]);
    m.write(NODE, od::INTERPOLATION_PERIOD, 2, &(-3i8).to_le_bytes());
    m.write(NODE, od::HEARTBEAT_CONSUMER, 1, &(0x7F << 16 | 300u32).to_le_bytes());
    m.write(NODE, od::MODES_OF_OPERATION, 0, &[cia402::MODE_CSP as u8]);
    assert_eq!(m.read_u32(NODE, od::MODES_DISPLAY, 0), 8);
    assert_abort(
        m.download(NODE, od::MODES_OF_OPERATION, 0, &[3]),
        (od::MODES_OF_OPERATION, 0),
        0x0609_0030,
        "value out of range",
    );
    assert_eq!(m.read_u32(NODE, od::POSITION_ACTUAL, 0) as i32, START);
    m.send(&cia402::nmt(NmtCommand::Start, NODE));

    // Cycles as a master runs them: heartbeat, RPDO1, SYNC; each TPDO1 decoded by the
    // mapping written above (position i32, then statusword u16).
    let mut last_hb = Instant::now() - Duration::from_secs(1);
    let mut cycle = |m: &mut Master, cw: u16, target: i32| -> (i32, u16) {
        if last_hb.elapsed() >= Duration::from_millis(100) {
            m.send(&CanFrame::fixed(0x77F, [0x05]));
            last_hb = Instant::now();
        }
        m.send(&cia402::rpdo1(NODE, cw, target));
        m.send(&cia402::sync());
        let f = m.until("TPDO1 after a SYNC", WAIT, |f| f.id == tpdo_id);
        let p = f.payload();
        assert_eq!(p.len(), 6, "TPDO1 of the mapping written: {f:?}");
        (i32::from_le_bytes([p[0], p[1], p[2], p[3]]), u16::from_le_bytes([p[4], p[5]]))
    };
    use cia402::DriveState::*;
    for (cw, want) in [
        (cia402::CW_SHUTDOWN, ReadyToSwitchOn),
        (cia402::CW_SWITCH_ON, SwitchedOn),
        (cia402::CW_ENABLE_OPERATION, OperationEnabled),
    ] {
        let deadline = Instant::now() + WAIT;
        loop {
            let (pos, sw) = cycle(&mut m, cw, START);
            assert_eq!(pos, START, "nothing moves while enabling");
            if state_of(sw) == Some(want) {
                break;
            }
            assert!(Instant::now() < deadline, "controlword {cw:#06X} never gave {want:?}: statusword {sw:#06X}");
        }
    }
    let target = START + 5000;
    let deadline = Instant::now() + WAIT;
    let mut last = START;
    loop {
        let (pos, sw) = cycle(&mut m, cia402::CW_ENABLE_OPERATION, target);
        assert_eq!(state_of(sw), Some(OperationEnabled), "statusword {sw:#06X}");
        assert!((last..=target).contains(&pos), "the position goes from {last} towards {target} only: {pos}");
        last = pos;
        if pos == target {
            break;
        }
        assert!(Instant::now() < deadline, "the position never reached {target}: {pos}");
    }

    // Which SYNC rates the drive follows here, one second at each (the master's heartbeat
    // going on, the drive's watch of it off meanwhile): said, not asserted, beyond an
    // answer at 100 Hz. The end-to-end test's rate is chosen by it.
    m.write(NODE, od::HEARTBEAT_CONSUMER, 1, &0u32.to_le_bytes());
    for rate in [1000u32, 250, 100] {
        let before = m.seen.iter().filter(|f| f.id == tpdo_id).count();
        let t0 = Instant::now();
        for i in 0..rate {
            if i % (rate / 10) == 0 {
                m.send(&CanFrame::fixed(0x77F, [0x05]));
            }
            m.send(&cia402::rpdo1(NODE, cia402::CW_ENABLE_OPERATION, target));
            m.send(&cia402::sync());
            while m.poll().is_some() {}
            let next = t0 + Duration::from_micros(u64::from(i + 1) * 1_000_000 / u64::from(rate));
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
        }
        let took = t0.elapsed();
        // Until the drive has answered what it will (nothing new for half a second).
        let mut quiet = Instant::now();
        while quiet.elapsed() < Duration::from_millis(500) {
            match m.poll() {
                Some(f) if f.id == tpdo_id => quiet = Instant::now(),
                Some(_) => {}
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        let answered = m.seen.iter().filter(|f| f.id == tpdo_id).count() - before;
        eprintln!("NOTE: {rate} SYNCs at {rate} Hz (sent in {took:?}): {answered} TPDO1 answers");
        if rate == 100 {
            assert!(answered > 0, "no TPDO1 at all at 100 Hz");
        }
    }
    let sw = m.read_u32(NODE, od::STATUSWORD, 0) as u16;
    assert_eq!(state_of(sw), Some(OperationEnabled), "enabled all along: {sw:#06X}");
    m.write(NODE, od::HEARTBEAT_CONSUMER, 1, &(0x7F << 16 | 300u32).to_le_bytes());
    m.send(&CanFrame::fixed(0x77F, [0x05]));

    // The master falls silent: EMCY 0x8130, quick stop, then switch on disabled.
    let emcy_id = 0x80 + u16::from(NODE);
    let f = m.until("EMCY 0x8130 (heartbeat lost)", WAIT, |f| f.id == emcy_id);
    assert_eq!(&f.payload()[..3], &[0x30, 0x81, 0x11], "EMCY {f:?}");
    let deadline = Instant::now() + WAIT;
    loop {
        let sw = m.read_u32(NODE, od::STATUSWORD, 0) as u16;
        if state_of(sw) == Some(SwitchOnDisabled) {
            break;
        }
        assert!(Instant::now() < deadline, "never switch on disabled after the quick stop: {sw:#06X}");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(m.read_u32(NODE, od::ERROR_REGISTER, 0), 0x11, "generic and communication error");
    assert_eq!(m.read_u32(NODE, od::POSITION_ACTUAL, 0) as i32, target, "stopped where it was");

    // SIGUSR1: a reboot, the dictionary at the EDS's defaults, the position kept.
    drive.proc.signal(libc::SIGUSR1);
    m.until("the boot-up of the reboot", WAIT, boot);
    assert_eq!(m.read_u32(NODE, od::TPDO1_MAP, 1), od::TPDO1_ENTRIES[0]);
    assert_eq!(m.read_u32(NODE, od::TPDO1_COMM, 1), tx_cob);
    assert_eq!(m.read_u32(NODE, od::HEARTBEAT_CONSUMER, 1), 0);
    assert_eq!(m.read_u32(NODE, od::POSITION_ACTUAL, 0) as i32, target);
    assert_eq!(state_of(m.read_u32(NODE, od::STATUSWORD, 0) as u16), Some(SwitchOnDisabled));
    let hb = m.until("a heartbeat after the boot-up", WAIT, |f| f.id == 0x700 + u16::from(NODE));
    assert_eq!(hb.payload(), [0x7F], "pre-operational after the boot-up");
}

/// The default (fig11, nodes 1-3) design with the bring-up keys set for drives emulated in
/// Python under TCG: SDO answers within 2 s and a boot-up within 10 s (bounds, not
/// measurements), the identity checked, `extra` lines added to `[drive]`, and the control
/// period `rate_hz` (0x60C2 is written from it).
fn bring_up_config(rate_hz: u32, extra: &str) -> tendon_teleop::config::Config {
    let text = bring_up_text(rate_hz, extra);
    tendon_teleop::config::Config::from_toml_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"))
}

/// [`bring_up_config`]'s TOML text.
pub(crate) fn bring_up_text(rate_hz: u32, extra: &str) -> String {
    let mut text = include_str!("../../config/default.toml").to_string();
    let keys = format!(
        "heartbeat_ms = 100\nsdo_timeout_ms = 2000\nboot_timeout_ms = 10000\nvendor_id = 0xABC\nproduct_code = 0x402\n{extra}"
    );
    for (from, to) in [("rate_hz = 1000", format!("rate_hz = {rate_hz}")), ("heartbeat_ms = 100", keys)] {
        let at = text.find(from).unwrap_or_else(|| panic!("config/default.toml has no {from:?}"));
        text.replace_range(at..at + from.len(), &to);
    }
    text
}

/// The master's bring-up ([`DriveBringUp`], the state machine `serve` runs) of `nodes`
/// side by side on the bus, to their outcomes.
fn bring_up(m: &mut Master, plan: &Plan, nodes: &[u8]) -> Vec<DriveBringUp> {
    let t0 = Instant::now();
    let now = || t0.elapsed().as_nanos() as u64;
    let mut out = Vec::new();
    let mut drives: Vec<DriveBringUp> = nodes.iter().map(|&n| DriveBringUp::new(n)).collect();
    for d in &mut drives {
        d.start(plan, now(), &mut |f| out.push(f));
    }
    let deadline = Instant::now() + 3 * WAIT;
    while drives.iter().any(|d| d.outcome() == Outcome::Working) {
        for f in out.drain(..) {
            m.send(&f);
        }
        match m.bus.try_recv() {
            Ok(Some(f)) => drives.iter_mut().for_each(|d| d.on_frame(&f, plan, now(), &mut |f| out.push(f))),
            Ok(None) => std::thread::sleep(Duration::from_millis(1)),
            Err(e) => panic!("receive on {IFACE}: {e}"),
        }
        drives.iter_mut().for_each(|d| d.poll(plan, now(), &mut |f| out.push(f)));
        assert!(
            Instant::now() < deadline,
            "the bring-ups never ended: {:?}",
            drives.iter().map(|d| d.step()).collect::<Vec<_>>()
        );
    }
    for f in out.drain(..) {
        m.send(&f);
    }
    drives
}

/// The simulated drive's EDS without 0x60C2, in a temporary file: python-canopen's
/// dictionary then has no such object. (Its sections only: python-canopen builds the
/// dictionary from the object sections and does not read the object lists.)
fn eds_without_60c2() -> tempfile::NamedTempFile {
    let text = std::fs::read_to_string(eds()).unwrap();
    let mut kept = String::new();
    let mut skip = false;
    for line in text.lines() {
        if line.starts_with('[') {
            skip = line.to_ascii_uppercase().starts_with("[60C2");
        }
        if !skip {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    assert!(!kept.to_ascii_uppercase().contains("[60C2"));
    let mut f = tempfile::Builder::new().suffix(".eds").tempfile().unwrap();
    std::io::Write::write_all(&mut f, kept.as_bytes()).unwrap();
    f
}

#[test]
fn the_masters_bring_up_brings_up_python_canopen_drives_and_refuses_what_it_must() {
    let Some((_g, mut m, py)) = setup() else { return };
    const START: i32 = 500;
    let nodes = [1u8, 2, 3];
    // Nodes 1-3 on the EDS, node 4 on one without 0x60C2, started together.
    let no_60c2 = eds_without_60c2();
    let starting = Emulator::spawn(&py, &nodes, &eds(), &["--position", &START.to_string()]);
    let lacking = Emulator::spawn(&py, &[4], no_60c2.path(), &[]);
    let (_drives, _lacking) = (starting.ready(), lacking.ready());
    let cfg = bring_up_config(250, "");
    let plan = Plan::of(&cfg);
    assert_eq!(plan.period, (4, -3), "4 ms at 250 Hz");

    // Three drives brought up side by side: every step done, the identity read.
    for d in bring_up(&mut m, &plan, &nodes) {
        let n = d.node();
        assert_eq!(d.outcome(), Outcome::Done, "node {n}");
        let id = d.identity;
        assert_eq!(
            (id.device_type, id.vendor_id, id.product_code, id.revision),
            (0x0002_0192, 0xABC, 0x402, 0x0001_0000)
        );
        assert_eq!(id.name(), DEVICE_NAME);
        assert_eq!(
            state_of(d.statusword),
            Some(cia402::DriveState::SwitchOnDisabled),
            "node {n}: {:#06X}",
            d.statusword
        );
        assert_eq!(d.position, START, "node {n}: where the targets start");
    }

    // What the drives hold now is what the SPEC's bring-up writes.
    for n in nodes {
        let read = |m: &mut Master, i, s| m.read_u32(n, i, s);
        assert_eq!(read(&mut m, od::RPDO1_COMM, 1), 0x200 + u32::from(n), "RPDO1 on, its COB-ID");
        assert_eq!(read(&mut m, od::TPDO1_COMM, 1), 0x180 + u32::from(n), "TPDO1 on, its COB-ID");
        for (comm, map, entries) in
            [(od::RPDO1_COMM, od::RPDO1_MAP, od::RPDO1_ENTRIES), (od::TPDO1_COMM, od::TPDO1_MAP, od::TPDO1_ENTRIES)]
        {
            assert_eq!(read(&mut m, comm, 2), u32::from(od::TRANSMISSION_EVERY_SYNC));
            assert_eq!(read(&mut m, map, 0), 2);
            assert_eq!([read(&mut m, map, 1), read(&mut m, map, 2)], entries);
        }
        assert_eq!(
            (read(&mut m, od::INTERPOLATION_PERIOD, 1), read(&mut m, od::INTERPOLATION_PERIOD, 2) as u8 as i8),
            (4, -3)
        );
        assert_eq!(read(&mut m, od::HEARTBEAT_PRODUCER, 0), 100);
        assert_eq!(read(&mut m, od::HEARTBEAT_CONSUMER, 1), plan.consumer);
        assert_eq!(plan.consumer, 0x007F_012C, "the master 0x7F watched at 3 x 100 ms");
        assert_eq!(read(&mut m, od::MODES_DISPLAY, 0), 8, "CSP");
    }

    // Then the master's cycle, frame by frame: NMT start, the controlword sequence, a target.
    m.send(&cia402::nmt(NmtCommand::Start, 0));
    let mut last_hb = Instant::now() - Duration::from_secs(1);
    let mut cycle = |m: &mut Master, cw: u16, target: i32| -> Vec<(u16, i32)> {
        if last_hb.elapsed() >= Duration::from_millis(100) {
            m.send(&cia402::heartbeat(0x7F, cia402::NmtState::Operational));
            last_hb = Instant::now();
        }
        for n in nodes {
            m.send(&cia402::rpdo1(n, cw, target));
        }
        m.send(&cia402::sync());
        let mut got = vec![None; nodes.len()];
        let deadline = Instant::now() + WAIT;
        while got.iter().any(Option::is_none) {
            if let Some(f) = m.poll() {
                if let Ok(cia402::Message::Tpdo1 { node, statusword, position }) = cia402::decode(&f) {
                    if let Some(i) = nodes.iter().position(|&n| n == node) {
                        got[i] = Some((statusword, position));
                    }
                }
            } else {
                assert!(Instant::now() < deadline, "no TPDO1 of every drive after a SYNC: {got:?}");
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        got.into_iter().map(Option::unwrap).collect()
    };
    use cia402::DriveState::*;
    for (cw, want) in [
        (cia402::CW_SHUTDOWN, ReadyToSwitchOn),
        (cia402::CW_SWITCH_ON, SwitchedOn),
        (cia402::CW_ENABLE_OPERATION, OperationEnabled),
    ] {
        let deadline = Instant::now() + WAIT;
        while !cycle(&mut m, cw, START).iter().all(|&(sw, p)| state_of(sw) == Some(want) && p == START) {
            assert!(Instant::now() < deadline, "controlword {cw:#06X} never gave {want:?} on every drive");
        }
    }
    let target = START + 3000;
    let deadline = Instant::now() + WAIT;
    while !cycle(&mut m, cia402::CW_ENABLE_OPERATION, target).iter().all(|&(sw, p)| {
        assert_eq!(state_of(sw), Some(OperationEnabled));
        p == target
    }) {
        assert!(Instant::now() < deadline, "the drives never reached {target}");
    }

    // Refused, and named: an identity the configuration does not want ...
    let wrong = Plan { vendor_id: Some(0x123), ..plan };
    let d = &bring_up(&mut m, &wrong, &[2])[0];
    let Outcome::Failed(why) = d.outcome() else { panic!("node 2 with another vendor id: {:?}", d.outcome()) };
    assert_eq!(why, Failure::Identity { sub: 1, got: 0xABC, want: 0x123 });
    assert!(why.to_string().contains("vendor id"), "{why}");

    // ... and a drive without an object the master writes, by python-canopen's own abort.
    let d = &bring_up(&mut m, &plan, &[4])[0];
    let Outcome::Failed(why) = d.outcome() else { panic!("a drive without 0x60C2: {:?}", d.outcome()) };
    let Failure::Abort { read: false, abort } = why else { panic!("not an aborted write: {why:?}") };
    assert_eq!((abort.index, abort.code, abort.by_server), (od::INTERPOLATION_PERIOD, 0x0602_0000, true), "{why}");
    assert!(why.to_string().contains("0x60C2:1 (interpolation time period) aborted: object does not exist"), "{why}");

    // With CiA 402 homing: the homing method written (35, not the drive's 37), mode 6 run
    // to statusword bits 12 + 10 (the emulator's method 35 makes the current position 0),
    // then CSP again, the targets starting at the homed position.
    let homing = Plan::of(&bring_up_config(250, "homing = \"cia402\"\nhoming_method = 35\n"));
    let d = &bring_up(&mut m, &homing, &[3])[0];
    assert_eq!(d.outcome(), Outcome::Done);
    assert_eq!(m.read_u32(3, od::HOMING_METHOD, 0), 35);
    assert_eq!(m.read_u32(3, od::MODES_DISPLAY, 0), 8, "CSP after homing");
    assert_eq!(d.position, 0, "node 3 homed where it stood ({})", START + 3000);
    assert_eq!(m.read_u32(3, od::POSITION_ACTUAL, 0), 0);
}
