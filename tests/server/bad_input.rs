//! Bad input on `/ws` ("any bad message -> bad_request; the connection
//! and the control loop go on"): over a thousand generated bad messages, oversized frames,
//! and floods. None reaches the controller; the server stays up.

use crate::common::*;
use crate::support::*;
use futures_util::{SinkExt, StreamExt};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde_json::json;
use std::time::Duration;
use tendon_teleop::server::{ControlPort, ServerOptions};
use tokio_tungstenite::tungstenite::Message;

/// One generated bad message: text or binary.
enum Bad {
    Text(String),
    Binary(Vec<u8>),
}

/// A bad message of a random kind; never a valid command, stop or reset.
fn bad_message(rng: &mut StdRng) -> Bad {
    let num = |rng: &mut StdRng| format!("{:.3}", rng.random_range(-200.0..200.0));
    let bad_value = |rng: &mut StdRng| -> String {
        let choices = [
            "NaN",
            "Infinity",
            "-Infinity",
            "1e400",
            "-1e400",
            "\"80\"",
            "true",
            "null",
            "[1.0, 2.0]",
            "{}",
            "[]",
            "\"NaN\"",
            "nan",
            "0x10",
            "1e",
            "--1",
            "+1",
        ];
        choices[rng.random_range(0..choices.len())].to_string()
    };
    match rng.random_range(0..14) {
        // Not JSON at all: random printable garbage, or truncated JSON.
        0 => Bad::Text((0..rng.random_range(1..80)).map(|_| rng.random_range(0x20u8..0x7f) as char).collect()),
        1 => {
            let full = format!("{{\"type\":\"command\",\"kappa\":{},\"seq\":3}}", num(rng));
            let cut = rng.random_range(1..full.len() - 1);
            Bad::Text(full[..cut].to_string())
        }
        // NaN, Infinity, 1e400 and wrong types in kappa.
        2 => Bad::Text(format!("{{\"type\":\"command\",\"kappa\":{},\"eps\":0.1,\"seq\":1}}", bad_value(rng))),
        // ... and in eps (null is the default, so it is not among them).
        3 => {
            let v = bad_value(rng);
            let v = if v == "null" { "\"0.1\"".to_string() } else { v };
            Bad::Text(format!("{{\"type\":\"command\",\"kappa\":{},\"eps\":{v}}}", num(rng)))
        }
        // Bad seq.
        4 => {
            let seqs = ["-1", "1.5", "\"7\"", "true", "[1]", "1e400", "18446744073709551616", "null"];
            Bad::Text(format!(
                "{{\"type\":\"command\",\"kappa\":{},\"seq\":{}}}",
                num(rng),
                seqs[rng.random_range(0..seqs.len())]
            ))
        }
        // Missing kappa, unknown fields.
        5 => Bad::Text(format!("{{\"type\":\"command\",\"eps\":0.1,\"seq\":{}}}", rng.random_range(0..100))),
        6 => Bad::Text(format!("{{\"type\":\"command\",\"kappa\":{},\"speed\":1}}", num(rng))),
        // Unknown, missing or non-string types.
        7 => {
            let name: String = (0..rng.random_range(1..12)).map(|_| rng.random_range(b'a'..=b'z') as char).collect();
            Bad::Text(format!("{{\"type\":\"{name}x\",\"kappa\":1.0}}"))
        }
        8 => {
            let t = ["1", "null", "[\"command\"]", "{\"command\":1}", "true"][rng.random_range(0..5)];
            Bad::Text(format!("{{\"type\":{t},\"kappa\":1.0}}"))
        }
        9 => Bad::Text(format!("{{\"kappa\":{}}}", num(rng))),
        // JSON that is not an object.
        10 => Bad::Text(["[]", "42", "\"command\"", "null", "[{\"type\":\"stop\"}]"][rng.random_range(0..5)].into()),
        // stop / reset / auth with extra or wrong fields.
        11 => Bad::Text(
            [
                "{\"type\":\"stop\",\"now\":true}",
                "{\"type\":\"reset\",\"drive\":2}",
                "{\"type\":\"auth\"}",
                "{\"type\":\"auth\",\"token\":12}",
                "{\"type\":\"auth\",\"token\":\"x\",\"take_over\":\"yes\"}",
                "{\"type\":\"auth\",\"token\":\"x\",\"admin\":true}",
                "{\"type\":\"Command\",\"kappa\":1.0}",
            ][rng.random_range(0..7)]
            .into(),
        ),
        // Spatial kappa on this planar design.
        12 => Bad::Text(format!("{{\"type\":\"command\",\"kappa\":[{},{}]}}", num(rng), num(rng))),
        // Binary frames.
        _ => Bad::Binary((0..rng.random_range(0..200)).map(|_| rng.random()).collect()),
    }
}

#[tokio::test]
async fn a_thousand_bad_messages_reach_nothing() {
    // The rate limit out of the way (a_command_flood_is_rate_limited tests it): every
    // message here is refused by validation.
    let opts = ServerOptions { max_messages_per_s: 1e6, message_burst: 1e6, ..Default::default() };
    let srv = Server::start_with(tendon_teleop::config::Config::default_config(), opts).await;
    let mut rng = StdRng::seed_from_u64(0x7e4d_0417);
    // As operator (who could command, so refusal is the validation's doing) and as observer.
    let mut op = srv.operator().await;
    let (mut obs, _) = srv.ws(Some(GOOD_ORIGIN)).await;
    let mut codes = std::collections::BTreeMap::<String, usize>::new();
    let mut total = 0;
    // A stop is never refused for an unknown field: the operator's stops with one hold the
    // controller (and say the field was ignored).
    let mut stops = 0;
    let is_stop = |b: &Bad| matches!(b, Bad::Text(t) if t.starts_with("{\"type\":\"stop\","));
    for i in 0..1200 {
        let ws = if i % 6 == 5 { &mut obs } else { &mut op };
        let m = bad_message(&mut rng);
        stops += usize::from(i % 6 != 5 && is_stop(&m));
        match m {
            Bad::Text(t) => ws.send(Message::text(t)).await.unwrap(),
            Bad::Binary(b) => ws.send(Message::binary(b)).await.unwrap(),
        }
        let e = next_non_telemetry(ws).await.expect("the connection stays open");
        assert_eq!(e["type"], "error", "{e}");
        let code = e["code"].as_str().unwrap().to_string();
        // The observer's messages that parse as a command, stop or reset get not_operator first.
        assert!(matches!(code.as_str(), "bad_request" | "not_operator"), "{e}");
        assert!(e["message"].as_str().is_some_and(|m| !m.is_empty()), "{e}");
        *codes.entry(code).or_default() += 1;
        total += 1;
    }
    // A flood: 400 bad messages without waiting, then 400 errors.
    for _ in 0..400 {
        let m = bad_message(&mut rng);
        stops += usize::from(is_stop(&m));
        if let Bad::Text(t) = m {
            op.send(Message::text(t)).await.unwrap();
        } else {
            op.send(Message::binary(vec![0xff; 8])).await.unwrap();
        }
    }
    for _ in 0..400 {
        let e = next_non_telemetry(&mut op).await.expect("open");
        assert_eq!(e["type"], "error");
        *codes.entry(e["code"].as_str().unwrap().to_string()).or_default() += 1;
        total += 1;
    }
    assert!(total >= 1600);
    assert!(codes["bad_request"] > 1400, "{codes:?}");
    assert!(!codes.contains_key("rate_limited"), "{codes:?}");
    assert_eq!(srv.fake.command_count(), 0, "a bad message reached the controller");
    assert!(stops > 0);
    assert_eq!(srv.fake.stop_count() as usize, stops);
    assert_eq!(srv.fake.reset_count(), 0);
    // The server, the connection and the lease go on: a good command works.
    send_json(&mut op, &json!({"type": "command", "kappa": 30.0, "eps": 0.05, "seq": 99})).await;
    telemetry_where(&mut op, |v| v["seq"] == 99).await;
    assert_eq!(srv.fake.command_count(), 1);
    assert!(srv.http("GET", "/healthz", &[], "").await.body == "ok");
    srv.stop().await;
}

#[tokio::test]
async fn frames_over_64_kib_close_with_1009() {
    let srv = Server::start().await;
    let mut rng = StdRng::seed_from_u64(9);
    for (i, size) in [65 * 1024, 64 * 1024 + 1, 100_000, 500_000, 1 << 20, 3 << 20].into_iter().enumerate() {
        let mut ws = srv.operator().await;
        let msg = if i % 2 == 0 {
            // A command padded with whitespace: valid JSON, but too big.
            let mut s = String::from("{\"type\":\"command\",\"kappa\":10.0,\"seq\":1");
            s.push_str(&" ".repeat(size - s.len() - 1));
            s.push('}');
            Message::text(s)
        } else {
            Message::binary((0..size).map(|_| rng.random::<u8>()).collect::<Vec<u8>>())
        };
        let sent = ws.send(msg).await;
        // Up to the 1 MiB transport limit the whole message is read and the close is clean;
        // above it the server may reset the socket after its close frame.
        let seen = loop {
            match next_event(&mut ws).await {
                Seen::Json(v) if v["type"] == "telemetry" => continue,
                other => break other,
            }
        };
        match (sent, seen) {
            (Ok(()), Seen::Close(code)) => assert_eq!(code, Some(1009), "size {size}"),
            (_, Seen::Gone(e)) if size > 1 << 20 => eprintln!("size {size}: connection reset ({e})"),
            (_, other) => panic!("size {size}: expected close 1009, got {other:?}"),
        }
        // After a clean close the stream ends.
        if size <= 1 << 20 {
            let end = tokio::time::timeout(Duration::from_secs(5), ws.next()).await.unwrap();
            assert!(matches!(end, None | Some(Err(_))), "{end:?}");
        }
    }
    // Exactly 64 KiB is accepted (and here, being no valid message, refused politely).
    let mut ws = srv.operator().await;
    ws.send(Message::text(format!("\"{}\"", "x".repeat(64 * 1024 - 2)))).await.unwrap();
    assert_eq!(next_non_telemetry(&mut ws).await.unwrap()["code"], "bad_request");
    assert_eq!(srv.fake.command_count(), 0);
    send_json(&mut ws, &json!({"type": "command", "kappa": 10.0, "seq": 2})).await;
    telemetry_where(&mut ws, |v| v["seq"] == 2).await;
    srv.stop().await;
}

#[tokio::test]
async fn a_command_flood_is_rate_limited() {
    let opts = ServerOptions { max_messages_per_s: 2000.0, message_burst: 200.0, ..Default::default() };
    let srv = Server::start_with(tendon_teleop::config::Config::default_config(), opts).await;
    let ws = srv.operator().await;
    let (mut tx, mut rx) = ws.split();
    const N: u64 = 20_000;
    let t0 = tokio::time::Instant::now();
    let writer = tokio::spawn(async move {
        for seq in 0..N {
            let m = json!({"type": "command", "kappa": (seq % 100) as f64, "seq": seq});
            tx.send(Message::text(m.to_string())).await.unwrap();
        }
        tx
    });
    let mut limited = 0u64;
    while limited + srv.fake.command_count() as u64 != N {
        match tokio::time::timeout(Duration::from_secs(10), rx.next()).await.unwrap() {
            Some(Ok(Message::Text(t))) => {
                let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
                if v["type"] == "error" {
                    assert_eq!(v["code"], "rate_limited", "{v}");
                    limited += 1;
                }
            }
            Some(Ok(_)) => {}
            other => panic!("connection ended: {other:?}"),
        }
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let accepted = srv.fake.command_count() as f64;
    // A token bucket: at most the burst plus the rate over the elapsed time.
    assert!(accepted <= 200.0 + 2000.0 * elapsed + 1.0, "{accepted} accepted in {elapsed:.3} s");
    assert!(accepted >= 200.0, "the burst is accepted: {accepted}");
    assert!(limited > 0, "a flood of {N} in {elapsed:.3} s was not limited");
    let _tx = writer.await.unwrap();
    // Afterwards, at a normal pace, commands go through again.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let before = srv.fake.command_count();
    let mut ws = _tx.reunite(rx).unwrap();
    send_json(&mut ws, &json!({"type": "command", "kappa": 5.0, "seq": N + 1})).await;
    telemetry_where(&mut ws, |v| v["seq"] == N + 1).await;
    assert_eq!(srv.fake.command_count(), before + 1);
    assert_eq!(srv.fake.state(), "running");
    srv.stop().await;
}

#[tokio::test]
async fn duplicate_keys_and_numbers_past_the_physical_bounds_are_refused_everywhere() {
    let srv = Server::start().await;
    let mut op = srv.operator().await;
    // serde_json keeps the last "type": this stop used to move the catheter to kappa 40.
    for (msg, needle) in [
        (r#"{"type":"stop","type":"command","kappa":40}"#, "duplicate field \"type\""),
        (r#"{"type":"command","kappa":40,"kappa":10}"#, "duplicate field \"kappa\""),
        (r#"{"type":"auth","token":"x","token":"y"}"#, "duplicate field \"token\""),
        // Finite but past |kappa| <= 1e6 1/m (1e307 used to quick-stop every drive), and eps
        // outside [-1, 1) (1 = zero length; 1.6 used to straighten the section).
        (r#"{"type":"command","kappa":1e307}"#, "kappa must be between"),
        (r#"{"type":"command","kappa":50,"eps":1.6}"#, "eps must be"),
    ] {
        send_text(&mut op, msg).await;
        let e = next_non_telemetry(&mut op).await.expect("the connection stays open");
        assert_eq!(e["code"], "bad_request", "{msg}: {e}");
        assert!(e["message"].as_str().unwrap().contains(needle), "{msg}: {e}");
    }
    assert_eq!((srv.fake.command_count(), srv.fake.stop_count()), (0, 0), "nothing reached the controller");
    // POST /api/solve: 400 for a repeated key, 422 naming the field for a bound.
    let json = ("Content-Type", "application/json");
    for (body, status, needle) in [
        (r#"{"kappa":40,"eps":0.1,"eps":0.2}"#, 400, "duplicate field \"eps\""),
        (r#"{"kappa":-1e307}"#, 422, "kappa must be between"),
        (r#"{"kappa":50,"eps":4.3e14}"#, 422, "eps must be"),
    ] {
        let r = srv.http("POST", "/api/solve", &[json], body).await;
        assert_eq!(r.status, status, "{body}: {}", r.body);
        assert!(r.json()["error"].as_str().unwrap().contains(needle), "{body}: {}", r.body);
    }
    srv.stop().await;
}
