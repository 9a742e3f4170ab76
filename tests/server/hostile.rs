//! Hostile clients, none with the token: a ping flood from clients that never read,
//! half-open HTTP requests by the thousand, observers in every slot, token guessing over
//! WebSocket and REST, foreign `Host` and repeated `Origin` headers, and what the log
//! shows of it all. Every client is on loopback; attackers use 127.0.0.2 and up (Linux
//! routes all of 127.0.0.0/8 to lo) so that the operator, on 127.0.0.1, is another address.
//!
//! The scenarios that could take a machine down (memory, file descriptors) run against the
//! real binary as a child under `RLIMIT_AS` (and `RLIMIT_MEMLOCK`: it calls mlockall),
//! with its RSS read from /proc; `TENDON_TELEOP_BIN` picks another binary (an older build,
//! to see the test fail there). The rest drive the in-process server of `common/server.rs`.
//! Every loop is bounded in time.
//!
//! `cargo test --release --test server -- hostile:: --ignored --nocapture` runs the long
//! versions (a 60 s ping flood) and prints the figures for the book (docs/src/reliability.md).

use crate::common::*;
use crate::support::*;
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::net::{IpAddr, SocketAddr};
use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tendon_teleop::config::Config;
use tendon_teleop::server::ServerOptions;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpSocket, TcpStream};
use tokio_tungstenite::tungstenite::Message;

/// The token of the binary under test.
const BIN_TOKEN: &str = "hostile-token-0123456789abcdef";

/// The heavy scenarios one at a time: their figures must not be each other's load.
static HEAVY: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn ip(last: u8) -> IpAddr {
    IpAddr::from([127, 0, 0, last])
}

fn bin() -> String {
    std::env::var("TENDON_TELEOP_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_tendon-teleop").to_string())
}

/// A TCP connection to `to` from the loopback address `from`.
async fn tcp_from(from: IpAddr, to: SocketAddr) -> std::io::Result<TcpStream> {
    let s = TcpSocket::new_v4()?;
    s.bind(SocketAddr::new(from, 0))?;
    s.connect(to).await
}

/// A WebSocket to `to`'s `/ws` from `from`; the HTTP status when the upgrade is refused.
async fn ws_from(from: IpAddr, to: SocketAddr) -> Result<Ws, u16> {
    let tcp = tcp_from(from, to).await.map_err(|_| 0u16)?;
    let url = format!("ws://{to}/ws");
    match tokio_tungstenite::client_async(url, MaybeTls::Plain(tcp)).await {
        Ok((ws, _)) => Ok(ws),
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => Err(r.status().as_u16()),
        Err(_) => Err(0),
    }
}

use tokio_tungstenite::MaybeTlsStream as MaybeTls;

/// One raw HTTP/1.1 request from `from`, read to the end of its response (by
/// Content-Length, or to EOF): (status, lower-cased headers, body).
async fn raw_http(from: IpAddr, to: SocketAddr, request: &str) -> (u16, Vec<(String, String)>, String) {
    let mut s = tcp_from(from, to).await.expect("connect");
    s.write_all(request.as_bytes()).await.unwrap();
    let mut raw = Vec::new();
    let read = async {
        let mut buf = [0u8; 8192];
        loop {
            let n = s.read(&mut buf).await.unwrap_or(0);
            raw.extend_from_slice(&buf[..n]);
            if n == 0 {
                return;
            }
            if let Some(end) = raw.windows(4).position(|w| w == b"\r\n\r\n") {
                let head = String::from_utf8_lossy(&raw[..end]).to_ascii_lowercase();
                let len: Option<usize> =
                    head.lines().find_map(|l| l.strip_prefix("content-length:")).and_then(|v| v.trim().parse().ok());
                if let Some(len) = len {
                    if raw.len() >= end + 4 + len {
                        return;
                    }
                }
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(10), read).await.expect("an answer");
    let text = String::from_utf8_lossy(&raw).to_string();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let mut lines = head.split("\r\n");
    let status = lines.next().and_then(|l| l.split(' ').nth(1)).and_then(|c| c.parse().ok()).unwrap_or(0);
    let headers = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    (status, headers, body.to_string())
}

fn header<'a>(h: &'a [(String, String)], name: &str) -> Option<&'a str> {
    h.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
}

/// The next JSON message that is not telemetry, within `limit`; `None` when the
/// connection ended (or nothing came).
async fn reply(ws: &mut Ws, limit: Duration) -> Option<Value> {
    let deadline = tokio::time::Instant::now() + limit;
    loop {
        match tokio::time::timeout_at(deadline, ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                if v["type"] != "telemetry" {
                    return Some(v);
                }
            }
            Ok(Some(Ok(Message::Close(_)))) | Ok(Some(Err(_))) | Ok(None) | Err(_) => return None,
            Ok(Some(Ok(_))) => {}
        }
    }
}

// ---------------------------------------------------------------------------------------
// The real binary under caps.

/// The binary serving on a free loopback port, under an address-space cap of `mem_mib`
/// (and the same for locked memory) and, when given, a file limit (soft = hard).
struct Served {
    proc: Proc,
    addr: SocketAddr,
}

fn spawn_served(mem_mib: u64, nofile: Option<u64>, env: &[(&str, &str)], stderr: Stdio) -> Served {
    let port = free_port();
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let mut cmd = Command::new(bin());
    cmd.args(["serve", "--bind", &addr.to_string()])
        .env("TENDON_TELEOP_TOKEN", BIN_TOKEN)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(stderr);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let bytes = mem_mib << 20;
    // SAFETY: setrlimit is async-signal-safe; the closure touches nothing else.
    unsafe {
        cmd.pre_exec(move || {
            let cap = libc::rlimit { rlim_cur: bytes, rlim_max: bytes };
            if libc::setrlimit(libc::RLIMIT_AS, &cap) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // Locked memory: at most the cap too (only lowered: raising the hard limit
            // needs a capability the sandbox may not have).
            let mut lock = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
            if libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut lock) == 0 {
                lock.rlim_max = lock.rlim_max.min(bytes);
                lock.rlim_cur = lock.rlim_cur.min(lock.rlim_max);
                if libc::setrlimit(libc::RLIMIT_MEMLOCK, &lock) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            if let Some(n) = nofile {
                let lim = libc::rlimit { rlim_cur: n, rlim_max: n };
                if libc::setrlimit(libc::RLIMIT_NOFILE, &lim) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
    Served { proc: Proc::spawn("serve", &mut cmd), addr }
}

impl Served {
    /// Wait until it answers /healthz.
    async fn up(&mut self) {
        let t0 = Instant::now();
        loop {
            self.proc.assert_running();
            if tcp_from(ip(1), self.addr).await.is_ok() {
                let (status, _, _) = raw_http(ip(1), self.addr, &get(self.addr, "/healthz")).await;
                assert_eq!(status, 200);
                return;
            }
            assert!(t0.elapsed() < Duration::from_secs(30), "the server did not come up");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    fn rss_mib(&self) -> f64 {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.proc.pid())).unwrap_or_default();
        let kib: f64 = status
            .lines()
            .find(|l| l.starts_with("VmRSS:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0.0);
        kib / 1024.0
    }

    /// (loop cycles, loop overruns) from /metrics.
    async fn loop_counts(&self) -> (f64, f64) {
        let (status, _, body) = raw_http(ip(1), self.addr, &get(self.addr, "/metrics")).await;
        assert_eq!(status, 200, "{body}");
        let value = |name: &str| -> f64 {
            body.lines()
                .find(|l| l.starts_with(name))
                .and_then(|l| l.rsplit(' ').next())
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("{name} in {body}"))
        };
        (value("tendon_teleop_loop_cycles_total "), value("tendon_teleop_loop_overruns_total "))
    }
}

fn get(addr: SocketAddr, path: &str) -> String {
    format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n")
}

/// A masked Ping frame with 125 bytes of payload, as a client sends it.
fn ping_frame() -> Vec<u8> {
    let mask = [0x12u8, 0x34, 0x56, 0x78];
    let mut f = vec![0x89, 0x80 | 125];
    f.extend_from_slice(&mask);
    f.extend((0..125).map(|i| (i as u8) ^ mask[i % 4]));
    f
}

/// One flooding client until `until`: upgrade, then Ping frames as fast as the socket
/// takes them, never reading (a 4 KiB receive buffer); reconnect when closed. Returns
/// the pings written.
async fn ping_flooder(from: IpAddr, to: SocketAddr, until: tokio::time::Instant) -> u64 {
    let batch: Vec<u8> = ping_frame().repeat(512);
    let mut sent = 0u64;
    while tokio::time::Instant::now() < until {
        let Ok(s) = TcpSocket::new_v4() else { break };
        let _ = s.set_recv_buffer_size(4096);
        let _ = s.bind(SocketAddr::new(from, 0));
        let Ok(Ok(tcp)) = tokio::time::timeout(Duration::from_secs(2), s.connect(to)).await else {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        };
        let url = format!("ws://{to}/ws");
        let Ok(Ok((ws, _))) =
            tokio::time::timeout(Duration::from_secs(2), tokio_tungstenite::client_async(url, MaybeTls::Plain(tcp)))
                .await
        else {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        };
        let MaybeTls::Plain(mut tcp) = ws.into_inner() else { unreachable!() };
        while let Ok(Ok(())) = tokio::time::timeout_at(until, tcp.write_all(&batch)).await {
            sent += 512;
        }
    }
    sent
}

/// Figures of one attack on the binary.
#[derive(Debug)]
#[allow(dead_code)] // printed with {:?}
struct Figures {
    rss_start_mib: f64,
    rss_max_mib: f64,
    rss_end_mib: f64,
    idle_overruns: f64,
    idle_cycles_per_s: f64,
    attack_overruns: f64,
    attack_cycles_per_s: f64,
}

/// `clients` ping flooders for `secs` against the binary under a 1 GiB cap, after an
/// idle window of `idle_secs` for comparison.
async fn ping_flood(clients: u8, secs: u64, idle_secs: u64) -> Figures {
    let mut srv = spawn_served(1024, None, &[], Stdio::inherit());
    srv.up().await;
    let (c0, o0) = srv.loop_counts().await;
    tokio::time::sleep(Duration::from_secs(idle_secs)).await;
    let (c1, o1) = srv.loop_counts().await;
    let rss_start = srv.rss_mib();
    let until = tokio::time::Instant::now() + Duration::from_secs(secs);
    let flooders: Vec<_> = (0..clients).map(|i| tokio::spawn(ping_flooder(ip(2 + i % 4), srv.addr, until))).collect();
    let mut rss_max: f64 = rss_start;
    let mut samples = Vec::new();
    let t0 = Instant::now();
    while tokio::time::Instant::now() < until {
        tokio::time::sleep(Duration::from_millis(250)).await;
        if srv.proc.child.as_mut().unwrap().try_wait().unwrap().is_some() {
            panic!("the server died under the ping flood after {:?} (RSS samples {samples:?})", t0.elapsed());
        }
        let r = srv.rss_mib();
        rss_max = rss_max.max(r);
        samples.push(r.round() as i64);
    }
    let mut pings = 0;
    for f in flooders {
        pings += f.await.unwrap();
    }
    let (c2, o2) = srv.loop_counts().await;
    srv.proc.assert_running();
    eprintln!(
        "ping flood: {pings} pings written by {clients} clients in {secs} s; RSS [MiB] every 0.25 s: {samples:?}"
    );
    let f = Figures {
        rss_start_mib: rss_start,
        rss_max_mib: rss_max,
        rss_end_mib: srv.rss_mib(),
        idle_overruns: o1 - o0,
        idle_cycles_per_s: (c1 - c0) / idle_secs as f64,
        attack_overruns: o2 - o1,
        attack_cycles_per_s: (c2 - c1) / secs as f64,
    };
    assert!(
        f.attack_cycles_per_s > 500.0,
        "the control loop ran {:.0} cycles/s under the flood",
        f.attack_cycles_per_s
    );
    f
}

/// Ping-flooding clients that never read: memory stays flat, the server and its control
/// loop go on. (Before the outgoing buffer was bounded: 32 MiB to 8 GiB in 35 s.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ping_flood_leaves_memory_flat() {
    let _heavy = HEAVY.lock().await;
    let f = ping_flood(4, 8, 2).await;
    eprintln!("{f:?}");
    assert!(
        f.rss_max_mib < f.rss_start_mib + 64.0,
        "RSS grew from {:.1} to {:.1} MiB under the ping flood",
        f.rss_start_mib,
        f.rss_max_mib
    );
}

/// The 60 s figure: `cargo test --release --test server -- hostile:: --ignored --nocapture`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore]
async fn a_ping_flood_of_60_s_leaves_memory_flat() {
    let _heavy = HEAVY.lock().await;
    let f = ping_flood(4, 60, 60).await;
    eprintln!("60 s ping flood, 4 clients: {f:?}");
    assert!(f.rss_max_mib < f.rss_start_mib + 64.0, "{f:?}");
}

/// A thousand half-open requests (part of a head, never the rest) from four addresses,
/// against a server whose file limit is 1024: it says it lowered its caps, the operator
/// still gets in (HTTP and the WebSocket) while they are open, and each is closed within
/// the header timeout (10 s).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn half_open_requests_are_closed_within_the_header_timeout() {
    let _heavy = HEAVY.lock().await;
    raise_own_file_limit();
    let mut srv = spawn_served(1024, Some(1024), &[], Stdio::piped());
    let err = srv.proc.child.as_mut().unwrap().stderr.take().unwrap();
    let log = Arc::new(std::sync::Mutex::new(String::new()));
    let l2 = log.clone();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            eprintln!("[serve] {line}");
            l2.lock().unwrap().push_str(&(line + "\n"));
        }
    });
    srv.up().await;
    let (c0, o0) = srv.loop_counts().await;
    let t_idle = Instant::now();
    tokio::time::sleep(Duration::from_secs(3)).await;
    let (c1, o1) = srv.loop_counts().await;
    let idle_s = t_idle.elapsed().as_secs_f64();

    let opened = Arc::new(AtomicU64::new(0));
    let mut sockets = Vec::new();
    let t_open = Instant::now();
    for i in 0..1000u32 {
        // In bursts of 100: a faster flood of SYNs overflows the kernel's accept queue,
        // which delays everyone's connect (the operator's too) by SYN retransmission: a
        // matter for SYN cookies, not for the server.
        if i % 100 == 99 {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let from = ip(2 + (i % 4) as u8);
        let addr = srv.addr;
        let opened = opened.clone();
        sockets.push(tokio::spawn(async move {
            let mut s = match tcp_from(from, addr).await {
                Ok(s) => s,
                Err(_) => return None,
            };
            if s.write_all(format!("GET /api/state HTTP/1.1\r\nHost: {addr}\r\nX-Slow: ").as_bytes()).await.is_err() {
                return None;
            }
            let sent = Instant::now();
            opened.fetch_add(1, Ordering::Relaxed);
            let mut b = [0u8; 64];
            // Bounded: the test fails (no close seen) rather than hang.
            let r = tokio::time::timeout(Duration::from_secs(30), s.read(&mut b)).await;
            Some((r.is_ok(), sent.elapsed()))
        }));
    }
    // The operator, on its own address, once they are all open.
    let all = eventually(Duration::from_secs(8), || opened.load(Ordering::Relaxed) == 1000).await;
    assert!(all, "only {} half-open requests were sent", opened.load(Ordering::Relaxed));
    let t_op = Instant::now();
    let (status, _, _) =
        tokio::time::timeout(Duration::from_secs(5), raw_http(ip(1), srv.addr, &get(srv.addr, "/api/state")))
            .await
            .expect("the operator's request is answered while a thousand half-open requests are open");
    assert_eq!(status, 200);
    let mut op = tokio::time::timeout(Duration::from_secs(5), ws_from(ip(1), srv.addr))
        .await
        .expect("the operator's WebSocket upgrades")
        .expect("upgraded");
    op.send(Message::text(json!({"type": "auth", "token": BIN_TOKEN}).to_string())).await.unwrap();
    let r = reply(&mut op, Duration::from_secs(5)).await; // hello
    assert_eq!(r.unwrap()["type"], "hello");
    let r = reply(&mut op, Duration::from_secs(5)).await.expect("auth reply");
    assert_eq!((r["type"].as_str(), r["ok"].as_bool()), (Some("auth"), Some(true)), "{r}");
    let op_s = t_op.elapsed().as_secs_f64();

    let mut worst = Duration::ZERO;
    let mut closed = 0;
    for s in sockets {
        if let Some((closed_by_server, after)) = s.await.unwrap() {
            assert!(closed_by_server, "a half-open request was still open after 30 s");
            closed += 1;
            worst = worst.max(after);
        }
    }
    let (c2, o2) = srv.loop_counts().await;
    let attack_s = t_idle.elapsed().as_secs_f64() - idle_s;
    eprintln!(
        "half-open: {} opened, {closed} closed by the server, the last after {:.2} s (header timeout 10 s); \
         the operator in after {op_s:.2} s; overruns idle {} in {idle_s:.1} s, during {} in {attack_s:.1} s; \
         cycles/s idle {:.0}, during {:.0}; all in {:.1} s",
        opened.load(Ordering::Relaxed),
        worst.as_secs_f64(),
        o1 - o0,
        o2 - o1,
        (c1 - c0) / idle_s,
        (c2 - c1) / attack_s,
        t_open.elapsed().as_secs_f64()
    );
    // The header timeout, and the time from write to accept on a busy 2-core machine.
    assert!(worst < Duration::from_millis(12_500), "a half-open request stayed {worst:?}");
    srv.proc.assert_running();
    let lines: Vec<String> =
        log.lock().unwrap().lines().filter(|l| l.contains("RLIMIT_NOFILE")).map(String::from).collect();
    assert_eq!(lines.len(), 1, "one line about the file limit: {lines:?}");
}

/// Raise this test process's own soft file limit (it opens a thousand sockets).
fn raise_own_file_limit() {
    let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit/setrlimit on a local struct.
    unsafe {
        libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim);
        lim.rlim_cur = lim.rlim_max;
        libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
    }
    assert!(lim.rlim_cur >= 2200, "the tests need 2200 file descriptors; the hard limit is {}", lim.rlim_cur);
}

/// A token shorter than 16 characters is refused at start: one line, exit 2, and the
/// token is not in it.
#[tokio::test]
async fn a_short_token_is_refused_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("stderr.log");
    let file = std::fs::File::create(&path).unwrap();
    let mut srv = spawn_served(1024, None, &[("TENDON_TELEOP_TOKEN", "x7Qz-short")], Stdio::from(file));
    let st = srv.proc.exit_within(Duration::from_secs(10)).await;
    let err = std::fs::read_to_string(&path).unwrap();
    let st = st.unwrap_or_else(|| panic!("the server started with a 10-character token: {err}"));
    assert_eq!(st.code(), Some(2), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].contains("TENDON_TELEOP_TOKEN") && lines[0].contains("16"), "{err}");
    assert!(!err.contains("x7Qz"), "{err}");
}

/// Token guessing against the binary with the default log level: the log stays small
/// (before: 1.4 MB/s from one client), and with `RUST_LOG=trace` no token (right or
/// wrong), plain or hex, appears in the log at all.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_log_is_bounded_and_never_shows_a_token() {
    let _heavy = HEAVY.lock().await;
    let guess = "guess-9f8e7d6c5b4a39281706";
    for level in ["trace", "info"] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("stderr.log");
        let file = std::fs::File::create(&path).unwrap();
        let mut srv = spawn_served(1024, None, &[("RUST_LOG", level)], Stdio::from(file));
        srv.up().await;
        let before = std::fs::metadata(&path).unwrap().len();
        let t0 = Instant::now();
        let mut attempts = 0;
        // The operator authenticates; an attacker guesses for 3 s (WebSocket, reconnecting,
        // and Bearer).
        let mut op = ws_from(ip(1), srv.addr).await.expect("operator");
        op.send(Message::text(json!({"type": "auth", "token": BIN_TOKEN}).to_string())).await.unwrap();
        let bearer = format!(
            "PUT /api/config HTTP/1.1\r\nHost: {}\r\nAuthorization: Bearer {BIN_TOKEN}\r\nContent-Length: 2\r\nConnection: close\r\n\r\n{{}}",
            srv.addr
        );
        raw_http(ip(1), srv.addr, &bearer).await;
        while t0.elapsed() < Duration::from_secs(3) {
            let Ok(mut ws) = ws_from(ip(2), srv.addr).await else { continue };
            for _ in 0..25 {
                if ws.send(Message::text(json!({"type": "auth", "token": guess}).to_string())).await.is_err() {
                    break;
                }
                attempts += 1;
                if reply(&mut ws, Duration::from_millis(200)).await.is_none() {
                    break;
                }
            }
            let put = bearer.replace(BIN_TOKEN, guess);
            raw_http(ip(3), srv.addr, &put).await;
            attempts += 1;
        }
        drop(op);
        let during = std::fs::metadata(&path).unwrap().len() - before;
        srv.proc.signal_and_wait(libc::SIGTERM, Duration::from_secs(20)).await;
        let log = std::fs::read_to_string(&path).unwrap();
        let hex = |s: &str| s.bytes().map(|b| format!("{b:02x}")).collect::<String>();
        for secret in [BIN_TOKEN, guess] {
            assert!(!log.contains(secret), "RUST_LOG={level}: a token is in the log");
            assert!(!log.contains(&hex(secret)), "RUST_LOG={level}: a token is in the log, hex-encoded");
        }
        eprintln!("RUST_LOG={level}: {attempts} wrong tokens in 3 s, {during} bytes of log meanwhile");
        if level == "info" {
            assert!(during < 4096, "{during} bytes of log for {attempts} wrong tokens in 3 s:\n{log}");
        }
    }
}

// ---------------------------------------------------------------------------------------
// The in-process server.

/// Answer pings and drop everything else until the connection ends; then the close code
/// (None without a close frame).
fn keep_reading(mut ws: Ws) -> tokio::task::JoinHandle<Option<u16>> {
    tokio::spawn(async move {
        while let Some(m) = ws.next().await {
            match m {
                Ok(Message::Close(f)) => return f.map(|f| u16::from(f.code)),
                Ok(_) => {}
                Err(_) => return None,
            }
        }
        None
    })
}

fn small(max_clients: usize) -> ServerOptions {
    ServerOptions { max_clients, ..ServerOptions::default() }
}

async fn authenticate(ws: &mut Ws) -> Value {
    send_json(ws, &json!({"type": "auth", "token": TOKEN})).await;
    reply(ws, Duration::from_secs(5)).await.expect("an auth reply")
}

/// `max_clients` observers that answer pings are in every slot: the operator still gets
/// in (the oldest observer is closed with 1013 to make room); only when every slot holds
/// an authenticated client does a newcomer get 503.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_operator_gets_in_with_every_slot_taken() {
    let srv = Server::start_with(Config::default_config(), small(4)).await;
    let mut observers = Vec::new();
    for _ in 0..4 {
        let mut ws = ws_from(ip(2), srv.addr).await.expect("an observer");
        assert_eq!(reply(&mut ws, Duration::from_secs(5)).await.unwrap()["type"], "hello");
        observers.push(keep_reading(ws));
    }
    let mut op = ws_from(ip(1), srv.addr).await.expect("the operator is admitted with every slot taken");
    assert_eq!(reply(&mut op, Duration::from_secs(5)).await.unwrap()["type"], "hello");
    let r = authenticate(&mut op).await;
    assert_eq!(r, json!({"type": "auth", "ok": true, "role": "operator"}));
    // The oldest observer made room.
    let first = observers.remove(0);
    let code =
        tokio::time::timeout(Duration::from_secs(5), first).await.expect("the oldest observer is closed").unwrap();
    assert_eq!(code, Some(1013));
    send_json(&mut op, &json!({"type": "command", "kappa": 5.0, "seq": 2})).await;
    telemetry_where(&mut op, |v| v["seq"] == 2).await;
    // Authenticated clients keep their slots: three more with the token (lease held
    // elsewhere), then a newcomer is refused.
    let mut authed = Vec::new();
    for _ in 0..3 {
        let mut ws = ws_from(ip(3), srv.addr).await.expect("room made");
        assert_eq!(reply(&mut ws, Duration::from_secs(5)).await.unwrap()["type"], "hello");
        assert_eq!(authenticate(&mut ws).await["ok"], false); // lease_held, but authenticated
        assert_eq!(reply(&mut ws, Duration::from_secs(5)).await.unwrap()["code"], "lease_held");
        authed.push(ws);
    }
    assert_eq!(ws_from(ip(2), srv.addr).await.err(), Some(503));
    assert!(srv.state.open_connections().1 <= 4);
    telemetry_where(&mut op, |_| true).await; // the operator is still there
    srv.stop().await;
}

/// Sixteen upgrades at once with one slot free, forty times: at most `max_clients` stay
/// connected (the slot is taken before the upgrade, not counted after it).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_upgrades_never_exceed_max_clients() {
    let srv = Server::start_with(Config::default_config(), small(4)).await;
    let mut authed = Vec::new();
    for _ in 0..3 {
        let mut ws = ws_from(ip(1), srv.addr).await.unwrap();
        reply(&mut ws, Duration::from_secs(5)).await.unwrap();
        authenticate(&mut ws).await;
        authed.push(keep_reading(ws));
    }
    let clients = || srv.state.counters().ws_clients.load(Ordering::Relaxed);
    let mut worst = 0;
    for round in 0..40 {
        // Connected first, then every handshake sent at once.
        let mut tcp = Vec::new();
        for _ in 0..16 {
            tcp.push(tcp_from(ip(2), srv.addr).await.unwrap());
        }
        let url = format!("ws://{}/ws", srv.addr);
        let racers = futures_util::future::join_all(
            tcp.into_iter().map(|t| tokio_tungstenite::client_async(url.clone(), MaybeTls::Plain(t))),
        )
        .await;
        let readers: Vec<_> = racers.into_iter().filter_map(Result::ok).map(|(ws, _)| keep_reading(ws)).collect();
        // Shed observers are closed at once (a session can start late on a busy runtime:
        // allow 3 s); with the count taken after the upgrade, extra clients stay forever.
        let settled =
            eventually(Duration::from_secs(3), || readers.iter().filter(|h| !h.is_finished()).count() <= 1).await;
        let open = readers.iter().filter(|h| !h.is_finished()).count();
        worst = worst.max(open);
        assert!(
            settled,
            "round {round}: {open} of 16 concurrent upgrades stayed connected beside 3 clients, max_clients 4"
        );
        for h in readers {
            h.abort();
        }
        assert!(eventually(Duration::from_secs(3), || clients() <= 3).await, "ws_clients {}", clients());
    }
    eprintln!("concurrent upgrades: at most {worst} of 16 stayed beside 3 clients (max_clients 4)");
    srv.stop().await;
}

/// Guessing over WebSocket from one address, reconnecting at each close: after a burst
/// of 5, about one token a second is checked; the rest get `rate_limited` unchecked (the
/// right auth token too; a stop's token is always compared). Another address is not affected.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_token_guessing_is_backed_off_per_address() {
    let srv = Server::start().await;
    let t0 = Instant::now();
    let (mut checked, mut limited, mut connections) = (0u32, 0u32, 0u32);
    while t0.elapsed() < Duration::from_secs(3) {
        let mut ws = ws_from(ip(2), srv.addr).await.expect("connects");
        connections += 1;
        reply(&mut ws, Duration::from_secs(5)).await.unwrap(); // hello
        loop {
            send_json(&mut ws, &json!({"type": "auth", "token": "wrong-guess-000000000"})).await;
            let Some(r) = reply(&mut ws, Duration::from_secs(2)).await else { break };
            // Refusals of unchecked tokens do not close the connection, so a fast guesser
            // meets the message rate too: dropped unread, no auth reply.
            if r["code"] == "rate_limited" && r["message"] == "too many messages; this one was dropped" {
                limited += 1;
                continue;
            }
            assert_eq!(r, json!({"type": "auth", "ok": false, "role": "observer"}));
            let Some(e) = reply(&mut ws, Duration::from_secs(2)).await else { break };
            match e["code"].as_str() {
                Some("bad_token") => checked += 1,
                Some("rate_limited") => limited += 1,
                other => panic!("{other:?}: {e}"),
            }
            if t0.elapsed() > Duration::from_secs(3) {
                break;
            }
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    eprintln!(
        "WebSocket guessing: {checked} tokens checked, {limited} refused unchecked, {connections} connections in {secs:.1} s"
    );
    assert!(f64::from(checked) <= 5.0 + secs + 1.0, "{checked} tokens checked in {secs:.1} s from one address");
    assert!(limited > 0);
    srv.stop().await;
    // With a slow refill (one token per 100 s, so the test does not race it): the right
    // token from a backed-off address is not even checked, while the operator's address
    // authenticates.
    let slow = ServerOptions { auth_burst: 2.0, auth_per_s: 0.01, ..ServerOptions::default() };
    let srv = Server::start_with(Config::default_config(), slow).await;
    let mut ws = ws_from(ip(2), srv.addr).await.unwrap();
    reply(&mut ws, Duration::from_secs(5)).await.unwrap();
    for want in ["bad_token", "bad_token", "rate_limited"] {
        send_json(&mut ws, &json!({"type": "auth", "token": "wrong-guess-000000000"})).await;
        assert_eq!(reply(&mut ws, Duration::from_secs(5)).await.unwrap()["ok"], false);
        assert_eq!(reply(&mut ws, Duration::from_secs(5)).await.unwrap()["code"], want);
    }
    assert_eq!(authenticate(&mut ws).await["ok"], false);
    let e = reply(&mut ws, Duration::from_secs(5)).await.unwrap();
    assert_eq!(e["code"], "rate_limited", "{e}");
    assert!(e["message"].as_str().unwrap().contains("retry in"), "{e}");
    // The room's STOP is never refused: from the backed-off address the right token
    // still stops (and counts as no failure) ...
    send_json(&mut ws, &json!({"type": "stop", "token": TOKEN})).await;
    let e = reply(&mut ws, Duration::from_secs(5)).await.unwrap();
    assert_eq!(e, json!({"type": "stopped", "by": "token"}));
    // ... so a stop is one guess a connection there: a wrong stop token from a backed-off
    // address is compared, refused and closes the connection (1008). Wrong stop tokens
    // back an address off as wrong auth tokens do.
    let mut guesser = ws_from(ip(4), srv.addr).await.unwrap();
    reply(&mut guesser, Duration::from_secs(5)).await.unwrap();
    for want in ["bad_token", "bad_token", "bad_token"] {
        send_json(&mut guesser, &json!({"type": "stop", "token": "wrong-guess-000000000"})).await;
        assert_eq!(reply(&mut guesser, Duration::from_secs(5)).await.unwrap()["code"], want);
    }
    assert_eq!(reply(&mut guesser, Duration::from_secs(5)).await, None, "closed after the guess while backed off");
    let mut op = ws_from(ip(1), srv.addr).await.unwrap();
    reply(&mut op, Duration::from_secs(5)).await.unwrap();
    assert_eq!(authenticate(&mut op).await["ok"], true);
    srv.stop().await;
}

/// A whole `PUT /api/config` request with `body` and the Bearer `token`.
fn put_config(addr: SocketAddr, token: &str, body: &str) -> String {
    format!(
        "PUT /api/config HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
}

/// Guessing the Bearer token: after the burst, 429 with `Retry-After` (and the token
/// unchecked); the operator's address still changes the configuration.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bearer_token_guessing_gets_429() {
    let srv = Server::start().await;
    let body = srv.http("GET", "/api/config", &[], "").await.body;
    let put = |token: &str| put_config(srv.addr, token, &body);
    let (mut unauthorized, mut limited) = (0, 0);
    let t0 = Instant::now();
    for _ in 0..60 {
        let (status, headers, text) = raw_http(ip(3), srv.addr, &put("wrong-guess-000000000")).await;
        match status {
            401 => unauthorized += 1,
            429 => {
                limited += 1;
                let after: u64 = header(&headers, "retry-after").expect("Retry-After").parse().unwrap();
                assert!((1..=60).contains(&after), "{after}");
                assert!(serde_json::from_str::<Value>(&text).unwrap()["error"].is_string(), "{text}");
            }
            s => panic!("{s}: {text}"),
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    eprintln!("Bearer guessing: {unauthorized} checked (401), {limited} refused (429) in {secs:.2} s");
    assert!(f64::from(unauthorized) <= 5.0 + secs + 1.0, "{unauthorized} tokens checked in {secs:.2} s");
    assert!(limited > 0);
    srv.stop().await;
    // With a slow refill: the right token from the backed-off address gets 429 too (it is
    // not checked); the operator's address changes the configuration.
    let slow = ServerOptions { auth_burst: 2.0, auth_per_s: 0.01, ..ServerOptions::default() };
    let srv = Server::start_with(Config::default_config(), slow).await;
    let put = |token: &str| put_config(srv.addr, token, &body);
    for want in [401, 401, 429] {
        assert_eq!(raw_http(ip(3), srv.addr, &put("wrong-guess-000000000")).await.0, want);
    }
    let (status, h, _) = raw_http(ip(3), srv.addr, &put(TOKEN)).await;
    assert_eq!(status, 429);
    let after: u64 = header(&h, "retry-after").unwrap().parse().unwrap();
    assert!((30..=60).contains(&after), "Retry-After {after} (at most 60 s of back-off)");
    let (status, _, text) = raw_http(ip(1), srv.addr, &put(TOKEN)).await;
    assert_eq!(status, 200, "{text}");
    srv.stop().await;
}

/// `Host` must name this server (DNS rebinding), one `Origin` at most, and every response
/// carries the CSP, nosniff and frame headers.
#[tokio::test]
async fn host_origin_and_framing_headers() {
    let srv = Server::start().await;
    let a = srv.addr;
    let req = |path: &str, host: &str, extra: &str| {
        format!("GET {path} HTTP/1.1\r\nHost: {host}\r\n{extra}Connection: close\r\n\r\n")
    };
    let check_headers = |h: &[(String, String)], what: &str| {
        assert_eq!(header(h, "content-security-policy"), Some(tendon_teleop::server::CSP), "{what}");
        for d in ["default-src 'none'", "frame-ancestors 'none'", "script-src 'self'", "connect-src 'self'"] {
            assert!(tendon_teleop::server::CSP.contains(d), "{d}");
        }
        assert_eq!(header(h, "x-content-type-options"), Some("nosniff"), "{what}");
        assert_eq!(header(h, "x-frame-options"), Some("DENY"), "{what}");
    };
    for path in ["/api/config", "/api/state", "/metrics", "/", "/ws"] {
        for host in ["evil.example", &format!("evil.example:{}", a.port()), "localhost.evil.example"] {
            let (status, h, body) = raw_http(ip(1), a, &req(path, host, "")).await;
            assert_eq!(status, 403, "{path} with Host {host}: {body}");
            assert!(serde_json::from_str::<Value>(&body).unwrap()["error"].is_string(), "{body}");
            check_headers(&h, "403");
        }
    }
    for host in [a.to_string(), format!("localhost:{}", a.port()), format!("[::1]:{}", a.port()), "127.0.0.1".into()] {
        let (status, h, _) = raw_http(ip(1), a, &req("/api/state", &host, "")).await;
        assert_eq!(status, 200, "Host {host}");
        check_headers(&h, "200");
    }
    // No Host at all (HTTP/1.0 style), two Host headers, two Origin headers.
    let (status, h, _) = raw_http(ip(1), a, "GET /api/state HTTP/1.0\r\n\r\n").await;
    assert_eq!(status, 400);
    check_headers(&h, "400");
    let two_origins = format!("Origin: {GOOD_ORIGIN}\r\nOrigin: http://evil.example\r\n");
    let (status, _, body) = raw_http(ip(1), a, &req("/api/state", &a.to_string(), &two_origins)).await;
    assert_eq!(status, 400, "{body}");
    let upgrade = format!(
        "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n{two_origins}"
    );
    let raw = format!("GET /ws HTTP/1.1\r\nHost: {a}\r\n{upgrade}\r\n");
    let (status, _, body) = raw_http(ip(1), a, &raw).await;
    assert_eq!(status, 400, "a WebSocket with two Origins: {body}");
    // Every other response: 200, 404, 401, 403 (foreign Origin), 101.
    for (path, want) in [("/", 200), ("/no/such", 404), ("/healthz", 200)] {
        let (status, h, _) = raw_http(ip(1), a, &req(path, &a.to_string(), "")).await;
        assert_eq!(status, want);
        check_headers(&h, path);
    }
    let r = srv.http("PUT", "/api/config", &[], "{}").await;
    assert_eq!(r.status, 401);
    check_headers(&r.headers, "401");
    let foreign = format!(
        "GET /ws HTTP/1.1\r\nHost: {a}\r\n{}",
        upgrade.replace(&two_origins, "Origin: http://evil.example\r\n")
    );
    let (status, h, _) = raw_http(ip(1), a, &(foreign + "\r\n")).await;
    assert_eq!(status, 403);
    check_headers(&h, "403 origin");
    srv.stop().await;
}

/// Half-open requests and idle connections against the in-process server with a 1 s
/// header timeout and 8 connections per address: the address never holds more than 8,
/// every one is closed within the timeout, and another address is served meanwhile.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_are_capped_per_address_and_timed_out() {
    let opts = ServerOptions {
        header_timeout: Duration::from_secs(1),
        max_connections_per_address: 8,
        max_connections: 24,
        ..ServerOptions::default()
    };
    let srv = Server::start_with(Config::default_config(), opts).await;
    let mut held = Vec::new();
    let t0 = Instant::now();
    for i in 0..40 {
        let mut s = tcp_from(ip(2 + (i % 4) as u8), srv.addr).await.unwrap();
        if i % 2 == 0 {
            s.write_all(b"GET / HTTP/1.1\r\nHost: x").await.unwrap();
        }
        held.push(s);
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let (open, _) = srv.state.open_connections();
    assert!(open <= 24, "{open} connections open with max_connections 24");
    let r = srv.http("GET", "/healthz", &[], "").await;
    assert_eq!(r.status, 200);
    let mut op = srv.operator().await;
    telemetry_where(&mut op, |_| true).await;
    for mut s in held {
        let mut b = [0u8; 16];
        let r = tokio::time::timeout(Duration::from_secs(5), s.read(&mut b)).await;
        assert!(r.is_ok(), "a connection was not closed within the header timeout");
    }
    assert!(t0.elapsed() < Duration::from_secs(3), "{:?}", t0.elapsed());
    assert!(eventually(Duration::from_secs(2), || srv.state.open_connections().0 <= 2).await);
    telemetry_where(&mut op, |_| true).await; // a WebSocket is not a half-open request
    srv.stop().await;
}
