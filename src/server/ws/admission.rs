//! Who gets a WebSocket session, and who is authenticated in one: the `Origin` check and
//! the client slot (`max_clients`, room made by shedding an observer) before the upgrade,
//! and every token a session presents, checked against the address's back-off for wrong
//! tokens ([`crate::server::auth::Backoff`]).

use crate::server::auth::Token;
use crate::server::error::ApiError;
use crate::server::metrics;
use crate::server::slots::{Take, WsSlot};
use crate::server::state::AppState;
use axum::http::{HeaderMap, header};
use std::net::IpAddr;
use std::sync::atomic::Ordering;

/// Wrong tokens that close the connection that sent them (code 1008).
const MAX_WRONG_TOKENS: u32 = 20;

/// Admit a `/ws` upgrade from `ip`: its `Origin` (when it sends one) must be allowed
/// (else 403), and it takes a client slot, the oldest unauthenticated observer's when
/// every slot is taken (else 503: every slot holds an authenticated client).
pub(super) fn admit(state: &AppState, ip: Option<IpAddr>, headers: &HeaderMap) -> Result<WsSlot, ApiError> {
    let from = || ip.map(|i| i.to_string()).unwrap_or_default();
    // The guard refuses a request with more than one Origin; this one is the only one.
    if let Some(origin) = headers.get(header::ORIGIN) {
        let cfg = state.config();
        let ok = origin
            .to_str()
            .is_ok_and(|o| cfg.server.allowed_origins.iter().any(|a| a.eq_ignore_ascii_case(o.trim_end_matches('/'))));
        if !ok {
            if let Some(n) = state.inner.logs.refused.hit() {
                tracing::warn!(origin = ?origin, "WebSocket from a foreign origin refused{}", metrics::more(n));
            }
            return Err(ApiError::Forbidden("origin not allowed".into()));
        }
    }
    let conn = state.inner.next_conn.fetch_add(1, Ordering::Relaxed);
    match state.inner.ws_slots.take(conn, ip) {
        Take::Free(s) => Ok(s),
        Take::Shed(s) => {
            state.counters().ws_shed.fetch_add(1, Ordering::Relaxed);
            if let Some(n) = state.inner.logs.ws_full.hit() {
                let line = "WebSocket clients at max_clients: the oldest unauthenticated observer makes room";
                tracing::warn!("{line} for one from {}{}", from(), metrics::more(n));
            }
            Ok(s)
        }
        Take::Full => {
            state.counters().ws_refused.fetch_add(1, Ordering::Relaxed);
            if let Some(n) = state.inner.logs.ws_full.hit() {
                let line = "WebSocket client refused: every slot holds an authenticated client";
                tracing::warn!("{line} ({} from {}){}", state.options().max_clients, from(), metrics::more(n));
            }
            Err(ApiError::Unavailable("too many WebSocket clients".into()))
        }
    }
}

/// A client slot for a session over channels (no address, no Origin): none when every
/// slot holds an authenticated client.
pub(super) fn slot_for_channels(state: &AppState) -> Option<WsSlot> {
    let conn = state.inner.next_conn.fetch_add(1, Ordering::Relaxed);
    match state.inner.ws_slots.take(conn, None) {
        Take::Free(slot) | Take::Shed(slot) => Some(slot),
        Take::Full => None,
    }
}

/// What [`check_token`] found.
pub(super) enum TokenCheck {
    /// The right token: the client is authenticated (it keeps its slot).
    Right,
    /// Not compared: the address is backed off for wrong tokens. The message says truly
    /// whether this connection or another at its address sent them.
    BackedOff(String),
    /// A wrong token (counted against the address); `close`: the connection goes (its
    /// 20th wrong token, or a wrong one while its address was backed off).
    Wrong { close: bool },
}

/// A token presented by the session on `slot` (`conn`, which has sent `bad_tokens` wrong
/// ones before), the one place tokens are checked, against `expected`. From an address
/// backed off for wrong tokens an auth's token is not compared at all (not counted against
/// the connection); a stop's (`always`) is compared anyway: the right one is honoured, a
/// wrong one closes the connection (one guess a connection while backed off). A wrong
/// token backs the address off further; the right one marks the client authenticated.
pub(super) fn check_token(
    state: &AppState,
    slot: &WsSlot,
    bad_tokens: u32,
    token: &str,
    expected: &Token,
    always: bool,
) -> TokenCheck {
    let shared = &state.inner;
    let (addr, conn) = (slot.addr, slot.conn);
    let backed_off = shared.backoff.check(addr).err();
    if let (Some(wait), false) = (backed_off, always) {
        shared.counters.auth_backed_off.fetch_add(1, Ordering::Relaxed);
        if let Some(n) = shared.logs.backed_off.hit() {
            tracing::warn!(conn, "token from {addr} refused unchecked: backed off{}", metrics::more(n));
        }
        let secs = wait.as_secs_f64().ceil().max(1.0);
        return TokenCheck::BackedOff(if bad_tokens == 0 {
            format!("another client at this address sent wrong tokens; retry in {secs} s")
        } else {
            format!("too many wrong tokens from this address; retry in {secs} s")
        });
    }
    if expected.matches(token) {
        slot.authenticated();
        return TokenCheck::Right;
    }
    shared.backoff.fail(addr);
    shared.counters.auth_failures.fetch_add(1, Ordering::Relaxed);
    if let Some(n) = shared.logs.auth_failed.hit() {
        tracing::warn!(conn, "wrong token from {addr}{}", metrics::more(n));
    }
    TokenCheck::Wrong { close: bad_tokens + 1 >= MAX_WRONG_TOKENS || backed_off.is_some() }
}
