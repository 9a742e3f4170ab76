//! The offline command line as a user runs it: `solve`, `forward`,
//! `check-config`, `config-keys` and `sweep` through the real binary, good lines and bad.

use serde_json::Value;
use std::io::Write;
use std::process::{Command, Stdio};

use crate::common;

fn run(args: &[&str], stdin: &str) -> (i32, String, String) {
    common::run_binary(args, stdin.as_bytes())
}

fn json_lines(s: &str) -> Vec<Value> {
    s.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn solve_gives_the_paper_numbers() {
    // Fig. 12(b) at kappa = 80: M = 8 N >= F/2, so extensor 0, centre F - M = 2, flexor M = 8.
    let (code, out, _) = run(&["solve"], "{\"kappa\": 80.0, \"eps\": 0.1}\n{\"kappa\": 80.0}\n");
    assert_eq!(code, 0);
    let v = json_lines(&out);
    assert_eq!(v.len(), 2);
    for o in &v {
        let t: Vec<f64> = o["tensions"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert!((t[0]).abs() < 1e-12 && (t[1] - 2.0).abs() < 1e-12 && (t[2] - 8.0).abs() < 1e-12, "{t:?}");
        assert_eq!(o["resolver"], "minimax");
        assert_eq!(o["clipped"], false);
        assert_eq!(o["q"]["eps"], 0.1);
        assert_eq!(o["counts"].as_array().unwrap().len(), 3);
    }
    // eps below eps_min(80) = 8 % is raised (eq. 33).
    let (_, out, _) = run(&["solve", "--resolver", "min-norm"], "{\"kappa\": 80.0, \"eps\": 0.05}\n");
    let o = &json_lines(&out)[0];
    assert_eq!(o["clipped"], true);
    assert!((o["q"]["eps"].as_f64().unwrap() - 0.08).abs() < 1e-15);
    assert_eq!(o["q_des"]["eps"], 0.05);
    assert_eq!(o["resolver"], "min-norm");
}

#[test]
fn every_bad_solve_line_is_named_and_the_batch_goes_on() {
    let bad = [
        ("not json", "not JSON"),
        ("{\"eps\": 0.1}", "missing field \"kappa\""),
        ("{\"kappa\": NaN}", "not JSON"),
        ("{\"kappa\": Infinity}", "not JSON"),
        ("{\"kappa\": 1e400}", "not JSON"),
        ("{\"kappa\": \"80\"}", "kappa must be a number"),
        ("{\"kappa\": [1.0, 2.0]}", "planar"),
        ("{\"kappa\": 10, \"eps\": \"x\"}", "eps must be a number"),
        ("{\"kappa\": 10, \"epsilon\": 0.1}", "unknown field"),
        ("[1, 2]", "expected a JSON object"),
        ("{\"kappa\": null}", "kappa must be a number"),
    ];
    let mut input = String::new();
    for (i, (line, _)) in bad.iter().enumerate() {
        input += line;
        input += "\n";
        if i % 3 == 0 {
            input += "{\"kappa\": 10.0}\n";
        }
    }
    let (code, out, _) = run(&["solve"], &input);
    assert_eq!(code, 0);
    let v = json_lines(&out);
    let errors: Vec<&Value> = v.iter().filter(|o| o.get("error").is_some()).collect();
    assert_eq!(errors.len(), bad.len());
    assert_eq!(v.len() - errors.len(), 4, "good lines between bad ones are still solved");
    let mut line_no = 0;
    for (i, (_, want)) in bad.iter().enumerate() {
        line_no += 1;
        let e = errors[i];
        assert_eq!(e["line"], line_no, "{e}");
        assert!(e["error"].as_str().unwrap().contains(want), "line {line_no}: {e} should mention {want:?}");
        if i % 3 == 0 {
            line_no += 1;
        }
    }
}

#[test]
fn spatial_commands_need_a_spatial_design() {
    let (_, out, _) = run(
        &["solve", "--config", "config/catheter.toml"],
        "{\"kappa\": 10.0}\n{\"kappa\": [10.0]}\n{\"kappa\": [30.0, -20.0]}\n",
    );
    let v = json_lines(&out);
    assert!(v[0]["error"].as_str().unwrap().contains("spatial"));
    assert!(v[1]["error"].as_str().unwrap().contains("got 1 values"));
    assert_eq!(v[2]["q"]["kappa"].as_array().unwrap().len(), 2);
    assert_eq!(v[2]["tensions"].as_array().unwrap().len(), 4);
}

#[test]
fn forward_reports_slack_and_bad_lines() {
    let input = "{\"displacements\": [0.0, 0.002, 0.004]}\n{\"displacements\": [0.1]}\n{\"displacements\": [1, \"a\", 2]}\n{}\n";
    let (code, out, _) = run(&["forward"], input);
    assert_eq!(code, 0);
    let v = json_lines(&out);
    assert_eq!(v[0]["slack"][0], true, "{}", v[0]);
    assert!(v[0]["q"]["kappa"].as_f64().unwrap() > 0.0);
    assert!(v[1]["error"].as_str().unwrap().contains("one value per tendon"));
    assert!(v[2]["error"].as_str().unwrap().contains("displacements[1]"));
    assert!(v[3]["error"].as_str().unwrap().contains("missing field"));
    assert_eq!(v[3]["line"], 4);
}

#[test]
fn check_config_names_every_bad_key_path() {
    let dir = tempfile::tempdir().unwrap();
    let bad = include_str!("../../config/fig11.toml")
        .replacen("stiffness = 5000.0           # Kt [N]", "stiffness = -5.0", 1)
        .replacen("position = 0.0\n", "position = 0.0\nlength_typo = 3\n", 1);
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, &bad).unwrap();
    let (code, _, err) = run(&["check-config", p.to_str().unwrap()], "");
    assert_ne!(code, 0);
    assert!(err.contains("manipulator.tendons[1]") && err.contains("length_typo"), "{err}");
    // Value errors, all at once, each by key path.
    let bad = include_str!("../../config/fig11.toml")
        .replacen("stiffness = 5000.0           # Kt [N]", "stiffness = -5.0", 1)
        .replace("telemetry_hz = 30", "telemetry_hz = 0")
        .replace("rate_hz = 1000", "rate_hz = 1200");
    std::fs::write(&p, &bad).unwrap();
    let (code, _, err) = run(&["check-config", p.to_str().unwrap()], "");
    assert_eq!(code, 2);
    assert!(err.contains("manipulator.tendons[0].stiffness"), "{err}");
    assert!(err.contains("server.telemetry_hz"), "{err}");
    assert!(err.contains("controller.rate_hz") && err.contains("86.9 %"), "bus load named: {err}");
    let (code, out, _) = run(&["check-config", "config/fig11.toml"], "");
    assert_eq!(code, 0);
    assert!(out.contains("72.4 %") && out.contains("1.000000e-3 m"), "{out}");
}

/// `config-keys` prints the reference of `docs/src/config-keys.md`, and with `--json` the
/// table `GET /api/config/keys` serves.
#[test]
fn config_keys_prints_the_reference() {
    let (code, out, err) = run(&["config-keys"], "");
    assert_eq!(code, 0, "{err}");
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/src/config-keys.md")).unwrap();
    assert_eq!(out, doc, "regenerate docs/src/config-keys.md: cargo run -q -- config-keys > docs/src/config-keys.md");
    assert!(out.contains("| `controller.max_tip_step` | m | [1e-6, 0.1] | 5e-3 |"), "{out}");
    let (code, out, err) = run(&["config-keys", "--json"], "");
    assert_eq!(code, 0, "{err}");
    let v: Value = serde_json::from_str(&out).unwrap();
    let step = v["keys"].as_array().unwrap().iter().find(|k| k["path"] == "controller.max_tip_step").unwrap();
    assert_eq!(step["max"], 0.1);
}

#[test]
fn sweep_writes_fig12_csv_and_svg() {
    let dir = tempfile::tempdir().unwrap();
    let (code, _, err) =
        run(&["sweep", "--config", "config/fig12d.toml", "--steps", "21", "--out", dir.path().to_str().unwrap()], "");
    assert_eq!(code, 0, "{err}");
    for stem in ["fig12a_min_norm", "fig12b_minimax", "fig12c_unique", "fig12d_max_tension"] {
        let csv = std::fs::read_to_string(dir.path().join(format!("{stem}.csv"))).unwrap();
        assert_eq!(csv.lines().count(), 22, "{stem}");
        let svg = std::fs::read_to_string(dir.path().join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") || svg.contains("<svg"), "{stem}");
    }
    // (a): min-norm at kappa = 100 leaves the extensor (first column) negative.
    let csv = std::fs::read_to_string(dir.path().join("fig12a_min_norm.csv")).unwrap();
    let last: Vec<f64> = csv.lines().last().unwrap().split(',').map(|x| x.parse().unwrap()).collect();
    assert_eq!(last[0], 100.0);
    assert!(last[1] < 0.0, "{last:?}");
}

/// A user's mistake is one clear message and exit code 2, never a backtrace, even where
/// `RUST_BACKTRACE=1` is set; a failure of the work itself is exit code 1.
#[test]
fn user_mistakes_exit_2_with_a_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let syntax = dir.path().join("syntax.toml");
    std::fs::write(&syntax, "# a comment\n[manipulator\n").unwrap();
    let missing = dir.path().join("missing.toml");
    let script = dir.path().join("script.jsonl");
    std::fs::write(&script, "{\"t\": 0, \"kappa\": 1}\n{\"t\": 0.1, \"kapa\": 1}\n").unwrap();
    let (s, m, sc) = (syntax.to_str().unwrap(), missing.to_str().unwrap(), script.to_str().unwrap());
    // Times past a day: play would wait for them in real time, track simulate up to them.
    let late = dir.path().join("late.jsonl");
    std::fs::write(&late, "{\"t\": 0, \"kappa\": 1}\n{\"t\": 1e300, \"kappa\": 2}\n").unwrap();
    let later = dir.path().join("later.jsonl");
    std::fs::write(&later, "{\"t\": 0, \"kappa\": 1}\n# a comment\n{\"t\": 1e12, \"kappa\": 2}\n").unwrap();
    let ok = dir.path().join("ok.jsonl");
    std::fs::write(&ok, "{\"t\": 0, \"kappa\": 1}\n").unwrap();
    let (late, later, ok) = (late.to_str().unwrap(), later.to_str().unwrap(), ok.to_str().unwrap());
    let two = "config/two-section.toml";
    let cases: [(&[&str], &str); 15] = [
        (&["serve", "--record", "/nonexistent-dir/run.mcap"], "--record: cannot create the recording"),
        (&["serve", "--record", "run.txt"], "must end in .mcap"),
        (
            &["serve", "--config", two, "--can", "socketcan:vcan0"],
            "this design has 3 buses (can.interfaces), so give 3",
        ),
        (&["mock-drives", "--config", two, "--can", "socketcan:vcan0,vcan1"], "so give 3 interfaces"),
        (&["play", "--config", two, "--can", "socketcan:vcan0,,vcan1", sc], "one interface per bus"),
        (&["solve", "--config", m], "cannot read"),
        (&["check-config", m], "cannot read"),
        (&["solve", "--config", s], "line 2, column"),
        (
            &["solve", "--resolver", "fastest"],
            "invalid value 'fastest' for '--resolver <RESOLVER>' [possible values: minimax, min-norm, minimax-lp, unique]",
        ),
        (&["serve", "--bind", "not-an-address"], "expected an address"),
        (&["mock-drives", "--can", "virtual"], "socketcan:IFACE"),
        (&["play", sc], "line 2"),
        // (--seconds 1: the old play ended after a second, exit 0, instead of refusing the line.)
        (&["play", "--seconds", "1", late], "line 2: \"t\" must be a number of seconds in [0, 86400] (a day)"),
        (&["track", later], "line 3: \"t\" must be a number of seconds in [0, 86400] (a day)"),
        (&["play", "--seconds", "1e300", ok], "--seconds must be a number in [0, 86400] (a day)"),
    ];
    for (args, want) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_tendon-teleop"))
            .args(args)
            .env("RUST_BACKTRACE", "1")
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?} should say {want:?}: {err}");
        assert!(!err.contains("backtrace") && !err.contains("panicked"), "{args:?}: {err}");
        assert!(err.lines().count() <= 2, "{args:?}: one clear message, got {err}");
    }
    let good = dir.path().join("good.jsonl");
    std::fs::write(&good, "{\"t\": 0, \"kappa\": 1}\n").unwrap();
    let (code, _, err) = run(&["play", "--can", "socketcan:nonexistent0", good.to_str().unwrap()], "");
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("nonexistent0"), "{err}");
}

/// Every subcommand takes `--config`, before or after its name, and `check-config` takes it
/// as well as its FILE argument.
#[test]
fn config_is_one_flag_everywhere() {
    let line = "{\"kappa\": 40.0, \"eps\": 0.1}\n";
    let (code, out, err) = run(&["--config", "config/fig12d.toml", "solve"], line);
    assert_eq!(code, 0, "{err}");
    assert_eq!(json_lines(&out)[0]["tensions"].as_array().unwrap().len(), 4, "fig12d has four tendons");
    let (code, out, _) = run(&["solve", "--config", "config/fig12d.toml"], line);
    assert_eq!(code, 0);
    assert_eq!(json_lines(&out)[0]["tensions"].as_array().unwrap().len(), 4);
    let (code, out, err) = run(&["check-config", "--config", "config/catheter.toml"], "");
    assert_eq!(code, 0, "{err}");
    assert!(out.starts_with("config/catheter.toml: valid") && out.contains("spatial"), "{out}");
    let (code, out, _) = run(&["check-config"], "");
    assert_eq!(code, 0);
    assert!(out.contains("compiled-in default: valid"), "{out}");
}

/// `unique` works where it applies (the paper's Fig. 12(c) design, shipped as
/// `config/fig12c.toml`) and says why where it does not.
#[test]
fn unique_resolver_has_a_design_and_a_clear_refusal() {
    // Fig. 12(c) by hand: tau_e d_e + tau_f d_f = -Kb kappa, tau_e + tau_f = Ka eps with
    // d = +-1 mm, Kb = 1e-4 N m^2, Ka = 100 N: kappa 40 1/m, eps 0.1 -> tau = [3, 7] N.
    let (code, out, err) = run(&["solve", "--config", "config/fig12c.toml"], "{\"kappa\": 40.0, \"eps\": 0.1}\n");
    assert_eq!(code, 0, "{err}");
    let o = &json_lines(&out)[0];
    assert_eq!(o["resolver"], "unique");
    let t: Vec<f64> = o["tensions"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert!((t[0] - 3.0).abs() < 1e-9 && (t[1] - 7.0).abs() < 1e-9, "{t:?}");
    let (code, _, err) = run(&["solve", "--resolver", "unique"], "");
    assert_eq!(code, 2);
    assert!(err.contains("2 per planar section") && err.contains("this design has 3 tendons"), "{err}");
    for f in
        ["config/fig11.toml", "config/fig12c.toml", "config/fig12d.toml", "config/catheter.toml", "config/ring8.toml"]
    {
        let (code, _, err) = run(&["check-config", f], "");
        assert_eq!(code, 0, "{f}: {err}");
    }
}

#[test]
fn solve_and_forward_refuse_repeated_keys_and_out_of_range_numbers() {
    let input =
        "{\"kappa\": 40, \"kappa\": 10}\n{\"kappa\": 1e307}\n{\"kappa\": 50, \"eps\": 1.6}\n{\"kappa\": 10.0}\n";
    let (code, out, _) = run(&["solve"], input);
    assert_eq!(code, 0);
    let v = json_lines(&out);
    assert!(v[0]["error"].as_str().unwrap().contains("duplicate field \"kappa\""), "{}", v[0]);
    assert!(v[1]["error"].as_str().unwrap().contains("kappa must be between"), "{}", v[1]);
    assert!(v[2]["error"].as_str().unwrap().contains("eps must be"), "{}", v[2]);
    assert_eq!(v[3]["q"]["kappa"], 10.0, "the batch goes on");
    let (_, out, _) = run(&["forward"], "{\"displacements\": [0, 0, 0], \"displacements\": [0, 0.002, 0.004]}\n");
    assert!(json_lines(&out)[0]["error"].as_str().unwrap().contains("duplicate field"), "{out}");
}

/// A reader that goes away (`solve < big | head -1`, `check-config ... | head`) ends the
/// output quietly: exit code 0, no panic, no error line.
#[test]
fn a_closed_stdout_ends_quietly() {
    let lines = "{\"kappa\": 40.0}\n".repeat(200_000);
    for args in [&["solve"][..], &["check-config", "config/catheter.toml"][..]] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_tendon-teleop"))
            .args(args)
            .env("RUST_BACKTRACE", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take()); // the reader is gone before the first line
        let mut stdin = child.stdin.take().unwrap();
        let feed = lines.clone();
        let writer = std::thread::spawn(move || {
            let _ = stdin.write_all(feed.as_bytes()); // the child may stop reading: fine
        });
        let out = child.wait_with_output().unwrap();
        writer.join().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
        assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{args:?}: {err}");
    }
}

/// `sweep` of the two-section catheter: the distal section bends towards +y, the proximal
/// stays straight, and every tendon's tension is drawn: the distal tendons on the -y side
/// pull, and the proximal north tendon takes up their moment on the proximal section.
#[test]
fn sweep_of_one_section_of_a_coupled_design() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let args = ["sweep", "--config", "config/two-section.toml", "--section", "2", "--direction", "90", "--out", out];
    let (code, _, err) = run(&args, "");
    assert_eq!(code, 0, "{err}");
    let csv = std::fs::read_to_string(dir.path().join("fig12b_minimax.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert!(csv.starts_with("kappa_per_m,p-east_N,p-north_N,p-west_N,p-south_N,d-ne_N,d-nw_N,d-sw_N,d-se_N"), "{csv}");
    let (first, last) = (&rows[0], &rows[rows.len() - 1]);
    assert!(last[7] > first[7] + 1.0 && last[8] > first[8] + 1.0, "d-sw, d-se pull: {first:?} -> {last:?}");
    assert!(last[2] > first[2] + 1.0, "p-north takes up the distal moment: {first:?} -> {last:?}");
    let (code, _, err) = run(&["sweep", "--config", "config/two-section.toml", "--section", "3", "--out", out], "");
    assert_eq!(code, 2);
    assert!(err.contains("sections 1..=2"), "{err}");
}

#[test]
fn solve_forward_and_ik_say_which_line_is_not_text_and_go_on() {
    for (args, good) in [
        (vec!["solve"], "{\"kappa\": 10.0}"),
        (vec!["forward"], "{\"displacements\": [0, 0, 0]}"),
        (vec!["ik", "--config", "config/two-section.toml"], "{\"tip\": [0.0, 0.0, 0.09]}"),
    ] {
        // Line 1 is not UTF-8, line 2 blank, line 3 a NUL then text (UTF-8: a parse error,
        // not a decoding one), line 4 good.
        let input = [b"\xff\xfe{\n\n\x00{}\n".as_slice(), good.as_bytes(), b"\n"].concat();
        let (code, out, _) = common::run_binary(&args, &input);
        assert_eq!(code, 0, "{args:?}");
        let v = json_lines(&out);
        assert_eq!(v.len(), 3, "{args:?}: {out}");
        assert_eq!(v[0]["error"], "line is not UTF-8 text", "{args:?}");
        assert_eq!(v[0]["line"], 1);
        assert_eq!(v[1]["line"], 3);
        assert_ne!(v[1]["error"], "line is not UTF-8 text", "{args:?}: a NUL is text");
        assert!(v[2].get("error").is_none(), "{args:?}: {}", v[2]);
    }
}

/// Every subcommand's `--help` ends with one example line that names the binary and the
/// subcommand.
#[test]
fn every_help_ends_with_an_example() {
    let subcommands = [
        "serve",
        "solve",
        "forward",
        "ik",
        "sweep",
        "check-config",
        "config-keys",
        "bench",
        "play",
        "track",
        "replay",
        "export",
        "identify",
        "mock-drives",
    ];
    let (code, top, _) = run(&["--help"], "");
    assert_eq!(code, 0);
    for s in subcommands {
        assert!(top.contains(&format!("  {s} ")), "--help lists {s}: {top}");
        let (code, help, err) = run(&[s, "--help"], "");
        assert_eq!(code, 0, "{s} --help: {err}");
        let lines: Vec<&str> = help.lines().filter(|l| !l.trim().is_empty()).collect();
        let n = lines.len();
        assert!(n >= 2 && lines[n - 2] == "Example:", "{s} --help ends without an example:\n{help}");
        assert!(lines[n - 1].trim_start().contains(&format!("tendon-teleop {s}")), "{s}: {}", lines[n - 1]);
    }
    let (_, help, _) = run(&["bench", "loop", "--help"], "");
    assert!(help.trim_end().ends_with("tendon-teleop bench loop --seconds 10 --record loop.mcap"), "{help}");
}

/// `drive.eds`, relative to the configuration file: `check-config` says the shipped EDS
/// fits; an EDS that lacks an object, has a wrong type, a read-only object the master
/// writes or an object it maps that is not mappable is exit 2, naming the object and the
/// file, for `check-config` and for `serve` before anything starts; a missing file too.
#[test]
fn check_config_and_serve_check_the_drives_eds() {
    let dir = tempfile::tempdir().unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    let with_eds = |eds: &str| {
        let text =
            include_str!("../../config/fig11.toml").replacen("[drive]\n", &format!("[drive]\neds = {eds:?}\n"), 1);
        let p = dir.path().join("drives.toml");
        std::fs::write(&p, text).unwrap();
        p
    };
    std::fs::copy(format!("{root}/config/eds/tendon-teleop-sim-drive.eds"), dir.path().join("sim.eds")).unwrap();
    let p = with_eds("sim.eds");
    let (code, out, err) = run(&["check-config", p.to_str().unwrap()], "");
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("sim.eds: every object the master uses fits"), "{out}");
    let cases = [
        ("missing-object.eds", "object 0x60C2:1 (interpolation time period) is missing; the master writes it"),
        ("wrong-type.eds", "object 0x1017:0 (producer heartbeat time) has data type"),
        ("read-only.eds", "is read-only; the master writes it"),
        ("not-mappable.eds", "is not PDO-mappable; the master maps it into"),
    ];
    for (file, says) in cases {
        let p = with_eds(&format!("{root}/tests/data/eds/{file}"));
        for args in [vec!["check-config", p.to_str().unwrap()], vec!["--config", p.to_str().unwrap(), "serve"]] {
            let (code, _, err) = run(&args, "");
            assert_eq!(code, 2, "{args:?} with {file}: {err}");
            assert!(err.contains(file) && err.contains(says), "{file}: {err}");
            assert!(!err.contains("panicked") && !err.contains("stack backtrace"), "{err}");
        }
    }
    let p = with_eds("nowhere.eds");
    let (code, _, err) = run(&["check-config", p.to_str().unwrap()], "");
    assert_eq!(code, 2);
    assert!(err.contains("drive.eds") && err.contains("nowhere.eds"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");

    // A tendon's own EDS: checked too, named by its key; the others' file once.
    let text = std::fs::read_to_string(with_eds("sim.eds")).unwrap();
    let second = text.match_indices("[[manipulator.tendons]]").nth(1).expect("a second tendon").0;
    let own = |file: &str| {
        let mut t = text.clone();
        t.insert_str(second + "[[manipulator.tendons]]\n".len(), &format!("eds = {file:?}\n"));
        let p = dir.path().join("own.toml");
        std::fs::write(&p, t).unwrap();
        p
    };
    std::fs::copy(format!("{root}/tests/data/eds/missing-object.eds"), dir.path().join("missing-object.eds")).unwrap();
    let p = own("missing-object.eds");
    let (code, _, err) = run(&["check-config", p.to_str().unwrap()], "");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("manipulator.tendons[1].eds: ") && err.contains("missing-object.eds"), "{err}");
    assert!(err.contains("0x60C2:1 (interpolation time period) is missing"), "{err}");
    assert!(!err.contains("sim.eds"), "the other drives' file fits: {err}");
    let p = own("sim.eds");
    let (code, out, err) = run(&["check-config", p.to_str().unwrap()], "");
    assert_eq!(code, 0, "{err}");
    assert_eq!(out.matches("every object the master uses fits").count(), 1, "one file, checked once: {out}");
}
