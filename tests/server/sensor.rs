//! The WebSocket sensor role: a shape tracker authenticates with `"role": "sensor"` and the
//! trackers' own credential (never the operator's), one session at a time, and sends `{"type": "sensor", "q": {...}, "t": ...}`; the samples reach the real controller
//! (on the virtual bus) and its gate, and show in telemetry's `sensor`, while an operator
//! keeps its lease. Bad samples, samples from the wrong connection, commands from the
//! sensor, silence, the rate limit and wrong tokens.
//!
//! The controller here is started without the simulated catheter's measurements, so the
//! simulated shape sensor does not feed the gate: every sample it sees is the test's.
//! No wall-clock timing is asserted; conditions are waited for with generous deadlines.

use crate::common::*;
use crate::support::*;
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tendon_teleop::config::Config;
use tendon_teleop::control::{Controller, StartOptions};
use tendon_teleop::server::{self, AppState, ControlPort, LiveControl, ServerOptions, Token};
use tendon_teleop::sim::{VirtualRig, virtual_rig};

/// A server in front of the real controller on the virtual rig.
struct LiveServer {
    addr: SocketAddr,
    live: Arc<LiveControl>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
    _rig: VirtualRig,
}

impl LiveServer {
    /// The default design, with a slow plausible rate for the gate (100 1/m per s: a
    /// 500 1/m jump is implausible for 5 s, however the test machine schedules the loop).
    async fn start() -> LiveServer {
        let mut cfg = Config::default_config();
        cfg.controller.sensor_max_rate = [100.0, 1.0];
        LiveServer::start_with(cfg).await
    }

    async fn start_with(mut cfg: Config) -> LiveServer {
        cfg.server.telemetry_hz = cfg.server.telemetry_hz.max(50);
        cfg.validate().expect("the test configuration is valid");
        let (bus, mut rig) = virtual_rig(&cfg, None).unwrap();
        // No `measured` reader: the simulated shape sensor stays out of the gate.
        let ctl = Controller::start(&cfg, bus, StartOptions { plant: rig.plant(), ..Default::default() }).unwrap();
        let live = Arc::new(LiveControl::new(ctl, &cfg));
        let state =
            AppState::with_options(cfg, live.clone(), Token::new(TOKEN), with_sensor_token(ServerOptions::default()));
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(server::serve(listener, state, async move {
            let _ = rx.await;
        }));
        let srv = LiveServer { addr, live, shutdown: Some(tx), task, _rig: rig };
        assert!(
            eventually(Duration::from_secs(20), || srv.live.state() == "holding").await,
            "the drives never enabled: {}",
            srv.live.telemetry_json()
        );
        srv
    }

    async fn ws(&self) -> Ws {
        let mut ws = connect(&format!("ws://{}/ws", self.addr), None).await.expect("WebSocket connects");
        assert_eq!(next_non_telemetry(&mut ws).await.unwrap()["type"], "hello");
        ws
    }

    async fn operator(&self) -> Ws {
        let mut ws = self.ws().await;
        send_json(&mut ws, &json!({"type": "auth", "token": TOKEN})).await;
        assert_eq!(next_non_telemetry(&mut ws).await.unwrap(), json!({"type": "auth", "ok": true, "role": "operator"}));
        ws
    }

    async fn sensor(&self) -> Ws {
        let mut ws = self.ws().await;
        send_json(&mut ws, &json!({"type": "auth", "token": SENSOR_TOKEN, "role": "sensor"})).await;
        assert_eq!(next_non_telemetry(&mut ws).await.unwrap(), json!({"type": "auth", "ok": true, "role": "sensor"}));
        ws
    }

    async fn metrics(&self) -> String {
        http(self.addr, "GET", "/metrics", &[], "").await.body
    }

    async fn stop(mut self) {
        let _ = self.shutdown.take().unwrap().send(());
        tokio::time::timeout(Duration::from_secs(10), &mut self.task).await.unwrap().unwrap().unwrap();
        self.live.shutdown();
    }
}

/// A one-section planar sample.
fn sample(kappa: f64, eps: f64, t: f64) -> Value {
    json!({"type": "sensor", "q": {"kappa": kappa, "eps": eps}, "t": t})
}

/// The value of a `/metrics` line.
fn metric(text: &str, name: &str) -> u64 {
    let line = text.lines().find(|l| l.starts_with(&format!("tendon_teleop_{name} "))).unwrap_or_else(|| {
        panic!("no {name} in /metrics: {text}");
    });
    line.rsplit(' ').next().unwrap().parse().unwrap()
}

fn accepted(v: &Value) -> u64 {
    v["sensor"]["accepted"].as_u64().unwrap()
}

fn rejected(v: &Value) -> u64 {
    v["sensor"]["rejected"].as_u64().unwrap()
}

const LONG: Duration = Duration::from_secs(30);

#[tokio::test]
async fn a_sensor_feeds_telemetry_while_the_operator_keeps_the_lease() {
    let srv = LiveServer::start().await;
    let mut op = srv.operator().await;
    let before = telemetry_where(&mut op, |_| true).await;
    assert_eq!(
        before["sensor"],
        json!({"state": "none", "source": null, "q": null, "accepted": 0, "rejected": 0, "at_limit": false, "address": null})
    );
    // The sensor authenticates beside the operator; `take_over: false` is accepted.
    let mut sensor = srv.ws().await;
    send_json(&mut sensor, &json!({"type": "auth", "token": SENSOR_TOKEN, "role": "sensor", "take_over": false})).await;
    assert_eq!(next_non_telemetry(&mut sensor).await.unwrap(), json!({"type": "auth", "ok": true, "role": "sensor"}));
    // The operator still holds the lease: its command runs.
    send_json(&mut op, &json!({"type": "command", "kappa": 20.0, "eps": 0.01, "seq": 7})).await;
    telemetry_until(&mut op, "the operator's command taken", LONG, |v| {
        v["q_des"] == json!({"kappa": 20.0, "eps": 0.01})
    })
    .await;
    // A short ramp of samples, about 20 ms apart, 0.05 1/m each: within the gate's rate
    // (100 1/m per s over at least 1 ms) even if the controller sees two at once.
    let mut last = (0.0, 0.0);
    for i in 0..10 {
        let (kappa, eps) = (10.0 + 0.05 * f64::from(i), 0.01);
        send_json(&mut sensor, &sample(kappa, eps, 1.0 + 0.02 * f64::from(i))).await;
        last = (kappa, eps);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let tel = telemetry_until(&mut op, "the last sample in telemetry", LONG, |v| {
        v["sensor"]["q"] == json!({"kappa": last.0, "eps": last.1})
    })
    .await;
    assert_eq!(tel["sensor"]["source"], "websocket", "{tel}");
    assert_eq!(tel["sensor"]["state"], "live", "{tel}");
    assert!(accepted(&tel) >= 1 && accepted(&tel) <= 10, "{tel}");
    assert_eq!(rejected(&tel), 0, "{tel}");
    let m = srv.metrics().await;
    assert_eq!(metric(&m, "ws_sensor_samples_total"), 10, "{m}");
    assert_eq!(metric(&m, "ws_sensor_rejected_total"), 0, "{m}");
    // The operator's lease survived all of it: another command runs.
    send_json(&mut op, &json!({"type": "command", "kappa": 25.0, "eps": 0.01, "seq": 8})).await;
    telemetry_until(&mut op, "the second command", LONG, |v| v["q_des"] == json!({"kappa": 25.0, "eps": 0.01})).await;
    srv.stop().await;
}

#[tokio::test]
async fn bad_samples_and_wrong_senders_are_refused_and_never_counted() {
    let srv = LiveServer::start().await;
    let mut op = srv.operator().await;
    let mut sensor = srv.sensor().await;
    let mut obs = srv.ws().await;
    let bad = [
        // Wrong shape: spatial kappa for a planar design; the sections form for two.
        r#"{"type":"sensor","q":{"kappa":[1,2],"eps":0.01},"t":1}"#,
        r#"{"type":"sensor","q":{"sections":[{"kappa":1,"eps":0},{"kappa":1,"eps":0}]},"t":1}"#,
        // Not finite (the JSON text itself), out of bounds, no eps.
        r#"{"type":"sensor","q":{"kappa":1e999,"eps":0.01},"t":1}"#,
        r#"{"type":"sensor","q":{"kappa":2e6,"eps":0.01},"t":1}"#,
        r#"{"type":"sensor","q":{"kappa":1},"t":1}"#,
        // Missing t, a bad t, an unknown field, a repeated one.
        r#"{"type":"sensor","q":{"kappa":1,"eps":0.01}}"#,
        r#"{"type":"sensor","q":{"kappa":1,"eps":0.01},"t":-1}"#,
        r#"{"type":"sensor","q":{"kappa":1,"eps":0.01},"t":1,"seq":3}"#,
        r#"{"type":"sensor","q":{"kappa":1,"eps":0.01},"t":1,"t":2}"#,
    ];
    for line in bad {
        send_text(&mut sensor, line).await;
        let e = next_non_telemetry(&mut sensor).await.unwrap();
        assert_eq!((e["type"].as_str(), e["code"].as_str()), (Some("error"), Some("bad_request")), "{line}: {e}");
    }
    // The errors name the field.
    send_text(&mut sensor, r#"{"type":"sensor","q":{"kappa":1,"eps":0.01}}"#).await;
    assert_eq!(next_non_telemetry(&mut sensor).await.unwrap()["message"], "missing field \"t\"");
    send_text(&mut sensor, r#"{"type":"sensor","q":{"kappa":1,"eps":0.01,"x":0},"t":1}"#).await;
    assert_eq!(next_non_telemetry(&mut sensor).await.unwrap()["message"], "unknown field \"q.x\"");
    // A good sample from an observer or from the operator: not_sensor.
    for ws in [&mut obs, &mut op] {
        send_json(ws, &sample(5.0, 0.01, 1.0)).await;
        let e = next_non_telemetry(ws).await.unwrap();
        assert_eq!((e["type"].as_str(), e["code"].as_str()), (Some("error"), Some("not_sensor")), "{e}");
    }
    // The sensor is not the operator: its command, reset, stop (even with the token) and
    // auth are not_operator, and reach nothing.
    for m in [
        json!({"type": "command", "kappa": 30.0, "seq": 99}),
        json!({"type": "reset"}),
        json!({"type": "stop"}),
        json!({"type": "stop", "token": TOKEN}),
        json!({"type": "auth", "token": TOKEN}),
    ] {
        send_json(&mut sensor, &m).await;
        let e = next_non_telemetry(&mut sensor).await.unwrap();
        assert_eq!((e["type"].as_str(), e["code"].as_str()), (Some("error"), Some("not_operator")), "{m}: {e}");
    }
    // Auth's own checks: a role that is neither, take_over with the sensor role, and a
    // sensor auth from the lease holder's connection (which keeps its lease).
    for (from_op, m, want) in [
        (false, json!({"type": "auth", "token": SENSOR_TOKEN, "role": "tracker"}), "\"role\" must be"),
        (false, json!({"type": "auth", "token": SENSOR_TOKEN, "role": "sensor", "take_over": true}), "take_over"),
        (true, json!({"type": "auth", "token": SENSOR_TOKEN, "role": "sensor"}), "holds the operator lease"),
    ] {
        let ws = if from_op { &mut op } else { &mut obs };
        send_json(ws, &m).await;
        let e = next_non_telemetry(ws).await.unwrap();
        assert_eq!(e["code"], "bad_request", "{m}: {e}");
        assert!(e["message"].as_str().unwrap().contains(want), "{m}: {e}");
    }
    send_json(&mut op, &json!({"type": "command", "kappa": 15.0, "eps": 0.01, "seq": 3})).await;
    telemetry_until(&mut op, "the operator's command", LONG, |v| v["q_des"] == json!({"kappa": 15.0, "eps": 0.01}))
        .await;
    // None of it reached the gate: nothing accepted, nothing rejected ...
    let tel = telemetry_where(&mut op, |_| true).await;
    let none = json!({"state": "none", "source": null, "q": null, "accepted": 0, "rejected": 0, "at_limit": false});
    let mut shown = tel["sensor"].clone();
    assert_eq!(shown.as_object_mut().unwrap().remove("address"), Some(json!("127.0.0.1")), "{tel}");
    assert_eq!(shown, none);
    let m = srv.metrics().await;
    assert_eq!(metric(&m, "ws_sensor_samples_total"), 0, "{m}");
    assert_eq!(metric(&m, "ws_sensor_rejected_total"), bad.len() as u64 + 2, "{m}");
    // ... and the connection goes on: a good sample is the first accepted.
    send_json(&mut sensor, &sample(12.0, 0.01, 2.0)).await;
    let tel = telemetry_until(&mut op, "the good sample", LONG, |v| accepted(v) == 1).await;
    assert_eq!(tel["sensor"]["q"], json!({"kappa": 12.0, "eps": 0.01}));
    assert_eq!(rejected(&tel), 0);
    srv.stop().await;
}

#[tokio::test]
async fn an_implausible_jump_is_rejected_by_the_gate() {
    let srv = LiveServer::start().await;
    let (mut obs, mut sensor) = (srv.ws().await, srv.sensor().await);
    send_json(&mut sensor, &sample(10.0, 0.01, 5.0)).await;
    let tel = telemetry_until(&mut obs, "the first sample", LONG, |v| accepted(v) == 1).await;
    assert_eq!(tel["sensor"]["q"], json!({"kappa": 10.0, "eps": 0.01}));
    // 500 1/m away, 10 ms later by the sender's clock: no catheter bends that fast.
    send_json(&mut sensor, &sample(510.0, 0.01, 5.01)).await;
    let tel = telemetry_until(&mut obs, "the jump rejected", LONG, |v| rejected(v) == 1).await;
    assert_eq!(accepted(&tel), 1, "{tel}");
    assert_eq!(tel["sensor"]["q"], json!({"kappa": 10.0, "eps": 0.01}), "the previous sample stays: {tel}");
    assert_eq!(tel["sensor"]["source"], "websocket");
    // The server passed it on (the gate is the controller's, not the parser's).
    assert_eq!(metric(&srv.metrics().await, "ws_sensor_samples_total"), 2);
    srv.stop().await;
}

#[tokio::test]
async fn a_silent_sensor_goes_silent_in_telemetry() {
    let srv = LiveServer::start().await;
    let (mut obs, mut sensor) = (srv.ws().await, srv.sensor().await);
    send_json(&mut sensor, &sample(8.0, 0.01, 0.0)).await;
    telemetry_until(&mut obs, "the sensor live", LONG, |v| v["sensor"]["state"] == "live").await;
    // Nothing more for longer than controller.sensor_timeout_ms (200 ms by default).
    let tel = telemetry_until(&mut obs, "the sensor silent", LONG, |v| v["sensor"]["state"] == "silent").await;
    assert_eq!(tel["sensor"]["q"], json!({"kappa": 8.0, "eps": 0.01}), "the last sample is still shown: {tel}");
    assert_eq!(tel["sensor"]["source"], "websocket");
    // The connection is still a sensor session: a new sample makes it live again.
    send_json(&mut sensor, &sample(8.5, 0.01, 1.0)).await;
    telemetry_until(&mut obs, "the sensor live again", LONG, |v| v["sensor"]["state"] == "live" && accepted(v) == 2)
        .await;
    srv.stop().await;
}

#[tokio::test]
async fn a_wrong_sensor_token_is_a_wrong_operator_token_and_is_backed_off() {
    // Two wrong tokens from one address, then it is backed off (slow refill).
    let slow = ServerOptions { auth_burst: 2.0, auth_per_s: 0.01, ..ServerOptions::default() };
    let srv = Server::start_with(Config::default_config(), with_sensor_token(slow)).await;
    let (mut a, _) = srv.ws(None).await;
    let (mut b, _) = srv.ws(None).await;
    send_json(&mut a, &json!({"type": "auth", "token": "guess-1"})).await;
    let op_reply = (next_non_telemetry(&mut a).await.unwrap(), next_non_telemetry(&mut a).await.unwrap());
    send_json(&mut b, &json!({"type": "auth", "token": "guess-2", "role": "sensor"})).await;
    let sensor_reply = (next_non_telemetry(&mut b).await.unwrap(), next_non_telemetry(&mut b).await.unwrap());
    assert_eq!(op_reply.0, sensor_reply.0, "the same refusal whatever the role");
    assert_eq!(op_reply.1["code"], sensor_reply.1["code"]);
    assert_eq!(sensor_reply.0, json!({"type": "auth", "ok": false, "role": "observer"}));
    assert_eq!(sensor_reply.1["code"], "bad_token");
    // Both counted against the address: now even the right token is refused unchecked,
    // with the sensor role as with the operator's.
    for (role, token) in [("sensor", SENSOR_TOKEN), ("operator", TOKEN)] {
        send_json(&mut b, &json!({"type": "auth", "token": token, "role": role})).await;
        assert_eq!(next_non_telemetry(&mut b).await.unwrap()["ok"], false);
        let e = next_non_telemetry(&mut b).await.unwrap();
        assert_eq!(e["code"], "rate_limited", "{role}");
        // b sent a wrong token itself: the message says so.
        assert!(e["message"].as_str().unwrap().starts_with("too many wrong tokens from this address"), "{e}");
    }
    // Still an observer: its samples are not_sensor.
    send_json(&mut b, &sample(1.0, 0.01, 0.0)).await;
    assert_eq!(next_non_telemetry(&mut b).await.unwrap()["code"], "not_sensor");
    let m = srv.http("GET", "/metrics", &[], "").await.body;
    assert_eq!(metric(&m, "auth_failures_total"), 2, "{m}");
    assert_eq!(metric(&m, "auth_backed_off_total"), 2, "{m}");
    srv.stop().await;
}

#[tokio::test]
async fn a_flooding_sensor_is_rate_limited_without_a_flood_of_replies() {
    use futures_util::SinkExt;
    use tokio_tungstenite::tungstenite::Message;
    let srv = Server::start_with(Config::default_config(), with_sensor_token(ServerOptions::default())).await;
    let (mut sensor, _) = srv.ws(None).await;
    send_json(&mut sensor, &json!({"type": "auth", "token": SENSOR_TOKEN, "role": "sensor"})).await;
    assert_eq!(next_non_telemetry(&mut sensor).await.unwrap()["role"], "sensor");
    // Far more than the burst (200) at once: most are dropped.
    const SENT: u64 = 5000;
    let start = tokio::time::Instant::now();
    for i in 0..SENT {
        let m = sample(1.0, 0.01, i as f64 * 1e-3).to_string();
        sensor.feed(Message::text(m)).await.unwrap();
    }
    sensor.flush().await.unwrap();
    let counted = |m: &str| metric(m, "ws_sensor_samples_total") + metric(m, "ws_sensor_dropped_total");
    let mut m = String::new();
    let deadline = tokio::time::Instant::now() + LONG;
    while tokio::time::Instant::now() < deadline {
        m = srv.http("GET", "/metrics", &[], "").await.body;
        if counted(&m) == SENT {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(counted(&m), SENT, "every sample forwarded or dropped: {m}");
    let elapsed = start.elapsed();
    let dropped = metric(&m, "ws_sensor_dropped_total");
    assert!(dropped > 0, "{m}");
    // The replies: rate_limited only, at most one a second of the flood.
    let mut notices = 0u64;
    while let Ok(Some(v)) = tokio::time::timeout(Duration::from_millis(500), next_non_telemetry(&mut sensor)).await {
        assert_eq!(v["code"], "rate_limited", "{v}");
        notices += 1;
    }
    assert!(notices >= 1 && notices <= elapsed.as_secs() + 2, "{notices} notices over {elapsed:?}");
    srv.stop().await;
}

#[tokio::test]
async fn the_operator_token_does_not_make_a_sensor_and_without_a_sensor_token_none_is_taken() {
    let srv = Server::start_with(Config::default_config(), with_sensor_token(ServerOptions::default())).await;
    let (mut ws, _) = srv.ws(None).await;
    send_json(&mut ws, &json!({"type": "auth", "token": TOKEN, "role": "sensor"})).await;
    assert_eq!(next_non_telemetry(&mut ws).await.unwrap(), json!({"type": "auth", "ok": false, "role": "observer"}));
    assert_eq!(next_non_telemetry(&mut ws).await.unwrap()["code"], "bad_token");
    send_json(&mut ws, &sample(1.0, 0.01, 0.0)).await;
    assert_eq!(next_non_telemetry(&mut ws).await.unwrap()["code"], "not_sensor");
    // The trackers' credential is not the operator's either.
    send_json(&mut ws, &json!({"type": "auth", "token": SENSOR_TOKEN})).await;
    assert_eq!(next_non_telemetry(&mut ws).await.unwrap()["ok"], false);
    assert_eq!(next_non_telemetry(&mut ws).await.unwrap()["code"], "bad_token");
    srv.stop().await;
    // A server started without TENDON_TELEOP_SENSOR_TOKEN takes no WebSocket sensor at all.
    let srv = Server::start().await;
    let (mut ws, _) = srv.ws(None).await;
    for token in [TOKEN, SENSOR_TOKEN] {
        send_json(&mut ws, &json!({"type": "auth", "token": token, "role": "sensor"})).await;
        assert_eq!(next_non_telemetry(&mut ws).await.unwrap()["ok"], false);
        let e = next_non_telemetry(&mut ws).await.unwrap();
        assert_eq!(e["code"], "sensor_disabled", "{e}");
        assert!(e["message"].as_str().unwrap().contains("TENDON_TELEOP_SENSOR_TOKEN"), "{e}");
    }
    srv.stop().await;
}

#[tokio::test]
async fn one_sensor_session_at_a_time() {
    let srv = LiveServer::start().await;
    let mut obs = srv.ws().await;
    let first = srv.sensor().await;
    let mut second = srv.ws().await;
    send_json(&mut second, &json!({"type": "auth", "token": SENSOR_TOKEN, "role": "sensor"})).await;
    assert_eq!(next_non_telemetry(&mut second).await.unwrap()["ok"], false);
    let e = next_non_telemetry(&mut second).await.unwrap();
    assert_eq!(e["code"], "sensor_held", "{e}");
    assert!(e["message"].as_str().unwrap().contains("127.0.0.1"), "{e}");
    // Telemetry names the session's address.
    telemetry_until(&mut obs, "the session's address", LONG, |v| v["sensor"]["address"] == "127.0.0.1").await;
    // The first gone, the second may take its place.
    drop(first);
    let mut ok = false;
    for _ in 0..100 {
        send_json(&mut second, &json!({"type": "auth", "token": SENSOR_TOKEN, "role": "sensor"})).await;
        let r = next_non_telemetry(&mut second).await.unwrap();
        if r["ok"] == true {
            ok = true;
            break;
        }
        assert_eq!(next_non_telemetry(&mut second).await.unwrap()["code"], "sensor_held");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(ok, "the second session never got in after the first left");
    srv.stop().await;
}

#[tokio::test]
async fn a_sample_whose_time_does_not_increase_is_rejected_and_counted() {
    let srv = LiveServer::start().await;
    let (mut obs, mut sensor) = (srv.ws().await, srv.sensor().await);
    send_json(&mut sensor, &sample(10.0, 0.01, 5.0)).await;
    telemetry_until(&mut obs, "the first sample", LONG, |v| accepted(v) == 1).await;
    // The same time again, then an earlier one (a replay): both rejected.
    for (i, t) in [5.0, 4.0].into_iter().enumerate() {
        send_json(&mut sensor, &sample(10.1, 0.01, t)).await;
        let tel = telemetry_until(&mut obs, "the stale sample rejected", LONG, |v| rejected(v) == i as u64 + 1).await;
        assert_eq!(accepted(&tel), 1, "{tel}");
        assert_eq!(tel["sensor"]["q"], json!({"kappa": 10.0, "eps": 0.01}), "{tel}");
    }
    // A later one is taken again.
    send_json(&mut sensor, &sample(10.1, 0.01, 5.5)).await;
    telemetry_until(&mut obs, "the later sample", LONG, |v| accepted(v) == 2).await;
    srv.stop().await;
}

#[tokio::test]
async fn a_sample_far_from_the_model_is_rejected_and_a_lying_sensor_is_dropped() {
    let mut cfg = Config::default_config();
    cfg.controller.sensor_max_rate = [100.0, 1.0];
    cfg.controller.feedback = tendon_teleop::config::FeedbackMode::Integral;
    cfg.controller.feedback_limit = [3.0, 0.01];
    cfg.controller.feedback_gain = 20.0;
    cfg.controller.sensor_filter_ms = 0;
    // The one command below is followed for the whole test: feedback integrates only while
    // the controller runs, and a loaded machine may take longer than the default 250 ms
    // command timeout between the command and the samples that build the correction.
    cfg.controller.command_timeout_ms = 600_000;
    let srv = LiveServer::start_with(cfg).await;
    let mut op = srv.operator().await;
    let mut sensor = srv.sensor().await;
    send_json(&mut op, &json!({"type": "command", "kappa": 30.0, "eps": 0.01, "seq": 1})).await;
    // Settled: at 30 1/m, the motor targets no longer moving (the model's prediction is
    // then the goal).
    let mut last = Value::Null;
    telemetry_until(&mut op, "the command settled", LONG, |v| {
        let done =
            v["q"]["kappa"].as_f64().is_some_and(|k| (k - 30.0).abs() < 1e-6) && v["counts_cmd"] == last["counts_cmd"];
        last = v.clone();
        done
    })
    .await;
    // 20 1/m short of the model's 30: beyond sensor_max_error (15), rejected, nothing corrected.
    let mut t = 1.0;
    for _ in 0..5 {
        t += 0.02;
        send_json(&mut sensor, &sample(10.0, 0.01, t)).await;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let tel = telemetry_until(&mut op, "the far samples rejected", LONG, |v| rejected(v) >= 1).await;
    assert_eq!(accepted(&tel), 0, "{tel}");
    assert_eq!(tel["q_correction"], json!({"kappa": 0.0, "eps": 0.0}), "{tel}");
    // 10 short: within the bound, taken; feedback corrects up to its limit and the
    // console is told the correction sits there.
    let tel = loop {
        t += 0.02;
        send_json(&mut sensor, &sample(20.0, 0.01, t)).await;
        tokio::time::sleep(Duration::from_millis(20)).await;
        let v = telemetry_where(&mut op, |_| true).await;
        if v["sensor"]["at_limit"] == true {
            break v;
        }
        assert!(t < 60.0, "the correction never reached its limit: {v}");
    };
    assert_eq!(tel["q_correction"]["kappa"], 3.0, "{tel}");
    assert_eq!(tel["sensor"]["source"], "websocket");
    // The operator drops it: the session is closed (1008), its address leaves telemetry,
    // and the correction it built is taken away.
    send_json(&mut op, &json!({"type": "drop_sensor"})).await;
    let closed = loop {
        match next_event(&mut sensor).await {
            Seen::Json(_) => continue,
            other => break other,
        }
    };
    assert!(matches!(closed, Seen::Close(Some(1008))), "{closed:?}");
    let tel = telemetry_until(&mut op, "the correction taken away", LONG, |v| {
        v["q_correction"] == json!({"kappa": 0.0, "eps": 0.0}) && v["sensor"]["address"].is_null()
    })
    .await;
    assert_eq!(tel["sensor"]["at_limit"], false, "{tel}");
    // Nothing left to drop.
    send_json(&mut op, &json!({"type": "drop_sensor"})).await;
    assert_eq!(next_non_telemetry(&mut op).await.unwrap()["code"], "no_sensor");
    srv.stop().await;
}
