//! The recorder's writer thread: the tap's rings and the server's notes in, MCAP out.
//!
//! Every 5 ms it drains what the controller handed over and writes it; at least every
//! 250 ms (and whenever a chunk reaches 1 MiB uncompressed) it closes the chunk and
//! flushes the file, so a reader streaming a file cut short gets everything up to there.
//! On stop it turns the tap off, takes the last records, writes the chunk and message
//! indexes and the summary, and hands the tap's consuming end back. A write error (a full
//! disk) ends the recording there: the tap goes off, the loop goes on, the error is kept.

use super::{encode, scene};
use crate::config::Config;
use crate::control::tap::{CommandRecord, EventKind, EventRecord, FrameRecord, TapConsumer};
use std::collections::BTreeMap;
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
    /// The message being encoded (its space kept from one to the next).
    buf: Vec<u8>,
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

    /// Write the message `encode` puts in the reused buffer.
    fn put_with(
        &mut self,
        channel: u16,
        log_time: u64,
        encode: impl FnOnce(&mut Vec<u8>) -> serde_json::Result<()>,
    ) -> Result<(), String> {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        let res = match encode(&mut buf) {
            Ok(()) => self.put(channel, log_time, &buf),
            Err(e) => Err(e.to_string()),
        };
        self.buf = buf;
        res
    }
}

fn open(file: File, counters: Arc<Counters>, failed: Arc<std::sync::Mutex<Option<String>>>) -> Result<Out, String> {
    let sink =
        BufWriter::with_capacity(1 << 20, Counted { file, pos: 0, virtual_end: 0, file_pos: 0, end: counters, failed });
    // Compression on this thread: zstd's workers would be new threads (and, under the
    // controller's mlockall, new locked stacks and buffers) for every chunk.
    let opts = mcap::WriteOptions::new()
        .profile("")
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(1 << 20));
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
    Ok(Out { w, ch, seq: 0, messages: 0, buf: Vec::with_capacity(16 << 10) })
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
        let p = path.display().to_string();
        result = out.put_with(out.ch.event, started, |b| encode::recording_started(b, &p));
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
            let messages = out.messages + 1;
            out.put_with(out.ch.event, end, |b| encode::recording_stopped(b, clock.last_cycle, messages)).err()
        }
        Err(e) => {
            // Say why in the file too, if it still takes it.
            let _ = out.put_with(out.ch.event, end, |b| encode::recording_failed(b, clock.last_cycle, &e));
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
        let cfg = &self.config;
        out.put_with(out.ch.config, t, |b| encode::config(b, cycle, cfg))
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
                let to = t.state.name();
                out.put_with(out.ch.event, clock.epoch() + r.now_ns, |b| encode::initial_state(b, t.seq, to))?;
            }
            clock.last_cycle = t.seq;
            clock.last_ns = r.now_ns;
            let log = clock.at(t.seq);
            let names = &self.names;
            out.put_with(out.ch.telemetry, log, |b| encode::telemetry(b, t, names, r.now_ns))?;
            if t.seq % self.scene_every == 0 {
                let measured = (t.measured.updates > 0).then_some(&t.measured.q);
                let cfg = &self.config;
                out.put_with(out.ch.scene, log, |b| scene::write_scene_update(b, cfg, &t.q, measured, log))?;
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
                Note::Event(kind, fields) => {
                    let cycle = clock.last_cycle;
                    out.put_with(out.ch.event, log, |b| encode::note_event(b, cycle, kind, fields))?;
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
        let spatial = self.spatial;
        out.put_with(out.ch.command, clock.at(r.cycle), |b| encode::command(b, r, spatial))
    }

    fn event(&mut self, out: &mut Out, r: &EventRecord, clock: &Clock) -> Result<(), String> {
        if matches!(r.kind, EventKind::State { .. }) {
            self.state_seen = true;
        }
        out.put_with(out.ch.event, clock.at(r.cycle), |b| encode::event(b, r))
    }

    fn frame(&self, out: &mut Out, r: &FrameRecord, clock: &Clock) -> Result<(), String> {
        out.put_with(out.ch.can, clock.at(r.cycle), |b| {
            encode::frame(b, r);
            Ok(())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::{CanFrame, Direction};
    use crate::control::Telemetry;
    use crate::control::safety::State;
    use crate::control::tap::CycleRecord;
    use crate::record::encode::reference;
    use crate::record::scene::reference::scene_update;
    use crate::sync::ring;
    use crate::wire::{Command, SectionCommand};
    use serde_json::{Value, json};

    /// A recording of known records, through the writer thread's [`run`] into a file and
    /// back through [`crate::record::reader::messages`]: every message is the one the
    /// builders through `Value` gave, in order, at its log time, and valid against its
    /// channel's schema (the schema records of the file).
    fn records_back(path: &str) {
        let mut cfg = Config::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path)).unwrap();
        cfg.controller.rate_hz = 1000;
        cfg.server.telemetry_hz = 100;
        let spatial = cfg.is_spatial();
        let sec_m = if spatial { 3 } else { 2 };
        let k = cfg.manipulator.section_configs().len();
        let n = cfg.manipulator.tendons.len();
        let names: Vec<String> = cfg.manipulator.tendons.iter().map(|t| t.name.clone()).collect();
        let (mut cp, cycles) = ring(64);
        let (mut fp, frames) = ring(64);
        let (mut mp, commands) = ring(8);
        let (mut ep, events) = ring(8);
        let flag = Arc::new(crate::control::tap::TapFlag::default());
        let consumer = TapConsumer { flag, cycles, frames, commands, events };
        // An hour ahead of the wall clock: the stop's log time is the last cycle's, not the
        // wall clock's at the start.
        let epoch = unix_ns() + 3_600_000_000_000;
        let period = 1_000_000;
        let mut want: Vec<(&str, u64, Value)> = Vec::new();

        let c1 = Command::new([12.5, -3.0], Some(0.01), 1);
        let c2 = Command::of_sections(&vec![SectionCommand { kappa: [-1.0, 0.0], eps: None }; k], 2);
        for (cycle, c) in [(1, c1), (3, c2)] {
            let r = CommandRecord { cycle, command: c };
            assert!(mp.push(&r));
            want.push(("/command", epoch + cycle * period, reference::command(&r, spatial)));
        }
        let ev = EventRecord { cycle: 2, kind: EventKind::State { from: State::Holding, to: State::Running } };
        assert!(ep.push(&ev));
        want.push(("/event", epoch + 2 * period, reference::event(&ev)));
        let mut t = Telemetry::initial(k, sec_m, n, 1000);
        t.state = State::Running;
        t.measured.updates = 1;
        for seq in 1..=25u64 {
            t.seq = seq;
            t.t = seq as f64 * 1e-3;
            t.q.v[0] = -(seq as f64);
            t.q.v[1] = if seq == 20 { f64::NAN } else { 0.5 };
            t.measured.q.v[0] = seq as f64 * 0.9;
            t.tensions = crate::model::TendonVec::from_slice(&vec![seq as f64 / 3.0; n]);
            let now_ns = seq * period;
            assert!(cp.push(&CycleRecord { now_ns, telemetry: t }));
            let log = epoch + now_ns;
            want.push(("/telemetry", log, reference::telemetry(&t, &names, now_ns)));
            if seq % 10 == 0 {
                want.push(("/scene", log, scene_update(&cfg, &t.q, Some(&t.measured.q), log)));
            }
        }
        for (i, dir) in [Direction::Tx, Direction::Rx, Direction::Tx].into_iter().enumerate() {
            let r = FrameRecord {
                cycle: 25,
                bus: i as u8,
                dir,
                frame: CanFrame::new(0x181 + i as u16, &[0xde, 0xad, i as u8]).unwrap(),
            };
            assert!(fp.push(&r));
            want.push(("/can", epoch + 25 * period, serde_json::from_str(&reference::frame(&r)).unwrap()));
        }
        let (notes_tx, notes) = std::sync::mpsc::channel();
        let lease = json!({"holder": "operator-1", "cycle": "overwritten"});
        notes_tx.send(Note::Event("lease", lease.clone())).unwrap();
        want.push(("/event", epoch + 25 * period, reference::note_event(25, "lease", lease)));
        let mut cfg2 = cfg.clone();
        cfg2.server.telemetry_hz = 50;
        notes_tx.send(Note::Config(Box::new(cfg2.clone()))).unwrap();
        want.push(("/config", epoch + 25 * period, json!({"cycle": 25, "config": cfg2})));

        let dir = tempfile::tempdir().unwrap();
        let file_path = dir.path().join("run.mcap");
        let stop = Arc::new(AtomicBool::new(true));
        let job = Job {
            file: File::create(&file_path).unwrap(),
            path: file_path.clone(),
            consumer,
            notes,
            stop,
            counters: Arc::new(Counters::default()),
            config: cfg.clone(),
            epoch_ns: Arc::new(AtomicU64::new(epoch)),
        };
        let outcome = run(job);
        assert!(outcome.error.is_none(), "{:?}", outcome.error);
        let total = want.len() as u64 + 3;
        assert_eq!(outcome.messages, total);
        want.push((
            "/event",
            epoch + 25 * period,
            json!({"cycle": 25, "kind": "recording_stopped", "messages": total}),
        ));

        let schemas: BTreeMap<&str, &str> = [
            ("/telemetry", schemas::TELEMETRY),
            ("/command", schemas::COMMAND),
            ("/can", schemas::CAN),
            ("/config", schemas::CONFIG),
            ("/event", schemas::EVENT),
            ("/scene", scene::SCENE_UPDATE_SCHEMA),
        ]
        .into_iter()
        .collect();
        let validators: BTreeMap<&str, jsonschema::Validator> = schemas
            .iter()
            .map(|(t, s)| (*t, jsonschema::validator_for(&serde_json::from_str(s).unwrap()).unwrap()))
            .collect();
        let mut got: Vec<(String, u64, Value)> = Vec::new();
        let pass = crate::record::reader::messages(&file_path, |topic, log, data| {
            got.push((topic.to_string(), log, serde_json::from_slice(data).unwrap()));
            Ok(())
        })
        .unwrap();
        assert!(pass.truncated.is_none());
        // The start: the configuration and recording_started, at the wall clock of the start.
        assert_eq!(got[0].0, "/config");
        assert_eq!(got[0].2, json!({"cycle": 0, "config": cfg}));
        assert_eq!(got[1].0, "/event");
        let p = file_path.display().to_string();
        assert_eq!(got[1].2, json!({"cycle": 0, "kind": "recording_started", "path": p}));
        assert_eq!(got.len(), want.len() + 2);
        for (i, ((topic, log, v), (wt, wl, wv))) in got[2..].iter().zip(&want).enumerate() {
            assert_eq!((topic.as_str(), *log), (*wt, *wl), "message {i}");
            assert_eq!(v, wv, "message {i} on {topic}");
        }
        for (topic, _, v) in &got {
            let errs: Vec<String> = validators[topic.as_str()].iter_errors(v).map(|e| e.to_string()).collect();
            assert!(errs.is_empty(), "{topic}: {errs:?}");
        }
        // The scenes drew the lines (one per section, one measured), but the NaN one none.
        let scenes: Vec<&Value> = got.iter().filter(|m| m.0 == "/scene").map(|m| &m.2).collect();
        assert_eq!(scenes.len(), 2);
        assert_eq!(scenes[0]["entities"][0]["lines"].as_array().unwrap().len(), k + 1);
        assert_eq!(scenes[1]["entities"][0]["lines"].as_array().unwrap().len(), 1);
    }

    #[test]
    fn a_recording_reads_back_as_the_value_builders_messages() {
        records_back("config/default.toml");
        records_back("config/two-section.toml");
    }
}
