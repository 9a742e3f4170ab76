//! The configuration document as serde structs: one per table, each rejecting unknown
//! keys, the enums of its words, and the small queries each table answers about itself.
//! The optional keys take their defaults from the table of keys ([`super::keys`]).

use super::keys;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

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
    /// The server as a ROS 2 node; off by default.
    #[serde(default)]
    pub ros2: Ros2Config,
}

/// `[ros2]`: the server as the ROS 2 node `tendon_teleop` (topics under `namespace`, CRTK's
/// names). Every key is optional; off by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Config {
    /// Run the node.
    pub enabled: bool,
    /// The DDS domain (`ROS_DOMAIN_ID`), 0 to 232.
    pub domain_id: u16,
    /// The absolute namespace of the node's topics, like `/catheter`.
    pub namespace: String,
    /// Publishing rate \[Hz\], at most `controller.rate_hz`.
    pub rate_hz: u32,
    /// Accept the command topics while the console has handed the lease to ROS 2.
    pub commands: bool,
}

impl Default for Ros2Config {
    /// Every key's default from the table of keys: off.
    fn default() -> Self {
        use keys::ros2 as r;
        Ros2Config {
            enabled: r::ENABLED.default_bool(),
            domain_id: r::DOMAIN_ID.default_i64() as u16,
            namespace: r::NAMESPACE.default_str().to_string(),
            rate_hz: r::RATE_HZ.default_i64() as u32,
            commands: r::COMMANDS.default_bool(),
        }
    }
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
    /// Every key's default from the table of keys: the plant is the model.
    fn default() -> Self {
        use keys::simulation as s;
        SimulationConfig {
            friction: s::FRICTION.default_f64(),
            capstan_mu: s::CAPSTAN_MU.default_f64(),
            shaft_bend: s::SHAFT_BEND.default_f64(),
            stiffness_error: s::STIFFNESS_ERROR.default_f64(),
            sensor_hz: s::SENSOR_HZ.default_f64(),
            sensor_noise: [s::SENSOR_NOISE_KAPPA.default_f64(), s::SENSOR_NOISE_EPS.default_f64()],
            seed: defaults::SEED,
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeedbackMode {
    /// The model alone (open loop).
    Off,
    /// An integral correction of q from the shape sensor, bounded, with anti-windup.
    Integral,
}

impl Default for FeedbackMode {
    /// `controller.feedback`'s default in the table of keys.
    fn default() -> Self {
        defaults::feedback()
    }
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
    pub fn n_sections(&self) -> usize {
        self.sections.len().max(1)
    }

    /// The sections, base first: the list, or the scalars as one section (a missing scalar
    /// is NaN here; validation refuses it first).
    pub fn section_configs(&self) -> Vec<SectionConfig> {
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
        let k = self.n_sections();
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

/// `[[manipulator.tendons]]`: one tendon and its drive. The optional drive keys override the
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
    /// Override of `drive.vendor_id`: the vendor id this tendon's drive must report.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vendor_id: Option<u32>,
    /// Override of `drive.product_code`: the product code this tendon's drive must report.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub product_code: Option<u32>,
    /// Override of `drive.homing`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub homing: Option<Homing>,
    /// Override of `drive.homing_method`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub homing_method: Option<i8>,
    /// Override of `drive.eds`: this tendon's drive's EDS file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eds: Option<String>,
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
            vendor_id: None,
            product_code: None,
            homing: None,
            homing_method: None,
            eds: None,
        }
    }
}

/// `[drive]`: defaults for every tendon's drive, and the simulated drives' limits. The first
/// five fields, the identity, the homing and the EDS are the ones a tendon may override;
/// [`Config::drive_params`] gives a tendon's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// How long each bring-up SDO waits for its answer \[ms\].
    #[serde(default = "defaults::sdo_timeout_ms")]
    pub sdo_timeout_ms: u32,
    /// How long a drive may take to boot after NMT reset communication \[ms\].
    #[serde(default = "defaults::boot_timeout_ms")]
    pub boot_timeout_ms: u32,
    /// The vendor id (0x1018:1) every drive must report; absent: not checked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vendor_id: Option<u32>,
    /// The product code (0x1018:2) every drive must report; absent: not checked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub product_code: Option<u32>,
    /// How the drives are homed at enable.
    #[serde(default)]
    pub homing: Homing,
    /// The CiA 402 homing method (0x6098) with `homing = "cia402"`.
    #[serde(default = "defaults::homing_method")]
    pub homing_method: i8,
    /// How long CiA 402 homing may take \[ms\].
    #[serde(default = "defaults::homing_timeout_ms")]
    pub homing_timeout_ms: u32,
    /// The drives' EDS file, relative to the configuration file; absent: no check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eds: Option<String>,
}

/// `drive.homing`: how the drives' zero is found at enable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Homing {
    /// Absolute counts: the configured `homing_offset` is the straight pose.
    #[default]
    None,
    /// The pose at the first enable is the straight pose (`homing_offset` becomes the
    /// position then less the straight pose's counts).
    Offset,
    /// The drive's own homing (mode 6, `homing_method`), then CSP.
    Cia402,
}

impl Homing {
    /// `"none"`, `"offset"` or `"cia402"`, as the configuration spells it.
    pub fn name(self) -> &'static str {
        match self {
            Homing::None => "none",
            Homing::Offset => "offset",
            Homing::Cia402 => "cia402",
        }
    }
}

impl Default for DriveConfig {
    /// The compiled-in configuration's `[drive]` (`config/default.toml`).
    fn default() -> Self {
        Config::default_config().drive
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
            vendor_id: t.vendor_id.or(self.vendor_id),
            product_code: t.product_code.or(self.product_code),
            homing: t.homing.unwrap_or(self.homing),
            homing_method: t.homing_method.unwrap_or(self.homing_method),
            eds: t.eds.clone().or_else(|| self.eds.clone()),
            ..self.clone()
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
    #[serde(default = "defaults::feedback")]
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
    /// The inverse kinematics' time in one control cycle \[us\]: past it, the solve goes
    /// on at the next cycle while the best feasible configuration so far is driven.
    #[serde(default = "defaults::ik_budget_us")]
    pub ik_budget_us: u32,
}

impl Default for ControllerConfig {
    /// The compiled-in configuration's `[controller]` (`config/default.toml`).
    fn default() -> Self {
        Config::default_config().controller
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
    /// The master's own node id: its heartbeat goes out on 0x700 + it.
    #[serde(default = "defaults::master_node_id")]
    pub master_node_id: u8,
}

impl Default for CanConfig {
    /// The compiled-in configuration's `[can]` (`config/default.toml`).
    fn default() -> Self {
        Config::default_config().can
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
    #[serde(default = "defaults::persist_config")]
    pub persist_config: bool,
}

impl Default for ServerConfig {
    /// The compiled-in configuration's `[server]` (`config/default.toml`).
    fn default() -> Self {
        Config::default_config().server
    }
}

/// The defaults of the optional keys, from the table of keys ([`keys`]): a TOML file may
/// leave these out (and only these); `PUT /api/config` may leave out only the feedback
/// loop's and `[simulation]` ([`Config::from_json_str`]). Each constant is computed when the
/// crate compiles, so a key without a default of its field's type does not build.
mod defaults {
    use super::FeedbackMode;
    use crate::config::keys::{controller as c, drive as d, server as s, simulation};

    /// `v` as a `u32`, refused when compiled if it does not fit.
    const fn u32_of(v: i64) -> u32 {
        assert!(v >= 0 && v <= u32::MAX as i64, "a default that does not fit u32");
        v as u32
    }

    const HOMING_OFFSET: i32 = {
        let v = d::HOMING_OFFSET.default_i64();
        assert!(v >= i32::MIN as i64 && v <= i32::MAX as i64, "a default that does not fit i32");
        v as i32
    };
    /// `simulation.seed`.
    pub const SEED: u64 = {
        let v = simulation::SEED.default_i64();
        assert!(v >= 0, "a seed is not negative");
        v as u64
    };

    pub fn homing_offset() -> i32 {
        HOMING_OFFSET
    }
    pub fn heartbeat_ms() -> u32 {
        const { u32_of(d::HEARTBEAT_MS.default_i64()) }
    }
    pub fn following_error_limit() -> u32 {
        const { u32_of(d::FOLLOWING_ERROR_LIMIT.default_i64()) }
    }
    pub fn max_velocity() -> f64 {
        const { d::MAX_VELOCITY.default_f64() }
    }
    pub fn max_acceleration() -> f64 {
        const { d::MAX_ACCELERATION.default_f64() }
    }
    pub fn sdo_timeout_ms() -> u32 {
        const { u32_of(d::SDO_TIMEOUT_MS.default_i64()) }
    }
    pub fn boot_timeout_ms() -> u32 {
        const { u32_of(d::BOOT_TIMEOUT_MS.default_i64()) }
    }
    pub fn homing_timeout_ms() -> u32 {
        const { u32_of(d::HOMING_TIMEOUT_MS.default_i64()) }
    }
    pub fn homing_method() -> i8 {
        const {
            let v = d::HOMING_METHOD.default_i64();
            assert!(v >= i8::MIN as i64 && v <= i8::MAX as i64, "a default that does not fit i8");
            v as i8
        }
    }
    pub fn master_node_id() -> u8 {
        const {
            let v = crate::config::keys::can::MASTER_NODE_ID.default_i64();
            assert!(v >= 1 && v <= 127, "a node id");
            v as u8
        }
    }
    pub fn max_tendon_speed() -> f64 {
        const { c::MAX_TENDON_SPEED.default_f64() }
    }
    pub fn spin_margin_us() -> u32 {
        const { u32_of(c::SPIN_MARGIN_US.default_i64()) }
    }
    pub fn feedback() -> FeedbackMode {
        let name = const { c::FEEDBACK.default_str() };
        [FeedbackMode::Off, FeedbackMode::Integral]
            .into_iter()
            .find(|m| m.name() == name)
            .expect("controller.feedback's default is one of its modes")
    }
    pub fn feedback_gain() -> f64 {
        const { c::FEEDBACK_GAIN.default_f64() }
    }
    pub fn feedback_limit() -> [f64; 2] {
        const { [c::FEEDBACK_LIMIT_KAPPA.default_f64(), c::FEEDBACK_LIMIT_EPS.default_f64()] }
    }
    pub fn sensor_timeout_ms() -> u32 {
        const { u32_of(c::SENSOR_TIMEOUT_MS.default_i64()) }
    }
    pub fn sensor_max_rate() -> [f64; 2] {
        const { [c::SENSOR_MAX_RATE_KAPPA.default_f64(), c::SENSOR_MAX_RATE_EPS.default_f64()] }
    }
    pub fn sensor_max_error() -> [f64; 2] {
        const { [c::SENSOR_MAX_ERROR_KAPPA.default_f64(), c::SENSOR_MAX_ERROR_EPS.default_f64()] }
    }
    pub fn motion_scale() -> f64 {
        const { c::MOTION_SCALE.default_f64() }
    }
    pub fn max_tip_step() -> f64 {
        const { c::MAX_TIP_STEP.default_f64() }
    }
    pub fn ik_budget_us() -> u32 {
        const { u32_of(c::IK_BUDGET_US.default_i64()) }
    }
    pub fn feedback_deadband() -> [f64; 2] {
        const { [c::FEEDBACK_DEADBAND_KAPPA.default_f64(), c::FEEDBACK_DEADBAND_EPS.default_f64()] }
    }
    pub fn sensor_filter_ms() -> u32 {
        const { u32_of(c::SENSOR_FILTER_MS.default_i64()) }
    }
    pub fn max_clients() -> u32 {
        const { u32_of(s::MAX_CLIENTS.default_i64()) }
    }
    pub fn recordings_dir() -> String {
        s::RECORDINGS_DIR.default_str().to_string()
    }
    pub fn persist_config() -> bool {
        const { s::PERSIST_CONFIG.default_bool() }
    }
}

/// `controller.max_tension`: a number \[N\], or the string `"none"` for no ceiling, the same in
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
