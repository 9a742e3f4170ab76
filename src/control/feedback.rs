//! The outer loop on the shape sensor (`controller.feedback = "integral"`): pure state,
//! stepped by the real-time thread with the cycle's clock; no allocation.
//!
//! - **The gate** ([`OuterLoop::offer`]): a sample with a value that is not finite, or that
//!   moves faster than `controller.sensor_max_rate` from the last accepted one (a tracker
//!   glitch, a swapped coil), is rejected and counted, never fed to the loop. The rate is
//!   taken over the controller's own clock between the two, not the sender's. So is one
//!   farther than `controller.sensor_max_error` from the model's prediction (the
//!   configuration the targets have settled on; while they move it is not judged so): a
//!   tracker that lies cannot pull the loop further than the model allows.
//! - **The integral** ([`OuterLoop::propose`]): on each accepted sample, the correction c
//!   moves by gain x (q_target - q_sensed) x dt, each component clamped to
//!   `controller.feedback_limit`; the caller keeps it only when the corrected q resolves
//!   without the filter clipping it (anti-windup: conditional integration).
//! - **The filter**: the integral works on the sensed q low-passed with time constant
//!   `controller.sensor_filter_ms` (a tracker's noise would otherwise walk the correction,
//!   and through the conduits' stick-slip, the catheter).
//! - **The dead band** `controller.feedback_deadband`: errors within it integrate nothing
//!   (soft: beyond it, only the excess), so the loop rests instead of hunting through the
//!   conduits' stick-slip.
//! - **Silence**: no accepted sample for `controller.sensor_timeout_ms` and the correction
//!   holds where it is (nothing integrates, nothing jumps).

use crate::config::{Config, FeedbackMode as Mode};
use crate::model::Q;

/// The loop's settings (part of the swappable [`super::params::Params`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeedbackParams {
    /// Off or integral.
    pub mode: Mode,
    /// Integral gain [1/s].
    pub gain: f64,
    /// Largest correction of each curvature component [1/m] and of eps [-].
    pub limit: [f64; 2],
    /// Silent this long: hold \[ns\].
    pub timeout_ns: u64,
    /// Largest plausible rate of a sample's curvature [1/m per s] and eps [1/s].
    pub max_rate: [f64; 2],
    /// Largest plausible distance of a sample from the model's prediction: curvature
    /// [1/m], eps [-].
    pub max_error: [f64; 2],
    /// Time constant of the low-pass filter on the sensed q \[s\] (0: none).
    pub filter_s: f64,
    /// Errors within this band integrate nothing, on curvature [1/m] and eps [-].
    pub deadband: [f64; 2],
}

impl FeedbackParams {
    /// The settings of `cfg`.
    pub fn of(cfg: &Config) -> FeedbackParams {
        let c = &cfg.controller;
        FeedbackParams {
            mode: c.feedback,
            gain: c.feedback_gain,
            limit: c.feedback_limit,
            timeout_ns: u64::from(c.sensor_timeout_ms) * 1_000_000,
            max_rate: c.sensor_max_rate,
            max_error: c.sensor_max_error,
            filter_s: f64::from(c.sensor_filter_ms) * 1e-3,
            deadband: c.feedback_deadband,
        }
    }
}

/// Whether the sensor is heard.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SensorState {
    /// No sample ever accepted.
    None,
    /// A sample accepted within the timeout.
    Live,
    /// Silent past the timeout: the correction holds.
    Silent,
}

impl SensorState {
    /// The name in telemetry.
    pub fn name(self) -> &'static str {
        match self {
            SensorState::None => "none",
            SensorState::Live => "live",
            SensorState::Silent => "silent",
        }
    }
}

/// True when every component of `q` is within `controller.sensor_max_error` of `model`'s.
fn near(p: &FeedbackParams, q: &Q, model: &Q) -> bool {
    let sec_m = q.sec_m();
    q.m == model.m
        && q.as_slice().iter().zip(model.as_slice()).enumerate().all(|(i, (a, b))| {
            let max = if i % sec_m == sec_m - 1 { p.max_error[1] } else { p.max_error[0] };
            (a - b).abs() <= max
        })
}

/// Where the last accepted shape sample came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SensorSource {
    /// No sample accepted yet.
    #[default]
    None,
    /// The simulated catheter's sensor.
    Simulated,
    /// A tracker over WebSocket.
    Tracker,
}

impl SensorSource {
    /// The name telemetry gives it (`sensor.source`); none before the first sample.
    pub fn name(self) -> Option<&'static str> {
        match self {
            SensorSource::None => None,
            SensorSource::Simulated => Some("simulated"),
            SensorSource::Tracker => Some("websocket"),
        }
    }
}

/// The loop's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OuterLoop {
    /// The correction added to the operator's filtered q.
    pub c: Q,
    /// The last accepted sample's q, and when it was accepted [ns, controller clock].
    pub last: Option<(Q, u64)>,
    /// Samples accepted.
    pub accepted: u64,
    /// Samples rejected (not finite, or implausibly fast).
    pub rejected: u64,
    /// When the correction last integrated [ns].
    integrated_ns: Option<u64>,
    /// The sensed q low-passed (time constant `filter_s`), what the integral uses.
    pub filtered: Q,
}

impl OuterLoop {
    /// No correction, no sample, for q of `k` sections of `sec_m` rows.
    pub fn new(k: usize, sec_m: usize) -> OuterLoop {
        let zero = Q::zeros_sections(k, sec_m);
        OuterLoop { c: zero, last: None, accepted: 0, rejected: 0, integrated_ns: None, filtered: zero }
    }

    /// Offer a sample `q` at controller time `now_ns`, judged against the model's
    /// `predicted` q when there is one; true when accepted.
    pub fn offer(&mut self, p: &FeedbackParams, q: &Q, now_ns: u64, predicted: Option<&Q>) -> bool {
        let ok = q.m == self.c.m
            && q.as_slice().iter().all(|v| v.is_finite())
            && self.plausible(p, q, now_ns)
            && predicted.is_none_or(|m| near(p, q, m));
        if ok {
            // The low-pass filter restarts from the sample after silence (or the first).
            match self.last {
                Some((_, at)) if now_ns.saturating_sub(at) <= p.timeout_ns && p.filter_s > 0.0 => {
                    let dt = now_ns.saturating_sub(at) as f64 * 1e-9;
                    let a = (dt / (p.filter_s + dt)).clamp(0.0, 1.0);
                    for i in 0..q.m {
                        self.filtered.v[i] += a * (q.v[i] - self.filtered.v[i]);
                    }
                }
                _ => self.filtered = *q,
            }
            self.last = Some((*q, now_ns));
            self.accepted += 1;
        } else {
            self.rejected += 1;
        }
        ok
    }

    /// Count a sample rejected before the gate (its sender's time did not increase).
    pub fn reject(&mut self) {
        self.rejected += 1;
    }

    /// True while some component of the correction sits at its limit (the loop can
    /// correct no further that way: the console warns).
    pub fn at_limit(&self, p: &FeedbackParams) -> bool {
        let sec_m = self.c.sec_m();
        self.c.as_slice().iter().enumerate().any(|(i, v)| {
            let lim = if i % sec_m == sec_m - 1 { p.limit[1] } else { p.limit[0] };
            *v != 0.0 && v.abs() >= lim
        })
    }

    fn plausible(&self, p: &FeedbackParams, q: &Q, now_ns: u64) -> bool {
        let Some((prev, at)) = self.last else { return true };
        // At least 1 ms between the two, so a burst of samples in one cycle is judged over
        // a real interval rather than a zero one.
        let dt = (now_ns.saturating_sub(at) as f64 * 1e-9).max(1e-3);
        let sec_m = q.sec_m();
        q.as_slice().iter().zip(prev.as_slice()).enumerate().all(|(i, (a, b))| {
            let rate = if i % sec_m == sec_m - 1 { p.max_rate[1] } else { p.max_rate[0] };
            (a - b).abs() <= rate * dt
        })
    }

    /// Drop the sensor: no sample, no correction (the caller resolves the uncorrected goal).
    pub fn forget(&mut self) {
        self.last = None;
        self.integrated_ns = None;
        self.c = Q::zeros_sections(self.c.k, self.c.sec_m());
        self.filtered = self.c;
    }

    /// The sensor's state at `now_ns`.
    pub fn sensor_state(&self, p: &FeedbackParams, now_ns: u64) -> SensorState {
        match self.last {
            None => SensorState::None,
            Some((_, at)) if now_ns.saturating_sub(at) > p.timeout_ns => SensorState::Silent,
            Some(_) => SensorState::Live,
        }
    }

    /// The correction the newest sample asks for, toward `target` (the operator's filtered
    /// q), or None (loop off, sensor silent, or no sample): the caller applies it with
    /// [`OuterLoop::accept`] when the corrected q resolves unclipped.
    pub fn propose(&self, p: &FeedbackParams, target: &Q, now_ns: u64) -> Option<Q> {
        if p.mode != Mode::Integral || self.sensor_state(p, now_ns) != SensorState::Live {
            return None;
        }
        let (_, at) = self.last?;
        let sensed = self.filtered;
        if sensed.m != target.m {
            return None;
        }
        // dt since the last integration, at most the timeout (after a pause, no big step).
        let timeout = p.timeout_ns as f64 * 1e-9;
        let dt = self.integrated_ns.map_or(0.0, |t| (at.saturating_sub(t) as f64 * 1e-9).min(timeout));
        let gain = p.gain;
        let sec_m = target.sec_m();
        let mut c = self.c;
        for i in 0..target.m {
            let eps_row = i % sec_m == sec_m - 1;
            let (lim, band) = if eps_row { (p.limit[1], p.deadband[1]) } else { (p.limit[0], p.deadband[0]) };
            // A soft dead band: the conduits' stick-slip turns an integral that chases the
            // last fraction of an error (or the sensor's noise) into a limit cycle.
            let raw = target.v[i] - sensed.v[i];
            let e = raw.signum() * (raw.abs() - band).max(0.0);
            c.v[i] = (c.v[i] + gain * e * dt).clamp(-lim, lim);
        }
        Some(c)
    }

    /// Mark the newest sample used (integrated, or refused by anti-windup), keeping `c`.
    pub fn accept(&mut self, c: Option<Q>) {
        if let Some(c) = c {
            self.c = c;
        }
        self.integrated_ns = self.last.map(|(_, at)| at);
    }

    /// Forget the correction (feedback off, a tendon-space command, a fault).
    pub fn clear(&mut self) {
        self.c = Q::zeros_sections(self.c.k, self.c.sec_m());
        self.integrated_ns = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> FeedbackParams {
        FeedbackParams {
            mode: Mode::Integral,
            gain: 10.0,
            limit: [5.0, 0.01],
            timeout_ns: 200_000_000,
            max_rate: [1000.0, 1.0],
            max_error: [15.0, 0.02],
            filter_s: 0.0,
            deadband: [0.0, 0.0],
        }
    }

    #[test]
    fn integrates_toward_the_target_within_the_limit_and_holds_when_silent() {
        let p = params();
        let mut f = OuterLoop::new(1, 2);
        let target = Q::planar(40.0, 0.1);
        let mut t = 0u64;
        // The plant bends 2 1/m short: the correction grows toward +2 ... up to the limit 5.
        for _ in 0..200 {
            t += 25_000_000;
            assert!(f.offer(&p, &Q::planar(38.0, 0.1), t, Some(&target)));
            let c = f.propose(&p, &target, t);
            f.accept(c);
        }
        assert_eq!(f.c.v[0], 5.0, "clamped at the limit");
        assert_eq!(f.c.v[1], 0.0);
        // Silent past the timeout: nothing is proposed, the correction holds.
        t += 300_000_000;
        assert_eq!(f.sensor_state(&p, t), SensorState::Silent);
        assert_eq!(f.propose(&p, &target, t), None);
        assert_eq!(f.c.v[0], 5.0);
    }

    #[test]
    fn the_gate_rejects_jumps_and_non_finite_samples() {
        let p = params();
        let mut f = OuterLoop::new(1, 2);
        assert!(f.offer(&p, &Q::planar(10.0, 0.1), 0, None));
        // 25 ms later: 1000 1/m per s allows 25 1/m.
        assert!(!f.offer(&p, &Q::planar(40.0, 0.1), 25_000_000, None));
        assert!(!f.offer(&p, &Q::planar(f64::NAN, 0.1), 25_000_000, None));
        assert!(f.offer(&p, &Q::planar(30.0, 0.1), 25_000_000, None));
        assert_eq!((f.accepted, f.rejected), (2, 2));
        // The model predicts 30 1/m: a sample 20 1/m short is beyond sensor_max_error (15),
        // one 14 short within it; eps 0.03 off is beyond 0.02.
        let model = Q::planar(30.0, 0.1);
        assert!(!f.offer(&p, &Q::planar(10.0, 0.1), 50_000_000, Some(&model)));
        assert!(f.offer(&p, &Q::planar(16.0, 0.1), 50_000_000, Some(&model)));
        assert!(!f.offer(&p, &Q::planar(16.0, 0.13), 75_000_000, Some(&model)));
        assert_eq!((f.accepted, f.rejected), (3, 4));
        // Off: nothing proposed even with a live sensor.
        let off = FeedbackParams { mode: Mode::Off, ..p };
        assert_eq!(f.propose(&off, &Q::planar(0.0, 0.1), 25_000_000), None);
    }
}
