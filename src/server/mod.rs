//! The network server: an axum app with the `/ws` WebSocket for
//! operators and dashboards, the REST API, `/metrics`, and the dashboard's static files.
//!
//! The server owns connections, the operator token and lease, and the stored
//! configuration; it talks to the real-time controller only through [`ControlPort`], whose
//! methods never wait on the control cycle. Nothing here runs on the control thread.
//!
//! - [`app`] builds the [`Router`] (tests drive it on port 0); [`serve`] runs it with
//!   graceful shutdown, which first tells the controller to hold ([`ControlPort::stop`]).
//! - Telemetry: one broadcaster task samples [`ControlPort::telemetry_json`] at
//!   `server.telemetry_hz` into a `watch` slot; each connection sends the latest value, so
//!   a slow client skips frames instead of buffering them or slowing the others.

mod assets;
pub mod auth;
pub mod live_control;
pub mod metrics;
pub mod port;
mod rest;
mod ws;

pub use auth::Token;
pub use live_control::LiveControl;
pub use port::{ControlPort, FakeControl, LoopMetrics, SwapError};
pub use ws::session;

use crate::config::Config;
use axum::Router;
use axum::extract::ws::Utf8Bytes;
use std::future::Future;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, RwLock};
use std::time::Duration;
use tokio::sync::watch;

/// Serve on `addr`: set `server.bind` and allow the dashboard served there to open `/ws`
/// (its own origin, and `localhost` on a loopback address, join `allowed_origins`).
pub fn bind_to(cfg: &mut Config, addr: std::net::SocketAddr) {
    let mut own = vec![format!("http://{addr}")];
    if addr.ip().is_loopback() {
        own.push(format!("http://localhost:{}", addr.port()));
    }
    for o in own {
        if !cfg.server.allowed_origins.contains(&o) {
            cfg.server.allowed_origins.push(o);
        }
    }
    cfg.server.bind = addr.to_string();
}

/// Limits and paths of the server, with defaults for a loopback console.
#[derive(Debug, Clone)]
pub struct ServerOptions {
    /// Directory of the dashboard's static files; a compiled-in page when it is missing.
    pub web_dir: PathBuf,
    /// Largest WebSocket message accepted [bytes]; a larger one closes with code 1009.
    pub max_message_bytes: usize,
    /// Messages a connection may send per second on average; more get `rate_limited`.
    pub max_messages_per_s: f64,
    /// Messages a connection may send in one burst above the average.
    pub message_burst: f64,
    /// A connection that sends nothing (not even a pong) for this long is closed; the
    /// server pings every third of it.
    pub idle_timeout: Duration,
    /// Most WebSocket clients at once; more get HTTP 503.
    pub max_clients: usize,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions {
            web_dir: PathBuf::from("web"),
            max_message_bytes: 64 * 1024,
            max_messages_per_s: 2000.0,
            message_burst: 200.0,
            idle_timeout: Duration::from_secs(30),
            max_clients: 64,
        }
    }
}

/// What every handler shares: cheap to clone.
#[derive(Clone)]
pub struct AppState {
    inner: Arc<Shared>,
}

struct Shared {
    config: RwLock<Arc<Config>>,
    control: Arc<dyn ControlPort>,
    token: Token,
    lease: auth::Lease,
    counters: metrics::Counters,
    options: ServerOptions,
    telemetry: watch::Sender<Utf8Bytes>,
    broadcaster: AtomicBool,
    shutdown: watch::Sender<bool>,
    next_conn: AtomicU64,
    /// The lease holder's connection a token stop halted (0: none): its commands are
    /// refused (`stopped`) until it acknowledges with its own `stop`.
    token_stopped: AtomicU64,
    put_lock: tokio::sync::Mutex<()>,
}

impl AppState {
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
                options,
                telemetry: watch::Sender::new(Utf8Bytes::from_static("")),
                broadcaster: AtomicBool::new(false),
                shutdown: watch::Sender::new(false),
                next_conn: AtomicU64::new(1),
                token_stopped: AtomicU64::new(0),
                put_lock: tokio::sync::Mutex::new(()),
            }),
        }
    }

    /// The configuration the server and controller run now.
    pub fn config(&self) -> Arc<Config> {
        self.inner.config.read().unwrap_or_else(|e| e.into_inner()).clone()
    }

    fn set_config(&self, cfg: Config) {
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

    /// Hold the controller and close every WebSocket (code 1001).
    pub fn shut_down(&self) {
        self.inner.control.stop();
        self.inner.shutdown.send_replace(true);
    }

    /// Start the telemetry broadcaster once (from inside the runtime).
    fn ensure_broadcaster(&self) {
        if !self.inner.broadcaster.swap(true, Ordering::AcqRel) {
            tokio::spawn(broadcast_telemetry(self.clone()));
        }
    }
}

/// Wait until the flag is set (or its sender is gone).
async fn until_true(rx: &mut watch::Receiver<bool>) {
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
            let text = state.inner.control.telemetry_json().to_string();
            state.inner.telemetry.send_replace(Utf8Bytes::from(text));
        }
    }
}

/// The whole app: `/ws`, `/api/*`, `/metrics`, `/healthz`, static files as the fallback,
/// with request tracing.
pub fn app(state: AppState) -> Router {
    rest::router(state)
}

/// Serve `app(state)` on `listener` until `shutdown` completes; then hold the controller
/// ([`ControlPort::stop`]), close every WebSocket with code 1001 and wait (at most 2 s) for
/// them to go. Disabling the drives is the controller's job when it is dropped.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    if let Ok(addr) = listener.local_addr() {
        tracing::info!(%addr, "serving");
    }
    state.ensure_broadcaster();
    let st = state.clone();
    // Small frames both ways (commands in, telemetry out): no Nagle delay.
    use axum::serve::ListenerExt;
    let listener = listener.tap_io(|tcp| {
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::debug!("cannot set TCP_NODELAY: {e}");
        }
    });
    axum::serve(listener, app(state.clone()))
        .with_graceful_shutdown(async move {
            shutdown.await;
            tracing::info!("shutting down: holding the controller, closing WebSockets");
            st.shut_down();
        })
        .await?;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(2);
    while state.inner.counters.ws_clients.load(Ordering::Acquire) > 0 && tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    Ok(())
}
