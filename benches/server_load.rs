//! Server load bench: `cargo bench --bench server_load [-- --seconds 30 --observers 100
//! --rate 500 --idle 30 --client-nagle]`. Prints one JSON object. `--idle` defaults to
//! `--seconds`.
//!
//! One process: the real controller (`Controller` behind the real `LiveControl`) on the
//! virtual rig (simulated drives and catheter) with the compiled-in fig11 configuration
//! (1 kHz), the axum server (`server::serve`, 127.0.0.1:0) on a 2-worker tokio runtime as
//! `serve` builds it, and on a separate single-threaded tokio runtime `--observers`
//! WebSocket observers plus one operator (authenticated with the token) sending `--rate`
//! commands/s, a smooth curvature sweep with increasing `seq`, for `--seconds`.
//!
//! Phases: start, wait until the drives are enabled (`holding`); `--idle` s with no client
//! (the baseline window); connect every client, settle 1 s; the load window of `--seconds`.
//! Overruns also happen with no load at all on a shared or virtual machine (preempted or
//! stolen CPU), so the figure to read is the load window's against the idle window's.
//!
//! What each figure measures:
//! - `latency_us.server_to_bus`: for each command, t0 = `CLOCK_MONOTONIC` when the server
//!   calls `ControlPort::command` for it (the WebSocket frame read, JSON parsed and
//!   validated; immediately before the write into the controller's command mailbox),
//!   recorded by a thin `ControlPort` wrapper around `LiveControl` in this bench. t1 =
//!   `CLOCK_MONOTONIC` just after the first RPDO1 (first drive) of the first control
//!   cycle that applied this command or a later one was handed to the virtual bus,
//!   recorded by the controller's optional probe (`control::probe`). The mailbox is
//!   latest-wins: a command overwritten before any cycle read it (`superseded`) is
//!   measured to the RPDO1 carrying the command that replaced it.
//! - `latency_us.client_to_bus`: the same t1 against the operator client's send time
//!   (just before the frame is written to the loopback socket): adds the client's
//!   WebSocket framing, loopback TCP and the server task's wake-up and parsing.
//! - `latency_us.client_to_server`: client send time to t0.
//! - `telemetry_rate_hz`: per client, telemetry messages received during the load window
//!   divided by its length, min/median/max over every client (observers and operator),
//!   against `server.telemetry_hz`; `worst_gap_ms` is the longest wait between two
//!   telemetry messages of one client in the window.
//! - `loop`: overruns, cycles and the wake-up jitter distribution of each window (idle,
//!   load) from the probe's per-cycle histogram (1 us buckets, differences of snapshots
//!   at the window edges); and `loop_stats()` as the server reads it (`/metrics`:
//!   cumulative since start) after the idle window and after the load window.
//! - `rss_kib`: `VmRSS` of `/proc/self/status` every second from start to the end of the
//!   load window (the whole process: controller, server and the clients); `load_slope`
//!   is the least-squares slope over the load window's samples; `flat` = that slope times
//!   the window is under 1 MiB.
//! - Clients set TCP_NODELAY (as browsers do for WebSockets); `--client-nagle` leaves
//!   Nagle's algorithm on, which holds small frames for the server's delayed ACK and
//!   bunches commands by tens of ms. The server's accepted sockets keep Nagle on
//!   (`server::serve` takes a plain `TcpListener`).
//! - Commands are paced on a std thread with `clock_nanosleep` at k / rate plus a random
//!   offset in [0, 1 ms) each, so sends do not lock to the control loop's phase and no two
//!   leave the client within 1 ms of each other.

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tendon_teleop::config::Config;
use tendon_teleop::control::probe::{Applied, CycleSnapshot};
use tendon_teleop::control::realtime::{monotonic_ns, sleep_until};
use tendon_teleop::control::{Command, Controller, Probe, StartOptions};
use tendon_teleop::server::{self, AppState, ControlPort, LiveControl, LoopMetrics, ServerOptions, SwapError, Token};
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "load-bench-token-0123456789";

struct Args {
    seconds: f64,
    observers: usize,
    rate: f64,
    idle: f64,
    /// Leave Nagle's algorithm on in the clients' sockets (default: TCP_NODELAY, as browsers do).
    nagle: bool,
}

fn args() -> Args {
    let mut a = Args { seconds: 30.0, observers: 100, rate: 500.0, idle: f64::NAN, nagle: false };
    let v: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < v.len() {
        let next = v.get(i + 1);
        let num = |what: &str| -> f64 {
            next.and_then(|s| s.parse().ok()).unwrap_or_else(|| panic!("{what} needs a number"))
        };
        match v[i].as_str() {
            "--seconds" => a.seconds = num("--seconds"),
            "--observers" => a.observers = num("--observers") as usize,
            "--rate" => a.rate = num("--rate"),
            "--idle" => a.idle = num("--idle"),
            "--client-nagle" => {
                a.nagle = true;
                i += 1;
                continue;
            }
            _ => {
                i += 1; // `--bench` from cargo, and anything else
                continue;
            }
        }
        i += 2;
    }
    if a.idle.is_nan() {
        a.idle = a.seconds; // a baseline as long as the load window, so overrun counts compare
    }
    a
}

/// `LiveControl` with the time each command reached it, by seq.
struct Timed {
    inner: Arc<LiveControl>,
    received_ns: Arc<[AtomicU64]>,
}

impl ControlPort for Timed {
    fn command(&self, cmd: Command) {
        if let Some(c) = self.received_ns.get(cmd.seq as usize) {
            c.store(monotonic_ns(), Ordering::Relaxed);
        }
        self.inner.command(cmd);
    }
    fn stop(&self) {
        self.inner.stop();
    }
    fn reset(&self) {
        self.inner.reset();
    }
    fn telemetry_json(&self) -> Value {
        self.inner.telemetry_json()
    }
    fn state(&self) -> &'static str {
        self.inner.state()
    }
    fn swap_config(&self, cfg: Config) -> Result<(), SwapError> {
        self.inner.swap_config(cfg)
    }
    fn metrics(&self) -> LoopMetrics {
        self.inner.metrics()
    }
}

/// The load window, shared with the clients: [start, end) in monotonic ns (0 = not yet).
#[derive(Default)]
struct Window {
    start: AtomicU64,
    end: AtomicU64,
}

impl Window {
    fn contains(&self, t: u64) -> bool {
        let s = self.start.load(Ordering::Acquire);
        let e = self.end.load(Ordering::Acquire);
        s != 0 && t >= s && (e == 0 || t < e)
    }
}

/// What one client saw in the load window.
#[derive(Clone, Copy, Debug, Default)]
struct ClientStats {
    telemetry: u64,
    worst_gap_ns: u64,
    errors: u64,
    closed_early: bool,
}

/// Count telemetry in the window (no allocation per message beyond the socket's own).
fn on_message(m: &Message, w: &Window, last: &mut u64, st: &mut ClientStats) {
    if let Message::Text(t) = m {
        let s = t.as_str();
        if s.contains("\"type\":\"telemetry\"") {
            let now = monotonic_ns();
            if w.contains(now) {
                st.telemetry += 1;
                if w.contains(*last) {
                    st.worst_gap_ns = st.worst_gap_ns.max(now - *last);
                }
            }
            *last = now;
        } else if s.contains("\"type\":\"error\"") {
            st.errors += 1;
        }
    }
}

async fn connect(
    url: &str,
    nagle: bool,
) -> tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>> {
    let (ws, _) = tokio_tungstenite::connect_async_with_config(url, None, !nagle).await.expect("WebSocket connects");
    ws
}

/// Everything the clients' runtime reports back.
struct ClientsOut {
    stats: Vec<ClientStats>,
}

#[allow(clippy::too_many_arguments)]
async fn clients(
    url: String,
    observers: usize,
    window: Arc<Window>,
    connected: std::sync::mpsc::Sender<()>,
    mut ticks: tokio::sync::mpsc::UnboundedReceiver<u64>,
    sent_ns: Arc<[AtomicU64]>,
    max_kappa: f64,
    rate: f64,
    done: Arc<AtomicBool>,
    nagle: bool,
) -> ClientsOut {
    let mut tasks = Vec::new();
    let mut sockets = futures_util::future::join_all((0..observers).map(|_| connect(&url, nagle))).await;
    for mut ws in sockets.drain(..) {
        let w = window.clone();
        let done = done.clone();
        tasks.push(tokio::spawn(async move {
            let mut st = ClientStats::default();
            let mut last = 0;
            loop {
                if done.load(Ordering::Acquire) {
                    let _ = tokio::time::timeout(Duration::from_secs(1), ws.close(None)).await;
                    return st;
                }
                match tokio::time::timeout(Duration::from_millis(100), ws.next()).await {
                    Err(_) => {}
                    Ok(Some(Ok(m))) => on_message(&m, &w, &mut last, &mut st),
                    Ok(_) => {
                        st.closed_early = !done.load(Ordering::Acquire);
                        return st;
                    }
                }
            }
        }));
    }
    // The operator.
    let mut op = connect(&url, nagle).await;
    op.send(Message::text(json!({"type": "auth", "token": TOKEN, "take_over": false}).to_string())).await.unwrap();
    loop {
        match op.next().await {
            Some(Ok(Message::Text(t))) if t.as_str().contains("\"type\":\"auth\"") => {
                assert!(t.as_str().contains("\"ok\":true"), "operator auth refused: {t}");
                break;
            }
            Some(Ok(_)) => {}
            other => panic!("operator connection ended: {other:?}"),
        }
    }
    let (mut sink, mut stream) = op.split();
    let w = window.clone();
    let done_r = done.clone();
    let reader = tokio::spawn(async move {
        let mut st = ClientStats::default();
        let mut last = 0;
        while let Some(Ok(m)) = stream.next().await {
            on_message(&m, &w, &mut last, &mut st);
        }
        st.closed_early = !done_r.load(Ordering::Acquire);
        st
    });
    let _ = connected.send(());
    // Commands as the pacer releases them: a sweep of +-0.6 max_curvature at 0.25 Hz.
    while let Some(k) = ticks.recv().await {
        let t = k as f64 / rate;
        let kappa = 0.6 * max_kappa * (2.0 * std::f64::consts::PI * 0.25 * t).sin();
        let msg = format!(r#"{{"type":"command","kappa":{kappa:.6},"seq":{k}}}"#);
        if let Some(c) = sent_ns.get(k as usize) {
            c.store(monotonic_ns(), Ordering::Relaxed);
        }
        sink.send(Message::text(msg)).await.expect("operator send");
    }
    // Let observers see the end, then close everything.
    done.store(true, Ordering::Release);
    let _ = sink.close().await;
    let mut stats = Vec::new();
    for t in tasks {
        stats.push(t.await.unwrap());
    }
    stats
        .push(tokio::time::timeout(Duration::from_secs(3), reader).await.ok().and_then(Result::ok).unwrap_or_default());
    ClientsOut { stats }
}

fn vmrss_kib() -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

/// The scheduling policy of the thread named `name` (1 = SCHED_FIFO), from /proc.
fn thread_policy(name: &str) -> Option<u32> {
    for e in std::fs::read_dir("/proc/self/task").ok()?.flatten() {
        let comm = std::fs::read_to_string(e.path().join("comm")).unwrap_or_default();
        if comm.trim() == name {
            let sched = std::fs::read_to_string(e.path().join("sched")).ok()?;
            return sched
                .lines()
                .find(|l| l.starts_with("policy"))
                .and_then(|l| l.split(':').nth(1))
                .and_then(|v| v.trim().parse().ok());
        }
    }
    None
}

fn percentiles_us(mut v: Vec<u64>) -> Value {
    if v.is_empty() {
        return json!({"n": 0});
    }
    v.sort_unstable();
    let q = |p: f64| v[(((p * v.len() as f64).ceil() as usize).max(1) - 1).min(v.len() - 1)] as f64 / 1000.0;
    json!({"n": v.len(), "p50": q(0.5), "p99": q(0.99), "p999": q(0.999), "max": q(1.0), "mean": v.iter().sum::<u64>() as f64 / v.len() as f64 / 1000.0})
}

fn window_json(d: &CycleSnapshot) -> Value {
    json!({
        "cycles": d.cycles,
        "overruns": d.overruns,
        "jitter_us": {"p50": d.jitter_quantile_us(0.5), "p99": d.jitter_quantile_us(0.99), "p999": d.jitter_quantile_us(0.999)},
    })
}

fn metrics_json(m: &LoopMetrics) -> Value {
    json!({"cycles": m.cycles, "overruns": m.overruns, "jitter_p50_us": m.jitter_p50_us, "jitter_p99_us": m.jitter_p99_us, "jitter_max_us": m.jitter_max_us, "faults": m.faults})
}

fn main() {
    let a = args();
    let mut cfg = Config::default_config();
    cfg.server.bind = "127.0.0.1:0".into();
    let rate_hz = cfg.controller.rate_hz;
    let telemetry_hz = cfg.server.telemetry_hz;
    let period_us = 1e6 / f64::from(rate_hz);
    let n_cmds = (a.rate * a.seconds).round() as u64;

    // Controller on the virtual rig, with the probe.
    let (bus, mut rig) = tendon_teleop::sim::virtual_rig(&cfg, None).expect("virtual rig");
    let ctl = Controller::start(
        &cfg,
        bus,
        StartOptions { measured: Some(rig.measured.clone()), plant: rig.plant(), ..Default::default() },
    )
    .expect("controller starts");
    let probe = Arc::new(Probe::new(1 << 16));
    assert!(ctl.attach_probe(probe.clone()));
    let port = Arc::new(LiveControl::new(ctl, &cfg));
    let received_ns: Arc<[AtomicU64]> = (0..=n_cmds + 1).map(|_| AtomicU64::new(0)).collect();
    let sent_ns: Arc<[AtomicU64]> = (0..=n_cmds + 1).map(|_| AtomicU64::new(0)).collect();
    let timed = Arc::new(Timed { inner: port.clone(), received_ns: received_ns.clone() });
    // The default max_clients (64) would refuse 100 observers with HTTP 503.
    let options = ServerOptions { max_clients: a.observers + 8, ..ServerOptions::default() };
    let state = AppState::with_options(cfg.clone(), timed.clone(), Token::new(TOKEN), options);

    // The server, as `serve` runs it: a 2-worker runtime.
    let server_rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let listener = server_rt.block_on(tokio::net::TcpListener::bind(&cfg.server.bind)).unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server_task = server_rt.spawn(server::serve(listener, state, async move {
        let _ = stop_rx.await;
    }));

    // Drives enabled.
    let t_start = monotonic_ns();
    while timed.state() != "holding" {
        assert!(monotonic_ns() - t_start < 10_000_000_000, "controller never enabled: {}", timed.state());
        std::thread::sleep(Duration::from_millis(10));
    }
    let rt_policy = thread_policy("control-rt");

    // RSS sampler and probe drain, every second.
    let sampling = Arc::new(AtomicBool::new(true));
    let rss: Arc<Mutex<Vec<(f64, u64)>>> = Arc::new(Mutex::new(Vec::with_capacity(4096)));
    let applied: Arc<Mutex<Vec<Applied>>> =
        Arc::new(Mutex::new(Vec::with_capacity((n_cmds as usize + 1024).min(1 << 22))));
    let sampler = {
        let (sampling, rss, applied, probe) = (sampling.clone(), rss.clone(), applied.clone(), probe.clone());
        std::thread::spawn(move || {
            let mut next = monotonic_ns();
            let mut cursor = 0;
            loop {
                cursor = probe.drain_into(cursor, &mut applied.lock().unwrap());
                if !sampling.load(Ordering::Acquire) {
                    break;
                }
                rss.lock().unwrap().push(((monotonic_ns() - t_start) as f64 * 1e-9, vmrss_kib()));
                next += 1_000_000_000;
                sleep_until(next);
            }
        })
    };

    // Idle baseline.
    let idle_a = probe.snapshot();
    std::thread::sleep(Duration::from_secs_f64(a.idle));
    let idle_b = probe.snapshot();
    let metrics_idle = timed.metrics();

    // Clients.
    let window = Arc::new(Window::default());
    let (conn_tx, conn_rx) = std::sync::mpsc::channel();
    let (tick_tx, tick_rx) = tokio::sync::mpsc::unbounded_channel::<u64>();
    let done = Arc::new(AtomicBool::new(false));
    let client_thread = {
        let url = format!("ws://{addr}/ws");
        let (window, sent_ns, done) = (window.clone(), sent_ns.clone(), done.clone());
        let (observers, max_kappa, rate, nagle) = (a.observers, cfg.controller.max_curvature, a.rate, a.nagle);
        std::thread::Builder::new()
            .name("load-clients".into())
            .spawn(move || {
                let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
                rt.block_on(clients(url, observers, window, conn_tx, tick_rx, sent_ns, max_kappa, rate, done, nagle))
            })
            .unwrap()
    };
    conn_rx.recv_timeout(Duration::from_secs(30)).expect("every client connected");
    std::thread::sleep(Duration::from_secs(1));

    // Load window: the pacer releases command k at k / rate + U[0, 1 ms).
    let load_a = probe.snapshot();
    let w0 = monotonic_ns();
    window.start.store(w0, Ordering::Release);
    {
        use rand::Rng;
        let mut rng = rand::rng();
        let step_ns = 1e9 / a.rate;
        for k in 1..=n_cmds {
            let at = w0 + ((k - 1) as f64 * step_ns) as u64 + rng.random_range(0..1_000_000u64);
            sleep_until(at);
            if tick_tx.send(k).is_err() {
                break;
            }
        }
    }
    let w1 = (w0 + (a.seconds * 1e9) as u64).max(monotonic_ns());
    sleep_until(w1);
    window.end.store(w1, Ordering::Release);
    let load_b = probe.snapshot();
    let metrics_load = timed.metrics();
    drop(tick_tx);
    std::thread::sleep(Duration::from_millis(100));
    sampling.store(false, Ordering::Release);
    sampler.join().unwrap();
    let out = client_thread.join().unwrap();
    let _ = stop_tx.send(());
    let _ = server_rt.block_on(server_task);
    let final_metrics = timed.metrics();
    port.shutdown();
    drop(rig);

    // Latency: each command against the first applying cycle with seq >= its own.
    let applied = applied.lock().unwrap().clone();
    let (mut s2b, mut c2b, mut c2s) = (Vec::new(), Vec::new(), Vec::new());
    let (mut exact, mut superseded, mut never, mut received) = (0u64, 0u64, 0u64, 0u64);
    let mut j = 0;
    for k in 1..=n_cmds {
        let r = received_ns[k as usize].load(Ordering::Relaxed);
        let s = sent_ns[k as usize].load(Ordering::Relaxed);
        if r == 0 {
            continue;
        }
        received += 1;
        while j < applied.len() && applied[j].seq < k {
            j += 1;
        }
        let Some(ap) = applied.get(j) else {
            never += 1;
            continue;
        };
        if ap.seq == k {
            exact += 1;
        } else {
            superseded += 1;
        }
        s2b.push(ap.bus_ns.saturating_sub(r));
        if s != 0 {
            c2b.push(ap.bus_ns.saturating_sub(s));
            c2s.push(r.saturating_sub(s));
        }
    }
    let s2b_json = percentiles_us(s2b);
    let bound_us = period_us + 500.0;
    let p99 = s2b_json["p99"].as_f64().unwrap_or(f64::INFINITY);

    // Telemetry rate per client.
    let win_s = (w1 - w0) as f64 * 1e-9;
    let mut rates: Vec<f64> = out.stats.iter().map(|s| s.telemetry as f64 / win_s).collect();
    rates.sort_by(f64::total_cmp);
    let worst_gap_ms = out.stats.iter().map(|s| s.worst_gap_ns).max().unwrap_or(0) as f64 * 1e-6;

    // Memory.
    let rss = rss.lock().unwrap().clone();
    let t_w0 = (w0 - t_start) as f64 * 1e-9;
    let t_w1 = (w1 - t_start) as f64 * 1e-9;
    let load: Vec<(f64, f64)> =
        rss.iter().filter(|(t, _)| *t >= t_w0 && *t <= t_w1).map(|&(t, v)| (t, v as f64)).collect();
    let slope = if load.len() >= 2 {
        let n = load.len() as f64;
        let mt = load.iter().map(|p| p.0).sum::<f64>() / n;
        let mv = load.iter().map(|p| p.1).sum::<f64>() / n;
        let cov: f64 = load.iter().map(|p| (p.0 - mt) * (p.1 - mv)).sum();
        let var: f64 = load.iter().map(|p| (p.0 - mt).powi(2)).sum();
        cov / var
    } else {
        0.0
    };

    let report = json!({
        "bench": "server_load",
        "config": "Config::default_config() (fig11, 3 planar tendons)",
        "rate_hz": rate_hz,
        "period_us": period_us,
        "telemetry_hz": telemetry_hz,
        "observers": a.observers,
        "operators": 1,
        "commands_per_s": a.rate,
        "seconds": a.seconds,
        "idle_seconds": a.idle,
        "client_tcp_nodelay": !a.nagle,
        "control_thread_sched_fifo": rt_policy == Some(1),
        "commands": {
            "sent": n_cmds,
            "received_by_server": received,
            "applied_exactly": exact,
            "superseded_in_mailbox": superseded,
            "never_applied": never,
            "operator_errors": out.stats.last().map_or(0, |s| s.errors),
        },
        "latency_us": {
            "server_to_bus": s2b_json,
            "client_to_bus": percentiles_us(c2b),
            "client_to_server": percentiles_us(c2s),
        },
        "latency_bound_us": bound_us,
        "p99_within_period_plus_0_5ms": p99 <= bound_us,
        "telemetry_rate_hz": {
            "expected": telemetry_hz,
            "clients": rates.len(),
            "min": rates.first(),
            "median": rates.get(rates.len() / 2),
            "max": rates.last(),
            "worst_gap_ms": worst_gap_ms,
            "clients_closed_early": out.stats.iter().filter(|s| s.closed_early).count(),
        },
        "loop": {
            "idle_window": window_json(&idle_b.since(&idle_a)),
            "load_window": window_json(&load_b.since(&load_a)),
            "loop_stats_after_idle": metrics_json(&metrics_idle),
            "loop_stats_after_load": metrics_json(&metrics_load),
            "loop_stats_final": metrics_json(&final_metrics),
        },
        "rss_kib": {
            "first": rss.first().map(|p| p.1),
            "max": rss.iter().map(|p| p.1).max(),
            "last": rss.last().map(|p| p.1),
            "load_window_first": load.first().map(|p| p.1),
            "load_window_last": load.last().map(|p| p.1),
            "load_slope_kib_per_s": slope,
            "flat": (slope * a.seconds).abs() < 1024.0,
            "samples": rss.iter().map(|p| p.1).collect::<Vec<_>>(),
        },
    });
    println!("{}", serde_json::to_string_pretty(&report).unwrap());
}
