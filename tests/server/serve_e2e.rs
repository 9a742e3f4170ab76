//! `tendon-teleop serve` as a user runs it: the real binary, the real controller on the
//! virtual bus with simulated drives and catheter, a real WebSocket client. A command's
//! telemetry tensions equal `solve`'s, the candump log carries the matching RPDO1 targets,
//! and the operator disconnecting holds the controller within one telemetry period.

use crate::common;

use crate::common::{Proc, free_port, ints, next_json, telemetry_where};
use futures_util::{SinkExt, StreamExt};
use serde_json::json;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tendon_teleop::can::CandumpLine;
use tendon_teleop::can::cia402::{Message as CanMessage, decode};
use tendon_teleop::config::Config;
use tendon_teleop::model::Model;
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "e2e-token-0123456789abcdef";

/// The `/ws` of a `serve` just started on `port`, once it accepts (30 s at most).
async fn connect_when_up(port: u16) -> common::Ws {
    let url = format!("ws://127.0.0.1:{port}/ws");
    let t0 = Instant::now();
    loop {
        match tokio_tungstenite::connect_async(url.as_str()).await {
            Ok((ws, _)) => return ws,
            Err(_) if t0.elapsed() < Duration::from_secs(30) => tokio::time::sleep(Duration::from_millis(100)).await,
            Err(e) => panic!("serve did not come up: {e}"),
        }
    }
}

/// Send the token and wait for the granted `auth` reply.
async fn authenticate(ws: &mut common::Ws) {
    ws.send(Message::text(json!({"type": "auth", "token": TOKEN}).to_string())).await.unwrap();
    loop {
        let v = next_json(ws).await;
        if v["type"] == "auth" {
            assert_eq!(v["ok"], true, "{v}");
            return;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn command_to_bus_and_deadman_through_the_real_binary() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("frames.log");
    let port = free_port();
    let mut serve = Proc::spawn(
        "serve",
        Command::new(env!("CARGO_BIN_EXE_tendon-teleop"))
            .args(["serve", "--bind", &format!("127.0.0.1:{port}"), "--can-log", log.to_str().unwrap()])
            .env("TENDON_TELEOP_TOKEN", TOKEN)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit()),
    );
    let url = format!("ws://127.0.0.1:{port}/ws");
    let mut operator = connect_when_up(port).await;
    let hello = next_json(&mut operator).await;
    assert_eq!(hello["type"], "hello");
    assert_eq!(hello["tendons"], json!(["extensor", "centre", "flexor"]));
    let (mut observer, _) = tokio_tungstenite::connect_async(url.as_str()).await.unwrap();
    assert_eq!(next_json(&mut observer).await["type"], "hello");

    authenticate(&mut operator).await;
    // What `solve` gives for the same command on the same (default) configuration.
    let mut model = Model::from_config(&Config::default_config(), None).unwrap();
    let want = model.solve(&model.q_des([40.0, 0.0], Some(0.1))).unwrap();
    let want_counts: Vec<i64> = want.counts().iter().map(|&c| i64::from(c)).collect();

    // Command at 20 Hz until the drives have settled on the targets.
    let mut settled = None;
    for seq in 1..400u64 {
        let cmd = json!({"type": "command", "kappa": 40.0, "eps": 0.1, "seq": seq});
        operator.send(Message::text(cmd.to_string())).await.unwrap();
        let t = telemetry_where(&mut operator, |_| true).await;
        if t["state"] == "running" && ints(&t["counts_cmd"]) == want_counts && ints(&t["counts_actual"]) == want_counts
        {
            settled = Some(t);
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let t = settled.expect("the drives settle on solve's counts");
    for (i, w) in want.tensions.iter().enumerate() {
        let g = t["tensions"][i].as_f64().unwrap();
        assert!((g - w).abs() <= 1e-12 * w.abs().max(1.0), "tension {i}: telemetry {g} vs solve {w}");
    }
    assert_eq!(t["measured"]["slack"], json!([false, false, false]));

    // Deadman: the operator goes away; the observer sees holding within one telemetry
    // period: counted in frames, not seconds. With the observer's queue drained, the first
    // frame after the drop may predate the server noticing; the one after it may not.
    while let Ok(Some(Ok(_))) = tokio::time::timeout(Duration::from_millis(5), observer.next()).await {}
    drop(operator);
    let first = telemetry_where(&mut observer, |_| true).await;
    let second = telemetry_where(&mut observer, |_| true).await;
    assert!(
        first["state"] == "holding" || second["state"] == "holding",
        "holding within one telemetry period of the operator leaving: {} then {}",
        first["state"],
        second["state"]
    );

    // Graceful shutdown, then the candump log: RPDO1 (0x200 + node) with solve's counts.
    serve.signal(libc::SIGTERM);
    serve.exit_within(Duration::from_secs(20)).await;
    let text = std::fs::read_to_string(&log).unwrap();
    let mut seen = [false; 3];
    let mut tpdo = 0;
    for line in text.lines() {
        let l = CandumpLine::parse(line).unwrap_or_else(|e| panic!("candump line {line:?}: {e:?}"));
        match decode(&l.frame) {
            Ok(CanMessage::Rpdo1 { node, target, .. })
                if (1..=3).contains(&node) && i64::from(target) == want_counts[usize::from(node) - 1] =>
            {
                seen[usize::from(node) - 1] = true;
            }
            Ok(CanMessage::Tpdo1 { .. }) => tpdo += 1,
            _ => {}
        }
    }
    assert_eq!(seen, [true; 3], "the log shows RPDO1 targets equal to solve's counts {want_counts:?}");
    assert!(tpdo > 100, "TPDO1 feedback logged too ({tpdo} frames)");
}

/// `serve --fault 2:emcy@1`: the fault display can be seen without SocketCAN. The EMCY of
/// the simulated drive 2 faults the controller (named, with its node and tendon), and an
/// operator reset brings it back to holding.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_injects_timed_faults_on_the_virtual_bus() {
    let port = free_port();
    let _serve = Proc::spawn(
        "serve",
        Command::new(env!("CARGO_BIN_EXE_tendon-teleop"))
            .args(["serve", "--bind", &format!("127.0.0.1:{port}"), "--fault", "2:emcy@1"])
            .env("TENDON_TELEOP_TOKEN", TOKEN)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit()),
    );
    let mut ws = connect_when_up(port).await;
    let t = telemetry_where(&mut ws, |t| t["state"] == "fault").await;
    let fault = t["faults"].as_array().unwrap().iter().find(|f| f["name"] == "emcy").cloned();
    let fault = fault.unwrap_or_else(|| panic!("an emcy fault: {}", t["faults"]));
    assert_eq!(fault["node"], 2);
    assert_eq!(fault["tendon"], "centre");
    assert_eq!(fault["code"], 0x2310);
    ws.send(Message::text(json!({"type": "auth", "token": TOKEN}).to_string())).await.unwrap();
    ws.send(Message::text(json!({"type": "reset"}).to_string())).await.unwrap();
    telemetry_where(&mut ws, |t| t["state"] == "holding").await;
}

/// `--fault` is for the virtual bus; on SocketCAN it is refused with a pointer to
/// `mock-drives`, exit code 2.
#[test]
fn serve_fault_needs_the_virtual_bus() {
    let out = Command::new(env!("CARGO_BIN_EXE_tendon-teleop"))
        .args(["serve", "--can", "socketcan:vcan0", "--fault", "1:emcy@1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--fault needs the virtual bus") && err.contains("mock-drives"), "{err}");
}

/// The two-section catheter through the real binary: a command in the sections form
/// drives all eight simulated drives to `solve`'s counts, and telemetry's q, q_des and
/// measured q come back section by section; a one-section command is refused by name.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_sections_through_the_real_binary() {
    let port = free_port();
    let _serve = Proc::spawn(
        "serve",
        Command::new(env!("CARGO_BIN_EXE_tendon-teleop"))
            .args(["serve", "--config", "config/two-section.toml", "--bind", &format!("127.0.0.1:{port}")])
            .env("TENDON_TELEOP_TOKEN", TOKEN)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit()),
    );
    let mut ws = connect_when_up(port).await;
    let hello = next_json(&mut ws).await;
    assert_eq!(hello["tendons"].as_array().unwrap().len(), 8);
    authenticate(&mut ws).await;
    ws.send(Message::text(json!({"type": "command", "kappa": [20.0, 0.0], "seq": 1}).to_string())).await.unwrap();
    loop {
        let v = next_json(&mut ws).await;
        if v["type"] == "error" {
            assert_eq!(v["code"], "bad_request");
            assert!(v["message"].as_str().unwrap().contains("2 sections"), "{v}");
            break;
        }
    }
    let cfg = Config::load(std::path::Path::new("config/two-section.toml")).unwrap();
    let mut model = Model::from_config(&cfg, None).unwrap();
    let line = r#"{"sections": [{"kappa": [20.0, 0.0]}, {"kappa": [0.0, 40.0]}]}"#;
    let want = tendon_teleop::wire::solve_line(&mut model, line).unwrap();
    let want_counts: Vec<i64> = want.counts().iter().map(|&c| i64::from(c)).collect();
    let mut settled = None;
    for seq in 2..600u64 {
        let cmd = json!({"type": "command", "sections": [{"kappa": [20.0, 0.0]}, {"kappa": [0.0, 40.0]}], "seq": seq});
        ws.send(Message::text(cmd.to_string())).await.unwrap();
        let t = telemetry_where(&mut ws, |_| true).await;
        if t["state"] == "running" && ints(&t["counts_cmd"]) == want_counts && ints(&t["counts_actual"]) == want_counts
        {
            settled = Some(t);
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let t = settled.expect("the eight drives settle on solve's counts");
    assert_eq!(t["q_des"]["sections"][1]["kappa"], json!([0.0, 40.0]), "{}", t["q_des"]);
    let q = &t["q"]["sections"];
    assert_eq!(q.as_array().unwrap().len(), 2, "{}", t["q"]);
    let measured = &t["measured"]["q"]["sections"];
    for j in 0..2 {
        for c in 0..2 {
            let (a, b) = (measured[j]["kappa"][c].as_f64().unwrap(), q[j]["kappa"][c].as_f64().unwrap());
            assert!((a - b).abs() <= 0.05 + 0.01 * b.abs(), "section {j} kappa[{c}]: measured {a} vs {b}");
        }
    }
}
