//! The accept loop: HTTP/1.1 connections served by hyper with a header-read timeout, each
//! admitted to the connection table ([`super::conn`]) first, and a bound on each request's
//! time.
//!
//! - A request head (the first, or the next on a kept-alive connection) must arrive within
//!   `header_timeout`, else hyper closes the connection; a request (its body included) must
//!   be answered within `request_timeout`, else 408.
//! - A connection the table closes to make room for a new one is dropped at once; one the
//!   table refuses is closed unanswered.

use super::conn::{Admit, Busy, Peer};
use super::error::ApiError;
use super::state::AppState;
use axum::body::Body;
use axum::http::{Request, Response};
use axum::response::IntoResponse;
use hyper_util::rt::{TokioIo, TokioTimer};
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::watch;
use tower::ServiceExt;

/// Largest buffer of one HTTP connection [bytes] (request head included; hyper's default
/// is about 400 KiB, which a thousand connections would turn into 400 MB).
const MAX_HTTP_BUFFER: usize = 64 * 1024;

/// Serve `router` on `listener` until `shutdown` completes, then stop accepting and ask
/// each connection to finish (at most `drain` for them all).
pub(super) async fn accept_loop(
    listener: tokio::net::TcpListener,
    state: AppState,
    router: axum::Router,
    shutdown: impl Future<Output = ()> + Send + 'static,
    drain: Duration,
) {
    let opts = state.options().clone();
    let conns = state.inner.conns.clone();
    let mut http = hyper::server::conn::http1::Builder::new();
    http.timer(TokioTimer::new()).header_read_timeout(opts.header_timeout).max_buf_size(MAX_HTTP_BUFFER);
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = tokio::task::JoinSet::new();
    tokio::pin!(shutdown);
    loop {
        let (tcp, peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(x) => x,
                Err(e) => {
                    // Out of file descriptors (or a connection reset before accept): wait a
                    // little instead of spinning; the caps keep this rare.
                    if let Some(n) = state.inner.logs.accept_error.hit() {
                        tracing::warn!("cannot accept a connection: {e}{}", super::metrics::more(n));
                    }
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                }
            },
            _ = &mut shutdown => break,
            Some(_) = tasks.join_next(), if !tasks.is_empty() => continue,
        };
        let slot = match conns.admit(peer.ip()) {
            Admit::Free(s) => s,
            Admit::Shed(s) => {
                state.counters().conns_shed.fetch_add(1, Ordering::Relaxed);
                if let Some(n) = state.inner.logs.conn_shed.hit() {
                    tracing::warn!(
                        "connection limit reached: closed the oldest idle connection for one from {}{}",
                        peer.ip(),
                        super::metrics::more(n)
                    );
                }
                s
            }
            Admit::Refused => {
                state.counters().conns_refused.fetch_add(1, Ordering::Relaxed);
                if let Some(n) = state.inner.logs.conn_refused.hit() {
                    tracing::warn!(
                        "connection from {} refused: every connection is a WebSocket{}",
                        peer.ip(),
                        super::metrics::more(n)
                    );
                }
                continue;
            }
        };
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::debug!("cannot set TCP_NODELAY: {e}");
        }
        let router = router.clone();
        let request_timeout = opts.request_timeout;
        let svc_slot = slot.clone();
        let svc = hyper::service::service_fn(move |mut req: Request<hyper::body::Incoming>| {
            req.extensions_mut().insert(Peer { addr: peer, slot: svc_slot.clone() });
            let busy = Busy::new(&svc_slot);
            let answer = router.clone().oneshot(req.map(Body::new));
            async move {
                let r = match tokio::time::timeout(request_timeout, answer).await {
                    Ok(r) => r,
                    Err(_) => Ok(timed_out()),
                };
                drop(busy);
                r
            }
        });
        let conn = http.serve_connection(TokioIo::new(tcp), svc).with_upgrades();
        let mut stop = stop_rx.clone();
        tasks.spawn(async move {
            tokio::pin!(conn);
            let mut stopping = false;
            loop {
                tokio::select! {
                    r = conn.as_mut() => {
                        if let Err(e) = r {
                            tracing::debug!(peer = %peer, "connection ended: {e}");
                        }
                        break;
                    }
                    _ = slot.shed().notified() => break, // dropping the connection closes it
                    _ = stop.wait_for(|s| *s), if !stopping => {
                        stopping = true;
                        conn.as_mut().graceful_shutdown();
                    }
                }
            }
        });
    }
    drop(listener);
    let _ = stop_tx.send(true);
    let _ = tokio::time::timeout(drain, async { while tasks.join_next().await.is_some() {} }).await;
    tasks.abort_all();
}

fn timed_out() -> Response<Body> {
    ApiError::RequestTimeout.into_response()
}
