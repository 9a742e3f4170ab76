//! Fixture shared by the server tests, which include it with
//! `#[path = "../common/server.rs"] mod support;` next to `mod common;` (whose WebSocket
//! helpers it uses) in `tests/server/main.rs` and `tests/record/main.rs` (under
//! `tests/common/` it is no test binary of its own, and only those two binaries compile
//! it): a real server on 127.0.0.1:0 with a [`FakeControl`],
//! a tiny HTTP/1.1 client over `TcpStream`, sending JSON, reading past telemetry, and
//! [`eventually`].
#![allow(dead_code)]

use crate::common::{Seen, Ws, connect, next_event};
use futures_util::SinkExt;
use serde_json::Value;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tendon_teleop::config::Config;
use tendon_teleop::server::{self, AppState, FakeControl, ServerOptions, Token};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;

/// The operator token of every test server.
pub const TOKEN: &str = "test-token-0123456789abcdef";
/// The shape trackers' credential the test servers take.
pub const SENSOR_TOKEN: &str = "sensor-token-9876543210fedcba";

/// Server options with the trackers' credential set.
pub fn with_sensor_token(options: ServerOptions) -> ServerOptions {
    ServerOptions { sensor_token: Some(Token::new(SENSOR_TOKEN)), ..options }
}
/// The JSON content type header.
pub const JSON: (&str, &str) = ("Content-Type", "application/json");
/// The operator's Bearer header (`TOKEN`).
pub const BEARER: (&str, &str) = ("Authorization", "Bearer test-token-0123456789abcdef");

/// The value that holds the last key of `path` (keys, or array indices as numbers).
fn parent<'a>(doc: &'a mut Value, path: &[&str]) -> &'a mut Value {
    let mut p = doc;
    for k in &path[..path.len() - 1] {
        p = match k.parse::<usize>() {
            Ok(i) => &mut p[i],
            Err(_) => &mut p[*k],
        };
    }
    p
}

/// `doc` with the value at `path` (keys, or array indices as numbers) set to `v`.
pub fn with(doc: &Value, path: &[&str], v: Value) -> Value {
    let mut d = doc.clone();
    parent(&mut d, path)[path[path.len() - 1]] = v;
    d
}

/// `doc` without the key at `path`.
pub fn without(doc: &Value, path: &[&str]) -> Value {
    let mut d = doc.clone();
    parent(&mut d, path).as_object_mut().unwrap().remove(path[path.len() - 1]).expect("the key was there");
    d
}
/// An Origin the default configuration allows.
pub const GOOD_ORIGIN: &str = "http://127.0.0.1:8080";

/// A running server.
pub struct Server {
    pub addr: SocketAddr,
    pub fake: Arc<FakeControl>,
    pub state: AppState,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    pub task: tokio::task::JoinHandle<std::io::Result<()>>,
}

impl Server {
    /// Start on port 0 with this configuration and options.
    pub async fn start_with(cfg: Config, options: ServerOptions) -> Server {
        let fake = Arc::new(FakeControl::new(&cfg).unwrap());
        let state = AppState::with_options(cfg, fake.clone(), Token::new(TOKEN), options);
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(server::serve(listener, state.clone(), async move {
            let _ = rx.await;
        }));
        Server { addr, fake, state, shutdown: Some(tx), task }
    }

    /// Start with the compiled-in default configuration.
    pub async fn start() -> Server {
        Self::start_with(Config::default_config(), ServerOptions::default()).await
    }

    /// Trigger graceful shutdown and wait for `serve` to return.
    pub async fn stop(mut self) {
        let _ = self.shutdown.take().unwrap().send(());
        tokio::time::timeout(Duration::from_secs(10), &mut self.task).await.unwrap().unwrap().unwrap();
    }

    pub fn ws_url(&self) -> String {
        format!("ws://{}/ws", self.addr)
    }

    /// A raw HTTP/1.1 request; returns (status, lower-cased headers, body).
    pub async fn http(&self, method: &str, path: &str, headers: &[(&str, &str)], body: &str) -> Response {
        http(self.addr, method, path, headers, body).await
    }

    /// Connect to /ws, with an Origin header when given; returns the socket after `hello`.
    pub async fn ws(&self, origin: Option<&str>) -> (Ws, Value) {
        let mut ws = connect(&self.ws_url(), origin).await.expect("WebSocket connects");
        let hello = next_non_telemetry(&mut ws).await.expect("hello");
        (ws, hello)
    }

    /// Connect and authenticate as operator.
    pub async fn operator(&self) -> Ws {
        let (mut ws, _) = self.ws(Some(GOOD_ORIGIN)).await;
        send_json(&mut ws, &serde_json::json!({"type": "auth", "token": TOKEN, "take_over": false})).await;
        let r = next_non_telemetry(&mut ws).await.unwrap();
        assert_eq!(r, serde_json::json!({"type": "auth", "ok": true, "role": "operator"}));
        ws
    }
}

#[derive(Debug)]
pub struct Response {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: String,
}

impl Response {
    pub fn json(&self) -> Value {
        serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("body is not JSON ({e}): {}", self.body))
    }

    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
    }
}

/// One HTTP/1.1 request with `Connection: close`, read to the end.
pub async fn http(addr: SocketAddr, method: &str, path: &str, headers: &[(&str, &str)], body: &str) -> Response {
    let mut s = TcpStream::connect(addr).await.unwrap();
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n");
    for (k, v) in headers {
        req += &format!("{k}: {v}\r\n");
    }
    if !body.is_empty() || method == "PUT" || method == "POST" {
        req += &format!("Content-Length: {}\r\n", body.len());
    }
    req += "\r\n";
    req += body;
    s.write_all(req.as_bytes()).await.unwrap();
    let mut raw = Vec::new();
    tokio::time::timeout(Duration::from_secs(10), s.read_to_end(&mut raw)).await.unwrap().unwrap();
    let split = raw.windows(4).position(|w| w == b"\r\n\r\n").expect("end of headers");
    let head = std::str::from_utf8(&raw[..split]).unwrap();
    let mut lines = head.split("\r\n");
    let status: u16 = lines.next().unwrap().split(' ').nth(1).unwrap().parse().unwrap();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    let mut body = raw[split + 4..].to_vec();
    if headers.iter().any(|(k, v)| k == "transfer-encoding" && v.contains("chunked")) {
        body = dechunk(&body);
    }
    let r = Response { status, headers, body: String::from_utf8(body).unwrap() };
    crate::common::schema::check_rest(method, path, r.status, r.header("content-type"), &r.body);
    r
}

fn dechunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let eol = b.windows(2).position(|w| w == b"\r\n").unwrap();
        let size = usize::from_str_radix(std::str::from_utf8(&b[..eol]).unwrap().trim(), 16).unwrap();
        if size == 0 {
            return out;
        }
        out.extend_from_slice(&b[eol + 2..eol + 2 + size]);
        b = &b[eol + 2 + size + 2..];
    }
}

pub async fn send_json(ws: &mut Ws, v: &Value) {
    ws.send(Message::text(v.to_string())).await.unwrap();
}

pub async fn send_text(ws: &mut Ws, s: &str) {
    ws.send(Message::text(s)).await.unwrap();
}

/// The next JSON message that is not telemetry; `None` when the connection closed.
pub async fn next_non_telemetry(ws: &mut Ws) -> Option<Value> {
    loop {
        match next_event(ws).await {
            Seen::Json(v) if v["type"] == "telemetry" => continue,
            Seen::Json(v) => return Some(v),
            _ => return None,
        }
    }
}

/// Poll `f` until it holds or `limit` passes; true when it held.
pub async fn eventually(limit: Duration, f: impl Fn() -> bool) -> bool {
    let deadline = tokio::time::Instant::now() + limit;
    while tokio::time::Instant::now() < deadline {
        if f() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    f()
}
