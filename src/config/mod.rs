//! Configuration, and nothing else: the serde structs of the TOML
//! document (each rejects unknown keys), their defaults, the loaders (TOML file, TOML or
//! JSON text), and a tendon's drive values after its overrides ([`Config::drive_params`]).
//!
//! [`validate`] holds the one [`Config::validate`] used by the loader, the command line and
//! `PUT /api/config`: every bad value is reported with its key path
//! (`manipulator.tendons[1].stiffness`). The mechanics it checks against (D's rank) live in
//! [`crate::model`], the CAN bus load in [`crate::can::timing`].

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;

pub mod persist;
pub mod validate;

/// The compiled-in default configuration: the paper's Fig. 11 design on three drives at 1 kHz.
pub const DEFAULT_TOML: &str = include_str!("../../config/default.toml");

/// Most tendons a design may have, over all its sections (fixed-size arrays on the hot path).
pub const MAX_TENDONS: usize = 16;
/// Most sections a design may have.
pub const MAX_SECTIONS: usize = 4;

/// One problem with a configuration, named by its key path.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConfigIssue {
    /// Key path of the bad value, e.g. `manipulator.tendons[1].stiffness`.
    pub path: String,
    /// What is wrong with it.
    pub message: String,
}

impl fmt::Display for ConfigIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.path.is_empty() { write!(f, "{}", self.message) } else { write!(f, "{}: {}", self.path, self.message) }
    }
}

/// A configuration that could not be read or did not validate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The document does not parse or has the wrong shape (unknown key, wrong type).
    #[error("{0}")]
    Parse(ConfigIssue),
    /// The document parses but some values are out of range or inconsistent.
    #[error("{}", .0.iter().map(|i| i.to_string()).collect::<Vec<_>>().join("; "))]
    Invalid(Vec<ConfigIssue>),
    /// The file could not be read.
    #[error("{0}")]
    Io(String),
}

impl ConfigError {
    /// Every issue, each with its key path.
    pub fn issues(&self) -> Vec<ConfigIssue> {
        match self {
            ConfigError::Parse(i) => vec![i.clone()],
            ConfigError::Invalid(v) => v.clone(),
            ConfigError::Io(m) => vec![ConfigIssue { path: String::new(), message: m.clone() }],
        }
    }
}

/// The whole configuration document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The manipulator section: stiffnesses, lengths, tendons.
    pub manipulator: ManipulatorConfig,
    /// Defaults for every tendon's drive.
    pub drive: DriveConfig,
    /// The control loop.
    pub controller: ControllerConfig,
    /// The CAN bus.
    pub can: CanConfig,
    /// The network server.
    pub server: ServerConfig,
    /// The simulated plant's non-idealities (virtual bus only); off by default.
    #[serde(default)]
    pub simulation: SimulationConfig,
}

/// `[simulation]`: what makes the simulated catheter differ from the model that drives it
/// (conduit friction, stiffness error, a noisy shape sensor). Every key is optional; the
/// defaults leave the plant exactly the model (the paper's numbers hold). Restart to change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulationConfig {
    /// Coulomb friction of each tendon in its conduit \[N\].
    pub friction: f64,
    /// Friction coefficient over the tendon's wrap angle (capstan law: e^(mu theta)) [-].
    pub capstan_mu: f64,
    /// Extra wrap angle of the proximal shaft \[rad\].
    pub shaft_bend: f64,
    /// The plant's Ka, Kb, Kt differ from the model's by up to this fraction [-].
    pub stiffness_error: f64,
    /// Rate of the simulated shape sensor \[Hz\].
    pub sensor_hz: f64,
    /// 1-sigma noise of the shape sensor on kappa [1/m] and eps [-].
    pub sensor_noise: [f64; 2],
    /// Seed of the stiffness error and the sensor noise.
    pub seed: u64,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        SimulationConfig {
            friction: 0.0,
            capstan_mu: 0.0,
            shaft_bend: 0.0,
            stiffness_error: 0.0,
            sensor_hz: 40.0,
            sensor_noise: [0.5, 0.0005],
            seed: 1,
        }
    }
}

impl SimulationConfig {
    /// True when the plant is not the model: friction or a stiffness error.
    pub fn imperfect(&self) -> bool {
        self.friction != 0.0 || self.capstan_mu != 0.0 || self.stiffness_error != 0.0
    }
}

/// `controller.feedback`: the outer loop on the shape sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeedbackMode {
    /// The model alone (open loop).
    #[default]
    Off,
    /// An integral correction of q from the shape sensor, bounded, with anti-windup.
    Integral,
}

impl FeedbackMode {
    /// The name in the configuration and in telemetry.
    pub fn name(self) -> &'static str {
        match self {
            FeedbackMode::Off => "off",
            FeedbackMode::Integral => "integral",
        }
    }
}

/// `[manipulator]`: a tendon-driven continuum manipulator of one section (the four scalars)
/// or of several coupled sections (`[[manipulator.sections]]`, base first), never both.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManipulatorConfig {
    /// Kb, bending stiffness [N m^2] (one-section form).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bending_stiffness: Option<f64>,
    /// Ka, axial stiffness \[N\] (one-section form).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axial_stiffness: Option<f64>,
    /// lb, articulating length \[m\] (one-section form).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bending_length: Option<f64>,
    /// la, length that compresses \[m\] (one-section form).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axial_length: Option<f64>,
    /// The sections, base first (several-section form).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sections: Vec<SectionConfig>,
    /// The tendons, in order.
    pub tendons: Vec<TendonConfig>,
}

/// `[[manipulator.sections]]`: one section of a coupled design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SectionConfig {
    /// Name shown on the dashboard (default "section j").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Kb_j, bending stiffness [N m^2].
    pub bending_stiffness: f64,
    /// Ka_j, axial stiffness \[N\].
    pub axial_stiffness: f64,
    /// lb_j, articulating length \[m\].
    pub bending_length: f64,
    /// la_j, length that compresses \[m\].
    pub axial_length: f64,
    /// The section's own curvature limit [1/m]; else `controller.max_curvature`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_curvature: Option<f64>,
}

impl SectionConfig {
    /// A section with no name and no curvature limit of its own.
    pub fn new(bending_stiffness: f64, axial_stiffness: f64, bending_length: f64, axial_length: f64) -> Self {
        SectionConfig {
            name: None,
            bending_stiffness,
            axial_stiffness,
            bending_length,
            axial_length,
            max_curvature: None,
        }
    }
}

impl ManipulatorConfig {
    /// The one-section form from its four scalars.
    pub fn single(kb: f64, ka: f64, lb: f64, la: f64, tendons: Vec<TendonConfig>) -> Self {
        ManipulatorConfig {
            bending_stiffness: Some(kb),
            axial_stiffness: Some(ka),
            bending_length: Some(lb),
            axial_length: Some(la),
            sections: Vec::new(),
            tendons,
        }
    }

    /// The several-section form.
    pub fn coupled(sections: Vec<SectionConfig>, tendons: Vec<TendonConfig>) -> Self {
        ManipulatorConfig {
            bending_stiffness: None,
            axial_stiffness: None,
            bending_length: None,
            axial_length: None,
            sections,
            tendons,
        }
    }

    /// Number of sections k (the one-section form is 1).
    pub fn section_count(&self) -> usize {
        self.sections.len().max(1)
    }

    /// The sections, base first: the list, or the scalars as one section (a missing scalar
    /// is NaN here; validation refuses it first).
    pub fn section_list(&self) -> Vec<SectionConfig> {
        if !self.sections.is_empty() {
            return self.sections.clone();
        }
        let v = |x: Option<f64>| x.unwrap_or(f64::NAN);
        vec![SectionConfig::new(
            v(self.bending_stiffness),
            v(self.axial_stiffness),
            v(self.bending_length),
            v(self.axial_length),
        )]
    }

    /// The 1-based section where tendon `i` ends (default: the last).
    pub fn section_of(&self, i: usize) -> usize {
        let k = self.section_count();
        self.tendons[i].section.map_or(k, |s| usize::from(s).clamp(1, k))
    }
}

/// A tendon's position in the cross-section: planar offset d, or spatial (x, y) \[m\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Position {
    /// Planar signed offset d \[m\].
    Planar(f64),
    /// Spatial position (x, y) \[m\].
    Spatial([f64; 2]),
}

impl Serialize for Position {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Position::Planar(d) => s.serialize_f64(*d),
            Position::Spatial(p) => p.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Position {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Planar(f64),
            Spatial([f64; 2]),
        }
        match Raw::deserialize(d) {
            Ok(Raw::Planar(v)) => Ok(Position::Planar(v)),
            Ok(Raw::Spatial(p)) => Ok(Position::Spatial(p)),
            Err(_) => Err(serde::de::Error::custom(
                "expected a number (planar offset d [m]) or an array [x, y] of two numbers (spatial) [m]",
            )),
        }
    }
}

/// `[[manipulator.tendons]]`: one tendon and its drive. The five optional keys override the
/// `[drive]` value of the same name for this tendon alone ([`DriveConfig::merge`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TendonConfig {
    /// Name shown in telemetry and on the dashboard.
    pub name: String,
    /// Position in the cross-section \[m\].
    pub position: Position,
    /// Kt, the tendon's EA \[N\].
    pub stiffness: f64,
    /// lt, the tendon's length \[m\].
    pub length: f64,
    /// CANopen node id of its drive (1..=127).
    pub node_id: u8,
    /// The 1-based section where the tendon ends (it loads that section and every one
    /// before it); default the last.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub section: Option<u8>,
    /// The 0-based index into `can.interfaces` of the bus its drive is on; default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bus: Option<u8>,
    /// Override of `drive.gear_ratio`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gear_ratio: Option<f64>,
    /// Override of `drive.counts_per_rev`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counts_per_rev: Option<f64>,
    /// Override of `drive.pulley_radius` \[m\].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pulley_radius: Option<f64>,
    /// Override of `drive.direction` (+1 or -1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<i8>,
    /// Override of `drive.homing_offset` \[counts\].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub homing_offset: Option<i32>,
}

impl TendonConfig {
    /// A tendon with the `[drive]` defaults (no per-tendon overrides).
    pub fn new(name: impl Into<String>, position: Position, stiffness: f64, length: f64, node_id: u8) -> TendonConfig {
        TendonConfig {
            name: name.into(),
            position,
            stiffness,
            length,
            node_id,
            section: None,
            bus: None,
            gear_ratio: None,
            counts_per_rev: None,
            pulley_radius: None,
            direction: None,
            homing_offset: None,
        }
    }
}

/// `[drive]`: defaults for every tendon's drive, and the simulated drives' limits. The first
/// five fields are the ones a tendon may override; [`Config::drive_params`] gives a tendon's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveConfig {
    /// Gear reduction, motor turns per pulley turn.
    pub gear_ratio: f64,
    /// Encoder counts per motor revolution.
    pub counts_per_rev: f64,
    /// Pulley radius \[m\].
    pub pulley_radius: f64,
    /// +1 or -1: sign of counts per metre pulled.
    pub direction: i8,
    /// Counts added to every target (drive position of the straight, slack pose) \[counts\].
    #[serde(default = "defaults::homing_offset")]
    pub homing_offset: i32,
    /// Heartbeat period of every drive \[ms\]; silent for 3 periods is a fault.
    #[serde(default = "defaults::heartbeat_ms")]
    pub heartbeat_ms: u32,
    /// Following error limit of every drive \[counts\].
    #[serde(default = "defaults::following_error_limit")]
    pub following_error_limit: u32,
    /// Simulated drive's speed limit [counts/s].
    #[serde(default = "defaults::max_velocity")]
    pub max_velocity: f64,
    /// Simulated drive's acceleration limit [counts/s^2].
    #[serde(default = "defaults::max_acceleration")]
    pub max_acceleration: f64,
}

impl Default for DriveConfig {
    fn default() -> Self {
        DriveConfig {
            gear_ratio: 116.0,
            counts_per_rev: 4000.0,
            pulley_radius: 0.004,
            direction: 1,
            homing_offset: 0,
            heartbeat_ms: 100,
            following_error_limit: 20_000,
            max_velocity: 2.0e6,
            max_acceleration: 2.0e8,
        }
    }
}

impl DriveConfig {
    /// This drive with a tendon's overrides applied: each key the tendon gives replaces this one.
    pub fn merge(&self, t: &TendonConfig) -> DriveConfig {
        DriveConfig {
            gear_ratio: t.gear_ratio.unwrap_or(self.gear_ratio),
            counts_per_rev: t.counts_per_rev.unwrap_or(self.counts_per_rev),
            pulley_radius: t.pulley_radius.unwrap_or(self.pulley_radius),
            direction: t.direction.unwrap_or(self.direction),
            homing_offset: t.homing_offset.unwrap_or(self.homing_offset),
            ..*self
        }
    }

    /// Motor counts per metre of tendon pulled in [counts/m] (sign included).
    pub fn counts_per_metre(&self) -> f64 {
        f64::from(self.direction) * self.gear_ratio * self.counts_per_rev
            / (2.0 * std::f64::consts::PI * self.pulley_radius)
    }
}

/// Which tension resolver (D-dagger) the controller uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ResolverKind {
    /// Exact minimax, eq. (37), least-norm tie-break.
    #[serde(rename = "minimax")]
    Minimax,
    /// Minimum two-norm, tau = D^T (D D^T)^-1 Km q.
    #[serde(rename = "min-norm")]
    MinNorm,
    /// Minimax as the LP of eqs. (38)-(39), solved with clarabel.
    #[serde(rename = "minimax-lp")]
    MinimaxLp,
    /// Square D (n = m), tau = D^-1 Km q.
    #[serde(rename = "unique")]
    Unique,
}

impl ResolverKind {
    /// Every resolver, in the order plots and benches list them.
    pub const ALL: [ResolverKind; 4] =
        [ResolverKind::MinNorm, ResolverKind::Minimax, ResolverKind::MinimaxLp, ResolverKind::Unique];

    /// The name used in configuration and on the wire.
    pub fn name(self) -> &'static str {
        match self {
            ResolverKind::Minimax => "minimax",
            ResolverKind::MinNorm => "min-norm",
            ResolverKind::MinimaxLp => "minimax-lp",
            ResolverKind::Unique => "unique",
        }
    }

    /// Parse a resolver name.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.name() == s)
    }
}

/// Axial strain used when a command gives none: a value, or "auto" = eps_min(max_curvature), eq. (36).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AxialStrain {
    /// A fixed strain [-].
    Value(f64),
    /// eps_min(max_curvature), eq. (36).
    Auto,
}

impl Serialize for AxialStrain {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            AxialStrain::Value(v) => s.serialize_f64(*v),
            AxialStrain::Auto => s.serialize_str("auto"),
        }
    }
}

/// A key that takes a number or a word (`axial_strain = "auto"`, `max_tension = "none"`).
#[derive(Deserialize)]
#[serde(untagged)]
enum NumberOrWord {
    Num(f64),
    Str(String),
}

impl<'de> Deserialize<'de> for AxialStrain {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match NumberOrWord::deserialize(d) {
            Ok(NumberOrWord::Num(v)) => Ok(AxialStrain::Value(v)),
            Ok(NumberOrWord::Str(s)) if s == "auto" => Ok(AxialStrain::Auto),
            _ => Err(serde::de::Error::custom("expected a number or \"auto\"")),
        }
    }
}

/// `[controller]`: the control loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Control rate \[Hz\].
    pub rate_hz: u32,
    /// Tension resolver.
    pub resolver: ResolverKind,
    /// eps used when a command gives none.
    pub axial_strain: AxialStrain,
    /// Largest curvature magnitude an operator may command [1/m].
    pub max_curvature: f64,
    /// Pretension floor for every tendon \[N\].
    pub min_tension: f64,
    /// Tension ceiling for every tendon \[N\]; `None` is written `"none"` (no ceiling).
    #[serde(with = "ceiling")]
    pub max_tension: Option<f64>,
    /// No command for this long: hold \[ms\].
    pub command_timeout_ms: u32,
    /// Largest speed of a tendon target [m/s]; targets never jump faster.
    #[serde(default = "defaults::max_tendon_speed")]
    pub max_tendon_speed: f64,
    /// Sleep to this long before each deadline, then spin on the clock \[us\]; 0 = pure sleep.
    #[serde(default = "defaults::spin_margin_us")]
    pub spin_margin_us: u32,
    /// The outer loop on the shape sensor ("off" or "integral").
    #[serde(default)]
    pub feedback: FeedbackMode,
    /// Integral gain of the feedback [1/s]: the correction grows by gain x error x dt.
    #[serde(default = "defaults::feedback_gain")]
    pub feedback_gain: f64,
    /// Largest correction, on each curvature component [1/m] and on eps [-].
    #[serde(default = "defaults::feedback_limit")]
    pub feedback_limit: [f64; 2],
    /// No sensor sample for this long: the correction holds \[ms\].
    #[serde(default = "defaults::sensor_timeout_ms")]
    pub sensor_timeout_ms: u32,
    /// A sensor sample that moves faster than this from the last accepted one is rejected
    /// and counted, on curvature [1/m per s] and on eps [1/s].
    #[serde(default = "defaults::sensor_max_rate")]
    pub sensor_max_rate: [f64; 2],
    /// A sensor sample farther than this from the model's prediction (the configuration
    /// the targets have settled on) is rejected and counted: curvature [1/m], eps [-].
    #[serde(default = "defaults::sensor_max_error")]
    pub sensor_max_error: [f64; 2],
    /// Time constant of the low-pass filter on the sensed q that feedback uses \[ms\] (0: none).
    #[serde(default = "defaults::sensor_filter_ms")]
    pub sensor_filter_ms: u32,
    /// Errors within this band integrate nothing: curvature [1/m], eps [-].
    #[serde(default = "defaults::feedback_deadband")]
    pub feedback_deadband: [f64; 2],
    /// Scale of a master device's `tip_delta` [-] (0.5: the tip moves half the hand's motion).
    #[serde(default = "defaults::motion_scale")]
    pub motion_scale: f64,
    /// Largest scaled `tip_delta` one command may move the target \[m\]; a larger one (a
    /// master device's glitch) is clipped to it, counted and said in the reply.
    #[serde(default = "defaults::max_tip_step")]
    pub max_tip_step: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            rate_hz: 1000,
            resolver: ResolverKind::Minimax,
            axial_strain: AxialStrain::Value(0.10),
            max_curvature: 100.0,
            min_tension: 0.0,
            max_tension: Some(50.0),
            command_timeout_ms: 250,
            max_tendon_speed: 0.05,
            spin_margin_us: 200,
            feedback: FeedbackMode::Off,
            feedback_gain: 6.0,
            feedback_limit: [20.0, 0.05],
            sensor_timeout_ms: 200,
            sensor_max_rate: [2000.0, 2.0],
            sensor_max_error: [15.0, 0.02],
            sensor_filter_ms: 50,
            feedback_deadband: [0.0, 0.001],
            motion_scale: 1.0,
            max_tip_step: 0.005,
        }
    }
}

/// Which CAN backend carries the frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CanBackend {
    /// In-process virtual bus with simulated drives and catheter.
    Virtual,
    /// Linux SocketCAN on `can.interface` (or each of `can.interfaces`).
    Socketcan,
}

/// `[can]`: the bus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanConfig {
    /// Backend.
    pub backend: CanBackend,
    /// SocketCAN interface name (one bus).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interface: Option<String>,
    /// SocketCAN interface names, bus 0 first (several buses; a tendon's `bus` indexes it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interfaces: Option<Vec<String>>,
    /// Bit rate [bit/s].
    pub bitrate: u32,
}

impl Default for CanConfig {
    fn default() -> Self {
        CanConfig {
            backend: CanBackend::Virtual,
            interface: Some("vcan0".into()),
            interfaces: None,
            bitrate: 1_000_000,
        }
    }
}

impl CanConfig {
    /// The interface of each bus, bus 0 first: `interfaces`, else `[interface]` (one bus).
    pub fn names(&self) -> Vec<&str> {
        match (&self.interfaces, &self.interface) {
            (Some(list), _) => list.iter().map(String::as_str).collect(),
            (None, Some(one)) => vec![one.as_str()],
            (None, None) => vec![],
        }
    }

    /// Number of buses (at least 1).
    pub fn n_buses(&self) -> usize {
        self.interfaces.as_ref().map_or(1, |l| l.len().max(1))
    }
}

/// `[server]`: the network server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    /// Address to bind, loopback by default.
    pub bind: String,
    /// Origins allowed to open `/ws`.
    pub allowed_origins: Vec<String>,
    /// Telemetry rate to every client \[Hz\].
    pub telemetry_hz: u32,
    /// Most WebSocket clients at once (operator and observers); more get HTTP 503.
    #[serde(default = "defaults::max_clients")]
    pub max_clients: u32,
    /// The directory `POST /api/recording` writes into (its `path` is a file name in it),
    /// relative to the working directory unless absolute; created at the server's start.
    #[serde(default = "defaults::recordings_dir")]
    pub recordings_dir: String,
    /// Write a configuration accepted by `PUT /api/config` back into the `--config` file
    /// (its comments kept, replaced atomically); off: a change made there lasts until restart.
    #[serde(default)]
    pub persist_config: bool,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            bind: "127.0.0.1:8080".into(),
            allowed_origins: vec!["http://127.0.0.1:8080".into(), "http://localhost:8080".into()],
            telemetry_hz: 30,
            max_clients: 128,
            recordings_dir: "recordings".into(),
            persist_config: false,
        }
    }
}

/// The documented defaults of the keys this project adds beyond the core set: a TOML file
/// may leave these out (and only these); `PUT /api/config` may not ([`Config::from_json_str`]).
mod defaults {
    use super::{DriveConfig, ServerConfig};

    pub fn homing_offset() -> i32 {
        DriveConfig::default().homing_offset
    }
    pub fn heartbeat_ms() -> u32 {
        DriveConfig::default().heartbeat_ms
    }
    pub fn following_error_limit() -> u32 {
        DriveConfig::default().following_error_limit
    }
    pub fn max_velocity() -> f64 {
        DriveConfig::default().max_velocity
    }
    pub fn max_acceleration() -> f64 {
        DriveConfig::default().max_acceleration
    }
    pub fn max_tendon_speed() -> f64 {
        super::ControllerConfig::default().max_tendon_speed
    }
    pub fn spin_margin_us() -> u32 {
        super::ControllerConfig::default().spin_margin_us
    }
    pub fn feedback_gain() -> f64 {
        super::ControllerConfig::default().feedback_gain
    }
    pub fn feedback_limit() -> [f64; 2] {
        super::ControllerConfig::default().feedback_limit
    }
    pub fn sensor_timeout_ms() -> u32 {
        super::ControllerConfig::default().sensor_timeout_ms
    }
    pub fn sensor_max_rate() -> [f64; 2] {
        super::ControllerConfig::default().sensor_max_rate
    }

    pub fn sensor_max_error() -> [f64; 2] {
        super::ControllerConfig::default().sensor_max_error
    }
    pub fn motion_scale() -> f64 {
        super::ControllerConfig::default().motion_scale
    }
    pub fn max_tip_step() -> f64 {
        super::ControllerConfig::default().max_tip_step
    }
    pub fn feedback_deadband() -> [f64; 2] {
        super::ControllerConfig::default().feedback_deadband
    }
    pub fn sensor_filter_ms() -> u32 {
        super::ControllerConfig::default().sensor_filter_ms
    }
    pub fn max_clients() -> u32 {
        ServerConfig::default().max_clients
    }
    pub fn recordings_dir() -> String {
        ServerConfig::default().recordings_dir
    }
}

/// `controller.max_tension`: a number [N], or the string `"none"` for no ceiling, the same in
/// TOML and JSON (TOML has no null); the key is required, so no ceiling is ever implied.
mod ceiling {
    use super::NumberOrWord;
    use serde::{Deserialize, Deserializer, Serializer};

    /// The one spelling of "no tension ceiling".
    pub const NONE: &str = "none";

    pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(t) => s.serialize_f64(*t),
            None => s.serialize_str(NONE),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        match NumberOrWord::deserialize(d) {
            Ok(NumberOrWord::Num(v)) => Ok(Some(v)),
            Ok(NumberOrWord::Str(s)) if s == NONE => Ok(None),
            _ => Err(serde::de::Error::custom("expected a number [N] or \"none\" (no ceiling)")),
        }
    }
}

/// The `[controller]` keys a JSON document may leave out (the feedback loop's: off).
const OPTIONAL_IN_JSON: &[&str] = &[
    "feedback",
    "feedback_gain",
    "feedback_limit",
    "sensor_timeout_ms",
    "sensor_max_rate",
    "sensor_max_error",
    "sensor_filter_ms",
    "feedback_deadband",
    "motion_scale",
    "max_tip_step",
];

fn issue(path: impl Into<String>, message: impl Into<String>) -> ConfigIssue {
    ConfigIssue { path: path.into(), message: message.into() }
}

impl Config {
    /// The compiled-in default (`config/default.toml`).
    pub fn default_config() -> Config {
        Config::from_toml_str(DEFAULT_TOML).expect("config/default.toml is valid")
    }

    /// Parse and validate a TOML document.
    pub fn from_toml_str(s: &str) -> Result<Config, ConfigError> {
        let de = toml::Deserializer::parse(s)
            .map_err(|e| ConfigError::Parse(issue("", at_line(s, e.span(), e.message()))))?;
        let cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let msg = at_line(s, e.inner().span(), e.inner().message());
            ConfigError::Parse(issue(missing_path(if path == "." { "" } else { &path }, e.inner().message()), msg))
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parse and validate a whole JSON document with the TOML's keys and nesting: every key
    /// that [`Config`] serialises (what `GET /api/config` returns) must be present, so
    /// nothing is filled in from a default; each missing key is an issue at its path.
    pub fn from_json_str(s: &str) -> Result<Config, ConfigError> {
        if let Ok(doc) = serde_json::from_str::<serde_json::Value>(s) {
            let mut whole = serde_json::to_value(Config::default_config()).expect("a configuration serialises");
            if doc.pointer("/manipulator/sections").is_some() {
                sections_form(&mut whole);
            }
            if doc.pointer("/can/interfaces").is_some() {
                if let Some(can) = whole.get_mut("can").and_then(|c| c.as_object_mut()) {
                    can.remove("interface");
                    can.insert("interfaces".into(), serde_json::json!(["vcan0"]));
                }
            }
            // The plant's and the sensor loop's keys may be left out (their defaults: off).
            whole.as_object_mut().map(|o| o.remove("simulation"));
            if let Some(c) = whole.get_mut("controller").and_then(|c| c.as_object_mut()) {
                for k in OPTIONAL_IN_JSON {
                    c.remove(*k);
                }
            }
            let mut out = Vec::new();
            missing_keys(&whole, &doc, "", &mut out);
            if !out.is_empty() {
                return Err(ConfigError::Invalid(out));
            }
        }
        Self::from_recorded_json(s)
    }

    /// Parse and validate a JSON document as a file is read: the keys a TOML file may leave
    /// out take their documented defaults. A recording's `/config` is read so, so that a
    /// recording made before a key existed (`server.recordings_dir`) still replays.
    pub fn from_recorded_json(s: &str) -> Result<Config, ConfigError> {
        let mut de = serde_json::Deserializer::from_str(s);
        let cfg: Config = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let path = e.path().to_string();
            let msg = e.inner().to_string();
            ConfigError::Parse(issue(missing_path(if path == "." { "" } else { &path }, &msg), msg))
        })?;
        de.end().map_err(|e| ConfigError::Parse(issue("", e.to_string())))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read, parse and validate a TOML file.
    pub fn load(path: &std::path::Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::Io(format!("cannot read {}: {e}", path.display())))?;
        Self::from_toml_str(&text)
    }

    /// True when tendon positions are given as [x, y] (a spatial design).
    pub fn is_spatial(&self) -> bool {
        matches!(self.manipulator.tendons.first().map(|t| t.position), Some(Position::Spatial(_)))
    }

    /// Number of sections k.
    pub fn n_sections(&self) -> usize {
        self.manipulator.section_count()
    }

    /// The shape of a command and of q: spatial or planar, the number of sections, and
    /// the section each tendon ends in. A running controller keeps it.
    pub fn shape(&self) -> (bool, Vec<usize>) {
        let mc = &self.manipulator;
        let mut v = vec![mc.section_count()];
        v.extend((0..mc.tendons.len()).map(|i| mc.section_of(i)));
        (self.is_spatial(), v)
    }

    /// Number of tendons n.
    pub fn n_tendons(&self) -> usize {
        self.manipulator.tendons.len()
    }

    /// Tendon `i`'s drive: `[drive]` with the tendon's overrides applied.
    pub fn drive_params(&self, i: usize) -> DriveConfig {
        self.drive.merge(&self.manipulator.tendons[i])
    }

    /// The keys whose value in `self` differs from `running` and that cannot apply while the
    /// server runs (the listening socket, the client limit, the bus, the simulated drives'
    /// limits): a change of any of them needs a restart with the new file.
    pub fn restart_only_changes(&self, running: &Config) -> Vec<&'static str> {
        let (a, b) = (self, running);
        let mut keys = Vec::new();
        let mut differs = |key: &'static str, changed: bool| {
            if changed {
                keys.push(key);
            }
        };
        differs("server.bind", a.server.bind != b.server.bind);
        differs("server.max_clients", a.server.max_clients != b.server.max_clients);
        differs("server.recordings_dir", a.server.recordings_dir != b.server.recordings_dir);
        differs("can.backend", a.can.backend != b.can.backend);
        differs("can.interface", a.can.interface != b.can.interface);
        differs("can.interfaces", a.can.interfaces != b.can.interfaces);
        differs(
            "manipulator.tendons[].bus",
            (0..a.n_tendons()).map(|i| a.bus_of(i)).ne((0..b.n_tendons()).map(|i| b.bus_of(i))),
        );
        differs("can.bitrate", a.can.bitrate != b.can.bitrate);
        differs("drive.max_velocity", a.drive.max_velocity.to_bits() != b.drive.max_velocity.to_bits());
        differs("drive.max_acceleration", a.drive.max_acceleration.to_bits() != b.drive.max_acceleration.to_bits());
        differs("simulation", a.simulation != b.simulation);
        keys
    }

    /// The 0-based bus of tendon `i`'s drive (its `bus`, default 0).
    pub fn bus_of(&self, i: usize) -> usize {
        self.manipulator.tendons.get(i).and_then(|t| t.bus).map_or(0, usize::from)
    }

    /// Drives on each bus, bus 0 first.
    pub fn drives_per_bus(&self) -> Vec<usize> {
        let mut v = vec![0; self.can.n_buses()];
        for i in 0..self.n_tendons() {
            if let Some(c) = v.get_mut(self.bus_of(i)) {
                *c += 1;
            }
        }
        v
    }

    /// CAN load of each bus at `controller.rate_hz` on `can.bitrate` \[fraction\], bus 0
    /// first, see [`crate::can::timing::bus_load`].
    pub fn bus_loads(&self) -> Vec<f64> {
        self.drives_per_bus()
            .into_iter()
            .map(|n| crate::can::timing::bus_load(n, self.controller.rate_hz, self.can.bitrate))
            .collect()
    }

    /// The highest load of any bus \[fraction\].
    pub fn bus_load(&self) -> f64 {
        self.bus_loads().into_iter().fold(0.0, f64::max)
    }

    /// `(node id, bus)` of every tendon's drive, in tendon order.
    pub fn node_buses(&self) -> Vec<(u8, usize)> {
        self.manipulator.tendons.iter().enumerate().map(|(i, t)| (t.node_id, self.bus_of(i))).collect()
    }
}

/// Turn the complete one-section document `whole` into the several-section form's: its
/// four `[manipulator]` scalars become the keys every `[[manipulator.sections]]` entry needs.
fn sections_form(whole: &mut serde_json::Value) {
    let Some(m) = whole.get_mut("manipulator").and_then(|m| m.as_object_mut()) else { return };
    let mut section = serde_json::Map::new();
    for k in ["bending_stiffness", "axial_stiffness", "bending_length", "axial_length"] {
        if let Some(v) = m.remove(k) {
            section.insert(k.to_string(), v);
        }
    }
    m.insert("sections".into(), serde_json::Value::Array(vec![serde_json::Value::Object(section)]));
}

/// Push an issue for each key of `whole` (a complete document) that `doc` lacks, by its key
/// path; a missing table is one issue. Array elements (the tendons) are checked against the
/// first element of `whole`'s array. Shapes that differ are left to the typed parser.
fn missing_keys(whole: &serde_json::Value, doc: &serde_json::Value, path: &str, out: &mut Vec<ConfigIssue>) {
    use serde_json::Value;
    match (whole, doc) {
        (Value::Object(w), Value::Object(d)) => {
            for (k, wv) in w {
                let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                match d.get(k) {
                    Some(dv) => missing_keys(wv, dv, &p, out),
                    None => out.push(issue(
                        p,
                        if wv.is_object() {
                            "missing table: PUT takes the whole document, every key GET /api/config returns"
                        } else {
                            "missing key: PUT takes the whole document, every key GET /api/config returns"
                        },
                    )),
                }
            }
        }
        (Value::Array(w), Value::Array(d)) => {
            if let Some(w0) = w.first().filter(|v| v.is_object()) {
                for (i, dv) in d.iter().enumerate() {
                    missing_keys(w0, dv, &format!("{path}[{i}]"), out);
                }
            }
        }
        _ => {}
    }
}

/// The key path of a parse error: `path`, extended by the key when `message` is serde's
/// "missing field `key`" (reported at the table that lacks it).
fn missing_path(path: &str, message: &str) -> String {
    let key = message.split_once("missing field `").and_then(|(_, r)| r.split_once('`')).map(|(k, _)| k);
    match key {
        Some(k) if path.is_empty() => k.to_string(),
        Some(k) => format!("{path}.{k}"),
        None => path.to_string(),
    }
}

/// `message` prefixed with the 1-based line and column of `span` in `text`
/// (`line 3, column 7: ...`), when known.
fn at_line(text: &str, span: Option<std::ops::Range<usize>>, message: &str) -> String {
    match span {
        Some(r) => {
            let before = &text.as_bytes()[..r.start.min(text.len())];
            let line = 1 + before.iter().filter(|&&b| b == b'\n').count();
            let line_start = before.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
            let column = 1 + String::from_utf8_lossy(&before[line_start..]).chars().count();
            format!("line {line}, column {column}: {message}")
        }
        None => message.to_string(),
    }
}
