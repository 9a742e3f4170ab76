//! The REST API with a raw HTTP/1.1 client: the configuration (GET,
//! PUT with the token, 401 / 422 / 409), the table of its keys, `POST /api/solve` against the `solve`
//! subcommand's output, the feasible region, `/metrics`, `/healthz` and the static files.

use crate::support::*;
use serde_json::{Value, json};
use std::time::Duration;
use tendon_teleop::config::Config;
use tendon_teleop::model::Model;
use tendon_teleop::server::ServerOptions;
use tendon_teleop::wire::{SolveOutput, solve_line};

/// `GET /api/config/keys`: every key of the configuration the server returns, with the
/// range validation holds it to (`controller.max_tip_step`, the dashboard's limit), its
/// unit and default; a key past its range is refused by `PUT /api/config` at its path.
#[tokio::test]
async fn config_keys_describe_every_key_of_the_configuration() {
    let srv = Server::start().await;
    let r = srv.http("GET", "/api/config/keys", &[], "").await;
    assert_eq!(r.status, 200);
    assert!(r.header("content-type").unwrap().starts_with("application/json"));
    let keys = r.json()["keys"].as_array().unwrap().clone();
    let key = |path: &str| keys.iter().find(|k| k["path"] == path).unwrap_or_else(|| panic!("no {path}")).clone();
    let step = key("controller.max_tip_step");
    assert_eq!((step["kind"].clone(), step["unit"].clone()), (json!("float"), json!("m")));
    assert_eq!((step["min"].as_f64(), step["max"].as_f64()), (Some(1e-6), Some(0.1)));
    assert_eq!((step["default"].as_f64(), step["required"].clone()), (Some(0.005), json!(false)));
    assert_eq!(step["values"], "[1e-6, 0.1]");
    assert_eq!(key("controller.axial_strain")["max_excluded"], true);
    assert_eq!(key("controller.axial_strain")["word"], "auto");
    assert_eq!(key("controller.resolver")["choices"], json!(["minimax", "min-norm", "minimax-lp", "unique"]));
    assert_eq!(key("drive.gear_ratio")["required"], true);
    assert_eq!(key("manipulator.tendons[].gear_ratio")["left_out"], "the [drive] value");
    // Every leaf of GET /api/config is a key of the table (a list's elements by `[]`, a
    // pair's components by index).
    fn leaves(v: &Value, path: &str, out: &mut Vec<String>) {
        match v {
            Value::Object(o) => {
                for (k, v) in o {
                    leaves(v, &if path.is_empty() { k.clone() } else { format!("{path}.{k}") }, out);
                }
            }
            Value::Array(a) if a.iter().all(Value::is_object) && !a.is_empty() => {
                out.push(path.to_string());
                a.iter().for_each(|t| leaves(t, &format!("{path}[]"), out));
            }
            Value::Array(a) if a.len() == 2 && a.iter().all(Value::is_number) && !path.ends_with("position") => {
                out.push(format!("{path}[0]"));
                out.push(format!("{path}[1]"));
            }
            _ => out.push(path.to_string()),
        }
    }
    let mut paths = Vec::new();
    leaves(&srv.http("GET", "/api/config", &[], "").await.json(), "", &mut paths);
    for p in &paths {
        assert!(keys.iter().any(|k| k["path"] == p.as_str()), "GET /api/config has {p}, GET /api/config/keys not");
    }
    // The dashboard's limit is the validation's: just past it, PUT is refused there.
    let mut doc = srv.http("GET", "/api/config", &[], "").await.json();
    doc["controller"]["max_tip_step"] = json!(step["max"].as_f64().unwrap() * 1.01);
    let r = srv.http("PUT", "/api/config", &[JSON, BEARER], &doc.to_string()).await;
    assert_eq!(r.status, 422, "{}", r.body);
    assert_eq!(r.json()["issues"][0]["path"], "controller.max_tip_step");
}

#[tokio::test]
async fn config_get_put_and_refusals() {
    let srv = Server::start().await;
    let get = srv.http("GET", "/api/config", &[], "").await;
    assert_eq!(get.status, 200);
    assert!(get.header("content-type").unwrap().starts_with("application/json"));
    let old = get.json();
    // The TOML's keys and nesting.
    assert_eq!(old["manipulator"]["tendons"][2]["name"], "flexor");
    assert_eq!(old["manipulator"]["tendons"][2]["position"], -0.001);
    assert_eq!(old["controller"]["resolver"], "minimax");
    assert_eq!(old["server"]["telemetry_hz"], 30);

    let mut new = old.clone();
    new["controller"]["max_curvature"] = json!(80.0);
    new["manipulator"]["tendons"][0]["stiffness"] = json!(4000.0);
    let body = new.to_string();
    // No token, a wrong token, a wrong scheme: 401, nothing changes.
    for h in [vec![JSON], vec![JSON, ("Authorization", "Bearer nope")], vec![JSON, ("Authorization", "Basic dGVzdA==")]]
    {
        let r = srv.http("PUT", "/api/config", &h, &body).await;
        assert_eq!(r.status, 401, "{h:?}: {}", r.body);
        assert_eq!(r.header("www-authenticate"), Some("Bearer"));
        assert!(r.json()["error"].is_string());
    }
    assert_eq!(srv.http("GET", "/api/config", &[], "").await.json(), old);
    assert_eq!(srv.fake.swap_count(), 0);

    // Bad documents: 422 with the key path, and GET still returns the old configuration.
    let bad = |path: &[&str], v: Value| with(&old, path, v).to_string();
    let cases: Vec<(String, &str)> = vec![
        (bad(&["manipulator", "tendons", "1", "stiffness"], json!(-5.0)), "manipulator.tendons[1].stiffness"),
        (bad(&["controller", "max_curvature"], json!(0.0)), "controller.max_curvature"),
        (bad(&["controller", "resolver"], json!("fastest")), "controller.resolver"),
        (bad(&["controller", "rate_hz"], json!("fast")), "controller.rate_hz"),
        (bad(&["manipulator", "tendons", "0", "node_id"], json!(200)), "manipulator.tendons[0].node_id"),
        (bad(&["manipulator", "tendons", "2", "colour"], json!("red")), "manipulator.tendons[2]"),
        (bad(&["server", "telemetry_hz"], json!(0)), "server.telemetry_hz"),
        (bad(&["can", "bitrate"], json!(12345678)).replace("12345678", "1e400"), "can.bitrate"),
        (bad(&["manipulator", "axial_length"], json!(null)), "manipulator.axial_length"),
    ];
    for (doc, path) in &cases {
        let r = srv.http("PUT", "/api/config", &[JSON, BEARER], doc).await;
        assert_eq!(r.status, 422, "{path}: {}", r.body);
        let v = r.json();
        assert_eq!(v["error"], "invalid configuration");
        let issues = v["issues"].as_array().unwrap();
        assert!(
            issues.iter().any(|i| i["path"].as_str().unwrap().starts_with(path) && i["message"].is_string()),
            "{path}: {v}"
        );
    }
    // Not JSON, NaN, the wrong shape: 422 too (the loader's own parse errors).
    for doc in ["", "not json", "{\"manipulator\": NaN}", "[]", "{}"] {
        let r = srv.http("PUT", "/api/config", &[JSON, BEARER], doc).await;
        assert_eq!(r.status, 422, "{doc:?}: {}", r.body);
        assert!(r.json()["issues"].is_array());
    }
    // The bus load limit: four drives at 1 kHz load 1 Mbit/s to 94.8 % (the configured limit is 95 %).
    let mut four = old.clone();
    let mut t = four["manipulator"]["tendons"][0].clone();
    t["name"] = json!("fourth");
    t["node_id"] = json!(4);
    four["manipulator"]["tendons"].as_array_mut().unwrap().push(t);
    let r = srv.http("PUT", "/api/config", &[JSON, BEARER], &four.to_string()).await;
    assert_eq!(r.status, 422);
    assert!(r.body.contains("controller.rate_hz") && r.body.contains("94.8 %"), "{}", r.body);
    assert_eq!(srv.http("GET", "/api/config", &[], "").await.json(), old);
    assert_eq!(srv.fake.swap_count(), 0);

    // A change the controller cannot take with the drives enabled: 409, unchanged.
    let r = srv.http("PUT", "/api/config", &[JSON, BEARER], &bad(&["controller", "rate_hz"], json!(500))).await;
    assert_eq!(r.status, 409, "{}", r.body);
    assert!(r.json()["error"].as_str().unwrap().contains("rate_hz"));
    assert_eq!(srv.http("GET", "/api/config", &[], "").await.json(), old);

    // A good one: swapped into the controller, then GET returns it.
    let r = srv.http("PUT", "/api/config", &[JSON, BEARER], &body).await;
    assert_eq!(r.status, 200, "{}", r.body);
    let v = r.json();
    assert_eq!(v["config"], new);
    // This server has no configuration file: the answer says the change lasts until restart.
    assert_eq!(v["persisted"], false, "{v}");
    assert!(v["note"].as_str().unwrap().contains("lost at restart"), "{v}");
    assert_eq!(srv.http("GET", "/api/config", &[], "").await.json(), new);
    assert_eq!(srv.fake.swap_count(), 1);
    // ... and /api/solve uses it: kappa 90 is now clipped to max_curvature 80.
    let s = srv.http("POST", "/api/solve", &[JSON], r#"{"kappa": 90.0}"#).await.json();
    assert_eq!(s["q"]["kappa"], 80.0);
    assert_eq!(s["clip"], json!(["max_curvature"]));
    srv.stop().await;
}

#[tokio::test]
async fn solve_is_the_solve_subcommand() {
    let srv = Server::start().await;
    let cfg = Config::default_config();
    let mut model = Model::from_config(&cfg, None).unwrap();
    let kind = model.resolver.kind();
    for line in
        [r#"{"kappa": 80.0, "eps": 0.1}"#, r#"{"kappa": 80.0, "eps": 0.05}"#, r#"{"kappa": -150.0}"#, r#"{"kappa": 0}"#]
    {
        let r = srv.http("POST", "/api/solve", &[JSON], line).await;
        assert_eq!(r.status, 200, "{line}: {}", r.body);
        let expect = serde_json::to_string(&SolveOutput::new(&solve_line(&mut model, line).unwrap(), kind)).unwrap();
        assert_eq!(r.body, expect, "{line}");
    }
    // eps below eps_min(80) = 8 % is raised (eq. 33).
    let v = srv.http("POST", "/api/solve", &[JSON], r#"{"kappa": 80.0, "eps": 0.05}"#).await.json();
    assert!((v["q"]["eps"].as_f64().unwrap() - 0.08).abs() < 1e-12, "{v}");
    // Bad input: 400 for what is not one JSON object, 422 with the message for bad fields.
    for (body, status, needle) in [
        ("", 400, "not JSON"),
        ("kappa=80", 400, "not JSON"),
        ("[1, 2]", 400, "object"),
        ("{\"kappa\": NaN}", 400, "not JSON"),
        ("{\"kappa\": 1e400}", 400, "not JSON"),
        ("{\"kappa\": \"80\"}", 422, "kappa must be a number"),
        ("{\"kappa\": [1, 2]}", 422, "planar"),
        ("{\"eps\": 0.1}", 422, "missing field \"kappa\""),
        ("{\"kappa\": 1, \"speed\": 2}", 422, "unknown field \"speed\""),
    ] {
        let r = srv.http("POST", "/api/solve", &[JSON], body).await;
        assert_eq!(r.status, status, "{body:?}: {}", r.body);
        let e = r.json()["error"].as_str().unwrap().to_string();
        assert!(e.contains(needle), "{body:?}: {e}");
    }
    assert_eq!(srv.fake.command_count(), 0, "a dry run reaches no controller");
    srv.stop().await;
}

/// `"resolver"` in a `POST /api/solve` body picks the resolver of that dry run, as
/// `solve --resolver` does; the running configuration is untouched.
#[tokio::test]
async fn solve_takes_a_resolver_for_the_dry_run() {
    let srv = Server::start().await;
    let cfg = Config::default_config();
    let mut min_norm = Model::from_config(&cfg, Some(tendon_teleop::ResolverKind::MinNorm)).unwrap();
    let line = r#"{"kappa": 80.0, "eps": 0.1}"#;
    let expect = serde_json::to_string(&SolveOutput::new(
        &solve_line(&mut min_norm, line).unwrap(),
        tendon_teleop::ResolverKind::MinNorm,
    ))
    .unwrap();
    let r = srv.http("POST", "/api/solve", &[JSON], r#"{"kappa": 80.0, "eps": 0.1, "resolver": "min-norm"}"#).await;
    assert_eq!(r.status, 200, "{}", r.body);
    assert_eq!(r.body, expect);
    // Min-norm's extensor goes negative past 66.7 1/m (Fig. 12(a)); minimax's never does.
    assert!(r.json()["tensions"][0].as_f64().unwrap() < 0.0, "{}", r.body);
    for (body, needle) in [
        (r#"{"kappa": 40, "resolver": "unique"}"#, "this design has 3 tendons"),
        (r#"{"kappa": 40, "resolver": "fastest"}"#, "unknown resolver"),
        (r#"{"kappa": 40, "resolver": 2}"#, "resolver must be a string"),
    ] {
        let r = srv.http("POST", "/api/solve", &[JSON], body).await;
        assert_eq!(r.status, 422, "{body}: {}", r.body);
        assert!(r.json()["error"].as_str().unwrap().contains(needle), "{body}: {}", r.body);
    }
    let running = srv.http("GET", "/api/config", &[], "").await.json();
    assert_eq!(running["controller"]["resolver"], "minimax");
    let v = srv.http("POST", "/api/solve", &[JSON], line).await.json();
    assert_eq!(v["resolver"], "minimax");
    srv.stop().await;
}

#[tokio::test]
async fn feasibility_planar_and_spatial() {
    let srv = Server::start().await;
    let v = srv.http("GET", "/api/feasibility", &[], "").await.json();
    assert_eq!(v["spatial"], false);
    assert_eq!(v["max_curvature"], 100.0);
    assert_eq!(v["default_eps"], 0.1);
    let k: Vec<f64> = v["kappa"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert_eq!((k[0], *k.last().unwrap(), k.len()), (-100.0, 100.0, 201));
    let i80 = k.iter().position(|x| (x - 80.0).abs() < 1e-9).unwrap();
    // Eq. (33) for the Fig. 11 design: eps_min = Kb |kappa| / (Ka d_max) = 1e-4 * 80 / (100 * 1e-3) = 0.08;
    // an antagonistic pair exists, so eps has no upper bound (null).
    assert!((v["eps_min"][i80].as_f64().unwrap() - 0.08).abs() < 1e-12, "{}", v["eps_min"][i80]);
    assert_eq!(v["eps_max"][i80], Value::Null);
    assert_eq!(v["producible"][i80], true);
    assert!((v["eps_min"][100].as_f64().unwrap()).abs() < 1e-12, "eps_min(0) = 0");

    // The experimental catheter (four tendons, spatial): per direction, every direction producible.
    let cat = Config::from_toml_str(include_str!("../../config/catheter.toml")).unwrap();
    let srv2 = Server::start_with(cat, ServerOptions::default()).await;
    let v = srv2.http("GET", "/api/feasibility", &[], "").await.json();
    assert_eq!(v["spatial"], true);
    let dirs = v["directions"].as_array().unwrap();
    assert_eq!(dirs.len(), 16);
    for d in dirs {
        assert!(d["producible"].as_array().unwrap().iter().all(|p| p == true), "{d}");
        let lo: Vec<f64> = d["eps_min"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert!(lo.windows(2).all(|w| w[1] >= w[0] - 1e-15), "eps_min grows with |kappa|: {lo:?}");
    }
    let (_, hello) = srv2.ws(None).await;
    assert_eq!(hello["spatial"], true);
    assert_eq!(hello["tendons"].as_array().unwrap().len(), 4);
    srv.stop().await;
    srv2.stop().await;
}

#[tokio::test]
async fn metrics_health_and_static_files() {
    let srv = Server::start().await;
    let mut op = srv.operator().await;
    send_json(&mut op, &json!({"type": "command", "kappa": 10.0, "seq": 1})).await;
    assert!(eventually(Duration::from_secs(5), || srv.fake.command_count() == 1).await);
    let h = srv.http("GET", "/healthz", &[], "").await;
    assert_eq!((h.status, h.body.as_str()), (200, "ok"));
    let m = srv.http("GET", "/metrics", &[], "").await;
    assert_eq!(m.status, 200);
    assert!(m.header("content-type").unwrap().starts_with("text/plain"));
    let value = |name: &str| -> f64 {
        let line =
            m.body.lines().find(|l| l.starts_with(name) && !l.starts_with('#')).unwrap_or_else(|| panic!("{name}"));
        line.rsplit(' ').next().unwrap().parse().unwrap()
    };
    for name in [
        "tendon_teleop_loop_jitter_us{quantile=\"0.5\"}",
        "tendon_teleop_loop_jitter_us{quantile=\"0.99\"}",
        "tendon_teleop_loop_overruns_total",
        "tendon_teleop_loop_cycles_total",
        "tendon_teleop_can_frames_sent_total",
        "tendon_teleop_can_frames_received_total",
        "tendon_teleop_faults_total",
        "tendon_teleop_http_requests_total",
    ] {
        value(name);
    }
    assert_eq!(value("tendon_teleop_ws_clients "), 1.0);
    assert_eq!(value("tendon_teleop_ws_commands_total"), 1.0);
    assert!(value("tendon_teleop_http_requests_total") >= 3.0, "upgrade, healthz, metrics");
    // Every sample has # HELP and # TYPE lines.
    let types = m.body.lines().filter(|l| l.starts_with("# TYPE")).count();
    assert!(types >= 12, "{}", m.body);

    // The dashboard from web/ (the tests run in the crate root), and JSON 404s.
    let page = srv.http("GET", "/", &[], "").await;
    assert_eq!(page.status, 200);
    assert!(page.header("content-type").unwrap().starts_with("text/html"));
    assert!(page.body.contains("tendon-teleop"));
    let missing = srv.http("GET", "/no/such/file", &[], "").await;
    assert_eq!(missing.status, 404);
    assert_eq!(missing.json()["error"], "not found");
    assert_eq!(srv.http("GET", "/api/nothing", &[], "").await.status, 404);
    srv.stop().await;

    // No web directory: the compiled-in page.
    let opts = ServerOptions { web_dir: "/nonexistent/web".into(), ..Default::default() };
    let srv = Server::start_with(Config::default_config(), opts).await;
    let page = srv.http("GET", "/", &[], "").await;
    assert_eq!(page.status, 200);
    assert!(page.body.contains("tendon-teleop"));
    assert_eq!(srv.http("GET", "/index.css", &[], "").await.status, 404);
    srv.stop().await;
}

/// The dashboard's ES modules: served as JavaScript from the web directory and, without
/// one, compiled in; every file of `web/` (HTML, CSS, JS) is compiled in, byte for byte.
#[tokio::test]
async fn dashboard_modules_are_served_as_javascript() {
    let js = |r: &Response| r.header("content-type").is_some_and(|t| t.starts_with("text/javascript"));
    let srv = Server::start().await;
    let main = srv.http("GET", "/js/main.js", &[], "").await;
    assert_eq!(main.status, 200);
    assert!(js(&main), "{:?}", main.header("content-type"));
    assert_eq!(main.body, std::fs::read_to_string("web/js/main.js").unwrap());
    srv.stop().await;

    let opts = ServerOptions { web_dir: "/nonexistent/web".into(), ..Default::default() };
    let srv = Server::start_with(Config::default_config(), opts).await;
    let main = srv.http("GET", "/js/main.js", &[], "").await;
    assert_eq!(main.status, 200);
    assert!(js(&main), "{:?}", main.header("content-type"));
    let mut files = vec![];
    for dir in ["web", "web/js"] {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "js" || x == "css" || x == "html") {
                files.push(p);
            }
        }
    }
    assert!(files.len() >= 4, "{files:?}");
    for p in files {
        let url = format!("/{}", p.strip_prefix("web").unwrap().display());
        let r = srv.http("GET", &url, &[], "").await;
        assert_eq!(r.status, 200, "{url} is not compiled in (src/server/assets.rs)");
        assert_eq!(r.body, std::fs::read_to_string(&p).unwrap(), "{url}");
        let want = match p.extension().unwrap().to_str().unwrap() {
            "js" => "text/javascript",
            "css" => "text/css",
            _ => "text/html",
        };
        assert!(r.header("content-type").unwrap().starts_with(want), "{url}: {:?}", r.header("content-type"));
    }
    srv.stop().await;
}

/// A two-section design over REST: `POST /api/solve` takes the sections form and answers
/// with it, a one-section command is refused by name, GET -> PUT of the configuration
/// round-trips the sections list, and the feasible region comes section by section.
#[tokio::test]
async fn two_sections_over_rest() {
    let cfg = Config::load(std::path::Path::new("config/two-section.toml")).unwrap();
    let srv = Server::start_with(cfg, ServerOptions::default()).await;
    let line = r#"{"sections": [{"kappa": [20.0, 0.0]}, {"kappa": [0.0, 40.0], "eps": 0.01}]}"#;
    let v = srv.http("POST", "/api/solve", &[JSON], line).await.json();
    assert_eq!(v["tensions"].as_array().unwrap().len(), 8, "{v}");
    assert_eq!(v["q"]["sections"][1]["kappa"], json!([0.0, 40.0]), "{v}");
    let r = srv.http("POST", "/api/solve", &[JSON], r#"{"kappa": [20.0, 0.0]}"#).await;
    assert_eq!(r.status, 422, "{}", r.body);
    assert!(r.body.contains("2 sections"), "{}", r.body);
    let doc = srv.http("GET", "/api/config", &[], "").await.body;
    assert!(doc.contains("\"sections\""), "{doc}");
    let put = srv.http("PUT", "/api/config", &[JSON, BEARER], &doc).await;
    assert_eq!(put.status, 200, "{}", put.body);
    assert_eq!(srv.http("GET", "/api/config", &[], "").await.body, doc);
    // Where a tendon ends changes the shape of every command: not while the drives are enabled.
    let moved = with(&serde_json::from_str(&doc).unwrap(), &["manipulator", "tendons", "7", "section"], json!(1));
    let r = srv.http("PUT", "/api/config", &[JSON, BEARER], &moved.to_string()).await;
    assert_eq!(r.status, 409, "{}", r.body);
    assert!(r.body.contains("sections"), "{}", r.body);
    assert_eq!(srv.http("GET", "/api/config", &[], "").await.body, doc);
    // Its drives' buses: an index without an interface is a 422 by key path; moving a drive
    // to another bus, or renaming a bus, needs a restart.
    let doc_v: Value = serde_json::from_str(&doc).unwrap();
    let past = with(&doc_v, &["manipulator", "tendons", "7", "bus"], json!(5));
    let r = srv.http("PUT", "/api/config", &[JSON, BEARER], &past.to_string()).await;
    assert_eq!(r.status, 422, "{}", r.body);
    assert!(r.body.contains("manipulator.tendons[7].bus") && r.body.contains("0 to 2"), "{}", r.body);
    let moved = with(&doc_v, &["manipulator", "tendons", "7", "bus"], json!(1));
    let moved = with(&moved, &["manipulator", "tendons", "3", "bus"], json!(2));
    let r = srv.http("PUT", "/api/config", &[JSON, BEARER], &moved.to_string()).await;
    assert_eq!(r.status, 409, "{}", r.body);
    assert!(r.body.contains("manipulator.tendons[].bus"), "{}", r.body);
    let renamed = with(&doc_v, &["can", "interfaces"], json!(["can0", "can1", "can7"]));
    let r = srv.http("PUT", "/api/config", &[JSON, BEARER], &renamed.to_string()).await;
    assert_eq!(r.status, 409, "{}", r.body);
    assert!(r.body.contains("can.interfaces"), "{}", r.body);
    assert_eq!(srv.http("GET", "/api/config", &[], "").await.body, doc);
    let f = srv.http("GET", "/api/feasibility", &[], "").await.json();
    let sections = f["sections"].as_array().expect("one region per section");
    assert_eq!(sections.len(), 2);
    assert_eq!(sections[0]["max_curvature"], 40.0);
    assert_eq!(sections[1]["max_curvature"], 80.0);
    assert_eq!(sections[1]["directions"].as_array().unwrap().len(), 16);
    srv.stop().await;
}

/// `GET /api/openapi.json`: an OpenAPI 3 document that lists every route of the router
/// (read from `src/server/router.rs`) with each of its methods, and the Bearer scheme the
/// token-guarded ones name.
#[tokio::test]
async fn openapi_lists_every_route_with_its_methods() {
    let srv = Server::start().await;
    let r = srv.http("GET", "/api/openapi.json", &[], "").await;
    assert_eq!(r.status, 200);
    let doc = r.json();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."), "{}", doc["openapi"]);
    let router = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/src/server/router.rs")).unwrap();
    let mut routes = 0;
    for line in router.lines().map(str::trim).filter(|l| l.starts_with(".route(\"")) {
        let path = line.split('"').nth(1).unwrap();
        let item = &doc["paths"][path];
        assert!(item.is_object(), "{path} is not in /api/openapi.json: {}", doc["paths"]);
        for method in ["get", "put", "post", "delete", "patch"] {
            let routed = line.contains(&format!("{method}(")) || line.contains(&format!(".{method}("));
            assert_eq!(routed, item.get(method).is_some(), "{path} {method}: routed {routed}, documented {item}");
        }
        routes += 1;
    }
    assert!(routes >= 11, "{routes} routes read from router.rs");
    assert_eq!(doc["paths"].as_object().unwrap().len(), routes, "documented paths that are not routed");
    assert_eq!(doc["components"]["securitySchemes"]["bearer"]["scheme"], "bearer");
    assert_eq!(doc["paths"]["/api/config"]["put"]["security"][0]["bearer"], json!([]));
    srv.stop().await;
}
