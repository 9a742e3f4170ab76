//! One WebSocket session, from the upgrade (or a pair of channels) to its end: the send
//! side (hello, replies, telemetry pushed at `server.telemetry_hz`, pings, `lease_lost`,
//! the close frame at shutdown), the receive loop (idle timeout, shutdown, shedding, a
//! dropped sensor; each frame through the transport's limits, each message to
//! [`Client`]), and the deadman when it ends: the operator gone, the lease is released and
//! the controller holds.

use super::messages::{Client, Role, note_lease};
use super::transport::{self, Frame, Inbound, Next, TOO_BIG, close, dropped, text};
use crate::server::slots::WsSlot;
use crate::server::state::{AppState, until_true};
use crate::wire::{Hello, LeaseLost};
use axum::extract::ws::{Message, close_code};
use futures_util::{Sink, SinkExt, Stream, StreamExt};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::{Notify, mpsc};
use tokio::time::Instant;

/// One connection on its client `slot`, split into a send task (hello, replies,
/// telemetry, pings, lease_lost) and a receive loop. Generic over the sink and stream so
/// it runs over channels too.
pub(super) async fn run<S, R>(state: AppState, slot: WsSlot, sink: S, stream: R)
where
    S: Sink<Message> + Send + Unpin + 'static,
    S::Error: std::fmt::Display,
    R: Stream<Item = Result<Message, axum::Error>> + Send + Unpin + 'static,
{
    state.ensure_broadcaster();
    let shared = &state.inner;
    shared.counters.ws_clients.fetch_add(1, Ordering::AcqRel);
    let conn = slot.conn;
    let lost = Arc::new(Notify::new());
    let (out_tx, out_rx) = mpsc::channel::<Message>(64);
    tracing::debug!(conn, addr = %slot.addr, "WebSocket client connected");

    let sender = tokio::spawn(send_task(state.clone(), sink, out_rx, lost.clone()));
    let abort = sender.abort_handle();
    let mut client = Client::new(state.clone(), slot, lost, out_tx);
    receive(&mut client, stream).await;
    if client.role == Role::Sensor {
        let mut held = shared.sensor_session.lock().unwrap_or_else(|e| e.into_inner());
        if held.as_ref().is_some_and(|s| s.conn == conn) {
            *held = None;
            tracing::info!(conn, "shape sensor disconnected");
        }
    }

    // Deadman: the operator gone means hold now.
    if shared.lease.release(conn) {
        tracing::warn!(conn, "operator disconnected: holding");
        state.hold();
        note_lease(&shared.control, "released", conn);
    }
    drop(client);
    // The send task ends once the reply channel is closed (after a final close frame).
    if tokio::time::timeout(Duration::from_secs(1), sender).await.is_err() {
        tracing::debug!(conn, "send task did not finish; aborted");
        abort.abort();
    }
    shared.counters.ws_clients.fetch_sub(1, Ordering::AcqRel);
    tracing::debug!(conn, "WebSocket client disconnected");
}

/// The send side: hello first, then replies, telemetry, pings and `lease_lost` as they
/// come, until the reply queue closes (after a close frame) or the client stops taking data.
async fn send_task<S>(state: AppState, mut sink: S, mut out: mpsc::Receiver<Message>, lost: Arc<Notify>)
where
    S: Sink<Message> + Send + Unpin + 'static,
    S::Error: std::fmt::Display,
{
    let cfg = state.config();
    let hello = Hello {
        kind: "hello",
        role: "observer",
        tendons: cfg.manipulator.tendons.iter().map(|t| t.name.as_str()).collect(),
        rate_hz: cfg.controller.rate_hz,
        telemetry_hz: cfg.server.telemetry_hz,
        spatial: cfg.is_spatial(),
    };
    let hello = text(hello);
    drop(cfg);
    if sink.send(hello).await.is_err() {
        return;
    }
    let mut telemetry = state.inner.telemetry.subscribe();
    telemetry.mark_unchanged();
    let mut shutdown = state.inner.shutdown.subscribe();
    let idle = state.options().idle_timeout;
    let send_timeout = state.options().send_timeout;
    let mut ping = tokio::time::interval_at(Instant::now() + idle / 3, idle / 3);
    loop {
        let msg = tokio::select! {
            biased;
            m = out.recv() => match m {
                Some(m) => m,
                None => break,
            },
            _ = until_true(&mut shutdown) => {
                let _ = sink.send(close(close_code::AWAY, "server shutting down")).await;
                break;
            }
            _ = lost.notified() => text(LeaseLost::MESSAGE),
            r = telemetry.changed() => match r {
                Ok(()) => Message::Text(telemetry.borrow_and_update().clone()),
                Err(_) => break,
            },
            _ = ping.tick() => Message::Ping(Default::default()),
        };
        let closing = matches!(msg, Message::Close(_));
        // A client that takes no data for `send_timeout`, or has let the outgoing buffer
        // fill (the send fails), is gone: end the connection.
        match tokio::time::timeout(send_timeout, sink.send(msg)).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                tracing::debug!(error = %e, "WebSocket send failed");
                dropped(&state, "its outgoing buffer is full");
                return;
            }
            Err(_) => {
                dropped(&state, "it takes no data");
                return; // dropping the reply channel ends the receive side too
            }
        }
        if closing {
            break;
        }
    }
    let _ = sink.close().await;
}

/// The receive loop: each frame through the connection's limits ([`Inbound`]), each text
/// message to `client`; then the close handshake, unless the peer or the send side ended it.
async fn receive<R>(client: &mut Client, mut stream: R)
where
    R: Stream<Item = Result<Message, axum::Error>> + Send + Unpin,
{
    let opts = client.state.options().clone();
    let mut inbound = Inbound::new(&opts);
    let mut shutdown = client.state.inner.shutdown.subscribe();
    let shed = client.slot.shed.clone();
    let sensor_dropped = client.sensor_dropped.clone();
    let next = loop {
        let item = tokio::select! {
            r = tokio::time::timeout(opts.idle_timeout, stream.next()) => r,
            _ = client.out.closed() => return, // the send side is gone
            _ = until_true(&mut shutdown) => break Next::Close(close_code::AWAY, "server shutting down"),
            _ = shed.notified() => break Next::Close(close_code::AGAIN, "server full: room made for a new client"),
            _ = sensor_dropped.notified() => break Next::Close(close_code::POLICY, "sensor dropped by the operator"),
        };
        let msg = match item {
            Err(_) => break Next::Close(close_code::AWAY, "idle: no message or pong"),
            Ok(None) => return,
            Ok(Some(Err(e))) => {
                // The transport refused the frame (over 1 MiB) or the peer broke the protocol.
                let big = transport::too_long(&e);
                tracing::debug!(conn = client.conn, error = %e, "WebSocket receive failed");
                if big {
                    break Next::Close(TOO_BIG, "message over 64 KiB");
                }
                return;
            }
            Ok(Some(Ok(m))) => m,
        };
        let holder = || client.role != Role::Sensor && client.state.inner.lease.is_holder(client.conn);
        let step = match inbound.frame(msg, holder) {
            Frame::Message(parsed) => client.handle_parsed(parsed).await,
            Frame::OverRate => {
                client.over_rate().await;
                Next::Continue
            }
            Frame::Binary => {
                client.reject("bad_request", "binary frames are not accepted; send JSON text").await;
                Next::Continue
            }
            Frame::PingFlood => {
                dropped(&client.state, "it floods pings");
                Next::Close(close_code::POLICY, "too many pings")
            }
            Frame::TooBig => Next::Close(TOO_BIG, "message over 64 KiB"),
            Frame::Control => Next::Continue,
            Frame::Closed => return,
        };
        if let Next::Close(..) = step {
            break step;
        }
    };
    if let Next::Close(code, reason) = next {
        if code == TOO_BIG {
            client.state.counters().ws_rejected.fetch_add(1, Ordering::Relaxed);
        }
        tracing::debug!(conn = client.conn, code, reason, "closing WebSocket");
        transport::close_handshake(&client.out, &mut stream, code, reason).await;
    }
}
