//! The server's options ([`ServerOptions`]: limits and paths, with defaults for a loopback
//! console) and what fits them to the host: the address to serve on ([`bind_to`]) and the
//! file limit ([`fit_file_limit`]).

use super::auth::{self, Token};
use crate::config::Config;
use std::path::PathBuf;
use std::time::Duration;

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
    /// Largest WebSocket message accepted \[bytes\]; a larger one closes with code 1009.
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
