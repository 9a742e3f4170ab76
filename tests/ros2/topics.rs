//! Every topic at the Cyclone DDS peer, equal to telemetry.

use crate::common::{next_json, telemetry_where};
use crate::rig::{Peer, close, floats, netns, q_of, runtime, send, serve};
use serde_json::{Value, json};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

fn xyz(p: &Value) -> Vec<f64> {
    vec![p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap(), p["z"].as_f64().unwrap()]
}

fn stamp_ns(m: &Value) -> i128 {
    let s = &m["header"]["stamp"];
    i128::from(s["sec"].as_i64().unwrap()) * 1_000_000_000 + i128::from(s["nanosec"].as_i64().unwrap())
}

/// The two-section design bent and held: the peer finds the node in
/// `ros_discovery_info` and receives every topic, each equal to the telemetry of the same
/// held state (names, frames, values); the state topic went ENABLED and busy while the
/// command ran, ENABLED and idle when it held; diagnostics name the loop, each drive, the
/// bus and the recording. With `ros2.commands` off a handover is refused and the peer's
/// commands move nothing. The latency from a cycle's stamp to the peer is printed.
#[test]
fn every_topic_reaches_a_cyclone_dds_peer_and_equals_telemetry() {
    netns();
    runtime().block_on(async {
        let mut server = serve("two-section.toml", false);
        server.up().await;
        let mut peer = Peer::start("/catheter");
        let node = ("/catheter".to_string(), "tendon_teleop".to_string());
        peer.wait("the node in ros_discovery_info", Duration::from_secs(30), |s| s.nodes.contains(&node)).await;

        let mut op = server.operator(false).await;
        let cmd = json!({"type": "command", "sections": [{"kappa": [5.0, -2.0]}, {"kappa": [0.0, 4.0]}]});
        send(&mut op, cmd).await;
        telemetry_where(&mut op, |t| t["state"] == "running").await;
        // The command times out (command_timeout_ms = 250): the controller holds where it is.
        telemetry_where(&mut op, |t| t["state"] == "holding").await;
        tokio::time::sleep(Duration::from_millis(300)).await;
        let t = telemetry_where(&mut op, |t| t["state"] == "holding").await;
        tokio::time::sleep(Duration::from_millis(300)).await;

        let q = q_of(&t["q"]);
        assert!(q.iter().any(|v| v.abs() > 1.0), "the design bent: {q:?}");
        let sp = peer.latest("setpoint_js").expect("setpoint_js");
        let names: Vec<&str> = sp["name"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
        assert_eq!(
            names,
            ["proximal/kappa_x", "proximal/kappa_y", "proximal/eps", "distal/kappa_x", "distal/kappa_y", "distal/eps"]
        );
        assert!(close(&floats(&sp["position"]), &q, 1e-9), "setpoint_js {sp} against q {q:?}");
        let ms = peer.latest("measured_js").expect("measured_js");
        assert_eq!(ms["name"], sp["name"]);
        assert!(close(&floats(&ms["position"]), &q_of(&t["measured"]["q"]), 1e-9), "measured_js {ms} against {t}");

        let tendons: Vec<Value> = ["p-east", "p-north", "p-west", "p-south", "d-ne", "d-nw", "d-sw", "d-se"]
            .iter()
            .map(|n| json!(n))
            .collect();
        let asp = peer.latest("actuators/setpoint_js").expect("actuators/setpoint_js");
        assert_eq!(asp["name"], json!(tendons));
        assert!(close(&floats(&asp["position"]), &floats(&t["displacements"]), 1e-12), "{asp}");
        assert!(close(&floats(&asp["effort"]), &floats(&t["tensions"]), 1e-9), "{asp}");
        let ams = peer.latest("actuators/measured_js").expect("actuators/measured_js");
        assert_eq!(ams["name"], json!(tendons));
        assert!(close(&floats(&ams["effort"]), &floats(&t["measured"]["tensions"]), 1e-9), "{ams}");
        // The drives follow to within a count (about 54 nm of tendon).
        assert!(close(&floats(&ams["position"]), &floats(&t["displacements"]), 1e-6), "{ams}");

        for (topic, tip) in [("setpoint_cp", "tip"), ("measured_cp", "tip_measured")] {
            let p = peer.latest(topic).unwrap_or_else(|| panic!("{topic}"));
            assert_eq!(p["header"]["frame_id"], "catheter_base");
            assert!(close(&xyz(&p["pose"]["position"]), &floats(&t[tip]), 1e-9), "{topic} {p} against {}", t[tip]);
            let o = &p["pose"]["orientation"];
            let n: f64 = ["x", "y", "z", "w"].iter().map(|k| o[*k].as_f64().unwrap().powi(2)).sum();
            assert!((n - 1.0).abs() < 1e-9, "a unit quaternion: {o}");
        }
        let tf = peer.latest("/tf").expect("/tf");
        let frames = tf["transforms"].as_array().unwrap();
        let children: Vec<&str> = frames.iter().map(|f| f["child_frame_id"].as_str().unwrap()).collect();
        assert_eq!(children, ["catheter/proximal", "catheter/distal", "catheter/tip"]);
        assert!(frames.iter().all(|f| f["header"]["frame_id"] == "catheter_base"));
        assert!(close(&xyz(&frames[2]["transform"]["translation"]), &floats(&t["tip_measured"]), 1e-9));
        assert_eq!(frames[1]["transform"], frames[2]["transform"], "the tip is the last section's tip");
        let bb = peer.latest("backbone").expect("backbone");
        assert_eq!(bb["type"], 4, "LINE_STRIP");
        assert_eq!(bb["header"]["frame_id"], "catheter_base");
        let points = bb["points"].as_array().unwrap();
        assert_eq!(points.len(), 1 + 2 * 20);
        assert_eq!(xyz(&points[0]), [0.0, 0.0, 0.0]);
        assert!(close(&xyz(&points[40]), &floats(&t["tip_measured"]), 1e-9));

        peer.wait("operating_state ENABLED and idle", Duration::from_secs(5), |s| {
            s.states.last().is_some_and(|o| o["state"] == "ENABLED" && o["is_busy"] == false && o["is_homed"] == true)
        })
        .await;
        let states = peer.seen.lock().unwrap().states.clone();
        assert!(
            states.iter().any(|o| o["state"] == "ENABLED" && o["is_busy"] == true),
            "busy while running: {states:?}"
        );
        peer.wait("/diagnostics", Duration::from_secs(5), |s| !s.diagnostics.is_empty()).await;
        let d = peer.seen.lock().unwrap().diagnostics.last().cloned().unwrap();
        let names: Vec<&str> = d["status"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap()).collect();
        for want in [
            "tendon_teleop: loop",
            "tendon_teleop: drive p-east",
            "tendon_teleop: drive d-se",
            "tendon_teleop: bus can0",
            "tendon_teleop: bus can2",
            "tendon_teleop: recording",
        ] {
            assert!(names.contains(&want), "{want} in {names:?}");
        }
        assert_eq!(names.len(), 1 + 8 + 3 + 1);

        // Stamps: the controller's cycle time on the wall clock, increasing.
        let first = stamp_ns(&peer.latest("setpoint_js").unwrap());
        tokio::time::sleep(Duration::from_millis(100)).await;
        let later = stamp_ns(&peer.latest("setpoint_js").unwrap());
        assert!(later > first, "stamps increase");
        let now = SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_nanos() as i128;
        assert!((now - later).abs() < 5_000_000_000, "stamped on the wall clock");

        // Commands off: no handover, and the peer's commands move nothing.
        send(&mut op, json!({"type": "handover", "to": "ros2"})).await;
        loop {
            let m = next_json(&mut op).await;
            if m["type"] == "error" {
                assert_eq!(m["code"], "handover_refused", "{m}");
                break;
            }
        }
        peer.repeat(Some("servo_jp"), json!({"position": [1.0, 1.0, 0.0, 1.0, 1.0, 0.0]}), 50);
        tokio::time::sleep(Duration::from_millis(600)).await;
        let after = telemetry_where(&mut op, |_| true).await;
        assert_eq!(after["q_des"], t["q_des"], "the peer's commands moved nothing");
        assert_eq!(after["lease"], "console");
        assert_eq!(server.metric("ros2_commands_total").await, 0.0);
        peer.repeat(None, json!({}), 1);
    });
}

/// The latency from a cycle (its stamp: the cycle's scheduled start) to the peer's receipt
/// on loopback (its listener's call), printed: a measurement, not a test of speed.
#[test]
fn latency_from_a_cycle_to_the_peer_is_measured() {
    netns();
    runtime().block_on(async {
        let mut server = serve("two-section.toml", false);
        server.up().await;
        let peer = Peer::latency_probe("/catheter");
        peer.wait("500 setpoint_js samples", Duration::from_secs(60), |s| s.latencies_ns.len() >= 500).await;
        let mut l = peer.seen.lock().unwrap().latencies_ns.clone();
        l.sort_unstable();
        let at = |p: f64| l[((l.len() - 1) as f64 * p) as usize] as f64 / 1e3;
        assert!(l[0] > 0, "received after it was stamped");
        eprintln!(
            "ROS 2 latency, cycle stamp to the peer's receipt over {} samples: p50 {:.0} us, p99 {:.0} us, max {:.0} us",
            l.len(),
            at(0.5),
            at(0.99),
            at(1.0)
        );
    });
}

/// The shipped rviz2 configuration and Foxglove layout name only topics the node
/// publishes, and the frame it publishes in.
#[test]
fn the_viewer_configurations_name_the_nodes_topics() {
    use tendon_teleop::ros2::PUBLISHED;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let full = |t: &str| if t.starts_with('/') { t.to_string() } else { format!("/catheter/{t}") };
    let known: Vec<String> = PUBLISHED.iter().map(|t| full(t)).collect();
    let layout = std::fs::read_to_string(root.join("foxglove-layout.json")).unwrap();
    let v: Value = serde_json::from_str(&layout).expect("the layout is JSON");
    let mut named = Vec::new();
    fn walk(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::String(s) if s.starts_with('/') => out.push(s.split('.').next().unwrap().to_string()),
            Value::Object(o) => {
                for (k, x) in o {
                    if k.starts_with('/') {
                        out.push(k.clone());
                    }
                    walk(x, out);
                }
            }
            Value::Array(a) => a.iter().for_each(|x| walk(x, out)),
            _ => {}
        }
    }
    walk(&v, &mut named);
    let rviz = std::fs::read_to_string(root.join("rviz2.rviz")).unwrap();
    named.extend(rviz.lines().filter_map(|l| l.trim().strip_prefix("Value: /")).map(|t| format!("/{t}")));
    assert!(named.len() >= 8, "{named:?}");
    for t in &named {
        assert!(known.contains(t), "{t} is not a topic of the node ({known:?})");
    }
    assert!(rviz.contains("Fixed Frame: catheter_base"));
    assert!(layout.contains("\"followTf\": \"catheter_base\""));
}
