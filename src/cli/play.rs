//! `play`: a script of timed commands through the real controller and bus, telemetry lines out.

use crate::can::CanBus;
use crate::config::Config;
use crate::control::{ControlError, Controller, StartOptions};
use crate::model::Measured;
use crate::sync::SlotReader;
use crate::wire::ScriptLine;
use std::io::Write;
use std::time::{Duration, Instant};

/// Why `play` stopped.
#[derive(Debug, thiserror::Error)]
pub enum PlayError {
    /// The controller did not start.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// Writing telemetry failed.
    #[error("cannot write telemetry: {0}")]
    Io(#[from] std::io::Error),
    /// The recording could not start.
    #[error("--record: {0}")]
    Record(#[from] crate::record::RecordError),
}

/// Options of [`play`] beyond the script.
#[derive(Default)]
pub struct PlayOptions<'a> {
    /// The virtual rig's plant, stepped with the controller ([`crate::sim::VirtualRig::plant`]).
    pub plant: Option<crate::sim::PlantStep>,
    /// Stop at this many seconds (default: last t + 1 s).
    pub seconds: Option<f64>,
    /// Record the run to this MCAP file, opened as the [`crate::record::Create`] says.
    pub record: Option<(&'a std::path::Path, crate::record::Create)>,
}

/// Send `script`'s commands at their times through a controller on `bus` (the current one
/// repeated so it never times out), and write one telemetry JSON line to `out` at
/// `telemetry_hz`, for `seconds` \[s\] (default: last t + 1 s).
pub fn play(
    cfg: &Config,
    bus: Box<dyn CanBus>,
    measured: Option<SlotReader<Measured>>,
    script: &[ScriptLine],
    options: PlayOptions<'_>,
    telemetry_hz: u32,
    mut out: impl Write,
) -> Result<(), PlayError> {
    let names: Vec<String> = cfg.manipulator.tendons.iter().map(|t| t.name.clone()).collect();
    let seconds = options.seconds;
    // Recording before the first cycle, so the file holds the whole run.
    let (r, tap) = crate::record::Recorder::detached(cfg);
    let recorder = match options.record {
        Some((p, create)) => {
            r.start(p, create)?;
            Some(r)
        }
        None => None,
    };
    let ctl = Controller::start(
        cfg,
        bus,
        StartOptions { measured, plant: options.plant, tap: recorder.as_ref().map(|_| tap) },
    )?;
    if let Some(r) = &recorder {
        r.set_epoch(ctl.epoch_ns());
    }
    let end = seconds.unwrap_or_else(|| script.last().map_or(0.0, |l| l.t) + 1.0);
    let period = 1.0 / f64::from(telemetry_hz.max(1));
    let t0 = Instant::now();
    let mut k = 0u64;
    let mut sent: Option<usize> = None;
    loop {
        let target = k as f64 * period;
        if target > end {
            break;
        }
        let now = t0.elapsed().as_secs_f64();
        if target > now {
            std::thread::sleep(Duration::from_secs_f64(target - now));
        }
        let t = t0.elapsed().as_secs_f64();
        if let Some(i) = script.iter().rposition(|l| l.t <= t) {
            // The current line again, so it never times out; a tip delta is incremental, so
            // each delta line is sent once. (The controller takes the newest command a cycle:
            // delta lines closer together than a telemetry period may merge into the last.)
            let from = sent.map_or(0, |s| s + 1);
            for l in &script[from.min(i)..=i] {
                let delta = l.command.is_tip_delta();
                if !delta || sent.is_none_or(|s| i > s) {
                    ctl.command(l.command);
                }
            }
            sent = Some(i);
        }
        let line = ctl.telemetry().to_json(&names);
        writeln!(out, "{line}")?;
        k += 1;
    }
    out.flush()?;
    if let Some(r) = recorder {
        r.stop_within(std::time::Duration::MAX); // the whole file, however long the disk takes
        if let Some(e) = r.status().error {
            eprintln!("tendon-teleop: the recording stopped early: {e}");
        }
    }
    ctl.shutdown();
    Ok(())
}
