//! The recorder's writer thread: the tap's rings and the server's notes in, MCAP out.
//!
//! Every 5 ms it drains what the controller handed over and writes it; at least every
//! 250 ms (and whenever a chunk reaches 1 MiB uncompressed) it closes the chunk and
//! flushes the file, so a reader streaming a file cut short gets everything up to there.
//! On stop it turns the tap off, takes the last records, writes the chunk and message
//! indexes and the summary, and hands the tap's consuming end back. A write error (a full
//! disk) ends the recording there: the tap goes off, the loop goes on, the error is kept.

use super::scene;
use crate::can::Direction;
use crate::config::Config;
use crate::control::tap::{CommandRecord, EventKind, EventRecord, FrameRecord, TapConsumer};
use crate::wire::Goal;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

/// Counters the writer thread updates and everyone reads.
#[derive(Debug, Default)]
pub struct Counters {
    /// Messages written.
    pub messages: AtomicU64,
    /// Bytes written.
    pub bytes: AtomicU64,
    /// Records dropped by the controller's side during this recording.
    pub dropped: AtomicU64,
}

/// Something the server side tells a recording (written on `/event` or `/config`).
#[derive(Debug, Clone)]
pub enum Note {
    /// An event: its kind and fields (a JSON object).
    Event(&'static str, serde_json::Value),
    /// A configuration now in force.
    Config(Box<Config>),
}

/// Wall clock now [ns since the Unix epoch].
pub fn unix_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// What a recording needs.
pub struct Job {
    /// The file, created.
    pub file: File,
    /// Its path (for messages).
    pub path: PathBuf,
    /// The tap's consuming end.
    pub consumer: TapConsumer,
    /// Notes from the server (lease changes, configurations).
    pub notes: Receiver<Note>,
    /// Set to stop.
    pub stop: Arc<AtomicBool>,
    /// Progress for `GET /api/recording`.
    pub counters: Arc<Counters>,
    /// The configuration at the start.
    pub config: Config,
    /// Wall clock \[ns\] at the controller's cycle clock 0 (set once the controller runs).
    pub epoch_ns: Arc<std::sync::atomic::AtomicU64>,
}

/// How a recording ended.
pub struct Outcome {
    /// The tap's consuming end, for the next recording.
    pub consumer: TapConsumer,
    /// Messages written.
    pub messages: u64,
    /// Bytes written.
    pub bytes: u64,
    /// Records dropped by the controller during the recording.
    pub dropped: u64,
    /// Why it ended early, if it did.
    pub error: Option<String>,
}

/// Drop whatever waits in the rings (records of an earlier recording's last cycles).
pub fn discard(c: &mut TapConsumer) {
    while c.cycles.pop().is_some() {}
    while c.frames.pop().is_some() {}
    while c.commands.pop().is_some() {}
    while c.events.pop().is_some() {}
}

/// The file, counting the bytes that reached it (its furthest position) in `end`.
///
/// The first I/O error (a full disk) is kept in `failed` and every later write is taken
/// and discarded: the MCAP writer never sees an error (it cannot be finished or even
/// dropped cleanly after one), and the recording loop ends on `failed` at its next check.
struct Counted {
    file: File,
    /// Position and end as the writer sees them (kept after a failure, when nothing
    /// reaches the file any more).
    pos: u64,
    virtual_end: u64,
    /// Where the file itself is: a seek to there (the writer asking its position) is not
    /// passed on; it would cost a system call, and fail for nothing on a pipe.
    file_pos: u64,
    end: Arc<Counters>,
    failed: Arc<std::sync::Mutex<Option<String>>>,
}

impl Counted {
    fn fail(&self, e: &std::io::Error) {
        let mut f = self.failed.lock().unwrap_or_else(|p| p.into_inner());
        if f.is_none() {
            *f = Some(e.to_string());
        }
    }

    fn has_failed(&self) -> bool {
        self.failed.lock().unwrap_or_else(|p| p.into_inner()).is_some()
    }
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if !self.has_failed() {
            match self.file.write_all(buf) {
                Ok(()) => {
                    self.file_pos = self.pos + buf.len() as u64;
                    self.end.bytes.fetch_max(self.file_pos, Ordering::Relaxed)
                }
                Err(e) => {
                    self.fail(&e);
                    0
                }
            };
        }
        // After a failure the file is virtual: positions stay consistent for the writer.
        self.pos += buf.len() as u64;
        self.virtual_end = self.virtual_end.max(self.pos);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        if !self.has_failed() {
            if let Err(e) = self.file.flush() {
                self.fail(&e);
            }
        }
        Ok(())
    }
}

impl Seek for Counted {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let target = match to {
            SeekFrom::Start(p) => p as i128,
            SeekFrom::Current(d) => self.pos as i128 + d as i128,
            SeekFrom::End(d) => self.virtual_end as i128 + d as i128,
        };
        self.pos = target.clamp(0, u64::MAX as i128) as u64;
        if !self.has_failed() && self.pos != self.file_pos {
            match self.file.seek(SeekFrom::Start(self.pos)) {
                Ok(p) => self.file_pos = p,
                Err(e) => self.fail(&e),
            }
        }
        Ok(self.pos)
    }
}

/// The JSON Schemas of the channels (the telemetry schema names the fields every message has).
pub mod schemas {
    /// `/telemetry`.
    pub const TELEMETRY: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"tendon_teleop.Telemetry","description":"One control cycle: the telemetry message, plus the cycle index and the loop clock [ns].","type":"object","required":["cycle","t_ns","t","seq","state","q_des","q","clipped","tensions","displacements","counts_cmd","counts_actual","measured","faults","loop"],"properties":{"cycle":{"type":"integer","minimum":1},"t_ns":{"type":"integer","description":"loop clock [ns since the controller started]"},"t":{"type":"number","description":"[s]"},"seq":{"type":"integer"},"state":{"type":"string","enum":["init","enabling","holding","running","fault","stopped"]},"q_des":{"type":"object"},"q":{"type":"object"},"clipped":{"type":"boolean"},"tensions":{"type":"array","items":{"type":"number"},"description":"[N]"},"displacements":{"type":"array","items":{"type":"number"},"description":"[m]"},"counts_cmd":{"type":"array","items":{"type":"integer"}},"counts_actual":{"type":"array","items":{"type":"integer"}},"measured":{"type":"object"},"faults":{"type":"array"},"command_error":{"type":["object","null"]},"loop":{"type":"object"}}}"#;
    /// `/command`.
    pub const COMMAND: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"tendon_teleop.Command","description":"An operator command as the controller took it, at the cycle that read it.","type":"object","required":["cycle","seq","q"],"properties":{"cycle":{"type":"integer"},"seq":{"type":"integer"},"q":{"type":"object","description":"kappa [1/m] and eps (null: the configured default), or sections of them, or a tendon-space command's displacements [m], or a task-space tip or tip_delta [m]"}}}"#;
    /// `/can`.
    pub const CAN: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"tendon_teleop.CanFrame","type":"object","required":["cycle","bus","id","data","dir"],"properties":{"cycle":{"type":"integer"},"bus":{"type":"integer","minimum":0},"id":{"type":"integer","minimum":0,"maximum":2047},"data":{"type":"string","pattern":"^([0-9A-F]{2})*$"},"dir":{"type":"string","enum":["tx","rx"]}}}"#;
    /// `/config`.
    pub const CONFIG: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"tendon_teleop.Config","description":"The whole configuration in force from this cycle on (the TOML's keys and nesting).","type":"object","required":["cycle","config"],"properties":{"cycle":{"type":"integer"},"config":{"type":"object"}}}"#;
    /// `/event`.
    pub const EVENT: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"tendon_teleop.Event","type":"object","required":["cycle","kind"],"properties":{"cycle":{"type":"integer"},"kind":{"type":"string","enum":["state","fault","request","config_applied","drive","lease","recording_started","recording_stopped","recording_failed"]}}}"#;
}

/// How often a chunk is closed and the file flushed at the latest.
const FLUSH_EVERY: Duration = Duration::from_millis(250);
/// How long the thread sleeps when nothing waits.
const IDLE: Duration = Duration::from_millis(5);

struct Channels {
    telemetry: u16,
    command: u16,
    can: u16,
    config: u16,
    event: u16,
    scene: u16,
}

struct Out {
    w: mcap::Writer<BufWriter<Counted>>,
    ch: Channels,
    seq: u32,
    messages: u64,
    buf: String,
}

impl Out {
    fn put(&mut self, channel: u16, log_time: u64, data: &[u8]) -> Result<(), String> {
        self.seq = self.seq.wrapping_add(1);
        let header =
            mcap::records::MessageHeader { channel_id: channel, sequence: self.seq, log_time, publish_time: log_time };
        self.w.write_to_known_channel(&header, data).map_err(|e| e.to_string())?;
        self.messages += 1;
        Ok(())
    }

    fn put_json(&mut self, channel: u16, log_time: u64, v: &Value) -> Result<(), String> {
        let bytes = serde_json::to_vec(v).map_err(|e| e.to_string())?;
        self.put(channel, log_time, &bytes)
    }
}

fn open(file: File, counters: Arc<Counters>, failed: Arc<std::sync::Mutex<Option<String>>>) -> Result<Out, String> {
    let sink =
        BufWriter::with_capacity(1 << 20, Counted { file, pos: 0, virtual_end: 0, file_pos: 0, end: counters, failed });
    let opts =
        mcap::WriteOptions::new().profile("").compression(Some(mcap::Compression::Zstd)).chunk_size(Some(1 << 20));
    let mut w = mcap::Writer::with_options(sink, opts).map_err(|e| e.to_string())?;
    let none = BTreeMap::new();
    let mut channel = |topic: &str, schema: &str, data: &str| -> Result<u16, String> {
        let s = w.add_schema(schema, "jsonschema", data.as_bytes()).map_err(|e| e.to_string())?;
        w.add_channel(s, topic, "json", &none).map_err(|e| e.to_string())
    };
    let ch = Channels {
        telemetry: channel("/telemetry", "tendon_teleop.Telemetry", schemas::TELEMETRY)?,
        command: channel("/command", "tendon_teleop.Command", schemas::COMMAND)?,
        can: channel("/can", "tendon_teleop.CanFrame", schemas::CAN)?,
        config: channel("/config", "tendon_teleop.Config", schemas::CONFIG)?,
        event: channel("/event", "tendon_teleop.Event", schemas::EVENT)?,
        scene: channel("/scene", "foxglove.SceneUpdate", scene::SCENE_UPDATE_SCHEMA)?,
    };
    Ok(Out { w, ch, seq: 0, messages: 0, buf: String::with_capacity(256) })
}

/// The state a recording keeps between batches.
struct Clock {
    epoch: Arc<std::sync::atomic::AtomicU64>,
    last_cycle: u64,
    last_ns: u64,
    period_ns: u64,
}

impl Clock {
    /// Log time of cycle `c` [ns since the Unix epoch].
    fn at(&self, c: u64) -> u64 {
        let d = c as i128 - self.last_cycle as i128;
        (self.epoch() as i128 + self.last_ns as i128 + d * self.period_ns as i128).max(0) as u64
    }

    fn epoch(&self) -> u64 {
        self.epoch.load(Ordering::Acquire)
    }
}

/// Run one recording to its end.
pub fn run(job: Job) -> Outcome {
    let Job { file, path, mut consumer, notes, stop, counters, config, epoch_ns } = job;
    let flag = consumer.flag.clone();
    let dropped0 = consumer.dropped();
    let io_error = Arc::new(std::sync::Mutex::new(None::<String>));
    let io_failed = || io_error.lock().unwrap_or_else(|p| p.into_inner()).clone();
    let mut out = match open(file, counters.clone(), io_error.clone()) {
        Ok(o) => o,
        Err(e) => {
            return Outcome {
                consumer,
                messages: 0,
                bytes: 0,
                dropped: 0,
                error: Some(format!("{}: {e}", path.display())),
            };
        }
    };
    let period_ns = 1_000_000_000 / u64::from(config.controller.rate_hz.max(1));
    let mut clock = Clock { epoch: epoch_ns, last_cycle: 0, last_ns: 0, period_ns };
    let mut st = Stream::new(config);
    let started = unix_ns();
    let mut result = st.config(&mut out, 0, started);
    if result.is_ok() {
        result = out.put_json(
            out.ch.event,
            started,
            &json!({"cycle": 0, "kind": "recording_started", "path": path.display().to_string()}),
        );
    }
    flag.set(result.is_ok());
    let mut last_flush = Instant::now();
    let mut stopping_since: Option<Instant> = None;
    while result.is_ok() {
        let n = match st.batch(&mut out, &mut consumer, &notes, &mut clock) {
            Ok(n) => n,
            Err(e) => {
                result = Err(e);
                break;
            }
        };
        counters.messages.store(out.messages, Ordering::Relaxed);
        counters.dropped.store(consumer.dropped() - dropped0, Ordering::Relaxed);
        if last_flush.elapsed() >= FLUSH_EVERY {
            if let Err(e) = out.w.flush() {
                result = Err(e.to_string());
                break;
            }
            last_flush = Instant::now();
        }
        if let Some(e) = io_failed() {
            result = Err(e);
            break;
        }
        if stop.load(Ordering::Acquire) {
            match stopping_since {
                None => {
                    // Off at the next cycle boundary; the cycle in flight still lands.
                    flag.set(false);
                    stopping_since = Some(Instant::now());
                }
                Some(t) if n == 0 && t.elapsed() >= Duration::from_millis(20) => break,
                Some(_) => {}
            }
        }
        if n == 0 {
            std::thread::sleep(IDLE);
        }
    }
    flag.set(false);
    let end = clock.at(clock.last_cycle).max(started);
    let error = match result {
        Ok(()) => {
            let stopped = json!({"cycle": clock.last_cycle, "kind": "recording_stopped", "messages": out.messages + 1});
            out.put_json(out.ch.event, end, &stopped).err()
        }
        Err(e) => {
            // Say why in the file too, if it still takes it.
            let _ = out.put_json(
                out.ch.event,
                end,
                &json!({"cycle": clock.last_cycle, "kind": "recording_failed", "reason": e}),
            );
            Some(e)
        }
    };
    let finish = out.w.finish().map_err(|e| e.to_string());
    let bytes = counters.bytes.load(Ordering::Relaxed);
    let error = error.or(finish.err()).or_else(io_failed).map(|e| format!("{}: {e}", path.display()));
    if let Some(e) = &error {
        tracing::warn!("recording stopped: {e}");
    }
    let dropped = consumer.dropped() - dropped0;
    discard(&mut consumer);
    Outcome { consumer, messages: out.messages, bytes, dropped, error }
}

/// Turning records into messages.
struct Stream {
    config: Config,
    names: Vec<String>,
    spatial: bool,
    scene_every: u64,
    /// A state change has been written (else the first cycle says the state it starts in).
    state_seen: bool,
}

impl Stream {
    fn new(config: Config) -> Stream {
        let names = config.manipulator.tendons.iter().map(|t| t.name.clone()).collect();
        let spatial = config.is_spatial();
        let scene_every = u64::from((config.controller.rate_hz / config.server.telemetry_hz.max(1)).max(1));
        Stream { config, names, spatial, scene_every, state_seen: false }
    }

    fn config(&mut self, out: &mut Out, cycle: u64, t: u64) -> Result<(), String> {
        let v = json!({"cycle": cycle, "config": self.config});
        out.put_json(out.ch.config, t, &v)
    }

    /// Everything waiting; returns how many records it wrote.
    fn batch(
        &mut self,
        out: &mut Out,
        c: &mut TapConsumer,
        notes: &Receiver<Note>,
        clock: &mut Clock,
    ) -> Result<usize, String> {
        let mut n = 0;
        // Commands and events first: they belong to cycles at or before the ones drained next.
        while let Some(r) = c.commands.pop() {
            self.command(out, &r, clock)?;
            n += 1;
        }
        while let Some(r) = c.events.pop() {
            self.event(out, &r, clock)?;
            n += 1;
        }
        while let Some(r) = c.cycles.pop() {
            let t = &r.telemetry;
            if clock.last_cycle == 0 && !self.state_seen {
                // The state the recording starts in (its changes follow as they happen).
                let v = json!({"cycle": t.seq, "kind": "state", "from": null, "to": t.state.name()});
                out.put_json(out.ch.event, clock.epoch() + r.now_ns, &v)?;
            }
            clock.last_cycle = t.seq;
            clock.last_ns = r.now_ns;
            let log = clock.at(t.seq);
            let mut v = t.to_json(&self.names);
            v["cycle"] = json!(t.seq);
            v["t_ns"] = json!(r.now_ns);
            out.put_json(out.ch.telemetry, log, &v)?;
            if t.seq % self.scene_every == 0 {
                let measured = (t.measured.updates > 0).then_some(&t.measured.q);
                let s = scene::scene_update(&self.config, &t.q, measured, log);
                out.put_json(out.ch.scene, log, &s)?;
            }
            n += 1;
        }
        while let Some(r) = c.frames.pop() {
            self.frame(out, &r, clock)?;
            n += 1;
        }
        while let Ok(note) = notes.try_recv() {
            let log = clock.at(clock.last_cycle);
            match note {
                Note::Event(kind, mut fields) => {
                    if !fields.is_object() {
                        fields = json!({});
                    }
                    fields["cycle"] = json!(clock.last_cycle);
                    fields["kind"] = json!(kind);
                    out.put_json(out.ch.event, log, &fields)?;
                }
                Note::Config(cfg) => {
                    self.config = *cfg;
                    self.names = self.config.manipulator.tendons.iter().map(|t| t.name.clone()).collect();
                    self.config(out, clock.last_cycle, log)?;
                }
            }
            n += 1;
        }
        Ok(n)
    }

    fn command(&self, out: &mut Out, r: &CommandRecord, clock: &Clock) -> Result<(), String> {
        let c = &r.command;
        let section = |j: usize| {
            let s = c.section(j);
            let kappa = if self.spatial { json!([s.kappa[0], s.kappa[1]]) } else { json!(s.kappa[0]) };
            match s.eps {
                Some(e) => json!({"kappa": kappa, "eps": e}),
                None => json!({"kappa": kappa}),
            }
        };
        let q = match &c.goal {
            Goal::Tendons(y) => json!({"displacements": &y[..]}),
            Goal::Tip(p) => json!({"tip": p}),
            Goal::TipDelta(d) => json!({"tip_delta": d}),
            Goal::Sections(s) if s.as_slice().len() <= 1 => section(0),
            Goal::Sections(s) => json!({"sections": (0..s.as_slice().len()).map(section).collect::<Vec<_>>()}),
        };
        out.put_json(out.ch.command, clock.at(r.cycle), &json!({"cycle": r.cycle, "seq": c.seq, "q": q}))
    }

    fn event(&mut self, out: &mut Out, r: &EventRecord, clock: &Clock) -> Result<(), String> {
        let v = match r.kind {
            EventKind::State { from, to } => {
                self.state_seen = true;
                json!({"kind": "state", "from": from.name(), "to": to.name()})
            }
            EventKind::Fault(f) => {
                json!({"kind": "fault", "name": f.name(), "node": f.node, "code": f.code, "message": f.message()})
            }
            EventKind::Request(r, before_command) => json!({
                "kind": "request",
                "request": r.name(),
                "before_command": before_command,
            }),
            EventKind::ConfigApplied => json!({"kind": "config_applied"}),
            EventKind::DriveUp { node, identity: id, position, homing_offset } => json!({
                "kind": "drive",
                "node": node,
                "device_type": id.device_type,
                "vendor_id": id.vendor_id,
                "product_code": id.product_code,
                "revision": id.revision,
                "serial": id.serial,
                "name": id.name(),
                "position": position,
                "homing_offset": homing_offset,
            }),
        };
        let mut v = v;
        v["cycle"] = json!(r.cycle);
        out.put_json(out.ch.event, clock.at(r.cycle), &v)
    }

    fn frame(&self, out: &mut Out, r: &FrameRecord, clock: &Clock) -> Result<(), String> {
        let f = &r.frame;
        let mut buf = std::mem::take(&mut out.buf);
        buf.clear();
        let dir = match r.dir {
            Direction::Tx => "tx",
            Direction::Rx => "rx",
        };
        let _ = write!(buf, r#"{{"cycle":{},"bus":{},"id":{},"data":""#, r.cycle, r.bus, f.id);
        for b in f.payload() {
            let _ = write!(buf, "{b:02X}");
        }
        let _ = write!(buf, r#"","dir":"{dir}"}}"#);
        let res = out.put(out.ch.can, clock.at(r.cycle), buf.as_bytes());
        out.buf = buf;
        res
    }
}
