//! The `/ws` client slots: at most `max_clients` at once, taken before the upgrade (so
//! concurrent upgrades cannot exceed it), and room for the operator kept by shedding.
//!
//! A client that has presented the right token (operator or not) is *authenticated* and
//! keeps its slot. When every slot is taken and a new client arrives, the oldest
//! unauthenticated observer of the address holding the most of them is closed (code 1013,
//! try again later) and the new client takes its slot: observers, however many and however
//! lively, cannot lock the operator out. Only when every slot is held by authenticated
//! clients does a new one get 503.

use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::Notify;

struct Entry {
    conn: u64,
    addr: IpAddr,
    since: Instant,
    authed: Arc<AtomicBool>,
    shed: Arc<Notify>,
}

/// The slots of every `/ws` client.
pub(super) struct WsSlots {
    entries: Mutex<Vec<Entry>>,
    max: usize,
}

/// One client's slot; dropping it frees the slot.
pub struct WsSlot {
    slots: Arc<WsSlots>,
    /// The connection id (also the lease's).
    pub conn: u64,
    /// The client's address (unspecified for a session over channels).
    pub addr: IpAddr,
    authed: Arc<AtomicBool>,
    /// Notified when the slot was given to a newer client: close the connection.
    pub shed: Arc<Notify>,
}

impl WsSlot {
    /// The client presented the right token: it keeps its slot from now on.
    pub fn authenticated(&self) {
        self.authed.store(true, Ordering::Release);
    }
}

impl Drop for WsSlot {
    fn drop(&mut self) {
        let mut e = self.slots.lock();
        if let Some(i) = e.iter().position(|x| x.conn == self.conn) {
            e.swap_remove(i);
        }
    }
}

/// What [`WsSlots::take`] did.
pub(super) enum Take {
    /// A free slot.
    Free(WsSlot),
    /// The slot of an unauthenticated observer, who is told to close.
    Shed(WsSlot),
    /// Every slot is held by an authenticated client.
    Full,
}

impl WsSlots {
    pub fn new(max: usize) -> Arc<WsSlots> {
        Arc::new(WsSlots { entries: Mutex::new(Vec::new()), max: max.max(1) })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<Entry>> {
        self.entries.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Slots taken now.
    pub fn taken(&self) -> usize {
        self.lock().len()
    }

    /// A slot for connection `conn` from `addr` (None: a session over channels).
    pub fn take(self: &Arc<Self>, conn: u64, addr: Option<IpAddr>) -> Take {
        let addr = addr.unwrap_or(IpAddr::V4(Ipv4Addr::UNSPECIFIED));
        let mut e = self.lock();
        let mut shed = false;
        if e.len() >= self.max {
            let open = |x: &&Entry| !x.authed.load(Ordering::Acquire);
            // The address holding the most unauthenticated slots gives up its oldest.
            let mut counts: Vec<(IpAddr, usize)> = Vec::new();
            for x in e.iter().filter(open) {
                match counts.iter_mut().find(|(a, _)| *a == x.addr) {
                    Some(c) => c.1 += 1,
                    None => counts.push((x.addr, 1)),
                }
            }
            let Some((busiest, _)) = counts.into_iter().max_by_key(|(_, n)| *n) else { return Take::Full };
            let i = e
                .iter()
                .enumerate()
                .filter(|(_, x)| x.addr == busiest && !x.authed.load(Ordering::Acquire))
                .min_by_key(|(_, x)| x.since)
                .map(|(i, _)| i)
                .expect("the busiest address has an unauthenticated slot");
            let victim = e.swap_remove(i);
            victim.shed.notify_one();
            shed = true;
        }
        let authed = Arc::new(AtomicBool::new(false));
        let notify = Arc::new(Notify::new());
        e.push(Entry { conn, addr, since: Instant::now(), authed: authed.clone(), shed: notify.clone() });
        drop(e);
        let slot = WsSlot { slots: self.clone(), conn, addr, authed, shed: notify };
        if shed { Take::Shed(slot) } else { Take::Free(slot) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shed_the_oldest_unauthenticated_of_the_busiest_address() {
        let s = WsSlots::new(3);
        let a: IpAddr = "10.0.0.1".parse().unwrap();
        let b: IpAddr = "10.0.0.2".parse().unwrap();
        let Take::Free(op) = s.take(1, Some(a)) else { panic!() };
        op.authenticated();
        let Take::Free(b1) = s.take(2, Some(b)) else { panic!() };
        let Take::Free(b2) = s.take(3, Some(b)) else { panic!() };
        assert_eq!(s.taken(), 3);
        let Take::Shed(n) = s.take(4, Some(a)) else { panic!("shed") };
        assert_eq!(s.taken(), 3);
        // b1 was told; dropping it later does not free another slot.
        let told = b1.shed.clone();
        assert!(futures_util::FutureExt::now_or_never(told.notified()).is_some());
        drop(b1);
        assert_eq!(s.taken(), 3);
        n.authenticated();
        let Take::Shed(_b3) = s.take(5, Some(b)) else { panic!() }; // b2 goes
        drop(b2);
        assert_eq!(s.taken(), 3);
        // All authenticated but _b3: it goes next; then only authenticated clients: 503.
        let Take::Shed(x) = s.take(6, Some(a)) else { panic!() };
        x.authenticated();
        assert!(matches!(s.take(7, Some(b)), Take::Full));
        drop(op);
        assert!(matches!(s.take(8, Some(b)), Take::Free(_)));
    }
}
