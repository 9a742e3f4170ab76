//! Helpers shared by the integration tests. The tests are one binary per area, each a
//! directory of `tests/` (`model`, `control`, `can`, `vcan`, `server`, `cli`, `record`) whose
//! `main.rs` includes this file with `#[path = "../common/mod.rs"] mod common;` and names
//! one module per concern (Cargo builds no binary of `tests/common/`). It holds:
//!
//! - [`Counting`]: the counting global allocator (allocation calls, deallocation calls and
//!   bytes, per thread), with [`counts`]; a binary whose tests count declares
//!   `#[global_allocator] static GLOBAL: common::Counting = common::Counting;` once, in its
//!   `main.rs` (the counts being per thread, each test counts only its own thread, whatever
//!   the binary's other tests do meanwhile);
//! - the designs of `config/`: [`fig11`] (the paper's Fig. 11 three-tendon design),
//!   [`fig12d`], [`catheter`], and their TOML texts;
//! - [`wait_for`]: poll a [`Controller`]'s telemetry until a condition holds;
//! - [`free_port`]: a free TCP port on loopback;
//! - [`ints`] / [`floats`]: a JSON array as integers / floats;
//! - [`XorShift`]: a deterministic xorshift64* stream (integers and uniforms);
//! - WebSocket client helpers over tokio-tungstenite: [`Ws`], [`connect`], [`next_event`]
//!   ([`Seen`]), [`next_json`], and the telemetry waiter [`telemetry_until`] (over any
//!   [`Messages`] source), with [`telemetry_where`] its short form;
//! - the vcan tests' [`lock`] (one test on `vcan0` at a time) and [`strict`] (checks that
//!   only hold in the VM);
//! - [`real_time`]: one `control` test at a time that runs the controller's real-time thread
//!   in the test process;
//! - [`Proc`]: a child process killed and reaped on drop, optionally forwarding its stderr;
//! - [`run_binary`]: the real binary run to its end on some stdin: exit code, stdout, stderr;
//! - [`schema`]: every message a server sends checked against `docs/schema/` (WebSocket
//!   messages here in [`next_event`], REST bodies in the server fixture's `http`).
//!
//! The server fixture is `tests/common/server.rs`, which the `server` and `record` binaries
//! include with `#[path]` as `support` (it is not a submodule here, so the other binaries do
//! not compile it).
#![allow(dead_code)]

pub mod schema;

use futures_util::StreamExt;
use serde_json::Value;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Mutex, MutexGuard, mpsc};
use std::time::{Duration, Instant};
use tendon_teleop::config::Config;
use tendon_teleop::control::{Controller, Telemetry};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::{Message, http};
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

// ---------------------------------------------------------------------------------------
// The counting allocator.

/// What the allocator has counted on this thread.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Calls of `alloc` and `realloc`.
    pub allocs: u64,
    /// Calls of `dealloc`.
    pub deallocs: u64,
    /// Bytes asked for: `alloc`'s sizes plus `realloc`'s new sizes.
    pub bytes: u64,
}

impl Counts {
    /// Every call into the allocator: allocations, reallocations and deallocations.
    pub fn calls(&self) -> u64 {
        self.allocs + self.deallocs
    }
}

impl std::ops::Sub for Counts {
    type Output = Counts;
    fn sub(self, o: Counts) -> Counts {
        Counts { allocs: self.allocs - o.allocs, deallocs: self.deallocs - o.deallocs, bytes: self.bytes - o.bytes }
    }
}

thread_local! {
    static COUNTS: Cell<Counts> = const { Cell::new(Counts { allocs: 0, deallocs: 0, bytes: 0 }) };
}

fn count(f: impl FnOnce(&mut Counts)) {
    // `try_with`: nothing is counted (and nothing panics) while the thread-local is torn down.
    let _ = COUNTS.try_with(|c| {
        let mut v = c.get();
        f(&mut v);
        c.set(v);
    });
}

/// A global allocator that forwards to [`System`] and counts, per thread (so other tests
/// and other threads do not count), every call and the bytes asked for.
pub struct Counting;

// SAFETY: forwards to the system allocator; only counts in a const thread-local (which
// does not allocate).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count(|c| {
            c.allocs += 1;
            c.bytes += l.size() as u64;
        });
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        count(|c| c.deallocs += 1);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count(|c| {
            c.allocs += 1;
            c.bytes += n as u64;
        });
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

/// What [`Counting`] has counted on this thread so far.
pub fn counts() -> Counts {
    COUNTS.try_with(|c| c.get()).unwrap_or_default()
}

/// What [`Counting`] counts on this thread while `f` runs.
pub fn counts_during(f: impl FnOnce()) -> Counts {
    let before = counts();
    f();
    counts() - before
}

// ---------------------------------------------------------------------------------------
// Designs.

/// `config/fig11.toml`: the paper's Fig. 11 design (Kb = 1e-4 N m^2, Ka = 100 N, tendons at
/// +1 mm (extensor), 0, -1 mm (flexor)); nodes 1-3, 1 kHz, heartbeat 100 ms.
pub const FIG11: &str = include_str!("../../config/fig11.toml");
/// `config/fig12d.toml`: Fig. 11's design with a fourth tendon at 0.85 mm (Fig. 12(d)), 500 Hz.
pub const FIG12D: &str = include_str!("../../config/fig12d.toml");
/// `config/catheter.toml`: the paper's experimental catheter (four tendons, spatial).
pub const CATHETER: &str = include_str!("../../config/catheter.toml");

/// `config/catheter-bench.toml`: the paper's catheter on the virtual bus with conduit
/// friction and a shape sensor (the imperfect plant).
pub const CATHETER_BENCH: &str = include_str!("../../config/catheter-bench.toml");

/// The configuration of [`CATHETER_BENCH`].
pub fn catheter_bench() -> Config {
    Config::from_toml_str(CATHETER_BENCH).unwrap()
}

/// The configuration of [`FIG11`].
pub fn fig11() -> Config {
    Config::from_toml_str(FIG11).unwrap()
}

/// The configuration of [`FIG12D`].
pub fn fig12d() -> Config {
    Config::from_toml_str(FIG12D).unwrap()
}

/// The configuration of [`CATHETER`].
pub fn catheter() -> Config {
    Config::from_toml_str(CATHETER).unwrap()
}

/// Poll `ctl`'s telemetry (every 2 ms) until `f` holds; panics naming `what` and the last
/// telemetry when `limit` passes first.
pub fn wait_for(ctl: &Controller, what: &str, limit: Duration, mut f: impl FnMut(&Telemetry) -> bool) -> Telemetry {
    let t0 = Instant::now();
    loop {
        let t = ctl.telemetry();
        if f(&t) {
            return t;
        }
        assert!(t0.elapsed() < limit, "{what}: not reached in {limit:?}; last {t:?}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

// ---------------------------------------------------------------------------------------
// Ports, JSON and random numbers.

/// A free TCP port on loopback (bound and released: the server binds it next).
/// Run the real `tendon-teleop` with `args` and `stdin` to its end: its exit code (-1 when
/// killed by a signal), stdout and stderr.
pub fn run_binary(args: &[&str], stdin: &[u8]) -> (i32, String, String) {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_tendon-teleop"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(stdin).unwrap();
    let out = child.wait_with_output().unwrap();
    (out.status.code().unwrap_or(-1), String::from_utf8(out.stdout).unwrap(), String::from_utf8(out.stderr).unwrap())
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A JSON array of integers.
pub fn ints(v: &Value) -> Vec<i64> {
    v.as_array().unwrap_or_else(|| panic!("not an array: {v}")).iter().map(|x| x.as_i64().unwrap()).collect()
}

/// A JSON array of numbers.
pub fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap_or_else(|| panic!("not an array: {v}")).iter().map(|x| x.as_f64().unwrap()).collect()
}

/// xorshift64*: a deterministic stream (no dependency, the same numbers on every run).
pub struct XorShift(pub u64);

impl XorShift {
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// A uniform in [0, 1) (the top 53 bits of [`XorShift::next_u64`]).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

// ---------------------------------------------------------------------------------------
// WebSocket clients.

pub type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

/// Open a WebSocket, with an Origin header when given (client limits raised, so the
/// server's limits are what is tested).
pub async fn connect(url: &str, origin: Option<&str>) -> Result<Ws, tokio_tungstenite::tungstenite::Error> {
    let mut req = url.into_client_request().unwrap();
    if let Some(o) = origin {
        req.headers_mut().insert(http::header::ORIGIN, o.parse().unwrap());
    }
    let cfg = tokio_tungstenite::tungstenite::protocol::WebSocketConfig::default()
        .max_message_size(Some(64 << 20))
        .max_frame_size(Some(64 << 20));
    tokio_tungstenite::connect_async_with_config(req, Some(cfg), false).await.map(|(ws, _)| ws)
}

/// What the client saw next.
#[derive(Debug)]
pub enum Seen {
    Json(Value),
    Close(Option<u16>),
    /// The connection ended without a close frame (or with an error).
    Gone(String),
}

/// The next text message parsed as JSON, or the close; pings and pongs skipped; panics
/// after 10 s without a message, or on a binary frame.
pub async fn next_event(ws: &mut Ws) -> Seen {
    loop {
        match tokio::time::timeout(Duration::from_secs(10), ws.next()).await {
            Err(_) => panic!("no message from the server within 10 s"),
            Ok(None) => return Seen::Gone("stream ended".into()),
            Ok(Some(Err(e))) => return Seen::Gone(e.to_string()),
            Ok(Some(Ok(Message::Text(t)))) => {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                schema::check_ws(&v);
                return Seen::Json(v);
            }
            Ok(Some(Ok(Message::Close(f)))) => return Seen::Close(f.map(|f| u16::from(f.code))),
            Ok(Some(Ok(Message::Binary(_)))) => panic!("the server sent a binary frame"),
            Ok(Some(Ok(_))) => continue,
        }
    }
}

/// The next JSON message; panics when the connection ends.
pub async fn next_json(ws: &mut Ws) -> Value {
    match next_event(ws).await {
        Seen::Json(v) => v,
        other => panic!("connection ended: {other:?}"),
    }
}

/// A source of the server's JSON messages for [`telemetry_until`].
pub trait Messages {
    /// The next JSON message, read while waiting for `what` (for the source's own panics).
    fn next_message(&mut self, what: &str) -> impl std::future::Future<Output = Value>;
}

impl Messages for Ws {
    async fn next_message(&mut self, what: &str) -> Value {
        match next_event(self).await {
            Seen::Json(v) => v,
            other => panic!("connection ended while waiting for {what}: {other:?}"),
        }
    }
}

/// Read messages until a telemetry message satisfies `pred` and return it; other
/// messages are skipped. Panics naming `what` and the last telemetry seen when `limit`
/// passes first.
pub async fn telemetry_until<M: Messages>(
    m: &mut M,
    what: &str,
    limit: Duration,
    mut pred: impl FnMut(&Value) -> bool,
) -> Value {
    let deadline = tokio::time::Instant::now() + limit;
    let mut last: Option<Value> = None;
    loop {
        let v = tokio::time::timeout_at(deadline, m.next_message(what))
            .await
            .unwrap_or_else(|_| panic!("timed out after {limit:?} waiting for {what}; last telemetry: {last:?}"));
        if v["type"] == "telemetry" {
            if pred(&v) {
                return v;
            }
            last = Some(v);
        }
    }
}

/// [`telemetry_until`] with a generous 30 s limit.
pub async fn telemetry_where(ws: &mut Ws, pred: impl FnMut(&Value) -> bool) -> Value {
    telemetry_until(ws, "telemetry satisfying the predicate", Duration::from_secs(30), pred).await
}

// ---------------------------------------------------------------------------------------
// vcan.

/// Serialises the tests of the vcan binary (both its modules): every socket on `vcan0` sees
/// every other socket's frames, so tests must not overlap even when the harness runs them
/// on threads.
static VCAN: Mutex<()> = Mutex::new(());

/// Take the vcan lock (a test that panicked while holding it does not poison the others).
pub fn lock() -> MutexGuard<'static, ()> {
    VCAN.lock().unwrap_or_else(|e| e.into_inner())
}

/// `VCAN_TESTS_STRICT=1` (set in the VM): what cannot be done here is a failure, not a note.
pub fn strict() -> bool {
    std::env::var("VCAN_TESTS_STRICT").is_ok_and(|v| v == "1")
}

// ---------------------------------------------------------------------------------------
// The real-time controller in the test process.

/// Serialises the `control` binary's tests that run the controller's real-time thread in
/// the test process ([`Controller::start_on`] on the virtual rig, `play`, `bench loop`):
/// with the simulated drives' thread, that is two SCHED_FIFO threads each where the system
/// grants them, and two such tests at once would leave the binary's other tests little of
/// the two cores. (When each test file was a binary of its own, run one after another,
/// `run`'s tests took a lock of their own; this one covers `faults`' real-thread test too.
/// `server::sensor` runs its controllers two tests at a time, as it always did.)
static REAL_TIME: Mutex<()> = Mutex::new(());

/// Take the real-time lock (a test that panicked while holding it does not poison the others).
pub fn real_time() -> MutexGuard<'static, ()> {
    REAL_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

// ---------------------------------------------------------------------------------------
// Child processes.

/// A child process, SIGKILLed and reaped on drop; its stderr optionally forwarded
/// (prefixed with its name) to the test's output and, line by line, to [`Proc::lines`].
pub struct Proc {
    pub name: String,
    /// `None` once it has exited (and been reaped).
    pub child: Option<Child>,
    /// Its stderr lines, when forwarded.
    pub lines: Option<mpsc::Receiver<String>>,
}

impl Proc {
    /// Spawn `cmd` (whose stdio the caller has set up).
    pub fn spawn(name: &str, cmd: &mut Command) -> Proc {
        let child = cmd.spawn().unwrap_or_else(|e| panic!("cannot start {name} ({cmd:?}): {e}"));
        Proc { name: name.to_string(), child: Some(child), lines: None }
    }

    /// Spawn `cmd` with its stderr piped, forwarded prefixed with `[name]` to the test's
    /// output and to [`Proc::lines`].
    pub fn spawn_forwarding_stderr(name: &str, cmd: &mut Command) -> Proc {
        let mut p = Proc::spawn(name, cmd.stderr(Stdio::piped()));
        let err = p.child.as_mut().unwrap().stderr.take().unwrap();
        let (tx, lines) = mpsc::channel();
        let prefix = name.to_string();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                eprintln!("[{prefix}] {line}");
                let _ = tx.send(line);
            }
        });
        p.lines = Some(lines);
        p
    }

    pub fn pid(&self) -> libc::pid_t {
        self.child.as_ref().unwrap().id() as libc::pid_t
    }

    /// Send `sig` (the process goes on running, or not: that is the signal's business).
    pub fn signal(&self, sig: libc::c_int) {
        // SAFETY: kill(2) on our own child's pid.
        assert_eq!(unsafe { libc::kill(self.pid(), sig) }, 0, "kill {} with signal {sig}", self.name);
    }

    /// SIGKILL it now and reap it.
    pub fn kill(&mut self) -> ExitStatus {
        let mut c = self.child.take().unwrap();
        c.kill().unwrap();
        c.wait().unwrap()
    }

    /// Panic if the process has exited.
    pub fn assert_running(&mut self) {
        if let Some(st) = self.child.as_mut().unwrap().try_wait().unwrap() {
            panic!("{} exited early: {st}", self.name);
        }
    }

    /// Wait (async, polling every 50 ms) up to `limit` for the exit; `None` if it is
    /// still running then.
    pub async fn exit_within(&mut self, limit: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + limit;
        loop {
            if let Some(st) = self.child.as_mut().unwrap().try_wait().unwrap() {
                self.child = None;
                return Some(st);
            }
            if Instant::now() >= deadline {
                return None;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Send `sig` and wait (async) up to `limit` for the exit, which must come.
    pub async fn signal_and_wait(&mut self, sig: libc::c_int, limit: Duration) -> ExitStatus {
        self.signal(sig);
        match self.exit_within(limit).await {
            Some(st) => st,
            None => panic!("{} did not exit on signal {sig}", self.name),
        }
    }

    /// Wait (async) up to `limit` for a forwarded stderr line containing `needle`; panics
    /// if the process exits first.
    pub async fn wait_line(&mut self, needle: &str, limit: Duration) -> String {
        let deadline = Instant::now() + limit;
        loop {
            while let Ok(l) = self.lines.as_ref().expect("stderr forwarded").try_recv() {
                if l.contains(needle) {
                    return l;
                }
            }
            self.assert_running();
            assert!(Instant::now() < deadline, "{} never printed {needle:?}", self.name);
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
