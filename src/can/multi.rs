//! [`MultiBus`]: several CAN buses behind one [`CanBus`], for a design whose drives are
//! spread over several interfaces (`can.interfaces`, a tendon's `bus`).
//!
//! Sending routes by the CANopen identifier: a frame that speaks to one node (RPDO, SDO,
//! NMT for one node; a drive's own TPDO, SDO answer, heartbeat and EMCY) goes to the bus
//! that node is on; a frame for everyone (SYNC, TIME, NMT to all nodes) goes to every bus,
//! so each bus gets its own SYNC every cycle. Receiving takes the buses in turn, starting
//! one further each call, so a busy bus cannot starve the others.
//!
//! Real-time: the buses and the route table are fixed when it is built; `send` and
//! `try_recv` only index and call the buses, no allocation.

use super::bus::{BusError, CanBus, buses_of};
use super::frame::CanFrame;

/// Most buses one [`MultiBus`] spans (a bit each in [`CanBus::route`]'s mask).
pub const MAX_BUSES: usize = 8;

/// Several buses, routed by node id.
pub struct MultiBus {
    buses: Vec<Box<dyn CanBus>>,
    /// Bus index of each node id 0..=127 (nodes not listed: bus 0).
    route: [u8; 128],
    /// The nodes listed, a bit each.
    listed: u128,
    next: usize,
}

impl MultiBus {
    /// `buses` (1 to [`MAX_BUSES`]), node `n` on bus `bus_of[n]` for each `(node, bus)`
    /// in `nodes`. Panics on no buses, too many, or a bus index past the last: the
    /// configuration's validation refuses those first.
    pub fn new(buses: Vec<Box<dyn CanBus>>, nodes: &[(u8, usize)]) -> MultiBus {
        assert!((1..=MAX_BUSES).contains(&buses.len()), "1 to {MAX_BUSES} buses");
        let mut route = [0u8; 128];
        let mut listed = 0u128;
        for &(node, bus) in nodes {
            assert!(bus < buses.len(), "node {node} on bus {bus}, past the last");
            route[usize::from(node & 0x7F)] = bus as u8;
            listed |= 1 << (node & 0x7F);
        }
        MultiBus { buses, route, listed, next: 0 }
    }

    /// The bus of node `node`.
    pub fn bus_of(&self, node: u8) -> usize {
        usize::from(self.route[usize::from(node & 0x7F)])
    }

    /// The buses, in index order.
    pub fn buses_mut(&mut self) -> &mut [Box<dyn CanBus>] {
        &mut self.buses
    }

    fn all(&self) -> u32 {
        (1u32 << self.buses.len()) - 1
    }
}

impl CanBus for MultiBus {
    /// Send on every bus [`CanBus::route`] names; the first error is returned after the
    /// frame has been offered to every one of them.
    fn send(&mut self, f: &CanFrame) -> Result<(), BusError> {
        let mut first = Ok(());
        for b in buses_of(self.route(f)) {
            if let Err(e) = self.buses[b].send(f) {
                first = first.and(Err(e));
            }
        }
        first
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        Ok(self.try_recv_on()?.map(|(_, f)| f))
    }

    fn bus_count(&self) -> usize {
        self.buses.len()
    }

    /// SYNC (0x080), TIME (0x100), NMT to all nodes (0x000 with node 0) and the heartbeat
    /// of a node no drive is (the master's own, which every drive consumes): every bus.
    /// Anything else carries a node id in its low seven bits (NMT: in its second byte) and
    /// goes to that node's bus.
    fn route(&self, f: &CanFrame) -> u32 {
        let node = match f.id {
            0x000 => f.data[1],
            0x080 | 0x100 => return self.all(),
            id if id & !0x7F == 0x700 && self.listed & 1 << (id & 0x7F) == 0 => return self.all(),
            id => (id & 0x7F) as u8,
        };
        if node == 0 { self.all() } else { 1 << self.bus_of(node) }
    }

    fn send_on(&mut self, bus: usize, f: &CanFrame) -> Result<(), BusError> {
        match self.buses.get_mut(bus) {
            Some(b) => b.send(f),
            None => Err(BusError::Closed),
        }
    }

    fn try_recv_on(&mut self) -> Result<Option<(usize, CanFrame)>, BusError> {
        let k = self.buses.len();
        let start = self.next;
        self.next = (start + 1) % k;
        for i in 0..k {
            let b = (start + i) % k;
            if let Some(f) = self.buses[b].try_recv()? {
                return Ok(Some((b, f)));
            }
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::{VirtualBus, cia402};

    fn two() -> (MultiBus, [crate::can::VirtualNode; 2]) {
        let (a, b) = (VirtualBus::new(), VirtualBus::new());
        let buses: Vec<Box<dyn CanBus>> = vec![Box::new(a.node()), Box::new(b.node())];
        (MultiBus::new(buses, &[(1, 0), (2, 0), (5, 1)]), [a.node(), b.node()])
    }

    fn drain(n: &mut crate::can::VirtualNode) -> Vec<u16> {
        std::iter::from_fn(|| n.try_recv().unwrap()).map(|f| f.id).collect()
    }

    #[test]
    fn node_frames_go_to_their_bus_and_sync_to_every_bus() {
        let (mut m, [mut a, mut b]) = two();
        m.send(&cia402::sync()).unwrap();
        m.send(&cia402::rpdo1(1, 0x0F, 10)).unwrap();
        m.send(&cia402::rpdo1(5, 0x0F, 10)).unwrap();
        m.send(&cia402::nmt(cia402::NmtCommand::Start, 5)).unwrap();
        m.send(&cia402::nmt(cia402::NmtCommand::Start, 0)).unwrap();
        assert_eq!(drain(&mut a), [0x080, 0x201, 0x000]);
        assert_eq!(drain(&mut b), [0x080, 0x205, 0x000, 0x000]);
        assert_eq!(m.route(&cia402::sync()), 0b11);
        assert_eq!(m.route(&cia402::rpdo1(5, 0, 0)), 0b10);
        // A node not listed is on bus 0.
        assert_eq!(m.route(&cia402::rpdo1(9, 0, 0)), 0b01);
    }

    #[test]
    fn receives_from_every_bus_in_turn_with_the_bus_named() {
        let (mut m, [mut a, mut b]) = two();
        for _ in 0..3 {
            a.send(&CanFrame::fixed(0x181, [0])).unwrap();
            b.send(&CanFrame::fixed(0x185, [0])).unwrap();
        }
        let got: Vec<(usize, u16)> = std::iter::from_fn(|| m.try_recv_on().unwrap()).map(|(b, f)| (b, f.id)).collect();
        assert_eq!(got, [(0, 0x181), (1, 0x185), (0, 0x181), (1, 0x185), (0, 0x181), (1, 0x185)]);
        assert_eq!(m.send_on(2, &cia402::sync()), Err(BusError::Closed));
    }

    #[test]
    fn a_failing_bus_does_not_keep_the_sync_from_the_others() {
        let (a, b) = (VirtualBus::new(), VirtualBus::new());
        let na = a.node();
        na.control().fail_send(Some(BusError::BusOff));
        let buses: Vec<Box<dyn CanBus>> = vec![Box::new(na), Box::new(b.node())];
        let mut m = MultiBus::new(buses, &[(1, 0), (5, 1)]);
        let mut listener = b.node();
        assert_eq!(m.send(&cia402::sync()), Err(BusError::BusOff));
        assert_eq!(drain(&mut listener), [0x080]);
    }
}
