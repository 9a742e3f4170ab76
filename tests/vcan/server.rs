//! End-to-end tests of the `mock-drives` and `serve` subcommands over a real kernel's
//! `vcan0` (feature `vcan-tests`; run by `scripts/vcan-vm-test.sh` in the QEMU micro-VM,
//! or on a host after `sudo scripts/vcan-up.sh`).
//!
//! Three processes and a socket share `vcan0`: `tendon-teleop mock-drives` (the simulated
//! drives and catheter), `tendon-teleop serve` (the controller behind the WebSocket API),
//! this test's WebSocket client, and a raw CAN socket of this test that watches the traffic.
//! The binary is `env!("CARGO_BIN_EXE_tendon-teleop")`; the VM script copies it into the
//! initramfs next to the test executables.
//!
//! Every test takes [`common::lock`] (as in `tests/vcan/socketcan.rs`): every socket on `vcan0`
//! sees every other socket's frames. Without `vcan0` the test says why it did nothing,
//! unless `VCAN_TESTS_STRICT=1` (set in the VM), where that is a failure. Waits are
//! generous (the VM is emulated) and nothing asserts on wall-clock durations.

use crate::common;

use crate::common::{Proc, Ws, floats, free_port, ints, lock, strict};
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::io::Write;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tendon_teleop::can::cia402::{self, Message, NmtState};
use tendon_teleop::can::{CanBus, SocketCanBus};
use tokio_tungstenite::tungstenite;

const IFACE: &str = "vcan0";
const BIN: &str = env!("CARGO_BIN_EXE_tendon-teleop");
const TOKEN: &str = "vcan-server-test-token-0123456789";
/// Longest wait for any one thing to happen (the VM is emulated and slow).
const WAIT: Duration = Duration::from_secs(60);
/// How far the drives' position may lag the command once settled [counts].
const SETTLED: i64 = 3;

/// Nodes a [`Watcher`] keeps apart (1..=NODES).
const NODES: usize = 8;
/// The master's node id (`can.master_node_id`'s default).
const MASTER: u8 = 0x7F;

/// What a watching socket has seen on its interface, per node 1..=8 (index node - 1).
#[derive(Debug, Default, Clone)]
struct Seen {
    /// Latest RPDO1 target [counts].
    rpdo_target: [Option<i32>; NODES],
    /// Latest TPDO1 position actual [counts].
    tpdo_position: [Option<i32>; NODES],
    rpdo: [u64; NODES],
    tpdo: [u64; NODES],
    /// Boot-up heartbeats.
    boot: [u64; NODES],
    /// SYNC frames.
    syncs: u64,
    /// The latest EMCY of each node: its code and when the watcher read it.
    emcy: [Option<(u16, Instant)>; NODES],
    /// When the watcher last read the master's heartbeat (0x700 + [`MASTER`]).
    master_heartbeat: Option<Instant>,
    /// The lowest and highest RPDO1 target since [`Watcher::mark`] [counts].
    rpdo_range: [Option<(i32, i32)>; NODES],
}

/// A raw socket on an interface (`vcan0`, ...) read on its own thread into [`Seen`].
struct Watcher {
    seen: Arc<Mutex<Seen>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Watcher {
    fn start(mut bus: SocketCanBus) -> Watcher {
        let seen = Arc::new(Mutex::new(Seen::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st) = (seen.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            while !st.load(Ordering::Relaxed) {
                let mut any = false;
                // Receive-buffer overruns drop frames for this socket only: harmless here.
                while let Ok(Some(f)) = bus.try_recv() {
                    any = true;
                    let mut g = s.lock().unwrap();
                    let slot = |node: u8| (1..=NODES as u8).contains(&node).then(|| usize::from(node - 1));
                    match cia402::decode(&f) {
                        Ok(Message::Sync { .. }) => g.syncs += 1,
                        Ok(Message::Rpdo1 { node, target, .. }) => {
                            if let Some(i) = slot(node) {
                                g.rpdo_target[i] = Some(target);
                                g.rpdo[i] += 1;
                                let (lo, hi) = g.rpdo_range[i].unwrap_or((target, target));
                                g.rpdo_range[i] = Some((lo.min(target), hi.max(target)));
                            }
                        }
                        Ok(Message::Tpdo1 { node, position, .. }) => {
                            if let Some(i) = slot(node) {
                                g.tpdo_position[i] = Some(position);
                                g.tpdo[i] += 1;
                            }
                        }
                        Ok(Message::Heartbeat { node: MASTER, .. }) => g.master_heartbeat = Some(Instant::now()),
                        Ok(Message::Heartbeat { node, state }) => {
                            if let (Some(i), NmtState::BootUp) = (slot(node), state) {
                                g.boot[i] += 1;
                            }
                        }
                        Ok(Message::Emcy { node, emcy }) => {
                            if let Some(i) = slot(node) {
                                g.emcy[i] = Some((emcy.code, Instant::now()));
                            }
                        }
                        _ => {}
                    }
                }
                if !any {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
        });
        Watcher { seen, stop, thread: Some(thread) }
    }

    fn seen(&self) -> Seen {
        self.seen.lock().unwrap().clone()
    }

    /// Forget the RPDO1 target ranges: [`Seen::rpdo_range`] starts again from now.
    fn mark(&self) {
        self.seen.lock().unwrap().rpdo_range = [None; NODES];
    }
}

impl Drop for Watcher {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// `BIN ARGS...` as a child process, its stderr forwarded (prefixed) to the test's output
/// and to [`Proc::lines`]; SIGKILLed on drop.
fn spawn(name: &str, args: &[&str]) -> Proc {
    Proc::spawn_forwarding_stderr(
        name,
        Command::new(BIN)
            .args(args)
            .env("TENDON_TELEOP_TOKEN", TOKEN)
            .env("RUST_LOG", "info")
            .env_remove("RUST_BACKTRACE")
            .stdin(Stdio::null())
            .stdout(Stdio::null()),
    )
}

/// The default (fig11) design with the controller paced for an emulated single-CPU VM
/// running three processes of a debug build: 250 Hz instead of 1 kHz, no spin before each
/// deadline, tendon targets ramped at 10 mm/s instead of 50. The design, the resolver and
/// every safety limit are the default's.
fn vm_config() -> tempfile::NamedTempFile {
    let mut text = include_str!("../../config/default.toml").to_string();
    for (from, to) in [
        ("rate_hz = 1000", "rate_hz = 250"),
        ("spin_margin_us = 200", "spin_margin_us = 0"),
        ("max_tendon_speed = 0.05", "max_tendon_speed = 0.01"),
    ] {
        assert!(text.contains(from), "config/default.toml has no {from:?}");
        text = text.replacen(from, to, 1);
    }
    let mut f = tempfile::Builder::new().suffix(".toml").tempfile().unwrap();
    f.write_all(text.as_bytes()).unwrap();
    f.flush().unwrap();
    f
}

/// `serve --config CONFIG --can CAN` on a free port, once it says it listens: the process
/// and the port.
async fn serve(config: &str, can: &str) -> (Proc, u16) {
    let port = free_port();
    let bind = format!("127.0.0.1:{port}");
    let mut server = spawn("serve", &["serve", "--config", config, "--can", can, "--bind", &bind]);
    server.wait_line("console at", WAIT).await;
    (server, port)
}

/// `solve` of configuration `config` for each command: one JSON object each.
fn solve(config: &str, commands: &[Value]) -> Vec<Value> {
    let mut child = Command::new(BIN)
        .args(["solve", "--config", config])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start solve");
    {
        let mut stdin = child.stdin.take().unwrap();
        for c in commands {
            writeln!(stdin, "{c}").unwrap();
        }
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "solve failed: {}", out.status);
    let v: Vec<Value> =
        String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(v.len(), commands.len(), "solve output: {v:?}");
    for r in &v {
        assert!(r.get("error").is_none(), "solve: {r}");
    }
    v
}

fn has_fault(t: &Value, name: &str) -> bool {
    t["faults"].as_array().is_some_and(|fs| fs.iter().any(|f| f["name"] == name))
}

fn enabled(t: &Value) -> bool {
    t["state"] == "holding" || t["state"] == "running"
}

/// counts_cmd equal `counts` and counts_actual within [`SETTLED`] of them.
fn settled_at(t: &Value, counts: &[i64]) -> bool {
    let (cmd, act) = (ints(&t["counts_cmd"]), ints(&t["counts_actual"]));
    cmd == counts && act.len() == counts.len() && act.iter().zip(counts).all(|(a, c)| (a - c).abs() <= SETTLED)
}

struct Client {
    ws: Ws,
    last: Option<Value>,
    /// The command streamed (as an operator's input device does: the server holds after
    /// command_timeout_ms without one), and when it was last sent.
    streaming: Option<Value>,
    sent: Instant,
    seq: u64,
}

impl Client {
    async fn connect(port: u16) -> Client {
        let origin = format!("http://127.0.0.1:{port}");
        let ws =
            common::connect(&format!("ws://127.0.0.1:{port}/ws"), Some(&origin)).await.expect("WebSocket connects");
        let mut c = Client { ws, last: None, streaming: None, sent: Instant::now(), seq: 0 };
        let hello = c.next_non_telemetry().await;
        assert_eq!(hello["type"], "hello", "{hello}");
        c
    }

    /// [`Client::connect`], then `auth` with the operator's token: granted.
    async fn operator(port: u16) -> Client {
        let mut c = Client::connect(port).await;
        c.send(json!({"type": "auth", "token": TOKEN})).await;
        let auth = c.next_non_telemetry().await;
        assert_eq!(auth, json!({"type": "auth", "ok": true, "role": "operator"}));
        c
    }

    async fn send(&mut self, v: Value) {
        self.ws.send(tungstenite::Message::text(v.to_string())).await.unwrap();
    }

    /// Stream `{"type": "command", "kappa": kappa, "eps": eps}` every 50 ms from now on
    /// (while reading), or stop streaming.
    async fn stream(&mut self, command: Option<(f64, f64)>) {
        self.stream_q(command.map(|(kappa, eps)| json!({"kappa": kappa, "eps": eps}))).await;
    }

    /// [`Client::stream`] of any q object (the sections form, say).
    async fn stream_q(&mut self, q: Option<Value>) {
        self.streaming = q;
        self.send_command().await;
    }

    async fn send_command(&mut self) {
        if let Some(q) = &self.streaming {
            self.seq += 1;
            let mut cmd = q.clone();
            cmd["type"] = json!("command");
            cmd["seq"] = json!(self.seq);
            self.send(cmd).await;
            self.sent = Instant::now();
        }
    }

    /// The next JSON message (telemetry remembered in `last`).
    async fn next(&mut self) -> Value {
        if self.sent.elapsed() >= Duration::from_millis(50) {
            self.send_command().await;
        }
        loop {
            let m = tokio::time::timeout(WAIT, self.ws.next())
                .await
                .unwrap_or_else(|_| panic!("no message from the server within {WAIT:?}"))
                .expect("the server closed the WebSocket")
                .expect("WebSocket error");
            if let tungstenite::Message::Text(t) = m {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                if v["type"] == "telemetry" {
                    self.last = Some(v.clone());
                }
                return v;
            }
        }
    }

    async fn next_non_telemetry(&mut self) -> Value {
        loop {
            let v = self.next().await;
            if v["type"] != "telemetry" {
                return v;
            }
        }
    }

    /// Read telemetry until `pred` holds (an error message fails the test).
    async fn until(&mut self, what: &str, pred: impl FnMut(&Value) -> bool) -> Value {
        common::telemetry_until(self, what, WAIT, pred).await
    }

    /// Keep reading (so telemetry does not back up) for `d`.
    async fn pump(&mut self, d: Duration) {
        let _ = tokio::time::timeout(d, async {
            loop {
                self.next().await;
            }
        })
        .await;
    }
}

/// The telemetry waiter reads through [`Client::next`] (so the command goes on streaming);
/// a server error while waiting fails the test.
impl common::Messages for Client {
    async fn next_message(&mut self, what: &str) -> Value {
        let v = self.next().await;
        assert!(v["type"] != "error", "server error while waiting for {what}: {v}");
        v
    }
}

/// Run `body` on a tokio runtime of its own, holding [`common::lock`], with a watcher on `vcan0`
/// (or say why not and return, when not strict).
fn with_vcan<F: std::future::Future<Output = ()>>(body: impl FnOnce(Watcher) -> F) {
    let _g = lock();
    let watch = match SocketCanBus::open(IFACE) {
        Ok(b) => Watcher::start(b),
        Err(e) if strict() => panic!("cannot open {IFACE}: {e}"),
        Err(e) => {
            eprintln!(
                "NOTE: test did nothing: cannot open {IFACE} ({e}); run `sudo scripts/vcan-up.sh` or scripts/vcan-vm-test.sh"
            );
            return;
        }
    };
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(body(watch));
}

#[test]
fn serve_drives_mock_drives_over_vcan0_and_recovers_from_a_killed_drive_process() {
    with_vcan(end_to_end);
}

async fn end_to_end(watch: Watcher) {
    let cfg_file = vm_config();
    let cfg = cfg_file.path().to_str().unwrap();
    let commands = [json!({"kappa": 40.0, "eps": 0.1}), json!({"kappa": 20.0, "eps": 0.1})];
    let solved = solve(cfg, &commands);
    let counts: Vec<Vec<i64>> = solved.iter().map(|s| ints(&s["counts"])).collect();
    let tensions: Vec<Vec<f64>> = solved.iter().map(|s| floats(&s["tensions"])).collect();
    assert_eq!(counts[0].len(), 3);
    assert_ne!(counts[0], counts[1]);

    // 1. The drives, then the server on the same interface.
    let mut drives = spawn("mock-drives", &["mock-drives", "--config", cfg, "--can", "socketcan:vcan0"]);
    let ready = drives.wait_line("mock-drives: ", WAIT).await;
    assert_eq!(ready, "mock-drives: 3 drives on vcan0 (nodes 1,2,3)");
    let (mut server, port) = serve(cfg, "socketcan:vcan0").await;

    // 2. Operator, drives enabled, the command.
    let mut c = Client::operator(port).await;
    c.until("the drives enabled (holding)", enabled).await;
    c.stream(Some((40.0, 0.1))).await;
    let t = c.until("counts_actual settled at solve's counts", |t| settled_at(t, &counts[0])).await;

    // Telemetry tensions are solve's for this command.
    let got = floats(&t["tensions"]);
    assert_eq!(got.len(), tensions[0].len());
    for (i, (g, w)) in got.iter().zip(&tensions[0]).enumerate() {
        assert!((g - w).abs() <= 1e-9 * w.abs().max(1.0), "tension {i}: telemetry {g}, solve {w}; {t}");
    }

    // 3. On the wire: RPDO1 targets are solve's counts, TPDO1 positions follow them.
    let before = watch.seen();
    let deadline = Instant::now() + WAIT;
    loop {
        c.pump(Duration::from_millis(200)).await;
        let s = watch.seen();
        let targets: Vec<Option<i64>> = s.rpdo_target.iter().map(|t| t.map(i64::from)).collect();
        let fresh = (0..3).all(|i| s.rpdo[i] > before.rpdo[i] && s.tpdo[i] > before.tpdo[i]);
        let on_target = targets.iter().zip(&counts[0]).all(|(t, c)| *t == Some(*c));
        let following =
            s.tpdo_position.iter().zip(&counts[0]).all(|(p, c)| p.is_some_and(|p| (i64::from(p) - c).abs() <= SETTLED));
        if fresh && on_target && following {
            break;
        }
        assert!(Instant::now() < deadline, "CAN traffic never matched solve's counts {:?}: {s:?}", counts[0]);
    }

    // 4. The drive process dies: heartbeat_lost, fault.
    c.stream(None).await;
    drives.kill();
    let t = c.until("fault with heartbeat_lost", |t| t["state"] == "fault" && has_fault(t, "heartbeat_lost")).await;
    eprintln!("after the kill: state {}, faults {}", t["state"], t["faults"]);

    // 5. New drives (they boot at their homing offset), a reset: enabled again.
    // The server must have heard every new drive's boot-up before the reset (a boot-up
    // after it would be a new fault, rightly).
    let mut drives = new_drives(&mut c, &watch, &["mock-drives", "--config", cfg, "--can", "socketcan:vcan0"]).await;
    assert_eq!(c.last.as_ref().unwrap()["state"], "fault", "still in fault before the reset");
    c.send(json!({"type": "reset"})).await;
    let t = c.until("holding/running after the reset", enabled).await;
    eprintln!("after the reset: state {}, faults {}", t["state"], t["faults"]);

    // 6. A command works again.
    c.stream(Some((20.0, 0.1))).await;
    let t = c.until("settled at the second command's counts", |t| settled_at(t, &counts[1])).await;
    let got = floats(&t["tensions"]);
    for (i, (g, w)) in got.iter().zip(&tensions[1]).enumerate() {
        assert!((g - w).abs() <= 1e-9 * w.abs().max(1.0), "tension {i}: telemetry {g}, solve {w}; {t}");
    }
    assert!(!has_fault(&t, "heartbeat_lost"), "faults after the reset: {}", t["faults"]);

    // 7. Both exit cleanly on SIGTERM.
    drop(c);
    let st = server.signal_and_wait(libc::SIGTERM, WAIT).await;
    assert!(st.success(), "serve on SIGTERM: {st}");
    let st = drives.signal_and_wait(libc::SIGTERM, WAIT).await;
    assert!(st.success(), "mock-drives on SIGTERM: {st}");
    drop(watch);
}

/// Start `mock-drives ARGS...` and wait until the watcher has seen every drive's boot-up,
/// then a little longer, so the server has heard them too.
async fn new_drives(c: &mut Client, watch: &Watcher, args: &[&str]) -> Proc {
    let boots = watch.seen().boot;
    let mut drives = spawn("mock-drives", args);
    drives.wait_line("mock-drives: 3 drives", WAIT).await;
    let deadline = Instant::now() + WAIT;
    loop {
        c.pump(Duration::from_millis(200)).await;
        let s = watch.seen();
        if (0..3).all(|i| s.boot[i] > boots[i]) {
            break;
        }
        assert!(Instant::now() < deadline, "the new drives never booted: {s:?}");
    }
    c.pump(Duration::from_secs(1)).await;
    drives
}

#[test]
fn mock_drives_inject_faults_on_signals_and_on_schedule() {
    with_vcan(fault_injection);
}

async fn fault_injection(watch: Watcher) {
    let cfg_file = vm_config();
    let cfg = cfg_file.path().to_str().unwrap();
    // The drives first: a server alone on the bus would rightly report them lost.
    let mut drives = spawn("mock-drives", &["mock-drives", "--config", cfg, "--can", "socketcan:vcan0"]);
    drives.wait_line("mock-drives: 3 drives", WAIT).await;
    let (mut server, port) = serve(cfg, "socketcan:vcan0").await;
    let mut c = Client::operator(port).await;
    c.until("the drives enabled", enabled).await;

    // SIGUSR2: an EMCY (0x2310) from the first drive; its cause is transient, so a reset recovers.
    drives.signal(libc::SIGUSR2);
    let emcy = |t: &Value| {
        t["faults"]
            .as_array()
            .is_some_and(|fs| fs.iter().any(|f| f["name"] == "emcy" && f["node"] == 1 && f["code"] == 0x2310))
    };
    c.until("fault with node 1's EMCY 0x2310", |t| t["state"] == "fault" && emcy(t)).await;
    c.pump(Duration::from_millis(500)).await;
    c.send(json!({"type": "reset"})).await;
    c.until("enabled after the EMCY and a reset", enabled).await;

    // SIGUSR1: every drive silent -> heartbeat_lost; SIGUSR1 again: back, and a reset recovers.
    drives.signal(libc::SIGUSR1);
    c.until("fault with heartbeat_lost", |t| t["state"] == "fault" && has_fault(t, "heartbeat_lost")).await;
    let hb = watch.seen().tpdo;
    drives.signal(libc::SIGUSR1);
    let deadline = Instant::now() + WAIT;
    while !(0..3).all(|i| watch.seen().tpdo[i] > hb[i]) {
        c.pump(Duration::from_millis(200)).await;
        assert!(Instant::now() < deadline, "the drives never answered again after the second SIGUSR1");
    }
    c.pump(Duration::from_millis(500)).await;
    c.send(json!({"type": "reset"})).await;
    c.until("enabled after the silence and a reset", enabled).await;

    // --fault 3:following@0: drive 3's motor stalls from the start, so the first motion trips
    // a following error.
    let st = drives.signal_and_wait(libc::SIGTERM, WAIT).await;
    assert!(st.success(), "mock-drives on SIGTERM: {st}");
    let _drives = new_drives(
        &mut c,
        &watch,
        &["mock-drives", "--config", cfg, "--can", "socketcan:vcan0", "--fault", "3:following@0"],
    )
    .await;
    c.send(json!({"type": "reset"})).await;
    c.until("enabled with the stalled drive", enabled).await;
    c.stream(Some((40.0, 0.1))).await;
    let t = c.until("a following error", |t| t["state"] == "fault" && has_fault(t, "following_error")).await;
    assert!(
        t["faults"].as_array().unwrap().iter().any(|f| f["name"] == "following_error" && f["node"] == 3),
        "following error of node 3: {}",
        t["faults"]
    );
    c.stream(None).await;
    drop(c);
    let st = server.signal_and_wait(libc::SIGTERM, WAIT).await;
    assert!(st.success(), "serve on SIGTERM: {st}");
}

/// `config/two-section.toml` (eight drives, coupled sections) on two buses for the VM:
/// vcan0 carries nodes 1-3, vcan1 nodes 4-8 (the design's third bus folded into the
/// second), at 250 Hz without a spin, targets ramped at 10 mm/s. The design, the resolver
/// and every safety limit are the shipped file's.
fn two_bus_config() -> tempfile::NamedTempFile {
    let mut text = include_str!("../../config/two-section.toml").to_string();
    for (from, to) in [
        ("rate_hz = 1000", "rate_hz = 250"),
        ("spin_margin_us = 200", "spin_margin_us = 0"),
        ("max_tendon_speed = 0.02", "max_tendon_speed = 0.01"),
        (r#"interfaces = ["can0", "can1", "can2"]"#, r#"interfaces = ["vcan0", "vcan1"]"#),
    ] {
        assert!(text.contains(from), "config/two-section.toml has no {from:?}");
        text = text.replacen(from, to, 1);
    }
    text = text.replace("bus = 2 ", "bus = 1 ");
    let mut f = tempfile::Builder::new().suffix(".toml").tempfile().unwrap();
    f.write_all(text.as_bytes()).unwrap();
    f.flush().unwrap();
    f
}

#[test]
fn serve_and_mock_drives_on_two_buses_vcan0_and_vcan1() {
    with_vcan(two_buses);
}

async fn two_buses(watch0: Watcher) {
    let watch1 = match SocketCanBus::open("vcan1") {
        Ok(b) => Watcher::start(b),
        Err(e) if strict() => panic!("cannot open vcan1: {e}"),
        Err(e) => {
            eprintln!("NOTE: test did nothing: cannot open vcan1 ({e}); run `sudo scripts/vcan-up.sh vcan1`");
            return;
        }
    };
    let cfg_file = two_bus_config();
    let cfg = cfg_file.path().to_str().unwrap();
    let q = json!({"sections": [{"kappa": [15.0, 0.0]}, {"kappa": [0.0, 30.0]}]});
    let counts = ints(&solve(cfg, std::slice::from_ref(&q))[0]["counts"]);
    assert_eq!(counts.len(), 8);
    assert!(counts.iter().all(|&c| c != 0), "every tendon pulled: {counts:?}");

    // The drives on both interfaces, each saying where its drives are.
    let mut drives = spawn("mock-drives", &["mock-drives", "--config", cfg, "--can", "socketcan:vcan0,vcan1"]);
    assert_eq!(drives.wait_line("mock-drives: ", WAIT).await, "mock-drives: 3 drives on vcan0 (nodes 1,2,3)");
    assert_eq!(drives.wait_line("mock-drives: ", WAIT).await, "mock-drives: 5 drives on vcan1 (nodes 4,5,6,7,8)");
    let (mut server, port) = serve(cfg, "socketcan:vcan0,vcan1").await;

    let mut c = Client::operator(port).await;
    c.until("the eight drives enabled (holding)", enabled).await;
    c.stream_q(Some(q)).await;
    let t = c.until("counts_actual settled at solve's counts", |t| settled_at(t, &counts)).await;
    assert_eq!(t["q"]["sections"].as_array().map(Vec::len), Some(2), "{t}");

    // On the wire: each drive is driven and answers on its own interface, and nowhere else;
    // both interfaces carry their SYNC.
    let (b0, b1) = (watch0.seen(), watch1.seen());
    let deadline = Instant::now() + WAIT;
    loop {
        c.pump(Duration::from_millis(200)).await;
        let (s0, s1) = (watch0.seen(), watch1.seen());
        let on = |s: &Seen, i: usize| {
            s.rpdo_target[i].map(i64::from) == Some(counts[i])
                && s.tpdo_position[i].is_some_and(|p| (i64::from(p) - counts[i]).abs() <= SETTLED)
        };
        let own = (0..3).all(|i| on(&s0, i)) && (3..8).all(|i| on(&s1, i));
        if own && s0.syncs > b0.syncs && s1.syncs > b1.syncs {
            assert!((3..8).all(|i| s0.rpdo[i] == 0 && s0.tpdo[i] == 0), "nodes 4-8 on vcan0: {s0:?}");
            assert!((0..3).all(|i| s1.rpdo[i] == 0 && s1.tpdo[i] == 0), "nodes 1-3 on vcan1: {s1:?}");
            break;
        }
        assert!(Instant::now() < deadline, "CAN traffic never matched solve's counts {counts:?}: {s0:?} {s1:?}");
    }

    drop(c);
    let st = server.signal_and_wait(libc::SIGTERM, WAIT).await;
    assert!(st.success(), "serve on SIGTERM: {st}");
    let st = drives.signal_and_wait(libc::SIGTERM, WAIT).await;
    assert!(st.success(), "mock-drives on SIGTERM: {st}");
}

/// `GET path` of the server on `port`, its body as JSON (a blocking HTTP/1.1 request).
fn get_json(port: u16, path: &str) -> Value {
    use std::io::Read;
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).expect("connect to serve");
    s.set_read_timeout(Some(WAIT)).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\r\n").unwrap();
    let mut raw = String::new();
    s.read_to_string(&mut raw).expect("read the response");
    let (head, body) = raw.split_once("\r\n\r\n").expect("end of headers");
    assert!(head.starts_with("HTTP/1.1 200"), "GET {path}: {head}");
    assert!(!head.to_ascii_lowercase().contains("transfer-encoding: chunked"), "GET {path}: {head}");
    serde_json::from_str(body).unwrap_or_else(|e| panic!("GET {path}: not JSON ({e}): {body}"))
}

#[test]
fn serve_kill_9_its_drives_quick_stop_and_a_new_serve_holds_where_they_stand() {
    with_vcan(master_dies);
}

/// The master dies (SIGKILL, so nothing is said on the bus): every drive's heartbeat
/// consumer times out (3 x the master's period), which is EMCY 0x8130, a quick stop and then
/// fault, the motor standing where it was. A new `serve` brings them up again (a fault
/// reset first) and holds them where they stand: no target it sends differs from the
/// position each drive had.
async fn master_dies(watch: Watcher) {
    let cfg_file = vm_config();
    let cfg = cfg_file.path().to_str().unwrap();
    let counts = ints(&solve(cfg, &[json!({"kappa": 40.0, "eps": 0.1})])[0]["counts"]);
    let mut drives = spawn("mock-drives", &["mock-drives", "--config", cfg, "--can", "socketcan:vcan0"]);
    drives.wait_line("mock-drives: 3 drives", WAIT).await;
    let (mut server, port) = serve(cfg, "socketcan:vcan0").await;
    let mut c = Client::operator(port).await;
    c.until("the drives enabled", enabled).await;
    c.stream(Some((40.0, 0.1))).await;
    c.until("settled at solve's counts", |t| settled_at(t, &counts)).await;

    // kill -9: no last word on the bus.
    drop(c);
    server.kill();
    let killed = Instant::now();
    let deadline = killed + WAIT;
    let s = loop {
        tokio::time::sleep(Duration::from_millis(50)).await;
        let s = watch.seen();
        if (0..3).all(|i| s.emcy[i].is_some_and(|(code, at)| code == 0x8130 && at > killed)) {
            break s;
        }
        assert!(Instant::now() < deadline, "not every drive sent EMCY 0x8130 after the master died: {s:?}");
    };
    let last = s.master_heartbeat.expect("the master's heartbeat was on the bus");
    for i in 0..3 {
        let at = s.emcy[i].unwrap().1;
        eprintln!(
            "node {}: EMCY 0x8130 {} ms after the master's last heartbeat (consumer timeout 300 ms)",
            i + 1,
            at.duration_since(last).as_millis()
        );
    }

    // Each drive stopped in fault where it was, as its own dictionary says.
    let mut m = crate::canopen::Master::new(SocketCanBus::open(IFACE).unwrap());
    let mut stood = Vec::new();
    for (i, node) in (1..=3u8).enumerate() {
        let deadline = Instant::now() + WAIT;
        loop {
            let sw = m.read_u32(node, tendon_teleop::can::od::STATUSWORD, 0) as u16;
            if cia402::DriveState::from_statusword(sw) == Some(cia402::DriveState::Fault) {
                break;
            }
            assert!(Instant::now() < deadline, "node {node} never in fault after the quick stop: {sw:#06X}");
            std::thread::sleep(Duration::from_millis(50));
        }
        let p = i64::from(m.read_u32(node, tendon_teleop::can::od::POSITION_ACTUAL, 0) as i32);
        assert!((p - counts[i]).abs() <= SETTLED, "node {node} stopped at {p}, was at {}", counts[i]);
        stood.push(p);
    }
    drop(m);

    // A new master: brought up, a fault reset, holding where the drives stand.
    watch.mark();
    let (mut server, port) = serve(cfg, "socketcan:vcan0").await;
    let mut c = Client::connect(port).await;
    let t = c.until("the drives enabled again", enabled).await;
    assert_eq!(t["faults"], json!([]), "{t}");
    c.pump(Duration::from_secs(2)).await;
    let t = c.last.clone().unwrap();
    assert_eq!(ints(&t["counts_cmd"]), stood, "held where they stand: {t}");
    let s = watch.seen();
    for (i, p) in stood.iter().enumerate() {
        let (lo, hi) = s.rpdo_range[i].expect("the new master sent targets");
        assert_eq!((i64::from(lo), i64::from(hi)), (*p, *p), "node {}: every target the new master sent", i + 1);
        assert_eq!(s.tpdo_position[i].map(i64::from), Some(*p), "node {} moved", i + 1);
    }
    drop(c);
    let st = server.signal_and_wait(libc::SIGTERM, WAIT).await;
    assert!(st.success(), "serve on SIGTERM: {st}");
    let st = drives.signal_and_wait(libc::SIGTERM, WAIT).await;
    assert!(st.success(), "mock-drives on SIGTERM: {st}");
}

#[test]
fn serve_brings_up_python_canopen_drives_drives_them_in_csp_and_faults_on_their_reboot() {
    with_vcan(serve_on_python_canopen);
}

/// `serve` on three drives emulated by python-canopen (`tests/vcan/canopen_drive.py`) at
/// 5 Hz, a rate the emulator follows: the bring-up by SDO with the identity checked and
/// the shipped EDS, `GET /api/drives`, a command in CSP over WebSocket, and a reboot of
/// the emulator mid-run: `drive_rebooted`, then a reset brings them up again where they
/// stand.
async fn serve_on_python_canopen(watch: Watcher) {
    let Some(py) = crate::canopen::python() else { return };
    const START: i64 = 500;
    // A rate python-canopen under TCG follows with three nodes beside `serve`, also on a
    // busy host (one node follows 100 to 250 Hz alone, as `the_emulated_drive_honours_...`
    // says; three fell behind at 50 Hz, and at 20 and 10 Hz with the host's two cores
    // busy): 3 RPDO1 and a SYNC in, 3 TPDO1 out, per cycle.
    const RATE_HZ: u32 = 5;
    let eds = crate::canopen::eds();
    let mut text = crate::canopen::bring_up_text(RATE_HZ, &format!("eds = {:?}\n", eds.to_str().unwrap()));
    for (from, to) in [
        ("spin_margin_us = 200", "spin_margin_us = 0"),
        // 3700 counts a cycle: the emulator, 40 000 counts a SYNC at 5 Hz, keeps within
        // the following error limit (20 000 counts) a SYNC or two behind.
        ("max_tendon_speed = 0.05", "max_tendon_speed = 0.001"),
        // The master's heartbeat period too: the drives watch it for 3 x 500 ms, which a
        // Python process under TCG keeps up with.
        ("heartbeat_ms = 100", "heartbeat_ms = 500"),
        ("telemetry_hz = 30", "telemetry_hz = 5"),
    ] {
        assert!(text.contains(from), "config/default.toml has no {from:?}");
        text = text.replacen(from, to, 1);
    }
    let mut cfg_file = tempfile::Builder::new().suffix(".toml").tempfile().unwrap();
    cfg_file.write_all(text.as_bytes()).unwrap();
    cfg_file.flush().unwrap();
    let cfg = cfg_file.path().to_str().unwrap();
    let counts = ints(&solve(cfg, &[json!({"kappa": 40.0, "eps": 0.1})])[0]["counts"]);

    let mut emulator = crate::canopen::Emulator::start(&py, &[1, 2, 3], &["--position", &START.to_string()]);
    let (mut server, port) = serve(cfg, "socketcan:vcan0").await;
    let mut c = Client::operator(port).await;
    let t = c.until("the emulated drives enabled", enabled).await;
    assert_eq!(ints(&t["counts_cmd"]), [START; 3], "holding where they stood: {t}");

    // What the bring-up read, as GET /api/drives gives it (the NMT state is the latest
    // heartbeat's: operational from the first heartbeat after NMT start).
    let deadline = Instant::now() + WAIT;
    let drives = loop {
        let drives = tokio::task::block_in_place(|| get_json(port, "/api/drives"));
        let states: Vec<&Value> =
            drives["drives"].as_array().expect("drives").iter().map(|d| &d["nmt_state"]).collect();
        if states.iter().all(|s| *s == "operational") {
            break drives;
        }
        assert!(Instant::now() < deadline, "the drives never operational in GET /api/drives: {drives}");
        c.pump(Duration::from_millis(200)).await;
    };
    let list = drives["drives"].as_array().expect("drives");
    assert_eq!(list.len(), 3, "{drives}");
    for (i, d) in list.iter().enumerate() {
        assert_eq!(d["node"], i + 1, "{d}");
        assert_eq!(
            (&d["bring_up"], &d["nmt_state"], &d["error"]),
            (&json!("done"), &json!("operational"), &Value::Null)
        );
        let id = &d["identity"];
        assert_eq!(
            (&id["device_type"], &id["vendor_id"], &id["product_code"]),
            (&json!(0x0002_0192), &json!(0xABC), &json!(0x402))
        );
        assert_eq!(id["name"], crate::canopen::DEVICE_NAME, "{d}");
        assert_eq!(d["position_at_bring_up"], START, "{d}");
    }

    // CSP over WebSocket: the emulated drives reach solve's counts, on the wire too.
    c.stream(Some((40.0, 0.1))).await;
    c.until("settled at solve's counts", |t| settled_at(t, &counts)).await;
    let s = watch.seen();
    for i in 0..3 {
        assert_eq!(s.rpdo_target[i].map(i64::from), Some(counts[i]), "{s:?}");
        assert!(s.tpdo_position[i].is_some_and(|p| (i64::from(p) - counts[i]).abs() <= SETTLED), "{s:?}");
    }

    // The emulator reboots (silent 200 ms, boot-up, its dictionary back to the EDS's
    // defaults): drive_rebooted. A reset brings the drives up again, where they stand.
    emulator.proc.signal(libc::SIGUSR1);
    let t = c.until("fault with drive_rebooted", |t| t["state"] == "fault" && has_fault(t, "drive_rebooted")).await;
    eprintln!("after the reboot: faults {}", t["faults"]);
    c.stream(None).await;
    c.pump(Duration::from_secs(1)).await;
    watch.mark();
    c.send(json!({"type": "reset"})).await;
    let t = c.until("enabled after the reboot and a reset", enabled).await;
    let cmd = ints(&t["counts_cmd"]);
    assert!(cmd.iter().zip(&counts).all(|(a, b)| (a - b).abs() <= SETTLED), "held where they stand: {t}");
    let s = watch.seen();
    for i in 0..3 {
        let (lo, hi) = s.rpdo_range[i].expect("targets after the reset");
        assert!((i64::from(lo) - counts[i]).abs() <= SETTLED && (i64::from(hi) - counts[i]).abs() <= SETTLED, "{s:?}");
    }
    drop(c);
    let st = server.signal_and_wait(libc::SIGTERM, WAIT).await;
    assert!(st.success(), "serve on SIGTERM: {st}");
    let st = emulator.proc.signal_and_wait(libc::SIGTERM, WAIT).await;
    assert!(st.success(), "the emulator on SIGTERM: {st}");
}
