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
//! - Hostile clients: connections are capped in total and per address, a request head must
//!   arrive within `header_timeout` (`conn`); `/ws` slots are taken before the upgrade and
//!   unauthenticated observers make room for the operator (`slots`); every connection's
//!   outgoing buffer is bounded and a client that does not read is closed (`ws`); wrong
//!   tokens back the address off ([`auth::Backoff`]); `Host` and `Origin` are checked and
//!   every response forbids framing (`guard`); log lines about clients are rate-limited
//!   ([`metrics::LogRate`]) and never carry a token ([`log_filter`]).

mod assets;
pub mod auth;
mod conn;
mod guard;
pub mod live_control;
pub mod metrics;
pub mod port;
mod rest;
mod slots;
mod ws;

pub use auth::Token;
pub use live_control::LiveControl;
pub use port::{ControlPort, FakeControl, LoopMetrics, SwapError};
pub use ws::session;

use crate::config::Config;
use axum::Router;
use axum::extract::ws::Utf8Bytes;
use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock, RwLock};
use std::time::Duration;
use tokio::sync::watch;

pub use guard::CSP;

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
    /// A WebSocket message the client does not take within this long closes the
    /// connection (its outgoing buffer is bounded too: a client that does not read is gone).
    pub send_timeout: Duration,
    /// Most WebSocket clients at once. When all are taken, the oldest unauthenticated
    /// observer makes room for a new client; only authenticated clients in every slot
    /// give HTTP 503.
    pub max_clients: usize,
    /// A request head (the first, or the next on a kept-alive connection) must arrive
    /// within this long, or the connection is closed.
    pub header_timeout: Duration,
    /// A request must be answered (its body read) within this long, or it gets 408.
    pub request_timeout: Duration,
    /// Most TCP connections at once (WebSockets included); past it the oldest connection
    /// that is not a WebSocket is closed for the new one.
    pub max_connections: usize,
    /// Most TCP connections from one client address (IPv6: one address) at once.
    pub max_connections_per_address: usize,
    /// Wrong tokens one client address may present at once (WebSocket `auth` and Bearer
    /// together) before it is backed off ...
    pub auth_burst: f64,
    /// ... and per second on average after that ([`auth::Backoff`]).
    pub auth_per_s: f64,
    /// The shape trackers' credential (`TENDON_TELEOP_SENSOR_TOKEN`); None: WebSocket
    /// sensor sessions are refused.
    pub sensor_token: Option<Token>,
    /// The `--config` file the configuration came from: where `PUT /api/config` writes an
    /// accepted change back when `server.persist_config` is true (none: it cannot).
    pub config_file: Option<PathBuf>,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions {
            web_dir: PathBuf::from("web"),
            max_message_bytes: 64 * 1024,
            max_messages_per_s: 2000.0,
            message_burst: 200.0,
            idle_timeout: Duration::from_secs(30),
            send_timeout: Duration::from_secs(10),
            max_clients: 64,
            header_timeout: Duration::from_secs(10),
            request_timeout: Duration::from_secs(15),
            max_connections: 1024,
            max_connections_per_address: 256,
            auth_burst: auth::AUTH_BURST,
            auth_per_s: auth::AUTH_RATE_PER_S,
            sensor_token: None,
            config_file: None,
        }
    }
}

/// File descriptors the process needs besides its connections (listener, epoll, the CAN
/// socket and log, the web directory's files being served, stdio).
pub const RESERVED_FDS: u64 = 64;

/// Fit the connection caps to the file limit: raise RLIMIT_NOFILE's soft limit to its
/// hard limit, then, if it is still below what `max_connections` needs, lower
/// `max_connections` (and `max_connections_per_address`, `max_clients` with it). Returns
/// the one line to tell the operator when the caps were lowered, or an error when the
/// limit leaves no room for connections at all.
pub fn fit_file_limit(options: &mut ServerOptions) -> Result<Option<String>, String> {
    let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit/setrlimit with a valid resource and a pointer to a local rlimit.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) } != 0 {
        return Ok(None);
    }
    if lim.rlim_cur < lim.rlim_max {
        let raised = libc::rlimit { rlim_cur: lim.rlim_max, rlim_max: lim.rlim_max };
        // SAFETY: as above.
        if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &raised) } == 0 {
            lim.rlim_cur = lim.rlim_max;
        }
    }
    let need = options.max_connections as u64 + RESERVED_FDS;
    if lim.rlim_cur >= need {
        return Ok(None);
    }
    let room = lim.rlim_cur.saturating_sub(RESERVED_FDS) as usize;
    if room < 16 {
        return Err(format!(
            "the file limit (RLIMIT_NOFILE {}) leaves no room for connections: raise it to at least {need} (ulimit -n)",
            lim.rlim_cur
        ));
    }
    let was = options.max_connections;
    options.max_connections = room;
    options.max_connections_per_address = options.max_connections_per_address.min(room);
    // Keep a quarter of the connections for requests besides the WebSockets.
    options.max_clients = options.max_clients.min(room - room / 4).max(1);
    Ok(Some(format!(
        "the file limit (RLIMIT_NOFILE {}) is below the {need} that {was} connections need: serving at most {room} \
         connections ({} per address, {} WebSocket clients); raise it with ulimit -n",
        lim.rlim_cur, options.max_connections_per_address, options.max_clients
    )))
}

/// The log filter for `RUST_LOG` (default `info`) with the WebSocket library's frame and
/// message traces cut off at any level: they print every frame's payload, tokens included.
pub fn log_filter() -> impl tracing_subscriber::layer::Filter<tracing_subscriber::Registry> + Send + Sync + 'static {
    use tracing_subscriber::filter::{EnvFilter, FilterExt, LevelFilter, Targets};
    let env = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let quiet = Targets::new()
        .with_default(LevelFilter::TRACE)
        .with_target("tungstenite", LevelFilter::DEBUG)
        .with_target("tokio_tungstenite", LevelFilter::DEBUG);
    env.and(quiet)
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
    /// Held by the blocking task that writes the configuration file, so that writes land in
    /// the order of the changes even when one outlasts its request.
    file_lock: Arc<std::sync::Mutex<()>>,
    conns: Arc<conn::Conns>,
    ws_slots: Arc<slots::WsSlots>,
    backoff: auth::Backoff,
    /// The one tracker session (its connection, address, and how to close it).
    sensor_session: std::sync::Mutex<Option<SensorSession>>,
    logs: metrics::Logs,
    local_addr: OnceLock<SocketAddr>,
}

/// The tracker session authenticated now: one at a time.
struct SensorSession {
    conn: u64,
    addr: std::net::IpAddr,
    /// Notified when the operator drops the sensor: the session closes.
    dropped: Arc<tokio::sync::Notify>,
}

impl AppState {
    /// The latest telemetry object, with the tracker session's address in `sensor`.
    fn telemetry_json(&self) -> serde_json::Value {
        let mut v = self.inner.control.telemetry_json();
        let addr = self.inner.sensor_session.lock().unwrap_or_else(|e| e.into_inner()).as_ref().map(|s| s.addr);
        if let (Some(a), Some(s)) = (addr, v.get_mut("sensor").and_then(|s| s.as_object_mut())) {
            s.insert("address".into(), serde_json::Value::String(a.to_string()));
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
                put_lock: tokio::sync::Mutex::new(()),
                file_lock: Arc::default(),
                conns: conn::Conns::new(options.max_connections, options.max_connections_per_address),
                ws_slots: slots::WsSlots::new(options.max_clients),
                backoff: auth::Backoff::new(auth::BACKOFF_TABLE, options.auth_burst, options.auth_per_s),
                sensor_session: std::sync::Mutex::new(None),
                logs: metrics::Logs::default(),
                local_addr: OnceLock::new(),
                options,
            }),
        }
    }

    /// The address being served (once [`serve`] has started), for the Host check.
    fn local_addr(&self) -> Option<SocketAddr> {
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
            let text = state.telemetry_json().to_string();
            state.inner.telemetry.send_replace(Utf8Bytes::from(text));
        }
    }
}

/// The whole app: `/ws`, `/api/*`, `/metrics`, `/healthz`, static files as the fallback,
/// with request tracing, behind the Host/Origin checks and the security headers.
pub fn app(state: AppState) -> Router {
    rest::router(state.clone()).layer(axum::middleware::from_fn_with_state(state, guard::guard))
}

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
    conn::accept_loop(listener, state.clone(), app(state.clone()), shutdown, Duration::from_secs(2)).await;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(2);
    while state.inner.counters.ws_clients.load(Ordering::Acquire) > 0 && tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    Ok(())
}
