//! `identify --data FILE.csv [--out DIR]` through the real binary: a synthetic data set
//! with known lines and deterministic noise gives the slopes numpy's least squares gives
//! (tests/cli/identify_check.py, to 1e-9 relative) and the known ones; `--out` writes the
//! points (which read back to the same fit) and Fig. 6(c) and 6(d) as well-formed SVG
//! with each slope in the legend; every bad input is one line on stderr and exit 2.
//!
//! The numpy check needs `python3` with `numpy` (CI installs it): without it the test says
//! so and skips that part, unless `CI` is set, where that is a failure.

use crate::common::XorShift;
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_tendon-teleop");

/// Run the binary (with backtraces on, as this machine has them): exit code, stdout, stderr.
fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(BIN).args(args).env("RUST_BACKTRACE", "1").stdin(Stdio::null()).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn identify(csv: &Path, extra: &[&str]) -> (i32, String, String) {
    let mut args = vec!["identify", "--data", csv.to_str().unwrap()];
    args.extend_from_slice(extra);
    run(&args)
}

/// `python3 tests/cli/identify_check.py ARGS...`, parsed; `None` (said) when python3 or numpy is
/// missing outside CI.
fn python(args: &[&str]) -> Option<Value> {
    let out = match Command::new("python3").arg("tests/cli/identify_check.py").args(args).output() {
        Ok(o) => o,
        Err(e) => return skip(&format!("python3: {e}")),
    };
    let err = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        if err.contains("No module named 'numpy'") {
            return skip("the numpy package is not installed (python3 -m pip install numpy)");
        }
        panic!("identify_check.py {args:?} failed: {err}");
    }
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

fn skip(why: &str) -> Option<Value> {
    assert!(std::env::var("CI").is_err(), "CI must check identify against numpy: {why}");
    eprintln!("NOTE: the Python check did nothing: {why}");
    None
}

/// The synthetic data set: per direction 40 points on known lines (SI units), flexion
/// F = 2500 eps + 0.3 and M = 4.9e-4 kappa + 1e-4, extension F = 2080 eps - 0.4 and
/// M = 4.3e-4 kappa - 2e-4, with uniform pseudo-noise of 0.5 N either way on F and of
/// 2e-4 N m on M. eps and kappa are drawn independently and the moment arm is M / F, so
/// both fits see clean noise. The columns come in another order than identify writes
/// them, the directions interleaved.
fn synthetic(path: &Path) {
    let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
    let mut text = String::from("eps,kappa,moment_arm,tension,direction\n");
    for _ in 0..40 {
        for (dir, ka, ba, kb, bb) in [("flex", 2500.0, 0.3, 4.9e-4, 1e-4), ("extend", 2080.0, -0.4, 4.3e-4, -2e-4)] {
            let eps = 0.005 + 0.05 * rng.uniform();
            let kappa = 5.0 + 55.0 * rng.uniform();
            let tension: f64 = ka * eps + ba + (rng.uniform() - 0.5);
            let moment = kb * kappa + bb + 4e-4 * (rng.uniform() - 0.5);
            text += &format!("{eps},{kappa},{},{tension},{dir}\n", moment / tension);
        }
    }
    std::fs::write(path, text).unwrap();
}

const KEYS: [&str; 10] = [
    "ka",
    "kb",
    "ka_flex",
    "ka_extend",
    "kb_flex",
    "kb_extend",
    "ka_geometric",
    "kb_geometric",
    "hysteresis_n",
    "points",
];

fn num(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn synthetic_lines_give_numpys_slopes_and_the_known_ones() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("single-tendon.csv");
    synthetic(&csv);
    let (code, out, err) = identify(&csv, &[]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(out.lines().count(), 1, "one JSON object on one line: {out}");
    let v: Value = serde_json::from_str(&out).unwrap();
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    let mut want = KEYS.to_vec();
    want.sort_unstable();
    let mut got = keys.clone();
    got.sort_unstable();
    assert_eq!(got, want, "exactly these keys");
    assert_eq!(v["points"], 80);

    // The known lines, within what the noise allows.
    for (key, known) in [("ka_flex", 2500.0), ("ka_extend", 2080.0), ("ka", 2290.0), ("ka_geometric", 2280.35)] {
        assert!(rel(num(&v, key), known) < 0.01, "{key} = {} vs {known}", num(&v, key));
    }
    for (key, known) in [("kb_flex", 4.9e-4), ("kb_extend", 4.3e-4), ("kb", 4.6e-4), ("kb_geometric", 4.5902e-4)] {
        assert!(rel(num(&v, key), known) < 0.02, "{key} = {} vs {known}", num(&v, key));
    }
    // The flexion line lies above the extension line: 420 eps + 0.7 N at the mean eps.
    let text = std::fs::read_to_string(&csv).unwrap();
    let eps: Vec<f64> = text.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    let e = eps.iter().sum::<f64>() / eps.len() as f64;
    assert!((num(&v, "hysteresis_n") - (420.0 * e + 0.7)).abs() < 0.5, "{v}");

    // numpy's least squares on the same file, independently.
    let Some(py) = python(&["fit", csv.to_str().unwrap()]) else { return };
    for key in KEYS {
        let (a, b) = (num(&v, key), num(&py, key));
        assert!(rel(a, b) <= 1e-9, "{key}: identify {a} vs numpy {b} (relative {:e})", rel(a, b));
    }
}

/// Checks that `svg` is well-formed XML in the small way needed here: tags balanced and
/// nested, attribute quotes paired, every `&` an entity, one root element.
fn well_formed(svg: &str) -> Result<(), String> {
    let mut stack: Vec<&str> = Vec::new();
    let mut roots = 0;
    let mut rest = svg;
    let entities = |text: &str| -> Result<(), String> {
        for (i, _) in text.match_indices('&') {
            let t = &text[i..];
            let ok = ["&amp;", "&lt;", "&gt;", "&quot;", "&apos;", "&#"].iter().any(|e| t.starts_with(e));
            if !ok {
                return Err(format!("a bare & at {:?}", &t[..t.len().min(20)]));
            }
        }
        Ok(())
    };
    while let Some(i) = rest.find('<') {
        entities(&rest[..i])?;
        if stack.is_empty() && !rest[..i].trim().is_empty() {
            return Err(format!("text outside the root: {:?}", &rest[..i]));
        }
        rest = &rest[i..];
        for (open, close) in [("<?", "?>"), ("<!--", "-->")] {
            if rest.starts_with(open) {
                let j = rest.find(close).ok_or(format!("unclosed {open}"))?;
                rest = &rest[j + close.len()..];
            }
        }
        if !rest.starts_with('<') || rest.starts_with("<?") || rest.starts_with("<!--") {
            continue;
        }
        let j = rest.find('>').ok_or("an unclosed tag")?;
        let tag = &rest[1..j];
        rest = &rest[j + 1..];
        if tag.matches('"').count() % 2 != 0 {
            return Err(format!("unpaired quotes in <{tag}>"));
        }
        entities(tag)?;
        if let Some(name) = tag.strip_prefix('/') {
            match stack.pop() {
                Some(open) if open == name.trim() => {}
                open => return Err(format!("</{name}> closes {open:?}")),
            }
        } else {
            let name = tag.split_whitespace().next().ok_or("an empty tag")?.trim_end_matches('/');
            if stack.is_empty() {
                roots += 1;
            }
            if !tag.ends_with('/') {
                stack.push(name);
            }
        }
    }
    if !rest.trim().is_empty() || !stack.is_empty() || roots != 1 {
        return Err(format!("unclosed {stack:?}, {roots} roots, trailing {rest:?}"));
    }
    Ok(())
}

/// The number in a legend text `"{prefix}{number} {unit}"` of `texts`.
fn legend_value(texts: &[String], prefix: &str, unit: &str) -> f64 {
    let t = texts.iter().find(|t| t.starts_with(prefix)).unwrap_or_else(|| panic!("no {prefix:?} in {texts:?}"));
    t[prefix.len()..].strip_suffix(unit).unwrap_or_else(|| panic!("{t:?} does not end in {unit:?}")).parse().unwrap()
}

/// The text of every `<text>` element of `svg` (plotters writes one per line).
fn texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .map(|t| t[t.find('>').unwrap() + 1..t.find("</text>").unwrap()].trim().to_string())
        .collect()
}

#[test]
fn out_writes_the_points_and_both_figures() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("data.csv");
    synthetic(&csv);
    let out = dir.path().join("not/yet/there");
    let (code, json, err) = identify(&csv, &["--out", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(json.lines().count(), 1, "stdout is the JSON only: {json}");
    let v: Value = serde_json::from_str(&json).unwrap();

    // identify.csv holds the same points: it fits to the very same numbers.
    let written = out.join("identify.csv");
    let head = std::fs::read_to_string(&written).unwrap();
    assert!(head.starts_with("direction,tension,moment_arm,kappa,eps\n"), "{}", &head[..80]);
    assert_eq!(head.lines().count(), 81);
    let (code, again, err) = identify(&written, &[]);
    assert_eq!((code, again.as_str()), (0, json.as_str()), "{err}");

    let c = std::fs::read_to_string(out.join("fig6c.svg")).unwrap();
    let d = std::fs::read_to_string(out.join("fig6d.svg")).unwrap();
    for (name, svg) in [("fig6c", &c), ("fig6d", &d)] {
        well_formed(svg).unwrap_or_else(|e| panic!("{name}.svg is not well-formed: {e}"));
        assert!(svg.contains("<svg") && svg.contains("<text"), "{name}");
    }
    let (tc, td) = (texts(&c), texts(&d));
    // Legends: the slopes, Ka in N and Kb in N mm^2 as the paper writes them, to 4 digits.
    for (texts, prefix, unit, key, scale) in [
        (&tc, "flexion: Ka = ", " N", "ka_flex", 1.0),
        (&tc, "extension: Ka = ", " N", "ka_extend", 1.0),
        (&td, "flexion: Kb = ", " N mm²", "kb_flex", 1e6),
        (&td, "extension: Kb = ", " N mm²", "kb_extend", 1e6),
    ] {
        let shown = legend_value(texts, prefix, unit);
        assert!(rel(shown, num(&v, key) * scale) < 1e-3, "{prefix}{shown} vs {key} = {}", num(&v, key));
    }
    assert!(tc.iter().any(|t| t.contains("eps")) && tc.iter().any(|t| t.contains("[N]")), "{tc:?}");
    assert!(td.iter().any(|t| t.contains("kappa [1/m]")) && td.iter().any(|t| t.contains("[N mm]")), "{td:?}");
    assert!(tc.iter().any(|t| t.contains(&format!("mean Ka = {:.0} N", num(&v, "ka")))), "{tc:?}");

    // A strict XML parser (Python's ElementTree) agrees, and sees the same legend texts.
    let (pc, pd) = (out.join("fig6c.svg"), out.join("fig6d.svg"));
    let Some(py) = python(&["svg", pc.to_str().unwrap(), pd.to_str().unwrap()]) else { return };
    for (p, mine) in [(pc, &tc), (pd, &td)] {
        let parsed = &py[p.to_str().unwrap()];
        assert_eq!(parsed["root"], "svg");
        let theirs: Vec<String> =
            parsed["texts"].as_array().unwrap().iter().map(|t| t.as_str().unwrap().into()).collect();
        let unescaped: Vec<String> =
            mine.iter().map(|t| t.replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")).collect();
        assert_eq!(theirs, unescaped);
    }
}

/// A bad input: exit 2, one line on stderr that contains every `want`, no panic.
fn refused(args: &[&str], want: &[&str]) {
    let (code, out, err) = run(args);
    assert_eq!(code, 2, "{args:?}: {err}");
    assert!(out.is_empty(), "{args:?}: nothing on stdout, got {out}");
    assert_eq!(err.lines().count(), 1, "{args:?}: one line, got {err:?}");
    assert!(!err.contains("panicked") && !err.contains("backtrace") && !err.contains("RUST_BACKTRACE"), "{err}");
    for w in want {
        assert!(err.contains(w), "{args:?}: {err:?} should contain {w:?}");
    }
}

#[test]
fn every_bad_input_is_one_line_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let h = "direction,tension,moment_arm,kappa,eps\n";
    let good_flex = "flex,10,0.001,10,0.004\nflex,20,0.001,20,0.008\nflex,30,0.001,30,0.012\n";
    let good_extend = "extend,9,0.001,9,0.004\nextend,19,0.001,19,0.008\nextend,29,0.001,29,0.012\n";
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        ("missing-column", "direction,tension,kappa,eps\nflex,1,1,1\n".into(), vec!["missing column \"moment_arm\""]),
        (
            "not-a-number",
            format!("{h}flex,10,0.001,10,0.004\nflex,ten,0.001,20,0.008\n{good_extend}"),
            vec!["row 3", "column \"tension\"", "\"ten\" is not a number"],
        ),
        (
            "infinite",
            format!("{h}{good_flex}extend,9,0.001,9,inf\n"),
            vec!["row 5", "column \"eps\"", "not a finite number"],
        ),
        ("nan", format!("{h}{good_flex}extend,9,NaN,9,0.1\n"), vec!["row 5", "column \"moment_arm\"", "not a finite"]),
        ("overflow", format!("{h}flex,1e400,0.001,9,0.1\n"), vec!["row 2", "column \"tension\"", "not a finite"]),
        (
            "unknown-direction",
            format!("{h}{good_flex}{good_extend}twist,1,1,1,1\n"),
            vec!["row 8", "column \"direction\"", "\"twist\" is not flex or extend"],
        ),
        ("one-direction", format!("{h}{good_flex}"), vec!["no extension points", "both directions"]),
        (
            "two-points",
            format!("{h}{good_flex}extend,9,0.001,9,0.004\nextend,19,0.001,19,0.008\n"),
            vec!["only 2 extension points", "at least 3"],
        ),
        (
            "same-eps",
            format!("{h}flex,10,0.001,10,0.01\nflex,20,0.001,20,0.01\nflex,30,0.001,30,0.01\n{good_extend}"),
            vec!["all 3 flexion points have eps = 0.01", "Ka is undefined"],
        ),
        (
            "same-kappa",
            format!("{h}{good_flex}extend,9,0.001,7,0.004\nextend,19,0.001,7,0.008\nextend,29,0.001,7,0.012\n"),
            vec!["all 3 extension points have kappa = 7", "Kb is undefined"],
        ),
        ("fields", format!("{h}{good_flex}{good_extend}flex,1,2\n"), vec!["row 8: 3 fields where the header has 5"]),
        ("twice", "direction,tension,moment_arm,kappa,eps,tension\n".into(), vec!["\"tension\" appears twice"]),
        (
            "negative-tension",
            format!("{h}flex,-10,0.001,10,0.004\nflex,-20,0.001,20,0.008\nflex,-30,0.001,30,0.012\n{good_extend}"),
            vec!["rows 2, 3 and 4: a negative tension", "a tendon only pulls"],
        ),
        (
            "no-moment-arm",
            format!("{h}{good_flex}extend,9,0,9,0.004\nextend,19,-0.001,19,0.008\nextend,29,0.001,29,0.012\n"),
            vec!["rows 5 and 6: a moment_arm that is not positive"],
        ),
        (
            "negative-slope",
            format!("{h}flex,30,0.001,10,0.004\nflex,21,0.001,20,0.008\nflex,12,0.001,30,0.012\n{good_extend}"),
            vec!["flexion points (the rows with direction = flex) fit Ka = -2250 N", "a stiffness is positive"],
        ),
        ("empty", String::new(), vec!["empty file", "header"]),
        ("header-only", h.into(), vec!["no data points"]),
    ];
    for (name, text, want) in &cases {
        let p = dir.path().join(format!("{name}.csv"));
        std::fs::write(&p, text).unwrap();
        let mut want = want.clone();
        let file = p.to_str().unwrap().to_string();
        want.push(&file);
        refused(&["identify", "--data", &file], &want);
    }

    // Not UTF-8, a directory, a missing file.
    let p = dir.path().join("latin1.csv");
    std::fs::write(&p, b"direction,tension,moment_arm,kappa,eps\nflex,1\xe9,1,1,1\n").unwrap();
    refused(&["identify", "--data", p.to_str().unwrap()], &["not UTF-8"]);
    refused(&["identify", "--data", dir.path().to_str().unwrap()], &["cannot read"]);
    let missing = dir.path().join("nope.csv");
    refused(&["identify", "--data", missing.to_str().unwrap()], &["cannot read", "nope.csv"]);

    // The bounds: a file over 64 MiB (sparse), and one of 1,000,001 rows (13 MB).
    let big = dir.path().join("big.csv");
    let f = std::fs::File::create(&big).unwrap();
    f.set_len((64 << 20) + 1).unwrap();
    drop(f);
    refused(&["identify", "--data", big.to_str().unwrap()], &["larger than 64 MiB"]);
    let rows = dir.path().join("rows.csv");
    let mut text = String::from(h);
    text.push_str(&"flex,1,1,1,1\n".repeat(1_000_001));
    std::fs::write(&rows, text).unwrap();
    refused(&["identify", "--data", rows.to_str().unwrap()], &["more than 1000000 data rows", "row 1000002"]);

    // Flags: --data without a value, an unknown flag.
    refused(&["identify", "--data"], &["--data"]);
    refused(&["identify", "--bogus"], &["--bogus"]);
}

#[test]
fn a_directory_that_cannot_be_made_fails_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("data.csv");
    synthetic(&csv);
    let (code, out, err) = identify(&csv, &["--out", "/dev/null/figures"]);
    assert_eq!(code, 1, "{err}");
    assert!(out.is_empty(), "{out}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("cannot create /dev/null/figures") && !err.contains("panicked"), "{err}");
}

#[test]
fn help_says_what_hysteresis_n_is() {
    let (code, out, _) = run(&["identify", "--help"]);
    assert_eq!(code, 0);
    let flat = out.split_whitespace().collect::<Vec<_>>().join(" ");
    for w in ["--data", "--out", "hysteresis_n", "F_flex(e) - F_extend(e)", "mean eps of all points", "fig6c.svg"] {
        assert!(flat.contains(w), "{w:?} not in the help: {out}");
    }
}
