//! The simulated rig: one [`DriveSim`] per tendon (node ids from the configuration) on
//! one bus handle, all stepped from one thread, plus the hook where the simulated
//! catheter plugs in. Over a [`MultiBus`](crate::can::MultiBus) each drive is on its
//! tendon's `bus`: it hears only that bus's frames and answers on it.
//!
//! [`SimRig::step`] is pure apart from the bus (the caller gives the time), so tests
//! drive it exactly; [`spawn`] runs it on its own thread against the wall clock. A
//! [`SimHandle`] injects faults and reads positions from any thread through atomics.
//! A drive that goes bus-off through its handle makes the controller's node of its bus
//! report [`BusError::BusOff`] once, where the rig knows that node
//! ([`SimRig::set_bus_off_peers`]: the virtual rig). A step allocates nothing.

use super::drive::{DriveLimits, DriveSim, Fault};
use crate::can::{BusError, CanBus, NodeControl};
use crate::config::{Config, MAX_TENDONS};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU32, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Where the simulated catheter plugs in (drive counts -> tendon displacements -> forward
/// kinematics, written with the mechanics model elsewhere): called after every step with
/// every drive's motor (encoder) position \[counts\], in tendon order, and the step's time
/// \[s\]. It is the position actual until a homing moves the drive's zero.
pub type CatheterHook = Box<dyn FnMut(&[i32], f64) + Send>;

/// Most frames one step takes from the bus (the rest wait for the next step).
const MAX_FRAMES_PER_STEP: usize = 1024;

// Fault commands in a drive's command cell (low byte), the EMCY code or the object index
// in bits 16..32.
const CMD_NONE: u32 = 0;
const CMD_SILENT: u32 = 1;
const CMD_FOLLOWING_ERROR: u32 = 2;
const CMD_CLEAR: u32 = 3;
const CMD_EMCY: u32 = 4;
const CMD_REBOOT: u32 = 5;
const CMD_NMT_PRE_OPERATIONAL: u32 = 6;
const CMD_SDO_ABORT: u32 = 7;
const CMD_BUS_OFF: u32 = 8;
const CMD_CLEAR_EMCY: u32 = 9;

struct Shared {
    nodes: Vec<u8>,
    commands: Vec<AtomicU32>,
    positions: Vec<AtomicI32>,
    statuswords: Vec<AtomicU32>,
    steps: AtomicU64,
    tx_errors: AtomicU64,
    rx_errors: AtomicU64,
}

/// A thread-safe handle to the rig: inject faults, read positions and statuswords.
///
/// Each drive has one command slot, applied at the next step: a second `inject` / `clear`
/// to the same drive before that step replaces the first.
#[derive(Clone)]
pub struct SimHandle {
    shared: Arc<Shared>,
}

impl SimHandle {
    /// Node ids of the simulated drives, in tendon order.
    pub fn nodes(&self) -> &[u8] {
        &self.shared.nodes
    }

    fn slot(&self, node: u8) -> Option<usize> {
        self.shared.nodes.iter().position(|&n| n == node)
    }

    /// Inject `fault` into drive `node` at the next step; false if no drive has that node id.
    pub fn inject(&self, node: u8, fault: Fault) -> bool {
        let cmd = match fault {
            Fault::Silent => CMD_SILENT,
            Fault::FollowingError => CMD_FOLLOWING_ERROR,
            Fault::Emcy(code) => CMD_EMCY | u32::from(code) << 16,
            Fault::Reboot => CMD_REBOOT,
            Fault::NmtPreOperational => CMD_NMT_PRE_OPERATIONAL,
            Fault::SdoAbort(index) => CMD_SDO_ABORT | u32::from(index) << 16,
            Fault::BusOff => CMD_BUS_OFF,
        };
        self.command(node, cmd)
    }

    /// Clear drive `node`'s injected faults (all but bus-off) at the next step; false if no
    /// drive has that node id.
    pub fn clear(&self, node: u8) -> bool {
        self.command(node, CMD_CLEAR)
    }

    /// Clear only the cause of drive `node`'s injected EMCY at the next step; false if no
    /// drive has that node id.
    pub fn clear_emcy(&self, node: u8) -> bool {
        self.command(node, CMD_CLEAR_EMCY)
    }

    fn command(&self, node: u8, cmd: u32) -> bool {
        match self.slot(node) {
            Some(i) => {
                self.shared.commands[i].store(cmd, Ordering::Release);
                true
            }
            None => false,
        }
    }

    /// Position actual (0x6064) of drive `node` after the latest step \[counts\].
    pub fn position(&self, node: u8) -> Option<i32> {
        self.slot(node).map(|i| self.shared.positions[i].load(Ordering::Acquire))
    }

    /// Statusword of drive `node` after the latest step.
    pub fn statusword(&self, node: u8) -> Option<u16> {
        self.slot(node).map(|i| self.shared.statuswords[i].load(Ordering::Acquire) as u16)
    }

    /// Steps run so far.
    pub fn steps(&self) -> u64 {
        self.shared.steps.load(Ordering::Acquire)
    }

    /// Frames the rig failed to send (bus errors).
    pub fn tx_errors(&self) -> u64 {
        self.shared.tx_errors.load(Ordering::Relaxed)
    }

    /// Receive calls that returned a bus error.
    pub fn rx_errors(&self) -> u64 {
        self.shared.rx_errors.load(Ordering::Relaxed)
    }
}

/// The simulated drives of a configuration on one bus handle.
pub struct SimRig<B: CanBus> {
    drives: Vec<DriveSim>,
    /// Each drive's bus (all 0 when the handle is one bus).
    drive_bus: [u8; MAX_TENDONS],
    bus: B,
    shared: Arc<Shared>,
    catheter: Option<CatheterHook>,
    positions: [i32; MAX_TENDONS],
    /// The controller's node on each bus, bus 0 first (empty: none known).
    peers: Vec<NodeControl>,
}

impl<B: CanBus> SimRig<B> {
    /// One drive per tendon of `config` (node id, `[drive]` limits, starting at its homing offset).
    pub fn new(config: &Config, bus: B) -> Self {
        let limits = DriveLimits::from(&config.drive);
        let drives: Vec<DriveSim> = config
            .manipulator
            .tendons
            .iter()
            .enumerate()
            .take(MAX_TENDONS)
            .map(|(i, t)| DriveSim::new(t.node_id, limits).with_position(config.drive_params(i).homing_offset))
            .collect();
        let n = drives.len();
        let shared = Arc::new(Shared {
            nodes: drives.iter().map(DriveSim::node).collect(),
            commands: (0..n).map(|_| AtomicU32::new(CMD_NONE)).collect(),
            positions: drives.iter().map(|d| AtomicI32::new(d.position())).collect(),
            statuswords: drives.iter().map(|d| AtomicU32::new(u32::from(d.statusword()))).collect(),
            steps: AtomicU64::new(0),
            tx_errors: AtomicU64::new(0),
            rx_errors: AtomicU64::new(0),
        });
        let mut drive_bus = [0u8; MAX_TENDONS];
        if bus.bus_count() > 1 {
            for (i, b) in drive_bus.iter_mut().enumerate().take(n) {
                *b = config.bus_of(i).min(bus.bus_count() - 1) as u8;
            }
        }
        SimRig { drives, drive_bus, bus, shared, catheter: None, positions: [0; MAX_TENDONS], peers: Vec::new() }
    }

    /// The controller's node on each bus, bus 0 first: a drive injected with
    /// [`Fault::BusOff`] through the [`SimHandle`] makes its bus's node fail its next
    /// receive with [`BusError::BusOff`] (the controller sees the bus-off once).
    pub fn set_bus_off_peers(&mut self, peers: Vec<NodeControl>) {
        self.peers = peers;
    }

    /// Plug in the simulated catheter (see [`CatheterHook`]).
    pub fn set_catheter(&mut self, hook: CatheterHook) {
        self.catheter = Some(hook);
    }

    /// A handle for fault injection and read-out from other threads.
    pub fn handle(&self) -> SimHandle {
        SimHandle { shared: self.shared.clone() }
    }

    /// The drives, in tendon order.
    pub fn drives(&self) -> &[DriveSim] {
        &self.drives
    }

    /// The drives, mutably (e.g. to inject a fault directly).
    pub fn drives_mut(&mut self) -> &mut [DriveSim] {
        &mut self.drives
    }

    /// The bus handle.
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    /// One step at simulated time `now_s` \[s\], `dt` \[s\] after the previous: apply injected
    /// faults, hand every waiting frame to every drive, tick every drive, publish positions,
    /// call the catheter hook. A frame reaches only the drives on the bus it came from.
    pub fn step(&mut self, now_s: f64, dt: f64) {
        let SimRig { drives, drive_bus, bus, shared, catheter, positions, peers } = self;
        for (i, (d, cell)) in drives.iter_mut().zip(&shared.commands).enumerate() {
            let cmd = cell.swap(CMD_NONE, Ordering::AcqRel);
            let arg = (cmd >> 16) as u16;
            match cmd & 0xFF {
                CMD_SILENT => d.inject(Fault::Silent),
                CMD_FOLLOWING_ERROR => d.inject(Fault::FollowingError),
                CMD_EMCY => d.inject(Fault::Emcy(arg)),
                CMD_CLEAR => d.clear_fault(),
                CMD_CLEAR_EMCY => d.clear_emcy(),
                CMD_REBOOT => d.inject(Fault::Reboot),
                CMD_NMT_PRE_OPERATIONAL => d.inject(Fault::NmtPreOperational),
                CMD_SDO_ABORT => d.inject(Fault::SdoAbort(arg)),
                CMD_BUS_OFF => {
                    if !d.injected().bus_off {
                        if let Some(p) = peers.get(usize::from(drive_bus[i])) {
                            p.fail_next_recv(BusError::BusOff);
                        }
                    }
                    d.inject(Fault::BusOff);
                }
                _ => {}
            }
        }
        let tx_errors = &shared.tx_errors;
        for _ in 0..MAX_FRAMES_PER_STEP {
            let (on, f) = match bus.try_recv_on() {
                Ok(Some(x)) => x,
                Ok(None) => break,
                Err(_) => {
                    shared.rx_errors.fetch_add(1, Ordering::Relaxed);
                    break;
                }
            };
            for (d, &b) in drives.iter_mut().zip(drive_bus.iter()) {
                if usize::from(b) != on {
                    continue;
                }
                d.on_frame(&f, now_s, &mut |o| {
                    if bus.send_on(on, &o).is_err() {
                        tx_errors.fetch_add(1, Ordering::Relaxed);
                    }
                });
            }
        }
        for (i, d) in drives.iter_mut().enumerate() {
            let b = usize::from(drive_bus[i]);
            d.tick(now_s, dt, &mut |o| {
                if bus.send_on(b, &o).is_err() {
                    tx_errors.fetch_add(1, Ordering::Relaxed);
                }
            });
            positions[i] = d.encoder();
            shared.positions[i].store(d.position(), Ordering::Release);
            shared.statuswords[i].store(u32::from(d.statusword()), Ordering::Release);
        }
        shared.steps.fetch_add(1, Ordering::Release);
        if let Some(hook) = catheter {
            hook(&positions[..drives.len()], now_s);
        }
    }
}

/// Step rate of the rig thread \[Hz\]: twice the control rate, so every SYNC is answered
/// within half a control period.
pub fn sim_rate_hz(config: &Config) -> f64 {
    (2.0 * f64::from(config.controller.rate_hz)).clamp(100.0, 40_000.0)
}

/// Run the rig of `config` on `bus` in its own thread until `stop` is set.
pub fn spawn(config: &Config, bus: impl CanBus + 'static, stop: Arc<AtomicBool>) -> (JoinHandle<()>, SimHandle) {
    spawn_with(config, bus, stop, None)
}

/// [`spawn`] with the simulated catheter plugged in.
pub fn spawn_with(
    config: &Config,
    bus: impl CanBus + 'static,
    stop: Arc<AtomicBool>,
    catheter: Option<CatheterHook>,
) -> (JoinHandle<()>, SimHandle) {
    let mut rig = SimRig::new(config, bus);
    if let Some(h) = catheter {
        rig.set_catheter(h);
    }
    let handle = rig.handle();
    (spawn_rig(config, rig, stop), handle)
}

/// Run `rig` on its own thread against the wall clock at [`sim_rate_hz`] until `stop` is set.
pub fn spawn_rig<B: CanBus + 'static>(config: &Config, mut rig: SimRig<B>, stop: Arc<AtomicBool>) -> JoinHandle<()> {
    let period = Duration::from_secs_f64(1.0 / sim_rate_hz(config));
    std::thread::Builder::new()
        .name("can-sim".into())
        .spawn(move || {
            // The simulated drives stand in for hardware that no other process can starve:
            // run them under SCHED_FIFO (below the control thread's 50) where permitted, so a
            // loaded machine does not fake a lost heartbeat. Without permission, run on.
            // SAFETY: sched_setscheduler on the calling thread with a valid sched_param.
            unsafe {
                let p = libc::sched_param { sched_priority: 40 };
                let _ = libc::sched_setscheduler(0, libc::SCHED_FIFO, &p);
            }
            let start = Instant::now();
            let mut next = start;
            let mut last = 0.0;
            while !stop.load(Ordering::Acquire) {
                next += period;
                let now = Instant::now();
                if next > now {
                    std::thread::sleep(next - now);
                } else if now - next > 20 * period {
                    next = now; // far behind (suspended): do not try to catch up
                }
                let t = start.elapsed().as_secs_f64();
                rig.step(t, t - last);
                last = t;
            }
        })
        .expect("spawn the simulated drives' thread")
}
