//! Recording: every control cycle, frame, command, configuration and event to an MCAP file
//! that Foxglove and the `mcap` Python package read, written on a thread of its own.
//!
//! What it owns:
//! - [`Recorder`]: the one per controller. It puts the producing end of the controller's
//!   [tap](crate::control::tap) in place once, and for each recording starts a writer thread
//!   with the consuming end, which it gets back when the recording stops.
//! - [`writer`]: the writer thread: drains the tap's rings, turns records into JSON messages
//!   on the channels below, closes a chunk (and flushes the file) at least every 250 ms, so a
//!   file cut short by a kill or a power loss still streams up to its last closed chunk.
//! - [`scene`]: the backbone as `foxglove.SceneUpdate` for Foxglove's 3D panel.
//! - `encode`: each message's JSON written straight into the writer's reused buffer.
//!
//! Channels (JSON, a JSON Schema each): `/telemetry` (every cycle: the telemetry message
//! plus `cycle` and `t_ns`), `/command` (each operator command the controller took, with
//! its cycle), `/can` (every frame sent and received), `/config` (the whole configuration
//! at the start and after each change), `/event` (state changes, faults, operator requests,
//! lease changes, recording start and stop) and `/scene` (the backbone at `telemetry_hz`).
//! Log time is the loop's clock, offset to the wall clock at the controller's start.
//!
//! The real-time thread never waits on any of this: see [`crate::control::tap`].

mod encode;
pub mod export;
pub mod reader;
pub mod replay;
pub mod scene;
pub mod writer;

pub use writer::{Counters, Note, unix_ns};

use crate::config::Config;
use crate::control::tap::{TapConsumer, TapFlag, tap};
use crate::sync::BoxSlot;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// Why a recording cannot start.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Already recording (to this path).
    #[error("already recording to {0}")]
    Busy(String),
    /// Another start is still creating this file.
    #[error("a start is still creating {0} (a slow disk): try again when it is recording or off")]
    Opening(String),
    /// The last recording (this path) is still writing its index and summary.
    #[error("the last recording ({0}) is still closing: try again when it is off")]
    Closing(String),
    /// The name is taken (a file, a symbolic link, a FIFO, anything): a recording is a new
    /// file and never replaces one.
    #[error("{0} already exists: a recording is created new and never replaces a file")]
    Exists(String),
    /// The file cannot be created.
    #[error("cannot create the recording {path}: {reason}")]
    Create {
        /// The path asked for.
        path: String,
        /// The operating system's reason.
        reason: String,
    },
    /// The path is not acceptable (empty, not ending in .mcap, too long).
    #[error("recording path {0:?}: {1}")]
    BadPath(String, &'static str),
    /// A name for [`Recorder::start`] in the recordings directory that is not a plain file
    /// name ([`file_name`]).
    #[error("recording name {0:?}: {1}")]
    BadName(String, &'static str),
    /// The controller cannot record (its tap was taken).
    #[error("this controller cannot record")]
    Unavailable,
}

/// The state `GET /api/recording` shows.
#[derive(Debug, Clone, Serialize, PartialEq, schemars::JsonSchema)]
#[schemars(title = "recording", extend("additionalProperties" = false))]
pub struct RecordingStatus {
    /// `"off"`, `"starting"` (creating the file), `"recording"`, `"stopping"` (writing the
    /// index and summary), or `"failed"` (the last recording stopped on an error).
    #[schemars(extend("enum" = crate::wire::RECORDING_STATES))]
    pub state: &'static str,
    /// The file being (or last) written.
    pub path: Option<String>,
    /// Messages written so far.
    pub messages: u64,
    /// Records the controller could not hand over (its rings were full).
    pub dropped: u64,
    /// Bytes written to the file so far.
    pub bytes: u64,
    /// Seconds since the recording started (of the last one, when off).
    pub seconds: f64,
    /// Why the last recording stopped early, if it did.
    pub error: Option<String>,
}

struct Running {
    path: String,
    started: std::time::Instant,
    stop: Arc<AtomicBool>,
    notes: mpsc::Sender<Note>,
    counters: Arc<Counters>,
    thread: JoinHandle<writer::Outcome>,
}

/// The recorder's state. Its lock is only ever held for moments: opening the file and
/// waiting for a writer to close it (a slow or hung disk) happen without it, so the
/// telemetry and the API that read the state never wait on the disk.
struct Inner {
    consumer: Option<TapConsumer>,
    /// A start creating this file.
    opening: Option<String>,
    running: Option<Running>,
    /// A stopped recording whose writer is still writing its index and summary.
    closing: Option<Running>,
    last: Option<RecordingStatus>,
}

/// The recorder of one controller.
pub struct Recorder {
    flag: Arc<TapFlag>,
    inner: Mutex<Inner>,
    config: Mutex<Config>,
    /// Wall clock [ns since the Unix epoch] at the controller's cycle clock 0.
    epoch_ns: Arc<AtomicU64>,
}

/// How long [`Recorder::stop`] waits for the writer to close the file.
pub const STOP_WAIT: std::time::Duration = std::time::Duration::from_secs(3);

/// The longest recording path accepted \[bytes\].
pub const MAX_PATH: usize = 4096;

/// The longest file name `POST /api/recording` takes \[bytes\] (Linux's NAME_MAX).
pub const MAX_NAME: usize = 255;

/// How [`Recorder::start`] opens its file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Create {
    /// A new regular file only, opened with O_CREAT | O_EXCL | O_NOFOLLOW: a name that exists
    /// in any form (a file, a symbolic link, even a dangling one, a FIFO, a device) is
    /// [`RecordError::Exists`]. Nothing is overwritten, and the open never waits on a FIFO
    /// (an exclusive create never opens one). What the REST API and `--record` use.
    New,
    /// `--overwrite` on the command line: the path as the user named it, truncated if it
    /// exists (a FIFO or a device is opened as it is).
    Overwrite,
}

/// `name` if it is a plain file name for the recordings directory (`server.recordings_dir`):
/// 1 to [`MAX_NAME`] bytes ending in `.mcap`, no `/` or `\`, no `..`, not starting with
/// `.`, no control characters. Else [`RecordError::BadName`] saying which rule it breaks.
pub fn file_name(name: &str) -> Result<&str, RecordError> {
    let bad = |why: &'static str| Err(RecordError::BadName(name.chars().take(64).collect(), why));
    if name.is_empty() {
        return bad("empty: give a file name like run.mcap");
    }
    if name.len() > MAX_NAME {
        return bad("longer than 255 bytes");
    }
    if name.contains(['/', '\\']) {
        return bad("must be a file name in the recordings directory, without / or \\");
    }
    if name.contains("..") {
        return bad("must not contain ..");
    }
    if name.starts_with('.') {
        return bad("must not start with . (no hidden files)");
    }
    if name.chars().any(char::is_control) {
        return bad("must not contain control characters");
    }
    if !name.ends_with(".mcap") {
        return bad("must end in .mcap");
    }
    Ok(name)
}

/// Create `dir` (and its parents) if it is missing, and check that it is a directory: the
/// server's start does this for `server.recordings_dir`; the message names the directory.
pub fn prepare_dir(dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create the directory {}: {e}", dir.display()))?;
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(_) => Err(format!("{} is not a directory", dir.display())),
        Err(e) => Err(format!("cannot read {}: {e}", dir.display())),
    }
}

/// Open `path` for a recording as `create` says; an existing name under [`Create::New`] is
/// [`RecordError::Exists`].
pub fn create_file(path: &Path, create: Create) -> Result<std::fs::File, RecordError> {
    use std::os::unix::fs::OpenOptionsExt;
    let shown = || path.display().to_string();
    let mut o = std::fs::OpenOptions::new();
    o.write(true);
    match create {
        // create_new is O_CREAT | O_EXCL; O_NOFOLLOW on top refuses a link at the last component.
        Create::New => o.create_new(true).custom_flags(libc::O_NOFOLLOW),
        Create::Overwrite => o.create(true).truncate(true),
    };
    let file = o.open(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists || e.raw_os_error() == Some(libc::ELOOP) {
            RecordError::Exists(shown())
        } else {
            RecordError::Create { path: shown(), reason: e.to_string() }
        }
    })?;
    if create == Create::New {
        // What an exclusive create made is a regular file; anything else is refused.
        let regular = file.metadata().map(|m| m.is_file()).unwrap_or(false);
        if !regular {
            return Err(RecordError::Create { path: shown(), reason: "not a regular file".into() });
        }
    }
    Ok(file)
}

impl Recorder {
    /// A recorder for the controller whose tap slot is `slot`, running `cfg`; `epoch_ns` is
    /// the wall clock at its cycle clock 0. `None` when the slot is already taken.
    pub fn new(slot: &BoxSlot<crate::control::tap::TapProducer>, cfg: &Config, epoch_ns: u64) -> Option<Recorder> {
        let (r, producer) = Self::detached(cfg);
        r.set_epoch(epoch_ns);
        slot.put_if_empty(producer).ok()?;
        Some(r)
    }

    /// A recorder and the producing end of its tap, for a controller not started yet
    /// (`StartOptions::tap`): a recording started before the controller holds
    /// every cycle from the first, which is what lets `replay` reproduce it exactly. Set the
    /// controller's [`Recorder::set_epoch`] once it runs.
    pub fn detached(cfg: &Config) -> (Recorder, Box<crate::control::tap::TapProducer>) {
        let (producer, consumer) = tap();
        let flag = consumer.flag.clone();
        let r = Recorder {
            flag,
            inner: Mutex::new(Inner {
                consumer: Some(consumer),
                opening: None,
                running: None,
                closing: None,
                last: None,
            }),
            config: Mutex::new(cfg.clone()),
            epoch_ns: Arc::new(AtomicU64::new(unix_ns())),
        };
        (r, Box::new(producer))
    }

    /// The wall clock [ns since the Unix epoch] at the controller's cycle clock 0.
    pub fn set_epoch(&self, epoch_ns: u64) {
        self.epoch_ns.store(epoch_ns, Ordering::Release);
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Start recording to `path` (must end in `.mcap`), opened as `create` says.
    pub fn start(&self, path: &Path, create: Create) -> Result<(), RecordError> {
        let shown = path.display().to_string();
        if shown.is_empty() || shown.len() > MAX_PATH {
            return Err(RecordError::BadPath(shown, "must be 1 to 4096 bytes"));
        }
        if path.extension().and_then(|e| e.to_str()) != Some("mcap") {
            return Err(RecordError::BadPath(shown, "must end in .mcap"));
        }
        let mut inner = self.lock();
        self.reap(&mut inner);
        if let Some(r) = &inner.running {
            return Err(RecordError::Busy(r.path.clone()));
        }
        if let Some(p) = &inner.opening {
            return Err(RecordError::Opening(p.clone()));
        }
        if let Some(r) = &inner.closing {
            return Err(RecordError::Closing(r.path.clone()));
        }
        let Some(mut consumer) = inner.consumer.take() else { return Err(RecordError::Unavailable) };
        inner.opening = Some(shown.clone());
        drop(inner);
        // Created without the lock: a hung disk holds this start only.
        let created = create_file(path, create);
        let mut inner = self.lock();
        inner.opening = None;
        let file = match created {
            Ok(f) => f,
            Err(e) => {
                inner.consumer = Some(consumer);
                return Err(e);
            }
        };
        // Leftovers of an earlier recording's last cycles are not this one's.
        writer::discard(&mut consumer);
        let (tx, rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let counters = Arc::new(Counters::default());
        let cfg = self.config.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let job = writer::Job {
            file,
            path: PathBuf::from(path),
            consumer,
            notes: rx,
            stop: stop.clone(),
            counters: counters.clone(),
            config: cfg,
            epoch_ns: self.epoch_ns.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || writer::run(job))
            .map_err(|e| RecordError::Create { path: shown.clone(), reason: e.to_string() })?;
        inner.running =
            Some(Running { path: shown, started: std::time::Instant::now(), stop, notes: tx, counters, thread });
        drop(inner);
        // Answered when the writer has the file's header and configuration down (or has
        // failed, or 2 s went by).
        let t0 = std::time::Instant::now();
        let writing = || self.lock().running.as_ref().is_some_and(|r| !r.thread.is_finished());
        while !self.flag.is_on() && writing() && t0.elapsed() < std::time::Duration::from_secs(2) {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        Ok(())
    }

    /// [`Recorder::stop_within`] [`STOP_WAIT`]: what the API's stop waits for.
    pub fn stop(&self) -> bool {
        self.stop_within(STOP_WAIT)
    }

    /// Stop recording (the writer writes the index and summary and closes the file) and
    /// wait up to `wait` for it, or for an earlier stop's writer, to finish; false when not
    /// recording. A writer still closing after `wait` (a slow or hung disk) goes on alone,
    /// `"stopping"` until it is done.
    pub fn stop_within(&self, wait: std::time::Duration) -> bool {
        let mut inner = self.lock();
        self.reap(&mut inner);
        let was_recording = match inner.running.take() {
            Some(r) => {
                r.stop.store(true, Ordering::Release);
                inner.closing = Some(r);
                true
            }
            None => false,
        };
        let Some(path) = inner.closing.as_ref().map(|r| r.path.clone()) else { return was_recording };
        drop(inner);
        let t0 = std::time::Instant::now();
        loop {
            let mut inner = self.lock();
            self.reap(&mut inner);
            if inner.closing.is_none() {
                return was_recording;
            }
            drop(inner);
            if t0.elapsed() >= wait {
                tracing::warn!(
                    "the recording {path} is still closing after {:.1} s; it goes on alone",
                    wait.as_secs_f64()
                );
                return was_recording;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    }

    /// A recording that ended on its own (a write error) or finished closing: take its
    /// consumer back (the join is immediate: the thread has finished).
    fn reap(&self, inner: &mut Inner) {
        if inner.running.as_ref().is_some_and(|r| r.thread.is_finished()) {
            let r = inner.running.take().expect("checked");
            self.end(inner, r);
        }
        if inner.closing.as_ref().is_some_and(|r| r.thread.is_finished()) {
            let r = inner.closing.take().expect("checked");
            self.end(inner, r);
        }
    }

    /// Join a recording's writer (stopped, or ended on its own): keep how it ended, and take
    /// the tap's consuming end back for the next one.
    fn end(&self, inner: &mut Inner, r: Running) {
        let status = Self::status_of(&r, "failed", None);
        match r.thread.join() {
            Ok(o) => {
                inner.last = Some(RecordingStatus {
                    state: if o.error.is_some() { "failed" } else { "off" },
                    messages: o.messages,
                    bytes: o.bytes,
                    dropped: o.dropped,
                    error: o.error,
                    ..status
                });
                inner.consumer = Some(o.consumer);
            }
            // The tap's consuming end went with the thread: no more recordings.
            Err(_) => {
                self.flag.set(false);
                inner.last = Some(RecordingStatus { error: Some("the recorder failed".into()), ..status });
            }
        }
    }

    fn status_of(r: &Running, state: &'static str, error: Option<String>) -> RecordingStatus {
        RecordingStatus {
            state,
            path: Some(r.path.clone()),
            messages: r.counters.messages.load(Ordering::Relaxed),
            dropped: r.counters.dropped.load(Ordering::Relaxed),
            bytes: r.counters.bytes.load(Ordering::Relaxed),
            seconds: r.started.elapsed().as_secs_f64(),
            error,
        }
    }

    /// The state now.
    pub fn status(&self) -> RecordingStatus {
        let mut inner = self.lock();
        self.reap(&mut inner);
        let off =
            RecordingStatus { state: "off", path: None, messages: 0, dropped: 0, bytes: 0, seconds: 0.0, error: None };
        if let Some(r) = &inner.running {
            Self::status_of(r, "recording", None)
        } else if let Some(r) = &inner.closing {
            Self::status_of(r, "stopping", None)
        } else if let Some(p) = &inner.opening {
            RecordingStatus { state: "starting", path: Some(p.clone()), ..off }
        } else {
            inner.last.clone().unwrap_or(off)
        }
    }

    /// True while recording.
    pub fn is_recording(&self) -> bool {
        self.status().state == "recording"
    }

    /// Tell the recording (if any) about `note`; a new configuration is also kept for the
    /// next recording's `/config`.
    pub fn note(&self, note: Note) {
        if let Note::Config(c) = &note {
            *self.config.lock().unwrap_or_else(|e| e.into_inner()) = (**c).clone();
        }
        if let Some(r) = &self.lock().running {
            let _ = r.notes.send(note);
        }
    }
}

impl Drop for Recorder {
    /// A recording still running is stopped and waited for ([`Recorder::stop`]); one
    /// already closing was waited for by the stop that closed it.
    fn drop(&mut self) {
        if self.lock().running.is_some() {
            self.stop();
        }
    }
}
