//! ROS 2's commands: only while granted, through the operator's checks, with the deadman,
//! the room's stop and the lease taken back.

use crate::common::{Ws, next_json, telemetry_where};
use crate::rig::{Peer, Server, close, floats, netns, q_of, runtime, send, serve};
use serde_json::{Value, json};
use std::time::Duration;

/// q of the two-section design in servo_jp's order (kappa_x, kappa_y, eps per section).
const A: [f64; 6] = [5.0, -2.0, 0.001, 0.0, 4.0, 0.001];
const B: [f64; 6] = [-3.0, 1.0, 0.001, 2.0, 0.0, 0.001];
const C: [f64; 6] = [1.0, 1.0, 0.001, 1.0, 1.0, 0.001];

fn servo_jp(q: &[f64]) -> Value {
    json!({ "position": q })
}

async fn reply_of(ws: &mut Ws, kind: &str) -> Value {
    loop {
        let m = next_json(ws).await;
        if m["type"] == kind {
            return m;
        }
    }
}

async fn metric(s: &Server, name: &str) -> f64 {
    s.metric(name).await
}

/// Wait (up to 20 s) until the counter `name` reaches `at_least`.
async fn wait_metric(s: &Server, name: &str, at_least: f64) {
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        let v = s.metric(name).await;
        if v >= at_least {
            return;
        }
        assert!(std::time::Instant::now() < deadline, "{name} stayed at {v}, below {at_least}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Before the grant the peer's stream moves nothing (ignored, counted); the operator's
/// handover passes the lease (telemetry `lease: "ros2"`) and the stream is followed; a NaN,
/// a wrong count and a wrong frame move nothing and are counted; silence holds after
/// `command_timeout_ms`; a stop on the token from another console holds and refuses ROS
/// 2's commands (PAUSED) until its `pause`; `servo_cp` and `actuators/servo_jp` are
/// followed; a console's `take_over` takes the lease back and ROS 2 is ignored again.
#[test]
fn ros_commands_are_followed_only_while_granted() {
    netns();
    runtime().block_on(async {
        let mut server = serve("two-section.toml", true);
        server.up().await;
        let mut peer = Peer::start("/catheter");
        let node = ("/catheter".to_string(), "tendon_teleop".to_string());
        peer.wait("the node in ros_discovery_info", Duration::from_secs(30), |s| s.nodes.contains(&node)).await;
        let mut op = server.operator(false).await;
        let t0 = telemetry_where(&mut op, |t| t["lease"] == "console").await;

        // Not granted: ignored and counted.
        peer.repeat(Some("servo_jp"), servo_jp(&A), 50);
        wait_metric(&server, "ros2_ignored_total", 10.0).await;
        let t = telemetry_where(&mut op, |_| true).await;
        assert_eq!(t["q_des"], t0["q_des"], "nothing moved before the grant");
        assert_eq!(metric(&server, "ros2_commands_total").await, 0.0);

        // The grant.
        send(&mut op, json!({"type": "handover", "to": "ros2"})).await;
        let r = reply_of(&mut op, "handover").await;
        assert_eq!(r, json!({"type": "handover", "ok": true, "to": "ros2", "role": "observer"}));
        let t = telemetry_where(&mut op, |t| {
            t["lease"] == "ros2" && t["state"] == "running" && close(&q_of(&t["q_des"]), &A, 1e-12)
        })
        .await;
        assert_eq!(t["lease"], "ros2");
        assert!(metric(&server, "ros2_commands_total").await > 0.0);
        peer.wait("ENABLED and busy", Duration::from_secs(5), |s| {
            s.states.last().is_some_and(|o| o["state"] == "ENABLED" && o["is_busy"] == true)
        })
        .await;
        // The console that handed over is an observer now.
        send(&mut op, json!({"type": "command", "kappa": [1.0, 1.0]})).await;
        assert_eq!(reply_of(&mut op, "error").await["code"], "not_operator");

        // Bad commands move nothing and are counted; with nothing valid arriving the deadman
        // holds.
        for (topic, bad) in [
            ("servo_jp", json!({"position": [1.0, "nan", 0.0, 1.0, 1.0, 0.0]})),
            ("servo_jp", json!({"position": [1.0, 1.0]})),
            ("servo_jp", json!({"position": [1e9, 1.0, 0.0, 1.0, 1.0, 0.0]})),
            ("servo_cp", json!({"header": {"frame_id": "world"}, "pose": {"position": {"z": 0.05}}})),
            ("actuators/servo_jp", json!({"position": [0.01]})),
        ] {
            let before = metric(&server, "ros2_rejected_total").await;
            peer.repeat(Some(topic), bad.clone(), 50);
            wait_metric(&server, "ros2_rejected_total", before + 3.0).await;
        }
        let t = telemetry_where(&mut op, |t| t["state"] == "holding").await;
        assert!(close(&q_of(&t["q_des"]), &A, 1e-12), "bad commands moved nothing: {}", t["q_des"]);
        peer.repeat(None, json!({}), 1);

        // A stop from the room: held, and ROS 2 refused until its own pause.
        let mut room = server.observer().await;
        send(&mut room, json!({"type": "stop", "token": crate::rig::TOKEN})).await;
        assert_eq!(reply_of(&mut room, "stopped").await["by"], "token");
        peer.wait("PAUSED", Duration::from_secs(5), |s| s.states.last().is_some_and(|o| o["state"] == "PAUSED")).await;
        let refused = metric(&server, "ros2_rejected_total").await;
        peer.repeat(Some("servo_jp"), servo_jp(&B), 50);
        wait_metric(&server, "ros2_rejected_total", refused + 5.0).await;
        let t = telemetry_where(&mut op, |_| true).await;
        assert!(close(&q_of(&t["q_des"]), &A, 1e-12), "refused after the token stop: {}", t["q_des"]);
        peer.send(json!({"publish": "state_command", "msg": {"string": "pause"}}));
        telemetry_where(&mut op, |t| close(&q_of(&t["q_des"]), &B, 1e-12) && t["state"] == "running").await;
        peer.repeat(None, json!({}), 1);

        // The tip, and the tendons.
        let tip = floats(&t["tip"]);
        let target = [tip[0] + 0.001, tip[1], tip[2]];
        peer.repeat(
            Some("servo_cp"),
            json!({"header": {"frame_id": "catheter_base"}, "pose": {"position": {"x": target[0], "y": target[1], "z": target[2]}}}),
            50,
        );
        telemetry_where(&mut op, |t| t["tip_target"].is_array() && close(&floats(&t["tip_target"]), &target, 1e-12))
            .await;
        let y: Vec<f64> = floats(&t["displacements"]).iter().map(|v| v + 1e-5).collect();
        peer.repeat(Some("actuators/servo_jp"), json!({"position": y}), 50);
        telemetry_where(&mut op, |t| t["tip_target"].is_null() && t["state"] == "running").await;
        peer.repeat(None, json!({}), 1);

        // The lease taken back by a console: ROS 2 is ignored again.
        let mut back = server.operator(true).await;
        let t = telemetry_where(&mut back, |t| t["lease"] == "console").await;
        let ignored = metric(&server, "ros2_ignored_total").await;
        peer.repeat(Some("servo_jp"), servo_jp(&C), 50);
        wait_metric(&server, "ros2_ignored_total", ignored + 5.0).await;
        let after = telemetry_where(&mut back, |_| true).await;
        assert_eq!(after["q_des"], t["q_des"], "ignored after the take-back");
        send(&mut back, json!({"type": "command", "sections": [{"kappa": [1.0, 0.0]}, {"kappa": [0.0, 1.0]}]})).await;
        telemetry_where(&mut back, |t| q_of(&t["q_des"])[0] == 1.0).await;
        peer.repeat(None, json!({}), 1);
    });
}
