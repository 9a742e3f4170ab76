//! The WebSocket transport: buffer and size limits of the upgrade, the rate limits on
//! incoming messages with the urgent peek that lets a stop or a clutch out past them, the
//! messages the server writes, and the close handshake.
//!
//! [`Inbound::frame`] decides what becomes of each incoming frame before any message is
//! handled: too big (close 1009), over the connection's rate (dropped), binary (refused),
//! a ping flood (close 1008), or a text message to handle, parsed.

use crate::server::metrics;
use crate::server::options::ServerOptions;
use crate::server::state::AppState;
use crate::wire::{ErrorMsg, ParseError, parse_object};
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocketUpgrade};
use futures_util::{Stream, StreamExt};
use serde_json::{Map, Value};
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio::time::Instant;

/// Hard transport limit on one message or frame [bytes]; above `max_message_bytes` but
/// below this, the message is read whole and refused with close code 1009.
const TRANSPORT_LIMIT: usize = 1 << 20;
/// Close code for a message too big to process (RFC 6455).
pub(super) const TOO_BIG: u16 = 1009;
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
/// Messages at most this long are read before the rate limits, so a stop, a clutch out
/// and a reset are never dropped behind a burst of commands [bytes].
pub const URGENT_PEEK_BYTES: usize = 4096;
/// Resets, clutch-ins and sensor drops a connection may send per second on average...
pub const PRIORITY_PER_S: f64 = 200.0;
/// ... and at once.
pub const PRIORITY_BURST: f64 = 50.0;

/// The upgrade with the transport's limits: frames and messages up to the larger of
/// [`TRANSPORT_LIMIT`] and `max_message_bytes`, and a bounded outgoing buffer.
pub(super) fn with_limits(ws: WebSocketUpgrade, max_message_bytes: usize) -> WebSocketUpgrade {
    let limit = TRANSPORT_LIMIT.max(max_message_bytes);
    ws.max_message_size(limit)
        .max_frame_size(limit)
        .read_buffer_size(READ_BUFFER)
        .write_buffer_size(WRITE_BUFFER)
        .max_write_buffer_size(MAX_WRITE_BUFFER.max(WRITE_BUFFER + limit))
}

/// A token bucket: `rate` per second on average, `burst` at once.
pub(super) struct Bucket {
    rate: f64,
    burst: f64,
    tokens: f64,
    last: Instant,
}

impl Bucket {
    pub(super) fn new(rate: f64, burst: f64) -> Bucket {
        Bucket { rate, burst: burst.max(1.0), tokens: burst.max(1.0), last: Instant::now() }
    }

    pub(super) fn take(&mut self) -> bool {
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

/// A wire message as a text frame.
pub(super) fn text(v: impl serde::Serialize) -> Message {
    Message::Text(Utf8Bytes::from(serde_json::to_string(&v).expect("a wire message serialises")))
}

/// An `error` message with its code.
pub(super) fn error(code: &str, message: impl Into<String>) -> Message {
    text(ErrorMsg::new(code, &message.into()))
}

/// A close frame.
pub(super) fn close(code: u16, reason: &'static str) -> Message {
    Message::Close(Some(CloseFrame { code, reason: Utf8Bytes::from_static(reason) }))
}

/// What to do after a message.
pub(super) enum Next {
    Continue,
    Close(u16, &'static str),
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

/// What becomes of one incoming frame.
pub(super) enum Frame {
    /// A text message within the limits, to handle (parsed, or why it does not parse).
    Message(Result<Map<String, Value>, ParseError>),
    /// Over the connection's rate: dropped.
    OverRate,
    /// A binary message within the limits: refused (the protocol is JSON text).
    Binary,
    /// More than [`PINGS_PER_S`] pings (burst [`PING_BURST`]): close the connection.
    PingFlood,
    /// A message over `max_message_bytes`: close the connection (1009).
    TooBig,
    /// A ping or pong within its rate: nothing to do.
    Control,
    /// The peer's close frame: the connection ends.
    Closed,
}

/// One connection's limits on what it sends: size, the message rate, the priority
/// messages' own budget, and pings.
pub(super) struct Inbound {
    max_message_bytes: usize,
    messages: Bucket,
    priority: Bucket,
    pings: Bucket,
}

impl Inbound {
    pub(super) fn new(opts: &ServerOptions) -> Inbound {
        Inbound {
            max_message_bytes: opts.max_message_bytes,
            messages: Bucket::new(opts.max_messages_per_s, opts.message_burst),
            pings: Bucket::new(PINGS_PER_S, PING_BURST),
            priority: Bucket::new(PRIORITY_PER_S, PRIORITY_BURST),
        }
    }

    /// What becomes of `msg`, from a connection that `holder()` says holds the lease or not.
    /// A short message is read first: a stop, a clutch out or a reset never waits behind (or
    /// is dropped with) a burst of commands. A long one over the rate is dropped unread.
    pub(super) fn frame(&mut self, msg: Message, holder: impl FnOnce() -> bool) -> Frame {
        match msg {
            Message::Text(t) if t.len() > self.max_message_bytes => Frame::TooBig,
            Message::Binary(b) if b.len() > self.max_message_bytes => Frame::TooBig,
            Message::Text(t) => {
                let parsed = (t.len() <= URGENT_PEEK_BYTES).then(|| parse_object(t.as_str()));
                let holder = holder();
                let allowed = match parsed.as_ref().and_then(|p| p.as_ref().ok()).map(|o| urgency(o, holder)) {
                    Some(Urgency::Urgent) => true,
                    Some(Urgency::Priority) => self.priority.take(),
                    _ => self.messages.take(),
                };
                if !allowed {
                    Frame::OverRate
                } else {
                    Frame::Message(parsed.unwrap_or_else(|| parse_object(t.as_str())))
                }
            }
            Message::Binary(_) if !self.messages.take() => Frame::OverRate,
            Message::Binary(_) => Frame::Binary,
            Message::Ping(_) | Message::Pong(_) if !self.pings.take() => Frame::PingFlood,
            Message::Ping(_) | Message::Pong(_) => Frame::Control,
            Message::Close(_) => Frame::Closed,
        }
    }
}

/// Whether a receive error is the transport refusing a frame over its limit (rather than
/// the peer breaking the protocol).
pub(super) fn too_long(e: &axum::Error) -> bool {
    e.to_string().to_ascii_lowercase().contains("too long")
}

/// Close the connection: queue the close frame (giving up after 1 s on a send side stuck
/// on a client that takes no data), then let the peer answer it (at most 1 s), so the
/// connection ends cleanly.
pub(super) async fn close_handshake<R>(out: &mpsc::Sender<Message>, stream: &mut R, code: u16, reason: &'static str)
where
    R: Stream<Item = Result<Message, axum::Error>> + Send + Unpin,
{
    if tokio::time::timeout(Duration::from_secs(1), out.send(close(code, reason))).await.is_err() {
        return;
    }
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        while let Some(Ok(m)) = stream.next().await {
            if matches!(m, Message::Close(_)) {
                break;
            }
        }
    })
    .await;
}

/// A connection closed for not reading (or for flooding pings): counted, and logged at
/// a bounded rate.
pub(super) fn dropped(state: &AppState, why: &str) {
    state.counters().ws_dropped.fetch_add(1, Ordering::Relaxed);
    if let Some(n) = state.inner.logs.ws_dropped.hit() {
        tracing::warn!("WebSocket client closed: {why}{}", metrics::more(n));
    }
}
