//! Configuration (SPEC section 4): serde structs that reject unknown keys, and the one
//! [`Config::validate`] used by the loader, the command line and `PUT /api/config`.
//!
//! Every bad value is reported with its key path (`manipulator.tendons[1].stiffness`);
//! range checks are written as positive containment so that NaN fails.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::net::SocketAddr;

/// The compiled-in default configuration: the paper's Fig. 11 design on three drives at 1 kHz.
pub const DEFAULT_TOML: &str = include_str!("../config/default.toml");

/// Most tendons one section may have (fixed-size arrays on the hot path).
pub const MAX_TENDONS: usize = 12;

/// Bus load above which a configuration is refused [fraction of the bitrate].
pub const MAX_BUS_LOAD: f64 = 0.80;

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
        write!(f, "{}: {}", self.path, self.message)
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
    #[serde(default)]
    pub drive: DriveConfig,
    /// The control loop.
    #[serde(default)]
    pub controller: ControllerConfig,
    /// The CAN bus.
    #[serde(default)]
    pub can: CanConfig,
    /// The network server.
    #[serde(default)]
    pub server: ServerConfig,
}

/// `[manipulator]`: one section of a tendon-driven continuum manipulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManipulatorConfig {
    /// Kb, bending stiffness [N m^2].
    pub bending_stiffness: f64,
    /// Ka, axial stiffness [N].
    pub axial_stiffness: f64,
    /// lb, articulating length [m].
    pub bending_length: f64,
    /// la, length that compresses [m].
    pub axial_length: f64,
    /// The tendons, in order.
    pub tendons: Vec<TendonConfig>,
}

/// A tendon's position in the cross-section: planar offset d, or spatial (x, y) [m].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Position {
    /// Planar signed offset d [m].
    Planar(f64),
    /// Spatial position (x, y) [m].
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

/// `[[manipulator.tendons]]`: one tendon and its drive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TendonConfig {
    /// Name shown in telemetry and on the dashboard.
    pub name: String,
    /// Position in the cross-section [m].
    pub position: Position,
    /// Kt, the tendon's EA [N].
    pub stiffness: f64,
    /// lt, the tendon's length [m].
    pub length: f64,
    /// CANopen node id of its drive (1..=127).
    pub node_id: u8,
    /// Override of `drive.gear_ratio`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gear_ratio: Option<f64>,
    /// Override of `drive.counts_per_rev`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counts_per_rev: Option<f64>,
    /// Override of `drive.pulley_radius` [m].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pulley_radius: Option<f64>,
    /// Override of `drive.direction` (+1 or -1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<i8>,
    /// Override of `drive.homing_offset` [counts].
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
            gear_ratio: None,
            counts_per_rev: None,
            pulley_radius: None,
            direction: None,
            homing_offset: None,
        }
    }
}

/// `[drive]`: defaults for every tendon's drive, and the simulated drives' limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    /// Gear reduction, motor turns per pulley turn.
    pub gear_ratio: f64,
    /// Encoder counts per motor revolution.
    pub counts_per_rev: f64,
    /// Pulley radius [m].
    pub pulley_radius: f64,
    /// +1 or -1: sign of counts per metre pulled.
    pub direction: i8,
    /// Counts added to every target (drive position of the straight, slack pose) [counts].
    pub homing_offset: i32,
    /// Heartbeat period of every drive [ms]; silent for 3 periods is a fault.
    pub heartbeat_ms: u32,
    /// Following error limit of every drive [counts].
    pub following_error_limit: u32,
    /// Simulated drive's speed limit [counts/s].
    pub max_velocity: f64,
    /// Simulated drive's acceleration limit [counts/s^2].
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

impl<'de> Deserialize<'de> for AxialStrain {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Num(f64),
            Str(String),
        }
        match Raw::deserialize(d) {
            Ok(Raw::Num(v)) => Ok(AxialStrain::Value(v)),
            Ok(Raw::Str(s)) if s == "auto" => Ok(AxialStrain::Auto),
            _ => Err(serde::de::Error::custom("expected a number or \"auto\"")),
        }
    }
}

/// `[controller]`: the control loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Control rate [Hz].
    pub rate_hz: u32,
    /// Tension resolver.
    pub resolver: ResolverKind,
    /// eps used when a command gives none.
    pub axial_strain: AxialStrain,
    /// Largest curvature magnitude an operator may command [1/m].
    pub max_curvature: f64,
    /// Pretension floor for every tendon [N].
    pub min_tension: f64,
    /// Tension ceiling for every tendon [N]; absent = unbounded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_tension: Option<f64>,
    /// No command for this long: hold [ms].
    pub command_timeout_ms: u32,
    /// Largest speed of a tendon target [m/s]; targets never jump faster.
    pub max_tendon_speed: f64,
    /// Sleep to this long before each deadline, then spin on the clock [us]; 0 = pure sleep.
    pub spin_margin_us: u32,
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
        }
    }
}

/// Which CAN backend carries the frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CanBackend {
    /// In-process virtual bus with simulated drives and catheter.
    Virtual,
    /// Linux SocketCAN on `can.interface`.
    Socketcan,
}

/// `[can]`: the bus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanConfig {
    /// Backend.
    pub backend: CanBackend,
    /// SocketCAN interface name.
    pub interface: String,
    /// Bit rate [bit/s].
    pub bitrate: u32,
}

impl Default for CanConfig {
    fn default() -> Self {
        CanConfig { backend: CanBackend::Virtual, interface: "vcan0".into(), bitrate: 1_000_000 }
    }
}

/// `[server]`: the network server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServerConfig {
    /// Address to bind, loopback by default.
    pub bind: String,
    /// Origins allowed to open `/ws`.
    pub allowed_origins: Vec<String>,
    /// Telemetry rate to every client [Hz].
    pub telemetry_hz: u32,
    /// Most WebSocket clients at once (operator and observers); more get HTTP 503.
    pub max_clients: u32,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            bind: "127.0.0.1:8080".into(),
            allowed_origins: vec!["http://127.0.0.1:8080".into(), "http://localhost:8080".into()],
            telemetry_hz: 30,
            max_clients: 128,
        }
    }
}

/// A tendon's drive parameters after applying the tendon's overrides to `[drive]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveParams {
    /// Gear reduction.
    pub gear_ratio: f64,
    /// Encoder counts per motor revolution.
    pub counts_per_rev: f64,
    /// Pulley radius [m].
    pub pulley_radius: f64,
    /// +1 or -1.
    pub direction: i8,
    /// Homing offset [counts].
    pub homing_offset: i32,
}

impl DriveParams {
    /// Motor counts per metre of tendon pulled in [counts/m] (sign included).
    pub fn counts_per_metre(&self) -> f64 {
        f64::from(self.direction) * self.gear_ratio * self.counts_per_rev
            / (2.0 * std::f64::consts::PI * self.pulley_radius)
    }
}

fn issue(path: impl Into<String>, message: impl Into<String>) -> ConfigIssue {
    ConfigIssue { path: path.into(), message: message.into() }
}

fn positive(out: &mut Vec<ConfigIssue>, path: &str, v: f64, unit: &str) {
    if !(v.is_finite() && v > 0.0) {
        out.push(issue(path, format!("must be a positive finite number [{unit}], got {v}")));
    }
}

/// Worst-case bits of a standard CAN frame with `n` data bytes, bit stuffing included
/// (Davis et al. 2007): 8n + 44 + floor((34 + 8n - 1) / 4).
pub fn frame_bits(n: u32) -> u32 {
    8 * n + 44 + (34 + 8 * n - 1) / 4
}

impl Config {
    /// The compiled-in default (`config/default.toml`).
    pub fn default_config() -> Config {
        Config::from_toml_str(DEFAULT_TOML).expect("config/default.toml is valid")
    }

    /// Parse and validate a TOML document.
    pub fn from_toml_str(s: &str) -> Result<Config, ConfigError> {
        let de = toml::Deserializer::parse(s).map_err(|e| ConfigError::Parse(issue("", e.message().to_string())))?;
        let cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let msg = e.inner().message().to_string();
            ConfigError::Parse(issue(if path == "." { String::new() } else { path }, msg))
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parse and validate a JSON document with the TOML's keys and nesting.
    pub fn from_json_str(s: &str) -> Result<Config, ConfigError> {
        let mut de = serde_json::Deserializer::from_str(s);
        let cfg: Config = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let path = e.path().to_string();
            let msg = e.inner().to_string();
            ConfigError::Parse(issue(if path == "." { String::new() } else { path }, msg))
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

    /// Number of tendons n.
    pub fn n_tendons(&self) -> usize {
        self.manipulator.tendons.len()
    }

    /// Drive parameters of tendon `i`, with its overrides applied.
    pub fn drive_params(&self, i: usize) -> DriveParams {
        let t = &self.manipulator.tendons[i];
        let d = &self.drive;
        DriveParams {
            gear_ratio: t.gear_ratio.unwrap_or(d.gear_ratio),
            counts_per_rev: t.counts_per_rev.unwrap_or(d.counts_per_rev),
            pulley_radius: t.pulley_radius.unwrap_or(d.pulley_radius),
            direction: t.direction.unwrap_or(d.direction),
            homing_offset: t.homing_offset.unwrap_or(d.homing_offset),
        }
    }

    /// CAN bus load at `rate_hz` [fraction]: (SYNC + n RPDO1 + n TPDO1) x rate x worst-case bits / bitrate.
    pub fn bus_load(&self) -> f64 {
        let n = self.n_tendons() as f64;
        let bits = f64::from(frame_bits(0)) + 2.0 * n * f64::from(frame_bits(6));
        bits * f64::from(self.controller.rate_hz) / f64::from(self.can.bitrate.max(1))
    }

    /// Check every value; report each bad one by its key path.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mut out = Vec::new();
        let m = &self.manipulator;
        positive(&mut out, "manipulator.bending_stiffness", m.bending_stiffness, "N m^2");
        positive(&mut out, "manipulator.axial_stiffness", m.axial_stiffness, "N");
        positive(&mut out, "manipulator.bending_length", m.bending_length, "m");
        positive(&mut out, "manipulator.axial_length", m.axial_length, "m");
        let spatial = self.is_spatial();
        let rows = if spatial { 3 } else { 2 };
        if m.tendons.len() < rows || m.tendons.len() > MAX_TENDONS {
            out.push(issue(
                "manipulator.tendons",
                format!(
                    "a {} design needs between {rows} and {MAX_TENDONS} tendons, got {}",
                    if spatial { "spatial" } else { "planar" },
                    m.tendons.len()
                ),
            ));
        }
        let mut positions_ok = true;
        for (i, t) in m.tendons.iter().enumerate() {
            let p = |k: &str| format!("manipulator.tendons[{i}].{k}");
            if t.name.trim().is_empty() {
                out.push(issue(p("name"), "must not be empty"));
            } else if m.tendons[..i].iter().any(|o| o.name == t.name) {
                out.push(issue(p("name"), format!("duplicate tendon name {:?}", t.name)));
            }
            let finite_pos = match t.position {
                Position::Planar(d) => (-1.0..=1.0).contains(&d),
                Position::Spatial([x, y]) => (-1.0..=1.0).contains(&x) && (-1.0..=1.0).contains(&y),
            };
            if !finite_pos {
                out.push(issue(p("position"), "must be finite and within 1 m of the centroid [m]"));
                positions_ok = false;
            }
            if matches!(t.position, Position::Spatial(_)) != spatial {
                out.push(issue(
                    p("position"),
                    "every tendon must be planar (a number) or every tendon spatial ([x, y])",
                ));
                positions_ok = false;
            }
            positive(&mut out, &p("stiffness"), t.stiffness, "N");
            positive(&mut out, &p("length"), t.length, "m");
            if !(1..=127).contains(&t.node_id) {
                out.push(issue(p("node_id"), format!("must be a CANopen node id 1..=127, got {}", t.node_id)));
            } else if m.tendons[..i].iter().any(|o| o.node_id == t.node_id) {
                out.push(issue(p("node_id"), format!("node id {} is used by another tendon", t.node_id)));
            }
            if let Some(v) = t.gear_ratio {
                positive(&mut out, &p("gear_ratio"), v, "-");
            }
            if let Some(v) = t.counts_per_rev {
                positive(&mut out, &p("counts_per_rev"), v, "counts/rev");
            }
            if let Some(v) = t.pulley_radius {
                positive(&mut out, &p("pulley_radius"), v, "m");
            }
            if let Some(v) = t.direction {
                if v != 1 && v != -1 {
                    out.push(issue(p("direction"), format!("must be +1 or -1, got {v}")));
                }
            }
        }
        if positions_ok && m.tendons.len() >= rows && !self.full_row_rank() {
            out.push(issue(
                "manipulator.tendons",
                if spatial {
                    "D must have full row rank: the tendon positions must not all lie on one line"
                } else {
                    "D must have full row rank: at least two tendons must have different positions"
                },
            ));
        }
        let d = &self.drive;
        positive(&mut out, "drive.gear_ratio", d.gear_ratio, "-");
        positive(&mut out, "drive.counts_per_rev", d.counts_per_rev, "counts/rev");
        positive(&mut out, "drive.pulley_radius", d.pulley_radius, "m");
        if d.direction != 1 && d.direction != -1 {
            out.push(issue("drive.direction", format!("must be +1 or -1, got {}", d.direction)));
        }
        if !(1..=60_000).contains(&d.heartbeat_ms) {
            out.push(issue("drive.heartbeat_ms", format!("must be 1..=60000 ms, got {}", d.heartbeat_ms)));
        }
        if d.following_error_limit == 0 {
            out.push(issue("drive.following_error_limit", "must be at least 1 count"));
        }
        positive(&mut out, "drive.max_velocity", d.max_velocity, "counts/s");
        positive(&mut out, "drive.max_acceleration", d.max_acceleration, "counts/s^2");

        let c = &self.controller;
        if !(1..=20_000).contains(&c.rate_hz) {
            out.push(issue("controller.rate_hz", format!("must be 1..=20000 Hz, got {}", c.rate_hz)));
        }
        if c.resolver == ResolverKind::Unique && m.tendons.len() != rows {
            out.push(issue(
                "controller.resolver",
                format!("\"unique\" needs a square D: {rows} tendons for this design, got {}", m.tendons.len()),
            ));
        }
        if let AxialStrain::Value(e) = c.axial_strain {
            if !(0.0..1.0).contains(&e) {
                out.push(issue("controller.axial_strain", format!("must be in [0, 1) or \"auto\", got {e}")));
            }
        }
        positive(&mut out, "controller.max_curvature", c.max_curvature, "1/m");
        if !(c.min_tension.is_finite() && c.min_tension >= 0.0) {
            out.push(issue(
                "controller.min_tension",
                format!("must be a finite number >= 0 [N], got {}", c.min_tension),
            ));
        }
        if let Some(t) = c.max_tension {
            if !(t.is_finite() && t > 0.0) {
                out.push(issue("controller.max_tension", format!("must be a positive finite number [N], got {t}")));
            } else if c.min_tension.is_finite() && t <= c.min_tension {
                out.push(issue(
                    "controller.max_tension",
                    format!("must exceed controller.min_tension ({})", c.min_tension),
                ));
            }
        }
        if !(1..=600_000).contains(&c.command_timeout_ms) {
            out.push(issue(
                "controller.command_timeout_ms",
                format!("must be 1..=600000 ms, got {}", c.command_timeout_ms),
            ));
        }
        positive(&mut out, "controller.max_tendon_speed", c.max_tendon_speed, "m/s");
        if c.rate_hz > 0 && u64::from(c.spin_margin_us) * u64::from(c.rate_hz) >= 1_000_000 {
            out.push(issue("controller.spin_margin_us", "must be shorter than one control period"));
        }

        let b = &self.can;
        if b.interface.trim().is_empty() || b.interface.len() > 15 {
            out.push(issue("can.interface", "must be an interface name of 1 to 15 characters"));
        }
        if !(10_000..=1_000_000).contains(&b.bitrate) {
            out.push(issue("can.bitrate", format!("must be 10000..=1000000 bit/s, got {}", b.bitrate)));
        } else if (1..=20_000).contains(&c.rate_hz) {
            let load = self.bus_load();
            if !(load <= MAX_BUS_LOAD) {
                out.push(issue(
                    "controller.rate_hz",
                    format!(
                        "CAN bus load {:.1} % at {} Hz on {} bit/s exceeds {:.0} % (SYNC + {} RPDO1 + {} TPDO1 per cycle)",
                        load * 100.0,
                        c.rate_hz,
                        b.bitrate,
                        MAX_BUS_LOAD * 100.0,
                        m.tendons.len(),
                        m.tendons.len()
                    ),
                ));
            }
        }

        let s = &self.server;
        if s.bind.parse::<SocketAddr>().is_err() {
            out.push(issue("server.bind", format!("must be an address like 127.0.0.1:8080, got {:?}", s.bind)));
        }
        for (i, o) in s.allowed_origins.iter().enumerate() {
            if !(o.starts_with("http://") || o.starts_with("https://")) {
                out.push(issue(
                    format!("server.allowed_origins[{i}]"),
                    format!("must be an origin like http://host:port, got {o:?}"),
                ));
            }
        }
        if !(1..=1000).contains(&s.telemetry_hz) || s.telemetry_hz > c.rate_hz.max(1) {
            out.push(issue(
                "server.telemetry_hz",
                format!("must be 1..=1000 Hz and at most controller.rate_hz, got {}", s.telemetry_hz),
            ));
        }
        if !(1..=10_000).contains(&s.max_clients) {
            out.push(issue("server.max_clients", format!("must be 1..=10000, got {}", s.max_clients)));
        }
        if out.is_empty() { Ok(()) } else { Err(ConfigError::Invalid(out)) }
    }

    /// Whether D has full row rank (planar: two distinct offsets; spatial: positions not collinear).
    fn full_row_rank(&self) -> bool {
        let t = &self.manipulator.tendons;
        let pts: Vec<[f64; 2]> = t
            .iter()
            .map(|t| match t.position {
                Position::Planar(d) => [d, 0.0],
                Position::Spatial(p) => p,
            })
            .collect();
        let scale = pts.iter().map(|p| p[0].abs().max(p[1].abs())).fold(0.0, f64::max).max(1e-12);
        if !self.is_spatial() {
            return pts.iter().any(|p| (p[0] - pts[0][0]).abs() > 1e-9 * scale);
        }
        let tol = 1e-9 * scale * scale;
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                for k in j + 1..pts.len() {
                    let (a, b, c) = (pts[i], pts[j], pts[k]);
                    let cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
                    if cross.abs() > tol {
                        return true;
                    }
                }
            }
        }
        false
    }
}
