//! Recording and replay, through the real binary: `play --record` and `serve --record`
//! write MCAP; `replay` re-runs it bit for bit (and a what-if with another resolver does
//! not); the `mcap` Python package reads what `serve` wrote (every cycle without a gap,
//! commands, frames, configuration, events, Foxglove's schema on `/scene`); a server killed
//! mid-recording leaves a file a streaming reader reads up to the cut; the REST API's
//! refusals, and that it never destroys a file (names in `server.recordings_dir` only,
//! created new); `--record` keeps an existing file unless `--overwrite`; a full disk stops
//! the recording and not the loop, and the stop says it failed.
//!
//! The Python checks need `python3` with the `mcap` package (CI installs it): without it a
//! test says so and skips that part, unless `CI` is set, where that is a failure.

use crate::support;

use crate::common::{Proc, free_port, next_json};
use futures_util::SinkExt;
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tendon_teleop::record::replay;
use tokio_tungstenite::tungstenite::Message;

const BIN: &str = env!("CARGO_BIN_EXE_tendon-teleop");
const TOKEN: &str = "record-test-token-0123456789";
const BEARER: (&str, &str) = ("Authorization", "Bearer record-test-token-0123456789");

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(BIN).args(args).stdin(Stdio::null()).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// A script: a curvature, then another with a strain, then a third, over 2 s.
fn script(dir: &Path, lines: &[Value]) -> String {
    let p = dir.join("script.jsonl");
    std::fs::write(&p, lines.iter().map(|l| l.to_string() + "\n").collect::<String>()).unwrap();
    p.to_str().unwrap().to_string()
}

/// `python3 tests/record/record_check.py FILE [--stream]`, parsed; `None` (said) when python3 or its
/// `mcap` package is missing outside CI.
fn python_check(file: &Path, stream: bool) -> Option<Value> {
    let mut cmd = Command::new("python3");
    cmd.arg("tests/record/record_check.py").arg(file);
    if stream {
        cmd.arg("--stream");
    }
    let out = match cmd.output() {
        Ok(o) => o,
        Err(e) => return skip(&format!("python3: {e}")),
    };
    let err = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        if err.contains("No module named 'mcap'") {
            return skip("the mcap package is not installed (pip install mcap)");
        }
        panic!("record_check.py failed: {err}");
    }
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

fn skip(why: &str) -> Option<Value> {
    assert!(std::env::var("CI").is_err(), "CI must read recordings in Python: {why}");
    eprintln!("NOTE: the Python reader part did nothing: {why}");
    None
}

fn cycles_without_gaps(cycles: &[u64]) {
    assert!(!cycles.is_empty());
    for w in cycles.windows(2) {
        assert_eq!(w[1], w[0] + 1, "a gap in /telemetry's cycles at {}", w[0]);
    }
}

#[test]
fn play_records_and_replay_reproduces_it_bit_for_bit_and_a_what_if_differs() {
    let dir = tempfile::tempdir().unwrap();
    let s = script(
        dir.path(),
        &[
            json!({"t": 0.2, "kappa": 40.0, "eps": 0.1}),
            json!({"t": 0.8, "kappa": -60.0}),
            json!({"t": 1.4, "kappa": 90.0, "eps": 0.05}),
        ],
    );
    for design in ["config/default.toml", "config/two-section.toml"] {
        let file = dir.path().join(format!("run-{}.mcap", design.len()));
        let f = file.to_str().unwrap();
        let script = if design.contains("two") {
            let lines = [
                json!({"t": 0.2, "sections": [{"kappa": [10.0, 0.0]}, {"kappa": [0.0, 30.0]}]}),
                json!({"t": 1.0, "sections": [{"kappa": [0.0, -20.0], "eps": 0.01}, {"kappa": [40.0, 0.0]}]}),
            ];
            self::script(dir.path(), &lines)
        } else {
            s.clone()
        };
        let (code, _, err) = run(&["play", "--config", design, "--record", f, "--seconds", "2", &script]);
        assert_eq!(code, 0, "{design}: {err}");
        let (code, out, err) = run(&["replay", f]);
        let v: Value = serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{design}: {e}: {out} {err}"));
        assert_eq!(code, 0, "{design}: {v} {err}");
        assert_eq!(v["mismatches"], 0, "{design}: {v}");
        assert_eq!(v["first_mismatch"], Value::Null);
        assert_eq!(v["compared"], v["cycles"]);
        assert!(v["cycles"].as_u64().unwrap() > 1000, "{design}: {v}");
        // The same commands with the minimum-norm resolver: other tensions from the first command on.
        let (code, out, _) = run(&["replay", f, "--resolver", "min-norm"]);
        let w: Value = serde_json::from_str(out.trim()).unwrap();
        assert_eq!(code, 1, "{w}");
        assert!(w["mismatches"].as_u64().unwrap() > 0, "{w}");
        assert_eq!(w["resolver"], "min-norm");
        assert_eq!(w["first_mismatch"]["field"], "tensions", "{w}");
    }
}

#[test]
fn a_broken_recorded_value_is_named_as_the_first_mismatch_and_the_replayed_run_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let s = script(dir.path(), &[json!({"t": 0.1, "kappa": 50.0, "eps": 0.1})]);
    let file = dir.path().join("run.mcap");
    let (code, _, err) = run(&["play", "--record", file.to_str().unwrap(), "--seconds", "1.2", &s]);
    assert_eq!(code, 0, "{err}");
    let mut rec = replay::read(&file).unwrap();
    assert!(rec.truncated.is_none());
    assert_eq!(rec.cycles[0].cycle, 1, "play --record holds the run from its first cycle");
    let clean = replay::replay(&rec, None, None, None).unwrap();
    assert_eq!(clean.mismatches, 0, "{clean:?}");
    // As another writer puts whole floats (0 for 0.0 and for -0.0, 40 for 40.0): still the
    // same numbers, no mismatch (a recorded 0 against a replayed 0.0 used to be one).
    fn integers(v: &mut Value) -> u64 {
        match v {
            Value::Number(n) if n.is_f64() && n.as_f64().is_some_and(|f| f.fract() == 0.0 && f.abs() < 1e15) => {
                let whole = n.as_f64().unwrap() as i64;
                *v = json!(whole);
                1
            }
            Value::Array(a) => a.iter_mut().map(integers).sum(),
            Value::Object(o) => o.values_mut().map(integers).sum(),
            _ => 0,
        }
    }
    let mut whole = rec.clone();
    let changed: u64 = whole.cycles.iter_mut().flat_map(|c| c.fields.iter_mut()).map(integers).sum();
    assert!(changed > 1000, "{changed} whole floats written as integers");
    let s = replay::replay(&whole, None, None, None).unwrap();
    assert_eq!(s.mismatches, 0, "{s:?}");
    // One tension of one late cycle, one ulp off.
    let i = rec.cycles.len() - 100;
    let cycle = rec.cycles[i].cycle;
    let t = rec.cycles[i].fields[1][2].as_f64().unwrap();
    rec.cycles[i].fields[1][2] = json!(f64::from_bits(t.to_bits() + 1));
    let s = replay::replay(&rec, None, None, None).unwrap();
    assert_eq!(s.mismatches, 1, "{s:?}");
    let m = s.first_mismatch.unwrap();
    assert_eq!((m.cycle, m.field), (cycle, "tensions"));
    assert_eq!(m.replayed[2], json!(t));
    // --out: the replayed run is a recording of its own, and replays clean.
    let out = dir.path().join("replayed.mcap");
    let clean = replay::replay(&replay::read(&file).unwrap(), None, None, Some(&out)).unwrap();
    assert_eq!(clean.mismatches, 0);
    let again = replay::read(&out).unwrap();
    // Every replayed cycle.
    let cycles: Vec<u64> = again.cycles.iter().map(|c| c.cycle).collect();
    cycles_without_gaps(&cycles);
    assert_eq!(
        cycles,
        rec.cycles.iter().map(|c| c.cycle).collect::<Vec<_>>(),
        "{} replayed, {} recorded",
        cycles.len(),
        rec.cycles.len()
    );
    assert_eq!(replay::replay(&again, None, None, None).unwrap().mismatches, 0);
    // export: a CSV per channel, a row per message.
    let csv = dir.path().join("csv");
    let (code, out, err) = run(&["export", file.to_str().unwrap(), "--out", csv.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let v: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["files"]["telemetry.csv"], rec.cycles.len() as u64);
    let text = std::fs::read_to_string(csv.join("telemetry.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    for col in ["log_time_ns", "cycle", "t_ns", "state", "tensions.0", "counts_cmd.2", "q.kappa", "q.eps"] {
        assert!(header.contains(&col), "{col} not in {header:?}");
    }
    assert_eq!(text.lines().count(), rec.cycles.len() + 1);
}

#[test]
fn replay_of_a_foreign_or_missing_file_is_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    for (args, want) in [
        (vec!["replay", junk.to_str().unwrap()], "not an MCAP file"),
        (vec!["replay", "/nonexistent/x.mcap"], "cannot read"),
        (vec!["export", junk.to_str().unwrap(), "--out", dir.path().to_str().unwrap()], "not an MCAP file"),
        (
            vec!["replay", junk.to_str().unwrap(), "--resolver", "fastest"],
            "[possible values: minimax, min-norm, minimax-lp, unique]",
        ),
    ] {
        let (code, _, err) = run(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
    }
}

/// `serve` with `args` on a free port in the working directory `cwd` (its recordings
/// directory is `cwd/recordings`), up.
async fn serve(cwd: &Path, args: &[&str]) -> (Proc, SocketAddr) {
    let port = free_port();
    let bind = format!("127.0.0.1:{port}");
    let mut all = vec!["serve", "--bind", &bind];
    all.extend_from_slice(args);
    let p = Proc::spawn(
        "serve",
        Command::new(BIN)
            .args(&all)
            .current_dir(cwd)
            .env("TENDON_TELEOP_TOKEN", TOKEN)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit()),
    );
    let addr: SocketAddr = bind.parse().unwrap();
    let t0 = Instant::now();
    while tokio::net::TcpStream::connect(addr).await.is_err() {
        assert!(t0.elapsed() < Duration::from_secs(30), "serve did not come up");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // The server listens before its control thread's first cycle; a loaded machine can
    // hold that thread back for a while. Up means the loop holds.
    loop_at_least(addr, 0.0).await;
    (p, addr)
}

/// POST stop, and the state once the file is closed: at once (200), or, when closing took
/// the server longer than its 3 s (202 `stopping`, a loaded machine), when GET says so.
async fn stop_recording(addr: SocketAddr) -> Value {
    let r = support::http(addr, "POST", "/api/recording", &[BEARER], &json!({"action": "stop"}).to_string()).await;
    match r.status {
        200 => return r.json(),
        202 => assert_eq!(r.json()["state"], "stopping", "{}", r.body),
        _ => panic!("stop: {} {}", r.status, r.body),
    }
    recording_until(addr, "the file closed", |st| st["state"] != "stopping").await
}

/// Poll `GET /api/recording` on `addr` (30 s at most) until `pred` holds of its answer; the answer.
async fn recording_until(addr: SocketAddr, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
    let t0 = Instant::now();
    loop {
        let st = support::http(addr, "GET", "/api/recording", &[BEARER], "").await.json();
        if pred(&st) {
            return st;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "waiting for {what}: {st}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Wait (20 s at most) until the control loop on `addr` holds or runs at a loop time past
/// `t` [s]; its telemetry.
async fn loop_at_least(addr: SocketAddr, t: f64) -> Value {
    let t0 = Instant::now();
    loop {
        let v = support::http(addr, "GET", "/api/state", &[], "").await.json();
        if (v["state"] == "holding" || v["state"] == "running") && v["t"].as_f64().unwrap_or(0.0) > t {
            return v;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "the loop is not past t = {t} s: {v}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// An operator on `addr` sending `n` commands 20 ms apart.
async fn operate(addr: SocketAddr, n: u64) {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws")).await.unwrap();
    ws.send(Message::text(json!({"type": "auth", "token": TOKEN}).to_string())).await.unwrap();
    loop {
        let v = next_json(&mut ws).await;
        if v["type"] == "auth" {
            assert_eq!(v["ok"], true);
            break;
        }
    }
    for seq in 1..=n {
        let kappa = 60.0 * (seq as f64 * 0.05).sin();
        ws.send(Message::text(json!({"type": "command", "kappa": kappa, "eps": 0.1, "seq": seq}).to_string()))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_records_what_the_python_mcap_reader_reads_and_the_api_refuses_bad_requests() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("serve.mcap");
    let (mut srv, addr) = serve(dir.path(), &["--record", file.to_str().unwrap()]).await;
    operate(addr, 60).await;
    let http = |m: &'static str, body: String, auth: bool| async move {
        let h: Vec<(&str, &str)> = if auth { vec![BEARER] } else { vec![] };
        support::http(addr, m, "/api/recording", &h, &body).await
    };
    // The API: the token, the path, one recording at a time.
    assert_eq!(http("GET", String::new(), false).await.status, 401);
    let st = http("GET", String::new(), true).await.json();
    assert_eq!(st["state"], "recording", "{st}");
    assert_eq!(st["path"], file.to_str().unwrap());
    let again = json!({"action": "start", "path": "b.mcap"}).to_string();
    let r = http("POST", again, true).await;
    assert_eq!(r.status, 409, "{}", r.body);
    assert_eq!(http("POST", json!({"action": "stop"}).to_string(), false).await.status, 401);
    let st = stop_recording(addr).await;
    assert_eq!(st["state"], "off", "{st}");
    assert!(st["bytes"].as_u64().unwrap() > 1000 && st["messages"].as_u64().unwrap() > 1000, "{st}");
    assert_eq!(st["dropped"], 0, "{st}");
    for (body, status, want) in [
        (json!({"action": "start", "path": "/nonexistent-dir/x.mcap"}), 400, "without / or"),
        (json!({"action": "start", "path": "x.txt"}), 400, "must end in .mcap"),
        (json!({"action": "start"}), 400, "path"),
        (json!({"action": "pause"}), 400, "action"),
        (json!({"action": "stop", "force": true}), 400, "unknown key"),
    ] {
        let r = http("POST", body.to_string(), true).await;
        assert_eq!(r.status, status, "{body}: {}", r.body);
        assert!(r.body.contains(want), "{body}: {}", r.body);
    }
    let metrics = support::http(addr, "GET", "/metrics", &[], "").await.body;
    for want in ["tendon_teleop_recording 0", "tendon_teleop_recording_dropped 0", "tendon_teleop_recording_bytes "] {
        assert!(metrics.contains(want), "{want} not in /metrics");
    }
    // The loop went on through all of it.
    let t = support::http(addr, "GET", "/api/state", &[], "").await.json();
    assert!(t["state"] == "holding" || t["state"] == "running", "{t}");
    assert_eq!(t["recording"]["state"], "off", "{t}");
    srv.signal(libc::SIGTERM);
    let _ = srv.exit_within(Duration::from_secs(20)).await;

    // Our own reader: every recorded cycle, in order.
    let rec = replay::read(&file).unwrap();
    assert!(rec.truncated.is_none(), "{:?}", rec.truncated);
    cycles_without_gaps(&rec.cycles.iter().map(|c| c.cycle).collect::<Vec<_>>());
    assert_eq!(rec.cycles[0].cycle, 1, "serve --record holds the run from its first cycle");
    // And it replays exactly: the operator's commands at the cycles that took them.
    let s = replay::replay(&rec, None, None, None).unwrap();
    assert_eq!((s.mismatches, s.compared), (0, rec.cycles.len() as u64), "{s:?}");
    assert!(!rec.commands.is_empty());
    // The Python package's.
    let Some(py) = python_check(&file, false) else { return };
    cycles_without_gaps(&serde_json::from_value::<Vec<u64>>(py["cycles"].clone()).unwrap());
    assert_eq!(py["cycles"].as_array().unwrap().len(), rec.cycles.len());
    assert_eq!(py["schemas"]["/scene"], "foxglove.SceneUpdate", "{}", py["schemas"]);
    for topic in ["/telemetry", "/command", "/can", "/config", "/event", "/scene"] {
        assert_eq!(py["encodings"][topic], "json", "{topic}");
        assert_eq!(py["schema_encodings"][topic], "jsonschema", "{topic}");
        assert!(py["topics"][topic].as_u64().unwrap_or(0) > 0, "{topic}: {}", py["topics"]);
    }
    assert_eq!(py["compression"], json!(["zstd"]));
    // Every command the controller took (the operator sent 60; a cycle takes the newest).
    let seqs: Vec<u64> = py["commands"].as_array().unwrap().iter().map(|c| c["seq"].as_u64().unwrap()).collect();
    assert!(seqs.len() >= 30 && seqs.windows(2).all(|w| w[1] > w[0]), "{seqs:?}");
    assert!(py["can_dirs"]["tx"].as_u64().unwrap() > 0 && py["can_dirs"]["rx"].as_u64().unwrap() > 0);
    assert_eq!(py["config"]["controller"]["rate_hz"], 1000);
    let kinds: Vec<&str> = py["events"].as_array().unwrap().iter().filter_map(|e| e["kind"].as_str()).collect();
    for k in ["recording_started", "state", "lease", "recording_stopped"] {
        assert!(kinds.contains(&k), "{k} not in {kinds:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_killed_mid_recording_leaves_every_closed_chunk_readable() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("killed.mcap");
    let (mut srv, addr) = serve(dir.path(), &["--record", file.to_str().unwrap()]).await;
    operate(addr, 40).await;
    // Chunks closed and flushed with over 200 cycles in them (a loaded machine's writer
    // may lag), then no chance to finish.
    let t0 = Instant::now();
    let before = loop {
        match replay::read(&file) {
            Ok(r) if r.cycles.len() > 200 => break r.cycles.len(),
            r => assert!(t0.elapsed() < Duration::from_secs(30), "{:?}", r.map(|r| r.cycles.len())),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    srv.kill();
    let rec = replay::read(&file).unwrap();
    let cycles: Vec<u64> = rec.cycles.iter().map(|c| c.cycle).collect();
    cycles_without_gaps(&cycles);
    assert!(cycles.len() >= before, "{} cycles after the kill, {before} read before it", cycles.len());
    let Some(py) = python_check(&file, true) else { return };
    let got: Vec<u64> = serde_json::from_value(py["cycles"].clone()).unwrap();
    cycles_without_gaps(&got);
    assert!(got.len() > 200, "{}", py);
    assert_eq!(py["schemas"]["/scene"], "foxglove.SceneUpdate");
}

/// A full disk (`--record full.mcap --overwrite`, a link to /dev/full: the command line may
/// name any path) stops the recording with its reason; the stop answers that it failed
/// (500, the error), not that it stopped; the loop goes on and a new recording works after.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_stops_the_recording_with_its_reason_and_the_loop_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    std::os::unix::fs::symlink("/dev/full", &full).unwrap();
    let (mut srv, addr) = serve(dir.path(), &["--record", full.to_str().unwrap(), "--overwrite"]).await;
    let st = recording_until(addr, "the recording onto /dev/full to end", |st| st["state"] != "recording").await;
    assert_eq!(st["state"], "failed", "{st}");
    assert!(st["error"].as_str().unwrap().contains("No space left"), "{st}");
    // The stop says what the recorder reached: failed, with the writer's error.
    let r = support::http(addr, "POST", "/api/recording", &[BEARER], &json!({"action": "stop"}).to_string()).await;
    assert_eq!(r.status, 500, "{}", r.body);
    let v = r.json();
    assert_eq!(v["state"], "failed", "{v}");
    assert!(v["error"].as_str().unwrap().contains("No space left"), "{v}");
    // The loop goes on: its clock moves past where it was when the recording failed.
    let before = support::http(addr, "GET", "/api/state", &[], "").await.json()["t"].as_f64().unwrap();
    operate(addr, 10).await;
    let t = loop_at_least(addr, before + 0.1).await;
    assert_eq!(t["recording"]["state"], "failed", "{t}");
    // A new recording to a good name works after it, and its stop is a plain 200 "off".
    let good = json!({"action": "start", "path": "good.mcap"}).to_string();
    assert_eq!(support::http(addr, "POST", "/api/recording", &[BEARER], &good).await.status, 200);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let st = stop_recording(addr).await;
    assert_eq!(st["state"], "off", "{st}");
    srv.signal(libc::SIGTERM);
    let _ = srv.exit_within(Duration::from_secs(20)).await;
    assert!(replay::read(&dir.path().join("recordings/good.mcap")).unwrap().cycles.len() > 10);
}

/// `POST /api/recording` never destroys a file: its path is a file name in
/// `server.recordings_dir` (default `recordings/` in the working directory, created at the
/// start), each other form a 400; the file is created new, so an existing file, a symbolic
/// link (to a file outside) or a FIFO of that name is a 409 naming it, its contents as they
/// were, and the recorder is free for the next start at once (a FIFO used to leave it
/// `starting` for good).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rest_recordings_are_new_files_in_the_recordings_dir_and_nothing_is_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let (mut srv, addr) = serve(dir.path(), &[]).await;
    let recordings = dir.path().join("recordings");
    assert!(recordings.is_dir(), "the recordings directory is created at the start");
    let post = |body: Value| async move {
        let r = support::http(addr, "POST", "/api/recording", &[BEARER], &body.to_string()).await;
        (r.status, r.json())
    };
    let start = |name: &str| json!({"action": "start", "path": name});
    // Names that are not a file in the directory: 400, and nothing is created anywhere.
    let long = format!("{}.mcap", "a".repeat(251));
    for (name, want) in [
        ("/tmp/abs.mcap", "without / or \\"),
        ("/dev/full", "without / or \\"),
        ("../up.mcap", "without / or \\"),
        ("sub/in.mcap", "without / or \\"),
        ("back\\slash.mcap", "without / or \\"),
        ("..mcap", "must not contain .."),
        (".hidden.mcap", "must not start with ."),
        ("", "empty"),
        (long.as_str(), "longer than 255 bytes"),
        ("notes.txt", "must end in .mcap"),
        ("tab\there.mcap", "control characters"),
    ] {
        let (status, v) = post(start(name)).await;
        assert_eq!(status, 400, "{name:?}: {v}");
        assert!(v["error"].as_str().unwrap().contains(want), "{name:?}: {v}");
    }
    assert!(!Path::new("/tmp/abs.mcap").exists() && !dir.path().join("up.mcap").exists());
    assert_eq!(std::fs::read_dir(&recordings).unwrap().count(), 0, "nothing was created");
    // 255 bytes is still a name.
    let (status, v) = post(start(&format!("{}.mcap", "a".repeat(250)))).await;
    assert_eq!(status, 200, "{v}");
    stop_recording(addr).await;

    // Names that exist: a file, a link to a text file outside, a FIFO. 409 naming each,
    // nothing written, the recorder off.
    std::fs::write(recordings.join("precious.mcap"), b"a week of data").unwrap();
    let outside = dir.path().join("notes.txt");
    std::fs::write(&outside, b"my notes").unwrap();
    std::os::unix::fs::symlink(&outside, recordings.join("link.mcap")).unwrap();
    std::os::unix::fs::symlink(dir.path().join("nowhere"), recordings.join("dangling.mcap")).unwrap();
    let fifo = std::ffi::CString::new(recordings.join("fifo.mcap").to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(fifo.as_ptr(), 0o600) }, 0);
    for name in ["precious.mcap", "link.mcap", "dangling.mcap", "fifo.mcap"] {
        let (status, v) = post(start(name)).await;
        assert_eq!(status, 409, "{name}: {v}");
        let e = v["error"].as_str().unwrap();
        assert!(e.contains(name) && e.contains("already exists"), "{name}: {e}");
        let st = support::http(addr, "GET", "/api/recording", &[BEARER], "").await.json();
        assert_ne!(st["state"], "starting", "{name}: {st}");
        assert_ne!(st["state"], "recording", "{name}: {st}");
    }
    assert_eq!(std::fs::read(recordings.join("precious.mcap")).unwrap(), b"a week of data");
    assert_eq!(std::fs::read(&outside).unwrap(), b"my notes");
    assert!(!dir.path().join("nowhere").exists(), "a dangling link's target is not created");
    // The recorder is free: a new name records, and the same name again is a 409.
    let (status, v) = post(start("run.mcap")).await;
    assert_eq!((status, v["state"].as_str()), (200, Some("recording")), "{v}");
    assert!(v["path"].as_str().unwrap().ends_with("recordings/run.mcap"), "{v}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    let st = stop_recording(addr).await;
    assert_eq!(st["state"], "off", "{st}");
    let (status, v) = post(start("run.mcap")).await;
    assert_eq!(status, 409, "{v}");
    // A stop with nothing recording answers the state it finds: off.
    let (status, v) = post(json!({"action": "stop"})).await;
    assert_eq!((status, v["state"].as_str()), (200, Some("off")), "{v}");
    srv.signal(libc::SIGTERM);
    let _ = srv.exit_within(Duration::from_secs(20)).await;
    assert!(replay::read(&recordings.join("run.mcap")).unwrap().cycles.len() > 10);
}

/// `--record FILE` may name any path, but an existing FILE is refused in one line (exit 2)
/// unless `--overwrite` is given; `--help` says so.
#[test]
fn record_on_the_command_line_refuses_an_existing_file_without_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let s = script(dir.path(), &[json!({"t": 0.1, "kappa": 20.0})]);
    let file = dir.path().join("kept.mcap");
    std::fs::write(&file, b"an earlier run").unwrap();
    let f = file.to_str().unwrap();
    for args in [
        vec!["play", "--record", f, "--seconds", "0.3", &s],
        vec!["serve", "--bind", "127.0.0.1:0", "--record", f],
        vec!["bench", "loop", "--seconds", "0.3", "--record", f],
    ] {
        let out = Command::new(BIN)
            .args(&args)
            .current_dir(dir.path())
            .env("RUST_BACKTRACE", "1")
            .env("RUST_LOG", "warn")
            .env("TENDON_TELEOP_TOKEN", TOKEN)
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains("kept.mcap already exists") && err.contains("--overwrite"), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(std::fs::read(&file).unwrap(), b"an earlier run", "{args:?}");
    }
    // A link is an existing name too.
    let link = dir.path().join("link.mcap");
    std::os::unix::fs::symlink(&file, &link).unwrap();
    let (code, _, err) = run(&["play", "--record", link.to_str().unwrap(), "--seconds", "0.3", &s]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("already exists"), "{err}");
    // --overwrite replaces it.
    let (code, _, err) = run(&["play", "--record", f, "--overwrite", "--seconds", "0.3", &s]);
    assert_eq!(code, 0, "{err}");
    assert!(replay::read(&file).unwrap().cycles.len() > 10);
    for cmd in [vec!["serve", "--help"], vec!["play", "--help"], vec!["bench", "loop", "--help"]] {
        let (code, out, _) = run(&cmd);
        assert_eq!(code, 0);
        assert!(out.contains("--overwrite"), "{cmd:?}: {out}");
    }
}

/// A hung disk (here a FIFO, named by `--record FIFO --overwrite`, with a reader that never
/// reads: every write stalls once the pipe is full) holds neither the console nor the
/// drives. While its writer cannot close the file, telemetry and the API answer; the stop
/// answers 202 with `stopping`; another start is refused with 409; and SIGTERM still
/// disables the drives. (Over REST a FIFO is an existing name, refused at once: see
/// `rest_recordings_are_new_files_in_the_recordings_dir_and_nothing_is_overwritten`.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hung_disk_holds_neither_the_console_nor_the_shutdown() {
    use std::os::unix::fs::OpenOptionsExt;
    use tendon_teleop::can::CandumpLine;
    use tendon_teleop::can::cia402::{Message as CanMessage, decode};
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("hung.mcap");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    // A reader that never reads, on a pipe of one page (opened without waiting for a writer).
    let reader = {
        use std::os::fd::AsRawFd;
        let r = std::fs::OpenOptions::new().read(true).custom_flags(libc::O_NONBLOCK).open(&fifo).unwrap();
        // SAFETY: a valid descriptor; F_SETPIPE_SZ takes an int.
        assert!(unsafe { libc::fcntl(r.as_raw_fd(), libc::F_SETPIPE_SZ, 4096) } >= 4096);
        r
    };
    let log = dir.path().join("frames.log");
    let (mut srv, addr) =
        serve(dir.path(), &["--can-log", log.to_str().unwrap(), "--record", fifo.to_str().unwrap(), "--overwrite"])
            .await;
    let post =
        |body: Value| async move { support::http(addr, "POST", "/api/recording", &[BEARER], &body.to_string()).await };
    let recording = || async move { support::http(addr, "GET", "/api/recording", &[BEARER], "").await.json() };
    let clock = || async move { support::http(addr, "GET", "/api/state", &[], "").await.json()["t"].as_f64().unwrap() };

    recording_until(addr, "the recording to start", |st| st["state"] == "recording").await;
    let t0 = Instant::now();
    // Until the pipe is full: the bytes written stop growing.
    let mut last = (recording().await["bytes"].as_u64().unwrap(), Instant::now());
    while last.1.elapsed() < Duration::from_millis(700) {
        tokio::time::sleep(Duration::from_millis(100)).await;
        let b = recording().await["bytes"].as_u64().unwrap();
        if b != last.0 {
            last = (b, Instant::now());
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "the writes never stalled: {}", recording().await);
    }

    // The stop cannot close the file. While it waits the console answers, and says so.
    let stop = tokio::spawn(post(json!({"action": "stop"})));
    let t0 = Instant::now();
    let during = loop {
        let t = support::http(addr, "GET", "/api/state", &[], "").await.json();
        if t["recording"]["state"] == "stopping" {
            break t;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "{t}");
    };
    assert!(!stop.is_finished(), "/api/state answered while the stop was waiting: {during}");
    let r = stop.await.unwrap();
    assert_eq!((r.status, r.json()["state"].clone()), (202, json!("stopping")), "{}", r.body);
    let r = post(json!({"action": "start", "path": "other.mcap"})).await;
    assert_eq!(r.status, 409, "{}", r.body);
    assert!(r.body.contains("still closing"), "{}", r.body);
    loop_at_least(addr, clock().await + 0.1).await;

    // SIGTERM: shutdown gives the writer its time, then disables the drives anyway.
    srv.signal(libc::SIGTERM);
    let _ = srv.exit_within(Duration::from_secs(40)).await;
    drop(reader);
    let text = std::fs::read_to_string(&log).unwrap();
    let mut last_cw = [None; 3];
    for line in text.lines() {
        let l = CandumpLine::parse(line).unwrap_or_else(|e| panic!("candump line {line:?}: {e:?}"));
        if let Ok(CanMessage::Rpdo1 { node, controlword, .. }) = decode(&l.frame) {
            if (1..=3).contains(&node) {
                last_cw[usize::from(node) - 1] = Some(controlword);
            }
        }
    }
    assert_eq!(last_cw, [Some(0); 3], "each drive's last controlword disables its voltage");
}
