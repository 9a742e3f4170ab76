//! `/ws`: the operator's, the dashboards' and the shape sensors' WebSocket.
//!
//! A connection starts as an observer: it gets `hello`, then telemetry at
//! `server.telemetry_hz`. `auth` with the operator token takes the one operator lease
//! (`take_over: true` displaces the holder, who is told `lease_lost`); the operator may
//! then send `command`, `stop` and `reset`. `auth` with the token and `"role": "sensor"`
//! makes the connection a sensor session instead (a shape tracker feeding the controller's
//! feedback loop), which may then send `sensor` samples. Every bad message gets an error
//! and the connection goes on; nothing invalid reaches the controller.
//!
//! Decisions the protocol leaves open:
//! - A request without `Origin` is allowed (non-browser clients: scripts, tests; browsers
//!   always send it on a WebSocket), a foreign `Origin` gets HTTP 403 before the upgrade.
//! - Messages over 64 KiB close the connection with code 1009; the transport refuses
//!   messages over 1 MiB outright (also closed with 1009).
//! - More than `max_messages_per_s` (burst `message_burst`) messages from one connection
//!   get `rate_limited` and are dropped; but a message of at most [`URGENT_PEEK_BYTES`] is
//!   read first, and a stop (the lease holder's, or one with a token) or a clutch out is
//!   never limited, while a reset, a clutch in or a `drop_sensor` from the lease holder
//!   spends a budget of its own ([`PRIORITY_PER_S`], burst [`PRIORITY_BURST`]): none of
//!   them waits behind, or is dropped with, a burst of commands. More than [`PINGS_PER_S`] pings a second (burst
//!   [`PING_BURST`]) close the connection (1008): each one costs a pong.
//! - Slots: at most `max_clients`, taken before the upgrade; when all are taken the
//!   oldest unauthenticated observer is closed (1013) to make room (`slots`), so the
//!   operator always gets in; 503 only when every slot holds an authenticated client.
//! - The outgoing buffer of a connection (replies, telemetry, pongs) is bounded
//!   ([`MAX_WRITE_BUFFER`]); a client that does not take a message within `send_timeout`,
//!   or lets the buffer fill, is closed.
//! - Deadman: when the operator's connection ends, the lease is released and the
//!   controller holds at once (`stop`). A silent operator keeps the lease (watching is not
//!   a fault); the controller holds after `command_timeout_ms` without commands, and a
//!   connection silent for `idle_timeout` (no pong to the server's pings) is closed,
//!   which releases the lease.
//! - `take_over` also holds the controller (`stop`), so the new operator starts from a hold.
//! - `{"type":"handover","to":"ros2"}` from the lease holder passes the lease to the ROS 2
//!   node (with `ros2.enabled` and `ros2.commands`; else `handover_refused`), holds the
//!   controller and answers `handover` (this connection an observer now); a console takes
//!   it back with `take_over` ([`crate::server::handover`]).
//! - Every `auth` gets one `auth` reply; a refused one (`ok: false`) is followed by an
//!   error saying why: `bad_token`, `lease_held`, or `rate_limited` when the client's
//!   address is backed off for wrong tokens ([`super::auth::Backoff`]: its token is then
//!   not checked, the message says whether this connection or another at its address
//!   sent the wrong ones, and the refusal does not count against the connection). A wrong
//!   token never costs a connection the lease it holds; 20 wrong tokens on one connection
//!   close it (code 1008). Neither the token nor any message is
//!   ever logged, and lines about refused clients are rate-limited.
//! - `seq` is optional (0 when absent); a present one must be a non-negative integer.
//!   Accepted commands, stops and resets get no reply: telemetry's `seq` and `state` show them.
//! - Commands and resets from an observer get `not_operator` before their fields are
//!   checked. `stop` is everyone's who has the token: `{"type":"stop","token":"..."}`
//!   from a connection without the lease holds the controller and is answered
//!   `{"type":"stopped","by":"token"}`; a wrong token is `bad_token` (and counts towards
//!   the 20); a stop without a token from an observer is `not_operator`. A stop's token is
//!   compared even while the address is backed off (the room's STOP is never refused for
//!   another client's guesses); a wrong one then closes the connection (1008), so a stop
//!   is one guess a connection there. A stop is never refused for an unknown field either
//!   (it stops, then says so). After a token
//!   stop the lease holder's commands get `stopped` (and do not reach the controller)
//!   until it sends a `stop` of its own: the operator's steady command stream does not
//!   undo a stop from the room.
//! - The sensor role (`{"type":"auth","token":"...","role":"sensor"}`, answered
//!   `{"type":"auth","ok":true,"role":"sensor"}`): `role` is `"operator"` (the default
//!   when absent) or `"sensor"`, anything else is `bad_request`. Its token is the
//!   trackers' own credential (`TENDON_TELEOP_SENSOR_TOKEN`, [`super::ServerOptions`]),
//!   never the operator's; without one every sensor auth is `sensor_disabled`. It is
//!   checked as an operator's is (same replies, same back-off, same 20 per connection).
//!   One session at a time: a second is `sensor_held` (naming the first's address, which
//!   telemetry's `sensor.address` shows too). The operator's `{"type":"drop_sensor"}`
//!   closes it (1008) and the controller takes its correction away. A sensor session
//!   holds no lease and needs none: an operator connected at the same time keeps its lease. `take_over: true` with role sensor
//!   is refused as `bad_request` (there is no lease to take; `false` is accepted), and so
//!   is a sensor auth from the lease holder's own connection (a sensor needs a connection
//!   of its own).
//! - A sensor session sends `{"type":"sensor","q":{...},"t":12.5}` only (q in telemetry's
//!   shape, `t` the sender's time [s], [`crate::wire::parse_sensor`]); its `auth`,
//!   `command`, `stop` and `reset` get `not_operator` (a token stop too: the tracker is
//!   not the room). A `sensor` message from any other connection, the operator's
//!   included, gets `not_sensor`; a malformed one `bad_request`. Valid samples go to
//!   [`super::ControlPort::sensor`] with no reply: telemetry's `sensor` shows what the
//!   controller's gate made of them. More than [`SENSOR_SAMPLES_PER_S`] samples a second
//!   (burst [`SENSOR_BURST`]) are dropped, and so is whatever else the connection sends
//!   over its message rate; a sensor session is told `rate_limited` at most once a second
//!   however much it sends.
//!
//! The files, each importing only those before it: [`transport`] (buffer, size and rate
//! limits, the urgent peek, the close handshake), [`admission`] (the Origin, the client
//! slot, tokens and their back-off), [`messages`] (what each message does: the lease,
//! stops, commands, the sensor role), [`session`](mod@session) (one connection's send side
//! with the telemetry push, its receive loop, the deadman). Here: the two ways in, `/ws`
//! ([`handler`]) and a session over channels ([`session()`]).
//!
//! [`URGENT_PEEK_BYTES`]: transport::URGENT_PEEK_BYTES
//! [`PRIORITY_PER_S`]: transport::PRIORITY_PER_S
//! [`PRIORITY_BURST`]: transport::PRIORITY_BURST
//! [`PINGS_PER_S`]: transport::PINGS_PER_S
//! [`PING_BURST`]: transport::PING_BURST
//! [`MAX_WRITE_BUFFER`]: transport::MAX_WRITE_BUFFER
//! [`SENSOR_SAMPLES_PER_S`]: messages::SENSOR_SAMPLES_PER_S
//! [`SENSOR_BURST`]: messages::SENSOR_BURST

mod admission;
mod messages;
mod session;
mod transport;

use crate::server::conn::Peer;
use crate::server::error::ApiError;
use crate::server::state::AppState;
use axum::Extension;
use axum::extract::State;
use axum::extract::ws::{Message, WebSocketUpgrade};
use axum::http::HeaderMap;
use axum::response::Response;
use futures_util::{Sink, Stream, StreamExt};

/// `GET /ws`: check the Origin, take a client slot (making room if need be), then upgrade.
#[utoipa::path(get, path = "/ws", tag = "websocket",
    responses(
        (status = 101, description = "Switching to the WebSocket: hello first, then auth, commands and telemetry (the book's API chapter)"),
        (status = 403, description = "A foreign Origin"),
        (status = 503, description = "Every client slot holds an authenticated client")))]
pub(super) async fn handler(
    State(state): State<AppState>,
    peer: Option<Extension<Peer>>,
    headers: HeaderMap,
    ws: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    let slot = admission::admit(&state, peer.as_ref().map(|p| p.addr.ip()), &headers)?;
    // The TCP connection stays counted while the WebSocket lives, and is never closed to
    // make room for another connection (the slots above do that, for observers).
    let tcp = peer.map(|Extension(p)| p.slot);
    if let Some(t) = &tcp {
        t.upgraded();
    }
    let ws = transport::with_limits(ws, state.options().max_message_bytes);
    Ok(ws.on_upgrade(move |socket| {
        let (sink, stream) = socket.split();
        async move {
            session::run(state, slot, sink, stream).await;
            drop(tcp);
        }
    }))
}

/// One connection over any sink and stream (channels, in tests): it takes a client slot
/// like `/ws` does (returning at once when every slot holds an authenticated client), then
/// runs the session as `/ws` does.
pub async fn session<S, R>(state: AppState, sink: S, stream: R)
where
    S: Sink<Message> + Send + Unpin + 'static,
    S::Error: std::fmt::Display,
    R: Stream<Item = Result<Message, axum::Error>> + Send + Unpin + 'static,
{
    if let Some(slot) = admission::slot_for_channels(&state) {
        session::run(state, slot, sink, stream).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::server::{FakeControl, Token};
    use axum::extract::ws::Utf8Bytes;
    use serde_json::Value;
    use std::sync::Arc;
    use tokio::sync::mpsc;

    /// The session over plain channels: hello first, a bad message gets bad_request, auth
    /// and a command reach the controller, and closing the stream is the deadman.
    #[tokio::test]
    async fn session_over_channels() {
        let cfg = Config::default_config();
        let fake = Arc::new(FakeControl::new(&cfg).unwrap());
        let state = AppState::new(cfg, fake.clone(), Token::new("secret-token-0123"));
        let (in_tx, in_rx) = mpsc::channel::<Result<Message, axum::Error>>(8);
        let (out_tx, mut out_rx) = mpsc::channel::<Message>(64);
        let sink = futures_util::sink::unfold(out_tx, |tx, m: Message| async move {
            tx.send(m).await.map(|_| tx).map_err(|_| "closed")
        });
        let stream = futures_util::stream::unfold(in_rx, |mut rx| async move { rx.recv().await.map(|m| (m, rx)) });
        let task = tokio::spawn(session(state, Box::pin(sink), Box::pin(stream)));
        let mut next_json = async || loop {
            match out_rx.recv().await.unwrap() {
                Message::Text(t) => {
                    let v: Value = serde_json::from_str(t.as_str()).unwrap();
                    if v["type"] != "telemetry" {
                        return v;
                    }
                }
                _ => continue,
            }
        };
        assert_eq!(next_json().await["type"], "hello");
        let send = |s: &str| Ok(Message::Text(Utf8Bytes::from(s)));
        in_tx.send(send("{\"type\": \"command\", \"kappa\": 1e400}")).await.unwrap();
        assert_eq!(next_json().await["code"], "bad_request");
        in_tx.send(send(r#"{"type":"auth","token":"secret-token-0123"}"#)).await.unwrap();
        assert_eq!(next_json().await["role"], "operator");
        in_tx.send(send(r#"{"type":"command","kappa":40.0,"seq":3}"#)).await.unwrap();
        in_tx.send(send(r#"{"type":"command","kappa":"x"}"#)).await.unwrap();
        assert_eq!(next_json().await["code"], "bad_request");
        assert_eq!(fake.command_count(), 1);
        drop(in_tx);
        task.await.unwrap();
        assert_eq!(fake.stop_count(), 1);
    }
}
