//! The table of TCP connections: a cap on connections in total and per client address
//! (the accept loop, [`super::accept`], admits each connection here).
//!
//! - Every TCP connection holds a [`ConnSlot`] from accept until its socket is closed (an
//!   upgraded WebSocket keeps it: the `/ws` handler moves a clone into the session).
//! - When the client's address already has `max_connections_per_address`, or the server has
//!   `max_connections`, a new connection does not wait: the oldest connection that is not
//!   a WebSocket (an idle or half-sent one first) is closed to make room, from the same
//!   address, or for the total from the address that holds the most. So a flood of
//!   half-open requests can neither exhaust file descriptors nor lock the operator out.
//!   With nothing to close (every connection a WebSocket) the new one is refused.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::Notify;

/// The client of a request: its address and its connection's slot (request extension).
#[derive(Clone)]
pub(super) struct Peer {
    /// The client's socket address.
    pub addr: SocketAddr,
    /// The connection's slot, kept alive by an upgraded WebSocket.
    pub slot: Arc<ConnSlot>,
}

/// One TCP connection in the table.
struct Ticket {
    id: u64,
    since: Instant,
    /// Requests being answered now.
    busy: AtomicU32,
    /// Upgraded to a WebSocket: never closed to make room here (`/ws` has its own limit).
    upgraded: AtomicBool,
    /// Closed to make room: the connection task drops the socket.
    shed: Notify,
}

#[derive(Default)]
struct Table {
    by_addr: HashMap<IpAddr, Vec<Arc<Ticket>>>,
    total: usize,
    next_id: u64,
}

impl Table {
    fn remove(&mut self, addr: IpAddr, id: u64) -> bool {
        let Some(list) = self.by_addr.get_mut(&addr) else { return false };
        let Some(i) = list.iter().position(|t| t.id == id) else { return false };
        list.remove(i);
        if list.is_empty() {
            self.by_addr.remove(&addr);
        }
        self.total -= 1;
        true
    }

    /// The connection of `addr` to close for a new one: the oldest idle one, else the
    /// oldest busy one; never a WebSocket.
    fn victim_of(&self, addr: IpAddr) -> Option<Arc<Ticket>> {
        let list = self.by_addr.get(&addr)?;
        let open = |t: &&Arc<Ticket>| !t.upgraded.load(Ordering::Acquire);
        let idle = list.iter().filter(open).filter(|t| t.busy.load(Ordering::Acquire) == 0).min_by_key(|t| t.since);
        idle.or_else(|| list.iter().filter(open).min_by_key(|t| t.since)).cloned()
    }
}

/// Every open connection, by client address.
pub(super) struct Conns {
    table: Mutex<Table>,
    max_total: usize,
    max_per_addr: usize,
}

/// A connection's place in [`Conns`]; dropping the last clone frees it.
pub(super) struct ConnSlot {
    conns: Arc<Conns>,
    ticket: Arc<Ticket>,
    addr: IpAddr,
}

impl Drop for ConnSlot {
    fn drop(&mut self) {
        self.conns.lock().remove(self.addr, self.ticket.id);
    }
}

impl ConnSlot {
    /// Mark the connection as a WebSocket (it is then never closed to make room).
    pub fn upgraded(&self) {
        self.ticket.upgraded.store(true, Ordering::Release);
    }

    /// Notified when the connection was closed to make room: its task drops the socket.
    pub fn shed(&self) -> &Notify {
        &self.ticket.shed
    }
}

/// What [`Conns::admit`] did.
pub(super) enum Admit {
    /// Room was free.
    Free(Arc<ConnSlot>),
    /// Another connection (of this address, or of the busiest one) was closed for it.
    Shed(Arc<ConnSlot>),
    /// No room: every connection that would have to go is a WebSocket.
    Refused,
}

impl Conns {
    pub fn new(max_total: usize, max_per_addr: usize) -> Arc<Conns> {
        Arc::new(Conns { table: Mutex::default(), max_total: max_total.max(1), max_per_addr: max_per_addr.max(1) })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Table> {
        self.table.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Open connections now.
    pub fn open(&self) -> usize {
        self.lock().total
    }

    /// Room for a new connection from `addr`, closing another one when the caps are reached.
    pub fn admit(self: &Arc<Self>, addr: IpAddr) -> Admit {
        let mut t = self.lock();
        let mut shed = false;
        let mine = t.by_addr.get(&addr).map_or(0, Vec::len);
        if mine >= self.max_per_addr || t.total >= self.max_total {
            let from = if mine >= self.max_per_addr {
                Some(addr)
            } else {
                // The address with the most connections that can be closed gives one up.
                t.by_addr
                    .iter()
                    .map(|(a, l)| (*a, l.iter().filter(|x| !x.upgraded.load(Ordering::Acquire)).count()))
                    .filter(|(_, n)| *n > 0)
                    .max_by_key(|(_, n)| *n)
                    .map(|(a, _)| a)
            };
            let Some((vaddr, v)) = from.and_then(|a| t.victim_of(a).map(|v| (a, v))) else { return Admit::Refused };
            t.remove(vaddr, v.id);
            v.shed.notify_one();
            shed = true;
        }
        t.next_id += 1;
        let ticket = Arc::new(Ticket {
            id: t.next_id,
            since: Instant::now(),
            busy: AtomicU32::new(0),
            upgraded: AtomicBool::new(false),
            shed: Notify::new(),
        });
        t.by_addr.entry(addr).or_default().push(ticket.clone());
        t.total += 1;
        drop(t);
        let slot = Arc::new(ConnSlot { conns: self.clone(), ticket, addr });
        if shed { Admit::Shed(slot) } else { Admit::Free(slot) }
    }
}

/// Counts a request as busy on its connection while it is answered.
pub(super) struct Busy(Arc<ConnSlot>);

impl Busy {
    pub fn new(slot: &Arc<ConnSlot>) -> Busy {
        slot.ticket.busy.fetch_add(1, Ordering::AcqRel);
        Busy(slot.clone())
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        self.0.ticket.busy.fetch_sub(1, Ordering::AcqRel);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ip(s: &str) -> IpAddr {
        s.parse().unwrap()
    }

    /// The caps: per address the oldest idle connection goes; for the total, one of the
    /// address with the most; WebSockets are never closed, so with only those a new one is refused.
    #[test]
    fn caps_shed_the_oldest_idle_and_never_a_websocket() {
        let c = Conns::new(4, 3);
        let a: Vec<_> = (0..3)
            .map(|_| match c.admit(ip("10.0.0.1")) {
                Admit::Free(s) => s,
                _ => panic!("room"),
            })
            .collect();
        let _busy = Busy::new(&a[0]);
        // a[0] is busy, so the oldest idle one, a[1], goes.
        let Admit::Shed(a3) = c.admit(ip("10.0.0.1")) else { panic!("shed") };
        drop(_busy);
        assert_eq!(c.open(), 3);
        let b = match c.admit(ip("10.0.0.2")) {
            Admit::Free(s) => s,
            _ => panic!("room for another address"),
        };
        assert_eq!(c.open(), 4);
        // Full: the busiest address (10.0.0.1) gives up its oldest idle (a[2]).
        let Admit::Shed(_b2) = c.admit(ip("10.0.0.2")) else { panic!("shed for the total") };
        assert_eq!(c.open(), 4);
        drop(a);
        // Every remaining connection a WebSocket: refused.
        a3.upgraded();
        b.upgraded();
        _b2.upgraded();
        let Admit::Free(d) = c.admit(ip("10.0.0.3")) else { panic!("a[0] was dropped: room") };
        d.upgraded();
        assert!(matches!(c.admit(ip("10.0.0.4")), Admit::Refused));
        drop(d);
        assert!(matches!(c.admit(ip("10.0.0.4")), Admit::Free(_)));
    }
}
