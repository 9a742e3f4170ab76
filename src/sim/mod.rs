//! The simulated plant: what stands in for the hardware on a bench without
//! drives. [`drive`]: one CiA 402 drive, a CANopen slave ([`DriveSim`]: NMT, SDO, PDOs as
//! mapped, heartbeats, CSP and homing), with its object dictionary in [`od`] and its SDO
//! server in [`sdo_server`];
//! [`rig`]: the drives of a configuration, each on its bus, stepped together ([`SimRig`],
//! [`rig::spawn`]), with fault injection through a [`SimHandle`]; [`catheter`]: the section
//! the drives pull on ([`Catheter`], forward kinematics with slack); [`mock`]: the
//! `mock-drives` process on a real CAN interface; [`plant`]: the imperfect plant
//! (a stiffness error, conduit friction, the shape sensor) and [`PlantStep`], one step of
//! it in lockstep with the controller. [`virtual_rig`] puts it all on a
//! [`VirtualBus`] for the controller.
//!
//! Imports run one way: this module uses `model/`, `can/`, `sync` and `config` only; the
//! controller and the server never appear here. A rig step allocates nothing.

pub mod catheter;
pub mod drive;
pub mod mock;
pub mod od;
pub mod plant;
pub mod rig;
pub mod sdo_server;

pub use catheter::{Catheter, MeasuredReader};
pub use drive::{DriveLimits, DriveSim, Fault, Injected};
pub use rig::{CatheterHook, SimHandle, SimRig};

use crate::can::{CanBus, LoggedBus, MultiBus, NodeControl, VirtualBus};
use crate::config::Config;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::thread::JoinHandle;

/// A simulated plant stepped on the controller's real-time thread right after each cycle,
/// with the cycle's clock [ns since the controller started]: the drives and catheter in
/// lockstep with the controller, so a run is determined by its cycle clock and commands
/// (what `replay` relies on), not by how two threads happened to interleave.
pub type PlantStep = Box<dyn FnMut(u64) + Send>;

/// The simulated rig behind a [`virtual_rig`] bus: its drives and catheter, stepped by the
/// controller in lockstep ([`VirtualRig::plant`]).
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
    rig: Option<SimRig<Box<dyn CanBus>>>,
    period_s: f64,
}

impl VirtualRig {
    /// The drives and catheter as the controller's [`PlantStep`]: after each cycle at `now_ns`
    /// they take the cycle's frames and answer, at simulated time now + 0.4 period, so
    /// every SYNC is answered before the next cycle drains the bus. `None` once taken.
    pub fn plant(&mut self) -> Option<PlantStep> {
        let mut rig = self.rig.take()?;
        let period = self.period_s;
        let mut last: Option<f64> = None;
        Some(Box::new(move |now_ns: u64| {
            let t = now_ns as f64 * 1e-9 + 0.4 * period;
            let dt = last.map_or(period, |l| t - l);
            last = Some(t);
            rig.step(t, dt);
        }))
    }

    /// Run the drives on their own thread against the wall clock instead (a bus without
    /// a controller of this process, e.g. a test's own master); stops when `stop` is set.
    pub fn spawn_free(&mut self, cfg: &Config, stop: Arc<AtomicBool>) -> Option<JoinHandle<()>> {
        let rig = self.rig.take()?;
        Some(rig::spawn_rig(cfg, rig, stop))
    }
}

/// The virtual rig of `cfg`: one [`VirtualBus`] per bus of the design, the simulated drives
/// (each on its tendon's bus) and catheter, and the controller's nodes behind one [`CanBus`]
/// ([`MultiBus`] when there are several; wrapped in a candump `-L` [`LoggedBus`] writing to
/// `log` when given, lines named by `can.interfaces`). Start the controller with
/// [`VirtualRig::plant`] (the controller's [`crate::control::StartOptions::plant`]), or nothing answers.
/// Fails only when the log file cannot be created.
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
    let mut rig = SimRig::new(cfg, multi(buses.iter().map(VirtualBus::node).collect()));
    rig.set_catheter(catheter.into_hook());
    // A drive gone bus-off: the controller's node of its bus reports it once.
    rig.set_bus_off_peers(controls.clone());
    // Boot-up: the drives' first heartbeat, before the controller's first cycle.
    rig.step(0.0, 0.0);
    let sim = rig.handle();
    Ok((
        boxed,
        VirtualRig {
            sim,
            control: controls[0].clone(),
            controls,
            measured,
            bus: buses[0].clone(),
            buses,
            rig: Some(rig),
            period_s: 1.0 / f64::from(cfg.controller.rate_hz.max(1)),
        },
    ))
}
