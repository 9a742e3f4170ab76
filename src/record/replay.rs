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
//! with; the summary says so).

use super::writer;
use crate::config::{Config, ResolverKind};
use crate::control::ControlCore;
use crate::control::tap::tap;
use crate::sim::virtual_rig;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// The largest recording `replay` and `export` read [bytes] (it is read whole).
pub const MAX_FILE: u64 = 4 << 30;
/// The largest chunk, and record, `replay` and `export` read [bytes] (the recorder's chunks
/// are 1 MiB uncompressed).
pub const MAX_RECORD: usize = 64 << 20;

/// Why a recording cannot be read or replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file cannot be read.
    #[error("cannot read {0}: {1}")]
    Read(String, String),
    /// Not an MCAP file, or not one of ours.
    #[error("{0}: {1}")]
    Foreign(String, String),
    /// The configuration cannot run.
    #[error("{0}")]
    Config(String),
}

/// One recorded cycle: what replay compares.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// Cycle index.
    pub cycle: u64,
    /// The loop clock [ns].
    pub t_ns: u64,
    /// `q`, `tensions`, `counts_cmd` as recorded.
    pub fields: [Value; 3],
}

/// The compared fields, in [`Recorded::fields`] order.
pub const FIELDS: [&str; 3] = ["q", "tensions", "counts_cmd"];

/// A recording, read.
#[derive(Debug, Default)]
pub struct Recording {
    /// The configuration at the start.
    pub config: Option<Config>,
    /// Configurations recorded later (their cycles).
    pub later_configs: Vec<u64>,
    /// Every `/telemetry` cycle, in order.
    pub cycles: Vec<Recorded>,
    /// Commands with the cycle that took them (raw q objects and seq).
    pub commands: Vec<(u64, u64, serde_json::Map<String, Value>)>,
    /// Operator requests (`REQ_*` bits) with their cycle.
    pub requests: Vec<(u64, u32)>,
    /// Messages read.
    pub messages: u64,
    /// Where reading stopped early (a file cut short), if it did.
    pub truncated: Option<String>,
}

/// Read every message of the recording at `path` that replay needs; a file cut short gives
/// what could be read and says where it stopped.
pub fn read(path: &Path) -> Result<Recording, ReplayError> {
    let bytes = read_bounded(path)?;
    read_bytes(&bytes).map_err(|e| match e {
        ReplayError::Foreign(_, why) => ReplayError::Foreign(path.display().to_string(), why),
        e => e,
    })
}

/// [`read`] of a recording already in memory; its errors call it "the recording".
pub fn read_bytes(bytes: &[u8]) -> Result<Recording, ReplayError> {
    let shown = String::from("the recording");
    let mut rec = Recording::default();
    for m in messages(bytes) {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                rec.truncated = Some(format!("after {} messages: {e}", rec.messages));
                break;
            }
        };
        rec.messages += 1;
        let Ok(v) = serde_json::from_slice::<Value>(&m.data) else { continue };
        let cycle = v.get("cycle").and_then(Value::as_u64).unwrap_or(0);
        match &*m.topic {
            "/telemetry" => {
                let t_ns = v.get("t_ns").and_then(Value::as_u64).unwrap_or(0);
                let get = |k: &str| v.get(k).cloned().unwrap_or(Value::Null);
                rec.cycles.push(Recorded { cycle, t_ns, fields: [get("q"), get("tensions"), get("counts_cmd")] });
            }
            "/command" => {
                let seq = v.get("seq").and_then(Value::as_u64).unwrap_or(0);
                if let Some(q) = v.get("q").and_then(Value::as_object) {
                    rec.commands.push((cycle, seq, q.clone()));
                }
            }
            "/event" if v.get("kind").and_then(Value::as_str) == Some("request") => {
                let bit = |k: &str, b: u32| if v.get(k).and_then(Value::as_bool) == Some(true) { b } else { 0 };
                use crate::control::rt::{REQ_RESET, REQ_SHUTDOWN, REQ_STOP};
                rec.requests
                    .push((cycle, bit("stop", REQ_STOP) | bit("reset", REQ_RESET) | bit("shutdown", REQ_SHUTDOWN)));
            }
            "/config" => {
                let c = v.get("config").map(|c| Config::from_json_str(&c.to_string()));
                match (c, &rec.config) {
                    (Some(Ok(c)), None) => rec.config = Some(c),
                    (Some(Ok(_)), Some(_)) => rec.later_configs.push(cycle),
                    (Some(Err(e)), _) => {
                        return Err(ReplayError::Foreign(shown, format!("its configuration does not load: {e}")));
                    }
                    (None, _) => {}
                }
            }
            _ => {}
        }
    }
    if rec.messages == 0 {
        let why = rec.truncated.map_or_else(|| "no messages".to_string(), |t| t.replace("after 0 messages: ", ""));
        return Err(ReplayError::Foreign(shown, format!("not an MCAP file with messages ({why})")));
    }
    Ok(rec)
}

/// One message of a recording: its channel's topic, its log time [ns] and its payload.
pub(super) struct Msg {
    /// The channel's topic (`/telemetry`, ...).
    pub topic: std::sync::Arc<str>,
    /// Log time [ns].
    pub log_time: u64,
    /// The payload (JSON).
    pub data: Vec<u8>,
}

/// The messages of the MCAP file `bytes` (its end magic not required: a file cut short
/// gives what it holds, then the error), read as `mcap::MessageStream` reads them but with
/// every chunk and record bounded by [`MAX_RECORD`]: mcap 0.24's stream bounds neither, so
/// a damaged length made it allocate what the length said (exabytes) and abort the process.
/// The first error ends the stream.
pub(super) fn messages(bytes: &[u8]) -> impl Iterator<Item = Result<Msg, mcap::McapError>> + '_ {
    use mcap::records::Record;
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_record_length_limit(MAX_RECORD)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true),
    );
    let mut rest = bytes;
    let mut topics: std::collections::HashMap<u16, std::sync::Arc<str>> = Default::default();
    let mut done = false;
    std::iter::from_fn(move || {
        if done {
            return None;
        }
        while let Some(event) = reader.next_event() {
            let record = match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(rest.len());
                    reader.insert(n).copy_from_slice(&rest[..n]);
                    reader.notify_read(n);
                    rest = &rest[n..];
                    continue;
                }
                Ok(LinearReadEvent::Record { data, opcode }) => mcap::parse_record(opcode, data),
                Err(e) => Err(e),
            };
            match record {
                Ok(Record::Channel(c)) => {
                    topics.insert(c.id, c.topic.into());
                }
                Ok(Record::Message { header, data }) => {
                    done = !topics.contains_key(&header.channel_id);
                    return Some(match topics.get(&header.channel_id) {
                        Some(t) => Ok(Msg { topic: t.clone(), log_time: header.log_time, data: data.into_owned() }),
                        None => Err(mcap::McapError::UnknownChannel(header.sequence, header.channel_id)),
                    });
                }
                Ok(_) => {}
                Err(e) => {
                    done = true;
                    return Some(Err(e));
                }
            }
        }
        done = true;
        None
    })
}

/// The whole file, refusing one over [`MAX_FILE`].
pub fn read_bounded(path: &Path) -> Result<Vec<u8>, ReplayError> {
    let shown = path.display().to_string();
    let meta = std::fs::metadata(path).map_err(|e| ReplayError::Read(shown.clone(), e.to_string()))?;
    if meta.len() > MAX_FILE {
        return Err(ReplayError::Read(shown, format!("{} bytes, over the {MAX_FILE} this tool reads", meta.len())));
    }
    std::fs::read(path).map_err(|e| ReplayError::Read(shown, e.to_string()))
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
                counters: Arc::new(super::Counters::default()),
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
        while ri < rec.requests.len() && rec.requests[ri].0 <= c {
            if rec.requests[ri].0 == c {
                link.request(rec.requests[ri].1);
            }
            ri += 1;
        }
        while !core.tap_has_room() {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        core.cycle(now);
        plant(now);
        if let Some(r) = recorded {
            summary.compared += 1;
            let v = core.telemetry().to_json(&names);
            let mut first = None;
            for (i, f) in FIELDS.iter().enumerate() {
                if v[*f] != r.fields[i] && first.is_none() {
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
