//! `PUT /api/config` and the configuration file (`server.persist_config`): the answer says
//! whether the change was written back; with persistence on, the real binary writes the
//! change into its `--config` file in place (comments kept, `--bind`'s address kept out)
//! and starts again with it; a file that cannot be written is said, with the reason, while
//! the change still applies; without a file, or with persistence off, the answer says so.

use crate::common::{Proc, free_port};
use crate::support::*;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tendon_teleop::config::{Config, DEFAULT_TOML};
use tendon_teleop::server::ServerOptions;

/// The compiled-in default with `server.persist_config = persist` (its comment as it is).
fn default_with(persist: bool) -> String {
    assert!(DEFAULT_TOML.contains("\npersist_config = false "), "the default documents persist_config");
    DEFAULT_TOML.replace("\npersist_config = false ", &format!("\npersist_config = {persist} "))
}

/// The comment lines of a TOML text, trimmed.
fn comments(text: &str) -> Vec<&str> {
    text.lines().map(str::trim).filter(|l| l.starts_with('#')).collect()
}

/// `serve --config file --bind 127.0.0.1:port` on the virtual bus, once `/healthz` answers.
async fn serve(file: &Path, port: u16) -> Proc {
    let mut p = Proc::spawn(
        "serve",
        Command::new(env!("CARGO_BIN_EXE_tendon-teleop"))
            .args(["serve", "--config", file.to_str().unwrap(), "--bind", &format!("127.0.0.1:{port}")])
            .args(["--can", "virtual"])
            .env("TENDON_TELEOP_TOKEN", TOKEN)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit()),
    );
    let addr = format!("127.0.0.1:{port}").parse().unwrap();
    let t0 = Instant::now();
    loop {
        p.assert_running();
        if tokio::net::TcpStream::connect(addr).await.is_ok()
            && http(addr, "GET", "/healthz", &[], "").await.status == 200
        {
            return p;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "serve did not come up");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The real binary with persistence on: a PUT's answer says it was written; the file holds
/// the new values in place with every comment, and the address the command line gave stays
/// out of it; a restart on the file runs the changed configuration.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_put_is_written_into_the_config_file_and_survives_a_restart() {
    settle_disk();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("rig.toml");
    let original = default_with(true);
    std::fs::write(&file, &original).unwrap();
    let port = free_port();
    let addr = format!("127.0.0.1:{port}").parse().unwrap();
    let mut srv = serve(&file, port).await;
    let old = http(addr, "GET", "/api/config", &[], "").await.json();
    assert_eq!(old["server"]["persist_config"], true, "{old}");
    assert_eq!(old["server"]["bind"], format!("127.0.0.1:{port}"));
    let mut new = with(&old, &["controller", "max_curvature"], json!(80.0));
    new = with(&new, &["controller", "feedback"], json!("integral"));
    new = with(&new, &["manipulator", "tendons", "1", "stiffness"], json!(4000.0));
    let r = http(addr, "PUT", "/api/config", &[JSON, BEARER], &new.to_string()).await;
    assert_eq!(r.status, 200, "{}", r.body);
    let v = r.json();
    assert_eq!(v["persisted"], true, "{v}");
    assert_eq!(v["config"], new);
    let shown = std::fs::canonicalize(&file).unwrap().display().to_string();
    assert_eq!(v["note"], format!("written to {shown}"), "{v}");

    // The file: the new values, every comment, the file's own address; nothing left beside it.
    let text = std::fs::read_to_string(&file).unwrap();
    let reread = Config::from_toml_str(&text).unwrap();
    assert_eq!(reread.controller.max_curvature, 80.0);
    assert_eq!(reread.controller.feedback.name(), "integral");
    assert_eq!(reread.manipulator.tendons[1].stiffness, 4000.0);
    assert_eq!(comments(&text), comments(&original), "every comment kept, in order");
    assert!(text.contains("max_curvature = 80.0        # [1/m], [1e-3, 1e4]"), "{text}");
    assert!(text.contains("\npersist_config = true       # optional (false): true writes"), "{text}");
    assert_eq!(reread.server.bind, "127.0.0.1:8080", "--bind's address stays out of the file");
    assert_eq!(reread.server.allowed_origins, Config::default_config().server.allowed_origins);
    let mut names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    names.sort();
    assert_eq!(names, vec![std::ffi::OsString::from("rig.toml")], "no temporary file left");
    // The same document again: nothing to write, and the answer says so.
    let again = http(addr, "PUT", "/api/config", &[JSON, BEARER], &new.to_string()).await.json();
    assert_eq!(again["persisted"], true, "{again}");
    assert!(again["note"].as_str().unwrap().contains("needs no write"), "{again}");

    // A restart on the same file runs the changed configuration.
    let st = srv.signal_and_wait(libc::SIGTERM, Duration::from_secs(20)).await;
    assert!(st.success(), "{st}");
    let _srv = serve(&file, port).await;
    assert_eq!(http(addr, "GET", "/api/config", &[], "").await.json(), new, "the restart keeps the change");
}

/// Make `dir` refuse new files, even to root (the immutable attribute, where the
/// filesystem has it); false when that cannot be done here.
fn read_only(dir: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o555)).unwrap();
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        let _ = Command::new("chattr").arg("+i").arg(dir).status();
    }
    let probe = dir.join("probe");
    let refused = std::fs::write(&probe, "x").is_err();
    let _ = std::fs::remove_file(&probe);
    refused
}

/// Undo [`read_only`], so the temporary directory can be removed.
fn writable(dir: &Path) {
    use std::os::unix::fs::PermissionsExt;
    // SAFETY: as above.
    if unsafe { libc::geteuid() } == 0 {
        let _ = Command::new("chattr").arg("-i").arg(dir).status();
    }
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755)).unwrap();
}

/// A server on `cfg` whose `--config` file is `file`.
/// Flush the machine's dirty pages before a test whose write must finish within the
/// server's 3 s: right after a fresh build, the fsync of a small file can wait seconds for
/// gigabytes of object files to reach the disk (the answer then says "not written yet",
/// truthfully, and the test would fail on the disk, not on the server).
fn settle_disk() {
    // SAFETY: sync(2) takes no arguments and cannot fail.
    unsafe { libc::sync() };
}

async fn start_on(cfg: Config, file: Option<PathBuf>) -> Server {
    Server::start_with(cfg, ServerOptions { config_file: file, ..ServerOptions::default() }).await
}

/// A PUT of `doc`: its status must be 200; the answer.
async fn put(srv: &Server, doc: &Value) -> Value {
    let r = srv.http("PUT", "/api/config", &[JSON, BEARER], &doc.to_string()).await;
    assert_eq!(r.status, 200, "{}", r.body);
    r.json()
}

/// A directory that refuses the write: `persisted: false` with the reason, the file as it
/// was, the change in force all the same (GET and the controller have it).
#[tokio::test]
async fn a_failed_write_is_said_and_the_change_still_applies() {
    settle_disk();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("rig.toml");
    let original = default_with(true);
    std::fs::write(&file, &original).unwrap();
    let cfg = Config::from_toml_str(&original).unwrap();
    let srv = start_on(cfg, Some(file.clone())).await;
    let old = srv.http("GET", "/api/config", &[], "").await.json();
    let new = with(&old, &["controller", "max_curvature"], json!(70.0));
    if !read_only(dir.path()) {
        writable(dir.path());
        eprintln!("SKIPPED: this filesystem cannot make a directory refuse root's writes (chattr +i)");
        return;
    }
    let v = put(&srv, &new).await;
    writable(dir.path());
    assert_eq!(v["persisted"], false, "{v}");
    let note = v["note"].as_str().unwrap();
    assert!(note.starts_with("not written: cannot write ") && note.contains("rig.toml"), "{note}");
    assert!(note.contains("not permitted") || note.contains("denied"), "the reason: {note}");
    assert!(note.ends_with("the change applies now and is lost at restart"), "{note}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), original, "the file as it was");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left");
    assert_eq!(srv.http("GET", "/api/config", &[], "").await.json(), new, "the change is in force");
    assert_eq!(srv.state.config().controller.max_curvature, 70.0);
    assert_eq!(srv.fake.swap_count(), 1);
    // Writable again: the next change is written (and only what it changes).
    let newer = with(&new, &["controller", "min_tension"], json!(0.5));
    let v = put(&srv, &newer).await;
    assert_eq!(v["persisted"], true, "{v}");
    let reread = Config::load(&file).unwrap();
    assert_eq!(reread.controller.min_tension, 0.5);
    assert_eq!(reread.controller.max_curvature, 100.0, "the change not written before is not written now");
    srv.stop().await;
}

/// Without a file, with persistence off, or with a file that no longer loads: nothing is
/// written, and the answer says why; turning persistence on through PUT writes that change.
#[tokio::test]
async fn without_a_file_or_with_persistence_off_the_answer_says_so() {
    settle_disk();
    let srv = Server::start().await;
    let old = srv.http("GET", "/api/config", &[], "").await.json();
    assert_eq!(old["server"]["persist_config"], false, "off by default");
    let v = put(&srv, &with(&old, &["server", "persist_config"], json!(true))).await;
    assert_eq!(v["persisted"], false, "{v}");
    assert_eq!(
        v["note"],
        "not written to a file: the server runs without --config, so the change applies now and is lost at restart"
    );
    srv.stop().await;

    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("rig.toml");
    std::fs::write(&file, DEFAULT_TOML).unwrap();
    let srv = start_on(Config::default_config(), Some(file.clone())).await;
    let v = put(&srv, &with(&old, &["controller", "max_curvature"], json!(90.0))).await;
    assert_eq!(v["persisted"], false, "{v}");
    assert!(v["note"].as_str().unwrap().contains("server.persist_config is false"), "{v}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), DEFAULT_TOML, "not written");
    // The change that turns it on is written, itself included.
    let on = with(&old, &["server", "persist_config"], json!(true));
    let v = put(&srv, &on).await;
    assert_eq!(v["persisted"], true, "{v}");
    let reread = Config::load(&file).unwrap();
    assert!(reread.server.persist_config);
    assert_eq!(comments(&std::fs::read_to_string(&file).unwrap()), comments(DEFAULT_TOML));
    // A file broken by hand since: left alone, and said.
    std::fs::write(&file, DEFAULT_TOML.replace("rate_hz = 1000", "rate_hz = 0")).unwrap();
    let v = put(&srv, &with(&on, &["controller", "max_curvature"], json!(60.0))).await;
    assert_eq!(v["persisted"], false, "{v}");
    let note = v["note"].as_str().unwrap();
    assert!(note.contains("does not load as it is now") && note.contains("controller.rate_hz"), "{note}");
    assert_eq!(srv.state.config().controller.max_curvature, 60.0, "the change applies");
    srv.stop().await;
}

/// `server.persist_config` is a boolean, refused by key path otherwise, in TOML and in JSON;
/// PUT needs it like every key GET returns.
#[test]
fn persist_config_is_a_checked_boolean() {
    let bad = default_with(true).replace("persist_config = true", "persist_config = \"yes\"");
    let e = Config::from_toml_str(&bad).unwrap_err().issues();
    assert_eq!(e[0].path, "server.persist_config", "{e:?}");
    let doc = serde_json::to_value(Config::default_config()).unwrap();
    let e = Config::from_json_str(&with(&doc, &["server", "persist_config"], json!(1)).to_string()).unwrap_err();
    assert_eq!(e.issues()[0].path, "server.persist_config", "{e:?}");
    let e = Config::from_json_str(&without(&doc, &["server", "persist_config"]).to_string()).unwrap_err();
    assert_eq!(e.issues()[0].path, "server.persist_config", "{e:?}");
    assert!(Config::from_toml_str(&default_with(true)).unwrap().server.persist_config);
}
