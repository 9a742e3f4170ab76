//! The real controller behind the server's [`ControlPort`]: commands and requests go into
//! the controller's lock-free slots, telemetry comes out of its seqlock; nothing here
//! blocks the async runtime or the real-time thread.

use super::control_port::{ControlPort, LoopMetrics, SwapError};
use crate::config::Config;
use crate::control::{Command, ControlError, Controller, State, Telemetry};
use crate::record::Recorder;
use serde_json::Value;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, RwLock};

/// How long shutdown waits for a recording to close before it disables the drives anyway
/// (a hung disk must not keep them enabled).
const SHUTDOWN_CLOSE_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

/// A running [`Controller`] as the server sees it.
pub struct LiveControl {
    ctl: RwLock<Option<Controller>>,
    recorder: Option<Recorder>,
    names: Mutex<Vec<String>>,
    faults_seen: AtomicU64,
    last_fault_seq: AtomicU64,
    /// The last telemetry before shutdown, shown (as `stopped`) once the thread has ended.
    last: Mutex<Telemetry>,
}

impl LiveControl {
    /// Wrap a started controller; `cfg` names the tendons in telemetry.
    pub fn new(ctl: Controller, cfg: &Config) -> LiveControl {
        let recorder = Recorder::new(ctl.tap_slot(), cfg, ctl.epoch_ns());
        Self::with_recorder(ctl, cfg, recorder)
    }

    /// [`LiveControl::new`] with the controller's recorder made before it started
    /// ([`Recorder::detached`]).
    pub fn with_recorder(ctl: Controller, cfg: &Config, recorder: Option<Recorder>) -> LiveControl {
        LiveControl {
            recorder,
            ctl: RwLock::new(Some(ctl)),
            names: Mutex::new(cfg.manipulator.tendons.iter().map(|t| t.name.clone()).collect()),
            faults_seen: AtomicU64::new(0),
            last_fault_seq: AtomicU64::new(0),
            last: Mutex::new({
                let mut t = Telemetry::initial(
                    cfg.n_sections(),
                    if cfg.is_spatial() { 3 } else { 2 },
                    cfg.n_tendons(),
                    cfg.controller.rate_hz,
                );
                t.state = State::Stopped;
                t
            }),
        }
    }

    fn with<R>(&self, f: impl FnOnce(&Controller) -> R) -> Option<R> {
        let g = self.ctl.read().unwrap_or_else(|e| e.into_inner());
        g.as_ref().map(f)
    }

    /// Hold, disable the drives and join the control thread (graceful shutdown).
    pub fn shutdown(&self) {
        let ctl = self.ctl.write().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(c) = ctl {
            // Closed with its index and summary before the drives go: a recording
            // survives Ctrl-C. (The shutdown cycles themselves are not in it.)
            if let Some(r) = &self.recorder {
                r.stop_within(SHUTDOWN_CLOSE_WAIT);
            }
            let mut t = c.telemetry();
            c.shutdown();
            t.state = State::Stopped;
            *self.last.lock().unwrap_or_else(|e| e.into_inner()) = t;
        }
    }

    /// Count fault records not seen before (by their cycle number).
    fn note_faults(&self, t: &crate::control::Telemetry) {
        let last = self.last_fault_seq.load(Ordering::Relaxed);
        let mut newest = last;
        for f in t.faults.as_slice() {
            if f.seq > last {
                self.faults_seen.fetch_add(1, Ordering::Relaxed);
                newest = newest.max(f.seq);
            }
        }
        if newest > last {
            self.last_fault_seq.store(newest, Ordering::Relaxed);
        }
    }
}

impl ControlPort for LiveControl {
    fn command(&self, cmd: Command) {
        self.with(|c| c.command(cmd));
    }

    fn stop(&self) {
        self.with(|c| c.stop());
    }

    fn clutch(&self, engaged: bool) {
        // A clutch in the full request queue refused changes nothing (the console shows the
        // clutch as it is); a clutch out is never refused.
        self.with(|c| {
            c.clutch(engaged);
        });
    }

    fn sensor(&self, q: crate::model::Q, t: f64, session: u64) {
        self.with(|c| c.sensor(q, t, session));
    }

    fn drop_sensor(&self, session: u64) {
        self.with(|c| c.drop_sensor(session));
    }

    fn reset(&self) {
        // A reset the full request queue refused leaves the fault shown; the operator retries.
        self.with(|c| {
            c.reset();
        });
    }

    fn telemetry_json(&self) -> Value {
        let names = self.names.lock().unwrap_or_else(|e| e.into_inner());
        self.with(|c| {
            let t = c.telemetry();
            self.note_faults(&t);
            let mut v = t.to_json(&names);
            if let Some(r) = &self.recorder {
                v["recording"] = recording_brief(r);
            }
            v
        })
        .unwrap_or_else(|| self.last.lock().unwrap_or_else(|e| e.into_inner()).to_json(&names))
    }

    fn snapshot(&self) -> Option<(Telemetry, u64)> {
        self.with(|c| (c.telemetry(), c.epoch_ns()))
    }

    fn drives_json(&self) -> Value {
        use crate::control::bringup::Outcome;
        let names = self.names.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let report = self.with(|c| c.drives()).unwrap_or_default();
        let drives = report
            .as_slice()
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let id = &d.identity;
                crate::wire::DriveJson {
                    tendon: names.get(i).cloned().unwrap_or_default(),
                    node: d.node,
                    nmt_state: d.nmt.map(|s| match s {
                        crate::can::NmtState::BootUp => "boot_up",
                        crate::can::NmtState::PreOperational => "pre_operational",
                        crate::can::NmtState::Operational => "operational",
                        crate::can::NmtState::Stopped => "stopped",
                    }),
                    bring_up: match d.outcome {
                        Outcome::Idle => "idle",
                        Outcome::Working => "working",
                        Outcome::Done => "done",
                        Outcome::Failed(_) => "failed",
                    },
                    step: d.step,
                    error: match d.outcome {
                        Outcome::Failed(why) => Some(format!("node {}: {why}", d.node)),
                        _ => None,
                    },
                    identity: (id.device_type != 0).then(|| id.wire()),
                    homing_offset: d.homing_offset,
                    position_at_bring_up: d.position_at_bring_up,
                }
            })
            .collect();
        serde_json::to_value(crate::wire::Drives { drives }).expect("the drives serialise")
    }

    fn state(&self) -> &'static str {
        self.with(|c| c.telemetry().state.name()).unwrap_or("stopped")
    }

    fn swap_config(&self, cfg: Config) -> Result<(), SwapError> {
        let names: Vec<String> = cfg.manipulator.tendons.iter().map(|t| t.name.clone()).collect();
        let kept = self.recorder.as_ref().map(|_| cfg.clone());
        let r =
            self.with(|c| c.swap_config(cfg)).unwrap_or(Err(ControlError::Thread("the controller has stopped".into())));
        match r {
            Ok(()) => {
                *self.names.lock().unwrap_or_else(|e| e.into_inner()) = names;
                if let (Some(rec), Some(c)) = (&self.recorder, kept) {
                    rec.note(crate::record::Note::Config(Box::new(c)));
                }
                Ok(())
            }
            Err(ControlError::Conflict(what)) => Err(SwapError::Conflict(format!(
                "{what} cannot change while the drives are enabled, and they stay enabled until the \
                 server shuts down: restart the server with the new configuration file"
            ))),
            Err(e) => Err(SwapError::Invalid(e.to_string())),
        }
    }

    fn recorder(&self) -> Option<&Recorder> {
        self.recorder.as_ref()
    }

    fn metrics(&self) -> LoopMetrics {
        self.with(|c| {
            let s = c.loop_stats();
            self.note_faults(&c.telemetry());
            LoopMetrics {
                faults: self.faults_seen.load(Ordering::Relaxed),
                recording: self.recorder.as_ref().map(|r| {
                    let s = r.status();
                    super::control_port::RecordingMetrics {
                        on: s.state == "recording",
                        bytes: s.bytes,
                        messages: s.messages,
                        dropped: s.dropped,
                    }
                }),
                ..LoopMetrics::from(&s)
            }
        })
        .unwrap_or_default()
    }
}

/// What every client's telemetry says of the recording: its state, size and duration
/// (the path and the counters in full are `GET /api/recording`'s, with the token).
fn recording_brief(r: &Recorder) -> Value {
    let s = r.status();
    let brief = crate::wire::RecordingBrief { state: s.state, bytes: s.bytes, seconds: s.seconds, dropped: s.dropped };
    serde_json::to_value(brief).expect("a recording brief serialises")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// After shutdown the telemetry keeps its whole shape, with the last values and state
    /// `stopped`, so a dashboard still reading it shows the truth instead of breaking.
    #[test]
    fn telemetry_after_shutdown_is_the_last_snapshot_stopped() {
        let cfg = Config::default_config();
        let (bus, mut rig) = crate::sim::virtual_rig(&cfg, None).unwrap();
        let ctl = Controller::start(
            &cfg,
            bus,
            crate::control::StartOptions {
                measured: Some(rig.measured.clone()),
                plant: rig.plant(),
                ..Default::default()
            },
        )
        .unwrap();
        let live = LiveControl::new(ctl, &cfg);
        let t0 = std::time::Instant::now();
        while live.state() != "holding" {
            assert!(t0.elapsed().as_secs() < 20, "the drives never enabled: {}", live.telemetry_json());
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let before = live.telemetry_json();
        live.shutdown();
        let after = live.telemetry_json();
        assert_eq!(after["type"], "telemetry");
        assert_eq!(after["state"], "stopped");
        assert_eq!(live.state(), "stopped");
        for k in ["t", "seq", "q_des", "q", "tensions", "counts_cmd", "counts_actual", "measured", "faults", "loop"] {
            assert!(after.get(k).is_some(), "{k} missing after shutdown: {after}");
        }
        assert_eq!(after["tensions"].as_array().unwrap().len(), 3);
        assert!(after["seq"].as_u64() >= before["seq"].as_u64(), "{before} -> {after}");
    }
}
