//! The state every handler and connection shares ([`AppState`]), and the telemetry
//! broadcaster that fills its telemetry slot.

use super::auth::{self, Token};
use super::conn::Conns;
use super::control_port::ControlPort;
use super::metrics;
use super::options::ServerOptions;
use super::slots::WsSlots;
use crate::config::Config;
use axum::extract::ws::Utf8Bytes;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock, RwLock};
use std::time::Duration;
use tokio::sync::watch;

/// What every handler shares: cheap to clone.
#[derive(Clone)]
pub struct AppState {
    pub(super) inner: Arc<Shared>,
}

/// The shared state behind [`AppState`].
pub(super) struct Shared {
    config: RwLock<Arc<Config>>,
    pub(super) control: Arc<dyn ControlPort>,
    pub(super) token: Token,
    pub(super) lease: auth::Lease,
    pub(super) counters: metrics::Counters,
    options: ServerOptions,
    pub(super) telemetry: watch::Sender<Utf8Bytes>,
    broadcaster: AtomicBool,
    pub(super) shutdown: watch::Sender<bool>,
    pub(super) next_conn: AtomicU64,
    /// The lease holder's connection a token stop halted (0: none): its commands are
    /// refused (`stopped`) until it acknowledges with its own `stop`.
    pub(super) token_stopped: AtomicU64,
    /// A stop (the operator's, a token's, a take-over's, the deadman's, ROS 2's `pause`)
    /// holds the controller and no command has reached it since: CRTK's `PAUSED`.
    pub(super) paused: AtomicBool,
    pub(super) put_lock: tokio::sync::Mutex<()>,
    /// Held by the blocking task that writes the configuration file, so that writes land in
    /// the order of the changes even when one outlasts its request.
    pub(super) file_lock: Arc<std::sync::Mutex<()>>,
    pub(super) conns: Arc<Conns>,
    pub(super) ws_slots: Arc<WsSlots>,
    pub(super) backoff: auth::Backoff,
    /// The one tracker session (its connection, address, and how to close it).
    pub(super) sensor_session: std::sync::Mutex<Option<SensorSession>>,
    pub(super) logs: metrics::Logs,
    pub(super) local_addr: OnceLock<SocketAddr>,
}

/// The tracker session authenticated now: one at a time.
pub(super) struct SensorSession {
    pub(super) conn: u64,
    pub(super) addr: std::net::IpAddr,
    /// Notified when the operator drops the sensor: the session closes.
    pub(super) dropped: Arc<tokio::sync::Notify>,
}

impl AppState {
    /// The latest telemetry object, with the tracker session's address in `sensor` and
    /// the lease's holder in `lease`.
    pub(super) fn telemetry_json(&self) -> serde_json::Value {
        let mut v = self.inner.control.telemetry_json();
        let addr = self.inner.sensor_session.lock().unwrap_or_else(|e| e.into_inner()).as_ref().map(|s| s.addr);
        if let (Some(a), Some(s)) = (addr, v.get_mut("sensor").and_then(|s| s.as_object_mut())) {
            s.insert("address".into(), serde_json::Value::String(a.to_string()));
        }
        if let Some(o) = v.as_object_mut() {
            o.insert("lease".into(), self.lease_holder().name().into());
        }
        v
    }

    /// The server's state for a validated configuration, the controller and the operator
    /// token, with default [`ServerOptions`].
    pub fn new(config: Config, control: Arc<dyn ControlPort>, token: Token) -> AppState {
        Self::with_options(config, control, token, ServerOptions::default())
    }

    /// As [`AppState::new`] with explicit options.
    pub fn with_options(
        config: Config,
        control: Arc<dyn ControlPort>,
        token: Token,
        options: ServerOptions,
    ) -> AppState {
        AppState {
            inner: Arc::new(Shared {
                config: RwLock::new(Arc::new(config)),
                control,
                token,
                lease: auth::Lease::default(),
                counters: metrics::Counters::default(),
                telemetry: watch::Sender::new(Utf8Bytes::from_static("")),
                broadcaster: AtomicBool::new(false),
                shutdown: watch::Sender::new(false),
                next_conn: AtomicU64::new(1),
                token_stopped: AtomicU64::new(0),
                paused: AtomicBool::new(false),
                put_lock: tokio::sync::Mutex::new(()),
                file_lock: Arc::default(),
                conns: Conns::new(options.max_connections, options.max_connections_per_address),
                ws_slots: WsSlots::new(options.max_clients),
                backoff: auth::Backoff::new(auth::BACKOFF_TABLE, options.auth_burst, options.auth_per_s),
                sensor_session: std::sync::Mutex::new(None),
                logs: metrics::Logs::default(),
                local_addr: OnceLock::new(),
                options,
            }),
        }
    }

    /// The address being served (once [`super::serve`] has started), for the Host check.
    pub(super) fn local_addr(&self) -> Option<SocketAddr> {
        self.inner.local_addr.get().copied().or_else(|| self.config().server.bind.parse().ok())
    }

    /// TCP connections open now, and `/ws` slots taken now.
    pub fn open_connections(&self) -> (usize, usize) {
        (self.inner.conns.open(), self.inner.ws_slots.taken())
    }

    /// The configuration the server and controller run now.
    pub fn config(&self) -> Arc<Config> {
        self.inner.config.read().unwrap_or_else(|e| e.into_inner()).clone()
    }

    pub(super) fn set_config(&self, cfg: Config) {
        *self.inner.config.write().unwrap_or_else(|e| e.into_inner()) = Arc::new(cfg);
    }

    /// The controller.
    pub fn control(&self) -> &Arc<dyn ControlPort> {
        &self.inner.control
    }

    /// The server's counters.
    pub fn counters(&self) -> &metrics::Counters {
        &self.inner.counters
    }

    /// The options the state was built with.
    pub fn options(&self) -> &ServerOptions {
        &self.inner.options
    }

    /// Who holds the operator lease now.
    pub fn lease_holder(&self) -> auth::Holder {
        self.inner.lease.holder_kind()
    }

    /// Hold the controller (a stop): it stays paused until a command reaches it.
    pub(super) fn hold(&self) {
        self.inner.paused.store(true, Ordering::Release);
        self.inner.control.stop();
    }

    /// Pass a checked command to the controller (it leaves a stop's pause).
    pub(super) fn drive(&self, c: crate::wire::Command) {
        self.inner.control.command(c);
        self.inner.paused.store(false, Ordering::Release);
    }

    /// True when a stop holds the controller and no command has reached it since.
    pub fn paused(&self) -> bool {
        self.inner.paused.load(Ordering::Acquire)
    }

    /// Hold the controller and close every WebSocket (code 1001).
    pub fn shut_down(&self) {
        self.hold();
        self.inner.shutdown.send_replace(true);
    }

    /// Start the telemetry broadcaster once (from inside the runtime).
    pub(super) fn ensure_broadcaster(&self) {
        if !self.inner.broadcaster.swap(true, Ordering::AcqRel) {
            tokio::spawn(broadcast_telemetry(self.clone()));
        }
    }
}

/// Wait until the flag is set (or its sender is gone).
pub(super) async fn until_true(rx: &mut watch::Receiver<bool>) {
    let _ = rx.wait_for(|s| *s).await;
}

/// Sample the controller's telemetry at `server.telemetry_hz` (re-read each tick, so a
/// configuration change applies) into the shared `watch` slot.
async fn broadcast_telemetry(state: AppState) {
    let mut shutdown = state.inner.shutdown.subscribe();
    let period = |s: &AppState| Duration::from_secs_f64(1.0 / f64::from(s.config().server.telemetry_hz.max(1)));
    let mut current = period(&state);
    let mut ticker = tokio::time::interval(current);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = ticker.tick() => {}
            _ = until_true(&mut shutdown) => return,
        }
        let p = period(&state);
        if p != current {
            current = p;
            ticker = tokio::time::interval(p);
            ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            ticker.tick().await;
        }
        if state.inner.telemetry.receiver_count() > 0 {
            let text = state.telemetry_json().to_string();
            state.inner.telemetry.send_replace(Utf8Bytes::from(text));
        }
    }
}
