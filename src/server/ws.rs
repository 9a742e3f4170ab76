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

use super::AppState;
use super::auth::Acquire;
use super::conn::Peer;
use super::slots::{Take, WsSlot};
use crate::wire::{
    AuthReply, ErrorMsg, Hello, LeaseLost, ParseError, Stopped, parse_any_command, parse_object, parse_sensor,
};
use axum::Extension;
use axum::extract::State;
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocketUpgrade, close_code};
use axum::http::{HeaderMap, header};
use axum::response::{IntoResponse, Response};
use futures_util::{Sink, SinkExt, Stream, StreamExt};
use serde_json::{Map, Value};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::{Notify, mpsc};
use tokio::time::Instant;

/// Hard transport limit on one message or frame [bytes]; above `max_message_bytes` but
/// below this, the message is read whole and refused with close code 1009.
const TRANSPORT_LIMIT: usize = 1 << 20;
/// Close code for a message too big to process (RFC 6455).
const TOO_BIG: u16 = 1009;
/// Outgoing bytes buffered before a write to the socket is attempted.
const WRITE_BUFFER: usize = 8 * 1024;
/// Most outgoing bytes buffered for one connection (replies, telemetry, pongs): a client
/// that lets this fill takes no data and is closed; a pong that does not fit waits (one).
pub const MAX_WRITE_BUFFER: usize = 256 * 1024;
/// Incoming bytes read from the socket at once.
const READ_BUFFER: usize = 16 * 1024;
/// Pings (and unsolicited pongs) a connection may send per second on average...
pub const PINGS_PER_S: f64 = 20.0;
/// ... and at once.
pub const PING_BURST: f64 = 100.0;
/// Shape sensor samples a sensor session may send per second on average...
pub const SENSOR_SAMPLES_PER_S: f64 = 1000.0;
/// ... and at once.
pub const SENSOR_BURST: f64 = 200.0;
/// Messages at most this long are read before the rate limits, so a stop, a clutch out
/// and a reset are never dropped behind a burst of commands [bytes].
pub const URGENT_PEEK_BYTES: usize = 4096;
/// Resets, clutch-ins and sensor drops a connection may send per second on average...
pub const PRIORITY_PER_S: f64 = 200.0;
/// ... and at once.
pub const PRIORITY_BURST: f64 = 50.0;
/// A sensor session over its rate is told so at most this often.
const RATE_NOTICE_PERIOD: Duration = Duration::from_secs(1);
/// The reply to a sensor's accepted `auth`.
const SENSOR_AUTH: AuthReply = AuthReply { kind: "auth", ok: true, role: "sensor" };

/// `GET /ws`: check the Origin, take a client slot (making room if need be), then upgrade.
pub(super) async fn handler(
    State(state): State<AppState>,
    peer: Option<Extension<Peer>>,
    headers: HeaderMap,
    ws: WebSocketUpgrade,
) -> Response {
    let ip = peer.as_ref().map(|p| p.addr.ip());
    let from = || ip.map(|i| i.to_string()).unwrap_or_default();
    // The guard refuses a request with more than one Origin; this one is the only one.
    if let Some(origin) = headers.get(header::ORIGIN) {
        let cfg = state.config();
        let ok = origin
            .to_str()
            .is_ok_and(|o| cfg.server.allowed_origins.iter().any(|a| a.eq_ignore_ascii_case(o.trim_end_matches('/'))));
        if !ok {
            if let Some(n) = state.inner.logs.refused.hit() {
                tracing::warn!(origin = ?origin, "WebSocket from a foreign origin refused{}", super::metrics::more(n));
            }
            return super::rest::ApiError::Forbidden("origin not allowed".into()).into_response();
        }
    }
    let conn = state.inner.next_conn.fetch_add(1, Ordering::Relaxed);
    let slot = match state.inner.ws_slots.take(conn, ip) {
        Take::Free(s) => s,
        Take::Shed(s) => {
            state.counters().ws_shed.fetch_add(1, Ordering::Relaxed);
            if let Some(n) = state.inner.logs.ws_full.hit() {
                let line = "WebSocket clients at max_clients: the oldest unauthenticated observer makes room";
                tracing::warn!("{line} for one from {}{}", from(), super::metrics::more(n));
            }
            s
        }
        Take::Full => {
            state.counters().ws_refused.fetch_add(1, Ordering::Relaxed);
            if let Some(n) = state.inner.logs.ws_full.hit() {
                let line = "WebSocket client refused: every slot holds an authenticated client";
                tracing::warn!("{line} ({} from {}){}", state.options().max_clients, from(), super::metrics::more(n));
            }
            return super::rest::ApiError::Unavailable("too many WebSocket clients".into()).into_response();
        }
    };
    // The TCP connection stays counted while the WebSocket lives, and is never closed to
    // make room for another connection (the slots above do that, for observers).
    let tcp = peer.map(|Extension(p)| p.slot);
    if let Some(t) = &tcp {
        t.upgraded();
    }
    let limit = TRANSPORT_LIMIT.max(state.options().max_message_bytes);
    ws.max_message_size(limit)
        .max_frame_size(limit)
        .read_buffer_size(READ_BUFFER)
        .write_buffer_size(WRITE_BUFFER)
        .max_write_buffer_size(MAX_WRITE_BUFFER.max(WRITE_BUFFER + limit))
        .on_upgrade(move |socket| {
            let (sink, stream) = socket.split();
            async move {
                run(state, slot, sink, stream).await;
                drop(tcp);
            }
        })
}

/// A token bucket: `rate` per second on average, `burst` at once.
struct Bucket {
    rate: f64,
    burst: f64,
    tokens: f64,
    last: Instant,
}

impl Bucket {
    fn new(rate: f64, burst: f64) -> Bucket {
        Bucket { rate, burst: burst.max(1.0), tokens: burst.max(1.0), last: Instant::now() }
    }

    fn take(&mut self) -> bool {
        let now = Instant::now();
        self.tokens = (self.tokens + (now - self.last).as_secs_f64() * self.rate).min(self.burst);
        self.last = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

fn text(v: impl serde::Serialize) -> Message {
    Message::Text(Utf8Bytes::from(serde_json::to_string(&v).expect("a wire message serialises")))
}

fn error(code: &str, message: impl Into<String>) -> Message {
    text(ErrorMsg::new(code, &message.into()))
}

fn close(code: u16, reason: &'static str) -> Message {
    Message::Close(Some(CloseFrame { code, reason: Utf8Bytes::from_static(reason) }))
}

/// One connection, split into a send task (hello, replies, telemetry, pings, lease_lost)
/// and a receive loop. Generic over the sink and stream so it runs over channels too; it
/// takes a client slot like `/ws` does (returning at once when every slot holds an
/// authenticated client).
pub async fn session<S, R>(state: AppState, sink: S, stream: R)
where
    S: Sink<Message> + Send + Unpin + 'static,
    S::Error: std::fmt::Display,
    R: Stream<Item = Result<Message, axum::Error>> + Send + Unpin + 'static,
{
    let conn = state.inner.next_conn.fetch_add(1, Ordering::Relaxed);
    match state.inner.ws_slots.take(conn, None) {
        Take::Free(slot) | Take::Shed(slot) => run(state, slot, sink, stream).await,
        Take::Full => {}
    }
}

async fn run<S, R>(state: AppState, slot: WsSlot, sink: S, stream: R)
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
    let mut conn_state = Conn {
        state: state.clone(),
        conn,
        lost,
        out: out_tx,
        bad_tokens: 0,
        slot,
        role: Role::Observer,
        samples: Bucket::new(SENSOR_SAMPLES_PER_S, SENSOR_BURST),
        rate_notice: None,
        sensor_dropped: Arc::new(Notify::new()),
    };
    conn_state.receive(stream).await;
    if conn_state.role == Role::Sensor {
        let mut held = shared.sensor_session.lock().unwrap_or_else(|e| e.into_inner());
        if held.as_ref().is_some_and(|s| s.conn == conn) {
            *held = None;
            tracing::info!(conn, "shape sensor disconnected");
        }
    }

    // Deadman: the operator gone means hold now.
    if shared.lease.release(conn) {
        tracing::warn!(conn, "operator disconnected: holding");
        shared.control.stop();
        note_lease(&shared.control, "released", conn);
    }
    drop(conn_state);
    // The send task ends once the reply channel is closed (after a final close frame).
    if tokio::time::timeout(Duration::from_secs(1), sender).await.is_err() {
        tracing::debug!(conn, "send task did not finish; aborted");
        abort.abort();
    }
    shared.counters.ws_clients.fetch_sub(1, Ordering::AcqRel);
    tracing::debug!(conn, "WebSocket client disconnected");
}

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
            _ = super::until_true(&mut shutdown) => {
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

/// A connection closed for not reading (or for flooding pings): counted, and logged at
/// a bounded rate.
fn dropped(state: &AppState, why: &str) {
    state.counters().ws_dropped.fetch_add(1, Ordering::Relaxed);
    if let Some(n) = state.inner.logs.ws_dropped.hit() {
        tracing::warn!("WebSocket client closed: {why}{}", super::metrics::more(n));
    }
}

/// The receive side of one connection.
struct Conn {
    state: AppState,
    conn: u64,
    lost: Arc<Notify>,
    out: mpsc::Sender<Message>,
    bad_tokens: u32,
    slot: WsSlot,
    /// Observer (or operator: that is the lease's to say) or sensor session.
    role: Role,
    /// A sensor session's samples.
    samples: Bucket,
    /// When a sensor session was last told `rate_limited`.
    rate_notice: Option<Instant>,
    /// Notified when the operator drops this sensor session.
    sensor_dropped: Arc<Notify>,
}

/// How a message meets the rate limits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Urgency {
    /// A stop (the lease holder's, or one with a token) or a clutch out: never limited.
    Urgent,
    /// A reset, a clutch in, a sensor drop: a bucket of their own, never behind commands.
    Priority,
    /// Everything else: the connection's message rate.
    Normal,
}

/// The urgency of message `obj` from a connection that `holder` (holds the lease) or not.
fn urgency(obj: &Map<String, Value>, holder: bool) -> Urgency {
    match obj.get("type").and_then(Value::as_str) {
        Some("stop") if holder || obj.contains_key("token") => Urgency::Urgent,
        Some("clutch") if holder && obj.get("engaged") == Some(&Value::Bool(false)) => Urgency::Urgent,
        Some("reset" | "clutch" | "drop_sensor") if holder => Urgency::Priority,
        _ => Urgency::Normal,
    }
}

/// What a connection authenticated as, besides the operator (whom the lease names).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    /// Not authenticated, or the operator, or an operator that lost the lease.
    Observer,
    /// A shape sensor: sends `sensor` samples only.
    Sensor,
}

/// What to do after a message.
enum Next {
    Continue,
    Close(u16, &'static str),
}

impl Conn {
    async fn reply(&self, m: Message) {
        let _ = self.out.send(m).await;
    }

    async fn reject(&self, code: &str, message: impl Into<String>) {
        self.state.counters().ws_rejected.fetch_add(1, Ordering::Relaxed);
        if self.role == Role::Sensor && code == "bad_request" {
            self.state.counters().ws_sensor_rejected.fetch_add(1, Ordering::Relaxed);
        }
        self.reply(error(code, message)).await;
    }

    async fn receive<R>(&mut self, mut stream: R)
    where
        R: Stream<Item = Result<Message, axum::Error>> + Send + Unpin,
    {
        let opts = self.state.options().clone();
        let mut bucket = Bucket::new(opts.max_messages_per_s, opts.message_burst);
        let mut pings = Bucket::new(PINGS_PER_S, PING_BURST);
        let mut priority = Bucket::new(PRIORITY_PER_S, PRIORITY_BURST);
        let mut shutdown = self.state.inner.shutdown.subscribe();
        let shed = self.slot.shed.clone();
        let sensor_dropped = self.sensor_dropped.clone();
        let next = loop {
            let item = tokio::select! {
                r = tokio::time::timeout(opts.idle_timeout, stream.next()) => r,
                _ = self.out.closed() => return, // the send side is gone
                _ = super::until_true(&mut shutdown) => break Next::Close(close_code::AWAY, "server shutting down"),
                _ = shed.notified() => break Next::Close(close_code::AGAIN, "server full: room made for a new client"),
                _ = sensor_dropped.notified() => break Next::Close(close_code::POLICY, "sensor dropped by the operator"),
            };
            let msg = match item {
                Err(_) => break Next::Close(close_code::AWAY, "idle: no message or pong"),
                Ok(None) => return,
                Ok(Some(Err(e))) => {
                    // The transport refused the frame (over 1 MiB) or the peer broke the protocol.
                    let big = e.to_string().to_ascii_lowercase().contains("too long");
                    tracing::debug!(conn = self.conn, error = %e, "WebSocket receive failed");
                    if big {
                        break Next::Close(TOO_BIG, "message over 64 KiB");
                    }
                    return;
                }
                Ok(Some(Ok(m))) => m,
            };
            let step = match msg {
                Message::Text(t) if t.len() > opts.max_message_bytes => Next::Close(TOO_BIG, "message over 64 KiB"),
                Message::Binary(b) if b.len() > opts.max_message_bytes => Next::Close(TOO_BIG, "message over 64 KiB"),
                Message::Text(t) => {
                    // A short message is read first: a stop, a clutch out or a reset never
                    // waits behind (or is dropped with) a burst of commands. A long one
                    // over the rate is dropped unread.
                    let parsed = (t.len() <= URGENT_PEEK_BYTES).then(|| parse_object(t.as_str()));
                    let holder = self.role != Role::Sensor && self.state.inner.lease.is_holder(self.conn);
                    let allowed = match parsed.as_ref().and_then(|p| p.as_ref().ok()).map(|o| urgency(o, holder)) {
                        Some(Urgency::Urgent) => true,
                        Some(Urgency::Priority) => priority.take(),
                        _ => bucket.take(),
                    };
                    if !allowed {
                        self.over_rate().await;
                        Next::Continue
                    } else {
                        match parsed {
                            Some(p) => self.handle_parsed(p).await,
                            None => self.handle_parsed(parse_object(t.as_str())).await,
                        }
                    }
                }
                Message::Binary(_) if !bucket.take() => {
                    self.over_rate().await;
                    Next::Continue
                }
                Message::Binary(_) => {
                    self.reject("bad_request", "binary frames are not accepted; send JSON text").await;
                    Next::Continue
                }
                Message::Ping(_) | Message::Pong(_) if !pings.take() => {
                    dropped(&self.state, "it floods pings");
                    Next::Close(close_code::POLICY, "too many pings")
                }
                Message::Ping(_) | Message::Pong(_) => Next::Continue,
                Message::Close(_) => return,
            };
            if let Next::Close(..) = step {
                break step;
            }
        };
        if let Next::Close(code, reason) = next {
            if code == TOO_BIG {
                self.state.counters().ws_rejected.fetch_add(1, Ordering::Relaxed);
            }
            tracing::debug!(conn = self.conn, code, reason, "closing WebSocket");
            if tokio::time::timeout(Duration::from_secs(1), self.out.send(close(code, reason))).await.is_err() {
                return; // the send side is stuck on a client that takes no data
            }
            // Let the peer answer the close frame, so the connection ends cleanly.
            let _ = tokio::time::timeout(Duration::from_secs(1), async {
                while let Some(Ok(m)) = stream.next().await {
                    if matches!(m, Message::Close(_)) {
                        break;
                    }
                }
            })
            .await;
        }
    }

    /// A message over the connection's rate: dropped, and said (to a sensor session at
    /// most once a second).
    async fn over_rate(&mut self) {
        if self.role == Role::Sensor {
            self.sensor_over_rate().await;
        } else {
            self.reject("rate_limited", "too many messages; this one was dropped").await;
        }
    }

    async fn handle_parsed(&mut self, parsed: Result<Map<String, Value>, ParseError>) -> Next {
        let obj = match parsed {
            Ok(o) => o,
            Err(ParseError::NotObject(_)) => {
                self.reject("bad_request", "expected a JSON object with a \"type\"").await;
                return Next::Continue;
            }
            Err(e) => {
                self.reject("bad_request", e.to_string()).await;
                return Next::Continue;
            }
        };
        let ty = match obj.get("type") {
            Some(Value::String(s)) => s.as_str(),
            Some(_) => {
                self.reject("bad_request", "\"type\" must be a string").await;
                return Next::Continue;
            }
            None => {
                self.reject("bad_request", "missing field \"type\"").await;
                return Next::Continue;
            }
        };
        if self.role == Role::Sensor && matches!(ty, "auth" | "command" | "stop" | "reset" | "clutch" | "drop_sensor") {
            self.reject(
                "not_operator",
                format!("this is a sensor session: it sends only sensor samples; {ty} needs a connection of its own"),
            )
            .await;
            return Next::Continue;
        }
        match ty {
            "auth" => self.auth(&obj).await,
            "sensor" => self.sensor(&obj).await,
            "stop" => self.stop(&obj).await,
            "command" | "reset" | "clutch" | "drop_sensor" => {
                if !self.state.inner.lease.is_holder(self.conn) {
                    self.reject("not_operator", format!("{ty} needs the operator lease: send auth with the token"))
                        .await;
                    return Next::Continue;
                }
                match ty {
                    "command" => return self.command(&obj).await,
                    "clutch" => return self.clutch(&obj).await,
                    "drop_sensor" => return self.drop_sensor(&obj).await,
                    other => {
                        if let Some(k) = obj.keys().find(|k| *k != "type") {
                            self.reject("bad_request", format!("unknown field {k:?}")).await;
                            return Next::Continue;
                        }
                        debug_assert_eq!(other, "reset");
                        tracing::info!(conn = self.conn, "operator reset");
                        self.state.inner.control.reset();
                    }
                }
                Next::Continue
            }
            other => {
                let shown: String = other.chars().take(40).collect();
                self.reject(
                    "bad_request",
                    format!(
                        "unknown message type {shown:?}; expected auth, command, stop, reset, clutch, drop_sensor or sensor"
                    ),
                )
                .await;
                Next::Continue
            }
        }
    }

    /// `auth`: the operator's (the lease), or with `"role": "sensor"` a sensor session's
    /// (no lease; `take_over: true` refused as `bad_request`, see the module's notes).
    async fn auth(&mut self, obj: &Map<String, Value>) -> Next {
        if let Some(k) = obj.keys().find(|k| !matches!(k.as_str(), "type" | "token" | "take_over" | "role")) {
            self.reject("bad_request", format!("unknown field {k:?}")).await;
            return Next::Continue;
        }
        let token = match obj.get("token") {
            Some(Value::String(s)) => s.as_str(),
            _ => {
                self.reject("bad_request", "auth needs \"token\", a string").await;
                return Next::Continue;
            }
        };
        let take_over = match obj.get("take_over") {
            None | Some(Value::Null) => false,
            Some(Value::Bool(b)) => *b,
            Some(_) => {
                self.reject("bad_request", "\"take_over\" must be true or false").await;
                return Next::Continue;
            }
        };
        let sensor = match obj.get("role") {
            None => false,
            Some(Value::String(r)) if r == "operator" => false,
            Some(Value::String(r)) if r == "sensor" => true,
            Some(_) => {
                self.reject("bad_request", "\"role\" must be \"operator\" (the default) or \"sensor\"").await;
                return Next::Continue;
            }
        };
        if sensor && take_over {
            self.reject("bad_request", "\"take_over\" is the operator's: a sensor session holds no lease").await;
            return Next::Continue;
        }
        if sensor && self.state.inner.lease.is_holder(self.conn) {
            self.reject(
                "bad_request",
                "this connection holds the operator lease: a sensor needs a connection of its own",
            )
            .await;
            return Next::Continue;
        }
        let observer = AuthReply::OBSERVER;
        if sensor {
            return self.sensor_auth(token).await;
        }
        let expected = self.state.inner.token.clone();
        if let Err(next) = self.check_token(token, &expected, Some(text(observer)), "wrong operator token", false).await
        {
            return next;
        }
        let shared = &self.state.inner;
        match shared.lease.acquire(self.conn, &self.lost, take_over) {
            Acquire::Granted => {
                tracing::info!(conn = self.conn, "operator authenticated");
                note_lease(&shared.control, "granted", self.conn);
                self.reply(text(AuthReply::OPERATOR)).await;
            }
            Acquire::TookOver => {
                tracing::warn!(conn = self.conn, "operator lease taken over: holding");
                shared.control.stop();
                note_lease(&shared.control, "taken_over", self.conn);
                self.reply(text(AuthReply::OPERATOR)).await;
            }
            Acquire::Held => {
                self.reply(text(observer)).await;
                self.reject(
                    "lease_held",
                    "another operator holds the lease; send auth with \"take_over\": true to take it",
                )
                .await;
            }
        }
        Next::Continue
    }

    /// A sensor session's `auth`: the trackers' credential (never the operator's), one
    /// session at a time (`sensor_held`); refused (`sensor_disabled`) when the server was
    /// started without one.
    async fn sensor_auth(&mut self, token: &str) -> Next {
        let observer = text(AuthReply::OBSERVER);
        let Some(expected) = self.state.options().sensor_token.clone() else {
            self.reply(observer).await;
            self.reject(
                "sensor_disabled",
                "WebSocket sensors are off: the server was started without TENDON_TELEOP_SENSOR_TOKEN",
            )
            .await;
            return Next::Continue;
        };
        if let Err(next) = self.check_token(token, &expected, Some(observer.clone()), "wrong sensor token", false).await
        {
            return next;
        }
        let shared = &self.state.inner;
        let held = {
            let mut session = shared.sensor_session.lock().unwrap_or_else(|e| e.into_inner());
            match session.as_ref() {
                Some(s) if s.conn != self.conn => Some(s.addr),
                _ => {
                    let addr = self.slot.addr;
                    *session =
                        Some(super::SensorSession { conn: self.conn, addr, dropped: self.sensor_dropped.clone() });
                    None
                }
            }
        };
        if let Some(addr) = held {
            self.reply(observer).await;
            self.reject("sensor_held", format!("a sensor session from {addr} is open: one at a time")).await;
            return Next::Continue;
        }
        tracing::info!(conn = self.conn, addr = %self.slot.addr, "shape sensor authenticated");
        self.role = Role::Sensor;
        self.reply(text(SENSOR_AUTH)).await;
        Next::Continue
    }

    /// A token presented by `auth` or `stop`, the one place tokens are checked, against
    /// `expected`. From an address backed off for wrong tokens an auth's token is not
    /// compared at all (`rate_limited`, saying truly whether this connection or another at
    /// its address sent the wrong ones; not counted against the connection); a stop's
    /// (`always`) is compared anyway: the right one is honoured, a wrong one closes the
    /// connection (one guess a connection while backed off). A wrong token backs the
    /// address off further (`bad_token`, with `wrong` as the message), sends `before`
    /// (auth's reply) and then the error, and counts towards the connection's 20; the
    /// right token marks the client authenticated (it keeps its slot) and never counts. A
    /// wrong token never costs a connection the lease it holds. `Err` is what to do next.
    async fn check_token(
        &mut self,
        token: &str,
        expected: &super::Token,
        before: Option<Message>,
        wrong: &str,
        always: bool,
    ) -> Result<(), Next> {
        let shared = &self.state.inner;
        let addr = self.slot.addr;
        let backed_off = shared.backoff.check(addr).err();
        if let (Some(wait), false) = (backed_off, always) {
            shared.counters.auth_backed_off.fetch_add(1, Ordering::Relaxed);
            if let Some(n) = shared.logs.backed_off.hit() {
                tracing::warn!(
                    conn = self.conn,
                    "token from {addr} refused unchecked: backed off{}",
                    super::metrics::more(n)
                );
            }
            let secs = wait.as_secs_f64().ceil().max(1.0);
            let why = if self.bad_tokens == 0 {
                format!("another client at this address sent wrong tokens; retry in {secs} s")
            } else {
                format!("too many wrong tokens from this address; retry in {secs} s")
            };
            if let Some(m) = before {
                self.reply(m).await;
            }
            self.reject("rate_limited", why).await;
            return Err(Next::Continue);
        }
        if expected.matches(token) {
            self.slot.authenticated();
            return Ok(());
        }
        shared.backoff.fail(addr);
        shared.counters.auth_failures.fetch_add(1, Ordering::Relaxed);
        if let Some(n) = shared.logs.auth_failed.hit() {
            tracing::warn!(conn = self.conn, "wrong token from {addr}{}", super::metrics::more(n));
        }
        self.bad_tokens += 1;
        if let Some(m) = before {
            self.reply(m).await;
        }
        self.reject("bad_token", wrong.to_string()).await;
        if self.bad_tokens >= 20 || backed_off.is_some() {
            Err(Next::Close(close_code::POLICY, "too many wrong tokens"))
        } else {
            Err(Next::Continue)
        }
    }

    /// `stop`: the operator's, or anyone's with the operator token. The lease holder needs
    /// no token (and gets no reply: telemetry shows `holding`). Another connection's
    /// `"token"` is always compared, whatever the address's back-off: the right one holds
    /// the controller, is counted (`ws_token_stops_total`) and answered `stopped`; a wrong
    /// one is `bad_token` and counts as a wrong token of this connection (see
    /// [`Conn::check_token`]). Without a token: `not_operator`.
    async fn stop(&mut self, obj: &Map<String, Value>) -> Next {
        let holder = self.state.inner.lease.is_holder(self.conn);
        let token = match obj.get("token") {
            None => None,
            Some(Value::String(s)) => Some(s.as_str()),
            Some(_) if !holder => {
                self.reject("bad_request", "stop's \"token\" must be a string").await;
                return Next::Continue;
            }
            Some(_) => None,
        };
        if holder {
            // The lease holder's stop never fails, whatever else it carries; it also
            // acknowledges a token stop, so its commands are taken again.
            tracing::info!(conn = self.conn, "operator stop");
            self.state.inner.control.stop();
            let _ = self.state.inner.token_stopped.compare_exchange(self.conn, 0, Ordering::AcqRel, Ordering::Relaxed);
            if let Some(k) = obj.keys().find(|k| !matches!(k.as_str(), "type" | "token")) {
                // Stopped all the same: a stop is never refused for what else it carries.
                self.reject("bad_request", format!("unknown field {k:?} (ignored: stopped)")).await;
            }
            return Next::Continue;
        }
        let Some(token) = token else {
            self.reject("not_operator", "stop needs the operator lease or the token: send stop with \"token\"").await;
            return Next::Continue;
        };
        let expected = self.state.inner.token.clone();
        if let Err(next) = self.check_token(token, &expected, None, "wrong operator token: not stopped", true).await {
            return next;
        }
        let shared = &self.state.inner;
        tracing::warn!(conn = self.conn, "stop on the token from a non-operator: holding");
        shared.control.stop();
        // The operator's steady command stream must not resume at once: its commands are
        // refused until it acknowledges with a stop of its own.
        shared.token_stopped.store(shared.lease.holder().unwrap_or(0), Ordering::Release);
        shared.counters.ws_token_stops.fetch_add(1, Ordering::Relaxed);
        self.reply(text(Stopped::BY_TOKEN)).await;
        if let Some(k) = obj.keys().find(|k| !matches!(k.as_str(), "type" | "token")) {
            // Stopped all the same: a stop is never refused for what else it carries.
            self.reject("bad_request", format!("unknown field {k:?} (ignored: stopped)")).await;
        }
        Next::Continue
    }

    /// `drop_sensor`: the operator drops the tracker session (closed, code 1008); the
    /// controller ignores its samples and takes its correction away. `no_sensor` when
    /// no tracker session is open.
    async fn drop_sensor(&mut self, obj: &Map<String, Value>) -> Next {
        if let Some(k) = obj.keys().find(|k| *k != "type") {
            self.reject("bad_request", format!("unknown field {k:?}")).await;
            return Next::Continue;
        }
        let shared = &self.state.inner;
        let session = shared.sensor_session.lock().unwrap_or_else(|e| e.into_inner()).take();
        match session {
            Some(s) => {
                tracing::warn!(conn = self.conn, sensor = s.conn, addr = %s.addr, "operator dropped the shape sensor");
                shared.control.drop_sensor(s.conn);
                s.dropped.notify_one();
            }
            None => self.reject("no_sensor", "no sensor session is open").await,
        }
        Next::Continue
    }

    /// `sensor`: a sensor session's sample, parsed and passed to the controller (no reply);
    /// from any other connection `not_sensor`; over the session's rate, dropped.
    async fn sensor(&mut self, obj: &Map<String, Value>) -> Next {
        if self.role != Role::Sensor {
            self.reject(
                "not_sensor",
                "sensor samples need a sensor session: send auth with the token and \"role\": \"sensor\"",
            )
            .await;
            return Next::Continue;
        }
        if !self.samples.take() {
            self.sensor_over_rate().await;
            return Next::Continue;
        }
        let cfg = self.state.config();
        match parse_sensor(obj, cfg.is_spatial(), cfg.n_sections()) {
            Ok((q, t)) => {
                self.state.inner.control.sensor(q, t, self.conn);
                self.state.counters().ws_sensor_samples.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => self.reject("bad_request", e.to_string()).await,
        }
        Next::Continue
    }

    /// A sensor session's message dropped over a rate limit: counted, and answered
    /// `rate_limited` at most once per [`RATE_NOTICE_PERIOD`].
    async fn sensor_over_rate(&mut self) {
        let counters = self.state.counters();
        counters.ws_rejected.fetch_add(1, Ordering::Relaxed);
        counters.ws_sensor_dropped.fetch_add(1, Ordering::Relaxed);
        let now = Instant::now();
        if self.rate_notice.is_none_or(|t| now - t >= RATE_NOTICE_PERIOD) {
            self.rate_notice = Some(now);
            let m = format!(
                "more than {SENSOR_SAMPLES_PER_S} sensor samples a second (burst {SENSOR_BURST}): the excess is \
                 dropped (this notice at most once a second)"
            );
            self.reply(error("rate_limited", m)).await;
        }
    }

    async fn command(&mut self, obj: &Map<String, Value>) -> Next {
        let cfg = self.state.config();
        match parse_any_command(obj, cfg.is_spatial(), cfg.n_sections(), cfg.n_tendons(), &["type", "seq"]) {
            Ok(_) if self.state.inner.token_stopped.load(Ordering::Acquire) == self.conn => {
                self.reject(
                    "stopped",
                    "stopped by a client with the token: send stop to acknowledge, then command again",
                )
                .await;
            }
            Ok(c) => {
                // A master device's glitch: a scaled delta beyond max_tip_step is clipped to
                // it by the controller (counted in telemetry's tip_clipped); said and counted here.
                if let Some(crate::wire::TipCommand::Delta(d)) = c.tip {
                    let (scale, max) = (cfg.controller.motion_scale, cfg.controller.max_tip_step);
                    let norm = d.iter().map(|v| (v * scale).powi(2)).sum::<f64>().sqrt();
                    if norm > max {
                        self.state.counters().ws_tip_deltas_clipped.fetch_add(1, Ordering::Relaxed);
                        let m = format!(
                            "tip_delta of {:.3} mm (x motion_scale {scale}) clipped to controller.max_tip_step = {:.3} mm",
                            norm * 1e3,
                            max * 1e3
                        );
                        self.reply(text(ErrorMsg::new("tip_delta_clipped", &m))).await;
                    }
                }
                self.state.inner.control.command(c);
                self.state.counters().ws_commands.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => self.reject("bad_request", e.to_string()).await,
        }
        Next::Continue
    }

    /// `clutch`: `{"type": "clutch", "engaged": true|false}` from the operator. Out, tip
    /// deltas move nothing and the target follows the tip; in, deltas move it again from
    /// where the tip is.
    async fn clutch(&mut self, obj: &Map<String, Value>) -> Next {
        if let Some(k) = obj.keys().find(|k| !matches!(k.as_str(), "type" | "engaged")) {
            self.reject("bad_request", format!("unknown field {k:?}")).await;
            return Next::Continue;
        }
        match obj.get("engaged") {
            Some(Value::Bool(b)) => self.state.inner.control.clutch(*b),
            _ => self.reject("bad_request", "clutch needs \"engaged\": true or false").await,
        }
        Next::Continue
    }
}

/// A lease change, for a recording's `/event` channel (nothing when not recording).
fn note_lease(control: &Arc<dyn super::ControlPort>, action: &str, conn: u64) {
    if let Some(r) = control.recorder() {
        if r.is_recording() {
            r.note(crate::record::Note::Event("lease", serde_json::json!({"action": action, "conn": conn})));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::server::{FakeControl, Token};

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
