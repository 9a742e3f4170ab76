//! Task space over the network: `tip` and `tip_delta` commands and the `clutch` message on
//! the WebSocket (their bad forms, a master device's glitch clipped and said), the task-space
//! telemetry fields, and `GET /api/workspace`. The controller behind is the fake one: what
//! the inverse kinematics does with the commands is `tests/control/task_space.rs`.

use crate::common::*;
use crate::support::*;
use serde_json::json;
use tendon_teleop::config::Config;
use tendon_teleop::server::ServerOptions;

fn two_section() -> Config {
    Config::from_toml_str(include_str!("../../config/two-section.toml")).unwrap()
}

#[tokio::test]
async fn tip_commands_and_the_clutch_are_checked_and_a_glitch_is_clipped_and_said() {
    let srv = Server::start_with(two_section(), ServerOptions::default()).await;
    let mut op = srv.operator().await;
    for (msg, want) in [
        (json!({"type": "command", "tip": [0.0, 0.0]}), "tip must be an array of 3 numbers"),
        (json!({"type": "command", "tip": [0.0, "x", 0.1]}), "tip[1] must be a number"),
        (json!({"type": "command", "tip_delta": [0.0, 0.0, 11.0]}), "tip_delta[2] must be between"),
        (json!({"type": "command", "tip": [0.0, 0.0, 0.1], "kappa": [1, 0]}), "not both"),
        (json!({"type": "clutch"}), "clutch needs \"engaged\""),
        (json!({"type": "clutch", "engaged": "yes"}), "clutch needs \"engaged\""),
        (json!({"type": "clutch", "engaged": true, "x": 1}), "unknown field"),
    ] {
        send_json(&mut op, &msg).await;
        let r = next_non_telemetry(&mut op).await.unwrap();
        assert_eq!(r["code"], "bad_request", "{msg}: {r}");
        assert!(r["message"].as_str().unwrap().contains(want), "{msg}: {r}");
    }
    let commands = srv.fake.commands().len();
    // A glitch: 20 cm of hand motion is clipped to max_tip_step (5 mm), said and counted.
    send_json(&mut op, &json!({"type": "command", "tip_delta": [0.0, 0.2, 0.0], "seq": 3})).await;
    let r = next_non_telemetry(&mut op).await.unwrap();
    assert_eq!(r["code"], "tip_delta_clipped", "{r}");
    assert!(r["message"].as_str().unwrap().contains("200.000 mm"), "{r}");
    assert!(eventually(std::time::Duration::from_secs(5), || srv.fake.commands().len() == commands + 1).await);
    let m = srv.http("GET", "/metrics", &[], "").await.body;
    assert!(m.contains("tendon_teleop_ws_tip_deltas_clipped_total 1"), "{m}");
    // A clutch message is taken silently; an observer's is refused.
    send_json(&mut op, &json!({"type": "clutch", "engaged": false})).await;
    let (mut obs, _) = srv.ws(Some(GOOD_ORIGIN)).await;
    send_json(&mut obs, &json!({"type": "clutch", "engaged": true})).await;
    assert_eq!(next_non_telemetry(&mut obs).await.unwrap()["code"], "not_operator");
    // Telemetry carries the task-space fields.
    let t = telemetry_where(&mut obs, |_| true).await;
    assert_eq!(t["tip"].as_array().map(Vec::len), Some(3), "{t}");
    assert_eq!(t["tip_measured"].as_array().map(Vec::len), Some(3), "{t}");
    assert!(t["clip"].is_array() && t.get("tip_target").is_some() && t["clutch"].is_string(), "{t}");
    srv.stop().await;
}

#[tokio::test]
async fn the_workspace_is_sampled_reachable_tips() {
    let srv = Server::start_with(two_section(), ServerOptions::default()).await;
    let r = srv.http("GET", "/api/workspace", &[], "").await;
    assert_eq!(r.status, 200, "{}", r.body);
    let v = r.json();
    let pts = v["points"].as_array().unwrap();
    assert!(pts.len() > 100, "{} points", pts.len());
    assert_eq!(v["sections"], 2);
    // Every point within the manipulator's length of the base, none below it for this design.
    let len = 0.1;
    for p in pts {
        let p: Vec<f64> = p.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert!((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() <= len + 1e-9, "{p:?}");
    }
    // Asked again: the same answer (sampled once per configuration).
    assert_eq!(srv.http("GET", "/api/workspace", &[], "").await.json(), v);
    srv.stop().await;
}
