//! `mock-drives`: the simulated drives and catheter of a configuration
//! ([`SimRig`](super::SimRig) with the [`Catheter`] hook) as their own process on a
//! real CAN interface, until SIGINT or SIGTERM.
//!
//! Fault injection, as on the virtual bus:
//! - `SIGUSR1` toggles every drive silent (no heartbeat, TPDO or SDO answer) and back;
//! - `SIGUSR2` raises an EMCY ([`MOCK_EMCY_CODE`]) on the first drive;
//! - [`TimedFault`]s (`--fault NODE:KIND@SECONDS`) inject at a time after start; KIND is
//!   `silent`, `emcy`, `following`, `reboot`, `nmt_preop`, `busoff` or
//!   `sdo_abort:0xINDEX` (`2:sdo_abort:0x60C2@0`).
//!
//! An EMCY is transient: the drive sends it and enters fault, and the injected cause is
//! cleared two rig steps later, so an operator reset recovers the drive. `silent` lasts
//! until a `SIGUSR1` toggles the drives back; `following` (the motor stalls, so the
//! following error trips once the target moves) and `sdo_abort` (every SDO access to the
//! index is aborted with 0x08000020) last for the life of the process, as `busoff` does
//! (the drive neither sends nor receives). `reboot` (a node reset, as on power loss: boot-up
//! again, switch on disabled, the encoder position kept) and `nmt_preop` (the drive enters
//! pre-operational by itself) happen once. On the virtual bus, `busoff` also makes the
//! controller's node of the drive's bus report bus-off once.
//!
//! The signal handlers only set atomics; the main thread polls them every few
//! milliseconds and talks to the rig thread through its [`SimHandle`].

use super::catheter::Catheter;
use super::drive::Fault;
use super::rig::{self, SimHandle};
use crate::can::BusError;
use crate::can::{CanBus, MultiBus, SocketCanBus};
use crate::config::Config;
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// EMCY error code of `SIGUSR2` and `--fault N:emcy@T`: 0x2310, continuous over-current.
pub const MOCK_EMCY_CODE: u16 = 0x2310;

/// What a [`TimedFault`] injects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// `silent`: the drive falls silent.
    Silent,
    /// `emcy`: the drive sends EMCY [`MOCK_EMCY_CODE`] and enters fault (transient cause).
    Emcy,
    /// `following`: the motor stalls: the following error trips once the target moves.
    Following,
    /// `reboot`: the drive resets as on power loss (node reset, boot-up, encoder kept).
    Reboot,
    /// `nmt_preop`: the drive enters pre-operational by itself.
    NmtPreop,
    /// `sdo_abort:0xINDEX`: every SDO access to the index is aborted with 0x08000020.
    SdoAbort(u16),
    /// `busoff`: the drive's CAN controller goes bus-off for the rest of the run.
    BusOff,
}

impl FaultKind {
    /// The drive's fault.
    pub fn fault(self) -> Fault {
        match self {
            FaultKind::Silent => Fault::Silent,
            FaultKind::Emcy => Fault::Emcy(MOCK_EMCY_CODE),
            FaultKind::Following => Fault::FollowingError,
            FaultKind::Reboot => Fault::Reboot,
            FaultKind::NmtPreop => Fault::NmtPreOperational,
            FaultKind::SdoAbort(index) => Fault::SdoAbort(index),
            FaultKind::BusOff => Fault::BusOff,
        }
    }
}

/// `NODE:KIND@SECONDS`: inject `kind` into drive `node` `at_s` seconds after start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedFault {
    /// The drive's node id.
    pub node: u8,
    /// What goes wrong.
    pub kind: FaultKind,
    /// When, after the start \[s\].
    pub at_s: f64,
}

impl FromStr for TimedFault {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "{s:?}: expected NODE:KIND@SECONDS, KIND silent, emcy, following, reboot, nmt_preop, busoff \
                 or sdo_abort:0xINDEX (e.g. 2:silent@1.5, 2:sdo_abort:0x60C2@0)"
            )
        };
        let (node, rest) = s.split_once(':').ok_or_else(bad)?;
        let (kind, at) = rest.rsplit_once('@').ok_or_else(bad)?;
        let node: u8 = node.trim().parse().map_err(|_| bad())?;
        if !(1..=127).contains(&node) {
            return Err(format!("{s:?}: node id must be 1..=127"));
        }
        let kind = match kind.trim() {
            "silent" => FaultKind::Silent,
            "emcy" => FaultKind::Emcy,
            "following" | "following-error" | "following_error" => FaultKind::Following,
            "reboot" => FaultKind::Reboot,
            "nmt_preop" => FaultKind::NmtPreop,
            "busoff" => FaultKind::BusOff,
            k => match k.strip_prefix("sdo_abort:") {
                Some(index) => {
                    let hex = index.trim().strip_prefix("0x").or_else(|| index.trim().strip_prefix("0X"));
                    match hex.map(|h| (h.len(), u16::from_str_radix(h, 16))) {
                        Some((1..=4, Ok(i))) => FaultKind::SdoAbort(i),
                        _ => {
                            return Err(format!(
                                "{s:?}: sdo_abort needs an object index 0x0000..0xFFFF (e.g. 2:sdo_abort:0x60C2@0)"
                            ));
                        }
                    }
                }
                None => return Err(bad()),
            },
        };
        let at_s: f64 = at.trim().parse().map_err(|_| bad())?;
        if !(at_s.is_finite() && at_s >= 0.0) {
            return Err(format!("{s:?}: the time must be a number of seconds >= 0"));
        }
        Ok(TimedFault { node, kind, at_s })
    }
}

/// Why `mock-drives` cannot run.
#[derive(Debug, thiserror::Error)]
pub enum MockError {
    /// The interface cannot be opened.
    #[error("cannot open SocketCAN interface {iface}: {err}")]
    Open {
        /// The interface's name.
        iface: String,
        /// Why it could not be opened.
        err: BusError,
    },
    /// A `--fault` names a node no drive of the configuration has.
    #[error("--fault: no drive has node id {0} (nodes {1})")]
    NoSuchNode(u8, String),
    /// The signal handlers cannot be installed.
    #[error("cannot install the signal handlers: {0}")]
    Signal(std::io::Error),
}

static STOP: AtomicBool = AtomicBool::new(false);
static USR1: AtomicU32 = AtomicU32::new(0);
static USR2: AtomicU32 = AtomicU32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    // Async-signal-safe: atomics only.
    match sig {
        libc::SIGUSR1 => {
            USR1.fetch_add(1, Ordering::Relaxed);
        }
        libc::SIGUSR2 => {
            USR2.fetch_add(1, Ordering::Relaxed);
        }
        _ => STOP.store(true, Ordering::Relaxed),
    }
}

fn install_handlers() -> std::io::Result<()> {
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGUSR1, libc::SIGUSR2] {
        // SAFETY: a zeroed sigaction is valid (empty mask, no flags); the handler only
        // touches atomics, which is async-signal-safe.
        let rc = unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            sa.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut())
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// `node ids` as `1,2,3`.
fn node_list(nodes: &[u8]) -> String {
    nodes.iter().map(u8::to_string).collect::<Vec<_>>().join(",")
}

/// Run the simulated drives and catheter of `cfg` on SocketCAN interfaces `ifaces` (one
/// per bus, bus 0 first; each drive on its tendon's bus) until SIGINT or SIGTERM, with
/// `faults` injected at their times; says on stderr when ready.
pub fn run(cfg: &Config, ifaces: &[String], faults: &[TimedFault]) -> Result<(), MockError> {
    let nodes: Vec<u8> = cfg.manipulator.tendons.iter().map(|t| t.node_id).collect();
    FaultSchedule::new(faults, &nodes)?;
    let mut buses: Vec<Box<dyn CanBus>> = Vec::with_capacity(ifaces.len());
    for iface in ifaces {
        let bus = SocketCanBus::open(iface).map_err(|err| MockError::Open { iface: iface.clone(), err })?;
        buses.push(Box::new(bus));
    }
    let bus: Box<dyn CanBus> = if buses.len() == 1 {
        buses.pop().expect("one bus")
    } else {
        Box::new(MultiBus::new(buses, &cfg.node_buses()))
    };
    install_handlers().map_err(MockError::Signal)?;
    let (catheter, _measured) = Catheter::new(cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let (join, handle) = rig::spawn_with(cfg, bus, stop.clone(), Some(catheter.into_hook()));
    let nodes = handle.nodes().to_vec();
    for (b, iface) in ifaces.iter().enumerate() {
        let on: Vec<u8> = (0..nodes.len()).filter(|&i| cfg.bus_of(i) == b).map(|i| nodes[i]).collect();
        eprintln!("mock-drives: {} drives on {iface} (nodes {})", on.len(), node_list(&on));
    }

    let mut schedule = FaultSchedule::new(faults, &nodes)?;
    let (mut usr1_seen, mut usr2_seen) = (0u32, 0u32);
    let mut all_silent = false;
    while !STOP.load(Ordering::Relaxed) {
        std::thread::sleep(POLL);
        schedule.poll(&handle);
        let usr1 = USR1.load(Ordering::Relaxed);
        while usr1_seen != usr1 {
            usr1_seen = usr1_seen.wrapping_add(1);
            all_silent = !all_silent;
            for &n in &nodes {
                if all_silent {
                    handle.inject(n, Fault::Silent);
                } else {
                    handle.clear(n);
                }
            }
            eprintln!("mock-drives: SIGUSR1: every drive {}", if all_silent { "silent" } else { "back" });
        }
        let usr2 = USR2.load(Ordering::Relaxed);
        if usr2_seen != usr2 {
            usr2_seen = usr2;
            if let Some(&n) = nodes.first() {
                schedule.inject(&handle, n, FaultKind::Emcy);
            }
        }
    }
    stop.store(true, Ordering::Release);
    let _ = join.join();
    eprintln!("mock-drives: stopped");
    Ok(())
}

/// How often a [`FaultSchedule`] is polled.
const POLL: Duration = Duration::from_millis(5);

/// Timed fault injection into a rig through its [`SimHandle`]: the `--fault` flags of
/// `mock-drives`, and of `serve` and `play` on the virtual bus. An EMCY's cause clears two
/// rig steps after it was applied, so a reset recovers the drive. A drive takes one command
/// a rig step: a second one for the same drive waits for the step after (so two faults at
/// the same time both happen, in the order given).
pub struct FaultSchedule {
    pending: std::collections::VecDeque<TimedFault>,
    clears: Vec<(u8, u64)>,
    /// The rig step at which each node was last sent a command.
    sent: Vec<(u8, u64)>,
    start: Instant,
}

impl FaultSchedule {
    /// The schedule of `faults`, from now; an error names a fault whose node is not in `nodes`.
    pub fn new(faults: &[TimedFault], nodes: &[u8]) -> Result<FaultSchedule, MockError> {
        if let Some(f) = faults.iter().find(|f| !nodes.contains(&f.node)) {
            return Err(MockError::NoSuchNode(f.node, node_list(nodes)));
        }
        let mut pending: Vec<TimedFault> = faults.to_vec();
        pending.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Ok(FaultSchedule { pending: pending.into(), clears: Vec::new(), sent: Vec::new(), start: Instant::now() })
    }

    /// True when drive `node` has a command the rig has not stepped past.
    fn waiting(&self, handle: &SimHandle, node: u8) -> bool {
        let steps = handle.steps();
        self.sent.iter().any(|&(n, at)| n == node && at == steps)
    }

    fn sent_now(&mut self, handle: &SimHandle, node: u8) {
        let steps = handle.steps();
        self.sent.retain(|&(n, _)| n != node);
        self.sent.push((node, steps));
    }

    /// Inject `kind` into drive `node` now (replacing a command the rig has not taken yet).
    pub fn inject(&mut self, handle: &SimHandle, node: u8, kind: FaultKind) {
        handle.inject(node, kind.fault());
        self.sent_now(handle, node);
        if kind == FaultKind::Emcy {
            // Applied and ticked at the next step; cleared at the one after.
            self.clears.retain(|&(n, _)| n != node);
            self.clears.push((node, handle.steps() + 2));
        }
        tracing::warn!("fault injected: node {node}: {kind:?} at {:.3} s", self.start.elapsed().as_secs_f64());
    }

    /// Inject the faults that are due and clear the EMCY causes the rig has stepped past;
    /// a drive with a command not yet taken waits for the next poll.
    pub fn poll(&mut self, handle: &SimHandle) {
        let t = self.start.elapsed().as_secs_f64();
        while let Some(&f) = self.pending.front().filter(|f| f.at_s <= t) {
            if self.waiting(handle, f.node) {
                break;
            }
            self.pending.pop_front();
            self.inject(handle, f.node, f.kind);
        }
        let steps = handle.steps();
        let mut i = 0;
        while i < self.clears.len() {
            let (n, at) = self.clears[i];
            if steps >= at && !self.waiting(handle, n) {
                handle.clear_emcy(n);
                self.sent_now(handle, n);
                self.clears.swap_remove(i);
            } else {
                i += 1;
            }
        }
    }

    /// Whether nothing is left to inject or clear.
    pub fn done(&self) -> bool {
        self.pending.is_empty() && self.clears.is_empty()
    }

    /// Run the schedule on its own thread against `handle` until it is done or `stop` is set.
    pub fn spawn(mut self, handle: SimHandle, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
        std::thread::Builder::new()
            .name("fault-schedule".into())
            .spawn(move || {
                while !self.done() && !stop.load(Ordering::Acquire) {
                    std::thread::sleep(POLL);
                    self.poll(&handle);
                }
            })
            .expect("spawn the fault schedule's thread")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timed_faults_parse() {
        assert_eq!(
            "2:silent@1.5".parse::<TimedFault>(),
            Ok(TimedFault { node: 2, kind: FaultKind::Silent, at_s: 1.5 })
        );
        assert_eq!("1:emcy@2".parse::<TimedFault>(), Ok(TimedFault { node: 1, kind: FaultKind::Emcy, at_s: 2.0 }));
        assert_eq!(
            "3:following@0.5".parse::<TimedFault>(),
            Ok(TimedFault { node: 3, kind: FaultKind::Following, at_s: 0.5 })
        );
        for (s, kind) in [
            ("2:reboot@0", FaultKind::Reboot),
            ("2:nmt_preop@0", FaultKind::NmtPreop),
            ("2:busoff@0", FaultKind::BusOff),
            ("2:sdo_abort:0x60C2@0", FaultKind::SdoAbort(0x60C2)),
            ("2:sdo_abort:0X1a00@0", FaultKind::SdoAbort(0x1A00)),
        ] {
            assert_eq!(s.parse::<TimedFault>(), Ok(TimedFault { node: 2, kind, at_s: 0.0 }), "{s}");
        }
        for bad in [
            "",
            "2",
            "2:silent",
            "x:silent@1",
            "0:silent@1",
            "128:emcy@1",
            "2:melt@1",
            "2:emcy@-1",
            "2:emcy@nan",
            "2:sdo_abort@0",
            "2:sdo_abort:60C2@0",
            "2:sdo_abort:0x@0",
            "2:sdo_abort:0x10000@0",
            "2:sdo_abort:0xZZ@0",
            "2:reboot:0x1@0",
        ] {
            let e = bad.parse::<TimedFault>().expect_err(bad);
            assert!(!e.contains('\n'), "one line: {e}");
        }
    }
}
