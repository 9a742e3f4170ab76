//! What a session's messages do: `auth` (the operator lease, or a sensor session),
//! `stop`, `command`, `clutch`, `reset`, `drop_sensor` and `sensor`, each checked in full
//! before anything reaches the controller (the protocol is [`super`]'s notes).

use super::admission::{self, TokenCheck};
use super::transport::{Bucket, Next, error, text};
use crate::server::auth::{Acquire, Token};
use crate::server::control_port::ControlPort;
use crate::server::slots::WsSlot;
use crate::server::state::{AppState, SensorSession};
use crate::wire::{AuthReply, ErrorMsg, HandoverReply, ParseError, Stopped, parse_any_command, parse_sensor};
use axum::extract::ws::{Message, close_code};
use serde_json::{Map, Value};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::{Notify, mpsc};
use tokio::time::Instant;

/// Shape sensor samples a sensor session may send per second on average...
pub const SENSOR_SAMPLES_PER_S: f64 = 1000.0;
/// ... and at once.
pub const SENSOR_BURST: f64 = 200.0;
/// A sensor session over its rate is told so at most this often.
const RATE_NOTICE_PERIOD: Duration = Duration::from_secs(1);
/// The reply to a sensor's accepted `auth`.
const SENSOR_AUTH: AuthReply = AuthReply { kind: "auth", ok: true, role: "sensor" };

/// The receive side of one connection: what it has authenticated as, and its answers.
pub(super) struct Client {
    pub(super) state: AppState,
    pub(super) conn: u64,
    lost: Arc<Notify>,
    /// The send side's queue: replies, and the close frame.
    pub(super) out: mpsc::Sender<Message>,
    bad_tokens: u32,
    pub(super) slot: WsSlot,
    /// Observer (or operator: that is the lease's to say) or sensor session.
    pub(super) role: Role,
    /// A sensor session's samples.
    samples: Bucket,
    /// When a sensor session was last told `rate_limited`.
    rate_notice: Option<Instant>,
    /// Notified when the operator drops this sensor session.
    pub(super) sensor_dropped: Arc<Notify>,
}

/// What a connection authenticated as, besides the operator (whom the lease names).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Role {
    /// Not authenticated, or the operator, or an operator that lost the lease.
    Observer,
    /// A shape sensor: sends `sensor` samples only.
    Sensor,
}

impl Client {
    /// A new session's client on `slot`, an observer until it authenticates; `lost` is
    /// notified when another operator takes its lease over, `out` is its send side.
    pub(super) fn new(state: AppState, slot: WsSlot, lost: Arc<Notify>, out: mpsc::Sender<Message>) -> Client {
        Client {
            state,
            conn: slot.conn,
            lost,
            out,
            bad_tokens: 0,
            slot,
            role: Role::Observer,
            samples: Bucket::new(SENSOR_SAMPLES_PER_S, SENSOR_BURST),
            rate_notice: None,
            sensor_dropped: Arc::new(Notify::new()),
        }
    }

    async fn reply(&self, m: Message) {
        let _ = self.out.send(m).await;
    }

    pub(super) async fn reject(&self, code: &str, message: impl Into<String>) {
        self.state.counters().ws_rejected.fetch_add(1, Ordering::Relaxed);
        if self.role == Role::Sensor && code == "bad_request" {
            self.state.counters().ws_sensor_rejected.fetch_add(1, Ordering::Relaxed);
        }
        self.reply(error(code, message)).await;
    }

    /// A message over the connection's rate: dropped, and said (to a sensor session at
    /// most once a second).
    pub(super) async fn over_rate(&mut self) {
        if self.role == Role::Sensor {
            self.sensor_over_rate().await;
        } else {
            self.reject("rate_limited", "too many messages; this one was dropped").await;
        }
    }

    /// One text message (parsed, or why it does not parse): dispatched by its `type`.
    pub(super) async fn handle_parsed(&mut self, parsed: Result<Map<String, Value>, ParseError>) -> Next {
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
        if self.role == Role::Sensor
            && matches!(ty, "auth" | "command" | "stop" | "reset" | "clutch" | "drop_sensor" | "handover")
        {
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
            "command" | "reset" | "clutch" | "drop_sensor" | "handover" => {
                if !self.state.inner.lease.is_holder(self.conn) {
                    self.reject("not_operator", format!("{ty} needs the operator lease: send auth with the token"))
                        .await;
                    return Next::Continue;
                }
                match ty {
                    "command" => return self.command(&obj).await,
                    "clutch" => return self.clutch(&obj).await,
                    "drop_sensor" => return self.drop_sensor(&obj).await,
                    "handover" => return self.handover(&obj).await,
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
                        "unknown message type {shown:?}; expected auth, command, stop, reset, clutch, drop_sensor, handover or sensor"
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
                self.state.hold();
                note_lease(&shared.control, "taken_over", self.conn);
                self.reply(text(AuthReply::OPERATOR)).await;
            }
            Acquire::Held => {
                self.reply(text(observer)).await;
                let why = if self.state.lease_holder() == crate::server::handover::Holder::Ros2 {
                    "ROS 2 holds the lease (handed over); send auth with \"take_over\": true to take it back"
                } else {
                    "another operator holds the lease; send auth with \"take_over\": true to take it"
                };
                self.reject("lease_held", why).await;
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
                    *session = Some(SensorSession { conn: self.conn, addr, dropped: self.sensor_dropped.clone() });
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

    /// A token presented by `auth` or `stop`, against `expected`
    /// ([`admission::check_token`]: the one place tokens are checked). Backed off, an
    /// auth's token is refused unchecked: `before` (auth's reply), then `rate_limited`; not
    /// counted against the connection. A wrong token sends `before` and then `bad_token`
    /// (with `wrong` as the message), and counts towards the connection's 20; the right
    /// token never counts. A wrong token never costs a connection the lease it holds.
    /// `Err` is what to do next.
    async fn check_token(
        &mut self,
        token: &str,
        expected: &Token,
        before: Option<Message>,
        wrong: &str,
        always: bool,
    ) -> Result<(), Next> {
        match admission::check_token(&self.state, &self.slot, self.bad_tokens, token, expected, always) {
            TokenCheck::Right => Ok(()),
            TokenCheck::BackedOff(why) => {
                if let Some(m) = before {
                    self.reply(m).await;
                }
                self.reject("rate_limited", why).await;
                Err(Next::Continue)
            }
            TokenCheck::Wrong { close } => {
                self.bad_tokens += 1;
                if let Some(m) = before {
                    self.reply(m).await;
                }
                self.reject("bad_token", wrong.to_string()).await;
                if close { Err(Next::Close(close_code::POLICY, "too many wrong tokens")) } else { Err(Next::Continue) }
            }
        }
    }

    /// `stop`: the operator's, or anyone's with the operator token. The lease holder needs
    /// no token (and gets no reply: telemetry shows `holding`). Another connection's
    /// `"token"` is always compared, whatever the address's back-off: the right one holds
    /// the controller, is counted (`ws_token_stops_total`) and answered `stopped`; a wrong
    /// one is `bad_token` and counts as a wrong token of this connection (see
    /// [`Client::check_token`]). Without a token: `not_operator`.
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
            self.state.hold();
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
        self.state.hold();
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
                if let crate::wire::Goal::TipDelta(d) = c.goal {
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
                self.state.drive(c);
                self.state.counters().ws_commands.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => self.reject("bad_request", e.to_string()).await,
        }
        Next::Continue
    }

    /// `handover`: `{"type": "handover", "to": "ros2"}` from the operator passes the lease
    /// to ROS 2 and holds the controller (`super::super::handover`); answered
    /// `handover` (this connection is an observer now) or `handover_refused`.
    async fn handover(&mut self, obj: &Map<String, Value>) -> Next {
        if let Some(k) = obj.keys().find(|k| !matches!(k.as_str(), "type" | "to")) {
            self.reject("bad_request", format!("unknown field {k:?}")).await;
            return Next::Continue;
        }
        match obj.get("to") {
            Some(Value::String(t)) if t == "ros2" => {}
            _ => {
                self.reject("bad_request", "handover needs \"to\": \"ros2\"").await;
                return Next::Continue;
            }
        }
        match self.state.hand_over_to_ros2(self.conn) {
            Ok(()) => {
                tracing::warn!(conn = self.conn, "operator handed the lease to ROS 2: holding");
                note_lease(&self.state.inner.control, "handed_to_ros2", self.conn);
                self.reply(text(HandoverReply::TO_ROS2)).await;
            }
            Err(why) => self.reject("handover_refused", why).await,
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
pub(super) fn note_lease(control: &Arc<dyn ControlPort>, action: &str, conn: u64) {
    if let Some(r) = control.recorder() {
        if r.is_recording() {
            r.note(crate::record::Note::Event("lease", serde_json::json!({"action": action, "conn": conn})));
        }
    }
}
