//! `replay`: a recording's commands, at their recorded cycles, through the real control
//! core and the virtual rig again, every recorded cycle's q, tensions and counts_cmd
//! compared with what was recorded.
//!
//! Why it can be exact: the core's every decision depends on its cycle clock, the commands
//! and requests it took (each recorded with the cycle that read it) and what the drives
//! answered; on the virtual rig the drives and catheter are stepped in lockstep after each
//! cycle with the same clock, so the same inputs give the same numbers, bit for bit. The
//! recorded `t_ns` of each cycle is the clock replayed (cycles before the recording started
//! run at cycle x period). What it cannot reproduce: real drives (a recording from SocketCAN
//! replays the commands against the simulated drives, so counts_actual and anything that
//! follows them differ), faults injected by wall-clock schedules (`--fault`), and a
//! configuration swapped during the recording (replayed with the configuration it started
//! with; the summary says so). The inverse kinematics stops a solve at its time budget and
//! goes on at the next cycle; each recorded cycle says how many filter calls it made
//! (`ik_calls`) and replay makes as many, so the split is the recorded one (in cycles
//! before the recording began, each solve runs whole).

use super::writer;
use crate::config::{Config, ResolverKind};
use crate::control::tap::tap;
use crate::control::{ControlCore, Request};
use crate::sim::virtual_rig;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// The most control cycles replay runs, in seconds of the configuration's `rate_hz`: a
/// day. Replay runs every cycle from the controller's first to the last recorded one (at
/// 1 kHz a day is 86.4 million cycles, about a minute and a half of replay); a recording
/// whose last cycle lies beyond that is refused at once, naming the cycle.
pub const MAX_REPLAY_S: u64 = 86_400;

/// The longest gap between two consecutive recorded cycles, in seconds of `rate_hz`: a
/// minute. Cycles are missing from a recording only where its writer fell behind (a
/// stalled disk) and the controller dropped them; a longer gap is not a recording of ours.
pub const MAX_GAP_S: u64 = 60;

pub use super::reader::ReplayError;

/// One recorded cycle: what replay compares.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// Cycle index.
    pub cycle: u64,
    /// The loop clock \[ns\].
    pub t_ns: u64,
    /// `q`, `tensions`, `counts_cmd` as recorded.
    pub fields: [Value; 3],
    /// The filter calls the inverse kinematics made in the cycle (`ik_calls`; None in a
    /// recording without it, whose solves ended in the cycle that began them).
    pub ik_calls: Option<usize>,
}

/// The compared fields, in [`Recorded::fields`] order.
pub const FIELDS: [&str; 3] = ["q", "tensions", "counts_cmd"];

/// A recording, read.
#[derive(Debug, Default, Clone)]
pub struct Recording {
    /// The configuration at the start.
    pub config: Option<Config>,
    /// Configurations recorded later (their cycles).
    pub later_configs: Vec<u64>,
    /// Every `/telemetry` cycle, in order.
    pub cycles: Vec<Recorded>,
    /// Commands with the cycle that took them (raw q objects and seq).
    pub commands: Vec<(u64, u64, serde_json::Map<String, Value>)>,
    /// Operator requests in the order posted, with their cycle and whether each was posted
    /// before that cycle's command.
    pub requests: Vec<(u64, Request, bool)>,
    /// Messages read.
    pub messages: u64,
    /// Where reading stopped early (a file cut short), if it did.
    pub truncated: Option<String>,
}

/// Read every message of the recording at `path` that replay needs; a file cut short gives
/// what could be read and says where it stopped.
pub fn read(path: &Path) -> Result<Recording, ReplayError> {
    let shown = path.display().to_string();
    read_with(shown, |handle| super::reader::messages(path, handle))
}

/// [`read`] of a recording already in memory; its errors call it "the recording".
pub fn read_bytes(bytes: &[u8]) -> Result<Recording, ReplayError> {
    read_with("the recording".into(), |handle| super::reader::messages_of_bytes(bytes, handle))
}

/// A message handler of [`super::reader::messages`].
type Handler<'a> = &'a mut dyn FnMut(&str, u64, &[u8]) -> Result<(), ReplayError>;

fn read_with(
    shown: String,
    pass: impl FnOnce(Handler<'_>) -> Result<super::reader::Pass, ReplayError>,
) -> Result<Recording, ReplayError> {
    let mut rec = Recording::default();
    let pass = pass(&mut |topic, _, data| {
        let Ok(v) = serde_json::from_slice::<Value>(data) else { return Ok(()) };
        let cycle = v.get("cycle").and_then(Value::as_u64).unwrap_or(0);
        match topic {
            "/telemetry" => {
                let t_ns = v.get("t_ns").and_then(Value::as_u64).unwrap_or(0);
                let get = |k: &str| v.get(k).cloned().unwrap_or(Value::Null);
                let ik_calls = v.get("ik_calls").and_then(Value::as_u64).and_then(|n| usize::try_from(n).ok());
                let fields = [get("q"), get("tensions"), get("counts_cmd")];
                rec.cycles.push(Recorded { cycle, t_ns, fields, ik_calls });
            }
            "/command" => {
                let seq = v.get("seq").and_then(Value::as_u64).unwrap_or(0);
                if let Some(q) = v.get("q").and_then(Value::as_object) {
                    rec.commands.push((cycle, seq, q.clone()));
                }
            }
            "/event" if v.get("kind").and_then(Value::as_str) == Some("request") => {
                // One request per event (`"request": "stop"`); older recordings carry the
                // cycle's requests as flags, applied after its command.
                if let Some(r) = v.get("request").and_then(Value::as_str).and_then(Request::from_name) {
                    let before = v.get("before_command").and_then(Value::as_bool).unwrap_or(false);
                    rec.requests.push((cycle, r, before));
                } else {
                    for r in [Request::Shutdown, Request::Reset, Request::Stop] {
                        if v.get(r.name()).and_then(Value::as_bool) == Some(true) {
                            rec.requests.push((cycle, r, false));
                        }
                    }
                }
            }
            "/config" => {
                let c = v.get("config").map(|c| Config::from_recorded_json(&c.to_string()));
                match (c, &rec.config) {
                    (Some(Ok(c)), None) => rec.config = Some(c),
                    (Some(Ok(_)), Some(_)) => rec.later_configs.push(cycle),
                    (Some(Err(e)), _) => {
                        return Err(ReplayError::Foreign(
                            shown.clone(),
                            format!("its configuration does not load: {e}"),
                        ));
                    }
                    (None, _) => {}
                }
            }
            _ => {}
        }
        Ok(())
    })?;
    rec.messages = pass.messages;
    rec.truncated = pass.truncated;
    Ok(rec)
}

/// Check that `rec`'s cycles can be a run of a controller at `rate_hz` before replaying
/// them: each recorded cycle after the one before it, no gap between two of more than
/// [`MAX_GAP_S`] of cycles, the last within [`MAX_REPLAY_S`] of cycles of the start.
pub fn plausible(rec: &Recording, rate_hz: u32) -> Result<(), ReplayError> {
    let rate = u64::from(rate_hz.max(1));
    let (max_gap, max_last) = (MAX_GAP_S * rate, MAX_REPLAY_S * rate);
    for w in rec.cycles.windows(2) {
        let (a, b) = (w[0].cycle, w[1].cycle);
        if b <= a {
            return Err(ReplayError::Implausible(format!(
                "/telemetry cycle {b} follows cycle {a}: a recording's cycles only increase"
            )));
        }
        if b - a > max_gap {
            return Err(ReplayError::Implausible(format!(
                "/telemetry cycle {b} follows cycle {a}: a gap of {} cycles, over the {MAX_GAP_S} s ({max_gap} cycles at \
                 {rate} Hz) a recording can miss",
                b - a
            )));
        }
    }
    if let Some(last) = rec.cycles.last().map(|r| r.cycle).filter(|&c| c > max_last) {
        return Err(ReplayError::Implausible(format!(
            "/telemetry cycle {last} is over a day of control cycles ({max_last} at {rate} Hz) after the controller's \
             start: replay runs every cycle from the first and refuses more"
        )));
    }
    Ok(())
}

/// Whether a recorded value and a replayed one are the same, comparing JSON numbers as
/// numbers. Two floats (`0.5`, `-0.0`) are the same only bit for bit: `0.1` and
/// `0.1000000001` differ, and so do `0.0` and `-0.0` (our writer keeps the sign). An
/// integer (`0`, `-3`, as another writer may put a whole float) is the same as a float of
/// exactly its value: `0` is `0.0` and also `-0.0`, since an integer cannot carry the sign
/// of a zero (a writer that drops `.0` drops it too). Two integers compare exactly.
/// Everything else compares as JSON does, arrays and objects element by element.
pub fn same(recorded: &Value, replayed: &Value) -> bool {
    use serde_json::Number;
    fn int(n: &Number) -> Option<i128> {
        n.as_i64().map(i128::from).or_else(|| n.as_u64().map(i128::from))
    }
    /// A float of exactly the integer `i`'s value, compared in i128 (an f64 has 53 bits of
    /// mantissa, so `i as f64` could round; an integral f64 of i64 or u64 size is exact in i128).
    fn float_is(f: f64, i: i128) -> bool {
        f.is_finite() && f.fract() == 0.0 && f as i128 == i
    }
    match (recorded, replayed) {
        (Value::Number(a), Value::Number(b)) => match (int(a), int(b)) {
            (Some(x), Some(y)) => x == y,
            (Some(x), None) => b.as_f64().is_some_and(|f| float_is(f, x)),
            (None, Some(y)) => a.as_f64().is_some_and(|f| float_is(f, y)),
            (None, None) => match (a.as_f64(), b.as_f64()) {
                (Some(x), Some(y)) => x.to_bits() == y.to_bits(),
                _ => false,
            },
        },
        (Value::Array(a), Value::Array(b)) => a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same(x, y)),
        (Value::Object(a), Value::Object(b)) => {
            a.len() == b.len() && a.iter().all(|(k, x)| b.get(k).is_some_and(|y| same(x, y)))
        }
        (a, b) => a == b,
    }
}

/// The first cycle whose value differs.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Mismatch {
    /// Cycle index.
    pub cycle: u64,
    /// `q`, `tensions` or `counts_cmd`.
    pub field: &'static str,
    /// As recorded.
    pub recorded: Value,
    /// As replayed.
    pub replayed: Value,
}

/// `replay`'s summary.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Recorded cycles.
    pub cycles: u64,
    /// Cycles compared.
    pub compared: u64,
    /// Cycles where at least one field differs.
    pub mismatches: u64,
    /// The first of them.
    pub first_mismatch: Option<Mismatch>,
    /// The resolver replayed.
    pub resolver: &'static str,
    /// Where the file was cut short, if it was (the cycles before it were replayed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truncated: Option<String>,
    /// What replay did not reproduce, if anything.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

/// Replay `rec` with `config` (default: the recorded one) and `resolver` (default: the
/// configuration's); write the replayed run to `out` when given.
pub fn replay(
    rec: &Recording,
    config: Option<Config>,
    resolver: Option<ResolverKind>,
    out: Option<&Path>,
) -> Result<Summary, ReplayError> {
    let mut cfg = match (config, &rec.config) {
        (Some(c), _) => c,
        (None, Some(c)) => c.clone(),
        (None, None) => {
            return Err(ReplayError::Config("the recording has no /config and no --config was given".into()));
        }
    };
    if let Some(k) = resolver {
        cfg.controller.resolver = k;
    }
    // Before a cycle runs: a cycle number no controller reaches would keep replay going for ever.
    plausible(rec, cfg.controller.rate_hz)?;
    // Replay writes no bus log and drives no hardware: the virtual rig, whatever was recorded on.
    cfg.can.backend = crate::config::CanBackend::Virtual;
    let (bus, mut rig) = virtual_rig(&cfg, None).map_err(|e| ReplayError::Config(e.to_string()))?;
    let mut plant = rig.plant().expect("a new rig has its plant");
    let (mut core, link) =
        ControlCore::new(&cfg, bus, Some(rig.measured.clone())).map_err(|e| ReplayError::Config(e.to_string()))?;
    let mut notes = Vec::new();
    if !rec.later_configs.is_empty() {
        notes.push(format!(
            "the configuration changed at cycle(s) {:?}; replayed with the one it started with",
            rec.later_configs
        ));
    }
    // The replayed run, recorded as a live one is.
    let writer = match out {
        Some(p) => {
            let file =
                std::fs::File::create(p).map_err(|e| ReplayError::Read(p.display().to_string(), e.to_string()))?;
            let (producer, consumer) = tap();
            let flag = producer.flag().clone();
            let _ = link.tap.put_if_empty(Box::new(producer));
            let stop = Arc::new(AtomicBool::new(false));
            let (_tx, rx) = std::sync::mpsc::channel();
            let job = writer::Job {
                file,
                path: p.to_path_buf(),
                consumer,
                notes: rx,
                stop: stop.clone(),
                counters: Arc::new(super::writer::Counters::default()),
                config: cfg.clone(),
                epoch_ns: Arc::new(std::sync::atomic::AtomicU64::new(0)),
            };
            let t = std::thread::spawn(move || writer::run(job));
            while !flag.is_on() && !t.is_finished() {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            Some((t, stop, _tx))
        }
        None => None,
    };
    let names: Vec<String> = cfg.manipulator.tendons.iter().map(|t| t.name.clone()).collect();
    let period = 1_000_000_000 / u64::from(cfg.controller.rate_hz.max(1));
    let (spatial, k) = (cfg.is_spatial(), cfg.n_sections());
    let last = rec.cycles.last().map_or(0, |r| r.cycle);
    let (mut ci, mut mi, mut ri) = (0usize, 0usize, 0usize);
    let mut summary = Summary {
        cycles: rec.cycles.len() as u64,
        compared: 0,
        mismatches: 0,
        first_mismatch: None,
        resolver: cfg.controller.resolver.name(),
        truncated: rec.truncated.clone(),
        notes,
    };
    let mut bad_commands = 0u64;
    for c in 1..=last {
        while ci < rec.cycles.len() && rec.cycles[ci].cycle < c {
            ci += 1;
        }
        let recorded = rec.cycles.get(ci).filter(|r| r.cycle == c);
        let now = recorded.map_or(c * period, |r| r.t_ns);
        // The requests posted before this cycle's command, the command, then the rest.
        while ri < rec.requests.len() && rec.requests[ri].0 < c {
            ri += 1;
        }
        while ri < rec.requests.len() && rec.requests[ri].0 == c && rec.requests[ri].2 {
            link.request(rec.requests[ri].1);
            ri += 1;
        }
        while mi < rec.commands.len() && rec.commands[mi].0 <= c {
            let (cy, seq, q) = &rec.commands[mi];
            if *cy == c {
                match crate::wire::parse_any_command(q, spatial, k, cfg.n_tendons(), &[]) {
                    Ok(mut cmd) => {
                        cmd.seq = *seq;
                        link.command(cmd);
                    }
                    Err(_) => bad_commands += 1,
                }
            }
            mi += 1;
        }
        while ri < rec.requests.len() && rec.requests[ri].0 == c {
            link.request(rec.requests[ri].1);
            ri += 1;
        }
        while !core.tap_has_room() {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        // The inverse kinematics splits its solves across cycles as the recorded run did
        // (there, by its time budget).
        core.set_ik_split(recorded.and_then(|r| r.ik_calls));
        core.cycle(now);
        plant(now);
        if let Some(r) = recorded {
            summary.compared += 1;
            let v = core.telemetry().to_json(&names);
            let mut first = None;
            for (i, f) in FIELDS.iter().enumerate() {
                if first.is_none() && !same(&r.fields[i], &v[*f]) {
                    first =
                        Some(Mismatch { cycle: c, field: f, recorded: r.fields[i].clone(), replayed: v[*f].clone() });
                }
            }
            if let Some(m) = first {
                summary.mismatches += 1;
                if summary.first_mismatch.is_none() {
                    summary.first_mismatch = Some(m);
                }
            }
        }
        if core.finished() {
            break;
        }
    }
    if bad_commands > 0 {
        summary.notes.push(format!("{bad_commands} recorded command(s) do not parse for this design and were skipped"));
    }
    if let Some((t, stop, _tx)) = writer {
        stop.store(true, std::sync::atomic::Ordering::Release);
        if let Ok(o) = t.join() {
            if let Some(e) = o.error {
                summary.notes.push(format!("--out: {e}"));
            }
        }
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// Numbers compare as numbers: a recorded integer is the float of its value (0 == 0.0,
    /// and -0.0: an integer has no signed zero), floats bit for bit (0.1 is not
    /// 0.1000000001, 0.0 is not -0.0), inside arrays and objects as well.
    #[test]
    fn json_numbers_compare_as_numbers_and_floats_bit_for_bit() {
        let p = |s: &str| serde_json::from_str::<Value>(s).unwrap();
        for (a, b) in [
            ("0", "0.0"),
            ("0", "-0.0"),
            ("3", "3.0"),
            ("-7", "-7.0"),
            ("0.1", "0.1"),
            ("[1, 2.5, 0]", "[1.0, 2.5, 0.0]"),
            (r#"{"kappa": 40, "eps": 0.1}"#, r#"{"eps": 0.1, "kappa": 40.0}"#),
            ("9007199254740993", "9007199254740993"),
            ("null", "null"),
        ] {
            assert!(same(&p(a), &p(b)), "{a} vs {b}");
            assert!(same(&p(b), &p(a)), "{b} vs {a}");
        }
        for (a, b) in [
            ("0.1", "0.1000000001"),
            ("0.0", "-0.0"),
            ("1", "1.5"),
            ("0", "5e-324"),
            // 2^53 + 1 is no f64: the nearest float, 2^53, is another number.
            ("9007199254740993", "9007199254740992.0"),
            ("18446744073709551615", "1.8446744073709552e19"),
            ("[1, 2]", "[1, 2, 3]"),
            (r#"{"kappa": 40}"#, r#"{"kappa": 40, "eps": 0.1}"#),
            ("0", "false"),
            ("0", "null"),
            ("\"0\"", "0"),
        ] {
            assert!(!same(&p(a), &p(b)), "{a} vs {b}");
            assert!(!same(&p(b), &p(a)), "{b} vs {a}");
        }
        // The replayed side is what serde_json makes of an f64: 0.0 stays a float.
        assert!(same(&json!(0), &json!(0.0_f64)));
        assert!(!same(&json!(0.1), &json!(f64::from_bits(0.1_f64.to_bits() + 1))));
    }
}
