//! The simulated plant: what stands in for the hardware on a bench without
//! drives. [`drive`]: one CiA 402 drive in cyclic synchronous position mode ([`DriveSim`]);
//! [`rig`]: the drives of a configuration on one bus, stepped together ([`SimRig`],
//! [`rig::spawn`]), with fault injection through a [`SimHandle`]; [`catheter`]: the section
//! the drives pull on ([`Catheter`], forward kinematics with slack); [`mock`]: the
//! `mock-drives` process on a real CAN interface. [`virtual_rig`] puts it all on a
//! [`VirtualBus`] for the controller.
//!
//! Imports run one way: this module uses `model/`, `can/`, `sync` and `config` only; the
//! controller and the server never appear here. A rig step allocates nothing.

pub mod catheter;
pub mod drive;
pub mod mock;
pub mod rig;

pub use catheter::{Catheter, MeasuredReader};
pub use drive::{DriveLimits, DriveSim, Fault};
pub use rig::{CatheterHook, SimHandle, SimRig};

use crate::can::{CanBus, LoggedBus, NodeControl, VirtualBus};
use crate::config::Config;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

/// The simulated rig behind a [`virtual_rig`] bus; dropping it stops the simulated drives.
pub struct VirtualRig {
    /// Fault injection into the simulated drives, and their positions.
    pub sim: SimHandle,
    /// Fault injection into the controller's own bus node (e.g. `fail_send`).
    pub control: NodeControl,
    /// The simulated catheter's measurements.
    pub measured: MeasuredReader,
    /// The bus itself: attach more nodes (a sniffer) before starting the controller.
    pub bus: VirtualBus,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for VirtualRig {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The virtual rig of `cfg`: a [`VirtualBus`] with the simulated drives and catheter on
/// their own thread, and the controller's node (wrapped in a candump `-L` [`LoggedBus`]
/// writing to `log` when given). Fails only when the log file cannot be created.
pub fn virtual_rig(cfg: &Config, log: Option<&Path>) -> std::io::Result<(Box<dyn CanBus>, VirtualRig)> {
    let bus = VirtualBus::new();
    // The controller's node first, so it hears the drives' boot-up.
    let node = bus.node();
    let control = node.control();
    let boxed: Box<dyn CanBus> = match log {
        Some(p) => Box::new(LoggedBus::create(node, p, "vcan0")?),
        None => Box::new(node),
    };
    let (catheter, measured) = Catheter::new(cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let (thread, sim) = rig::spawn_with(cfg, bus.node(), stop.clone(), Some(catheter.into_hook()));
    Ok((boxed, VirtualRig { sim, control, measured, bus, stop, thread: Some(thread) }))
}
