//! The simulated plant: what stands in for the hardware on a bench without
//! drives. [`drive`]: one CiA 402 drive in cyclic synchronous position mode ([`DriveSim`]);
//! [`rig`]: the drives of a configuration, each on its bus, stepped together ([`SimRig`],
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

use crate::can::{CanBus, LoggedBus, MultiBus, NodeControl, VirtualBus};
use crate::config::Config;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

/// The simulated rig behind a [`virtual_rig`] bus; dropping it stops the simulated drives.
pub struct VirtualRig {
    /// Fault injection into the simulated drives, and their positions.
    pub sim: SimHandle,
    /// Fault injection into the controller's own node on bus 0 (e.g. `fail_send`).
    pub control: NodeControl,
    /// The same for the controller's node on each bus, bus 0 first.
    pub controls: Vec<NodeControl>,
    /// The simulated catheter's measurements.
    pub measured: MeasuredReader,
    /// Bus 0: attach more nodes (a sniffer) before starting the controller.
    pub bus: VirtualBus,
    /// Every bus, bus 0 first (one per `can.interfaces` entry).
    pub buses: Vec<VirtualBus>,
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

/// The virtual rig of `cfg`: one [`VirtualBus`] per bus of the design, the simulated drives
/// (each on its tendon's bus) and catheter on their own thread, and the controller's nodes
/// behind one [`CanBus`] ([`MultiBus`] when there are several; wrapped in a candump `-L`
/// [`LoggedBus`] writing to `log` when given, lines named by `can.interfaces`). Fails only
/// when the log file cannot be created.
pub fn virtual_rig(cfg: &Config, log: Option<&Path>) -> std::io::Result<(Box<dyn CanBus>, VirtualRig)> {
    let buses: Vec<VirtualBus> = (0..cfg.can.n_buses()).map(|_| VirtualBus::new()).collect();
    // The controller's nodes first, so they hear the drives' boot-up.
    let nodes: Vec<_> = buses.iter().map(VirtualBus::node).collect();
    let controls: Vec<NodeControl> = nodes.iter().map(|n| n.control()).collect();
    let routes = cfg.node_buses();
    let multi = |nodes: Vec<crate::can::VirtualNode>| -> Box<dyn CanBus> {
        let mut nodes = nodes;
        if nodes.len() == 1 {
            return Box::new(nodes.pop().expect("one bus"));
        }
        let boxed: Vec<Box<dyn CanBus>> = nodes.into_iter().map(|n| Box::new(n) as Box<dyn CanBus>).collect();
        Box::new(MultiBus::new(boxed, &routes))
    };
    let controller = multi(nodes);
    let boxed: Box<dyn CanBus> = match log {
        Some(p) => Box::new(LoggedBus::create(controller, p, &cfg.can.names())?),
        None => controller,
    };
    let (catheter, measured) = Catheter::new(cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let drives = multi(buses.iter().map(VirtualBus::node).collect());
    let (thread, sim) = rig::spawn_with(cfg, drives, stop.clone(), Some(catheter.into_hook()));
    Ok((
        boxed,
        VirtualRig {
            sim,
            control: controls[0].clone(),
            controls,
            measured,
            bus: buses[0].clone(),
            buses,
            stop,
            thread: Some(thread),
        },
    ))
}
