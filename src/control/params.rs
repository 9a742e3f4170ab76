//! The settings of a configuration that may change while the drives are enabled
//! ([`Params`]), as the real-time thread keeps them.

use super::feedback::FeedbackParams;
use super::safety::Limits;
use crate::config::Config;

/// The settings of a configuration that may change while the drives are enabled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Control period \[ns\].
    pub period_ns: u64,
    /// Largest target move per cycle: `max_tendon_speed` / `rate_hz` \[m\].
    pub max_step: f64,
    /// No command for this long: hold \[ns\].
    pub command_timeout_ns: u64,
    /// Spin this long before each deadline \[ns\]; 0 = pure sleep.
    pub spin_margin_ns: u64,
    /// Heartbeat period \[ms\].
    pub heartbeat_ms: u32,
    /// Following error limit \[counts\].
    pub following_error_limit: u32,
    /// Control rate \[Hz\].
    pub rate_hz: u32,
    /// The outer loop on the shape sensor.
    pub feedback: FeedbackParams,
    /// Scale of a master device's tip deltas [-].
    pub motion_scale: f64,
    /// Largest scaled tip delta per command \[m\].
    pub max_tip_step: f64,
    /// The inverse kinematics' time in one cycle \[ns\].
    pub ik_budget_ns: u64,
}

impl Params {
    /// The swappable settings of `cfg`.
    pub fn of(cfg: &Config) -> Params {
        let c = &cfg.controller;
        let rate = c.rate_hz.max(1);
        Params {
            period_ns: 1_000_000_000 / u64::from(rate),
            max_step: c.max_tendon_speed / f64::from(rate),
            command_timeout_ns: u64::from(c.command_timeout_ms) * 1_000_000,
            spin_margin_ns: u64::from(c.spin_margin_us) * 1000,
            heartbeat_ms: cfg.drive.heartbeat_ms,
            following_error_limit: cfg.drive.following_error_limit,
            rate_hz: rate,
            feedback: FeedbackParams::of(cfg),
            motion_scale: c.motion_scale,
            max_tip_step: c.max_tip_step,
            ik_budget_ns: u64::from(c.ik_budget_us) * 1000,
        }
    }

    /// The limits the safety machine applies.
    pub fn limits(&self) -> Limits {
        Limits {
            heartbeat_ms: self.heartbeat_ms,
            following_error_limit: self.following_error_limit,
            command_timeout_ns: self.command_timeout_ns,
            period_ns: self.period_ns,
        }
    }
}
