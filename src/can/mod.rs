//! The CAN layer (SPEC section 7): frames and CiA 402 encoding (pure), the bus trait, the
//! socketcan and virtual buses, and the simulated drives.

pub mod bus;
pub mod cia402;
pub mod drive_sim;
pub mod frame;
pub mod sim;
pub mod virtual_bus;

pub use bus::{BusError, CanBus, LoggedBus};
pub use drive_sim::{DriveLimits, DriveSim, Fault};
pub use frame::{CanFrame, CandumpError, CandumpLine, FrameError};
pub use sim::{CatheterHook, SimBench, SimHandle};
pub use virtual_bus::{NodeControl, VirtualBus, VirtualNode};
