//! A server with `[ros2]` on, the Cyclone DDS peer, and a console, in a network namespace
//! of the test's own.

use crate::common::{Proc, Ws, connect, next_json};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

pub const TOKEN: &str = "ros2-test-token-0123456789abcdef";
pub const DOMAIN: u16 = 17;

/// Move this thread into a new network namespace with loopback up and multicast routed
/// over it. Children spawned from this thread, and sockets opened on it, live there.
pub fn netns() {
    // SAFETY: unshare(2) with CLONE_NEWNET affects only the calling thread.
    let rc = unsafe { libc::unshare(libc::CLONE_NEWNET) };
    assert_eq!(
        rc,
        0,
        "unshare(CLONE_NEWNET) failed ({}): the ROS 2 tests need root for a network namespace of their own",
        std::io::Error::last_os_error()
    );
    for args in [
        &["link", "set", "lo", "up"][..],
        &["link", "set", "lo", "multicast", "on"],
        &["route", "add", "224.0.0.0/4", "dev", "lo"],
    ] {
        let st = Command::new("ip").args(args).status().expect("ip (iproute2) runs");
        assert!(st.success(), "ip {args:?} failed");
    }
}

/// A current-thread runtime: every socket it opens is on this thread's namespace.
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap()
}

/// What the peer printed: the latest sample of each topic, every operating state and
/// diagnostics message, the nodes of ros_discovery_info.
#[derive(Default)]
pub struct Seen {
    pub latest: HashMap<String, Value>,
    pub counts: HashMap<String, u64>,
    pub states: Vec<Value>,
    pub diagnostics: Vec<Value>,
    pub nodes: Vec<(String, String)>,
    /// For each `setpoint_js` sample: its receipt (the moment the peer's listener heard it)
    /// less its stamp \[ns\].
    pub latencies_ns: Vec<i128>,
}

/// The Cyclone DDS peer.
pub struct Peer {
    _proc: Proc,
    stdin: ChildStdin,
    pub seen: Arc<Mutex<Seen>>,
}

impl Peer {
    pub fn start(namespace: &str) -> Peer {
        Self::with_args(namespace, &[])
    }

    /// The peer reading only the latency probe.
    pub fn latency_probe(namespace: &str) -> Peer {
        Self::with_args(namespace, &["latency"])
    }

    fn with_args(namespace: &str, extra: &[&str]) -> Peer {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2/peer.py");
        let mut cmd = Command::new("python3");
        cmd.arg(script).arg(DOMAIN.to_string()).arg(namespace).args(extra).stdin(Stdio::piped()).stdout(Stdio::piped());
        let mut p = Proc::spawn_forwarding_stderr("peer", &mut cmd);
        let child = p.child.as_mut().unwrap();
        let stdin = child.stdin.take().unwrap();
        let stdout = child.stdout.take().unwrap();
        let seen = Arc::new(Mutex::new(Seen::default()));
        let s = seen.clone();
        let (ready_tx, ready) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let v: Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("peer printed {line:?}: {e}"));
                if v.get("ready").is_some() {
                    let _ = ready_tx.send(());
                    continue;
                }
                let topic = v["topic"].as_str().unwrap_or_default().to_string();
                let mut g = s.lock().unwrap();
                *g.counts.entry(topic.clone()).or_default() += 1;
                match topic.as_str() {
                    "ros_discovery_info" => {
                        for n in v["nodes"].as_array().unwrap() {
                            let pair = (n[0].as_str().unwrap().to_string(), n[1].as_str().unwrap().to_string());
                            if !g.nodes.contains(&pair) {
                                g.nodes.push(pair);
                            }
                        }
                    }
                    "operating_state" => g.states.push(v["msg"].clone()),
                    "/diagnostics" => g.diagnostics.push(v["msg"].clone()),
                    "latency" => {
                        for pair in v["pairs"].as_array().unwrap() {
                            let (stamp, recv) = (pair[0].as_i64().unwrap(), pair[1].as_i64().unwrap());
                            g.latencies_ns.push(i128::from(recv) - i128::from(stamp));
                        }
                    }
                    _ => {}
                }
                g.latest.insert(topic, v["msg"].clone());
            }
        });
        ready.recv_timeout(Duration::from_secs(60)).expect("the peer starts (python3 with the cyclonedds package)");
        Peer { _proc: p, stdin, seen }
    }

    /// Send the peer one request line.
    pub fn send(&mut self, req: Value) {
        writeln!(self.stdin, "{req}").unwrap();
        self.stdin.flush().unwrap();
    }

    /// Publish `msg` on `topic` at `hz` until told otherwise (`None`: stop).
    pub fn repeat(&mut self, topic: Option<&str>, msg: Value, hz: u32) {
        self.send(json!({ "repeat": topic, "msg": msg, "hz": hz }));
    }

    /// The latest sample of `topic`.
    pub fn latest(&self, topic: &str) -> Option<Value> {
        self.seen.lock().unwrap().latest.get(topic).cloned()
    }

    /// Wait (async) up to `limit` for `pred` over what the peer has seen.
    pub async fn wait(&self, what: &str, limit: Duration, mut pred: impl FnMut(&Seen) -> bool) {
        let deadline = Instant::now() + limit;
        loop {
            if pred(&self.seen.lock().unwrap()) {
                return;
            }
            let counts = self.seen.lock().unwrap().counts.clone();
            assert!(Instant::now() < deadline, "the peer never saw {what} within {limit:?}; topics: {counts:?}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

/// The server.
pub struct Server {
    pub proc: Proc,
    pub port: u16,
    _dir: tempfile::TempDir,
}

/// `config/<design>` with `[ros2]` on (and `extra` appended to it).
pub fn serve(design: &str, commands: bool) -> Server {
    let port = crate::common::free_port();
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config").join(design)).unwrap();
    let text = text
        .replace("127.0.0.1:8080", &format!("127.0.0.1:{port}"))
        .replace("http://localhost:8080", &format!("http://localhost:{port}"));
    let cfg = dir.path().join("ros2.toml");
    std::fs::write(
        &cfg,
        format!(
            "{text}\n[ros2]\nenabled = true\ndomain_id = {DOMAIN}\nnamespace = \"/catheter\"\ncommands = {commands}\n"
        ),
    )
    .unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_tendon-teleop"));
    cmd.arg("serve")
        .arg("--config")
        .arg(&cfg)
        .env("TENDON_TELEOP_TOKEN", TOKEN)
        .env("RUST_BACKTRACE", "0")
        .env("RUST_LOG", "info,tendon_teleop::ros2=debug,rustdds=warn,rustdds::network=error,ros2_client=warn");
    let proc = Proc::spawn_forwarding_stderr("serve", &mut cmd);
    Server { proc, port, _dir: dir }
}

impl Server {
    /// Wait until the console answers.
    pub async fn up(&mut self) {
        self.proc.wait_line("tendon-teleop console at", Duration::from_secs(60)).await;
    }

    /// A WebSocket client, an observer.
    pub async fn observer(&self) -> Ws {
        connect(&format!("ws://127.0.0.1:{}/ws", self.port), None).await.expect("the WebSocket opens")
    }

    /// A WebSocket client holding the operator lease (`take_over` when `take`).
    pub async fn operator(&self, take: bool) -> Ws {
        let mut ws = self.observer().await;
        send(&mut ws, json!({ "type": "auth", "token": TOKEN, "take_over": take })).await;
        loop {
            let m = next_json(&mut ws).await;
            if m["type"] == "auth" {
                assert_eq!(m["ok"], true, "{m}");
                assert_eq!(m["role"], "operator", "{m}");
                return ws;
            }
        }
    }

    /// `GET path`: the status and the body.
    pub async fn get(&self, path: &str) -> (u16, String) {
        let mut s = tokio::net::TcpStream::connect(("127.0.0.1", self.port)).await.unwrap();
        let req = format!("GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{}\r\nConnection: close\r\n\r\n", self.port);
        s.write_all(req.as_bytes()).await.unwrap();
        let mut out = Vec::new();
        s.read_to_end(&mut out).await.unwrap();
        let text = String::from_utf8_lossy(&out).to_string();
        let status = text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
        let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
        (status, body)
    }

    /// A counter of `/metrics`.
    pub async fn metric(&self, name: &str) -> f64 {
        let (status, body) = self.get("/metrics").await;
        assert_eq!(status, 200);
        body.lines()
            .find_map(|l| l.strip_prefix(&format!("tendon_teleop_{name} ")))
            .unwrap_or_else(|| panic!("/metrics has no {name}"))
            .trim()
            .parse()
            .unwrap()
    }
}

/// Send one JSON message.
pub async fn send(ws: &mut Ws, v: Value) {
    use futures_util::SinkExt;
    ws.send(tokio_tungstenite::tungstenite::Message::Text(v.to_string().into())).await.unwrap();
}

/// Floats of a JSON array.
pub fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap_or_else(|| panic!("not an array: {v}")).iter().map(|x| x.as_f64().unwrap()).collect()
}

/// Telemetry's q (`{"sections": [{"kappa": [kx, ky], "eps"}, ...]}` or one section's
/// `{"kappa", "eps"}`) in measured_js's order.
pub fn q_of(q: &Value) -> Vec<f64> {
    let one = |s: &Value| {
        let mut v = match &s["kappa"] {
            Value::Array(a) => a.iter().map(|x| x.as_f64().unwrap()).collect(),
            k => vec![k.as_f64().unwrap()],
        };
        v.push(s["eps"].as_f64().unwrap());
        v
    };
    match q.get("sections") {
        Some(Value::Array(list)) => list.iter().flat_map(one).collect(),
        _ => one(q),
    }
}

/// Every component within `tol` of the other's.
pub fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}
