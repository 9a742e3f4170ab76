//! `/ws` with real clients: hello and telemetry rate, the operator's
//! command path against `POST /api/solve`, the token and the lease, the Origin check,
//! the deadman, and graceful shutdown.

use crate::common::*;
use crate::support::*;
use serde_json::json;
use std::time::Duration;
use tendon_teleop::server::ControlPort;

#[tokio::test]
async fn observer_gets_hello_then_telemetry_at_telemetry_hz() {
    let srv = Server::start().await;
    // A client that never reads must not slow the others.
    let _stalled = connect(&srv.ws_url(), None).await.unwrap();
    let (mut ws, hello) = srv.ws(Some(GOOD_ORIGIN)).await;
    assert_eq!(
        hello,
        json!({"type": "hello", "role": "observer", "tendons": ["extensor", "centre", "flexor"],
               "rate_hz": 1000, "telemetry_hz": 30, "spatial": false})
    );
    // Count telemetry over 2 s: 30 Hz (config/default.toml) -> 60 frames, within 20 %.
    let first = telemetry_where(&mut ws, |_| true).await;
    let start = tokio::time::Instant::now();
    let mut n = 0;
    let mut last_t = first["t"].as_f64().unwrap();
    while start.elapsed() < Duration::from_secs(2) {
        let v = telemetry_where(&mut ws, |_| true).await;
        let t = v["t"].as_f64().unwrap();
        assert!(t >= last_t, "telemetry time goes forward");
        last_t = t;
        n += 1;
    }
    let rate = n as f64 / start.elapsed().as_secs_f64();
    assert!((24.0..=36.0).contains(&rate), "telemetry at {rate:.1} Hz, expected 30 +- 20 %");
    // The documented telemetry shape (docs/src/api.md).
    for key in [
        "t",
        "seq",
        "state",
        "q_des",
        "q",
        "clipped",
        "tensions",
        "displacements",
        "counts_cmd",
        "counts_actual",
        "measured",
        "faults",
        "loop",
    ] {
        assert!(first.get(key).is_some(), "telemetry lacks {key}: {first}");
    }
    assert_eq!(first["state"], "holding");
    assert_eq!(first["tensions"].as_array().unwrap().len(), 3);
    srv.stop().await;
}

#[tokio::test]
async fn operator_commands_and_telemetry_tensions_equal_solve() {
    let srv = Server::start().await;
    let mut op = srv.operator().await;
    send_json(&mut op, &json!({"type": "command", "kappa": 80.0, "eps": 0.1, "seq": 17})).await;
    let tel = telemetry_where(&mut op, |v| v["seq"] == 17).await;
    assert_eq!(tel["state"], "running");
    let solved =
        srv.http("POST", "/api/solve", &[("Content-Type", "application/json")], r#"{"kappa": 80.0, "eps": 0.1}"#).await;
    assert_eq!(solved.status, 200, "{}", solved.body);
    let solved = solved.json();
    let (a, b) = (floats(&tel["tensions"]), floats(&solved["tensions"]));
    assert_eq!(a.len(), 3);
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-12, "telemetry {a:?} vs solve {b:?}");
    }
    // Fig. 12(b) at kappa = 80, eps = 0.1: extensor 0, centre 2 N, flexor 8 N.
    assert!(b[0].abs() < 1e-12 && (b[1] - 2.0).abs() < 1e-12 && (b[2] - 8.0).abs() < 1e-12, "{b:?}");
    assert_eq!(tel["q"], solved["q"]);
    assert_eq!(tel["counts_cmd"], solved["counts"]);
    let cmds = srv.fake.commands();
    assert_eq!(cmds.len(), 1);
    assert_eq!((cmds[0].section(0).kappa, cmds[0].section(0).eps, cmds[0].seq), ([80.0, 0.0], Some(0.1), 17));

    // stop holds; /api/state is the latest telemetry.
    send_json(&mut op, &json!({"type": "stop"})).await;
    assert!(eventually(Duration::from_secs(5), || srv.fake.stop_count() == 1).await);
    let st = srv.http("GET", "/api/state", &[], "").await.json();
    assert_eq!(st["type"], "telemetry");
    assert_eq!(st["state"], "holding");
    assert_eq!(st["seq"], 17);
    // A fault holds until the operator's reset.
    srv.fake.inject_fault("emcy", 2, 0x8611);
    let fault = telemetry_where(&mut op, |v| v["state"] == "fault").await["faults"][0].clone();
    assert_eq!(
        fault,
        json!({"name": "emcy", "node": 2, "tendon": "centre", "code": 0x8611, "seq": 17,
               "message": "node 2: emcy (injected by the test double)"})
    );
    send_json(&mut op, &json!({"type": "reset"})).await;
    telemetry_where(&mut op, |v| v["state"] == "holding").await;
    assert_eq!(srv.fake.reset_count(), 1);
    srv.stop().await;
}

#[tokio::test]
async fn the_token_and_the_lease() {
    let srv = Server::start().await;
    // Wrong token: still an observer, and its commands are refused.
    let (mut obs, _) = srv.ws(Some(GOOD_ORIGIN)).await;
    send_json(&mut obs, &json!({"type": "auth", "token": "guess", "take_over": false})).await;
    assert_eq!(next_non_telemetry(&mut obs).await.unwrap(), json!({"type": "auth", "ok": false, "role": "observer"}));
    assert_eq!(next_non_telemetry(&mut obs).await.unwrap()["code"], "bad_token");
    for m in [json!({"type": "command", "kappa": 10.0, "seq": 1}), json!({"type": "stop"}), json!({"type": "reset"})] {
        send_json(&mut obs, &m).await;
        let e = next_non_telemetry(&mut obs).await.unwrap();
        assert_eq!((e["type"].as_str(), e["code"].as_str()), (Some("error"), Some("not_operator")), "{e}");
    }
    // A second operator gets lease_held ...
    let mut first = srv.operator().await;
    let (mut second, _) = srv.ws(None).await;
    send_json(&mut second, &json!({"type": "auth", "token": TOKEN, "take_over": false})).await;
    assert_eq!(next_non_telemetry(&mut second).await.unwrap()["ok"], false);
    assert_eq!(next_non_telemetry(&mut second).await.unwrap()["code"], "lease_held");
    send_json(&mut second, &json!({"type": "command", "kappa": 10.0})).await;
    assert_eq!(next_non_telemetry(&mut second).await.unwrap()["code"], "not_operator");
    // ... unless it takes over; the first is told and becomes an observer.
    send_json(&mut second, &json!({"type": "auth", "token": TOKEN, "take_over": true})).await;
    let ok = next_non_telemetry(&mut second).await.unwrap();
    assert_eq!((ok["ok"].as_bool(), ok["role"].as_str()), (Some(true), Some("operator")));
    let lost = next_non_telemetry(&mut first).await.unwrap();
    assert_eq!(lost["type"], "lease_lost");
    send_json(&mut first, &json!({"type": "command", "kappa": 10.0, "seq": 5})).await;
    assert_eq!(next_non_telemetry(&mut first).await.unwrap()["code"], "not_operator");
    send_json(&mut second, &json!({"type": "command", "kappa": 20.0, "seq": 6})).await;
    telemetry_where(&mut second, |v| v["seq"] == 6).await;
    let cmds = srv.fake.commands();
    assert_eq!(cmds.iter().map(|c| c.seq).collect::<Vec<_>>(), vec![6], "only the lease holder's command");
    // Taking over holds the controller first.
    assert_eq!(srv.fake.stop_count(), 1);
    srv.stop().await;
}

#[tokio::test]
async fn anyone_with_the_token_can_stop_without_the_lease() {
    let srv = Server::start().await;
    let mut op = srv.operator().await;
    send_json(&mut op, &json!({"type": "command", "kappa": 50.0, "seq": 1})).await;
    assert!(eventually(Duration::from_secs(5), || srv.fake.state() == "running").await);
    let (mut obs, _) = srv.ws(Some(GOOD_ORIGIN)).await;
    // Without a token an observer's stop is still refused ...
    send_json(&mut obs, &json!({"type": "stop"})).await;
    assert_eq!(next_non_telemetry(&mut obs).await.unwrap()["code"], "not_operator");
    // ... a wrong token is bad_token and stops nothing ...
    send_json(&mut obs, &json!({"type": "stop", "token": "guess"})).await;
    assert_eq!(next_non_telemetry(&mut obs).await.unwrap()["code"], "bad_token");
    send_json(&mut obs, &json!({"type": "stop", "token": 7})).await;
    assert_eq!(next_non_telemetry(&mut obs).await.unwrap()["code"], "bad_request");
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(srv.fake.stop_count(), 0);
    assert_eq!(srv.fake.state(), "running");
    // ... and the right token holds the controller, is answered and counted.
    send_json(&mut obs, &json!({"type": "stop", "token": TOKEN})).await;
    assert_eq!(next_non_telemetry(&mut obs).await.unwrap(), json!({"type": "stopped", "by": "token"}));
    assert_eq!(srv.fake.stop_count(), 1);
    telemetry_where(&mut obs, |v| v["state"] == "holding").await;
    let metrics = srv.http("GET", "/metrics", &[], "").await.body;
    assert!(metrics.contains("tendon_teleop_ws_token_stops_total 1\n"), "{metrics}");
    // The stop took no lease: the observer still cannot command, the operator still can.
    send_json(&mut obs, &json!({"type": "command", "kappa": 10.0, "seq": 2})).await;
    assert_eq!(next_non_telemetry(&mut obs).await.unwrap()["code"], "not_operator");
    // The operator's command stream does not undo the stop: refused until it acknowledges.
    send_json(&mut op, &json!({"type": "command", "kappa": 50.0, "seq": 2})).await;
    assert_eq!(next_non_telemetry(&mut op).await.unwrap()["code"], "stopped");
    assert_eq!(srv.fake.command_count(), 1);
    send_json(&mut op, &json!({"type": "stop"})).await;
    send_json(&mut op, &json!({"type": "command", "kappa": 20.0, "seq": 3})).await;
    telemetry_where(&mut op, |v| v["seq"] == 3 && v["state"] == "running").await;
    // Wrong tokens on stop count with auth's and back the address off (after 5); a wrong
    // stop token from a backed-off address closes the connection (1008): one guess each.
    let mut refused = 0;
    let closed = 'guessing: loop {
        send_json(&mut obs, &json!({"type": "stop", "token": "guess"})).await;
        loop {
            match next_event(&mut obs).await {
                Seen::Json(v) if v["code"] == "bad_token" => {
                    refused += 1;
                    break;
                }
                Seen::Json(_) => continue,
                other => break 'guessing other,
            }
        }
    };
    assert!(matches!(closed, Seen::Close(Some(1008))), "{closed:?}");
    assert!(refused <= 20, "{refused} wrong stop tokens answered before the close");
    assert_eq!(srv.fake.stop_count(), 2, "the token stop and the operator's acknowledgement");
    srv.stop().await;
}

#[tokio::test]
async fn origin_check() {
    let srv = Server::start().await;
    for origin in ["http://evil.example", "http://127.0.0.1:8081", "null"] {
        match connect(&srv.ws_url(), Some(origin)).await {
            Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 403, "{origin}"),
            Err(e) => panic!("{origin}: expected HTTP 403, got {e}"),
            Ok(_) => panic!("{origin}: a foreign origin was upgraded"),
        }
    }
    // Both allowed origins and no Origin at all (non-browser clients) connect.
    for origin in [Some("http://127.0.0.1:8080"), Some("http://localhost:8080"), None] {
        let mut ws = connect(&srv.ws_url(), origin).await.unwrap();
        assert_eq!(next_non_telemetry(&mut ws).await.unwrap()["type"], "hello");
    }
    assert!(srv.fake.command_count() == 0);
    srv.stop().await;
}

#[tokio::test]
async fn deadman_operator_disconnect_holds() {
    let srv = Server::start().await;
    let mut op = srv.operator().await;
    send_json(&mut op, &json!({"type": "command", "kappa": 50.0, "seq": 1})).await;
    assert!(eventually(Duration::from_secs(5), || srv.fake.state() == "running").await);
    assert_eq!(srv.fake.stop_count(), 0);
    drop(op); // TCP gone, no close frame: the harshest disconnect
    let t0 = std::time::Instant::now();
    assert!(eventually(Duration::from_secs(2), || srv.fake.stop_count() == 1).await, "no stop after disconnect");
    assert!(t0.elapsed() < Duration::from_secs(1), "stop took {:?}", t0.elapsed());
    assert_eq!(srv.fake.state(), "holding");
    // The lease is free again.
    let mut again = srv.operator().await;
    // An operator who closes cleanly also holds the controller.
    again.close(None).await.unwrap();
    assert!(eventually(Duration::from_secs(2), || srv.fake.stop_count() == 2).await);
    // An observer leaving changes nothing.
    let (obs, _) = srv.ws(None).await;
    drop(obs);
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(srv.fake.stop_count(), 2);
    srv.stop().await;
}

#[tokio::test]
async fn graceful_shutdown_holds_and_closes_sockets() {
    let srv = Server::start().await;
    let (mut ws, _) = srv.ws(None).await;
    let fake = srv.fake.clone();
    let stops = fake.stop_count();
    let closer = tokio::spawn(async move {
        loop {
            match next_event(&mut ws).await {
                Seen::Json(_) => continue,
                other => return other,
            }
        }
    });
    srv.stop().await;
    match closer.await.unwrap() {
        Seen::Close(code) => assert_eq!(code, Some(1001)),
        other => panic!("expected a close frame with 1001, got {other:?}"),
    }
    assert_eq!(fake.stop_count(), stops + 1);
}

#[tokio::test]
async fn a_silent_connection_is_closed_and_releases_the_lease() {
    let opts = tendon_teleop::server::ServerOptions { idle_timeout: Duration::from_millis(600), ..Default::default() };
    let srv = Server::start_with(tendon_teleop::config::Config::default_config(), opts).await;
    // An operator that keeps reading (so it answers the server's pings) but sends nothing
    // keeps the lease past the idle timeout: watching is not a fault.
    let mut watcher = srv.operator().await;
    let t0 = tokio::time::Instant::now();
    while t0.elapsed() < Duration::from_millis(1500) {
        telemetry_where(&mut watcher, |_| true).await;
    }
    assert!(srv.state.counters().ws_clients.load(std::sync::atomic::Ordering::Relaxed) == 1);
    assert_eq!(srv.fake.stop_count(), 0);
    drop(watcher);
    assert!(eventually(Duration::from_secs(2), || srv.fake.stop_count() == 1).await);
    // An operator whose client hangs (reads nothing, answers no ping) is closed after the
    // idle timeout; the lease is released and the controller holds.
    let hung = srv.operator().await;
    assert!(eventually(Duration::from_secs(5), || srv.fake.stop_count() == 2).await, "hung operator not dropped");
    let mut next = srv.operator().await; // the lease is free
    send_json(&mut next, &json!({"type": "command", "kappa": 1.0, "seq": 4})).await;
    telemetry_where(&mut next, |v| v["seq"] == 4).await;
    drop(hung);
    srv.stop().await;
}

/// The room's STOP (a console with the token, not the lease) while another client at the
/// same address floods wrong tokens: every stop is compared and honoured at once, none is
/// counted as a failure, the console is never closed, and what is refused says truly why.
#[tokio::test]
async fn a_right_stop_token_is_honoured_while_the_address_is_backed_off() {
    let srv = Server::start().await;
    let mut op = srv.operator().await;
    let (mut console, _) = srv.ws(None).await;
    let (mut attacker, _) = srv.ws(None).await;
    let mut stops = 0;
    for round in 0..30 {
        send_json(&mut op, &json!({"type": "stop"})).await; // acknowledge the last token stop
        send_json(&mut op, &json!({"type": "command", "kappa": 50.0, "seq": round + 1})).await;
        assert!(eventually(Duration::from_secs(5), || srv.fake.state() == "running").await);
        // A volley of wrong tokens from the same address (127.0.0.1) ...
        for _ in 0..4 {
            send_json(&mut attacker, &json!({"type": "auth", "token": "guess-guess-guess"})).await;
            let (_, e) =
                (next_non_telemetry(&mut attacker).await.unwrap(), next_non_telemetry(&mut attacker).await.unwrap());
            assert!(e["code"] == "bad_token" || e["code"] == "rate_limited", "{e}");
        }
        // ... and the console's STOP with the right token holds at once.
        send_json(&mut console, &json!({"type": "stop", "token": TOKEN})).await;
        assert_eq!(
            next_non_telemetry(&mut console).await.unwrap(),
            json!({"type": "stopped", "by": "token"}),
            "round {round}"
        );
        stops += 1;
        assert_eq!(srv.fake.state(), "holding", "round {round}");
    }
    // 30 stops, all honoured; the operator's 30 acknowledgements are stops too.
    assert_eq!(srv.fake.stop_count(), 2 * stops);
    // The address is backed off now: a fresh console's auth with the right token is
    // refused unchecked, and told it was another client's wrong tokens.
    let (mut fresh, _) = srv.ws(None).await;
    send_json(&mut fresh, &json!({"type": "auth", "token": TOKEN, "take_over": true})).await;
    assert_eq!(next_non_telemetry(&mut fresh).await.unwrap()["ok"], false);
    let e = next_non_telemetry(&mut fresh).await.unwrap();
    assert_eq!(e["code"], "rate_limited", "{e}");
    assert!(e["message"].as_str().unwrap().starts_with("another client at this address sent wrong tokens"), "{e}");
    // Such refusals do not count against the connection: 40 of them and it stays open ...
    for _ in 0..40 {
        send_json(&mut fresh, &json!({"type": "auth", "token": TOKEN})).await;
        next_non_telemetry(&mut fresh).await.unwrap();
        assert_eq!(next_non_telemetry(&mut fresh).await.unwrap()["code"], "rate_limited");
    }
    send_json(&mut fresh, &json!({"type": "stop", "token": TOKEN})).await;
    assert_eq!(next_non_telemetry(&mut fresh).await.unwrap(), json!({"type": "stopped", "by": "token"}));
    // ... while one wrong stop token from the backed-off address closes it (one guess).
    send_json(&mut fresh, &json!({"type": "stop", "token": "guess-guess-guess"})).await;
    assert_eq!(next_non_telemetry(&mut fresh).await.unwrap()["code"], "bad_token");
    let closed = loop {
        match next_event(&mut fresh).await {
            Seen::Json(_) => continue,
            other => break other,
        }
    };
    assert!(matches!(closed, Seen::Close(Some(1008))), "{closed:?}");
    // The console that only ever sent right tokens is still open and still stops.
    send_json(&mut console, &json!({"type": "stop", "token": TOKEN})).await;
    assert_eq!(next_non_telemetry(&mut console).await.unwrap(), json!({"type": "stopped", "by": "token"}));
    srv.stop().await;
}

/// Stop, reset and clutch never wait behind (or drop with) a burst of commands.
#[tokio::test]
async fn a_stop_after_a_burst_of_commands_is_never_dropped() {
    use futures_util::SinkExt;
    use tokio_tungstenite::tungstenite::Message;
    let srv = Server::start().await;
    let mut op = srv.operator().await;
    for (burst, last, what) in [
        (1000u64, json!({"type": "stop"}), "stop"),
        (1000, json!({"type": "reset"}), "reset"),
        (3000, json!({"type": "stop", "token": TOKEN}), "stop with the token"),
    ] {
        let (stops, resets) = (srv.fake.stop_count(), srv.fake.reset_count());
        for i in 0..burst {
            let c = json!({"type": "command", "kappa": 10.0 + (i % 50) as f64, "seq": i + 1});
            op.feed(Message::text(c.to_string())).await.unwrap();
        }
        op.feed(Message::text(last.to_string())).await.unwrap();
        op.flush().await.unwrap();
        let want = |s: &Server| match what {
            "reset" => s.fake.reset_count() == resets + 1,
            _ => s.fake.stop_count() == stops + 1,
        };
        assert!(
            eventually(Duration::from_secs(20), || want(&srv)).await,
            "the {what} after {burst} commands was dropped"
        );
        // Many commands over the rate were refused; the last message was not.
        let mut limited = 0;
        while let Ok(Some(v)) = tokio::time::timeout(Duration::from_millis(300), next_non_telemetry(&mut op)).await {
            assert!(v["code"] == "rate_limited" || v["type"] == "stopped", "{v}");
            limited += u64::from(v["code"] == "rate_limited");
        }
        assert!(limited > 0 && limited < burst, "{limited} rate_limited of {burst}");
        if what != "reset" {
            assert_eq!(srv.fake.state(), "holding", "{what}");
        }
        tokio::time::sleep(Duration::from_millis(200)).await; // the buckets refill
    }
    srv.stop().await;
}
