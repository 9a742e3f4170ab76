//! `docs/schema/`: the JSON Schemas of every WebSocket message and REST body, and the
//! OpenAPI document, are what the code generates (regenerate them with
//! `UPDATE_SCHEMAS=1 cargo test --test server schemas`); each is a valid draft 2020-12
//! schema; what clients send validates where the server takes it and fails where the
//! server refuses it. (That every message the suite's servers send validates is checked
//! where the suite reads them: `tests/common`.)

use crate::common::schema::{self, SCHEMA_DIR};
use crate::support::{self, Server};
use serde_json::{Value, json};
use std::collections::BTreeSet;
use std::path::Path;
use tendon_teleop::server::{openapi, schemas};

/// Every file `docs/schema/` should hold, with its text.
fn generated() -> Vec<(String, String)> {
    let mut v: Vec<(String, String)> = schemas::files().into_iter().map(|(f, t)| (f.to_string(), t)).collect();
    v.push(("openapi.json".into(), serde_json::to_string_pretty(&openapi::document()).unwrap() + "\n"));
    v
}

fn on_disk(dir: &Path) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for sub in ["", "rest"] {
        for e in std::fs::read_dir(dir.join(sub)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "json") {
                out.insert(p.strip_prefix(dir).unwrap().to_string_lossy().into_owned());
            }
        }
    }
    out
}

#[test]
fn the_committed_schemas_are_what_the_code_generates() {
    let dir = Path::new(SCHEMA_DIR);
    let want = generated();
    if std::env::var_os("UPDATE_SCHEMAS").is_some() {
        std::fs::create_dir_all(dir.join("rest")).unwrap();
        for (f, text) in &want {
            std::fs::write(dir.join(f), text).unwrap();
        }
    }
    let names: BTreeSet<String> = want.iter().map(|(f, _)| f.clone()).collect();
    assert_eq!(on_disk(dir), names, "docs/schema/ holds other files than the code generates");
    for (f, text) in &want {
        let have = std::fs::read_to_string(dir.join(f)).unwrap();
        assert!(
            have == *text,
            "docs/schema/{f} is not what the code generates: run `UPDATE_SCHEMAS=1 cargo test --test server schemas`"
        );
    }
}

#[test]
fn every_schema_is_a_valid_draft_2020_12_schema_named_by_its_message_type() {
    for (f, text) in generated() {
        let v: Value = serde_json::from_str(&text).unwrap();
        if f == "openapi.json" {
            assert!(v["openapi"].as_str().unwrap().starts_with("3.1"), "{}", v["openapi"]);
            continue;
        }
        assert!(jsonschema::meta::is_valid(&v), "{f} is not a valid schema");
        jsonschema::validator_for(&v).unwrap_or_else(|e| panic!("{f}: {e}"));
    }
    // One file per WebSocket message type, both ways.
    for t in ["hello", "auth", "command", "stop", "reset", "clutch", "drop_sensor", "sensor", "telemetry", "error"] {
        assert!(Path::new(SCHEMA_DIR).join(format!("{t}.json")).exists(), "no schema of {t}");
    }
}

/// What a client sends: valid where the server takes it, invalid where the parser refuses it.
#[test]
fn client_messages_validate_as_the_parsers_judge_them() {
    let ok = [
        json!({"type": "auth", "token": "t"}),
        json!({"type": "auth", "token": "t", "take_over": true}),
        json!({"type": "auth", "token": "t", "role": "sensor"}),
        json!({"type": "command", "kappa": 40.0, "eps": 0.1, "seq": 3}),
        json!({"type": "command", "kappa": [10.0, -5.0]}),
        json!({"type": "command", "kappa": 40.0, "eps": null}),
        json!({"type": "command", "sections": [{"kappa": [1, 2], "eps": 0.01}, {"kappa": [3, 4]}], "seq": 9}),
        json!({"type": "command", "displacements": [0.001, 0.0, -0.002, 0.0], "seq": 4}),
        json!({"type": "command", "tip": [0.01, 0.0, 0.05]}),
        json!({"type": "command", "tip_delta": [0.0, 0.001, 0.0], "seq": 5}),
        json!({"type": "stop"}),
        json!({"type": "stop", "token": "t"}),
        json!({"type": "reset"}),
        json!({"type": "clutch", "engaged": false}),
        json!({"type": "drop_sensor"}),
        json!({"type": "sensor", "q": {"kappa": 40.5, "eps": 0.01}, "t": 12.5}),
        json!({"type": "sensor", "q": {"sections": [{"kappa": [1, -2], "eps": 0}]}, "t": 0}),
    ];
    for m in &ok {
        let errors = schema::ws_errors(m);
        assert!(errors.is_empty(), "{m} does not validate: {errors:?}");
    }
    let bad = [
        json!({"type": "auth"}),
        json!({"type": "auth", "token": 7}),
        json!({"type": "auth", "token": "t", "role": "admin"}),
        json!({"type": "command", "kappa": "x"}),
        json!({"type": "command", "kappa": 2e6}),
        json!({"type": "command", "kappa": 40, "eps": 1.0}),
        json!({"type": "command", "kappa": [1, 2, 3]}),
        json!({"type": "command", "kappa": 40, "displacements": [0, 0]}),
        json!({"type": "command", "kappa": 40, "speed": 1}),
        json!({"type": "command", "tip": [0, 0]}),
        json!({"type": "command", "tip_delta": [0, 0, 11]}),
        json!({"type": "command", "seq": -1, "kappa": 1}),
        json!({"type": "stop", "now": true}),
        json!({"type": "reset", "all": true}),
        json!({"type": "clutch"}),
        json!({"type": "sensor", "q": {"kappa": 1, "eps": 0}, "t": -1}),
    ];
    for m in &bad {
        assert!(!schema::ws_errors(m).is_empty(), "{m} validates, yet the server refuses it");
    }
}

/// The bodies of `POST /api/solve` and `POST /api/recording`, and `PUT /api/config`'s
/// document: the schema and the server agree.
#[tokio::test]
async fn request_bodies_validate_as_the_server_judges_them() {
    let srv = Server::start().await;
    let auth = support::BEARER;
    for (body, want_ok) in [
        (json!({"kappa": 40.0, "eps": 0.1}), true),
        (json!({"kappa": 40.0, "resolver": "min-norm"}), true),
        (json!({"kappa": 40.0, "resolver": "fastest"}), false),
        (json!({"kappa": "x"}), false),
        (json!({"kappa": 40.0, "tension": 3}), false),
    ] {
        let valid = schema::body_errors("rest/solve-request.json", &body).is_empty();
        assert_eq!(valid, want_ok, "{body}");
        let r = srv.http("POST", "/api/solve", &[], &body.to_string()).await;
        assert_eq!(r.status == 200, want_ok, "{body}: {} {}", r.status, r.body);
    }
    let doc = srv.http("GET", "/api/config", &[], "").await.json();
    assert!(schema::body_errors("rest/config.json", &doc).is_empty());
    let r = srv.http("PUT", "/api/config", &[auth], &doc.to_string()).await;
    assert_eq!(r.status, 200, "{}", r.body);
    for (path, v) in [
        (&["controller", "max_tension"][..], json!(-1.0)),
        (&["controller", "resolver"][..], json!("fastest")),
        (&["controller", "no_such_key"][..], json!(1)),
        (&["drive", "direction"][..], json!(2)),
        (&["server", "telemetry_hz"][..], json!(2.5)),
    ] {
        let bad = support::with(&doc, path, v.clone());
        assert!(!schema::body_errors("rest/config.json", &bad).is_empty(), "{path:?} = {v} validates");
        let r = srv.http("PUT", "/api/config", &[auth], &bad.to_string()).await;
        assert_eq!(r.status, 422, "{path:?} = {v}: {}", r.body);
    }
    for (body, valid) in [
        (json!({"action": "stop"}), true),
        (json!({"action": "start", "path": "a.mcap"}), true),
        (json!({"action": "pause"}), false),
    ] {
        assert_eq!(schema::body_errors("rest/recording-request.json", &body).is_empty(), valid, "{body}");
    }
    srv.stop().await;
}
