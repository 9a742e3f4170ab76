//! Configuration integrity over `PUT /api/config` and `GET /api/config`: values outside their
//! physical range and designs whose motor targets would leave the drives' i32 range are
//! refused (422 by key path); the document is whole (a missing key or table is refused, a
//! GET -> PUT -> GET round trip changes nothing for every shipped design); a change that
//! cannot apply while the server runs is a 409 naming its keys, and GET keeps showing what
//! is in force.

use crate::support;

use crate::support::*;
use serde_json::{Value, json};
use tendon_teleop::config::Config;
use tendon_teleop::server::ServerOptions;

/// A key path and the value to put there.
type Edit = (&'static [&'static str], Value);

async fn get(srv: &Server) -> Value {
    let r = srv.http("GET", "/api/config", &[], "").await;
    assert_eq!(r.status, 200, "{}", r.body);
    r.json()
}

async fn put(srv: &Server, doc: &Value) -> support::Response {
    srv.http("PUT", "/api/config", &[JSON, BEARER], &doc.to_string()).await
}

/// The issues of a 422, as (path, message).
fn issues(r: &support::Response) -> Vec<(String, String)> {
    assert_eq!(r.status, 422, "{}", r.body);
    let v = r.json();
    assert_eq!(v["error"], "invalid configuration", "{v}");
    v["issues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| (i["path"].as_str().unwrap().to_string(), i["message"].as_str().unwrap().to_string()))
        .collect()
}

/// Defect 9: drive values that overflow the motor targets are refused, by key path, with the
/// range or the computed figure; nothing is swapped in.
#[tokio::test]
async fn values_that_overflow_the_drives_are_refused() {
    let srv = Server::start().await;
    let old = get(&srv).await;
    let cases: Vec<(Value, &str, &str)> = vec![
        (with(&old, &["drive", "gear_ratio"], json!(1e300)), "drive.gear_ratio", "[1e-3, 1e5]"),
        (with(&old, &["drive", "pulley_radius"], json!(1e-300)), "drive.pulley_radius", "[1e-4, 1] m"),
        (with(&old, &["drive", "counts_per_rev"], json!(1e12)), "drive.counts_per_rev", "counts/rev"),
        (
            with(&old, &["manipulator", "tendons", "1", "pulley_radius"], json!(1e-300)),
            "manipulator.tendons[1].pulley_radius",
            "[1e-4, 1] m",
        ),
        (
            with(&old, &["manipulator", "tendons", "2", "gear_ratio"], json!(1e300)),
            "manipulator.tendons[2].gear_ratio",
            "[1e-3, 1e5]",
        ),
        (
            with(&old, &["manipulator", "tendons", "0", "stiffness"], json!(1e300)),
            "manipulator.tendons[0].stiffness",
            "N",
        ),
        (with(&old, &["controller", "max_tendon_speed"], json!(1e300)), "controller.max_tendon_speed", "m/s"),
        (with(&old, &["drive", "homing_offset"], json!(2_000_000_000)), "drive.homing_offset", "counts"),
    ];
    for (doc, path, says) in &cases {
        let is = issues(&put(&srv, doc).await);
        assert!(is.iter().any(|(p, m)| p == path && m.contains(says) && m.contains("must be")), "{path}: {is:?}");
    }
    // Every value in range, the product not: 1e5 gears, 1e6 counts/rev, a 0.1 mm pulley is
    // 1.6e14 counts per metre, so 0.85 m of travel overflows i32: refused at `drive` with the figure.
    let mut big = with(&old, &["drive", "gear_ratio"], json!(1e5));
    big = with(&big, &["drive", "counts_per_rev"], json!(1e6));
    big = with(&big, &["drive", "pulley_radius"], json!(1e-4));
    let is = issues(&put(&srv, &big).await);
    assert!(is.iter().any(|(p, m)| p == "drive" && m.contains("1.361e14") && m.contains("1073741824")), "{is:?}");
    // The same through one tendon's override: reported at that tendon.
    let one = with(&old, &["manipulator", "tendons", "1", "counts_per_rev"], json!(1e8));
    let is = issues(&put(&srv, &one).await);
    assert!(is.iter().any(|(p, m)| p == "manipulator.tendons[1]" && m.contains("counts")), "{is:?}");
    // A homing offset that is in range alone but not with the travel on top.
    let home = with(&old, &["drive", "homing_offset"], json!(1_070_000_000));
    let is = issues(&put(&srv, &home).await);
    assert!(is.iter().any(|(p, m)| p == "drive" && m.contains("homing_offset")), "{is:?}");
    assert_eq!(get(&srv).await, old);
    assert_eq!(srv.fake.swap_count(), 0);
    srv.stop().await;
}

/// Defect 10: a PUT missing a key or a whole table is refused by key path; every key GET
/// returns is required, including the ones a file may leave out.
#[tokio::test]
async fn the_whole_document_or_nothing() {
    let srv = Server::start().await;
    let old = get(&srv).await;
    let cases: Vec<(&[&str], &str)> = vec![
        (&["can"], "can"),
        (&["server"], "server"),
        (&["controller", "max_tendon_speed"], "controller.max_tendon_speed"),
        (&["controller", "max_tension"], "controller.max_tension"),
        (&["controller", "rate_hz"], "controller.rate_hz"),
        (&["drive", "homing_offset"], "drive.homing_offset"),
        (&["drive", "max_velocity"], "drive.max_velocity"),
        (&["server", "max_clients"], "server.max_clients"),
        (&["server", "recordings_dir"], "server.recordings_dir"),
        (&["manipulator", "tendons", "1", "length"], "manipulator.tendons[1].length"),
    ];
    for (path, named) in &cases {
        let is = issues(&put(&srv, &without(&old, path)).await);
        assert!(is.iter().any(|(p, m)| p == named && m.contains("missing")), "{named}: {is:?}");
    }
    // Several missing keys: each one named.
    let two = without(&without(&old, &["drive", "heartbeat_ms"]), &["controller", "spin_margin_us"]);
    let is = issues(&put(&srv, &two).await);
    let paths: Vec<&str> = is.iter().map(|(p, _)| p.as_str()).collect();
    assert!(paths.contains(&"drive.heartbeat_ms") && paths.contains(&"controller.spin_margin_us"), "{is:?}");
    assert_eq!(get(&srv).await, old);
    assert_eq!(srv.fake.swap_count(), 0);
    srv.stop().await;
}

/// Defect 10: "no ceiling" is `"none"`, shown by GET and taken back by PUT; a GET -> PUT
/// round trip changes nothing (it used to restore 50 N).
#[tokio::test]
async fn no_ceiling_round_trips() {
    let srv = Server::start().await;
    let old = get(&srv).await;
    assert_eq!(old["controller"]["max_tension"], 50.0);
    let none = with(&old, &["controller", "max_tension"], json!("none"));
    let r = put(&srv, &none).await;
    assert_eq!(r.status, 200, "{}", r.body);
    let shown = get(&srv).await;
    assert_eq!(shown["controller"]["max_tension"], "none", "{shown}");
    assert_eq!(srv.state.config().controller.max_tension, None);
    let r = put(&srv, &shown).await;
    assert_eq!(r.status, 200, "{}", r.body);
    assert_eq!(get(&srv).await, shown);
    assert_eq!(srv.state.config().controller.max_tension, None, "the round trip keeps no ceiling");
    // null is not a spelling of it.
    let is = issues(&put(&srv, &with(&old, &["controller", "max_tension"], Value::Null)).await);
    assert!(is.iter().any(|(p, m)| p == "controller.max_tension" && m.contains("\"none\"")), "{is:?}");
    srv.stop().await;
}

/// Defect 10: for each shipped configuration: load, GET, PUT back, GET again: equal, and
/// equal to the file's configuration.
#[tokio::test]
async fn get_put_get_round_trip_for_every_shipped_config() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.retain(|p| p.extension().is_some_and(|e| e == "toml"));
    files.sort();
    assert!(files.len() >= 4, "{files:?}");
    for f in files {
        let cfg = Config::load(&f).unwrap();
        let srv = Server::start_with(cfg.clone(), ServerOptions::default()).await;
        let first = get(&srv).await;
        assert_eq!(first, serde_json::to_value(&cfg).unwrap(), "{}", f.display());
        let r = put(&srv, &first).await;
        assert_eq!(r.status, 200, "{}: {}", f.display(), r.body);
        let second = get(&srv).await;
        assert_eq!(second, first, "{}", f.display());
        assert_eq!(*srv.state.config(), cfg, "{}", f.display());
        srv.stop().await;
    }
}

/// Defect 11: bind, max_clients, the bus and the simulated drives' limits cannot change
/// while the server runs: 409 naming the keys and saying to restart; GET unchanged.
#[tokio::test]
async fn restart_only_keys_are_409_and_get_keeps_the_truth() {
    let srv = Server::start().await;
    let old = get(&srv).await;
    let groups: Vec<(Vec<Edit>, Vec<&str>)> = vec![
        (vec![(&["server", "bind"], json!("127.0.0.1:9999"))], vec!["server.bind"]),
        (vec![(&["server", "max_clients"], json!(5))], vec!["server.max_clients"]),
        (vec![(&["server", "recordings_dir"], json!("/srv/elsewhere"))], vec!["server.recordings_dir"]),
        (vec![(&["can", "backend"], json!("socketcan"))], vec!["can.backend"]),
        (vec![(&["can", "interface"], json!("can1"))], vec!["can.interface"]),
        (vec![(&["can", "bitrate"], json!(950000))], vec!["can.bitrate"]),
        (
            vec![(&["drive", "max_velocity"], json!(1.0e6)), (&["drive", "max_acceleration"], json!(1.0e7))],
            vec!["drive.max_velocity", "drive.max_acceleration"],
        ),
        (
            vec![(&["server", "bind"], json!("127.0.0.1:9999")), (&["can", "interface"], json!("can1"))],
            vec!["server.bind", "can.interface"],
        ),
        // The bring-up of the drives happens once, at start.
        (
            vec![
                (&["drive", "sdo_timeout_ms"], json!(50)),
                (&["drive", "boot_timeout_ms"], json!(500)),
                (&["drive", "vendor_id"], json!(0xABC)),
                (&["drive", "product_code"], json!(0x402)),
                (&["drive", "homing"], json!("offset")),
                (&["drive", "homing_method"], json!(35)),
                (&["drive", "homing_timeout_ms"], json!(100)),
                (&["drive", "eds"], json!("drive.eds")),
                (&["can", "master_node_id"], json!(100)),
            ],
            vec![
                "drive.sdo_timeout_ms",
                "drive.boot_timeout_ms",
                "drive.vendor_id",
                "drive.product_code",
                "drive.homing",
                "drive.homing_method",
                "drive.homing_timeout_ms",
                "drive.eds",
                "can.master_node_id",
            ],
        ),
        // So do a tendon's own identity, homing and EDS.
        (
            vec![
                (&["manipulator", "tendons", "1", "vendor_id"], json!(0xABC)),
                (&["manipulator", "tendons", "1", "product_code"], json!(0x402)),
                (&["manipulator", "tendons", "1", "homing"], json!("cia402")),
                (&["manipulator", "tendons", "1", "homing_method"], json!(35)),
                (&["manipulator", "tendons", "1", "eds"], json!("other.eds")),
            ],
            vec![
                "manipulator.tendons[].vendor_id",
                "manipulator.tendons[].product_code",
                "manipulator.tendons[].homing",
                "manipulator.tendons[].homing_method",
                "manipulator.tendons[].eds",
            ],
        ),
    ];
    for (edits, keys) in &groups {
        let mut doc = old.clone();
        for (p, v) in edits {
            doc = with(&doc, p, v.clone());
        }
        let r = put(&srv, &doc).await;
        assert_eq!(r.status, 409, "{keys:?}: {}", r.body);
        let e = r.json()["error"].as_str().unwrap().to_string();
        for k in keys {
            assert!(e.contains(k), "{k} named: {e}");
        }
        assert!(e.contains("restart the server with the new configuration file"), "{e}");
        assert_eq!(get(&srv).await, old, "{keys:?}: GET shows what is in force");
    }
    // The drives-enabled group says what to do too.
    let r = put(&srv, &with(&old, &["controller", "rate_hz"], json!(500))).await;
    assert_eq!(r.status, 409, "{}", r.body);
    let e = r.json()["error"].as_str().unwrap().to_string();
    assert!(e.contains("rate_hz") && e.contains("restart the server with the new configuration file"), "{e}");
    let r = put(&srv, &with(&old, &["manipulator", "tendons", "0", "node_id"], json!(9))).await;
    assert_eq!(r.status, 409, "{}", r.body);
    assert!(r.json()["error"].as_str().unwrap().contains("restart"), "{}", r.body);
    assert_eq!(srv.fake.swap_count(), 0);
    // What does apply live still does: allowed_origins and telemetry_hz.
    let mut live = with(&old, &["server", "telemetry_hz"], json!(20));
    live = with(&live, &["server", "allowed_origins"], json!(["http://127.0.0.1:8080"]));
    let r = put(&srv, &live).await;
    assert_eq!(r.status, 200, "{}", r.body);
    assert_eq!(get(&srv).await, live);
    // The table of keys says the same (the reference's "applies" column).
    let table = srv.http("GET", "/api/config/keys", &[], "").await.json();
    let applies_live = |p: &str| {
        let k = table["keys"].as_array().unwrap().iter().find(|k| k["path"] == p);
        k.unwrap_or_else(|| panic!("no key {p}"))["live"].as_bool().unwrap()
    };
    for k in groups.iter().flat_map(|(_, keys)| keys) {
        assert!(!applies_live(k), "{k} is restart-only");
    }
    for k in ["controller.rate_hz", "manipulator.tendons[].node_id", "manipulator.tendons"] {
        assert!(!applies_live(k), "{k} is restart-only");
    }
    for k in ["server.telemetry_hz", "server.allowed_origins", "controller.max_tension"] {
        assert!(applies_live(k), "{k} applies live");
    }
    srv.stop().await;
}
