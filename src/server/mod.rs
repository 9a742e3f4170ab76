//! The network server: an axum app with the `/ws` WebSocket for
//! operators and dashboards, the REST API, `/metrics`, and the dashboard's static files.
//!
//! The server owns connections, the operator token and lease, and the stored
//! configuration; it talks to the real-time controller only through [`ControlPort`], whose
//! methods never wait on the control cycle. Nothing here runs on the control thread.
//!
//! - [`app`] builds the [`Router`](axum::Router) (tests drive it on port 0); [`serve`] runs
//!   it with graceful shutdown, which first tells the controller to hold
//!   ([`ControlPort::stop`]).
//! - Telemetry: one broadcaster task samples [`ControlPort::telemetry_json`] at
//!   `server.telemetry_hz` into a `watch` slot; each connection sends the latest value, so
//!   a slow client skips frames instead of buffering them or slowing the others.
//! - Hostile clients: connections are capped in total and per address (`conn`), a request
//!   head must arrive within `header_timeout` (`accept`); `/ws` slots are taken before the
//!   upgrade and unauthenticated observers make room for the operator (`slots`); every
//!   connection's outgoing buffer is bounded and a client that does not read is closed
//!   (`ws`); wrong tokens back the address off ([`auth::Backoff`]); `Host` and `Origin` are
//!   checked and every response forbids framing (`guard`); log lines about clients are
//!   rate-limited ([`metrics::LogRate`]) and never carry a token ([`log_filter`]).
//!
//! The files, base first; each imports only files above it in this list (this one, the
//! front door, re-exports what the crate uses and runs [`serve`]):
//! - `control_port`: the [`ControlPort`] trait and what it answers ([`SwapError`],
//!   [`LoopMetrics`]); `live_control`: the real controller behind it ([`LiveControl`]);
//!   `fake_control`: the tests' stand-in (`FakeControl`, only in the crate's tests and
//!   with the `test-util` feature);
//! - `auth`: the operator token, the back-off on wrong tokens, the lease; `slots`: the
//!   `/ws` client slots; `conn`: the table of TCP connections; `metrics`: counters,
//!   `/metrics`, the rate limit on log lines and the log filter;
//! - `options`: [`ServerOptions`], [`bind_to`], [`fit_file_limit`];
//! - `state`: [`AppState`], shared by every handler and connection, and the telemetry
//!   broadcaster; `handover`: the lease handed to ROS 2, and the ROS 2 node's way in
//!   ([`AppState::ros2_command`]);
//! - `error`: `ApiError`, the one way an HTTP error is answered;
//! - `guard`: the Host/Origin checks, the Bearer back-off and the security headers on
//!   every request; `accept`: the accept loop (header and request timeouts);
//! - the handlers, which know neither the router nor each other: `rest` (`/api/*`,
//!   `/metrics`), `assets` (the compiled-in dashboard), `ws` (`/ws`: admission,
//!   transport, session, messages);
//! - `router`: every route and layer ([`app`]).

mod accept;
mod assets;
pub mod auth;
mod conn;
pub mod control_port;
mod error;
#[cfg(any(test, feature = "test-util"))]
mod fake_control;
mod guard;
pub mod handover;
pub mod live_control;
pub mod metrics;
pub mod openapi;
mod options;
mod rest;
mod router;
pub mod schemas;
mod slots;
mod state;
mod ws;

pub use auth::Token;
pub use control_port::{ControlPort, LoopMetrics, SwapError};
#[cfg(any(test, feature = "test-util"))]
pub use fake_control::FakeControl;
pub use guard::CSP;
pub use live_control::LiveControl;
pub use metrics::log_filter;
pub use options::{RESERVED_FDS, ServerOptions, bind_to, fit_file_limit};
pub use router::app;
pub use state::AppState;
pub use ws::session;

use std::future::Future;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Serve `app(state)` on `listener` until `shutdown` completes; then hold the controller
/// ([`ControlPort::stop`]), close every WebSocket with code 1001 and wait (at most 2 s) for
/// them to go. Disabling the drives is the controller's job when it is dropped.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let addr = listener.local_addr()?;
    tracing::info!(%addr, "serving");
    let _ = state.inner.local_addr.set(addr);
    state.ensure_broadcaster();
    let st = state.clone();
    let shutdown = async move {
        shutdown.await;
        tracing::info!("shutting down: holding the controller, closing WebSockets");
        st.shut_down();
    };
    accept::accept_loop(listener, state.clone(), app(state.clone()), shutdown, Duration::from_secs(2)).await;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(2);
    while state.inner.counters.ws_clients.load(Ordering::Acquire) > 0 && tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    Ok(())
}
